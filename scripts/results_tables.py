#!/usr/bin/env python3
"""Markdown results tables from the JSON files the evaluation and benchmark commands write.

Every table is printed with the file it comes from, so a number in the docs always has its
source file (and, through the docs, the command that wrote it). Python 3 standard library only.

Recognised reports:
  colmap_boost eval_hpatches --output_path R.json    MMA at 1-10 px, features, matches
  colmap_boost eval_pairs --output_path R.json       pose AUC at 5/10/20 deg, matches, inliers
  colmap_boost eval_sfm --output_path R.json         registered images, camera errors
  colmap_boost pipeline (WORKSPACE/stats.json)       reconstruction statistics
  colmap_boost bench --output_path R.json            median ms per backend and keypoint count

Usage:
  scripts/results_tables.py                    every JSON report in docs/, models/, benchmarks/results/
  scripts/results_tables.py docs/eval_pairs_scannet_dev.json
  scripts/results_tables.py --update docs/evaluation.md   rewrite the generated blocks of a doc
  scripts/results_tables.py --check docs/evaluation.md    exit 1 (with a diff) if they are stale

A generated block in a Markdown file is
  <!-- results-table: docs/eval_pairs_scannet_dev.json -->
  ...
  <!-- end results-table -->
and names its source file relative to the repository root.
"""

import argparse
import difflib
import json
import os
import re
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SEARCHED = ["docs", "models", os.path.join("benchmarks", "results")]
BLOCK = re.compile(
    r"(<!-- results-table: (?P<path>[^ ]+) -->\n)(?P<body>.*?)(<!-- end results-table -->)",
    re.DOTALL)


def label(method):
    """The row label of a --method: the authors' checkpoints are told apart from ours."""
    base = method.split("@")[0]
    precision = method[len(base):]
    name = os.path.basename(base)
    if base == "sift":
        return "COLMAP SIFT (RootSIFT)" + precision
    if base == "rootsift":
        return "rootsift (square root of COLMAP's RootSIFT)" + precision
    if base == "orb":
        return "ORB (OpenCV)" + precision
    if name.endswith(".pth"):
        return name[:-len(".pth")] + " (authors')" + precision
    if name.endswith(".safetensors"):
        return name[:-len(".safetensors")] + precision
    return method


def order(item):
    """Raw features first, then the project's models, then the authors' checkpoints."""
    method = item[0].split("@")[0]
    group = 0 if method in ("sift", "rootsift", "orb") else 2 if method.endswith(".pth") else 1
    return (group, item[0].startswith("orb") or "ORB" in item[0], label(item[0]))


def fmt(value, digits):
    return "–" if value is None else f"{value:.{digits}f}"


def ms(value):
    if value is None:
        return "–"
    if value >= 100:
        return f"{value:.0f}"
    if value >= 10:
        return f"{value:.1f}"
    return f"{value:.2f}"


def hpatches_table(report):
    """MMA at 1, 3, 5 and 10 px; correct = MMA@3 x matches, the matches within 3 px per pair."""
    thresholds = report.get("thresholds", list(range(1, 11)))
    shown = [t for t in (1, 3, 5, 10) if t in thresholds]
    lines = ["| method | features | matches | correct | " +
             " | ".join(f"MMA@{t}" for t in shown) + " |",
             "|---|---:|---:|---:|" + "---:|" * len(shown)]
    for method, m in sorted(report["methods"].items(), key=order):
        mma = m["mma"]["all"]
        cells = [fmt(mma[thresholds.index(t)], 3) if mma else "–" for t in shown]
        correct = (mma[thresholds.index(3)] * m["num_matches"]
                   if mma and 3 in thresholds and m.get("num_matches") is not None else None)
        lines.append(f"| {label(method)} | {fmt(m.get('num_features'), 1)} | "
                     f"{fmt(m.get('num_matches'), 1)} | {fmt(correct, 1)} | " +
                     " | ".join(cells) + " |")
    return lines


def pairs_table(report):
    lines = ["| method | AUC@5° | AUC@10° | AUC@20° | matches | inliers |",
             "|---|---:|---:|---:|---:|---:|"]
    for method, m in sorted(report["methods"].items(), key=order):
        auc = m["auc"]
        lines.append(f"| {label(method)} | {fmt(auc.get('5'), 3)} | {fmt(auc.get('10'), 3)} | "
                     f"{fmt(auc.get('20'), 3)} | {fmt(m.get('num_matches'), 1)} | "
                     f"{fmt(m.get('num_inliers'), 1)} |")
    return lines


def multiview_table(report):
    lines = [f"| method ({report['num_pairs']} pairs of `{report['scene']}`, scale "
             f"{report['scale']}) | MMA@3 | correct | matches |",
             "|---|---:|---:|---:|"]
    for method, m in sorted(report["methods"].items(), key=order):
        lines.append(f"| {label(method)} | {fmt(m['mma3'], 3)} | {fmt(m['num_correct'], 1)} | "
                     f"{fmt(m['num_matches'], 1)} |")
    return lines


def sfm_table(report):
    return ["| model | registered | centre RMSE | centre max | rotation median (°) | rotation max (°) |",
            "|---|---:|---:|---:|---:|---:|",
            f"| `{report['model_path']}` | {report['num_reg_images']} / {report['num_gt_images']} | "
            f"{fmt(report['centre_rmse'], 4)} | {fmt(report['centre_max'], 4)} | "
            f"{fmt(report['rotation_median_deg'], 3)} | {fmt(report['rotation_max_deg'], 3)} |"]


def stats_table(report):
    return ["| method | images | registered | sparse points | observations | track length | "
            "reproj. error | inlier pairs | inlier matches |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
            f"| {label(report.get('method', '?'))} | {report.get('num_images', '–')} | "
            f"{report['num_reg_images']} | {report['num_sparse_points']} | "
            f"{report['num_observations']} | {fmt(report.get('mean_track_length'), 2)} | "
            f"{fmt(report.get('mean_reproj_error'), 3)} | {report.get('num_inlier_pairs', '–')} | "
            f"{report.get('num_inlier_matches', '–')} |"]


def bench_table(report):
    counts = sorted({r["num_keypoints"] for r in report["results"]})
    backends = []
    for r in report["results"]:
        if r["backend"] not in backends:
            backends.append(r["backend"])
    cell = {(r["backend"], r["num_keypoints"]): r for r in report["results"]}
    threads = report.get("threads")
    head = f"| backend (model {report.get('model', '?')}, ISA {report.get('isa', '?')}"
    head += f", {threads} threads) |" if threads is not None else ") |"
    lines = [head + "".join(f" {n} kp |" for n in counts),
             "|---|" + "---:|" * len(counts)]
    for b in backends:
        lines.append(f"| {b} |" + "".join(
            f" {ms(cell[(b, n)]['median_ms']) if (b, n) in cell else '–'} |" for n in counts))
    return lines


def table(report):
    """The Markdown lines for one report, or None for a file that is not a known report."""
    if not isinstance(report, dict):
        return None
    methods = report.get("methods")
    if isinstance(methods, dict) and methods:
        first = next(iter(methods.values()))
        if "mma" in first:
            return hpatches_table(report)
        if "auc" in first:
            return pairs_table(report)
        if "mma3" in first:
            return multiview_table(report)
    if "centre_rmse" in report:
        return sfm_table(report)
    if "num_sparse_points" in report:
        return stats_table(report)
    if isinstance(report.get("results"), list) and report["results"] and \
            "median_ms" in report["results"][0]:
        return bench_table(report)
    return None


def render(path):
    """The table of one file (relative to the repository root) with its source line."""
    with open(os.path.join(REPO, path), encoding="utf-8") as f:
        try:
            lines = table(json.load(f))
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}: not JSON ({e})") from e
    if lines is None:
        raise ValueError(f"{path}: not a report of eval_hpatches, eval_pairs, eval_multiview, eval_sfm, "
                         "pipeline or bench")
    return "\n".join(lines) + f"\n\nSource: `{path}`.\n"


def default_files():
    found = []
    for folder in SEARCHED:
        full = os.path.join(REPO, folder)
        if os.path.isdir(full):
            found += [os.path.join(folder, n) for n in sorted(os.listdir(full))
                      if n.endswith(".json")]
    return found


def relative(path):
    full = os.path.abspath(path)
    return os.path.relpath(full, REPO) if full.startswith(REPO + os.sep) else path


def updated(doc_text):
    return BLOCK.sub(lambda m: m.group(1) + render(m.group("path")) + m.group(4), doc_text)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("files", nargs="*", help="JSON reports (default: every one found in "
                        + ", ".join(SEARCHED) + ")")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--update", metavar="DOC", help="rewrite DOC's generated blocks")
    mode.add_argument("--check", metavar="DOC",
                      help="exit 1 with a diff when DOC's generated blocks are stale")
    args = parser.parse_args()

    try:
        if args.update or args.check:
            doc = args.update or args.check
            with open(doc, encoding="utf-8") as f:
                old = f.read()
            if not BLOCK.search(old):
                print(f"{doc}: no '<!-- results-table: FILE -->' blocks", file=sys.stderr)
                return 1
            new = updated(old)
            if args.update:
                if new != old:
                    with open(doc, "w", encoding="utf-8") as f:
                        f.write(new)
                print(f"{doc}: {'updated' if new != old else 'up to date'}")
                return 0
            if new != old:
                sys.stdout.writelines(difflib.unified_diff(
                    old.splitlines(True), new.splitlines(True), doc, doc + " (regenerated)"))
                print(f"{doc} is stale: run scripts/results_tables.py --update {doc}",
                      file=sys.stderr)
                return 1
            print(f"{doc}: results tables up to date")
            return 0

        explicit = bool(args.files)
        for path in [relative(p) for p in args.files] or default_files():
            try:
                text = render(path)
            except ValueError as e:
                if explicit:
                    raise
                print(f"skipped {e}", file=sys.stderr)
                continue
            print(f"### {path}\n\n{text}")
        return 0
    except (OSError, ValueError, KeyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())

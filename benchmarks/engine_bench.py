#!/usr/bin/env python3
"""Boost engine benchmark: runs `colmap_boost bench` per model and thread count, keeps each
JSON report, and rewrites the table in benchmarks/README.md between its markers. Stdlib only.

    benchmarks/engine_bench.py --model_path_env ../shared/weights/featurebooster-official
    benchmarks/engine_bench.py --results_path benchmarks/results   # table only, no runs
"""
import argparse
import json
import os
import re
import subprocess
import sys
import time
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts"))
from option_names import add_renamed  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_BINARY = os.path.join(REPO, "build", "apps", "colmap_boost", "colmap_boost")
DEFAULT_MODELS = ["ORB+Boost-B", "SIFT+Boost-F", "SIFT+Boost-B"]
BACKENDS = ["reference", "fast", "int8", "bf16", "libtorch"]
KEYPOINTS = [500, 1000, 2000, 4000, 8000]
START = "<!-- engine-table-start -->"
END = "<!-- engine-table-end -->"


class BenchError(Exception):
    """A failure worth a one-line message and a non-zero exit, not a traceback."""


def comma_list(text, convert=str):
    items = [x.strip() for x in text.split(",") if x.strip()]
    if not items:
        raise argparse.ArgumentTypeError("expected a comma-separated list, got %r" % text)
    try:
        return [convert(x) for x in items]
    except ValueError:
        raise argparse.ArgumentTypeError("not a list of numbers: %r" % text)


def positive_ints(text):
    values = comma_list(text, int)
    if any(v <= 0 for v in values):
        raise argparse.ArgumentTypeError("expected positive integers, got %r" % text)
    return values


def resolve_binary(path):
    # build/apps/colmap_boost is the folder CMake puts the binary in: accept it too.
    if os.path.isdir(path):
        path = os.path.join(path, "colmap_boost")
    if not os.path.isfile(path) or not os.access(path, os.X_OK):
        raise BenchError("colmap_boost binary not found or not executable: %s "
                         "(build it: cmake --build build --target colmap_boost, or pass --colmap_boost)"
                         % path)
    return path


def result_name(model, threads):
    return "%s_t%d.json" % (re.sub(r"[^A-Za-z0-9+._-]", "_", model), threads)


def run_one(binary, model, threads, args, path, env):
    command = [binary, "bench", "--model", model,
               "--num_keypoints", ",".join(str(n) for n in args.num_keypoints),
               "--num_threads", str(threads), "--backend", ",".join(args.backends),
               "--repeats", str(args.repeats), "--output_path", path]
    print("  $ " + " ".join(command), flush=True)
    if os.path.exists(path):
        os.remove(path)  # a stale report must not pass for this run's
    start = time.time()
    # The command's own lines (one per backend and count, skipped backends) are the progress.
    proc = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    for line in proc.stdout:
        print("    " + line.rstrip("\n"), flush=True)
    status = proc.wait()
    if status != 0:
        raise BenchError("colmap_boost bench failed (exit status %d) for %s with %d thread(s)"
                         % (status, model, threads))
    if not os.path.isfile(path):
        raise BenchError("colmap_boost bench wrote no report to %s" % path)
    print("  done in %.0f s, saved %s" % (time.time() - start, path), flush=True)


def load_report(path):
    try:
        with open(path) as f:
            report = json.load(f)
        for key in ("model", "threads", "results"):
            if key not in report:
                raise KeyError(key)
        for r in report["results"]:
            for key in ("backend", "num_keypoints", "median_ms"):
                if key not in r:
                    raise KeyError("results[]." + key)
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise BenchError("unreadable bench report %s: %s" % (path, e))
    return report


def load_reports(folder):
    if not os.path.isdir(folder):
        raise BenchError("no results folder: %s" % folder)
    paths = sorted(os.path.join(folder, n) for n in os.listdir(folder) if n.endswith(".json"))
    if not paths:
        raise BenchError("no .json bench reports in %s" % folder)
    return [load_report(p) for p in paths]


def format_ms(ms):
    return "%.2f" % ms if ms < 10 else "%.1f" % ms if ms < 100 else "%.0f" % ms


def format_agreement(result):
    if result is None:
        return "–"
    if result.get("max_abs_diff") is not None:
        diff = result["max_abs_diff"]
        return "max abs diff %s" % ("0" if diff == 0 else "%.1e" % diff)
    if result.get("bit_agreement") is not None:
        return "bits %.2f %%" % (100.0 * result["bit_agreement"])
    return "–"


def ordered(values, preferred):
    return [v for v in preferred if v in values] + sorted(v for v in values if v not in preferred)


def make_table(reports, at):
    """Markdown: one table per model, rows backend x threads, cells median ms."""
    by_model = {}
    for report in reports:
        by_model.setdefault(report["model"], []).append(report)
    lines = ["Generated by `benchmarks/engine_bench.py` from `colmap_boost bench` reports. Cells: "
             "median ms of one boost. \"vs libtorch\": LibTorch's median divided by the row's, "
             "same threads, at %d keypoints (above 1: faster than LibTorch). Agreement: with the "
             "reference engine at %d keypoints (max abs diff for float models, share of identical "
             "sign bits for binary ones)." % (at, at)]
    for model in ordered(by_model, DEFAULT_MODELS):
        group = by_model[model]
        cells = {}  # (backend, threads) -> {num_keypoints: result}
        for report in group:
            for r in report["results"]:
                cells.setdefault((r["backend"], int(report["threads"])), {})[int(r["num_keypoints"])] = r
        counts = sorted({n for row in cells.values() for n in row})
        weights = ", ".join(sorted({str(r.get("weights", "?")) for r in group}))
        isas = ", ".join(sorted({str(r.get("isa", "?")) for r in group}))
        lines += ["", "### %s" % model, "", "Weights: %s. ISA: %s." % (weights, isas), ""]
        lines.append("| backend | threads | " + " | ".join("%d kp" % n for n in counts) +
                     " | vs libtorch at %d | agreement at %d |" % (at, at))
        lines.append("|---|---:|" + "---:|" * len(counts) + "---:|---|")
        backends = ordered({b for b, _ in cells}, BACKENDS)
        for backend in backends:
            for threads in sorted(t for b, t in cells if b == backend):
                row = cells[(backend, threads)]
                torch = cells.get(("libtorch", threads), {}).get(at)
                mine = row.get(at)
                speedup = "–"
                if torch is not None and mine is not None and mine["median_ms"] > 0:
                    speedup = "%.2f×" % (torch["median_ms"] / mine["median_ms"])
                lines.append("| %s | %d | " % (backend, threads) +
                             " | ".join(format_ms(row[n]["median_ms"]) if n in row else "–"
                                        for n in counts) +
                             " | %s | %s |" % (speedup, format_agreement(mine)))
    return "\n".join(lines)


def update_readme(path, table):
    try:
        with open(path) as f:
            text = f.read()
    except OSError as e:
        raise BenchError("cannot read %s: %s" % (path, e))
    start, end = text.find(START), text.find(END)
    if start < 0 or end < start:
        raise BenchError("%s lacks the markers %s ... %s" % (path, START, END))
    text = text[:start + len(START)] + "\n" + table + "\n" + text[end:]
    with open(path, "w") as f:
        f.write(text)
    print("table written to %s" % path)


def main():
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_renamed(p, "--colmap_boost_path", "--colmap_boost", dest="colmap_boost", default=DEFAULT_BINARY,
                   help="the binary, or the folder holding it (default: %(default)s)")
    p.add_argument("--models", type=comma_list, default=DEFAULT_MODELS,
                   help="comma-separated (default: %s)" % ",".join(DEFAULT_MODELS))
    add_renamed(p, "--num_threads", "--threads", dest="threads", type=positive_ints, default=[1, 2],
                   help="comma-separated thread counts (default: 1,2)")
    p.add_argument("--backends", type=comma_list, default=BACKENDS,
                   help="comma-separated (default: %s)" % ",".join(BACKENDS))
    p.add_argument("--num_keypoints", type=positive_ints, default=KEYPOINTS,
                   help="comma-separated (default: %s)" % ",".join(map(str, KEYPOINTS)))
    p.add_argument("--repeats", type=int, default=10, help="timed runs per count (default: 10)")
    p.add_argument("--at", type=int, default=2000,
                   help="keypoint count of the libtorch and agreement columns (default: 2000)")
    # This checkout's weights by default: an installed copy, searched first, may be older.
    p.add_argument("--model_path_env", default=os.path.join(REPO, "models"),
                   help="FEATUREBOOSTER_MODEL_PATH for the runs (default: %(default)s)")
    add_renamed(p, "--output_path", "--output_dir", dest="output_dir", default=os.path.join(REPO, "benchmarks", "results"),
                   help="where the JSON reports go (default: %(default)s)")
    add_renamed(p, "--readme_path", "--readme", dest="readme", default=os.path.join(REPO, "benchmarks", "README.md"),
                   help="the page whose table is rewritten (default: %(default)s)")
    add_renamed(p, "--results_path", "--from_results", dest="from_results", metavar="DIR",
                   help="no runs: rebuild the table from the JSON reports in DIR")
    args = p.parse_args()
    if args.repeats <= 0:
        p.error("--repeats must be positive")

    try:
        if args.from_results:
            reports = load_reports(args.from_results)
        else:
            binary = resolve_binary(args.colmap_boost)
            os.makedirs(args.output_dir, exist_ok=True)
            env = dict(os.environ)
            if args.model_path_env:
                env["FEATUREBOOSTER_MODEL_PATH"] = args.model_path_env
            runs = [(m, t) for m in args.models for t in args.threads]
            reports = []
            for k, (model, threads) in enumerate(runs, 1):
                print("[%d/%d] %s, %d thread(s)" % (k, len(runs), model, threads), flush=True)
                path = os.path.join(args.output_dir, result_name(model, threads))
                run_one(binary, model, threads, args, path, env)
                reports.append(load_report(path))
        update_readme(args.readme, make_table(reports, args.at))
    except BenchError as e:
        print("engine_bench.py: error: %s" % e, file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

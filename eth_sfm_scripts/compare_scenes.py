#!/usr/bin/env python3
"""Methods compared over several scenes: what run_benchmark.py wrote for each scene, in one table.

One scene's points say little (a scene's spread between methods is a few per cent, and a mapper
that starts wrong loses half of them), so for a set of scenes, e.g. rendered ones
(featurebooster_train --write_rendered_scenes_path), each run_benchmark.py workspace is read and
each method gets one row per ratio test:

    eth_sfm_scripts/compare_scenes.py ws/0000 ws/0001 ws/0002 --output_path scenes.md

- failed: scenes where some run of the method registered fewer images than the scene has or,
  where eval_sfm.json is there (--gt_path), whose camera-centre RMSE is above --failed_rmse
  (ground-truth units): a model that is wrong, not only smaller;
- points and inlier matches against the baseline method (--baseline, default sift): the
  geometric mean over scenes of the ratio of the means over seeds; points only over the scenes
  where neither the method nor the baseline failed;
- centre RMSE: the median over scenes of the mean over seeds.

With --matching_json (what `colmap_boost eval_hpatches` or `eval_multiview` wrote for the same
methods, matched by the name's last path component) and --plot_path, an SVG sets each method's
points against its MMA@3 and, from eval_multiview, its correct matches per pair: where SfM and
the matching benchmark agree, and where a loss trades one for the other.

    eth_sfm_scripts/compare_scenes.py ws/entry --matching_json entry.json --plot_path trade.svg

Python 3 standard library only.
"""

import argparse
import glob
import json
import math
import os
import re
import statistics
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts"))
from plot_training_log import MARGIN_L, MARGIN_T, PANEL_H, PANEL_W, axes, escape, \
    svg_document, write_atomically  # noqa: E402

# WS/NN-METHOD[-seedS], or WS/ratioR/NN-METHOD[-seedS] with run_benchmark.py --max_ratio
RUN = re.compile(r"^\d+-(?P<method>.+?)(-seed\d+)?$")
RATIO = re.compile(r"^ratio(?P<ratio>[0-9.]+)$")


def read_runs(workspace):
    """{(method, ratio): [stats with 'centre_rmse' added]} of one scene's workspace."""
    runs = {}
    for path in sorted(glob.glob(os.path.join(workspace, "**", "stats.json"), recursive=True)):
        folder = os.path.dirname(path)
        match = RUN.match(os.path.basename(folder))
        if match is None:
            continue
        with open(path) as f:
            stats = json.load(f)
        accuracy = os.path.join(folder, "eval_sfm.json")
        if os.path.exists(accuracy):
            with open(accuracy) as f:
                stats["centre_rmse"] = json.load(f).get("centre_rmse")
        # The workspace's ratio, not stats.json's: each method's own ratio test is one row
        ratio = RATIO.match(os.path.basename(os.path.dirname(folder)))
        key = (match.group("method"), float(ratio.group("ratio")) if ratio else None)
        runs.setdefault(key, []).append(stats)
    return runs


def failed(runs, failed_rmse):
    for s in runs:
        if s["num_reg_images"] < s["num_images"]:
            return True
        rmse = s.get("centre_rmse")
        if rmse is not None and not rmse <= failed_rmse:
            return True
    return False


def mean_of(runs, key):
    return statistics.mean(s[key] for s in runs)


def geometric_mean_change(ratios):
    if not ratios:
        return None
    return math.exp(statistics.mean(math.log(r) for r in ratios)) - 1.0


def compare(scenes, baseline, failed_rmse):
    """Rows (dicts) of the table, one per method and ratio, in the order they first appear."""
    rows = []
    keys = []
    for runs in scenes:
        for key in runs:
            if key not in keys:
                keys.append(key)
    for method, ratio in keys:
        row = {"method": method, "ratio": ratio, "scenes": 0, "failed": 0, "points": [],
               "matches": [], "rmse": []}
        for runs in scenes:
            mine, base = runs.get((method, ratio)), runs.get((baseline, ratio))
            if mine is None:
                continue
            row["scenes"] += 1
            bad = failed(mine, failed_rmse)
            row["failed"] += bad
            if all(s.get("centre_rmse") is not None for s in mine):
                row["rmse"].append(mean_of(mine, "centre_rmse"))
            if base is None:
                continue
            row["matches"].append(mean_of(mine, "num_inlier_matches") /
                                  mean_of(base, "num_inlier_matches"))
            if not bad and not failed(base, failed_rmse):
                row["points"].append(mean_of(mine, "num_sparse_points") /
                                     mean_of(base, "num_sparse_points"))
        rows.append(row)
    return rows


def percent(change):
    return "-" if change is None else "%+.1f %%" % (100.0 * change)


def table(rows, baseline):
    header = ["method", "ratio", "scenes", "failed",
              "points vs %s (scenes)" % baseline, "inlier matches vs %s" % baseline,
              "centre RMSE (median)"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        ratio = "own" if r["ratio"] is None else "%g" % r["ratio"]
        points = "%s (%d)" % (percent(geometric_mean_change(r["points"])), len(r["points"]))
        rmse = "-" if not r["rmse"] else "%.4f" % statistics.median(r["rmse"])
        cells = [r["method"], ratio, str(r["scenes"]), str(r["failed"]), points,
                 percent(geometric_mean_change(r["matches"])), rmse]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def read_matching(paths):
    """{method's last path component: {"MMA@3": v, "correct": v or None}} of eval_hpatches
    (MMA at the 3 px threshold) or eval_multiview (mma3, num_correct) outputs; later files win."""
    methods = {}
    for path in paths:
        try:
            with open(path) as f:
                report = json.load(f)
            entries = report["methods"]
            for method, m in entries.items():
                if "mma3" in m:
                    values = {"MMA@3": m["mma3"], "correct": m["num_correct"]}
                else:
                    values = {"MMA@3": m["mma"]["all"][report["thresholds"].index(3)],
                              "correct": None}
                methods[os.path.basename(method)] = values
        except (OSError, ValueError, KeyError, TypeError, AttributeError, IndexError) as e:
            raise ValueError("%s is not what eval_hpatches or eval_multiview writes (%s: %s)"
                             % (path, type(e).__name__, e)) from e
    return methods


def scatter(x0, title, dots, x_label, y_label):
    """SVG elements of one panel: dots [(name, x, y)], each named beside it."""
    out, px = axes(x0, title, (min(d[1] for d in dots), max(d[1] for d in dots)),
                   (min(d[2] for d in dots), max(d[2] for d in dots)), x_label, y_label)
    placed = []  # the names' boxes so far: a name goes where it covers none of them
    for name, x, y in dots:
        cx, cy = px(x, y)
        width = 6.2 * len(name)
        boxes = [(cx + 6, cy - 5), (cx + 6, cy + 14), (cx - 6 - width, cy - 5),
                 (cx - 6 - width, cy + 14)]
        tx, ty = next((b for b in boxes if not any(
            b[0] < x1 + w1 and x1 < b[0] + width and abs(b[1] - y1) < 12
            for x1, y1, w1 in placed)), boxes[0])
        placed.append((tx, ty, width))
        out.append('<circle cx="%.1f" cy="%.1f" r="4" fill="#1f77b4"/>' % (cx, cy))
        out.append('<text x="%.1f" y="%.1f" font-size="11">%s</text>' % (tx, ty, escape(name)))
    return out


def plot_trade(rows, matching, baseline, path, names):
    """Points against MMA@3 (and correct matches per pair where every method has them), a dot
    per method and ratio, named as `names` says; the number of dots drawn."""
    ratios = {r["ratio"] for r in rows}
    dots = []
    for r in rows:
        m = matching.get(os.path.basename(r["method"]))
        change = geometric_mean_change(r["points"])
        if m is None or change is None:
            continue
        name = names.get(r["method"], r["method"])
        if len(ratios) > 1:
            name += ", %g" % r["ratio"]
        dots.append((name, m, 100.0 * change))
    if not dots:
        return 0
    panels = [("MMA@3", "MMA@3")]
    if all(m["correct"] is not None for _, m, _ in dots):
        panels.append(("correct", "correct matches per pair"))
    gap = 190  # room for the names of the dots at the right edge
    width = MARGIN_L + len(panels) * (PANEL_W + gap)
    out = []
    for k, (key, title) in enumerate(panels):
        out += scatter(MARGIN_L + k * (PANEL_W + gap), title,
                       [(n, m[key], y) for n, m, y in dots], title,
                       "points vs %s (%%)" % escape(baseline))
    write_atomically(path, svg_document(width, MARGIN_T + PANEL_H + 74,
                                        "SfM points against matching", out))
    return len(dots)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("workspaces", nargs="+", help="run_benchmark.py --workspace_path of each scene")
    p.add_argument("--baseline", default="sift", help="the method the others are set against")
    p.add_argument("--failed_rmse", type=float, default=0.1,
                   help="a model whose camera-centre RMSE is above this failed (ground-truth "
                        "units; default 0.1)")
    p.add_argument("--output_path", help="also write the table (Markdown) here")
    p.add_argument("--matching_json", action="append", default=[],
                   help="eval_hpatches or eval_multiview output of the same methods (repeat to "
                        "merge; with --plot_path)")
    p.add_argument("--plot_path", help="an SVG of each method's points against its MMA@3")
    p.add_argument("--label", action="append", default=[], metavar="METHOD=NAME",
                   help="the plot's name for a method (repeat)")
    args = p.parse_args(argv)
    if not args.failed_rmse > 0:
        p.error("--failed_rmse must be above 0, not %g" % args.failed_rmse)
    if bool(args.matching_json) != bool(args.plot_path):
        p.error("--plot_path and --matching_json go together")
    names = {}
    for item in args.label:
        method, equals, name = item.partition("=")
        if not method or not equals:
            p.error("--label takes METHOD=NAME, not '%s'" % item)
        names[method] = name
    try:
        matching = read_matching(args.matching_json)
    except ValueError as e:
        p.error(str(e))
    scenes = []
    for workspace in args.workspaces:
        runs = read_runs(workspace)
        if not runs:
            p.error("%s holds no run of run_benchmark.py (no NN-METHOD/stats.json)"
                    % workspace)
        scenes.append(runs)
    if not any(key[0] == args.baseline for runs in scenes for key in runs):
        p.error("no scene has a run of the baseline method '%s'" % args.baseline)
    rows = compare(scenes, args.baseline, args.failed_rmse)
    if args.plot_path and not plot_trade(rows, matching, args.baseline, args.plot_path,
                                            names):
        p.error("no method with points (against %s) is in --matching_json: names are matched "
                "by their last path component" % args.baseline)
    text = table(rows, args.baseline)
    sys.stdout.write(text)
    if args.output_path:
        tmp = args.output_path + ".part"
        with open(tmp, "w") as f:
            f.write(text)
        os.replace(tmp, args.output_path)
    return 0


if __name__ == "__main__":
    sys.exit(main())

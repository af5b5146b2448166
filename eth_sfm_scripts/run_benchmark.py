#!/usr/bin/env python3
"""The ETH local-feature benchmark's SfM protocol, driving `colmap_boost pipeline`.

For a dataset folder in the ETH layout (images/, optionally database.db with the features the
benchmark prescribes), runs every method in its own workspace and prints one table with the
paper's columns. Python 3 standard library only.

    eth_sfm_scripts/run_benchmark.py --dataset_path Fountain --workspace_path runs/Fountain \
        --method sift --method rootsift --method SIFT+Boost-F --method SIFT+Boost-B

With --gt_path (ground-truth cameras: Strecha NAME.camera files or a COLMAP model), each model
is also scored by `colmap_boost eval_sfm`: camera-centre error after a similarity alignment and
pairwise rotation error.

With --max_ratio 0.8,0.85,0.9 every method matches with each of those ratio tests instead of its
own (the booster's registry default, SIFT's 0.8), in a workspace per ratio: the ratio moves the
points more than most boosters do, so compare methods at one ratio. --plot_path draws points
(and, with --gt_path, the centre error) against the ratio, a line per method (SVG).

With --random_seeds 0,1,2 each method runs once per seed (`pipeline --random_seed`; with
--num_threads 1 each run repeats exactly) and each cell gives the mean and the standard
deviation over the seeds, so that a difference between methods can be set against the mapper's
own spread.
"""
import argparse
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import time
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts"))
from option_names import add_renamed  # noqa: E402
from plot_training_log import GAP, MARGIN_B, MARGIN_L, MARGIN_T, PANEL_H, PANEL_W, escape, \
    panel, svg_document, write_atomically  # noqa: E402

# Registry names resolve to this checkout's models/ when the runs are not told otherwise (the
# built binaries search only FEATUREBOOSTER_MODEL_PATH and the installed models).
os.environ.setdefault("FEATUREBOOSTER_MODEL_PATH",
                      os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "models"))

COLUMNS = [  # (stats key, header, format)
    ("num_images", "images", "{:d}"),
    ("num_reg_images", "registered", "{:d}"),
    ("num_sparse_points", "sparse points", "{:d}"),
    ("num_observations", "observations", "{:d}"),
    ("mean_track_length", "track length", "{:.2f}"),
    ("mean_reproj_error", "reproj. error", "{:.3f}"),
    ("num_inlier_pairs", "inlier pairs", "{:d}"),
    ("num_inlier_matches", "inlier matches", "{:d}"),
]
PALETTE = ("#555555", "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2")
GT_COLUMNS = [  # from `colmap_boost eval_sfm`, with --gt_path
    ("centre_rmse", "centre RMSE", "{:.4f}"),
    ("centre_max", "centre max", "{:.4f}"),
    ("rotation_median_deg", "rot. median (deg)", "{:.3f}"),
    ("rotation_max_deg", "rot. max (deg)", "{:.3f}"),
]


def evaluate_against_gt(args, method, workspace, stats):
    result = os.path.join(workspace, "eval_sfm.json")
    command = [args.colmap_boost, "eval_sfm", "--model_path", os.path.join(workspace, "sparse"),
               "--gt_path", args.gt_path, "--output_path", result]
    if subprocess.run(command).returncode != 0:
        print("[%s] eval_sfm failed" % method, file=sys.stderr)
        return None
    with open(result) as f:
        stats.update({key: value for key, value in json.load(f).items()
                      if key in {k for k, _, _ in GT_COLUMNS}})
    return stats


def run_method(args, method, index, seed=None, ratio=None):
    root = args.workspace_path if ratio is None else os.path.join(args.workspace_path,
                                                                  "ratio%g" % ratio)
    workspace = os.path.join(root, "%02d-%s" % (index, os.path.basename(method)))
    if seed is not None:
        workspace += "-seed%d" % seed
    stats = os.path.join(workspace, "stats.json")
    if os.path.exists(stats) and not args.overwrite:
        print("[%s] reusing %s" % (method, stats), file=sys.stderr)
    else:
        command = [args.colmap_boost, "pipeline",
                   "--image_path", os.path.join(args.dataset_path, "images"),
                   "--workspace_path", workspace, "--model", method,
                   "--num_threads", str(args.num_threads), "--overwrite", "1"]
        database = os.path.join(args.dataset_path, "database.db")
        if os.path.exists(database):
            command += ["--input_database_path", database]
        if args.feature_extractor_args:
            command += ["--feature_extractor_args", args.feature_extractor_args]
        if args.mapper_args:
            command += ["--mapper_args", args.mapper_args]
        if seed is not None:
            command += ["--random_seed", str(seed)]
        if ratio is not None:
            command += ["--max_ratio", "%g" % ratio]
        print("[%s] %s" % (method, " ".join(command)), file=sys.stderr)
        start = time.time()
        result = subprocess.run(command)
        if result.returncode != 0:
            print("[%s] failed (exit %d); see %s/colmap.log" % (method, result.returncode, workspace),
                  file=sys.stderr)
            return None
        print("[%s] done in %.0f s" % (method, time.time() - start), file=sys.stderr)
    with open(stats) as f:
        result = json.load(f)
    return evaluate_against_gt(args, method, workspace, result) if args.gt_path else result


def cell(runs, key, fmt):
    """One run's value, or the mean and standard deviation (n - 1) of several."""
    values = [r[key] for r in runs]
    if len(values) == 1:
        return fmt.format(values[0])
    mean, sd = statistics.mean(values), statistics.stdev(values)
    precise = fmt.replace(":d", ":.1f")
    return precise.format(mean) + " ± " + precise.format(sd)


def print_table(rows, out, columns):
    """rows: (method, ratio or None, list of each seed's stats, or None where a run failed)."""
    with_ratio = any(ratio is not None for _, ratio, _ in rows)
    headers = ["method"] + (["ratio"] if with_ratio else []) + [h for _, h, _ in columns]
    cells = []
    for method, ratio, runs in rows:
        first = [method if runs is None else runs[0].get("method", method)]
        if with_ratio:
            first.append("%g" % ratio)
        if runs is None:
            cells.append(first + ["failed"] + [""] * (len(columns) - 1))
        else:
            cells.append(first + [cell(runs, key, fmt) for key, _, fmt in columns])
    widths = [max(len(r[i]) for r in cells + [headers]) for i in range(len(headers))]
    line = lambda r: "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |"
    print(line(headers), file=out)
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|", file=out)
    for r in cells:
        print(line(r), file=out)


def plot_ratios(rows, path, with_gt):
    """Points (and the centre RMSE) against the ratio test, a line per method (the mean over
    seeds); rows as print_table's."""
    panels = [("sparse points", "num_sparse_points", "points")]
    if with_gt:
        panels.append(("camera-centre RMSE", "centre_rmse", "RMSE (ground-truth units)"))
    series = {key: {} for _, key, _ in panels}
    for method, ratio, runs in rows:
        if runs is None:
            continue
        for _, key, _ in panels:
            name = runs[0].get("method", method)
            series[key].setdefault(name, {})[ratio] = statistics.mean(r[key] for r in runs)
    names = list(series["num_sparse_points"])
    ratios = sorted({ratio for _, ratio, _ in rows})
    width = MARGIN_L + len(panels) * PANEL_W + (len(panels) - 1) * GAP + 30
    height = MARGIN_T + PANEL_H + MARGIN_B + 16 * ((len(names) + 1) // 2) + 24
    out = []
    for k, (title, key, y_label) in enumerate(panels):
        lines = [(escape(n), PALETTE[i % len(PALETTE)], series[key][n])
                 for i, n in enumerate(names) if n in series[key]]
        out += panel(MARGIN_L + k * (PANEL_W + GAP), title, lines, {}, y_label, ratios[-1],
                     x_label="ratio test", min_x=ratios[0])
    write_atomically(path, svg_document(width, height, "SfM against the ratio test", out))


def ratio_list(text):
    """'0.8,0.9' -> [0.8, 0.9]: distinct ratios, each above 0 (1 or more: no ratio test)."""
    try:
        ratios = [float(t) for t in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError("ratios are numbers separated by commas, not %r" % text)
    if not all(r > 0 and math.isfinite(r) for r in ratios) or len(set(ratios)) != len(ratios):
        raise argparse.ArgumentTypeError("ratios must be distinct and above 0, not %r" % text)
    return ratios


def seed_list(text):
    """'0,1,2' -> [0, 1, 2]: distinct seeds, each 0 or more."""
    try:
        seeds = [int(t) for t in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError("seeds are whole numbers separated by commas, not %r" % text)
    if any(seed < 0 for seed in seeds) or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError("seeds must be distinct and 0 or more, not %r" % text)
    return seeds


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset_path", required=True, help="folder with images/ (and database.db)")
    p.add_argument("--workspace_path", required=True, help="one workspace per method goes here")
    p.add_argument("--method", action="append", dest="methods",
                   help="sift, rootsift, a registry name, .safetensors, .pth or .json (repeatable; "
                        "default: sift rootsift SIFT+Boost-F SIFT+Boost-B)")
    add_renamed(p, "--colmap_boost_path", "--colmap_boost", dest="colmap_boost", default=shutil.which("colmap_boost") or "colmap_boost")
    p.add_argument("--num_threads", type=int, default=0)
    p.add_argument("--feature_extractor_args", default="")
    p.add_argument("--mapper_args", default="")
    p.add_argument("--overwrite", action="store_true", help="rerun methods that already have stats")
    p.add_argument("--output_path", help="also write the table (Markdown) here")
    p.add_argument("--gt_path", help="ground-truth cameras (Strecha .camera files or a COLMAP "
                                     "model): adds eval_sfm's accuracy columns")
    p.add_argument("--random_seeds", type=seed_list, default=None, metavar="0,1,2",
                   help="run each method once per seed (pipeline --random_seed); cells give the "
                        "mean ± standard deviation")
    p.add_argument("--max_ratio", type=ratio_list, default=None, metavar="0.8,0.9",
                   help="run every method with each of these ratio tests (pipeline --max_ratio; "
                        "default: each method's own; 1 switches it off)")
    p.add_argument("--plot_path", help="with two or more --max_ratio values: an SVG of points "
                                       "(and the centre RMSE) against the ratio")
    args = p.parse_args()
    if not os.path.isdir(os.path.join(args.dataset_path, "images")):
        p.error("%s has no images/ folder" % args.dataset_path)
    methods = args.methods or ["sift", "rootsift", "SIFT+Boost-F", "SIFT+Boost-B"]
    if args.gt_path and not os.path.isdir(args.gt_path):
        p.error("--gt_path %s is not a folder" % args.gt_path)
    if args.plot_path and len(args.max_ratio or []) < 2:
        p.error("--plot_path draws against the ratio: give --max_ratio two or more values")
    rows = []
    for ratio in args.max_ratio or [None]:
        for i, m in enumerate(methods):
            runs = [run_method(args, m, i, seed, ratio) for seed in (args.random_seeds or [None])]
            rows.append((m, ratio, None if None in runs else runs))
    columns = COLUMNS + (GT_COLUMNS if args.gt_path else [])
    caption = ("\nMean ± standard deviation over seeds %s.\n" % ", ".join(map(str, args.random_seeds))
               if args.random_seeds and len(args.random_seeds) > 1 else "")
    print_table(rows, sys.stdout, columns)
    print(caption, end="")
    if args.output_path:
        with open(args.output_path, "w") as f:
            print_table(rows, f, columns)
            print(caption, end="", file=f)
    if args.plot_path and any(runs for _, _, runs in rows):
        plot_ratios(rows, args.plot_path, bool(args.gt_path))
        print("wrote %s" % args.plot_path)
    elif args.plot_path:
        print("no run succeeded: nothing to plot", file=sys.stderr)
    return 0 if all(s is not None for _, _, s in rows) else 1


if __name__ == "__main__":
    sys.exit(main())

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
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import time
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts"))
from option_names import add_renamed  # noqa: E402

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


def run_method(args, method, index):
    workspace = os.path.join(args.workspace_path, "%02d-%s" % (index, os.path.basename(method)))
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


def print_table(rows, out, columns):
    headers = ["method"] + [h for _, h, _ in columns]
    cells = []
    for method, stats in rows:
        if stats is None:
            cells.append([method] + ["failed"] + [""] * (len(columns) - 1))
        else:
            cells.append([stats.get("method", method)] +
                         [fmt.format(stats[key]) for key, _, fmt in columns])
    widths = [max(len(r[i]) for r in cells + [headers]) for i in range(len(headers))]
    line = lambda r: "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |"
    print(line(headers), file=out)
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|", file=out)
    for r in cells:
        print(line(r), file=out)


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
    args = p.parse_args()
    if not os.path.isdir(os.path.join(args.dataset_path, "images")):
        p.error("%s has no images/ folder" % args.dataset_path)
    methods = args.methods or ["sift", "rootsift", "SIFT+Boost-F", "SIFT+Boost-B"]
    if args.gt_path and not os.path.isdir(args.gt_path):
        p.error("--gt_path %s is not a folder" % args.gt_path)
    rows = [(m, run_method(args, m, i)) for i, m in enumerate(methods)]
    columns = COLUMNS + (GT_COLUMNS if args.gt_path else [])
    print_table(rows, sys.stdout, columns)
    if args.output_path:
        with open(args.output_path, "w") as f:
            print_table(rows, f, columns)
    return 0 if all(s is not None for _, s in rows) else 1


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""Compare two builds of colmap_boost on the same machine, alternating them.

A virtual machine's speed drifts by 5-15 % over minutes, more than most single changes gain, so
two tables made minutes apart cannot be compared. This script runs `colmap_boost bench` with the
baseline and the candidate build in turn, several rounds, and prints each round's medians and the
candidate / baseline ratio of the per-round medians:

    benchmarks/compare_builds.py --baseline_path /tmp/old/colmap_boost \\
        --candidate_path build/apps/colmap_boost/colmap_boost --model SIFT+Boost-F --backends fast,int8
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts"))
from option_names import add_renamed  # noqa: E402

# Registry names resolve to this checkout's models/ when the runs are not told otherwise (the
# built binaries search only FEATUREBOOSTER_MODEL_PATH and the installed models).
os.environ.setdefault("FEATUREBOOSTER_MODEL_PATH",
                      os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "models"))


def run_bench(binary, args, report):
    command = [binary, "bench", "--model", args.model, "--num_keypoints",
               str(args.num_keypoints), "--num_threads", str(args.num_threads), "--backend",
               args.backends, "--repeats", str(args.repeats), "--output_path", report]
    done = subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if done.returncode != 0:
        sys.exit(f"compare_builds: {' '.join(command)} failed:\n{done.stderr}")
    with open(report, encoding="utf-8") as f:
        return {r["backend"]: r["median_ms"] for r in json.load(f)["results"]}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_renamed(parser, "--baseline_path", "--baseline", dest="baseline", required=True, help="colmap_boost binary to compare against")
    add_renamed(parser, "--candidate_path", "--candidate", dest="candidate", required=True, help="colmap_boost binary with the change")
    parser.add_argument("--model", default="SIFT+Boost-F")
    parser.add_argument("--backends", default="fast,int8,bf16")
    parser.add_argument("--num_keypoints", type=int, default=2000)
    parser.add_argument("--num_threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=20, help="boosts per bench run")
    parser.add_argument("--rounds", type=int, default=3, help="alternations of the two builds")
    args = parser.parse_args()
    for binary in (args.baseline, args.candidate):
        if not os.access(binary, os.X_OK):
            sys.exit(f"compare_builds: '{binary}' is not an executable")
    backends = args.backends.split(",")
    times = {"baseline": {b: [] for b in backends}, "candidate": {b: [] for b in backends}}
    with tempfile.TemporaryDirectory() as tmp:
        report = os.path.join(tmp, "bench.json")
        for round_index in range(args.rounds):
            for name, binary in (("baseline", args.baseline), ("candidate", args.candidate)):
                medians = run_bench(binary, args, report)
                cells = "  ".join(f"{b} {medians[b]:.2f}" for b in backends if b in medians)
                print(f"round {round_index + 1} {name:9s} {cells}", flush=True)
                for b in backends:
                    if b in medians:
                        times[name][b].append(medians[b])
    print(f"\n{args.model}, {args.num_keypoints} keypoints, {args.num_threads} threads, "
          f"median of {args.rounds} rounds (ms):")
    print("| backend | baseline | candidate | candidate / baseline |")
    print("|---|---:|---:|---:|")
    for b in backends:
        if not times["baseline"][b] or not times["candidate"][b]:
            continue
        base = statistics.median(times["baseline"][b])
        cand = statistics.median(times["candidate"][b])
        print(f"| {b} | {base:.2f} | {cand:.2f} | {cand / base:.2f} |")


if __name__ == "__main__":
    main()

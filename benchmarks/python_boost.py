#!/usr/bin/env python3
"""featurebooster.Booster.boost from Python beside `colmap_boost bench` (the same engine from
C++): median time of one boost at N keypoints, per model and thread count, measured in
alternating rounds so that the machine's drift falls on both alike.

    benchmarks/python_boost.py --num_keypoints 2000 --repeats 20 --rounds 3
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
os.environ.setdefault("FEATUREBOOSTER_MODEL_PATH", os.path.join(HERE, "..", "models"))


def python_median_ms(fb, np, model, n, threads, repeats):
    booster = fb.Booster.load(model, num_threads=threads)
    c = booster.config
    rng = np.random.default_rng(0)
    geometry = rng.uniform(-0.7, 0.7, (n, c["keypoint_dim"])).astype(np.float32)
    descriptors = rng.standard_normal((n, c["descriptor_dim"])).astype(np.float32)
    booster.boost(geometry, descriptors)  # warm-up, as bench does
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        booster.boost(geometry, descriptors)
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def cli_median_ms(colmap_boost, model, n, threads, repeats):
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "bench.json")
        subprocess.run([colmap_boost, "bench", "--model", model, "--num_keypoints", str(n),
                        "--num_threads", str(threads), "--backend", "fast", "--repeats",
                        str(repeats), "--output_path", out], check=True, stdout=subprocess.DEVNULL)
        with open(out) as f:
            return json.load(f)["results"][0]["median_ms"]


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--colmap_boost_path", default=os.path.join(
        HERE, "..", "build", "apps", "colmap_boost", "colmap_boost"))
    p.add_argument("--python_package_path", default=os.path.join(HERE, "..", "build", "python"),
                   help="Folder holding the built featurebooster package (empty: the installed)")
    p.add_argument("--models", default="SIFT+Boost-F,ORB+Boost-B")
    p.add_argument("--num_threads", default="1,2")
    p.add_argument("--num_keypoints", type=int, default=2000)
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--rounds", type=int, default=3, help="Alternations of C++ and Python")
    p.add_argument("--output_path", help="Write the results as JSON")
    a = p.parse_args()
    if a.python_package_path:
        sys.path.insert(0, a.python_package_path)
    import numpy as np
    import featurebooster as fb

    rows = []
    print(f"| model | threads | colmap_boost bench, ms | Python Booster.boost, ms | Python / C++ |")
    print("|---|---|---|---|---|")
    for model in a.models.split(","):
        for threads in map(int, a.num_threads.split(",")):
            cli, py = [], []
            for _ in range(a.rounds):
                cli.append(cli_median_ms(a.colmap_boost_path, model, a.num_keypoints, threads,
                                         a.repeats))
                py.append(python_median_ms(fb, np, model, a.num_keypoints, threads, a.repeats))
            row = {"model": model, "threads": threads, "num_keypoints": a.num_keypoints,
                   "cli_ms": statistics.median(cli), "python_ms": statistics.median(py)}
            row["ratio"] = row["python_ms"] / row["cli_ms"]
            rows.append(row)
            print(f"| {model} | {threads} | {row['cli_ms']:.1f} | {row['python_ms']:.1f} | "
                  f"{row['ratio']:.3f} |", flush=True)
    if a.output_path:
        with open(a.output_path, "w") as f:
            json.dump({"isa": fb.cpu_isa(), "rounds": a.rounds, "repeats": a.repeats,
                       "results": rows}, f, indent=2)


if __name__ == "__main__":
    main()

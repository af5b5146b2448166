#!/usr/bin/env python3
"""What N nodes of C cores give for matching 1,000 and 10,000 images: a Markdown table from the
rates that benchmarks/match_throughput.py --output_path measured (per core: its pairs/s divided
by its threads; matching scales with cores, since pairs are independent). Stdlib only.

    benchmarks/scale_projection.py benchmarks/results/match_throughput.json
"""
import argparse
import json

# Exhaustive: every pair. Retrieval: each image with its 50 nearest by vocabulary-tree retrieval
# (COLMAP's vocab_tree_matcher --VocabTreeMatching.num_images 50), at most 50 pairs per image.
IMAGES = (1000, 10000)
NEIGHBOURS = 50
CLUSTERS = ((1, 2), (10, 32), (100, 32))  # (nodes, cores per node)
LABELS = {"sift": "COLMAP SIFT as floats", "boosted": "128 floats (SIFT+Boost-F)",
          "boosted256": "256 floats (SuperPoint+Boost-F)",
          "binary": "256 bits (SIFT+Boost-B, ORB+Boost-B)"}


def duration(seconds):
    if seconds < 1:
        return "< 1 s"
    if seconds < 120:
        return "%.0f s" % seconds
    if seconds < 2 * 3600:
        return "%.0f min" % (seconds / 60)
    if seconds < 2 * 86400:
        return "%.1f h" % (seconds / 3600)
    return "%.1f days" % (seconds / 86400)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("results", help="JSON written by match_throughput.py --output_path")
    args = p.parse_args()
    with open(args.results, encoding="utf-8") as f:
        results = json.load(f)
    # Raw SIFT's exact path already multiplies bytes: its bf16 and int8 rows are the same path.
    rows = [r for r in results["rows"] if r["database"] == "synthetic" and r["descriptors"] in LABELS
            and not (r["descriptors"] == "sift" and r["product"] != "exact")]
    for n in IMAGES:
        modes = (("exhaustive", n * (n - 1) // 2), ("%d neighbours" % NEIGHBOURS, n * NEIGHBOURS))
        print("**%d images** (%d exhaustive pairs, at most %d with %d neighbours)\n"
              % (n, modes[0][1], modes[1][1], NEIGHBOURS))
        header = ["features", "descriptors", "product", "pairs/s per core"]
        header += ["%s, %d x %d cores" % (mode, nodes, cores)
                   for mode, _ in modes for nodes, cores in CLUSTERS]
        print("| " + " | ".join(header) + " |")
        print("|" + "---|" * len(header))
        for r in rows:
            per_core = r["pairs_per_s"] / r["threads"]
            cells = [str(r["features"]), LABELS[r["descriptors"]], r["product"], "%.1f" % per_core]
            cells += [duration(pairs / (per_core * nodes * cores))
                      for _, pairs in modes for nodes, cores in CLUSTERS]
            print("| " + " | ".join(cells) + " |")
        print()
    print("Rates from: `%s`%s." % (results["command"],
                                   "; " + results["fma_peak"] if results.get("fma_peak") else ""))


if __name__ == "__main__":
    main()

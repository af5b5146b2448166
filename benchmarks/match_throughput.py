#!/usr/bin/env python3
"""Exhaustive matching throughput: colmap_boost match (float L2 and binary Hamming) beside
`colmap exhaustive_matcher` (CPU SIFT) on the same synthetic databases. Stdlib only.

    benchmarks/match_throughput.py --num_images 10 --max_num_features 2000,8000
"""
import argparse
import os
import random
import re
import shutil
import sqlite3
import struct
import subprocess
import sys
import tempfile
import time
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts"))
from option_names import add_renamed  # noqa: E402

# Registry names resolve to this checkout's models/ when the runs are not told otherwise (the
# built binaries search only FEATUREBOOSTER_MODEL_PATH and the installed models).
os.environ.setdefault("FEATUREBOOSTER_MODEL_PATH",
                      os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "models"))


def make_database(colmap, path, num_images, num_features, rng):
    """A COLMAP database (made by colmap itself) with SIFT-like random features."""
    subprocess.run([colmap, "database_creator", "--database_path", path], check=True,
                   stdout=subprocess.DEVNULL, env=dict(os.environ, QT_QPA_PLATFORM="offscreen"))
    db = sqlite3.connect(path)
    params = struct.pack("<4d", 1000.0, 640.0, 480.0, 0.0)
    db.execute("INSERT INTO cameras VALUES (1, 2, 1280, 960, ?, 0)", (params,))
    for i in range(1, num_images + 1):
        db.execute("INSERT INTO images (image_id, name, camera_id) VALUES (?, ?, 1)",
                   (i, "image%03d.jpg" % i))
        kp = struct.pack("<%df" % (num_features * 4), *[
            v for _ in range(num_features)
            for v in (rng.uniform(0, 1280), rng.uniform(0, 960), rng.uniform(1, 8), rng.uniform(-3, 3))])
        desc = bytes(rng.randrange(0, 64) for _ in range(num_features * 128))
        db.execute("INSERT INTO keypoints VALUES (?, ?, 4, ?)", (i, num_features, kp))
        db.execute("INSERT INTO descriptors VALUES (?, ?, 128, ?)", (i, num_features, desc))
    db.commit()
    db.close()


def make_binary_database(path, rng):
    """The same database with random 256-bit descriptors, as colmap_boost stores them."""
    db = sqlite3.connect(path)
    rows = db.execute("SELECT image_id, rows FROM descriptors").fetchall()
    for image_id, n in rows:
        db.execute("UPDATE descriptors SET cols = 32, data = ? WHERE image_id = ?",
                   (rng.randbytes(n * 32), image_id))
    db.execute("CREATE TABLE featurebooster_state (key TEXT PRIMARY KEY NOT NULL, value TEXT NOT NULL)")
    db.executemany("INSERT INTO featurebooster_state VALUES (?, ?)",
                   [("descriptor_kind", "binary"), ("model", "SIFT+Boost-B"), ("width", "256")])
    db.commit()
    db.close()


def timed(command):
    start = time.time()
    out = subprocess.run(command, check=True, capture_output=True, text=True,
                         env=dict(os.environ, QT_QPA_PLATFORM="offscreen"))
    return time.time() - start, out.stdout + out.stderr


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--num_images", type=int, default=10)
    add_renamed(p, "--max_num_features", "--num_features", dest="num_features", default="2000,8000")
    p.add_argument("--num_threads", type=int, default=2)
    add_renamed(p, "--colmap_path", "--colmap", dest="colmap", default=shutil.which("colmap") or "colmap")
    add_renamed(p, "--colmap_boost_path", "--colmap_boost", dest="colmap_boost", default=shutil.which("colmap_boost") or "colmap_boost")
    args = p.parse_args()
    rng = random.Random(7)
    pairs = args.num_images * (args.num_images - 1) // 2
    print("| features | matcher | wall s (whole command) | pairs/s (matching) |")
    print("|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for n in [int(x) for x in args.num_features.split(",")]:
            base = os.path.join(tmp, "sift%d.db" % n)
            make_database(args.colmap, base, args.num_images, n, rng)
            for name in ("colmap", "float", "binary"):
                shutil.copy(base, base + "." + name)
            seconds, _ = timed([args.colmap, "exhaustive_matcher", "--database_path", base + ".colmap",
                                "--SiftMatching.use_gpu", "0",
                                "--SiftMatching.num_threads", str(args.num_threads)])
            print("| %d | colmap exhaustive_matcher (SIFT, CPU) | %.2f | %.1f |" % (n, seconds, pairs / seconds))
            make_binary_database(base + ".binary", rng)
            for name, label in (("float", "colmap_boost match (SIFT floats, L2)"),
                                ("binary", "colmap_boost match (256 bits, Hamming)")):
                seconds, out = timed([args.colmap_boost, "match", "--database_path", base + "." + name,
                                      "--verify", "0", "--num_threads", str(args.num_threads)])
                rate = float(re.search(r"([0-9.]+) pairs/s", out).group(1))
                print("| %d | %s | %.2f | %.1f |" % (n, label, seconds, rate))
            sys.stdout.flush()


if __name__ == "__main__":
    main()

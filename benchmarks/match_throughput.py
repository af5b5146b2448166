#!/usr/bin/env python3
"""Exhaustive matching throughput: colmap_boost match (float L2 and binary Hamming) beside
`colmap exhaustive_matcher` (CPU SIFT) on the same synthetic databases. Stdlib only.

    benchmarks/match_throughput.py --num_images 10 --max_num_features 2000,8000

With --baseline_path (another build's colmap_boost) both builds run in alternating rounds on
the same databases and each row gets the candidate / baseline rate (this VM's speed drifts, so
only such side-by-side ratios compare builds). --float_product exact,bf16,int8 also times the
bf16 and int8 products and prints how many of their matches are the exact path's. --fma_peak_path runs
benchmarks/fma_peak first, so rates can be read against this CPU's float32 peak of the moment.
"""
import argparse
import json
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


def set_state(db, kind, model, width):
    db.execute("CREATE TABLE featurebooster_state (key TEXT PRIMARY KEY NOT NULL, value TEXT NOT NULL)")
    db.executemany("INSERT INTO featurebooster_state VALUES (?, ?)",
                   [("descriptor_kind", kind), ("model", model), ("width", str(width))])


def make_binary_database(path, rng):
    """The same database with random 256-bit descriptors, as colmap_boost stores them."""
    db = sqlite3.connect(path)
    rows = db.execute("SELECT image_id, rows FROM descriptors").fetchall()
    for image_id, n in rows:
        db.execute("UPDATE descriptors SET cols = 32, data = ? WHERE image_id = ?",
                   (rng.randbytes(n * 32), image_id))
    set_state(db, "binary", "SIFT+Boost-B", 256)
    db.commit()
    db.close()


# Float widths of the boosted kinds: SIFT+Boost-F and ALIKE+Boost-F leave 128 floats,
# SuperPoint+Boost-F 256.
BOOSTED = {"boosted": (128, "SIFT+Boost-F"), "boosted256": (256, "SuperPoint+Boost-F")}


def make_boosted_float_database(path, rng, width, model):
    """The same database with unit float rows of `width`, as `model` leaves them: every
    second image's rows are noisy copies of the first image's, so there are true matches."""
    db = sqlite3.connect(path)
    rows = db.execute("SELECT image_id, rows FROM descriptors ORDER BY image_id").fetchall()
    base = None
    for image_id, n in rows:
        values = []
        for r in range(n):
            v = [rng.gauss(0.0, 1.0) for _ in range(width)]
            if base is not None and r % 2 == 0:
                v = [b + 0.02 * x for b, x in zip(base[r % len(base)], v)]  # |x| ~ 16
            norm = sum(x * x for x in v) ** 0.5
            values.append([x / norm for x in v])
        if base is None:
            base = values
        db.execute("UPDATE descriptors SET cols = ?, data = ? WHERE image_id = ?",
                   (4 * width, struct.pack("<%df" % (n * width), *[x for row in values for x in row]),
                    image_id))
    set_state(db, "float32", model, width)
    db.commit()
    db.close()


def timed(command):
    start = time.time()
    out = subprocess.run(command, check=True, capture_output=True, text=True,
                         env=dict(os.environ, QT_QPA_PLATFORM="offscreen"))
    return time.time() - start, out.stdout + out.stderr


def matches_of(path):
    db = sqlite3.connect(path)
    out = {}
    for pair_id, rows, data in db.execute("SELECT pair_id, rows, data FROM matches"):
        out[pair_id] = set(struct.iter_unpack("<II", data or b"")) if rows else set()
    db.close()
    return out


def agreement(exact_path, fast_path):
    """Matches of the exact run that the fast run also gives, and the fast run's own count."""
    exact, fast = matches_of(exact_path), matches_of(fast_path)
    same = sum(len(m & fast.get(p, set())) for p, m in exact.items())
    return same, sum(len(m) for m in exact.values()), sum(len(m) for m in fast.values())


def agreement_cell(exact_path, fast_path):
    same, total, fast = agreement(exact_path, fast_path)
    if total == 0:  # random descriptors rarely pass the ratio test
        return " no exact matches to compare (%d) |" % fast
    return " %d of %d (%.3f %%; %d matches) |" % (same, total, 100.0 * same / total, fast)


def run_match(binary, database, threads, extra=()):
    fresh = database + ".run"
    shutil.copy(database, fresh)
    seconds, out = timed([binary, "match", "--database_path", fresh, "--verify", "0",
                          "--num_threads", str(threads), *extra])
    return seconds, float(re.search(r"([0-9.]+) pairs/s", out).group(1)), fresh


RESULTS = []  # what --output_path records: one dict per printed row


def record(row, **fields):
    print(row)
    sys.stdout.flush()
    RESULTS.append(fields)


def real_rows(args, tmp, products):
    """The real database raw and boosted: rates of each product, and each reduced product's agreement."""
    raw = os.path.join(tmp, "real.db")
    shutil.copy(args.real_database_path, raw)
    boosted = os.path.join(tmp, "real-boosted.db")
    shutil.copy(raw, boosted)
    timed([args.colmap_boost, "boost", "--database_path", boosted, "--model", args.model,
           "--num_threads", str(args.num_threads)])
    db = sqlite3.connect(raw)
    images, keypoints = db.execute("SELECT COUNT(*), AVG(rows) FROM descriptors").fetchone()
    db.close()
    for label, path in (("COLMAP SIFT", raw), (args.model, boosted)):
        for product in products:
            extra = [] if product == "exact" else ["--float_product", product]
            seconds, rate, out_db = run_match(args.colmap_boost, path, args.num_threads, extra)
            row = "| %d images, %.0f keypoints | colmap_boost match (%s%s) | %.2f | %.1f |" % (
                images, keypoints, label, ", %s product" % product if extra else "", seconds, rate)
            if args.baseline_path:
                row += " |"
            if product == "exact":
                shutil.copy(out_db, path + ".exact")
                row += " |"
            else:
                row += agreement_cell(path + ".exact", out_db)
            record(row, database="real", descriptors=label, images=images, keypoints=keypoints,
                   product=product, pairs_per_s=rate, threads=args.num_threads)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--num_images", type=int, default=10)
    add_renamed(p, "--max_num_features", "--num_features", dest="num_features", default="2000,8000")
    p.add_argument("--num_threads", type=int, default=2)
    add_renamed(p, "--colmap_path", "--colmap", dest="colmap", default=shutil.which("colmap") or "colmap")
    add_renamed(p, "--colmap_boost_path", "--colmap_boost", dest="colmap_boost", default=shutil.which("colmap_boost") or "colmap_boost")
    p.add_argument("--baseline_path", help="another build's colmap_boost, run alternately")
    p.add_argument("--rounds", type=int, default=1, help="alternating rounds (median rate kept)")
    p.add_argument("--float_product", default="exact", help="exact, bf16 and/or int8, comma-separated")
    p.add_argument("--kinds", default="sift,boosted,boosted256,binary",
                   help="databases to time: sift (COLMAP SIFT as floats), boosted (128 floats, as "
                        "SIFT+Boost-F), boosted256 (256 floats, as SuperPoint+Boost-F), binary")
    p.add_argument("--skip_colmap", action="store_true", help="do not time colmap exhaustive_matcher")
    p.add_argument("--fma_peak_path", help="benchmarks/fma_peak of this build, run first")
    p.add_argument("--real_database_path",
                   help="a COLMAP database of real photos (SIFT): also time it raw and boosted "
                        "(--model), and count how many exact matches each reduced product keeps")
    p.add_argument("--model", default="SIFT+Boost-F", help="the booster for --real_database_path")
    p.add_argument("--output_path", help="also write the rows as JSON (for benchmarks/scale_projection.py)")
    args = p.parse_args()
    rng = random.Random(7)
    pairs = args.num_images * (args.num_images - 1) // 2
    peak = None
    if args.fma_peak_path:
        peak = subprocess.run([args.fma_peak_path], check=True, capture_output=True,
                              text=True).stdout.splitlines()[0]
        print(peak)
    products = args.float_product.split(",")
    print("| features | matcher | wall s (whole command) | pairs/s (matching) |"
          + (" / baseline |" if args.baseline_path else "") + " same matches as exact |")
    print("|---|---|---|---|" + ("---|" if args.baseline_path else "") + "---|")
    labels = {"sift": "SIFT floats, L2", "boosted": "128 floats, L2", "boosted256": "256 floats, L2",
              "binary": "256 bits, Hamming"}
    with tempfile.TemporaryDirectory() as tmp:
        if args.real_database_path:
            real_rows(args, tmp, products)
        for n in [int(x) for x in args.num_features.split(",") if x]:
            base = os.path.join(tmp, "sift%d.db" % n)
            make_database(args.colmap, base, args.num_images, n, rng)
            databases = {"sift": base}
            if not args.skip_colmap:
                shutil.copy(base, base + ".colmap")
                seconds, _ = timed([args.colmap, "exhaustive_matcher", "--database_path", base + ".colmap",
                                    "--SiftMatching.use_gpu", "0",
                                    "--SiftMatching.num_threads", str(args.num_threads)])
                record("| %d | colmap exhaustive_matcher (SIFT, CPU) | %.2f | %.1f |" % (n, seconds, pairs / seconds),
                       database="synthetic", descriptors="colmap", features=n, product="exact",
                       pairs_per_s=pairs / seconds, threads=args.num_threads)
            kinds = args.kinds.split(",")
            if "binary" in kinds:
                databases["binary"] = base + ".binary"
                shutil.copy(base, databases["binary"])
                make_binary_database(databases["binary"], rng)
            for kind, (width, model) in BOOSTED.items():
                if kind in kinds:
                    databases[kind] = base + "." + kind
                    shutil.copy(base, databases[kind])
                    make_boosted_float_database(databases[kind], rng, width, model)
            for kind in kinds:
                for product in (products if kind != "binary" else ["exact"]):
                    extra = [] if product == "exact" else ["--float_product", product]
                    runs, ratios, exact_db = [], [], None
                    for _ in range(args.rounds):
                        if args.baseline_path:
                            _, old_rate, _ = run_match(args.baseline_path, databases[kind], args.num_threads)
                        seconds, rate, out_db = run_match(args.colmap_boost, databases[kind],
                                                          args.num_threads, extra)
                        runs.append((rate, seconds))
                        if args.baseline_path:
                            ratios.append(rate / old_rate)
                    rate, seconds = sorted(runs)[len(runs) // 2]
                    label = "colmap_boost match (%s%s)" % (labels[kind], ", %s product" % product if extra else "")
                    row = "| %d | %s | %.2f | %.1f |" % (n, label, seconds, rate)
                    if args.baseline_path:
                        row += " %.2f |" % sorted(ratios)[len(ratios) // 2]
                    if product == "exact":
                        shutil.copy(out_db, databases[kind] + ".exact")
                        row += " |"
                    elif not os.path.exists(databases[kind] + ".exact"):
                        row += " (not measured: list exact first) |"
                    else:
                        row += agreement_cell(databases[kind] + ".exact", out_db)
                    record(row, database="synthetic", descriptors=kind, features=n, product=product,
                           pairs_per_s=rate, threads=args.num_threads,
                           baseline_ratio=sorted(ratios)[len(ratios) // 2] if ratios else None)
    if args.output_path:
        with open(args.output_path + ".tmp", "w", encoding="utf-8") as f:
            json.dump({"command": " ".join(sys.argv), "fma_peak": peak, "rows": RESULTS}, f, indent=1)
        os.replace(args.output_path + ".tmp", args.output_path)


if __name__ == "__main__":
    main()

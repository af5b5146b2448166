#!/usr/bin/env python3
"""COLMAP 4's incremental `mapper` beside its `global_mapper` on one boosted, matched and verified
database per image set (colmap_boost pipeline with SIFT+Boost-F). Stdlib only.

    benchmarks/colmap_mappers.py --colmap_path ../shared/colmap-4.1.1/bin/colmap \
        --image_path ../shared/data/multiview-gt/entry-P10/images
"""
import argparse
import os
import re
import shutil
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

ENV = dict(os.environ, QT_QPA_PLATFORM="offscreen")


def run(args, log):
    with open(log, "a") as out:
        subprocess.run(args, check=True, stdout=out, stderr=subprocess.STDOUT, env=ENV)


def analyse(colmap, model):
    text = subprocess.run([colmap, "model_analyzer", "--path", model], capture_output=True,
                          text=True, env=ENV).stderr
    found = {key: re.search(pattern + r":\s*([0-9.]+)", text)
             for key, pattern in (("reg", "Registered images"), ("points", "Points"),
                                  ("reproj", "Mean reprojection error"))}
    return {key: float(m.group(1)) if m else 0.0 for key, m in found.items()}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_renamed(p, "--colmap_path", "--colmap", dest="colmap", required=True, help="a COLMAP 4 binary")
    p.add_argument("--image_path", action="append", required=True, help="an image folder")
    add_renamed(p, "--colmap_boost_path", "--colmap_boost", dest="colmap_boost", default="build/apps/colmap_boost/colmap_boost")
    p.add_argument("--num_threads", type=int, default=2)
    p.add_argument("--extractor_args", default="--SiftExtraction.max_image_size 1600 "
                   "--SiftExtraction.max_num_features 2048")
    a = p.parse_args()
    threads = str(a.num_threads)
    print("| images | set | mapper | registered | points | reproj. error | seconds |")
    print("|---|---|---|---|---|---|---|")
    for images in a.image_path:
        work = tempfile.mkdtemp(prefix="colmap_mappers_")
        log = os.path.join(work, "log.txt")
        w = os.path.join(work, "ws")
        run([a.colmap_boost, "pipeline", "--image_path", images, "--workspace_path", w,
             "--model", "SIFT+Boost-F", "--num_threads", threads, "--colmap_path", a.colmap,
             "--feature_extractor_args", a.extractor_args], log)
        for mapper in ("incremental", "global"):
            db = os.path.join(work, mapper + ".db")
            out = os.path.join(work, mapper)
            shutil.copy(os.path.join(w, "database.db"), db)
            os.makedirs(out)
            start = time.monotonic()
            if mapper == "incremental":
                run([a.colmap, "mapper", "--database_path", db, "--image_path", images,
                     "--output_path", out, "--Mapper.num_threads", threads,
                     "--Mapper.min_model_size", "3"], log)
            else:  # the sets' images carry no focal length: estimate it first, as pipeline does
                run([a.colmap, "view_graph_calibrator", "--database_path", db], log)
                run([a.colmap, "global_mapper", "--database_path", db, "--image_path", images,
                     "--output_path", out, "--GlobalMapper.num_threads", threads], log)
            seconds = time.monotonic() - start
            s = analyse(a.colmap, os.path.join(out, "0"))
            print("| %d | %s | %s | %d | %d | %.3f | %.1f |" % (
                len(os.listdir(images)), images, mapper, s["reg"], s["points"], s["reproj"],
                seconds))
            sys.stdout.flush()
        shutil.rmtree(work)


if __name__ == "__main__":
    main()

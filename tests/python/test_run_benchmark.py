"""eth_sfm_scripts/run_benchmark.py on examples/scene with the real colmap_boost and COLMAP.

One seed's run is repeated exactly by a second call; several seeds give mean ± standard
deviation cells computed from each seed's stats.json; --max_ratio runs every method at each ratio
and --plot_path draws them; bad seed and ratio lists are refused before anything runs.

Run by CTest (Python.RunBenchmark), which sets FEATUREBOOSTER_COLMAP_BOOST.
"""

import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "eth_sfm_scripts" / "run_benchmark.py"
SCENE = ROOT / "examples" / "scene"


def benchmark(dataset, workspace, *args):
    command = [sys.executable, str(SCRIPT), "--dataset_path", str(dataset), "--workspace_path",
               str(workspace), "--colmap_boost_path", os.environ["FEATUREBOOSTER_COLMAP_BOOST"],
               "--method", "sift", "--num_threads", "1", *map(str, args)]
    return subprocess.run(command, capture_output=True, text=True)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    if shutil.which("colmap") is None:
        pytest.skip("colmap is not installed")
    root = tmp_path_factory.mktemp("scene")
    (root / "images").symlink_to(SCENE)
    return root


def table_rows(text):
    return [[c.strip() for c in line.strip("|").split("|")]
            for line in text.splitlines() if line.startswith("| ")]


def stats(workspace, seed):
    with open(workspace / ("00-sift-seed%d" % seed) / "stats.json") as f:
        return json.load(f)


def test_a_seed_repeats_and_several_give_mean_and_spread(dataset, tmp_path):
    first, again = tmp_path / "first", tmp_path / "again"
    r = benchmark(dataset, first, "--random_seeds", "0,1")
    assert r.returncode == 0, r.stderr
    assert "--random_seed 0" in r.stderr and "--random_seed 1" in r.stderr
    assert "Mean ± standard deviation over seeds 0, 1." in r.stdout
    assert benchmark(dataset, again, "--random_seeds", "0").returncode == 0
    assert stats(again, 0) == stats(first, 0)

    runs = [stats(first, 0), stats(first, 1)]
    points = [s["num_sparse_points"] for s in runs]
    mean = sum(points) / 2
    sd = math.sqrt(sum((p - mean) ** 2 for p in points))
    row = next(line for line in r.stdout.splitlines() if line.startswith("| sift"))
    assert "%.1f ± %.1f" % (mean, sd) in row
    assert row.split("|")[2].strip() == "5.0 ± 0.0"  # images


@pytest.mark.parametrize("option,value", [("--random_seeds", v) for v in ("0,0", "-1", "a,b")] +
                         [("--max_ratio", v) for v in ("0", "-1", "nan", "x", "0.8,0.8")])
def test_bad_seed_and_ratio_lists_are_refused_before_any_run(dataset, tmp_path, option, value):
    r = benchmark(dataset, tmp_path / "w", option, value)
    assert r.returncode == 2
    assert option in r.stderr
    assert not (tmp_path / "w").exists()


def test_every_method_at_each_ratio_with_a_plot(dataset, tmp_path):
    workspace, plot = tmp_path / "w", tmp_path / "ratios.svg"
    r = benchmark(dataset, workspace, "--random_seeds", "0", "--max_ratio", "0.7,0.8",
                  "--plot_path", plot)
    assert r.returncode == 0, r.stderr
    assert "--max_ratio 0.7" in r.stderr and "--max_ratio 0.8" in r.stderr
    runs = {}
    for ratio in ("0.7", "0.8"):
        with open(workspace / ("ratio" + ratio) / "00-sift-seed0" / "stats.json") as f:
            runs[ratio] = json.load(f)
        assert runs[ratio]["max_ratio"] == pytest.approx(float(ratio))
        row = next(cells for cells in table_rows(r.stdout) if cells[:2] == ["sift", ratio])
        assert row[4] == str(runs[ratio]["num_sparse_points"])  # method, ratio, images, registered
    assert runs["0.7"]["num_inlier_matches"] < runs["0.8"]["num_inlier_matches"]

    # One line, fewer points (lower, a larger y) at the stricter ratio.
    svg = plot.read_text()
    assert svg.count("<polyline") == 1 and "ratio test" in svg
    points = re.search(r'<polyline points="([^"]+)"', svg).group(1).split()
    (x1, y1), (x2, y2) = [tuple(map(float, p.split(","))) for p in points]
    assert x1 < x2
    assert (y1 > y2) == (runs["0.7"]["num_sparse_points"] < runs["0.8"]["num_sparse_points"])

    again = benchmark(dataset, workspace, "--random_seeds", "0", "--max_ratio", "0.8,0.7")
    assert again.returncode == 0 and again.stderr.count("reusing") == 2


def test_a_plot_needs_two_ratios(dataset, tmp_path):
    r = benchmark(dataset, tmp_path / "w", "--max_ratio", "0.8", "--plot_path", tmp_path / "p.svg")
    assert r.returncode == 2 and "two or more" in r.stderr
    assert not (tmp_path / "w").exists() and not (tmp_path / "p.svg").exists()

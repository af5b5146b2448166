"""eth_sfm_scripts/compare_scenes.py on workspaces laid out as run_benchmark.py writes them.

The stats are written here (the aggregation is what is tested; run_benchmark.py's own test
runs COLMAP): failed models are counted and left out of the points, seeds are averaged before
scenes, points and matches are geometric means of ratios, the centre error a median; the plot
places each method by its points and its matching figures, and bad plot input writes nothing.

Run by CTest (Python.CompareScenes).
"""

import json
import math
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "eth_sfm_scripts" / "compare_scenes.py"


def write_run(workspace, folder, points, matches, rmse=None, registered=10, ratio=0.85):
    run = workspace / folder if ratio is None else workspace / ("ratio%g" % ratio) / folder
    run.mkdir(parents=True)
    stats = {"num_images": 10, "num_reg_images": registered, "num_sparse_points": points,
             "num_inlier_matches": matches, "max_ratio": ratio}
    (run / "stats.json").write_text(json.dumps(stats))
    if rmse is not None:
        (run / "eval_sfm.json").write_text(json.dumps({"centre_rmse": rmse}))


def compare(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True,
                          text=True)


def rows(text):
    return {cells[0]: cells for cells in
            ([c.strip() for c in line.strip("|").split("|")] for line in text.splitlines()[2:])}


def test_failed_models_are_counted_and_left_out_of_the_points(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    write_run(a, "00-sift-seed0", 1000, 5000, 0.01)
    write_run(a, "00-sift-seed1", 1200, 5000, 0.03)         # scene a's sift: 1100 points
    write_run(a, "01-boost-seed0", 1210, 6000, 0.02)         # +10 %
    write_run(a, "01-boost-seed1", 1210, 6000, 0.02)
    write_run(b, "00-sift-seed0", 2000, 8000, 0.02)
    write_run(b, "01-boost-seed0", 2500, 8000, 0.02)         # +25 %
    write_run(c, "00-sift-seed0", 500, 4000, 2.0)            # sift's model is wrong
    write_run(c, "01-boost-seed0", 3000, 4000, 0.04)
    write_run(c, "02-short-seed0", 3000, 2000, 0.01, registered=9)
    out = tmp_path / "table.md"
    r = compare(a, b, c, "--output_path", out)
    assert r.returncode == 0, r.stderr
    assert out.read_text() == r.stdout
    table = rows(r.stdout)
    assert table["sift"][2:] == ["3", "1", "+0.0 % (2)", "+0.0 %", "0.0200"]
    points = math.sqrt(1.1 * 1.25) - 1
    matches = (1.2 * 1.0 * 1.0) ** (1 / 3) - 1
    assert table["boost"][2:] == ["3", "0", "%+.1f %% (2)" % (100 * points),
                                  "%+.1f %%" % (100 * matches), "0.0200"]
    assert table["short"][1:] == ["0.85", "1", "1", "- (0)", "-50.0 %", "0.0100"]


def test_a_looser_threshold_takes_the_model_back(tmp_path):
    write_run(tmp_path / "a", "00-sift-seed0", 500, 4000, 2.0)
    write_run(tmp_path / "a", "01-boost-seed0", 600, 4000, 0.04)
    table = rows(compare(tmp_path / "a", "--failed_rmse", "3").stdout)
    assert table["sift"][3] == "0" and table["boost"][4] == "+20.0 % (1)"


def test_each_ratio_is_its_own_row_and_bad_input_is_refused(tmp_path):
    for ratio, points in ((0.8, 100), (0.9, 120)):
        write_run(tmp_path / "a", "00-sift-seed0", points, 10, ratio=ratio)
        write_run(tmp_path / "a", "01-boost-seed0", points * 2, 10, ratio=ratio)
    r = compare(tmp_path / "a", "--baseline", "sift")
    assert r.returncode == 0, r.stderr
    ratios = [line.split("|")[2].strip() for line in r.stdout.splitlines()[2:]]
    assert sorted(ratios) == ["0.8", "0.8", "0.9", "0.9"]
    assert "+100.0 % (1)" in r.stdout and "-" in r.stdout.splitlines()[2].split("|")[7]
    (tmp_path / "empty").mkdir()
    r = compare(tmp_path / "a", tmp_path / "empty")
    assert r.returncode == 2 and "holds no run of run_benchmark.py" in r.stderr
    r = compare(tmp_path / "a", "--baseline", "rootsift")
    assert r.returncode == 2 and "no scene has a run of the baseline method 'rootsift'" in r.stderr
    r = compare(tmp_path / "a", "--failed_rmse", "0", "--output_path", tmp_path / "t.md")
    assert r.returncode == 2 and "--failed_rmse must be above 0" in r.stderr
    assert not (tmp_path / "t.md").exists()


def test_runs_without_seeds_at_each_methods_own_ratio_compare(tmp_path):
    # run_benchmark.py without --random_seeds or --max_ratio: WS/NN-METHOD, and stats.json
    # holds each method's own ratio (0.8 for sift, 0.85 for the booster)
    write_run(tmp_path / "a", "00-sift", 100, 10, ratio=None)
    write_run(tmp_path / "a", "01-SIFT+Boost-F", 150, 10, ratio=None)
    (tmp_path / "a" / "00-sift" / "stats.json").write_text(json.dumps(
        {"num_images": 10, "num_reg_images": 10, "num_sparse_points": 100,
         "num_inlier_matches": 10, "max_ratio": 0.8}))
    r = compare(tmp_path / "a")
    assert r.returncode == 0, r.stderr
    assert rows(r.stdout)["SIFT+Boost-F"][1:5] == ["own", "1", "0", "+50.0 % (1)"]


def dots(svg):
    """{name: (cx, cy)} of the plot's dots, the name being the text that follows each."""
    found = re.findall(r'<circle cx="([0-9.]+)" cy="([0-9.]+)"[^>]*/>\s*<text[^>]*>([^<]*)</text>',
                       svg)
    return {name: (float(x), float(y)) for x, y, name in found}


def test_the_plot_sets_points_against_matching(tmp_path):
    write_run(tmp_path / "a", "00-sift-seed0", 1000, 10)
    write_run(tmp_path / "a", "01-precise-seed0", 900, 10)     # -10 % points
    write_run(tmp_path / "a", "02-many.pth-seed0", 1200, 10)   # +20 %
    write_run(tmp_path / "a", "03-unmatched-seed0", 1100, 10)  # not in the JSON: no dot
    multiview = tmp_path / "entry.json"
    multiview.write_text(json.dumps({"methods": {
        "sift": {"mma3": 0.40, "num_correct": 500, "num_matches": 1250},
        "precise": {"mma3": 0.46, "num_correct": 480, "num_matches": 1043},
        "weights/many.pth": {"mma3": 0.38, "num_correct": 530, "num_matches": 1394}}}))
    svg = tmp_path / "trade.svg"
    r = compare(tmp_path / "a", "--matching_json", multiview, "--plot_path", svg,
                "--label", "many.pth=authors' <many>")
    assert r.returncode == 0, r.stderr
    text = svg.read_text()
    assert "correct matches per pair" in text and text.count("<circle") == 6
    left = dots(text.split("correct matches per pair")[0])
    assert set(left) == {"sift", "precise", "authors' &lt;many&gt;"}
    # more points higher up, more MMA@3 further right
    assert left["authors' &lt;many&gt;"][1] < left["sift"][1] < left["precise"][1]
    assert left["authors' &lt;many&gt;"][0] < left["sift"][0] < left["precise"][0]
    # eval_hpatches' reports have MMA at each threshold and no correct count: one panel
    hpatches = tmp_path / "seq.json"
    hpatches.write_text(json.dumps({"thresholds": [1, 2, 3], "methods": {
        "sift": {"mma": {"all": [0.5, 0.7, 0.76]}, "num_matches": 240},
        "precise": {"mma": {"all": [0.6, 0.75, 0.80]}, "num_matches": 220}}}))
    r = compare(tmp_path / "a", "--matching_json", hpatches, "--plot_path", svg)
    assert r.returncode == 0, r.stderr
    text = svg.read_text()
    assert "correct matches per pair" not in text and set(dots(text)) == {"sift", "precise"}


def test_bad_plot_input_is_refused_and_nothing_is_written(tmp_path):
    write_run(tmp_path / "a", "00-sift-seed0", 1000, 10)
    svg = tmp_path / "trade.svg"
    r = compare(tmp_path / "a", "--plot_path", svg)
    assert r.returncode == 2 and "--plot_path and --matching_json go together" in r.stderr
    broken = tmp_path / "broken.json"
    broken.write_text('{"methods": {"sift": {"mma3": 0.4}}}')
    r = compare(tmp_path / "a", "--matching_json", broken, "--plot_path", svg)
    assert r.returncode == 2 and "is not what eval_hpatches or eval_multiview writes" in r.stderr
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"methods": {"orb": {"mma3": 0.3, "num_correct": 100}}}))
    r = compare(tmp_path / "a", "--matching_json", other, "--plot_path", svg)
    assert r.returncode == 2 and "no method with points (against sift)" in r.stderr
    r = compare(tmp_path / "a", "--matching_json", other, "--plot_path", svg, "--label", "orb")
    assert r.returncode == 2 and "--label takes METHOD=NAME, not 'orb'" in r.stderr
    assert not svg.exists() and list(tmp_path.glob(".plot-*")) == []

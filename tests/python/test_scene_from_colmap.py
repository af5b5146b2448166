"""scripts/scene_from_colmap.py on a real COLMAP reconstruction of examples/scene.

The cameras it writes must be the model's: eval_sfm of the model against them finds no error,
and eval_multiview, which labels real pairs with them, finds SIFT's matches correct (cameras in
the wrong convention would make nearly every match wrong). Bad inputs are refused and leave
nothing behind.

Run by CTest (Python.SceneFromColmap), which sets FEATUREBOOSTER_COLMAP_BOOST.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "scene_from_colmap.py"
SCENE = ROOT / "examples" / "scene"


def run(*args):
    return subprocess.run([str(a) for a in args], capture_output=True, text=True)


def convert(*args):
    return run(sys.executable, SCRIPT, *args)


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    colmap = shutil.which("colmap")
    if colmap is None:
        pytest.skip("colmap is not installed")
    work = tmp_path_factory.mktemp("recon")
    db, sparse = work / "database.db", work / "sparse"
    sparse.mkdir()
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    for step in (["feature_extractor", "--database_path", db, "--image_path", SCENE,
                  "--ImageReader.camera_model", "PINHOLE", "--ImageReader.single_camera", "1",
                  "--SiftExtraction.use_gpu", "0", "--SiftExtraction.num_threads", "2"],
                 ["exhaustive_matcher", "--database_path", db, "--SiftMatching.use_gpu", "0",
                  "--SiftMatching.num_threads", "2"],
                 ["mapper", "--database_path", db, "--image_path", SCENE, "--output_path", sparse,
                  "--Mapper.num_threads", "2"]):
        result = subprocess.run([colmap, *map(str, step)], capture_output=True, text=True, env=env)
        assert result.returncode == 0, result.stdout + result.stderr
    return sparse / "0"


def test_cameras_are_the_models_and_label_real_pairs(model, tmp_path):
    colmap_boost = os.environ.get("FEATUREBOOSTER_COLMAP_BOOST")
    if not colmap_boost:
        pytest.skip("FEATUREBOOSTER_COLMAP_BOOST is not set (CTest sets it)")
    scene = tmp_path / "scene"
    result = convert("--model_path", model, "--image_path", SCENE, "--output_path", scene)
    assert result.returncode == 0, result.stderr
    names = sorted(p.name for p in (scene / "images").iterdir())
    assert names == sorted(p.name for p in SCENE.glob("*.png"))
    assert sorted(p.name for p in (scene / "gt").iterdir()) == [n + ".camera" for n in names]

    accuracy = tmp_path / "sfm.json"
    result = run(colmap_boost, "eval_sfm", "--model_path", model, "--gt_path", scene / "gt",
                 "--output_path", accuracy)
    assert result.returncode == 0, result.stdout + result.stderr
    a = json.loads(accuracy.read_text())
    assert a["num_reg_images"] == len(names)
    assert a["centre_rmse"] < 1e-6 * a["alignment_scale"] + 1e-9
    assert a["rotation_max_deg"] < 1e-4

    pairs = tmp_path / "pairs.json"
    result = run(colmap_boost, "eval_multiview", "--scene_path", scene, "--method", "sift",
                 "--output_path", pairs)
    assert result.returncode == 0, result.stdout + result.stderr
    (sift,) = json.loads(pairs.read_text())["methods"].values()
    assert sift["mma3"] > 0.5


def test_exclude_leaves_an_image_out(model, tmp_path):
    scene = tmp_path / "scene"
    result = convert("--model_path", model, "--image_path", SCENE, "--output_path", scene,
                     "--exclude", "view3.png")
    assert result.returncode == 0, result.stderr
    assert "view3.png.camera" not in {p.name for p in (scene / "gt").iterdir()}
    assert len(list((scene / "gt").iterdir())) == len(list(SCENE.glob("*.png"))) - 1


def test_distortion_and_existing_outputs_are_refused(tmp_path):
    text = tmp_path / "model"
    text.mkdir()
    (text / "cameras.txt").write_text("# camera\n1 SIMPLE_RADIAL 640 480 500 320 240 0.01\n")
    (text / "images.txt").write_text(
        "1 1 0 0 0 0 0 0 1 view1.png\n\n2 1 0 0 0 1 0 0 1 view2.png\n\n")
    result = convert("--model_path", text, "--image_path", SCENE, "--output_path", tmp_path / "s")
    assert result.returncode != 0 and "SIMPLE_RADIAL" in result.stderr
    assert not (tmp_path / "s").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["model"]  # no staging folder left

    (text / "cameras.txt").write_text("1 PINHOLE 640 480 500 500 320 240\n")
    (tmp_path / "taken").mkdir()
    result = convert("--model_path", text, "--image_path", SCENE,
                     "--output_path", tmp_path / "taken")
    assert result.returncode != 0 and "exists" in result.stderr
    result = convert("--model_path", text, "--image_path", tmp_path,
                     "--output_path", tmp_path / "s")
    assert result.returncode != 0 and "no image 'view1.png'" in result.stderr

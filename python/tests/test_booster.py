"""featurebooster.Booster: equal to the C++ library and the authors' outputs, safe from
threads, clear about bad input."""

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import featurebooster as fb
from conftest import SOURCE_DIR, read_images, require_shared

GOLDEN = "golden/featurebooster_official_golden.npz"


def random_inputs(booster, n, seed=0):
    rng = np.random.default_rng(seed)
    c = booster.config
    geometry = rng.uniform(-0.7, 0.7, (n, c["keypoint_dim"])).astype(np.float32)
    descriptors = rng.standard_normal((n, c["descriptor_dim"])).astype(np.float32)
    return geometry, descriptors


def test_registry_models_load_with_their_configuration():
    for name in ("SIFT+Boost-F", "SIFT+Boost-B", "SIFT+Boost-B512", "ORB+Boost-B",
                 "ORB+Boost-B512"):
        booster = fb.Booster.load(name)
        assert booster.config["name"] == name
        assert booster.engine.startswith("fast")
    assert fb.Booster.load("ORB+Boost-B").config["match"] == {"max_distance": 50.0}
    assert fb.Booster.load("SIFT+Boost-F", backend="reference").engine == "reference"
    assert fb.cpu_isa() in ("avx512", "avx2", "generic")


@pytest.mark.parametrize("name,prefix", [("SIFT+Boost-F", "SIFT_Boost_F"),
                                         ("SIFT+Boost-B", "SIFT_Boost_B")])
def test_authors_checkpoints_give_the_authors_outputs(name, prefix):
    golden = np.load(require_shared(GOLDEN))
    checkpoint = require_shared(f"weights/featurebooster-official/{name}.pth")
    booster = fb.Booster.load(str(checkpoint), config=name)
    out = booster.boost(golden[f"{prefix}_kpts_in"], golden[f"{prefix}_desc_in"])
    assert out.dtype == np.float32 and out.shape == golden[f"{prefix}_out"].shape
    assert np.abs(out - golden[f"{prefix}_out"]).max() <= 1e-5
    if name.endswith("-B"):
        bits = booster.boost_binary(golden[f"{prefix}_kpts_in"], golden[f"{prefix}_desc_in"])
        np.testing.assert_array_equal(bits, golden["SIFT_Boost_B_bits_packed"])


@pytest.mark.parametrize("model", ["SIFT+Boost-F", "SIFT+Boost-B"])
def test_database_rows_boost_exactly_as_colmap_boost_does(model, boat_database, colmap_boost):
    original = boat_database("original.db")
    boosted = boat_database("boosted.db")
    colmap_boost("boost", "--database_path", boosted, "--model", model, "--num_threads", 1)
    booster = fb.Booster.load(model)
    want = read_images(boosted)
    for name, (width, height, keypoints, descriptors) in read_images(original).items():
        got = booster.boost_keypoints(keypoints, descriptors, (width, height))
        expected = want[name][3]
        if not booster.config["binary"]:
            expected = expected.view(np.float32)
        assert got.dtype == expected.dtype
        np.testing.assert_array_equal(got, expected)


def test_opencv_keypoints_boost_exactly_as_boost_image_does(tmp_path, colmap_boost):
    cv2 = pytest.importorskip("cv2")
    image_path = SOURCE_DIR / "examples" / "scene" / "view1.png"
    colmap_boost("boost_image", "--image_path", image_path, "--model", "ORB+Boost-B",
                 "--output_path", tmp_path)
    image = cv2.imread(str(image_path), cv2.IMREAD_GRAYSCALE)
    keypoints, descriptors = cv2.ORB_create(2048, 1.2, 8).detectAndCompute(image, None)
    booster = fb.Booster.load("ORB+Boost-B")
    bits = booster.boost_keypoints(keypoints, descriptors, (image.shape[1], image.shape[0]))
    written = np.fromfile(tmp_path / "descriptors" / "view1.png.bin", np.int32, 2)
    columns = np.fromfile(tmp_path / "descriptors" / "view1.png.bin", np.float32, offset=8)
    columns = columns.reshape(written[0], written[1]).astype(np.uint8)
    assert bits.shape == (len(keypoints), 32)
    np.testing.assert_array_equal(np.unpackbits(bits, axis=1, bitorder="little"), columns)


def test_orb_boost_b512_keeps_orbs_own_bytes_after_its_networks():
    cv2 = pytest.importorskip("cv2")
    image = cv2.imread(str(SOURCE_DIR / "examples" / "scene" / "view1.png"), cv2.IMREAD_GRAYSCALE)
    keypoints, descriptors = cv2.ORB_create(1000, 1.2, 8).detectAndCompute(image, None)
    size = (image.shape[1], image.shape[0])
    wide = fb.Booster.load("ORB+Boost-B512").boost_keypoints(keypoints, descriptors, size)
    assert wide.shape == (len(keypoints), 64) and wide.dtype == np.uint8
    np.testing.assert_array_equal(wide[:, 32:], descriptors)
    # Its network is ORB+Boost-B's configuration with its own weights: other bits than those.
    narrow = fb.Booster.load("ORB+Boost-B").boost_keypoints(keypoints, descriptors, size)
    assert (wide[:, :32] != narrow).any()


def test_no_keypoints_give_no_rows():
    for name in ("SIFT+Boost-F", "ORB+Boost-B"):
        booster = fb.Booster.load(name)
        geometry, descriptors = random_inputs(booster, 0)
        width = booster.config["output_dim"]
        assert booster.boost(geometry, descriptors).shape == (0, width)
    booster = fb.Booster.load("ORB+Boost-B")
    assert booster.boost_binary(*random_inputs(booster, 0)).shape == (0, 32)
    empty = booster.boost_keypoints([], np.zeros((0, 32), np.uint8), (640, 480))
    assert empty.shape == (0, 32) and empty.dtype == np.uint8


def test_non_contiguous_input_gives_the_contiguous_result():
    booster = fb.Booster.load("SIFT+Boost-F")
    geometry, descriptors = random_inputs(booster, 300)
    fortran = np.asfortranarray(descriptors)
    strided = np.repeat(geometry, 2, axis=0)[::2]
    np.testing.assert_array_equal(booster.boost(strided, fortran),
                                  booster.boost(geometry, descriptors))


def test_one_booster_serves_many_python_threads():
    booster = fb.Booster.load("SIFT+Boost-F", num_threads=1)
    inputs = [random_inputs(booster, 500 + 50 * k, seed=k) for k in range(8)]
    alone = [booster.boost(g, d) for g, d in inputs]
    with ThreadPoolExecutor(max_workers=4) as pool:
        together = list(pool.map(lambda gd: booster.boost(*gd), inputs * 3))
    for k, out in enumerate(together):
        np.testing.assert_array_equal(out, alone[k % len(inputs)])


def test_bad_input_raises_featurebooster_error():
    booster = fb.Booster.load("SIFT+Boost-F")
    geometry, descriptors = random_inputs(booster, 10)
    cases = {
        "dtype float32, got float64": (geometry.astype(np.float64), descriptors),
        "must have 128 columns, got 64": (geometry, descriptors[:, :64]),
        "must be 2-D": (geometry[0], descriptors),
        "must be a numpy array, got list": (geometry.tolist(), descriptors),
        "geometry has 10 rows but descriptors have 9": (geometry, descriptors[:9]),
    }
    for message, (g, d) in cases.items():
        with pytest.raises(fb.Error, match=message):
            booster.boost(g, d)
    bad = descriptors.copy()
    bad[3, 7] = np.nan
    with pytest.raises(fb.Error, match="keypoint 3 contain NaN"):
        booster.boost(geometry, bad)
    with pytest.raises(fb.Error, match="gives float descriptors"):
        booster.boost_binary(geometry, descriptors)
    with pytest.raises(fb.Error, match="cv2.KeyPoint objects"):
        booster.boost_keypoints([1, 2], np.zeros((2, 128), np.uint8), (64, 64))
    with pytest.raises(fb.Error, match="2 keypoints but 3 descriptor rows"):
        booster.boost_keypoints(np.zeros((2, 4), np.float32), np.zeros((3, 128), np.uint8),
                                (64, 64))
    with pytest.raises(fb.Error, match="unknown backend 'gpu'"):
        fb.Booster.load("SIFT+Boost-F", backend="gpu")
    with pytest.raises(fb.Error, match="no-such-model"):
        fb.Booster.load("no-such-model")


def test_type_hints_cover_the_module_and_its_signatures():
    import ast
    import inspect

    stub = ast.parse((Path(fb.__file__).parent / "__init__.pyi").read_text())
    hinted = {n.name: n for n in stub.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
    assert set(fb.__all__) <= set(hinted)
    for name in fb.__all__:
        doc = getattr(fb, name).__doc__
        assert doc and len(doc) > 20, f"{name} has no docstring"
        if isinstance(hinted[name], ast.FunctionDef):
            params = [a.arg for a in hinted[name].args.args]
            # pybind11 writes the signature as the docstring's first line: name(a: T, b: T = ...)
            assert doc.startswith(f"{name}("), doc
            for p in params:
                assert f"{p}:" in doc.split("\n")[0], (name, p)
    methods = {n.name for n in hinted["Booster"].body if isinstance(n, ast.FunctionDef)}
    assert methods == {"load", "config", "engine", "boost", "boost_binary", "boost_keypoints"}
    assert inspect.isclass(fb.Error) and issubclass(fb.Error, RuntimeError)

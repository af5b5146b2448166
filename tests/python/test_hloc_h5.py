"""colmap_boost export --format hloc, read the way hloc reads its own files.

hloc's triangulation.py and localize_sfm.py take an image's keypoints as
file[name]["keypoints"] (nested groups for names with '/') and add 0.5 for COLMAP, and find a
pair's matches under "NAME0/NAME1" ('/' inside a name becoming '-'), either way round, turning
matches0 into (index in image 0, index in image 1) rows. This test does the same with h5py and
compares with the database read through sqlite3.

Run by CTest (Python.HlocFiles), which sets FEATUREBOOSTER_COLMAP_BOOST to the built binary.
"""

import os
import sqlite3
import subprocess
from pathlib import Path

import pytest

np = pytest.importorskip("numpy")
h5py = pytest.importorskip("h5py")

SCHEMAS = Path(__file__).resolve().parent.parent / "colmap_schemas.sql"
MAX_IMAGE_ID = 2147483647  # COLMAP's pair_id = MAX_IMAGE_ID * smaller id + larger id
# Names with '/' (nested groups, '-' in pair names) and '_' (hloc's older pair separator); the
# last image has no keypoints.
IMAGES = [("view1.png", 30), ("sub/view2.png", 25), ("sub/deeper/view_3.png", 40), ("empty.png", 0)]
WIDTH, HEIGHT = 640, 480


def colmap_boost():
    path = os.environ.get("FEATUREBOOSTER_COLMAP_BOOST")
    if not path:
        pytest.skip("FEATUREBOOSTER_COLMAP_BOOST is not set (CTest sets it)")
    return path


def version(text):
    return tuple(int(p) for p in text.split("."))


def schema_statements(release="3.8"):
    """The CREATE statements of one COLMAP release from tests/colmap_schemas.sql."""
    wanted, keep = version(release), False
    for line in SCHEMAS.read_text().splitlines():
        if line.startswith("-- versions "):
            since, until = line.split()[2:4]
            keep = (since == "-" or version(since) <= wanted) and (
                until == "-" or wanted < version(until))
        elif keep and line.startswith("CREATE"):
            yield line


def affine_keypoints(rng, n):
    """COLMAP's 6-column keypoints: x, y and the affine shape of a scale and an orientation."""
    xy = rng.uniform([0, 0], [WIDTH, HEIGHT], size=(n, 2))
    scale, angle = rng.uniform(1, 8, n), rng.uniform(-np.pi, np.pi, n)
    c, s = scale * np.cos(angle), scale * np.sin(angle)
    return np.column_stack([xy, c, -s, s, c]).astype(np.float32), scale, angle


def one_to_one_matches(rng, n0, n1, count):
    return np.column_stack([rng.choice(n0, count, replace=False),
                            rng.choice(n1, count, replace=False)]).astype(np.uint32)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A small COLMAP 3.8 database with keypoints, SIFT descriptors and matches."""
    root = tmp_path_factory.mktemp("hloc")
    db_path = root / "database.db"
    rng = np.random.default_rng(5)
    truth = {"keypoints": {}, "descriptors": {}, "scale": {}, "angle": {}, "pairs": {}}
    with sqlite3.connect(db_path) as db:
        for statement in schema_statements():
            db.execute(statement)
        db.execute("INSERT INTO cameras VALUES (1, 1, ?, ?, NULL, 0)", (WIDTH, HEIGHT))
        for image_id, (name, n) in enumerate(IMAGES, start=1):
            db.execute("INSERT INTO images (image_id, name, camera_id) VALUES (?, ?, 1)",
                       (image_id, name))
            k, scale, angle = affine_keypoints(rng, n)
            d = rng.integers(0, 256, size=(n, 128), dtype=np.uint8)
            db.execute("INSERT INTO keypoints VALUES (?, ?, 6, ?)", (image_id, n, k.tobytes()))
            db.execute("INSERT INTO descriptors VALUES (?, ?, 128, ?)", (image_id, n, d.tobytes()))
            truth["keypoints"][name], truth["descriptors"][name] = k, d
            truth["scale"][name], truth["angle"][name] = scale, angle
        for id0, id1, count in [(1, 2, 12), (1, 3, 9), (2, 3, 20)]:
            m = one_to_one_matches(rng, IMAGES[id0 - 1][1], IMAGES[id1 - 1][1], count)
            db.execute("INSERT INTO matches VALUES (?, ?, 2, ?)",
                       (MAX_IMAGE_ID * id0 + id1, count, m.tobytes()))
            truth["pairs"][(IMAGES[id0 - 1][0], IMAGES[id1 - 1][0])] = m
    features, matches = root / "features.h5", root / "matches.h5"
    run = subprocess.run([colmap_boost(), "export", "--format", "hloc", "--database_path",
                          str(db_path), "--output_path", str(features), "--matches_path",
                          str(matches)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    return {"root": root, "db": db_path, "features": features, "matches": matches, **truth}


# hloc's conventions, written out for this test.
def pair_name(name0, name1, separator="/"):
    return separator.join(n.replace("/", "-") for n in (name0, name1))


def lookup_pair(hfile, name0, name1):
    """(group name, reversed), trying both orders as hloc's find_pair does."""
    for separator in ("/", "_"):
        for a, b, reverse in ((name0, name1, False), (name1, name0, True)):
            if pair_name(a, b, separator) in hfile:
                return pair_name(a, b, separator), reverse
    raise KeyError(f"no pair {name0} {name1}")


def read_matches(path, name0, name1):
    with h5py.File(path, "r") as f:
        key, reverse = lookup_pair(f, name0, name1)
        m0, s0 = f[key]["matches0"][()], f[key]["matching_scores0"][()]
    i = np.flatnonzero(m0 != -1)
    rows = np.column_stack([i, m0[i]])
    return (rows[:, ::-1] if reverse else rows), s0[i]


def image_names(path):
    """Every group holding a dataset, by its full name: hloc's list_h5_names."""
    names = set()
    with h5py.File(path, "r") as f:
        f.visititems(lambda _, obj: names.add(obj.parent.name.strip("/"))
                     if isinstance(obj, h5py.Dataset) else None)
    return names


def test_every_image_has_a_group_with_hlocs_datasets(scene):
    assert image_names(scene["features"]) == {name for name, _ in IMAGES}
    with h5py.File(scene["features"], "r") as f:
        for name, n in IMAGES:
            group = f[name]
            assert group["keypoints"].dtype == np.float32 and group["keypoints"].shape == (n, 2)
            assert group["descriptors"].dtype == np.uint8
            assert group["descriptors"].shape == (128, n)  # hloc stores D x N
            assert group["image_size"].dtype == np.int64
            assert tuple(group["image_size"][()]) == (WIDTH, HEIGHT)
            assert group["scales"].shape == (n,) and group["oris"].shape == (n,)


def test_keypoints_are_in_hlocs_origin_and_plus_half_gives_colmaps(scene):
    with h5py.File(scene["features"], "r") as f:
        for name, _ in IMAGES:
            colmap = scene["keypoints"][name]
            hloc = f[name]["keypoints"][()]
            np.testing.assert_array_equal(hloc, colmap[:, :2] - np.float32(0.5))
            np.testing.assert_allclose(hloc + 0.5, colmap[:, :2], atol=1e-4)  # triangulation.py
            np.testing.assert_allclose(f[name]["scales"][()], scene["scale"][name], rtol=1e-5)
            np.testing.assert_allclose(f[name]["oris"][()], np.rad2deg(scene["angle"][name]),
                                       atol=1e-3)


def test_descriptors_are_the_databases_transposed(scene):
    with sqlite3.connect(scene["db"]) as db:
        rows = db.execute("SELECT i.name, d.rows, d.data FROM descriptors d "
                          "JOIN images i USING (image_id)").fetchall()
    with h5py.File(scene["features"], "r") as f:
        for name, n, data in rows:
            d = np.frombuffer(data, dtype=np.uint8).reshape(n, 128)
            np.testing.assert_array_equal(f[name]["descriptors"][()].T, d)


def test_matches_are_found_by_hlocs_pair_names_in_either_order(scene):
    with h5py.File(scene["matches"], "r") as f:
        for key in ("view1.png/sub-view2.png", "sub-view2.png/sub-deeper-view_3.png"):
            assert f[key]["matches0"].dtype == np.int32
            assert f[key]["matching_scores0"].dtype == np.float32
    for (name0, name1), want in scene["pairs"].items():
        for a, b, flip in ((name0, name1, False), (name1, name0, True)):
            got, scores = read_matches(scene["matches"], a, b)
            expected = want[:, ::-1] if flip else want
            assert sorted(map(tuple, got)) == sorted(map(tuple, expected.astype(np.int64)))
            assert np.all(scores == 1.0)
    with h5py.File(scene["matches"], "r") as f, pytest.raises(KeyError):
        lookup_pair(f, "view1.png", "empty.png")  # no matches, no pair


def test_matches0_has_one_entry_per_keypoint_of_the_first_image(scene):
    with h5py.File(scene["matches"], "r") as f:
        m0 = f["view1.png/sub-view2.png/matches0"][()]
        s0 = f["view1.png/sub-view2.png/matching_scores0"][()]
    assert m0.shape == (IMAGES[0][1],)
    np.testing.assert_array_equal(s0, (m0 != -1).astype(np.float32))


def test_import_of_the_export_gives_back_the_database(scene, tmp_path):
    target = tmp_path / "target.db"
    target.write_bytes(scene["db"].read_bytes())
    with sqlite3.connect(target) as db:
        db.execute("DELETE FROM matches")
    run = subprocess.run([colmap_boost(), "import", "--format", "hloc", "--database_path",
                          str(target), "--input_path", str(scene["features"]), "--matches_path",
                          str(scene["matches"])], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    query = "SELECT {} FROM {} ORDER BY 1"
    for table, columns in (("keypoints", "image_id, rows, cols, data"),
                           ("descriptors", "image_id, rows, cols, data"),
                           ("matches", "pair_id, rows, cols, data")):
        with sqlite3.connect(scene["db"]) as a, sqlite3.connect(target) as b:
            want = a.execute(query.format(columns, table)).fetchall()
            got = b.execute(query.format(columns, table)).fetchall()
        if table == "matches":  # the same pairs; within a pair, matches in keypoint order
            want = [(p, r, c, sorted(np.frombuffer(d, np.uint32).reshape(-1, 2).tolist()))
                    for p, r, c, d in want]
            got = [(p, r, c, sorted(np.frombuffer(d, np.uint32).reshape(-1, 2).tolist()))
                   for p, r, c, d in got]
        assert got == want, table


def test_no_temporary_files_are_left(scene):
    assert not [p.name for p in scene["root"].iterdir() if ".tmp-" in p.name]

"""featurebooster.match and the database verbs: the same results as colmap_boost."""

import subprocess
import sys

import numpy as np
import pytest

import featurebooster as fb
from conftest import SOURCE_DIR, read_images, read_matches


def test_match_finds_mutual_nearest_neighbours_with_distances():
    rng = np.random.default_rng(1)
    a = rng.standard_normal((50, 16)).astype(np.float32)
    order = rng.permutation(50)
    b = a[order] + np.float32(1e-3)
    matches, distances = fb.match(a, b)
    assert matches.dtype == np.int32 and matches.shape == (50, 2)
    np.testing.assert_array_equal(order[matches[:, 1]], matches[:, 0])
    np.testing.assert_allclose(distances, np.linalg.norm(a[matches[:, 0]] - b[matches[:, 1]],
                                                          axis=1), rtol=1e-6)
    bits = np.packbits(a > 0, axis=1, bitorder="little")
    flipped = bits.copy()
    flipped[:, 0] ^= 1  # one bit off in every row
    matches, distances = fb.match(bits, flipped, max_distance=1)
    assert len(matches) > 0 and np.all(distances == 1)
    empty, none = fb.match(a[:0], b)
    assert empty.shape == (0, 2) and none.shape == (0,)


def test_match_refuses_mixed_or_bad_descriptors():
    a = np.zeros((4, 32), np.uint8)
    with pytest.raises(fb.Error, match="binary descriptors cannot be matched with float"):
        fb.match(a, a.astype(np.float32))
    with pytest.raises(fb.Error, match="dtype float32"):
        fb.match(a.astype(np.float64), a.astype(np.float64))
    with pytest.raises(fb.Error, match="max_ratio"):
        fb.match(a, a, max_ratio=-1.0)
    with pytest.raises(fb.Error, match="float product 'fp16': exact, bf16 or int8"):
        fb.match(a.astype(np.float32), a.astype(np.float32), float_product="fp16")


@pytest.mark.parametrize("model", ["SIFT+Boost-F", "SIFT+Boost-B"])
def test_database_verbs_equal_colmap_boost(model, boat_database, colmap_boost):
    cli = boat_database("cli.db")
    python = boat_database("python.db")
    original = read_images(python)
    colmap_boost("boost", "--database_path", cli, "--model", model)
    colmap_boost("match", "--database_path", cli, "--verify", "false")

    progress = []
    summary = fb.boost_database(str(python), model, progress=lambda *p: progress.append(p))
    assert summary["num_images"] == 2 and summary["num_keypoints"] == 1760 + 1630
    assert summary["state"]["model"] == model and progress[-1] == (2, 2)
    assert {n: i[3].tobytes() for n, i in read_images(python).items()} == \
        {n: i[3].tobytes() for n, i in read_images(cli).items()}

    calls = []  # from the matcher's worker thread, which takes the GIL for the call
    matched = fb.match_database(str(python), progress=lambda *p: calls.append(p))
    assert calls == [(1, 1)]
    assert matched["num_pairs"] == 1 and matched["binary"] == model.endswith("-B")
    assert matched["float_product"] == "exact"
    want = read_matches(cli)
    got = read_matches(python)
    assert got.keys() == want.keys()
    for pair in want:
        np.testing.assert_array_equal(got[pair], want[pair])
    assert matched["num_matches"] == sum(len(m) for m in want.values())

    # The same pairs from fb.match on the boosted rows with the registry's defaults.
    booster = fb.Booster.load(model)
    assert summary["state"]["match"] == booster.config["match"]
    rows = [i[3] for i in read_images(python).values()]
    if not booster.config["binary"]:
        rows = [r.view(np.float32) for r in rows]
    matches, _ = fb.match(rows[0], rows[1], **booster.config["match"])
    np.testing.assert_array_equal(matches.astype(np.uint32), next(iter(want.values())))

    assert fb.restore_database(str(python)) == 2
    assert {n: i[3].tobytes() for n, i in read_images(python).items()} == \
        {n: i[3].tobytes() for n, i in original.items()}


def test_reduced_float_products_equal_colmap_boost(boat_database, colmap_boost):
    cli = boat_database("cli.db")
    python = boat_database("python.db")
    for database in (cli, python):
        colmap_boost("boost", "--database_path", database, "--model", "SIFT+Boost-F")
    colmap_boost("match", "--database_path", cli, "--verify", "false", "--float_product", "int8")
    assert fb.match_database(str(python), float_product="int8")["float_product"] == "int8"
    want = read_matches(cli)
    got = read_matches(python)
    assert got.keys() == want.keys() and len(want) == 1
    for pair in want:
        np.testing.assert_array_equal(got[pair], want[pair])

    rows = [i[3].view(np.float32) for i in read_images(python).values()]
    defaults = fb.Booster.load("SIFT+Boost-F").config["match"]
    exact, _ = fb.match(rows[0], rows[1], **defaults)
    for product in ("bf16", "int8"):
        matches, distances = fb.match(rows[0], rows[1], float_product=product, **defaults)
        shared = {tuple(m) for m in matches} & {tuple(m) for m in exact}
        assert len(shared) >= 0.995 * len(exact) > 100
        # Distances are re-measured on the floats, whatever the product.
        np.testing.assert_allclose(distances, np.linalg.norm(
            rows[0][matches[:, 0]] - rows[1][matches[:, 1]], axis=1), rtol=1e-5)
        if product == "int8":
            np.testing.assert_array_equal(matches.astype(np.uint32), next(iter(want.values())))


def test_a_raising_progress_callback_leaves_the_database_as_it_was(boat_database):
    database = boat_database("cancelled.db")
    before = database.read_bytes()

    def cancel(done, total):
        raise KeyboardInterrupt("stop")

    with pytest.raises(KeyboardInterrupt, match="stop"):
        fb.boost_database(str(database), "SIFT+Boost-F", progress=cancel)
    assert read_images(database).keys() == read_images(boat_database("fresh.db")).keys()
    assert database.read_bytes() == before


def test_database_errors_name_the_problem(tmp_path, boat_database):
    with pytest.raises(fb.Error, match="missing.db"):
        fb.boost_database(str(tmp_path / "missing.db"), "SIFT+Boost-F")
    database = boat_database("twice.db")
    fb.boost_database(str(database), "SIFT+Boost-F")
    with pytest.raises(fb.Error, match="already boosted"):
        fb.boost_database(str(database), "SIFT+Boost-F")
    with pytest.raises(fb.Error, match="cannot read match list '.*none'"):
        fb.match_database(str(database), match_type="pairs",
                          match_list_path=str(tmp_path / "none"))


def test_the_python_example_boosts_and_draws(tmp_path):
    pytest.importorskip("cv2")
    example = SOURCE_DIR / "examples" / "python" / "boost_and_match.py"
    out = tmp_path / "matches.png"
    result = subprocess.run([sys.executable, str(example), "--output_path", str(out)],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "mutual matches: raw" in result.stdout and out.stat().st_size > 10000

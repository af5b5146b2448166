"""Fixtures of the Python module's tests (run by ctest; see tests/CMakeLists.txt)."""

import os
import shutil
import sqlite3
import subprocess
from pathlib import Path

import numpy as np
import pytest

SOURCE_DIR = Path(__file__).resolve().parents[2]
SHARED_DIR = Path(os.environ.get("FEATUREBOOSTER_SHARED_DIR", SOURCE_DIR.parent / "shared"))
BOAT_DATABASE = SHARED_DIR / "golden" / "colmap-boat" / "database.db"


def require_shared(relative):
    path = SHARED_DIR / relative
    if not path.exists():
        pytest.skip(f"{path} is absent (../shared holds the reference data)")
    return path


@pytest.fixture
def colmap_boost():
    """Runs the build's colmap_boost with the given arguments; returns its stdout."""
    exe = os.environ.get("FEATUREBOOSTER_COLMAP_BOOST")
    if not exe:
        pytest.skip("FEATUREBOOSTER_COLMAP_BOOST names no colmap_boost (ctest sets it)")

    def run(*args):
        result = subprocess.run([exe, *map(str, args)], capture_output=True, text=True)
        assert result.returncode == 0, result.stdout + result.stderr
        return result.stdout

    return run


@pytest.fixture
def boat_database(tmp_path):
    """A copy of the real COLMAP 3.8 database of the boat pair (1760 and 1630 SIFT features)."""
    require_shared(BOAT_DATABASE.relative_to(SHARED_DIR))

    def copy(name):
        path = tmp_path / name
        shutil.copyfile(BOAT_DATABASE, path)
        return path

    return copy


def read_images(database):
    """{image name: (width, height, keypoints N x C float32, descriptors rows x bytes uint8)}."""
    with sqlite3.connect(database) as db:
        rows = db.execute(
            "SELECT images.name, cameras.width, cameras.height, keypoints.rows, keypoints.cols,"
            " keypoints.data, descriptors.rows, descriptors.cols, descriptors.data FROM images"
            " JOIN cameras USING (camera_id) JOIN keypoints USING (image_id)"
            " JOIN descriptors USING (image_id) ORDER BY images.image_id"
        ).fetchall()
    images = {}
    for name, width, height, kr, kc, kdata, dr, dc, ddata in rows:
        keypoints = np.frombuffer(kdata, np.float32).reshape(kr, kc)
        descriptors = np.frombuffer(ddata, np.uint8).reshape(dr, dc)
        images[name] = (width, height, keypoints, descriptors)
    return images


def read_matches(database):
    """{pair_id: M x 2 uint32} of the matches table."""
    with sqlite3.connect(database) as db:
        rows = db.execute("SELECT pair_id, rows, cols, data FROM matches").fetchall()
    return {p: np.frombuffer(d, np.uint32).reshape(r, c) for p, r, c, d in rows if r > 0}

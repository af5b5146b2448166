#!/usr/bin/env python3
"""Make a training scene (images/ and gt/NAME.camera, Strecha's format) from a COLMAP model.

featurebooster_train --multiview_path reads scenes with known cameras. Any reconstruction of
one's own can be one: its registered images are linked into SCENE/images and each camera is
written as SCENE/gt/NAME.camera (K, no distortion, camera-to-world R, centre C, size). The
labels are then only as good as the reconstruction; pinhole models only (PINHOLE or
SIMPLE_PINHOLE: extract with --ImageReader.camera_model PINHOLE), since the labeller has no
distortion model.

    scripts/scene_from_colmap.py --model_path W/sparse/0 --image_path W/images --output_path SCENE
"""

import argparse
import os
import subprocess
import sys
import tempfile

import numpy as np


def fail(message):
    sys.exit(f"scene_from_colmap: {message}")


def data_lines(path):
    with open(path) as f:
        return [line.rstrip("\n") for line in f if not line.startswith("#")]


def read_cameras(path):
    cameras = {}
    for line in data_lines(path):
        if not line.strip():
            continue
        fields = line.split()
        camera_id, model = int(fields[0]), fields[1]
        width, height = int(fields[2]), int(fields[3])
        params = [float(v) for v in fields[4:]]
        if model == "PINHOLE":
            fx, fy, cx, cy = params
        elif model == "SIMPLE_PINHOLE":
            fx, cx, cy = params
            fy = fx
        else:
            fail(f"{path}: camera {camera_id} is {model}; only PINHOLE and SIMPLE_PINHOLE "
                 "cameras have no distortion (extract with --ImageReader.camera_model PINHOLE)")
        cameras[camera_id] = (np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]]), width, height)
    return cameras


def rotation_from_quaternion(w, x, y, z):
    q = np.array([w, x, y, z]) / np.linalg.norm([w, x, y, z])
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def read_images(path):
    """(name, camera id, world-to-camera R, t) of each registered image."""
    lines = data_lines(path)
    images = []
    # Two lines per image: its pose, then its 2D points (possibly an empty line).
    for i in range(0, len(lines) - 1, 2):
        fields = lines[i].split()
        if len(fields) < 10:
            fail(f"{path}: expected 'IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME', got "
                 f"'{lines[i]}'")
        qvec = [float(v) for v in fields[1:5]]
        tvec = np.array([float(v) for v in fields[5:8]])
        images.append((" ".join(fields[9:]), int(fields[8]), rotation_from_quaternion(*qvec), tvec))
    return images


def text_model(model_path, colmap, scratch):
    if os.path.exists(os.path.join(model_path, "images.txt")):
        return model_path
    if not os.path.exists(os.path.join(model_path, "images.bin")):
        fail(f"'{model_path}' holds no COLMAP model (images.txt or images.bin)")
    result = subprocess.run([colmap, "model_converter", "--input_path", model_path,
                             "--output_path", scratch, "--output_type", "TXT"],
                            capture_output=True, text=True)
    if result.returncode != 0:
        fail(f"colmap model_converter failed:\n{result.stdout}{result.stderr}")
    return scratch


def write_camera(path, K, R_world_to_camera, t, width, height):
    camera_to_world = R_world_to_camera.T
    centre = -camera_to_world @ t
    rows = [K[0], K[1], K[2], [0, 0, 0], *camera_to_world, centre]
    part = path + ".part"
    with open(part, "w") as f:
        for row in rows:
            f.write(" ".join(repr(float(v)) for v in row) + "\n")
        f.write(f"{width} {height}\n")
    os.replace(part, path)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model_path", required=True, help="COLMAP sparse model (TXT or BIN)")
    parser.add_argument("--image_path", required=True, help="the model's images")
    parser.add_argument("--output_path", required=True, help="the scene folder to make")
    parser.add_argument("--colmap_path", default="colmap", help="for a binary model")
    parser.add_argument("--exclude", action="append", default=[],
                        help="an image name to leave out (e.g. an evaluation image); repeatable")
    args = parser.parse_args()
    if os.path.exists(args.output_path):
        fail(f"'{args.output_path}' exists; choose a new --output_path")
    with tempfile.TemporaryDirectory() as scratch:
        model = text_model(args.model_path, args.colmap_path, scratch)
        cameras = read_cameras(os.path.join(model, "cameras.txt"))
        images = read_images(os.path.join(model, "images.txt"))
    excluded = set(args.exclude)
    kept = [im for im in images if im[0] not in excluded]
    if len(kept) < 2:
        fail(f"'{args.model_path}' has {len(kept)} registered images to keep; a scene needs two")
    for name, _, _, _ in kept:
        if not os.path.isfile(os.path.join(args.image_path, name)):
            fail(f"no image '{name}' in '{args.image_path}'")
        if "/" in name:
            fail(f"image '{name}' is in a subfolder; give --image_path that folder")
    # Made beside the target and renamed: no half-made scene is left behind.
    parent = os.path.dirname(os.path.abspath(args.output_path))
    os.makedirs(parent, exist_ok=True)
    staging = tempfile.mkdtemp(prefix=".scene-", dir=parent)
    os.makedirs(os.path.join(staging, "images"))
    os.makedirs(os.path.join(staging, "gt"))
    for name, camera_id, R, t in kept:
        K, width, height = cameras[camera_id]
        os.symlink(os.path.abspath(os.path.join(args.image_path, name)),
                   os.path.join(staging, "images", name))
        write_camera(os.path.join(staging, "gt", name + ".camera"), K, R, t, width, height)
    os.rename(staging, args.output_path)
    left_out = len(images) - len(kept)
    print(f"wrote {len(kept)} cameras to {args.output_path}/gt ({left_out} left out)")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Boost OpenCV features of two images and match them: raw against boosted, drawn with OpenCV.

    python3 examples/python/boost_and_match.py                      # ORB+Boost-B, examples/scene
    python3 examples/python/boost_and_match.py a.jpg b.jpg --model SIFT+Boost-F --output_path m.png
"""
import argparse
import os

import cv2
import numpy as np

import featurebooster as fb

SCENE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scene")


def extract(image, feature, max_num_features):
    """OpenCV ORB (32 bytes), or SIFT as COLMAP stores it (RootSIFT bytes: the shipped SIFT
    boosters were trained on `colmap feature_extractor`'s output)."""
    if feature == "orb":
        return cv2.ORB_create(max_num_features, 1.2, 8).detectAndCompute(image, None)
    keypoints, sift = cv2.SIFT_create(max_num_features).detectAndCompute(image, None)
    root = np.sqrt(sift / np.maximum(sift.sum(axis=1, keepdims=True), 1e-12))
    return keypoints, np.clip(np.round(512 * root), 0, 255).astype(np.uint8)


def raw_matches(feature, d1, d2):
    """The raw features' own matching: Hamming for ORB, L2 on RootSIFT for SIFT."""
    if feature == "orb":
        return fb.match(d1, d2, max_distance=45)[0]
    r1, r2 = (d.astype(np.float32) / 512 for d in (d1, d2))
    return fb.match(r1, r2, max_ratio=0.8)[0]


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("images", nargs="*", default=[os.path.join(SCENE, "view1.png"),
                                                 os.path.join(SCENE, "view2.png")])
    p.add_argument("--model", default="ORB+Boost-B", help="a registry name or a weights file")
    p.add_argument("--max_num_features", type=int, default=2048)
    p.add_argument("--num_threads", type=int, default=0, help="0: one per core")
    p.add_argument("--output_path", default="boosted_matches.png")
    p.add_argument("--max_drawn", type=int, default=100, help="matches drawn (a random subset)")
    a = p.parse_args()
    if len(a.images) != 2:
        p.error("give two images (or none for the bundled scene)")

    booster = fb.Booster.load(a.model, num_threads=a.num_threads)
    feature = booster.config["feature"]
    if feature not in ("orb", "sift"):
        p.error(f"{a.model} boosts {feature}; this example extracts ORB or SIFT")
    images, keypoints, raw, boosted = [], [], [], []
    for path in a.images:
        image = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        if image is None:
            p.error(f"cannot read {path}")
        k, d = extract(image, feature, a.max_num_features)
        images.append(image)
        keypoints.append(k)
        raw.append(d)
        boosted.append(booster.boost_keypoints(k, d, (image.shape[1], image.shape[0])))

    before = raw_matches(feature, *raw)
    after, _ = fb.match(*boosted, **booster.config["match"])
    print(f"{len(keypoints[0])} and {len(keypoints[1])} {feature} features; mutual matches: "
          f"raw {len(before)}, {booster.config['name']} {len(after)}")

    # Inliers of a fundamental matrix say which matches are consistent with one scene.
    def inliers(matches):
        if len(matches) < 8:
            return np.zeros(len(matches), bool)
        x1 = np.float32([keypoints[0][i].pt for i in matches[:, 0]])
        x2 = np.float32([keypoints[1][j].pt for j in matches[:, 1]])
        _, mask = cv2.findFundamentalMat(x1, x2, cv2.USAC_MAGSAC, 1.0, 0.999)
        return np.zeros(len(matches), bool) if mask is None else mask.ravel().astype(bool)

    print(f"consistent with one fundamental matrix: raw {inliers(before).sum()}, "
          f"boosted {inliers(after).sum()}")
    good = after[inliers(after)]
    shown = np.random.default_rng(0).permutation(len(good))[:a.max_drawn]
    drawn = cv2.drawMatches(images[0], keypoints[0], images[1], keypoints[1],
                            [cv2.DMatch(int(i), int(j), 0) for i, j in good[shown]], None,
                            flags=cv2.DrawMatchesFlags_NOT_DRAW_SINGLE_POINTS)
    cv2.imwrite(a.output_path, drawn)
    print(f"drawn: {a.output_path}")


if __name__ == "__main__":
    main()

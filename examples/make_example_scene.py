#!/usr/bin/env python3
"""Renders examples/scene/view{1..5}.png: a textured room corner (floor and two walls) seen by
a camera moving along an arc, so COLMAP can reconstruct it in 3-D. The project's own bundled
default for `colmap_boost pipeline`. Python stdlib only; deterministic.
"""
import math
import os
import random
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from make_example_image import png  # noqa: E402

W, H, FOCAL = 640, 480, 520.0
TEX = 768  # texture side in pixels


def texture(seed):
    rng = random.Random(seed)
    img = [[int(70 + 90 * rng.random()) for _ in range(TEX)] for _ in range(TEX)]
    for _ in range(420):
        v = rng.randrange(0, 256)
        cx, cy = rng.randrange(TEX), rng.randrange(TEX)
        r = int(rng.choice([3, 5, 8, 12, 18, 28]) * (0.6 + rng.random()))
        disc = rng.random() < 0.6
        for y in range(max(0, cy - r), min(TEX, cy + r)):
            row = img[y]
            for x in range(max(0, cx - r), min(TEX, cx + r)):
                if disc and (x - cx) ** 2 + (y - cy) ** 2 > r * r:
                    continue
                row[x] = v
    return img


def sample(tex, u, v):
    """Bilinear lookup, u and v in [0, 1]."""
    x = min(max(u * (TEX - 1), 0.0), TEX - 1.001)
    y = min(max(v * (TEX - 1), 0.0), TEX - 1.001)
    x0, y0 = int(x), int(y)
    fx, fy = x - x0, y - y0
    r0, r1 = tex[y0], tex[y0 + 1]
    top = r0[x0] * (1 - fx) + r0[x0 + 1] * fx
    bottom = r1[x0] * (1 - fx) + r1[x0 + 1] * fx
    return int(top * (1 - fy) + bottom * fy)


def look_at(eye, target):
    f = [t - e for t, e in zip(target, eye)]
    n = math.sqrt(sum(c * c for c in f))
    f = [c / n for c in f]
    up = (0.0, 0.0, 1.0)
    r = [f[1] * up[2] - f[2] * up[1], f[2] * up[0] - f[0] * up[2], f[0] * up[1] - f[1] * up[0]]
    n = math.sqrt(sum(c * c for c in r))
    r = [c / n for c in r]
    d = [r[1] * f[2] - r[2] * f[1], r[2] * f[0] - r[0] * f[2], r[0] * f[1] - r[1] * f[0]]
    return r, d, f  # camera x (right), y (down), z (forward) in world coordinates


def render(eye, target, floor, wall_x, wall_y):
    right, down, fwd = look_at(eye, target)
    ex, ey, ez = eye
    rows = []
    for j in range(H):
        vy = (j + 0.5 - H / 2) / FOCAL
        row = bytearray(W)
        for i in range(W):
            vx = (i + 0.5 - W / 2) / FOCAL
            dx = fwd[0] + vx * right[0] + vy * down[0]
            dy = fwd[1] + vx * right[1] + vy * down[1]
            dz = fwd[2] + vx * right[2] + vy * down[2]
            best, value = 1e9, 200
            if dz < 0:  # floor z = 0, x and y in [0, 4]
                t = -ez / dz
                x, y = ex + t * dx, ey + t * dy
                if 0 <= x <= 4 and 0 <= y <= 4 and t < best:
                    best, value = t, sample(floor, x / 4, y / 4)
            if dx < 0:  # wall x = 0, y in [0, 4], z in [0, 3]
                t = -ex / dx
                y, z = ey + t * dy, ez + t * dz
                if 0 <= y <= 4 and 0 <= z <= 3 and t < best:
                    best, value = t, sample(wall_x, y / 4, 1 - z / 3)
            if dy < 0:  # wall y = 0, x in [0, 4], z in [0, 3]
                t = -ey / dy
                x, z = ex + t * dx, ez + t * dz
                if 0 <= x <= 4 and 0 <= z <= 3 and t < best:
                    best, value = t, sample(wall_y, x / 4, 1 - z / 3)
            row[i] = value
        rows.append(row)
    return rows


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "scene")
    os.makedirs(out, exist_ok=True)
    floor, wall_x, wall_y = texture(11), texture(12), texture(13)
    for k in range(5):
        theta = math.radians(30 + 7.5 * k)
        eye = (4.6 * math.cos(theta), 4.6 * math.sin(theta), 1.5 + 0.08 * k)
        img = render(eye, (0.9, 0.9, 0.7), floor, wall_x, wall_y)
        with open(os.path.join(out, "view%d.png" % (k + 1)), "wb") as f:
            f.write(png(img))


if __name__ == "__main__":
    main()

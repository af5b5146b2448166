#!/usr/bin/env python3
"""Renders examples/shapes.png, the project's own bundled example image (Python stdlib only).

Overlapping discs, boxes and stripes at several scales on a smooth background: plenty of
corners and blobs for SIFT and ORB. Deterministic: the same seed gives the same bytes.
"""
import random
import struct
import sys
import zlib

W, H = 640, 480


def render(seed=2026):
    rng = random.Random(seed)
    img = [[int(90 + 60 * (x / W) + 40 * (y / H)) for x in range(W)] for y in range(H)]
    for _ in range(140):
        kind = rng.random()
        v = rng.randrange(0, 256)
        cx, cy = rng.randrange(W), rng.randrange(H)
        r = int(rng.choice([4, 8, 14, 24, 40]) * (0.6 + rng.random()))
        for y in range(max(0, cy - r), min(H, cy + r)):
            row = img[y]
            for x in range(max(0, cx - r), min(W, cx + r)):
                dx, dy = x - cx, y - cy
                if kind < 0.45 and dx * dx + dy * dy > r * r:
                    continue  # disc
                if 0.8 <= kind and ((x + y) // max(2, r // 4)) % 2:
                    continue  # striped box
                row[x] = v
    return img


def png(img):
    raw = b"".join(b"\x00" + bytes(row) for row in img)
    def chunk(tag, data):
        c = struct.pack(">I", len(data)) + tag + data
        return c + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)
    header = struct.pack(">IIBBBBB", W, H, 8, 0, 0, 0, 0)  # 8-bit greyscale
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) +
            chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))


if __name__ == "__main__":
    out = sys.argv[1] if len(sys.argv) > 1 else "examples/shapes.png"
    with open(out, "wb") as f:
        f.write(png(render()))

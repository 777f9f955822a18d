"""Draw terrains/maps/warehouse.pgm, the example occupancy map (ROS map_server, trinary).

A 24 m x 12 m warehouse floor at 0.05 m per pixel (480 x 240 pixels), drawn the way SLAM
maps look: walls of uneven thickness with ragged edges, racks drawn as occupied outlines
around unknown (grey) interiors as nav2's own warehouse map draws shelves, pillars, rotated
pallets, irregular clutter with noisy outlines, a few isolated specks of one to three
pixels, and unknown space outside the walls. Every random choice comes from one seeded
numpy Generator, so ``python terrains/maps/make_warehouse.py`` rewrites the same file.

Pixel values: 254 free, 0 occupied, 205 unknown (with warehouse.yaml's negate 0,
occupied_thresh 0.65, free_thresh 0.196: occ = 1 - v/255).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from PIL import Image

RES = 0.05  # m per pixel
ORIGIN = (-1.0, -0.5)  # m, lower-left corner of the image (warehouse.yaml)
W_M, H_M = 24.0, 12.0
FREE, OCC, UNK = 254, 0, 205
SEED = 20261215


def main(out: Path = Path(__file__).with_name("warehouse.pgm")) -> None:
    rng = np.random.default_rng(SEED)
    nx, ny = round(W_M / RES), round(H_M / RES)
    X, Y = np.meshgrid(ORIGIN[0] + (np.arange(nx) + 0.5) * RES, ORIGIN[1] + (np.arange(ny) + 0.5) * RES)
    img = np.full((ny, nx), UNK, np.uint8)  # row 0 = lowest y here; flipped when written

    def rect(x0, x1, y0, y1):
        return (X >= x0) & (X < x1) & (Y >= y0) & (Y < y1)

    def ragged(mask, p=0.35):
        """Grow a mask by one pixel at random boundary places (SLAM's uneven edges)."""
        grown = mask.copy()
        for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0)):
            sh = np.roll(np.roll(mask, dy, 0), dx, 1)
            grown |= sh & (rng.random(mask.shape) < p)
        return grown

    # the floor inside the walls, then walls of 2-4 px with ragged inner and outer edges
    inner = rect(-0.5, 22.5, 0.0, 11.0)
    img[inner] = FREE
    outer = rect(-0.7, 22.7, -0.2, 11.2)
    wall = outer & ~inner
    wall = ragged(wall, 0.4) & rect(-0.85, 22.85, -0.35, 11.35)
    img[wall] = OCC
    # a loading-bay recess in the top wall (non-convex wall outline)
    img[rect(9.0, 12.0, 10.9, 11.3)] = FREE
    img[ragged(rect(8.85, 12.15, 11.3, 11.45) | rect(8.85, 9.0, 11.0, 11.45) | rect(12.0, 12.15, 11.0, 11.45))] = OCC

    # racks: occupied outline (2 px) around an unknown interior, three rows of blocks
    racks = []
    for y0 in (2.4, 5.2, 8.0):
        for x0 in (3.0, 8.2, 13.4):
            length = 4.4 + rng.uniform(-0.3, 0.3)
            racks.append((x0, x0 + length, y0, y0 + 0.9))
    for (x0, x1, y0, y1) in racks:
        body = rect(x0, x1, y0, y1)
        core = rect(x0 + 0.1, x1 - 0.1, y0 + 0.1, y1 - 0.1)
        img[ragged(body & ~core, 0.3)] = OCC
        img[core] = UNK

    # pillars (0.3 m, some round) along the walls and in the open bay
    for (cx, cy, rnd) in ((1.2, 4.6, False), (1.2, 7.4, True), (21.9, 2.0, False), (21.9, 5.0, True),
                          (21.9, 8.6, False), (11.2, 0.9, True)):
        m = ((X - cx) ** 2 + (Y - cy) ** 2 <= 0.17 ** 2) if rnd else rect(cx - 0.15, cx + 0.15, cy - 0.15, cy + 0.15)
        img[ragged(m, 0.3)] = OCC

    # pallets: rotated 1.0 x 1.2 m rectangles in the open bay on the right
    for (cx, cy, ang) in ((19.3, 1.6, 0.35), (19.4, 9.3, -0.6), (21.6, 10.4, 0.1)):
        c, s = math.cos(ang), math.sin(ang)
        u = (X - cx) * c + (Y - cy) * s
        v = -(X - cx) * s + (Y - cy) * c
        img[ragged((np.abs(u) <= 0.5) & (np.abs(v) <= 0.6), 0.3)] = OCC

    # irregular clutter: blobs with a noisy radius (crates, a forklift, rubbish)
    for (cx, cy, r0) in ((6.0, 0.5, 0.4), (16.8, 10.4, 0.45), (0.6, 10.2, 0.35), (4.2, 10.55, 0.25)):
        ang = np.arctan2(Y - cy, X - cx)
        k = rng.integers(3, 7)
        phase = rng.uniform(0, 2 * np.pi, size=3)
        r = r0 * (1 + 0.25 * np.sin(k * ang + phase[0]) + 0.15 * np.sin((k + 2) * ang + phase[1]))
        img[ragged(np.hypot(X - cx, Y - cy) <= r, 0.4)] = OCC

    # specks of 1-3 px (SLAM noise or thin poles) near walls and racks, away from the aisles' middle
    for (sx, sy, n) in ((-0.3, 2.0, 1), (22.3, 6.5, 2), (3.1, 2.2, 3), (17.9, 9.05, 1), (7.9, 10.8, 2)):
        ix, iy = int((sx - ORIGIN[0]) / RES), int((sy - ORIGIN[1]) / RES)
        img[iy, ix:ix + n] = OCC

    Image.fromarray(img[::-1]).save(out)  # image row 0 is the top of the map


if __name__ == "__main__":
    main()

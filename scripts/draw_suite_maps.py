#!/usr/bin/env python3
"""Draws the generalisation suite's ROS map_server maps (worlds/suite/maps/*.pgm + .yaml).

Maps, not world files, because a lab's robots see the world as map_server maps; and
drawn here, not by navrl's generator, so that nothing in them is a layout the policy
trained on. Deterministic: running it again rewrites the same bytes.

    python3 scripts/draw_suite_maps.py worlds/suite/maps
"""
import random
import sys
from pathlib import Path

RES = 0.05  # m per pixel, as nav2's maps
FREE, WALL = 254, 0


class Canvas:
    def __init__(self, w_m, h_m):
        self.w, self.h = round(w_m / RES), round(h_m / RES)
        self.px = bytearray([FREE]) * (self.w * self.h)

    def rect(self, x0, y0, x1, y1, v=WALL):
        """Fills [x0, x1] x [y0, y1] (metres, y up)."""
        c0, c1 = max(0, round(min(x0, x1) / RES)), min(self.w, round(max(x0, x1) / RES))
        r0, r1 = max(0, round(min(y0, y1) / RES)), min(self.h, round(max(y0, y1) / RES))
        for r in range(r0, r1):
            row = (self.h - 1 - r) * self.w  # PGM rows run top-down
            self.px[row + c0:row + c1] = bytes([v]) * (c1 - c0)

    def wall(self, x0, y0, x1, y1, t=0.1):
        """An axis-aligned wall of thickness t between two points."""
        if abs(y1 - y0) < 1e-9:
            self.rect(min(x0, x1), y0 - t / 2, max(x0, x1), y0 + t / 2)
        else:
            self.rect(x0 - t / 2, min(y0, y1), x0 + t / 2, max(y0, y1))

    def border(self, t=0.1):
        w, h = self.w * RES, self.h * RES
        self.rect(0, 0, w, t); self.rect(0, h - t, w, h); self.rect(0, 0, t, h); self.rect(w - t, 0, w, h)

    def save(self, out: Path, name: str, note: str):
        (out / f"{name}.pgm").write_bytes(f"P5\n# {note}\n{self.w} {self.h}\n255\n".encode() + bytes(self.px))
        (out / f"{name}.yaml").write_text(
            f"image: {name}.pgm\nmode: trinary\nresolution: {RES}\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")


def office(out):
    """20 m x 14 m: a 2 m corridor along y = 7 with four rooms either side, each
    entered through a 0.9 m door, desks in the rooms."""
    c = Canvas(20, 14)
    c.border()
    c.wall(0, 6, 20, 6); c.wall(0, 8, 20, 8)
    for k in range(1, 4):
        x = 5 * k
        c.wall(x, 0, x, 6); c.wall(x, 8, x, 14)
    for k in range(4):
        cx = 5 * k + 2.5 + (0.8 if k % 2 else -0.8)
        for y in (6, 8):
            c.rect(cx - 0.45, y - 0.1, cx + 0.45, y + 0.1, FREE)  # the 0.9 m door
        c.rect(5 * k + 1.0, 2.0, 5 * k + 2.2, 2.8)  # desks
        c.rect(5 * k + 3.0, 10.8, 5 * k + 4.2, 11.6)
    c.save(out, "office", "navrl generalisation suite: office, 0.9 m doors")


def maze(out):
    """14 m x 14 m: a 7 x 7 maze of 2 m cells (depth-first, fixed seed), 0.15 m walls."""
    n, cell, t = 7, 2.0, 0.15
    c = Canvas(n * cell, n * cell)
    rng = random.Random(7)
    walls = {(x, y, d) for x in range(n) for y in range(n) for d in "EN"}
    seen, stack = {(0, 0)}, [(0, 0)]
    while stack:
        x, y = stack[-1]
        nb = [(x + dx, y + dy, d) for dx, dy, d in ((1, 0, "E"), (-1, 0, "W"), (0, 1, "N"), (0, -1, "S")) if 0 <= x + dx < n and 0 <= y + dy < n and (x + dx, y + dy) not in seen]
        if not nb:
            stack.pop()
            continue
        nx, ny, d = rng.choice(nb)
        walls.discard({"E": (x, y, "E"), "W": (nx, ny, "E"), "N": (x, y, "N"), "S": (nx, ny, "N")}[d])
        seen.add((nx, ny)); stack.append((nx, ny))
    for x, y, d in walls:
        if d == "E" and x < n - 1:
            c.wall((x + 1) * cell, y * cell, (x + 1) * cell, (y + 1) * cell, t)
        if d == "N" and y < n - 1:
            c.wall(x * cell, (y + 1) * cell, (x + 1) * cell, (y + 1) * cell, t)
    c.border(t)
    c.save(out, "maze", "navrl generalisation suite: 7 x 7 maze of 2 m cells")


def corridor(out):
    """40 m x 3 m: a 1.6 m corridor 36 m long between two 3 m halls, with door
    recesses along it."""
    c = Canvas(40, 3)
    c.border()
    c.rect(2, 0, 38, 0.7); c.rect(2, 2.3, 38, 3)
    for x in (8, 14, 20, 26, 32):
        c.rect(x, 0.3, x + 1.0, 0.7, FREE)  # recesses
    c.save(out, "corridor", "navrl generalisation suite: 36 m corridor, 1.6 m wide")


if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "worlds/suite/maps")
    out.mkdir(parents=True, exist_ok=True)
    for f in (office, maze, corridor):
        f(out)

"""``random:SEED`` worlds: a valid rectilinear loop of corridors generated from a seed.

The floor is the boundary of a random polyomino (a hole-free set of grid squares), driven
counter-clockwise, so convex corners are L turns and concave corners R turns.  Some corners
become T junctions, some straight corridors get T or X junctions with side branches, and some
get a pair of Z jogs (LZ ... RZ, or RZ ... LZ); corridor widths and appearance vary.  Every
candidate is laid out and validated; a candidate that fails (say, a branch hitting another
corridor) is redrawn from the next sub-seed.
"""

from __future__ import annotations

import numpy as np

from .layout import layout
from .spec import WorldSpec, WorldSpecError, parse_world

PALETTE = [
    (196, 192, 180),
    (210, 210, 206),
    (182, 198, 176),
    (176, 190, 206),
    (214, 204, 178),
    (168, 160, 150),
    (220, 216, 206),
    (205, 200, 160),
    (200, 184, 184),
    (186, 176, 200),
]
FLOORS = [
    [(152, 150, 142), (120, 118, 112)],
    [(160, 160, 156), (150, 150, 146)],
    [(140, 128, 112), (120, 110, 98)],
    [(130, 136, 128), (110, 116, 108)],
]


def _polyomino(rng: np.random.Generator) -> np.ndarray:
    a, b = int(rng.integers(2, 5)), int(rng.integers(2, 5))
    grid = np.zeros((a + 2, b + 2), bool)
    grid[1:-1, 1:-1] = True
    for _ in range(int(rng.integers(0, 4))):
        cells = np.argwhere(grid)
        i, j = cells[rng.integers(len(cells))]
        trial = grid.copy()
        trial[i, j] = False
        if _valid(trial):
            grid = trial
    return grid


def _valid(grid: np.ndarray) -> bool:
    filled = np.argwhere(grid)
    if len(filled) < 3:
        return False
    # 4-connected
    seen = {tuple(filled[0])}
    stack = [tuple(filled[0])]
    while stack:
        i, j = stack.pop()
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            q = (i + di, j + dj)
            if grid[q] and q not in seen:
                seen.add(q)
                stack.append(q)
    if len(seen) != len(filled):
        return False
    # no holes: the empty cells are connected to the border
    empty = ~grid
    seen = {(0, 0)}
    stack = [(0, 0)]
    while stack:
        i, j = stack.pop()
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            q = (i + di, j + dj)
            if (
                0 <= q[0] < grid.shape[0]
                and 0 <= q[1] < grid.shape[1]
                and empty[q]
                and q not in seen
            ):
                seen.add(q)
                stack.append(q)
    if len(seen) != int(empty.sum()):
        return False
    # no pinch points (two squares touching only at a corner)
    g = grid.astype(int)
    d1 = g[:-1, :-1] & g[1:, 1:] & (1 - g[:-1, 1:]) & (1 - g[1:, :-1])
    d2 = g[:-1, 1:] & g[1:, :-1] & (1 - g[:-1, :-1]) & (1 - g[1:, 1:])
    return not (d1.any() or d2.any())


def _boundary(grid: np.ndarray) -> list[tuple[int, int]]:
    """Polygon vertices of the polyomino boundary, counter-clockwise (x = column, y = row)."""
    nxt = {}
    for i, j in np.argwhere(grid):
        x, y = int(j), int(i)
        if not grid[i - 1, j]:
            nxt[(x, y)] = (x + 1, y)  # bottom edge, left to right
        if not grid[i, j + 1]:
            nxt[(x + 1, y)] = (x + 1, y + 1)  # right edge, upwards
        if not grid[i + 1, j]:
            nxt[(x + 1, y + 1)] = (x, y + 1)  # top edge, right to left
        if not grid[i, j - 1]:
            nxt[(x, y + 1)] = (x, y)  # left edge, downwards
    start = min(nxt)
    pts = [start]
    cur = nxt[start]
    while cur != start:
        pts.append(cur)
        cur = nxt[cur]
    # keep only the corners
    out = []
    n = len(pts)
    for k in range(n):
        a, b, c = pts[k - 1], pts[k], pts[(k + 1) % n]
        if (b[0] - a[0], b[1] - a[1]) != (c[0] - b[0], c[1] - b[1]):
            out.append(b)
    return out


def _candidate(seed: int, attempt: int) -> dict:
    rng = np.random.default_rng([seed, attempt, 0xC0FFEE])
    grid = _polyomino(rng)
    cell = float(rng.uniform(14.0, 24.0))
    verts = [(x * cell, y * cell) for x, y in _boundary(grid)]
    n = len(verts)
    # rotate so that edge 0 is a long one; the robot starts at its middle
    lengths = [
        np.hypot(verts[(k + 1) % n][0] - verts[k][0], verts[(k + 1) % n][1] - verts[k][1])
        for k in range(n)
    ]
    k0 = int(np.argmax(lengths))
    verts = verts[k0:] + verts[:k0]
    widths = [round(float(rng.uniform(2.2, 3.2)), 2) for _ in range(n)]

    def heading(k):
        a, b = verts[k], verts[(k + 1) % n]
        return (b[0] - a[0], b[1] - a[1])

    def turn(k):  # turn at vertex k (from edge k-1 to edge k)
        h0, h1 = heading(k - 1), heading(k)
        return "L" if h0[0] * h1[1] - h0[1] * h1[0] > 0 else "R"

    def appearance(k):
        return {
            "wall": {
                "color": list(PALETTE[int(rng.integers(len(PALETTE)))]),
                "doors_per_10m": round(float(rng.uniform(0.3, 2.0)), 2),
                "posters_per_10m": round(float(rng.uniform(0.2, 1.5)), 2),
                "notice_boards_per_10m": round(float(rng.uniform(0.0, 0.8)), 2),
            },
            "floor": {"colors": [list(c) for c in FLOORS[int(rng.integers(len(FLOORS)))]]},
        }

    def straight_pieces(k, length):
        """Corridor pieces of edge k, with optional mid-edge junctions."""
        w = widths[k]
        ap = appearance(k)
        r = rng.random()
        if length > 34 and r < 0.3:  # a pair of Z jogs
            off = round(float(rng.uniform(w + 0.6, w + 4.0)), 2)
            z1, z2 = ("LZ", "RZ") if rng.random() < 0.5 else ("RZ", "LZ")
            third = (length - 2 * w) / 3
            return [
                {"corridor": {"length_m": round(third, 3), "width_m": w, "appearance": ap}},
                {"junction": {"type": z1, "offset_m": off}},
                {"corridor": {"length_m": round(third, 3), "width_m": w}},
                {"junction": {"type": z2, "offset_m": off}},
                {"corridor": {"length_m": round(length - 2 * third - 2 * w, 3), "width_m": w}},
            ], 2 * w
        if length > 16 and r < 0.6:  # a T or X passed straight through
            kind = "X" if rng.random() < 0.4 else "T"
            half = (length - w) / 2
            j = {"type": kind, "turn": "S", "branch_length_m": round(float(rng.uniform(4, 7)), 2)}
            if kind == "T":
                j["branch"] = "R"  # outwards: the loop's interior is on the left
            return [
                {"corridor": {"length_m": round(half, 3), "width_m": w, "appearance": ap}},
                {"junction": j},
                {"corridor": {"length_m": round(length - w - half, 3), "width_m": w}},
            ], w
        return [{"corridor": {"length_m": round(length, 3), "width_m": w, "appearance": ap}}], 0.0

    segs: list[dict] = []
    for k in range(n):
        e = lengths[(k + k0) % n]
        if k == 0:  # the robot starts in the middle of edge 0
            segs.append(
                {
                    "corridor": {
                        "length_m": round(e / 2 - widths[1 % n] / 2, 3),
                        "width_m": widths[0],
                        "appearance": appearance(0),
                    }
                }
            )
        else:  # the corridor between the corners at both ends of edge k
            inner = e - widths[k - 1] / 2 - widths[(k + 1) % n] / 2
            pieces, _ = straight_pieces(k, inner)
            if k == n - 1:
                pieces[-1]["corridor"]["length_m"] = "auto"
            segs.extend(pieces)
        t = turn((k + 1) % n)
        j = {"type": t}
        if rng.random() < 0.35:  # a T junction at this corner
            other = "R" if t == "L" else "L"
            j = {
                "type": "T",
                "turn": t,
                "branch": "S" if rng.random() < 0.5 else other,
                "branch_length_m": round(float(rng.uniform(4, 7)), 2),
            }
        segs.append({"junction": j})
    segs.append({"corridor": {"length_m": "auto", "width_m": widths[0]}})
    x0, y0 = verts[0]
    hx, hy = heading(0)
    yaw = {(1, 0): 0, (0, 1): 90, (-1, 0): 180, (0, -1): 270}[(int(np.sign(hx)), int(np.sign(hy)))]
    sx, sy = x0 + np.sign(hx) * lengths[k0] / 2, y0 + np.sign(hy) * lengths[k0] / 2
    return {
        "schema": "shoslif-sim/world-1",
        "name": f"random:{seed}",
        "description": f"generated floor, seed {seed}, attempt {attempt}",
        "seed": int(seed) % (2**31),
        "start": {"x_m": float(sx), "y_m": float(sy), "yaw_deg": yaw},
        "defaults": {
            "width_m": widths[0],
            "wall_height_m": round(float(rng.uniform(2.6, 3.0)), 2),
        },
        "passers_by": {"count": int(rng.integers(2, 8))},
        "route": {"closed": True, "segments": segs},
    }


def random_world(seed: int, attempts: int = 100) -> WorldSpec:
    """A valid generated world for ``seed`` (the same seed always gives the same world)."""
    if seed < 0:
        raise ValueError(f"random world seed must be >= 0; got {seed}")
    last: Exception | None = None
    for attempt in range(attempts):
        data = _candidate(seed, attempt)
        try:
            spec = parse_world(data, f"random:{seed}")
            layout(spec, f"random:{seed}")
            return spec
        except WorldSpecError as exc:
            last = exc
    raise RuntimeError(f"no valid world for random:{seed} in {attempts} attempts: {last}")

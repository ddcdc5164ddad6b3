"""From a :class:`~shoslif_sim.worlds.spec.WorldSpec` to geometry: cells, walls, centre line,
junction zones.

The route is laid out like a turtle walk.  Every corridor, junction, Z-connector and branch stub
becomes an axis-aligned *cell*; the floor is the union of the cells and the walls are the
boundary of that union.  The centre line runs through the middle of the corridors and rounds
each corner with a tangent arc of radius ``min(width_in, width_out) / 2``.  Each junction that
turns gets an approach zone (state A) and a turn zone (its own state, thesis Fig. 4.4).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from pydantic import ValidationError

from shoslif_sim.vocabulary import LZ, RZ, TURN_STATES, A, L, Pose2D, R, S

from .centerline import CentreLine
from .geometry import DIRS, EPS, Rect, add, turn_dir
from .spec import (
    CeilingAppearance,
    Corridor,
    FloorAppearance,
    Junction,
    WallAppearance,
    WorldSpec,
    WorldSpecError,
)

# state codes of the six-state model (thesis Fig. 4.4, Table B.1)
ROBOT_CLEARANCE_M = 0.60  # centre line to wall, at least: half the robot's width plus margin
END_ROOM_M = 2.0  # floor kept behind the start and beyond the end of an open route


@dataclass(frozen=True)
class CellAppearance:
    wall: WallAppearance
    floor: FloorAppearance
    ceiling: CeilingAppearance


@dataclass(frozen=True)
class Cell:
    """One rectangle of floor: a corridor piece, a junction, a Z connector or a branch stub."""

    rect: Rect
    kind: str  # corridor | junction | connector | branch
    segment: int  # index in route.segments
    wall_height_m: float
    appearance: CellAppearance
    axis: int  # heading index along which the cell runs
    train: bool = True


@dataclass(frozen=True)
class Wall:
    """A vertical wall quad from p0 to p1 (seen from the side its inward normal points to)."""

    p0: tuple[float, float]
    p1: tuple[float, float]
    normal: tuple[float, float]
    z0_m: float
    z1_m: float
    cell: int

    @property
    def length_m(self) -> float:
        return math.dist(self.p0, self.p1)


@dataclass(frozen=True)
class JunctionZone:
    """A junction along the route, with the arc-length intervals used for state labels."""

    index: int  # 0-based among junctions, in driving order
    segment: int
    type: str  # S L R LZ RZ T X
    turn: str  # the way the route leaves: L R S
    corner: int | None  # 1-based corner number (junctions that turn), else None
    s_approach: float  # start of state A
    s_enter: float  # entering the junction: start of the turn state
    s_exit: float  # leaving the junction
    s_clear: float  # end of the turn state (back to S)
    state: int  # state while turning (L, LZ, R, RZ) or S when going straight
    center: tuple[float, float]
    train: bool = True

    @property
    def turns(self) -> bool:
        return self.state != S


@dataclass
class Layout:
    spec: WorldSpec
    source: str
    cells: list[Cell]
    walls: list[Wall]
    centre: CentreLine
    zones: list[JunctionZone]
    start: Pose2D
    lights: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def closed(self) -> bool:
        return self.centre.closed

    @property
    def length_m(self) -> float:
        return self.centre.length_m

    @cached_property
    def bounds(self) -> tuple[float, float, float, float]:
        xs = [c.rect.x0 for c in self.cells] + [c.rect.x1 for c in self.cells]
        ys = [c.rect.y0 for c in self.cells] + [c.rect.y1 for c in self.cells]
        return min(xs), min(ys), max(xs), max(ys)

    @cached_property
    def _state_intervals(self) -> tuple[list[float], list[float], list[int]]:
        """Non-overlapping [start, end) intervals of the non-S states, within [0, length)."""
        rows = []
        L = self.length_m
        for z in self.zones:
            spans = [(z.s_enter, z.s_clear, z.state)]
            if z.turns:
                spans.insert(0, (z.s_approach, z.s_enter, A))
            for a, b, st in spans:
                if st == S or b <= a:
                    continue
                if self.closed:  # split at the loop's seam
                    a0 = a % L
                    b0 = a0 + (b - a)
                    if b0 > L:
                        rows += [(a0, L, st), (0.0, b0 - L, st)]
                    else:
                        rows.append((a0, b0, st))
                else:
                    rows.append((a, b, st))
        rows.sort()
        return [r[0] for r in rows], [r[1] for r in rows], [r[2] for r in rows]

    def state_at(self, s: float) -> int:
        """Teacher's state label at arc length ``s`` (S -> A -> turn state -> S)."""
        starts, ends, states = self._state_intervals
        q = s % self.length_m if self.closed else s
        k = bisect.bisect_right(starts, q) - 1
        if k >= 0 and q < ends[k]:
            return states[k]
        return S

    def states_near(self, s: float, margin_m: float) -> frozenset[int]:
        """The teacher's state labels within ``margin_m`` of arc length ``s`` (its own
        included): the states a frame's label could as well have been, had the zone's
        boundary been drawn that much earlier or later (teaching's ``transition_margin_m``)."""
        starts, ends, _ = self._state_intervals
        lo, hi = s - margin_m, s + margin_m
        out = {self.state_at(lo)}
        L = self.length_m
        shifts = (-L, 0.0, L) if self.closed else (0.0,)
        for p in (*starts, *ends):  # the state is constant between these breakpoints
            for shift in shifts:
                if lo < p + shift <= hi:
                    out.add(self.state_at(p + shift))
        return frozenset(out)

    def state_changes(self) -> list[float]:
        """The arc lengths within a lap (or the route) where the teacher's state changes, in
        order: every state interval's start and end."""
        starts, ends, _ = self._state_intervals
        return sorted({float(p) for p in (*starts, *ends)})

    def run_since_turn(self, s: float) -> float:
        """The arc length from the end of the last turn state (L, LZ, R, RZ) before ``s`` to
        ``s``: 0 in a turn state; on a loop counted back over the seam; on an open route
        without a turn before ``s``, ``s`` (the route's start counts as one)."""
        starts, ends, states = self._state_intervals
        L = self.length_m
        q = s % L if self.closed else s
        turns = [(a, e) for a, e, st in zip(starts, ends, states) if st in TURN_STATES]
        if any(a <= q < e for a, e in turns):
            return 0.0
        before = [e for _, e in turns if e <= q]
        if before:
            return float(q - max(before))
        if self.closed and turns:  # the last turn of the lap, before the seam
            return float(q + L - max(e for _, e in turns))
        return float(max(q, 0.0))

    def next_zone(self, s: float) -> tuple[JunctionZone | None, float]:
        """The junction being approached or passed at ``s`` and the distance to its entry."""
        best, best_d = None, math.inf
        for z in self.zones:
            for shift in (0.0, self.length_m) if self.closed else (0.0,):
                if z.s_clear + shift > s:
                    d = z.s_enter + shift - s
                    if d < best_d:
                        best, best_d = z, d
                    break
        return best, (best_d if best is not None else math.inf)

    def zone_at(self, s: float) -> JunctionZone | None:
        z, d = self.next_zone(s)
        if z is None:
            return None
        span = z.s_enter - (z.s_approach if z.turns else z.s_enter)
        return z if d <= span else None

    def train_at(self, s: float) -> bool:
        """Whether the route at ``s`` is in a part that training drives use (``train: true``)."""
        x, y, _ = self.centre.at(s + 0.01)
        for c in self.cells:
            if c.rect.contains(x, y) and c.kind != "branch":
                return c.train
        return True

    def on_floor(self, x: float, y: float, margin: float = 0.0) -> bool:
        return any(c.rect.contains(x, y, margin) for c in self.cells)


def _merge(base, override: dict | None, model, field_name: str, source: str):
    if not override:
        return base
    try:
        return model.model_validate({**base.model_dump(), **override})
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err["loc"])
        raise WorldSpecError(
            source,
            f"{field_name}.{loc}" if loc else field_name,
            err["msg"].removeprefix("Value error, "),
        ) from None


def _appearance(spec: WorldSpec, item, fname: str, source: str) -> CellAppearance:
    ov = getattr(item, "appearance", None)
    ap = spec.appearance
    if ov is None:
        return CellAppearance(ap.wall, ap.floor, ap.ceiling)
    return CellAppearance(
        _merge(ap.wall, ov.wall, WallAppearance, f"{fname}.appearance.wall", source),
        _merge(ap.floor, ov.floor, FloorAppearance, f"{fname}.appearance.floor", source),
        _merge(ap.ceiling, ov.ceiling, CeilingAppearance, f"{fname}.appearance.ceiling", source),
    )


def _seg_name(i: int, item) -> str:
    return f"route.segments[{i}].{'corridor' if hasattr(item, 'corridor') else 'junction'}"


class _Turtle:
    """Walks the route, emitting cells and centre-line vertices."""

    def __init__(self, spec: WorldSpec, source: str, lengths: dict[int, float]):
        self.spec, self.source, self.lengths = spec, source, lengths
        st = spec.start
        self.p = (st.x_m, st.y_m)
        self.k = int(round(st.yaw_deg / 90.0)) % 4
        self.cells: list[Cell] = []
        self.vertices: list[tuple[float, float]] = [self.p]
        self.radii: list[float] = [0.0]
        self.events: list[dict] = []  # per junction: entry/exit points, for the zones
        self.auto_dirs: dict[int, int] = {}

    def widths(self, i: int) -> tuple[float, float]:
        """Width of the corridor before segment ``i`` and of the one after it."""
        segs = self.spec.route.segments
        d = self.spec.defaults.width_m

        def width(item):
            return (item.corridor.width_m or d) if hasattr(item, "corridor") else None

        before = after = None
        n = len(segs)
        for j in range(1, n + 1):
            idx = i - j
            if idx < 0 and not self.spec.route.closed:
                break
            w = width(segs[idx % n])
            if w is not None:
                before = w
                break
        for j in range(1, n + 1):
            idx = i + j
            if idx >= n and not self.spec.route.closed:
                break
            w = width(segs[idx % n])
            if w is not None:
                after = w
                break
        before = before or d
        return before, after or before

    def height(self, i: int) -> float:
        segs = self.spec.route.segments
        n = len(segs)
        for j in range(0, n):
            idx = i - j
            if idx < 0 and not self.spec.route.closed:
                break
            item = segs[idx % n]
            if hasattr(item, "corridor") and item.corridor.wall_height_m:
                return item.corridor.wall_height_m
            if hasattr(item, "corridor"):
                break
        return self.spec.defaults.wall_height_m

    def cell(self, rect: Rect, kind: str, i: int, ap: CellAppearance, axis: int, train: bool):
        self.cells.append(Cell(rect, kind, i, self.height(i), ap, axis, train))

    def corner(self, c, r: float):
        self.vertices.append(c)
        self.radii.append(r)

    def corridor(self, i: int, c: Corridor, ap: CellAppearance):
        w = c.width_m or self.spec.defaults.width_m
        length = self.lengths.get(i, 0.0) if c.length_m == "auto" else c.length_m
        if c.length_m == "auto":
            self.auto_dirs[i] = self.k
        if length > EPS:
            self.cell(
                Rect.from_entry(self.p, self.k, length, w), "corridor", i, ap, self.k, c.train
            )
        self.p = add(self.p, self.k, length)

    def _stub(self, i, j: Junction, ap, side_k: int, start, width: float):
        length = j.branch_length_m or self.spec.defaults.branch_length_m
        self.cell(Rect.from_entry(start, side_k, length, width), "branch", i, ap, side_k, j.train)

    def junction(self, i: int, j: Junction, ap: CellAppearance):
        w_in, w_out = self.widths(i)
        p0, k0 = self.p, self.k
        fname = _seg_name(i, self.spec.route.segments[i])
        if j.type == "S":
            self.events.append(dict(i=i, j=j, entry=p0, exit=p0, center=p0))
            return
        if j.type in ("LZ", "RZ"):
            t1, t2 = ("L", "R") if j.type == "LZ" else ("R", "L")
            wj = j.jog_width_m or w_in
            lc = j.offset_m - w_in / 2 - w_out / 2
            if lc < -EPS:
                raise WorldSpecError(
                    self.source,
                    f"{fname}.offset_m",
                    f"must be at least (width in + width out) / 2 = "
                    f"{(w_in + w_out) / 2:.3f} m; got {j.offset_m} m",
                )
            self.cell(Rect.from_entry(p0, k0, wj, w_in), "junction", i, ap, k0, j.train)
            c1 = add(p0, k0, wj / 2)
            k1 = turn_dir(k0, t1)
            self.corner(c1, min(wj, w_in) / 2)
            p1 = add(c1, k1, w_in / 2)
            if lc > EPS:
                self.cell(Rect.from_entry(p1, k1, lc, wj), "connector", i, ap, k1, j.train)
            p2 = add(p1, k1, max(lc, 0.0))
            self.cell(Rect.from_entry(p2, k1, w_out, wj), "junction", i, ap, k1, j.train)
            c2 = add(p2, k1, w_out / 2)
            self.corner(c2, min(w_out, wj) / 2)
            self.k = turn_dir(k1, t2)
            self.p = add(c2, self.k, wj / 2)
            center = ((c1[0] + c2[0]) / 2, (c1[1] + c2[1]) / 2)
            self.events.append(dict(i=i, j=j, entry=p0, exit=self.p, center=center))
            return
        # L, R, T, X: one junction cell, entered at p0
        turn = j.turn
        exits = {"L": {"L"}, "R": {"R"}, "T": {turn, j.branch}, "X": {"L", "R", "S"}}[j.type]
        if turn in ("L", "R"):
            depth = w_out
        else:
            depth = j.branch_width_m or w_in
        self.cell(Rect.from_entry(p0, k0, depth, w_in), "junction", i, ap, k0, j.train)
        centre = add(p0, k0, depth / 2)
        for side in sorted(exits - {turn}):
            if side == "S":
                self._stub(i, j, ap, k0, add(p0, k0, depth), j.branch_width_m or w_in)
            else:
                sk = turn_dir(k0, side)
                self._stub(i, j, ap, sk, add(centre, sk, w_in / 2), j.branch_width_m or depth)
        if turn == "S":
            self.p = add(p0, k0, depth)
        else:
            self.corner(centre, min(depth, w_in) / 2)
            self.k = turn_dir(k0, turn)
            self.p = add(centre, self.k, w_in / 2)
        self.events.append(dict(i=i, j=j, entry=p0, exit=self.p, center=centre))

    def run(self):
        segs = self.spec.route.segments
        open_route = not self.spec.route.closed
        if open_route:  # room behind the start, so the robot does not start against a wall
            w0 = (
                self.widths(0)[1]
                if hasattr(segs[0], "junction")
                else (segs[0].corridor.width_m or self.spec.defaults.width_m)
            )
            back = (self.k + 2) % 4
            ap = _appearance(
                self.spec,
                segs[0].corridor if hasattr(segs[0], "corridor") else segs[0].junction,
                _seg_name(0, segs[0]),
                self.source,
            )
            self.cell(
                Rect.from_entry(self.p, back, END_ROOM_M, w0), "corridor", 0, ap, self.k, False
            )
        for i, item in enumerate(segs):
            fname = _seg_name(i, item)
            if hasattr(item, "corridor"):
                self.corridor(
                    i, item.corridor, _appearance(self.spec, item.corridor, fname, self.source)
                )
            else:
                self.junction(
                    i, item.junction, _appearance(self.spec, item.junction, fname, self.source)
                )
        if open_route:  # and beyond the end
            last = len(segs) - 1
            w1 = (
                self.widths(last)[0]
                if hasattr(segs[last], "junction")
                else (segs[last].corridor.width_m or self.spec.defaults.width_m)
            )
            self.cell(
                Rect.from_entry(self.p, self.k, END_ROOM_M, w1),
                "corridor",
                last,
                self.cells[-1].appearance,
                self.k,
                False,
            )
        return self


def _solve_auto(spec: WorldSpec, source: str) -> dict[int, float]:
    """Lengths of the ``auto`` corridors that close a loop (at most one per axis)."""
    segs = spec.route.segments
    autos = [
        i
        for i, it in enumerate(segs)
        if hasattr(it, "corridor") and it.corridor.length_m == "auto"
    ]
    if not autos:
        return {}
    if not spec.route.closed:
        raise WorldSpecError(
            source,
            f"route.segments[{autos[0]}].corridor.length_m",
            "'auto' closes a loop; an open route needs explicit lengths",
        )
    t = _Turtle(spec, source, {}).run()
    dirs = [t.auto_dirs[i] for i in autos]
    axes = [d % 2 for d in dirs]
    if len(autos) > 2 or len(set(axes)) != len(axes):
        raise WorldSpecError(
            source,
            f"route.segments[{autos[-1]}].corridor.length_m",
            "at most two 'auto' lengths, on perpendicular corridors",
        )
    st = spec.start
    resid = np.array([st.x_m - t.p[0], st.y_m - t.p[1]])
    mat = np.array([DIRS[d] for d in dirs]).T
    sol, *_ = np.linalg.lstsq(mat, resid, rcond=None)
    out = {}
    for i, length in zip(autos, sol):
        if length <= 0.5:
            raise WorldSpecError(
                source,
                f"route.segments[{i}].corridor.length_m",
                f"'auto' would need length {length:.2f} m to close the loop; "
                "expected a positive length (> 0.5 m): lengthen the other "
                "corridors",
            )
        out[i] = float(length)
    return out


def _boundary_walls(cells: list[Cell]) -> list[Wall]:
    """Walls = the boundary of the union of cells (edges not shared with a neighbour)."""
    walls: list[Wall] = []
    for ci, c in enumerate(cells):
        r = c.rect
        # (fixed coordinate, axis of the edge, range, inward normal, neighbour test)
        edges = (
            ("x", r.x0, (r.y0, r.y1), (1.0, 0.0)),
            ("x", r.x1, (r.y0, r.y1), (-1.0, 0.0)),
            ("y", r.y0, (r.x0, r.x1), (0.0, 1.0)),
            ("y", r.y1, (r.x0, r.x1), (0.0, -1.0)),
        )
        for axis, fixed, (a, b), normal in edges:
            covered: list[tuple[float, float, float]] = []
            for oj, o in enumerate(cells):
                if oj == ci:
                    continue
                q = o.rect
                if axis == "x":
                    touches = abs((q.x1 if normal[0] > 0 else q.x0) - fixed) < 1e-6
                    lo, hi = max(a, q.y0), min(b, q.y1)
                else:
                    touches = abs((q.y1 if normal[1] > 0 else q.y0) - fixed) < 1e-6
                    lo, hi = max(a, q.x0), min(b, q.x1)
                if touches and hi - lo > 1e-6:
                    covered.append((lo, hi, o.wall_height_m))
            covered.sort()
            pos = a
            pieces: list[tuple[float, float, float, float]] = []  # (lo, hi, z0, z1)
            for lo, hi, h in covered:
                if lo > pos + 1e-6:
                    pieces.append((pos, lo, 0.0, c.wall_height_m))
                if h < c.wall_height_m - 1e-6:  # soffit above a lower neighbour
                    pieces.append((max(lo, pos), hi, h, c.wall_height_m))
                pos = max(pos, hi)
            if b > pos + 1e-6:
                pieces.append((pos, b, 0.0, c.wall_height_m))
            for lo, hi, z0, z1 in pieces:
                if axis == "x":
                    p0, p1 = (fixed, lo), (fixed, hi)
                else:
                    p0, p1 = (lo, fixed), (hi, fixed)
                # order the endpoints so that, seen from inside, p0 is on the left
                # (counter-clockwise winding for the renderer)
                if (p1[0] - p0[0]) * normal[1] - (p1[1] - p0[1]) * normal[0] > 0:
                    p0, p1 = p1, p0
                walls.append(Wall(p0, p1, normal, z0, z1, ci))
    return walls


def _lights(cells: list[Cell]) -> np.ndarray:
    """Ceiling light positions: along each cell's axis every ``light_spacing_m``."""
    pts = []
    for c in cells:
        sp = c.appearance.ceiling.light_spacing_m
        r = c.rect
        along_x = c.axis % 2 == 0
        length = (r.x1 - r.x0) if along_x else (r.y1 - r.y0)
        n = max(1, int(round(length / sp)))
        for t in (np.arange(n) + 0.5) / n:
            if along_x:
                pts.append((r.x0 + t * length, (r.y0 + r.y1) / 2, c.wall_height_m - 0.02))
            else:
                pts.append(((r.x0 + r.x1) / 2, r.y0 + t * length, c.wall_height_m - 0.02))
    return np.array(pts, dtype=float).reshape(-1, 3)


def _wall_clearance(centre: CentreLine, walls: list[Wall]) -> tuple[float, float]:
    """Smallest distance from the centre line to a wall, and where (arc length)."""
    if not walls:
        return math.inf, 0.0
    pts = centre.xy[::5]
    p0 = np.array([w.p0 for w in walls if w.z0_m < 0.5])
    p1 = np.array([w.p1 for w in walls if w.z0_m < 0.5])
    d = p1 - p0
    L2 = np.maximum((d**2).sum(1), 1e-12)
    t = np.clip(((pts[:, None, :] - p0[None]) * d[None]).sum(-1) / L2, 0, 1)
    q = p0[None] + t[..., None] * d[None]
    dist = np.sqrt(((pts[:, None, :] - q) ** 2).sum(-1)).min(1)
    i = int(np.argmin(dist))
    return float(dist[i]), float(centre.s[::5][i])


def layout(spec: WorldSpec, source: str = "<world>") -> Layout:
    """Lay out a world: validate that it closes, does not overlap and fits the robot."""
    lengths = _solve_auto(spec, source)
    t = _Turtle(spec, source, lengths).run()
    segs = spec.route.segments
    st = spec.start
    k0 = int(round(st.yaw_deg / 90.0)) % 4
    if spec.route.closed:
        gap = math.dist(t.p, (st.x_m, st.y_m))
        if gap > 1e-6 or t.k != k0:
            raise WorldSpecError(
                source,
                "route.segments",
                f"a closed route must end where it starts, facing the start direction: it ends at "
                f"({t.p[0]:.2f}, {t.p[1]:.2f}) heading {t.k * 90} deg, {gap:.2f} m from the start "
                f"({st.x_m:.2f}, {st.y_m:.2f}) heading {k0 * 90} deg",
            )
    # cells must not overlap (a corridor crossing another needs an X junction)
    for a in range(len(t.cells)):
        for b in range(a + 1, len(t.cells)):
            if t.cells[a].rect.overlap_area(t.cells[b].rect) > 1e-6:
                ia, ib = t.cells[a].segment, t.cells[b].segment
                raise WorldSpecError(
                    source,
                    _seg_name(ib, segs[ib]),
                    f"overlaps {_seg_name(ia, segs[ia])} ({t.cells[a].kind} and {t.cells[b].kind}"
                    f" cells); expected corridors that meet only at junctions",
                )
    verts, radii = list(t.vertices), list(t.radii)
    if spec.route.closed:
        verts.append(verts[0])
    else:
        verts.append(t.p)
    radii.append(0.0)
    # drop repeated vertices (zero-length pieces)
    v2, r2 = [verts[0]], [radii[0]]
    for v, r in zip(verts[1:], radii[1:]):
        if math.dist(v, v2[-1]) > 1e-9:
            v2.append(v)
            r2.append(r)
    if len(v2) < 2:
        raise WorldSpecError(
            source, "route.segments", "the route has no length; expected at least one corridor"
        )
    centre = CentreLine(v2, r2, closed=spec.route.closed)
    walls = _boundary_walls(t.cells)
    if spec.surface == "walls":
        clear, s_at = _wall_clearance(centre, walls)
        if clear < ROBOT_CLEARANCE_M:
            raise WorldSpecError(
                source,
                "route.segments",
                f"the centre line passes {clear:.2f} m from a wall at s = "
                f"{s_at:.1f} m; the robot needs {ROBOT_CLEARANCE_M} m: widen "
                "the corridors there",
            )
    zones = _zones(spec, t.events, centre)
    start = Pose2D(st.x_m, st.y_m, math.radians(k0 * 90.0))
    return Layout(spec, source, t.cells, walls, centre, zones, start, _lights(t.cells))


def _zones(spec: WorldSpec, events: list[dict], centre: CentreLine) -> list[JunctionZone]:
    state_of = {"L": L, "R": R, "LZ": LZ, "RZ": RZ}
    zones = []
    corner = 0
    s_hint = 0.0
    for n, ev in enumerate(events):
        j: Junction = ev["j"]
        s_enter = float(centre.project(*ev["entry"], s_hint=s_hint).s_m)
        s_exit = float(centre.project(*ev["exit"], s_hint=s_enter).s_m)
        if centre.closed and s_exit < s_enter - 1e-6:
            s_exit += centre.length_m
        s_hint = s_exit
        if j.type in state_of:
            state = state_of[j.type]
        elif j.turn in ("L", "R"):
            state = state_of[j.turn]
        else:
            state = S
        if state != S:
            corner += 1
        zones.append(
            dict(
                index=n,
                segment=ev["i"],
                type=j.type,
                turn=j.type if j.type in ("LZ", "RZ") else (j.turn or "S"),
                corner=corner if state != S else None,
                s_enter=s_enter,
                s_exit=s_exit,
                state=state,
                center=ev["center"],
                train=j.train,
            )
        )
    out = []
    for n, z in enumerate(zones):
        prev = zones[n - 1] if n > 0 else (zones[-1] if centre.closed and len(zones) > 1 else None)
        prev_clear = -math.inf
        if prev is not None:
            prev_clear = prev["s_exit"] + spec.route.exit_m
            if prev is zones[-1] and n == 0:
                prev_clear -= centre.length_m
        s_app = max(z["s_enter"] - spec.route.approach_m, prev_clear)
        s_clear = z["s_exit"] + spec.route.exit_m
        if not centre.closed:
            s_clear = min(s_clear, centre.length_m)
        out.append(
            JunctionZone(
                z["index"],
                z["segment"],
                z["type"],
                z["turn"],
                z["corner"],
                s_app if z["state"] != S else z["s_enter"],
                z["s_enter"],
                z["s_exit"],
                s_clear,
                z["state"],
                z["center"],
                z["train"],
            )
        )
    return out

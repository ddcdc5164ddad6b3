"""The route's centre line: straight pieces joined by circular arcs, parametrised by arc length.

The teacher follows it (pure pursuit), the env measures progress, lateral offset and heading
error against it, and the junction zones are intervals of its arc length ``s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .geometry import wrap_angle


@dataclass(frozen=True)
class Projection:
    """Where a point lies relative to the centre line."""

    s_m: float  # arc length of the closest point, in [0, length) for a loop
    lateral_m: float  # signed distance, positive = left of the direction of travel
    path_yaw_rad: float  # direction of travel at the closest point
    distance_m: float  # unsigned distance to the closest point


class CentreLine:
    """A polyline with rounded corners.

    ``vertices`` are the corners of the ideal polyline (the first and last are its ends; for a
    loop they coincide) and ``radii[i]`` rounds interior vertex ``i`` with a tangent arc.
    """

    def __init__(self, vertices, radii, closed: bool, ds_m: float = 0.02):
        v = [tuple(map(float, p)) for p in vertices]
        if len(v) < 2:
            raise ValueError("a centre line needs at least two vertices")
        self.closed = bool(closed)
        self.pieces: list[tuple] = []  # (kind, s0, length, params)
        s = 0.0
        prev = v[0]
        for i in range(1, len(v)):
            p = v[i]
            if i < len(v) - 1 and radii[i] > 0:
                a, b = np.subtract(p, v[i - 1]), np.subtract(v[i + 1], p)
                ua, ub = a / np.linalg.norm(a), b / np.linalg.norm(b)
                cross = ua[0] * ub[1] - ua[1] * ub[0]
                theta = math.atan2(cross, float(ua @ ub))  # signed turn angle
                t = radii[i] * math.tan(abs(theta) / 2)
                t_in = (p[0] - ua[0] * t, p[1] - ua[1] * t)
                t_out = (p[0] + ub[0] * t, p[1] + ub[1] * t)
                s = self._line(prev, t_in, s)
                sign = 1.0 if theta > 0 else -1.0
                normal = (-ua[1] * sign, ua[0] * sign)
                centre = (t_in[0] + normal[0] * radii[i], t_in[1] + normal[1] * radii[i])
                a0 = math.atan2(t_in[1] - centre[1], t_in[0] - centre[0])
                length = radii[i] * abs(theta)
                self.pieces.append(("arc", s, length, (centre, radii[i], a0, sign * abs(theta))))
                s += length
                prev = t_out
            else:
                s = self._line(prev, p, s)
                prev = p
        self.length_m = s
        self._starts = np.array([pc[1] for pc in self.pieces])
        n = max(2, int(math.ceil(s / ds_m)) + 1)
        self.s = np.linspace(0.0, s, n, endpoint=not closed) if closed else np.linspace(0.0, s, n)
        xy = np.array([self._eval(si)[:2] for si in self.s])
        self.xy = xy
        self._x, self._y = np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1])
        self.ds_m = float(self.s[1] - self.s[0])

    def _line(self, a, b, s: float) -> float:
        length = math.dist(a, b)
        if length > 1e-9:
            yaw = math.atan2(b[1] - a[1], b[0] - a[0])
            self.pieces.append(("line", s, length, (a, yaw)))
        return s + length

    def _eval(self, s: float) -> tuple[float, float, float]:
        idx = int(np.searchsorted(self._starts, s, side="right")) - 1
        kind, s0, length, prm = self.pieces[max(0, idx)]
        u = min(max(s - s0, 0.0), length)
        if kind == "line":
            (ax, ay), yaw = prm
            return ax + math.cos(yaw) * u, ay + math.sin(yaw) * u, yaw
        centre, r, a0, dtheta = prm
        sign = 1.0 if dtheta > 0 else -1.0
        ang = a0 + sign * u / r
        return (
            centre[0] + r * math.cos(ang),
            centre[1] + r * math.sin(ang),
            wrap_angle(ang + sign * math.pi / 2),
        )

    def wrap_s(self, s: float) -> float:
        return s % self.length_m if self.closed else min(max(s, 0.0), self.length_m)

    def at(self, s: float) -> tuple[float, float, float]:
        """(x, y, yaw) of the centre line at arc length ``s`` (wrapped on a loop, clamped on a
        path)."""
        return self._eval(self.wrap_s(s))

    def project(
        self, x: float, y: float, s_hint: float | None = None, window_m: float = 8.0
    ) -> Projection:
        """Closest point of the centre line to (x, y); searched near ``s_hint`` when given."""
        n = len(self.s)
        j = -1
        if s_hint is not None and window_m * 2 < self.length_m:
            c = int(round(self.wrap_s(s_hint) / self.ds_m))
            w = int(window_m / self.ds_m) + 1
            lo, hi = c - w, c + w + 1
            if self.closed and (lo < 0 or hi > n):
                idx = np.arange(lo, hi) % n
                dx, dy = self._x[idx] - x, self._y[idx] - y
            else:
                lo, hi = max(lo, 0), min(hi, n)
                idx = None
                dx, dy = self._x[lo:hi] - x, self._y[lo:hi] - y
            d2 = dx * dx + dy * dy
            k = int(d2.argmin())
            if d2[k] <= (window_m / 2) ** 2:
                j = int(idx[k]) if idx is not None else lo + k
        if j < 0:  # no hint, or lost: search everywhere
            dx, dy = self._x - x, self._y - y
            j = int((dx * dx + dy * dy).argmin())
        s = self._refine(x, y, float(self.s[j]))
        px, py, yaw = self._eval(s)
        dx, dy = x - px, y - py
        lateral = -math.sin(yaw) * dx + math.cos(yaw) * dy
        return Projection(s, lateral, yaw, math.hypot(dx, dy))

    def _closest_on(self, k: int, x: float, y: float) -> tuple[float, float, bool, bool]:
        """(arc length, squared distance, clamped at start, clamped at end) on piece ``k``."""
        kind, s0, length, prm = self.pieces[k]
        if kind == "line":
            (ax, ay), yaw = prm
            u = (x - ax) * math.cos(yaw) + (y - ay) * math.sin(yaw)
        else:
            centre, r, a0, dtheta = prm
            ang = math.atan2(y - centre[1], x - centre[0])
            u = ((ang - a0) * (1 if dtheta > 0 else -1)) % (2 * math.pi) * r
            if u > length:  # beyond the arc's end: the nearer end
                u = length if (u - length) < (2 * math.pi * r - u) else 0.0
        at_start, at_end = u <= 0.0, u >= length
        u = min(max(u, 0.0), length)
        px, py, _ = self._eval(s0 + u)
        return s0 + u, (x - px) ** 2 + (y - py) ** 2, at_start, at_end

    def _refine(self, x: float, y: float, s: float) -> float:
        """Exact closest point: on the piece of the sampled point, or its neighbour."""
        m = len(self.pieces)
        i = int(np.searchsorted(self._starts, s, side="right")) - 1
        best, best_d, at_start, at_end = self._closest_on(i, x, y)
        for nb, flag in ((i - 1, at_start), (i + 1, at_end)):
            if not flag:
                continue
            if not self.closed and not (0 <= nb < m):
                continue
            cand, d, _, _ = self._closest_on(nb % m, x, y)
            if d < best_d:
                best, best_d = cand, d
        return self.wrap_s(best) if self.closed else best

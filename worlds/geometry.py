"""Small planar geometry shared by the world, the robot backends and the teacher."""

from __future__ import annotations

import math
from dataclasses import dataclass

# rectilinear headings: 0 = +x (east), 1 = +y (north), 2 = -x, 3 = -y
DIRS = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))
EPS = 1e-7


def wrap_angle(a: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def turn_dir(k: int, turn: str) -> int:
    """Heading index after turning L (+90 deg), R (-90 deg) or S from heading index ``k``."""
    return (k + {"L": 1, "R": -1, "S": 0}[turn]) % 4


def add(p, k: int, dist: float) -> tuple[float, float]:
    """The point ``dist`` metres from ``p`` along heading index ``k``."""
    return (p[0] + DIRS[k][0] * dist, p[1] + DIRS[k][1] * dist)


@dataclass(frozen=True)
class Rect:
    """An axis-aligned rectangle [x0, x1] x [y0, y1]."""

    x0: float
    y0: float
    x1: float
    y1: float

    @staticmethod
    def from_entry(p, k: int, length: float, width: float) -> Rect:
        """Rectangle entered at the midpoint ``p`` of a side, extending ``length`` along ``k``."""
        q = add(p, k, length)
        perp = (k + 1) % 4
        a, b = add(p, perp, width / 2), add(q, perp, -width / 2)
        return Rect(min(a[0], b[0]), min(a[1], b[1]), max(a[0], b[0]), max(a[1], b[1]))

    @property
    def area(self) -> float:
        return (self.x1 - self.x0) * (self.y1 - self.y0)

    def overlap_area(self, o: Rect) -> float:
        w = min(self.x1, o.x1) - max(self.x0, o.x0)
        h = min(self.y1, o.y1) - max(self.y0, o.y0)
        return w * h if (w > EPS and h > EPS) else 0.0

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        return (self.x0 - margin <= x <= self.x1 + margin) and (
            self.y0 - margin <= y <= self.y1 + margin
        )

    @property
    def center(self) -> tuple[float, float]:
        return ((self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2)

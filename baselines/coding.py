"""The output coding of ALVINN and ROBIN (thesis sections 2.7 and 4.6, Figs. 2.18 and 4.14).

A corrected heading is coded over ``n_outputs`` units ``spacing_deg`` apart, unit i standing for
``(i - (n_outputs - 1) / 2) * spacing_deg`` (21 units: -20 ... 20 degrees, unit 11 of the thesis
is 0 degrees).  The target of unit i is ALVINN's Gaussian ``exp(-d_i^2 / width)``, where d_i is
the distance from the heading to unit i in units (Pomerleau used width 10: a standard deviation
of sqrt(5) = 2.24 units, 4.5 degrees at 2 degree spacing).  Headings beyond the outermost units
are clipped to them (a network cannot say more).

The heading is read from a vector of outputs as "the peak of a Gaussian fit to the outputs":
the least-squares fit of ``a * exp(-d_i(mu)^2 / width)`` (the target's shape, free amplitude a
and peak mu) over all units.  For a fixed mu the best a is <o, g(mu)> / <g(mu), g(mu)>, so the
fit maximises <o, g(mu)> / |g(mu)| over mu: a grid search of 0.25 units, refined by a parabola
through the best grid point and its neighbours.  A noise-free target decodes to its heading.
"""

from __future__ import annotations

import numpy as np

ALVINN_WIDTH = 10.0  # exp(-d^2 / 10), d in output units (Pomerleau's ALVINN)


class GaussianCode:
    """Gaussian coding of the corrected heading over ``n_outputs`` units ``spacing_deg`` apart."""

    def __init__(
        self,
        n_outputs: int = 21,
        spacing_deg: float = 2.0,
        width: float = ALVINN_WIDTH,
        grid_step: float = 0.25,
    ):
        if int(n_outputs) < 3:
            raise ValueError(f"n_outputs must be at least 3; got {n_outputs}")
        if not spacing_deg > 0 or not width > 0 or not grid_step > 0:
            raise ValueError(
                f"spacing_deg, width and grid_step must be > 0; got "
                f"{spacing_deg}, {width}, {grid_step}"
            )
        self.n_outputs = int(n_outputs)
        self.spacing_deg = float(spacing_deg)
        self.width = float(width)
        self.grid_step = float(grid_step)
        half = (self.n_outputs - 1) / 2
        self.units = np.arange(self.n_outputs, dtype=np.float64) - half  # unit positions
        # candidate peaks: the units' span plus a margin of three units each side
        self._grid = np.arange(-half - 3, half + 3 + 1e-9, self.grid_step)
        G = self._shape(self._grid)  # (M, K)
        self._Gn = (G / np.linalg.norm(G, axis=1, keepdims=True)).T  # (K, M)

    @property
    def centres_deg(self) -> np.ndarray:
        """The heading each output unit stands for, in degrees."""
        return self.units * self.spacing_deg

    @property
    def range_deg(self) -> tuple[float, float]:
        return float(self.centres_deg[0]), float(self.centres_deg[-1])

    def _shape(self, mu_units: np.ndarray) -> np.ndarray:
        d = np.asarray(mu_units, dtype=np.float64)[..., None] - self.units
        return np.exp(-d * d / self.width)

    def encode(self, heading_deg) -> np.ndarray:
        """(n,) headings in degrees -> (n, n_outputs) Gaussian targets (clipped to the range)."""
        h = np.asarray(heading_deg, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(h)):
            raise ValueError("headings contain NaN or infinity")
        lo, hi = self.range_deg
        return self._shape(np.clip(h, lo, hi) / self.spacing_deg)

    def decode_one(self, outputs: np.ndarray) -> float:
        """The heading (deg) of one output vector, as :meth:`decode` (the lean path of a robot:
        one matrix-vector product, the rest in scalars)."""
        score = np.asarray(outputs, dtype=np.float64) @ self._Gn
        j = min(max(int(score.argmax()), 1), len(self._grid) - 2)
        s0, s1, s2 = float(score[j - 1]), float(score[j]), float(score[j + 1])
        den = s0 - 2.0 * s1 + s2
        off = min(max(0.5 * (s0 - s2) / den, -1.0), 1.0) if den < 0 else 0.0
        return (float(self._grid[j]) + off * self.grid_step) * self.spacing_deg

    def decode(self, outputs) -> np.ndarray:
        """(n, n_outputs) or (n_outputs,) outputs -> heading(s) in degrees: the peak of the
        least-squares Gaussian fit (section 2.7)."""
        o = np.asarray(outputs, dtype=np.float64)
        single = o.ndim == 1
        o = np.atleast_2d(o)
        if o.shape[1] != self.n_outputs:
            raise ValueError(f"expected {self.n_outputs} outputs; got {o.shape[1]}")
        score = o @ self._Gn  # <o, g(mu)> / |g(mu)|, (n, M)
        j = np.clip(np.argmax(score, axis=1), 1, len(self._grid) - 2)
        rows = np.arange(len(o))
        s0, s1, s2 = score[rows, j - 1], score[rows, j], score[rows, j + 1]
        den = s0 - 2 * s1 + s2
        with np.errstate(divide="ignore", invalid="ignore"):
            off = np.where(den < 0, 0.5 * (s0 - s2) / den, 0.0)
        mu = self._grid[j] + np.clip(off, -1.0, 1.0) * self.grid_step
        out = mu * self.spacing_deg
        return out[0] if single else out

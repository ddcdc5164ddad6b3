"""Flat (tree-less) nearest-neighbour search, in image space or in MEF space (Table 2.4).

The reference the tree is measured against: a linear scan over all n learned samples, with
squared distances as ``||y||^2 - 2 y . x`` (one matrix-vector product per query).
"""

from __future__ import annotations

import numpy as np

from .features import choose_m, mef


class FlatSearch:
    """Exact nearest neighbour by a linear scan (numpy), in image space or in MEF space."""

    def __init__(
        self, X: np.ndarray, basis: np.ndarray | None = None, mean: np.ndarray | None = None
    ):
        self.basis, self.mean = basis, mean
        Y = X if basis is None else (X - mean) @ basis
        self.Y = np.ascontiguousarray(Y, dtype=np.float32)
        self.sq = (self.Y.astype(np.float64) ** 2).sum(1)

    def query(self, x: np.ndarray) -> int:
        y = x if self.basis is None else (x - self.mean) @ self.basis
        return int(np.argmin(self.sq - 2.0 * (self.Y @ y.astype(np.float32))))

    def batch(self, Q: np.ndarray, block: int = 512) -> np.ndarray:
        Qy = Q if self.basis is None else (Q - self.mean) @ self.basis
        out = np.empty(len(Q), np.int64)
        for a in range(0, len(Q), block):
            q = np.ascontiguousarray(Qy[a : a + block], dtype=np.float32)
            out[a : a + block] = np.argmin(self.sq[:, None] - 2.0 * (self.Y @ q.T), axis=0)
        return out


def mef_basis(
    X: np.ndarray, tau: float = 0.05, max_m: int = 300, max_rows: int = 20000, seed: int = 0
):
    """The MEF basis (m chosen by criterion 2.5, at most ``max_m``) of the flat MEF search."""
    rng = np.random.default_rng(seed)
    rows = X if len(X) <= max_rows else X[np.sort(rng.choice(len(X), max_rows, replace=False))]
    e = mef(rows, n_components=min(len(rows), X.shape[1]))
    m = choose_m(e.values, e.total_variance, tau, 1, max_m)
    return e.mean.astype(np.float32), e.vectors[:, :m].astype(np.float32), m

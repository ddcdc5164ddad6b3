"""Automatic feature derivation (thesis section 2.3): MEF, MDF through the DKL projection.

* MEF (section 2.3.2): eigenvectors of the sample scatter matrix ``S = U U^t / n`` (2.6).  When
  there are fewer samples than dimensions (n < d) the n x n Gram matrix ``U^t U`` is used: an
  eigenvector ``w`` of it gives the eigenvector ``v = U w`` of ``U U^t`` with the same
  eigenvalue.  (Here rows are samples, so ``U`` is n x d and the Gram matrix is ``U U^t``.)
* MDF (sections 2.3.3-2.3.4): the DKL projection ``Z = W^t V^t X``: the Karhunen-Loeve
  projection to m dimensions, m chosen by the variation criterion (2.5) within [c, s - c],
  then discriminant analysis by simultaneous diagonalisation of the within-class and
  between-class scatter matrices, which maximises (2.8) and (2.9).
* Class labels for a continuous output: bins of the heading (the thesis's 5 degree classes) or
  clusters of the outputs ("virtual labels"), and hierarchical labels b1.b2...bt (2.4.4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Eigen:
    mean: np.ndarray  # (d,)
    vectors: np.ndarray  # (d, k), unit columns, by decreasing eigenvalue
    values: np.ndarray  # (k,)
    total_variance: float  # trace of the scatter matrix


def _sign_fix(v: np.ndarray) -> np.ndarray:
    """Make each column's largest-magnitude entry positive (a deterministic sign)."""
    idx = np.argmax(np.abs(v), axis=0)
    signs = np.sign(v[idx, np.arange(v.shape[1])])
    signs[signs == 0] = 1
    return v * signs


def mef(X: np.ndarray, n_components: int | None = 1, method: str = "auto") -> Eigen:
    """The most expressive features of the rows of ``X`` (n x d), eq. (2.6).

    ``method``: ``gram`` (eigenvectors of the n x n Gram matrix, section 2.3.2), ``cov``
    (of the d x d scatter matrix) or ``auto`` (``gram`` when n < d).
    """
    X = np.asarray(X, dtype=np.float64)
    n, d = X.shape
    mean = X.mean(axis=0)
    U = X - mean
    total = float((U * U).sum() / n)
    kmax = min(n, d)
    k = kmax if n_components is None else min(int(n_components), kmax)
    if method == "auto":
        method = "gram" if n < d else "cov"
    if method == "gram":
        G = U @ U.T / n  # n x n, same non-zero spectrum
        vals, w = np.linalg.eigh(G)
        order = np.argsort(vals)[::-1][:k]
        vals, w = vals[order], w[:, order]
        V = U.T @ w  # v = U^t w (rows are samples)
        norms = np.linalg.norm(V, axis=0)
        keep = norms > 1e-12 * max(1.0, norms.max(initial=0.0))
        V[:, keep] /= norms[keep]
        V[:, ~keep] = 0.0
    elif method == "cov":
        S = U.T @ U / n
        vals, V = np.linalg.eigh(S)
        order = np.argsort(vals)[::-1][:k]
        vals, V = vals[order], V[:, order]
    else:
        raise ValueError(f"method {method!r}; expected auto, gram or cov")
    return Eigen(mean, _sign_fix(V), np.maximum(vals, 0.0), total)


def dominant_mef(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mean, unit dominant eigenvector) of the rows of X, via the Gram route when n < d."""
    e = mef(X, 1)
    return e.mean, e.vectors[:, 0]


def choose_m(eigenvalues: np.ndarray, total: float, tau: float, lo: int, hi: int) -> int:
    """The smallest m with residual variance ratio <= tau, eq. (2.5), clipped to [lo, hi]."""
    if total <= 0:
        return max(lo, 1)
    resid = total - np.cumsum(eigenvalues)
    ok = np.nonzero(resid / total <= tau + 1e-12)[0]
    m = int(ok[0]) + 1 if len(ok) else len(eigenvalues)
    return int(min(max(m, lo), hi))


def scatter_matrices(Y: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sample within-class S_w and between-class S_b scatter matrices (section 2.3.3)."""
    Y = np.asarray(Y, dtype=np.float64)
    m = Y.mean(axis=0)
    p = Y.shape[1]
    Sw, Sb = np.zeros((p, p)), np.zeros((p, p))
    for c in np.unique(labels):
        Yc = Y[labels == c]
        mc = Yc.mean(axis=0)
        D = Yc - mc
        Sw += D.T @ D
        Sb += len(Yc) * np.outer(mc - m, mc - m)
    return Sw, Sb


@dataclass
class DKL:
    """The DKL projection Z = W^t V^t (X - mean): ``directions`` = V W, d x k."""

    mean: np.ndarray
    directions: np.ndarray  # (d, k), columns of unit length in image space
    values: np.ndarray  # generalised eigenvalues of (S_b, S_w), decreasing
    m: int  # dimension of the MEF space used
    pca: np.ndarray  # (d, m) MEF basis V


def simultaneous_diagonalisation(
    Sw: np.ndarray, Sb: np.ndarray, k: int, ridge: float = 1e-9
) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvectors of S_w^-1 S_b by whitening S_w, then diagonalising the whitened S_b.

    Returns (W, values) with ``W^t S_w W = I`` and ``W^t S_b W = diag(values)``.
    """
    vals, Phi = np.linalg.eigh(Sw)
    scale = max(vals.max(initial=0.0), 1e-300)
    vals = np.maximum(vals, ridge * scale)
    Wh = Phi / np.sqrt(vals)  # S_w -> I
    Sb2 = Wh.T @ Sb @ Wh
    lam, Psi = np.linalg.eigh((Sb2 + Sb2.T) / 2)
    order = np.argsort(lam)[::-1][:k]
    return Wh @ Psi[:, order], np.maximum(lam[order], 0.0)


def dkl(
    X: np.ndarray, labels: np.ndarray, tau: float = 0.05, n_components: int | None = None
) -> DKL | None:
    """The most discriminating features of the rows of X with class ``labels``.

    m (the MEF dimension) is the variation criterion's choice within [c, s - c] (section
    2.3.4); returns None when MDFs are undefined (one class, or too few samples: s - c < 1).
    """
    X = np.asarray(X, dtype=np.float64)
    labels = np.asarray(labels)
    classes = np.unique(labels)
    c, s = len(classes), len(X)
    if c < 2 or s - c < 1:
        return None
    e = mef(X, n_components=min(s - 1, X.shape[1]))
    lo, hi = min(c, s - c), s - c
    m = choose_m(e.values, e.total_variance, tau, lo, hi)
    m = min(m, e.vectors.shape[1])
    V = e.vectors[:, :m]
    Y = (X - e.mean) @ V
    Sw, Sb = scatter_matrices(Y, labels)
    k = c - 1 if n_components is None else min(n_components, c - 1)
    W, vals = simultaneous_diagonalisation(Sw, Sb, k)
    D = V @ W
    norms = np.linalg.norm(D, axis=0)
    D = D / np.maximum(norms, 1e-300)
    return DKL(e.mean, _sign_fix(D), vals, m, V)


def fisher_ratio(Z: np.ndarray, labels: np.ndarray) -> float:
    """trace(S_w^-1 S_b) of projected samples (2.8): a class-separation figure."""
    Z = np.asarray(Z, dtype=np.float64)
    if Z.ndim == 1:
        Z = Z[:, None]
    Sw, Sb = scatter_matrices(Z, labels)
    return float(np.trace(np.linalg.pinv(Sw) @ Sb))


def det_ratio(W: np.ndarray, Sw: np.ndarray, Sb: np.ndarray) -> float:
    """Criterion (2.9): det(W^t S_b W) / det(W^t S_w W)."""
    return float(np.linalg.det(W.T @ Sb @ W) / np.linalg.det(W.T @ Sw @ W))


# ----------------------------------------------------------------------------- labels
def bin_labels(heading_deg: np.ndarray, width_deg: float = 5.0) -> np.ndarray:
    """Classes of the corrected heading: bins ``width_deg`` wide centred on multiples of it
    (the thesis's classes 10, 5, 0, -5, -10 degrees)."""
    return np.round(np.asarray(heading_deg, dtype=np.float64) / width_deg).astype(np.int64)


def kmeans(
    Y: np.ndarray, k: int, seed: int | np.random.Generator | None = 0, iters: int = 100
) -> np.ndarray:
    """Lloyd's k-means with k-means++ seeding; returns the cluster of each row."""
    Y = np.asarray(Y, dtype=np.float64)
    if Y.ndim == 1:
        Y = Y[:, None]
    n = len(Y)
    k = max(1, min(k, n))
    rng = np.random.default_rng(seed)
    centres = [Y[rng.integers(n)]]
    d2 = ((Y - centres[0]) ** 2).sum(1)
    for _ in range(1, k):
        if d2.sum() <= 0:
            break
        centres.append(Y[rng.choice(n, p=d2 / d2.sum())])
        d2 = np.minimum(d2, ((Y - centres[-1]) ** 2).sum(1))
    C = np.array(centres)
    assign = np.zeros(n, np.int64)
    for _ in range(iters):
        dist = ((Y[:, None, :] - C[None]) ** 2).sum(-1)
        new = dist.argmin(1)
        if _ > 0 and np.array_equal(new, assign):
            break
        assign = new
        for j in range(len(C)):
            if np.any(assign == j):
                C[j] = Y[assign == j].mean(0)
    # relabel by first appearance, so that labels do not depend on the seeding order
    _, first = np.unique(assign, return_index=True)
    order = np.argsort(first)
    remap = np.empty(len(C), np.int64)
    remap[np.unique(assign)[order]] = np.arange(len(order))
    return remap[assign]


def hierarchical_labels(labels) -> np.ndarray:
    """Labels as an (n, t) integer array: column i is the class used at tree level i
    (b1.b2...bt, section 2.4.4); a 1-D input is a single-level label (t = 1).  Strings such
    as ``"1.3"`` are split at the dots."""
    a = np.asarray(labels)
    if a.ndim == 1 and a.dtype.kind in "US":
        parts = [str(x).split(".") for x in a]
        t = max(len(p) for p in parts)
        out = np.zeros((len(a), t), np.int64)
        for i, p in enumerate(parts):
            vals = [int(v) for v in p] + [int(p[-1])] * (t - len(p))
            out[i] = vals
        return out
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise ValueError(f"labels must be 1-D or (n, levels); got shape {a.shape}")
    return a.astype(np.int64)

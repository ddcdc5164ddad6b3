"""Compiled kernels of the tree's hot paths (numba), with plain numpy fallbacks.

A robot asks one image at a time, so retrieval cost is per query: one dot product of length d
per level down one path, or distances to the centres of 2k children per level for k
competitive paths.  Building the bottom of an MEF tree (nodes of at most q samples, where the
feature is computed from all of them) also runs here, node after node without Python.

Every projection, at build and at query time, goes through the same ``_dot``.  A query whose
projection lies within a hair (``MARGIN``) of a node's threshold explores both children and
keeps the nearer leaf sample, so a training sample reaches its own leaf even if the two
computations were to round differently.
"""

from __future__ import annotations

import numpy as np

try:
    from numba import njit

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - numpy fallback
    HAVE_NUMBA = False

    def njit(*args, **kwargs):
        def wrap(f):
            return f

        return wrap(args[0]) if args and callable(args[0]) else wrap


MARGIN = 1e-5
STACK = 64


@njit(cache=True, fastmath=True, inline="always")
def _dot(a, b):
    s = np.float32(0.0)
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return np.float64(s)


@njit(cache=True, fastmath=True, inline="always")
def _sqdist(a, b):
    s = np.float32(0.0)
    for i in range(a.shape[0]):
        d = a[i] - b[i]
        s += d * d
    return np.float64(s)


@njit(cache=True, fastmath=True)
def project_rows(X, rows, v):
    """Projections v . X[rows] (the query path's arithmetic)."""
    out = np.empty(rows.shape[0])
    for j in range(rows.shape[0]):
        out[j] = _dot(v, X[rows[j]])
    return out


@njit(cache=True, fastmath=True)
def nearest_in_leaf(x, X, leaf_start, leaf_count, leaf_samples, node_leaf, node):
    """(sample index, squared distance) of the nearest sample of a leaf node."""
    lf = node_leaf[node]
    best, best_d = -1, np.inf
    for j in range(leaf_start[lf], leaf_start[lf] + leaf_count[lf]):
        s = leaf_samples[j]
        d = _sqdist(X[s], x)
        if d < best_d:
            best, best_d = s, d
    return best, best_d


@njit(cache=True, fastmath=True)
def descend(
    x, proj, thr, proj_row, left, right, X, leaf_start, leaf_count, leaf_samples, node_leaf
):
    """Single-path search (2.2.6): (nearest sample of the leaf reached, squared distance)."""
    stack = np.empty(STACK, np.int64)
    stack[0] = 0
    sp = 1
    best, best_d = -1, np.inf
    while sp > 0:
        sp -= 1
        node = stack[sp]
        while left[node] >= 0:
            p = _dot(proj[proj_row[node]], x)
            t = thr[node]
            go_left = p < t
            if abs(p - t) <= MARGIN * (abs(t) + 1.0) and sp < STACK:
                stack[sp] = right[node] if go_left else left[node]
                sp += 1
            node = left[node] if go_left else right[node]
        s, d = nearest_in_leaf(x, X, leaf_start, leaf_count, leaf_samples, node_leaf, node)
        if d < best_d:
            best, best_d = s, d
    return best, best_d


@njit(cache=True, fastmath=True)
def descend_node(x, proj, thr, proj_row, left, right):
    """The leaf node of the single path (no tie handling): for statistics and tests."""
    node = 0
    while left[node] >= 0:
        node = left[node] if _dot(proj[proj_row[node]], x) < thr[node] else right[node]
    return node


@njit(cache=True, fastmath=True)
def competitive(x, k, centers, left, right):
    """The k competitive leaves of Definition 5 (node ids, by increasing centre distance)."""
    comp = np.zeros(k, np.int64)
    comp_d = np.full(k, np.inf)
    ncomp = 1
    comp[0] = 0
    comp_d[0] = _sqdist(centers[0], x)
    cand = np.empty(2 * k, np.int64)
    cand_d = np.empty(2 * k)
    while True:
        any_internal = False
        m = 0
        for i in range(ncomp):
            c = comp[i]
            if left[c] >= 0:
                any_internal = True
                a, b = left[c], right[c]
                cand[m] = a
                cand_d[m] = _sqdist(centers[a], x)
                m += 1
                cand[m] = b
                cand_d[m] = _sqdist(centers[b], x)
                m += 1
            else:
                cand[m] = c
                cand_d[m] = comp_d[i]
                m += 1
        if not any_internal:
            break
        order = np.argsort(cand_d[:m], kind="mergesort")
        ncomp = min(k, m)
        for i in range(ncomp):
            comp[i] = cand[order[i]]
            comp_d[i] = cand_d[order[i]]
    return comp[:ncomp].copy()


@njit(cache=True, fastmath=True)
def leaf_candidates(x, leaves, X, leaf_start, leaf_count, leaf_samples, node_leaf):
    """The nearest sample of each of the given leaves, and its squared distance."""
    n = leaves.shape[0]
    idx = np.empty(n, np.int64)
    dist = np.empty(n)
    for i in range(n):
        s, d = nearest_in_leaf(x, X, leaf_start, leaf_count, leaf_samples, node_leaf, leaves[i])
        idx[i] = s
        dist[i] = d
    return idx, dist


@njit(cache=True, fastmath=True)
def dominant_gram(G, iters, tol):
    """Dominant eigenvector of a symmetric PSD matrix by the power method (3.1)-(3.4),
    started from the column with the largest diagonal entry."""
    n = G.shape[0]
    j = 0
    for i in range(n):
        if G[i, i] > G[j, j]:
            j = i
    w = G[:, j].copy()
    nrm = np.sqrt((w * w).sum())
    if nrm == 0.0:
        return w
    w /= nrm
    for _ in range(iters):
        w2 = G @ w
        nrm = np.sqrt((w2 * w2).sum())
        if nrm == 0.0:
            return w2
        w2 /= nrm
        diff = np.abs(w2 - w).max()
        w = w2
        if diff < tol:
            break
    return w


@njit(cache=True, fastmath=True)
def mef_subtree(X, rows, depth0, max_depth, iters, median):
    """Grow a whole MEF subtree over ``rows`` (at most q samples: the feature of every node
    uses all its samples), splitting at the mean (or ``median``) projection until one sample
    per leaf.

    Returns local arrays: left, right (-1 for leaves), depth, thr, proj (one row per
    internal node, in node order of proj_row), proj_row, centers, node_leaf, leaf_start,
    leaf_count, leaf_samples, and the number of nodes.
    """
    m = rows.shape[0]
    d = X.shape[1]
    cap = 2 * m
    left = np.full(cap, -1, np.int64)
    right = np.full(cap, -1, np.int64)
    depth = np.zeros(cap, np.int64)
    size = np.zeros(cap, np.int64)
    thr = np.zeros(cap)
    proj_row = np.full(cap, -1, np.int64)
    node_leaf = np.full(cap, -1, np.int64)
    proj = np.zeros((m, d), np.float32)
    centers = np.zeros((cap, d), np.float32)
    leaf_start = np.zeros(m, np.int64)
    leaf_count = np.zeros(m, np.int64)
    leaf_samples = np.zeros(m, np.int64)
    perm = rows.copy()
    tmp = np.empty(m, np.int64)
    st_node = np.empty(cap, np.int64)
    st_lo = np.empty(cap, np.int64)
    st_hi = np.empty(cap, np.int64)
    st_node[0], st_lo[0], st_hi[0] = 0, 0, m
    sp = 1
    nn = 1
    depth[0] = depth0
    nproj = 0
    nleaf = 0
    nls = 0
    p = np.empty(m)
    mean = np.empty(d, np.float64)
    while sp > 0:
        sp -= 1
        node, lo, hi = st_node[sp], st_lo[sp], st_hi[sp]
        n = hi - lo
        size[node] = n
        mean[:] = 0.0
        for i in range(lo, hi):
            r = X[perm[i]]
            for c in range(d):
                mean[c] += r[c]
        mean /= n
        for c in range(d):
            centers[node, c] = mean[c]
        split = n > 1 and depth[node] < max_depth
        v = np.zeros(d, np.float32)
        if split:
            if n == 2:
                a, b = X[perm[lo]], X[perm[lo + 1]]
                for c in range(d):
                    v[c] = b[c] - a[c]
            else:
                U = np.empty((n, d), np.float32)
                for i in range(n):
                    r = X[perm[lo + i]]
                    for c in range(d):
                        U[i, c] = r[c] - mean[c]
                G = np.empty((n, n))
                for i in range(n):
                    for j in range(i, n):
                        g = _dot(U[i], U[j])
                        G[i, j] = g
                        G[j, i] = g
                w = dominant_gram(G, iters, 1e-9)
                for i in range(n):
                    wi = np.float32(w[i])
                    for c in range(d):
                        v[c] += wi * U[i, c]
            nrm = np.sqrt(np.float64((v * v).sum()))
            if nrm == 0.0:
                split = False
            else:
                v /= np.float32(nrm)
        if split:
            s = 0.0
            for i in range(n):
                p[i] = _dot(v, X[perm[lo + i]])
                s += p[i]
            t = np.median(p[:n]) if median else s / n
            nl = 0
            for i in range(n):
                if p[i] < t:
                    nl += 1
            if nl == 0 or nl == n:
                split = False
        if not split:
            node_leaf[node] = nleaf
            leaf_start[nleaf] = nls
            leaf_count[nleaf] = n
            for i in range(lo, hi):
                leaf_samples[nls] = perm[i]
                nls += 1
            nleaf += 1
            continue
        a_i, b_i = 0, nl
        for i in range(n):  # stable partition: left samples first
            if p[i] < t:
                tmp[a_i] = perm[lo + i]
                a_i += 1
            else:
                tmp[b_i] = perm[lo + i]
                b_i += 1
        for i in range(n):
            perm[lo + i] = tmp[i]
        proj_row[node] = nproj
        proj[nproj] = v
        nproj += 1
        thr[node] = t
        a, b = nn, nn + 1
        nn += 2
        left[node], right[node] = a, b
        depth[a] = depth[node] + 1
        depth[b] = depth[node] + 1
        st_node[sp], st_lo[sp], st_hi[sp] = b, lo + nl, hi
        sp += 1
        st_node[sp], st_lo[sp], st_hi[sp] = a, lo, lo + nl
        sp += 1
    return (
        left[:nn],
        right[:nn],
        depth[:nn],
        size[:nn],
        thr[:nn],
        proj[:nproj],
        proj_row[:nn],
        centers[:nn],
        node_leaf[:nn],
        leaf_start[:nleaf],
        leaf_count[:nleaf],
        leaf_samples[:nls],
        nn,
    )

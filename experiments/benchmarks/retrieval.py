"""Retrieval: single-query latency of the SHOSLIF-N tree (one path, and k competitive paths)
against flat nearest-neighbour search in image space and in MEF space (Table 2.4), on corridor
images from the simulator, with the recall of the exact nearest neighbour and the heading
errors of both.
"""

from __future__ import annotations

import functools
import time
from typing import Any

import numpy as np

from ..imagebank import corridor_images
from ..timing import median_us


def bench_retrieval(
    ns=(300, 2850, 100_000),
    n_queries: int = 1000,
    seed: int = 0,
    k: int = 4,
    q: int = 64,
    progress: bool = False,
) -> dict[str, Any]:
    """Tree against flat search on simulator corridor images (d = 1200), per training size."""
    from shoslif_sim.flat import FlatSearch, mef_basis
    from shoslif_sim.preprocess import Preprocessor
    from shoslif_sim.rpt import RPTRegressor

    ns = sorted(int(n) for n in ns)
    bank = corridor_images(ns[-1] + n_queries, seed=seed, progress=progress)
    pre = Preprocessor("global", "zscore")
    X_all = pre.transform(bank.image)
    h_all = bank.heading_correction_deg.astype(np.float64)
    Xq, hq = X_all[-n_queries:], h_all[-n_queries:]
    rows = []
    for n in ns:
        X, h = X_all[:n], h_all[:n]
        t0 = time.perf_counter()
        tree = RPTRegressor(feature="mef", q=q, k=k, random_state=seed).fit(X, h)
        build_s = time.perf_counter() - t0
        flat = FlatSearch(X)
        mu, V, m = mef_basis(X, seed=seed)
        flat_mef = FlatSearch(X, V, mu)
        reps_tree = min(2000, 4 * n_queries)
        reps_flat = max(30, min(500, int(3e7 // (n * X.shape[1] // 100 + 1))))
        tree_us = median_us(functools.partial(tree.retrieve, k=1), Xq, reps_tree)
        tree_k_us = median_us(functools.partial(tree.retrieve, k=k), Xq, reps_tree)
        flat_us = median_us(flat.query, Xq, reps_flat)
        flat_mef_us = median_us(flat_mef.query, Xq, reps_flat)
        exact = flat.batch(Xq)
        path = np.array([tree.retrieve(x, k=1)[0][0] for x in Xq])
        comp = [tree.retrieve(x, k=k) for x in Xq]
        top = np.array([c[0][0] for c in comp])
        pred_k = np.array([tree.interpolate(*c)[0] for c in comp])
        rows.append(
            {
                "n": n,
                "d": int(X.shape[1]),
                "tree_us": round(tree_us, 2),
                "tree_k4_us": round(tree_k_us, 2),
                "flat_image_us": round(flat_us, 2),
                "flat_mef_us": round(flat_mef_us, 2),
                "mef_dims": int(m),
                "speedup_vs_flat_image": round(flat_us / tree_us, 1),
                "speedup_vs_flat_mef": round(flat_mef_us / tree_us, 1),
                "recall_at_1": round(float(np.mean(top == exact)), 4),
                "recall_at_1_single_path": round(float(np.mean(path == exact)), 4),
                "heading_err_deg_tree": round(float(np.mean(np.abs(pred_k - hq))), 3),
                "heading_err_deg_tree_single_path": round(float(np.mean(np.abs(h[path] - hq))), 3),
                "heading_err_deg_exact": round(float(np.mean(np.abs(h[exact] - hq))), 3),
                "build_s": round(build_s, 2),
                "depth": tree.tree_.stats()["depth"],
                "tree_memory_mb": round(tree.tree_.stats()["memory_bytes"] / 2**20, 1),
                "k": k,
                "q": q,
                "queries": n_queries,
            }
        )
    return {
        "results": rows,
        "image_shape": list(bank.image_shape),
        "feature_dims": 1200,
        "bank_worlds": sorted(set(bank.world)),
    }

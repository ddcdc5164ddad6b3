"""Incremental learning: the timing experiment of section 3.5 (Fig. 3.8), the time to learn
each sample for ILA0, ILA1 and ILA2 when every sample is accepted, on simulator corridor
images; and ILA2 over a large set.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from shoslif_sim.ila import IncrementalRPT
from shoslif_sim.preprocess import Preprocessor

from ..imagebank import corridor_images
from ..report import pyplot, save_figure

# the thesis's Fig. 3.8: P1 = 150, P2 = 30, 400 samples, on a SPARC-20/model61
THESIS = {
    "ila0_max_s": 7.3,
    "ila1_max_s": 1.1,
    "ila2_max_s": 0.9,
    "machine": "SPARC-20/model61",
    "P1": 150,
    "P2": 30,
    "n": 400,
}


def timing_params(P1: int, P2: int, variant: str, seed: int) -> dict[str, Any]:
    """The tree of the timing experiment: the single path (k = 1, the nearest) and a
    tolerance under the outputs' spacing, so that every sample is accepted."""
    return dict(
        P1=P1,
        P2=P2,
        variant=variant,
        tolerance=0.5,
        k=1,
        interpolation="nearest",
        random_state=seed,
    )


def bench_incremental(
    n: int = 400,
    P1: int = 150,
    P2: int = 30,
    n_large: int = 10_000,
    repeats: int = 3,
    seed: int = 0,
    figure: str | Path | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """The timing experiment of section 3.5 (Fig. 3.8): samples always accepted."""
    bank = corridor_images(max(n, n_large), seed=seed, progress=progress)
    X = Preprocessor("global", "zscore").transform(bank.image).astype(np.float64)
    y = np.arange(len(X), dtype=np.float64)  # distinct outputs: every sample accepted
    records = {}
    for variant in ("ila0", "ila1", "ila2"):
        runs = []
        for _ in range(repeats):
            m = IncrementalRPT(**timing_params(P1, P2, variant, seed))
            m.fit(X[:n], y[:n])
            assert m.n_ == n, "every sample must be accepted"
            runs.append(np.array(m.times_ms_))
        records[variant] = np.min(runs, axis=0)  # per sample, the least-disturbed run
    t0 = time.perf_counter()
    big = IncrementalRPT(**timing_params(P1, P2, "ila2", seed))
    big.fit(X[:n_large], y[:n_large])
    big_s = time.perf_counter() - t0
    large = np.array(big.times_ms_)
    out = {"n": n, "P1": P1, "P2": P2, "repeats": repeats, "d": int(X.shape[1])}
    for v, rec in records.items():
        out[f"{v}_max_ms"] = round(float(rec.max()), 3)
        out[f"{v}_median_ms"] = round(float(np.median(rec)), 3)
        out[f"{v}_argmax"] = int(rec.argmax())
    out.update(
        n_large=int(big.n_),
        ila2_median_ms_large=round(float(np.median(large)), 3),
        ila2_max_ms_large=round(float(large.max()), 3),
        ila2_p99_ms_large=round(float(np.percentile(large, 99)), 3),
        ila2_large_total_s=round(big_s, 2),
        thesis=THESIS,
    )
    if figure:
        out["figure"] = plot_times(records, large, figure, P1, P2)
    return out


def plot_times(records, large, path, P1, P2) -> str:
    plt = pyplot()

    fig, axs = plt.subplots(1, 4, figsize=(16, 3.6))
    for ax, (v, rec) in zip(axs, records.items()):
        ax.plot(np.arange(1, len(rec) + 1), rec, lw=0.7)
        ax.set_title(
            f"{v.upper()}: max {rec.max():.1f} ms, median {np.median(rec):.2f} ms", fontsize=9
        )
        ax.set_xlabel("accepted sample")
        ax.set_ylabel("learning time (ms)")
    axs[3].plot(np.arange(1, len(large) + 1), large, lw=0.3)
    axs[3].set_title(f"ILA2, {len(large)} samples: median {np.median(large):.2f} ms", fontsize=9)
    axs[3].set_xlabel("accepted sample")
    fig.suptitle(
        f"Fig. 3.8: time to learn each accepted sample (P1 = {P1}, P2 = {P2})", fontsize=9
    )
    fig.tight_layout()
    return save_figure(fig, path)

"""Wall-clock timing for the benchmarks and the timing artefacts (Tables 2.4, 4.2).

The machine is shared and noisy: every figure that matters is a ratio to a baseline timed in
the same run, and per-query times are medians.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def rate(fn: Callable[[], object], n: int) -> float:
    """Calls of ``fn`` per second over ``n`` calls."""
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return n / (time.perf_counter() - t)


def median_ns(fn: Callable[[np.ndarray], object], queries: np.ndarray, reps: int) -> float:
    """Median wall time of ``fn(query)`` in nanoseconds, cycling through the queries."""
    ts = []
    for i in range(int(reps)):
        x = queries[i % len(queries)]
        t0 = time.perf_counter_ns()
        fn(x)
        ts.append(time.perf_counter_ns() - t0)
    return float(np.median(ts))


def median_us(fn, queries, reps: int) -> float:
    return median_ns(fn, queries, reps) / 1e3


def median_ms(fn, queries, reps: int) -> float:
    return median_ns(fn, queries, reps) / 1e6

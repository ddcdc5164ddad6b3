"""Benchmarks: every figure is measured against a baseline in the same run (a ratio).

Each benchmark is registered by name (``shoslif-sim bench NAME``) with a function of the
command's options: ``env`` (the env against a bare PyBullet loop, and the vector envs),
``retrieval`` (the tree against flat search, Table 2.4), ``incremental`` (ILA0/1/2 learning
times, Fig. 3.8) and ``baselines`` (the Set 2 study of section 2.7.1 and the response times
of Table 4.2).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class BenchOptions:
    """What ``shoslif-sim bench`` was asked (each benchmark reads the options it has)."""

    seed: int = 0
    world: str = "eb3_loop"
    steps: int = 150
    blocks: int = 10
    workers: int = 2
    pin_cpus: bool = True
    sizes: str = "300,2850,100000"
    queries: int = 1000
    incr_n: int = 400
    incr_large: int = 10_000
    figures: str = "results/bench"
    quick: bool = False


def _env(o: BenchOptions) -> dict[str, Any]:
    from .env import bench_env

    return bench_env(
        o.world,
        steps=o.steps,
        blocks=o.blocks,
        workers=o.workers,
        seed=o.seed,
        pin_cpus=o.pin_cpus,
    )


def _retrieval(o: BenchOptions) -> dict[str, Any]:
    from .retrieval import bench_retrieval

    sizes = [int(s) for s in o.sizes.split(",") if s.strip()]
    return bench_retrieval(sizes, n_queries=o.queries, seed=o.seed, progress=True)


def _incremental(o: BenchOptions) -> dict[str, Any]:
    from .incremental import bench_incremental

    return bench_incremental(
        n=o.incr_n,
        n_large=o.incr_large,
        repeats=3,
        seed=o.seed,
        figure=f"{o.figures}/incremental_times.png",
        progress=True,
    )


def _baselines(o: BenchOptions) -> dict[str, Any]:
    from .baselines import bench_baselines

    return bench_baselines(seed=o.seed, quick=o.quick)


BENCHMARKS: dict[str, Callable[[BenchOptions], dict[str, Any]]] = {
    "env": _env,
    "retrieval": _retrieval,
    "incremental": _incremental,
    "baselines": _baselines,
}


def benchmark_names() -> list[str]:
    return list(BENCHMARKS)


def run_benchmark(name: str, options: BenchOptions | None = None) -> dict[str, Any]:
    if name not in BENCHMARKS:
        raise ValueError(f"unknown benchmark {name!r}; expected one of {', '.join(BENCHMARKS)}")
    return BENCHMARKS[name](options or BenchOptions())

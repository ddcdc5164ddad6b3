"""Benchmarks: every figure is measured against a baseline in the same run (a ratio).

Each benchmark is registered by name (``shoslif-sim bench NAME``) with a function of the
command's options: ``env`` (the env against a bare PyBullet loop, and the vector envs),
``retrieval`` (the tree against flat search, Table 2.4), ``incremental`` (ILA0/1/2 learning
times, Fig. 3.8), ``baselines`` (the Set 2 study of section 2.7.1 and the response times
of Table 4.2) and ``evaluation`` (a closed-loop drive's camera frame, act and step, before
and after their speed-ups).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


def _opt(default, help: str):
    return field(default=default, metadata={"help": help})


@dataclass(frozen=True)
class BenchOptions:
    """What ``shoslif-sim bench`` was asked (each benchmark reads the options it has); the
    command's options are made from these fields."""

    seed: int = 0
    world: str = _opt("eb3_loop", "env: the world")
    steps: int = _opt(150, "env: steps per block")
    blocks: int = _opt(10, "env: blocks (alternating)")
    workers: int = _opt(2, "env: vector env workers")
    pin_cpus: bool = _opt(True, "env: pin the vector envs' processes to one CPU each")
    sizes: str = _opt("300,2850,100000", "retrieval: training set sizes")
    queries: int = _opt(1000, "retrieval: queries")
    incr_n: int = _opt(400, "incremental: always-accepted samples per variant")
    incr_large: int = _opt(10_000, "incremental: samples of the large ILA2 run")
    figures: str = _opt("results/bench", "where benchmark figures go")
    model: str = _opt("", "evaluation: a state-based model (default: chapter 4's, taught once)")
    quick: bool = _opt(
        False, "a smoke test: tiny budgets (baselines), chapter 4's --quick model (evaluation)"
    )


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


def _evaluation(o: BenchOptions) -> dict[str, Any]:
    from .evaluation import bench_evaluation

    return bench_evaluation(
        o.world,
        model=o.model or None,
        steps=o.steps,
        blocks=o.blocks,
        seed=o.seed,
        progress=True,
        quick=o.quick,
    )


BENCHMARKS: dict[str, Callable[[BenchOptions], dict[str, Any]]] = {
    "env": _env,
    "retrieval": _retrieval,
    "incremental": _incremental,
    "baselines": _baselines,
    "evaluation": _evaluation,
}


def benchmark_names() -> list[str]:
    return list(BENCHMARKS)


def run_benchmark(name: str, options: BenchOptions | None = None) -> dict[str, Any]:
    if name not in BENCHMARKS:
        raise ValueError(f"unknown benchmark {name!r}; expected one of {', '.join(BENCHMARKS)}")
    return BENCHMARKS[name](options or BenchOptions())

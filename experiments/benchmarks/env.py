"""The env: steps per second of ``CorridorEnv`` against a bare PyBullet loop that does the
same physics steps and one camera render per step on the same world (``ratio`` = env / raw,
the median of alternating blocks, so that the shared machine's noise hits both alike); of a
two-worker vector env (``HybridVectorEnv``: one env in this process, one in a worker) and of
Gymnasium's ``AsyncVectorEnv``, each process pinned to its CPU (``vector_speedup`` and
``async_vector_speedup``: the median over alternating blocks of vector env / one env); and of
the bare loop in two processes at once against one bare loop, in the same blocks as the
hybrid env (``raw_parallel_speedup``, the machine's own parallel ceiling at that moment).
``vector_efficiency`` is the median, block by block, of the hybrid env's speedup over that
ceiling: how much of what the machine gives the vector env takes, whatever the noise.

The env is stepped with a constant action through the rollout's ``constant_stepper``: what
is measured is the step itself.
"""

from __future__ import annotations

import contextlib
from typing import Any

import numpy as np

from shoslif_sim.envs import CorridorEnv, make_vector_env
from shoslif_sim.envs.backends.pybullet_raw import RawLoop
from shoslif_sim.envs.config import EnvConfig
from shoslif_sim.envs.vector import pin_to_cpu, usable_cpus

from ..rollout import constant_stepper
from ..timing import rate

ACTION = np.array([0.3, 0.4], np.float32)  # the raw loop drives at ACTION's speed


def _raw_worker(world: str, cpu: int | None, pipe) -> None:
    """Protocol: an int ``n`` in (run ``n`` bare steps, reply with the steps per second),
    ``None`` in to stop."""
    pin_to_cpu(cpu)
    raw = RawLoop(world, EnvConfig(), float(ACTION[1]))
    raw.reset()
    pipe.send("ready")
    while (n := pipe.recv()) is not None:
        pipe.send(rate(raw.step, n))
    raw.close()


class RawProcesses:
    """``n_proc`` bare loops in their own processes, one per CPU, run all at once on demand:
    what the machine itself gives in parallel, the ceiling of any vector env.  The processes
    live as long as this object, so the ceiling can be measured in the same alternating
    blocks as the vector envs."""

    def __init__(self, world: str, n_proc: int):
        import multiprocessing as mp

        cpus = usable_cpus() or [None]
        self.pipes, self.procs = [], []
        for i in range(n_proc):
            parent, child = mp.Pipe()
            pr = mp.Process(
                target=_raw_worker, args=(world, cpus[i % len(cpus)], child), daemon=True
            )
            pr.start()
            self.pipes.append(parent)
            self.procs.append(pr)
        for pipe in self.pipes:
            if not pipe.poll(600) or pipe.recv() != "ready":
                raise RuntimeError("a bare-loop process did not start")

    def rate(self, steps: int) -> float:
        """Total steps per second of every process running ``steps`` steps at once."""
        for pipe in self.pipes:
            pipe.send(steps)
        return float(sum(pipe.recv() for pipe in self.pipes))

    def close(self) -> None:
        for pipe in self.pipes:
            try:
                pipe.send(None)
            except (BrokenPipeError, OSError):  # that process is gone already
                pass
        for pr in self.procs:
            pr.join(timeout=10)
            if pr.is_alive():
                pr.terminate()


def bench_env(
    world: str = "eb3_loop",
    steps: int = 150,
    blocks: int = 10,
    workers: int = 2,
    seed: int = 0,
    pin_cpus: bool = True,
) -> dict[str, Any]:
    cfg = EnvConfig()
    env_rates, raw_rates = [], []
    vec_ratios, async_ratios, vec_rates, async_rates = [], [], [], []
    ceilings, par_rates = [], []
    with contextlib.ExitStack() as stack:  # everything closed, whatever goes wrong
        env = CorridorEnv(world)
        stack.callback(env.close)
        raw = RawLoop(world, cfg, float(ACTION[1]))
        stack.callback(raw.close)
        env_step = constant_stepper(env, ACTION, seed)
        for b in range(blocks):  # alternate, so that the machine's noise hits both
            env.reset(seed=seed + b)
            raw.reset()
            if b % 2:
                raw_rates.append(rate(raw.step, steps))
                env_rates.append(rate(env_step, steps))
            else:
                env_rates.append(rate(env_step, steps))
                raw_rates.append(rate(raw.step, steps))
        shape = list(env.observation_space.shape)
        if workers > 1:
            actions = np.repeat(ACTION[None], workers, axis=0)
            pool = RawProcesses(world, workers)
            stack.callback(pool.close)

            def paired(kind, ratios, rates, ceiling=False):
                # alternate blocks of the vector env and of the one env, both alive, so that
                # the machine's noise hits both alike; the speedup is the median pairwise ratio
                with contextlib.closing(
                    make_vector_env(world, workers, pin_cpus=pin_cpus, kind=kind)
                ) as venv:
                    venv.reset(seed=seed)
                    for b in range(blocks):
                        env.reset(seed=seed + b)
                        one = rate(env_step, steps)
                        rates.append(rate(constant_stepper(venv, actions), steps) * workers)
                        ratios.append(rates[-1] / one)
                        if ceiling:  # the bare loops' own parallel speedup, in this block
                            raw.reset()
                            single = rate(raw.step, steps)
                            par_rates.append(pool.rate(steps))
                            ceilings.append(par_rates[-1] / single)

            paired("hybrid", vec_ratios, vec_rates, ceiling=True)
            paired("async", async_ratios, async_rates)
    env_sps = float(np.median(env_rates))
    raw_sps = float(np.median(raw_rates))
    ratio = float(np.median(np.array(env_rates) / np.array(raw_rates)))  # pairwise
    out = {
        "world": world,
        "env_steps_per_s": round(env_sps, 1),
        "raw_steps_per_s": round(raw_sps, 1),
        "ratio": round(ratio, 3),
        "image_shape": shape,
        "control_hz": cfg.physics.control_hz,
        "physics_hz": cfg.physics.physics_hz,
        "steps_per_block": steps,
        "blocks": blocks,
    }
    if vec_rates:
        efficiency = np.array(vec_ratios) / np.array(ceilings)
        out.update(
            vector_steps_per_s=round(float(np.median(vec_rates)), 1),
            workers=workers,
            vector_speedup=round(float(np.median(vec_ratios)), 3),
            vector_env="HybridVectorEnv",
            pin_cpus=bool(pin_cpus),
            async_vector_steps_per_s=round(float(np.median(async_rates)), 1),
            async_vector_speedup=round(float(np.median(async_ratios)), 3),
            raw_parallel_steps_per_s=round(float(np.median(par_rates)), 1),
            raw_parallel_speedup=round(float(np.median(ceilings)), 3),
            vector_efficiency=round(float(np.median(efficiency)), 3),
        )
    return out

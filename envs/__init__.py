"""Gymnasium envs, robot backends and the teacher.

Importing this package registers ``ShoslifSim/Eb3Loop-v0``, ``ShoslifSim/Eb2Corner-v0``,
``ShoslifSim/SquareRoad-v0`` (the shipped worlds) and ``ShoslifSim/Corridor-v0`` (any world,
given as ``gym.make("ShoslifSim/Corridor-v0", world="random:7")``).  Each shipped world's time
limit is ``TIME_LIMIT_LAPS`` (three) times the time a lap takes at the nominal 0.40 m/s.
"""

from __future__ import annotations

import gymnasium as gym

from shoslif_sim.vocabulary import time_limit_steps as _limit

from .config import ConfigError, EnvConfig
from .corridor_env import CorridorEnv
from .teacher import Driver, Label, Teacher
from .vector import pin_to_cpu, usable_cpus

ENTRY = "shoslif_sim.envs.corridor_env:CorridorEnv"
SHIPPED_IDS = {
    "eb3_loop": "ShoslifSim/Eb3Loop-v0",
    "eb2_corner": "ShoslifSim/Eb2Corner-v0",
    "square_road": "ShoslifSim/SquareRoad-v0",
}
CORRIDOR_ID = "ShoslifSim/Corridor-v0"
CORRIDOR_MAX_STEPS = 30_000

__all__ = [
    "CorridorEnv",
    "EnvConfig",
    "ConfigError",
    "Teacher",
    "Driver",
    "Label",
    "SHIPPED_IDS",
    "CORRIDOR_ID",
    "register_envs",
    "env_ids",
    "time_limit_steps",
    "make_vector_env",
]


def time_limit_steps(world, laps: int = 1, config: EnvConfig | None = None) -> int:
    """The time limit of ``laps`` laps of ``world`` (a name, a file or a Layout) in control
    periods: ``TIME_LIMIT_LAPS`` times the nominal lap (or route) time."""
    from shoslif_sim.worlds import Layout, load_layout

    cfg = config or EnvConfig()
    lay = world if isinstance(world, Layout) else load_layout(world)
    return _limit(lay.length_m, laps, cfg.robot.nominal_speed_mps, cfg.physics.control_hz)


def register_envs() -> None:
    for world, env_id in SHIPPED_IDS.items():
        if env_id not in gym.registry:
            gym.register(
                env_id,
                entry_point=ENTRY,
                kwargs={"world": world},
                max_episode_steps=time_limit_steps(world),
            )
    if CORRIDOR_ID not in gym.registry:
        gym.register(CORRIDOR_ID, entry_point=ENTRY, max_episode_steps=CORRIDOR_MAX_STEPS)


def env_ids() -> list[str]:
    return [*SHIPPED_IDS.values(), CORRIDOR_ID]


register_envs()


def _pinned_factory(cpu: int | None, kwargs: dict):
    def make():
        import multiprocessing

        # AsyncVectorEnv also calls this once in the parent, for the spaces: pin workers only
        if multiprocessing.parent_process() is not None:
            pin_to_cpu(cpu)
        return CorridorEnv(**kwargs)

    return make


def make_vector_env(
    world: str = "eb3_loop",
    num_envs: int = 2,
    pin_cpus: bool = True,
    kind: str = "hybrid",
    **kwargs,
):
    """A vector env of ``num_envs`` CorridorEnvs.

    ``kind="hybrid"`` (``envs.vector.HybridVectorEnv``): the first env in this process, the
    others in worker processes, the fastest on a small machine (``bench env`` measures it);
    ``kind="async"``: Gymnasium's ``AsyncVectorEnv``, one worker process each.  With
    ``pin_cpus`` each process keeps to its own CPU (round robin over the CPUs this process may
    use; the hybrid env pins this process too, until it is closed): on a small machine the
    scheduler otherwise moves the processes between CPUs at every wake-up, which was measured
    here to cost a tenth of the throughput.
    """
    import functools

    if kind == "hybrid":
        from .vector import HybridVectorEnv

        return HybridVectorEnv(
            [functools.partial(CorridorEnv, world, **kwargs) for _ in range(num_envs)],
            pin_cpus=pin_cpus,
        )
    if kind != "async":
        raise ValueError(f"kind must be 'hybrid' or 'async'; got {kind!r}")
    cpus = usable_cpus()
    fns = [
        _pinned_factory(
            cpus[i % len(cpus)] if (pin_cpus and cpus) else None, {"world": world, **kwargs}
        )
        for i in range(num_envs)
    ]
    return gym.vector.AsyncVectorEnv(fns)

"""Shared fixtures: a private texture cache, a tiny world, and small env helpers."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import yaml

TINY_WORLD = {
    "schema": "shoslif-sim/world-1",
    "name": "tiny",
    "seed": 5,
    "start": {"x_m": 0.0, "y_m": 0.0, "yaw_deg": 0},
    "route": {
        "closed": False,
        "segments": [
            {"corridor": {"length_m": 8.0, "width_m": 2.4}},
            {"junction": {"type": "L"}},
            {"corridor": {"length_m": 6.0, "width_m": 2.4}},
        ],
    },
}


@pytest.fixture(scope="session", autouse=True)
def private_texture_cache(tmp_path_factory):
    """Atlases are built afresh for the test session, so a stale cache cannot hide a bug."""
    path = tmp_path_factory.mktemp("texture-cache")
    old = os.environ.get("SHOSLIF_SIM_CACHE")
    os.environ["SHOSLIF_SIM_CACHE"] = str(path)
    yield path
    if old is None:
        os.environ.pop("SHOSLIF_SIM_CACHE", None)
    else:
        os.environ["SHOSLIF_SIM_CACHE"] = old


@pytest.fixture(scope="session")
def tiny_world_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("worlds") / "tiny.yaml"
    path.write_text(yaml.safe_dump(TINY_WORLD, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def tiny_env(tiny_world_file):
    """A CorridorEnv of the tiny world, shared by one test module (closed after it)."""
    from shoslif_sim.envs import CorridorEnv

    e = CorridorEnv(str(tiny_world_file))
    yield e
    e.close()


def write_world(tmp_path: Path, data: dict, name: str = "w.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def teacher_drive(env, seed: int = 0, max_steps: int = 50_000, wander: bool = True):
    """Drive the env with the teacher (plus the human wobble); returns the infos."""
    from shoslif_sim.experiments.rollout import Episode, TeacherPilot

    pilot = TeacherPilot(np.random.default_rng(seed) if wander else None)
    ep = Episode(env, pilot, seed=seed, max_steps=max_steps)
    infos = [tick.info for tick in ep]
    return infos + [ep.result.info]


def random_samples(seed: int, shape: tuple[int, ...], n: int = 120):
    """``n`` random frames with random states and headings: enough to grow a real tree."""
    import numpy as np

    from shoslif_sim.data import SampleBatch

    rng = np.random.default_rng(seed)
    return SampleBatch(
        image=rng.integers(0, 255, (n, *shape), dtype=np.uint8),
        prev_state=rng.integers(0, 3, n),
        state=rng.integers(0, 3, n),
        heading_correction_deg=rng.normal(0, 5, n),
        speed_mps=np.full(n, 0.4),
        pose=np.zeros((n, 3)),
        world=np.array(["w"] * n),
        episode=np.zeros(n),
        step=np.arange(n),
        t_s=np.arange(n) / 6.0,
    )


def random_view(rng) -> np.ndarray:
    """A random 60 x 80 grey camera image (the route tests' views)."""
    return rng.integers(0, 255, (60, 80)).astype(np.uint8)


def refuses_bad_arrays(tmp_path: Path, agent, path: Path, bad_arrays, match: str) -> None:
    """Each (name, array) of ``bad_arrays`` put into ``agent``'s saved model at ``path``
    instead of its own is refused on load with a ``ModelFormatError`` matching ``match``."""
    from shoslif_sim.io import ModelFormatError, load_model, save_model
    from shoslif_sim.registry import load_agent

    header, arrays = load_model(path, agent.kind())
    for name, bad in bad_arrays:
        p = tmp_path / "bad.shoslif"
        save_model(p, agent.kind(), header["params"], {**arrays, name: bad}, header["meta"])
        with pytest.raises(ModelFormatError, match=match):
            load_agent(p)


def learn_and_reload(tmp_path: Path, agent, frames: int, dyaw_rad: float = 0.0):
    """Teach a route-aware ``agent`` ``frames`` random drive frames (S, then A; the odometer
    0.4 m and ``dyaw_rad`` per frame), save it and load it again: (the model's path, the
    loaded agent)."""
    from shoslif_sim.registry import load_agent
    from shoslif_sim.vocabulary import A, S

    rng = np.random.default_rng(4)
    for i in range(frames):
        agent.observe_odometry(0.4, dyaw_rad)
        agent.learn_drive_frame(random_view(rng), S, S if i < frames // 2 else A, float(i))
    path = tmp_path / "route.shoslif"
    agent.save(path)
    return path, load_agent(path)

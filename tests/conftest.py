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

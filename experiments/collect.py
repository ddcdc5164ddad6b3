"""Teacher drives recorded to datasets: the two collection protocols of the thesis.

``continuous`` (chapters 3-4): the teacher drives the route and every frame is a sample
(optionally only every ``spacing_m`` metres), labelled with the teacher's corrected heading,
speed and state.

``fan`` (chapter 2, section 2.6.1): on straight corridors, every 2-3 m, five images at heading
offsets -10, -5, 0, 5 and 10 degrees from the corridor direction, each with its corrected
heading; at turns (every state but S), one image per step of less than 0.5 m while driving.

Each lap is one episode, started from the route's start with a seed drawn from ``seed``; on
an open route with an untrained part (``train: false``) recording stops where that part
begins.  Episodes are written as they finish, so an interrupted collection keeps them.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shoslif_sim.data import SampleBatch
from shoslif_sim.envs import CorridorEnv
from shoslif_sim.envs.backends import require
from shoslif_sim.vocabulary import S

from .datasets import DatasetWriter
from .rollout import (
    Episode,
    Frame,
    TeacherPilot,
    drive_frame,
    episode_seeds,
    fan_shots,
    frames_to_batch,
)

# the fan protocol's five views of a straight corridor (section 2.6.1, Table 2.1's classes)
FAN_PROTOCOL_OFFSETS_DEG = (-10.0, -5.0, 0.0, 5.0, 10.0)


@dataclass
class CollectResult:
    samples: int = 0
    episodes: int = 0
    laps: int = 0
    collisions: int = 0
    states: dict[str, int] = field(default_factory=lambda: {str(i): 0 for i in range(6)})
    path: str = ""
    seconds: float = 0.0
    junctions_in_order: list[list[int]] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {
            "samples": self.samples,
            "episodes": self.episodes,
            "laps": self.laps,
            "collisions": self.collisions,
            "states": dict(self.states),
            "path": self.path,
            "seconds": round(self.seconds, 3),
            "junctions_in_order": self.junctions_in_order,
        }


def _drive_episode(
    env: CorridorEnv,
    seed: int,
    rng: np.random.Generator,
    episode: int,
    protocol: str,
    spacing_m: float,
    include_untrained: bool,
    on_step=None,
) -> tuple[SampleBatch, dict]:
    """One teacher lap: returns the samples and a summary of the drive."""
    lay = env.layout
    frames: list[Frame] = []
    last_rec = -math.inf
    next_fan = 0.0 if protocol == "fan" else math.inf
    ep = Episode(
        env, TeacherPilot(rng), seed=seed, stop_untrained=not include_untrained, on_step=on_step
    )
    for obs, info, prev_state, _ in ep:
        if not (include_untrained or lay.train_at(info["s_m"])):
            continue  # a loop's untrained part: driven, not recorded
        dist = info["route_progress_m"]
        if protocol == "continuous" or info["state"] != S:  # every frame, or the fan's turns
            if dist - last_rec >= spacing_m - 1e-9:
                frames.append(drive_frame(obs, info, prev_state, episode))
                last_rec = dist
        elif dist >= next_fan:  # the fan protocol, straight corridor
            frames += fan_shots(env, info, prev_state, FAN_PROTOCOL_OFFSETS_DEG, None, episode)
            next_fan = dist + float(rng.uniform(2.0, 3.0))
    r, info = ep.result, ep.result.info
    summary = {
        "outcome": r.outcome,
        "seed": seed,
        "steps": info["step"],
        "collided": bool(info["collided"]),
        "t_s": info["t_s"],
        "junctions": r.junctions,
    }
    return frames_to_batch(frames, lay.spec.name, env.observation_space.shape), summary


def collect(
    world: str,
    laps: int,
    protocol: str,
    out: str,
    seed: int = 0,
    overwrite: bool = False,
    spacing_m: float | None = None,
    include_untrained: bool = False,
    env_config: dict | None = None,
    progress: bool = False,
) -> CollectResult:
    """Drive ``laps`` teacher laps of ``world`` and write them to the dataset ``out``."""
    if protocol not in ("continuous", "fan"):
        raise ValueError(f"unknown protocol {protocol!r}; expected 'continuous' or 'fan'")
    if laps < 1:
        raise ValueError(f"laps must be at least 1; got {laps}")
    spacing = spacing_m if spacing_m is not None else (0.0 if protocol == "continuous" else 0.4)
    if protocol == "fan" and not 0 < spacing < 0.5:
        raise ValueError(f"the fan protocol records turns in steps of under 0.5 m; got {spacing}")
    DatasetWriter.check_target(Path(out), overwrite)  # before the work, not after it
    t0 = time.time()
    env = CorridorEnv(world, env_config or {})
    res = CollectResult(path=str(out))
    bar = None
    if progress:
        from tqdm import tqdm

        est = int(
            laps
            * env.layout.length_m
            / env.config.robot.nominal_speed_mps
            * env.config.physics.control_hz
            * 1.1
        )
        bar = tqdm(total=est, unit="step", desc=f"collect {world}", leave=False, mininterval=1.0)
    meta = {
        "world": env.layout.spec.name,
        "world_source": str(world),
        "protocol": protocol,
        "seed": seed,
        "laps": laps,
        "spacing_m": spacing,
        "include_untrained": include_untrained,
        "env_config": env.config.model_dump(),
        "route_length_m": env.layout.length_m,
    }
    try:
        if protocol == "fan":
            require(env.backend, "teleport", "the fan protocol")
        writer = DatasetWriter(out, meta, overwrite=overwrite)
        tick = (lambda info: bar.update(1)) if bar is not None else None
        for lap, (ep_seed, rng) in enumerate(episode_seeds(seed, laps)):
            batch, summary = _drive_episode(
                env, ep_seed, rng, lap, protocol, spacing, include_untrained, tick
            )
            writer.add_episode(batch, **summary)
            res.samples += len(batch)
            res.episodes += 1
            res.laps += int(summary["outcome"] in ("goal", "end_of_training_part"))
            res.collisions += int(summary["collided"])
            for k, v in batch.state_counts().items():
                res.states[k] += v
            res.junctions_in_order.append(summary["junctions"])
        res.seconds = time.time() - t0
        writer.close(
            seconds=round(res.seconds, 3), collisions=res.collisions, laps_completed=res.laps
        )
    finally:
        if bar is not None:
            bar.close()
        env.close()
    return res


def dataset_key(world: str, laps: int, protocol: str, seed: int, spacing_m, include_untrained,
                env_config: dict | None) -> str:  # fmt: skip
    """A content hash of what makes a collection: the world's whole description (not just its
    name), the protocol and its settings, the seed, the env's resolved config and the dataset
    format."""
    from shoslif_sim.envs.config import EnvConfig
    from shoslif_sim.worlds import load_world

    from .datasets import SCHEMA

    what = {
        "world": load_world(world).to_dict(),
        "laps": int(laps),
        "protocol": protocol,
        "seed": int(seed),
        "spacing_m": spacing_m,
        "include_untrained": bool(include_untrained),
        "env": EnvConfig.from_overrides(env_config or {}).model_dump(mode="json"),
        "schema": SCHEMA,
    }
    return hashlib.sha256(json.dumps(what, sort_keys=True).encode()).hexdigest()[:16]


def cached_collection(
    world: str,
    laps: int,
    protocol: str,
    seed: int = 0,
    spacing_m: float | None = None,
    include_untrained: bool = False,
    env_config: dict | None = None,
):
    """The dataset of this collection from the cache (``cache_dir("datasets")``), collected
    first when it is not there or not complete; a second process that wants the same one
    waits for the first (a file lock) and reuses it."""
    import fcntl

    from shoslif_sim.worlds import cache_dir

    from .datasets import open_dataset

    key = dataset_key(world, laps, protocol, seed, spacing_m, include_untrained, env_config)
    root = cache_dir("datasets")
    root.mkdir(parents=True, exist_ok=True)
    path = root / key
    with open(root / f"{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if (path / "manifest.json").exists() and open_dataset(path).complete:
                return open_dataset(path)
        except ValueError:
            pass  # an unreadable one is collected again
        collect(world, laps, protocol, path, seed=seed, overwrite=True, spacing_m=spacing_m,
                include_untrained=include_untrained, env_config=env_config)  # fmt: skip
        return open_dataset(path)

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

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shoslif_sim.data import SampleBatch
from shoslif_sim.envs import CorridorEnv, Driver
from shoslif_sim.worlds import Pose2D

from .datasets import DatasetWriter

FAN_OFFSETS_DEG = (-10.0, -5.0, 0.0, 5.0, 10.0)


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


class _Recorder:
    def __init__(self, world: str):
        self.world = world
        self.rows: dict[str, list] = {
            k: []
            for k in (
                "image",
                "prev_state",
                "state",
                "heading_correction_deg",
                "speed_mps",
                "pose",
                "episode",
                "step",
                "t_s",
            )
        }

    def add(self, image, prev_state, info, episode, correction=None, pose=None):
        r = self.rows
        r["image"].append(np.array(image, copy=True))
        r["prev_state"].append(prev_state)
        r["state"].append(info["state"])
        r["heading_correction_deg"].append(
            info["teacher_correction_deg"] if correction is None else correction
        )
        r["speed_mps"].append(info["teacher_speed_mps"])
        r["pose"].append(pose if pose is not None else (info["x_m"], info["y_m"], info["yaw_rad"]))
        r["episode"].append(episode)
        r["step"].append(info["step"])
        r["t_s"].append(info["t_s"])

    def batch(self, image_shape) -> SampleBatch:
        n = len(self.rows["image"])
        if n == 0:
            return SampleBatch.empty(image_shape)
        return SampleBatch(
            world=np.full(n, self.world), **{k: np.array(v) for k, v in self.rows.items()}
        )


def _drive_episode(
    env: CorridorEnv,
    seed: int,
    episode: int,
    protocol: str,
    spacing_m: float,
    include_untrained: bool,
    rng: np.random.Generator,
    on_step: Callable[[], None] | None = None,
) -> tuple[SampleBatch, dict]:
    """One teacher lap: returns the samples and a summary of the drive."""
    obs, info = env.reset(seed=seed)
    lay = env.layout
    dt = 1.0 / env.config.physics.control_hz
    driver = Driver(env.teacher, rng, dt)
    rec = _Recorder(lay.spec.name)
    prev_state = info["state"]
    last_rec = -math.inf
    next_fan = 0.0 if protocol == "fan" else math.inf
    junctions: list[int] = []
    outcome = "running"
    while True:
        dist = info["route_progress_m"]
        trained = include_untrained or lay.train_at(info["s_m"])
        if not trained and not lay.closed:
            outcome = "end_of_training_part"
            break
        if trained:
            if protocol == "continuous":
                if dist - last_rec >= spacing_m - 1e-9:
                    rec.add(obs, prev_state, info, episode)
                    last_rec = dist
            elif info["state"] != 0:  # fan protocol, at turns
                if dist - last_rec >= spacing_m - 1e-9:
                    rec.add(obs, prev_state, info, episode)
                    last_rec = dist
            elif dist >= next_fan:  # fan protocol, straight corridor
                _fan(env, info, prev_state, episode, rec)
                next_fan = dist + float(rng.uniform(2.0, 3.0))
        if (
            info["junction"] >= 0
            and info["distance_to_junction_m"] <= 0
            and (not junctions or junctions[-1] != info["junction"])
        ):
            junctions.append(info["junction"])
        steer, speed = driver.command(info["teacher_correction_deg"], info["teacher_speed_mps"])
        prev_state = info["state"]
        obs, _, terminated, truncated, info = env.step(np.array([steer, speed], np.float32))
        if on_step:
            on_step()
        if terminated or truncated:
            outcome = (
                "collision"
                if info["collided"]
                else ("goal" if info["goal_reached"] else "time_limit")
            )
            break
    summary = {
        "outcome": outcome,
        "seed": seed,
        "steps": info["step"],
        "collided": bool(info["collided"]),
        "t_s": info["t_s"],
        "junctions": junctions,
    }
    return rec.batch(env.observation_space.shape), summary


def _fan(env: CorridorEnv, info: dict, prev_state: int, episode: int, rec: _Recorder) -> None:
    """Five views at heading offsets from the corridor direction, then back to driving."""
    backend = env.backend
    if not hasattr(backend, "teleport"):
        raise RuntimeError("the fan protocol needs a simulated robot (teleport)")
    here = Pose2D(info["x_m"], info["y_m"], info["yaw_rad"])
    proj = env.layout.centre.project(here.x_m, here.y_m, s_hint=info["s_m"])
    for off in FAN_OFFSETS_DEG:
        pose = Pose2D(here.x_m, here.y_m, proj.path_yaw_rad + math.radians(off))
        reading = backend.teleport(pose)
        label = env.teacher.label(pose, s_hint=info["s_m"])
        shot = dict(
            info,
            state=label.state,
            teacher_correction_deg=label.heading_correction_deg,
            teacher_speed_mps=label.speed_mps,
        )
        rec.add(reading.image, prev_state, shot, episode, pose=pose.as_tuple())
    backend.teleport(here)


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
    t0 = time.time()
    env = CorridorEnv(world, env_config or {})
    res = CollectResult(path=str(out))
    ss = np.random.SeedSequence(seed)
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
        writer = DatasetWriter(out, meta, overwrite=overwrite)
        for lap, child in enumerate(ss.spawn(laps)):
            ep_seed = int(child.generate_state(1)[0])
            rng = np.random.default_rng(child.spawn(1)[0])
            batch, summary = _drive_episode(
                env,
                ep_seed,
                lap,
                protocol,
                spacing,
                include_untrained,
                rng,
                bar.update if bar is not None else None,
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

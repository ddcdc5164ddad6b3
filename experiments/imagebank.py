"""Large sets of corridor images from the simulator, for retrieval benchmarks.

Poses are drawn along the routes of several worlds (the shipped loop and generated floors, so
that the images are as varied as "various corridor sections" of Table 2.4): a uniform arc
length, a lateral offset and a heading offset; the robot is placed there and the camera
renders (with sensor noise).  Each image carries the teacher's corrected heading and state.
Rendering runs in one process per CPU and the bank is cached on disk as a dataset, keyed by
its parameters, so a benchmark pays for it once.
"""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing as mp
import os
from pathlib import Path

import numpy as np

from shoslif_sim.data import SampleBatch
from shoslif_sim.vocabulary import Pose2D
from shoslif_sim.worlds import cache_dir

from .datasets import Dataset, DatasetWriter

DEFAULT_WORLDS = ("eb3_loop", "random:11", "random:12", "random:13", "random:14")
CHUNK = 5000


def bank_dir() -> Path:
    return cache_dir("imagebank")


def _render_chunk(args) -> dict:
    world, n, seed, lateral_m, yaw_deg = args
    from shoslif_sim.envs import CorridorEnv

    from .rollout import shot

    env = CorridorEnv(world)
    rng = np.random.default_rng(seed)
    _, info = env.reset(seed=int(seed % 2**31))
    c = env.layout.centre
    imgs = np.empty((n, *env.observation_space.shape), np.uint8)
    head, state, pose = np.empty(n, np.float32), np.empty(n, np.int8), np.empty((n, 3))
    for i in range(n):
        s = rng.uniform(0, c.length_m)
        lat = rng.uniform(-lateral_m, lateral_m)
        dyaw = math.radians(rng.uniform(-yaw_deg, yaw_deg))
        x, y, yaw = c.at(s)
        p = Pose2D(x - math.sin(yaw) * lat, y + math.cos(yaw) * lat, yaw + dyaw)
        f = shot(env, p, {**info, "s_m": s}, -1)
        imgs[i], head[i], state[i], pose[i] = f.image, f.heading_correction_deg, f.state, f.pose
    env.close()
    return {"image": imgs, "heading": head, "state": state, "pose": pose, "world": world}


def corridor_images(
    n: int,
    seed: int = 0,
    worlds=DEFAULT_WORLDS,
    lateral_m: float = 0.35,
    yaw_deg: float = 12.0,
    workers: int | None = None,
    cache: bool = True,
    progress: bool = False,
) -> SampleBatch:
    """``n`` corridor images at random poses, with the teacher's labels (cached on disk)."""
    key = hashlib.sha256(
        json.dumps([n, seed, list(worlds), lateral_m, yaw_deg]).encode()
    ).hexdigest()[:16]
    path = bank_dir() / f"bank-{key}"
    if cache and (path / "manifest.json").exists():
        ds = Dataset(path)
        if ds.complete and len(ds) == n:
            return ds.load()
    chunks = []
    ss = np.random.SeedSequence(seed)
    for j, child in enumerate(ss.spawn(math.ceil(n / CHUNK))):
        size = min(CHUNK, n - j * CHUNK)
        chunks.append(
            (worlds[j % len(worlds)], size, int(child.generate_state(1)[0]), lateral_m, yaw_deg)
        )
    workers = workers or max(
        1,
        len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1,
    )
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, unit="img", desc="image bank", leave=False, mininterval=1.0)
    parts = []
    ctx = mp.get_context("spawn")
    with ctx.Pool(min(workers, len(chunks))) as pool:
        for part in pool.imap(_render_chunk, chunks):
            parts.append(part)
            if bar is not None:
                bar.update(len(part["image"]))
    if bar is not None:
        bar.close()
    batches = []
    for j, part in enumerate(parts):
        m = len(part["image"])
        batches.append(
            SampleBatch(
                image=part["image"],
                prev_state=part["state"],
                state=part["state"],
                heading_correction_deg=part["heading"],
                speed_mps=np.zeros(m),
                pose=part["pose"],
                world=np.full(m, part["world"]),
                episode=np.full(m, j),
                step=np.arange(m),
                t_s=np.zeros(m),
            )
        )
    # interleave the worlds, so that any prefix of the bank samples all of them
    bank = SampleBatch.concatenate(batches)
    bank = bank[np.random.default_rng(seed).permutation(len(bank))]
    if cache:
        with DatasetWriter(
            path,
            {"kind": "imagebank", "n": n, "seed": seed, "worlds": list(worlds)},
            overwrite=True,
        ) as w:
            for a in range(0, n, CHUNK):
                w.add_episode(bank[np.arange(a, min(a + CHUNK, n))])
    return bank

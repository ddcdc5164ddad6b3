"""Evaluation speed: what one step of a closed-loop drive costs, before and after.

Three figures, each against a baseline timed in the same run, in alternating blocks so that
the shared machine's noise hits both alike:

- ``camera``: the cost of a fish-eye frame over a pinhole frame of the same size, with the
  default renderer (pinhole renders yawed across the field, ``after``) and with the reference
  renderer (one wide render, ``fisheye_renders=1``, ``before``);
- ``act``: the agent's act in milliseconds at chapter 4's size, with the tree's retrieval
  caches (``after``) and with them dropped before every act (``before``, the retrieval that
  recomputes every node's mean and gathers every leaf's samples);
- ``drive``: the steps per second of the closed-loop driver (the rollout's ``Episode`` with
  an ``AgentPilot``, what ``drive`` runs) over the env's own step with the same camera, as
  ``bench env`` steps it (``ratio``); and the driver's steps per second before and after.

The model is chapter 4's state-based SHOSLIF-N (``--model``), or, without one, taught with
the settings of ``experiments/configs/chapter4.yaml`` once and kept in the cache
(``cache_dir("models")``, keyed by what made it).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from shoslif_sim.envs import CorridorEnv
from shoslif_sim.envs.backends.pybullet_backend import PyBulletBackend
from shoslif_sim.envs.config import CameraConfig, EnvConfig
from shoslif_sim.vocabulary import Pose2D

from ..rollout import AgentPilot, Episode, constant_stepper
from ..timing import rate

ACTION = np.array([0.3, 0.4], np.float32)  # as bench env


def _chapter4_settings(quick: bool = False):
    from ..chapters import chapter_settings
    from ..config import load_config

    cfg = load_config(Path(__file__).resolve().parents[1] / "configs" / "chapter4.yaml")
    return chapter_settings("chapter4", cfg.settings, quick=quick)


def model_key(settings, seed: int) -> str:
    """A content hash of what teaches chapter 4's model: the settings, the world's whole
    description, the resolved env (its camera renders included), the seed and the package's
    version."""
    from importlib.metadata import PackageNotFoundError, version

    from shoslif_sim.worlds import load_world

    try:
        pkg = version("shoslif-sim")
    except PackageNotFoundError:  # pragma: no cover - run from a source tree
        pkg = "?"
    what = {
        "settings": settings.model_dump(mode="json"),
        "world": load_world(settings.world).to_dict(),
        "env": EnvConfig.from_overrides(settings.env).model_dump(mode="json"),
        "seed": int(seed),
        "version": pkg,
    }
    return hashlib.sha256(json.dumps(what, sort_keys=True).encode()).hexdigest()[:16]


def chapter4_model(seed: int = 0, progress: bool = False, quick: bool = False) -> Path:
    """Chapter 4's state-based SHOSLIF-N taught on its world with its settings (``quick``:
    the chapter's ``--quick`` settings), from the cache when the same settings, world, env
    and seed made it before."""
    from shoslif_sim.registry import make_agent
    from shoslif_sim.worlds import cache_dir

    from ..teach import teach

    settings = _chapter4_settings(quick)
    root = cache_dir("models")
    root.mkdir(parents=True, exist_ok=True)
    path = root / f"chapter4-{model_key(settings, seed)}.shoslif"
    if not path.exists():
        agent = make_agent("shoslif-state", {**settings.agent, "random_state": seed})
        teach(
            agent,
            settings.world,
            settings.teaching,
            seed=seed,
            env_config=settings.env,
            check_env_config=settings.env,
            progress=progress,
        )
        agent.save(path)  # atomic
    return path


def _poses(layout, n: int, seed: int) -> list[Pose2D]:
    """``n`` poses spread along the centre line, a little off it."""
    rng = np.random.default_rng(seed)
    c = layout.centre
    out = []
    for s in np.linspace(0, c.length_m, n, endpoint=False):
        x, y, yaw = c.at(float(s))
        d = rng.uniform(-0.2, 0.2)
        out.append(Pose2D(x - d * np.sin(yaw), y + d * np.cos(yaw), yaw + rng.uniform(-0.1, 0.1)))
    return out


def _frame_ms(backend, poses) -> float:
    """Median milliseconds of one camera frame (render and image formation), over poses."""
    import time

    ts = []
    for p in poses:
        backend.teleport(p)
        t0 = time.perf_counter()
        backend.render_camera()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)) * 1e3


def _camera(world: str, camera: CameraConfig, blocks: int, seed: int) -> dict[str, Any]:
    kinds = {
        "pinhole": camera.model_copy(update={"fisheye": False}),
        "fisheye": camera,
        "fisheye_reference": camera.model_copy(update={"fisheye_renders": 1}),
    }
    ms: dict[str, list[float]] = {k: [] for k in kinds}
    with contextlib.ExitStack() as stack:
        bs = {}
        for k, c in kinds.items():
            bs[k] = PyBulletBackend(world, camera=c)
            stack.callback(bs[k].close)
            bs[k].reset()
        poses = _poses(bs["pinhole"].layout, 40, seed)
        for b in range(blocks):
            order = list(kinds) if b % 2 == 0 else list(reversed(kinds))
            for k in order:
                ms[k].append(_frame_ms(bs[k], poses))
        px = {k: b.camera.render_px for k, b in bs.items()}
    pin = np.array(ms["pinhole"])
    return {
        "frame_ms": {k: round(float(np.median(v)), 3) for k, v in ms.items()},
        "rendered_px": px,
        "ratio_to_pinhole": {
            "after": round(float(np.median(np.array(ms["fisheye"]) / pin)), 3),
            "before": round(float(np.median(np.array(ms["fisheye_reference"]) / pin)), 3),
        },
        "renders": len(bs["fisheye"].camera.renders),
    }


def _drop_caches(tree) -> None:
    stack = [tree.root_]
    while stack:
        node = stack.pop()
        node.changed()
        if not node.is_leaf:
            stack += [node.left, node.right]


def _act(agent, images: np.ndarray, blocks: int) -> dict[str, Any]:
    import time

    def block(uncached: bool) -> float:
        agent.reset_state()
        t = 0.0
        for img in images:
            if uncached:
                _drop_caches(agent.tree_)
            t0 = time.perf_counter()
            agent.act(img)
            t += time.perf_counter() - t0
        return t / len(images) * 1e3

    block(False)
    after, before = [], []
    for b in range(blocks):
        if b % 2:
            before.append(block(True))
            after.append(block(False))
        else:
            after.append(block(False))
            before.append(block(True))
    return {
        "act_ms": {
            "after": round(float(np.median(after)), 3),
            "before": round(float(np.median(before)), 3),
        },
        "samples": int(agent.tree_.n_),
    }


def _episode_stepper(env, agent, seed: int):
    """A call is one step of the closed-loop driver; a new episode when one ends."""
    pilot = AgentPilot(agent)
    state = {"it": iter(Episode(env, pilot, seed=seed))}

    def step() -> None:
        try:
            next(state["it"])
        except StopIteration:
            state["it"] = iter(Episode(env, pilot, seed=seed))
            next(state["it"])

    return step


def _drive(world, agent, env_cfg: dict, steps: int, blocks: int, seed: int) -> dict[str, Any]:
    ref_cfg = {**env_cfg, "camera.fisheye_renders": 1}
    drive_r, env_r, before_r = [], [], []
    with contextlib.ExitStack() as stack:
        envs = {}
        for k, c in (("drive", env_cfg), ("env", env_cfg), ("before", ref_cfg)):
            envs[k] = CorridorEnv(world, c)
            stack.callback(envs[k].close)
        envs["env"].reset(seed=seed)
        drive = _episode_stepper(envs["drive"], agent, seed)
        before_step = _episode_stepper(envs["before"], agent, seed)

        def before() -> None:
            _drop_caches(agent.tree_)
            before_step()

        env_step = constant_stepper(envs["env"], ACTION, seed)
        drive()
        for b in range(blocks):
            runs = [(drive_r, drive), (env_r, env_step), (before_r, before)]
            for out, fn in runs if b % 2 == 0 else reversed(runs):
                out.append(rate(fn, steps))
    ratio = np.array(drive_r) / np.array(env_r)
    return {
        "drive_steps_per_s": {
            "after": round(float(np.median(drive_r)), 1),
            "before": round(float(np.median(before_r)), 1),
        },
        "env_steps_per_s": round(float(np.median(env_r)), 1),
        "ratio": round(float(np.median(ratio)), 3),
        "steps_per_block": steps,
    }


def bench_evaluation(
    world: str = "eb3_loop",
    model: str | None = None,
    steps: int = 150,
    blocks: int = 10,
    seed: int = 0,
    progress: bool = False,
    quick: bool = False,
) -> dict[str, Any]:
    """The three figures (module docstring) for ``model``, or chapter 4's model (``quick``:
    the chapter's quick one, taught on ``eb2_corner``) driven on ``world``."""
    from shoslif_sim.registry import load_agent

    path = Path(model) if model else chapter4_model(seed, progress=progress, quick=quick)
    agent = load_agent(path)
    cam = agent.learned_camera() or {}
    env_cfg = {f"camera.{k}": v for k, v in cam.items()}
    if not model:  # chapter 4's drive: its lighting and passers-by
        env_cfg = {**_chapter4_settings(quick).env, **env_cfg}
    # after: the default renderer, whatever the model was taught with (before: the reference)
    env_cfg["camera.fisheye_renders"] = None
    camera = EnvConfig.from_overrides(env_cfg).camera
    with contextlib.closing(PyBulletBackend(world, camera=camera)) as b:
        b.reset()
        images = np.array([b.teleport(p).image for p in _poses(b.layout, 150, seed)])
    return {
        "world": world,
        "model": str(path),
        "camera": _camera(world, camera, blocks, seed),
        "act": _act(agent, images, max(3, blocks // 2)),
        "drive": _drive(world, agent, env_cfg, steps, blocks, seed),
        "targets": {"camera_ratio_max": 2.0, "act_ms_max": 2.0, "drive_ratio_min": 0.8},
    }

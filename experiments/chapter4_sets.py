"""Section 4.6's data, taken as the thesis took it: two sets from separate occasions of the
chapter-4 loop, with chapter 4's camera (the fish-eye) and randomisation.

* **Set 2**: the samples (I_t, s_{t-1}, s_t, c_t) that state-based SHOSLIF-N *kept* while it
  was taught incrementally (section 4.5; appendix B shows the thesis's 272), recorded as the
  agent learned them, with the taught agent itself;
* **Set 1**: a separate, denser and more redundant collection: a continuous teacher lap on
  another occasion (another seed: its lighting, passers-by and start), a frame every
  ``spacing_m`` (the thesis: about 500);
* **Set A** (Figs. 4.15, 4.16): straight-corridor views in five heading classes (10, 5, 0, -5
  and -10 degrees of correction), drawn from the fan shots of the teacher's lap of the same
  teaching (the thesis: 100, 20 a class).

Teaching the loop takes minutes, so the taught agent and its kept samples are cached
(``cache_dir("models")``, keyed by everything that made them); Set 1 is a cached collection.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from shoslif_sim.data import SampleBatch, draw_per_class
from shoslif_sim.vocabulary import S

from .rollout import frames_to_batch

HEADING_CLASSES_DEG = (10.0, 5.0, 0.0, -5.0, -10.0)  # Set A's classes 0..4 (Table 2.1's)


@dataclass
class Chapter4Sets:
    """Set 1, Set 2 (with the agent that kept it) and the candidates of Set A."""

    set1: SampleBatch
    set2: SampleBatch
    agent: Any  # the taught StateAgent: Set 2 is what it kept
    fans: SampleBatch  # the teacher lap's straight fan views and their drive frames
    teaching: dict[str, Any]
    world: str
    env: dict[str, Any]

    def set_a(self, per_class: int, seed: int) -> tuple[SampleBatch, np.ndarray]:
        """Set A: ``per_class`` straight views of each heading class (the class whose
        correction is nearest), drawn without replacement; a class with fewer views gives all
        it has."""
        cls = heading_classes(self.fans.heading_correction_deg)
        rng = np.random.default_rng(seed + 1)
        idx = draw_per_class(cls, per_class, rng, len(HEADING_CLASSES_DEG))
        return self.fans[idx], cls[idx]


def heading_classes(corrections_deg) -> np.ndarray:
    """The heading class of each correction: the nearest of :data:`HEADING_CLASSES_DEG`."""
    c = np.asarray(corrections_deg, dtype=np.float64)[:, None]
    return np.argmin(np.abs(c - np.array(HEADING_CLASSES_DEG)[None]), axis=1)


def _key(chapter4, seed: int, what: str) -> str:
    """A content hash of what makes the sets: the world's whole description, the resolved
    env, the navigator's parameters, the teaching, the seed and the package's version (not
    the chapter's other settings, e.g. its laps)."""
    from importlib.metadata import PackageNotFoundError, version

    from shoslif_sim.envs.config import EnvConfig
    from shoslif_sim.worlds import load_world

    try:
        pkg = version("shoslif-sim")
    except PackageNotFoundError:  # pragma: no cover - run from a source tree
        pkg = "?"
    made_of = {
        "what": what,
        "world": load_world(chapter4.world).to_dict(),
        "env": EnvConfig.from_overrides(chapter4.env).model_dump(mode="json"),
        "agent": chapter4.agent,
        "teaching": chapter4.teaching.model_dump(mode="json"),
        "seed": int(seed),
        "version": pkg,
    }
    return hashlib.sha256(json.dumps(made_of, sort_keys=True).encode()).hexdigest()[:16]


class KeptRecorder:
    """Records every sample an on-line learner keeps: wraps its ``learn`` (the one call that
    decides learn-or-discard, section 4.5) for the length of a ``with`` block."""

    def __init__(self, agent):
        self.agent = agent
        self.frames: list[tuple[np.ndarray, int, int, float]] = []

    def __enter__(self):
        learn = type(self.agent).learn

        def recording(image, prev_state, state, heading_correction_deg):
            kept = learn(self.agent, image, prev_state, state, heading_correction_deg)
            if kept:
                self.frames.append(
                    (np.array(image, copy=True), int(prev_state), int(state),
                     float(heading_correction_deg))
                )  # fmt: skip
            return kept

        self.agent.learn = recording
        return self

    def __exit__(self, *exc):
        del self.agent.learn
        return False

    def batch(self, world: str, image_shape) -> SampleBatch:
        from .rollout import Frame

        return frames_to_batch(
            [Frame(img, p, s, h, 0.0, (0.0, 0.0, 0.0), 0, i) for i, (img, p, s, h) in
             enumerate(self.frames)],
            world,
            image_shape,
        )  # fmt: skip


def _save_batch(path, batch: SampleBatch, meta: dict) -> None:
    from .datasets import DatasetWriter

    w = DatasetWriter(path, meta, overwrite=True)
    w.add_episode(batch)
    w.close()


def _load_batch(path) -> SampleBatch | None:
    from .datasets import open_dataset

    try:
        d = open_dataset(path)
        return d.load() if d.complete else None
    except (OSError, ValueError):
        return None  # absent or unreadable: made again


def _taught(chapter4, seed: int, root, key: str, progress: bool):
    """The taught agent, Set 2, the fan views and the teaching's record, from the cache or
    made and cached (atomically: each file complete or absent)."""
    from shoslif_sim.registry import load_agent, make_agent
    from shoslif_sim.vocabulary import IMAGE_SHAPE

    from .report import atomic_write_text
    from .teach import teach

    world, env = chapter4.world, dict(chapter4.env)
    model_path = root / f"ann-set2-{key}.shoslif"
    set2_path, fans_path, info_path = (root / f"ann-{n}-{key}" for n in ("set2", "fans", "info"))
    set2, fans = _load_batch(set2_path), _load_batch(fans_path)
    agent = None
    if set2 is not None and fans is not None and model_path.exists() and info_path.exists():
        agent = load_agent(model_path)
        taught = json.loads(info_path.read_text())
    if agent is None:
        agent = make_agent("shoslif-state", {**chapter4.agent, "random_state": seed})
        record: list = []
        with KeptRecorder(agent) as kept:
            taught = teach(agent, world, chapter4.teaching, seed=seed, env_config=env,
                           check_env_config=env, record=record, progress=progress)  # fmt: skip
        taught = {k: v for k, v in taught.items() if k != "tree"}
        set2 = kept.batch(world, IMAGE_SHAPE)
        if len(set2) != agent.n_learned:
            raise RuntimeError(
                f"recorded {len(set2)} kept samples; the agent has {agent.n_learned}"
            )
        straight = [f for f in record if f.state == S == f.prev_state]
        fans = frames_to_batch(
            [f for i, f in enumerate(straight) if f.kind == "shot"
             or (i + 1 < len(straight) and straight[i + 1].kind == "shot")],
            world,
            IMAGE_SHAPE,
        )  # fmt: skip
        meta = {"world": world, "what": "ann sets", "key": key}
        _save_batch(set2_path, set2, meta)
        _save_batch(fans_path, fans, meta)
        agent.save(model_path)  # atomic
        atomic_write_text(info_path, json.dumps(taught))
    return agent, set2, fans, taught


def chapter4_sets(
    chapter4, seed: int, set1_seed_offset: int, set1_spacing_m: float, progress: bool = False
) -> Chapter4Sets:
    """Teach (or take from the cache) state-based SHOSLIF-N as ``chapter4`` (the chapter-4
    ``Settings``) says, recording the samples it keeps (Set 2) and the teacher lap's straight
    fan views (Set A's candidates); collect Set 1 on another occasion."""
    import fcntl

    from shoslif_sim.worlds import cache_dir

    from .collect import cached_collection

    world, env = chapter4.world, dict(chapter4.env)
    root = cache_dir("models")
    root.mkdir(parents=True, exist_ok=True)
    key = _key(chapter4, seed, "ann-sets-v1")
    with open(root / f"ann-{key}.lock", "w") as lock:  # one process teaches, others wait
        fcntl.flock(lock, fcntl.LOCK_EX)
        agent, set2, fans, taught = _taught(chapter4, seed, root, key, progress)
    set1 = cached_collection(
        world, 1, "continuous", seed + set1_seed_offset, set1_spacing_m, env_config=env
    ).load()
    return Chapter4Sets(set1, set2, agent, fans, taught, world, env)

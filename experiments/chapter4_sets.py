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

Teaching the loop takes minutes, so chapter 4's teaching is made once (:func:`taught_loop`):
chapter 4 drives the agent and trains the stateless agent and the networks on its teacher
frames, and this comparison takes its sets from it.  It is cached (``cache_dir("models")``,
keyed by everything that made it, the package's code included); Set 1 is a cached
collection.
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

        def recording(image, prev_state, state, heading_correction_deg, *args, **kwargs):
            kept = learn(
                self.agent, image, prev_state, state, heading_correction_deg, *args, **kwargs
            )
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


@dataclass
class TaughtLoop:
    """Chapter 4's teaching of state-based SHOSLIF-N, made once and shared: the taught agent
    (as loaded from its saved model, so that a cached and a fresh teaching drive alike), the
    samples it kept (Set 2), the teacher lap's straight fan views (Set A's candidates), every
    frame the teacher's drive presented (``teacher``: what the stateless agent and the
    networks of section 4.6 learn), the teaching's record and how long it took."""

    agent: Any
    set2: SampleBatch
    fans: SampleBatch
    teacher: SampleBatch
    taught: dict[str, Any]
    teach_s: float


def source_digest() -> str:
    """A hash of the package's Python sources: a cached teaching is made again when the code
    that taught it changed (the version number alone does not change in a source tree)."""
    from importlib import resources

    h = hashlib.sha256()
    packages = ("shoslif_sim", "shoslif_sim.envs", "shoslif_sim.envs.backends",
                "shoslif_sim.worlds", "shoslif_sim.baselines", "shoslif_sim.experiments",
                "shoslif_sim.experiments.chapters")  # fmt: skip
    for pkg in packages:
        root = resources.files(pkg)
        for f in sorted((e for e in root.iterdir() if e.name.endswith(".py")),
                        key=lambda e: e.name):  # fmt: skip
            h.update(f"{pkg}/{f.name}\0".encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _taught(chapter4, seed: int, root, key: str, progress: bool) -> TaughtLoop:
    """The teaching, from the cache or made and cached (atomically: each file complete or
    absent; the model last, so that a model on disk means its sets are too)."""
    import time

    from shoslif_sim.registry import load_agent, make_agent
    from shoslif_sim.vocabulary import IMAGE_SHAPE

    from .report import atomic_write_text
    from .teach import teach

    world, env = chapter4.world, dict(chapter4.env)
    model_path = root / f"chapter4-model-{key}.shoslif"
    paths = {n: root / f"chapter4-{n}-{key}" for n in ("set2", "fans", "teacher", "info")}
    if model_path.exists() and paths["info"].exists():
        batches = {n: _load_batch(paths[n]) for n in ("set2", "fans", "teacher")}
        if all(b is not None for b in batches.values()):
            info = json.loads(paths["info"].read_text())
            return TaughtLoop(load_agent(model_path), **batches, taught=info["taught"],
                              teach_s=float(info["teach_s"]))  # fmt: skip
    agent = make_agent("shoslif-state", {**chapter4.agent, "random_state": seed})
    record: list = []
    t0 = time.perf_counter()
    with KeptRecorder(agent) as kept:
        taught = teach(agent, world, chapter4.teaching, seed=seed, env_config=env,
                       check_env_config=env, record=record, progress=progress)  # fmt: skip
    teach_s = time.perf_counter() - t0
    taught = {k: v for k, v in taught.items() if k != "tree"}
    set2 = kept.batch(world, IMAGE_SHAPE)
    if len(set2) != agent.n_learned:
        raise RuntimeError(f"recorded {len(set2)} kept samples; the agent has {agent.n_learned}")
    straight = [f for f in record if f.state == S == f.prev_state]
    fans = frames_to_batch(
        [f for i, f in enumerate(straight) if f.kind == "shot"
         or (i + 1 < len(straight) and straight[i + 1].kind == "shot")],
        world,
        IMAGE_SHAPE,
    )  # fmt: skip
    teacher = frames_to_batch(record, world, IMAGE_SHAPE)
    meta = {"world": world, "what": "chapter 4's teaching", "key": key}
    for name, batch in (("set2", set2), ("fans", fans), ("teacher", teacher)):
        _save_batch(paths[name], batch, meta)
    atomic_write_text(paths["info"], json.dumps({"taught": taught, "teach_s": teach_s}))
    agent.save(model_path)  # atomic, and last
    return TaughtLoop(load_agent(model_path), set2, fans, teacher, taught, teach_s)


def taught_loop(chapter4, seed: int, progress: bool = False) -> TaughtLoop:
    """Teach (or take from the cache) state-based SHOSLIF-N as ``chapter4`` (the chapter-4
    ``Settings``) says, recording the samples it keeps and the frames the teacher presented.
    Chapter 4 and the ANN comparison share it: with the same world, env, navigator, teaching,
    seed and code, the loop is taught once (``cache_dir("models")/chapter4-*``)."""
    import fcntl

    from shoslif_sim.worlds import cache_dir

    root = cache_dir("models")
    root.mkdir(parents=True, exist_ok=True)
    key = _key(chapter4, seed, f"chapter4-teaching-v2-{source_digest()}")
    with open(root / f"chapter4-{key}.lock", "w") as lock:  # one process teaches, others wait
        fcntl.flock(lock, fcntl.LOCK_EX)
        return _taught(chapter4, seed, root, key, progress)


def chapter4_sets(
    chapter4, seed: int, set1_seed_offset: int, set1_spacing_m: float, progress: bool = False
) -> Chapter4Sets:
    """Section 4.6's sets: chapter 4's teaching (:func:`taught_loop`) gives Set 2 and Set A's
    candidates; Set 1 is collected on another occasion."""
    from .collect import cached_collection

    t = taught_loop(chapter4, seed, progress)
    env = dict(chapter4.env)
    set1 = cached_collection(
        chapter4.world, 1, "continuous", seed + set1_seed_offset, set1_spacing_m, env_config=env
    ).load()
    return Chapter4Sets(set1, t.set2, t.agent, t.fans, t.taught, chapter4.world, env)

"""Thesis chapter 3 (on-line incremental learning): Table 3.1, Fig. 3.5 and Fig. 3.8.

* Table 3.1: macro and micro nodes per level after learning about 180 accepted images of a
  teaching drive (P1 = 50, P2 = 10).
* Fig. 3.5: heading errors on a disjoint test set of straight and corner images: the single
  path, P competitive paths, and a linear search over all accepted images.
* Fig. 3.8 (and 3.4): the learning time of each accepted sample for ILA0, ILA1 and ILA2 when
  400 samples are always accepted (P1 = 150, P2 = 30), from ``bench_incremental``.
"""

from __future__ import annotations

from functools import cached_property
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from shoslif_sim.agent import IncrementalAgent
from shoslif_sim.envs import CorridorEnv
from shoslif_sim.preprocess import Preprocessor
from shoslif_sim.vocabulary import S

from ..benchmarks.incremental import bench_incremental
from ..report import save_figure, write_json, write_table
from ..rollout import Episode, TeacherPilot, drive_frame
from . import ArtefactContext, artefact

THESIS = {
    "table_3_1": {
        "macro_per_level": [1, 2, 4, 2, 0, 0, 0],
        "micro_per_level": [0, 0, 0, 6, 16, 20, 4],
        "accepted": 180,
        "macro": 9,
        "micro": 46,
        "nodes": 55,
        "levels": 7,
    },
    "fig_3_5": {"test_images": 328, "straight": 195, "corner": 133, "accepted": 180},
}


class Timing(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    n: int = Field(ge=2)
    P1: int = Field(ge=2)
    P2: int = Field(ge=2)
    n_large: int = Field(ge=2)
    repeats: int = Field(ge=1)


class Settings(BaseModel):
    """Every number of the chapter (``experiments/configs/chapter3.yaml``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    world: str
    accepted: int = Field(ge=1)
    tolerance_deg: float = Field(ge=0)
    P1: int = Field(ge=2)
    P2: int = Field(ge=2)
    test_straight: int = Field(ge=1)
    test_corner: int = Field(ge=1)
    competitive_paths: int = Field(ge=1)
    timing: Timing
    quick: dict[str, Any] = {}


class Context(ArtefactContext):
    """The incremental tree of one teaching drive, taught once."""

    settings: Settings

    @cached_property
    def agent(self) -> IncrementalAgent:
        st = self.settings
        return teaching_drive(st.world, st.accepted, self.seed, st.tolerance_deg, st.P1, st.P2)


def teaching_drive(
    world: str,
    target: int,
    seed: int,
    tolerance_deg: float = 3.0,
    P1: int = 50,
    P2: int = 10,
    max_laps: int = 6,
) -> IncrementalAgent:
    """Teacher drives, every frame learned or rejected, until ``target`` are accepted."""
    agent = IncrementalAgent(P1=P1, P2=P2, tolerance_deg=tolerance_deg, random_state=seed)
    env = CorridorEnv(world)
    try:
        for lap in range(max_laps):
            pilot = TeacherPilot(np.random.default_rng(seed + lap))
            for obs, info, prev, _ in Episode(env, pilot, seed=seed + lap):
                agent.learn_frame(
                    obs,
                    prev,
                    info["state"],
                    info["teacher_correction_deg"],
                    info["teacher_speed_mps"],
                )
                if agent.n_learned >= target:
                    return agent
    finally:
        env.close()
    return agent


def test_images(world: str, seed: int, n_straight: int, n_corner: int):
    """Frames of another teacher drive: (images, headings, is_corner)."""
    env = CorridorEnv(world)
    try:
        frames = [
            drive_frame(obs, info, prev)
            for obs, info, prev, _ in Episode(
                env, TeacherPilot(np.random.default_rng(seed)), seed=seed
            )
        ]
    finally:
        env.close()
    imgs = np.array([f.image for f in frames])
    heads = np.array([f.heading_correction_deg for f in frames])
    corner = np.array([f.state != S for f in frames])
    rng = np.random.default_rng(seed)
    s_idx = rng.choice(np.nonzero(~corner)[0], min(n_straight, int((~corner).sum())), False)
    c_idx = rng.choice(np.nonzero(corner)[0], min(n_corner, int(corner.sum())), False)
    idx = np.sort(np.concatenate([s_idx, c_idx]))
    return imgs[idx], heads[idx], corner[idx]


@artefact("table-3.1")
def table_3_1(ctx: Context) -> dict[str, Any]:
    """Macro and micro nodes per level of the incremental tree (P1 = 50, P2 = 10)."""
    agent, out = ctx.agent, ctx.out
    st = agent.tree_.stats()
    th = THESIS["table_3_1"]
    n = max(st["levels"], th["levels"])

    def at(lst, i):
        return lst[i] if i < len(lst) else 0

    rows = [
        [
            i,
            at(st["macro_per_level"], i),
            at(st["micro_per_level"], i),
            at(st["nodes_per_level"], i),
            at(th["macro_per_level"], i),
            at(th["micro_per_level"], i),
            at(th["macro_per_level"], i) + at(th["micro_per_level"], i),
        ]
        for i in range(n)
    ]
    rows.append(
        ["total", st["macro"], st["micro"], st["nodes"], th["macro"], th["micro"], th["nodes"]]
    )
    files = write_table(
        out / "table_3_1",
        [
            "level",
            "macro (ours)",
            "micro (ours)",
            "nodes (ours)",
            "macro (thesis)",
            "micro (thesis)",
            "nodes (thesis)",
        ],
        rows,
        title=f"Table 3.1: the incremental tree after {st['accepted']} "
        f"accepted images (of {st['seen']} seen), P1 = "
        f"{agent.P1}, P2 = {agent.P2}",
    )
    res = {"ours": st, "thesis": th, "files": files}
    write_json(out / "table_3_1.json", res)
    return res


@artefact("fig-3.5")
def fig_3_5(ctx: Context) -> dict[str, Any]:
    """Heading errors on a disjoint test set: one path, P competitive paths, linear search."""
    agent, out, seed, st = ctx.agent, ctx.out, ctx.seed, ctx.settings
    P = st.competitive_paths
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    imgs, truth, corner = test_images(st.world, seed + 5000, st.test_straight, st.test_corner)
    X = Preprocessor(agent.view, agent.normalize).transform(imgs)
    t = agent.tree_
    # the heading of the best match: down one path, among P competitive leaves, or among all
    preds = {
        "single path": [t.y_[t.retrieve(x, k=1)[0][0], 0] for x in X],
        f"{P} competitive paths": [t.y_[t.retrieve(x, k=P)[0][0], 0] for x in X],
        "linear search (all accepted)": [t.y_[t.retrieve(x, linear=True)[0][0], 0] for x in X],
    }
    bins = np.arange(0, 32.5, 2.5)
    fig, axs = plt.subplots(1, 3, figsize=(12, 3.6), sharey=True)
    res = {}
    for ax, (name, p) in zip(axs, preds.items()):
        e = np.abs(np.array(p) - truth)
        ax.hist(np.minimum(e, bins[-1] - 1e-6), bins=bins, color="#4a7bb7", edgecolor="k")
        ax.set_title(f"{name}\nmean {e.mean():.2f} deg", fontsize=9)
        ax.set_xlabel("|heading error| (deg)")
        res[name] = {
            "mean_deg": round(float(e.mean()), 3),
            "median_deg": round(float(np.median(e)), 3),
            "within_5_deg": round(float(np.mean(e <= 5)), 3),
        }
    axs[0].set_ylabel("test images")
    fig.suptitle(
        f"Fig. 3.5: {len(truth)} test images ({int((~corner).sum())} straight, "
        f"{int(corner.sum())} corner), tree of {t.n_} accepted images",
        fontsize=9,
    )
    fig.tight_layout()
    result = {
        "errors": res,
        "test_images": int(len(truth)),
        "straight": int((~corner).sum()),
        "corner": int(corner.sum()),
        "png": save_figure(fig, out / "fig_3_5.png"),
        "thesis": "P competitive paths do better than the single path; linear search "
        "over all accepted images best (Fig. 3.5, qualitative)",
    }
    write_json(out / "fig_3_5.json", result)
    return result


@artefact("fig-3.8")
def fig_3_8(ctx: Context) -> dict[str, Any]:
    """The learning time of each accepted sample, ILA0, ILA1 and ILA2 (bench incremental)."""
    b = bench_incremental(
        **ctx.settings.timing.model_dump(), seed=ctx.seed, figure=ctx.out / "fig_3_8.png"
    )
    write_json(ctx.out / "fig_3_8.json", b)
    return b

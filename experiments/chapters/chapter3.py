"""Thesis chapter 3 (on-line incremental learning): Fig. 3.4, Table 3.1, Fig. 3.5 and Fig. 3.8.

* Fig. 3.4: the learning time of each accepted image of a teaching drive (P1 = 50, P2 = 10;
  the ignored images are not recorded), for ILA0, ILA1 and ILA2 learning the same frames.
* Table 3.1: macro and micro nodes per level after learning about 180 accepted images of a
  teaching drive (P1 = 50, P2 = 10).
* Fig. 3.5: heading errors on a disjoint test set of straight and corner images: the single
  path, P competitive paths, and a linear search over all accepted images.
* Fig. 3.8: the learning time of each accepted sample for ILA0, ILA1 and ILA2 when 400 samples
  are always accepted (P1 = 150, P2 = 30), from ``bench_incremental``.

The teaching drive's frames are driven once and kept: Table 3.1's tree and Fig. 3.4's timing
records learn the same frames, in the same order.
"""

from __future__ import annotations

import time
from functools import cached_property
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from shoslif_sim.agent import IncrementalAgent
from shoslif_sim.envs import CorridorEnv
from shoslif_sim.preprocess import Preprocessor
from shoslif_sim.vocabulary import S

from ..benchmarks.incremental import bench_incremental
from ..report import pyplot, save_figure, write_json, write_table
from ..rollout import Episode, Frame, TeacherPilot, drive_frame
from . import ArtefactContext, Claim, artefact

THESIS = {
    "fig_3_4": {
        "accepted": 182,
        "P1": 50,
        "P2": 10,
        "typical_s": 0.3,
        "peak_s": 1.0,
        "machine": "SparcStation-2",
    },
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
VARIANTS = ("ila0", "ila1", "ila2")


class Timing(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    n: int = Field(ge=2)
    P1: int = Field(ge=2)
    P2: int = Field(ge=2)
    n_large: int = Field(ge=2)
    repeats: int = Field(ge=1)


class TimingRecord(BaseModel):
    """Fig. 3.4: the teaching drive's frames learned until ``accepted`` are accepted, with P1
    and P2, by each ILA; per accepted image the least-disturbed of ``repeats`` replays."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    accepted: int = Field(ge=2)
    P1: int = Field(ge=2)
    P2: int = Field(ge=2)
    repeats: int = Field(ge=1)


class Settings(BaseModel):
    """Every number of the chapter (``experiments/configs/chapter3.yaml``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    world: str
    accepted: int = Field(ge=1)
    tolerance_deg: float = Field(ge=0)
    P1: int = Field(ge=2)
    P2: int = Field(ge=2)
    max_laps: int = Field(ge=1)
    test_straight: int = Field(ge=1)
    test_corner: int = Field(ge=1)
    competitive_paths: int = Field(ge=1)
    timing_record: TimingRecord
    timing: Timing
    quick: dict[str, Any] = {}


class TeacherFrames:
    """The frames of the teacher's drives of ``world`` (lap ``i`` seeded ``seed + i``, at most
    ``max_laps``), driven only as far as they are asked for and kept, so that every learner
    that iterates them sees the same frames in the same order (section 3.5's teaching drive).
    """

    def __init__(self, world: str, seed: int, max_laps: int = 6):
        self.world, self.seed, self.max_laps = world, int(seed), int(max_laps)
        self.frames: list[Frame] = []
        self._source = self._drive()

    def _drive(self):
        env = CorridorEnv(self.world)
        try:
            for lap in range(self.max_laps):
                pilot = TeacherPilot(np.random.default_rng(self.seed + lap))
                for obs, info, prev, _ in Episode(env, pilot, seed=self.seed + lap):
                    yield drive_frame(obs, info, prev, lap)
        finally:
            env.close()

    def __iter__(self):
        i = 0
        while True:
            if i == len(self.frames):
                nxt = next(self._source, None)
                if nxt is None:
                    return
                self.frames.append(nxt)
            yield self.frames[i]
            i += 1


class Context(ArtefactContext):
    """The frames of one teaching drive, driven once, and the incremental tree taught on them."""

    settings: Settings

    @cached_property
    def frames(self) -> TeacherFrames:
        return TeacherFrames(self.settings.world, self.seed, self.settings.max_laps)

    @cached_property
    def agent(self) -> IncrementalAgent:
        st = self.settings
        return learn_frames(self.frames, st.accepted, self.seed, st.tolerance_deg, st.P1, st.P2)


def teaching_drive(
    world: str,
    target: int,
    seed: int,
    tolerance_deg: float = 3.0,
    P1: int = 50,
    P2: int = 10,
    max_laps: int = 6,
    frames: TeacherFrames | None = None,
) -> IncrementalAgent:
    """Teacher drives (``frames``, or new ones of ``world``), every frame learned or rejected,
    until ``target`` are accepted."""
    frames = frames if frames is not None else TeacherFrames(world, seed, max_laps)
    return learn_frames(frames, target, seed, tolerance_deg, P1, P2)


def learn_frames(
    frames,
    target: int,
    seed: int,
    tolerance_deg: float,
    P1: int,
    P2: int,
    variant: str = "ila2",
    on_learned=None,
) -> IncrementalAgent:
    """``shoslif-incremental`` (the ILA ``variant``) learning or rejecting ``frames`` in order
    until ``target`` are accepted; ``on_learned(agent)`` after each accepted one."""
    agent = IncrementalAgent(
        P1=P1, P2=P2, variant=variant, tolerance_deg=tolerance_deg, random_state=seed
    )
    for f in frames:
        learned = agent.learn_frame(
            f.image, f.prev_state, f.state, f.heading_correction_deg, f.speed_mps
        )
        if learned and on_learned is not None:
            on_learned(agent)
        if agent.n_learned >= target:
            break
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


# ----------------------------------------------------------------------------- Fig. 3.4


def timing_record(
    frames, target: int, P1: int, P2: int, tolerance_deg: float, seed: int, variant: str
) -> dict[str, Any]:
    """One ILA learning ``frames`` on-line until ``target`` are accepted: the learning time of
    each accepted image (the ignored ones not recorded) and the accepted images at which a
    macro node was fixed (its child RPTs rebuilt), numbered from 0."""
    rebuilds: list[int] = []
    fixed = [0]

    def on_learned(agent) -> None:
        n = sum(1 for node in agent.tree_.nodes() if node.fixed)
        if n > fixed[0]:
            rebuilds.append(agent.n_learned - 1)
        fixed[0] = n

    agent = learn_frames(frames, target, seed, tolerance_deg, P1, P2, variant, on_learned)
    return {
        "times_ms": np.array(agent.learning_times_ms),
        "rebuilds": rebuilds,
        "accepted": agent.n_learned,
        "seen": agent.n_seen,
    }


def timing_summary(times_ms: np.ndarray, rebuilds: list[int], seen: int) -> dict[str, Any]:
    """The figures of one timing record: maximum, median, the slowest image and whether it
    was one where a macro node was fixed."""
    t = np.asarray(times_ms, np.float64)
    top = int(t.argmax())
    return {
        "accepted": int(len(t)),
        "seen": int(seen),
        "max_ms": round(float(t.max()), 3),
        "median_ms": round(float(np.median(t)), 3),
        "p90_ms": round(float(np.percentile(t, 90)), 3),
        "argmax": top,
        "rebuilds": [int(r) for r in rebuilds],
        "max_at_rebuild": top in rebuilds,
        "times_ms": np.round(t, 4).tolist(),
    }


def plot_timing_record(records: dict[str, dict[str, Any]], path, P1: int, P2: int) -> str:
    """One panel per ILA: the learning time of each accepted image, rebuilds marked."""
    plt = pyplot()

    fig, axs = plt.subplots(1, len(records), figsize=(4.2 * len(records), 3.4), squeeze=False)
    for ax, (v, r) in zip(axs[0], records.items()):
        t = np.array(r["times_ms"])
        ax.plot(np.arange(1, len(t) + 1), t, lw=0.7)
        rb = np.array(r["rebuilds"], np.int64)
        if len(rb):
            ax.plot(rb + 1, t[rb], "v", color="#d03020", ms=5, label="a macro node fixed")
            ax.legend(fontsize=7)
        ax.set_title(
            f"{v.upper()}: max {r['max_ms']:.1f} ms, median {r['median_ms']:.2f} ms", fontsize=9
        )
        ax.set_xlabel("accepted image")
    axs[0][0].set_ylabel("learning time (ms)")
    fig.suptitle(
        f"Fig. 3.4: time to learn each accepted image of a teaching drive (P1 = {P1}, "
        f"P2 = {P2}; ignored images not recorded)",
        fontsize=9,
    )
    fig.tight_layout()
    return save_figure(fig, path)


def _ila(f: dict[str, Any], v: str) -> dict[str, Any]:
    return f["variants"][v]


def _peak_share(f: dict[str, Any], v: str) -> float:
    return _ila(f, v)["median_ms"] / _ila(f, v)["max_ms"]


def _rebuild_times(f: dict[str, Any], v: str) -> str:
    r = _ila(f, v)
    return ", ".join(f"{i + 1}: {r['times_ms'][i]:.2f} ms" for i in r["rebuilds"]) or "none"


FIG_3_4_CLAIMS = [
    Claim(
        "Learning an accepted image typically takes well under its peak time (ILA1, taken as "
        "Fig. 3.4(b)): the median under 0.3 of the maximum",
        "typically within 0.3 s, about 1 s at times (SparcStation-2)",
        lambda f: _peak_share(f, "ila1") <= f["thesis"]["typical_s"] / f["thesis"]["peak_s"],
        lambda f: (
            f"median {_ila(f, 'ila1')['median_ms']:.2f} ms, maximum "
            f"{_ila(f, 'ila1')['max_ms']:.1f} ms ({_peak_share(f, 'ila1'):.2f} of it)"
        ),
        lambda f: (
            f"ILA1's median {_ila(f, 'ila1')['median_ms']:.2f} ms is "
            f"{_peak_share(f, 'ila1'):.2f} of its maximum {_ila(f, 'ila1')['max_ms']:.2f} ms"
        ),
    ),
    Claim(
        "The slowest accepted image is one where a macro node reaches P1 and its child RPTs "
        "are rebuilt (ILA1)",
        "about 1 s when a non-fixed macro node reaches P1 (section 3.5)",
        lambda f: bool(_ila(f, "ila1")["max_at_rebuild"]),
        lambda f: (
            f"slowest: image {_ila(f, 'ila1')['argmax'] + 1}; macro nodes fixed at "
            f"images {[i + 1 for i in _ila(f, 'ila1')['rebuilds']]}"
        ),
        lambda f: (
            f"ILA1's slowest image ({_ila(f, 'ila1')['argmax'] + 1}, "
            f"{_ila(f, 'ila1')['max_ms']:.2f} ms) fixed no macro node; the images that did "
            f"took {_rebuild_times(f, 'ila1')}"
        ),
    ),
    Claim(
        "ILA1 improves on ILA0: its peak learning time is lower",
        "'the improvement of ILA1 over ILA0 is obvious' (Fig. 3.4)",
        lambda f: _ila(f, "ila1")["max_ms"] < _ila(f, "ila0")["max_ms"],
        lambda f: (
            f"ILA1 {_ila(f, 'ila1')['max_ms']:.1f} ms against ILA0 "
            f"{_ila(f, 'ila0')['max_ms']:.1f} ms"
        ),
        lambda f: (
            f"ILA0's maximum {_ila(f, 'ila0')['max_ms']:.2f} ms (image "
            f"{_ila(f, 'ila0')['argmax'] + 1}) against ILA1's {_ila(f, 'ila1')['max_ms']:.2f} ms "
            f"(image {_ila(f, 'ila1')['argmax'] + 1})"
        ),
    ),
]


@artefact("fig-3.4", claims=FIG_3_4_CLAIMS)
def fig_3_4(ctx: Context) -> dict[str, Any]:
    """The learning time of each accepted image of the teaching drive, ILA0, ILA1 and ILA2
    (section 3.5, Fig. 3.4: P1 = 50, P2 = 10, the ignored images not recorded)."""
    st, r = ctx.settings, ctx.settings.timing_record
    records = {}
    for v in VARIANTS:
        runs = [
            timing_record(ctx.frames, r.accepted, r.P1, r.P2, st.tolerance_deg, ctx.seed, v)
            for _ in range(r.repeats)
        ]
        if any(x["rebuilds"] != runs[0]["rebuilds"] for x in runs):
            raise RuntimeError(f"{v}: the replays of the teaching drive learned differently")
        least = np.min([x["times_ms"] for x in runs], axis=0)  # the least-disturbed replay
        records[v] = timing_summary(least, runs[0]["rebuilds"], runs[0]["seen"])
    res = {
        "variants": records,
        "P1": r.P1,
        "P2": r.P2,
        "repeats": r.repeats,
        "tolerance_deg": st.tolerance_deg,
        "png": plot_timing_record(records, ctx.out / "fig_3_4.png", r.P1, r.P2),
        "thesis": THESIS["fig_3_4"],
    }
    write_json(ctx.out / "fig_3_4.json", res)
    return res


# ---------------------------------------------------------------------------- Table 3.1


def self_retrieval(tree) -> float:
    """The share of the accepted samples that the single path retrieves exactly (Property 1
    of section 3.4.1: every one)."""
    hits = 0
    for i in range(tree.n_):
        idx, dist = tree.retrieve(tree.X_[i], k=1)
        hits += int(idx[0] == i or dist[0] == 0.0)
    return hits / max(tree.n_, 1)


def _deepest(levels: list[int]) -> int:
    return max(i for i, v in enumerate(levels) if v > 0)


TABLE_3_1_CLAIMS = [
    Claim(
        "Every accepted image retrieves itself down the single path (Property 1)",
        "Property 1 (section 3.4.1): accepted learned images are perfectly retrieved",
        lambda f: f["self_retrieval"] == 1.0,
        lambda f: f"{f['self_retrieval']:.1%} of {f['ours']['accepted']} accepted images",
        lambda f: (
            f"{round((1 - f['self_retrieval']) * f['ours']['accepted'])} accepted images "
            "retrieve another one"
        ),
    ),
    Claim(
        "Micro nodes outnumber macro nodes",
        "46 micro against 9 macro nodes (180 accepted images)",
        lambda f: f["ours"]["micro"] > f["ours"]["macro"],
        lambda f: f"{f['ours']['micro']} micro against {f['ours']['macro']} macro nodes",
        lambda f: f"{f['ours']['fixed']} macro nodes fixed of {f['ours']['macro']}",
    ),
    Claim(
        "The macro tree is the top of the tree and the micro trees grow beneath it",
        "macro nodes at levels 0-3, micro nodes at levels 3-6",
        lambda f: _deepest(f["ours"]["macro_per_level"]) < _deepest(f["ours"]["micro_per_level"]),
        lambda f: (
            f"macro nodes down to level {_deepest(f['ours']['macro_per_level'])}, micro "
            f"nodes down to level {_deepest(f['ours']['micro_per_level'])}"
        ),
    ),
]


@artefact("table-3.1", claims=TABLE_3_1_CLAIMS)
def table_3_1(ctx: Context) -> dict[str, Any]:
    """Macro and micro nodes per level of the incremental tree (section 3.5, Table 3.1:
    P1 = 50, P2 = 10)."""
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
    res = {
        "ours": st,
        "self_retrieval": round(self_retrieval(agent.tree_), 4),
        "thesis": th,
        "files": files,
    }
    write_json(out / "table_3_1.json", res)
    return res


# ----------------------------------------------------------------------------- Fig. 3.5


def _mean(f: dict[str, Any], name: str) -> float:
    return f["errors"][name]["mean_deg"]


FIG_3_5_CLAIMS = [
    Claim(
        "P competitive paths retrieve better headings than the single path",
        "'the use of P competitive paths does provide better results' (Fig. 3.5)",
        lambda f: _mean(f, f["paths_name"]) < _mean(f, "single path"),
        lambda f: (
            f"mean {_mean(f, f['paths_name']):.2f} deg ({f['paths_name']}) against "
            f"{_mean(f, 'single path'):.2f} deg (single path)"
        ),
        lambda f: (
            f"the single path's mean error {_mean(f, 'single path'):.2f} deg against "
            f"{_mean(f, f['paths_name']):.2f} deg with {f['paths_name']}"
        ),
    ),
    Claim(
        "A linear search over all accepted images errs no more than the single path",
        "the linear search: the best match among all 180 accepted images (Fig. 3.5)",
        lambda f: _mean(f, "linear search (all accepted)") <= _mean(f, "single path"),
        lambda f: (
            f"mean {_mean(f, 'linear search (all accepted)'):.2f} deg against "
            f"{_mean(f, 'single path'):.2f} deg (single path)"
        ),
    ),
]


@artefact("fig-3.5", claims=FIG_3_5_CLAIMS)
def fig_3_5(ctx: Context) -> dict[str, Any]:
    """Heading errors on a disjoint test set: one path, P competitive paths, linear search
    (section 3.5, Fig. 3.5)."""
    agent, out, seed, st = ctx.agent, ctx.out, ctx.seed, ctx.settings
    P = st.competitive_paths
    plt = pyplot()

    imgs, truth, corner = test_images(st.world, seed + 5000, st.test_straight, st.test_corner)
    X = Preprocessor(agent.view, agent.normalize).transform(imgs)
    t = agent.tree_
    # the heading of the best match: down one path, among P competitive leaves, or among all
    paths = f"{P} competitive paths"
    preds = {
        "single path": [t.y_[t.retrieve(x, k=1)[0][0], 0] for x in X],
        paths: [t.y_[t.retrieve(x, k=P)[0][0], 0] for x in X],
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
        "paths_name": paths,
        "test_images": int(len(truth)),
        "straight": int((~corner).sum()),
        "corner": int(corner.sum()),
        "png": save_figure(fig, out / "fig_3_5.png"),
        "thesis": "P competitive paths do better than the single path; linear search "
        "over all accepted images best (Fig. 3.5, qualitative)",
    }
    write_json(out / "fig_3_5.json", result)
    return result


# ----------------------------------------------------------------------------- Fig. 3.8


def eigenvector_times(X: np.ndarray, P1: int, reps: int = 20) -> dict[str, float]:
    """The median time (ms) of the dominant eigenvector of a macro node holding ``P1`` of the
    samples ``X``, as each ILA computes it when the node is fixed: the power method (ILA0,
    K_p iterations), RQCG from a random start (ILA1, K_r), and RQCG warm-started from the
    estimate of P1 - 1 samples (ILA2, K_ri; section 3.3.3)."""
    from shoslif_sim.eigen import power_method, rqcg, warm_start
    from shoslif_sim.ila import IncrementalRPT

    p = IncrementalRPT()  # the default iteration counts

    def gram(U):
        C = U - U.mean(axis=0)
        return C @ C.T / len(U)

    W, W_prev = gram(X[:P1]), gram(X[: P1 - 1])
    w_prev, _, _ = rqcg(W_prev, max_iter=p.rqcg_iter)
    x0 = warm_start(w_prev, P1)
    calls = {
        "power_ms": lambda: power_method(W, max_iter=p.power_iter, tol=0.0),
        "rqcg_ms": lambda: rqcg(W, max_iter=p.rqcg_iter),
        "rqcg_warm_ms": lambda: rqcg(W, x0=x0, max_iter=p.rqcg_incremental_iter),
    }
    out = {}
    for name, fn in calls.items():
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t0)
        out[name] = round(float(np.median(ts)) * 1e3, 4)
    return out


def _ila2_why(f: dict[str, Any]) -> str:
    e = f["eigenvector_ms"]
    saving = e["rqcg_ms"] - e["rqcg_warm_ms"]
    return (
        f"ILA2's maximum {f['ila2_max_ms']:.1f} ms (sample {f['ila2_argmax'] + 1}) against "
        f"ILA1's {f['ila1_max_ms']:.1f} ms (sample {f['ila1_argmax'] + 1}): the eigenvector "
        f"ILA2 warm-starts costs {e['rqcg_ms']:.3f} ms by RQCG and {e['rqcg_warm_ms']:.3f} ms "
        f"warm at P1 = {f['P1']}, so ILA2 can save at most {saving:.3f} ms, "
        f"{saving / f['ila1_max_ms']:.1%} of ILA1's peak; the rest of a peak, the child RPTs' "
        f"rebuild by (3.12), is the same in both; medians {f['ila2_median_ms']:.2f} ms (ILA2) "
        f"and {f['ila1_median_ms']:.2f} ms (ILA1)"
    )


FIG_3_8_CLAIMS = [
    Claim(
        "ILA1's maximum response time is well below ILA0's",
        "1.1 s against 7.3 s (P1 = 150, P2 = 30, SPARC-20/model61)",
        lambda f: f["ila1_max_ms"] < f["ila0_max_ms"],
        lambda f: f"{f['ila1_max_ms']:.1f} ms against {f['ila0_max_ms']:.1f} ms",
        lambda f: (
            f"ILA0's maximum {f['ila0_max_ms']:.1f} ms (sample {f['ila0_argmax'] + 1}); "
            f"its power method costs {f['eigenvector_ms']['power_ms']:.3f} ms against RQCG's "
            f"{f['eigenvector_ms']['rqcg_ms']:.3f} ms at P1 = {f['P1']}"
        ),
    ),
    Claim(
        "ILA2's maximum response time is below ILA1's",
        "0.9 s against 1.1 s ('less, but still visible')",
        lambda f: f["ila2_max_ms"] < f["ila1_max_ms"],
        lambda f: f"{f['ila2_max_ms']:.1f} ms against {f['ila1_max_ms']:.1f} ms",
        _ila2_why,
    ),
    Claim(
        "The incremental learning runs on-line in real time: ILA2's 99th percentile over the "
        "large set is under one control period",
        "'the incremental learning can be done on-line in real time' (section 3.6)",
        lambda f: f["ila2_p99_ms_large"] < f["control_period_ms"],
        lambda f: (
            f"{f['ila2_p99_ms_large']:.1f} ms over {f['n_large']} samples; control "
            f"period {f['control_period_ms']:.0f} ms"
        ),
        lambda f: (
            f"ILA2's 99th percentile {f['ila2_p99_ms_large']:.1f} ms, maximum "
            f"{f['ila2_max_ms_large']:.1f} ms, over {f['n_large']} samples"
        ),
    ),
]


@artefact("fig-3.8", claims=FIG_3_8_CLAIMS)
def fig_3_8(ctx: Context) -> dict[str, Any]:
    """The learning time of each accepted sample, ILA0, ILA1 and ILA2, every sample accepted
    (section 3.5, Fig. 3.8; ``bench_incremental``), with the eigenvector's share of a peak."""
    from shoslif_sim.envs.config import EnvConfig

    from ..imagebank import corridor_images

    t = ctx.settings.timing
    b = bench_incremental(**t.model_dump(), seed=ctx.seed, figure=ctx.out / "fig_3_8.png")
    bank = corridor_images(max(t.n, t.n_large), seed=ctx.seed)  # the benchmark's, cached
    X = Preprocessor("global", "zscore").transform(bank.image[: t.P1]).astype(np.float64)
    b["eigenvector_ms"] = eigenvector_times(X, t.P1)
    b["control_period_ms"] = round(1e3 / EnvConfig().physics.control_hz, 3)
    write_json(ctx.out / "fig_3_8.json", b)
    return b

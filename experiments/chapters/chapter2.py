"""Thesis chapter 2 on the simulator's ``eb2_corner``: Table 2.1, Figs. 2.10-2.14, Table 2.4.

The learning set follows section 2.6.1 and Table 2.1: fan-protocol drives give 210 images of a
straight corridor in five heading classes (class 0 wants a 10 degree correction, 1: 5, 2: 0,
3: -5, 4: -10) and 108 of the corner (class 5); a disjoint test set from other drives has 170
straight and 34 corner images (Fig. 2.14's 204).  Every function writes its table (Markdown and
CSV) or figure (PNG) into ``out`` and returns its numbers, with the thesis's beside them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from shoslif_sim.data import SampleBatch
from shoslif_sim.features import dkl, fisher_ratio, mef
from shoslif_sim.preprocess import Preprocessor
from shoslif_sim.rpt import RPTRegressor
from shoslif_sim.worlds import load_layout
from shoslif_sim.worlds.geometry import wrap_angle

from ..collect import FAN_PROTOCOL_OFFSETS_DEG
from ..report import save_figure, write_json, write_table
from . import ArtefactContext, artefact

THESIS = {
    "table_2_1": {
        "mdf": {"nodes_per_level": [1, 2, 4, 8, 10, 14, 22, 8], "nodes": 69, "leaves": 35},
        "mef": {
            "nodes_per_level": [1, 2, 4, 8, 16, 32, 64, 128, 208, 138, 34],
            "nodes": 635,
            "leaves": 318,
        },
    },
    "table_2_4": {
        "n": 2850,
        "tree_ms": 27.7,
        "flat_mef_ms": 738.3,
        "flat_image_ms": 2853.7,
        "speedup_vs_flat_mef": 26.7,
        "speedup_vs_flat_image": 103.0,
    },
}
CLASS_HEADINGS = {0: 10, 1: 5, 2: 0, 3: -5, 4: -10, 5: "corner"}


class Sets(BaseModel):
    """Chapter 2's learning and test sets (section 2.6.1, Table 2.1): fan-protocol drives of
    ``world``, and how many images of each kind are drawn from them."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    world: str
    learn_laps: int = Field(ge=1)
    test_laps: int = Field(ge=1)
    spacing_m: float = Field(gt=0, lt=0.5)
    learn_straight: int = Field(ge=5, multiple_of=5)
    learn_corner: int = Field(ge=1)
    test_straight: int = Field(ge=5, multiple_of=5)
    test_corner: int = Field(ge=1)


class Settings(BaseModel):
    """Every number of the chapter (``experiments/configs/chapter2.yaml``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    sets: Sets
    kcdb_k: int = Field(ge=1)
    tau: float = Field(gt=0)
    retrieval_n: int = Field(ge=10)
    retrieval_queries: int = Field(ge=1)
    quick: dict[str, Any] = {}


def chapter2_sets(quick: bool = False) -> Sets:
    """The sets of the shipped ``chapter2.yaml`` (the ANN comparison's Set 1 and Set 2 too)."""
    from ..config import CONFIG_DIR, load_config
    from . import chapter_settings

    config = load_config(CONFIG_DIR / "chapter2.yaml")
    return chapter_settings("chapter2", config.settings, quick).sets


@dataclass
class Chapter2Data:
    learn: SampleBatch
    learn_class: np.ndarray
    test: SampleBatch
    test_class: np.ndarray
    X_learn: np.ndarray
    X_test: np.ndarray


class Context(ArtefactContext):
    """Chapter 2's learning and test sets, drawn once (the drives are collected once and kept
    in the cache, where the ANN comparison finds them too)."""

    settings: Settings

    @cached_property
    def data(self) -> Chapter2Data:
        return chapter2_data(self.seed, self.settings.sets)

    @cached_property
    def subspace_figures(self) -> dict[str, Any]:
        return _subspace_figures(self)


def fan_classes(batch: SampleBatch, world: str) -> np.ndarray:
    """Table 2.1's classes: 0-4 from the fan's heading offset on straights, 5 at the corner."""
    lay = load_layout(world)
    cls = np.full(len(batch), 5, np.int64)
    offsets = np.array(FAN_PROTOCOL_OFFSETS_DEG)
    for i in np.nonzero(batch.state == 0)[0]:
        x, y, yaw = batch.pose[i]
        proj = lay.centre.project(x, y)
        off = math.degrees(wrap_angle(yaw - proj.path_yaw_rad))
        # an offset of -10 degrees (turned right) wants +10: class 0
        cls[i] = int(np.argmin(np.abs(offsets - off)))
    return cls


def _fans(batch: SampleBatch) -> list[np.ndarray]:
    """Index groups of five straight-corridor shots taken at one position."""
    groups, i = [], 0
    st = batch.state
    while i + 5 <= len(batch):
        if np.all(st[i : i + 5] == 0) and np.allclose(
            batch.pose[i : i + 5, :2], batch.pose[i, :2]
        ):
            groups.append(np.arange(i, i + 5))
            i += 5
        else:
            i += 1
    return groups


def _draw(batch: SampleBatch, n_straight: int, n_corner: int, rng) -> np.ndarray:
    fans = _fans(batch)
    corner = np.nonzero(batch.state != 0)[0]
    if len(fans) * 5 < n_straight or len(corner) < n_corner:
        raise RuntimeError(
            f"not enough images: {len(fans)} fans and {len(corner)} corner "
            f"images for {n_straight} + {n_corner}"
        )
    pick = rng.choice(len(fans), n_straight // 5, replace=False)
    idx = np.concatenate(
        [fans[j] for j in sorted(pick)] + [np.sort(rng.choice(corner, n_corner, replace=False))]
    )
    return idx


def chapter2_data(seed: int, sets: Sets) -> Chapter2Data:
    """Collect (once; the drives are cached) the learning and test drives and draw the sets."""
    from ..collect import cached_collection

    drives = {
        name: cached_collection(sets.world, laps, "fan", s, sets.spacing_m).load()
        for name, laps, s in (
            ("learn", sets.learn_laps, seed),
            ("test", sets.test_laps, seed + 1000),
        )
    }
    rng = np.random.default_rng(seed)
    li = _draw(drives["learn"], sets.learn_straight, sets.learn_corner, rng)
    ti = _draw(drives["test"], sets.test_straight, sets.test_corner, rng)
    learn, test = drives["learn"][li], drives["test"][ti]
    pre = Preprocessor("global", "zscore")
    return Chapter2Data(
        learn,
        fan_classes(learn, sets.world),
        test,
        fan_classes(test, sets.world),
        pre.transform(learn.image),
        pre.transform(test.image),
    )


def _trees(d: Chapter2Data, seed: int) -> dict[str, RPTRegressor]:
    y = d.learn.heading_correction_deg.astype(np.float64)
    corner = (d.learn_class == 5).astype(np.int64)
    hier = np.stack([corner, d.learn_class], axis=1)  # b1 corridor/corner, b2 class
    n = len(y)
    return {
        "mdf": RPTRegressor(feature="mdf", q=n, k=1, random_state=seed).fit(
            d.X_learn, y, labels=d.learn_class
        ),
        "mef": RPTRegressor(feature="mef", root_feature="mdf", q=n, k=1, random_state=seed).fit(
            d.X_learn, y, labels=hier
        ),
    }


@artefact("table-2.1")
def table_2_1(ctx: Context) -> dict[str, Any]:
    """Nodes per level of the MDF and MEF trees over the learning set."""
    d, out, seed = ctx.data, ctx.out, ctx.seed
    trees = _trees(d, seed)
    st = {k: t.tree_.stats() for k, t in trees.items()}
    levels = max(
        len(st["mdf"]["nodes_per_level"]),
        len(st["mef"]["nodes_per_level"]),
        len(THESIS["table_2_1"]["mef"]["nodes_per_level"]),
    )

    def col(lst, i):
        return lst[i] if i < len(lst) else ""

    rows = []
    th = THESIS["table_2_1"]
    for i in range(levels):
        rows.append(
            [
                i,
                col(st["mdf"]["nodes_per_level"], i),
                col(th["mdf"]["nodes_per_level"], i),
                col(st["mef"]["nodes_per_level"], i),
                col(th["mef"]["nodes_per_level"], i),
            ]
        )
    rows.append(
        ["total", st["mdf"]["nodes"], th["mdf"]["nodes"], st["mef"]["nodes"], th["mef"]["nodes"]]
    )
    rows.append(
        [
            "leaves",
            st["mdf"]["leaves"],
            th["mdf"]["leaves"],
            st["mef"]["leaves"],
            th["mef"]["leaves"],
        ]
    )
    n = len(d.learn)
    files = write_table(
        out / "table_2_1",
        ["level", "MDF tree (ours)", "MDF tree (thesis)", "MEF tree (ours)", "MEF tree (thesis)"],
        rows,
        title=f"Table 2.1: nodes per level, {n} learning images "
        f"({int((d.learn_class < 5).sum())} straight, "
        f"{int((d.learn_class == 5).sum())} corner)",
        note="The MEF tree splits its root by the MDF (corridor vs corner).",
    )
    res = {
        "ours": {
            k: {
                kk: v[kk]
                for kk in ("nodes", "leaves", "depth", "nodes_per_level", "leaves_per_level")
            }
            for k, v in st.items()
        },
        "thesis": th,
        "learning_images": n,
        "files": files,
    }
    write_json(out / "table_2_1.json", res)
    return res


def _scatter(ax, Z, cls, title):
    colors = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#555555"]
    for c in np.unique(cls):
        m = cls == c
        ax.scatter(Z[m, 0], Z[m, 1], s=0, c="white")
        for z in Z[m]:
            ax.text(
                z[0],
                z[1],
                str(int(c)),
                color=colors[int(c) % 6],
                fontsize=6,
                ha="center",
                va="center",
            )
    ax.set_xlim(Z[:, 0].min() - 0.05 * np.ptp(Z[:, 0]), Z[:, 0].max() + 0.05 * np.ptp(Z[:, 0]))
    ax.set_ylim(Z[:, 1].min() - 0.05 * np.ptp(Z[:, 1]), Z[:, 1].max() + 0.05 * np.ptp(Z[:, 1]))
    ax.set_title(title, fontsize=9)


def _subspaces(X, cls, tau: float):
    e = mef(X, 2)
    D = dkl(X, cls, tau=tau, n_components=2)
    return (e.mean, e.vectors[:, :2]), (D.mean, D.directions[:, :2]), D


def _subspace_figures(ctx: Context) -> dict[str, Any]:
    """MEF and MDF subspaces: learning and test samples, with the Fisher ratio of each."""
    d, out = ctx.data, ctx.out
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res: dict[str, Any] = {}
    tau = ctx.settings.tau
    (m1, V), (m2, W), D = _subspaces(d.X_learn, d.learn_class, tau)
    straight = d.learn_class < 5
    (m3, V2), (m4, W2), D2 = _subspaces(d.X_learn[straight], d.learn_class[straight], tau)
    tstraight = d.test_class < 5
    panels = {
        "fig_2_10": [
            ("learning set, first two MEFs", (d.X_learn - m1) @ V, d.learn_class),
            ("learning set, first two MDFs", (d.X_learn - m2) @ W, d.learn_class),
        ],
        "fig_2_11": [
            ("test set, MEF subspace", (d.X_test - m1) @ V, d.test_class),
            ("test set, MDF subspace", (d.X_test - m2) @ W, d.test_class),
        ],
        "fig_2_12": [
            (
                "straight learning images, MEFs",
                (d.X_learn[straight] - m3) @ V2,
                d.learn_class[straight],
            ),
            (
                "straight learning images, MDFs",
                (d.X_learn[straight] - m4) @ W2,
                d.learn_class[straight],
            ),
        ],
        "fig_2_13": [
            (
                "straight test images, MEFs",
                (d.X_test[tstraight] - m3) @ V2,
                d.test_class[tstraight],
            ),
            (
                "straight test images, MDFs",
                (d.X_test[tstraight] - m4) @ W2,
                d.test_class[tstraight],
            ),
        ],
    }
    for name, pans in panels.items():
        fig, axs = plt.subplots(1, 2, figsize=(10, 4.4))
        ratios = {}
        for ax, (title, Z, cls) in zip(axs, pans):
            fr = fisher_ratio(Z, cls)
            ratios["mef" if "MEF" in title else "mdf"] = round(fr, 3)
            _scatter(ax, Z, cls, f"{title}\nFisher ratio trace(Sw^-1 Sb) = {fr:.2f}")
        fig.suptitle(
            f"Fig. {name[4:].replace('_', '.')} (digits: classes 0-4 "
            "= 10, 5, 0, -5, -10 deg; 5 = corner)",
            fontsize=9,
        )
        fig.tight_layout()
        res[name] = {"fisher_ratio": ratios, "png": save_figure(fig, out / f"{name}.png")}
    res["mdf_space_dims"] = {"all_classes_m": int(D.m), "straight_only_m": int(D2.m)}
    res["thesis"] = (
        "MDF subspace separates the classes (tighter clusters, farther apart) "
        "where the MEF subspace mixes them; fewer classes cluster tighter still "
        "(Figs. 2.10-2.13, qualitative)"
    )
    write_json(out / "figs_2_10_to_2_13.json", res)
    return res


@artefact("fig-2.10")
def fig_2_10(ctx: Context) -> dict[str, Any]:
    """The learning set in the MEF and MDF subspaces (Figs. 2.10-2.13 are made together)."""
    return ctx.subspace_figures


@artefact("fig-2.11")
def fig_2_11(ctx: Context) -> dict[str, Any]:
    """The test set in the MEF and MDF subspaces."""
    return ctx.subspace_figures


@artefact("fig-2.12")
def fig_2_12(ctx: Context) -> dict[str, Any]:
    """The straight learning images in their own MEF and MDF subspaces."""
    return ctx.subspace_figures


@artefact("fig-2.13")
def fig_2_13(ctx: Context) -> dict[str, Any]:
    """The straight test images in those subspaces."""
    return ctx.subspace_figures


@artefact("fig-2.14")
def fig_2_14(ctx: Context) -> dict[str, Any]:
    """Heading-error histograms on the test set: MEF tree k=1, MDF tree k=1, MDF tree with
    k competitive paths (KCDB)."""
    d, out, seed, k = ctx.data, ctx.out, ctx.seed, ctx.settings.kcdb_k
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trees = _trees(d, seed)
    truth = d.test.heading_correction_deg.astype(np.float64)
    cases = {
        "MEF tree, k = 1": trees["mef"].set_params(k=1),
        "MDF tree, k = 1": trees["mdf"].set_params(k=1),
    }
    errs = {name: np.abs(t.predict(d.X_test) - truth) for name, t in cases.items()}
    trees["mdf"].set_params(k=k)
    errs[f"MDF tree, KCDB k = {k}"] = np.abs(trees["mdf"].predict(d.X_test) - truth)
    bins = np.arange(0, 32.5, 2.5)
    fig, axs = plt.subplots(1, 3, figsize=(12, 3.6), sharey=True)
    res = {}
    for ax, (name, e) in zip(axs, errs.items()):
        ax.hist(np.minimum(e, bins[-1] - 1e-6), bins=bins, color="#4a7bb7", edgecolor="k")
        ax.set_title(f"{name}\nmean {e.mean():.2f} deg, median {np.median(e):.2f}", fontsize=9)
        ax.set_xlabel("|heading error| (deg)")
        res[name] = {
            "mean_deg": round(float(e.mean()), 3),
            "median_deg": round(float(np.median(e)), 3),
            "within_2_5_deg": round(float(np.mean(e <= 2.5)), 3),
            "within_5_deg": round(float(np.mean(e <= 5.0)), 3),
            "histogram": np.histogram(np.minimum(e, bins[-1] - 1e-6), bins)[0].tolist(),
        }
    axs[0].set_ylabel("test images")
    fig.suptitle(
        f"Fig. 2.14: {len(truth)} test images ({int((d.test_class < 5).sum())} "
        f"straight, {int((d.test_class == 5).sum())} corner)",
        fontsize=9,
    )
    fig.tight_layout()
    out_png = save_figure(fig, out / "fig_2_14.png")
    result = {
        "errors": res,
        "bins_deg": bins.tolist(),
        "png": out_png,
        "thesis": "the MDF tree's errors are smaller than the MEF tree's, especially in "
        "the 5-degree bin (Fig. 2.14, qualitative)",
    }
    write_json(out / "fig_2_14.json", result)
    return result


@artefact("table-2.4")
def table_2_4(ctx: Context) -> dict[str, Any]:
    """Tree against flat search timing at the thesis's n = 2850 (the retrieval benchmark)."""
    from ..benchmarks.retrieval import bench_retrieval

    out, n, q = ctx.out, ctx.settings.retrieval_n, ctx.settings.retrieval_queries
    r = bench_retrieval([n], n_queries=q, seed=ctx.seed)["results"][0]
    th = THESIS["table_2_4"]
    rows = [
        [
            "time per retrieval (ms)",
            round(r["tree_us"] / 1e3, 4),
            round(r["flat_mef_us"] / 1e3, 4),
            round(r["flat_image_us"] / 1e3, 4),
            th["tree_ms"],
            th["flat_mef_ms"],
            th["flat_image_ms"],
        ],
        [
            "ratio to the MEF tree",
            1,
            round(r["flat_mef_us"] / r["tree_us"], 1),
            round(r["flat_image_us"] / r["tree_us"], 1),
            1,
            th["speedup_vs_flat_mef"],
            th["speedup_vs_flat_image"],
        ],
    ]
    files = write_table(
        out / "table_2_4",
        [
            "",
            "MEF tree (ours)",
            "flat, MEF space (ours)",
            "flat, image space (ours)",
            "MEF tree (thesis)",
            "flat, MEF space (thesis)",
            "flat, image space (thesis)",
        ],
        rows,
        title=f"Table 2.4: retrieval time, {n} learning images",
        note=f"Ours on this machine (single query, median); MEF space of "
        f"{r['mef_dims']} dimensions; the thesis on a SPARC-10.",
    )
    res = {"ours": r, "thesis": th, "files": files}
    write_json(out / "table_2_4.json", res)
    return res

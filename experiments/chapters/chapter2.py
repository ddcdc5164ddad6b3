"""Thesis chapter 2 on the simulator's ``eb2_corner``: Table 2.1, Figs. 2.10-2.16, Tables 2.2-2.4.

The learning set follows section 2.6.1 and Table 2.1: fan-protocol drives give 210 images of a
straight corridor in five heading classes (class 0 wants a 10 degree correction, 1: 5, 2: 0,
3: -5, 4: -10) and 108 of the corner (class 5); a disjoint test set from other drives has 170
straight and 34 corner images (Fig. 2.14's 204).  The real runs of section 2.6.6 (Tables 2.2
and 2.3) learn the images of three teaching drives of the corner (the thesis's 363: 280
straight, 83 corner); Fig. 2.16 lets the agent trained on the learning set drive the route,
its untrained corner and corridor included.  Every function writes its table (Markdown and
CSV) or figure (PNG) into ``out`` and returns its numbers, with the thesis's beside them.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from shoslif_sim.data import SampleBatch
from shoslif_sim.features import dkl, fisher_ratio, mef
from shoslif_sim.preprocess import Preprocessor
from shoslif_sim.rpt import RPTRegressor
from shoslif_sim.worlds import load_layout
from shoslif_sim.worlds.geometry import wrap_angle

from ..collect import FAN_PROTOCOL_OFFSETS_DEG
from ..report import pyplot, save_figure, write_json, write_table
from ..timing import median_ms
from . import ArtefactContext, Claim, artefact

THESIS = {
    "table_2_1": {
        "mdf": {"nodes_per_level": [1, 2, 4, 8, 10, 14, 22, 8], "nodes": 69, "leaves": 35},
        "mef": {
            "nodes_per_level": [1, 2, 4, 8, 16, 32, 64, 128, 208, 138, 34],
            "nodes": 635,
            "leaves": 318,
        },
    },
    "table_2_2": {
        "images": 363,
        "straight": 280,
        "corner": 83,
        "drives": 3,
        "minutes": {"SPARC-20": 4.5, "SPARC-10": 7.5},
    },
    "table_2_3": {
        "ms": {"SPARC-10": 19.0, "SPARC-2": 37.0, "SPARC-1": 74.7},
        "real_time_hz": 13.0,
        "mdf": "the MDF RPT is even faster",
    },
    "fig_2_16": {
        "drives": 30,
        "successful": 30,
        "route": "three straight corridors and two corners, one corridor never learned",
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


class RealRuns(BaseModel):
    """Section 2.6.6, Tables 2.2 and 2.3: the images of the first ``drives`` teaching drives of
    the learning collection, ``straight`` and ``corner`` of them drawn as Table 2.1's set is;
    the learning phase timed ``learn_repeats`` times, the retrieval over ``retrieval_reps``
    queries."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    drives: int = Field(ge=1)
    straight: int = Field(ge=5, multiple_of=5)
    corner: int = Field(ge=1)
    learn_repeats: int = Field(ge=1)
    retrieval_reps: int = Field(ge=10)


class Examples(BaseModel):
    """Fig. 2.15: how many straight and corner test images are shown as queries."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    straight: int = Field(ge=1)
    corner: int = Field(ge=1)


class Navigation(BaseModel):
    """Fig. 2.16: the registered ``agent`` (with ``params``) trained on the learning set
    drives ``laps`` drives of the route, seeded the run's seed + ``seed_offset``."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    agent: str
    params: dict[str, Any] = {}
    laps: int = Field(ge=1)
    seed_offset: int = 1


class Settings(BaseModel):
    """Every number of the chapter (``experiments/configs/chapter2.yaml``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    sets: Sets
    kcdb_k: int = Field(ge=1)
    tau: float = Field(gt=0)
    retrieval_n: int = Field(ge=10)
    retrieval_queries: int = Field(ge=1)
    real_runs: RealRuns
    examples: Examples
    navigation: Navigation
    quick: dict[str, Any] = {}

    @model_validator(mode="after")
    def _drives_collected(self):
        if self.real_runs.drives > self.sets.learn_laps:
            raise ValueError(
                f"real_runs.drives ({self.real_runs.drives}) must not exceed sets.learn_laps "
                f"({self.sets.learn_laps}): the drives are the learning collection's"
            )
        return self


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
    def trees(self) -> dict[str, RPTRegressor]:
        """Table 2.1's MDF and MEF trees over the learning set."""
        return _trees(self.data, self.seed)

    @cached_property
    def subspace_figures(self) -> dict[str, Any]:
        return _subspace_figures(self)

    @cached_property
    def real_runs(self) -> dict[str, Any]:
        """The real runs' set, its learning phase timed and its trees (Tables 2.2, 2.3)."""
        rr = self.settings.real_runs
        batch = real_run_set(self.seed, self.settings.sets, rr)
        cls = fan_classes(batch, self.settings.sets.world)
        y = batch.heading_correction_deg.astype(np.float64)
        times, trees = learning_times(batch.image, y, cls, self.seed, rr.learn_repeats)
        return {"batch": batch, "classes": cls, "times": times, "trees": trees}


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


def fit_tree(kind: str, X: np.ndarray, y: np.ndarray, cls: np.ndarray, seed: int):
    """Section 2.6.4's trees over the samples ``X`` with headings ``y`` and Table 2.1's
    classes ``cls``: the MDF tree (``"mdf"``, the classes as labels), or the MEF tree
    (``"mef"``) whose root splits by the MDF, corridor against corner, then by MEFs."""
    n = len(y)
    if kind == "mdf":
        return RPTRegressor(feature="mdf", q=n, k=1, random_state=seed).fit(X, y, labels=cls)
    hier = np.stack([(cls == 5).astype(np.int64), cls], axis=1)  # b1 corridor/corner, b2 class
    return RPTRegressor(feature="mef", root_feature="mdf", q=n, k=1, random_state=seed).fit(
        X, y, labels=hier
    )


def _trees(d: Chapter2Data, seed: int) -> dict[str, RPTRegressor]:
    y = d.learn.heading_correction_deg.astype(np.float64)
    return {kind: fit_tree(kind, d.X_learn, y, d.learn_class, seed) for kind in ("mdf", "mef")}


def _paired(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """The mean of ``a - b`` over the same test images and its standard error."""
    diff = np.asarray(a, np.float64) - np.asarray(b, np.float64)
    se = float(diff.std(ddof=1) / math.sqrt(len(diff))) if len(diff) > 1 else math.nan
    return {"mean_diff_deg": round(float(diff.mean()), 4), "se_deg": round(se, 4)}


def _tree(f: dict[str, Any], kind: str) -> dict[str, Any]:
    return f["ours"][kind]


TABLE_2_1_CLAIMS = [
    Claim(
        "The MDF tree is smaller than the MEF tree over the same learning set",
        "69 nodes against 635 (318 learning images)",
        lambda f: _tree(f, "mdf")["nodes"] < _tree(f, "mef")["nodes"],
        lambda f: (
            f"{_tree(f, 'mdf')['nodes']} nodes against {_tree(f, 'mef')['nodes']} "
            f"({f['learning_images']} learning images)"
        ),
    ),
    Claim(
        "The MEF tree has one leaf per learning image",
        "318 leaves for 318 images",
        lambda f: _tree(f, "mef")["leaves"] == f["learning_images"],
        lambda f: f"{_tree(f, 'mef')['leaves']} leaves for {f['learning_images']} images",
    ),
    Claim(
        "The MDF tree stops where a node's images share one class: far fewer leaves than images "
        "(under half)",
        "35 leaves for 318 images",
        lambda f: _tree(f, "mdf")["leaves"] < 0.5 * f["learning_images"],
        lambda f: f"{_tree(f, 'mdf')['leaves']} leaves for {f['learning_images']} images",
    ),
    Claim(
        "The MDF tree is shallower than the MEF tree",
        "8 levels against 11",
        lambda f: _tree(f, "mdf")["depth"] < _tree(f, "mef")["depth"],
        lambda f: f"{_tree(f, 'mdf')['depth'] + 1} levels against {_tree(f, 'mef')['depth'] + 1}",
    ),
]


@artefact("table-2.1", claims=TABLE_2_1_CLAIMS)
def table_2_1(ctx: Context) -> dict[str, Any]:
    """Nodes per level of the MDF and MEF trees over the learning set (section 2.6.4)."""
    d, out = ctx.data, ctx.out
    trees = ctx.trees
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
    plt = pyplot()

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
        straight_ratios = {}
        for ax, (title, Z, cls) in zip(axs, pans):
            fr = fisher_ratio(Z, cls)
            key = "mef" if "MEF" in title else "mdf"
            ratios[key] = round(fr, 3)
            # the five straight classes alone in the same projection (Figs. 2.12, 2.13 are
            # compared with these: the same classes, in their own subspaces)
            straight_ratios[key] = round(fisher_ratio(Z[cls < 5], cls[cls < 5]), 3)
            _scatter(ax, Z, cls, f"{title}\nFisher ratio trace(Sw^-1 Sb) = {fr:.2f}")
        fig.suptitle(
            f"Fig. {name[4:].replace('_', '.')} (digits: classes 0-4 "
            "= 10, 5, 0, -5, -10 deg; 5 = corner)",
            fontsize=9,
        )
        fig.tight_layout()
        res[name] = {
            "fisher_ratio": ratios,
            "fisher_ratio_straight": straight_ratios,
            "png": save_figure(fig, out / f"{name}.png"),
        }
    res["mdf_space_dims"] = {"all_classes_m": int(D.m), "straight_only_m": int(D2.m)}
    res["thesis"] = (
        "MDF subspace separates the classes (tighter clusters, farther apart) "
        "where the MEF subspace mixes them; fewer classes cluster tighter still "
        "(Figs. 2.10-2.13, qualitative)"
    )
    write_json(out / "figs_2_10_to_2_13.json", res)
    return res


def _fr(f: dict[str, Any], key: str = "fisher_ratio") -> dict[str, float]:
    return f[key]


def _subspace(ctx: Context, name: str, straight: bool = False, **others: str) -> dict[str, Any]:
    """One of Figs. 2.10-2.13: its panels' Fisher ratios and PNG, with the Fisher ratios of
    the figures ``others`` (key -> figure) it is compared with; with ``straight``, theirs of
    the five straight classes alone, so that the ratios compare the same classes."""
    sf = ctx.subspace_figures
    return {
        **sf[name],
        **{
            k: sf[v]["fisher_ratio_straight" if straight else "fisher_ratio"]
            for k, v in others.items()
        },
        "mdf_space_dims": sf["mdf_space_dims"],
        "thesis": sf["thesis"],
    }


def _separates(f: dict[str, Any]) -> bool:
    return _fr(f)["mdf"] > _fr(f)["mef"]


def _ratios(f: dict[str, Any]) -> str:
    return f"Fisher ratio {_fr(f)['mdf']:.1f} (MDF) against {_fr(f)['mef']:.1f} (MEF)"


@artefact(
    "fig-2.10",
    claims=[
        Claim(
            "In the MDF subspace the learning samples of each class cluster more tightly and "
            "the classes lie farther apart than in the MEF subspace",
            "Fig. 2.10(c), (d) (qualitative; ours: the Fisher ratio trace(Sw^-1 Sb))",
            _separates,
            _ratios,
        )
    ],
)
def fig_2_10(ctx: Context) -> dict[str, Any]:
    """The learning set in the subspaces of its first two MEFs and MDFs (section 2.6.2;
    Figs. 2.10-2.13 are made together)."""
    return _subspace(ctx, "fig_2_10")


@artefact(
    "fig-2.11",
    claims=[
        Claim(
            "Test images keep the class structure in the MDF subspace better than in the MEF "
            "subspace",
            "Fig. 2.11(b): 'the structure of each class cluster is still visible'",
            _separates,
            _ratios,
        ),
        Claim(
            "Test images cluster less tightly than the learning samples in the MDF subspace",
            "Fig. 2.11(b): 'not as tight as the case in Fig. 2.10(d)'",
            lambda f: _fr(f)["mdf"] < _fr(f, "learning_set")["mdf"],
            lambda f: (
                f"MDF Fisher ratio {_fr(f)['mdf']:.1f} (test) against "
                f"{_fr(f, 'learning_set')['mdf']:.1f} (learning set)"
            ),
        ),
    ],
)
def fig_2_11(ctx: Context) -> dict[str, Any]:
    """The test set in the MEF and MDF subspaces of the learning set (section 2.6.2)."""
    return _subspace(ctx, "fig_2_11", learning_set="fig_2_10")


@artefact(
    "fig-2.12",
    claims=[
        Claim(
            "With fewer classes (straight corridor images only) the MDF subspace separates "
            "them better than the MEF subspace",
            "Fig. 2.12 (qualitative)",
            _separates,
            _ratios,
        ),
        Claim(
            "With fewer classes each class groups tighter and farther from the others in the "
            "MDF subspace than with all six (Fig. 2.10(d))",
            "'each class in Fig. 2.12(b) groups tighter and between class distance is larger'",
            lambda f: _fr(f)["mdf"] > _fr(f, "all_classes")["mdf"],
            lambda f: (
                f"MDF Fisher ratio of the five straight classes {_fr(f)['mdf']:.1f} in their "
                f"own subspace against {_fr(f, 'all_classes')['mdf']:.1f} in the six classes'"
            ),
        ),
    ],
)
def fig_2_12(ctx: Context) -> dict[str, Any]:
    """The straight learning images in their own MEF and MDF subspaces (section 2.6.3)."""
    return _subspace(ctx, "fig_2_12", straight=True, all_classes="fig_2_10")


@artefact(
    "fig-2.13",
    claims=[
        Claim(
            "Straight test images in the subspaces of the straight learning images: the MDF "
            "subspace separates the classes better than the MEF subspace",
            "Fig. 2.13 (qualitative)",
            _separates,
            _ratios,
        ),
        Claim(
            "The straight test images group more tightly than the test images did in the "
            "subspace of all six classes (Fig. 2.11)",
            "'the test images now group more tightly than that in Fig. 2.11'",
            lambda f: _fr(f)["mdf"] > _fr(f, "all_classes")["mdf"],
            lambda f: (
                f"MDF Fisher ratio of the straight test images {_fr(f)['mdf']:.1f} against "
                f"{_fr(f, 'all_classes')['mdf']:.1f} in Fig. 2.11's subspace"
            ),
        ),
    ],
)
def fig_2_13(ctx: Context) -> dict[str, Any]:
    """The straight test images in the subspaces of the straight learning images (section
    2.6.3)."""
    return _subspace(ctx, "fig_2_13", straight=True, all_classes="fig_2_11")


def _predict(tree: RPTRegressor, X: np.ndarray, k: int) -> np.ndarray:
    """The tree's heading for each row of X with ``k`` competitive paths (KCDB when k > 1)."""
    return np.array([tree.interpolate(*tree.retrieve(x, k=k))[0] for x in X])


def _retrieved(tree: RPTRegressor, X: np.ndarray) -> np.ndarray:
    """The learning sample the single path retrieves for each row of X."""
    return np.array([tree.retrieve(x, k=1)[0][0] for x in X], np.int64)


def _near_5(e: np.ndarray) -> int:
    """Errors in Fig. 2.14's 5-degree bin: from 2.5 to 7.5 degrees."""
    return int(((e >= 2.5) & (e < 7.5)).sum())


def _m(f: dict[str, Any], key: str) -> float:
    return f["mean_deg"][key]


def _vs(f: dict[str, Any], key: str) -> str:
    p = f["paired"][key]
    return (
        f"the difference {p['mean_diff_deg']:+.3f} deg per image has a standard error of "
        f"{p['se_deg']:.3f} deg over {f['test_images']} test images"
    )


FIG_2_14_CLAIMS = [
    Claim(
        "The MDF tree's heading errors on the test set are smaller than the MEF tree's",
        "Fig. 2.14(a), (b): 'the errors in retrieving MDF tree are relatively smaller'",
        lambda f: _m(f, "mdf") < _m(f, "mef"),
        lambda f: f"mean {_m(f, 'mdf'):.2f} deg (MDF) against {_m(f, 'mef'):.2f} deg (MEF)",
        lambda f: (
            f"MDF {_m(f, 'mdf'):.3f} deg against MEF {_m(f, 'mef'):.3f} deg: "
            + _vs(f, "mdf_minus_mef")
        ),
    ),
    Claim(
        "... especially in the 5-degree bin: fewer MDF errors of about 5 degrees",
        "'especially for the bin of 5-degree error'",
        lambda f: f["near_5_deg"]["mdf"] < f["near_5_deg"]["mef"],
        lambda f: (
            f"{f['near_5_deg']['mdf']} (MDF) against {f['near_5_deg']['mef']} (MEF) "
            "test images with errors of 2.5-7.5 deg"
        ),
        lambda f: (
            f"MDF {f['near_5_deg']['mdf']} against MEF {f['near_5_deg']['mef']} errors "
            f"of 2.5-7.5 deg; the MDF tree retrieved an image of another class for "
            f"{f['other_class']['mdf']} of {f['test_images']} test images, the MEF tree for "
            f"{f['other_class']['mef']}"
        ),
    ),
    Claim(
        "The MDF tree with k competitive paths (KCDB) errs less than its single path",
        "Fig. 2.14(c) (shown, not discussed)",
        lambda f: _m(f, "kcdb") < _m(f, "mdf"),
        lambda f: (
            f"mean {_m(f, 'kcdb'):.2f} deg (k = {f['kcdb_k']}) against "
            f"{_m(f, 'mdf'):.2f} deg (k = 1)"
        ),
        lambda f: (
            f"KCDB {_m(f, 'kcdb'):.3f} deg against the single path's "
            f"{_m(f, 'mdf'):.3f} deg: " + _vs(f, "kcdb_minus_mdf")
        ),
    ),
]


@artefact("fig-2.14", claims=FIG_2_14_CLAIMS)
def fig_2_14(ctx: Context) -> dict[str, Any]:
    """Heading-error histograms on the test set: MEF tree k=1, MDF tree k=1, MDF tree with
    k competitive paths (KCDB) (section 2.6.5)."""
    d, out, k = ctx.data, ctx.out, ctx.settings.kcdb_k
    plt = pyplot()

    trees = ctx.trees
    truth = d.test.heading_correction_deg.astype(np.float64)
    cases = {
        "mef": ("MEF tree, k = 1", trees["mef"], 1),
        "mdf": ("MDF tree, k = 1", trees["mdf"], 1),
        "kcdb": (f"MDF tree, KCDB k = {k}", trees["mdf"], k),
    }
    preds = {key: _predict(t, d.X_test, kk) for key, (_, t, kk) in cases.items()}
    errs = {key: np.abs(p - truth) for key, p in preds.items()}
    bins = np.arange(0, 32.5, 2.5)
    fig, axs = plt.subplots(1, 3, figsize=(12, 3.6), sharey=True)
    res = {}
    for ax, (key, (name, _, _)) in zip(axs, cases.items()):
        e = errs[key]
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
    # the single paths' retrieved images: of the query's class (Table 2.1's) or not
    wrong = {
        key: int((d.learn_class[_retrieved(trees[key], d.X_test)] != d.test_class).sum())
        for key in ("mef", "mdf")
    }
    result = {
        "errors": res,
        "mean_deg": {key: round(float(e.mean()), 4) for key, e in errs.items()},
        "near_5_deg": {key: _near_5(e) for key, e in errs.items()},
        "other_class": wrong,
        "paired": {
            "mdf_minus_mef": _paired(errs["mdf"], errs["mef"]),
            "kcdb_minus_mdf": _paired(errs["kcdb"], errs["mdf"]),
        },
        "kcdb_k": k,
        "test_images": int(len(truth)),
        "bins_deg": bins.tolist(),
        "png": out_png,
        "thesis": "the MDF tree's errors are smaller than the MEF tree's, especially in "
        "the 5-degree bin (Fig. 2.14, qualitative)",
    }
    write_json(out / "fig_2_14.json", result)
    return result


# ----------------------------------------------------------------------------- Fig. 2.15


def retrieval_examples(
    d: Chapter2Data, trees: dict[str, RPTRegressor], n_straight: int, n_corner: int, rng
) -> list[dict[str, Any]]:
    """Test images drawn as queries (``n_straight`` straight, ``n_corner`` corner) and the
    learning image each tree's single path retrieves, with its heading error."""
    straight = np.nonzero(d.test_class < 5)[0]
    corner = np.nonzero(d.test_class == 5)[0]
    picks = np.concatenate(
        [
            np.sort(rng.choice(straight, min(n_straight, len(straight)), replace=False)),
            np.sort(rng.choice(corner, min(n_corner, len(corner)), replace=False)),
        ]
    )
    out = []
    for q in picks:
        h = float(d.test.heading_correction_deg[q])
        row = {"test_index": int(q), "class": int(d.test_class[q]), "heading_deg": round(h, 3)}
        for kind in ("mdf", "mef"):
            i = int(trees[kind].retrieve(d.X_test[q], k=1)[0][0])
            hr = float(d.learn.heading_correction_deg[i])
            row[kind] = {
                "learn_index": i,
                "class": int(d.learn_class[i]),
                "heading_deg": round(hr, 3),
                "error_deg": round(abs(hr - h), 3),
            }
        out.append(row)
    return out


def _scene(cls: int) -> str:
    return "corner" if cls == 5 else "corridor"


def plot_retrievals(d: Chapter2Data, examples: list[dict[str, Any]], path) -> str:
    """Fig. 2.15's three rows: the queries, the MDF RPT's retrievals, the MEF RPT's."""
    plt = pyplot()

    n = len(examples)
    fig, axs = plt.subplots(3, n, figsize=(1.9 * n, 5.2), squeeze=False)
    rows = (("query", None), ("MDF RPT", "mdf"), ("MEF RPT", "mef"))
    for r, (label, kind) in enumerate(rows):
        for c, ex in enumerate(examples):
            ax = axs[r][c]
            if kind is None:
                img, title = (
                    d.test.image[ex["test_index"]],
                    (f"class {ex['class']}, {ex['heading_deg']:+.1f} deg"),
                )
            else:
                got = ex[kind]
                img = d.learn.image[got["learn_index"]]
                title = f"class {got['class']}, err {got['error_deg']:.1f} deg"
            ax.imshow(img, cmap="gray", vmin=0, vmax=255)
            ax.set_title(title, fontsize=7)
            ax.set_xticks([])
            ax.set_yticks([])
        axs[r][0].set_ylabel(label, fontsize=9)
    fig.suptitle(
        "Fig. 2.15: test images (first row) and the learning images retrieved by the MDF RPT "
        "(second) and the MEF RPT (third), single path",
        fontsize=9,
    )
    fig.tight_layout()
    return save_figure(fig, path)


def _mismatches(f: dict[str, Any]) -> str:
    bad = [
        f"query {ex['test_index']} ({_scene(ex['class'])}): {kind.upper()} retrieved a "
        f"{_scene(ex[kind]['class'])} image"
        for ex in f["examples"]
        for kind in ("mdf", "mef")
        if _scene(ex[kind]["class"]) != _scene(ex["class"])
    ]
    return "; ".join(bad)


FIG_2_15_CLAIMS = [
    Claim(
        "Both trees retrieve, for every query shown, a learning image of the query's scene "
        "(corridor or corner)",
        "Fig. 2.15: queries and retrievals (qualitative)",
        lambda f: f["scene_match"]["mdf"] == 1.0 and f["scene_match"]["mef"] == 1.0,
        lambda f: (
            f"{f['scene_match']['mdf']:.0%} (MDF) and {f['scene_match']['mef']:.0%} "
            f"(MEF) of {len(f['examples'])} queries"
        ),
        _mismatches,
    ),
    Claim(
        "The MDF RPT's retrievals are at least as close in heading as the MEF RPT's",
        "Fig. 2.15, the intuition behind Fig. 2.14's smaller MDF errors",
        lambda f: f["mean_error_deg"]["mdf"] <= f["mean_error_deg"]["mef"],
        lambda f: (
            f"mean error {f['mean_error_deg']['mdf']:.2f} deg (MDF) against "
            f"{f['mean_error_deg']['mef']:.2f} deg (MEF) over {len(f['examples'])} queries"
        ),
        lambda f: (
            "per query, MDF against MEF: "
            + ", ".join(
                f"{ex['mdf']['error_deg']:.1f}/{ex['mef']['error_deg']:.1f}"
                for ex in f["examples"]
            )
            + " deg"
        ),
    ),
]


@artefact("fig-2.15", claims=FIG_2_15_CLAIMS)
def fig_2_15(ctx: Context) -> dict[str, Any]:
    """Examples of retrieval: test images and what the MDF and MEF RPTs retrieve for them
    (section 2.6.5, Fig. 2.15)."""
    d, ex = ctx.data, ctx.settings.examples
    rng = np.random.default_rng(ctx.seed)
    examples = retrieval_examples(d, ctx.trees, ex.straight, ex.corner, rng)
    res = {
        "examples": examples,
        "scene_match": {
            kind: round(
                float(np.mean([_scene(e[kind]["class"]) == _scene(e["class"]) for e in examples])),
                4,
            )
            for kind in ("mdf", "mef")
        },
        "mean_error_deg": {
            kind: round(float(np.mean([e[kind]["error_deg"] for e in examples])), 4)
            for kind in ("mdf", "mef")
        },
        "png": plot_retrievals(d, examples, ctx.out / "fig_2_15.png"),
    }
    write_json(ctx.out / "fig_2_15.json", res)
    return res


# ------------------------------------------------------------------- Tables 2.2 and 2.3


def real_run_set(seed: int, sets: Sets, rr: RealRuns) -> SampleBatch:
    """Section 2.6.6's set: the images of the learning collection's first ``rr.drives``
    teaching drives, ``rr.straight`` straight (whole fans) and ``rr.corner`` corner ones
    drawn from them."""
    from ..collect import cached_collection

    drives = cached_collection(sets.world, sets.learn_laps, "fan", seed, sets.spacing_m).load()
    first = drives[np.nonzero(drives.episode < rr.drives)[0]]
    idx = _draw(first, rr.straight, rr.corner, np.random.default_rng(seed + rr.drives))
    return first[idx]


def learning_times(
    images: np.ndarray, y: np.ndarray, cls: np.ndarray, seed: int, repeats: int
) -> tuple[dict[str, Any], dict[str, RPTRegressor]]:
    """Table 2.2: the wall time of each tree's learning phase (the images reduced to the
    30 x 40 view and normalised, then the tree built), the least-disturbed of ``repeats``
    builds; and the trees."""
    out, trees = {}, {}
    for kind in ("mef", "mdf"):
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            X = Preprocessor("global", "zscore").transform(images)
            tree = fit_tree(kind, X, y, cls, seed)
            ts.append(time.perf_counter() - t0)
        st = tree.tree_.stats()
        out[kind] = {
            "min_s": round(min(ts), 4),
            "median_s": round(float(np.median(ts)), 4),
            "nodes": st["nodes"],
            "leaves": st["leaves"],
            "depth": st["depth"],
        }
        trees[kind] = tree
    return out, trees


def retrieval_times(
    trees: dict[str, RPTRegressor], images: np.ndarray, reps: int, rounds: int = 5
) -> dict[str, Any]:
    """Table 2.3: the median time per query of each tree given a new input, cycling through
    ``images``: the retrieval (from the preprocessed image to the stored control signal) and
    the whole frame (the preprocessing too); the trees are timed in alternating rounds."""
    pre = Preprocessor("global", "zscore")
    X = pre.transform(images)
    calls = {}
    for kind, t in trees.items():
        calls[f"{kind}_retrieval_ms"] = (t.predict_one, X)
        calls[f"{kind}_frame_ms"] = (
            lambda img, t=t: t.predict_one(pre.transform(img[None])[0]),
            images,
        )
    per_round = max(1, reps // rounds)
    ts: dict[str, list[float]] = {k: [] for k in calls}
    for _ in range(rounds):
        for k, (fn, queries) in calls.items():
            ts[k].append(median_ms(fn, queries, per_round))
    out: dict[str, Any] = {k: round(float(np.median(v)), 5) for k, v in ts.items()}
    for kind, t in trees.items():
        out[f"{kind}_leaf_images"] = round(float(np.mean(t.tree_.leaf_count)), 2)
        out[f"{kind}_depth"] = int(t.tree_.stats()["depth"])
    out["queries"] = int(len(images))
    out["reps"] = per_round * rounds
    return out


def machine_name() -> str:
    """This machine, as the timing tables name it: its processor and the CPUs available."""
    from ..runner import machine

    m = machine()
    name = m["processor"]
    try:
        with open("/proc/cpuinfo") as f:
            models = [ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")]
        if models:
            name = f"{models[0]} ({m['processor']})"
    except OSError:
        pass
    return f"{name}, {m['cpus']} CPUs"


def _total(t: dict[str, Any]) -> float:
    return t["mef"]["min_s"] + t["mdf"]["min_s"]


TABLE_2_2_CLAIMS = [
    Claim(
        "Batch learning of the three drives' images takes minutes at most: the MEF and MDF "
        "trees together within the thesis's fastest time",
        "4.5 min (SPARC-20) to 7.5 min (SPARC-10) for 363 images",
        lambda f: f["total_s"] <= 60 * min(f["thesis"]["minutes"].values()),
        lambda f: (
            f"{f['total_s']:.2f} s for {f['images']} images (MEF "
            f"{f['ours']['mef']['min_s']:.2f} s, MDF {f['ours']['mdf']['min_s']:.2f} s; "
            f"{f['machine']})"
        ),
    ),
]


@artefact("table-2.2", claims=TABLE_2_2_CLAIMS)
def table_2_2(ctx: Context) -> dict[str, Any]:
    """The total learning time of the MEF and MDF RPTs for the images of three teaching
    drives of the corner (section 2.6.6, Table 2.2)."""
    rr, out = ctx.real_runs, ctx.out
    th = THESIS["table_2_2"]
    b, cls, t = rr["batch"], rr["classes"], rr["times"]
    n_corner = int((cls == 5).sum())
    name = machine_name()
    rows = [[f"{name} (ours)", t["mef"]["min_s"], t["mdf"]["min_s"], round(_total(t) / 60, 4)]]
    rows += [[f"{ws} (thesis)", "", "", mins] for ws, mins in th["minutes"].items()]
    files = write_table(
        out / "table_2_2",
        ["workstation", "MEF RPT (s)", "MDF RPT (s)", "total (min)"],
        rows,
        title=f"Table 2.2: the total learning time for a set of {len(b)} images "
        f"({len(b) - n_corner} straight, {n_corner} corner; thesis: {th['images']})",
        note=f"Ours: the images of {ctx.settings.real_runs.drives} teaching drives of "
        f"{ctx.settings.sets.world}, reduced to 30 x 40 and normalised, then each tree built "
        f"(the MEF tree's root split by the MDF); the least-disturbed of "
        f"{ctx.settings.real_runs.learn_repeats} builds. The thesis's total is for its "
        "learning phase on each workstation.",
    )
    res = {
        "ours": t,
        "total_s": round(_total(t), 4),
        "images": int(len(b)),
        "straight": int(len(b) - n_corner),
        "corner": n_corner,
        "drives": ctx.settings.real_runs.drives,
        "machine": name,
        "thesis": th,
        "files": files,
    }
    write_json(out / "table_2_2.json", res)
    return res


def _hz(ms: float) -> float:
    return 1e3 / ms


TABLE_2_3_CLAIMS = [
    Claim(
        "Retrieval from the trained MEF RPT is fast enough for real-time navigation: a frame "
        "(preprocessing and retrieval) at the SPARC-1's 13 Hz or faster",
        "74.7 ms per retrieval on a SPARC-1: 13 Hz",
        lambda f: _hz(f["ours"]["mef_frame_ms"]) >= f["thesis"]["real_time_hz"],
        lambda f: (
            f"{f['ours']['mef_frame_ms']:.3f} ms per frame: {_hz(f['ours']['mef_frame_ms']):.0f} "
            f"Hz ({f['machine']})"
        ),
    ),
    Claim(
        "The MDF RPT retrieves faster than the MEF RPT",
        "'The MDF RPT is even faster' (no figure)",
        lambda f: f["ours"]["mdf_retrieval_ms"] < f["ours"]["mef_retrieval_ms"],
        lambda f: (
            f"MEF/MDF time ratio {f['mef_over_mdf']:.2f} (MEF "
            f"{f['ours']['mef_retrieval_ms'] * 1e3:.1f} us, MDF "
            f"{f['ours']['mdf_retrieval_ms'] * 1e3:.1f} us per retrieval)"
        ),
        lambda f: (
            f"the MDF tree has {f['ours']['mdf_depth'] + 1} levels but its leaves hold "
            f"{f['ours']['mdf_leaf_images']:.1f} images each, searched one by one; the MEF tree's "
            f"{f['ours']['mef_depth'] + 1} levels end in {f['ours']['mef_leaf_images']:.1f}"
        ),
    ),
]


@artefact("table-2.3", claims=TABLE_2_3_CLAIMS)
def table_2_3(ctx: Context) -> dict[str, Any]:
    """The time to retrieve from the trained MEF and MDF RPTs given a new input (section
    2.6.6, Table 2.3): the trees of Table 2.2, queried with the test images."""
    rr, out = ctx.real_runs, ctx.out
    th = THESIS["table_2_3"]
    t = retrieval_times(rr["trees"], ctx.data.test.image, ctx.settings.real_runs.retrieval_reps)
    name = machine_name()
    ratio = t["mef_retrieval_ms"] / t["mdf_retrieval_ms"]
    rows = [
        [
            f"{name} (ours)",
            round(t["mef_retrieval_ms"], 4),
            round(t["mef_frame_ms"], 4),
            round(_hz(t["mef_frame_ms"]), 1),
            round(t["mdf_retrieval_ms"], 4),
            round(ratio, 2),
        ]
    ]
    rows += [
        [f"{ws} (thesis)", ms, "", round(_hz(ms), 1), "", "> 1 (MDF faster)"]
        for ws, ms in th["ms"].items()
    ]
    files = write_table(
        out / "table_2_3",
        [
            "workstation",
            "MEF RPT, retrieval (ms)",
            "MEF RPT, frame (ms)",
            "MEF RPT (Hz)",
            "MDF RPT, retrieval (ms)",
            "MEF / MDF",
        ],
        rows,
        title=f"Table 2.3: time for retrieving from the trained RPT given a new input "
        f"({len(rr['batch'])} learning images)",
        note=f"Ours: the median over {t['reps']} queries cycling through {t['queries']} test "
        "images, single path; the frame adds the reduction to 30 x 40 and the normalisation. "
        f"The MDF tree's leaves hold {t['mdf_leaf_images']:.1f} images on average, the MEF "
        f"tree's {t['mef_leaf_images']:.1f}.",
    )
    res = {
        "ours": t,
        "mef_over_mdf": round(ratio, 3),
        "machine": name,
        "thesis": th,
        "files": files,
    }
    write_json(out / "table_2_3.json", res)
    return res


# ----------------------------------------------------------------------------- Fig. 2.16


def trained_part_m(lay) -> tuple[float, float]:
    """Where the route's trained part ends (m of arc length) and its whole length."""
    s = np.arange(0.0, lay.length_m, 0.01)
    untrained = np.nonzero([not lay.train_at(v) for v in s])[0]
    end = float(s[untrained[0]]) if len(untrained) else float(lay.length_m)
    return round(end, 2), round(float(lay.length_m), 2)


def plot_navigation(lay, drive_result: dict, learn: SampleBatch, path, title: str) -> str:
    """The drives over the plan: the untrained cells hatched, the learning images' places
    circled, each drive's path (blue to its goal, red to a cross where it failed)."""
    plt = pyplot()
    from matplotlib.patches import Patch, Rectangle

    from ..view import draw_plan

    x0, y0, x1, y1 = lay.bounds
    fig, ax = plt.subplots(figsize=(max(6.0, min(12.0, (x1 - x0) / max(y1 - y0, 1) * 7)), 7))
    draw_plan(ax, lay)
    for c in lay.cells:
        if not c.train:
            r = c.rect
            box = Rectangle((r.x0, r.y0), r.x1 - r.x0, r.y1 - r.y0, fill=False, lw=0)
            box.set(hatch="///", edgecolor="#a05050")
            ax.add_patch(box)
    places = np.unique(np.round(learn.pose[:, :2], 2), axis=0)
    ax.plot(places[:, 0], places[:, 1], "o", mfc="none", mec="#208020", ms=4, mew=0.7)
    for pts, outcome in drive_result["trajectories"]:
        pts = np.asarray(pts)
        ax.plot(pts[:, 0], pts[:, 1], lw=0.9, color="#2060c0" if outcome == "goal" else "#d03020")
        if outcome != "goal":
            ax.plot(pts[-1, 0], pts[-1, 1], "x", color="#d03020", ms=10, mew=2)
    circle = dict(ls="", marker="o", mfc="none", mec="#208020")
    handles = [
        Patch(fill=False, hatch="///", ec="#a05050", label="never learned"),
        plt.Line2D([], [], **circle, label="learning images taken"),
        plt.Line2D([], [], color="#2060c0", label="autonomous drive, to the end"),
        plt.Line2D([], [], color="#d03020", marker="x", label="autonomous drive, failed"),
    ]
    ax.legend(handles=handles, fontsize=8, loc="best")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def _lap_rows(trace: dict[str, np.ndarray]) -> list[np.ndarray]:
    """The trace's rows of each drive (``drive`` leaves a second of its clock between two)."""
    t = np.asarray(trace["t_s"])
    cuts = np.nonzero(np.diff(t) >= 1.0)[0] + 1
    return np.split(np.arange(len(t)), cuts)


def _span(values, fmt: str) -> str:
    lo, hi = min(values), max(values)
    return format(lo, fmt) if lo == hi else f"{format(lo, fmt)} to {format(hi, fmt)}"


def _nav_why(f: dict[str, Any]) -> str:
    """The failed drives, grouped by what happened where, with the agent's last command and
    the correction the teacher would have made there."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for x in f["failures"]:
        where = f" at corner {x['corner']} ({x['junction_type']})" if x.get("corner") else ""
        groups.setdefault((x["kind"], where), []).append(x)
    parts = []
    for (kind, where), xs in groups.items():
        p = f"{len(xs)} of {f['laps']} drives: {kind}{where}, s = "
        p += _span([x["s_m"] for x in xs], ".1f") + " m"
        last = [x for x in xs if "last_command_deg" in x]
        if last:
            p += (
                f", the last command {_span([x['last_command_deg'] for x in last], '+.1f')} deg "
                "where the teacher would have corrected by "
                f"{_span([x['last_teacher_deg'] for x in last], '+.1f')} deg"
            )
        parts.append(p)
    return f"the trained part ends at {f['trained_end_m']:.1f} m; " + "; ".join(parts)


FIG_2_16_CLAIMS = [
    Claim(
        "The agent trained on the learning set drives the trained corridor (two straights "
        "and one corner) autonomously without fault",
        "over 30 autonomous drives, all successful (section 2.6.6)",
        lambda f: min(f["reached_s_m"]) >= f["trained_end_m"],
        lambda f: (
            f"{sum(s >= f['trained_end_m'] for s in f['reached_s_m'])} of {f['laps']} "
            f"drives through the trained part ({f['trained_end_m']:.1f} m)"
        ),
        _nav_why,
    ),
    Claim(
        "... and on through the corner and corridor it never learned",
        "'including one corridor that has not been learned': all successful",
        lambda f: f["laps_completed"] == f["laps"],
        lambda f: f"{f['laps_completed']} of {f['laps']} drives to the end of the route",
        _nav_why,
    ),
]


@artefact("fig-2.16", claims=FIG_2_16_CLAIMS)
def fig_2_16(ctx: Context) -> dict[str, Any]:
    """A sample autonomous navigation: the agent trained on the images of the three learning
    drives (Table 2.2's set) drives the route of the trained corridor and on through the part
    never learned, over the plan with the places where learning images were taken (section
    2.6.6, Fig. 2.16)."""
    from shoslif_sim.registry import make_agent

    from ..drive import drive

    out, nav, world = ctx.out, ctx.settings.navigation, ctx.settings.sets.world
    learned = ctx.real_runs["batch"]  # section 2.6.6: the 363 images of three drives
    agent = make_agent(nav.agent, {**nav.params, "random_state": ctx.seed})
    agent.fit(learned)
    r = drive(
        agent,
        world,
        nav.laps,
        seed=ctx.seed + nav.seed_offset,
        trace=True,
        trajectories=True,
        trajectory_png=out / "fig_2_16_drives.png",
    )
    lay = load_layout(world)
    end_m, length_m = trained_part_m(lay)
    reached = [length_m] * nav.laps
    rows = _lap_rows(r["trace"])
    failures = []
    for x in r["failures"]:
        reached[x["lap"]] = x["s_m"]
        x = dict(x)
        if x["lap"] < len(rows) and len(rows[x["lap"]]):
            last = rows[x["lap"]][-1]
            x["last_command_deg"] = round(float(r["trace"]["heading_cmd_deg"][last]), 2)
            x["last_teacher_deg"] = round(float(r["trace"]["teacher_correction_deg"][last]), 2)
        failures.append(x)
    res = {
        "agent": nav.agent,
        "params": dict(nav.params),
        "learning_images": int(len(learned)),
        "laps": nav.laps,
        "laps_completed": r["laps_completed"],
        "collisions": r["collisions"],
        "novelty_stops": r["novelty_stops"],
        "route_completion": r["route_completion"],
        "reached_s_m": [round(float(v), 2) for v in reached],
        "trained_end_m": end_m,
        "route_length_m": length_m,
        "failures": failures,
        "mean_abs_lateral_m": r["mean_abs_lateral_m"],
        "png": plot_navigation(
            lay,
            r,
            learned,
            out / "fig_2_16.png",
            f"Fig. 2.16: {nav.agent} trained on {len(learned)} images: "
            f"{r['laps_completed']} of {nav.laps} drives to the end; the trained part ends at "
            f"{end_m:.0f} m of {length_m:.0f}",
        ),
        "drives_png": r.get("trajectory_png"),
        "thesis": THESIS["fig_2_16"],
    }
    write_json(out / "fig_2_16.json", res)
    return res


# ---------------------------------------------------------------------------- Table 2.4


def _speedup(f: dict[str, Any], key: str) -> float:
    return f["ours"][f"speedup_vs_{key}"]


def _small_n(f: dict[str, Any]) -> str:
    r = f["ours"]
    return (
        f"at n = {r['n']} (the thesis's {f['thesis']['n']}) a flat search costs "
        f"{r['flat_mef_us']:.1f} us in MEF space ({r['mef_dims']} dimensions) and "
        f"{r['flat_image_us']:.1f} us in image space, the tree {r['tree_us']:.1f} us "
        f"({r['depth'] + 1} levels)"
    )


TABLE_2_4_CLAIMS = [
    Claim(
        "Tree retrieval is much faster (ten times or more) than a flat search in MEF space",
        "26.7 times (27.7 ms against 738.3 ms, n = 2850, SPARC-10)",
        lambda f: _speedup(f, "flat_mef") >= 10,
        lambda f: f"{_speedup(f, 'flat_mef'):.1f} times (n = {f['ours']['n']})",
        _small_n,
    ),
    Claim(
        "Tree retrieval is much faster (ten times or more) than a flat search in image space",
        "103 times (27.7 ms against 2853.7 ms)",
        lambda f: _speedup(f, "flat_image") >= 10,
        lambda f: f"{_speedup(f, 'flat_image'):.1f} times (n = {f['ours']['n']})",
        _small_n,
    ),
    Claim(
        "A flat search in MEF space is faster than one in image space",
        "738.3 ms against 2853.7 ms",
        lambda f: f["ours"]["flat_mef_us"] < f["ours"]["flat_image_us"],
        lambda f: f"{f['ours']['flat_mef_us']:.1f} us against {f['ours']['flat_image_us']:.1f} us",
        _small_n,
    ),
]


@artefact("table-2.4", claims=TABLE_2_4_CLAIMS)
def table_2_4(ctx: Context) -> dict[str, Any]:
    """Tree against flat search timing at the thesis's n = 2850 (section 2.6.6, Table 2.4;
    the retrieval benchmark)."""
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

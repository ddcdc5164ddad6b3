"""The thesis's comparison with ANN-based approaches (sections 2.7 and 4.6) on the simulator.

Figs. 2.20/2.21 (the SSE of every restart; the error histogram of the best), 4.16 (PCR
initialisation converging), 4.17 (first-layer weights as images after PCR, after training,
and the leading discriminant vectors), 2.22/4.18 (heading-error histograms on the training
and test sets for SHOSLIF-N, the best MLP and the best RBF network; ELVIS beside them), Table
4.1 (state prediction by a three-layer perceptron and an RBF classifier) and Table 4.2
(response times).  The networks and budgets are in ``experiments/configs/ann.yaml``.

The learning set is chapter 2's Set 2 drawn from the simulator (:func:`chapter2.chapter2_data`:
318 images, 210 straight in five heading classes and 108 at the corner; a disjoint test set of
204); chapter 4's Set 1 and Set 2 (Fig. 4.18, Table 4.1) are two teacher laps of eb3_loop.  All
drives are cached under the benchmarks' cache (``SHOSLIF_SIM_CACHE`` or ``~/.cache/shoslif-sim``,
in ``chapter2/``).
"""

from __future__ import annotations

import contextlib
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from shoslif_sim.baselines.coding import GaussianCode
from shoslif_sim.baselines.mlp import Perceptron
from shoslif_sim.baselines.rbf import RBFNetwork
from shoslif_sim.data import draw_per_class
from shoslif_sim.preprocess import GLOBAL_SHAPE

from ..benchmarks.baselines import THESIS as BENCH_THESIS
from ..benchmarks.baselines import Networks, set2_study
from ..benchmarks.baselines import shoslif_tree as _shoslif
from ..report import pyplot, save_figure, write_json, write_table
from . import ArtefactContext, Claim, artefact

THESIS = {
    **BENCH_THESIS,
    "table_4_1": {
        "set1->set1": {"MLP": 80.71, "RBFN": 90.64, "SHOSLIF": 100.0},
        "set1->set2": {"MLP": 73.16, "RBFN": 80.88, "SHOSLIF": 89.08},
        "set2->set1": {"MLP": 66.10, "RBFN": 79.59, "SHOSLIF": 87.09},
        "set2->set2": {"MLP": 85.66, "RBFN": 84.56, "SHOSLIF": 100.0},
    },
}


# ----------------------------------------------------------------------------- reproduce
ERR_BINS_DEG = np.arange(0, 20.5, 1.0)  # |error| bins; larger errors go in the last


def _err_stats(err: np.ndarray) -> dict[str, Any]:
    e = np.abs(np.asarray(err, dtype=np.float64))
    return {
        "n": int(len(e)),
        "mean_deg": round(float(e.mean()), 3),
        "median_deg": round(float(np.median(e)), 3),
        "max_deg": round(float(e.max()), 3),
        "within_2_5_deg": round(float(np.mean(e <= 2.5)), 3),
        "within_5_deg": round(float(np.mean(e <= 5.0)), 3),
        "histogram": np.histogram(np.minimum(e, ERR_BINS_DEG[-1] - 1e-6), ERR_BINS_DEG)[
            0
        ].tolist(),
    }


def _hist(ax, err, title):
    e = np.minimum(np.abs(err), ERR_BINS_DEG[-1] - 1e-6)
    ax.hist(e, bins=ERR_BINS_DEG, color="#4a7bb7", edgecolor="k")
    ax.set_title(
        f"{title}\nmean {np.mean(np.abs(err)):.2f} deg, median {np.median(np.abs(err)):.2f}",
        fontsize=8,
    )
    ax.set_xlabel("|heading error| (deg)", fontsize=8)


def _sse_panel(ax, sse, title):
    ax.plot(np.arange(1, len(sse) + 1), sse, ".", color="#333333")
    b = int(np.argmin(sse))
    ax.plot([b + 1], [sse[b]], "o", mfc="none", mec="r", ms=12, mew=1.5)
    ax.set_xlabel("trial", fontsize=8)
    ax.set_ylabel("SSE after training", fontsize=8)
    ax.set_title(title, fontsize=9)


def _set1(d, seed: int, per_class: int):
    """Set 1 / Set A of sections 2.7 and 4.6.1: straight-corridor images, ``per_class`` of each
    of the five heading classes (100 in the thesis)."""
    return draw_per_class(d.learn_class, per_class, np.random.default_rng(seed + 1), 5)


class StateClassifiers(BaseModel):
    """Table 4.1's networks (section 4.6.3): a three-layer perceptron for each pair of
    ``hidden`` sizes (the thesis: 4-15, then 4-10 units), each trained for each of ``epochs``
    (best of ``restarts`` random starts), the one with the most balanced accuracy on the
    training and the test set kept (the thesis's "simple cross-validation"); an RBF network
    of ``rbf_centres`` OLS centres."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    hidden: list[list[int]] = Field(min_length=1)
    epochs: list[int] = Field(min_length=1)
    restarts: int = Field(ge=1)
    rbf_centres: int = Field(ge=1)


class Occasion(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    seed_offset: int = Field(ge=0)
    spacing_m: float = Field(gt=0)


class Chapter4Data(BaseModel):
    """Section 4.6's sets (:mod:`experiments.chapter4_sets`) on chapter 4's world, camera,
    randomisation, navigator and teaching (``configs/chapter4.yaml``), ``teaching`` and
    ``env`` overriding them: Set 2 the samples kept by the teaching, Set 1 a continuous lap
    on the occasion ``seed + set1.seed_offset``, Set A ``set_a_per_class`` straight views of
    each heading class."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    set1: Occasion
    set_a_per_class: int = Field(ge=1)
    teaching: dict[str, Any] = {}
    env: dict[str, Any] = {}


class Set3(BaseModel):
    """Set 3 / Set C (sections 2.7, 4.6.1): views of a square route in five heading classes
    (``per_class`` each) from a fan-protocol lap of ``world``; an RBF network of
    ``rbf_centres`` forced centres fits it (the thesis: about 20)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    world: str
    per_class: int = Field(ge=1)
    rbf_centres: int = Field(ge=1)
    seed_offset: int = Field(ge=0)


class Complexity(BaseModel):
    """Table 4.3's complexity columns, measured: act time and model memory of each method at
    ``n`` learned samples (input ``base_shape``) and at input shapes ``shapes`` (``base_n``
    samples), ``reps`` timed acts each."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    n: list[int] = Field(min_length=2)
    base_shape: tuple[int, int]
    shapes: list[tuple[int, int]] = Field(min_length=2)
    base_n: int = Field(ge=2)
    reps: int = Field(ge=1)


class Settings(BaseModel):
    """Every number of the comparison (``experiments/configs/ann.yaml``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    networks: Networks
    restarts: int = Field(ge=1)
    epochs: int = Field(ge=1)
    set1_per_class: int = Field(ge=1)
    pcr_epochs_set_a: int = Field(ge=1)
    pcr_epochs: int = Field(ge=1)
    state_classifier: StateClassifiers
    response_reps: int = Field(ge=1)
    chapter4_sets: Chapter4Data
    set3: Set3
    complexity: Complexity
    quick: dict[str, Any] = {}


def ann_settings(quick: bool = False) -> Settings:
    """The settings of the shipped ``ann.yaml`` (the baselines benchmark uses them too)."""
    from ..config import CONFIG_DIR, load_config
    from . import chapter_settings

    return chapter_settings("ann", load_config(CONFIG_DIR / "ann.yaml").settings, quick)


class Context(ArtefactContext):
    """Models shared between the artefacts of one run, each made once."""

    settings: Settings

    @property
    def nets(self) -> Networks:
        return self.settings.networks

    @cached_property
    def code(self) -> GaussianCode:
        return self.nets.code()

    @cached_property
    def d(self):
        from .chapter2 import chapter2_data, chapter2_sets

        return chapter2_data(self.seed, chapter2_sets(self.quick))

    @cached_property
    def y(self) -> np.ndarray:
        return self.d.learn.heading_correction_deg.astype(np.float64)

    @cached_property
    def y_test(self) -> np.ndarray:
        return self.d.test.heading_correction_deg.astype(np.float64)

    @cached_property
    def T(self) -> np.ndarray:
        return self.code.encode(self.y)

    @property
    def R(self) -> int:
        return self.settings.restarts

    @property
    def E(self) -> int:
        return self.settings.epochs

    @cached_property
    def study2(self) -> Perceptron:
        """Section 2.7.1's random restarts on Set 2."""
        return set2_study(self.d.X_learn, self.T, self.nets, self.R, self.E, self.seed)

    @cached_property
    def set1(self):
        """Set 1: (indices, vectors, headings, classes) of its straight-corridor images."""
        idx = _set1(self.d, self.seed, self.settings.set1_per_class)
        return idx, self.d.X_learn[idx], self.y[idx], self.d.learn_class[idx]

    @cached_property
    def study1(self) -> Perceptron:
        """The random restarts on Set 1."""
        _, X, y, _ = self.set1
        return set2_study(X, self.code.encode(y), self.nets, self.R, self.E, self.seed)

    @cached_property
    def set3_figures(self) -> dict[str, Any]:
        return _set3_figures(self)

    @cached_property
    def study_a(self) -> Perceptron:
        """The random restarts on chapter 4's Set A."""
        X, y, _ = self.set_a
        return set2_study(X, self.code.encode(y), self.nets, self.R, self.E, self.seed)

    @cached_property
    def chapter4(self):
        """Chapter 4's settings, with this comparison's overrides of its teaching and env."""
        from ..config import CONFIG_DIR, load_config
        from . import _merged, chapter_settings

        base = chapter_settings("chapter4", load_config(CONFIG_DIR / "chapter4.yaml").settings)
        over = self.settings.chapter4_sets
        data = base.model_dump(mode="json")
        data["teaching"] = _merged(data["teaching"], over.teaching)
        data["env"] = {**data["env"], **over.env}
        return type(base).model_validate(data)

    @cached_property
    def sets(self):
        """Section 4.6's Set 1, Set 2 (and the agent that kept it) and Set A's candidates."""
        from ..chapter4_sets import chapter4_sets

        occ = self.settings.chapter4_sets.set1
        return chapter4_sets(self.chapter4, self.seed, occ.seed_offset, occ.spacing_m)

    @cached_property
    def set_a(self):
        """Set A (Figs. 4.15, 4.16): (vectors, headings, classes) of straight views."""
        batch, cls = self.sets.set_a(self.settings.chapter4_sets.set_a_per_class, self.seed)
        return _features(batch.image), batch.heading_correction_deg.astype(np.float64), cls

    @cached_property
    def state_data(self) -> dict[str, tuple]:
        """Each set as the networks see it: (30 x 40 global views, previous states, states,
        headings); the perceptron and the RBF network take (I_t, s_{t-1}) (Fig. 4.14)."""
        out = {}
        for k in ("set1", "set2"):
            b = getattr(self.sets, k)
            out[k] = (
                _features(b.image),
                b.prev_state.astype(np.int64),
                b.state.astype(np.int64),
                b.heading_correction_deg.astype(np.float64),
            )
        return out

    @cached_property
    def shoslif_state(self) -> dict[str, Any]:
        """State-based SHOSLIF-N "trained with" each set (section 4.6): on Set 2 the taught
        agent (Set 2 is what it kept), on Set 1 the same navigator's tree of every Set 1
        sample."""
        from shoslif_sim.registry import make_agent

        a1 = make_agent("shoslif-state", {**self.chapter4.agent, "random_state": self.seed})
        return {"set1": a1.memorize(self.sets.set1), "set2": self.sets.agent}

    @cached_property
    def state_classifiers(self) -> dict[str, dict[str, Any]]:
        """Table 4.1's classifiers, each trained on one set, the perceptron's size and epochs
        chosen by the balanced accuracy on its training set and the other set."""
        from shoslif_sim.baselines.rbf import RBFStateClassifier

        sc = self.settings.state_classifier
        data = self.state_data
        out = {}
        for tr, te in (("set1", "set2"), ("set2", "set1")):
            X, prev, state, _ = data[tr]
            mlp, chosen = _balanced_mlp(data[tr][:3], data[te][:3], sc, self.seed)
            out[tr] = {
                "MLP": mlp,
                "RBFN": RBFStateClassifier("ols", sc.rbf_centres, random_state=self.seed).fit(
                    X, prev, state
                ),
                "SHOSLIF": self.shoslif_state[tr],
                "mlp_choice": chosen,
            }
        return out

    @cached_property
    def set3(self):
        """Set 3: (vectors, headings, classes) of square-route views in five heading
        classes."""
        from ..collect import cached_collection
        from .chapter2 import fan_classes

        s3 = self.settings.set3
        lap = cached_collection(s3.world, 1, "fan", self.seed + s3.seed_offset, 0.4).load()
        cls = fan_classes(lap, s3.world)
        idx = draw_per_class(cls, s3.per_class, np.random.default_rng(self.seed + 3), 5)
        b = lap[idx]
        return _features(b.image), b.heading_correction_deg.astype(np.float64), cls[idx]


def _features(images) -> np.ndarray:
    """The networks' image input: the 30 x 40 global view, normalised (sections 2.7, 4.6)."""
    from shoslif_sim.preprocess import Preprocessor

    return Preprocessor("global", "zscore").transform(images)


def _balanced_mlp(train, test, sc: StateClassifiers, seed: int):
    """Section 4.6.3's perceptron: for every hidden size and epoch count, the best of
    ``restarts`` random starts; kept: the one whose worse accuracy of the two sets is the
    highest (ties: the first in the grid's order, hidden sizes as listed and epochs
    ascending).  Returns it and the grid.  The test set takes part in the choice, as in the
    thesis."""
    from shoslif_sim.baselines.mlp import MLPStateClassifier

    best, grid = None, []
    for hidden in sc.hidden:
        for epochs in sorted(sc.epochs):
            m = MLPStateClassifier(
                hidden=tuple(hidden), init="random", n_restarts=sc.restarts, epochs=epochs,
                random_state=seed,
            ).fit(*train)  # fmt: skip
            acc = (m.score(*train), m.score(*test))
            grid.append({"hidden": list(hidden), "epochs": epochs,
                         "train_percent": round(100 * acc[0], 2),
                         "other_percent": round(100 * acc[1], 2)})  # fmt: skip
            if best is None or min(acc) > best[0] + 1e-12:
                best = (min(acc), m, grid[-1])
    return best[1], {"chosen": best[2], "grid": grid}


def _restarts_figure(c: Context, X, y, cls, net: Perceptron, title: str, png: Path) -> dict:
    """Figs. 2.20 / 4.15: random restarts on a set of five heading classes (the SSE of each,
    the best circled), the mean targets of the classes, the error histogram of the best and
    its outputs over the targets per class."""
    plt = pyplot()
    T = c.code.encode(y)
    outs = net.predict(X)
    h = c.code.decode(outs)
    fig = plt.figure(figsize=(13, 6.5))
    gs = fig.add_gridspec(2, 5)
    _sse_panel(
        fig.add_subplot(gs[0, 0:2]),
        net.sse_,
        f"(a) SSE of {len(net.sse_)} trials, {c.E} epochs each",
    )
    ax = fig.add_subplot(gs[0, 2])
    units = c.code.centres_deg
    for k in range(5):
        if np.any(cls == k):
            ax.plot(units, T[cls == k].mean(0), label=f"class {k}")
    ax.set_title("(b) mean target per class", fontsize=9)
    ax.set_xlabel("output unit (deg)", fontsize=8)
    ax.legend(fontsize=6)
    _hist(fig.add_subplot(gs[0, 3:5]), h - y, "(c) best trial, training images")
    for k in range(5):
        ax = fig.add_subplot(gs[1, k])
        m = cls == k
        for o, t in zip(outs[m][:8], T[m][:8]):
            ax.plot(units, o, "-", lw=0.8, color="#1f77b4")
            ax.plot(units, t, ":", lw=0.8, color="k")
        ax.set_title(f"(d{k + 1}) class {k} ({[10, 5, 0, -5, -10][k]} deg)", fontsize=8)
        ax.set_ylim(-0.4, 1.4)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return {**_restart_figures(net, h - y, X), "png": save_figure(fig, png)}


def _restart_figures(net: Perceptron, err, X) -> dict[str, Any]:
    sse = net.sse_
    return {
        "n": int(len(X)),
        "restarts": int(len(sse)),
        "epochs": int(net.epochs),
        "sse": [round(float(v), 4) for v in sse],
        "sse_min": round(float(sse.min()), 4),
        "sse_median": round(float(np.median(sse)), 4),
        "sse_max": round(float(sse.max()), 4),
        "trials_within_2x_best": int(np.sum(sse <= 2 * sse.min())),
        "best_trial": int(np.argmin(sse)),
        "best_errors": _err_stats(err),
    }


def _set3_figures(c: Context) -> dict[str, Any]:
    """Set 3 (the square route's synthetic views) as the thesis used it: the random restarts
    ("consistent results", section 2.7.1) and an RBF network of about 20 forced centres
    ("zero error ... for the training set", section 2.7.2)."""
    X, y, cls = c.set3
    T = c.code.encode(y)
    net = set2_study(X, T, c.nets, c.R, c.E, c.seed)
    s3 = c.settings.set3
    rbf = RBFNetwork("forced", s3.rbf_centres, width_scale=c.nets.rbf_width_scale,
                     random_state=c.seed).fit(X, T, labels=cls)  # fmt: skip
    return {
        "world": s3.world,
        "restarts": _restart_figures(net, c.code.decode(net.predict(X)) - y, X),
        "rbf_centres": int(len(rbf.centres_)),
        "rbf_errors": _err_stats(c.code.decode(rbf.predict(X)) - y),
    }


def _few_reach(key: str):
    """The best start fits (90 % of the images within 2.5 deg: a small SSE, in the heading's
    terms) and fewer than half the starts come within twice its SSE."""
    return lambda f: (
        f[key]["best_errors"]["within_2_5_deg"] >= 0.9
        and f[key]["trials_within_2x_best"] < f[key]["restarts"] / 2
    )


def _reach_text(key: str):
    return lambda f: (
        f"{f[key]['trials_within_2x_best']} of {f[key]['restarts']} trials within 2x the best "
        f"SSE ({f[key]['sse_min']}; median {f[key]['sse_median']}); the best: "
        f"{f[key]['best_errors']['within_2_5_deg']:.0%} of images within 2.5 deg"
    )


def _budget_why(*keys: str):
    """Why a restarts claim fails: each set's budget beside the thesis's, and what it got."""

    def why(f):
        return "; ".join(
            f"{k}: {f[k]['restarts']} starts of {f[k]['epochs']} epochs (the thesis: 100 of "
            f"10,000); the best fits {f[k]['best_errors']['within_2_5_deg']:.0%} of "
            f"{f[k]['n']} images within 2.5 deg, {f[k]['trials_within_2x_best']} starts within "
            "2x its SSE"
            for k in keys
        )

    return why


FEW_RESTARTS = (
    "only a few random starts reach a small SSE (the best fits 90 % of the images within 2.5 "
    "deg; under half the starts come within 2x its SSE)"
)


@artefact(
    "fig-2.20",
    claims=[
        Claim(FEW_RESTARTS, "a few of 100 trials (Fig. 2.20(a))", _few_reach("set1"),
              _reach_text("set1"), _budget_why("set1")),
        Claim("the best trial fits the training set (|error| <= 2.5 deg on most images)",
              "Fig. 2.20(c): errors concentrated near 0",
              lambda f: f["set1"]["best_errors"]["within_2_5_deg"] >= 0.9,
              lambda f: f"{f['set1']['best_errors']['within_2_5_deg']:.0%} within 2.5 deg",
              _budget_why("set1")),
        Claim("Set 3 (synthetic square route) gives consistent results: " + FEW_RESTARTS[5:],
              "section 2.7.1, qualitative", _few_reach("set3_restarts"),
              _reach_text("set3_restarts"), _budget_why("set3_restarts")),
        Claim("an RBF network of about 20 centres has zero training error on Set 1 and Set 3 "
              "(every image within 1 deg, half the output resolution)",
              "section 2.7.2: zero error with about 20 centres",
              lambda f: max(f["rbf_set1_errors"]["max_deg"], f["set3"]["rbf_errors"]["max_deg"])
              <= 1.0,
              lambda f: f"max |error| {f['rbf_set1_errors']['max_deg']} deg (Set 1), "
              f"{f['set3']['rbf_errors']['max_deg']} deg (Set 3), "
              f"{f['set3']['rbf_centres']} centres",
              lambda f: f"{f['set3']['rbf_centres']} centres for {f['set1']['n']} (Set 1) and "
              f"{f['set3']['restarts']['n']} (Set 3) images: the images that are not centres "
              f"are interpolated (mean |error| {f['rbf_set1_errors']['mean_deg']} and "
              f"{f['set3']['rbf_errors']['mean_deg']} deg; within 2.5 deg "
              f"{f['rbf_set1_errors']['within_2_5_deg']:.0%} and "
              f"{f['set3']['rbf_errors']['within_2_5_deg']:.0%})"),
    ],
)  # fmt: skip
def fig_2_20(c: Context) -> dict[str, Any]:
    """Set 1: 100 random restarts (SSE of each, the best circled), the targets of the five
    classes, the error histogram of the best and its outputs over the targets per class;
    beside it Set 3 (the square route) and the RBF networks of about 20 centres."""
    idx, X, y, cls = c.set1
    set1 = _restarts_figure(
        c, X, y, cls, c.study1,
        f"Fig. 2.20: Set 1 ({len(X)} straight-corridor images, 5 classes), 4 hidden "
        "units, 21 outputs; random initial weights",
        c.out / "fig_2_20.png",
    )  # fmt: skip
    s3 = c.settings.set3
    rbf = RBFNetwork("forced", s3.rbf_centres, width_scale=c.nets.rbf_width_scale,
                     random_state=c.seed).fit(X, c.code.encode(y), labels=cls)  # fmt: skip
    set3 = c.set3_figures
    res = {
        "set1": {k: v for k, v in set1.items() if k != "png"},
        "set3": set3,
        "set3_restarts": set3["restarts"],
        "rbf_set1_errors": _err_stats(c.code.decode(rbf.predict(X)) - y),
        "png": set1["png"],
    }
    write_json(c.out / "fig_2_20.json", res)
    return res


@artefact(
    "fig-4.15",
    claims=[
        Claim(FEW_RESTARTS, "a few of 100 trials (Fig. 4.15(a))", _few_reach("set_a"),
              _reach_text("set_a"), _budget_why("set_a")),
        Claim("Sets B and C give consistent results: " + FEW_RESTARTS[5:],
              "section 4.6.1, qualitative",
              lambda f: _few_reach("set_b")(f) and _few_reach("set_c")(f),
              lambda f: f"Set B: {_reach_text('set_b')(f)}; Set C: {_reach_text('set_c')(f)}",
              _budget_why("set_b", "set_c")),
    ],
)  # fmt: skip
def fig_4_15(c: Context) -> dict[str, Any]:
    """Set A of chapter 4 (straight views of the loop through the fish-eye, five heading
    classes): 100 random restarts, as Fig. 2.20; Sets B and C beside it."""
    X, y, cls = c.set_a
    set_a = _restarts_figure(
        c, X, y, cls, c.study_a,
        f"Fig. 4.15: Set A ({len(X)} straight views of {c.sets.world}, 5 classes, "
        f"{c.chapter4.env.get('camera.fov_deg', '')}-degree fish-eye), 4 hidden units, 21 "
        "outputs; random initial weights",
        c.out / "fig_4_15.png",
    )  # fmt: skip
    set_b = _restart_figures(c.study2, c.code.decode(c.study2.predict(c.d.X_learn)) - c.y,
                             c.d.X_learn)  # fmt: skip
    res = {
        "set_a": {k: v for k, v in set_a.items() if k != "png"},
        "set_b": {k: v for k, v in set_b.items() if k != "sse"},
        "set_c": c.set3_figures["restarts"],
        "classes": np.bincount(cls, minlength=5).tolist(),
        "png": set_a["png"],
    }  # fmt: skip
    write_json(c.out / "fig_4_15.json", res)
    return res


@artefact(
    "fig-2.21",
    claims=[
        Claim("convergence to a reasonable solution is difficult from random initial weights "
              "(the best fits 90 % of the images within 2.5 deg; under half the starts come "
              "within 2x its SSE)", "Fig. 2.21, 100 trials",
              lambda f: f["best_errors_train"]["within_2_5_deg"] >= 0.9
              and f["trials_within_2x_best"] < f["restarts"] / 2,
              lambda f: f"{f['trials_within_2x_best']} of {f['restarts']} within 2x the best "
              f"SSE ({f['sse_min']}; median {f['sse_median']})",
              lambda f: f"{f['restarts']} starts of {f['epochs']} epochs (the thesis: 100 of "
              f"10,000): the best fits {f['best_errors_train']['within_2_5_deg']:.0%} of the "
              f"images within 2.5 deg, {f['trials_within_2x_best']} within 2x its SSE"),
    ],
)  # fmt: skip
def fig_2_21(c: Context) -> dict[str, Any]:
    """Set 2 (318 images): the SSE of 100 random restarts, their training curves, and the
    error histogram of the best on the training set."""
    plt = pyplot()
    net = c.study2
    h = c.code.decode(net.predict(c.d.X_learn))
    fig, axs = plt.subplots(1, 3, figsize=(14, 4))
    _sse_panel(
        axs[0], net.sse_, f"SSE of {len(net.sse_)} trials, {c.E} epochs each (best circled)"
    )
    ep = np.maximum(net.history_epochs_, 1)
    axs[1].plot(ep, net.history_, lw=0.5, color="#777777")
    axs[1].plot(ep, net.history_[:, net.best_restart_], lw=1.5, color="r")
    axs[1].set_xscale("log")
    axs[1].set_yscale("log")
    axs[1].set_xlabel("epoch", fontsize=8)
    axs[1].set_ylabel("SSE", fontsize=8)
    axs[1].set_title("training records (best in red)", fontsize=9)
    _hist(axs[2], h - c.y, "best trial, training set (Fig. 2.22(b) left)")
    fig.suptitle(
        f"Fig. 2.21: Set 2 ({len(c.y)} images: {int((c.d.learn_class < 5).sum())} "
        f"straight, {int((c.d.learn_class == 5).sum())} corner), 4 hidden units, 21 "
        "outputs, random initial weights",
        fontsize=9,
    )
    fig.tight_layout()
    stats = _restart_figures(net, h - c.y, c.d.X_learn)
    res = {
        **{k: v for k, v in stats.items() if k != "best_errors"},
        "seconds": round(float(net.train_seconds_), 2),
        "best_errors_train": stats["best_errors"],
        "png": save_figure(fig, c.out / "fig_2_21.png"),
        "thesis": {
            "cpu_days": THESIS["set2_study"]["cpu_days"],
            "minutes_per_restart": THESIS["set2_study"]["minutes_per_restart"],
            "claim": "convergence to a reasonable solution is difficult from random "
            "initial weights (Fig. 2.21, qualitative)",
        },
    }
    write_json(c.out / "fig_2_21.json", res)
    return res


@artefact(
    "fig-4.16",
    claims=[
        Claim("from a PCR initialisation training converges quickly to a very small SSE: "
              "below the best random start's at the same epoch",
              "Fig. 4.16: very small SSE in 1000 epochs",
              lambda f: f["sse_final"] < f["random_at_same_epoch"]["sse_min"],
              lambda f: f"SSE {f['sse_final']} after {f['epochs']} epochs; best random start "
              f"{f['random_at_same_epoch']['sse_min']}",
              lambda f: f"after {f['epochs']} epochs (the thesis: 1000) the SSE fell from "
              f"{f['sse_initial']} to {f['sse_final']}"),
        Claim("the PCR-started network's outputs are smooth and each class compact: every "
              "training image within 2.5 deg", "Fig. 4.16, qualitative",
              lambda f: f["errors"]["within_2_5_deg"] >= 1.0,
              lambda f: f"{f['errors']['within_2_5_deg']:.0%} within 2.5 deg, max "
              f"{f['errors']['max_deg']} deg",
              lambda f: f"after {f['epochs']} epochs (the thesis: 1000), SSE {f['sse_final']}: "
              f"{f['errors']['n'] - round(f['errors']['within_2_5_deg'] * f['errors']['n'])} "
              f"of {f['errors']['n']} images beyond 2.5 deg, the farthest at "
              f"{f['errors']['max_deg']} deg"),
    ],
)  # fmt: skip
def fig_4_16(c: Context) -> dict[str, Any]:
    """Chapter 4's Set A from a PCR initialisation, 1000 epochs: outputs over targets, and
    its training record beside the random restarts' (Fig. 4.16)."""
    plt = pyplot()
    X, y, cls = c.set_a
    T = c.code.encode(y)
    E = c.settings.pcr_epochs_set_a
    net = c.nets.pcr_mlp(c.seed, E, record_every=1).fit(X, T)
    rand = c.study_a
    outs = net.predict(X)
    h = c.code.decode(outs)
    fig, axs = plt.subplots(1, 3, figsize=(15, 4))
    units = c.code.centres_deg
    colors = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd"]
    for o, t, k in zip(outs, T, cls):
        axs[0].plot(units, o, "-", lw=0.5, color=colors[int(k)])
        axs[0].plot(units, t, "--", lw=0.5, color="k", alpha=0.4)
    axs[0].set_title(
        f"network outputs (solid, by class) and targets (dashed), {len(X)} images", fontsize=8
    )
    axs[0].set_xlabel("output unit (deg)", fontsize=8)
    axs[1].plot(
        np.maximum(net.history_epochs_, 1),
        net.history_[:, 0],
        color="r",
        label="PCR initialisation",
    )
    ep = np.maximum(rand.history_epochs_, 1)
    keep = rand.history_epochs_ <= E
    axs[1].plot(
        ep[keep],
        np.median(rand.history_[keep], axis=1),
        color="#555555",
        label=f"random: median of {rand.history_.shape[1]}",
    )
    axs[1].plot(
        ep[keep], rand.history_[keep].min(axis=1), ":", color="#555555", label="random: best"
    )
    axs[1].set_xscale("log")
    axs[1].set_yscale("log")
    axs[1].legend(fontsize=7)
    axs[1].set_xlabel("epoch", fontsize=8)
    axs[1].set_ylabel("SSE", fontsize=8)
    axs[1].set_title("training records", fontsize=9)
    _hist(axs[2], h - y, "PCR-initialised network, training images")
    fig.suptitle(f"Fig. 4.16: Set A trained {E} epochs from a PCR initialisation", fontsize=9)
    fig.tight_layout()
    at = int(np.searchsorted(rand.history_epochs_, E))
    at = min(at, len(rand.history_epochs_) - 1)
    res = {
        "n": int(len(X)),
        "epochs": E,
        "sse_initial": round(float(net.history_[0, 0]), 4),
        "sse_final": round(float(net.sse_[0]), 4),
        "random_at_same_epoch": {
            "epoch": int(rand.history_epochs_[at]),
            "sse_min": round(float(rand.history_[at].min()), 4),
            "sse_median": round(float(np.median(rand.history_[at])), 4),
        },
        "errors": _err_stats(h - y),
        "png": save_figure(fig, c.out / "fig_4_16.png"),
        "thesis": "with PCR initial weights the training converged quickly to a very small "
        "SSE in 1000 epochs; outputs smooth, each class compact (Fig. 4.16, "
        "qualitative)",
    }
    write_json(c.out / "fig_4_16.json", res)
    return res


def _subspace_cosines(A: np.ndarray, B: np.ndarray) -> list[float]:
    """Cosines of the principal angles between span(A) and span(B) (columns)."""
    qa, _ = np.linalg.qr(A)
    qb, _ = np.linalg.qr(B)
    return [round(float(s), 4) for s in np.linalg.svd(qa.T @ qb, compute_uv=False)]


@artefact(
    "fig-4.17",
    claims=[
        Claim("back-propagation from a PCR start moves the first-layer weights towards linear "
              "discriminant analysis: their subspace is closer to the discriminant vectors' "
              "than the PCR start was (mean cosine of the principal angles)",
              "Fig. 4.17: similar to LDA",
              lambda f: np.mean(f["cosines_trained_vs_lda"]) > np.mean(f["cosines_pcr_vs_lda"]),
              lambda f: f"mean cosine {np.mean(f['cosines_trained_vs_lda']):.3f} after "
              f"training, {np.mean(f['cosines_pcr_vs_lda']):.3f} at the PCR start",
              lambda f: f"training lowered the SSE from {f['sse_initial']} to {f['sse_final']} "
              f"by moving the weights {f['weight_change_ratio']:.0%} of their norm, away from "
              "the discriminant subspace (largest cosine "
              f"{max(f['cosines_trained_vs_lda'])})"),
    ],
)  # fmt: skip
def fig_4_17(c: Context) -> dict[str, Any]:
    """First-layer weights as 30 x 40 images: after PCR, after back-propagation, and the first
    five discriminant vectors of the six classes (Fig. 4.17)."""
    from shoslif_sim.features import dkl

    plt = pyplot()
    E = c.settings.pcr_epochs
    net = c.nets.pcr_mlp(c.seed, E).fit(c.d.X_learn, c.T)
    W0 = net.initial_layers_[0][0].astype(np.float64)
    W1 = net.layers_[0][0].astype(np.float64)
    D = dkl(c.d.X_learn, c.d.learn_class, n_components=5)
    lda = D.directions[:, :5]
    fig, axs = plt.subplots(3, 5, figsize=(12, 6.2))
    rows = [
        ("(a) after PCR", W0),
        ("(b) after back-propagation", W1),
        ("(c) discriminant vectors", lda),
    ]
    for r, (name, W) in enumerate(rows):
        for j in range(5):
            ax = axs[r, j]
            ax.axis("off")
            if j < W.shape[1]:
                ax.imshow(W[:, j].reshape(30, 40), cmap="gray")
                ax.set_title(f"{name} {j + 1}" if j == 0 else f"{j + 1}", fontsize=8)
    fig.suptitle(
        f"Fig. 4.17: first-layer weights of a 4-hidden-unit perceptron on Set 2 "
        f"({len(c.y)} images), PCR initialisation, {E} epochs",
        fontsize=9,
    )
    fig.tight_layout()
    pca4 = W0
    res = {
        "n": int(len(c.y)),
        "epochs": E,
        "sse_initial": round(float(net.history_[0, 0]), 4),
        "sse_final": round(float(net.sse_[0]), 4),
        "cosines_trained_vs_lda": _subspace_cosines(W1, lda),
        "cosines_pcr_vs_lda": _subspace_cosines(pca4, lda),
        "cosines_trained_vs_pcr": _subspace_cosines(W1, pca4),
        "weight_change_ratio": round(float(np.linalg.norm(W1 - W0) / np.linalg.norm(W0)), 4),
        "png": save_figure(fig, c.out / "fig_4_17.png"),
        "thesis": "back-propagation from a PCR start gets weights similar to linear "
        "discriminant analysis (Fig. 4.17, qualitative)",
    }
    write_json(c.out / "fig_4_17.json", res)
    return res


def _comparison(
    models: dict[str, tuple[np.ndarray, np.ndarray]],
    truth: tuple,
    title: str,
    png: Path,
    notes: dict[str, str],
) -> dict[str, Any]:
    plt = pyplot()
    fig, axs = plt.subplots(len(models), 2, figsize=(9, 2.6 * len(models)), sharex=True)
    res = {}
    for r, (name, (tr, te)) in enumerate(models.items()):
        e_tr, e_te = tr - truth[0], te - truth[1]
        _hist(axs[r, 0], e_tr, f"{name}: training set ({len(tr)})")
        _hist(axs[r, 1], e_te, f"{name}: test set ({len(te)})")
        res[name] = {
            "train": _err_stats(e_tr),
            "test": _err_stats(e_te),
            "model": notes.get(name, ""),
        }
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return {"errors": res, "bins_deg": ERR_BINS_DEG.tolist(), "png": save_figure(fig, png)}


def _mean(f, name, part):
    return f["errors"][name][part]["mean_deg"]


def _test_ratio(f) -> float:
    a, b = _mean(f, "best MLP", "test"), _mean(f, "best RBF", "test")
    return max(a, b) / min(a, b)


@artefact(
    "fig-2.22",
    claims=[
        Claim("SHOSLIF-N is perfect on the training set (every error 0)", "Fig. 2.22(a)",
              lambda f: f["errors"]["SHOSLIF-N"]["train"]["max_deg"] == 0.0,
              lambda f: f"max |error| {f['errors']['SHOSLIF-N']['train']['max_deg']} deg"),
        Claim("SHOSLIF-N gives the better heading accuracy on the test set than the MLP and "
              "the RBF network", "Fig. 2.22, qualitative",
              lambda f: _mean(f, "SHOSLIF-N", "test") < min(_mean(f, "best MLP", "test"),
                                                            _mean(f, "best RBF", "test")),
              lambda f: "mean |error| on the test set: SHOSLIF-N "
              f"{_mean(f, 'SHOSLIF-N', 'test')}, MLP {_mean(f, 'best MLP', 'test')}, RBF "
              f"{_mean(f, 'best RBF', 'test')} deg",
              lambda f: "the single path (k = 1, as the thesis compared it) answers with one "
              "learned image's heading, and the learning set's straight headings are 5 deg "
              "apart: within 2.5 deg SHOSLIF-N "
              f"{f['errors']['SHOSLIF-N']['test']['within_2_5_deg']:.0%}, MLP "
              f"{f['errors']['best MLP']['test']['within_2_5_deg']:.0%}"),
        Claim("the MLP and the RBF network are comparable on the test set (mean errors within "
              "a factor 1.5)", "Fig. 2.22(b), (c)",
              lambda f: _test_ratio(f) <= 1.5,
              lambda f: f"MLP {_mean(f, 'best MLP', 'test')}, RBF "
              f"{_mean(f, 'best RBF', 'test')} deg",
              lambda f: f"the ratio is {_test_ratio(f):.2f}; the MLP: "
              f"{f['errors']['best MLP']['model']}; the RBF network: "
              f"{f['errors']['best RBF']['model']}"),
        Claim("the RBF network is a bit worse than the MLP on the training set",
              "Fig. 2.22(b), (c)",
              lambda f: _mean(f, "best RBF", "train") > _mean(f, "best MLP", "train"),
              lambda f: f"mean |error| on the training set: RBF "
              f"{_mean(f, 'best RBF', 'train')}, MLP {_mean(f, 'best MLP', 'train')} deg",
              lambda f: f"the MLP ({f['errors']['best MLP']['model']}) fits the training set "
              f"less closely than the RBF network ({f['errors']['best RBF']['model']})"),
    ],
)  # fmt: skip
def fig_2_22(c: Context) -> dict[str, Any]:
    """SHOSLIF-N, the best of the random-restart perceptrons (Fig. 2.21's circle) and a
    forced-clustering RBF network with 60 centres, on Set 2 and the 204 test images."""
    d, code = c.d, c.code
    tree = _shoslif(d.X_learn, c.y, d.learn_class, c.seed)
    net = c.study2
    rbf = c.nets.rbf(c.seed, "forced").fit(d.X_learn, c.T, labels=d.learn_class)
    elvis = c.nets.elvis().fit(d.X_learn, c.T)

    def both(f):
        return f(d.X_learn), f(d.X_test)

    models = {
        "SHOSLIF-N": both(tree.predict),
        "best MLP": both(lambda X: code.decode(net.predict(X))),
        "best RBF": both(lambda X: code.decode(rbf.predict(X))),
        "ELVIS": both(lambda X: code.decode(elvis.predict(X))),
    }
    notes = {
        "SHOSLIF-N": "MDF tree, one sample per leaf, nearest neighbour",
        "best MLP": f"best of {c.R} random restarts x {c.E} epochs, 4 hidden units",
        "best RBF": f"forced clustering (stratified by class), {len(rbf.centres_)} "
        f"centres, sigma {rbf.sigma_:.1f}",
        "ELVIS": "40 eigenvectors of [image, coded heading]",
    }
    res = _comparison(
        models,
        (c.y, c.y_test),
        f"Fig. 2.22: {len(c.y)} training images, {len(c.y_test)} test images",
        c.out / "fig_2_22.png",
        notes,
    )
    res["thesis"] = (
        "SHOSLIF-N perfect on the training set; MLP and RBF comparable on the "
        "test set, RBF a bit worse on the training set; SHOSLIF-N best on both "
        "(Fig. 2.22, qualitative)"
    )
    write_json(c.out / "fig_2_22.json", res)
    return res


def _network_heading_models(c: Context, train: str) -> dict[str, Any]:
    """The heading mappers of section 4.6 trained on one set, (I_t, s_{t-1}) -> c_t with
    Gaussian-coded outputs: a PCR-initialised perceptron, an OLS-centred RBF network and
    ELVIS beside them."""
    from shoslif_sim.baselines.mlp import state_inputs

    X, prev, _, y = c.state_data[train]
    Z, T = state_inputs(X, prev), c.code.encode(y)
    return {
        "best MLP": c.nets.pcr_mlp(c.seed, c.settings.pcr_epochs).fit(Z, T),
        "best RBF": c.nets.rbf(c.seed).fit(Z, T),
        "ELVIS": c.nets.elvis().fit(Z, T),
    }


def _holds_better(f, part):
    s = _mean(f, "SHOSLIF", part)
    return s < min(_mean(f, "best MLP", part), _mean(f, "best RBF", part))


@artefact(
    "fig-4.18",
    claims=[
        Claim("SHOSLIF always gets perfect retrieval for the training set (every error 0)",
              "Fig. 4.18, left column",
              lambda f: f["errors"]["SHOSLIF"]["train"]["max_deg"] == 0.0,
              lambda f: f"max |error| {f['errors']['SHOSLIF']['train']['max_deg']} deg, "
              f"{f['errors']['SHOSLIF']['train']['within_2_5_deg']:.0%} within 2.5 deg",
              lambda f: f"{f['shoslif_kept']} of {f['n_train']} training samples in the tree, but "
              f"retrieval over k = {f['k']} competitive paths is approximate: "
              f"{f['own_retrieved']:.0%} of the training images retrieve their own sample"),
        Claim("SHOSLIF is better than MLP and RBFN on the test set (mean |heading error|)",
              "Fig. 4.18, right column", lambda f: _holds_better(f, "test"),
              lambda f: f"SHOSLIF {_mean(f, 'SHOSLIF', 'test')}, MLP "
              f"{_mean(f, 'best MLP', 'test')}, RBFN {_mean(f, 'best RBF', 'test')} deg",
              lambda f: "Set 2 is what teaching kept, the frames a learner answered wrongly: "
              f"{1 - f['state_share_s']['set2']:.0%} of it outside state S against "
              f"{1 - f['state_share_s']['set1']:.0%} of Set 1; the median errors: SHOSLIF "
              f"{f['errors']['SHOSLIF']['test']['median_deg']}, MLP "
              f"{f['errors']['best MLP']['test']['median_deg']} deg"),
    ],
)  # fmt: skip
def fig_4_18(c: Context) -> dict[str, Any]:
    """Chapter 4's comparison: trained on Set 1, tested on Set 2: state-based SHOSLIF-N, a
    PCR-initialised perceptron and an OLS-centred RBF network (ELVIS beside), each mapping
    (I_t, s_{t-1}) to the heading."""
    from shoslif_sim.baselines.mlp import state_inputs

    sets, code = c.sets, c.code
    nets = _network_heading_models(c, "set1")
    agent = c.shoslif_state["set1"]
    _, h_train, own = agent.answer(sets.set1.image, sets.set1.prev_state, return_index=True)
    preds = {"SHOSLIF": (h_train, agent.answer(sets.set2.image, sets.set2.prev_state)[1])}
    for name, m in nets.items():
        preds[name] = tuple(
            code.decode(m.predict(state_inputs(c.state_data[k][0], c.state_data[k][1])))
            for k in ("set1", "set2")
        )
    notes = {
        "SHOSLIF": f"state-based SHOSLIF-N, a tree of Set 1's {agent.n_learned} samples, "
        f"k = {agent.k}",
        "best MLP": f"{c.nets.hidden} hidden units, PCR initialisation, "
        f"{c.settings.pcr_epochs} epochs",
        "best RBF": f"OLS centres ({len(nets['best RBF'].centres_)})",
        "ELVIS": f"{c.nets.elvis_components} eigenvectors",
    }
    truth = (c.state_data["set1"][3], c.state_data["set2"][3])
    res = _comparison(
        preds,
        truth,
        f"Fig. 4.18: trained on Set 1 ({len(truth[0])}), tested on Set 2 ({len(truth[1])}); "
        f"{sets.world}, (I_t, s_t-1) -> heading",
        c.out / "fig_4_18.png",
        notes,
    )
    res.update(n_train=len(truth[0]), n_test=len(truth[1]), shoslif_kept=int(agent.n_learned),
               k=int(agent.k), own_retrieved=round(float(np.mean(own == np.arange(len(own)))), 4),
               state_share_s={k: round(float(np.mean(c.state_data[k][2] == 0)), 3)
                              for k in ("set1", "set2")})  # fmt: skip
    write_json(c.out / "fig_4_18.json", res)
    return res


def _acc(f, key, method):
    return f["ours_percent"][key][method]


@artefact(
    "table-4.1",
    claims=[
        Claim("state-based SHOSLIF performs better than both MLP and RBFN (every crossing)",
              "Table 4.1: SHOSLIF 100 / 89.1 / 87.1 / 100 %, above MLP and RBFN in each row",
              lambda f: all(a["SHOSLIF"] > max(a["MLP"], a["RBFN"])
                            for a in f["ours_percent"].values()),
              lambda f: "; ".join(f"{k}: SHOSLIF {a['SHOSLIF']}, MLP {a['MLP']}, RBFN "
                                  f"{a['RBFN']} %" for k, a in f["ours_percent"].items()),
              lambda f: "not above both in " + ", ".join(
                  f"{k} (SHOSLIF {a['SHOSLIF']}, best other {max(a['MLP'], a['RBFN'])} %)"
                  for k, a in f["ours_percent"].items()
                  if a["SHOSLIF"] <= max(a["MLP"], a["RBFN"]))),
        Claim("SHOSLIF predicts the states of its own training set perfectly",
              "Table 4.1: 100 % (Set1->Set1, Set2->Set2)",
              lambda f: _acc(f, "set1->set1", "SHOSLIF") == 100.0
              and _acc(f, "set2->set2", "SHOSLIF") == 100.0,
              lambda f: f"{_acc(f, 'set1->set1', 'SHOSLIF')} and "
              f"{_acc(f, 'set2->set2', 'SHOSLIF')} %"),
        Claim("Set 1 is more redundant: training with Set 1 does better on the disjoint set "
              "than training with Set 2, for every method",
              "Table 4.1: Set1->Set2 above Set2->Set1 for MLP, RBFN and SHOSLIF",
              lambda f: all(_acc(f, "set1->set2", m) > _acc(f, "set2->set1", m)
                            for m in ("MLP", "RBFN", "SHOSLIF")),
              lambda f: "; ".join(f"{m}: {_acc(f, 'set1->set2', m)} against "
                                  f"{_acc(f, 'set2->set1', m)} %"
                                  for m in ("MLP", "RBFN", "SHOSLIF")),
              lambda f: "the two sets are not alike in difficulty: Set 2 holds the kept, hard "
              "frames (always answering Set 1's commonest state scores "
              f"{_acc(f, 'set1->set2', 'majority')} % on it), Set 1 is mostly straight "
              f"corridor (Set 2's commonest state scores {_acc(f, 'set2->set1', 'majority')} % "
              "on it)"),
    ],
)  # fmt: skip
def table_4_1(c: Context) -> dict[str, Any]:
    """State prediction (I_t, s_{t-1}) -> s_t (section 4.6.3): a three-layer perceptron (its
    size and epochs by the balanced train/test check), an OLS-centred RBF classifier and
    state-based SHOSLIF-N, trained on one set and tested on both, then the other way; beside
    them the rate of always answering the training set's commonest state."""
    data, sc = c.state_data, c.settings.state_classifier
    th = THESIS["table_4_1"]
    rows, ours = [], {}
    for tr, te in (("set1", "set1"), ("set1", "set2"), ("set2", "set1"), ("set2", "set2")):
        key = f"{tr}->{te}"
        models = c.state_classifiers[tr]
        X, prev, state, _ = data[te]
        acc = {n: round(100 * models[n].score(X, prev, state), 2) for n in ("MLP", "RBFN")}
        b = getattr(c.sets, te)
        pred = models["SHOSLIF"].answer(b.image, b.prev_state)[0]
        acc["SHOSLIF"] = round(100 * float(np.mean(pred == state)), 2)
        majority = int(np.bincount(data[tr][2], minlength=6).argmax())
        acc["majority"] = round(100 * float(np.mean(state == majority)), 2)
        ours[key] = acc
        rows.append([tr.replace("set", "Set"), te.replace("set", "Set"), acc["MLP"],
                     acc["RBFN"], acc["SHOSLIF"], acc["majority"], th[key]["MLP"],
                     th[key]["RBFN"], th[key]["SHOSLIF"]])  # fmt: skip
    n1, n2 = len(data["set1"][0]), len(data["set2"][0])
    choice = {k: c.state_classifiers[k]["mlp_choice"] for k in ("set1", "set2")}
    files = write_table(
        c.out / "table_4_1",
        ["train", "test", "MLP % (ours)", "RBFN % (ours)", "SHOSLIF % (ours)",
         "commonest state % (ours)", "MLP % (thesis)", "RBFN % (thesis)",
         "SHOSLIF % (thesis)"],
        rows,
        title="Table 4.1: state prediction accuracy",
        note=f"Ours on {c.sets.world} through the {c.chapter4.env.get('camera.fov_deg')}-degree "
        f"fish-eye: Set 1 {n1} samples (a continuous teacher lap), Set 2 {n2} (the samples "
        "state-based SHOSLIF-N kept in teaching).  MLP: "
        + "; ".join(f"trained on {k.replace('set', 'Set ')}, {v['chosen']['hidden']} hidden "
                    f"units, {v['chosen']['epochs']} epochs" for k, v in choice.items())
        + f" (best of {sc.restarts} random starts each, chosen by the balanced accuracy); "
        f"RBFN {sc.rbf_centres} OLS centres; the networks' input the 30 x 40 view and the "
        "previous state.",
    )  # fmt: skip
    res = {
        "ours_percent": ours,
        "thesis_percent": th,
        "sizes": {"set1": n1, "set2": n2},
        "thesis_sizes": {"set1": 500, "set2": 300},
        "states_in_sets": {k: getattr(c.sets, k).state_counts() for k in ("set1", "set2")},
        "mlp_choice": choice,
        "shoslif_kept": {k: int(c.shoslif_state[k].n_learned) for k in ("set1", "set2")},
        "teaching": c.sets.teaching,
        "files": files,
    }
    write_json(c.out / "table_4_1.json", res)
    return res


THESIS_ACT = {"alvinn": "mlp", "robin": "rbf", "shoslif-state": "shoslif"}


def _ms(f, agent):
    return f["ours_ms"][agent]


@artefact(
    "table-4.2",
    claims=[
        Claim("the MLP responds fastest of the three",
              "Table 4.2: MLP 5.9, SHOSLIF 28.3, RBFN 84.0 ms",
              lambda f: _ms(f, "alvinn") < min(_ms(f, "shoslif-state"), _ms(f, "robin")),
              lambda f: f"alvinn {_ms(f, 'alvinn')}, shoslif-state "
              f"{_ms(f, 'shoslif-state')}, robin {_ms(f, 'robin')} ms"),
        Claim("the RBFN responds slowest of the three", "Table 4.2: RBFN 84.0 ms",
              lambda f: _ms(f, "robin") > max(_ms(f, "shoslif-state"), _ms(f, "alvinn")),
              lambda f: f"robin {_ms(f, 'robin')} ms against shoslif-state "
              f"{_ms(f, 'shoslif-state')} and alvinn {_ms(f, 'alvinn')} ms",
              lambda f: f"robin's {f['robin_centres']} centres cost {f['robin_centres']} x "
              f"{f['network_inputs']} multiply-adds; shoslif-state searches {f['shoslif_k']} "
              f"paths of a tree of {f['n_train']} samples {f['shoslif_inputs']} long"),
        Claim("state-based SHOSLIF responds in real time (above the 6 Hz its robot drove at)",
              "28.3 ms on a SPARC-10; 6 Hz driving (section 4.5)",
              lambda f: 1000.0 / _ms(f, "shoslif-state") > 6.0,
              lambda f: f"{1000.0 / _ms(f, 'shoslif-state'):.0f} Hz",
              lambda f: f"{_ms(f, 'shoslif-state')} ms a frame on this machine"),
    ],
)  # fmt: skip
def table_4_2(c: Context) -> dict[str, Any]:
    """The response time of every registered agent trained on Set 2 (state-based SHOSLIF-N:
    the one that kept it), per act (a camera image in, a command out), timed in the same run
    on Set 1's images, interleaved; ratios to state-based SHOSLIF-N beside the thesis's."""
    from shoslif_sim.registry import agent_names, make_agent

    from ..timing import median_ms

    sets = c.sets
    agents = {}
    for name in agent_names():
        if name == "shoslif-state":
            agents[name] = sets.agent
            continue
        a = make_agent(name)
        if "random_state" in a.get_params():
            a.set_params(random_state=c.seed)
        agents[name] = a.fit(sets.set2)
    queries = sets.set1.image
    for a in agents.values():  # warm caches and lazy state
        a.reset_state()
        for img in queries[:5]:
            a.act(img)
    blocks, per = 5, {k: [] for k in agents}
    with contextlib.ExitStack() as stack:
        for a in agents.values():
            if hasattr(a, "novelty_stop"):
                stack.enter_context(_attr(a, "novelty_stop", False))  # every act retrieves
        reps = max(1, c.settings.response_reps // blocks)
        for _ in range(blocks):
            for k, a in agents.items():
                per[k].append(median_ms(a.act, queries, reps))
    ms = {k: round(float(np.median(v)), 4) for k, v in per.items()}
    th = THESIS["table_4_2_ms"]
    ref = ms["shoslif-state"]
    rows = []
    for k in agents:
        t = THESIS_ACT.get(k)
        rows.append([k, ms[k], round(ms[k] / ref, 3), th[t] if t else "",
                     round(th[t] / th["shoslif"], 3) if t else ""])  # fmt: skip
    files = write_table(
        c.out / "table_4_2",
        ["agent", "act (ms, ours)", "ratio to shoslif-state (ours)", "thesis (ms)",
         "ratio to SHOSLIF (thesis)"],
        rows,
        title=f"Table 4.2: response time after training on Set 2 ({len(sets.set2)} samples)",
        note="Ours: the median of per-act times on this machine, an 80 x 60 fish-eye image "
        "in and a command out (preprocessing, retrieval or the network, the command), the "
        f"agents interleaved in {blocks} blocks.  Thesis: {THESIS['table_4_2_machine']}, the "
        "mapping alone (MLP, RBFN, SHOSLIF).",
    )  # fmt: skip
    robin = agents["robin"]
    res = {
        "ours_ms": ms, "thesis_ms": th, "n_train": len(sets.set2), "files": files,
        "robin_centres": int(len(robin.model_.centres_)),
        "network_inputs": int(np.prod(GLOBAL_SHAPE)),
        "shoslif_k": int(sets.agent.k), "shoslif_inputs": int(sets.agent.tree_.n_features_in_),
    }  # fmt: skip
    write_json(c.out / "table_4_2.json", res)
    return res


@contextlib.contextmanager
def _attr(obj, name, value):
    old = getattr(obj, name)
    setattr(obj, name, value)
    try:
        yield obj
    finally:
        setattr(obj, name, old)


THESIS_COMPLEXITY = {
    "MLP": {"local": "global", "parametric": "yes", "hierarchical": "non/few",
            "time": "O(d x h)", "space": "O(d x h)", "convergence": "trials, PCR",
            "incremental": "yes, memory loss"},
    "RBFN": {"local": "global", "parametric": "yes", "hierarchical": "non/few",
             "time": "O(d x c)", "space": "O(d x c)", "convergence": "OLS",
             "incremental": "hard"},
    "SHOSLIF-N": {"local": "local", "parametric": "no", "hierarchical": "full",
                  "time": "O(d x log n)", "space": "O(d x n)", "convergence": "yes",
                  "incremental": "feasible"},
}  # fmt: skip


def log_exponent(n0: float, n1: float) -> float:
    """The growth exponent that log n shows between n0 and n1: the slope of log(log n)
    against log n (O(log n) is no power of n; over a finite range it looks like one)."""
    return float((np.log(np.log(n1)) - np.log(np.log(n0))) / (np.log(n1) - np.log(n0)))


def _exponent(xs, ys) -> float:
    return round(float(np.polyfit(np.log(xs), np.log(ys), 1)[0]), 3)


def _complexity_models(X, y, c: Context, centres: int) -> dict[str, Any]:
    from shoslif_sim.srpt import SRPTRegressor

    T = c.code.encode(y)
    ag = c.chapter4.agent
    tree = SRPTRegressor(leaf_size=int(ag.get("leaf_size", 8)), k=int(ag.get("k", 1)),
                         random_state=c.seed).fit(X, y[:, None])  # fmt: skip
    return {
        "MLP": (c.nets.pcr_mlp(c.seed, 20).fit(X, T), lambda m: m.output_one),
        "RBFN": (RBFNetwork("ols", centres, random_state=c.seed).fit(X, T),
                 lambda m: m.output_one),
        "SHOSLIF-N": (tree, lambda m: lambda x: m.output(*m.retrieve(x))),
    }  # fmt: skip


def _resized(images, shape) -> np.ndarray:
    """The images resized to ``shape`` (rows, columns), each a z-scored vector."""
    import cv2

    from shoslif_sim.preprocess import normalise

    rows = [cv2.resize(np.asarray(im, np.float32), (shape[1], shape[0]),
                       interpolation=cv2.INTER_AREA).reshape(-1) for im in images]  # fmt: skip
    return normalise(np.array(rows), "zscore").astype(np.float64)


def _measure(cells: dict[Any, tuple[dict[str, Any], np.ndarray]], reps: int, blocks: int = 5):
    """Act time (median ms) and bytes of every model of every cell (a size: its models and
    queries), the cells interleaved in ``blocks`` rounds so that a busy machine slows them
    alike."""
    from ..timing import median_ms

    fns = {}
    for cell, (models, queries) in cells.items():
        for name, (m, act) in models.items():
            f = act(m)
            for q in queries[:5]:
                f(q)
            fns[cell, name] = (f, queries, m)
    times = {k: [] for k in fns}
    for _ in range(blocks):
        for k, (f, queries, _) in fns.items():
            times[k].append(median_ms(f, queries, max(1, reps // blocks)))
    out: dict[Any, dict[str, dict[str, float]]] = {}
    for (cell, name), (_, _, m) in fns.items():
        out.setdefault(cell, {})[name] = {
            "act_ms": float(np.median(times[cell, name])),
            "bytes": int(sum(np.asarray(a).nbytes for a in m.state_arrays().values())),
        }
    return out


EXPONENT_TOLERANCE = 0.15  # half the gap between log n (n^0.18 over 64-1024) and sqrt(n)


def _exponent_claim(col: str, var: str, desc: str) -> Claim:
    """Table 4.3's complexity column ``col`` (time, space) in ``var`` (n, d): every method's
    fitted exponent within :data:`EXPONENT_TOLERANCE` of the thesis's O(.), tight enough to
    tell O(log n) from O(sqrt n) over the sizes measured."""

    def holds(f):
        return all(
            abs(f["exponents"][m][col][var] - f["expected"][m][col][var]) <= EXPONENT_TOLERANCE
            for m in f["exponents"]
        )

    def ours(f):
        return "; ".join(
            f"{m} {f['exponents'][m][col][var]} (thesis {f['expected'][m][col][var]})"
            for m in f["exponents"]
        )

    def why(f):
        key = "act_ms" if col == "time" else "bytes"
        by = f[f"by_{var}"]
        lo, hi = min(by, key=float), max(by, key=float)
        return "; ".join(
            f"{m}: {by[lo][m][key]:.4g} at {var} = {lo}, {by[hi][m][key]:.4g} at {var} = {hi}"
            for m in f["exponents"]
            if abs(f["exponents"][m][col][var] - f["expected"][m][col][var]) > EXPONENT_TOLERANCE
        )

    return Claim(
        f"{col}: the fitted growth exponent in {var} is the thesis's within "
        f"{EXPONENT_TOLERANCE} for MLP, RBFN and SHOSLIF-N",
        f"Table 4.3: {desc}",
        holds,
        ours,
        why,
    )


@artefact(
    "table-4.3",
    claims=[
        _exponent_claim("time", "n", "time O(d h), O(d c), O(d log n)"),
        _exponent_claim("time", "d", "time O(d h), O(d c), O(d log n)"),
        _exponent_claim("space", "n", "space O(d h), O(d c), O(d n)"),
        _exponent_claim("space", "d", "space O(d h), O(d c), O(d n)"),
    ],
)
def table_4_3(c: Context) -> dict[str, Any]:
    """The qualitative comparison (Table 4.3) with its complexity columns measured: the act
    time and the model memory of the perceptron (h = 4), the RBF network (c fixed) and
    SHOSLIF-N's stochastic tree (chapter 4's leaf size and k) against the number of learned
    samples n and the input dimension d, each fitted by a power law, beside the thesis's
    O(.)."""
    cx = c.settings.complexity
    sets = c.sets
    from shoslif_sim.data import SampleBatch

    pool = SampleBatch.concatenate([sets.set2, sets.set1, sets.fans])
    n_queries = min(200, len(pool) // 4)  # queries the models never learned
    ns = [n for n in cx.n if n <= len(pool) - n_queries]
    if len(ns) < 2 or cx.base_n > len(pool) - n_queries:
        raise ValueError(
            f"complexity: {len(pool)} views hold too few for n = {cx.n} and base_n = "
            f"{cx.base_n} besides {n_queries} queries"
        )
    centres = min(c.nets.rbf_centres, min(ns))
    rng = np.random.default_rng(c.seed)
    order = rng.permutation(len(pool))
    y = pool.heading_correction_deg.astype(np.float64)
    X_base = _resized(pool.image, cx.base_shape)
    held_out = order[-n_queries:]
    by_n = _measure(
        {n: (_complexity_models(X_base[order[:n]], y[order[:n]], c, centres), X_base[held_out])
         for n in ns},
        cx.reps,
    )  # fmt: skip
    base = order[: cx.base_n]
    cells = {}
    for shape in cx.shapes:
        Xs = _resized(pool.image, shape)
        cells[int(Xs.shape[1])] = (_complexity_models(Xs[base], y[base], c, centres),
                                   Xs[held_out])  # fmt: skip
    by_d = _measure(cells, cx.reps)
    methods = list(THESIS_COMPLEXITY)
    ds = sorted(by_d)
    lg = round(log_exponent(min(ns), max(ns)), 3)
    expected = {
        "MLP": {"time": {"n": 0.0, "d": 1.0}, "space": {"n": 0.0, "d": 1.0}},
        "RBFN": {"time": {"n": 0.0, "d": 1.0}, "space": {"n": 0.0, "d": 1.0}},
        "SHOSLIF-N": {"time": {"n": lg, "d": 1.0}, "space": {"n": 1.0, "d": 1.0}},
    }
    key = {"time": "act_ms", "space": "bytes"}
    exps = {
        m: {col: {"n": _exponent(ns, [by_n[n][m][key[col]] for n in ns]),
                  "d": _exponent(ds, [by_d[d][m][key[col]] for d in ds])}
            for col in ("time", "space")}
        for m in methods
    }  # fmt: skip
    th = THESIS_COMPLEXITY
    rows = [[m, th[m]["local"], th[m]["parametric"], th[m]["hierarchical"], th[m]["time"],
             f"n^{exps[m]['time']['n']}, d^{exps[m]['time']['d']}", th[m]["space"],
             f"n^{exps[m]['space']['n']}, d^{exps[m]['space']['d']}", th[m]["convergence"],
             th[m]["incremental"]] for m in methods]  # fmt: skip
    files = write_table(
        c.out / "table_4_3",
        ["", "local/global", "parametric", "hierarchical", "time (thesis)", "time (ours)",
         "space (thesis)", "space (ours)", "correct convergence", "incremental"],
        rows,
        title="Table 4.3: qualitative comparison, the complexity columns measured",
        note=f"Ours: the median act time and the model's bytes, fitted by a power law over n "
        f"= {ns} learned samples (d = {int(np.prod(cx.base_shape))}) and over d = {ds} "
        f"({len(base)} samples, the images resized); views of {sets.world} (Sets 1, 2 and "
        f"the fan shots).  MLP h = {c.nets.hidden}, RBFN c = {centres}, SHOSLIF-N the "
        f"stochastic tree of chapter 4.  Over this range log n grows as n^{lg}.",
    )  # fmt: skip
    res = {
        "n": ns, "d": ds, "by_n": {str(k): v for k, v in by_n.items()},
        "by_d": {str(k): v for k, v in by_d.items()}, "exponents": exps,
        "expected": expected, "thesis": th, "files": files,
    }  # fmt: skip
    write_json(c.out / "table_4_3.json", res)
    return res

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

from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from shoslif_sim.baselines.coding import GaussianCode
from shoslif_sim.baselines.mlp import Perceptron
from shoslif_sim.rpt import RPTRegressor

from ..benchmarks.baselines import THESIS as BENCH_THESIS
from ..benchmarks.baselines import Networks, response_times, set2_study
from ..benchmarks.baselines import shoslif_tree as _shoslif
from ..report import save_figure, write_json, write_table
from . import ArtefactContext, artefact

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


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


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
    rng = np.random.default_rng(seed + 1)
    idx = np.concatenate(
        [
            np.sort(
                rng.choice(
                    np.nonzero(d.learn_class == c)[0],
                    min(per_class, int((d.learn_class == c).sum())),
                    replace=False,
                )
            )
            for c in range(5)
        ]
    )
    return idx


class StateClassifiers(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    hidden: list[int] = Field(min_length=1)
    restarts: int = Field(ge=1)
    epochs: int = Field(ge=1)
    rbf_centres: int = Field(ge=1)


class Occasion(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    seed_offset: int = Field(ge=0)
    spacing_m: float = Field(gt=0)


class Chapter4Sets(BaseModel):
    """Section 4.6's Set 1 and Set 2: teacher laps of ``world`` on two occasions; with
    ``stand_in`` chapter 2's sets stand in (a smoke test: the loop's laps take a while)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    world: str
    set1: Occasion
    set2: Occasion
    stand_in: bool = False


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
    chapter4_sets: Chapter4Sets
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
    def chapter4_sets(self) -> dict[str, Any]:
        return chapter4_sets(self.settings.chapter4_sets, self.seed, self.d)

    @cached_property
    def state_classifiers(self) -> dict[str, dict[str, Any]]:
        """Table 4.1's classifiers, each trained on one of the two sets."""
        from shoslif_sim.baselines.mlp import MLPStateClassifier
        from shoslif_sim.baselines.rbf import RBFStateClassifier

        sc = self.settings.state_classifier
        out = {}
        for name, (X, prev, state) in self.state_data.items():
            out[name] = {
                "MLP": MLPStateClassifier(
                    hidden=tuple(sc.hidden), init="random", n_restarts=sc.restarts,
                    epochs=sc.epochs, random_state=self.seed,
                ).fit(X, prev, state),
                "RBFN": RBFStateClassifier("ols", sc.rbf_centres, random_state=self.seed).fit(
                    X, prev, state
                ),
            }  # fmt: skip
        return out

    @cached_property
    def state_data(self) -> dict[str, tuple]:
        from shoslif_sim.preprocess import Preprocessor

        pre = Preprocessor("global", "zscore")
        sets = self.chapter4_sets
        return {
            k: (pre.transform(sets[k].image), sets[k].prev_state, sets[k].state)
            for k in ("set1", "set2")
        }


@artefact("fig-2.20")
def fig_2_20(c: Context) -> dict[str, Any]:
    """Set 1: 100 random restarts (SSE of each, the best circled), the targets of the five
    classes, the error histogram of the best and its outputs over the targets per class."""
    plt = _plt()
    idx, X, y, cls = c.set1
    net = c.study1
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
    fig.suptitle(
        f"Fig. 2.20: Set 1 ({len(X)} straight-corridor images, 5 classes), 4 hidden "
        "units, 21 outputs; random initial weights",
        fontsize=9,
    )
    fig.tight_layout()
    sse = net.sse_
    res = {
        "n": int(len(X)),
        "restarts": int(len(sse)),
        "epochs": c.E,
        "sse": [round(float(v), 4) for v in sse],
        "sse_min": round(float(sse.min()), 4),
        "sse_median": round(float(np.median(sse)), 4),
        "sse_max": round(float(sse.max()), 4),
        "trials_within_2x_best": int(np.sum(sse <= 2 * sse.min())),
        "best_trial": int(np.argmin(sse)),
        "best_errors": _err_stats(h - y),
        "png": save_figure(fig, c.out / "fig_2_20.png"),
        "thesis": "only a few of 100 trials reach a small SSE; the best fits the training "
        "set (Fig. 2.20, qualitative)",
    }
    write_json(c.out / "fig_2_20.json", res)
    return res


@artefact("fig-2.21")
def fig_2_21(c: Context) -> dict[str, Any]:
    """Set 2 (318 images): the SSE of 100 random restarts, their training curves, and the
    error histogram of the best on the training set."""
    plt = _plt()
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
    sse = net.sse_
    res = {
        "n": int(len(c.y)),
        "restarts": int(len(sse)),
        "epochs": c.E,
        "seconds": round(float(net.train_seconds_), 2),
        "sse": [round(float(v), 4) for v in sse],
        "sse_min": round(float(sse.min()), 4),
        "sse_median": round(float(np.median(sse)), 4),
        "sse_max": round(float(sse.max()), 4),
        "trials_within_2x_best": int(np.sum(sse <= 2 * sse.min())),
        "best_trial": int(net.best_restart_),
        "best_errors_train": _err_stats(h - c.y),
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


@artefact("fig-4.16")
def fig_4_16(c: Context) -> dict[str, Any]:
    """Set A from a PCR initialisation, 1000 epochs: outputs over targets, and its training
    record beside the random restarts' (Fig. 4.16)."""
    plt = _plt()
    idx, X, y, cls = c.set1
    T = c.code.encode(y)
    E = c.settings.pcr_epochs_set_a
    net = c.nets.pcr_mlp(c.seed, E, record_every=1).fit(X, T)
    rand = c.study1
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


@artefact("fig-4.17")
def fig_4_17(c: Context) -> dict[str, Any]:
    """First-layer weights as 30 x 40 images: after PCR, after back-propagation, and the first
    five discriminant vectors of the six classes (Fig. 4.17)."""
    from shoslif_sim.features import dkl

    plt = _plt()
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
    plt = _plt()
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


@artefact("fig-2.22")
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


def chapter4_sets(sets: Chapter4Sets, seed: int, d=None) -> dict[str, Any]:
    """Section 4.6's Set 1 (~500 samples) and Set 2 (~300): teacher laps of the loop on two
    occasions (seeds), a frame every ``spacing_m``; with ``stand_in``, chapter 2's sets ``d``
    stand in."""
    from ..collect import cached_collection

    if sets.stand_in:
        return {"set1": d.learn, "set2": d.test, "source": "chapter-2 sets (stand-in)"}
    out: dict[str, Any] = {}
    for name, occ in (("set1", sets.set1), ("set2", sets.set2)):
        lap = cached_collection(sets.world, 1, "continuous", seed + occ.seed_offset, occ.spacing_m)
        out[name] = lap.load()
    out["source"] = f"{sets.world} teacher laps"
    return out


def _chapter4_models(train, seed: int, code: GaussianCode, nets: Networks, epochs: int):
    from shoslif_sim.agent import drive_labels
    from shoslif_sim.preprocess import Preprocessor

    pre = Preprocessor("global", "zscore")
    X = pre.transform(train.image)
    y = train.heading_correction_deg.astype(np.float64)
    T = code.encode(y)
    labels = drive_labels(train)
    tree = _shoslif(X, y, labels, seed)
    net = nets.pcr_mlp(seed, epochs).fit(X, T)
    rbf = nets.rbf(seed).fit(X, T)
    elvis = nets.elvis().fit(X, T)
    return pre, {"SHOSLIF-N": tree, "best MLP": net, "best RBF": rbf, "ELVIS": elvis}


@artefact("fig-4.18")
def fig_4_18(c: Context) -> dict[str, Any]:
    """Chapter 4's comparison: trained on Set 1, tested on Set 2: SHOSLIF-N, a PCR-initialised
    perceptron and an OLS-centred RBF network (ELVIS beside)."""
    sets = c.chapter4_sets
    code = c.code
    pre, models = _chapter4_models(sets["set1"], c.seed, code, c.nets, c.settings.pcr_epochs)
    Xtr, Xte = pre.transform(sets["set1"].image), pre.transform(sets["set2"].image)
    preds = {}
    for name, m in models.items():
        f = (
            m.predict
            if isinstance(m, RPTRegressor)
            else (lambda mm: lambda X: code.decode(mm.predict(X)))(m)
        )
        preds[name] = (f(Xtr), f(Xte))
    notes = {
        "SHOSLIF-N": "MDF tree over Set 1, nearest neighbour",
        "best MLP": "4 hidden units, PCR initialisation",
        "best RBF": f"OLS centres ({len(models['best RBF'].centres_)})",
        "ELVIS": "40 eigenvectors",
    }
    truth = (
        sets["set1"].heading_correction_deg.astype(np.float64),
        sets["set2"].heading_correction_deg.astype(np.float64),
    )
    res = _comparison(
        preds,
        truth,
        f"Fig. 4.18: trained on Set 1 ({len(Xtr)}), tested on Set 2 "
        f"({len(Xte)}); {sets['source']}",
        c.out / "fig_4_18.png",
        notes,
    )
    res["source"] = sets["source"]
    res["thesis"] = (
        "SHOSLIF perfect on the training set and better than MLP and RBFN (Fig. 4.18, qualitative)"
    )
    write_json(c.out / "fig_4_18.json", res)
    return res


@artefact("table-4.1")
def table_4_1(c: Context) -> dict[str, Any]:
    """State prediction (I_t, s_{t-1}) -> s_t (section 4.6.3): a three-layer perceptron and an
    OLS-centred RBF classifier, trained on one set and tested on both, then the other way."""
    sets, data, sc = c.chapter4_sets, c.state_data, c.settings.state_classifier
    th = THESIS["table_4_1"]
    rows, ours = [], {}
    for tr, te in (("set1", "set1"), ("set1", "set2"), ("set2", "set1"), ("set2", "set2")):
        key = f"{tr}->{te}"
        models = c.state_classifiers[tr]
        acc = {n: round(100 * m.score(*data[te]), 2) for n, m in models.items()}
        majority = int(np.bincount(data[tr][2].astype(int), minlength=6).argmax())
        acc["majority"] = round(100 * float(np.mean(data[te][2] == majority)), 2)
        ours[key] = acc
        rows.append(
            [
                tr.replace("set", "Set"),
                te.replace("set", "Set"),
                acc["MLP"],
                acc["RBFN"],
                acc["majority"],
                th[key]["MLP"],
                th[key]["RBFN"],
                th[key]["SHOSLIF"],
            ]
        )
    files = write_table(
        c.out / "table_4_1",
        [
            "train",
            "test",
            "MLP % (ours)",
            "RBFN % (ours)",
            "always the commonest state % (ours)",
            "MLP % (thesis)",
            "RBFN % (thesis)",
            "SHOSLIF % (thesis)",
        ],
        rows,
        title="Table 4.1: state prediction accuracy",
        note=f"Ours on {sets['source']} ({len(data['set1'][0])} and "
        f"{len(data['set2'][0])} samples): a {'-'.join(map(str, sc.hidden))} hidden-unit "
        f"perceptron (best of {sc.restarts} random starts) and an RBF network with "
        f"{sc.rbf_centres} OLS centres, input the image and the previous state.  State-based "
        "SHOSLIF is not part of the baselines.",
    )
    res = {
        "ours_percent": ours,
        "thesis_percent": th,
        "source": sets["source"],
        "states_in_sets": {k: sets[k].state_counts() for k in ("set1", "set2")},
        "files": files,
    }
    write_json(c.out / "table_4_1.json", res)
    return res


@artefact("table-4.2")
def table_4_2(c: Context) -> dict[str, Any]:
    """Per-query response times after training on Set 2, ours beside the thesis's."""
    d = c.d
    mlp = c.nets.pcr_mlp(c.seed, c.settings.pcr_epochs).fit(d.X_learn, c.T)
    rbf = c.nets.rbf(c.seed).fit(d.X_learn, c.T)
    models = {
        "mlp": mlp,
        "rbf": rbf,
        "shoslif": _shoslif(d.X_learn, c.y, d.learn_class, c.seed),
        "elvis": c.nets.elvis().fit(d.X_learn, c.T),
    }
    ms = response_times(models, c.code, d.X_test.astype(np.float32), reps=c.settings.response_reps)
    th = THESIS["table_4_2_ms"]
    rows = [
        [
            "response time (ms)",
            ms["mlp"],
            ms["rbf"],
            ms["shoslif"],
            ms["elvis"],
            th["mlp"],
            th["rbf"],
            th["shoslif"],
        ],
        [
            "ratio to SHOSLIF",
            round(ms["mlp"] / ms["shoslif"], 3),
            round(ms["rbf"] / ms["shoslif"], 3),
            1,
            round(ms["elvis"] / ms["shoslif"], 3),
            round(th["mlp"] / th["shoslif"], 3),
            round(th["rbf"] / th["shoslif"], 3),
            1,
        ],
    ]
    files = write_table(
        c.out / "table_4_2",
        [
            "",
            "MLP (ours)",
            "RBFN (ours)",
            "SHOSLIF (ours)",
            "ELVIS (ours)",
            "MLP (thesis)",
            "RBFN (thesis)",
            "SHOSLIF (thesis)",
        ],
        rows,
        title=f"Table 4.2: response time after training on Set 2 ({len(c.y)} images)",
        note=f"Ours: median per query on this machine, 30 x 40 vector to heading "
        f"(MLP 4 hidden units, RBFN {len(rbf.centres_)} OLS centres, "
        "SHOSLIF the MDF tree, ELVIS 40 eigenvectors).  Thesis: "
        f"{THESIS['table_4_2_machine']}.",
    )
    res = {"ours_ms": ms, "thesis_ms": th, "rbf_centres": int(len(rbf.centres_)), "files": files}
    write_json(c.out / "table_4_2.json", res)
    return res

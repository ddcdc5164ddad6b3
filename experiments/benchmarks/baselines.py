"""The baselines: the Set 2 study of section 2.7.1 (100 random initialisations of the
ALVINN-style network, 10,000 epochs each, 318 samples of 30 x 40 images, 4 hidden units, 21
outputs; 5.2 CPU-days in the thesis), batched across initialisations, and the per-query
response time of each trained baseline and of SHOSLIF-N in the same run (Table 4.2).

The networks set against SHOSLIF-N (:class:`Networks`) and the budgets are the ANN
comparison's, from ``experiments/configs/ann.yaml``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from shoslif_sim.baselines.coding import GaussianCode
from shoslif_sim.baselines.elvis import ELVIS
from shoslif_sim.baselines.mlp import Perceptron
from shoslif_sim.baselines.rbf import RBFNetwork
from shoslif_sim.rpt import RPTRegressor

from ..timing import median_ms

THESIS = {
    "set2_study": {
        "restarts": 100,
        "epochs": 10_000,
        "n": 318,
        "hidden": 4,
        "outputs": 21,
        "cpu_days": 5.2,
        "minutes_per_restart": 75,
        "machine": "SUN SPARC-Ultra-I (MATLAB)",
    },
    "table_4_2_ms": {"mlp": 5.9, "rbf": 84.0, "shoslif": 28.3},
    "table_4_2_machine": "SUN SPARC-10 (C programs)",
}


class Networks(BaseModel):
    """The networks of the comparison (sections 2.7 and 4.6): a ``hidden``-unit perceptron
    with ``outputs`` Gaussian-coded heading units (ALVINN), an RBF network of ``rbf_centres``
    centres of width ``rbf_width_scale`` times the default (ROBIN), and ELVIS with
    ``elvis_components`` eigenvectors (values: ``experiments/configs/ann.yaml``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    hidden: int = Field(ge=1)
    outputs: int = Field(ge=3)
    rbf_centres: int = Field(ge=1)
    rbf_width_scale: float = Field(gt=0)
    elvis_components: int = Field(ge=1)

    def code(self) -> GaussianCode:
        return GaussianCode(self.outputs)

    def pcr_mlp(self, seed: int, epochs: int, record_every: int | None = None) -> Perceptron:
        """The perceptron from a principal-component-regression start (section 4.6.1)."""
        extra = {} if record_every is None else {"record_every": record_every}
        return Perceptron(
            hidden=(self.hidden,), init="pcr", epochs=epochs, random_state=seed, **extra
        )

    def random_mlps(self, seed: int, restarts: int, epochs: int) -> Perceptron:
        """``restarts`` random starts trained at once; the best is kept (section 2.7.1)."""
        return Perceptron(
            hidden=(self.hidden,),
            init="random",
            n_restarts=restarts,
            epochs=epochs,
            record_every=max(1, epochs // 200),
            random_state=seed,
        )

    def rbf(self, seed: int, centres: str = "ols") -> RBFNetwork:
        return RBFNetwork(
            centres, self.rbf_centres, width_scale=self.rbf_width_scale, random_state=seed
        )

    def elvis(self) -> ELVIS:
        return ELVIS(self.elvis_components)


def _mappers(models: dict[str, Any], code: GaussianCode) -> dict[str, Any]:
    """Vector -> heading for each trained model (Table 4.2 timed the mapping only)."""
    K = code.n_outputs
    out = {}
    for name, m in models.items():
        if isinstance(m, RPTRegressor):
            out[name] = m.predict_one
        else:
            out[name] = (lambda mm: lambda x: code.decode_one(mm.output_one(x)[:K]))(m)
    return out


def response_times(
    models: dict[str, Any], code: GaussianCode, queries: np.ndarray, reps: int = 2000
) -> dict[str, float]:
    """Median per-query response time (ms) of every model on the same queries, interleaved
    in blocks so that a busy machine slows them alike."""
    fns = _mappers(models, code)
    for f in fns.values():  # warm caches and lazy state
        for x in queries[:5]:
            f(x)
    blocks = 5
    per = {k: [] for k in fns}
    for _ in range(blocks):
        for k, f in fns.items():
            per[k].append(median_ms(f, queries, max(1, reps // blocks)))
    return {k: round(float(np.median(v)), 4) for k, v in per.items()}


def set2_study(
    X: np.ndarray, T: np.ndarray, nets: Networks, restarts: int, epochs: int, seed: int
) -> Perceptron:
    """Section 2.7.1: ``restarts`` random initialisations of the 4-hidden-unit network trained
    for ``epochs`` epochs each, all at once; the best restart is kept."""
    return nets.random_mlps(seed, restarts, epochs).fit(X, T)


def shoslif_tree(X, y, labels, seed) -> RPTRegressor:
    """SHOSLIF-N over the same samples: chapter 2's MDF tree (one leaf per sample), the
    single path (k = 1) as the thesis compared it."""
    return RPTRegressor(feature="mdf", q=len(X), k=1, random_state=seed).fit(X, y, labels=labels)


def bench_baselines(
    seed: int = 0,
    quick: bool = False,
    restarts: int | None = None,
    epochs: int | None = None,
) -> dict[str, Any]:
    """The thesis's Set 2 study, batched: its restarts x epochs (quick: the ANN config's quick
    budget), and the per-query response time of each trained baseline and of SHOSLIF-N
    (Table 4.2); the networks and the sets are the ANN comparison's."""
    from ..chapters.ann import ann_settings
    from ..chapters.chapter2 import chapter2_data, chapter2_sets

    st = ann_settings(quick)
    nets = st.networks
    d = chapter2_data(seed, chapter2_sets(quick))
    R = int(restarts if restarts is not None else st.restarts)
    E = int(epochs if epochs is not None else st.epochs)
    code = nets.code()
    y = d.learn.heading_correction_deg.astype(np.float64)
    T = code.encode(y)
    t0 = time.perf_counter()
    net = set2_study(d.X_learn, T, nets, R, E, seed)
    seconds = time.perf_counter() - t0
    sse = net.sse_
    pred = {
        "train": code.decode(net.predict(d.X_learn)),
        "test": code.decode(net.predict(d.X_test)),
    }
    rbf = nets.rbf(seed).fit(d.X_learn, T)
    elvis = nets.elvis().fit(d.X_learn, T)
    shoslif = shoslif_tree(d.X_learn, y, d.learn_class, seed)
    models = {"mlp": net, "rbf": rbf, "elvis": elvis, "shoslif": shoslif}
    resp = response_times(models, code, d.X_test.astype(np.float32), reps=st.response_reps)
    th = THESIS["set2_study"]
    return {
        "restarts": R,
        "epochs": E,
        "n": int(len(d.X_learn)),
        "d": int(d.X_learn.shape[1]),
        "hidden": nets.hidden,
        "outputs": nets.outputs,
        "seconds": round(seconds, 2),
        "train_seconds": round(float(net.train_seconds_), 2),
        "epochs_per_second": round(R * E / seconds, 1),
        "sse_min": round(float(sse.min()), 4),
        "sse_median": round(float(np.median(sse)), 4),
        "sse_max": round(float(sse.max()), 4),
        "sse_quartiles": [round(float(q), 4) for q in np.percentile(sse, [25, 50, 75])],
        "best_restart": int(net.best_restart_),
        "best_heading_err_deg": {
            k: round(
                float(np.mean(np.abs(v - (y if k == "train" else d.test.heading_correction_deg)))),
                3,
            )
            for k, v in pred.items()
        },
        "response_ms": resp,
        "thesis_response_ms": THESIS["table_4_2_ms"],
        "rbf_centres": int(len(rbf.centres_)),
        "elvis_components": nets.elvis_components,
        "thesis": {
            "cpu_days": th["cpu_days"],
            "seconds": th["cpu_days"] * 86400,
            "machine": th["machine"],
            "response_machine": THESIS["table_4_2_machine"],
        },
        "quick": bool(quick),
        "seed": seed,
    }

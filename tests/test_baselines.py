"""Baselines (thesis sections 2.4.6, 2.7, 4.6): coding, trainbpx, PCR, OLS, RBF, ELVIS, agents,
each against an independent reference (a formula, numpy.linalg.lstsq, scipy, a plain loop)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from shoslif_sim.base import NotFittedError
from shoslif_sim.baselines import ALVINNAgent, ELVISAgent, ROBINAgent
from shoslif_sim.baselines.coding import GaussianCode
from shoslif_sim.baselines.elvis import ELVIS
from shoslif_sim.baselines.mlp import MLPStateClassifier, Perceptron, pcr_layers, random_layers
from shoslif_sim.baselines.rbf import (
    RBFNetwork,
    RBFStateClassifier,
    normalised_responses,
    ols_select,
    sq_distances,
)
from shoslif_sim.baselines.train import trainbpx
from shoslif_sim.io import ModelFormatError
from shoslif_sim.registry import agent_spec


@pytest.fixture(scope="module")
def ch2(tmp_path_factory):
    """Chapter 2's quick sets from the simulator (collected once for this module)."""
    from shoslif_sim.experiments.chapters.chapter2 import chapter2_data, chapter2_sets

    return None, chapter2_data(0, chapter2_sets(quick=True))


# ------------------------------------------------------------------ output coding
def test_gaussian_code_targets_follow_alvinn_formula():
    code = GaussianCode(21, 2.0, 10.0)
    assert np.allclose(code.centres_deg, (np.arange(1, 22) - 11) * 2.0)  # (i - 11) * 2 deg
    t = code.encode([3.0])[0]
    d = (3.0 - code.centres_deg) / 2.0
    assert np.allclose(t, np.exp(-(d**2) / 10.0))
    assert np.allclose(code.encode([35.0]), code.encode([20.0]))  # clipped to the range
    with pytest.raises(ValueError):
        code.encode([np.nan])


@pytest.mark.parametrize("n_outputs", [21, 31])
def test_gaussian_code_round_trip_within_half_a_degree(n_outputs):
    code = GaussianCode(n_outputs)
    lo, hi = code.range_deg
    h = np.linspace(lo, hi, 1601)
    err = np.abs(code.decode(code.encode(h)) - h)
    assert err.max() < 0.5
    assert err.max() < 0.05  # in fact much better than required
    # amplitude does not move the peak; the single-vector path agrees with the batch path
    assert np.allclose(code.decode(0.3 * code.encode(h)), code.decode(code.encode(h)))
    one = np.array([code.decode_one(t) for t in code.encode(h[::40])])
    assert np.allclose(one, code.decode(code.encode(h[::40])))


def test_gaussian_decode_matches_scipy_curve_fit_on_noisy_outputs():
    from scipy.optimize import curve_fit

    code = GaussianCode(21)
    rng = np.random.default_rng(3)
    x = code.units
    for h in rng.uniform(-16, 16, 12):
        o = 0.8 * code.encode([h])[0] + 0.05 * rng.standard_normal(21)
        (a, mu), _ = curve_fit(
            lambda u, a, mu: a * np.exp(-((u - mu) ** 2) / 10.0), x, o, p0=[1.0, x[np.argmax(o)]]
        )
        assert abs(code.decode(o) - mu * 2.0) < 0.05


# ------------------------------------------------------------------ trainbpx
def _reference_trainbpx(
    X, T, W1, b1, W2, b2, epochs, lr=0.01, mc=0.9, lr_inc=1.05, lr_dec=0.7, er=1.04
):
    """MATLAB's trainbpx written out plainly for one network (full input space, float64)."""

    def fwd(W1, b1, W2, b2):
        A1 = np.tanh(X @ W1 + b1)
        E = T - (A1 @ W2 + b2)
        return A1, E, float((E * E).sum())

    A1, E, sse = fwd(W1, b1, W2, b2)
    D2 = E
    D1 = (D2 @ W2.T) * (1 - A1**2)
    dW1, db1, dW2, db2 = (np.zeros_like(a) for a in (W1, b1, W2, b2))
    MC = mc
    record, lrs = [sse], []
    for _ in range(epochs):
        dW1 = MC * dW1 + (1 - MC) * lr * X.T @ D1
        db1 = MC * db1 + (1 - MC) * lr * D1.sum(0)
        dW2 = MC * dW2 + (1 - MC) * lr * A1.T @ D2
        db2 = MC * db2 + (1 - MC) * lr * D2.sum(0)
        nW1, nb1, nW2, nb2 = W1 + dW1, b1 + db1, W2 + dW2, b2 + db2
        nA1, nE, nsse = fwd(nW1, nb1, nW2, nb2)
        if nsse > sse * er:
            lr *= lr_dec
            MC = 0.0
        else:
            if nsse < sse:
                lr *= lr_inc
            MC = mc
            W1, b1, W2, b2, A1, E, sse = nW1, nb1, nW2, nb2, nA1, nE, nsse
            D2 = E
            D1 = (D2 @ W2.T) * (1 - A1**2)
        record.append(sse)
        lrs.append(lr)
    return W1, W2, np.array(record), lr


@pytest.fixture(scope="module")
def small_problem():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((40, 60))  # n < d: training runs in the input span
    code = GaussianCode(9)
    T = code.encode(rng.uniform(-8, 8, 40))
    return X, T


def test_trainbpx_matches_a_plain_reference(small_problem):
    X, T = small_problem
    layers = random_layers([60, 3, 9], 5, [0], init_scale=2.0)
    res = trainbpx(X, T, layers, 120, dtype="float64", n_threads=1)
    W1, W2, record, lr = _reference_trainbpx(
        X, T, layers[0][0][0], layers[0][1][0], layers[1][0][0], layers[1][1][0], 120
    )
    assert np.allclose(res.history[:, 0], record, rtol=1e-9)
    assert np.isclose(res.lr[0], lr) and record[-1] < record[0]
    assert np.allclose(res.layers[0][0][0], W1, atol=1e-9)  # back in the full input space
    assert np.allclose(res.layers[1][0][0], W2, atol=1e-9)
    # rejected steps happened (lr went down at least once), so the rule was exercised
    assert np.any(np.diff(record) == 0)


def test_batched_restarts_equal_each_restart_alone(small_problem):
    X, T = small_problem
    sizes = [60, 4, 9]
    batch = trainbpx(X, T, random_layers(sizes, 11, range(4)), 150, dtype="float64")
    for j in range(4):
        alone = trainbpx(X, T, random_layers(sizes, 11, [j]), 150, dtype="float64")
        assert np.allclose(batch.history[:, j], alone.history[:, 0], rtol=1e-9)
        for (Wb, bb), (Wa, ba) in zip(batch.layers, alone.layers):
            assert np.allclose(Wb[j], Wa[0], atol=1e-9) and np.allclose(bb[j], ba[0], atol=1e-9)
    full = trainbpx(
        X, T, random_layers(sizes, 11, range(4)), 150, dtype="float64", reduce_input=False
    )
    assert batch.rank == 40 and full.rank == 60
    assert np.allclose(batch.history, full.history, rtol=1e-8)
    # the SSE and output gradient from A'T, A'A, A'1 equal the explicit errors' (the general
    # path, which deeper networks take)
    explicit = trainbpx(
        X, T, random_layers(sizes, 11, range(4)), 150, dtype="float64", expand_sse=False
    )
    assert np.allclose(batch.history, explicit.history, rtol=1e-9)
    deep = trainbpx(X, T, random_layers([60, 5, 3, 9], 2, range(2)), 60, dtype="float64")
    assert deep.history[-1].max() < deep.history[0].min() or np.all(
        deep.history[-1] < deep.history[0]
    )
    # float32 (the default) follows the same trajectory closely
    f32 = trainbpx(X, T, random_layers(sizes, 11, range(4)), 150)
    assert np.allclose(f32.sse, batch.sse, rtol=1e-3)


def test_pcr_initialisation_equals_independent_pcs_and_regression(small_problem):
    X, T = small_problem
    layers = pcr_layers(X, T, [60, 3, 9], pcr_gain=1.0)
    W1, b1 = layers[0][0][0], layers[0][1][0]
    mu = X.mean(0)
    U, s, Vt = np.linalg.svd(X - mu, full_matrices=False)
    lam = s[:3] ** 2 / len(X)
    for j in range(3):
        ref = Vt[j] / np.sqrt(lam[j])
        sign = np.sign(ref @ W1[:, j])
        assert np.allclose(W1[:, j], sign * ref, atol=1e-8)
    assert np.allclose(b1, -mu @ W1)
    H = np.tanh(X @ W1 + b1)
    coef = np.linalg.lstsq(np.hstack([H, np.ones((len(H), 1))]), T, rcond=None)[0]
    assert np.allclose(layers[1][0][0], coef[:-1]) and np.allclose(layers[1][1][0], coef[-1])
    # the hidden inputs are the standardised principal component scores
    assert np.allclose((X @ W1 + b1).std(0), 1.0)


def test_perceptron_validation_and_pcr_beats_random(small_problem):
    X, T = small_problem
    with pytest.raises(NotFittedError):
        Perceptron().predict(X)
    with pytest.raises(ValueError, match="init"):
        Perceptron(init="bogus").fit(X, T)
    with pytest.raises(ValueError, match="NaN"):
        Perceptron(epochs=1).fit(np.where(X > 2.5, np.nan, X), T)
    with pytest.raises(ValueError, match="(?i)invalid parameter"):
        Perceptron().set_params(hiden=3)
    pcr = Perceptron((3,), "pcr", epochs=200).fit(X, T)
    rnd = Perceptron((3,), "random", n_restarts=3, epochs=200).fit(X, T)
    assert pcr.history_[0, 0] > pcr.sse_[0] and rnd.sse_.shape == (3,)
    assert np.isclose(rnd.sse_[rnd.best_restart_], rnd.sse_.min())
    assert np.allclose(pcr.predict(X[:3]), [pcr.output_one(x) for x in X[:3]], atol=1e-5)


# ------------------------------------------------------------------ OLS and RBF
def _lstsq_residual(P, D, cols):
    if not cols:
        return float((D * D).sum())
    A = P[:, cols]
    r = D - A @ np.linalg.lstsq(A, D, rcond=None)[0]
    return float((r * r).sum())


def test_ols_matches_least_squares_at_each_step():
    rng = np.random.default_rng(1)
    P = rng.standard_normal((30, 12))
    D = P[:, [2, 7]] @ rng.standard_normal((2, 2)) + 0.3 * rng.standard_normal((30, 2))
    sel = ols_select(P, D, rho=-np.inf, max_terms=8)
    total = float((D * D).sum())
    chosen: list[int] = []
    for k, j in enumerate(sel["selected"]):
        rest = [i for i in range(12) if i not in chosen]
        greedy = min(rest, key=lambda i: _lstsq_residual(P, D, chosen + [i]))
        assert j == greedy  # the largest error reduction
        chosen.append(int(j))
        assert np.isclose(
            (1 - sel["err"][: k + 1].sum()) * total, _lstsq_residual(P, D, chosen), rtol=1e-9
        )
    ref = np.linalg.lstsq(P[:, chosen], D, rcond=None)[0]
    assert np.allclose(sel["theta"], ref, atol=1e-9)
    # the stopping rule: the first k with 1 - sum(err) < rho
    stop = ols_select(P, D, rho=0.3)
    k = len(stop["selected"])
    assert 1 - stop["err"].sum() < 0.3 <= 1 - stop["err"][: k - 1].sum()


def test_normalised_rbf_with_every_sample_as_centre_interpolates():
    rng = np.random.default_rng(2)
    X = rng.standard_normal((40, 5))
    Y = rng.standard_normal((40, 3))
    sigma = 0.6
    Phi = normalised_responses(X, X, sigma)
    ref = np.exp(-((X[:, None] - X[None]) ** 2).sum(-1) / (2 * sigma**2))
    assert np.allclose(Phi, ref / ref.sum(1, keepdims=True))
    assert (1 - np.diag(Phi)).mean() > 0.2  # a real interpolation problem
    net = RBFNetwork("all", sigma=sigma).fit(X, Y)
    assert len(net.centres_) == 40
    assert np.abs(net.predict(X) - Y).max() < 1e-6
    assert np.allclose([net.output_one(x) for x in X[:5]], net.predict(X[:5]), atol=1e-4)
    assert not np.allclose(net.predict(X + 0.3), Y, atol=0.1)  # and does not just copy


def test_rbf_centre_choices_and_partial_fit():
    rng = np.random.default_rng(4)
    X = rng.standard_normal((80, 6))
    labels = np.repeat(np.arange(4), 20)
    X[:, 0] += 3 * labels
    Y = np.eye(4)[labels]
    forced = RBFNetwork("forced", 8, width_scale=1.0).fit(X, Y, labels=labels)
    assert len(forced.centres_) == 8
    assert np.array_equal(np.bincount(labels[forced.centre_index_], minlength=4), [2, 2, 2, 2])
    km = RBFNetwork("kmeans", 6).fit(X, Y)
    assert km.centres_.shape == (6, 6) and km.centre_index_.size == 0
    ols = RBFNetwork("ols", 10, rho=1e-9).fit(X, Y)
    assert len(ols.centres_) == 10 and np.all(np.diff(ols.err_) <= 1e-12)
    with pytest.raises(ValueError, match="centres"):
        RBFNetwork("random").fit(X, Y)
    # recursive least squares: the weights are the least-squares fit over every sample seen
    part = RBFNetwork("kmeans", 6).fit(X[:50], Y[:50]).partial_fit(X[50:], Y[50:])
    Phi = normalised_responses(X, part.centres_, part.sigma_)
    assert np.allclose(part.weights_, np.linalg.lstsq(Phi, Y, rcond=None)[0], atol=1e-8)


def test_sq_distances():
    rng = np.random.default_rng(0)
    A, B = rng.standard_normal((5, 3)), rng.standard_normal((4, 3))
    assert np.allclose(sq_distances(A, B), ((A[:, None] - B[None]) ** 2).sum(-1))


# ------------------------------------------------------------------ ELVIS
def test_elvis_reconstructs_outputs_from_image_coordinates():
    rng = np.random.default_rng(5)
    X = rng.standard_normal((60, 30))
    code = GaussianCode(9)
    h = X[:, :3] @ np.array([2.0, -1.0, 0.5])
    Y = code.encode(h)
    for projection in ("lstsq", "dot"):
        m = ELVIS(12, "balanced", projection).fit(X, Y)
        assert np.allclose(m.predict(X), m.reconstruct(X), atol=1e-5)
    m = ELVIS(12).fit(X, Y)
    # the definition from scratch: eigenvectors of the joint vectors, coordinates by lstsq
    w = m.weight_
    V = np.hstack([X, w * Y])
    mu = V.mean(0)
    _, _, Vt = np.linalg.svd(V - mu, full_matrices=False)
    E = Vt[:12].T
    c = np.linalg.lstsq(E[:30], (X - mu[:30]).T, rcond=None)[0].T
    assert np.allclose(m.predict(X), mu[30:] / w + c @ E[30:].T / w, atol=1e-5)
    assert np.mean(np.abs(code.decode(m.predict(X)) - np.clip(h, -8, 8))) < 1.5
    # merging new samples into a full-rank eigenspace equals fitting on all of them
    full = ELVIS(70).fit(X, Y)
    merged = ELVIS(70).fit(X[:25], Y[:25]).partial_fit(X[25:], Y[25:])
    assert merged.weight_ == pytest.approx(ELVIS(70).fit(X[:25], Y[:25]).weight_)
    refit = ELVIS(70, output_weight=merged.weight_).fit(X, Y)
    assert np.allclose(merged.predict(X), refit.predict(X), atol=1e-6)
    assert full.n_seen_ == merged.n_seen_ == 60


# ------------------------------------------------------------------ state classifiers
def test_state_classifiers_use_image_and_previous_state():
    rng = np.random.default_rng(6)
    n = 120
    prev = rng.integers(0, 6, n)
    X = rng.standard_normal((n, 20))
    state = np.where(X[:, 0] > 0, prev, (prev + 1) % 6)  # needs both inputs
    rbf = RBFStateClassifier("all", n_centres=n, state_weight=3.0).fit(X, prev, state)
    assert rbf.score(X, prev, state) == 1.0
    mlp = MLPStateClassifier(hidden=(12, 8), n_restarts=3, epochs=400, state_weight=3.0).fit(
        X, prev, state
    )
    assert mlp.score(X, prev, state) > 0.6 > 1 / 6
    assert mlp.predict(X[:4], prev[:4]).shape == (4,)


# ------------------------------------------------------------------ agents
FAST = {"alvinn": {"epochs": 60}, "robin": {"n_centres": 30}, "elvis": {"n_components": 20}}


@pytest.mark.parametrize("name", ["alvinn", "robin", "elvis"])
def test_agent_fit_act_save_load_round_trip(name, ch2, tmp_path):
    _, d = ch2
    agent = agent_spec(name).make(**FAST[name])
    with pytest.raises(NotFittedError):
        agent.act(d.test.image[0])
    with pytest.raises(ValueError, match="no_such_thing"):
        agent.set_params(no_such_thing=1)
    agent.fit(d.learn)
    cmds = [agent.act(img) for img in d.test.image[:20]]
    assert all(np.isfinite(c.heading_correction_deg) for c in cmds)
    assert {c.speed_mps for c in cmds} <= set(
        np.round(d.learn.speed_mps.astype(float), 2).tolist()
    )
    err = np.abs(agent.predict_heading(d.test.image) - d.test.heading_correction_deg)
    assert err.mean() < 4.0  # it learned something
    path = tmp_path / f"{name}.model"
    agent.save(path)
    loaded = agent_spec(name).load(path)
    assert loaded.get_params() == {
        k: (list(v) if isinstance(v, tuple) else v) for k, v in agent.get_params().items()
    }
    assert [loaded.act(img) for img in d.test.image[:20]] == cmds
    bad = tmp_path / "bad.model"
    bad.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])
    with pytest.raises(ModelFormatError):
        agent_spec(name).load(bad)
    other = {"alvinn": ROBINAgent, "robin": ELVISAgent, "elvis": ALVINNAgent}[name]
    with pytest.raises(ModelFormatError, match="expected"):
        other.load(path)
    nan = d.test.image[0].astype(np.float32)
    nan[3, 4] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        agent.act(nan)
    with pytest.raises(ValueError, match="shape"):
        agent.act(d.test.image[0][:, :40])
    with pytest.raises(ValueError, match="empty"):
        agent_spec(name).make().fit(d.learn[np.zeros(0, np.int64)])
    agent.partial_fit(d.test[:10])  # learns on line, still acts
    assert np.isfinite(agent.act(d.test.image[0]).heading_correction_deg)


def test_agents_are_deterministic_with_a_seed(ch2):
    _, d = ch2
    imgs = d.test.image[:15]
    a1 = ALVINNAgent(init="random", n_restarts=3, epochs=40, random_state=3).fit(d.learn)
    a2 = ALVINNAgent(init="random", n_restarts=3, epochs=40, random_state=3).fit(d.learn)
    a3 = ALVINNAgent(init="random", n_restarts=3, epochs=40, random_state=4).fit(d.learn)
    assert [a1.act(i) for i in imgs] == [a2.act(i) for i in imgs]
    assert [a1.act(i) for i in imgs] != [a3.act(i) for i in imgs]
    r1 = ROBINAgent(centres="forced", n_centres=20, random_state=1).fit(d.learn)
    r2 = ROBINAgent(centres="forced", n_centres=20, random_state=1).fit(d.learn)
    assert np.array_equal(r1.model_.centre_index_, r2.model_.centre_index_)
    assert [r1.act(i) for i in imgs] == [r2.act(i) for i in imgs]


# ------------------------------------------------------------------ experiments
def test_bench_baselines_smoke(ch2):
    from shoslif_sim.experiments.benchmarks.baselines import bench_baselines

    _, d = ch2
    r = bench_baselines(seed=0, quick=True)
    for k in ("restarts", "epochs", "n", "seconds", "sse_min", "sse_median", "sse_max"):
        assert k in r
    assert r["n"] == len(d.learn) and r["sse_min"] <= r["sse_median"] <= r["sse_max"]
    assert set(r["response_ms"]) == {"mlp", "rbf", "elvis", "shoslif"}
    assert all(v > 0 for v in r["response_ms"].values())
    json.dumps(r)


def test_a_baseline_drives_through_the_shared_driver(ch2, tmp_path):
    from shoslif_sim.experiments.drive import drive

    _, d = ch2
    agent = ELVISAgent(n_components=20).fit(d.learn)
    r = drive(agent, "eb2_corner", 1, seed=0, trajectory_png=tmp_path / "t.png")
    assert r["laps"] == 1 and r["laps_completed"] + len(r["failures"]) == 1
    assert 0 < r["route_completion"] <= 1 and r["steps"] > 10
    assert (tmp_path / "t.png").stat().st_size > 1000

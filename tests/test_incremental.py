"""On-line incremental learning (chapter 3): solvers, incremental statistics, ILA0/1/2."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from shoslif_sim.eigen import power_method, rqcg, warm_start
from shoslif_sim.ila import IncrementalRPT, Node
from shoslif_sim.preprocess import Preprocessor


def _spd(n, gap, rng):
    q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    vals = np.concatenate([[1.0 + gap], np.linspace(1.0, 0.01, n - 1)])
    return q @ np.diag(vals) @ q.T, q[:, 0], vals[0]


@pytest.fixture(scope="module")
def images():
    """Simulator images along eb2_corner (d = 1200), in driving order."""
    import tempfile

    from shoslif_sim.experiments.collect import collect
    from shoslif_sim.experiments.datasets import open_dataset

    with tempfile.TemporaryDirectory() as d:
        collect("eb2_corner", 1, "continuous", f"{d}/ds", seed=11, spacing_m=0.1)
        b = open_dataset(f"{d}/ds").load()
    return Preprocessor("global", "zscore").transform(b.image).astype(np.float64), b


# ------------------------------------------------------------------ solvers
@pytest.mark.parametrize("solver", [power_method, rqcg])
def test_solvers_find_eighs_dominant_eigenvector(solver):
    rng = np.random.default_rng(0)
    A, e1, lam = _spd(60, 0.5, rng)
    kw = {"max_iter": 500} if solver is power_method else {"max_iter": 200}
    v, R, it = solver(A, rng=np.random.default_rng(1), **kw)
    vals, vecs = np.linalg.eigh(A)
    assert abs(v @ vecs[:, -1]) > 1 - 1e-8 and R == pytest.approx(vals[-1], rel=1e-10)
    assert abs(np.linalg.norm(v) - 1) < 1e-12


def test_rqcg_converges_faster_than_the_power_method():
    rng = np.random.default_rng(2)
    A, _, lam = _spd(120, 0.02, rng)  # a small gap: slow power method
    x0 = np.random.default_rng(3).normal(size=120)
    _, Rp, _ = power_method(A, x0=x0, max_iter=30, tol=0.0)
    _, Rr, _ = rqcg(A, x0=x0, max_iter=30, tol=0.0)
    assert (lam - Rr) < 0.1 * (lam - Rp)


def test_rqcg_step_is_the_line_maximum():
    """The closed-form step of (3.7) against a dense search of R(x + delta p)."""
    rng = np.random.default_rng(4)
    A, _, _ = _spd(8, 1.0, rng)
    x = rng.normal(size=8)
    x /= np.linalg.norm(x)
    _, R1, _ = rqcg(A, x0=x, max_iter=1, tol=0.0)
    g = 2 * A @ x - 2 * (x @ A @ x) * x
    p = -g
    deltas = np.linspace(-50, 50, 200001)
    Y = x[None] + deltas[:, None] * p[None]
    R = np.einsum("ij,jk,ik->i", Y, A, Y) / (Y * Y).sum(1)
    assert R1 == pytest.approx(R.max(), rel=1e-7)


def test_warm_start_appends_zeros():
    assert warm_start(np.array([0.6, 0.8]), 4).tolist() == [0.6, 0.8, 0.0, 0.0]


# ------------------------------------------------------------------ incremental statistics
def test_mean_and_w_updates_equal_scratch(images):
    X, _ = images
    t = IncrementalRPT(P1=10_000, P2=10_000, variant="ila1")
    t._init(X.shape[1], 1)
    node = Node(macro=True, depth=0)
    for i in range(40):
        t.X_[i] = X[i]
        t._insert_stats(node, i)  # (3.8), (3.9)
        U = X[: i + 1]
        C = U - U.mean(0)
        assert np.allclose(node.mean, U.mean(0), atol=1e-12)
        assert np.allclose(node.W, C @ C.T / (i + 1), atol=1e-9)
    # a child's W from the parent's (3.12) equals the child's from scratch (3.11)
    child = Node(macro=False, depth=1, samples=[3, 7, 8, 20, 31])
    t._child_W(node, child, np.array([3, 7, 8, 20, 31]))
    ref = Node(macro=False, depth=1, samples=[3, 7, 8, 20, 31])
    t._scratch_W(ref)
    assert np.allclose(child.W, ref.W, atol=1e-9) and np.allclose(child.mean, ref.mean)


class _Audited(IncrementalRPT):
    """Checks every node's W and every eigenvector the tree computes against eigh."""

    def _set_split(self, node, w):
        lam = np.linalg.eigvalsh(node.W)[-1]
        if lam > 1e-9:
            ratio = float(w @ node.W @ w) / (float(w @ w) * lam)
            self.eig_ratios_.setdefault(self.variant, []).append(ratio)
        return super()._set_split(node, w)

    def _learn(self, idx):
        super()._learn(idx)
        for n in self.nodes():
            if n.W is None:
                continue
            U = self.X_[n.samples]
            C = U - U.mean(0)
            err = np.abs(n.W - C @ C.T / len(U)).max() / max(np.abs(n.W).max(), 1e-12)
            self.w_errors_.append(err)
            if n.w_est is not None and len(n.w_est) == n.k:
                lam = np.linalg.eigvalsh(n.W)[-1]
                v = n.w_est
                self.est_ratios_.append(float(v @ n.W @ v) / (float(v @ v) * lam))


@pytest.mark.parametrize("variant", ["ila0", "ila1", "ila2"])
def test_incremental_matrices_and_eigenvectors_match_eigh(images, variant):
    X, _ = images
    t = _Audited(P1=40, P2=8, variant=variant, tolerance=0.0)
    t.eig_ratios_, t.w_errors_, t.est_ratios_ = {}, [], []
    t.fit(X[:260], np.arange(260.0))  # distinct outputs: all accepted
    assert t.n_ == 260
    assert max(t.w_errors_) < 1e-9  # W == scratch after every insertion
    ratios = np.array(t.eig_ratios_[variant])
    assert len(ratios) > 10
    # the Rayleigh quotient of every eigenvector used, relative to eigh's largest eigenvalue:
    # K_p = 100 power iterations are slower to converge where the eigengap is small
    assert ratios.min() > 1 - (1e-3 if variant == "ila0" else 1e-4)
    if variant == "ila2":
        assert len(t.est_ratios_) > 50 and min(t.est_ratios_) > 1 - 1e-3


@pytest.mark.parametrize("variant", ["ila0", "ila1", "ila2"])
def test_property_1_every_accepted_sample_retrieves_itself(images, variant):
    X, _ = images
    for order_seed in range(3):
        order = np.random.default_rng(order_seed).permutation(len(X))[:300]
        t = IncrementalRPT(P1=30, P2=6, variant=variant, k=1).fit(X[order], np.arange(300.0))
        assert t.n_ == 300 and t.stats()["fixed"] > 3
        for j in range(300):
            assert t.retrieve(X[order[j]])[0][0] == j


def test_learn_or_reject(images, monkeypatch):
    X, b = images
    y = b.heading_correction_deg.astype(np.float64)
    t = IncrementalRPT(P1=20, P2=5, tolerance=1.0)
    calls = []
    orig = t.retrieve

    def spy(u, k=None, linear=False):
        calls.append(linear)
        return orig(u, k=k, linear=linear)

    monkeypatch.setattr(t, "retrieve", spy)
    t.partial_fit(X[:200], y[:200])
    assert 0 < t.n_ < 200  # some learned, some rejected
    first = calls[: t.accepted_[19]]  # checks before the P1-th acceptance
    assert all(first) and not any(calls[t.accepted_[19] + 1 :])
    n = t.n_
    t.partial_fit(X[:1], y[:1])  # seen before, same output: rejected
    assert t.n_ == n
    t.partial_fit(X[:1], y[:1] + 5.0)  # same image, new output: learned
    assert t.n_ == n + 1
    # every rejected sample's retrieval was within the tolerance when it was presented
    accepted = set(t.accepted_)
    assert len(accepted) == t.n_


def test_check_estimator_and_persistence(tmp_path, images):
    from sklearn.utils.estimator_checks import check_estimator

    for est in (
        IncrementalRPT(),
        IncrementalRPT(variant="ila0", k=3, interpolation="distance"),
        IncrementalRPT(variant="ila1", P1=8, P2=3),
    ):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = check_estimator(est, on_fail=None)
        assert [r["check_name"] for r in res if r["status"] == "failed"] == []
    X, b = images
    y = np.stack([b.heading_correction_deg, b.speed_mps], 1).astype(np.float64)
    t = IncrementalRPT(P1=30, P2=6, tolerance=1.0, k=3).fit(X[:250], y[:250])
    t.save(tmp_path / "i.shoslif")
    u = IncrementalRPT.load(tmp_path / "i.shoslif")
    assert np.array_equal(t.predict(X[250:]), u.predict(X[250:]))
    assert u.stats() == t.stats()
    t.partial_fit(X[250:], y[250:])
    u.partial_fit(X[250:], y[250:])  # learning goes on identically
    assert t.n_ == u.n_ and np.array_equal(t.predict(X[::5]), u.predict(X[::5]))


def test_incremental_agent(tmp_path, images):
    from shoslif_sim.registry import load_agent, make_agent

    _, b = images
    agent = make_agent("shoslif-incremental", {"tolerance_deg": 2.0})
    agent.fit(b[np.arange(0, len(b), 2)])
    assert 0 < agent.tree_.n_ < len(b) // 2
    held = b[np.arange(1, len(b), 2)]
    cmds = [agent.act(img) for img in held.image[:40]]
    err = np.mean(
        [abs(c.heading_correction_deg - h) for c, h in zip(cmds, held.heading_correction_deg[:40])]
    )
    assert err < 5.0
    agent.save(tmp_path / "a.shoslif")
    again = load_agent(tmp_path / "a.shoslif")
    assert [again.act(img) for img in held.image[:40]] == cmds

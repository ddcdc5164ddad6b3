"""ROBIN-style radial basis function networks (thesis sections 2.7.2, 4.6.2 and 4.6.3).

Receptive field j responds ``exp(-|x - c_j|^2 / (2 sigma^2))``; as in ROBIN the responses are
normalised to unit sum over the fields (computed as a softmax of ``-|x - c_j|^2 / (2 sigma^2)``,
so that far-away inputs cannot underflow every field to zero), and the outputs are a linear
combination of the normalised responses with weights fitted by least squares.

Centres (``centres``):

* ``forced``: ROBIN's "forced clustering", a chosen subset of typical views: ``n_centres``
  training samples allotted to the classes (a heading class or a state, given to ``fit`` as
  ``labels``) in proportion to their sizes, at least one each; within a class, the sample
  nearest to each of the class's k-means cluster means (a stratified choice of typical views);
* ``kmeans``: the means of k-means clusters of the inputs (what Rosenblum and Davis tried
  first);
* ``ols``: orthogonal least squares (Chen, Cowan and Grant 1991): every training sample is a
  candidate centre; the candidate whose regressor (its Gaussian responses over the training
  set), made orthogonal to those already chosen, has the largest error reduction ratio is
  chosen next, until ``1 - sum(err) < rho`` or ``n_centres`` are chosen.  Selection uses the
  plain Gaussian regressors of the paper; the network then normalises over the chosen fields
  and keeps the width the selection used;
* ``all``: every training sample is a centre (the network then interpolates its training set,
  acting "like a nearest neighbor estimator", section 2.7.3).

Width: ``sigma = width_scale * (mean distance from a centre to its nearest other centre)``
(one centre: the RMS distance of the samples to it; for ``ols``, the candidates: all
training samples), unless ``sigma`` is given.
"""

from __future__ import annotations

from numbers import Integral, Real

import numpy as np
from sklearn.utils._param_validation import Interval, StrOptions

from shoslif_sim.base import Estimator, check_X, check_y
from shoslif_sim.features import kmeans
from shoslif_sim.io import state_array

from .mlp import StateClassifier

CENTRES = ("forced", "kmeans", "ols", "all")


def sq_distances(X: np.ndarray, C: np.ndarray) -> np.ndarray:
    """|x_i - c_j|^2 for rows of X (n, d) and C (m, d), in float64, never negative."""
    X = np.asarray(X, dtype=np.float64)
    C = np.asarray(C, dtype=np.float64)
    d2 = (X * X).sum(1)[:, None] - 2.0 * X @ C.T + (C * C).sum(1)[None, :]
    return np.maximum(d2, 0.0)


def normalised_responses(X, C, sigma: float) -> np.ndarray:
    """ROBIN's receptive-field responses normalised to unit sum, (n, m)."""
    a = -sq_distances(X, C) / (2.0 * float(sigma) ** 2)
    a -= a.max(axis=1, keepdims=True)
    e = np.exp(a)
    return e / e.sum(axis=1, keepdims=True)


def gaussian_responses(X, C, sigma: float) -> np.ndarray:
    return np.exp(-sq_distances(X, C) / (2.0 * float(sigma) ** 2))


def default_sigma(C: np.ndarray, X: np.ndarray | None = None, width_scale: float = 1.0) -> float:
    """``width_scale`` times the mean nearest-other-centre distance."""
    C = np.asarray(C, dtype=np.float64)
    if len(C) >= 2:
        d2 = sq_distances(C, C)
        np.fill_diagonal(d2, np.inf)
        base = float(np.sqrt(d2.min(axis=1)).mean())
    elif X is not None:
        base = float(np.sqrt(sq_distances(X, C).mean()))
    else:
        base = 1.0
    return max(base, 1e-12) * float(width_scale)


def ols_select(
    P: np.ndarray, D: np.ndarray, rho: float = 0.01, max_terms: int | None = None
) -> dict[str, np.ndarray]:
    """Forward selection of regressors (columns of P, n x M) for targets D (n x K) by
    orthogonal least squares (Chen, Cowan and Grant 1991).

    Step k orthogonalises every remaining candidate against the chosen ones (modified
    Gram-Schmidt), computes its error reduction ratio
    ``err_i = sum_o (w_i' d_o)^2 / (w_i' w_i) / trace(D' D)`` and chooses the largest; it stops
    when ``1 - sum(err) < rho`` or after ``max_terms``.  Returns ``selected`` (indices in order),
    ``err`` (the ratio of each choice) and ``theta`` (the least-squares weights of the chosen
    regressors, |selected| x K, from the triangular system A theta = g).
    """
    P = np.asarray(P, dtype=np.float64)
    D = np.asarray(D, dtype=np.float64)
    if D.ndim == 1:
        D = D[:, None]
    n, M = P.shape
    if len(D) != n:
        raise ValueError(f"P has {n} rows, D has {len(D)}")
    limit = min(M, n) if max_terms is None else min(int(max_terms), M, n)
    if limit < 1:
        raise ValueError("max_terms must be at least 1")
    total = float((D * D).sum())
    if total <= 0:
        raise ValueError("the targets are all zero: nothing to explain")
    Wc = P.copy()  # candidates, orthogonalised against the chosen ones
    chosen: list[int] = []
    errs: list[float] = []
    Wsel: list[np.ndarray] = []
    alive = np.ones(M, bool)
    col_norm0 = (P * P).sum(0)
    for _ in range(limit):
        ww = (Wc * Wc).sum(0)
        wd = Wc.T @ D  # (M, K)
        ok = alive & (ww > 1e-10 * np.maximum(col_norm0, 1e-300))
        if not ok.any():
            break
        err = np.where(ok, (wd * wd).sum(1) / np.where(ok, ww, 1.0) / total, -np.inf)
        j = int(np.argmax(err))
        chosen.append(j)
        errs.append(float(err[j]))
        w = Wc[:, j].copy()
        Wsel.append(w)
        alive[j] = False
        Wc -= np.outer(w, (w @ Wc) / (w @ w))  # orthogonalise the rest to w
        if 1.0 - sum(errs) < rho:
            break
    # theta from the upper-triangular A (P_sel = W_sel A) and g = (W'D) / (W'W)
    Ws = np.stack(Wsel, axis=1)
    Ps = P[:, chosen]
    wsq = (Ws * Ws).sum(0)
    A = (Ws.T @ Ps) / wsq[:, None]
    g = (Ws.T @ D) / wsq[:, None]
    theta = np.linalg.solve(np.triu(A), g)
    return {"selected": np.array(chosen, np.int64), "err": np.array(errs), "theta": theta}


def forced_centres(X: np.ndarray, labels: np.ndarray, n_centres: int, seed: int = 0) -> np.ndarray:
    """Indices of a stratified choice of typical views (ROBIN's forced clustering)."""
    labels = np.asarray(labels)
    classes, counts = np.unique(labels, return_counts=True)
    n_centres = int(min(max(n_centres, len(classes)), len(X)))
    # largest-remainder allotment in proportion to the class sizes, at least one per class
    share = counts / counts.sum() * (n_centres - len(classes))
    alloc = 1 + np.floor(share).astype(int)
    rest = n_centres - alloc.sum()
    alloc[np.argsort(-(share - np.floor(share)), kind="stable")[:rest]] += 1
    alloc = np.minimum(alloc, counts)
    picks = []
    for c, k in zip(classes, alloc):
        idx = np.nonzero(labels == c)[0]
        Xc = X[idx].astype(np.float64)
        assign = kmeans(Xc, int(k), seed=seed)
        for a in np.unique(assign):
            members = idx[assign == a]
            mean = X[members].astype(np.float64).mean(0)
            picks.append(members[np.argmin(((X[members] - mean) ** 2).sum(1))])
    return np.array(sorted(set(int(i) for i in picks)), np.int64)


class RBFNetwork(Estimator):
    """A normalised RBF network over feature vectors (ROBIN, sections 2.7.2 and 4.6.2).

    ``fit(X, Y, labels=None)``: ``labels`` (classes for ``forced`` centres) default to the
    argmax of Y.  ``ridge`` adds ``ridge * I`` to the normal equations of the output weights
    (0: plain least squares).
    """

    _parameter_constraints = {
        "centres": [StrOptions(set(CENTRES))],
        "n_centres": [Interval(Integral, 1, None, closed="left")],
        "rho": [Interval(Real, 0, None, closed="left")],
        "width_scale": [Interval(Real, 0, None, closed="neither")],
        "sigma": [Interval(Real, 0, None, closed="neither"), None],
        "ridge": [Interval(Real, 0, None, closed="left")],
        "random_state": [Interval(Integral, 0, None, closed="left")],
    }

    def __init__(
        self,
        centres="ols",
        n_centres=60,
        rho=0.01,
        width_scale=1.0,
        sigma=None,
        ridge=0.0,
        random_state=0,
    ):
        self.centres = centres
        self.n_centres = n_centres
        self.rho = rho
        self.width_scale = width_scale
        self.sigma = sigma
        self.ridge = ridge
        self.random_state = random_state

    def _choose_centres(self, X, Y, labels):
        k = int(self.n_centres)
        if k < 1:
            raise ValueError(f"n_centres must be >= 1; got {self.n_centres}")
        if self.centres == "forced":
            lab = np.argmax(Y, axis=1) if labels is None else np.asarray(labels)
            if len(lab) != len(X):
                raise ValueError(f"labels has {len(lab)} rows, X has {len(X)}")
            idx = forced_centres(X, lab, k, int(self.random_state))
            return X[idx].astype(np.float64), idx, None
        if self.centres == "kmeans":
            assign = kmeans(X, k, seed=int(self.random_state))
            C = np.stack([X[assign == a].astype(np.float64).mean(0) for a in np.unique(assign)])
            return C, None, None
        if self.centres == "ols":
            sig = (
                float(self.sigma)
                if self.sigma is not None
                else default_sigma(X, width_scale=self.width_scale)
            )
            sel = ols_select(gaussian_responses(X, X, sig), Y, float(self.rho), k)
            idx = sel["selected"]
            self._ols_sigma = sig
            return X[idx].astype(np.float64), idx, sel["err"]
        if self.centres == "all":
            return X.copy(), np.arange(len(X)), None
        raise ValueError(f"centres must be one of {CENTRES}; got {self.centres!r}")

    def fit(self, X, Y, labels=None):
        self._validate_params()
        X = check_X(X, estimator=self, dtype=np.float64)
        Y = check_y(Y, len(X))
        Y = Y[:, None] if Y.ndim == 1 else Y
        self._ols_sigma = None
        C, idx, err = self._choose_centres(X, Y, labels)
        self.centres_ = C.astype(np.float32)
        self.centre_index_ = idx if idx is not None else np.zeros(0, np.int64)
        self.err_ = err if err is not None else np.zeros(0)
        if self.sigma is not None:
            self.sigma_ = float(self.sigma)
        elif self._ols_sigma is not None:
            self.sigma_ = float(self._ols_sigma)
        else:
            self.sigma_ = default_sigma(C, X, float(self.width_scale))
        Phi = normalised_responses(X, C, self.sigma_)
        self.gram_ = Phi.T @ Phi
        self.cross_ = Phi.T @ Y
        self.n_seen_ = len(X)
        if float(self.ridge) > 0:
            self._solve()
        else:  # least squares on the responses themselves (better
            self.weights_ = np.linalg.lstsq(Phi, Y, rcond=None)[0]  # conditioned)
        self.n_features_in_ = X.shape[1]
        self.n_outputs_ = Y.shape[1]
        return self

    def _solve(self):
        G = self.gram_ + float(self.ridge) * np.eye(len(self.gram_))
        if float(self.ridge) > 0:
            self.weights_ = np.linalg.solve(G, self.cross_)
        else:
            self.weights_ = np.linalg.lstsq(G, self.cross_, rcond=None)[0]

    def partial_fit(self, X, Y, add_centres: int = 0):
        """More samples for the output weights (recursive least squares through the normal
        equations: the weights are the least-squares fit over every sample seen); the centres
        and width stay (adding centres on line is "hard", Table 4.3).

        ``add_centres`` > 0: that many new centres are chosen among the new samples (by OLS,
        with the network's width) and the output weights are re-fitted on the new samples
        alone: the normalised responses of the earlier samples change with every centre, and
        the network keeps none of them."""
        if not hasattr(self, "weights_"):
            return self.fit(X, Y)
        X = self._checked(X, np.float64)
        Y = check_y(Y, len(X))
        Y = Y[:, None] if Y.ndim == 1 else Y
        if int(add_centres) > 0:
            sel = ols_select(gaussian_responses(X, X, self.sigma_), Y, float(self.rho),
                             int(add_centres))  # fmt: skip
            self.centres_ = np.concatenate([self.centres_, X[sel["selected"]].astype(np.float32)])
            Phi = normalised_responses(X, self.centres_, self.sigma_)
            self.gram_, self.cross_ = Phi.T @ Phi, Phi.T @ Y
            self.n_seen_ = len(X)
            self._solve()
            return self
        Phi = normalised_responses(X, self.centres_, self.sigma_)
        self.gram_ = self.gram_ + Phi.T @ Phi
        self.cross_ = self.cross_ + Phi.T @ Y
        self.n_seen_ += len(X)
        self._solve()
        return self

    def _checked(self, X, dtype=np.float32):
        self._check_fitted("weights_")
        X = check_X(X, estimator=self, dtype=dtype)
        if X.shape[1] != self.n_features_in_:
            raise ValueError(
                f"X has {X.shape[1]} features, but {type(self).__name__} is "
                f"expecting {self.n_features_in_} features as input."
            )
        return X

    def responses(self, X) -> np.ndarray:
        return normalised_responses(self._checked(X), self.centres_, self.sigma_)

    def predict(self, X) -> np.ndarray:
        return self.responses(X) @ self.weights_

    def output_one(self, x: np.ndarray) -> np.ndarray:
        """Outputs for one vector (the lean path: float32 distances, as a robot would)."""
        x = np.asarray(x, dtype=np.float32)
        lean = getattr(self, "_lean", None)
        if lean is None or lean[0] is not self.centres_ or lean[1] is not self.weights_:
            c2 = (self.centres_.astype(np.float64) ** 2).sum(1)
            lean = (
                self.centres_,
                self.weights_,
                c2 / -(2.0 * self.sigma_**2),
                self.centres_ / np.float32(self.sigma_**2),
                np.ascontiguousarray(self.weights_.T),
            )
            self._lean = lean
        _, _, c2s, Cs, WT = lean
        a = c2s + Cs @ x  # -|x - c|^2 / (2 sigma^2) + |x|^2 / (2 sigma^2)
        e = np.exp(a - a.max())
        return (WT @ e) / e.sum()

    # ------------------------------------------------------------------ persistence
    def state_arrays(self) -> dict[str, np.ndarray]:
        self._check_fitted("weights_")
        return {
            "centres": self.centres_,
            "centre_index": self.centre_index_,
            "err": self.err_,
            "weights": self.weights_,
            "gram": self.gram_,
            "cross": self.cross_,
            "sigma": np.array([self.sigma_]),
            "n_seen": np.array([self.n_seen_]),
        }

    @classmethod
    def from_state(cls, params: dict, arrays: dict[str, np.ndarray], meta=None) -> RBFNetwork:
        """The network of a model file, checked: the parameters as ``fit`` checks them; m
        finite centres, an (m, K) finite weight matrix and the normal equations' (m, m) and
        (m, K) sums; a positive finite width (``ValueError`` naming the array otherwise)."""
        est = cls(**params)
        est._validate_params()
        C = state_array(arrays, "centres", (None, None))
        m = len(C)
        if m < 1 or C.shape[1] < 1:
            raise ValueError(f"array centres is {list(C.shape)}; the network needs centres")
        W = state_array(arrays, "weights", (m, None))
        if W.shape[1] < 1:
            raise ValueError("array weights has no outputs")
        K = W.shape[1]
        sigma = state_array(arrays, "sigma", (1,))
        n_seen = state_array(arrays, "n_seen", (1,), kinds="iu")
        s2 = float(sigma[0]) ** 2  # the responses divide by it: a normal positive number
        if not (sigma[0] > 0 and s2 >= np.finfo(np.float64).tiny) or n_seen[0] < 1:
            raise ValueError(f"sigma {sigma[0]} and n_seen {n_seen[0]} must be positive")
        est.centres_ = C.astype(np.float32)
        est.centre_index_ = state_array(arrays, "centre_index", (None,), kinds="iu")
        est.err_ = state_array(arrays, "err", (None,), finite=False)
        est.weights_ = W.astype(np.float64)
        est.gram_ = state_array(arrays, "gram", (m, m)).astype(np.float64)
        est.cross_ = state_array(arrays, "cross", (m, K)).astype(np.float64)
        est.sigma_ = float(sigma[0])
        est.n_seen_ = int(n_seen[0])
        est.n_features_in_ = C.shape[1]
        est.n_outputs_ = K
        return est


class RBFStateClassifier(StateClassifier):
    """State prediction with an RBF network (section 4.6.3): (I_t, s_{t-1}) -> s_t, states
    coded as binary patterns, the highest output wins, centres by OLS."""

    def __init__(
        self,
        centres="ols",
        n_centres=60,
        rho=0.01,
        width_scale=1.0,
        state_weight=1.0,
        random_state=0,
    ):
        self.centres = centres
        self.n_centres = n_centres
        self.rho = rho
        self.width_scale = width_scale
        self.state_weight = state_weight
        self.random_state = random_state

    def _fit_net(self, Z, T, state):
        return RBFNetwork(
            self.centres,
            self.n_centres,
            self.rho,
            self.width_scale,
            random_state=self.random_state,
        ).fit(Z, T, labels=state)

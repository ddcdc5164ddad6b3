"""ALVINN-style perceptrons (thesis sections 2.7.1, 4.6.1 and 4.6.3), trained with trainbpx.

:class:`Perceptron` is a feed-forward network over feature vectors (tanh hidden layers, linear
outputs) trained by batch back-propagation with momentum and an adaptive learning rate
(:func:`~shoslif_sim.baselines.train.trainbpx`), from one of two initialisations:

* ``random``: ``n_restarts`` independent draws, all trained at once; the restart with the
  smallest final SSE is kept (the thesis ran 100 restarts of 10,000 epochs, Fig. 2.21).  Every
  weight is uniform in +-``init_scale / sqrt(fan_in)``; restart j draws from
  ``numpy.random.default_rng([random_state, j])``, so a restart does not depend on how many
  others run beside it.
* ``pcr``: principal component regression (section 4.6.1): the first layer holds the leading
  principal components of the inputs (scaled by ``pcr_gain / sqrt(eigenvalue)``, so that a
  hidden unit's input has standard deviation ``pcr_gain`` over the training set, in the
  tanh's near-linear range, and centred by the bias), hidden layers between are random, and
  the last layer is the linear regression of the targets on the last hidden layer's response.

:class:`MLPStateClassifier` is the three-layer perceptron of section 4.6.3: input the image
vector and the previous state (one-hot), one output per state, the highest output wins.
"""

from __future__ import annotations

from numbers import Integral, Real

import numpy as np
from sklearn.utils._param_validation import Interval, StrOptions

from shoslif_sim.base import Estimator, check_X, check_y
from shoslif_sim.features import mef
from shoslif_sim.io import state_array
from shoslif_sim.vocabulary import N_STATES

from .train import forward_numpy, trainbpx


def restart_rng(random_state: int, restart: int) -> np.random.Generator:
    return np.random.default_rng([int(random_state), int(restart)])


def random_layers(sizes, random_state: int, restarts, init_scale: float = 1.0):
    """Uniform random initial weights for restarts ``restarts`` (a list of restart numbers):
    a list of (W (R, fan_in, fan_out), b (R, fan_out)) per layer."""
    restarts = list(restarts)
    layers = [
        (np.empty((len(restarts), a, b)), np.empty((len(restarts), b)))
        for a, b in zip(sizes[:-1], sizes[1:])
    ]
    for r, j in enumerate(restarts):
        rng = restart_rng(random_state, j)
        for (W, b), fan_in in zip(layers, sizes[:-1]):
            s = init_scale / np.sqrt(fan_in)
            W[r] = rng.uniform(-s, s, W.shape[1:])
            b[r] = rng.uniform(-s, s, b.shape[1:])
    return layers


def pcr_layers(
    X: np.ndarray,
    T: np.ndarray,
    sizes,
    random_state: int = 0,
    pcr_gain: float = 1.0,
    init_scale: float = 1.0,
):
    """Principal component regression initial weights (section 4.6.1), one network."""
    X = np.asarray(X, dtype=np.float64)
    h = sizes[1]
    e = mef(X, h)
    if e.vectors.shape[1] < h:
        raise ValueError(
            f"PCR needs {h} principal components; the inputs give only {e.vectors.shape[1]}"
        )
    lam = np.maximum(e.values[:h], 1e-12 * max(e.values[0], 1e-300))
    W1 = e.vectors[:, :h] * (pcr_gain / np.sqrt(lam))
    b1 = -e.mean @ W1
    layers = [(W1, b1)]
    if len(sizes) > 3:
        mid = random_layers(sizes[1:-1], random_state, [0], init_scale)
        layers += [(W[0], b[0]) for W, b in mid]
    H = forward_numpy(layers, X)
    H = np.tanh(H)
    A = np.hstack([H, np.ones((len(H), 1))])
    coef = np.linalg.lstsq(A, np.asarray(T, dtype=np.float64), rcond=None)[0]
    layers.append((coef[:-1], coef[-1]))
    return [(W[None], b[None]) for W, b in layers]


class Perceptron(Estimator):
    """A feed-forward network over feature vectors, trainbpx-trained (sections 2.7.1, 4.6.1).

    ``hidden``: units per hidden layer (ALVINN: one layer of 4 to 9, 4 by default).
    ``init``: ``random`` (``n_restarts`` at once, the best kept) or ``pcr``.
    ``epochs``, ``lr``, ``lr_inc``, ``lr_dec``, ``momentum``, ``err_ratio``, ``goal_sse``:
    trainbpx's parameters (MATLAB's defaults).  ``dtype``, ``n_threads``: torch arithmetic.
    """

    _parameter_constraints = {
        "hidden": [Interval(Integral, 1, None, closed="left"), "array-like"],
        "init": [StrOptions({"random", "pcr"})],
        "n_restarts": [Interval(Integral, 1, None, closed="left")],
        "epochs": [Interval(Integral, 0, None, closed="left")],
        "lr": [Interval(Real, 0, None, closed="neither")],
        "lr_inc": [Interval(Real, 1, None, closed="left")],
        "lr_dec": [Interval(Real, 0, 1, closed="right")],
        "momentum": [Interval(Real, 0, 1, closed="left")],
        "err_ratio": [Interval(Real, 0, None, closed="neither")],
        "goal_sse": [Interval(Real, 0, None, closed="left")],
        "init_scale": [Interval(Real, 0, None, closed="neither")],
        "pcr_gain": [Interval(Real, 0, None, closed="neither")],
        "dtype": [StrOptions({"float32", "float64"})],
        "n_threads": [Interval(Integral, 1, None, closed="left"), None],
        "record_every": [Interval(Integral, 1, None, closed="left")],
        "random_state": [Interval(Integral, 0, None, closed="left")],
    }

    def __init__(
        self,
        hidden=(4,),
        init="pcr",
        n_restarts=1,
        epochs=2000,
        lr=0.01,
        lr_inc=1.05,
        lr_dec=0.7,
        momentum=0.9,
        err_ratio=1.04,
        goal_sse=0.0,
        init_scale=1.0,
        pcr_gain=1.0,
        dtype="float32",
        n_threads=None,
        record_every=10,
        random_state=0,
    ):
        self.hidden = hidden
        self.init = init
        self.n_restarts = n_restarts
        self.epochs = epochs
        self.lr = lr
        self.lr_inc = lr_inc
        self.lr_dec = lr_dec
        self.momentum = momentum
        self.err_ratio = err_ratio
        self.goal_sse = goal_sse
        self.init_scale = init_scale
        self.pcr_gain = pcr_gain
        self.dtype = dtype
        self.n_threads = n_threads
        self.record_every = record_every
        self.random_state = random_state

    def _hidden(self) -> tuple[int, ...]:
        h = self.hidden.tolist() if isinstance(self.hidden, np.ndarray) else self.hidden
        h = (h,) if isinstance(h, (int, np.integer)) else h
        h = tuple(h) if isinstance(h, (list, tuple)) else ()
        if not h or any(
            not isinstance(u, (int, np.integer)) or isinstance(u, bool) or u < 1 for u in h
        ):
            raise ValueError(f"hidden must be one or more positive layer sizes; got {self.hidden}")
        return tuple(int(u) for u in h)

    def initial_layers(self, X, T):
        """The initial weights of every restart, (W (R, ...), b (R, ...)) per layer."""
        sizes = [X.shape[1], *self._hidden(), T.shape[1]]
        if self.init == "pcr":
            return pcr_layers(
                X, T, sizes, int(self.random_state), float(self.pcr_gain), float(self.init_scale)
            )
        if self.init == "random":
            if int(self.n_restarts) < 1:
                raise ValueError(f"n_restarts must be >= 1; got {self.n_restarts}")
            return random_layers(
                sizes, int(self.random_state), range(int(self.n_restarts)), float(self.init_scale)
            )
        raise ValueError(f"init must be 'random' or 'pcr'; got {self.init!r}")

    def _train(self, X, T, layers, epochs):
        return trainbpx(
            X,
            T,
            layers,
            int(epochs),
            lr=float(self.lr),
            lr_inc=float(self.lr_inc),
            lr_dec=float(self.lr_dec),
            momentum=float(self.momentum),
            err_ratio=float(self.err_ratio),
            goal_sse=float(self.goal_sse),
            dtype=self.dtype,
            n_threads=self.n_threads,
            record_every=int(self.record_every),
        )

    def fit(self, X, T):
        self._validate_params()
        self._hidden()
        X = check_X(X, estimator=self, dtype=np.float64)
        T = check_y(T, len(X))
        T = T[:, None] if T.ndim == 1 else T
        layers0 = self.initial_layers(X, T)
        res = self._train(X, T, layers0, self.epochs)
        best = int(np.argmin(res.sse))
        self.layers_ = [
            (W[best].astype(np.float32), b[best].astype(np.float32)) for W, b in res.layers
        ]
        self.initial_layers_ = [
            (W[best].astype(np.float32), b[best].astype(np.float32)) for W, b in layers0
        ]
        self.sse_ = res.sse
        self.history_ = res.history
        self.history_epochs_ = res.history_epochs
        self.best_restart_ = best
        self.train_seconds_ = res.seconds
        self.n_features_in_ = X.shape[1]
        self.n_outputs_ = T.shape[1]
        return self

    def partial_fit(self, X, T, epochs=None):
        """Continue training the kept network on (X, T) only (ALVINN-style adaptation: what
        was learned before may be forgotten, the "memory loss" of section 4.6.3)."""
        if not hasattr(self, "layers_"):
            return self.fit(X, T)
        X = self._checked(X, np.float64)
        T = check_y(T, len(X))
        T = T[:, None] if T.ndim == 1 else T
        if T.shape[1] != self.n_outputs_:
            raise ValueError(f"T has {T.shape[1]} outputs; the network has {self.n_outputs_}")
        layers = [
            (W.astype(np.float64)[None], b.astype(np.float64)[None]) for W, b in self.layers_
        ]
        res = self._train(X, T, layers, self.epochs if epochs is None else epochs)
        self.layers_ = [(W[0].astype(np.float32), b[0].astype(np.float32)) for W, b in res.layers]
        self.sse_ = res.sse
        self.history_ = res.history
        self.history_epochs_ = res.history_epochs
        return self

    def _checked(self, X, dtype=np.float32):
        self._check_fitted("layers_")
        X = check_X(X, estimator=self, dtype=dtype)
        if X.shape[1] != self.n_features_in_:
            raise ValueError(
                f"X has {X.shape[1]} features, but {type(self).__name__} is "
                f"expecting {self.n_features_in_} features as input."
            )
        return X

    def predict(self, X) -> np.ndarray:
        """Network outputs (n, K)."""
        X = self._checked(X)
        return forward_numpy(self.layers_, X)

    def output_one(self, x: np.ndarray) -> np.ndarray:
        """Outputs for one vector (the lean path of a robot: no validation beyond the shape)."""
        lean = getattr(self, "_lean", None)
        if lean is None or lean[0] is not self.layers_:
            lean = (self.layers_, [(np.ascontiguousarray(W.T), b) for W, b in self.layers_])
            self._lean = lean
        a = np.asarray(x, dtype=np.float32)
        for i, (WT, b) in enumerate(lean[1]):
            if i:
                a = np.tanh(a)
            a = WT @ a + b
        return a

    # ------------------------------------------------------------------ persistence
    def state_arrays(self) -> dict[str, np.ndarray]:
        self._check_fitted("layers_")
        arrays = {}
        for i, (W, b) in enumerate(self.layers_):
            arrays[f"W{i}"], arrays[f"b{i}"] = W, b
        arrays["sse"] = self.sse_
        return arrays

    def json_params(self) -> dict:
        p = self.get_params(deep=False)
        p["hidden"] = list(self._hidden())
        return p

    @classmethod
    def from_state(cls, params: dict, arrays: dict[str, np.ndarray], meta=None) -> Perceptron:
        """The network of a model file, checked: the parameters as ``fit`` checks them, one
        finite weight matrix and bias per layer, each as wide as the layer before it and as
        ``hidden`` says (``ValueError`` naming the array otherwise)."""
        est = cls(**params)
        est._validate_params()
        hidden = est._hidden()
        n_layers = len(hidden) + 1
        extra = sorted(set(arrays) - {"sse", *(f"{w}{i}" for w in "Wb" for i in range(n_layers))})
        if extra:
            raise ValueError(f"arrays {extra} are not layers of a {hidden} network")
        layers, fan_in = [], None
        for i in range(n_layers):
            fan_out = hidden[i] if i < len(hidden) else None
            W = state_array(arrays, f"W{i}", (fan_in, fan_out))
            b = state_array(arrays, f"b{i}", (W.shape[1],))
            if W.shape[0] < 1 or W.shape[1] < 1:
                raise ValueError(f"array W{i} is {list(W.shape)}; a layer needs units")
            layers.append((W.astype(np.float32), b.astype(np.float32)))
            fan_in = W.shape[1]
        est.layers_ = layers
        est.sse_ = state_array(arrays, "sse", (None,), finite=False)
        est.n_features_in_ = est.layers_[0][0].shape[0]
        est.n_outputs_ = est.layers_[-1][0].shape[1]
        return est


def one_hot(codes, n: int) -> np.ndarray:
    codes = np.asarray(codes).astype(np.int64).reshape(-1)
    if len(codes) and (codes.min() < 0 or codes.max() >= n):
        raise ValueError(f"codes must be in 0..{n - 1}; got {codes.min()}..{codes.max()}")
    out = np.zeros((len(codes), n))
    out[np.arange(len(codes)), codes] = 1.0
    return out


def state_inputs(X, prev_state, weight: float = 1.0) -> np.ndarray:
    """(I_t, s_{t-1}): the image vector and the previous state, one-hot times ``weight``
    (section 4.6.3, Fig. 4.14's binary state fields)."""
    X = np.asarray(X, dtype=np.float64)
    return np.hstack([X, weight * one_hot(prev_state, N_STATES)])


class StateClassifier(Estimator):
    """(I_t, s_{t-1}) -> s_t with a network of one output per state, the highest winning
    (section 4.6.3).  Subclasses build and fit the network in ``_fit_net(Z, T, state)``, Z
    the state inputs and T the one-hot targets."""

    _estimator_type = "classifier"

    def fit(self, X, prev_state, state):
        X = check_X(X, estimator=self, dtype=np.float64)
        T = one_hot(state, N_STATES)
        if len(T) != len(X):
            raise ValueError(f"{len(X)} inputs but {len(T)} states")
        self.net_ = self._fit_net(
            state_inputs(X, prev_state, self.state_weight), T, np.asarray(state)
        )
        self.n_features_in_ = X.shape[1]
        return self

    def decision_function(self, X, prev_state) -> np.ndarray:
        self._check_fitted("net_")
        X = check_X(X, estimator=self, dtype=np.float64)
        return self.net_.predict(state_inputs(X, prev_state, self.state_weight))

    def predict(self, X, prev_state) -> np.ndarray:
        return np.argmax(self.decision_function(X, prev_state), axis=1)

    def score(self, X, prev_state, state) -> float:
        return float(np.mean(self.predict(X, prev_state) == np.asarray(state)))


class MLPStateClassifier(StateClassifier):
    """State prediction with a three-layer perceptron (section 4.6.3): (I_t, s_{t-1}) -> s_t.

    Hidden layers of ``hidden`` units (the thesis: 4-15, then 4-10), one linear output per
    state with a one-hot target, the highest output wins.
    """

    def __init__(
        self,
        hidden=(10, 6),
        init="random",
        n_restarts=4,
        epochs=1000,
        state_weight=1.0,
        random_state=0,
        n_threads=None,
    ):
        self.hidden = hidden
        self.init = init
        self.n_restarts = n_restarts
        self.epochs = epochs
        self.state_weight = state_weight
        self.random_state = random_state
        self.n_threads = n_threads

    def _fit_net(self, Z, T, state):
        return Perceptron(
            hidden=self.hidden,
            init=self.init,
            n_restarts=self.n_restarts,
            epochs=self.epochs,
            random_state=self.random_state,
            n_threads=self.n_threads,
        ).fit(Z, T)

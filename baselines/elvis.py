"""ELVIS (Hancock and Thorpe 1995): ALVINN's mapping through an eigenspace (thesis 2.4.6, 3.1).

Every training pair is one monolithic vector ``v = [x, w * y]``: the image vector x (d) and
its output pattern y (the Gaussian-coded heading of ALVINN, Fig. 2.18, and any further output
units) scaled by ``w``.  The ``n_components`` leading eigenvectors E of the scatter of these
vectors (their image parts E_I, d x k, and output parts E_O) make the model.  For a new image
the coordinates c of x in the eigenspace are found from the image part alone, and the output
is reconstructed from the output parts: ``y = m_O + E_O c / w``.  Coordinates
(``projection``): ``lstsq``, the least-squares fit ``E_I c = x - m_I`` (E_I's columns are not
orthonormal once the output part carries weight), or ``dot``, ``c = E_I' (x - m_I)``.

``output_weight``: a number, or ``balanced``: w chosen so that the output part carries as
much of the total variance as the image part (otherwise 1200 pixels of unit variance swamp 21
output units and the eigenvectors ignore the outputs).

A global parametric regression (section 2.4.6), with no tree and no local interpolation.
``partial_fit`` merges new samples into the eigenspace (Hall, Marshall and Martin 1998): exact
for what the truncated eigenspace keeps; what was discarded is lost.
"""

from __future__ import annotations

from numbers import Integral, Real

import numpy as np
from sklearn.utils._param_validation import Interval, StrOptions

from shoslif_sim.base import Estimator, check_X, check_y
from shoslif_sim.features import mef
from shoslif_sim.io import state_array


def _weight(X: np.ndarray, Y: np.ndarray, output_weight) -> float:
    if output_weight == "balanced":
        vx = float(X.var(axis=0).sum())
        vy = float(Y.var(axis=0).sum())
        return float(np.sqrt(vx / vy)) if vy > 0 else 1.0
    w = float(output_weight)
    if not w > 0:
        raise ValueError(f"output_weight must be > 0 or 'balanced'; got {output_weight!r}")
    return w


class ELVIS(Estimator):
    """Eigenspace regression of outputs from images (ELVIS)."""

    _parameter_constraints = {
        "n_components": [Interval(Integral, 1, None, closed="left")],
        "output_weight": [StrOptions({"balanced"}), Interval(Real, 0, None, closed="neither")],
        "projection": [StrOptions({"lstsq", "dot"})],
    }

    def __init__(self, n_components=20, output_weight="balanced", projection="lstsq"):
        self.n_components = n_components
        self.output_weight = output_weight
        self.projection = projection

    def fit(self, X, Y):
        self._validate_params()
        X = check_X(X, estimator=self, dtype=np.float64)
        Y = check_y(Y, len(X))
        Y = Y[:, None] if Y.ndim == 1 else Y
        w = _weight(X, Y, self.output_weight)
        V = np.hstack([X, w * Y])
        e = mef(V, int(self.n_components))
        self.weight_ = w
        self.mean_ = e.mean
        self.vectors_ = e.vectors
        self.values_ = e.values
        self.n_seen_ = len(X)
        self.n_features_in_ = X.shape[1]
        self.n_outputs_ = Y.shape[1]
        self._prepare()
        return self

    def _prepare(self):
        """The linear map image -> output that the eigenspace defines: y = A' (x - m_I) + m_O."""
        d = self.n_features_in_
        EI, EO = self.vectors_[:d], self.vectors_[d:]
        if self.projection == "lstsq":
            coords = np.linalg.pinv(EI)  # (k, d)
        else:
            coords = EI.T
        self.map_ = (EO @ coords / self.weight_).T.astype(np.float32)  # (d, K)
        self.offset_ = (
            self.mean_[d:] / self.weight_ - self.mean_[:d] @ self.map_.astype(np.float64)
        ).astype(np.float64)

    def partial_fit(self, X, Y):
        """Merge new samples into the eigenspace (Hall, Marshall and Martin 1998)."""
        if not hasattr(self, "vectors_"):
            return self.fit(X, Y)
        X = self._checked(X, np.float64)
        Y = check_y(Y, len(X))
        Y = Y[:, None] if Y.ndim == 1 else Y
        if Y.shape[1] != self.n_outputs_:
            raise ValueError(f"Y has {Y.shape[1]} outputs; the model has {self.n_outputs_}")
        V2 = np.hstack([X, self.weight_ * Y])
        n1, n2 = self.n_seen_, len(V2)
        n = n1 + n2
        m1, m2 = self.mean_, V2.mean(0)
        U2 = V2 - m2
        delta = m1 - m2
        basis, _ = np.linalg.qr(np.hstack([self.vectors_, U2.T, delta[:, None]]))
        P1 = basis.T @ self.vectors_
        P2 = basis.T @ U2.T
        pd = basis.T @ delta
        S = (
            (n1 / n) * (P1 * self.values_) @ P1.T
            + (P2 @ P2.T) / n
            + (n1 * n2 / n**2) * np.outer(pd, pd)
        )
        vals, vecs = np.linalg.eigh((S + S.T) / 2)
        order = np.argsort(vals)[::-1][: int(self.n_components)]
        vectors = basis @ vecs[:, order]
        idx = np.argmax(np.abs(vectors), axis=0)
        signs = np.sign(vectors[idx, np.arange(vectors.shape[1])])
        signs[signs == 0] = 1
        self.vectors_ = vectors * signs
        self.values_ = np.maximum(vals[order], 0.0)
        self.mean_ = (n1 * m1 + n2 * m2) / n
        self.n_seen_ = n
        self._prepare()
        return self

    def _checked(self, X, dtype=np.float32):
        self._check_fitted("map_")
        X = check_X(X, estimator=self, dtype=dtype)
        if X.shape[1] != self.n_features_in_:
            raise ValueError(
                f"X has {X.shape[1]} features, but {type(self).__name__} is "
                f"expecting {self.n_features_in_} features as input."
            )
        return X

    def coordinates(self, X) -> np.ndarray:
        """The coordinates of the images in the eigenspace, from the image part alone."""
        X = self._checked(X, np.float64)
        d = self.n_features_in_
        EI = self.vectors_[:d]
        U = X - self.mean_[:d]
        if self.projection == "lstsq":
            return np.linalg.lstsq(EI, U.T, rcond=None)[0].T
        return U @ EI

    def reconstruct(self, X) -> np.ndarray:
        """The output part of the reconstruction, by definition (a reference for predict)."""
        d = self.n_features_in_
        return (
            self.mean_[d:] / self.weight_
            + self.coordinates(X) @ self.vectors_[d:].T / self.weight_
        )

    def predict(self, X) -> np.ndarray:
        return self._checked(X) @ self.map_ + self.offset_

    def output_one(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, dtype=np.float32) @ self.map_ + self.offset_

    # ------------------------------------------------------------------ persistence
    def state_arrays(self) -> dict[str, np.ndarray]:
        self._check_fitted("map_")
        return {
            "mean": self.mean_,
            "vectors": self.vectors_,
            "values": self.values_,
            "weight": np.array([self.weight_]),
            "n_seen": np.array([self.n_seen_]),
            "shape": np.array([self.n_features_in_, self.n_outputs_]),
        }

    @classmethod
    def from_state(cls, params: dict, arrays: dict[str, np.ndarray], meta=None) -> ELVIS:
        """The eigenspace of a model file, checked: the parameters as ``fit`` checks them; a
        finite mean and at most ``n_components`` finite eigenvectors of the d + K wide
        vectors, their eigenvalues non-negative, and a positive finite output weight
        (``ValueError`` naming the array otherwise)."""
        est = cls(**params)
        est._validate_params()
        shape = state_array(arrays, "shape", (2,), kinds="iu")
        d, K = (int(v) for v in shape)
        if d < 1 or K < 1:
            raise ValueError(f"array shape is {[d, K]}; expected positive widths")
        est.mean_ = state_array(arrays, "mean", (d + K,))
        est.vectors_ = state_array(arrays, "vectors", (d + K, None))
        k = est.vectors_.shape[1]
        if not 1 <= k <= int(est.n_components):
            raise ValueError(f"array vectors has {k} eigenvectors; expected 1 to n_components")
        est.values_ = state_array(arrays, "values", (k,))
        weight = state_array(arrays, "weight", (1,))
        n_seen = state_array(arrays, "n_seen", (1,), kinds="iu")
        if np.any(est.values_ < 0) or not weight[0] > 0 or n_seen[0] < 1:
            raise ValueError("eigenvalues, output weight and n_seen must be non-negative, "
                             "positive and positive")  # fmt: skip
        est.weight_ = float(weight[0])
        est.n_seen_ = int(n_seen[0])
        est.n_features_in_, est.n_outputs_ = d, K
        est._prepare()
        if not (np.all(np.isfinite(est.map_)) and np.all(np.isfinite(est.offset_))):
            raise ValueError("the eigenvectors give a map that is not finite")
        return est

"""scikit-learn's estimator conventions for the learners, from scikit-learn itself.

The learners follow scikit-learn's conventions (constructors only store parameters, ``fit``
computes, learned attributes end in ``_``, ``get_params``/``set_params``) so that they can be
cloned, composed, and checked with ``sklearn.utils.estimator_checks.check_estimator``.  Their
base class is scikit-learn's own ``BaseEstimator`` with ``RegressorMixin`` (parameters, repr,
tags, R^2 ``score``) rather than a copy of it; the input checks below keep the exact dtypes
and layouts the numba kernels need, with scikit-learn's error messages.
"""

from __future__ import annotations

import numbers

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.exceptions import NotFittedError

__all__ = [
    "Estimator",
    "NotFittedError",
    "check_X",
    "check_random_state",
    "check_y",
    "not_fitted",
]


def not_fitted(message: str) -> NotFittedError:
    """scikit-learn's NotFittedError (a ValueError and an AttributeError)."""
    return NotFittedError(message)


class Estimator(RegressorMixin, BaseEstimator):
    """A regressor over feature vectors, single- or multi-output."""

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.target_tags.single_output = True
        return tags

    def _check_fitted(self, attr: str = "n_features_in_") -> None:
        if not hasattr(self, attr):
            raise not_fitted(
                f"this {type(self).__name__} instance is not fitted yet; call "
                "'fit' with appropriate arguments before using it"
            )


def check_X(
    X, name: str = "X", estimator=None, ensure_min_samples: int = 1, dtype=np.float32
) -> np.ndarray:
    """A finite 2-D float array, with scikit-learn's error messages."""
    if hasattr(X, "toarray") or type(X).__module__.startswith("scipy.sparse"):
        raise TypeError(
            f"{type(estimator).__name__ if estimator else 'this estimator'} does "
            "not accept sparse input: convert it to a dense array"
        )
    try:
        a = np.asarray(X)
    except Exception as exc:
        raise ValueError(f"{name} cannot be converted to an array: {exc}") from None
    if a.dtype.kind == "c":
        raise ValueError(f"Complex data not supported: {name} has complex values")
    if a.dtype.kind in "OUS":
        try:
            a = a.astype(np.float64)  # a TypeError (a dict, say) propagates as it is
        except ValueError:
            raise ValueError(f"{name} must hold numbers; got dtype {a.dtype}") from None
    if a.ndim == 0:
        raise ValueError(
            f"Expected 2D array, got scalar array instead: {name}={a!r}. Reshape your data."
        )
    if a.ndim == 1:
        raise ValueError(
            f"Expected 2D array, got 1D array instead: {name} of shape "
            f"{a.shape}. Reshape your data either using array.reshape(-1, 1) if "
            "your data has a single feature or array.reshape(1, -1) if it "
            "contains a single sample."
        )
    if a.ndim != 2:
        raise ValueError(f"Found array with dim {a.ndim}. Expected <= 2.")
    if a.shape[0] < ensure_min_samples:
        raise ValueError(
            f"Found array with {a.shape[0]} sample(s) (shape={a.shape}) while a "
            f"minimum of {ensure_min_samples} is required."
        )
    if a.shape[1] < 1:
        raise ValueError(
            f"Found array with 0 feature(s) (shape={a.shape}) while a minimum of 1 is required."
        )
    a = np.ascontiguousarray(a, dtype=dtype)
    if not np.isfinite(a).all():
        kind = "NaN" if np.isnan(a).any() else "infinity or a value too large for dtype"
        raise ValueError(f"Input {name} contains {kind}.")
    return a


def check_y(y, n: int) -> np.ndarray:
    """Targets as a finite (n,) or (n, outputs) float64 array."""
    if y is None:
        raise ValueError("requires y to be passed, but the target y is None")
    a = np.asarray(y)
    if a.dtype.kind in "OUS":
        try:
            a = a.astype(np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"y must hold numbers; got dtype {a.dtype}") from None
    a = a.astype(np.float64)
    if a.ndim not in (1, 2):
        raise ValueError(f"y must be 1-D or 2-D; got shape {a.shape}")
    if len(a) != n:
        raise ValueError(
            f"Found input variables with inconsistent numbers of samples: [{n}, {len(a)}]"
        )
    if not np.isfinite(a).all():
        raise ValueError("Input y contains NaN or infinity.")
    return a


def check_random_state(seed) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    if seed is None or isinstance(seed, (numbers.Integral, np.integer)):
        return np.random.default_rng(seed)
    if isinstance(seed, np.random.RandomState):
        return np.random.default_rng(seed.randint(2**31))
    raise ValueError(f"random_state must be None, an int or a Generator; got {seed!r}")

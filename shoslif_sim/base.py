"""scikit-learn-compatible estimator plumbing without importing scikit-learn.

The learners follow scikit-learn's conventions (constructors only store parameters, ``fit``
computes, learned attributes end in ``_``, ``get_params``/``set_params``) so that they can be
cloned, composed and checked with ``sklearn.utils.estimator_checks.check_estimator``, while
``shoslif_sim`` itself depends on numpy only.  scikit-learn is imported lazily, and only by
``__sklearn_tags__``, which only scikit-learn calls.
"""

from __future__ import annotations

import inspect
import numbers
import sys

import numpy as np


class NotFittedError(ValueError, AttributeError):
    """The estimator is used before ``fit`` (a ValueError and an AttributeError, as sklearn's)."""


def not_fitted(message: str) -> NotFittedError:
    """A NotFittedError; when scikit-learn is loaded, also an instance of its NotFittedError
    (so that its checks recognise it) without this package ever importing scikit-learn."""
    sk = sys.modules.get("sklearn.exceptions")
    if sk is None:
        return NotFittedError(message)
    cls = _SKLEARN_COMPAT.get("cls")
    if cls is None:
        cls = type("NotFittedError", (NotFittedError, sk.NotFittedError), {})
        _SKLEARN_COMPAT["cls"] = cls
    return cls(message)


_SKLEARN_COMPAT: dict = {}


class Estimator:
    """get_params/set_params from the constructor's signature; a readable repr."""

    _estimator_type = "regressor"

    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return sorted(
            p.name
            for p in sig.parameters.values()
            if p.name != "self" and p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL)
        )

    def get_params(self, deep: bool = True) -> dict:
        out = {}
        for name in self._param_names():
            value = getattr(self, name)
            if deep and hasattr(value, "get_params") and not isinstance(value, type):
                out.update({f"{name}__{k}": v for k, v in value.get_params().items()})
            out[name] = value
        return out

    def set_params(self, **params):
        valid = set(self._param_names())
        for key, value in params.items():
            name, _, sub = key.partition("__")
            if name not in valid:
                raise ValueError(
                    f"invalid parameter {name!r} for {type(self).__name__}; "
                    f"valid parameters: {sorted(valid)}"
                )
            if sub:
                getattr(self, name).set_params(**{sub: value})
            else:
                setattr(self, name, value)
        return self

    def __repr__(self) -> str:
        sig = inspect.signature(type(self).__init__)
        parts = []
        for name in self._param_names():
            default = sig.parameters[name].default
            value = getattr(self, name, default)
            if not _same(value, default):
                parts.append(f"{name}={value!r}")
        return f"{type(self).__name__}({', '.join(parts)})"

    def __sklearn_is_fitted__(self) -> bool:
        return any(k.endswith("_") and not k.startswith("__") for k in vars(self))

    def __sklearn_tags__(self):
        from sklearn.utils import InputTags, RegressorTags, Tags, TargetTags

        return Tags(
            estimator_type="regressor",
            target_tags=TargetTags(required=True, multi_output=True, single_output=True),
            regressor_tags=RegressorTags(),
            input_tags=InputTags(),
        )

    def _check_fitted(self, attr: str = "n_features_in_") -> None:
        if not hasattr(self, attr):
            raise not_fitted(
                f"this {type(self).__name__} instance is not fitted yet; call "
                "'fit' with appropriate arguments before using it"
            )

    def score(self, X, y) -> float:
        """Coefficient of determination R^2 of the prediction (uniform average over outputs)."""
        y = np.asarray(y, dtype=np.float64)
        pred = np.asarray(self.predict(X), dtype=np.float64).reshape(y.shape)
        if y.ndim == 1:
            y, pred = y[:, None], pred[:, None]
        ss_res = ((y - pred) ** 2).sum(0)
        ss_tot = ((y - y.mean(0)) ** 2).sum(0)
        r2 = np.where(
            ss_tot > 0,
            1 - ss_res / np.where(ss_tot > 0, ss_tot, 1),
            np.where(ss_res == 0, 1.0, 0.0),
        )
        return float(r2.mean())


def _same(a, b) -> bool:
    try:
        return bool(a is b or a == b)
    except Exception:
        return False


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

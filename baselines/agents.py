"""The baselines as agents of DESIGN.md: ``alvinn``, ``robin`` and ``elvis``.

Each agent preprocesses a camera image as SHOSLIF-N does (the global 30 x 40 view, z-scored;
thesis sections 2.6.6, 3.5), maps it with its model to an output vector and reads the command
from it:

* heading: the first ``n_outputs`` outputs are ALVINN's Gaussian-coded corrected heading
  (section 2.7, :mod:`baselines.coding`), decoded as the peak of a Gaussian fit;
* speed: the teacher's nominal speeds are learned as extra output units, one per speed level
  the teacher used (speeds rounded to 0.01 m/s; at most ``max_speed_levels`` levels, else
  k-means of the speeds), coded one-hot times ``speed_weight``; the level with the highest
  output is the speed.  SHOSLIF-N retrieves the speed stored with the nearest sample; these
  global regressors learn it with the same machinery as the heading (the same hidden units,
  receptive fields or eigenspace), so it comes out as one of the teacher's speeds.

All three are batch learners (Table 4.3); ``partial_fit`` does what each method can do on line:
ALVINN continues back-propagation on the new samples only (and may forget, the "memory loss" of
section 4.6.3), ROBIN refits its output weights by least squares over every sample seen (its
centres stay), ELVIS merges the new samples into its eigenspace.
"""

from __future__ import annotations

import inspect
from typing import Any

import numpy as np

from shoslif_sim.agent import Command, drive_labels
from shoslif_sim.base import not_fitted
from shoslif_sim.data import SampleBatch
from shoslif_sim.features import kmeans
from shoslif_sim.io import from_params, load_model, save_model
from shoslif_sim.preprocess import Preprocessor

from .coding import GaussianCode
from .elvis import ELVIS
from .mlp import Perceptron, one_hot
from .rbf import RBFNetwork


def speed_levels(speed_mps: np.ndarray, max_levels: int = 8) -> np.ndarray:
    """The teacher's distinct speeds (rounded to 0.01 m/s), at most ``max_levels`` of them."""
    s = np.round(np.asarray(speed_mps, dtype=np.float64), 2)
    levels = np.unique(s)
    if len(levels) > max_levels:
        assign = kmeans(s, int(max_levels), seed=0)
        levels = np.unique(np.round([s[assign == a].mean() for a in np.unique(assign)], 2))
    return levels


class BaselineAgent:
    """Shared plumbing; subclasses define NAME, MODEL and ``_model_params``."""

    NAME = ""
    MODEL: type = object

    # ------------------------------------------------------------------ configuration
    def get_params(self, deep: bool = True) -> dict[str, Any]:
        names = [p for p in inspect.signature(type(self).__init__).parameters if p != "self"]
        return {n: getattr(self, n) for n in names}

    def set_params(self, **params) -> BaselineAgent:
        valid = self.get_params()
        for k, v in params.items():
            if k not in valid:
                raise ValueError(
                    f"unknown parameter {k!r} for {self.NAME}; valid: {sorted(valid)}"
                )
            setattr(self, k, v)
        return self

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({args})"

    @property
    def preprocessor(self) -> Preprocessor:
        return Preprocessor(view=self.view, normalize=self.normalize)

    @property
    def code(self) -> GaussianCode:
        key = (int(self.n_outputs), float(self.spacing_deg), float(self.target_width))
        cached = getattr(self, "_code", None)
        if cached is None or cached[0] != key:
            cached = (key, GaussianCode(*key))
            self._code = cached
        return cached[1]

    @property
    def kind(self) -> str:
        return f"agent/{self.NAME}"

    def _model_params(self) -> dict[str, Any]:
        raise NotImplementedError

    # ------------------------------------------------------------------ learning
    def _inputs(self, samples: SampleBatch) -> np.ndarray:
        if not isinstance(samples, SampleBatch):
            raise TypeError(f"expected a SampleBatch; got {type(samples).__name__}")
        if len(samples) == 0:
            raise ValueError(f"cannot fit {self.NAME} on an empty set of samples")
        return self.preprocessor.transform(samples.image)

    def _targets(self, samples: SampleBatch) -> np.ndarray:
        T = self.code.encode(samples.heading_correction_deg)
        idx = np.argmin(
            np.abs(np.round(samples.speed_mps, 2)[:, None] - self.speed_levels_), axis=1
        )
        S = one_hot(idx, len(self.speed_levels_)) * float(self.speed_weight)
        return np.hstack([T, S])

    def _fit_model(self, model, X, Y, samples):
        return model.fit(X, Y)

    def fit(self, samples: SampleBatch) -> BaselineAgent:
        X = self._inputs(samples)
        self.speed_levels_ = speed_levels(samples.speed_mps, int(self.max_speed_levels))
        Y = self._targets(samples)
        self.model_ = self._fit_model(self.MODEL(**self._model_params()), X, Y, samples)
        self.image_shape_ = tuple(int(v) for v in samples.image_shape)
        self.n_samples_ = len(samples)
        return self

    def partial_fit(self, samples: SampleBatch) -> BaselineAgent:
        if not hasattr(self, "model_"):
            return self.fit(samples)
        X = self._inputs(samples)
        self.model_.partial_fit(X, self._targets(samples))
        self.n_samples_ += len(samples)
        return self

    def reset_state(self) -> None:
        """Stateless: nothing to reset at the start of a drive."""

    # ------------------------------------------------------------------ acting
    def _check_fitted(self):
        if not hasattr(self, "model_"):
            raise not_fitted(f"{self.NAME} agent is not fitted; call fit() first")

    def features(self, image: np.ndarray) -> np.ndarray:
        img = np.asarray(image)
        if img.dtype.kind not in "uif":
            raise ValueError(f"image must be numeric; got dtype {img.dtype}")
        if tuple(img.shape) != self.image_shape_:
            raise ValueError(
                f"image of shape {img.shape}; the agent was trained on {self.image_shape_}"
            )
        if img.dtype.kind == "f" and not np.all(np.isfinite(img)):
            raise ValueError("image contains NaN or infinite values")
        return self.preprocessor.transform(img[None])[0]

    def outputs(self, image: np.ndarray) -> np.ndarray:
        """The model's raw output vector for one image (heading units, then speed units)."""
        self._check_fitted()
        return self.model_.output_one(self.features(image))

    def command_from_outputs(self, out: np.ndarray) -> Command:
        K = int(self.n_outputs)
        heading = self.code.decode_one(out[:K])
        speed = float(self.speed_levels_[int(np.argmax(out[K:]))])
        return Command(heading, speed)

    def act(self, image: np.ndarray) -> Command:
        return self.command_from_outputs(self.outputs(image))

    def predict_heading(self, images) -> np.ndarray:
        """Headings (deg) for a stack of images (evaluation)."""
        self._check_fitted()
        X = self.preprocessor.transform(images)
        return self.code.decode(self.model_.predict(X)[:, : int(self.n_outputs)])

    # ------------------------------------------------------------------ persistence
    def save(self, path) -> None:
        self._check_fitted()
        arrays = {f"model.{k}": v for k, v in self.model_.state_arrays().items()}
        arrays["speed_levels"] = self.speed_levels_
        meta = {
            "model_params": _json_params(self.model_),
            "image_shape": list(self.image_shape_),
            "n_samples": int(self.n_samples_),
        }
        save_model(path, self.kind, _jsonable(self.get_params()), arrays, meta)

    @classmethod
    def load(cls, path) -> BaselineAgent:
        header, arrays = load_model(path, f"agent/{cls.NAME}")
        agent = from_params(cls, header["params"], path)
        meta = header["meta"]
        model_arrays = {k[6:]: v for k, v in arrays.items() if k.startswith("model.")}
        try:
            agent.model_ = cls.MODEL.from_state(meta["model_params"], model_arrays)
            agent.speed_levels_ = arrays["speed_levels"]
            agent.image_shape_ = tuple(int(v) for v in meta["image_shape"])
            agent.n_samples_ = int(meta["n_samples"])
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            from shoslif_sim.io import ModelFormatError

            raise ModelFormatError(f"{path}: incomplete {cls.NAME} model ({exc!r})") from None
        return agent


def _jsonable(p: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in p.items():
        if isinstance(v, tuple):
            v = list(v)
        if isinstance(v, np.generic):
            v = v.item()
        out[k] = v
    return out


def _json_params(model) -> dict[str, Any]:
    if hasattr(model, "json_params"):
        return _jsonable(model.json_params())
    return _jsonable(model.get_params(deep=False))


class ALVINNAgent(BaselineAgent):
    """ALVINN-style two-layer perceptron (sections 2.7.1, 4.6.1): ``hidden`` tanh units (4 to
    9; 4 as ALVINN), linear outputs, trained by trainbpx from a PCR initialisation (the
    thesis's remedy for random starts) or the best of ``n_restarts`` random ones."""

    NAME = "alvinn"
    MODEL = Perceptron

    def __init__(
        self,
        view: str = "global",
        normalize: str = "zscore",
        n_outputs: int = 21,
        spacing_deg: float = 2.0,
        target_width: float = 10.0,
        speed_weight: float = 1.0,
        max_speed_levels: int = 8,
        hidden: int = 4,
        init: str = "pcr",
        n_restarts: int = 1,
        epochs: int = 2000,
        lr: float = 0.01,
        momentum: float = 0.9,
        n_threads: int | None = None,
        random_state: int = 0,
    ):
        self.view = view
        self.normalize = normalize
        self.n_outputs = n_outputs
        self.spacing_deg = spacing_deg
        self.target_width = target_width
        self.speed_weight = speed_weight
        self.max_speed_levels = max_speed_levels
        self.hidden = hidden
        self.init = init
        self.n_restarts = n_restarts
        self.epochs = epochs
        self.lr = lr
        self.momentum = momentum
        self.n_threads = n_threads
        self.random_state = random_state

    def _model_params(self):
        hidden = [self.hidden] if isinstance(self.hidden, (int, np.integer)) else list(self.hidden)
        return dict(
            hidden=hidden,
            init=self.init,
            n_restarts=int(self.n_restarts),
            epochs=int(self.epochs),
            lr=float(self.lr),
            momentum=float(self.momentum),
            n_threads=self.n_threads,
            random_state=int(self.random_state),
        )


class ROBINAgent(BaselineAgent):
    """ROBIN-style normalised RBF network (sections 2.7.2, 4.6.2): centres by ``ols``
    (default), ``forced`` (a stratified choice of typical views per heading class / state),
    ``kmeans`` or ``all``; output weights by least squares."""

    NAME = "robin"
    MODEL = RBFNetwork

    def __init__(
        self,
        view: str = "global",
        normalize: str = "zscore",
        n_outputs: int = 21,
        spacing_deg: float = 2.0,
        target_width: float = 10.0,
        speed_weight: float = 1.0,
        max_speed_levels: int = 8,
        centres: str = "ols",
        n_centres: int = 60,
        rho: float = 0.01,
        width_scale: float = 2.0,
        sigma: float | None = None,
        ridge: float = 0.0,
        bin_width: float = 5.0,
        random_state: int = 0,
    ):
        self.view = view
        self.normalize = normalize
        self.n_outputs = n_outputs
        self.spacing_deg = spacing_deg
        self.target_width = target_width
        self.speed_weight = speed_weight
        self.max_speed_levels = max_speed_levels
        self.centres = centres
        self.n_centres = n_centres
        self.rho = rho
        self.width_scale = width_scale
        self.sigma = sigma
        self.ridge = ridge
        self.bin_width = bin_width
        self.random_state = random_state

    def _model_params(self):
        return dict(
            centres=self.centres,
            n_centres=int(self.n_centres),
            rho=float(self.rho),
            width_scale=float(self.width_scale),
            sigma=None if self.sigma is None else float(self.sigma),
            ridge=float(self.ridge),
            random_state=int(self.random_state),
        )

    def _fit_model(self, model, X, Y, samples):
        # forced clustering's classes: the heading class on straights, the state elsewhere
        return model.fit(X, Y, labels=drive_labels(samples, float(self.bin_width))[:, 1])


class ELVISAgent(BaselineAgent):
    """ELVIS (Hancock and Thorpe): the eigenspace of [image, coded outputs] (section 2.4.6)."""

    NAME = "elvis"
    MODEL = ELVIS

    def __init__(
        self,
        view: str = "global",
        normalize: str = "zscore",
        n_outputs: int = 21,
        spacing_deg: float = 2.0,
        target_width: float = 10.0,
        speed_weight: float = 1.0,
        max_speed_levels: int = 8,
        n_components: int = 40,
        output_weight: float | str = "balanced",
        projection: str = "lstsq",
    ):
        self.view = view
        self.normalize = normalize
        self.n_outputs = n_outputs
        self.spacing_deg = spacing_deg
        self.target_width = target_width
        self.speed_weight = speed_weight
        self.max_speed_levels = max_speed_levels
        self.n_components = n_components
        self.output_weight = output_weight
        self.projection = projection

    def _model_params(self):
        return dict(
            n_components=int(self.n_components),
            output_weight=self.output_weight,
            projection=self.projection,
        )

"""The baselines as agents of DESIGN.md: ``alvinn``, ``robin`` and ``elvis``.

Each agent preprocesses a camera image as SHOSLIF-N does (the global 30 x 40 view, z-scored;
thesis sections 2.6.6, 3.5), maps it with its model to an output vector and reads the command
from it:

* heading: the first ``n_outputs`` outputs are ALVINN's Gaussian-coded corrected heading
  (section 2.7, :mod:`shoslif_sim.baselines.coding`), decoded as the peak of a Gaussian fit;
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

from typing import Any

import numpy as np

from shoslif_sim.agent import ImageAgent, drive_labels
from shoslif_sim.data import SampleBatch
from shoslif_sim.features import kmeans
from shoslif_sim.io import (
    ModelFormatError,
    checked_state,
    json_values,
    refused,
    short,
    state_array,
)
from shoslif_sim.vocabulary import Command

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


class BaselineAgent(ImageAgent):
    """Shared plumbing; subclasses define ``name``, ``MODEL`` and ``_model_params``."""

    MODEL: type = object

    @property
    def code(self) -> GaussianCode:
        key = (int(self.n_outputs), float(self.spacing_deg), float(self.target_width))
        cached = getattr(self, "_code", None)
        if cached is None or cached[0] != key:
            cached = (key, GaussianCode(*key))
            self._code = cached
        return cached[1]

    def _model_params(self) -> dict[str, Any]:
        raise NotImplementedError

    # ------------------------------------------------------------------ learning
    def _inputs(self, samples: SampleBatch) -> np.ndarray:
        self._learned_images(samples)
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
        self.__dict__.pop("image_shape_", None)
        X = self._inputs(samples)
        self.speed_levels_ = speed_levels(samples.speed_mps, int(self.max_speed_levels))
        Y = self._targets(samples)
        self.model_ = self._fit_model(self.MODEL(**self._model_params()), X, Y, samples)
        self.n_samples_ = len(samples)
        return self

    def partial_fit(self, samples: SampleBatch) -> BaselineAgent:
        if not hasattr(self, "model_"):
            return self.fit(samples)
        X = self._inputs(samples)
        self._partial_fit_model(X, self._targets(samples))
        self.n_samples_ += len(samples)
        return self

    def _partial_fit_model(self, X, Y) -> None:
        self.model_.partial_fit(X, Y)

    # ------------------------------------------------------------------ acting
    def outputs(self, image: np.ndarray) -> np.ndarray:
        """The model's raw output vector for one image (heading units, then speed units)."""
        self._check_fitted("model_")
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
        self._check_fitted("model_")
        X = self.preprocessor.transform(images)
        return self.code.decode(self.model_.predict(X)[:, : int(self.n_outputs)])

    # ------------------------------------------------------------------ persistence
    def save(self, path) -> None:
        self._check_fitted("model_")
        arrays = {f"model.{k}": v for k, v in self.model_.state_arrays().items()}
        arrays["speed_levels"] = self.speed_levels_
        meta = {"model_params": _json_params(self.model_), "n_samples": int(self.n_samples_)}
        self._save(path, arrays, meta)

    @classmethod
    def load(cls, path) -> BaselineAgent:
        """The agent of a model file, every part checked: the network's arrays and parameters
        by the network's own ``from_state``, then the output code, the speed levels and the
        input width against the agent's parameters; a one-line ``ModelFormatError`` naming
        the file otherwise."""
        agent, header, arrays = cls._open(path)
        meta = header["meta"]
        model_arrays = {k[6:]: v for k, v in arrays.items() if k.startswith("model.")}
        if not isinstance(meta.get("model_params"), dict):
            raise ModelFormatError(f"{path}: meta.model_params is missing or not an object")
        agent.model_ = checked_state(
            path, cls.MODEL, {"params": meta["model_params"]}, model_arrays
        )
        try:
            levels = state_array(arrays, "speed_levels", (None,))
            n_samples = meta.get("n_samples")
            if not isinstance(n_samples, int) or isinstance(n_samples, bool) or n_samples < 1:
                raise ValueError(f"meta.n_samples is {short(n_samples)}; expected a count")
            if not 1 <= len(levels) <= int(agent.max_speed_levels) or np.any(levels < 0):
                raise ValueError(
                    f"array speed_levels holds {len(levels)} speeds; expected 1 to "
                    f"max_speed_levels non-negative ones"
                )
            k = agent.n_outputs  # checked against the network before the code is built
            if not isinstance(k, int) or isinstance(k, bool) or k < 3:
                raise ValueError(f"n_outputs is {short(k)}; expected a count of at least 3")
            if agent.model_.n_outputs_ != k + len(levels):
                raise ValueError(
                    f"the network has {agent.model_.n_outputs_} outputs; n_outputs and the "
                    f"speed levels make {k + len(levels)}"
                )
            agent.code  # noqa: B018  (the output code's own check of its parameters)
        except (KeyError, TypeError, ValueError) as exc:
            raise refused(path, exc) from None
        agent.speed_levels_ = levels.astype(np.float64)
        agent.n_samples_ = n_samples
        agent._check_input_size(path, agent.model_.n_features_in_, "the network's inputs")
        return agent


def _json_params(model) -> dict[str, Any]:
    if hasattr(model, "json_params"):
        return json_values(model.json_params())
    return json_values(model.get_params(deep=False))


class ALVINNAgent(BaselineAgent):
    """ALVINN-style two-layer perceptron (sections 2.7.1, 4.6.1): ``hidden`` tanh units (4 to
    9; 4 as ALVINN), linear outputs, trained by trainbpx from a PCR initialisation (the
    thesis's remedy for random starts) or the best of ``n_restarts`` random ones."""

    name = "alvinn"
    summary = "ALVINN-style perceptron over the global view (sections 2.7.1, 4.6.1)"
    check_params = {"epochs": 60}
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
    ``kmeans`` or ``all``; output weights by least squares.  ``partial_fit`` re-fits the
    output weights over every sample seen, or with ``grow_centres`` > 0 adds that many
    centres from the new samples and re-fits on those alone."""

    name = "robin"
    summary = "ROBIN-style normalised RBF network (sections 2.7.2, 4.6.2)"
    check_params = {"n_centres": 12}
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
        grow_centres: int = 0,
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
        self.grow_centres = grow_centres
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

    def _partial_fit_model(self, X, Y) -> None:
        # grow_centres > 0: new samples bring that many centres of their own
        self.model_.partial_fit(X, Y, add_centres=int(self.grow_centres))

    def _fit_model(self, model, X, Y, samples):
        # forced clustering's classes: the heading class on straights, the state elsewhere
        return model.fit(X, Y, labels=drive_labels(samples, float(self.bin_width))[:, 1])


class ELVISAgent(BaselineAgent):
    """ELVIS (Hancock and Thorpe): the eigenspace of [image, coded outputs] (section 2.4.6)."""

    name = "elvis"
    summary = "ELVIS: the eigenspace of images and coded outputs (section 2.4.6)"
    check_params = {"n_components": 10}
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

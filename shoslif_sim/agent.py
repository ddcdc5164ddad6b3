"""The agents' common ground, and the SHOSLIF-N agents over the recursive partition tree.

An agent maps one camera image to a Command (the :class:`~shoslif_sim.protocols.Agent`
protocol).  :class:`ImageAgent` is what every agent of the project shares: scikit-learn's
parameters (``get_params``/``set_params``), the preprocessing, the check of the images it is
given, the camera it learned from, the default introspection and the model file.

``shoslif-mef`` and ``shoslif-mdf`` (:class:`MEFAgent`, :class:`MDFAgent`) preprocess the
image (the global 30 x 40 view, normalised; thesis sections 2.6.6 and 3.5), retrieve it from
an :class:`~shoslif_sim.rpt.RPTRegressor` and answer with the stored control signal of the
retrieved samples (heading correction and speed: the thesis's control signal had a third
part, the step size, which at a fixed control rate is speed times the period).
``shoslif-incremental`` (:class:`IncrementalAgent`) learns the same mapping on-line with the
incremental tree of chapter 3.
"""

from __future__ import annotations

import contextlib
from typing import Any, ClassVar

import numpy as np
from sklearn.base import BaseEstimator

from .base import not_fitted
from .data import SampleBatch
from .features import bin_labels
from .io import (
    ModelFormatError,
    checked_state,
    from_params,
    json_values,
    load_model,
    refused,
    save_model,
)
from .preprocess import Preprocessor
from .protocols import FRAME_KINDS, PLACE_COLUMNS, Agent, Introspection
from .registry import KIND_PREFIX
from .rpt import RPTRegressor
from .vocabulary import Command, S

__all__ = ["Agent", "ImageAgent", "IncrementalAgent", "MDFAgent", "MEFAgent", "SHOSLIFAgent"]


def drive_labels(samples: SampleBatch, bin_width: float = 5.0) -> np.ndarray:
    """Hierarchical labels b1.b2 for MDF splits (section 2.4.4): b1 corridor (0) or not (1);
    b2 the heading class (bins of ``bin_width``) on straights, or 1000 + state elsewhere.
    With one image class per corner this is Table 2.1's labelling (5 heading classes and a
    corner class)."""
    state = samples.state.astype(np.int64)
    heading = bin_labels(samples.heading_correction_deg, bin_width)
    fine = np.where(state == S, heading, 1000 + state)
    return np.stack([(state != S).astype(np.int64), fine], axis=1)


MAX_IMAGE_SHAPE = (960, 1280)  # rows, columns: the largest camera image (CameraConfig)


class ImageAgent(BaseEstimator):
    """What every agent shares.

    Class attributes say what the agent is, for the registry: ``name``, ``summary``,
    ``capabilities`` (see :data:`shoslif_sim.registry.CAPABILITIES`) and ``check_params``
    (small budgets for the contract checks).  Subclasses have ``view`` and ``normalize``
    parameters, record the shape of the images they learned in ``image_shape_``, and write
    their model through :meth:`_save` / :meth:`_open`.
    """

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    capabilities: ClassVar[frozenset[str]] = frozenset({"datasets"})
    check_params: ClassVar[dict[str, Any]] = {}

    @classmethod
    def kind(cls) -> str:
        """The kind written in the agent's model files."""
        return KIND_PREFIX + cls.name

    @property
    def preprocessor(self) -> Preprocessor:
        return Preprocessor(view=self.view, normalize=self.normalize)

    # ------------------------------------------------------------------ images in
    def check_image(self, image) -> np.ndarray:
        """The image as an array, refused (``ValueError``) when it is not a finite numeric
        image of the shape the agent learned."""
        img = np.asarray(image)
        if img.dtype.kind not in "uif":
            raise ValueError(f"image must be numeric; got dtype {img.dtype}")
        if img.dtype.kind == "f" and not np.all(np.isfinite(img)):
            raise ValueError("image contains NaN or infinite values")
        shape = getattr(self, "image_shape_", None)
        if shape is not None and tuple(img.shape) != tuple(shape):
            raise ValueError(
                f"image of shape {tuple(img.shape)}; {self.name} learned images of shape "
                f"{tuple(shape)}"
            )
        return img

    def features(self, image) -> np.ndarray:
        """The preprocessed vector of one image."""
        return self.preprocessor.transform(self.check_image(image)[None])[0]

    def _learned_images(self, samples: SampleBatch) -> None:
        """Record the image shape of the samples (the first ones learned fix it)."""
        if not isinstance(samples, SampleBatch):
            raise TypeError(f"expected a SampleBatch; got {type(samples).__name__}")
        if len(samples) == 0:
            raise ValueError(f"cannot fit {self.name} on an empty set of samples")
        shape = tuple(int(v) for v in samples.image_shape)
        old = getattr(self, "image_shape_", None)
        if old is not None and tuple(old) != shape:
            raise ValueError(f"images of shape {shape}; {self.name} learned {tuple(old)}")
        self.image_shape_ = shape

    # ------------------------------------------------------------------ driving
    def reset_state(self) -> None:
        """Stateless: nothing to reset at the start of a drive."""

    def introspect(self) -> Introspection:
        """A stateless agent has no state and never asks to stop."""
        return Introspection()

    def learning_stats(self) -> dict[str, Any]:
        """Figures of what was learned (none by default)."""
        return {}

    def teacher_watching(self) -> contextlib.AbstractContextManager:
        """Driving under supervision changes nothing for an agent without novelty stops."""
        return contextlib.nullcontext()

    # ------------------------------------------------------------------ the camera
    # an agent sees only images like those it learned, so its model file keeps the camera
    # (e.g. {"fisheye": True, "fov_deg": 120}) and a drive uses it unless told otherwise
    def remember_camera(self, camera: dict[str, Any] | None) -> None:
        """The camera settings of the images the agent learns (None: the default camera)."""
        if camera:
            self.camera_ = dict(camera)
        else:
            self.__dict__.pop("camera_", None)

    def learned_camera(self) -> dict[str, Any] | None:
        cam = getattr(self, "camera_", None)
        return dict(cam) if cam else None

    # ------------------------------------------------------------------ the model file
    def _save(self, path, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        cam = self.learned_camera()
        save_model(
            path,
            self.kind(),
            json_values(self.get_params()),
            arrays,
            {**meta, "image_shape": list(self.image_shape_), **({"camera": cam} if cam else {})},
        )

    @classmethod
    def _open(cls, path):
        """(agent with its parameters, header, arrays) of a model file of this kind."""
        header, arrays = load_model(path, cls.kind())
        agent = from_params(cls, header["params"], path)
        meta = header["meta"]
        shape = meta.get("image_shape")
        if not (
            isinstance(shape, list)
            and len(shape) in (2, 3)
            and all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in shape)
            and shape[0] <= MAX_IMAGE_SHAPE[0]
            and shape[1] <= MAX_IMAGE_SHAPE[1]
            and (len(shape) == 2 or shape[2] in (1, 3))
        ):
            raise ModelFormatError(
                f"{path}: the model's image_shape is missing or malformed (at most "
                f"{MAX_IMAGE_SHAPE[0]} x {MAX_IMAGE_SHAPE[1]} x 3)"
            )
        agent.image_shape_ = tuple(shape)
        cam = meta.get("camera")
        if cam is not None and not isinstance(cam, dict):
            raise ModelFormatError(
                f"{path}: the model's camera must be a mapping of camera settings; "
                f"got {type(cam).__name__}"
            )
        agent.remember_camera(cam)
        return agent, header, arrays

    def _load_tree(self, path, tree_cls, header: dict, arrays: dict[str, np.ndarray]) -> None:
        """``tree_`` from a model file's ``meta.tree_params`` and arrays, every one checked."""
        tree_params = header["meta"].get("tree_params")
        if not isinstance(tree_params, dict):
            raise ModelFormatError(f"{path}: meta.tree_params is missing or not an object")
        meta = {"params": tree_params, "meta": header["meta"]}
        self.tree_ = checked_state(path, tree_cls, meta, arrays)

    def _input_size(self) -> int:
        """The length of the tree's input vector for an image of the learned shape."""
        return len(self.features(np.zeros(self.image_shape_, np.uint8)))

    def _check_input_size(self, path, n_features: int | None = None, what="the tree's samples"):
        """Refuse a loaded model whose inputs (by default the tree's samples) are not as wide
        as the learned images make."""
        n = self.tree_.n_features_in_ if n_features is None else n_features
        try:
            d = self._input_size()
        except (ValueError, TypeError) as exc:
            raise refused(path, exc) from None
        if d != n:
            raise ModelFormatError(
                f"{path}: {what} have {n} features; an image of shape "
                f"{list(self.image_shape_)} gives {d}"
            )

    def _check_fitted(self, attr: str) -> None:
        if not hasattr(self, attr):
            raise not_fitted(f"{self.name} agent is not fitted; call fit() first")


class SHOSLIFAgent(ImageAgent):
    """Stateless SHOSLIF-N: image -> tree retrieval -> heading and speed (chapter 2).

    ``k`` competitive paths are explored and their samples interpolated (KCDB, section
    2.2.6); ``k = 1`` is the single path.  The tree's features are ``feature`` (default: the
    agent's own, MEF or MDF) with ``root_feature`` at the root (``"default"``: the MEF tree's
    root splits by the MDF, as Table 2.1).
    """

    default_feature: ClassVar[str] = "mdf"
    default_root: ClassVar[str | None] = None

    def __init__(
        self,
        feature: str | None = None,
        root_feature: str | None = "default",
        view: str = "global",
        normalize: str = "zscore",
        q: int = 64,
        tau: float = 0.05,
        k: int = 1,
        interpolation: str = "distance",
        kndb_alpha: float = 10.0,
        bin_width: float = 5.0,
        threshold: str = "mean",
        random_state: int = 0,
    ):
        self.feature = feature
        self.root_feature = root_feature
        self.view = view
        self.normalize = normalize
        self.q = q
        self.tau = tau
        self.k = k
        self.interpolation = interpolation
        self.kndb_alpha = kndb_alpha
        self.bin_width = bin_width
        self.threshold = threshold
        self.random_state = random_state

    def _tree_params(self) -> dict[str, Any]:
        root = self.default_root if self.root_feature == "default" else self.root_feature
        return dict(
            feature=self.feature or self.default_feature,
            root_feature=root,
            q=self.q,
            tau=self.tau,
            k=self.k,
            interpolation=self.interpolation,
            kndb_alpha=self.kndb_alpha,
            bin_width=self.bin_width,
            threshold=self.threshold,
            random_state=self.random_state,
        )

    # ------------------------------------------------------------------ learning
    def _data(self, samples: SampleBatch):
        self._learned_images(samples)
        X = self.preprocessor.transform(samples.image)
        y = np.stack([samples.heading_correction_deg, samples.speed_mps], axis=1)
        return X, y, drive_labels(samples, self.bin_width)

    def _fit_arrays(self, X, y, labels) -> SHOSLIFAgent:
        self.tree_ = RPTRegressor(**self._tree_params()).fit(X, y, labels=labels)
        self.labels_ = labels
        return self

    def fit(self, samples: SampleBatch) -> SHOSLIFAgent:
        self.__dict__.pop("image_shape_", None)
        return self._fit_arrays(*self._data(samples))

    def partial_fit(self, samples: SampleBatch) -> SHOSLIFAgent:
        """The batch tree learns more samples by rebuilding over old and new ones (chapter 2's
        tree is a batch method; the incremental tree of chapter 3 is ``shoslif-incremental``)."""
        X, y, labels = self._data(samples)
        if hasattr(self, "tree_"):
            X = np.concatenate([self.tree_.X_, X])
            y = np.concatenate([self.tree_.y_, y])
            labels = np.concatenate([self.labels_, labels])
        return self._fit_arrays(X, y, labels)

    def act(self, image: np.ndarray) -> Command:
        self._check_fitted("tree_")
        out = self.tree_.predict_one(self.features(image))
        return Command(float(out[0]), float(max(out[1], 0.0)))

    def learning_stats(self) -> dict[str, Any]:
        """The tree's figures (nodes and leaves per level, depth, memory)."""
        return self.tree_.tree_.stats() if hasattr(self, "tree_") else {}

    def retrieve(self, image: np.ndarray, k: int | None = None):
        """(sample indices, distances) of the retrieved samples for one image."""
        self._check_fitted("tree_")
        return self.tree_.retrieve(self.features(image), k=k)

    # ------------------------------------------------------------------ persistence
    def save(self, path) -> None:
        self._check_fitted("tree_")
        arrays = {f"tree.{k}": v for k, v in self.tree_.state_arrays().items()}
        arrays["labels"] = self.labels_
        self._save(
            path,
            arrays,
            {
                "tree_params": self.tree_.json_params(),
                "single_output": bool(self.tree_.single_output_),
            },
        )

    @classmethod
    def load(cls, path) -> SHOSLIFAgent:
        agent, header, arrays = cls._open(path)
        tree_arrays = {k[5:]: v for k, v in arrays.items() if k.startswith("tree.")}
        agent._load_tree(path, RPTRegressor, header, tree_arrays)
        labels = arrays.get("labels")
        if labels is None or labels.ndim == 0 or len(labels) != len(agent.tree_.X_):
            raise ModelFormatError(f"{path}: labels missing or not one per sample")
        agent.labels_ = labels
        agent._check_input_size(path)
        return agent


class MEFAgent(SHOSLIFAgent):
    name = "shoslif-mef"
    summary = "stateless SHOSLIF-N, MEF tree with an MDF root (chapter 2, Table 2.1)"
    default_feature = "mef"
    default_root = "mdf"


class MDFAgent(SHOSLIFAgent):
    name = "shoslif-mdf"
    summary = "stateless SHOSLIF-N, MDF tree (chapter 2)"


class OnlineTreeAgent(ImageAgent):
    """An agent whose model is one on-line tree in ``tree_``, taught frame by frame (the
    :class:`~shoslif_sim.protocols.OnlineLearner` protocol); the file holds the tree's state
    (plus ``_extra_arrays``)."""

    capabilities = frozenset({"datasets", "teaching"})

    @classmethod
    def _tree_class(cls):
        raise NotImplementedError

    def _extra_arrays(self) -> dict[str, np.ndarray]:
        return {}

    def _load_extra(self, arrays: dict[str, np.ndarray]) -> None:
        pass

    def _start_tree(self, tree, image, n_features: int) -> None:
        """Begin learning: the empty tree, and the images' shape fixed by the first one."""
        img = self.check_image(image)
        self.image_shape_ = tuple(int(v) for v in img.shape)
        tree.start(n_features, 2)
        self.tree_ = tree
        self.__dict__.pop("places_", None)  # a new tree's samples have no places yet

    @staticmethod
    def _kind(kind: str) -> str:
        if kind not in FRAME_KINDS:
            raise ValueError(f"unknown frame kind {kind!r}; expected one of {FRAME_KINDS}")
        return kind

    def end_drive(self) -> None:
        """Nothing carries over from one drive to the next."""

    @property
    def n_learned(self) -> int:
        return int(self.tree_.n_) if hasattr(self, "tree_") else 0

    def remember_places(self, places) -> None:
        """Where each learned sample was taught (:class:`~.protocols.PlaceAware`): one row of
        :data:`~.protocols.PLACE_COLUMNS` per sample, in learning order.  Teaching gives it;
        the model file keeps it while it covers every sample."""
        self.places_ = _checked_places(places, self.n_learned)

    def sample_places(self, indices) -> np.ndarray | None:
        """The places of learned samples ``indices`` (rows of
        :data:`~.protocols.PLACE_COLUMNS`); None when they are not known for every sample
        (never taught, or learned since from a dataset)."""
        p = getattr(self, "places_", None)
        if p is None or len(p) != self.n_learned:
            return None
        return p[np.asarray(indices, dtype=np.int64)]

    @property
    def n_seen(self) -> int:
        return int(self.tree_.n_seen_) if hasattr(self, "tree_") else 0

    def learning_stats(self) -> dict[str, Any]:
        return self.tree_.stats() if hasattr(self, "tree_") else {}

    @property
    def learning_times_ms(self) -> list[float]:
        """The time each learned sample took to learn (Figs. 3.8, 4.13)."""
        return list(self.tree_.times_ms_) if hasattr(self, "tree_") else []

    def save(self, path) -> None:
        if not hasattr(self, "tree_"):
            raise not_fitted(f"{self.name} agent has learned nothing; nothing to save")
        t = self.tree_
        p = self.sample_places(np.arange(self.n_learned))
        places = {} if p is None else {"places": p}
        self._save(
            path,
            {**t.state_arrays(), **self._extra_arrays(), **places},
            {"tree_params": t.json_params(), "seen": int(t.n_seen_), "single_output": False},
        )

    @classmethod
    def load(cls, path):
        agent, header, arrays = cls._open(path)
        agent._load_tree(path, cls._tree_class(), header, arrays)
        agent._load_extra(arrays)
        agent._check_input_size(path)
        if "places" in arrays:
            try:
                agent.remember_places(arrays["places"])
            except ValueError as exc:
                raise ModelFormatError(f"{path}: places refused ({exc})") from None
        return agent


def _checked_places(places, n: int) -> np.ndarray:
    """``places`` as a float64 ``(n, 6)`` array of :data:`~.protocols.PLACE_COLUMNS`, every
    row checked: finite, a round that is a count, a kind that indexes FRAME_KINDS."""
    p = np.asarray(places)
    if p.dtype.kind not in "fiu" or p.shape != (n, len(PLACE_COLUMNS)):
        raise ValueError(
            f"expected {n} rows of {len(PLACE_COLUMNS)} numbers {PLACE_COLUMNS}; "
            f"got {p.dtype.str} {list(p.shape)}"
        )
    p = p.astype(np.float64)
    rnd, kind = p[:, 0], p[:, 1]
    if not np.isfinite(p).all():
        raise ValueError("a place is not finite")
    if np.any(rnd < 0) or np.any(rnd != np.round(rnd)):
        raise ValueError("a round is not a count (0, 1, ...)")
    if np.any(kind != np.round(kind)) or np.any(kind < 0) or np.any(kind >= len(FRAME_KINDS)):
        raise ValueError(f"a kind is not an index into {FRAME_KINDS}")
    return p


class IncrementalAgent(OnlineTreeAgent):
    """SHOSLIF-N learning on-line (chapter 3): every frame is learned or rejected on the fly.

    A frame is rejected when the retrieved heading is within ``tolerance_deg`` of the
    teacher's (the speed counts ``speed_weight`` degrees per m/s).  ``k`` is the number P of
    competitive paths used when driving.
    """

    name = "shoslif-incremental"
    summary = "SHOSLIF-N learning on-line with the incremental tree, ILA0/1/2 (chapter 3)"

    def __init__(
        self,
        P1: int = 50,
        P2: int = 10,
        variant: str = "ila2",
        tolerance_deg: float = 2.0,
        speed_weight: float = 10.0,
        k: int = 1,
        view: str = "global",
        normalize: str = "zscore",
        random_state: int = 0,
    ):
        self.P1 = P1
        self.P2 = P2
        self.variant = variant
        self.tolerance_deg = tolerance_deg
        self.speed_weight = speed_weight
        self.k = k
        self.view = view
        self.normalize = normalize
        self.random_state = random_state

    def _new_tree(self):
        from .ila import IncrementalRPT

        return IncrementalRPT(
            P1=self.P1,
            P2=self.P2,
            variant=self.variant,
            tolerance=self.tolerance_deg,
            tolerance_weights=[1.0, self.speed_weight],
            k=1,  # learn or reject by the single path; driving retrieves over self.k paths
            interpolation="nearest",
            random_state=self.random_state,
        )

    def learn(self, image: np.ndarray, heading_correction_deg: float, speed_mps: float) -> bool:
        """Learn or reject one frame; True when it was learned."""
        x = self.features(image)
        if not hasattr(self, "tree_"):
            self._start_tree(self._new_tree(), image, x.shape[0])
        return self.tree_.learn_one(x, np.array([heading_correction_deg, speed_mps]))

    def learn_frame(
        self, image, prev_state, state, heading_correction_deg, speed_mps, kind="drive"
    ) -> int:
        """Learn or reject one frame (its states do not enter the stateless mapping)."""
        self._kind(kind)
        return int(self.learn(image, heading_correction_deg, speed_mps))

    def correction_needed(self, command, heading_correction_deg, speed_mps) -> bool:
        gap = np.hypot(
            command.heading_correction_deg - heading_correction_deg,
            float(self.speed_weight) * (command.speed_mps - speed_mps),
        )
        return bool(gap > float(self.tolerance_deg))

    def partial_fit(self, samples: SampleBatch) -> IncrementalAgent:
        self._learned_images(samples)
        for img, h, v in zip(samples.image, samples.heading_correction_deg, samples.speed_mps):
            self.learn(img, float(h), float(v))
        return self

    def fit(self, samples: SampleBatch) -> IncrementalAgent:
        for attr in ("tree_", "image_shape_"):
            self.__dict__.pop(attr, None)
        return self.partial_fit(samples)

    def act(self, image: np.ndarray) -> Command:
        if not hasattr(self, "tree_"):
            raise not_fitted(f"{self.name} agent has learned nothing yet")
        x = self.features(image)
        out = self.tree_.output(*self.tree_.retrieve(x, k=self.k))
        return Command(float(out[0]), float(max(out[1], 0.0)))

    @classmethod
    def _tree_class(cls):
        from .ila import IncrementalRPT

        return IncrementalRPT

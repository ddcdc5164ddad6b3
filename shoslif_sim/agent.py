"""The Agent protocol of DESIGN.md and the SHOSLIF-N agents over the recursive partition tree.

An agent maps one camera image to a Command.  ``SHOSLIFAgent`` preprocesses the image (the
global 30 x 40 view, normalised; thesis sections 2.6.6 and 3.5), retrieves it from an
:class:`~shoslif_sim.rpt.RPTRegressor` and answers with the stored control signal of the
retrieved samples (heading correction and speed: the thesis's control signal had a third part,
the step size, which at a fixed control rate is speed times the period).
"""

from __future__ import annotations

import inspect
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from .base import not_fitted
from .data import S, SampleBatch
from .features import bin_labels
from .io import ModelFormatError, from_params, load_model, save_model
from .preprocess import Preprocessor
from .rpt import RPTRegressor


class Command(NamedTuple):
    """Heading correction (deg, positive = left) and speed (m/s): DESIGN.md's Command."""

    heading_correction_deg: float
    speed_mps: float


@runtime_checkable
class Agent(Protocol):
    def fit(self, samples: SampleBatch) -> Agent: ...

    def partial_fit(self, samples: SampleBatch) -> Agent: ...

    def reset_state(self) -> None: ...

    def act(self, image: np.ndarray) -> Command: ...

    def save(self, path) -> None: ...

    @classmethod
    def load(cls, path) -> Agent: ...


def drive_labels(samples: SampleBatch, bin_width: float = 5.0) -> np.ndarray:
    """Hierarchical labels b1.b2 for MDF splits (section 2.4.4): b1 corridor (0) or not (1);
    b2 the heading class (bins of ``bin_width``) on straights, or 1000 + state elsewhere.
    With one image class per corner this is Table 2.1's labelling (5 heading classes and a
    corner class)."""
    state = samples.state.astype(np.int64)
    heading = bin_labels(samples.heading_correction_deg, bin_width)
    fine = np.where(state == S, heading, 1000 + state)
    return np.stack([(state != S).astype(np.int64), fine], axis=1)


class ImageAgent:
    """What the image agents share: scikit-learn-style parameters and the preprocessing."""

    KIND_PREFIX = "agent/"

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        names = [p for p in inspect.signature(type(self).__init__).parameters if p != "self"]
        return {n: getattr(self, n) for n in names}

    def set_params(self, **params) -> ImageAgent:
        valid = self.get_params()
        for k, v in params.items():
            if k not in valid:
                raise ValueError(
                    f"unknown parameter {k!r} for {self.name}; valid: {sorted(valid)}"
                )
            setattr(self, k, v)
        return self

    @property
    def preprocessor(self) -> Preprocessor:
        return Preprocessor(view=self.view, normalize=self.normalize)

    def features(self, image: np.ndarray) -> np.ndarray:
        return self.preprocessor.transform(np.asarray(image)[None])[0]

    def reset_state(self) -> None:
        """Stateless: nothing to reset at the start of a drive."""

    # the camera the agent learned from, e.g. {"fisheye": True, "fov_deg": 120}: an agent
    # sees only images like those it learned, so its model file keeps the camera and a drive
    # uses it unless told otherwise (``camera_``; absent: the env's default camera)
    def _camera_meta(self) -> dict[str, Any]:
        cam = getattr(self, "camera_", None)
        return {"camera": dict(cam)} if cam else {}

    def _load_camera(self, header: dict) -> None:
        cam = header["meta"].get("camera")
        if cam is not None and not isinstance(cam, dict):
            raise ModelFormatError(
                f"the model's camera must be a mapping of camera settings; "
                f"got {type(cam).__name__}"
            )
        if cam:
            self.camera_ = dict(cam)


class SHOSLIFAgent(ImageAgent):
    """Stateless SHOSLIF-N: image -> tree retrieval -> heading and speed.

    ``name`` is ``shoslif-mef`` (an MEF tree with an MDF root, as Table 2.1) or
    ``shoslif-mdf`` (an MDF tree).
    """

    def __init__(
        self,
        name: str = "shoslif-mdf",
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
        self.name = name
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
        feature = self.feature or ("mef" if self.name == "shoslif-mef" else "mdf")
        root = self.root_feature
        if root == "default":
            root = "mdf" if self.name == "shoslif-mef" else None
        return dict(
            feature=feature,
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
        if len(samples) == 0:
            raise ValueError("cannot fit an agent on an empty set of samples")
        X = self.preprocessor.transform(samples.image)
        y = np.stack([samples.heading_correction_deg, samples.speed_mps], axis=1)
        return X, y, drive_labels(samples, self.bin_width)

    def _fit_arrays(self, X, y, labels) -> SHOSLIFAgent:
        self.tree_ = RPTRegressor(**self._tree_params()).fit(X, y, labels=labels)
        self.labels_ = labels
        return self

    def fit(self, samples: SampleBatch) -> SHOSLIFAgent:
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
        if not hasattr(self, "tree_"):
            raise not_fitted(f"{self.name} agent is not fitted; call fit() first")
        out = self.tree_.predict_one(self.features(image))
        return Command(float(out[0]), float(max(out[1], 0.0)))

    def retrieve(self, image: np.ndarray, k: int | None = None):
        """(sample indices, distances) of the retrieved samples for one image."""
        return self.tree_.retrieve(self.features(image), k=k)

    # ------------------------------------------------------------------ persistence
    def save(self, path) -> None:
        if not hasattr(self, "tree_"):
            raise not_fitted(f"{self.name} agent is not fitted; nothing to save")
        arrays = {f"tree.{k}": v for k, v in self.tree_.state_arrays().items()}
        arrays["labels"] = self.labels_
        save_model(
            path,
            self.KIND_PREFIX + self.name,
            self.get_params(),
            arrays,
            {
                "tree_params": self.tree_.json_params(),
                "single_output": bool(self.tree_.single_output_),
                **self._camera_meta(),
            },
        )

    @classmethod
    def load(cls, path) -> SHOSLIFAgent:
        header, arrays = load_model(
            path, (cls.KIND_PREFIX + "shoslif-mef", cls.KIND_PREFIX + "shoslif-mdf")
        )
        agent = from_params(cls, header["params"], path)
        tree_arrays = {k[5:]: v for k, v in arrays.items() if k.startswith("tree.")}
        agent.tree_ = RPTRegressor.from_state(
            header["meta"]["tree_params"], tree_arrays, header["meta"]
        )
        agent.labels_ = arrays["labels"]
        agent._load_camera(header)
        return agent


class OnlineTreeAgent(ImageAgent):
    """An agent whose model is one on-line tree in ``tree_``; the file holds the tree's state
    (plus ``_extra_arrays``)."""

    @classmethod
    def _tree_class(cls):
        raise NotImplementedError

    def _extra_arrays(self) -> dict[str, np.ndarray]:
        return {}

    def _load_extra(self, arrays: dict[str, np.ndarray]) -> None:
        pass

    def save(self, path) -> None:
        if not hasattr(self, "tree_"):
            raise not_fitted(f"{self.name} agent has learned nothing; nothing to save")
        t = self.tree_
        save_model(
            path,
            self.KIND_PREFIX + self.name,
            self.get_params(),
            {**t.state_arrays(), **self._extra_arrays()},
            {
                "tree_params": t.json_params(),
                "seen": int(t.n_seen_),
                "single_output": False,
                **self._camera_meta(),
            },
        )

    @classmethod
    def load(cls, path):
        header, arrays = load_model(path, cls.KIND_PREFIX + cls.name)
        agent = from_params(cls, header["params"], path)
        agent.tree_ = cls._tree_class().from_state(
            header["meta"]["tree_params"], arrays, header["meta"]
        )
        agent._load_extra(arrays)
        agent._load_camera(header)
        return agent


class IncrementalAgent(OnlineTreeAgent):
    """SHOSLIF-N learning on-line (chapter 3): every frame is learned or rejected on the fly.

    A frame is rejected when the retrieved heading is within ``tolerance_deg`` of the
    teacher's (the speed counts ``speed_weight`` degrees per m/s).  ``k`` is the number P of
    competitive paths used when driving.
    """

    name = "shoslif-incremental"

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
            k=1,
            random_state=self.random_state,
        )

    def learn(self, image: np.ndarray, heading_correction_deg: float, speed_mps: float) -> bool:
        """Learn or reject one frame; True when it was learned."""
        if not hasattr(self, "tree_"):
            self.tree_ = self._new_tree()
            self.tree_._init(self.features(image).shape[0], 2)
            self.tree_.single_output_ = False
        return self.tree_.learn_one(
            self.features(image), np.array([heading_correction_deg, speed_mps])
        )

    def partial_fit(self, samples: SampleBatch) -> IncrementalAgent:
        for img, h, v in zip(samples.image, samples.heading_correction_deg, samples.speed_mps):
            self.learn(img, float(h), float(v))
        return self

    def fit(self, samples: SampleBatch) -> IncrementalAgent:
        if len(samples) == 0:
            raise ValueError("cannot fit an agent on an empty set of samples")
        self.__dict__.pop("tree_", None)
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

"""What the on-line trees share: scikit-learn's ``partial_fit``/``fit``/``predict`` over a
``learn_one`` that learns or rejects one sample, and depth-first node walks."""

from __future__ import annotations

import numpy as np

from .base import Estimator, check_X, check_y


class TreeNode:
    """What every node of an on-line tree answers from its ``samples`` and ``left`` fields."""

    @property
    def k(self) -> int:
        return len(self.samples)

    @property
    def is_leaf(self) -> bool:
        return self.left is None


class OnlineTree(Estimator):
    """Subclasses define ``_init(d, n_outputs)``, ``learn_one(x, c)``, ``retrieve(x)`` and
    ``output(idx, dist)``, and keep their root in ``root_``."""

    def start(self, n_features: int, n_outputs: int, single_output: bool = False):
        """An empty tree for samples of ``n_features`` inputs and ``n_outputs`` outputs, to be
        taught one sample at a time with ``learn_one``; returns the tree."""
        self._init(int(n_features), int(n_outputs))
        self.single_output_ = bool(single_output)
        return self

    def skip_one(self) -> None:
        """Count a sample seen and not learned (its learner decided it was known)."""
        self.n_seen_ += 1

    def partial_fit(self, X, y):
        X = check_X(X, estimator=self, dtype=np.float64)
        y = check_y(y, len(X))
        y2 = y[:, None] if y.ndim == 1 else y
        if not hasattr(self, "root_"):
            self._init(X.shape[1], y2.shape[1])
            self.single_output_ = y.ndim == 1
        elif X.shape[1] != self.n_features_in_:
            raise ValueError(
                f"X has {X.shape[1]} features, but {type(self).__name__} is "
                f"expecting {self.n_features_in_} features as input."
            )
        elif y2.shape[1] != self.n_outputs_:
            raise ValueError(f"y has {y2.shape[1]} outputs; the model learned {self.n_outputs_}")
        for x, c in zip(X, y2):
            self.learn_one(x, c)
        return self

    def fit(self, X, y):
        """Learn the samples in order, from an empty tree."""
        for attr in ("root_", "n_features_in_"):
            self.__dict__.pop(attr, None)
        return self.partial_fit(X, y)

    def predict(self, X) -> np.ndarray:
        self._check_fitted()
        X = check_X(X, estimator=self, dtype=np.float64)
        if X.shape[1] != self.n_features_in_:
            raise ValueError(
                f"X has {X.shape[1]} features, but {type(self).__name__} is "
                f"expecting {self.n_features_in_} features as input."
            )
        out = np.array([self.output(*self.retrieve(x)) for x in X])
        return out[:, 0] if self.single_output_ else out

    def nodes(self):
        """Every node, depth-first (left before right)."""
        stack = [self.root_]
        while stack:
            n = stack.pop()
            yield n
            if not n.is_leaf:
                stack.extend([n.right, n.left])

    def json_params(self) -> dict:
        """The parameters as JSON values (for the model file's header)."""
        p = self.get_params(deep=False)
        if p.get("tolerance_weights") is not None:
            p["tolerance_weights"] = [float(v) for v in p["tolerance_weights"]]
        if not (p["random_state"] is None or isinstance(p["random_state"], (int, np.integer))):
            p["random_state"] = None
        return p

"""What the on-line trees share: scikit-learn's ``partial_fit``/``fit``/``predict`` over a
``learn_one`` that learns or rejects one sample, and depth-first node walks."""

from __future__ import annotations

import numpy as np

from .base import Estimator, check_X, check_y
from .io import state_array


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


def check_flat_tree(a: dict[str, np.ndarray], meta: dict, per_node: tuple[str, ...],
                    vectors: tuple[str, ...], series: tuple[str, ...] = ("times_ms",),
                    count: str = "count") -> int:  # fmt: skip
    """Refuse (``ValueError`` naming the array) an on-line tree's saved arrays that would not
    make a tree: ``X`` and ``y`` finite with one row per sample; ``left``, ``right`` and every
    ``per_node`` array one entry per node, every ``vectors`` array one finite row of ``d``
    per node; every node but the root the child of exactly one node that comes before it
    (so every walk ends); each node's ``count`` of ``samples`` in range and every sample
    index one of ``X``'s rows; every ``series`` array a vector; ``meta`` with the samples
    seen and the output's kind. Returns the number of nodes."""
    for k in ("seen", "single_output"):
        if k not in meta:
            raise ValueError(f"meta.{k} is missing")
    for k in series:
        if k not in a or a[k].ndim != 1:
            raise ValueError(f"{k} is missing or not a vector")
    missing = [k for k in ("X", "y", "left", "right", "samples", count, *per_node, *vectors)
               if k not in a]  # fmt: skip
    if missing:
        raise ValueError(f"arrays {missing} are missing")
    X = state_array(a, "X", (None, None))
    state_array(a, "y", (len(X), None))
    left, right = a["left"], a["right"]
    if left.ndim != 1 or len(left) < 1 or left.dtype.kind not in "iu":
        raise ValueError("left: not one integer per node")
    n = len(left)
    for k in ("right", count, *per_node):
        if a[k].ndim != 1 or len(a[k]) != n:
            raise ValueError(f"{k} has shape {list(a[k].shape)}; expected [{n}] (one per node)")
    for k in ("right", count, "samples"):
        if a[k].dtype.kind not in "iu":
            raise ValueError(f"{k} is {a[k].dtype}; expected integers")
    for k in vectors:
        v = a[k]
        if v.shape != (n, X.shape[1]) or v.dtype.kind not in "fiu" or not np.all(np.isfinite(v)):
            raise ValueError(f"{k} is {v.dtype} {list(v.shape)}; expected finite [{n}, "
                             f"{X.shape[1]}]")  # fmt: skip
    leaf = left < 0
    if np.any(leaf != (right < 0)):
        raise ValueError("right: a node has one child")
    nodes = np.arange(n)
    kids = np.concatenate([left[~leaf], right[~leaf]])
    if (np.any(left[~leaf] <= nodes[~leaf]) or np.any(right[~leaf] <= nodes[~leaf])
            or not np.array_equal(np.sort(kids), np.arange(1, n))):  # fmt: skip
        raise ValueError("left/right: not a tree (a child out of range, before its parent, "
                         "shared or missing)")  # fmt: skip
    c, samples = a[count], a["samples"]
    if np.any(c < 0) or int(c.sum()) != len(samples):
        raise ValueError(f"{count}: the nodes' sample counts do not add up to samples")
    if samples.ndim != 1 or np.any(samples < 0) or np.any(samples >= len(X)):
        raise ValueError("samples: a sample index out of range")
    return n

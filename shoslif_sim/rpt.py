"""The recursive partition tree (RPT) of SHOSLIF-N (thesis chapter 2).

Batch construction (pseudo-code of sections 2.4.3-2.4.4): at each node at most ``q`` samples
(a seeded random subset) give the node's feature, its most expressive feature (MEF) or most
discriminating feature (MDF, via the DKL projection); the samples whose projection is below the
mean projection of that subset go to the left child, the others to the right.  An MEF tree
stops at one sample per leaf, an MDF tree when a node's samples share one deepest label; the
thesis's "MEF tree" of Table 2.1 uses an MDF split at the root (``root_feature="mdf"``).

Retrieval (section 2.2.6): the single-path search, or the k competitive leaves of Definition
5 (at each level, the k nodes whose centres are nearest among the children of the previous
competitors and the competitors that are leaves already); then the nearest-neighbour
approximator, or distance-weighted interpolation with weights
``alpha ** (-||X - X_i|| / (eps + ||X - X_1||))`` over the k exact nearest neighbours (KNDB,
Definition 3) or over the k competitive leaves (KCDB, Definition 6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _kernels as K
from .base import Estimator, check_random_state, check_X, check_y
from .features import bin_labels, dkl, dominant_mef, hierarchical_labels, kmeans
from .io import state_array

FEATURES = ("mef", "mdf")


@dataclass
class Tree:
    """The tree as flat arrays (node 0 is the root; a leaf has ``left == -1``)."""

    left: np.ndarray  # (nodes,) int64
    right: np.ndarray  # (nodes,) int64
    depth: np.ndarray  # (nodes,) int64
    proj_row: np.ndarray  # (nodes,) int64: row of ``proj`` for internal nodes, else -1
    thr: np.ndarray  # (nodes,) float64: split threshold on the projection
    feature: np.ndarray  # (nodes,) int8: 0 MEF, 1 MDF, -1 leaf
    size: np.ndarray  # (nodes,) int64: samples that reached the node
    proj: np.ndarray  # (internal, d) float32 unit split directions
    centers: np.ndarray  # (nodes, d) float32: mean of the node's samples
    node_leaf: np.ndarray  # (nodes,) int64: leaf number, or -1
    leaf_start: np.ndarray  # (leaves,) int64 into leaf_samples
    leaf_count: np.ndarray  # (leaves,) int64
    leaf_samples: np.ndarray  # (n,) int64

    ARRAYS = (
        "left",
        "right",
        "depth",
        "proj_row",
        "thr",
        "feature",
        "size",
        "proj",
        "centers",
        "node_leaf",
        "leaf_start",
        "leaf_count",
        "leaf_samples",
    )

    @property
    def n_nodes(self) -> int:
        return len(self.left)

    @property
    def n_leaves(self) -> int:
        return len(self.leaf_start)

    def stats(self) -> dict:
        """Nodes and leaves per level, depth and memory (as Table 2.1 counts them)."""
        levels = int(self.depth.max()) + 1 if self.n_nodes else 0
        nodes = np.bincount(self.depth, minlength=levels)
        leaves = np.bincount(self.depth[self.left < 0], minlength=levels)
        mem = sum(getattr(self, a).nbytes for a in self.ARRAYS)
        return {
            "nodes": int(self.n_nodes),
            "leaves": int(self.n_leaves),
            "depth": levels - 1,
            "nodes_per_level": nodes.tolist(),
            "leaves_per_level": leaves.tolist(),
            "mdf_nodes": int((self.feature == 1).sum()),
            "mef_nodes": int((self.feature == 0).sum()),
            "memory_bytes": int(mem),
        }

    INT_ARRAYS = ("left", "right", "depth", "proj_row", "feature", "size", "node_leaf",
                  "leaf_start", "leaf_count", "leaf_samples")  # fmt: skip

    def check(self, n_samples: int, n_features: int) -> None:
        """Refuse (``ValueError`` naming the array) a tree that retrieval could not walk
        safely: every child, projection row, leaf number and sample index in range, children
        after their parents (so every descent ends), splits and centres finite. A tree read
        from a file goes through this before any kernel indexes with it."""
        n = len(self.left) if np.ndim(self.left) == 1 else -1
        for a in self.ARRAYS:
            v = getattr(self, a)
            if not isinstance(v, np.ndarray):
                raise ValueError(f"tree.{a} is not an array")
            want = 2 if a in ("proj", "centers") else 1
            if v.ndim != want:
                raise ValueError(f"tree.{a} has {v.ndim} dimensions; expected {want}")
            if a in self.INT_ARRAYS and v.dtype.kind not in "iu":
                raise ValueError(f"tree.{a} is {v.dtype}; expected integers")
        if n < 1:
            raise ValueError("tree.left: a tree has at least its root")
        for a in ("right", "depth", "proj_row", "thr", "feature", "size", "node_leaf"):
            if len(getattr(self, a)) != n:
                raise ValueError(f"tree.{a} has {len(getattr(self, a))} entries; tree.left {n}")
        if self.centers.shape != (n, n_features):
            raise ValueError(f"tree.centers is {list(self.centers.shape)}; expected [{n}, "
                             f"{n_features}]")  # fmt: skip
        if self.proj.shape[1:] != (n_features,):
            raise ValueError(f"tree.proj is {list(self.proj.shape)}; expected [*, {n_features}]")
        nodes = np.arange(n)
        leaf = self.left < 0
        if np.any(leaf != (self.right < 0)):
            raise ValueError("tree.right: a node has one child")
        inner = ~leaf
        for a in ("left", "right"):
            c = getattr(self, a)[inner]
            if np.any(c <= nodes[inner]) or np.any(c >= n):
                raise ValueError(f"tree.{a}: a child index out of range (or before its parent)")
        pr = self.proj_row[inner]
        if np.any(pr < 0) or np.any(pr >= len(self.proj)):
            raise ValueError("tree.proj_row: a row out of range")
        n_leaves = len(self.leaf_start)
        if len(self.leaf_count) != n_leaves:
            raise ValueError("tree.leaf_count: not one per leaf")
        nl = self.node_leaf[leaf]
        if np.any(nl < 0) or np.any(nl >= n_leaves):
            raise ValueError("tree.node_leaf: a leaf number out of range")
        m = len(self.leaf_samples)
        if (np.any(self.leaf_start < 0) or np.any(self.leaf_count < 1)
                or np.any(self.leaf_start + self.leaf_count > m)):  # fmt: skip
            raise ValueError("tree.leaf_start/leaf_count: a leaf's samples out of range")
        if np.any(self.leaf_samples < 0) or np.any(self.leaf_samples >= n_samples):
            raise ValueError("tree.leaf_samples: a sample index out of range")
        for a in ("thr", "proj", "centers"):
            if not np.all(np.isfinite(getattr(self, a))):
                raise ValueError(f"tree.{a}: not finite")


def build_tree(
    X: np.ndarray,
    labels: np.ndarray | None,
    feature: str = "mef",
    root_feature: str | None = None,
    q: int = 64,
    threshold: str = "mean",
    tau: float = 0.05,
    max_depth: int = 512,
    rng: np.random.Generator | None = None,
) -> Tree:
    """Build an RPT over the rows of X (float32, n x d).

    ``labels`` (n, t) are the hierarchical class labels the MDF splits use (column
    ``min(level, t - 1)`` at a level); an MDF node stops when its samples share one deepest
    label (column t - 1).  Without labels an MDF split falls back to an MEF split.
    """
    if feature not in FEATURES or (root_feature is not None and root_feature not in FEATURES):
        raise ValueError(f"feature must be one of {FEATURES}; got {feature!r}/{root_feature!r}")
    if threshold not in ("mean", "median"):
        raise ValueError(f"threshold must be 'mean' or 'median'; got {threshold!r}")
    rng = rng if rng is not None else np.random.default_rng(0)
    X = np.ascontiguousarray(X, dtype=np.float32)
    n, d = X.shape
    t = labels.shape[1] if labels is not None else 0
    left, right, depth, proj_row, thr, feat, size = [], [], [], [], [], [], []
    centers: list[np.ndarray] = []
    projs: list[np.ndarray] = []
    leaves: list[np.ndarray] = []
    node_leaf: list[int] = []

    def new_node(dep: int) -> int:
        for lst, v in (
            (left, -1),
            (right, -1),
            (depth, dep),
            (proj_row, -1),
            (thr, 0.0),
            (feat, -1),
            (size, 0),
            (node_leaf, -1),
        ):
            lst.append(v)
        centers.append(None)
        return len(left) - 1

    root = new_node(0)
    stack = [(root, np.arange(n, dtype=np.int64))]
    while stack:
        node, idx = stack.pop()
        dep = depth[node]
        kind = root_feature if (dep == 0 and root_feature) else feature
        if kind == "mef" and len(idx) <= q and len(idx) > 1:
            _splice_subtree(
                K.mef_subtree(X, idx, dep, max_depth, 500, threshold == "median"),
                node,
                left,
                right,
                depth,
                proj_row,
                thr,
                feat,
                size,
                centers,
                projs,
                leaves,
                node_leaf,
            )
            continue
        Xi = X[idx]
        centers[node] = Xi.mean(axis=0, dtype=np.float64).astype(np.float32)
        size[node] = len(idx)
        deepest = labels[idx, t - 1] if t else None
        stop = len(idx) <= 1 or dep >= max_depth
        if kind == "mdf" and deepest is not None and np.all(deepest == deepest[0]):
            stop = True
        split = None if stop else _split(X, Xi, idx, labels, kind, dep, q, threshold, tau, rng)
        if split is None:
            node_leaf[node] = len(leaves)
            leaves.append(idx)
            continue
        v, th, used, go_left = split
        proj_row[node] = len(projs)
        projs.append(v)
        thr[node] = th
        feat[node] = 0 if used == "mef" else 1
        a, b = new_node(dep + 1), new_node(dep + 1)
        left[node], right[node] = a, b
        stack.append((b, idx[~go_left]))
        stack.append((a, idx[go_left]))
    starts = np.cumsum([0] + [len(x) for x in leaves[:-1]]).astype(np.int64)
    return Tree(
        np.array(left, np.int64),
        np.array(right, np.int64),
        np.array(depth, np.int64),
        np.array(proj_row, np.int64),
        np.array(thr, np.float64),
        np.array(feat, np.int8),
        np.array(size, np.int64),
        np.array(projs, np.float32).reshape(len(projs), d),
        np.array(centers, np.float32).reshape(len(centers), d),
        np.array(node_leaf, np.int64),
        starts,
        np.array([len(x) for x in leaves], np.int64),
        np.concatenate(leaves).astype(np.int64) if leaves else np.zeros(0, np.int64),
    )


def _splice_subtree(
    sub, node, left, right, depth, proj_row, thr, feat, size, centers, projs, leaves, node_leaf
) -> None:
    """Graft a subtree grown by the compiled builder onto ``node`` (its local root)."""
    (l_, r_, d_, s_, t_, p_, pr_, c_, nl_, ls_, lc_, lsm_, nn) = sub
    base = len(left) - 1  # local node 0 is ``node`` itself
    ids = np.arange(nn)
    glob = np.where(ids == 0, node, base + ids)
    proj0, leaf0 = len(projs), len(leaves)
    for j in range(nn):
        g = int(glob[j])
        if j > 0:
            for lst in (left, right, depth, proj_row, thr, feat, size, node_leaf):
                lst.append(0)
            centers.append(None)
        left[g] = int(glob[l_[j]]) if l_[j] >= 0 else -1
        right[g] = int(glob[r_[j]]) if r_[j] >= 0 else -1
        depth[g] = int(d_[j])
        size[g] = int(s_[j])
        thr[g] = float(t_[j])
        proj_row[g] = proj0 + int(pr_[j]) if pr_[j] >= 0 else -1
        feat[g] = 0 if l_[j] >= 0 else -1
        node_leaf[g] = leaf0 + int(nl_[j]) if nl_[j] >= 0 else -1
        centers[g] = c_[j]
    projs.extend(p_)
    for a, c in zip(ls_, lc_):
        leaves.append(lsm_[a : a + c])


def _split(X, Xi, idx, labels, kind, dep, q, threshold, tau, rng):
    """(direction, threshold, feature used, mask of the left child) or None if unsplittable."""
    m = len(idx)
    sub = np.arange(m) if m <= q else np.sort(rng.choice(m, q, replace=False))
    Xs = Xi[sub]
    used = kind
    v = None
    if kind == "mdf" and labels is not None:
        lab = labels[idx[sub], min(dep, labels.shape[1] - 1)]
        D = dkl(Xs, lab, tau=tau, n_components=1)
        if D is not None and np.linalg.norm(D.directions[:, 0]) > 0:
            v = D.directions[:, 0]
    if v is None:
        used = "mef"
        _, v = dominant_mef(Xs)
        if not np.any(v):
            return None  # all samples identical along every direction
    v = np.ascontiguousarray(v, dtype=np.float32)
    p = K.project_rows(X, idx, v)  # the same arithmetic as at query time
    ps = p[sub]
    th = float(ps.mean()) if threshold == "mean" else float(np.median(ps))
    go_left = p < th
    if go_left.all() or not go_left.any():
        th = float(np.median(p))  # a subset can miss the spread: use all samples
        go_left = p < th
        if go_left.all() or not go_left.any():
            return None
    return v, th, used, go_left


def kndb_weights(dist: np.ndarray, alpha: float, eps: float) -> np.ndarray:
    """Definition 3: w_i = alpha ** (-||X - X_i|| / (eps + ||X - X_1||)), nearest first.

    Returned divided by w_1 (computed in log space), which leaves the interpolation unchanged
    and cannot overflow when a training sample is its own nearest neighbour (||X - X_1|| = 0).
    """
    d = np.asarray(dist, dtype=np.float64)
    r = d / (eps + d[..., :1])
    return np.exp(-(r - r[..., :1]) * np.log(alpha))


class RPTRegressor(Estimator):
    """SHOSLIF-N's recursive partition tree as a scikit-learn regressor over feature vectors.

    Parameters
    ----------
    feature : 'mef' or 'mdf'
        The split feature of the inner nodes.
    root_feature : None, 'mef' or 'mdf'
        A different feature for the root (the thesis's MEF tree used an MDF root).
    q : int
        At most this many samples (a seeded random subset) compute a node's feature.
    threshold : 'mean' or 'median'
        Split at the mean projection of the subset (the thesis) or at its median.
    tau : float
        Variation criterion (2.5) for the MEF dimension inside the DKL projection.
    k : int
        Competitive paths (tree search) or neighbours (exact search), interpolated by
        distance (KCDB / KNDB, section 2.2.6).  The default 8 is about as accurate as exact
        8-nearest-neighbour regression; ``k = 1`` is the thesis's single path (chapter 2's
        tables and figures use it).
    search : 'tree' or 'exact'
        Down the tree (single path when k == 1, else the k competitive leaves), or a flat
        exact search over all samples (the NN / KNDB approximators).
    interpolation : 'distance' or 'nearest'
        Distance-weighted interpolation of the k candidates (KNDB / KCDB) or the nearest one.
    kndb_alpha, eps : float
        alpha and epsilon of the weighting function of Definition 3 (alpha = 10: a candidate
        twice as far as the nearest weighs a tenth as much).
    labels : 'bin' or 'cluster'
        Class labels for the MDF splits when none are given to ``fit``: bins of output
        ``label_output`` of width ``bin_width``, or k-means clusters of the outputs.
    """

    def __init__(
        self,
        feature="mef",
        root_feature=None,
        q=64,
        threshold="mean",
        tau=0.05,
        k=8,
        search="tree",
        interpolation="distance",
        kndb_alpha=10.0,
        eps=1e-6,
        labels="bin",
        bin_width=5.0,
        n_clusters=8,
        label_output=0,
        max_depth=512,
        random_state=0,
    ):
        self.feature = feature
        self.root_feature = root_feature
        self.q = q
        self.threshold = threshold
        self.tau = tau
        self.k = k
        self.search = search
        self.interpolation = interpolation
        self.kndb_alpha = kndb_alpha
        self.eps = eps
        self.labels = labels
        self.bin_width = bin_width
        self.n_clusters = n_clusters
        self.label_output = label_output
        self.max_depth = max_depth
        self.random_state = random_state

    # ------------------------------------------------------------------ fitting
    def _class_labels(self, y2: np.ndarray, rng) -> np.ndarray:
        if self.labels == "bin":
            col = min(int(self.label_output), y2.shape[1] - 1)
            return bin_labels(y2[:, col], float(self.bin_width))
        if self.labels == "cluster":
            return kmeans(y2, int(self.n_clusters), seed=rng)
        raise ValueError(f"labels must be 'bin' or 'cluster'; got {self.labels!r}")

    def fit(self, X, y, labels=None):
        """Build the tree from samples X (n, d) with outputs y (n,) or (n, outputs).

        ``labels`` (optional): class labels for the MDF splits, 1-D, (n, levels) or strings
        like "1.3" (hierarchical, section 2.4.4); otherwise they come from y.
        """
        self._validate_params()
        X = check_X(X, estimator=self)
        y = check_y(y, len(X))
        rng = check_random_state(self.random_state)
        y2 = y[:, None] if y.ndim == 1 else y
        needs_labels = "mdf" in (self.feature, self.root_feature)
        lab = None
        if labels is not None:
            lab = hierarchical_labels(labels)
            if len(lab) != len(X):
                raise ValueError(f"labels has {len(lab)} rows, X has {len(X)}")
        elif needs_labels:
            lab = self._class_labels(y2, rng)[:, None]
        self.tree_ = build_tree(
            X,
            lab,
            self.feature,
            self.root_feature,
            int(self.q),
            self.threshold,
            float(self.tau),
            int(self.max_depth),
            rng,
        )
        self.X_ = X
        self.y_ = y2
        self.single_output_ = y.ndim == 1
        self.class_labels_ = lab
        self.n_features_in_ = X.shape[1]
        self.sqnorm_ = (X.astype(np.float64) ** 2).sum(1)
        return self

    def _validate_params(self):
        checks = [
            (self.feature in FEATURES, "feature", FEATURES),
            (self.root_feature in (None, *FEATURES), "root_feature", (None, *FEATURES)),
            (self.search in ("tree", "exact"), "search", ("tree", "exact")),
            (
                self.interpolation in ("distance", "nearest"),
                "interpolation",
                ("distance", "nearest"),
            ),
            (self.threshold in ("mean", "median"), "threshold", ("mean", "median")),
        ]
        for ok, name, allowed in checks:
            if not ok:
                raise ValueError(f"{name}={getattr(self, name)!r}; expected one of {allowed}")
        if int(self.k) < 1 or int(self.q) < 2:
            raise ValueError(f"k must be >= 1 and q >= 2; got k={self.k}, q={self.q}")
        if not float(self.kndb_alpha) > 1.0:
            raise ValueError(
                f"kndb_alpha must be > 1 (weights fall with distance); got {self.kndb_alpha}"
            )

    # ------------------------------------------------------------------ retrieval
    def _checked(self, X) -> np.ndarray:
        self._check_fitted()
        X = check_X(X, estimator=self)
        if X.shape[1] != self.n_features_in_:
            raise ValueError(
                f"X has {X.shape[1]} features, but {type(self).__name__} is "
                f"expecting {self.n_features_in_} features as input."
            )
        return X

    def retrieve(
        self, x: np.ndarray, k: int | None = None, search: str | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Candidate samples for one query vector: (indices, distances), nearest first.

        The lean path a robot uses once per frame (no input validation beyond the shape).
        """
        k = int(self.k if k is None else k)
        search = self.search if search is None else search
        x = np.ascontiguousarray(x, dtype=np.float32)
        t = self.tree_
        if search == "exact":
            d2 = self.sqnorm_ - 2.0 * (self.X_ @ x).astype(np.float64) + float(x @ x)
            kk = min(k, len(d2))
            idx = np.argpartition(d2, kk - 1)[:kk] if kk < len(d2) else np.arange(len(d2))
            idx = idx[np.argsort(d2[idx], kind="stable")]
            return idx, np.sqrt(np.maximum(d2[idx], 0.0))
        if k == 1:
            s, d2 = K.descend(
                x,
                t.proj,
                t.thr,
                t.proj_row,
                t.left,
                t.right,
                self.X_,
                t.leaf_start,
                t.leaf_count,
                t.leaf_samples,
                t.node_leaf,
            )
            return np.array([s]), np.array([np.sqrt(d2)])
        leaves = K.competitive(x, k, t.centers, t.left, t.right)
        idx, d2 = K.leaf_candidates(
            x, leaves, self.X_, t.leaf_start, t.leaf_count, t.leaf_samples, t.node_leaf
        )
        order = np.argsort(d2, kind="stable")
        return idx[order], np.sqrt(d2[order])

    def interpolate(self, idx: np.ndarray, dist: np.ndarray) -> np.ndarray:
        """The approximator's output from the candidates (nearest first)."""
        if self.interpolation == "nearest" or len(idx) == 1:
            return self.y_[idx[0]]
        w = kndb_weights(dist, float(self.kndb_alpha), float(self.eps))
        return (w[:, None] * self.y_[idx]).sum(0) / w.sum()

    def predict_one(self, x: np.ndarray) -> np.ndarray:
        idx, dist = self.retrieve(x)
        return self.interpolate(idx, dist)

    def predict(self, X) -> np.ndarray:
        X = self._checked(X)
        out = np.array([self.predict_one(x) for x in X])
        return out[:, 0] if self.single_output_ else out

    def kneighbors(self, X, n_neighbors: int | None = None, return_distance: bool = True):
        """The candidates of each query: the exact k nearest neighbours (``search='exact'``)
        or the nearest sample of each of the k competitive leaves, padded with -1 / inf."""
        X = self._checked(X)
        k = int(self.k if n_neighbors is None else n_neighbors)
        idx = np.full((len(X), k), -1, np.int64)
        dist = np.full((len(X), k), np.inf)
        for i, x in enumerate(X):
            ii, dd = self.retrieve(x, k=k)
            idx[i, : len(ii)], dist[i, : len(dd)] = ii, dd
        return (dist, idx) if return_distance else idx

    # ------------------------------------------------------------------ persistence
    KIND = "rpt-regressor"

    def state_arrays(self) -> dict[str, np.ndarray]:
        """The learned state as named arrays (for the model file format)."""
        self._check_fitted()
        arrays = {f"tree.{a}": getattr(self.tree_, a) for a in Tree.ARRAYS}
        arrays.update({"X": self.X_, "y": self.y_})
        if self.class_labels_ is not None:
            arrays["class_labels"] = self.class_labels_
        return arrays

    def json_params(self) -> dict:
        p = self.get_params(deep=False)
        if not (p["random_state"] is None or isinstance(p["random_state"], (int, np.integer))):
            p["random_state"] = None
        return {k: (v.item() if isinstance(v, np.generic) else v) for k, v in p.items()}

    @classmethod
    def from_state(cls, params: dict, arrays: dict[str, np.ndarray], meta: dict):
        """The estimator of a model file's parameters and arrays, every one checked: the
        parameters as ``fit`` checks them, the samples finite and the tree walkable
        (:meth:`Tree.check`); ``ValueError`` naming the field otherwise."""
        est = cls(**params)
        est._validate_params()
        missing = [a for a in (*(f"tree.{a}" for a in Tree.ARRAYS), "X", "y") if a not in arrays]
        if missing:
            raise ValueError(f"arrays {missing} are missing")
        if "single_output" not in meta:
            raise ValueError("meta.single_output is missing")
        X, y = state_array(arrays, "X", (None, None)), arrays["y"]
        if y.ndim not in (1, 2) or len(y) != len(X) or y.dtype.kind not in "fiu":
            raise ValueError(f"y is {y.dtype} {list(y.shape)}; expected {len(X)} rows of numbers")
        est.tree_ = Tree(**{a: arrays[f"tree.{a}"] for a in Tree.ARRAYS})
        est.tree_.check(len(X), X.shape[1])
        est.X_ = np.ascontiguousarray(X, dtype=np.float32)
        est.y_ = y.astype(np.float64)
        est.y_ = est.y_[:, None] if est.y_.ndim == 1 else est.y_
        est.class_labels_ = arrays.get("class_labels")
        est.single_output_ = bool(meta["single_output"])
        est.n_features_in_ = est.X_.shape[1]
        est.sqnorm_ = (est.X_.astype(np.float64) ** 2).sum(1)
        return est

    def save(self, path) -> None:
        from .io import save_model

        save_model(
            path,
            self.KIND,
            self.json_params(),
            self.state_arrays(),
            {"single_output": bool(self.single_output_)},
        )

    @classmethod
    def load(cls, path) -> RPTRegressor:
        from .io import checked_state, load_model

        header, arrays = load_model(path, cls.KIND)
        return checked_state(path, cls, header, arrays)

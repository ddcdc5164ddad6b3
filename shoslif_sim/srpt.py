"""The stochastic recursive partition tree (SRPT) of thesis section 4.3.

Every node splits its samples at ``(x - m) . u < 0`` with m its mean and u an estimate of the
dominant eigenvector of its samples' covariance.  The estimate is updated sample by sample
without forming a covariance matrix:

* Oja and Karhunen's iteration (4.4)-(4.5): ``u <- u + mu_k A_k u``, ``u <- u / ||u||`` with
  ``A_k = x_k x_k^t`` (x centred, and divided by the running mean of ||x||^2 so that one
  learning rate fits any image scale) and ``mu_k = c / (k + k0)``, which meets Theorem 1's
  conditions (mu_k >= 0, sum mu_k = inf, sum mu_k^2 < inf);
* or CCIPCA (the candid covariance-free incremental PCA of the same group's later work):
  ``v_k = (k - 1 - l)/k v_{k-1} + (1 + l)/k x x^t v_{k-1} / ||v_{k-1}||`` with amnesia l.

When a sample enters a node, the node's mean and eigenvector change, so the node recomputes
which of its samples go to which child; each child then deletes the samples that left it,
inserts those that entered it and does the same for its own children (steps 1-5 of 4.3).  A
leaf with more than ``leaf_size`` samples splits (its first eigenvector from its samples by the
power method, then updated stochastically).  Every sample therefore sits in the leaf the
current splits send it to, and retrieves itself.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .base import check_random_state
from .eigen import power_method
from .online import OnlineTree, TreeNode, check_flat_tree
from .rpt import kndb_weights

UPDATES = ("oja", "ccipca")


@dataclass
class SNode(TreeNode):
    depth: int
    samples: list[int] = field(default_factory=list)
    sum: np.ndarray | None = None  # sum of the samples (the mean is sum / k)
    u: np.ndarray | None = None  # unit eigenvector estimate (internal nodes)
    v: np.ndarray | None = None  # CCIPCA's unnormalised estimate
    t: int = 0  # updates so far (the k of mu_k)
    scale: float = 1.0  # running mean of ||x - m||^2
    left: SNode | None = None
    right: SNode | None = None
    # caches for retrieval: the mean of the sum it was computed from (sum is replaced, never
    # changed in place), the leaf's samples dropped whenever they change (_add, _remove)
    _mean: np.ndarray | None = field(default=None, repr=False, compare=False)
    _mean_of: tuple | None = field(default=None, repr=False, compare=False)
    _block: np.ndarray | None = field(default=None, repr=False, compare=False)
    _sq: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def mean(self) -> np.ndarray:
        of = self._mean_of
        if self._mean is None or of[0] is not self.sum or of[1] != self.k:
            self._mean = self.sum / max(self.k, 1)
            self._mean_of = (self.sum, self.k)
        return self._mean

    def changed(self) -> None:
        self._mean = self._block = self._sq = None


class SRPTRegressor(OnlineTree):
    """Nearest-neighbour regression with the stochastic RPT (learns on-line, ``partial_fit``).

    ``tolerance`` (if not None): a new sample is rejected when the retrieved output is within
    it (``||(c - c_r) * tolerance_weights||``); None learns every sample.  ``k`` competitive
    paths are retrieved and their outputs interpolated by distance (``interpolation``); the
    default 8 is about as accurate as exact 8-nearest-neighbour regression, ``k = 1`` with
    ``"nearest"`` is the single path.
    """

    def __init__(
        self,
        leaf_size=8,
        update="oja",
        lr_c=2.0,
        lr_k0=10.0,
        amnesia=2.0,
        k=8,
        interpolation="distance",
        kndb_alpha=10.0,
        eps=1e-6,
        tolerance=None,
        tolerance_weights=None,
        init_power_iter=50,
        random_state=0,
    ):
        self.leaf_size = leaf_size
        self.update = update
        self.lr_c = lr_c
        self.lr_k0 = lr_k0
        self.amnesia = amnesia
        self.k = k
        self.interpolation = interpolation
        self.kndb_alpha = kndb_alpha
        self.eps = eps
        self.tolerance = tolerance
        self.tolerance_weights = tolerance_weights
        self.init_power_iter = init_power_iter
        self.random_state = random_state

    # ------------------------------------------------------------------ set-up
    def _init(self, d: int, n_out: int) -> None:
        if self.update not in UPDATES:
            raise ValueError(f"update={self.update!r}; expected one of {UPDATES}")
        if int(self.leaf_size) < 1 or int(self.k) < 1:
            raise ValueError(f"leaf_size and k must be >= 1; got {self.leaf_size}, {self.k}")
        if self.interpolation not in ("nearest", "distance"):
            raise ValueError(f"interpolation={self.interpolation!r}")
        self.rng_ = check_random_state(self.random_state)
        self.n_features_in_, self.n_outputs_ = d, n_out
        self.X_ = np.zeros((64, d))
        self.y_ = np.zeros((64, n_out))
        self.n_ = 0
        self.n_seen_ = 0
        self.root_ = SNode(depth=0)
        self.root_.sum = np.zeros(d)
        self._means = None
        w = self.tolerance_weights
        self.tw_ = np.ones(n_out) if w is None else np.asarray(w, dtype=np.float64)
        self.times_ms_: list[float] = []

    # ------------------------------------------------------------------ eigenvector updates
    def _mu(self, node: SNode) -> float:
        return float(self.lr_c) / (node.t + float(self.lr_k0))

    def _step(self, node: SNode, x: np.ndarray, sign: float) -> None:
        """One stochastic update of the node's eigenvector with sample x (sign -1: removal)."""
        if node.u is None:
            return
        xc = x - node.mean
        q = float(xc @ xc)
        node.scale += (q - node.scale) / max(node.t + 1, 1)
        if self.update == "oja":  # (4.4), (4.5)
            mu = sign * self._mu(node) / max(node.scale, 1e-12)
            u = node.u + mu * xc * float(xc @ node.u)
            nrm = np.linalg.norm(u)
            if nrm > 0:
                node.u = u / nrm
        else:  # CCIPCA
            n = node.t + 2.0
            amn = float(self.amnesia)
            v = node.v
            vn = np.linalg.norm(v)
            if vn > 0:
                w_old = (n - 1 - amn) / n
                w_new = (1 + amn) / n
                v = v + sign * (w_new * xc * float(xc @ v) / vn - (1 - w_old) * v)
                if np.linalg.norm(v) > 0:
                    node.v = v
                    node.u = v / np.linalg.norm(v)
        node.t += 1

    def _add(self, node: SNode, idxs: list[int]) -> None:
        for i in idxs:  # step 4: insert, update m and H
            node.samples.append(i)
            node.sum = node.sum + self.X_[i]
            node.changed()
            self._step(node, self.X_[i], +1.0)
        self._means = None  # every change of the partition passes here or in _remove

    def _remove(self, node: SNode, idxs: list[int]) -> None:
        if not idxs:
            return
        gone = set(idxs)
        node.samples = [s for s in node.samples if s not in gone]
        for i in idxs:  # step 3: delete, update m and H
            node.sum = node.sum - self.X_[i]
            node.changed()
            self._step(node, self.X_[i], -1.0)
        self._means = None

    # ------------------------------------------------------------------ partition upkeep
    def _sides(self, node: SNode) -> np.ndarray:
        U = self.X_[node.samples]
        return (U @ node.u) - float(node.mean @ node.u) < 0.0

    def _split_leaf(self, node: SNode) -> None:
        """A leaf grown past leaf_size: an initial eigenvector by the power method on the
        samples' Gram matrix, then two children."""
        U = self.X_[node.samples]
        C = U - U.mean(axis=0)
        w, _, _ = power_method(C @ C.T, max_iter=int(self.init_power_iter), rng=self.rng_)
        u = C.T @ w
        nrm = np.linalg.norm(u)
        if nrm <= 1e-12:
            return  # identical samples: stay a leaf
        node.u = u / nrm
        node.v = node.u * float(np.mean((C @ node.u) ** 2))
        node.t = node.k
        node.scale = float(np.mean((C * C).sum(1)))
        go = self._sides(node)
        if go.all() or not go.any():
            node.u = node.v = None
            return
        node.left, node.right = SNode(node.depth + 1), SNode(node.depth + 1)
        node._block = None  # an inner node retrieves through its leaves
        for child, mask in ((node.left, go), (node.right, ~go)):
            child.sum = np.zeros(self.n_features_in_)
            child.samples = []
            self._add(child, [s for s, m in zip(node.samples, mask) if m])
            self._rebalance(child)

    def _rebalance(self, node: SNode) -> None:
        """Step 5, recursively: new lists for the children, d_list and i_list, applied."""
        if node.is_leaf:
            if node.k > int(self.leaf_size):
                self._split_leaf(node)
            return
        go = self._sides(node)
        new = {
            id(node.left): set(s for s, m in zip(node.samples, go) if m),
            id(node.right): set(s for s, m in zip(node.samples, go) if not m),
        }
        for child in (node.left, node.right):
            old = set(child.samples)
            d_list = sorted(old - new[id(child)])  # samples that leave
            i_list = sorted(new[id(child)] - old)  # samples that enter
            self._remove(child, d_list)
            self._add(child, i_list)
        if node.left.k == 0 or node.right.k == 0:  # a side emptied: back to a leaf
            node.left = node.right = None
            node.u = node.v = None
            self._rebalance(node)
            return
        for child in (node.left, node.right):
            self._rebalance(child)

    def _insert(self, idx: int) -> None:
        root = self.root_
        self._add(root, [idx])
        self._rebalance(root)

    # ------------------------------------------------------------------ retrieval
    def retrieve(self, x: np.ndarray, k: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        if self.n_ == 0:
            return np.zeros(0, np.int64), np.zeros(0)
        x = np.asarray(x, dtype=np.float64)
        k = int(self.k if k is None else k)
        if k == 1:  # one path; a near-tie explores both sides
            found, stack = [], [self.root_]
            while stack:
                node = stack.pop()
                while not node.is_leaf:
                    a, b = float(x @ node.u), float(node.mean @ node.u)
                    left = a - b < 0.0
                    if abs(a - b) <= 1e-9 * (abs(a) + abs(b) + 1.0):
                        stack.append(node.right if left else node.left)
                    node = node.left if left else node.right
                found.append(self._nearest(node, x))
            found = sorted(found, key=lambda t: t[1])[:1]
        else:
            row, M = self._node_means()
            dall = ((M - x) ** 2).sum(1)  # every node's squared distance to x, at once
            comp = [self.root_]
            while any(not c.is_leaf for c in comp):
                cand = []
                for c in comp:
                    cand.extend([c.left, c.right] if not c.is_leaf else [c])
                d = dall[[row[id(c)] for c in cand]]
                comp = [cand[i] for i in np.argsort(d, kind="stable")[:k]]
            found = sorted((self._nearest(c, x) for c in comp if c.k), key=lambda t: t[1])
        return np.array([f[0] for f in found]), np.array([f[1] for f in found])

    def _node_means(self) -> tuple[dict[int, int], np.ndarray]:
        """Every node's mean as a row of one matrix (and the row of each node), kept until
        the partition changes: the beam search's distances in one pass."""
        cache = getattr(self, "_means", None)
        if cache is None:
            nodes, stack = [], [self.root_]
            while stack:
                node = stack.pop()
                nodes.append(node)
                if not node.is_leaf:
                    stack += [node.left, node.right]
            cache = ({id(n): i for i, n in enumerate(nodes)}, np.stack([n.mean for n in nodes]))
            self._means = cache
        return cache

    def _nearest(self, node: SNode, x: np.ndarray) -> tuple[int, float]:
        """The leaf's nearest sample to x, found on |s|^2 - 2 s.x over a contiguous copy of
        the leaf's samples and their squared norms (kept until they change), one matrix-vector
        product; the winner's distance is then computed exactly, as ||s - x||."""
        if node._block is None:
            node._block = self.X_[node.samples]
            node._sq = np.einsum("ij,ij->i", node._block, node._block)
        j = int(np.argmin(node._sq - 2.0 * (node._block @ x)))
        return node.samples[j], float(np.sqrt(((node._block[j] - x) ** 2).sum()))

    def output(self, idx: np.ndarray, dist: np.ndarray) -> np.ndarray:
        if self.interpolation == "nearest" or len(idx) == 1:
            return self.y_[idx[0]]
        w = kndb_weights(dist, float(self.kndb_alpha), float(self.eps))
        return (w[:, None] * self.y_[idx]).sum(0) / w.sum()

    # ------------------------------------------------------------------ learning
    def learn_one(self, x: np.ndarray, c: np.ndarray, force: bool = False) -> bool:
        """Learn sample (x, c) unless its retrieval is within tolerance (``force`` learns)."""
        self.n_seen_ += 1
        x = np.asarray(x, dtype=np.float64)
        c = np.asarray(c, dtype=np.float64).reshape(-1)
        if not force and self.tolerance is not None and self.n_ > 0:
            c_r = self.output(*self.retrieve(x))
            if np.linalg.norm((c - c_r) * self.tw_) <= float(self.tolerance):
                return False
        t0 = time.perf_counter()
        if self.n_ == len(self.X_):
            self.X_ = np.concatenate([self.X_, np.zeros_like(self.X_)])
            self.y_ = np.concatenate([self.y_, np.zeros_like(self.y_)])
        self.X_[self.n_], self.y_[self.n_] = x, c
        self.n_ += 1
        self._insert(self.n_ - 1)
        self.times_ms_.append((time.perf_counter() - t0) * 1e3)
        return True

    # ------------------------------------------------------------------ inspection, persistence
    def stats(self) -> dict:
        self._check_fitted("root_")
        depth = {}
        for n in self.nodes():
            depth[n.depth] = depth.get(n.depth, 0) + 1
        levels = max(depth) + 1
        return {
            "samples": int(self.n_),
            "seen": int(self.n_seen_),
            "nodes_per_level": [depth.get(i, 0) for i in range(levels)],
            "nodes": sum(depth.values()),
            "leaves": sum(1 for n in self.nodes() if n.is_leaf),
            "depth": levels - 1,
        }

    KIND = "srpt-regressor"

    def state_arrays(self) -> dict[str, np.ndarray]:
        nodes = list(self.nodes())
        ids = {id(n): i for i, n in enumerate(nodes)}
        d = self.n_features_in_
        return {
            "X": self.X_[: self.n_],
            "y": self.y_[: self.n_],
            "depth": np.array([n.depth for n in nodes], np.int64),
            "left": np.array([ids[id(n.left)] if n.left else -1 for n in nodes], np.int64),
            "right": np.array([ids[id(n.right)] if n.right else -1 for n in nodes], np.int64),
            "t": np.array([n.t for n in nodes], np.int64),
            "scale": np.array([n.scale for n in nodes]),
            "has_u": np.array([n.u is not None for n in nodes], bool),
            "u": np.array([n.u if n.u is not None else np.zeros(d) for n in nodes]),
            "v": np.array([n.v if n.v is not None else np.zeros(d) for n in nodes]),
            "sum": np.array([n.sum for n in nodes]),
            "count": np.array([n.k for n in nodes], np.int64),
            "samples": np.array([s for n in nodes for s in n.samples], np.int64),
            "times_ms": np.array(self.times_ms_),
        }

    @classmethod
    def from_state(cls, params: dict, a: dict[str, np.ndarray], meta: dict):
        """The tree of a model file's parameters and arrays, every one checked first
        (:func:`~.online.check_flat_tree`, the parameters as ``fit`` checks them)."""
        check_flat_tree(a, meta, ("depth", "t", "scale", "has_u"), ("u", "v", "sum"))
        if not np.all(np.isfinite(a["scale"])):
            raise ValueError("scale: not finite")
        est = cls(**params)
        est._init(a["X"].shape[1], a["y"].shape[1])
        n = len(a["X"])
        est.X_ = np.zeros((max(n, 64), a["X"].shape[1]))
        est.y_ = np.zeros((len(est.X_), a["y"].shape[1]))
        est.X_[:n], est.y_[:n] = a["X"], a["y"]
        est.n_ = n
        est.n_seen_ = int(meta["seen"])
        est.single_output_ = bool(meta["single_output"])
        est.times_ms_ = a["times_ms"].tolist()
        nodes = [SNode(depth=int(dp)) for dp in a["depth"]]
        pos = 0
        for i, nd in enumerate(nodes):
            nd.t, nd.scale, nd.sum = int(a["t"][i]), float(a["scale"][i]), a["sum"][i].copy()
            if a["has_u"][i]:
                nd.u, nd.v = a["u"][i].copy(), a["v"][i].copy()
            c = int(a["count"][i])
            nd.samples = a["samples"][pos : pos + c].tolist()
            pos += c
        for i, nd in enumerate(nodes):
            if a["left"][i] >= 0:
                nd.left, nd.right = nodes[a["left"][i]], nodes[a["right"][i]]
        est.root_ = nodes[0]
        return est

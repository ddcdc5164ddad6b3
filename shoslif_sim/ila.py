"""On-line incremental learning: the incremental RPT of thesis chapter 3 (ILA0, ILA1, ILA2).

Each new sample is retrieved first; if the retrieved output is within ``tolerance`` of the
desired one it is rejected, otherwise learned (section 3.4, step 2; the first P1 accepted
samples are checked by linear search, section 3.5).  A learned sample updates only two nodes of
its search path (Fig. 3.2): the first non-fixed macro node (*inode*) and the leaf micro node.

* A macro node becomes *fixed* when P1 samples have reached it: its dominant eigenvector is
  computed, and its two children (non-fixed macro nodes) and their micro trees are rebuilt.
* A micro node grows two children when P2 samples have reached it.
* Each node keeps its mean m_k (3.8) and the k x k matrix W_k of its centred samples, updated on
  insertion by (3.9); a child's W comes from scratch (3.11) in ILA0 and from the parent's by
  (3.12) in ILA1 and ILA2.  Eigenvectors: the power method (ILA0), RQCG (ILA1), and in ILA2
  RQCG once a non-fixed macro node first holds P1/2 samples, then incremental RQCG (warm start
  with a zero appended) at every insertion, so that fixing the node at P1 is cheap.

Splits are at the projection ``(u - M0) . H < 0`` with M0 the node's mean when its eigenvector
was computed, evaluated with the same arithmetic for building and retrieving, so every accepted
sample retrieves itself (Property 1).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .base import check_random_state
from .eigen import power_method, rqcg, warm_start
from .online import OnlineTree, TreeNode, check_flat_tree
from .rpt import kndb_weights

VARIANTS = ("ila0", "ila1", "ila2")


@dataclass
class Node(TreeNode):
    """A macro or micro node (DESIGN of section 3.4: fixed, k, list, m_k, M_0, W_k, H)."""

    macro: bool
    depth: int
    samples: list[int] = field(default_factory=list)
    mean: np.ndarray | None = None  # m_k
    W: np.ndarray | None = None  # (1/k) U_k U_k^t of the centred samples
    H: np.ndarray | None = None  # unit dominant eigenvector (image space)
    M0: np.ndarray | None = None  # mean used by the split
    offset: float = 0.0  # H . M0
    fixed: bool = False
    left: Node | None = None
    right: Node | None = None
    w_est: np.ndarray | None = None  # ILA2: eigenvector estimate of W (k-space)

    def side(self, u: np.ndarray) -> bool:
        """True for the left child: (u - M0) . H < 0."""
        return float(np.dot(self.H, u)) - self.offset < 0.0


class IncrementalRPT(OnlineTree):
    """The incremental recursive partition tree, as a scikit-learn regressor with partial_fit.

    Parameters
    ----------
    P1, P2 : int
        Samples that fix a macro node, and that make a micro node grow children.
    variant : 'ila0', 'ila1' or 'ila2'
    tolerance : float
        T_c: a new sample is rejected when ``||(c - c_r) * tolerance_weights|| <= tolerance``.
    tolerance_weights : None or sequence
        Per-output weights of that distance (default: all 1).
    linear_check : bool
        Check the first P1 samples for acceptance by linear search (section 3.5).
    k : int
        Competitive paths P for retrieval, and the learn-or-reject check's retrieval (1: the
        single path of the thesis's timing experiment).
    interpolation : 'distance' or 'nearest'
        The output of the k retrieved samples: interpolated by distance (the default, about
        as accurate as exact k-nearest-neighbour regression with k = 8) or the nearest's.
    power_iter, rqcg_iter, rqcg_incremental_iter : int
        K_p, K_r and K_ri of the thesis.
    """

    def __init__(
        self,
        P1=50,
        P2=10,
        variant="ila2",
        tolerance=0.0,
        tolerance_weights=None,
        linear_check=True,
        k=8,
        interpolation="distance",
        kndb_alpha=10.0,
        eps=1e-6,
        power_iter=100,
        rqcg_iter=30,
        rqcg_incremental_iter=5,
        random_state=0,
    ):
        self.P1 = P1
        self.P2 = P2
        self.variant = variant
        self.tolerance = tolerance
        self.tolerance_weights = tolerance_weights
        self.linear_check = linear_check
        self.k = k
        self.interpolation = interpolation
        self.kndb_alpha = kndb_alpha
        self.eps = eps
        self.power_iter = power_iter
        self.rqcg_iter = rqcg_iter
        self.rqcg_incremental_iter = rqcg_incremental_iter
        self.random_state = random_state

    # ------------------------------------------------------------------ set-up
    def _validate(self):
        if self.variant not in VARIANTS:
            raise ValueError(f"variant={self.variant!r}; expected one of {VARIANTS}")
        if not (2 <= int(self.P2) <= int(self.P1)):
            raise ValueError(f"need 2 <= P2 <= P1; got P1={self.P1}, P2={self.P2}")
        if int(self.k) < 1 or float(self.tolerance) < 0:
            raise ValueError(f"k must be >= 1 and tolerance >= 0; got {self.k}, {self.tolerance}")
        if self.interpolation not in ("nearest", "distance"):
            raise ValueError(
                f"interpolation={self.interpolation!r}; expected 'nearest' or 'distance'"
            )

    def _init(self, d: int, n_out: int) -> None:
        self._validate()
        self.rng_ = check_random_state(self.random_state)
        self.n_features_in_ = d
        self.n_outputs_ = n_out
        self.X_ = np.zeros((max(64, int(self.P1)), d))
        self.y_ = np.zeros((len(self.X_), n_out))
        self.n_ = 0
        self.root_ = Node(macro=True, depth=0)
        self.n_seen_ = 0
        self.accepted_ = []  # indices (in the order seen) of accepted samples
        self.times_ms_ = []  # learning time of each accepted sample
        w = self.tolerance_weights
        self.tw_ = np.ones(n_out) if w is None else np.asarray(w, dtype=np.float64)
        if self.tw_.shape != (n_out,):
            raise ValueError(f"tolerance_weights must have {n_out} entries; got {self.tw_}")

    # ------------------------------------------------------------------ statistics
    def _U(self, node: Node) -> np.ndarray:
        return self.X_[node.samples]

    def _scratch_W(self, node: Node) -> None:
        """Mean and W of a node from its samples: (3.11)."""
        U = self._U(node)
        node.mean = U.mean(axis=0)
        C = U - node.mean
        node.W = C @ C.T / len(U)

    def _child_W(self, parent: Node, child: Node, pos: np.ndarray) -> None:
        """A child's mean and W from the parent's (3.12), ``pos`` = child rows in the parent.

        A^ = A[pos, pos] + c 1^t + 1 c^t + |m - m^|^2 with c_j = (m - m^) . (u_j - m).
        """
        U = self.X_[child.samples]
        child.mean = U.mean(axis=0)
        delta = parent.mean - child.mean
        c = (U - parent.mean) @ delta
        A = parent.W[np.ix_(pos, pos)] * parent.k
        A = A + c[:, None] + c[None, :] + float(delta @ delta)
        child.W = A / child.k

    def _insert_stats(self, node: Node, idx: int) -> None:
        """Add sample ``idx`` to a node: mean by (3.8), W by (3.9)."""
        u = self.X_[idx]
        k = node.k
        if k == 0:
            node.samples.append(idx)
            node.mean = u.copy()
            node.W = np.zeros((1, 1))
            return
        z = u - node.mean  # centred on the old mean
        Ubar = self.X_[node.samples] - node.mean
        Uz = Ubar @ z  # (k,)
        dm = z / (k + 1)  # delta m = m_{k+1} - m_k
        r = np.append(Uz / (k + 1), float(z @ dm))  # U_{k+1}^t delta m (old centring)
        G = np.empty((k + 1, k + 1))
        G[:k, :k] = k * node.W
        G[:k, k] = Uz
        G[k, :k] = Uz
        G[k, k] = float(z @ z)
        G -= r[:, None] + r[None, :]
        G += float(dm @ dm)
        node.W = G / (k + 1)
        node.mean = node.mean + dm
        node.samples.append(idx)
        if node.w_est is not None:
            node.w_est = warm_start(node.w_est, k + 1)

    # ------------------------------------------------------------------ eigenvectors
    def _eigvec(self, node: Node, incremental: bool = False) -> np.ndarray:
        """The node's dominant eigenvector of W (in k-space) by the variant's method."""
        if self.variant == "ila0":  # a fixed number K_p of iterations (3.2.2)
            w, _, _ = power_method(node.W, max_iter=int(self.power_iter), tol=0.0, rng=self.rng_)
        elif incremental and node.w_est is not None:
            w, _, _ = rqcg(node.W, x0=node.w_est, max_iter=int(self.rqcg_incremental_iter))
        else:
            w, _, _ = rqcg(node.W, max_iter=int(self.rqcg_iter), rng=self.rng_)
        return w

    def _set_split(self, node: Node, w: np.ndarray) -> bool:
        """H = U^t w normalised (the image-space eigenvector); False if the samples coincide."""
        C = self.X_[node.samples] - node.mean
        H = C.T @ w
        nrm = np.linalg.norm(H)
        if not np.isfinite(nrm) or nrm <= 1e-12:
            return False
        node.H = H / nrm
        node.M0 = node.mean.copy()
        node.offset = float(np.dot(node.H, node.M0))
        return True

    # ------------------------------------------------------------------ growing
    def _split(self, node: Node, macro_children: bool) -> None:
        """Partition a node's samples by its split into two new children (with their W)."""
        sides = [node.side(self.X_[s]) for s in node.samples]  # the retrieval's arithmetic
        left_pos = [i for i, go_left in enumerate(sides) if go_left]
        right_pos = [i for i, go_left in enumerate(sides) if not go_left]
        if not left_pos or not right_pos:
            node.H = None
            return
        kids = []
        for pos in (left_pos, right_pos):
            child = Node(
                macro=macro_children, depth=node.depth + 1, samples=[node.samples[i] for i in pos]
            )
            if self.variant == "ila0":
                self._scratch_W(child)
            else:
                self._child_W(node, child, np.array(pos))
            kids.append(child)
        node.left, node.right = kids

    def _grow_micro(self, node: Node) -> None:
        """Build the micro tree under a node: split every node with at least P2 samples."""
        stack = [node]
        while stack:
            n = stack.pop()
            if n.k < int(self.P2) or not n.is_leaf:
                continue
            if not self._set_split(n, self._eigvec(n)):
                continue
            self._split(n, macro_children=False)
            if not n.is_leaf:
                stack.extend([n.left, n.right])

    def _fix(self, node: Node) -> None:
        """A macro node reaches P1: eigenvector, fixed, children and their micro trees rebuilt."""
        w = self._eigvec(node, incremental=self.variant == "ila2")
        node.left = node.right = None  # the old micro tree goes
        if not self._set_split(node, w):
            return
        self._split(node, macro_children=True)
        if node.is_leaf:
            return
        node.fixed = True
        node.w_est = None
        for child in (node.left, node.right):
            self._grow_micro(child)

    def _learn(self, idx: int) -> None:
        """Step 3 of ILA: update the first non-fixed macro node and the leaf micro node."""
        u = self.X_[idx]
        node = self.root_
        while node.fixed:
            node = node.left if node.side(u) else node.right
        inode = node
        self._insert_stats(inode, idx)
        P1, P2 = int(self.P1), int(self.P2)
        if inode.k >= P1:
            self._fix(inode)  # ILA2: from the estimate kept since P1/2 (warm start)
            return
        if self.variant == "ila2" and inode.k >= max(2, P1 // 2):
            inode.w_est = self._eigvec(inode, incremental=inode.w_est is not None)
        if inode.is_leaf:
            if inode.k >= P2:
                self._grow_micro(inode)
            return
        leaf = inode
        while not leaf.is_leaf:
            leaf = leaf.left if leaf.side(u) else leaf.right
        self._insert_stats(leaf, idx)
        if leaf.k >= P2:
            self._grow_micro(leaf)

    # ------------------------------------------------------------------ retrieval
    def _leaf_of(self, u: np.ndarray) -> Node:
        node = self.root_
        while not node.is_leaf:
            node = node.left if node.side(u) else node.right
        return node

    def _nearest_in(self, node: Node, u: np.ndarray) -> tuple[int, float]:
        U = self.X_[node.samples]
        d2 = ((U - u) ** 2).sum(axis=1)
        j = int(np.argmin(d2))
        return node.samples[j], float(np.sqrt(d2[j]))

    def retrieve(
        self, u: np.ndarray, k: int | None = None, linear: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """(indices, distances) of the retrieved samples: linear search, the single path, or
        the k competitive leaves (Definition 5 over macro and micro nodes)."""
        if self.n_ == 0:
            return np.zeros(0, np.int64), np.zeros(0)
        u = np.asarray(u, dtype=np.float64)
        k = int(self.k if k is None else k)
        if linear:
            d = np.sqrt(((self.X_[: self.n_] - u) ** 2).sum(axis=1))
            kk = min(k, self.n_)
            idx = np.argsort(d, kind="stable")[:kk]
            return idx, d[idx]
        if k == 1:
            s, d = self._nearest_in(self._leaf_of(u), u)
            return np.array([s]), np.array([d])
        comp = [self.root_]
        while any(not c.is_leaf for c in comp):
            cand = []
            for c in comp:
                cand.extend([c.left, c.right] if not c.is_leaf else [c])
            dist = [float(((self._centre(c) - u) ** 2).sum()) for c in cand]
            order = np.argsort(dist, kind="stable")[:k]
            comp = [cand[i] for i in order]
        found = [self._nearest_in(c, u) for c in comp if c.k > 0]
        found.sort(key=lambda t: t[1])
        return np.array([f[0] for f in found]), np.array([f[1] for f in found])

    def _centre(self, node: Node) -> np.ndarray:
        if node.M0 is not None:
            return node.M0
        if node.mean is not None:
            return node.mean
        return self.X_[: self.n_].mean(axis=0)

    def output(self, idx: np.ndarray, dist: np.ndarray) -> np.ndarray:
        if self.interpolation == "nearest" or len(idx) == 1:
            return self.y_[idx[0]]
        w = kndb_weights(dist, float(self.kndb_alpha), float(self.eps))
        return (w[:, None] * self.y_[idx]).sum(0) / w.sum()

    # ------------------------------------------------------------------ learning API
    def learn_one(self, u: np.ndarray, c: np.ndarray) -> bool:
        """Learn or reject one sample (u, c); True when it was learned."""
        self.n_seen_ += 1
        u = np.asarray(u, dtype=np.float64)
        c = np.asarray(c, dtype=np.float64).reshape(-1)
        if self.n_ > 0:
            linear = bool(self.linear_check) and self.n_ < int(self.P1)
            idx, dist = self.retrieve(u, linear=linear)
            c_r = self.output(idx, dist)
            if np.linalg.norm((c - c_r) * self.tw_) <= float(self.tolerance):
                return False
        t0 = time.perf_counter()
        if self.n_ == len(self.X_):
            self.X_ = np.concatenate([self.X_, np.zeros_like(self.X_)])
            self.y_ = np.concatenate([self.y_, np.zeros_like(self.y_)])
        idx = self.n_
        self.X_[idx], self.y_[idx] = u, c
        self.n_ += 1
        self._learn(idx)
        self.times_ms_.append((time.perf_counter() - t0) * 1e3)
        self.accepted_.append(self.n_seen_ - 1)
        return True

    # ------------------------------------------------------------------ inspection
    def stats(self) -> dict:
        """Macro and micro nodes per level (Table 3.1)."""
        self._check_fitted("root_")
        levels: dict[int, list[int]] = {}
        for n in self.nodes():
            row = levels.setdefault(n.depth, [0, 0])
            row[0 if n.macro else 1] += 1
        depth = max(levels)
        macro = [levels.get(i, [0, 0])[0] for i in range(depth + 1)]
        micro = [levels.get(i, [0, 0])[1] for i in range(depth + 1)]
        return {
            "accepted": int(self.n_),
            "seen": int(self.n_seen_),
            "levels": depth + 1,
            "macro_per_level": macro,
            "micro_per_level": micro,
            "nodes_per_level": [a + b for a, b in zip(macro, micro)],
            "macro": sum(macro),
            "micro": sum(micro),
            "nodes": sum(macro) + sum(micro),
            "fixed": sum(1 for n in self.nodes() if n.fixed),
        }

    # ------------------------------------------------------------------ persistence
    KIND = "incremental-rpt"
    _NODE_FIELDS = ("macro", "fixed", "depth", "left", "right", "offset")

    def state_arrays(self) -> dict[str, np.ndarray]:
        """The tree flattened into arrays (nodes in depth-first order)."""
        self._check_fitted("root_")
        nodes = list(self.nodes())
        ids = {id(n): i for i, n in enumerate(nodes)}
        d = self.n_features_in_
        out = {
            "X": self.X_[: self.n_],
            "y": self.y_[: self.n_],
            "macro": np.array([n.macro for n in nodes], bool),
            "fixed": np.array([n.fixed for n in nodes], bool),
            "depth": np.array([n.depth for n in nodes], np.int64),
            "left": np.array([ids[id(n.left)] if n.left else -1 for n in nodes], np.int64),
            "right": np.array([ids[id(n.right)] if n.right else -1 for n in nodes], np.int64),
            "offset": np.array([n.offset for n in nodes]),
            "has_split": np.array([n.H is not None for n in nodes], bool),
            "H": np.array([n.H if n.H is not None else np.zeros(d) for n in nodes]),
            "M0": np.array([n.M0 if n.M0 is not None else np.zeros(d) for n in nodes]),
            "has_mean": np.array([n.mean is not None for n in nodes], bool),
            "mean": np.array([n.mean if n.mean is not None else np.zeros(d) for n in nodes]),
            "samples_count": np.array([n.k for n in nodes], np.int64),
            "samples": np.array([s for n in nodes for s in n.samples], np.int64),
            "W_size": np.array([len(n.W) if n.W is not None else -1 for n in nodes], np.int64),
            "W": np.concatenate([n.W.ravel() for n in nodes if n.W is not None] or [np.zeros(0)]),
            "w_est_size": np.array(
                [len(n.w_est) if n.w_est is not None else -1 for n in nodes], np.int64
            ),
            "w_est": np.concatenate(
                [n.w_est for n in nodes if n.w_est is not None] or [np.zeros(0)]
            ),
            "accepted": np.array(self.accepted_, np.int64),
            "times_ms": np.array(self.times_ms_),
        }
        return out

    @classmethod
    def from_state(cls, params: dict, a: dict[str, np.ndarray], meta: dict):
        """The tree of a model file's parameters and arrays, every one checked first
        (:func:`~.online.check_flat_tree`, the parameters as ``fit`` checks them)."""
        check_flat_tree(
            a, meta, ("macro", "fixed", "depth", "offset", "has_split", "has_mean", "W_size",
                      "w_est_size"), ("H", "M0", "mean"), series=("accepted", "times_ms", "W",
                      "w_est"), count="samples_count")  # fmt: skip
        ws, es = a["W_size"], a["w_est_size"]
        w_total = int((np.maximum(ws, 0) ** 2).sum())
        if (np.any(ws < -1) or np.any(es < -1) or w_total != len(a["W"])
                or int(np.maximum(es, 0).sum()) != len(a["w_est"])):  # fmt: skip
            raise ValueError("W_size/w_est_size: the sizes do not add up to W and w_est")
        est = cls(**params)
        X, y = a["X"], a["y"]
        est._init(X.shape[1], y.shape[1])
        n = len(X)
        est.X_ = np.zeros((max(n, 64), X.shape[1]))
        est.y_ = np.zeros((len(est.X_), y.shape[1]))
        est.X_[:n], est.y_[:n] = X, y
        est.n_ = n
        est.n_seen_ = int(meta["seen"])
        est.single_output_ = bool(meta["single_output"])
        est.accepted_ = a["accepted"].tolist()
        est.times_ms_ = a["times_ms"].tolist()
        nodes = [Node(macro=bool(m), depth=int(dp)) for m, dp in zip(a["macro"], a["depth"])]
        pos = wpos = epos = 0
        for i, nd in enumerate(nodes):
            nd.fixed = bool(a["fixed"][i])
            nd.offset = float(a["offset"][i])
            if a["has_split"][i]:
                nd.H, nd.M0 = a["H"][i].copy(), a["M0"][i].copy()
            if a["has_mean"][i]:
                nd.mean = a["mean"][i].copy()
            c = int(a["samples_count"][i])
            nd.samples = a["samples"][pos : pos + c].tolist()
            pos += c
            ws = int(a["W_size"][i])
            if ws >= 0:
                nd.W = a["W"][wpos : wpos + ws * ws].reshape(ws, ws).copy()
                wpos += ws * ws
            es = int(a["w_est_size"][i])
            if es >= 0:
                nd.w_est = a["w_est"][epos : epos + es].copy()
                epos += es
        for i, nd in enumerate(nodes):
            if a["left"][i] >= 0:
                nd.left, nd.right = nodes[a["left"][i]], nodes[a["right"][i]]
        est.root_ = nodes[0]
        return est

    def save(self, path) -> None:
        from .io import save_model

        save_model(
            path,
            self.KIND,
            self.json_params(),
            self.state_arrays(),
            {"seen": int(self.n_seen_), "single_output": bool(self.single_output_)},
        )

    @classmethod
    def load(cls, path) -> IncrementalRPT:
        from .io import checked_state, load_model

        header, arrays = load_model(path, cls.KIND)
        return checked_state(path, cls, header, arrays)

"""Batch back-propagation with momentum and an adaptive learning rate, many restarts at once.

The thesis trained its perceptrons with MATLAB's ``trainbpx`` (sections 2.7.1 and 4.6.1).  One
epoch of ``trainbpx``, per network:

* step ``dW = mc * dW + (1 - mc) * lr * D P'`` for every layer (``learnbpm``; D the
  back-propagated error of 0.5 * SSE, so the step goes downhill);
* if the new sum of squared errors exceeds ``err_ratio`` (1.04) times the old one, the step is
  discarded, ``lr *= lr_dec`` (0.7) and the momentum is off for the next step; otherwise the
  step is kept, ``lr *= lr_inc`` (1.05) when the error fell, and the momentum is ``momentum``
  (0.9) again.

Here R networks of the same shape (the restarts) are trained together: every weight is a
tensor with a leading restart axis, every restart keeps its own learning rate and momentum,
and acceptance is decided per restart, so that each restart follows exactly the trajectory it
would follow alone.  All restarts see the same inputs, so the first layer of all of them is one
matrix product (the hidden units of all restarts side by side) and the later layers are
``torch.bmm`` over the restart axis.

The first layer is trained in the span of the training inputs, which is exact: its gradient
``X' D`` always lies in the row space of X, so with the thin SVD ``X = U S V'`` the weights stay
``W = W_null + V Q`` (W_null the part of the initial weights orthogonal to the inputs, never
changed) and training Q on ``Z = U S`` (n x rank) gives the same pre-activations, steps and
errors as training W on X (n x d).  With 318 images of 1200 pixels this is a 318-dimensional
problem, 3.8 times less work per epoch.

With one hidden layer the sum of squared errors and the output layer's gradient are computed
from the small products A'T, A'A and A'1 of the hidden responses A (float64), never forming the
n x K errors of each restart; deeper networks form the errors.  Hidden units are ``tanh``
(MATLAB's ``tansig``), the output layer is linear (``purelin``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

Layer = tuple[np.ndarray, np.ndarray]  # W (R, fan_in, fan_out), b (R, fan_out)


@contextmanager
def torch_threads(n_threads: int | None):
    """Run with a fixed number of torch intra-op threads (results depend on it) and denormals
    flushed to zero (tiny weights would otherwise slow the CPU arithmetic by orders of
    magnitude); the thread count is restored after, and flushing switched off again (torch's
    default; it has no getter)."""
    import torch

    old = torch.get_num_threads()
    n = max(1, int(n_threads if n_threads is not None else 1))
    torch.set_num_threads(n)
    torch.set_flush_denormal(True)
    try:
        yield n
    finally:
        torch.set_flush_denormal(False)
        torch.set_num_threads(old)


@dataclass
class TrainResult:
    layers: list[Layer]  # trained weights in input space, numpy, (R, ...) each
    sse: np.ndarray  # (R,) final sum of squared errors
    history: np.ndarray  # (records, R): SSE before training and every record_every epochs
    history_epochs: np.ndarray  # (records,) the epoch of each record
    lr: np.ndarray  # (R,) final learning rates
    epochs: int
    seconds: float
    rank: int  # dimension the first layer was trained in
    n_threads: int


def _dtype(name):
    import torch

    try:
        return {"float32": torch.float32, "float64": torch.float64}[str(name)]
    except KeyError:
        raise ValueError(f"dtype must be 'float32' or 'float64'; got {name!r}") from None


def input_basis(
    X: np.ndarray, reduce: bool = True, rtol: float = 1e-7
) -> tuple[np.ndarray, np.ndarray | None]:
    """(Z, V): Z = U S (n x rank) and V (d x rank) of the thin SVD X = U S V', singular values
    below ``rtol`` times the largest dropped (z-scored rows all lie in a hyperplane: one of
    them is zero), or (X, None) when there is nothing to gain (n >= d, or ``reduce`` off)."""
    X = np.asarray(X, dtype=np.float64)
    n, d = X.shape
    if not reduce or n >= d:
        return X, None
    U, s, Vt = np.linalg.svd(X, full_matrices=False)
    keep = s > s[0] * rtol if len(s) and s[0] > 0 else np.zeros(len(s), bool)
    keep[0] = True
    return U[:, keep] * s[keep], Vt[keep].T


def trainbpx(
    X: np.ndarray,
    T: np.ndarray,
    layers: Sequence[Layer],
    epochs: int,
    lr: float = 0.01,
    lr_inc: float = 1.05,
    lr_dec: float = 0.7,
    momentum: float = 0.9,
    err_ratio: float = 1.04,
    goal_sse: float = 0.0,
    dtype: str = "float32",
    n_threads: int | None = None,
    record_every: int = 1,
    reduce_input: bool = True,
    expand_sse: bool = True,
    progress: Callable[[int, np.ndarray], None] | None = None,
) -> TrainResult:
    """Train R feed-forward networks (tanh hidden layers, linear outputs) from the initial
    ``layers`` on inputs X (n, d) and targets T (n, K) for ``epochs`` epochs of ``trainbpx``.

    A restart whose SSE falls below ``goal_sse`` stops (MATLAB's error goal).  ``progress``,
    when given, is called every ``record_every`` epochs with (epoch, SSE of each restart).
    ``expand_sse`` (one hidden layer): the SSE and the output layer's gradient from the small
    products A'T, A'A, A'1 of the hidden responses A, in float64, instead of the n x K errors
    of every restart (the same quantities; several times less memory traffic).
    ``n_threads``: torch intra-op threads, one by default.  Two threads are faster on an idle
    machine, but when another process holds a core every one of the ~50 parallel regions of an
    epoch waits for the descheduled thread and training runs up to ten times slower (measured
    here); one thread degrades gracefully.
    """
    import torch

    X = np.asarray(X, dtype=np.float64)
    T = np.asarray(T, dtype=np.float64)
    if X.ndim != 2 or T.ndim != 2 or len(X) != len(T):
        raise ValueError(f"X (n, d) and T (n, K) with the same n; got {X.shape} and {T.shape}")
    if not (np.isfinite(X).all() and np.isfinite(T).all()):
        raise ValueError("X or T contains NaN or infinity")
    if not layers:
        raise ValueError("at least one layer")
    R = layers[0][0].shape[0]
    sizes = [X.shape[1]]
    for i, (W, b) in enumerate(layers):
        if W.ndim != 3 or W.shape[0] != R or W.shape[1] != sizes[-1] or b.shape != (R, W.shape[2]):
            raise ValueError(
                f"layer {i}: W must be ({R}, {sizes[-1]}, out) and b ({R}, out); "
                f"got {W.shape} and {b.shape}"
            )
        sizes.append(W.shape[2])
    if sizes[-1] != T.shape[1]:
        raise ValueError(f"the last layer has {sizes[-1]} outputs, T has {T.shape[1]}")
    if int(epochs) < 0 or int(record_every) < 1:
        raise ValueError(f"epochs >= 0 and record_every >= 1; got {epochs}, {record_every}")
    for name, v in (("lr", lr), ("lr_inc", lr_inc), ("lr_dec", lr_dec), ("err_ratio", err_ratio)):
        if not v > 0:
            raise ValueError(f"{name} must be > 0; got {v}")
    if not 0 <= momentum < 1:
        raise ValueError(f"momentum must be in [0, 1); got {momentum}")
    epochs, record_every = int(epochs), int(record_every)
    dt = _dtype(dtype)
    t0 = time.perf_counter()
    Z, V = input_basis(X, reduce_input)
    W0 = np.asarray(layers[0][0], dtype=np.float64)
    if V is not None:
        Q0 = np.einsum("dr,Rdh->Rrh", V, W0)
        W_null = W0 - np.einsum("dr,Rrh->Rdh", V, Q0)
    else:
        Q0, W_null = W0, None
    rank = Z.shape[1]
    n_threads = 1 if n_threads is None else int(n_threads)
    with torch_threads(n_threads), torch.no_grad():
        tt = lambda a: torch.tensor(np.ascontiguousarray(a), dtype=dt)  # noqa: E731
        Zt, Tt = tt(Z), tt(T)
        ZtT = Zt.T.contiguous()
        h1 = sizes[1]
        # first layer as (rank, R, h1): all restarts' hidden units side by side, so that one
        # matrix product (rank x R * h1) serves every restart
        P = [tt(np.transpose(Q0, (1, 0, 2))), tt(layers[0][1])]
        for W, b in layers[1:]:
            P += [tt(W), tt(b)]
        L = len(layers)
        n = len(Z)

        K = T.shape[1]
        T64 = torch.tensor(T, dtype=torch.float64)
        TT = float((T * T).sum())
        Tsum = T64.sum(0)

        def pre1(P):
            return (Zt @ P[0].view(rank, R * h1)).view(n, R, h1) + P[1]  # (n, R, h1)

        def forward(P):
            """(cache, SSE of each restart) for the general network, E formed explicitly."""
            acts = []
            a = pre1(P).transpose(0, 1)  # (R, n, h1)
            for li in range(1, L):
                a = torch.tanh(a)
                acts.append(a)
                a = torch.baddbmm(P[2 * li + 1][:, None, :], a, P[2 * li])
            E = Tt - a  # (R, n, K)
            return (acts, E), torch.bmm(E.view(R, 1, -1), E.view(R, -1, 1)).view(R).double()

        def gradient(P, cache):
            """Descent directions D P' of 0.5 * SSE for every parameter, at parameters P."""
            acts, E = cache
            G = [None] * (2 * L)
            D = E
            for li in range(L - 1, 0, -1):
                G[2 * li] = torch.bmm(acts[li - 1].transpose(1, 2), D)
                G[2 * li + 1] = D.sum(1)
                D = torch.bmm(D, P[2 * li].transpose(1, 2)) * (1 - acts[li - 1] ** 2)
            G[1] = D.sum(1)
            G[0] = (ZtT @ D.transpose(0, 1).reshape(n, R * h1)).view(rank, R, h1)
            return G

        def forward_expanded(P):
            """One hidden layer: SSE = |T|^2 - 2 <A W + 1 b, T> + |A W + 1 b|^2 from the small
            products A'T, A'A and A'1 (in float64), never forming the (R, n, K) errors."""
            A = torch.tanh(pre1(P))  # (n, R, h1)
            A64 = A.double()
            CW = (A64.view(n, R * h1).t() @ T64).view(R, h1, K)  # A'T
            Ar = A64.transpose(0, 1)  # (R, n, h1)
            Gm = torch.bmm(Ar.transpose(1, 2), Ar)  # A'A
            sv = A64.sum(0)  # A'1
            W, b = P[2].double(), P[3].double()
            GW = torch.bmm(Gm, W)
            sW = torch.bmm(sv[:, None, :], W)[:, 0]
            lin = (W * CW).sum((1, 2)) + b @ Tsum
            quad = (W * GW).sum((1, 2)) + 2 * (b * sW).sum(1) + n * (b * b).sum(1)
            return (A, CW, GW, sv, sW), TT - 2 * lin + quad

        def gradient_expanded(P, cache):
            A, CW, GW, sv, sW = cache
            W, b = P[2], P[3]
            b64 = b.double()
            gW = (CW - GW - sv[:, :, None] * b64[:, None, :]).to(dt)  # A'E
            gb = (Tsum - sW - n * b64).to(dt)  # 1'E
            Wt = W.transpose(1, 2)  # (R, K, h1)
            TWt = (Tt @ Wt.permute(1, 0, 2).reshape(K, R * h1)).view(n, R, h1)
            AWWt = torch.bmm(A.transpose(0, 1), torch.bmm(W, Wt)).transpose(0, 1)
            bWt = torch.bmm(b[:, None, :], Wt)[:, 0]
            D1 = (TWt - AWWt - bWt) * (1 - A * A)  # E W' * tanh'
            return [(ZtT @ D1.reshape(n, R * h1)).view(rank, R, h1), D1.sum(0), gW, gb]

        if expand_sse and L == 2:
            forward, gradient = forward_expanded, gradient_expanded

        cache, sse = forward(P)
        G = gradient(P, cache)
        dP = [torch.zeros_like(p) for p in P]
        lr_t = torch.full((R,), float(lr), dtype=dt)
        mc_t = torch.full((R,), float(momentum), dtype=dt)
        done = sse < goal_sse
        n_rec = epochs // record_every + 1
        hist = torch.empty((n_rec, R), dtype=torch.float64)
        hist[0] = sse
        rec = 1
        shapes = [(1, R, 1)] + [(R,) + (1,) * (p.dim() - 1) for p in P[1:]]
        for epoch in range(1, epochs + 1):
            coef = (1 - mc_t) * lr_t
            new = []
            for i, p in enumerate(P):
                dP[i].mul_(mc_t.view(shapes[i])).addcmul_(coef.view(shapes[i]), G[i])
                new.append(p + dP[i])
            cache_n, sse_n = forward(new)
            reject = (sse_n > sse * err_ratio) | done
            keep = ~reject
            improved = keep & (sse_n < sse)
            lr_t = torch.where(
                reject & ~done, lr_t * lr_dec, torch.where(improved, lr_t * lr_inc, lr_t)
            )
            mc_t = torch.where(reject, torch.zeros_like(mc_t), torch.full_like(mc_t, momentum))
            G_n = gradient(new, cache_n)
            if bool(keep.all()):
                P, G = new, G_n
            elif bool(keep.any()):
                for i in range(len(P)):
                    m = keep.view(shapes[i])
                    P[i] = torch.where(m, new[i], P[i])
                    G[i] = torch.where(m, G_n[i], G[i])
            sse = torch.where(keep, sse_n, sse)
            done = done | (sse < goal_sse)
            if epoch % record_every == 0:
                hist[rec] = sse
                rec += 1
                if progress is not None:
                    progress(epoch, sse.numpy().astype(np.float64))
        Q = P[0].permute(1, 0, 2).numpy().astype(np.float64)
        W1 = np.einsum("dr,Rrh->Rdh", V, Q) + W_null if V is not None else Q
        out = [(W1, P[1].numpy().astype(np.float64))]
        for li in range(1, L):
            out.append(
                (P[2 * li].numpy().astype(np.float64), P[2 * li + 1].numpy().astype(np.float64))
            )
        return TrainResult(
            out,
            sse.numpy().astype(np.float64),
            hist[:rec].numpy(),
            np.arange(rec) * record_every,
            lr_t.numpy().astype(np.float64),
            epochs,
            time.perf_counter() - t0,
            rank,
            int(n_threads),
        )


def forward_numpy(layers: Sequence[tuple[np.ndarray, np.ndarray]], X: np.ndarray) -> np.ndarray:
    """Outputs of one network (W (fan_in, fan_out), b (fan_out) per layer) for inputs X."""
    a = np.asarray(X)
    for i, (W, b) in enumerate(layers):
        if i:
            a = np.tanh(a)
        a = a @ W + b
    return a

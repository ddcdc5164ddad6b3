"""A vector env for small machines: sub-env 0 runs in this process, the others in workers.

Gymnasium's ``AsyncVectorEnv`` steps every sub-env in a worker process while the parent waits;
with two CPUs that is three busy processes, and the parent's share and the lock-step wake-ups
cost a good part of the second CPU.  Here the parent steps sub-env 0 itself while the workers
step the rest, so two sub-envs use two CPUs.  While the workers step, the parent also stacks
its own sub-env's observation and info; the workers' observations come back through shared
memory (only rewards, flags and infos go through the pipes), and with ``pin_cpus`` every
process keeps to one CPU.  Semantics are Gymnasium's (autoreset on the next step, ``info``
stacked per key with ``_key`` masks), and the results are those of a ``SyncVectorEnv`` over
the same envs, step for step.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
import traceback
from collections.abc import Callable

import gymnasium as gym
import numpy as np
from gymnasium.spaces import Box
from gymnasium.vector import VectorEnv
from gymnasium.vector.utils import batch_space, concatenate, create_empty_array


def usable_cpus() -> list[int]:
    """The CPUs this process may run on, in order ([] where the OS does not say)."""
    return sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []


def pin_to_cpu(cpu: int | None) -> None:
    """Keep this process on ``cpu`` (nothing for ``None``, or where the OS cannot)."""
    if cpu is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {cpu})


def _wait(pipe, spin_s: float) -> None:
    """Poll ``pipe`` for up to ``spin_s`` before the caller blocks in ``recv``: a blocked
    process takes tens of microseconds to wake up, a polling one a few."""
    if spin_s > 0:
        end = time.perf_counter() + spin_s
        while not pipe.poll() and time.perf_counter() < end:
            pass


def _worker(
    pipe, make: Callable[[], gym.Env], shm, shape, dtype, cpu: int | None, spin_s: float = 0.0
) -> None:
    """Protocol: ``(cmd, data)`` in, ``("ok", result)`` or ``("error", traceback)`` out; with
    ``shm`` the observation is written there and ``None`` sent in its place."""
    env = None
    needs_reset = False
    pin_to_cpu(cpu)
    obs_buf = None if shm is None else np.frombuffer(shm, dtype=dtype).reshape(shape)

    def put(obs):
        if obs_buf is None:
            return obs
        np.copyto(obs_buf, obs)
        return None

    try:
        env = make()
        while True:
            _wait(pipe, spin_s)
            cmd, data = pipe.recv()
            if cmd == "reset":
                obs, info = env.reset(**data)
                needs_reset = False
                pipe.send(("ok", (put(obs), info)))
            elif cmd == "step":
                if needs_reset:  # Gymnasium's next-step autoreset
                    obs, info = env.reset()
                    out = (put(obs), 0.0, False, False, info)
                    needs_reset = False
                else:
                    obs, r, term, trunc, info = env.step(data)
                    out = (put(obs), r, term, trunc, info)
                    needs_reset = bool(term or trunc)
                pipe.send(("ok", out))
            elif cmd == "close":
                pipe.send(("ok", None))
                break
    except Exception:  # report, do not hang the parent
        pipe.send(("error", traceback.format_exc()))
    finally:
        if env is not None:
            env.close()


class HybridVectorEnv(VectorEnv):
    """``num_envs`` envs from ``env_fns``: the first in-process, the others in subprocesses.

    ``pin_cpus``: pin this process to the first CPU it may use and worker ``i`` to the
    ``i``-th (round robin) until ``close()``, which gives this process its CPUs back; on a
    small machine the scheduler otherwise moves the processes between CPUs at the wake-ups.
    ``spin_s``: with ``pin_cpus`` and no more envs than CPUs, each side polls its pipe for up
    to this long before it blocks (a blocked process wakes up tens of microseconds late; this
    one, on its own CPU, does not), the parent waiting for a step's results and a worker for
    its next command."""

    def __init__(
        self,
        env_fns: list[Callable[[], gym.Env]],
        context: str = "spawn",
        pin_cpus: bool = False,
        spin_s: float = 0.002,
    ):
        if len(env_fns) < 1:
            raise ValueError("need at least one env")
        self.env_fns = env_fns
        self.num_envs = len(env_fns)
        self.closed = False
        self._affinity = None
        cpus = usable_cpus()
        pin = bool(pin_cpus) and len(cpus) > 1
        # polling only pays while every process has a CPU of its own
        self._spin_s = float(spin_s) if pin and self.num_envs <= len(cpus) else 0.0
        if pin:
            self._affinity = set(cpus)
            pin_to_cpu(cpus[0])
        try:
            self.local = env_fns[0]()
        except BaseException:
            self._restore_affinity()
            raise
        self.metadata = dict(self.local.metadata)
        self.metadata["autoreset_mode"] = gym.vector.AutoresetMode.NEXT_STEP
        self.single_observation_space = self.local.observation_space
        self.single_action_space = self.local.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        space = self.single_observation_space
        # Box observations come back through shared memory, one buffer per worker
        self._shared = isinstance(space, Box)
        ctx = mp.get_context(context)
        self.pipes, self.procs, self._obs_bufs = [], [], []
        for i, fn in enumerate(env_fns[1:], start=1):
            shm = buf = None
            if self._shared:
                shm = ctx.RawArray("B", int(np.prod(space.shape)) * space.dtype.itemsize)
                buf = np.frombuffer(shm, dtype=space.dtype).reshape(space.shape)
            parent, child = ctx.Pipe()
            p = ctx.Process(
                target=_worker,
                daemon=True,
                args=(
                    child,
                    fn,
                    shm,
                    space.shape,
                    space.dtype,
                    cpus[i % len(cpus)] if pin else None,
                    self._spin_s,
                ),
            )
            p.start()
            child.close()
            self.pipes.append(parent)
            self.procs.append(p)
            self._obs_bufs.append(buf)
        self._local_needs_reset = False

    def _send(self, pipe, msg) -> None:
        try:
            pipe.send(msg)
        except (BrokenPipeError, OSError) as e:  # the worker process is gone
            raise RuntimeError(
                f"a worker env's process died ({type(e).__name__}); "
                f"close this vector env and make a new one"
            ) from e

    def _recv(self, pipe):
        try:
            _wait(pipe, self._spin_s)
            status, data = pipe.recv()
        except (EOFError, OSError) as e:  # the worker process is gone
            raise RuntimeError(
                f"a worker env's process died ({type(e).__name__}); "
                f"close this vector env and make a new one"
            ) from e
        if status == "error":
            raise RuntimeError(f"a worker env failed:\n{data}")
        return data

    def _recv_all(self) -> list:
        """Every worker's reply (all read, so that the pipes stay in step), then the first
        error."""
        out, error = [], None
        for pipe in self.pipes:
            try:
                out.append(self._recv(pipe))
            except RuntimeError as e:
                error = error or e
        if error is not None:
            raise error
        return out

    def _gather(self, local_obs, local_info):
        """Stack sub-env 0's observation and info while the workers step; then theirs."""
        if self._shared:
            obs = np.empty(
                (self.num_envs, *self.single_observation_space.shape),
                self.single_observation_space.dtype,
            )
            obs[0] = local_obs
        infos = self._add_info({}, local_info, 0)
        results = self._recv_all()
        if self._shared:
            for i, buf in enumerate(self._obs_bufs, start=1):
                obs[i] = buf
        else:
            obs = concatenate(
                self.single_observation_space,
                [local_obs] + [r[0] for r in results],
                create_empty_array(self.single_observation_space, self.num_envs),
            )
        for i, r in enumerate(results, start=1):
            infos = self._add_info(infos, r[-1], i)
        return obs, infos, results

    def reset(self, *, seed=None, options=None):
        seeds = (
            [None] * self.num_envs
            if seed is None
            else (
                [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else list(seed)
            )
        )
        for i, pipe in enumerate(self.pipes, start=1):
            self._send(pipe, ("reset", {"seed": seeds[i], "options": options}))
        local_obs, local_info = self.local.reset(seed=seeds[0], options=options)
        self._local_needs_reset = False
        obs, infos, _ = self._gather(local_obs, local_info)
        return obs, infos

    def step(self, actions):
        actions = np.asarray(actions)
        for i, pipe in enumerate(self.pipes, start=1):
            self._send(pipe, ("step", actions[i]))
        if self._local_needs_reset:  # overlaps with the workers' steps
            obs, info = self.local.reset()
            local = (obs, 0.0, False, False, info)
            self._local_needs_reset = False
        else:
            local = self.local.step(actions[0])
            self._local_needs_reset = bool(local[2] or local[3])
        obs, infos, results = self._gather(local[0], local[4])
        results = [local] + results
        rewards = np.array([r[1] for r in results], dtype=np.float64)
        terminated = np.array([r[2] for r in results], dtype=bool)
        truncated = np.array([r[3] for r in results], dtype=bool)
        return obs, rewards, terminated, truncated, infos

    def close_extras(self, **kwargs):
        if self.closed:
            return
        self.closed = True
        for pipe in self.pipes:
            try:
                pipe.send(("close", None))
                pipe.recv()
            except (EOFError, OSError, BrokenPipeError):
                pass
        for p in self.procs:
            p.join(timeout=10)
            if p.is_alive():
                p.terminate()
        self.local.close()
        self._restore_affinity()

    def _restore_affinity(self) -> None:
        if self._affinity is not None:  # this process's CPUs back
            os.sched_setaffinity(0, self._affinity)
            self._affinity = None

"""A vector env for small machines: sub-env 0 runs in this process, the others in workers.

Gymnasium's ``AsyncVectorEnv`` steps every sub-env in a worker process while the parent waits;
with two CPUs that is three busy processes, and the parent's share and the lock-step wake-ups
cost a good part of the second CPU.  Here the parent steps sub-env 0 itself while the workers
step the rest, so two sub-envs use two CPUs.  Semantics are Gymnasium's (autoreset on the next
step, ``info`` stacked per key with ``_key`` masks), and the results are those of a
``SyncVectorEnv`` over the same envs, step for step.
"""

from __future__ import annotations

import multiprocessing as mp
import traceback
from typing import Any, Callable

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorEnv
from gymnasium.vector.utils import batch_space, concatenate, create_empty_array


def _worker(pipe, make: Callable[[], gym.Env]) -> None:
    env = None
    needs_reset = False
    try:
        env = make()
        while True:
            cmd, data = pipe.recv()
            if cmd == "reset":
                obs, info = env.reset(**data)
                needs_reset = False
                pipe.send(("ok", (obs, info)))
            elif cmd == "step":
                if needs_reset:                      # Gymnasium's next-step autoreset
                    obs, info = env.reset()
                    out = (obs, 0.0, False, False, info)
                    needs_reset = False
                else:
                    out = env.step(data)
                    needs_reset = bool(out[2] or out[3])
                pipe.send(("ok", out))
            elif cmd == "close":
                pipe.send(("ok", None))
                break
    except Exception:                                # report, do not hang the parent
        pipe.send(("error", traceback.format_exc()))
    finally:
        if env is not None:
            env.close()


class HybridVectorEnv(VectorEnv):
    """``num_envs`` envs from ``env_fns``: the first in-process, the others in subprocesses."""

    def __init__(self, env_fns: list[Callable[[], gym.Env]], context: str = "spawn"):
        if len(env_fns) < 1:
            raise ValueError("need at least one env")
        self.env_fns = env_fns
        self.num_envs = len(env_fns)
        self.local = env_fns[0]()
        self.metadata = dict(self.local.metadata)
        self.metadata["autoreset_mode"] = gym.vector.AutoresetMode.NEXT_STEP
        self.single_observation_space = self.local.observation_space
        self.single_action_space = self.local.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        ctx = mp.get_context(context)
        self.pipes, self.procs = [], []
        for fn in env_fns[1:]:
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_worker, args=(child, fn), daemon=True)
            p.start()
            child.close()
            self.pipes.append(parent)
            self.procs.append(p)
        self._local_needs_reset = False
        self.closed = False

    def _send(self, pipe, msg) -> None:
        try:
            pipe.send(msg)
        except (BrokenPipeError, OSError) as e:      # the worker process is gone
            raise RuntimeError(f"a worker env's process died ({type(e).__name__}); "
                               f"close this vector env and make a new one") from e

    def _recv(self, pipe):
        try:
            status, data = pipe.recv()
        except (EOFError, OSError) as e:             # the worker process is gone
            raise RuntimeError(f"a worker env's process died ({type(e).__name__}); "
                               f"close this vector env and make a new one") from e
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

    def _stack(self, results):
        obs = concatenate(self.single_observation_space, [r[0] for r in results],
                          create_empty_array(self.single_observation_space, self.num_envs))
        infos: dict[str, Any] = {}
        for i, r in enumerate(results):
            infos = self._add_info(infos, r[-1], i)
        return obs, infos

    def reset(self, *, seed=None, options=None):
        seeds = [None] * self.num_envs if seed is None else \
            ([seed + i for i in range(self.num_envs)] if isinstance(seed, int) else list(seed))
        for i, pipe in enumerate(self.pipes, start=1):
            self._send(pipe, ("reset", {"seed": seeds[i], "options": options}))
        local = self.local.reset(seed=seeds[0], options=options)
        self._local_needs_reset = False
        results = [local] + self._recv_all()
        return self._stack(results)

    def step(self, actions):
        actions = np.asarray(actions)
        for i, pipe in enumerate(self.pipes, start=1):
            self._send(pipe, ("step", actions[i]))
        if self._local_needs_reset:                  # overlaps with the workers' steps
            obs, info = self.local.reset()
            local = (obs, 0.0, False, False, info)
            self._local_needs_reset = False
        else:
            local = self.local.step(actions[0])
            self._local_needs_reset = bool(local[2] or local[3])
        results = [local] + self._recv_all()
        obs, infos = self._stack([(r[0], r[4]) for r in results])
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

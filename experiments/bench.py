"""Benchmarks: every figure is measured against a baseline in the same run (a ratio).

``bench_retrieval``: single-query latency of the SHOSLIF-N tree (one path, and k competitive
paths) against flat nearest-neighbour search in image space and in MEF space (Table 2.4), on
corridor images from the simulator, with the recall of the exact nearest neighbour and the
heading errors of both.

``bench_env``: steps per second of ``CorridorEnv`` against a bare PyBullet loop that does the
same physics steps and one camera render per step on the same world (``ratio`` = env / raw,
the median of alternating blocks, so that the shared machine's noise hits both alike); of a
two-worker vector env (``HybridVectorEnv``: one env in this process, one in a worker) and of
Gymnasium's ``AsyncVectorEnv``, each process pinned to its CPU (``vector_speedup`` and
``async_vector_speedup``: the median over alternating blocks of vector env / one env); and of
the bare loop in two processes at once against one bare loop, in the same blocks as the
hybrid env (``raw_parallel_speedup``, the machine's own parallel ceiling at that moment).
``vector_efficiency`` is the median, block by block, of the hybrid env's speedup over that
ceiling: how much of what the machine gives the vector env takes, whatever the noise.
"""

from __future__ import annotations

import functools
import time
from typing import Any

import numpy as np
import pybullet as p

from shoslif_sim.envs import CorridorEnv, make_vector_env
from shoslif_sim.envs.backends.camera import CameraModel
from shoslif_sim.envs.backends.pybullet_backend import AXLE_HEIGHT_M, urdf_path
from shoslif_sim.envs.config import EnvConfig
from shoslif_sim.envs.vector import pin_to_cpu, usable_cpus
from shoslif_sim.worlds import load_layout
from shoslif_sim.worlds.builder import build, hide_collision_geometry

ACTION = np.array([0.3, 0.4], np.float32)


class RawLoop:
    """The bare loop: the same world and robot, wheel motors, physics steps, one render."""

    def __init__(self, world: str, cfg: EnvConfig):
        self.cfg = cfg
        self.lay = load_layout(world)
        self.cid = p.connect(p.DIRECT)
        cid = self.cid
        p.setTimeStep(1.0 / cfg.physics.physics_hz, physicsClientId=cid)
        p.setGravity(0, 0, -9.81, physicsClientId=cid)
        p.setPhysicsEngineParameter(
            numSolverIterations=cfg.physics.solver_iterations, physicsClientId=cid
        )
        build(self.lay, cid)
        st = self.lay.start
        self.robot = p.loadURDF(
            urdf_path(),
            [st.x_m, st.y_m, AXLE_HEIGHT_M],
            p.getQuaternionFromEuler([0, 0, st.yaw_rad]),
            flags=p.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=cid,
        )
        joints = range(p.getNumJoints(self.robot, physicsClientId=cid))
        self.wheels = [
            j
            for j in joints
            if p.getJointInfo(self.robot, j, physicsClientId=cid)[2] == p.JOINT_REVOLUTE
        ]
        for j in range(p.getNumJoints(self.robot, physicsClientId=cid)):
            hide_collision_geometry(self.robot, cid, j)
        self.substeps = int(round(cfg.physics.physics_hz / cfg.physics.control_hz))
        self.camera = CameraModel(cfg.camera)  # the same lens, so the same render
        v = ACTION[1] / cfg.robot.wheel_radius_m
        self.targets = [v, v]

    def reset(self) -> None:
        st = self.lay.start
        p.resetBasePositionAndOrientation(
            self.robot,
            [st.x_m, st.y_m, AXLE_HEIGHT_M],
            p.getQuaternionFromEuler([0, 0, st.yaw_rad]),
            physicsClientId=self.cid,
        )

    def step(self) -> np.ndarray:
        cid = self.cid
        p.setJointMotorControlArray(
            self.robot,
            self.wheels,
            p.VELOCITY_CONTROL,
            targetVelocities=self.targets,
            forces=[40.0, 40.0],
            physicsClientId=cid,
        )
        for _ in range(self.substeps):
            p.stepSimulation(physicsClientId=cid)
        pos, q = p.getBasePositionAndOrientation(self.robot, physicsClientId=cid)
        view = self.camera.view(pos, p.getMatrixFromQuaternion(q))
        return p.getCameraImage(
            self.camera.render_w,
            self.camera.render_h,
            view,
            self.camera.proj,
            renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK,
            physicsClientId=cid,
        )[2]

    def close(self) -> None:
        p.disconnect(physicsClientId=self.cid)


def _raw_worker(world: str, cpu: int | None, pipe) -> None:
    """Protocol: an int ``n`` in (run ``n`` bare steps, reply with the steps per second),
    ``None`` in to stop."""
    pin_to_cpu(cpu)
    raw = RawLoop(world, EnvConfig())
    raw.reset()
    pipe.send("ready")
    while (n := pipe.recv()) is not None:
        pipe.send(_rate(raw.step, n))
    raw.close()


class RawProcesses:
    """``n_proc`` bare loops in their own processes, one per CPU, run all at once on demand:
    what the machine itself gives in parallel, the ceiling of any vector env.  The processes
    live as long as this object, so the ceiling can be measured in the same alternating
    blocks as the vector envs."""

    def __init__(self, world: str, n_proc: int):
        import multiprocessing as mp

        cpus = usable_cpus() or [None]
        self.pipes, self.procs = [], []
        for i in range(n_proc):
            parent, child = mp.Pipe()
            pr = mp.Process(
                target=_raw_worker, args=(world, cpus[i % len(cpus)], child), daemon=True
            )
            pr.start()
            self.pipes.append(parent)
            self.procs.append(pr)
        for pipe in self.pipes:
            if not pipe.poll(600) or pipe.recv() != "ready":
                raise RuntimeError("a bare-loop process did not start")

    def rate(self, steps: int) -> float:
        """Total steps per second of every process running ``steps`` steps at once."""
        for pipe in self.pipes:
            pipe.send(steps)
        return float(sum(pipe.recv() for pipe in self.pipes))

    def close(self) -> None:
        for pipe in self.pipes:
            try:
                pipe.send(None)
            except (BrokenPipeError, OSError):  # that process is gone already
                pass
        for pr in self.procs:
            pr.join(timeout=10)
            if pr.is_alive():
                pr.terminate()


def _rate(fn, n: int) -> float:
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return n / (time.perf_counter() - t)


def bench_env(
    world: str = "eb3_loop",
    steps: int = 150,
    blocks: int = 10,
    workers: int = 2,
    seed: int = 0,
    pin_cpus: bool = True,
) -> dict[str, Any]:
    cfg = EnvConfig()
    env = CorridorEnv(world)
    raw = RawLoop(world, cfg)
    env_rates, raw_rates = [], []

    def env_step():
        _, _, term, trunc, _ = env.step(ACTION)
        if term or trunc:
            env.reset(seed=seed)

    for b in range(blocks):  # alternate, so that the machine's noise hits both
        env.reset(seed=seed + b)
        raw.reset()
        if b % 2:
            raw_rates.append(_rate(raw.step, steps))
            env_rates.append(_rate(env_step, steps))
        else:
            env_rates.append(_rate(env_step, steps))
            raw_rates.append(_rate(raw.step, steps))
    shape = list(env.observation_space.shape)
    vec_ratios, async_ratios, vec_rates, async_rates = [], [], [], []
    ceilings, par_rates = [], []
    if workers > 1:
        actions = np.repeat(ACTION[None], workers, axis=0)
        pool = RawProcesses(world, workers)

        def paired(venv, ratios, rates, ceiling=False):
            # alternate blocks of the vector env and of the one env, both alive, so that the
            # machine's noise hits both alike; the speedup is the median pairwise ratio
            venv.reset(seed=seed)
            for b in range(blocks):
                env.reset(seed=seed + b)
                one = _rate(env_step, steps)
                rates.append(_rate(lambda: venv.step(actions), steps) * workers)
                ratios.append(rates[-1] / one)
                if ceiling:  # the bare loops' own parallel speedup, in this block
                    raw.reset()
                    single = _rate(raw.step, steps)
                    par_rates.append(pool.rate(steps))
                    ceilings.append(par_rates[-1] / single)
            venv.close()

        try:
            paired(
                make_vector_env(world, workers, pin_cpus=pin_cpus, kind="hybrid"),
                vec_ratios,
                vec_rates,
                ceiling=True,
            )
            paired(
                make_vector_env(world, workers, pin_cpus=pin_cpus, kind="async"),
                async_ratios,
                async_rates,
            )
        finally:
            pool.close()
    raw.close()
    env.close()
    env_sps = float(np.median(env_rates))
    raw_sps = float(np.median(raw_rates))
    ratio = float(np.median(np.array(env_rates) / np.array(raw_rates)))  # pairwise
    out = {
        "world": world,
        "env_steps_per_s": round(env_sps, 1),
        "raw_steps_per_s": round(raw_sps, 1),
        "ratio": round(ratio, 3),
        "image_shape": shape,
        "control_hz": cfg.physics.control_hz,
        "physics_hz": cfg.physics.physics_hz,
        "steps_per_block": steps,
        "blocks": blocks,
    }
    if vec_rates:
        efficiency = np.array(vec_ratios) / np.array(ceilings)
        out.update(
            vector_steps_per_s=round(float(np.median(vec_rates)), 1),
            workers=workers,
            vector_speedup=round(float(np.median(vec_ratios)), 3),
            vector_env="HybridVectorEnv",
            pin_cpus=bool(pin_cpus),
            async_vector_steps_per_s=round(float(np.median(async_rates)), 1),
            async_vector_speedup=round(float(np.median(async_ratios)), 3),
            raw_parallel_steps_per_s=round(float(np.median(par_rates)), 1),
            raw_parallel_speedup=round(float(np.median(ceilings)), 3),
            vector_efficiency=round(float(np.median(efficiency)), 3),
        )
    return out


# ----------------------------------------------------------------------------- retrieval
def _median_us(fn, queries, reps: int) -> float:
    ts = []
    for i in range(reps):
        x = queries[i % len(queries)]
        t0 = time.perf_counter_ns()
        fn(x)
        ts.append(time.perf_counter_ns() - t0)
    return float(np.median(ts)) / 1e3


def bench_retrieval(
    ns=(300, 2850, 100_000),
    n_queries: int = 1000,
    seed: int = 0,
    k: int = 4,
    q: int = 64,
    progress: bool = False,
) -> dict[str, Any]:
    """Tree against flat search on simulator corridor images (d = 1200), per training size."""
    from shoslif_sim.flat import FlatSearch, mef_basis
    from shoslif_sim.preprocess import Preprocessor
    from shoslif_sim.rpt import RPTRegressor

    from .imagebank import corridor_images

    ns = sorted(int(n) for n in ns)
    bank = corridor_images(ns[-1] + n_queries, seed=seed, progress=progress)
    pre = Preprocessor("global", "zscore")
    X_all = pre.transform(bank.image)
    h_all = bank.heading_correction_deg.astype(np.float64)
    Xq, hq = X_all[-n_queries:], h_all[-n_queries:]
    rows = []
    for n in ns:
        X, h = X_all[:n], h_all[:n]
        t0 = time.perf_counter()
        tree = RPTRegressor(feature="mef", q=q, k=k, random_state=seed).fit(X, h)
        build_s = time.perf_counter() - t0
        flat = FlatSearch(X)
        mu, V, m = mef_basis(X, seed=seed)
        flat_mef = FlatSearch(X, V, mu)
        reps_tree = min(2000, 4 * n_queries)
        reps_flat = max(30, min(500, int(3e7 // (n * X.shape[1] // 100 + 1))))
        tree_us = _median_us(functools.partial(tree.retrieve, k=1), Xq, reps_tree)
        tree_k_us = _median_us(functools.partial(tree.retrieve, k=k), Xq, reps_tree)
        flat_us = _median_us(flat.query, Xq, reps_flat)
        flat_mef_us = _median_us(flat_mef.query, Xq, reps_flat)
        exact = flat.batch(Xq)
        path = np.array([tree.retrieve(x, k=1)[0][0] for x in Xq])
        comp = [tree.retrieve(x, k=k) for x in Xq]
        top = np.array([c[0][0] for c in comp])
        pred_k = np.array([tree.interpolate(*c)[0] for c in comp])
        rows.append(
            {
                "n": n,
                "d": int(X.shape[1]),
                "tree_us": round(tree_us, 2),
                "tree_k4_us": round(tree_k_us, 2),
                "flat_image_us": round(flat_us, 2),
                "flat_mef_us": round(flat_mef_us, 2),
                "mef_dims": int(m),
                "speedup_vs_flat_image": round(flat_us / tree_us, 1),
                "speedup_vs_flat_mef": round(flat_mef_us / tree_us, 1),
                "recall_at_1": round(float(np.mean(top == exact)), 4),
                "recall_at_1_single_path": round(float(np.mean(path == exact)), 4),
                "heading_err_deg_tree": round(float(np.mean(np.abs(pred_k - hq))), 3),
                "heading_err_deg_tree_single_path": round(float(np.mean(np.abs(h[path] - hq))), 3),
                "heading_err_deg_exact": round(float(np.mean(np.abs(h[exact] - hq))), 3),
                "build_s": round(build_s, 2),
                "depth": tree.tree_.stats()["depth"],
                "tree_memory_mb": round(tree.tree_.stats()["memory_bytes"] / 2**20, 1),
                "k": k,
                "q": q,
                "queries": n_queries,
            }
        )
    return {
        "results": rows,
        "image_shape": list(bank.image_shape),
        "feature_dims": 1200,
        "bank_worlds": sorted(set(bank.world)),
    }

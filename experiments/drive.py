"""Closed-loop driving: an agent drives laps of a world; what happened, lap by lap.

A lap ends at the goal (the end of the route, or once round a loop), in a collision, in a
novelty stop (the agent says the view is unlike anything it learned, and stops), or at the time
limit.  After a failure the robot is put back at the start of the route for the next lap, so
``laps_completed`` counts the laps driven without fault and ``failures`` says where the others
went wrong (the corner and junction being approached or passed, and the pose).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from shoslif_sim.envs import CorridorEnv

from .report import save_figure


def drive(
    agent,
    world: str,
    laps: int = 1,
    seed: int = 0,
    env_config: dict | None = None,
    trajectory_png: str | Path | None = None,
    max_lap_factor: float = 3.0,
    progress: bool = False,
    trace: bool = False,
) -> dict[str, Any]:
    """Drive ``laps`` laps with ``agent``; returns the figures of the closed-loop command.

    With ``trace``, also ``result["trace"]``: per step the time, pose, arc length, the
    command, the teacher's state and correction, the agent's state (if it has one) and the
    corner being approached, as arrays.  The env's camera is the one the agent learned from
    (``agent.camera_``, kept in its model file) unless ``env_config`` overrides it."""
    if laps < 1:
        raise ValueError(f"laps must be at least 1; got {laps}")
    # the camera the agent learned from, under the caller's overrides
    cam = getattr(agent, "camera_", None)
    base_cfg = {**{f"camera.{k}": v for k, v in (cam or {}).items()}, **(env_config or {})}
    env = CorridorEnv(world, {**base_cfg, "laps": 1})
    lay = env.layout
    L = lay.length_m
    lap_steps = int(
        max_lap_factor * L / env.config.robot.nominal_speed_mps * env.config.physics.control_hz
    )
    rng = np.random.SeedSequence(seed)
    lateral, heading_err, progress_m = [], [], 0.0
    failures, traj, completed, novelty, collisions = [], [], 0, 0, 0
    corrs: list[float] = []
    rows: list[tuple] = []
    t_offset = 0.0
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=laps, unit="lap", desc=f"drive {world}", leave=False)
    t0 = time.perf_counter()
    try:
        lap = 0
        for child in rng.spawn(laps):
            if lap >= laps:
                break
            # on a loop the laps are consecutive: one episode goes round until a failure
            todo = laps - lap if lay.closed else 1
            if env.config.laps != todo:
                env.close()
                env = CorridorEnv(world, {**base_cfg, "laps": todo})
            obs, info = env.reset(seed=int(child.generate_state(1)[0]))
            agent.reset_state()
            lap_traj = [(info["x_m"], info["y_m"])]
            outcome, done_before = "time_limit", 0
            for _ in range(lap_steps * todo):
                cmd = agent.act(obs)
                if getattr(agent, "last", None) and "correlation" in agent.last:
                    corrs.append(agent.last["correlation"])
                if getattr(agent, "novel", False):
                    outcome = "novelty_stop"
                    break
                if trace:  # the frame the command was computed from
                    rows.append(
                        (
                            t_offset + info["t_s"],
                            info["x_m"],
                            info["y_m"],
                            info["yaw_rad"],
                            info["s_m"],
                            cmd[0],
                            cmd[1],
                            info["state"],
                            info["teacher_correction_deg"],
                            getattr(agent, "state", -1),
                            info["corner"],
                        )
                    )
                obs, _, term, trunc, info = env.step(np.array(cmd, np.float32))
                lateral.append(abs(info["lateral_m"]))
                heading_err.append(abs(info["heading_error_deg"]))
                lap_traj.append((info["x_m"], info["y_m"]))
                if lay.closed and info["lap"] > done_before:  # a lap completed
                    done_before = info["lap"]
                    if bar is not None:
                        bar.update(1)
                if term:
                    outcome = "collision" if info["collided"] else "goal"
                    break
            if outcome == "goal":
                n_done = todo
            else:
                n_done = int(info["lap"]) if lay.closed else 0
            completed += n_done
            partial = (
                0.0
                if outcome == "goal"
                else min(max(info["route_progress_m"] - n_done * L, 0.0), L)
            )
            progress_m += n_done * L + partial
            traj.append((np.array(lap_traj), outcome))
            t_offset += float(info["t_s"]) + 1.0
            lap += n_done
            if outcome != "goal":
                collisions += outcome == "collision"
                novelty += outcome == "novelty_stop"
                failures.append(
                    {
                        "lap": lap,
                        "kind": outcome,
                        "corner": int(info["corner"]),
                        "junction": int(info["junction"]),
                        "junction_type": info["junction_type"],
                        "s_m": round(float(info["s_m"]), 2),
                        "pose": [
                            round(float(info["x_m"]), 3),
                            round(float(info["y_m"]), 3),
                            round(float(info["yaw_rad"]), 4),
                        ],
                    }
                )
                lap += 1
                if bar is not None:
                    bar.update(1)
            elif not lay.closed and bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        env.close()
    result = {
        "world": lay.spec.name,
        "laps": laps,
        "laps_completed": completed,
        "collisions": collisions,
        "novelty_stops": novelty,
        "route_completion": round(progress_m / (laps * L), 4),
        "mean_abs_lateral_m": round(float(np.mean(lateral)), 4) if lateral else None,
        "max_abs_lateral_m": round(float(np.max(lateral)), 4) if lateral else None,
        "mean_abs_heading_err_deg": round(float(np.mean(heading_err)), 3) if heading_err else None,
        "failures": failures,
        "steps": len(lateral),
        "min_correlation": round(float(min(corrs)), 3) if corrs else None,
        "camera": {
            k: getattr(env.config.camera, k)
            for k in ("width_px", "height_px", "fov_deg", "fisheye", "tilt_deg")
        },
        "seconds": round(time.perf_counter() - t0, 2),
    }
    if trace:
        cols = (
            "t_s",
            "x_m",
            "y_m",
            "yaw_rad",
            "s_m",
            "heading_cmd_deg",
            "speed_cmd_mps",
            "teacher_state",
            "teacher_correction_deg",
            "agent_state",
            "corner",
        )
        arr = np.array(rows, dtype=np.float64).reshape(-1, len(cols))
        result["trace"] = {c: arr[:, i] for i, c in enumerate(cols)}
    if trajectory_png:
        result["trajectory_png"] = plot_trajectories(
            lay,
            traj,
            trajectory_png,
            f"{getattr(agent, 'name', 'agent')} on {lay.spec.name}: {completed}/{laps} laps",
        )
    return result


def plot_trajectories(lay, traj, path, title: str) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .view import draw_plan

    x0, y0, x1, y1 = lay.bounds
    w = max(6.0, min(14.0, (x1 - x0) / max(y1 - y0, 1) * 7))
    fig, ax = plt.subplots(figsize=(w, 7))
    draw_plan(ax, lay)
    for pts, outcome in traj:
        ax.plot(pts[:, 0], pts[:, 1], lw=0.8, color="#2060c0" if outcome == "goal" else "#d03020")
        if outcome != "goal":
            ax.plot(pts[-1, 0], pts[-1, 1], "x", color="#d03020", ms=10, mew=2)
    ax.set_title(title)
    fig.tight_layout()
    return save_figure(fig, path)

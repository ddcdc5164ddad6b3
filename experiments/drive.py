"""Closed-loop driving: an agent drives laps of a world; what happened, lap by lap.

A lap ends at the goal (the end of the route, or once round a loop), in a collision, in a
novelty stop (the agent says the view is unlike anything it learned, and stops), or at the time
limit.  After a failure the robot is put back at the start of the route for the next lap, so
``laps_completed`` counts the laps driven without fault and ``failures`` says where the others
went wrong (the corner and junction being approached or passed, and the pose).

Each lap also has a row in ``per_lap``: its wall time, the agent's decisions per second of its
own time (its retrieval rate), its worst correlation and the process's resident memory at the
lap's end.  A long drive (issue 21's soak: 30 consecutive laps of a loop in one episode) then
shows whether retrieval slows down or memory grows as the laps go by: ``memory_growth`` and
``retrieval_rate_ratio`` sum it up.
"""

from __future__ import annotations

import os
import time
from array import array
from pathlib import Path
from typing import Any

import numpy as np

from shoslif_sim.envs import CorridorEnv
from shoslif_sim.protocols import PLACE_COLUMNS, CameraAware, StateSettable

from .report import pyplot, save_figure
from .rollout import (
    TRACE_COLUMNS,
    AgentPilot,
    Episode,
    SafetyRule,
    SupervisedAgentPilot,
    episode_seeds,
)


def drive(
    agent,
    world: str,
    laps: int = 1,
    seed: int = 0,
    env_config: dict | None = None,
    trajectory_png: str | Path | None = None,
    progress: bool = False,
    trace: bool = False,
    backend: str = "sim",
    views: int = 0,
    trajectories: bool = False,
    oracle_state: bool = False,
) -> dict[str, Any]:
    """Drive ``laps`` laps with ``agent``; returns the figures of the closed-loop drive.

    ``views``: also ``result["views"]``, the first so many camera views of the drive with the
    command and the agent's state; ``trajectories``: also ``result["trajectories"]``, each
    episode's (x, y) points (every fifth) and outcome.

    ``oracle_state`` (a diagnosis, for agents with states): at every frame the agent's
    confirmed state is first set to the teacher's state of the previous frame, so the agent
    retrieves with the right previous state (and attention) and only its answers' headings
    and the speed are its own.  The failures that remain are the headings'; those that go
    away were the states'.

    With ``trace``, also ``result["trace"]``: per step the columns of
    :data:`~shoslif_sim.experiments.rollout.TRACE_COLUMNS` (time, pose, arc length, the
    command, the teacher's state and correction, the agent's state where it has one, the
    corner being approached), as arrays.  The env's camera is the one the agent learned from
    (kept in its model file) unless ``env_config`` overrides it."""
    if laps < 1:
        raise ValueError(f"laps must be at least 1; got {laps}")
    if oracle_state and not isinstance(agent, StateSettable):
        raise ValueError(f"oracle_state: {agent.name} has no states to set")
    cam = agent.learned_camera() if isinstance(agent, CameraAware) else None
    base_cfg = {**{f"camera.{k}": v for k, v in (cam or {}).items()}, **(env_config or {})}
    env = CorridorEnv(world, {**base_cfg, "laps": 1}, backend=backend)
    lay = env.layout
    L = lay.length_m
    lateral, heading_err, progress_m = array("d"), array("d"), 0.0
    failures, traj, completed, novelty, collisions = [], [], 0, 0, 0
    corrs = array("d")
    rows: list[tuple] = []
    t_offset = 0.0
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=laps, unit="lap", desc=f"drive {world}", leave=False)
    pilot = _TimedPilot(agent, oracle_state)
    meter = _LapMeter(pilot, lay.closed, bar)
    shown: list = []
    t0 = time.perf_counter()
    try:
        lap = 0
        for env_seed, _ in episode_seeds(seed, laps):
            if lap >= laps:
                break
            # on a loop the laps are consecutive: one episode goes round until a failure
            todo = laps - lap if lay.closed else 1
            if env.config.laps != todo:
                env.close()
                env = CorridorEnv(world, {**base_cfg, "laps": todo}, backend=backend)
            first = lap == 0
            r = Episode(
                env,
                pilot,
                seed=env_seed,
                trace=trace,
                views=views if first else 0,
                on_step=meter.on_step(),
            ).run()
            meter.end_episode(r.outcome)
            if first and views:
                shown = r.views
            info = r.info
            n_done = todo if r.outcome == "goal" else (r.laps if lay.closed else 0)
            completed += n_done
            partial = (
                0.0
                if r.outcome == "goal"
                else min(max(info.get("route_progress_m", 0.0) - n_done * L, 0.0), L)
            )
            progress_m += n_done * L + partial
            lateral.extend(r.lateral_m)
            heading_err.extend(r.heading_err_deg)
            corrs.extend(r.correlations)
            rows += [(t_offset + row[0], *row[1:]) for row in r.trace]
            if r.trajectory:  # a backend that knows the pose
                traj.append((r.points(), r.outcome))
            t_offset += float(info["t_s"]) + 1.0
            lap += n_done
            if r.outcome != "goal":
                collisions += r.outcome == "collision"
                novelty += r.outcome == "novelty_stop"
                failures.append(r.failure(lap, lay))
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
        "pose_source": getattr(env.backend, "pose_source", "ground truth"),
        "camera": {
            k: getattr(env.config.camera, k)
            for k in ("width_px", "height_px", "fov_deg", "fisheye", "tilt_deg")
        },
        "seconds": round(time.perf_counter() - t0, 2),
        **meter.summary(),
        **({"oracle_state": True} if oracle_state else {}),
    }
    if hasattr(env.backend, "link_stats"):  # a real robot: what its link went through
        result["link"] = env.backend.link_stats()
    if views:
        result["views"] = shown
    if trajectories:
        result["trajectories"] = [
            (np.round(pts[::5], 3).tolist(), outcome) for pts, outcome in traj
        ]
    if trace:
        arr = np.array(rows, dtype=np.float64).reshape(-1, len(TRACE_COLUMNS))
        result["trace"] = {c: arr[:, i] for i, c in enumerate(TRACE_COLUMNS)}
    if trajectory_png and traj:
        result["trajectory_png"] = plot_trajectories(
            lay,
            traj,
            trajectory_png,
            f"{agent.name} on {lay.spec.name}: {completed}/{laps} laps",
        )
    return result


INTERVENTION_PENALTY_S = 6.0  # PilotNet's: each intervention costs six seconds of autonomy


def supervised_lap(
    agent,
    world: str,
    seed: int = 0,
    env_config: dict | None = None,
    safe_lateral_m: float = 0.35,
    safe_heading_deg: float = 25.0,
    backend: str = "sim",
) -> dict[str, Any]:
    """One lap with a teacher watching, who takes over when the robot strays (the safety
    rule of teaching: more than ``safe_lateral_m`` off the centre line or
    ``safe_heading_deg`` off its direction, until back within half of both) and hands back.

    ``autonomy`` is PilotNet's: 1 - interventions x 6 s / elapsed time (it is negative when
    the teacher has to take over more often than once every 6 s)."""
    cam = agent.learned_camera() if isinstance(agent, CameraAware) else None
    cfg = {**{f"camera.{k}": v for k, v in (cam or {}).items()}, **(env_config or {}), "laps": 1}
    env = CorridorEnv(world, cfg, backend=backend)
    try:
        pilot = SupervisedAgentPilot(agent, SafetyRule(safe_lateral_m, safe_heading_deg))
        env_seed = episode_seeds(seed, 1)[0][0]
        r = Episode(env, pilot, seed=env_seed).run()
    finally:
        env.close()
    elapsed = float(r.info.get("t_s", 0.0))
    return {
        "outcome": r.outcome,
        "interventions": pilot.interventions,
        "frames_taken_over": pilot.frames_taken,
        "elapsed_s": round(elapsed, 2),
        "autonomy": round(1.0 - pilot.interventions * INTERVENTION_PENALTY_S / elapsed, 4)
        if elapsed > 0
        else None,
        "steps": r.steps,
    }


def rss_mib() -> float | None:
    """The process's resident memory now, in MiB (Linux's ``/proc/self/statm``); None where
    the system does not say."""
    try:
        with open("/proc/self/statm") as f:
            pages = int(f.read().split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


class _TimedPilot(AgentPilot):
    """An :class:`AgentPilot` that keeps the agent's own time per decision and the
    correlations of its retrievals, for :class:`_LapMeter`."""

    def __init__(self, agent, oracle_state: bool = False):
        super().__init__(agent)
        self.oracle_state = bool(oracle_state)
        self.agent_s, self.decisions, self.min_corr = 0.0, 0, np.inf

    def command(self, obs, info, prev_state):
        if self.oracle_state:  # the teacher's s_{t-1} (``drive``'s oracle_state)
            self.agent.force_state(prev_state)
        t = time.perf_counter()
        cmd = super().command(obs, info, prev_state)
        self.agent_s += time.perf_counter() - t
        self.decisions += 1
        if self._status.correlation is not None:
            self.min_corr = min(self.min_corr, float(self._status.correlation))
        return cmd


class _LapMeter:
    """A row per lap of a drive (see the module docstring).  A lap of a loop closes when the
    env's lap count goes up; a failed lap, or a lap of an open route, when its episode ends."""

    def __init__(self, pilot: _TimedPilot, closed: bool, bar=None):
        self.pilot, self.closed, self.bar = pilot, closed, bar
        self.rows: list[dict[str, Any]] = []
        self._open()

    def _open(self) -> None:
        p = self.pilot
        self.t0, self.agent_s0, self.decisions0 = time.perf_counter(), p.agent_s, p.decisions
        p.min_corr = np.inf
        self.steps = 0

    def _close(self, outcome: str) -> None:
        p = self.pilot
        agent_s, n = p.agent_s - self.agent_s0, p.decisions - self.decisions0
        rss = rss_mib()
        self.rows.append(
            {
                "lap": len(self.rows),
                "outcome": outcome,
                "steps": self.steps,
                "wall_s": round(time.perf_counter() - self.t0, 3),
                "retrievals_per_s": round(n / agent_s, 2) if agent_s > 0 else None,
                "min_correlation": round(p.min_corr, 4) if np.isfinite(p.min_corr) else None,
                "rss_mib": None if rss is None else round(rss, 2),
            }
        )
        self._open()

    def on_step(self):
        """An ``on_step`` that counts the lap's steps and closes a lap of a loop (ticking the
        progress bar, if any) when the env's lap count goes up."""
        ep_laps = [0]

        def on_step(info: dict) -> None:
            self.steps += 1
            if self.closed and info.get("lap", 0) > ep_laps[0]:
                ep_laps[0] = info["lap"]
                self._close("goal")
                if self.bar is not None:
                    self.bar.update(1)

        return on_step

    def end_episode(self, outcome: str) -> None:
        """The episode is over: its unfinished lap (or an open route's lap) closes with its
        outcome; a lap the loop's count already closed is not counted twice."""
        if self.steps or not self.closed:
            self._close(outcome)
        else:
            self._open()

    def summary(self) -> dict[str, Any]:
        """``per_lap``; ``memory_growth``: the resident memory's relative growth from the end
        of the first lap (the warm-up's allocations done) to the end of the last;
        ``retrieval_rate_ratio``: the mean retrieval rate of the second half of the laps over
        that of the first half (1: no slow-down).  None with fewer than 2 laps."""
        rows = self.rows
        rss = [r["rss_mib"] for r in rows if r["rss_mib"] is not None]
        rates = [r["retrievals_per_s"] for r in rows if r["retrievals_per_s"] is not None]
        half = len(rates) // 2
        return {
            "per_lap": rows,
            "memory_growth": round(rss[-1] / rss[0] - 1.0, 4) if len(rss) >= 2 else None,
            "retrieval_rate_ratio": (
                round(float(np.mean(rates[half:]) / np.mean(rates[:half])), 4) if half else None
            ),
        }


def _draw_trajectories(ax, traj) -> None:
    """Each lap's path over a drawn plan: blue where it reached its goal, red with a cross
    where it ended otherwise."""
    for pts, outcome in traj:
        ax.plot(pts[:, 0], pts[:, 1], lw=0.8, color="#2060c0" if outcome == "goal" else "#d03020")
        if outcome != "goal":
            ax.plot(pts[-1, 0], pts[-1, 1], "x", color="#d03020", ms=10, mew=2)


TRACE_LABELS = ("retrieved_prev_state", "retrieved_state", "retrieved_heading_deg")
TRACE_CSV_HEADER = ",".join(TRACE_COLUMNS).encode()


def write_trace(path: str | Path, trace: dict[str, np.ndarray], agent=None) -> str:
    """A drive's ``trace`` as CSV, written atomically: one row a step, the columns of
    :data:`~.rollout.TRACE_COLUMNS`, then, for an agent that can say what it learned
    (``sample_labels``), the retrieved sample's previous state, state and heading (the
    diagnosis of a missed junction: what was retrieved, from which state, and what it said),
    and for one that knows where its samples were taught (``sample_places``), where the
    retrieved one was: ``retrieved_`` and the columns of
    :data:`~shoslif_sim.protocols.PLACE_COLUMNS` (its round, its kind's index into
    ``FRAME_KINDS``, its pose, its arc length).  States are codes (0-5: S A L LZ R RZ; -1:
    none)."""
    from .report import atomic_write_text

    cols = {c: trace[c] for c in TRACE_COLUMNS}
    labels = getattr(agent, "sample_labels", None)
    if labels is not None:
        idx = cols["retrieved"].astype(np.int64)
        got = labels(np.maximum(idx, 0))
        for name, v in zip(TRACE_LABELS, got):
            cols[name] = np.where(idx >= 0, v, np.nan if name.endswith("_deg") else -1)
    places = getattr(agent, "sample_places", None)
    where = None if places is None else places(np.maximum(cols["retrieved"], 0).astype(np.int64))
    if where is not None:  # where the retrieved sample was taught
        for name, v in zip(PLACE_COLUMNS, where.T):
            cols[f"retrieved_{name}"] = np.where(cols["retrieved"] >= 0, v, np.nan)
    ints = {"teacher_state", "agent_state", "corner", "predicted_state", "retrieved",
            "retrieved_prev_state", "retrieved_state", "retrieved_round",
            "retrieved_kind"}  # fmt: skip
    lines = [",".join(cols)]
    for row in zip(*cols.values()):
        lines.append(",".join(
            str(int(v)) if c in ints and np.isfinite(v) else f"{float(v):.6g}"
            for c, v in zip(cols, row)
        ))  # fmt: skip
    atomic_write_text(path, "\n".join(lines) + "\n")
    return str(path)


def plot_trajectories(lay, traj, path, title: str) -> str:
    """The laps ``traj`` (``[(xy points, outcome)]``) over the floor plan ``lay``."""
    plt = pyplot()

    from .view import draw_plan

    x0, y0, x1, y1 = lay.bounds
    w = max(6.0, min(14.0, (x1 - x0) / max(y1 - y0, 1) * 7))
    fig, ax = plt.subplots(figsize=(w, 7))
    draw_plan(ax, lay)
    _draw_trajectories(ax, traj)
    ax.set_title(title)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_trajectory_panels(lay, panels: dict[str, list], path, title: str) -> str:
    """One panel per agent (``{name: [(xy points, outcome)]}``) over the same floor plan,
    each titled with how many of its laps reached their goal."""
    plt = pyplot()

    from .view import draw_plan

    x0, y0, x1, y1 = lay.bounds
    aspect = (x1 - x0) / max(y1 - y0, 1.0)
    n = max(1, len(panels))
    cols = n if n <= 4 else -(-n // 2)
    if aspect >= 1.5:  # wide plans: at most two a row
        cols = min(cols, 2)
    rows = -(-n // cols)
    size = 3.4
    fig, axes = plt.subplots(rows, cols, figsize=(cols * size * min(max(aspect, 0.7), 2.0),
                             rows * size + 0.6), squeeze=False)  # fmt: skip
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax, (name, traj) in zip(axes.flat, panels.items()):
        draw_plan(ax, lay)
        _draw_trajectories(ax, traj)
        goals = sum(outcome == "goal" for _, outcome in traj)
        ax.set_title(f"{name}: {goals}/{len(traj)} reached the goal", fontsize=9)
        ax.set_xlabel("")
        ax.set_ylabel("")
        ax.tick_params(labelsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)

"""The closed-loop benchmark: every agent x world x seed of a :class:`ClosedLoopConfig`.

A cell is one (world, agent, seed): the agent learns (trains on the teacher laps collected
for that world and seed, the dataset reused from the cache when it exists, or is taught on
line by :func:`~.teach.teach`), then drives ``laps`` consecutive laps under each condition
with drive seed ``seed + 1``, and, with ``supervised``, one more lap per condition with a
teacher who takes over when the robot strays (PilotNet's autonomy).

The figures over seeds are the mean, the standard deviation and a 95 % interval (Student's
t) of each metric, per world, agent and condition; failures are counted by junction type.
Trajectories are drawn over each floor plan, and a GIF shows each agent's first steps; with
``outputs.models`` each cell's learned agent is kept, for replays.
"""

from __future__ import annotations

import io
import math
import re
import time
from pathlib import Path
from typing import Any

import numpy as np

from .config import AgentEntry, ClosedLoopConfig, resolved
from .report import write_json, write_table

METRICS = {  # key in a drive's result: the column's name
    "route_completion": "route completion",
    "laps_completed": "laps completed",
    "collisions": "collisions",
    "novelty_stops": "novelty stops",
    "mean_abs_lateral_m": "mean abs lateral (m)",
    "max_abs_lateral_m": "max abs lateral (m)",
    "mean_abs_heading_err_deg": "mean abs heading error (deg)",
    "autonomy": "autonomy (supervised)",
}


def cell_id(world: str, agent: str, seed: int) -> str:
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "-", Path(world).stem if world.endswith(".yaml") else world)
    return f"{safe}__{agent}__s{seed}"


def cells(config: ClosedLoopConfig) -> list[dict]:
    """The cells of a config, each a plain description a worker can run alone."""
    data = resolved(config)
    out = []
    for world in config.worlds:
        w = str(Path(world).resolve()) if world.endswith((".yaml", ".yml")) else world
        for i, agent in enumerate(config.agents):
            for seed in config.seeds:
                out.append({"id": cell_id(world, agent.key, seed), "config": data, "world": w,
                            "agent": i, "seed": int(seed)})  # fmt: skip
    return out


# ------------------------------------------------------------------------------ one cell
# what a cell keeps of each teaching round (``teach``'s history has the check drives too)
TEACHING_RECORD = ("driver", "frames", "accepted", "accepted_by_kind", "interventions",
                   "learner_completed")  # fmt: skip


def learn(entry: AgentEntry, config: ClosedLoopConfig, world: str, seed: int):
    """The agent of ``entry``, learned on ``world`` with ``seed``; and what learning took."""
    from shoslif_sim.envs.config import EnvConfig
    from shoslif_sim.protocols import CameraAware
    from shoslif_sim.registry import make_agent

    from .collect import cached_collection
    from .teach import teach

    agent = make_agent(entry.name, entry.params, seed=seed)
    env = {**config.env, **config.learn_env}
    t0 = time.perf_counter()
    if entry.how == "teach":
        settings = config.teaching_for(entry)
        res = teach(agent, world, settings, seed=seed, env_config=env, check_env_config=env)
        record = [{k: r[k] for k in TEACHING_RECORD} for r in res["rounds"]]
        info = {"how": "teach", "samples": res["accepted_samples"], "rounds": res["laps_taught"],
                "teaching": record}  # fmt: skip
    else:
        d = config.data
        ds = cached_collection(world, d.laps, d.protocol, seed, d.spacing_m, False, env)
        batch = ds.load()
        agent.fit(batch)
        if isinstance(agent, CameraAware):  # the camera of the images it learned
            agent.remember_camera(EnvConfig.from_overrides(env).camera.model_dump())
        info = {"how": "train", "samples": len(batch), "dataset": ds.path.name}
    info["seconds"] = round(time.perf_counter() - t0, 2)
    return agent, info


def run_cell(cell: dict) -> dict:
    """Learn, then drive under every condition (see the module docstring)."""
    from .drive import drive, supervised_lap
    from .report import annotated_view

    config = ClosedLoopConfig.model_validate(cell["config"])
    entry = config.agents[cell["agent"]]
    world, seed = cell["world"], cell["seed"]
    agent, learned = learn(entry, config, world, seed)
    files = {f"models/{cell['id']}.shoslif": _model_bytes(agent)} if config.outputs.models else {}
    first_cell = seed == config.seeds[0]
    drive_seeds = config.drive_seeds or [seed + 1]
    drives = {}
    for k, (name, overrides) in enumerate(config.conditions.items()):
        env = {**config.env, **overrides}
        gif = config.outputs.gif_steps if (first_cell and k == 0) else 0
        per = {}
        for j, ds in enumerate(drive_seeds):
            per[ds] = drive(agent, world, config.laps, seed=ds, env_config=env,
                            views=gif if j == 0 else 0,
                            trajectories=config.outputs.trajectories)  # fmt: skip
        summary = _drives_summary(per)
        if config.supervised:
            sup = supervised_lap(
                agent,
                world,
                seed=drive_seeds[0],
                env_config=env,
                safe_lateral_m=config.teaching.intervention.safe_lateral_m,
                safe_heading_deg=config.teaching.intervention.safe_heading_deg,
            )
            summary["autonomy"] = sup["autonomy"]
            summary["supervised"] = sup
        drives[name] = summary
        d = per[drive_seeds[0]]
        if gif and d.get("views"):
            frames = [
                annotated_view(img, f"{_state(st)} {cmd[0]:+5.1f} deg {cmd[1]:.2f} m/s", scale=3)
                for img, cmd, st in d["views"][:gif]
            ]
            files[f"gifs/{cell['id']}.gif"] = _gif_bytes(frames)
    return {"world": config.worlds[_world_index(config, world)], "agent": entry.key,
            "seed": seed, "learned": learned, "drives": drives, "_files": files}  # fmt: skip


def _drives_summary(per: dict[int, dict]) -> dict[str, Any]:
    """One condition's drives (drive seed -> :func:`~.drive.drive`'s result) as a cell's
    figures: each metric, averaged over the drives when there are several; every failure
    (with its drive seed); and per drive seed its laps, collisions and novelty stops."""
    ds = list(per)
    out: dict[str, Any] = {}
    for m in METRICS:
        vals = [per[s][m] for s in ds if per[s].get(m) is not None]
        if vals:
            out[m] = vals[0] if len(ds) == 1 else float(np.mean(vals))
    out["failures"] = [{**f, "drive_seed": s} for s in ds for f in per[s]["failures"]]
    out["steps"] = int(sum(per[s]["steps"] for s in ds))
    out["seconds"] = round(float(sum(per[s]["seconds"] for s in ds)), 2)
    out["trajectories"] = [t for s in ds for t in per[s].get("trajectories", [])]
    out["by_drive_seed"] = {
        str(s): {k: per[s].get(k) for k in ("laps", "laps_completed", "collisions",
                                             "novelty_stops", "route_completion",
                                             "memory_growth", "retrieval_rate_ratio",
                                             "per_lap")}
        for s in ds
    }  # fmt: skip
    return out


def _world_index(config: ClosedLoopConfig, world: str) -> int:
    for i, w in enumerate(config.worlds):
        if w == world or (w.endswith((".yaml", ".yml")) and str(Path(w).resolve()) == world):
            return i
    raise ValueError(f"{world} is not a world of the config")


def _state(code) -> str:
    from shoslif_sim.vocabulary import STATE_NAMES

    return STATE_NAMES[code] if code is not None and 0 <= code < len(STATE_NAMES) else "-"


def _model_bytes(agent) -> bytes:
    """The agent's model file (``agent.save``), as bytes for the run's directory."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "model.shoslif"
        agent.save(path)
        return path.read_bytes()


def _gif_bytes(frames) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    ims = [Image.fromarray(f) for f in frames]
    ims[0].save(buf, format="GIF", save_all=True, append_images=ims[1:], duration=167, loop=0,
                optimize=True)  # fmt: skip
    return buf.getvalue()


# ---------------------------------------------------------------------------- the figures
def interval(values) -> dict[str, float | None]:
    """Mean, standard deviation (n - 1) and the half-width of a 95 % interval (Student's t)
    of the finite values; None where there are too few."""
    v = np.array([x for x in values if x is not None and math.isfinite(x)], np.float64)
    if len(v) == 0:
        return {"mean": None, "std": None, "ci95": None, "n": 0}
    if len(v) == 1:
        return {"mean": float(v[0]), "std": None, "ci95": None, "n": 1}
    from scipy import stats

    sd = float(v.std(ddof=1))
    half = float(stats.t.ppf(0.975, len(v) - 1) * sd / math.sqrt(len(v)))
    return {"mean": float(v.mean()), "std": sd, "ci95": half, "n": int(len(v))}


def _fmt(s: dict[str, Any]) -> str:
    if s["mean"] is None:
        return "-"
    text = f"{s['mean']:.3g}"
    if s["std"] is not None:
        text += f" ± {s['std']:.2g} [±{s['ci95']:.2g}]"
    return text


def summarise(config: ClosedLoopConfig, outcomes: list[dict]) -> dict[str, Any]:
    """The figures over seeds per world, agent and condition, and the failures by junction
    type."""
    done = [o["result"] for o in outcomes if o["status"] == "done"]
    table, failures = [], {}
    for cond in config.conditions:
        for world in config.worlds:
            for agent in (a.key for a in config.agents):
                mine = [r for r in done if r["world"] == world and r["agent"] == agent]
                row = {"condition": cond, "world": world, "agent": agent, "seeds": len(mine)}
                for m in METRICS:
                    row[m] = interval([r["drives"][cond].get(m) for r in mine])
                table.append(row)
                for r in mine:
                    for f in r["drives"][cond]["failures"]:
                        key = (cond, world, agent, int(f.get("corner") or 0),
                               failure_key(f), f["kind"])  # fmt: skip
                        failures[key] = failures.get(key, 0) + 1
    out: dict[str, Any] = {"table": table}
    if config.drive_seeds:
        out["drive_seeds"] = _by_drive_seed(config, done)
    return out | {
        "failures": [
            {
                "condition": c,
                "world": w,
                "agent": a,
                "corner": n_c,
                "junction_type": j,
                "kind": k,
                "count": n,
            }
            for (c, w, a, n_c, j, k), n in sorted(failures.items())
        ],  # fmt: skip
    }


PLACE_NOTE = (
    "A junction type (LZ) counts the failures inside that junction's zone, from the "
    "teacher's A before a turn (the entry of a junction passed straight) to where it is "
    "clear; S>LZ those on the straight before it."
)


def failure_key(f: dict) -> str:
    """A failure's group in the tables by junction type: the type (``LZ``) at the junction,
    ``S>LZ`` on the straight before it (``none`` with no junction ahead)."""
    t = f.get("junction_type") or "none"
    return f"S>{t}" if f.get("place") == "straight" and t != "none" else t


def _by_drive_seed(config: ClosedLoopConfig, done: list[dict]) -> list[dict[str, Any]]:
    """Per condition, world, agent and learning seed: what learning kept, and the laps of
    each drive seed (of ``config.laps``), how many drives completed every lap, and the
    failures by junction type."""
    rows = []
    for cond in config.conditions:
        for world in config.worlds:
            for agent in (a.key for a in config.agents):
                for r in sorted((r for r in done if r["world"] == world and r["agent"] == agent),
                                key=lambda r: r["seed"]):  # fmt: skip
                    d = r["drives"][cond]
                    by_type: dict[str, int] = {}
                    for f in d["failures"]:
                        t = failure_key(f)
                        by_type[t] = by_type.get(t, 0) + 1
                    by = d["by_drive_seed"]
                    laps = {s: v["laps_completed"] for s, v in by.items()}
                    rows.append({
                        "condition": cond, "world": world, "agent": agent, "seed": r["seed"],
                        "samples": r["learned"].get("samples"),
                        "teaching_laps": r["learned"].get("rounds"),
                        "laps": laps, "of_laps": config.laps,
                        "full_drives": sum(v == config.laps for v in laps.values()),
                        "failures_by_type": dict(sorted(by_type.items())),
                        "memory_growth": {s: v.get("memory_growth") for s, v in by.items()},
                        "retrieval_rate_ratio": {s: v.get("retrieval_rate_ratio")
                                                 for s, v in by.items()},
                    })  # fmt: skip
    return rows


def _per_seed(values: dict[str, float | None], fmt: str) -> str:
    """``drive seed:figure`` for each drive seed, ``-`` where there is none."""
    return " ".join(f"{s}:{'-' if v is None else fmt.format(v)}" for s, v in values.items())


def write_outputs(run: Path, config: ClosedLoopConfig, outcomes: list[dict],
                  figures: dict[str, Any]) -> dict[str, Any]:  # fmt: skip
    """Tables (Markdown and CSV) and trajectory plots of a run; returns the paths."""
    from shoslif_sim.worlds import load_layout

    from .drive import plot_trajectory_panels

    files: dict[str, Any] = {}
    header = ["condition", "world", "agent", "seeds", *METRICS.values()]
    rows = [[r["condition"], r["world"], r["agent"], r["seeds"], *(_fmt(r[m]) for m in METRICS)]
            for r in figures["table"]]  # fmt: skip
    files["table"] = write_table(
        run / "closed_loop", header, rows, title=f"{config.experiment}: closed loop",
        note=f"Mean ± standard deviation [95 % interval, Student's t] over the seeds "
        f"{config.seeds}; {config.laps} lap(s) per drive"
        + (f", each seed's figure the mean of its drives on drive seeds {config.drive_seeds}"
           if config.drive_seeds else "")
        + "; autonomy from one supervised lap (1 - interventions x 6 s / time).",
    )  # fmt: skip
    frows = [[f["condition"], f["world"], f["agent"], f["corner"], f["junction_type"], f["kind"],
              f["count"]] for f in figures["failures"]]  # fmt: skip
    by_type: dict[tuple, int] = {}
    for f in figures["failures"]:
        key = (f["condition"], f["agent"], f["junction_type"])
        by_type[key] = by_type.get(key, 0) + f["count"]
    files["failures"] = write_table(
        run / "failures",
        ["condition", "world", "agent", "corner", "junction type", "kind", "count"], frows,
        title="Failures by corner (over all seeds; the corner being approached or passed)",
        note=PLACE_NOTE,
    )  # fmt: skip
    files["failures_by_type"] = write_table(
        run / "failures_by_type", ["condition", "agent", "junction type", "failures"],
        [[c, a, j, n] for (c, a, j), n in sorted(by_type.items())],
        title="Failures by junction type (over all worlds and seeds)",
        note=PLACE_NOTE,
    )  # fmt: skip
    if figures.get("drive_seeds"):
        files["drive_seeds"] = write_table(
            run / "drive_seeds",
            ["condition", "world", "agent", "seed", "samples", "teaching laps",
             "laps per drive seed", "drives with every lap", "failures by junction type",
             "memory growth", "retrieval rate ratio"],
            [[r["condition"], r["world"], r["agent"], r["seed"], r["samples"],
              r["teaching_laps"] if r["teaching_laps"] is not None else "-",
              " ".join(f"{s}:{n}" for s, n in r["laps"].items()),
              f"{r['full_drives']} of {len(r['laps'])}",
              ", ".join(f"{t} {n}" for t, n in r["failures_by_type"].items()) or "none",
              _per_seed(r["memory_growth"], "{:+.1%}"),
              _per_seed(r["retrieval_rate_ratio"], "{:.3f}")]
             for r in figures["drive_seeds"]],
            title=f"{config.experiment}: laps of {config.laps} per drive seed",
            note="Each learned agent drives once per drive seed (drive seed:laps completed); "
            "teaching laps: the teacher's lap and the learner rounds (agents that train: -); "
            "memory growth: the process's resident memory from the end of the first lap to the "
            "end of the last; retrieval rate ratio: the agent's retrievals per second of its "
            "own time, second half of the laps over the first (- with one lap). " + PLACE_NOTE,
        )  # fmt: skip
    if config.outputs.trajectories:
        done = [o["result"] for o in outcomes if o["status"] == "done"]
        files["trajectories"] = []
        for cond in config.conditions:
            for world in config.worlds:
                panels = {}
                for agent in (a.key for a in config.agents):
                    traj = [(np.array(p), out) for r in done
                            if r["world"] == world and r["agent"] == agent
                            for p, out in r["drives"][cond]["trajectories"] if p]  # fmt: skip
                    if traj:
                        panels[agent] = traj
                if not panels:
                    continue
                stem = re.sub(r"[^A-Za-z0-9_.-]+", "-", f"trajectories_{world}_{cond}")
                seeds = ", ".join(map(str, config.seeds))
                seeds = f"seed{'s' if len(config.seeds) > 1 else ''} {seeds}"
                files["trajectories"].append(plot_trajectory_panels(
                    load_layout(world), panels, run / f"{stem}.png",
                    f"{config.experiment}: {world}, {cond} ({seeds})",
                ))  # fmt: skip
    return files


def headline(figures: dict[str, Any]) -> str:
    """A line for the results index: mean route completion per agent."""
    by_agent: dict[str, list[float]] = {}
    for r in figures["table"]:
        if r["route_completion"]["mean"] is not None:
            by_agent.setdefault(r["agent"], []).append(r["route_completion"]["mean"])
    return "; ".join(f"{a} {np.mean(v):.2f}" for a, v in by_agent.items()) + " (route completion)"


def results(run: Path, config, outcomes: list[dict], wall_s: float) -> dict[str, Any]:
    """The run's figures, tables and plots (what ``shoslif-sim run`` prints as ``table``)."""
    figures = summarise(config, outcomes)
    files = write_outputs(run, config, outcomes, figures)
    write_json(run / "figures.json", figures)
    return {
        "table": figures["table"],
        "failures_by_corner": figures["failures"],
        **({"drive_seeds": figures["drive_seeds"]} if "drive_seeds" in figures else {}),
        "files": files,
        "headline": headline(figures),
        "table_markdown": (run / "closed_loop.md").read_text(),
    }

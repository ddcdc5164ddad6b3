"""Thesis chapter 4 and appendix B: state-based SHOSLIF-N on ``eb3_loop``, against stateless.

One run teaches ``shoslif-state`` (the teacher's lap, with fan shots, then one lap driven by
the learner, the teacher taking the joystick when the robot strays and every frame where the
learner is wrong learned: two laps of teaching), trains the stateless ``shoslif-mdf`` on the
frames of the same teacher drive, and lets both drive consecutive laps with lighting
randomisation and passers-by.  Both see through a 120-degree fish-eye lens, as the thesis's
robot did.  The settings are in ``experiments/configs/chapter4.yaml``.  From the drives and
the learned tree:

* closed loop: laps completed, collisions, novelty stops, where each agent failed;
* Fig. 4.8: the state sequence over more than two laps, with the corners marked;
* Fig. 4.9: heading commands with their states at corners;
* Fig. 4.10: trajectories around corner 4 (the RZ), stateless against state-based;
* Table B.1: the state-transition counts of the learned samples;
* Fig. 4.13: the learning time of each learned sample; the retrieval rate.
"""

from __future__ import annotations

import time
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from shoslif_sim.registry import make_agent
from shoslif_sim.vocabulary import STATE_NAMES
from shoslif_sim.worlds import load_layout

from ..drive import drive
from ..report import save_figure, write_json, write_table
from ..rollout import frames_to_batch
from ..teach import TeachingSettings, teach
from . import ArtefactContext, artefact

THESIS = {
    "learned_samples": 272,
    "learning_time_s": 26.0,
    "max_learning_s": 1.0,
    "retrieval_hz": 6.0,
    "machine": "SUN SPARC-10 (learning), SPARC-1 (driving)",
    "stateless": "usually failed at corner 4 (the RZ)",
    "state_based": "ran > 5 h without fault",
}


class Settings(BaseModel):
    """Every number of the chapter, given by ``experiments/configs/chapter4.yaml``: the
    world, the laps of each agent, the env of teaching and driving, the parameters of
    ``shoslif-state`` (``agent``) and of the stateless ``shoslif-mdf``, and the teaching."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    world: str
    laps: int = Field(ge=1)
    stateless_laps: int = Field(ge=1)
    env: dict[str, Any]
    agent: dict[str, Any]
    stateless: dict[str, Any]
    teaching: TeachingSettings
    quick: dict[str, Any] = {}


class Context(ArtefactContext):
    """One run: state-based SHOSLIF-N taught on the settings' world, the stateless agent
    trained on the same teacher frames, and both driving."""

    settings: Settings

    @property
    def world(self) -> str:
        return self.settings.world

    @cached_property
    def layout(self):
        return load_layout(self.world)

    @cached_property
    def run(self) -> dict[str, Any]:
        return run_state_experiment(self.out, self.settings, seed=self.seed)

    def summary(self) -> dict[str, Any]:
        if "run" not in self.__dict__:
            return {}
        r = self.run
        return {
            "world": self.world,
            "settings": self.settings.model_dump(mode="json"),
            "teaching": {k: v for k, v in r["taught"].items() if k != "tree"},
            "teacher_frames": r["teacher_frames"],
            "teach_s": round(r["teach_s"], 1),
        }


def run_state_experiment(
    out: Path, settings: Settings, seed: int = 0, progress: bool = False
) -> dict[str, Any]:
    """Teach ``shoslif-state`` as ``settings`` say, train the stateless ``shoslif-mdf`` on
    the frames of the same teacher drive, and let both drive consecutive laps."""
    world, env = settings.world, settings.env
    out.mkdir(parents=True, exist_ok=True)
    agent = make_agent("shoslif-state", {**settings.agent, "random_state": seed})
    record: list = []
    t0 = time.perf_counter()
    taught = teach(
        agent,
        world,
        settings.teaching,
        seed=seed,
        env_config=env,
        check_env_config=env,
        record=record,
        progress=progress,
    )
    teach_s = time.perf_counter() - t0
    agent.save(out / "shoslif_state.shoslif")
    stateless = make_agent("shoslif-mdf", {**settings.stateless, "random_state": seed})
    stateless.fit(frames_to_batch(record, world))
    stateless.remember_camera(agent.learned_camera())  # it learned from the same frames
    stateless.save(out / "shoslif_mdf.shoslif")
    state_drive = drive(
        agent,
        world,
        settings.laps,
        seed=seed + 1,
        env_config=env,
        trace=True,
        trajectory_png=out / "state_based_laps.png",
    )
    stateless_drive = drive(
        stateless,
        world,
        settings.stateless_laps,
        seed=seed + 1,
        env_config=env,
        trace=True,
        trajectory_png=out / "stateless_laps.png",
    )
    # the retrieval rate: one act per frame, timed on frames of the drive's own kind
    imgs = np.array([f.image for f in record[:: max(1, len(record) // 300)]])
    agent.reset_state()
    ts = []
    for img in imgs:
        t1 = time.perf_counter()
        agent.act(img)
        ts.append(time.perf_counter() - t1)
    return {
        "agent": agent,
        "stateless": stateless,
        "taught": taught,
        "teach_s": teach_s,
        "state_drive": state_drive,
        "stateless_drive": stateless_drive,
        "act_ms_median": float(np.median(ts)) * 1e3,
        "teacher_frames": len(record),
    }


def _summary(d: dict) -> dict:
    keys = (
        "laps",
        "laps_completed",
        "collisions",
        "novelty_stops",
        "route_completion",
        "mean_abs_lateral_m",
        "max_abs_lateral_m",
        "mean_abs_heading_err_deg",
        "min_correlation",
        "failures",
    )
    return {k: d.get(k) for k in keys}


@artefact("closed-loop")
def closed_loop(ctx: Context) -> dict[str, Any]:
    """Laps, collisions and novelty stops of both agents, and where each failed."""
    r, out = ctx.run, ctx.out
    res = {
        "state_based": _summary(r["state_drive"]),
        "stateless": _summary(r["stateless_drive"]),
        "learned_samples": r["agent"].n_learned,
        "laps_taught": r["taught"]["laps_taught"],
        "thesis": THESIS,
    }
    rows = [
        [
            name,
            d["laps"],
            d["laps_completed"],
            d["collisions"],
            d["novelty_stops"],
            round(d["route_completion"], 3),
            "; ".join(
                f"lap {f['lap']}: {f['kind']} at corner {f['corner']} ({f['junction_type']})"
                for f in d["failures"]
            )
            or "none",
        ]
        for name, d in (
            ("shoslif-state", res["state_based"]),
            ("shoslif-mdf (stateless)", res["stateless"]),
        )
    ]
    res["files"] = write_table(
        out / "closed_loop",
        [
            "agent",
            "laps",
            "completed",
            "collisions",
            "novelty stops",
            "route completion",
            "failures",
        ],
        rows,
        title=f"Closed loop on {ctx.world}, lighting randomised, passers-by on",
        note=f"Both learned from the same teacher drive; "
        f"shoslif-state kept {res['learned_samples']} samples. The "
        f"thesis: the stateless robot usually failed at corner 4; "
        f"the state-based one ran for over 5 hours without fault.",
    )
    write_json(out / "closed_loop.json", res)
    return res


def _corner_entries(lay) -> list[tuple[int, str, float]]:
    return [(z.corner, z.type, z.s_enter) for z in lay.zones if z.turns]


@artefact("fig-4.8")
def fig_4_8(ctx: Context) -> dict[str, Any]:
    """The state sequence over consecutive laps, with the corners marked."""
    r, out = ctx.run, ctx.out
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = r["state_drive"]["trace"]
    fig, ax = plt.subplots(figsize=(14, 3.4))
    ax.step(tr["t_s"] / 60, tr["agent_state"], where="post", lw=0.8, label="agent (voted)")
    ax.plot(tr["t_s"] / 60, tr["teacher_state"], lw=0.5, alpha=0.5, label="teacher")
    corner = tr["corner"].astype(int)
    st = tr["agent_state"].astype(int)
    for i in np.nonzero((st[1:] >= 2) & (st[:-1] < 2))[0]:
        ax.text(tr["t_s"][i + 1] / 60, 5.3, str(corner[i + 1]), fontsize=7, ha="center")
    ax.set_yticks(range(6), STATE_NAMES)
    ax.set_xlabel("time (min)")
    ax.set_ylim(-0.5, 5.8)
    ax.legend(loc="lower right", fontsize=7)
    ax.set_title("Fig. 4.8: state sequence over consecutive laps (digits: corners)")
    fig.tight_layout()
    agree = float(np.mean(tr["agent_state"] == tr["teacher_state"]))
    res = {
        "png": save_figure(fig, out / "fig_4_8.png"),
        "steps": int(len(st)),
        "agreement_with_teacher": round(agree, 4),
        "laps_shown": r["state_drive"]["laps_completed"],
    }
    write_json(out / "fig_4_8.json", res)
    return res


@artefact("fig-4.9")
def fig_4_9(ctx: Context) -> dict[str, Any]:
    """Heading commands with their states at corners, and in a straight."""
    r, out, lay = ctx.run, ctx.out, ctx.layout
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = r["state_drive"]["trace"]
    entries = _corner_entries(lay)
    picks = [e for e in entries if e[1] in ("L", "RZ", "T")][:3]
    fig, axs = plt.subplots(1, len(picks) + 1, figsize=(4 * (len(picks) + 1), 3.2), squeeze=False)
    axs = axs[0]
    res = {}
    for ax, (c, typ, s0) in zip(axs, picks):
        m = (tr["s_m"] > s0 - 6) & (tr["s_m"] < s0 + 8)
        first = np.nonzero(m)[0]
        if len(first):  # the first lap's pass only
            run = first[: np.argmax(np.diff(first, append=first[-1] + 2) > 1) + 1]
            ax.plot(tr["s_m"][run] - s0, tr["heading_cmd_deg"][run], lw=0.8, label="command")
            ax.plot(
                tr["s_m"][run] - s0,
                tr["teacher_correction_deg"][run],
                lw=0.6,
                alpha=0.6,
                label="teacher",
            )
            ax2 = ax.twinx()
            ax2.step(
                tr["s_m"][run] - s0, tr["agent_state"][run], where="post", color="gray", lw=0.6
            )
            ax2.set_yticks(range(6), STATE_NAMES, fontsize=6)
            res[f"corner_{c}"] = {
                "type": typ,
                "max_command_deg": round(float(np.abs(tr["heading_cmd_deg"][run]).max()), 2),
            }
        ax.set_title(f"corner {c} ({typ})", fontsize=9)
        ax.set_xlabel("metres from the junction")
    m = (tr["s_m"] > 20) & (tr["s_m"] < 50)
    axs[-1].plot(tr["s_m"][m], tr["heading_cmd_deg"][m], ",", alpha=0.6)
    axs[-1].set_title("a straight section", fontsize=9)
    res["straight_std_deg"] = (
        round(float(np.std(tr["heading_cmd_deg"][m])), 3) if m.any() else None
    )
    axs[0].legend(fontsize=7)
    axs[0].set_ylabel("heading command (deg)")
    fig.suptitle("Fig. 4.9: heading commands and states (grey) at corners", fontsize=9)
    fig.tight_layout()
    res["png"] = save_figure(fig, out / "fig_4_9.png")
    write_json(out / "fig_4_9.json", res)
    return res


@artefact("fig-4.10")
def fig_4_10(ctx: Context) -> dict[str, Any]:
    """Trajectories around corner 4 (the RZ), stateless against state-based."""
    r, out, lay = ctx.run, ctx.out, ctx.layout
    if not any(z.corner == 4 for z in lay.zones):
        return {"skipped": f"{ctx.world} has no corner 4"}
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..view import draw_plan

    z = next(z for z in lay.zones if z.corner == 4)
    cx, cy = z.center
    fig, axs = plt.subplots(1, 2, figsize=(12, 5))
    res = {}
    for ax, (name, d) in zip(
        axs,
        (
            ("stateless shoslif-mdf", r["stateless_drive"]),
            ("state-based shoslif-state", r["state_drive"]),
        ),
    ):
        draw_plan(ax, lay)
        tr = d["trace"]
        ax.plot(tr["x_m"], tr["y_m"], ".", ms=0.8, color="#2060c0")
        for f in d["failures"]:
            ax.plot(f["pose"][0], f["pose"][1], "x", color="#d03020", ms=10, mew=2)
        ax.set_xlim(cx - 14, cx + 14)
        ax.set_ylim(cy - 10, cy + 10)
        fails = [f for f in d["failures"] if f["corner"] == 4]
        at4 = np.asarray(tr["corner"]) == 4  # approaching or passing corner 4
        arrivals = int(at4[0]) + int(np.sum(at4[1:] & ~at4[:-1])) if len(at4) else 0
        ax.set_title(
            f"{name}: reached corner 4 {arrivals}x, {len(fails)} failures there", fontsize=9
        )
        res[name] = {
            "arrivals_at_corner_4": arrivals,
            "failures_at_corner_4": len(fails),
            "failures": len(d["failures"]),
        }
    fig.suptitle("Fig. 4.10: trajectories around corner 4 (RZ)", fontsize=9)
    fig.tight_layout()
    res["png"] = save_figure(fig, out / "fig_4_10.png")
    write_json(out / "fig_4_10.json", res)
    return res


@artefact("table-b.1")
def table_b_1(ctx: Context) -> dict[str, Any]:
    """The state-transition counts of the learned samples."""
    r, out = ctx.run, ctx.out
    tr = r["agent"].transitions_
    rows = [[STATE_NAMES[i]] + tr[i].tolist() + [int(tr[i].sum())] for i in range(6)]
    rows.append(["total"] + tr.sum(0).tolist() + [int(tr.sum())])
    files = write_table(
        out / "table_b_1",
        ["previous \\ current"] + list(STATE_NAMES) + ["total"],
        rows,
        title=f"Table B.1: state transitions of the {int(tr.sum())} learned "
        f"samples (thesis: about {THESIS['learned_samples']})",
    )
    res = {
        "transitions": tr.tolist(),
        "learned": int(tr.sum()),
        "files": files,
        "thesis_learned": THESIS["learned_samples"],
    }
    write_json(out / "table_b_1.json", res)
    return res


@artefact("fig-4.13")
def fig_4_13(ctx: Context) -> dict[str, Any]:
    """The learning time of each learned sample; the retrieval rate."""
    r, out = ctx.run, ctx.out
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array(r["agent"].learning_times_ms)
    fig, ax = plt.subplots(figsize=(8, 3.2))
    ax.plot(np.arange(1, len(t) + 1), t, lw=0.6)
    ax.set_xlabel("learned sample")
    ax.set_ylabel("learning time (ms)")
    rate = 1e3 / r["act_ms_median"]
    ax.set_title(
        f"Fig. 4.13: {len(t)} samples learned in {t.sum() / 1e3:.1f} s (max "
        f"{t.max():.0f} ms); retrieval {rate:.0f} Hz",
        fontsize=9,
    )
    fig.tight_layout()
    res = {
        "png": save_figure(fig, out / "fig_4_13.png"),
        "samples": int(len(t)),
        "total_s": round(float(t.sum() / 1e3), 3),
        "max_ms": round(float(t.max()), 3),
        "median_ms": round(float(np.median(t)), 3),
        "retrieval_hz": round(rate, 1),
        "act_ms_median": round(r["act_ms_median"], 3),
        "thesis": {
            k: THESIS[k]
            for k in (
                "learned_samples",
                "learning_time_s",
                "max_learning_s",
                "retrieval_hz",
                "machine",
            )
        },
    }
    write_json(out / "fig_4_13.json", res)
    return res

"""Thesis chapter 4 and appendix B: state-based SHOSLIF-N on ``eb3_loop``, against stateless.

One run teaches ``shoslif-state`` (the teacher's lap, with fan shots, then one lap driven by
the learner, the teacher taking the joystick when the robot strays and every frame where the
learner is wrong learned: two laps of teaching), trains the stateless ``shoslif-mdf`` and the
two networks of section 4.6 (``alvinn``, the MLP; ``robin``, the RBF network) on the frames of
the same teacher drive, and lets them all drive consecutive laps with lighting randomisation
and passers-by.  All see through a 120-degree fish-eye lens, as the thesis's robot did.  The
settings are in ``experiments/configs/chapter4.yaml``.  From the drives and the learned tree:

* closed loop: laps completed, collisions, novelty stops, where each agent failed;
* Fig. 4.8: the state sequence over more than two laps, with the corners marked;
* Fig. 4.9: heading commands with their states at corners;
* Fig. 4.10: trajectories around corner 4 (the RZ), stateless against state-based;
* Table B.1: the state-transition counts of the learned samples, beside the thesis's;
* Fig. 4.13: the learning time of each learned sample; the retrieval rate;
* networks on the loop (section 4.6.3, its last paragraph): the MLP and the RBF network
  driving the loop, and where they failed, by corner.

Each artefact declares the thesis's claims about it (:class:`~.Claim`), checked from its
figures.
"""

from __future__ import annotations

import time
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from shoslif_sim.registry import agent_spec, make_agent
from shoslif_sim.vocabulary import CONTROL_HZ, STATE_NAMES
from shoslif_sim.worlds import load_layout

from ..drive import drive, plot_trajectory_panels
from ..report import atomic_write_text, pyplot, save_figure, write_json, write_table
from ..teach import TeachingSettings
from . import ArtefactContext, Claim, artefact

# Table B.1 of the thesis (appendix B): the state transitions of the 272 training samples of
# the loop, rows the previous state, columns the current one, codes 0-5 = S A L LZ R RZ
THESIS_TABLE_B1 = (
    (94, 23, 0, 0, 0, 0),
    (0, 21, 18, 6, 3, 3),
    (8, 0, 44, 0, 0, 0),
    (3, 0, 0, 9, 0, 0),
    (3, 0, 0, 0, 23, 0),
    (3, 0, 0, 0, 0, 11),
)

THESIS = {
    "learned_samples": 272,  # Table B.1's total (appendix B's text says 273 samples)
    "learning_time_s": 26.0,  # 272 samples in a batch, on a SUN SPARC-10 (section 4.5)
    "max_learning_s": 1.0,  # "within 1 second" a sample (Fig. 4.13)
    "most_learning_s": 0.3,  # "for most of the training samples ... less than 0.3 second"
    "retrieval_hz": 6.0,  # on the robot's SPARC-1 (section 4.5)
    "machine": "SUN SPARC-10 (learning), SPARC-1 (driving)",
    "stateless": "usually failed at corner 4 (the RZ)",
    "state_based": "ran > 5 h without fault",
    "networks": "MLP and RBFN had a very hard time on the loop, especially at corners 3 "
    "and 4 (section 4.6.3)",
    "table_b1": [list(r) for r in THESIS_TABLE_B1],
}

TURN_STATES = (2, 3, 4, 5)  # L, LZ, R, RZ: the states of a turn (Fig. 4.4)


class Settings(BaseModel):
    """Every number of the chapter, given by ``experiments/configs/chapter4.yaml``: the
    world, the laps of each agent, the env of teaching and driving, the parameters of
    ``shoslif-state`` (``agent``), of the stateless ``shoslif-mdf`` and of the networks of
    section 4.6 (``networks``: registered agent name -> parameters), and the teaching."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    world: str
    laps: int = Field(ge=1)
    stateless_laps: int = Field(ge=1)
    network_laps: int = Field(ge=1)
    env: dict[str, Any]
    agent: dict[str, Any]
    stateless: dict[str, Any]
    networks: dict[str, dict[str, Any]]
    teaching: TeachingSettings
    quick: dict[str, Any] = {}

    @field_validator("networks")
    @classmethod
    def _trainable(cls, v: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
        for name in v:
            if "datasets" not in agent_spec(name).capabilities:  # unknown names refused too
                raise ValueError(f"{name} does not learn from recorded drives")
        return v


class Context(ArtefactContext):
    """One run: state-based SHOSLIF-N taught on the settings' world, the stateless agent
    and the networks trained on the same teacher frames, and all of them driving."""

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

    @cached_property
    def networks(self) -> dict[str, Any]:
        """The networks of section 4.6 trained on the teacher frames of :attr:`run` and
        driving (:func:`run_networks`)."""
        r = self.run
        return run_networks(
            self.out, self.settings, r["batch"], r["agent"].learned_camera(), seed=self.seed
        )

    def summary(self) -> dict[str, Any]:
        if "run" not in self.__dict__:
            return {}
        r = self.run
        out = {
            "world": self.world,
            "settings": self.settings.model_dump(mode="json"),
            "teaching": {k: v for k, v in r["taught"].items() if k != "tree"},
            "teacher_frames": r["teacher_frames"],
            "teach_s": round(r["teach_s"], 1),
        }
        if "networks" in self.__dict__:
            out["network_fit_s"] = {
                n: round(d["fit_s"], 1) for n, d in self.networks["networks"].items()
            }
        return out


def run_state_experiment(
    out: Path, settings: Settings, seed: int = 0, progress: bool = False
) -> dict[str, Any]:
    """Teach ``shoslif-state`` as ``settings`` say, train the stateless ``shoslif-mdf`` on
    the frames of the same teacher drive, and let both drive consecutive laps.  The teacher
    frames are returned as ``batch`` (a SampleBatch), for the networks of section 4.6."""
    from ..chapter4_sets import taught_loop

    world, env = settings.world, settings.env
    out.mkdir(parents=True, exist_ok=True)
    # the teaching is shared with the ANN comparison (made once, cached)
    t = taught_loop(settings, seed, progress)
    agent, taught, teach_s, batch = t.agent, t.taught, t.teach_s, t.teacher
    agent.save(out / "shoslif_state.shoslif")
    stateless = make_agent("shoslif-mdf", {**settings.stateless, "random_state": seed})
    stateless.fit(batch)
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
    imgs = batch.image[:: max(1, len(batch) // 300)]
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
        "teacher_frames": len(batch),
        "batch": batch,
    }


def run_networks(
    out: Path, settings: Settings, batch, camera: dict[str, Any] | None, seed: int = 0
) -> dict[str, Any]:
    """Section 4.6.3's last paragraph: each network of ``settings.networks`` (``alvinn``, the
    MLP; ``robin``, the RBF network) trained on ``batch`` (the frames of chapter 4's teacher
    drive, as the stateless agent is), given the ``camera`` they were seen with, saved to
    ``out/<name>.shoslif``, and driving ``settings.network_laps`` consecutive laps of the
    chapter's world and env with the chapter's drive seed.  Returns ``{"networks": {name:
    {"agent", "fit_s", "drive"}}}``."""
    out.mkdir(parents=True, exist_ok=True)
    nets: dict[str, Any] = {}
    for name, params in settings.networks.items():
        net = make_agent(name, {"random_state": seed, **params})
        t0 = time.perf_counter()
        net.fit(batch)
        fit_s = time.perf_counter() - t0
        net.remember_camera(camera)
        net.save(out / f"{name}.shoslif")
        d = drive(
            net,
            settings.world,
            settings.network_laps,
            seed=seed + 1,
            env_config=settings.env,
            trajectory_png=out / f"{name}_laps.png",
            trajectories=True,
        )
        nets[name] = {"agent": net, "fit_s": fit_s, "drive": d}
    return {"networks": nets}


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
    out = {k: d.get(k) for k in keys}
    out["driven_h"] = round(d.get("steps", 0) / CONTROL_HZ / 3600, 3)  # simulated hours
    return out


def _corner_types(lay) -> dict[int, str]:
    """The route's corners (numbered in driving order) and their junction types."""
    return {z.corner: z.type for z in lay.zones if z.turns}


def failures_by_corner(d: dict, corner_types: dict[int, str]) -> dict[str, Any]:
    """Where a drive ``d`` (:func:`~shoslif_sim.experiments.drive.drive`'s result) failed,
    by corner (the corner being approached or passed, ``corner_types`` as
    :func:`_corner_types` gives them; 0: past the last corner of an open route): per corner
    its type and counts of failures by kind, and how many laps got past it (a completed lap
    passed every corner, a lap failing at corner c passed those before c); whether some lap
    passed the route's first corner; each failure's lap, kind, corner, type and arc length."""
    order = list(corner_types)
    rank = {c: i for i, c in enumerate(order)}
    rank[0] = len(order)  # past the last corner
    fails = d["failures"]
    by: dict[str, Any] = {}
    for f in fails:
        c = int(f["corner"])
        row = by.setdefault(
            str(c),
            {"type": corner_types.get(c, "-"), "failures": 0, "collisions": 0,
             "novelty_stops": 0, "time_limits": 0},
        )  # fmt: skip
        row["failures"] += 1
        kind = {"collision": "collisions", "novelty_stop": "novelty_stops"}.get(f["kind"])
        row[kind or "time_limits"] += 1
    done = int(d["laps_completed"])
    passed = {
        str(c): done + sum(rank.get(int(f["corner"]), -1) > rank[c] for f in fails) for c in order
    }
    return {
        "by_corner": dict(sorted(by.items(), key=lambda kv: rank.get(int(kv[0]), -1))),
        "passed": passed,
        "passed_first_corner": bool(order) and passed[str(order[0])] > 0,
        "failures": [
            {
                "lap": int(f["lap"]),
                "kind": f["kind"],
                "corner": int(f["corner"]),
                "type": corner_types.get(int(f["corner"]), "-"),
                "s_m": f.get("s_m"),
            }
            for f in fails
        ],
    }


def where_failed(by_corner: dict[str, Any]) -> str:
    """``by_corner`` (of :func:`failures_by_corner`) in words: 'corner 1 (T) x3; ...'."""
    return (
        "; ".join(f"corner {c} ({r['type']}) x{r['failures']}" for c, r in by_corner.items())
        or "no failure"
    )


def _share_at(by_corner: dict[str, Any], corners) -> tuple[int, int]:
    """(failures at ``corners``, all failures) of a ``by_corner``."""
    total = sum(r["failures"] for r in by_corner.values())
    return sum(r["failures"] for c, r in by_corner.items() if int(c) in corners), total


def _most(at: int, total: int) -> bool:
    """Whether ``at`` failures of ``total`` are most of them (more than half; none: no)."""
    return total > 0 and 2 * at > total


# ------------------------------------------------------------------------------ closed loop
def _laps_words(d: dict) -> str:
    return (
        f"{d['laps_completed']} of {d['laps']} laps, {d['collisions']} collisions, "
        f"{d['novelty_stops']} novelty stops"
    )


CLOSED_LOOP_CLAIMS = [
    Claim(
        "The state-based navigator drives every lap of the loop without fault",
        thesis="ran for longer than 5 h several times; flawless in dozens of tests",
        holds=lambda f: (
            f["state_based"]["laps_completed"] == f["state_based"]["laps"]
            and not f["state_based"]["failures"]
        ),
        ours=lambda f: (
            f"{_laps_words(f['state_based'])} ({f['state_based']['driven_h']} h driven)"
        ),
        why=lambda f: f"it failed at {where_failed(f['state_based_by_corner'])}",
    ),
    Claim(
        "Without states, the navigator (trained on the same frames) fails to drive the loop",
        thesis="stateless SHOSLIF experienced difficulties navigating the loop",
        holds=lambda f: f["stateless"]["laps_completed"] < f["stateless"]["laps"],
        ours=lambda f: _laps_words(f["stateless"]),
        why=lambda f: "the stateless agent completed every lap",
    ),
    Claim(
        "The stateless navigator usually fails at corner 4 (the RZ): most of its failures "
        "are there",
        thesis=THESIS["stateless"],
        holds=lambda f: _most(*_share_at(f["stateless_by_corner"], (4,))),
        ours=lambda f: where_failed(f["stateless_by_corner"]),
        why=lambda f: (
            f"its failures were elsewhere: {where_failed(f['stateless_by_corner'])}"
            f"; laps past corner 3: {f['stateless_passed'].get('3', 'no corner 3 on this route')}"
        ),
    ),
    Claim(
        "States help: the state-based navigator gets farther round than the stateless one",
        thesis="the states were very helpful in disambiguating critical scenarios",
        holds=lambda f: f["state_based"]["route_completion"] > f["stateless"]["route_completion"],
        ours=lambda f: (
            f"route completion {f['state_based']['route_completion']} against "
            f"{f['stateless']['route_completion']}"
        ),
    ),
]


@artefact("closed-loop", claims=CLOSED_LOOP_CLAIMS)
def closed_loop(ctx: Context) -> dict[str, Any]:
    """Laps, collisions and novelty stops of both agents, and where each failed."""
    r, out = ctx.run, ctx.out
    types = _corner_types(ctx.layout)
    sb, sl = (
        failures_by_corner(r["state_drive"], types),
        failures_by_corner(r["stateless_drive"], types),
    )
    res = {
        "state_based": _summary(r["state_drive"]),
        "stateless": _summary(r["stateless_drive"]),
        "state_based_by_corner": sb["by_corner"],
        "stateless_by_corner": sl["by_corner"],
        "stateless_passed": sl["passed"],
        "learned_samples": r["agent"].n_learned,
        "laps_taught": r["taught"]["laps_taught"],
        "thesis": {k: v for k, v in THESIS.items() if k != "table_b1"},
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


# --------------------------------------------------------------------------------- Fig. 4.8
def state_sequence_figures(agent_state, teacher_state) -> dict[str, int]:
    """What Fig. 4.8 shows of a voted state sequence: its state changes, its entries into a
    turn state (L, LZ, R, RZ) and how many of those came straight from A, and the teacher's
    entries into a turn state (the corners passed)."""
    st = np.asarray(agent_state).astype(int)
    te = np.asarray(teacher_state).astype(int)
    changed = st[1:] != st[:-1]
    into_turn = changed & np.isin(st[1:], TURN_STATES)
    te_into = (te[1:] != te[:-1]) & np.isin(te[1:], TURN_STATES)
    return {
        "state_changes": int(changed.sum()),
        "turn_entries": int(into_turn.sum()),
        "turn_entries_from_A": int((into_turn & (st[:-1] == 1)).sum()),
        "teacher_turn_entries": int(te_into.sum()),
    }


FIG_4_8_CLAIMS = [
    Claim(
        "A transition to A always precedes the confirmed corner or junction state",
        thesis="always (Fig. 4.8)",
        holds=lambda f: f["turn_entries"] > 0 and f["turn_entries_from_A"] == f["turn_entries"],
        ours=lambda f: (
            f"{f['turn_entries_from_A']} of {f['turn_entries']} entries into a "
            "turn state came from A"
        ),
        why=lambda f: (
            f"{f['turn_entries'] - f['turn_entries_from_A']} entries into a turn "
            "state came from another state than A"
        ),
    ),
    Claim(
        "The voting keeps the state sequence stable: S, A, the corner's state, S at each "
        "corner (within one spurious change in ten)",
        thesis="the smoothing scheme did help in achieving a stable navigation behaviour",
        holds=lambda f: (
            f["teacher_turn_entries"] > 0
            and f["state_changes"] <= 1.1 * 3 * f["teacher_turn_entries"]
        ),
        ours=lambda f: (
            f"{f['state_changes']} state changes over {f['teacher_turn_entries']} "
            f"corners passed ({f['state_changes'] / max(f['teacher_turn_entries'], 1):.2f} a "
            "corner; 3 without a spurious one)"
        ),
        why=lambda f: (
            f"{f['state_changes'] - 3 * f['teacher_turn_entries']} changes more "
            "than S-A-turn-S at every corner"
        ),
    ),
    Claim(
        "The sequence covers more than two passes of continuous running along the loop",
        thesis="more than two passes (Fig. 4.8)",
        holds=lambda f: f["laps_shown"] > 2,
        ours=lambda f: f"{f['laps_shown']} lap(s) completed in the drive shown",
        why=lambda f: f"the drive shown completed {f['laps_shown']} lap(s)",
    ),
]


@artefact("fig-4.8", claims=FIG_4_8_CLAIMS)
def fig_4_8(ctx: Context) -> dict[str, Any]:
    """The state sequence over consecutive laps, with the corners marked."""
    r, out = ctx.run, ctx.out
    plt = pyplot()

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
        **state_sequence_figures(tr["agent_state"], tr["teacher_state"]),
    }
    write_json(out / "fig_4_8.json", res)
    return res


# --------------------------------------------------------------------------------- Fig. 4.9
def turn_order(commands_deg, min_deg: float = 5.0, share: float = 0.5) -> str | None:
    """The order of a corner's turns from its heading commands (positive = left), counting
    as a turn a command at least ``min_deg`` and ``share`` of the largest one in size (not a
    small correction): 'right then left' when the strongest right command comes before the
    strongest left one, 'left then right' for the other way, 'left' or 'right' when only
    one way turns, None when neither does."""
    c = np.asarray(commands_deg, dtype=np.float64)
    if not len(c):
        return None
    least = max(float(min_deg), float(share) * float(np.abs(c).max()))
    left, right = c.max() >= least, c.min() <= -least
    if left and right:
        return "right then left" if np.argmin(c) < np.argmax(c) else "left then right"
    return "left" if left else "right" if right else None


def longest_straight(lay, margin_m: float = 2.0) -> tuple[float, float]:
    """The arc-length interval (m) of the route's longest straight section: between one
    junction zone's end and the next one's approach (round the loop on a closed route),
    ``margin_m`` inside both ends."""
    zs = sorted(lay.zones, key=lambda z: z.s_enter)
    L = lay.length_m
    starts = [0.0] + [z.s_clear for z in zs]
    ends = [z.s_approach if z.turns else z.s_enter for z in zs] + [L]
    if lay.closed and zs:  # the last zone's end round to the first one's approach
        starts, ends = starts[1:], ends[1:-1] + [ends[0] + L]
    a, b = max(zip(starts, ends), key=lambda ab: ab[1] - ab[0])
    return a + margin_m, b - margin_m


FIG_4_9_CLAIMS = [
    Claim(
        "At the left turns the robot turned left (Fig. 4.9(a), (c))",
        thesis="left turns in Figs. 4.9(a) and (c)",
        holds=lambda f: (
            bool(f["left_turns"])
            and all(f["corners"][c]["peak_command_deg"] > 0 for c in f["left_turns"])
        ),
        ours=lambda f: (
            "; ".join(
                f"corner {c}: peak {f['corners'][c]['peak_command_deg']} deg"
                for c in f["left_turns"]
            )
            or "no left turn shown"
        ),
    ),
    Claim(
        "Around corner 4, the RZ, the robot turned right then left (Fig. 4.9(b))",
        thesis="right then left",
        holds=lambda f: f["rz_turn_order"] == "right then left",
        ours=lambda f: (
            f["rz_turn_order"] or ("not reached" if f["rz_on_route"] else f"no RZ on {f['world']}")
        ),
        why=lambda f: (
            f"its commands turned {f['rz_turn_order']}"
            if f["rz_turn_order"] is not None
            else "the drive shown did not reach the RZ"
            if f["rz_on_route"]
            else f"{f['world']} has no RZ"
        ),
    ),
    Claim(
        "Along a straight section the commands are much smaller than at corners (the "
        "straight's largest under half the smallest corner peak)",
        thesis="much smaller magnitude along a straight (Fig. 4.9(d))",
        holds=lambda f: (
            bool(f["corners"])
            and 2 * f["straight_max_abs_deg"]
            < min(abs(v["peak_command_deg"]) for v in f["corners"].values())
        ),
        ours=lambda f: (
            f"straight: max {f['straight_max_abs_deg']} deg, std "
            f"{f['straight_std_deg']} deg; corner peaks "
            + ", ".join(f"{v['peak_command_deg']}" for v in f["corners"].values())
        ),
    ),
]


@artefact("fig-4.9", claims=FIG_4_9_CLAIMS)
def fig_4_9(ctx: Context) -> dict[str, Any]:
    """Heading commands with their states at corners, and in a straight."""
    r, out, lay = ctx.run, ctx.out, ctx.layout
    plt = pyplot()

    tr = r["state_drive"]["trace"]
    entries = _corner_entries(lay)
    picks = [e for e in entries if e[1] in ("L", "RZ", "T")][:3]
    fig, axs = plt.subplots(1, len(picks) + 1, figsize=(4 * (len(picks) + 1), 3.2), squeeze=False)
    axs = axs[0]
    res: dict[str, Any] = {"world": ctx.world, "corners": {}}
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
            cmd = tr["heading_cmd_deg"][run]
            res["corners"][str(c)] = {
                "type": typ,
                "max_command_deg": round(float(np.abs(cmd).max()), 2),
                "peak_command_deg": round(float(cmd[np.argmax(np.abs(cmd))]), 2),
                "turn_order": turn_order(cmd),
            }
        ax.set_title(f"corner {c} ({typ})", fontsize=9)
        ax.set_xlabel("metres from the junction")
    a, b = longest_straight(lay)
    s = tr["s_m"]
    m = ((s > a) & (s < b)) | ((s + lay.length_m > a) & (s + lay.length_m < b))
    axs[-1].plot(s[m], tr["heading_cmd_deg"][m], ",", alpha=0.6)
    axs[-1].set_title(f"a straight section (s = {a:.0f}-{b:.0f} m)", fontsize=9)
    axs[-1].set_xlabel("arc length (m)")
    straight = tr["heading_cmd_deg"][m]
    res["straight_s_m"] = [round(a, 1), round(b, 1)]
    res["straight_std_deg"] = round(float(np.std(straight)), 3) if m.any() else None
    res["straight_max_abs_deg"] = round(float(np.abs(straight).max()), 3) if m.any() else None
    res["left_turns"] = [c for c, v in res["corners"].items() if v["type"] == "L"]
    rz = [v for v in res["corners"].values() if v["type"] == "RZ"]
    res["rz_turn_order"] = rz[0]["turn_order"] if rz else None
    res["rz_on_route"] = any(typ == "RZ" for _, typ, _ in picks)
    for c, v in res["corners"].items():  # as before: one entry per corner shown
        res[f"corner_{c}"] = {"type": v["type"], "max_command_deg": v["max_command_deg"]}
    axs[0].legend(fontsize=7)
    axs[0].set_ylabel("heading command (deg)")
    fig.suptitle("Fig. 4.9: heading commands and states (grey) at corners", fontsize=9)
    fig.tight_layout()
    res["png"] = save_figure(fig, out / "fig_4_9.png")
    write_json(out / "fig_4_9.json", res)
    return res


# -------------------------------------------------------------------------------- Fig. 4.10
STATELESS_4 = "stateless shoslif-mdf"
STATE_4 = "state-based shoslif-state"

FIG_4_10_CLAIMS = [
    Claim(
        "Without states the robot fails to make corner 4 (the RZ)",
        thesis="Fig. 4.10(a), (b): two failures at corner 4 without states",
        holds=lambda f: f[STATELESS_4]["failures_at_corner_4"] > 0,
        ours=lambda f: (
            f"reached corner 4 {f[STATELESS_4]['arrivals_at_corner_4']}x, "
            f"{f[STATELESS_4]['failures_at_corner_4']} failures there, "
            f"{f[STATELESS_4]['failures']} in all"
        ),
        why=lambda f: (
            "it did not fail at corner 4"
            + (
                " (it never got there)"
                if f[STATELESS_4]["failures"] and not f[STATELESS_4]["arrivals_at_corner_4"]
                else ""
            )
        ),
    ),
    Claim(
        "With states the robot makes corner 4 every time it gets there",
        thesis="Fig. 4.10(c): the turn made with state-based SHOSLIF",
        holds=lambda f: (
            f[STATE_4]["arrivals_at_corner_4"] > 0 and f[STATE_4]["failures_at_corner_4"] == 0
        ),
        ours=lambda f: (
            f"reached corner 4 {f[STATE_4]['arrivals_at_corner_4']}x, "
            f"{f[STATE_4]['failures_at_corner_4']} failures there"
        ),
    ),
]


@artefact("fig-4.10", claims=FIG_4_10_CLAIMS)
def fig_4_10(ctx: Context) -> dict[str, Any]:
    """Trajectories around corner 4 (the RZ), stateless against state-based."""
    r, out, lay = ctx.run, ctx.out, ctx.layout
    if not any(z.corner == 4 for z in lay.zones):  # a note in the figure's place
        why = f"{ctx.world} has no corner 4"
        note = atomic_write_text(
            out / "fig_4_10.md",
            f"### Fig. 4.10: trajectories around corner 4 (RZ)\n\nNot drawn: {why}.\n",
        )
        return {"skipped": why, "markdown": str(note)}
    plt = pyplot()

    from ..view import draw_plan

    z = next(z for z in lay.zones if z.corner == 4)
    cx, cy = z.center
    fig, axs = plt.subplots(1, 2, figsize=(12, 5))
    res = {}
    for ax, (name, d) in zip(
        axs, ((STATELESS_4, r["stateless_drive"]), (STATE_4, r["state_drive"]))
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


# ------------------------------------------------------------------------------- Table B.1
def write_transition_table(stem: str | Path, ours, thesis, title: str = "") -> dict[str, str]:
    """Table B.1 as ``stem``.md and ``stem``.csv: our 6 x 6 state-transition counts (rows the
    previous state, columns the current one, as appendix B's table) and the thesis's, each
    with its row and column sums, one block above the other."""
    header = ["matrix", "previous \\ current", *STATE_NAMES, "sum"]
    rows = []
    for label, m in (("ours", ours), ("thesis", thesis)):
        m = np.asarray(m, dtype=np.int64)
        rows += [[label, STATE_NAMES[i], *m[i].tolist(), int(m[i].sum())] for i in range(6)]
        rows.append([label, "sum", *m.sum(0).tolist(), int(m.sum())])
    return write_table(
        stem,
        header,
        rows,
        title=title,
        note="Rows: the previous state; columns: the current state (codes 0-5 = "
        + ", ".join(STATE_NAMES)
        + "). The thesis's: appendix B, Table B.1 (272 samples of the loop).",
    )


def transition_structure(ours, thesis) -> dict[str, Any]:
    """How two transition matrices compare in structure: the transitions (previous ->
    current, by name) each has that the other lacks, the share of self-transitions (the
    diagonal) in each, and the transitions into a turn state from anything but A or itself."""
    a, b = np.asarray(ours) > 0, np.asarray(thesis) > 0

    def names(mask) -> list[str]:
        return [f"{STATE_NAMES[i]}->{STATE_NAMES[j]}" for i, j in zip(*np.nonzero(mask))]

    o, t = np.asarray(ours, dtype=np.int64), np.asarray(thesis, dtype=np.int64)
    elsewhere = {  # into a turn state j from i, neither A nor j
        f"{STATE_NAMES[i]}->{STATE_NAMES[j]}": int(o[i, j])
        for j in TURN_STATES
        for i in range(6)
        if i not in (1, j) and o[i, j] > 0
    }
    return {
        "only_ours": names(a & ~b),
        "only_thesis": names(b & ~a),
        "diagonal_share": round(float(np.trace(o) / o.sum()), 3) if o.sum() else None,
        "thesis_diagonal_share": round(float(np.trace(t) / t.sum()), 3),
        "turn_not_from_A": elsewhere,
    }


TABLE_B1_CLAIMS = [
    Claim(
        "The learned set is about as large as the thesis's (within a factor of two)",
        thesis=f"{THESIS['learned_samples']} samples",
        holds=lambda f: 0.5 <= f["learned"] / f["thesis_learned"] <= 2.0,
        ours=lambda f: f"{f['learned']} samples ({f['learned'] / f['thesis_learned']:.2f} x)",
        why=lambda f: f"ours keeps {f['learned'] / f['thesis_learned']:.2f} x the thesis's",
    ),
    Claim(
        "The same transitions occur as in the thesis's table",
        thesis="15 transitions: the self-loops, S->A, A->each turn state, each turn state->S",
        holds=lambda f: not f["only_ours"] and not f["only_thesis"],
        ours=lambda f: f"{int((np.asarray(f['transitions']) > 0).sum())} transitions",
        why=lambda f: (
            f"only ours: {', '.join(f['only_ours']) or 'none'}; only the thesis's: "
            f"{', '.join(f['only_thesis']) or 'none'}"
        ),
    ),
    Claim(
        "A turn state is entered only from A (the ambiguity state) or itself",
        thesis="no S->turn or turn->turn transition in Table B.1",
        holds=lambda f: not f["turn_not_from_A"],
        ours=lambda f: (
            ", ".join(f"{k} x{v}" for k, v in f["turn_not_from_A"].items())
            or "none from elsewhere"
        ),
        why=lambda f: (
            "turn states entered from elsewhere: "
            + ", ".join(f"{k} x{v}" for k, v in f["turn_not_from_A"].items())
        ),
    ),
    Claim(
        "The diagonal dominates: most samples stay in their state",
        thesis=f"{sum(THESIS_TABLE_B1[i][i] for i in range(6))} of 272 on the diagonal (0.74)",
        holds=lambda f: f["diagonal_share"] > 0.5,
        ours=lambda f: f"{f['diagonal_share']} on the diagonal",
    ),
]


@artefact("table-b.1", claims=TABLE_B1_CLAIMS)
def table_b_1(ctx: Context) -> dict[str, Any]:
    """The state-transition counts of the learned samples, beside the thesis's."""
    r, out = ctx.run, ctx.out
    tr = np.asarray(r["agent"].transitions_)
    files = write_transition_table(
        out / "table_b_1",
        tr,
        THESIS_TABLE_B1,
        title=f"Table B.1: state transitions of the {int(tr.sum())} learned samples on "
        f"{ctx.world}, beside the thesis's {THESIS['learned_samples']} of the loop",
    )
    res = {
        "transitions": tr.tolist(),
        "thesis_transitions": THESIS["table_b1"],
        "learned": int(tr.sum()),
        "files": files,
        "thesis_learned": THESIS["learned_samples"],
        **transition_structure(tr, THESIS_TABLE_B1),
    }
    write_json(out / "table_b_1.json", res)
    return res


# -------------------------------------------------------------------------------- Fig. 4.13
FIG_4_13_CLAIMS = [
    Claim(
        "Learning takes under a second a sample",
        thesis="the maximal response time per learning sample is within 1 s",
        holds=lambda f: f["max_ms"] < 1e3 * THESIS["max_learning_s"],
        ours=lambda f: f"max {f['max_ms']} ms",
    ),
    Claim(
        "Most samples are learned in under 0.3 s",
        thesis="for most samples, less than 0.3 s",
        holds=lambda f: f["share_under_300ms"] > 0.5,
        ours=lambda f: (
            f"{f['share_under_300ms']:.3f} of samples under 0.3 s (median {f['median_ms']} ms)"
        ),
    ),
    Claim(
        "A sample takes no longer to learn, on average, than the thesis's batch did",
        thesis="272 samples in about 26 s on a SPARC-10 (96 ms a sample)",
        holds=lambda f: (
            f["total_s"] / f["samples"] <= THESIS["learning_time_s"] / THESIS["learned_samples"]
        ),
        ours=lambda f: (
            f"{f['samples']} samples in {f['total_s']} s "
            f"({1e3 * f['total_s'] / f['samples']:.1f} ms a sample)"
        ),
    ),
    Claim(
        "Retrieval is fast enough to drive in real time",
        thesis="about 6 Hz on the robot's SPARC-1",
        holds=lambda f: f["retrieval_hz"] >= THESIS["retrieval_hz"],
        ours=lambda f: f"{f['retrieval_hz']} Hz",
    ),
]


@artefact("fig-4.13", claims=FIG_4_13_CLAIMS)
def fig_4_13(ctx: Context) -> dict[str, Any]:
    """The learning time of each learned sample; the retrieval rate."""
    r, out = ctx.run, ctx.out
    plt = pyplot()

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
        "share_under_300ms": round(float(np.mean(t < 300.0)), 4),
        "retrieval_hz": round(rate, 1),
        "act_ms_median": round(r["act_ms_median"], 3),
        "thesis": {
            k: THESIS[k]
            for k in (
                "learned_samples",
                "learning_time_s",
                "max_learning_s",
                "most_learning_s",
                "retrieval_hz",
                "machine",
            )
        },
    }
    write_json(out / "fig_4_13.json", res)
    return res


# -------------------------------------------------------------------- networks on the loop
NETWORK_LABELS = {"alvinn": "MLP (alvinn)", "robin": "RBFN (robin)"}


def _nets_where(f) -> str:
    return "; ".join(f"{n}: {where_failed(d['by_corner'])}" for n, d in f["networks"].items())


def _first(f) -> str:
    """The route's first corner (of a networks-loop figures' ``corner_types``)."""
    return next(iter(f["corner_types"]))


def _at_3_or_4(f) -> tuple[int, int]:
    at = total = 0
    for d in f["networks"].values():
        a, n = _share_at(d["by_corner"], (3, 4))
        at, total = at + a, total + n
    return at, total


NETWORKS_LOOP_CLAIMS = [
    Claim(
        "The MLP and the RBF network, trained on the teacher's frames, fail to drive the loop",
        thesis="both had a very hard time navigating along the tested loop",
        holds=lambda f: (
            bool(f["networks"])
            and all(d["laps_completed"] < d["laps"] for d in f["networks"].values())
        ),
        ours=lambda f: "; ".join(
            f"{n}: {d['laps_completed']} of {d['laps']} laps" for n, d in f["networks"].items()
        ),
        why=lambda f: (
            "completed every lap: "
            + ", ".join(n for n, d in f["networks"].items() if d["laps_completed"] == d["laps"])
        ),
    ),
    Claim(
        "... especially around corners 3 and 4 (the LZ and the RZ): most of their failures "
        "are there",
        thesis="especially around corners 3 and 4 in Fig. 4.6",
        holds=lambda f: _most(*_at_3_or_4(f)),
        ours=_nets_where,
        why=lambda f: (
            f"{_at_3_or_4(f)[0]} of {_at_3_or_4(f)[1]} failures at corners 3 and 4"
            + (
                f" ({f['world']} has no corner 3 or 4)"
                if not {"3", "4"} & set(f["corner_types"])
                else "; laps past corner 2: "
                + ", ".join(f"{n} {d['passed'].get('2', 0)}" for n, d in f["networks"].items())
            )
        ),
    ),
    Claim(
        "A single turn gives few problems: each network, trained on the whole loop, gets past "
        "the route's first corner",
        thesis="few problems in training the network to make a single turn",
        holds=lambda f: (
            bool(f["networks"]) and all(d["passed_first_corner"] for d in f["networks"].values())
        ),
        ours=lambda f: "; ".join(
            f"{n}: past corner {_first(f)} in {d['passed'][_first(f)]} of {d['laps']} laps"
            for n, d in f["networks"].items()
        ),
        why=lambda f: (
            "never past the first corner: "
            + ", ".join(n for n, d in f["networks"].items() if not d["passed_first_corner"])
        ),
    ),
    Claim(
        "State information solves it: shoslif-state, taught on the same drive, gets farther "
        "round than either network",
        thesis="here we used state information to solve the problem",
        holds=lambda f: (
            bool(f["networks"])
            and all(
                f["state_based_route_completion"] > d["route_completion"]
                for d in f["networks"].values()
            )
        ),
        ours=lambda f: (
            f"route completion: shoslif-state {f['state_based_route_completion']}; "
            + "; ".join(f"{n} {d['route_completion']}" for n, d in f["networks"].items())
        ),
    ),
]


def network_row(name: str, d: dict[str, Any]) -> list[Any]:
    """A network's row of the networks-loop table from its figures."""
    return [
        NETWORK_LABELS.get(name, name),
        d["laps"],
        d["laps_completed"],
        d["collisions"],
        d["novelty_stops"],
        d["route_completion"],
        where_failed(d["by_corner"]),
        d["fit_s"],
    ]


@artefact("networks-loop", claims=NETWORKS_LOOP_CLAIMS)
def networks_loop(ctx: Context) -> dict[str, Any]:
    """The MLP (ALVINN) and the RBF network (ROBIN) driving the loop, and where they failed
    (section 4.6.3)."""
    nets, out, lay = ctx.networks["networks"], ctx.out, ctx.layout
    types = _corner_types(lay)
    res: dict[str, Any] = {
        "world": ctx.world,
        "corner_types": {str(c): t for c, t in types.items()},
        "teacher_frames": ctx.run["teacher_frames"],
        "state_based_route_completion": ctx.run["state_drive"]["route_completion"],
        "networks": {},
        "thesis": THESIS["networks"],
    }
    panels = {}
    for name, n in nets.items():
        d = n["drive"]
        s = _summary(d)
        s.pop("failures")
        res["networks"][name] = {
            **s,
            **failures_by_corner(d, types),
            "fit_s": round(n["fit_s"], 1),
            "model": str(out / f"{name}.shoslif"),
            "trajectory_png": d.get("trajectory_png"),
        }
        panels[NETWORK_LABELS.get(name, name)] = [
            (np.asarray(pts), outcome) for pts, outcome in d.get("trajectories", []) if pts
        ]
    res["png"] = plot_trajectory_panels(
        lay,
        panels,
        out / "networks_loop.png",
        f"Networks trained on the teacher's frames, driving {ctx.world} "
        f"({ctx.settings.network_laps} lap(s) each)",
    )
    res["files"] = write_table(
        out / "networks_loop",
        [
            "network",
            "laps",
            "completed",
            "collisions",
            "novelty stops",
            "route completion",
            "failures by corner",
            "training (s)",
        ],
        [network_row(n, d) for n, d in res["networks"].items()],
        title=f"The networks of section 4.6 driving {ctx.world}, lighting randomised, "
        "passers-by on",
        note=f"Trained on the {res['teacher_frames']} frames of the teacher drive that taught "
        f"shoslif-state (route completion {res['state_based_route_completion']}). Corners: "
        + ", ".join(f"{c} {t}" for c, t in types.items())
        + ". The thesis: both had a very hard time on the loop, especially around corners 3 "
        "and 4.",
    )
    write_json(out / "networks_loop.json", res)
    return res

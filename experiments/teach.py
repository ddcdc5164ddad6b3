"""Teaching while driving (thesis chapter 3, section 4.5): an on-line learner learns from the
teacher on the fly, first while the teacher drives, then while it drives itself.

Round 0: the teacher drives the route (with the human's wobble) and every frame is learned or
rejected.  Rounds 1, 2, ...: the learner drives; every frame of its drive is presented with
the teacher's labels and learned where the learner's retrieval is wrong, and the teacher
takes the joystick as :class:`InterventionSettings` says.  This is the thesis's "continue to
learn at each location until all presented samples are rejected", and the DAgger scheme of
aggregating expert labels on the learner's own states.  After each round the learner drives
the route alone.  Teaching stops, as the thesis's did, once the robot drives without help: after
a learner round in which the teacher never took the joystick (or nothing was learned) and the
learner then completed the route alone in each of ``check_drives`` drives; else after
``rounds`` learner rounds.

Everything a user sets about teaching is one typed object, :class:`TeachingSettings`, with
its defaults here and nowhere else; the CLI, :func:`teach` and the chapters use it.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Collection
from dataclasses import replace
from functools import partial
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from shoslif_sim.envs import CorridorEnv
from shoslif_sim.envs.backends import require
from shoslif_sim.envs.backends.base import Lighting
from shoslif_sim.envs.config import build_config
from shoslif_sim.protocols import (
    FRAME_KINDS,
    CameraAware,
    Introspective,
    OdometryAware,
    OnlineLearner,
    PlaceAware,
    RouteAware,
)
from shoslif_sim.registry import AgentSpec, agent_names, spec_of
from shoslif_sim.vocabulary import TURN_STATES, A, Command, S

from .drive import drive
from .rollout import (
    Episode,
    Frame,
    Pilot,
    SafetyRule,
    TeacherPilot,
    drive_frame,
    episode_seeds,
    fan_shots,
    feed_odometry,
    late_turn_shots,
)

CHECK_SEED_OFFSET = 100  # the learner's drive alone after round r: drive seed seed + 100 + r
CHECK_SEED_STRIDE = 1000  # ... and its j-th drive alone: seed + 100 + r + 1000 j


def check_seed(seed: int, rnd: int, j: int = 0) -> int:
    """The drive seed of the learner's ``j``-th drive alone after round ``rnd``."""
    return int(seed) + CHECK_SEED_OFFSET + int(rnd) + CHECK_SEED_STRIDE * int(j)


def learning_draws(seed: int, rounds: int, check_drives: int = 1) -> set[int]:
    """The drive seeds whose draws (start pose, lighting, passers-by) teaching with ``seed``,
    at most ``rounds`` learner rounds and ``check_drives`` drives alone after each round
    uses: ``seed`` itself, since the teaching rounds' episodes are drawn from it as a drive
    with that seed draws its laps (a drive with ``seed`` repeats the teacher's lap), and the
    check drives.  An evaluation drive with one of them is not a drive in new conditions."""
    return {int(seed)} | {
        check_seed(seed, r, j) for r in range(int(rounds) + 1) for j in range(int(check_drives))
    }


class _Settings(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class FanSettings(_Settings):
    """Fan shots during the teacher's drive (section 2.6.1): every ``every_m`` metres, views
    of the robot's position at ``offsets_deg`` from the corridor direction, each with the
    teacher's corrected heading; ``turn_every_m`` and ``turn_offsets_deg`` do the same where
    the state is not S.  ``shift_m`` / ``turn_shift_m`` (one per offset, metres left of the
    centre line) take the views beside the centre line instead of at the robot's position.
    ``None`` for an interval: no fans there (and its shifts unused).  ``turn_lag_m`` (with
    ``turn_every_m``; off by default): at each turn fan, also the views of a robot that stopped
    turning so many metres back (:func:`~.rollout.late_turn_shots`).  ``lighting``: ``lap``
    (the default), every shot under the lap's lighting; ``each``, every shot under a lighting
    of its own, drawn as an episode's is (:meth:`CorridorEnv.draw_lighting`) from a stream of
    the teacher's lap (a simulation's backend, with relighting; off by default, measured in
    ``docs/experiments/any_floor.md``, "Fan shots under lightings of their own").

    The defaults are chapter 4's fans, part of the teaching the any-floor yardstick measured
    best (``docs/experiments/any_floor.md``): every 5 m at +-5 and +-10 degrees, and every 0.5 m
    where the state is not S at +-10 degrees, each taken 0.2 m to the side it is turned to
    (the view turned left, 0.2 m left of the centre line), where a robot that turns early or
    late finds itself."""

    every_m: float | None = Field(5.0, gt=0)
    offsets_deg: tuple[float, ...] = (-10.0, -5.0, 5.0, 10.0)
    shift_m: tuple[float, ...] | None = None
    turn_every_m: float | None = Field(0.5, gt=0)
    turn_offsets_deg: tuple[float, ...] = (10.0, -10.0)
    turn_shift_m: tuple[float, ...] | None = (0.2, -0.2)
    turn_lag_m: tuple[float, ...] | None = None
    lighting: Literal["lap", "each"] = "lap"

    @model_validator(mode="after")
    def _consistent(self):
        for name in ("offsets_deg", "turn_offsets_deg", "shift_m", "turn_shift_m", "turn_lag_m"):
            v = getattr(self, name)
            if v is not None and not all(np.isfinite(v)):
                raise ValueError(f"{name} must be finite numbers; got {v}")
        if self.turn_lag_m is not None:
            if not all(0 < d <= 5 for d in self.turn_lag_m):
                raise ValueError(f"turn_lag_m must be in (0, 5] metres; got {self.turn_lag_m}")
            if self.turn_every_m is None:
                raise ValueError("turn_lag_m has no effect without turn_every_m")
        for shift, offsets, every in (
            ("shift_m", "offsets_deg", "every_m"),
            ("turn_shift_m", "turn_offsets_deg", "turn_every_m"),
        ):
            s = getattr(self, shift)
            if s is None or getattr(self, every) is None:
                continue
            if len(s) != len(getattr(self, offsets)):
                raise ValueError(
                    f"{shift} needs one shift per offset of {offsets} "
                    f"{getattr(self, offsets)}; got {s} (null: views at the robot's position)"
                )
        return self


class InterventionSettings(_Settings):
    """When the teacher takes the joystick in the learner's rounds.  ``gap``: at every frame
    where the learner's command differs from the teacher's by more than the learner's
    tolerance.  ``safety``: once the robot is more than ``safe_lateral_m`` off the centre line
    or ``safe_heading_deg`` off its direction, until it is back within half of both (the
    learner then meets, and is taught, its own mistakes, as in DAgger).

    ``learn``: which frames of the learner's drive are presented to it.  ``all``: every one
    (the thesis's "continue to learn at each location until all presented samples are
    rejected"; DAgger).  ``taken``: only those on which the teacher holds the joystick, as in
    human-gated DAgger (HG-DAgger, Kelly et al. 2019): the learner is taught where its driving
    needed help, not at every frame where its command merely differs from the teacher's.

    ``defer``: the frames are presented after the round, in driving order, so the learner
    drives the whole round with the model it started it with, as DAgger rolls out its current
    policy.  Without it each frame is learned at once, and the next frame, which looks much
    like it, retrieves the teacher's label just learned: the learner then follows the teacher
    through the places where, alone, it fails, and the round neither meets those failures nor
    teaches the views they lead to (``docs/experiments/any_floor.md``).  ``delay_frames``: each
    frame is presented so many frames after it was seen (0: at once; the rest at the round's
    end), so the learner drives that long on its own before the teacher's labels reach it.

    ``relit_views`` (off by default; a simulation's backend, with relighting): each frame
    presented is also presented as so many views from the same pose under lightings of
    their own, drawn as an episode's is (:meth:`CorridorEnv.draw_lighting`) from a stream of
    the round, with the frame's labels and previous state.  The thesis's rule learns a view
    only where the answer is wrong, so a place the learner answers right under the round's
    one lighting is left alone, while a drive under another lighting can answer it wrong;
    here the rule is applied under the other lightings as well, and a view is learned
    wherever one of them tips the answer.  Measured on the any-floor yardstick and not kept:
    it kept few more samples and moved the failures (``docs/experiments/any_floor.md``, "A
    learner's frames judged under other lightings")."""

    mode: Literal["gap", "safety"] = "safety"
    safe_lateral_m: float = Field(0.35, gt=0)
    safe_heading_deg: float = Field(25.0, gt=0)
    learn: Literal["all", "taken"] = "all"
    defer: bool = False
    delay_frames: int = Field(0, ge=0, le=100000)
    relit_views: int = Field(0, ge=0, le=16)


class TeachingSettings(_Settings):
    """How a learner is taught: at most ``rounds`` learner rounds after the teacher's (fewer
    when the learner drives without help, see the module docstring), the fan shots, the
    interventions and the recovery frames.

    ``recover_every_m`` (state-based learners only): during the teacher's drive, every so
    many metres of a straight (S after S), the frame is also presented with A as the previous
    state and labelled S: section 4.5's "train all the state transitions" for the one
    transition a straight-corridor view can be mistaken into.  A driving agent that confirms
    a false A in a corridor then looks through the attention windows at corridor views that
    say S, and the vote takes it back.

    ``recover_junction_every_m`` (state-based learners only): the same recovery frames, this
    often, from the route's approach distance before a junction passed straight (an X, a T
    whose straight branch the route keeps) to the junction's end.  Such a junction's sides
    open as a turn's do, so its views are near the approach views (A) of the junctions that
    turn, and a driving agent can confirm a false A there and then the turn; the recovery
    frames of the place itself take A back to S (section 4.5's transitions again).

    ``transition_margin_m`` (state-based learners only): a frame whose retrieved sample has
    one of the states the route has within this distance of the frame (the state across a
    nearby zone boundary) and a heading within tolerance is rejected as known.  The teacher's
    zones have sharp boundaries, a convention at the scale of a metre; without a margin, most
    of what the learner rounds keep is answers a few frames early or late at a boundary,
    which the vote's delay absorbs when driving (``docs/experiments/any_floor.md``).

    ``margin_keeps_state`` (state-based learners only): in the learner's rounds, a frame
    where the learner's state is one of those the route has within the margin, but not the
    teacher's, is presented with the learner's state: it is learned for its heading only.
    Without it, the teacher's state goes in with the learner's own previous state, and a
    learner that left a turn a little early keeps an S -> L sample of the turn's exit, a
    transition the teacher never makes, which can take a later drive back into the turn
    after it is done.

    These are for learners with states; a learner without states is taught without them.

    ``check_drives``: after each round the learner drives one lap alone this many times,
    each in conditions of its own (start pose, lighting, passers-by drawn from its own
    seed), and teaching stops early only once every one of them completes.  On a loop the
    laps of one drive share one episode's draw, and whether a lap fails depends mostly on
    that draw, so more laps of one drive add little evidence; a learner round without a
    takeover is weak evidence too, since each frame it is shown is learned at once and the
    next, alike frame retrieves it.

    The defaults are the best the any-floor yardstick has measured over its worlds
    (``docs/experiments/any_floor.md``): at most 3 learner rounds (4 laps in all, the issue's
    budget), chapter 4's fans, ``safety`` interventions and recovery frames every 5 m, and the
    margin 1 m.  The thesis's plain procedure (``gap`` interventions, no fans, no recovery
    frames, no margin) failed every lap of the yardstick's generated loops.  The thesis's
    section 4.5 rule is the margin 0."""

    rounds: int = Field(3, ge=0, le=1000)
    fan: FanSettings = FanSettings()
    intervention: InterventionSettings = InterventionSettings()
    recover_every_m: float | None = Field(5.0, gt=0)
    recover_junction_every_m: float | None = Field(None, gt=0)
    transition_margin_m: float = Field(1.0, ge=0, le=10)
    margin_keeps_state: bool = False
    check_drives: int = Field(1, ge=1, le=100)

    @classmethod
    def from_overrides(cls, overrides: dict[str, Any] | None = None) -> TeachingSettings:
        """The defaults with ``overrides`` (``{"fan.turn_every_m": 0.5}``) merged in; an
        unknown key or a bad value is refused with the key named."""
        return build_config(cls, overrides)


class SupervisedPilot(Pilot):
    """A learner round: the learner drives and every frame is presented to it with the
    teacher's labels; the teacher takes over as ``intervention`` says."""

    def __init__(
        self,
        agent,
        intervention: InterventionSettings,
        transition_margin_m: float = 0.0,
        margin_keeps_state: bool = False,
        places: _Places | None = None,
        lightings: Callable[[], Lighting] | None = None,
    ):
        self.agent, self.settings, self.places = agent, intervention, places
        self.lightings = lightings  # relit_views' draws
        self.env = None
        self.introspective = isinstance(agent, Introspective)
        self.keep_state = bool(margin_keeps_state) and self.introspective
        self.odometry_aware = isinstance(agent, OdometryAware)
        self.accepted = self.interventions = 0
        self.taking = False
        self.rule = SafetyRule(intervention.safe_lateral_m, intervention.safe_heading_deg)
        self.near = _NearStates(transition_margin_m)
        self.pending: deque[tuple] = deque()  # frames not yet presented (defer, delay_frames)

    def start(self, env, info) -> None:
        if self.settings.relit_views and self.lightings is None:
            raise ValueError("relit_views needs the round's lightings to draw from")
        self.agent.reset_state()
        self.env = env
        self.near.layout = getattr(env, "layout", None)  # a route's, to find near states

    def command(self, obs, info, prev_state) -> Command:
        agent, st = self.agent, self.settings
        # the previous state is the learner's own, where it has one
        own = agent.introspect().state if isinstance(agent, Introspective) else None
        prev = prev_state if own is None else own
        c_t = (info["teacher_correction_deg"], info["teacher_speed_mps"])
        if self.odometry_aware:
            feed_odometry(agent, info)
        c_l = agent.act(obs)
        state, near = info["state"], self.near(info)
        if self.introspective:  # the route's context the learner counted (a state learner's)
            ctx = agent.introspect().answer.get("context")
            if ctx is not None:
                near = {**near, "context": ctx}
        if self.keep_state:
            now = agent.introspect().state  # the learner's state after this frame
            if now != state and now in near.get("near_states", ()):
                state = now  # not a mistake (the margin): only the heading is taught
        if st.mode == "safety":
            self.taking = self.rule(info)
        else:
            self.taking = agent.correction_needed(c_l, *c_t)
        if st.learn == "all" or self.taking:
            kept = np.array(obs, copy=True) if st.defer or st.delay_frames else obs  # for later
            where = (_pose_of(info), info.get("s_m"))  # where the frame was taken
            self.pending.append((kept, prev, state, *c_t, near, where))
            for view in self._relit_views():  # the same frame under other lightings
                self.pending.append((view, prev, state, *c_t, near, where))
            while not st.defer and len(self.pending) > st.delay_frames:
                self._present(self.pending.popleft())
        if self.taking:  # the teacher takes the joystick
            self.interventions += 1
            return Command(*c_t)
        return c_l

    def _relit_views(self) -> list[np.ndarray]:
        """``relit_views`` views from the robot's pose now, each under a lighting drawn from
        the round's stream; the episode's light is back afterwards."""
        n = self.settings.relit_views
        if not n:
            return []
        backend, views = self.env.backend, []
        try:
            for _ in range(n):
                backend.relight(self.lightings())
                views.append(np.array(backend.look(), copy=True))
        finally:
            backend.relight(None)
        return views

    def finish(self) -> None:
        """The end of the round: present the frames not yet presented (``defer``,
        ``delay_frames``), in driving order."""
        while self.pending:
            self._present(self.pending.popleft())

    def _present(self, f: tuple) -> None:
        obs, prev, state, heading, speed, near, (pose, s_m) = f
        learn = self.agent.learn_frame
        n = int(learn(obs, prev, state, heading, speed, kind="correction", **near))
        self.accepted += n
        if self.places is not None:
            self.places.add(n, "correction", pose, s_m)


def _pose_of(info: dict) -> tuple[float, float, float] | None:
    """The frame's pose (x, y, yaw in radians), None from a backend without one."""
    if not all(k in info for k in ("x_m", "y_m", "yaw_rad")):
        return None
    return float(info["x_m"]), float(info["y_m"]), float(info["yaw_rad"])


class _Places:
    """Where each sample teaching makes an agent learn was taught: rows of
    :data:`~shoslif_sim.protocols.PLACE_COLUMNS` in learning order, given to a
    :class:`~shoslif_sim.protocols.PlaceAware` agent at the end (:meth:`finish`).  They are
    kept only while they cover every sample: an agent taught before without places, or a
    frame without a pose (a backend with none), ends the record."""

    def __init__(self, agent):
        self.round = 0
        self.rows: list | None = None
        if isinstance(agent, PlaceAware):
            n = agent.n_learned
            known = agent.sample_places(np.arange(n)) if n else np.zeros((0, 6))
            self.rows = None if known is None else [tuple(r) for r in known]

    def add(self, n: int, kind: str, pose, s_m) -> None:
        """``n`` samples learned from one frame of ``kind`` taken from ``pose`` at the
        route's arc length ``s_m`` (a fan shot: its drive frame's)."""
        if self.rows is None or not n:
            return
        if pose is None or s_m is None or not np.isfinite([*pose, s_m]).all():
            self.rows = None
            return
        x, y, yaw = pose
        row = (self.round, FRAME_KINDS.index(kind), x, y, float(np.degrees(yaw)), float(s_m))
        self.rows += [row] * n

    def finish(self, agent) -> None:
        if self.rows is not None and len(self.rows) == agent.n_learned:
            agent.remember_places(np.array(self.rows, np.float64).reshape(-1, 6))


FAN_LIGHTING_KEY = 7  # the spawn key of the fan shots' lighting stream (fan.lighting="each")
RELIT_KEY = 8  # the spawn key of a learner round's relit views' lighting stream


def _lighting_stream(env, env_seed: int, key: int) -> Callable[[], Lighting]:
    """Lightings drawn as an episode's (:meth:`CorridorEnv.draw_lighting`), from a stream of
    ``env_seed`` apart from the episode's own (spawn key ``key``), so that the episode's
    draws are as without it."""
    stream = np.random.default_rng(np.random.SeedSequence(int(env_seed), spawn_key=(key,)))
    return partial(env.draw_lighting, stream)


def _teacher_round(
    env,
    ep: Episode,
    agent,
    settings: TeachingSettings,
    record,
    env_seed: int,
    places: _Places | None = None,
) -> tuple:
    """The teacher drives: every frame is presented (the previous state is the teacher's),
    with recovery frames and fan shots; returns (frames, {kind: samples learned}) for the
    kinds ``drive``, ``recovery`` and ``shot``.  With ``fan.lighting="each"`` the shots'
    lightings are drawn from a stream of ``env_seed`` apart from the episode's own.
    ``places`` records where each sample learned was taught."""
    fan = settings.fan
    lightings = None
    if fan.lighting == "each":
        lightings = _lighting_stream(env, env_seed, FAN_LIGHTING_KEY)
    every_recover = settings.recover_every_m
    every_junction = settings.recover_junction_every_m
    lay = env.layout
    near = _NearStates(settings.transition_margin_m, env.layout)
    frames = 0
    kept = {"drive": 0, "recovery": 0, "shot": 0}
    last_fan = last_recover = -np.inf
    odometry_aware = isinstance(agent, OdometryAware)
    for obs, info, prev, _ in ep:
        frames += 1
        if odometry_aware:  # as a driving agent is given it (the route's context counts it)
            feed_odometry(agent, info)
        f = drive_frame(obs, info, prev)
        around = near(info)  # the shots below are taken at the same arc length
        at = (places, info.get("s_m"))
        kept["drive"] += _present(agent, f, record, around, *at)
        progress_m = info["route_progress_m"]
        if info["state"] == S == prev:
            at_junction = every_junction and _at_straight_junction(lay, info)
            spacing = every_junction if at_junction else every_recover
            if spacing and progress_m - last_recover >= spacing:
                kept["recovery"] += _present(
                    agent, replace(f, prev_state=A, kind="recovery"), None, around, *at
                )
                last_recover = progress_m
        in_turn = bool(info["state"] != S and fan.turn_every_m)
        every = fan.turn_every_m if in_turn else fan.every_m
        if every and progress_m - last_fan >= float(every):
            shots = fan_shots(
                env,
                info,
                prev,
                fan.turn_offsets_deg if in_turn else fan.offsets_deg,
                fan.turn_shift_m if in_turn else fan.shift_m,
                lightings=lightings,
            )
            if in_turn and fan.turn_lag_m:
                shots += late_turn_shots(env, info, prev, fan.turn_lag_m, lightings=lightings)
            for s in shots:
                kept["shot"] += _present(agent, s, record, around, *at)
            last_fan = progress_m
    return frames, kept


def _teacher_count(lay):
    """The teacher's lap as :class:`~shoslif_sim.state_agent.RouteCount` counts it: after
    each of the layout's state changes within the lap, and at the lap's end (a loop's state
    there is its start's), the arc length, the state and the count."""
    from shoslif_sim.state_agent import RouteCount

    count, at = RouteCount(lay.run_since_turn(0.0), lay.state_at(0.0)), 0.0
    for p in [p for p in lay.state_changes() if 0.0 < p < lay.length_m] + [lay.length_m]:
        count.move(p - at)
        st = lay.state_at(p)
        count.advance(st)
        at = p
        yield p, st, count


def route_start(lay) -> tuple[float, int, int]:
    """A route's start for :class:`~shoslif_sim.protocols.RouteAware` learners: the metres
    it has run at its start since its last turn state, its turn states per lap as
    :class:`~shoslif_sim.state_agent.RouteCount` counts the teacher's (on an open route one
    more, so that its count never comes round), and its state there."""
    turns = 0
    for _, _, count in _teacher_count(lay):
        turns = count.turns
    return lay.run_since_turn(0.0), turns + (0 if lay.closed else 1), lay.state_at(0.0)


def _turn_spans(lay) -> list[tuple[set[int], float, float]]:
    """Each of a route's turns per lap as :class:`~shoslif_sim.state_agent.RouteCount` counts
    the teacher's turns: its turn states, and the arc lengths where its first turn state
    begins and its last one ends (on a loop that starts inside a turn, that turn is last and
    ends past the lap's length)."""
    n = route_start(lay)[1]
    spans: list[list] = [[set(), None, None] for _ in range(n)]
    st0 = prev = lay.state_at(0.0)
    for p, st, count in _teacher_count(lay):
        if st in TURN_STATES and count.turns:
            span = spans[(count.turns - 1) % n]
            span[0].add(st)
            if span[1] is None:
                span[1] = p
        if prev in TURN_STATES and st not in TURN_STATES and count.turns:
            spans[(count.turns - 1) % n][2] = p
        prev = st
    if st0 in TURN_STATES and n:  # the start's turn: the lap's last, ending after the seam
        exits = [p for p in lay.state_changes() if 0.0 < p and lay.state_at(p) not in TURN_STATES]
        spans[-1][0].add(st0)
        spans[-1][2] = lay.length_m + (exits[0] if exits else 0.0)
    return [(t, b, e) for t, b, e in spans]


def route_turns(lay) -> list[frozenset[int]]:
    """The turn states of each of a route's turns per lap, in order, as
    :class:`~shoslif_sim.state_agent.RouteCount` counts the teacher's turns (for
    ``turn_order``): a turn state that goes on from another, or resumes within a metre of its
    end, joins that turn.  A loop that starts inside a turn has that turn last (its count
    comes round there); an open route has one more, empty turn (:func:`route_start`)."""
    return [frozenset(t) for t, _, _ in _turn_spans(lay)]


def route_turn_deg(lay) -> list[float]:
    """How far the route's heading turns (degrees, left positive) over each of its turns per
    lap (for ``turn_end``): from its approach (``approach_m`` before its first turn state)
    to the end of its last turn state; 0 for an open route's turn that never comes.  A plain
    corner turns about 90 degrees; a Z's jog about 0."""
    out = []
    a_m = lay.spec.route.approach_m
    for _, b, e in _turn_spans(lay):
        if b is None or e is None:
            out.append(0.0)
            continue
        d = lay.centre.at(e)[2] - lay.centre.at(b - a_m)[2]
        out.append(float(np.degrees(np.arctan2(np.sin(d), np.cos(d)))))
    return out


def route_turn_m(lay) -> list[float]:
    """How long the route's turn states last at each of its turns per lap (metres, from the
    first's beginning to the last's end; for ``turn_end``); 0 for a turn that never comes."""
    return [0.0 if b is None or e is None else float(e - b) for _, b, e in _turn_spans(lay)]


def _at_straight_junction(lay, info: dict) -> bool:
    """Whether the frame is within the route's approach distance before a junction the
    route passes straight, or in it (``recover_junction_every_m``)."""
    if lay is None or "s_m" not in info:
        return False
    z, d = lay.next_zone(info["s_m"])
    return z is not None and not z.turns and d <= lay.spec.route.approach_m


class _NearStates:
    """``transition_margin_m``'s keyword for ``learn_frame``: ``{"near_states": ...}``, the
    states the route has within the margin of the frame's arc length (none without one)."""

    def __init__(self, margin_m: float, layout=None):
        self.margin_m, self.layout = float(margin_m), layout

    def __call__(self, info: dict) -> dict[str, Any]:
        if not self.margin_m or self.layout is None or "s_m" not in info:
            return {}
        return {"near_states": self.layout.states_near(info["s_m"], self.margin_m)}


def _present(
    agent,
    f: Frame,
    record: list | None,
    near: dict | None = None,
    places: _Places | None = None,
    s_m: float | None = None,
) -> int:
    """Present a frame to the learner as its kind says (and to ``record``); how many samples
    it learned.  ``near``: :class:`_NearStates`' keyword; ``places`` records the samples'
    place (the frame's pose, the arc length ``s_m`` it was presented at)."""
    if record is not None:
        record.append(f)
    n = int(
        agent.learn_frame(
            f.image,
            f.prev_state,
            f.state,
            f.heading_correction_deg,
            f.speed_mps,
            kind=f.kind,
            **(near or {}),
        )
    )
    if places is not None:
        places.add(n, f.kind, f.pose, s_m)
    return n


# the settings about states: what each is, and its value when off
STATE_SETTINGS = {
    "recover_every_m": ("recovery frames (recover_every_m) are", None),
    "recover_junction_every_m": (
        "recovery frames at junctions (recover_junction_every_m) are",
        None,
    ),
    "transition_margin_m": ("a transition margin (transition_margin_m) is", 0.0),
    "margin_keeps_state": ("margin_keeps_state is", False),
}


def check_teachable(
    spec: AgentSpec, settings: TeachingSettings, explicit: Collection[str] = ()
) -> None:
    """Refuse (``ValueError``) to teach an agent that does not learn on-line, or to give one
    without states the state settings that ``explicit`` (the keys a user set) names: the
    defaults of those are dropped for it (:func:`settings_for`), a user's request is an
    error."""
    if "teaching" not in spec.capabilities:
        raise ValueError(
            f"{spec.name} does not learn on-line; teach takes one of "
            f"{', '.join(agent_names('teaching'))}"
        )
    for key, (what, _) in STATE_SETTINGS.items():
        if key in explicit and getattr(settings, key) and "states" not in spec.capabilities:
            raise ValueError(
                f"{what} for state-based learners "
                f"({', '.join(agent_names('states'))}), not {spec.name}"
            )


def settings_for(spec: AgentSpec, settings: TeachingSettings) -> TeachingSettings:
    """The settings a learner is taught with: without states, no recovery frames and no
    transition margin (both are about states)."""
    if "states" in spec.capabilities:
        return settings
    return settings.model_copy(update={k: off for k, (_, off) in STATE_SETTINGS.items()})


def teach(
    agent,
    world: str,
    settings: TeachingSettings | dict[str, Any] | None = None,
    seed: int = 0,
    env_config: dict | None = None,
    check_env_config: dict | None = None,
    progress: bool = False,
    record: list | None = None,
) -> dict[str, Any]:
    """Teach ``agent`` (a registered agent that learns on-line) on ``world`` as ``settings``
    say (a :class:`TeachingSettings`, or a dict of overrides of its defaults); after each
    round the learner drives alone under ``check_env_config`` (default: ``env_config``).

    ``record``: a list that receives every :class:`~.rollout.Frame` the teacher's drive
    presented (drive frames and shots), e.g. to train another agent on the same drive.

    A :class:`~shoslif_sim.protocols.PlaceAware` agent is told where each sample it learned
    was taught (its round, kind, pose and arc length); its model keeps it, and a drive's
    trace then says where each retrieved sample came from."""
    explicit = () if isinstance(settings, TeachingSettings) else set(settings or ())
    if not isinstance(settings, TeachingSettings):
        settings = TeachingSettings.from_overrides(settings)
    check_teachable(spec_of(agent), settings, explicit)
    settings = settings_for(spec_of(agent), settings)
    if not isinstance(agent, OnlineLearner):
        raise ValueError(f"{agent.name} lacks a method of the OnlineLearner protocol")
    env = CorridorEnv(world, {**(env_config or {}), "laps": 1})
    if settings.fan.every_m or settings.fan.turn_every_m:
        require(env.backend, "teleport", "fan shots")
        if settings.fan.lighting == "each":
            require(env.backend, "relighting", 'fan shots under lightings of their own ("each")')
    if settings.intervention.relit_views:
        require(env.backend, "relighting", "learner frames under other lightings (relit_views)")
    # the model remembers its camera; the check drives below use it from here on
    if isinstance(agent, CameraAware):
        agent.remember_camera(env.config.camera.model_dump())
    if isinstance(agent, RouteAware):  # every episode starts at the route's start (s = 0)
        lay = env.layout
        agent.remember_route(
            *route_start(lay),
            turn_states=route_turns(lay),
            turn_deg=route_turn_deg(lay),
            turn_m=route_turn_m(lay),
        )
    check_env = check_env_config if check_env_config is not None else env_config
    history = []
    places = _Places(agent)
    t0 = time.perf_counter()
    try:
        for rnd, (env_seed, rng) in enumerate(episode_seeds(seed, settings.rounds + 1)):
            teacher = rnd == 0 or agent.n_learned == 0
            places.round = rnd
            pilot = (
                TeacherPilot(rng)
                if teacher
                else SupervisedPilot(
                    agent,
                    settings.intervention,
                    settings.transition_margin_m,
                    settings.margin_keeps_state,
                    places,
                    _lighting_stream(env, env_seed, RELIT_KEY)
                    if settings.intervention.relit_views
                    else None,
                )
            )
            with agent.teacher_watching():
                ep = Episode(env, pilot, seed=env_seed)
                if teacher:
                    frames, kept = _teacher_round(
                        env, ep, agent, settings, record, env_seed, places
                    )
                else:
                    frames = sum(1 for _ in ep)
                    pilot.finish()
                    kept = {"correction": pilot.accepted}
                accepted = sum(kept.values())
                agent.end_drive()
            places.finish(agent)  # the places so far (a later round adds its own)
            checks = []
            for j in range(settings.check_drives):  # until one fails
                checks.append(
                    drive(agent, world, 1, seed=check_seed(seed, rnd, j), env_config=check_env)
                )
                if checks[-1]["laps_completed"] != 1:
                    break
            check = checks[-1]
            alone = check["laps_completed"] == 1  # and so every drive before it
            history.append(
                {
                    "round": rnd,
                    "driver": "teacher" if teacher else "learner",
                    "frames": frames,
                    "accepted": int(accepted),
                    "accepted_by_kind": kept,
                    "interventions": ep.result.interventions,
                    "accepted_total": agent.n_learned,
                    "outcome": ep.result.outcome,
                    "learner_completed": alone,
                    "learner_drives": len(checks),
                    "learner_route_completion": check["route_completion"],
                    "learner_failures": check["failures"],
                }
            )
            if progress:
                print(
                    f"round {rnd}: {accepted} of {frames} frames learned "
                    f"({agent.n_learned} in all); learner alone: "
                    f"{'completed' if alone else 'failed'} "
                    f"({check['route_completion']:.0%})",
                    flush=True,
                )
            unaided = ep.result.interventions == 0 or accepted == 0
            if rnd > 0 and unaided and alone:
                break
    finally:
        env.close()
    final = history[-1]
    return {
        "world": env.layout.spec.name,
        "rounds": history,
        "accepted_samples": agent.n_learned,
        "seen_samples": agent.n_seen,
        "learner_completed": final["learner_completed"],
        "converged": final["accepted"] == 0 and final["round"] > 0,
        "tree": agent.learning_stats(),
        "seconds": round(time.perf_counter() - t0, 2),
        "laps_taught": len(history),
        "teaching": settings.model_dump(mode="json"),
    }

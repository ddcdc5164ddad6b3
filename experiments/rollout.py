"""The rollout primitives: the one place where the project steps an env in a loop.

* :class:`Frame`: one view with the teacher's labels (DESIGN.md, Sample), a drive frame or a
  shot; :func:`frames_to_batch` makes a :class:`~shoslif_sim.data.SampleBatch` of frames.
* :func:`shot`, :func:`fan_shots` and :func:`late_turn_shots`: views at chosen poses, each
  labelled by the teacher (section 2.6.1's fan: views of one position at heading offsets from
  the corridor direction; the poses of a robot that stopped turning); they need a backend
  that can teleport.
* Pilots, who drive: :class:`TeacherPilot` (the teacher, with the human's wobble or
  without), :class:`AgentPilot` (an agent, which may ask to stop when a view is novel);
  teaching adds its own supervised pilot.
* :class:`Episode`: one closed-loop episode, iterated frame by frame: before every command
  it yields a :class:`Tick` (the observation, the info, the teacher's previous state), so
  that a caller can record, learn or take shots, then the pilot's command is applied.  The
  same metrics come out whoever drives (:class:`EpisodeResult`).

``collect``, ``teach``, ``drive``, the chapters, the image bank, the pictures, the benchmarks
and the tests all drive through these.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np

from shoslif_sim.data import SampleBatch
from shoslif_sim.envs import CorridorEnv, Driver, time_limit_steps
from shoslif_sim.envs.backends import require
from shoslif_sim.envs.backends.base import Lighting, Stoppable
from shoslif_sim.protocols import Introspection, Introspective, OdometryAware
from shoslif_sim.vocabulary import BASE_WIDTH_M, IMAGE_SHAPE, Command, Pose2D
from shoslif_sim.worlds.geometry import wrap_angle

# ------------------------------------------------------------------------------- frames


@dataclass(frozen=True)
class Frame:
    """One view with the teacher's labels: a row of a dataset (DESIGN.md, Sample).

    ``kind``: ``drive`` (a frame of the drive), ``shot`` (a view taken at a chosen pose),
    ``correction`` or ``recovery`` (as teaching presents them)."""

    image: np.ndarray
    prev_state: int
    state: int
    heading_correction_deg: float
    speed_mps: float
    pose: tuple[float, float, float]
    episode: int = 0
    step: int = 0
    t_s: float = 0.0
    kind: str = "drive"


def drive_frame(obs: np.ndarray, info: dict, prev_state: int, episode: int = 0) -> Frame:
    """The frame the env just showed, with its teacher labels (the image copied)."""
    return Frame(
        np.array(obs, copy=True),
        int(prev_state),
        int(info["state"]),
        float(info["teacher_correction_deg"]),
        float(info["teacher_speed_mps"]),
        (float(info["x_m"]), float(info["y_m"]), float(info["yaw_rad"])),
        int(episode),
        int(info["step"]),
        float(info["t_s"]),
    )


def frames_to_batch(
    frames: Iterable[Frame], world: str, image_shape: tuple[int, ...] = IMAGE_SHAPE
) -> SampleBatch:
    """The frames as a SampleBatch (empty frames: an empty batch of ``image_shape``)."""
    frames = list(frames)
    if not frames:
        return SampleBatch.empty(image_shape)
    n = len(frames)
    return SampleBatch(
        image=np.array([f.image for f in frames]),
        prev_state=np.array([f.prev_state for f in frames]),
        state=np.array([f.state for f in frames]),
        heading_correction_deg=np.array([f.heading_correction_deg for f in frames]),
        speed_mps=np.array([f.speed_mps for f in frames]),
        pose=np.array([f.pose for f in frames]),
        world=np.full(n, world),
        episode=np.array([f.episode for f in frames]),
        step=np.array([f.step for f in frames]),
        t_s=np.array([f.t_s for f in frames]),
    )


def shot(
    env: CorridorEnv,
    pose: Pose2D,
    info: dict,
    prev_state: int,
    episode: int = 0,
    lighting: Lighting | None = None,
) -> Frame:
    """The view from ``pose``, labelled by the teacher (the robot is left there; time and the
    passers-by do not move).  ``info`` is the drive's current frame: its arc length guides
    the teacher on a loop, its step and time are the shot's.  ``lighting``: the view is taken
    under it, and the episode's light is back afterwards (a backend with relighting)."""
    require(env.backend, "teleport", "a view from a chosen pose (fan shots, the image bank)")
    if lighting is None:
        reading = env.backend.teleport(pose)
    else:
        require(env.backend, "relighting", "a view under a lighting of its own")
        env.backend.relight(lighting)
        try:
            reading = env.backend.teleport(pose)
        finally:
            env.backend.relight(None)
    lab = env.teacher.label(pose, s_hint=info.get("s_m"))
    return Frame(
        np.array(reading.image, copy=True),
        int(prev_state),
        int(lab.state),
        float(lab.heading_correction_deg),
        float(lab.speed_mps),
        pose.as_tuple(),
        int(episode),
        int(info.get("step", 0)),
        float(info.get("t_s", 0.0)),
        "shot",
    )


def fan_shots(
    env: CorridorEnv,
    info: dict,
    prev_state: int,
    offsets_deg: Iterable[float],
    shifts_m: Iterable[float] | None = None,
    episode: int = 0,
    lightings: Callable[[], Lighting] | None = None,
) -> list[Frame]:
    """Section 2.6.1's fan: views at ``offsets_deg`` from the corridor direction, each with
    the teacher's labels; then the robot is put back where it was.

    The views are taken at the robot's position, or with ``shifts_m`` (one per offset, left
    of the corridor direction positive) from the centre-line point beside the robot moved that
    far sideways: the fan then also shows the robot off the centre line, where it finds itself
    when it turns early or late.  ``lightings``: each view under a lighting of its own, one
    call per view (else under the episode's)."""
    offsets = [float(o) for o in offsets_deg]
    here = Pose2D(info["x_m"], info["y_m"], info["yaw_rad"])
    proj = env.layout.centre.project(here.x_m, here.y_m, s_hint=info["s_m"])
    if shifts_m is not None:
        cx, cy, yaw = env.layout.centre.at(proj.s_m)
        places = [(cx - d * np.sin(yaw), cy + d * np.cos(yaw)) for d in shifts_m]
    else:
        places = [(here.x_m, here.y_m)] * len(offsets)
    frames = [
        shot(
            env,
            Pose2D(float(x_m), float(y_m), float(proj.path_yaw_rad + np.radians(off))),
            info,
            prev_state,
            episode,
            None if lightings is None else lightings(),
        )
        for off, (x_m, y_m) in zip(offsets, places, strict=True)
    ]
    env.backend.teleport(here)
    return frames


def late_turn_shots(
    env: CorridorEnv,
    info: dict,
    prev_state: int,
    lags_m: Iterable[float],
    min_turn_deg: float = 5.0,
    episode: int = 0,
    lightings: Callable[[], Lighting] | None = None,
) -> list[Frame]:
    """Views of a robot that stopped turning: for each lag d, the pose a robot reaches when it
    leaves the centre line ``d`` metres before the robot's arc length s and drives straight on
    (at ``centre(s - d) + d * direction(s - d)``, heading ``yaw(s - d)``), each with the
    teacher's labels; then the robot is put back where it was.

    A turn that fails is entered from a pose the teacher did not drive, and the robot's view
    there is nearer to the teacher's views of the turn's start (small corrections) than to any
    turning one, so it stops turning (``docs/experiments/any_floor.md``).  These are those
    poses, on the late side of the turn only.  A lag over which the centre line turns by less
    than ``min_turn_deg`` is skipped (the view would be the centre line's own), and so is a
    pose whose base (``BASE_WIDTH_M`` square) is not on the floor.  ``lightings``: as for
    :func:`fan_shots`."""
    here = Pose2D(info["x_m"], info["y_m"], info["yaw_rad"])
    centre = env.layout.centre
    s_m = centre.project(here.x_m, here.y_m, s_hint=info["s_m"]).s_m
    _, _, yaw_here = centre.at(s_m)
    half = BASE_WIDTH_M / 2
    frames = []
    for d in lags_m:
        d = float(d)
        x0, y0, yaw0 = centre.at(s_m - d)
        if abs(math.degrees(wrap_angle(yaw_here - yaw0))) < min_turn_deg:
            continue
        x, y = x0 + d * math.cos(yaw0), y0 + d * math.sin(yaw0)
        if not all(
            env.layout.on_floor(x + a, y + b) for a in (-half, half) for b in (-half, half)
        ):
            continue
        light = None if lightings is None else lightings()
        frames.append(shot(env, Pose2D(x, y, yaw0), info, prev_state, episode, light))
    if frames:
        env.backend.teleport(here)
    return frames


# ------------------------------------------------------------------------------- pilots


class Pilot:
    """Who drives an episode.  ``start`` is called after the env's reset; ``command`` once a
    frame, and ``None`` from it stops the episode (a novelty stop)."""

    interventions: int = 0  # frames on which a supervising teacher took over

    def start(self, env: CorridorEnv, info: dict) -> None:
        pass

    def command(self, obs: np.ndarray, info: dict, prev_state: int) -> Command | None:
        raise NotImplementedError

    def status(self) -> Introspection:
        """What the pilot thinks about the frame it answered last."""
        return Introspection()


class TeacherPilot(Pilot):
    """The teacher: its correction, with the human's wandering steering error drawn from
    ``rng`` (DESIGN.md: the teacher drives like the human with the joystick did), or exactly
    when ``rng`` is None."""

    def __init__(self, rng: np.random.Generator | None = None):
        self.rng = rng
        self.driver: Driver | None = None

    def start(self, env: CorridorEnv, info: dict) -> None:
        self.driver = (
            None
            if self.rng is None
            else Driver(env.teacher, self.rng, 1.0 / env.config.physics.control_hz)
        )

    def command(self, obs, info, prev_state) -> Command:
        c = (info["teacher_correction_deg"], info["teacher_speed_mps"])
        return Command(*(self.driver.command(*c) if self.driver is not None else c))


def feed_odometry(agent, info: dict) -> None:
    """Give an :class:`~shoslif_sim.protocols.OdometryAware` agent the frame's motion by the
    robot's odometer, where the backend has one (``info["odometry_ds_m"]``); called before
    the agent's ``act`` on that frame.  Callers check ``OdometryAware`` once, not per frame
    (a runtime protocol check costs about 10 microseconds)."""
    if "odometry_ds_m" in info:
        agent.observe_odometry(float(info["odometry_ds_m"]), float(info["odometry_dyaw_rad"]))


class AgentPilot(Pilot):
    """An agent drives (given the odometer's motion, :func:`feed_odometry`); an
    introspective agent that finds the view novel stops the episode."""

    def __init__(self, agent):
        self.agent = agent
        self.introspective = isinstance(agent, Introspective)
        self.odometry_aware = isinstance(agent, OdometryAware)
        self._status = Introspection()

    def start(self, env, info) -> None:
        self.agent.reset_state()
        self._status = Introspection()

    def command(self, obs, info, prev_state) -> Command | None:
        if self.odometry_aware:
            feed_odometry(self.agent, info)
        cmd = self.agent.act(obs)
        if self.introspective:
            self._status = self.agent.introspect()
        return None if self._status.novel else cmd

    def status(self) -> Introspection:
        return self._status


class SafetyRule:
    """When a supervising teacher takes the joystick: once the robot is more than
    ``lateral_m`` off the centre line or ``heading_deg`` off its direction, until it is back
    within half of both."""

    def __init__(self, lateral_m: float, heading_deg: float):
        self.lateral_m, self.heading_deg = float(lateral_m), float(heading_deg)
        self.taking = False

    def __call__(self, info: dict) -> bool:
        """Whether the teacher drives this frame (and remembers it for the next)."""
        off = max(
            abs(info["lateral_m"]) / self.lateral_m,
            abs(info["heading_error_deg"]) / self.heading_deg,
        )
        self.taking = off > (0.5 if self.taking else 1.0)
        return self.taking


class SupervisedAgentPilot(AgentPilot):
    """An agent drives with a teacher watching, who takes over by ``rule`` (a
    :class:`SafetyRule`) and hands back; ``interventions`` counts the takeovers (not the
    frames), as PilotNet's autonomy figure does."""

    def __init__(self, agent, rule: SafetyRule):
        super().__init__(agent)
        self.rule = rule
        self.interventions = self.frames_taken = 0

    def start(self, env, info) -> None:
        super().start(env, info)
        self.rule.taking = False
        self.interventions = self.frames_taken = 0

    def command(self, obs, info, prev_state) -> Command:
        was = self.rule.taking
        cmd = super().command(obs, info, prev_state)
        if self.rule(info) or cmd is None:  # a novelty stop: the teacher drives on
            self.interventions += not was
            self.frames_taken += 1
            return Command(info["teacher_correction_deg"], info["teacher_speed_mps"])
        return cmd


# ------------------------------------------------------------------------------ episodes


class Tick(NamedTuple):
    """A frame of an episode, before the pilot's command: the observation, the env's info
    and the teacher's label of the previous frame (the first frame: its own)."""

    obs: np.ndarray
    info: dict
    prev_state: int
    index: int


TRACE_COLUMNS = (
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
    "predicted_state",  # the retrieval's answer before the vote (state-based agents)
    "retrieved",  # the index of the retrieved sample, in learning order (state-based agents)
)


def failure_place(lay, info: dict) -> str:
    """Where on the route a failure happened: ``"junction"`` inside the zone of the junction
    it is attributed to (from the teacher's A, the route's ``approach_m`` before the entry of
    a junction where it turns, or from the entry of one passed straight, to where it is
    clear), ``"straight"`` on the corridor before it, ``"unknown"`` without an arc length (a
    backend with no pose).  The failure's ``corner`` and ``junction_type`` are always the
    *next* junction's, so without this a collision on the straight that leads to a Z counts
    as a Z's."""
    s = info.get("s_m")
    if s is None or not np.isfinite(s):
        return "unknown"
    return "junction" if lay.zone_at(float(s)) is not None else "straight"


@dataclass
class EpisodeResult:
    """What happened in one episode.

    ``outcome``: ``goal`` (the end of an open route, or the env's laps of a loop),
    ``collision``, ``novelty_stop`` (the pilot stopped), ``time_limit`` (``max_steps``), or
    ``end_of_training_part`` (with ``stop_untrained``, the route's untrained part reached).
    The per-step figures and the trajectory need a backend that knows the pose
    (:meth:`points` gives the trajectory as an (n, 2) array)."""

    outcome: str = "time_limit"
    steps: int = 0
    info: dict[str, Any] = field(default_factory=dict)
    # the per-step figures are packed arrays of doubles, so a long episode (a 30-lap soak)
    # costs 8 bytes a figure, not a Python float's 32; ``trajectory`` is x, y, x, y, ...
    lateral_m: array = field(default_factory=lambda: array("d"))
    heading_err_deg: array = field(default_factory=lambda: array("d"))
    trajectory: array = field(default_factory=lambda: array("d"))
    junctions: list[int] = field(default_factory=list)
    correlations: array = field(default_factory=lambda: array("d"))
    trace: list[tuple] = field(default_factory=list)
    views: list[tuple] = field(default_factory=list)  # (image, command, pilot's state)
    interventions: int = 0

    def points(self) -> np.ndarray:
        """The trajectory's (x, y) points, one row per frame."""
        return np.frombuffer(self.trajectory, dtype=np.float64).reshape(-1, 2).copy()

    @property
    def laps(self) -> int:
        """Laps of a loop completed in the episode."""
        return int(self.info.get("lap", 0))

    def failure(self, lap: int, layout=None) -> dict[str, Any]:
        """Where the episode went wrong: the corner and junction being approached or passed,
        the arc length and the pose; with the route's ``layout``, also the ``place``
        (:func:`failure_place`)."""
        i = self.info
        place = {} if layout is None else {"place": failure_place(layout, i)}
        return {
            "lap": lap,
            "kind": self.outcome,
            "corner": int(i.get("corner", 0)),
            "junction": int(i.get("junction", -1)),
            "junction_type": i.get("junction_type", ""),
            "s_m": round(float(i.get("s_m", math.nan)), 2),
            "pose": [
                round(float(i.get("x_m", math.nan)), 3),
                round(float(i.get("y_m", math.nan)), 3),
                round(float(i.get("yaw_rad", math.nan)), 4),
            ],
            **place,
        }


class Episode:
    """One episode of ``env`` driven by ``pilot``, from ``env.reset(seed=seed, options=...)``.

    Iterate to see every frame before its command (a :class:`Tick`); :meth:`run` drives it
    to the end unseen.  Afterwards ``result`` holds the :class:`EpisodeResult`.
    ``max_steps`` (default: the env's time limit, :func:`~shoslif_sim.envs.time_limit_steps`
    of its laps): the episode ends with ``time_limit`` after so many commands.
    ``stop_untrained``: an open route's episode ends where its untrained part begins.
    ``trace``: record per step the columns of :data:`TRACE_COLUMNS`; ``views``: keep the
    first so many camera views with the command and the pilot's state (for a GIF).
    ``on_step(info)`` is called after every step (progress bars)."""

    def __init__(
        self,
        env: CorridorEnv,
        pilot: Pilot,
        seed: int | None = None,
        *,
        max_steps: int | None = None,
        options: dict | None = None,
        stop_untrained: bool = False,
        trace: bool = False,
        views: int = 0,
        on_step: Callable[[dict], None] | None = None,
    ):
        self.env, self.pilot, self.seed = env, pilot, seed
        self.max_steps = (
            int(max_steps)
            if max_steps is not None
            else time_limit_steps(env.layout, env.config.laps, env.config)
        )
        self.options, self.stop_untrained = options, stop_untrained
        self.record_trace, self.on_step, self.n_views = trace, on_step, int(views)
        self.result = EpisodeResult()

    def run(self) -> EpisodeResult:
        for _ in self:
            pass
        return self.result

    def __iter__(self) -> Iterator[Tick]:
        env, pilot, r = self.env, self.pilot, EpisodeResult()
        self.result = r
        lay = env.layout
        obs, info = env.reset(seed=self.seed, options=self.options)
        r.info = info
        pilot.start(env, info)
        prev = info.get("state", -1)
        if "x_m" in info:
            r.trajectory.extend((info["x_m"], info["y_m"]))
        for index in range(self.max_steps):
            if (
                self.stop_untrained
                and not lay.closed
                and "s_m" in info
                and not lay.train_at(info["s_m"])
            ):
                r.outcome = "end_of_training_part"
                break
            j = info.get("junction", -1)
            if (
                j >= 0
                and info["distance_to_junction_m"] <= 0
                and (not r.junctions or r.junctions[-1] != j)
            ):
                r.junctions.append(j)
            yield Tick(obs, info, prev, index)
            cmd = pilot.command(obs, info, prev)
            status = pilot.status()
            if status.correlation is not None:
                r.correlations.append(float(status.correlation))
            if cmd is None:
                r.outcome = "novelty_stop"
                if isinstance(env.backend, Stoppable):  # a real robot stops now, and says why
                    corr = status.correlation
                    why = "" if corr is None else f" (correlation {corr:.2f})"
                    env.backend.stop(f"novelty stop: the view is unlike anything learned{why}")
                break
            if self.record_trace:
                r.trace.append(self._row(info, cmd, status))
            if len(r.views) < self.n_views:
                r.views.append((np.array(obs, copy=True), cmd, status.state))
            prev = info.get("state", -1)
            obs, _, terminated, truncated, info = env.step(np.array(cmd, np.float32))
            r.steps += 1
            r.info = info
            if "lateral_m" in info:
                r.lateral_m.append(abs(info["lateral_m"]))
                r.heading_err_deg.append(abs(info["heading_error_deg"]))
            if "x_m" in info:
                r.trajectory.extend((info["x_m"], info["y_m"]))
            if self.on_step is not None:
                self.on_step(info)
            if terminated or truncated:
                r.outcome = (
                    "collision"
                    if info["collided"]
                    else ("goal" if info["goal_reached"] else "time_limit")
                )
                break
        r.interventions = int(pilot.interventions)

    @staticmethod
    def _row(info: dict, cmd: Command, status: Introspection) -> tuple:
        g = info.get
        nan = math.nan
        return (
            g("t_s", nan),
            g("x_m", nan),
            g("y_m", nan),
            g("yaw_rad", nan),
            g("s_m", nan),
            cmd[0],
            cmd[1],
            g("state", -1),
            g("teacher_correction_deg", nan),
            -1 if status.state is None else status.state,
            g("corner", 0),
            status.answer.get("predicted_state", -1),
            status.answer.get("index", -1),
        )


def episode_seeds(seed: int, n: int) -> list[tuple[int, np.random.Generator]]:
    """``n`` (env seed, generator) pairs drawn from ``seed``: one per episode, the generator
    for what the episode draws besides the env (the teacher's wobble, shot spacing)."""
    out = []
    for child in np.random.SeedSequence(seed).spawn(n):
        env_seed = int(child.generate_state(1)[0])
        out.append((env_seed, np.random.default_rng(child.spawn(1)[0])))
    return out


def constant_stepper(env, action, seed: int | None = None) -> Callable[[], None]:
    """A call steps ``env`` once with the fixed ``action`` and resets it (with ``seed``)
    whenever an episode ends: the env's own step, for the benchmarks.  A vector env is given
    one action per sub-env and resets its sub-envs itself."""
    action = np.asarray(action, np.float32)
    if isinstance(env, gym.vector.VectorEnv):
        return lambda: env.step(action)

    def step() -> None:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset(seed=seed)

    return step

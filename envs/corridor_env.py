"""``CorridorEnv``: the robot in a corridor world as a Gymnasium env.

Observation
    The camera image, ``uint8``, shape ``(rows, cols)`` grey (default 60 x 80) or
    ``(rows, cols, 3)`` with ``camera.color``.
Action
    ``Box([-max_action_deg, 0], [max_action_deg, max_speed_mps], float32)``:
    ``[heading_correction_deg, speed_mps]``, the Command of DESIGN.md (the change of heading
    wanted over the next control period, positive = left; and forward speed).  A Command
    (NamedTuple) is accepted too.  A finite action outside the box is clipped to it; a NaN,
    infinite or malformed action raises ``ValueError`` and never reaches the physics.
Reward
    ``progress`` (metres along the route centre line this step, times
    ``reward.progress_per_m``) plus ``collision`` (``-reward.collision_penalty`` on the step
    that hits a wall); the terms are reported by name in ``info["rewards"]``.
Termination
    A collision (or leaving the road on a road world) ends the episode as ``terminated``, and
    so does reaching the goal: the end of an open route, or ``laps`` laps of a loop.  Time
    limits come from the registration (``max_episode_steps``).
Info
    Pose, arc length, lateral offset and heading error to the centre line, the teacher's heading
    correction, speed and state label (and the previous state), the junction and corner being
    approached, lap and route progress, collision flag and time; with a backend that has an
    odometer, the motion since the last step by it (``odometry_ds_m``, ``odometry_dyaw_rad``);
    with one that has a ring of range sensors, their ranges (``sonar_m``, metres from the
    base's edge, by bearing from ahead, left positive).
Randomness
    ``reset(seed=...)`` draws the start pose, and (when enabled in ``config.randomize``) the
    lighting, the texture variant and the passers-by, plus the sensor noise stream, all from
    ``self.np_random``: the same seed gives the same episode, bit for bit.
Backend
    ``backend``: a :class:`~shoslif_sim.envs.backends.RobotBackend`, or the name of a
    registered one (default ``"sim"``, the PyBullet simulation).  Randomisation that needs a
    capability the backend lacks (per-episode appearance, passers-by) is refused by name.
    Without a pose from the backend there is no teacher label and no progress: the info then
    holds the time, the collision flag and the step only.
Image libraries
    Libraries that expect a channel axis on images (Stable-Baselines3's ``CnnPolicy``) take
    the grey observation through Gymnasium's own wrapper,
    ``gymnasium.wrappers.ReshapeObservation(env, (rows, cols, 1))``.
"""

from __future__ import annotations

import math
from array import array
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from shoslif_sim.vocabulary import Pose2D, S, as_command
from shoslif_sim.worlds import Layout, WorldSpec, load_layout

from .backends import make_backend
from .backends.base import (
    EpisodeRandomizing,
    Lighting,
    Reading,
    RobotBackend,
    WithPassersBy,
    require,
)
from .backends.camera import Exposure
from .config import ConfigError, EnvConfig
from .render import FloorPlan, caption, compose
from .teacher import Label, Teacher

GOAL_MARGIN_M = 0.5


class CorridorEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 6}

    def __init__(
        self,
        world: str | WorldSpec | Layout = "eb2_corner",
        config: dict[str, Any] | EnvConfig | None = None,
        render_mode: str | None = None,
        backend: RobotBackend | str = "sim",
        **overrides: Any,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode {render_mode!r} is not supported; expected one of "
                f"{self.metadata['render_modes']} or None"
            )
        if isinstance(config, EnvConfig):
            config = config.model_dump()
        self.config = EnvConfig.from_overrides({**(config or {}), **overrides})
        self.layout = world if isinstance(world, Layout) else load_layout(world)
        self.render_mode = render_mode
        cfg = self.config
        self.metadata = {**self.metadata, "render_fps": cfg.physics.control_hz}
        # a backend given, or one built from the registry by name; what the config asks of it
        # is checked before anything is built
        rz = cfg.randomize
        wanted = [k for k in ("lighting", "textures", "passers_by") if getattr(rz, k)]
        made = isinstance(backend, str)
        self.backend = make_backend(backend, self.layout, cfg) if made else backend
        try:
            for key in wanted:
                require(self.backend, "per-episode randomisation", f"randomize.{key}")
            if rz.passers_by:
                require(self.backend, "passers-by", "randomize.passers_by")
        except ValueError as exc:
            if made:
                self.backend.close()
            raise ConfigError(str(exc)) from None
        self.teacher = Teacher(self.layout, cfg.teacher, cfg.robot)
        cam = cfg.camera
        shape = (cam.height_px, cam.width_px, 3) if cam.color else (cam.height_px, cam.width_px)
        self.observation_space = spaces.Box(0, 255, shape, np.uint8)
        self.action_space = spaces.Box(
            np.array([-cfg.max_action_deg, 0.0], np.float32),
            np.array([cfg.max_action_deg, cfg.robot.max_speed_mps], np.float32),
            dtype=np.float32,
        )
        self._plan: FloorPlan | None = None
        self._reading: Reading | None = None
        self._info: dict[str, Any] = {}
        # the path driven this episode, x, y, x, y, ... (packed doubles), for render() only:
        # an env that does not render keeps nothing per step, so a long episode (a soak of
        # many laps) does not grow
        self._trail = array("d")

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        """The defaults, as a nested dict (every key that ``config`` accepts)."""
        return EnvConfig().model_dump()

    # ------------------------------------------------------------------ episode draws
    def _start_pose(self, options: dict[str, Any]) -> Pose2D:
        if "pose" in options:
            x, y, yaw = (
                options["pose"].as_tuple()
                if isinstance(options["pose"], Pose2D)
                else options["pose"]
            )
            return Pose2D(float(x), float(y), float(yaw))
        rz, c, rng = self.config.randomize, self.layout.centre, self.np_random
        if "start_s_m" in options:
            s0 = float(options["start_s_m"])
        elif rz.start == "anywhere":
            s0 = float(rng.uniform(0, c.length_m if c.closed else max(c.length_m - 15.0, 0.0)))
        else:
            s0 = 0.0
        lat = float(rng.uniform(-rz.start_lateral_m, rz.start_lateral_m))
        dyaw = math.radians(float(rng.uniform(-rz.start_yaw_deg, rz.start_yaw_deg)))
        x, y, yaw = c.at(s0)
        return Pose2D(x - math.sin(yaw) * lat, y + math.cos(yaw) * lat, yaw + dyaw)

    def _lighting(self) -> Lighting | None:
        """The episode's lighting: a draw (:meth:`draw_lighting`) from the episode's stream
        with ``randomize.lighting``, else ``None`` (the world's)."""
        if not self.config.randomize.lighting:
            return None
        return self.draw_lighting(self.np_random)

    def draw_lighting(self, rng: np.random.Generator) -> Lighting:
        """An indoor lighting change drawn from ``rng``: the lights brighter or dimmer (ambient
        and diffuse scaled together), the overall light direction tilted by up to 20 degrees
        from the world's, and the camera's exposure (gain, offset, gamma) drifting as an
        auto-iris would, between daytime and night-time conditions (thesis section 3.5)."""
        lit = self.layout.spec.lighting
        base = np.array(lit.direction, dtype=np.float64)
        base /= np.linalg.norm(base)
        tilt = np.radians(rng.uniform(0.0, 20.0))
        axis = np.cross(base, rng.normal(size=3))
        axis /= max(np.linalg.norm(axis), 1e-12)
        d = base * np.cos(tilt) + np.cross(axis, base) * np.sin(tilt)  # base tilted by tilt
        scale = float(rng.uniform(0.65, 1.25))
        return Lighting(
            tuple(float(v) for v in d),
            min(lit.ambient * scale, 1.0),
            min(lit.diffuse * scale, 1.0),
            lit.specular,
            Exposure(
                float(rng.uniform(0.85, 1.15)),
                float(rng.uniform(-10, 10)),
                float(rng.uniform(0.9, 1.1)),
            ),
        )

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if getattr(self, "_closed", False):
            raise RuntimeError("the env is closed; make a new one")
        super().reset(seed=seed)
        options = dict(options or {})
        rz = self.config.randomize
        pose = self._start_pose(options)
        lighting = self._lighting()
        variant = int(self.np_random.integers(rz.texture_variants)) if rz.textures else 0
        stream = np.random.default_rng(int(self.np_random.integers(2**63)))
        if isinstance(self.backend, EpisodeRandomizing):
            self.backend.configure_episode(
                stream, lighting=lighting, texture_variant=variant, passers_by=rz.passers_by
            )
        reading = self.backend.reset(pose)
        self._s_prev = None
        label = self._label(reading)
        self._s0 = label.s_m if label else 0.0
        self._s_prev = self._s0
        self._progress_m = 0.0
        self._prev_state = label.state if label else S
        self._trail = array("d")
        if reading.pose and self.render_mode == "rgb_array":
            self._trail.extend((reading.pose.x_m, reading.pose.y_m))
        self._steps = 0
        info = self._make_info(reading, label, {"progress": 0.0, "collision": 0.0}, False)
        self._reading, self._info = reading, info
        return reading.image, info

    def step(self, action):
        if getattr(self, "_closed", False):
            raise RuntimeError("the env is closed; make a new one")
        if self._reading is None:
            raise RuntimeError("call reset() before step()")
        cmd = as_command(action)
        lim = self.config.max_action_deg
        cmd = type(cmd)(
            min(max(cmd.heading_correction_deg, -lim), lim),
            min(max(cmd.speed_mps, 0.0), self.config.robot.max_speed_mps),
        )
        reading = self.backend.apply(cmd)
        label = self._label(reading)
        self._steps += 1
        ds = 0.0
        if label is not None:
            ds = label.s_m - self._s_prev
            if self.layout.closed:
                L = self.layout.length_m
                ds = (ds + L / 2) % L - L / 2
            self._s_prev = label.s_m
            self._progress_m += ds
            if self.render_mode == "rgb_array":
                self._trail.extend((reading.pose.x_m, reading.pose.y_m))
        rc = self.config.reward
        rewards = {
            "progress": ds * rc.progress_per_m,
            "collision": -rc.collision_penalty if reading.collided else 0.0,
        }
        goal = self._goal_reached()
        terminated = bool(reading.collided or goal)
        info = self._make_info(reading, label, rewards, goal)
        if label is not None:
            self._prev_state = label.state
        self._reading, self._info = reading, info
        return reading.image, float(sum(rewards.values())), terminated, False, info

    def _goal_reached(self) -> bool:
        L = self.layout.length_m
        if self.layout.closed:
            return self._progress_m >= self.config.laps * L
        return self._s0 + self._progress_m >= L - GOAL_MARGIN_M

    def _label(self, reading: Reading) -> Label | None:
        if reading.pose is None:
            return None
        return self.teacher.label(reading.pose, s_hint=self._s_prev)

    def _make_info(
        self, reading: Reading, label: Label | None, rewards: dict[str, float], goal: bool
    ) -> dict[str, Any]:
        info: dict[str, Any] = {
            "t_s": float(reading.t_s),
            "collided": bool(reading.collided),
            "goal_reached": bool(goal),
            "rewards": dict(rewards),
            "step": int(getattr(self, "_steps", 0)),
        }
        odo = reading.detail.get("odometry")
        if odo is not None:  # the robot's motion since the last reading, by its odometer
            info.update(odometry_ds_m=float(odo[0]), odometry_dyaw_rad=float(odo[1]))
        sonar = reading.detail.get("sonar_m")
        if sonar is not None:  # the ring of ranges, where the robot has one
            info["sonar_m"] = tuple(float(r) for r in sonar)
        if reading.pose is not None:
            info.update(
                x_m=float(reading.pose.x_m),
                y_m=float(reading.pose.y_m),
                yaw_rad=float(reading.pose.yaw_rad),
            )
        if label is not None:
            L = self.layout.length_m
            laps = (
                self._progress_m / L if self.layout.closed else (self._s0 + self._progress_m) / L
            )
            info.update(
                s_m=float(label.s_m),
                lateral_m=float(label.lateral_m),
                heading_error_deg=float(label.heading_error_deg),
                teacher_correction_deg=float(label.heading_correction_deg),
                teacher_speed_mps=float(label.speed_mps),
                state=int(label.state),
                prev_state=int(self._prev_state),
                junction=int(label.junction) if label.junction is not None else -1,
                junction_type=label.junction_type or "",
                corner=int(label.corner) if label.corner is not None else 0,
                distance_to_junction_m=float(min(label.distance_to_junction_m, 1e6)),
                route_progress_m=float(self._progress_m),
                lap=int(math.floor(max(laps, 0.0))) if self.layout.closed else 0,
                lap_progress=float(laps),
            )
        return info

    def render(self):
        if self.render_mode != "rgb_array" or self._reading is None:
            return None
        if self._plan is None:
            self._plan = FloorPlan(self.layout)
        people = (
            self.backend.people_positions() if isinstance(self.backend, WithPassersBy) else None
        )
        pose = self._reading.pose.as_tuple() if self._reading.pose else None
        plan = self._plan.draw(np.array(self._trail, np.float64).reshape(-1, 2), pose, people)
        return compose(self._reading.image, plan, caption(self._info))

    def close(self):
        self._closed = True
        if getattr(self, "backend", None) is not None:
            self.backend.close()

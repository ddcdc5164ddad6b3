"""The teacher: drives like the human with the joystick did, and labels every frame.

It follows the route's centre line by pure pursuit: the *corrected heading* is the angle from
the robot's heading to the point ``lookahead_m`` further along the centre line (positive =
left), the quantity the thesis recorded with each image (section 2.6.1: "the corresponding
corrected heading directions were also recorded").  Its speed is the nominal 0.40 m/s, slower
at corners and whenever the correction exceeds 10 degrees (section 4.5).  Its state label is
the zone of the route at the robot's position: S, then A when approaching a junction that
turns, then the junction's type (L, LZ, R, RZ; a T by the turn taken), then S again.

``Driver`` adds the human's imperfection: a slowly wandering steering error (an
Ornstein-Uhlenbeck process), so that teacher drives visit off-centre poses whose labels say
how to get back, while the labels themselves stay exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shoslif_sim.vocabulary import Pose2D, speed_for
from shoslif_sim.worlds import Layout
from shoslif_sim.worlds.geometry import wrap_angle

from .config import RobotConfig, TeacherConfig


@dataclass(frozen=True)
class Label:
    """What the teacher says about one pose."""

    heading_correction_deg: float
    speed_mps: float
    state: int
    s_m: float  # arc length of the closest centre-line point
    lateral_m: float  # positive = left of the centre line
    heading_error_deg: float  # robot yaw minus centre-line direction
    junction: int | None  # index of the junction being approached or passed
    junction_type: str | None
    corner: int | None  # number of the corner being approached or passed
    distance_to_junction_m: float


class Teacher:
    """Pure-pursuit labels for poses in a world (a pure function of the pose)."""

    def __init__(
        self, layout: Layout, config: TeacherConfig | None = None, robot: RobotConfig | None = None
    ):
        self.layout = layout
        self.cfg = config or TeacherConfig()
        self.robot = robot or RobotConfig()

    def label(self, pose: Pose2D, s_hint: float | None = None) -> Label:
        """Label of ``pose``; ``s_hint`` (the last known arc length) disambiguates a loop."""
        lay = self.layout
        proj = lay.centre.project(pose.x_m, pose.y_m, s_hint=s_hint)
        tx, ty, _ = lay.centre.at(proj.s_m + self.cfg.lookahead_m)
        bearing = math.atan2(ty - pose.y_m, tx - pose.x_m)
        corr = math.degrees(wrap_angle(bearing - pose.yaw_rad))
        lim = self.cfg.max_correction_deg
        corr = min(max(corr, -lim), lim)
        state = lay.state_at(proj.s_m)
        speed = speed_for(
            state,
            corr,
            self.robot.nominal_speed_mps,
            self.cfg.slow_speed_mps,
            self.cfg.slow_correction_deg,
        )
        zone, dist = lay.next_zone(proj.s_m)
        return Label(
            corr,
            float(speed),
            int(state),
            proj.s_m,
            proj.lateral_m,
            math.degrees(wrap_angle(pose.yaw_rad - proj.path_yaw_rad)),
            zone.index if zone else None,
            zone.type if zone else None,
            zone.corner if zone else None,
            float(dist),
        )


class Driver:
    """The teacher at the joystick: its correction plus a slowly wandering steering error."""

    def __init__(self, teacher: Teacher, rng: np.random.Generator, dt_s: float):
        self.teacher, self.rng, self.dt_s = teacher, rng, dt_s
        self.wobble_deg = 0.0

    def command(self, correction_deg: float, speed_mps: float) -> tuple[float, float]:
        """(heading correction actually steered, speed) for a frame the teacher labelled with
        ``correction_deg`` and ``speed_mps``."""
        cfg = self.teacher.cfg
        if cfg.wander_deg > 0:
            a = math.exp(-self.dt_s / cfg.wander_tau_s)
            self.wobble_deg = a * self.wobble_deg + math.sqrt(1 - a * a) * cfg.wander_deg * float(
                self.rng.standard_normal()
            )
        return correction_deg + self.wobble_deg, speed_mps

"""The shared vocabulary of DESIGN.md, defined once, at the bottom of the import graph.

Every package takes these names from here: the learners (``shoslif_sim``), the worlds, the
envs and backends, the baselines and the experiments.  This module imports nothing of the
project, so that ``worlds`` and ``envs`` may use it without knowing anything of the learners.

* :class:`Command`: what an agent (or the teacher) asks of the robot for one control period.
* The six states of the observation-driven Markov model (thesis Fig. 4.4; codes as in Table
  B.1): ``S`` straight corridor, ``A`` approaching a corner or junction (the ambiguity state,
  where the attention windows are used), ``L``, ``LZ``, ``R``, ``RZ``.
* :class:`Pose2D`: a planar pose.
* The Labmate-like robot's nominal figures (thesis section 1.6; DESIGN.md, Robot): its
  speeds, its size, its control rate, and the time limit of a drive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from .io import short

# ---------------------------------------------------------------------------------- states
STATE_NAMES = ("S", "A", "L", "LZ", "R", "RZ")
S, A, L, LZ, R, RZ = range(6)
N_STATES = len(STATE_NAMES)
STATE_CODES = {name: code for code, name in enumerate(STATE_NAMES)}
TURN_STATES = frozenset((L, LZ, R, RZ))  # the states in which the robot turns at a junction

# ---------------------------------------------------------------------- the robot (nominal)
NOMINAL_SPEED_MPS = 0.40  # the thesis's robot roamed at 40 cm/s (section 4.5)
SLOW_SPEED_MPS = 0.25  # at corners, and whenever |correction| > SLOW_CORRECTION_DEG
SLOW_CORRECTION_DEG = 10.0
MAX_SPEED_MPS = 0.60
MAX_YAW_RATE_DPS = 45.0
BASE_WIDTH_M = 0.76  # a square base about 0.76 m wide
WHEEL_BASE_M = 0.60  # two driven wheels on one axle, plus casters
WHEEL_RADIUS_M = 0.10
# the ring of 24 ultrasonic sensors (section 1.6: "placed in a circular pattern", range
# 10 m): each one's bearing from ahead, left positive, ranges from the base's edge
SONAR_BEARINGS_DEG = tuple(15.0 * i if i <= 12 else 15.0 * (i - 24) for i in range(24))
SONAR_MAX_RANGE_M = 10.0
CONTROL_HZ = 6.0  # the thesis's navigator retrieved at about 6 Hz (section 4.5)
IMAGE_SHAPE = (60, 80)  # raw camera image, rows x columns, grey
# a drive's time limit: this many times the time a lap (or the route) takes at the nominal
# speed; a robot that has not arrived by then is lost
TIME_LIMIT_LAPS = 3.0


def time_limit_steps(
    length_m: float,
    laps: float = 1.0,
    speed_mps: float = NOMINAL_SPEED_MPS,
    control_hz: float = CONTROL_HZ,
) -> int:
    """Control periods in ``TIME_LIMIT_LAPS`` times the nominal time of ``laps`` laps of a
    route ``length_m`` long."""
    return int(math.ceil(TIME_LIMIT_LAPS * laps * length_m / speed_mps * control_hz))


def speed_for(
    state: int,
    correction_deg: float,
    nominal_mps: float = NOMINAL_SPEED_MPS,
    slow_mps: float = SLOW_SPEED_MPS,
    slow_correction_deg: float = SLOW_CORRECTION_DEG,
) -> float:
    """The speed rule of section 4.5: nominal in a straight corridor, slower in every other
    state and whenever the heading correction is larger than ``slow_correction_deg``."""
    slow = int(state) != S or abs(float(correction_deg)) > float(slow_correction_deg)
    return float(slow_mps if slow else nominal_mps)


# --------------------------------------------------------------------------------- command
class Command(NamedTuple):
    """One control period's command.

    ``heading_correction_deg``: the change of heading wanted over the next control period,
    positive = left (counter-clockwise); ``speed_mps``: forward speed.  A backend turns it
    into wheel speeds of a differential drive: ``omega = radians(heading_correction_deg) /
    dt_s`` (clipped to the yaw-rate limit), wheels at ``v -/+ omega * wheel_base_m / 2``.
    """

    heading_correction_deg: float
    speed_mps: float


def as_command(action: Any) -> Command:
    """A Command from a Command-like object (any object with the two fields) or a length-2
    array; refuses NaN, infinite and malformed actions with a ``ValueError``."""
    if isinstance(action, np.ndarray) and action.shape == (2,) and action.dtype.kind == "f":
        vals = (action[0], action[1])  # the common case, without conversions
    elif hasattr(action, "heading_correction_deg") and hasattr(action, "speed_mps"):
        vals = (action.heading_correction_deg, action.speed_mps)
    else:
        try:
            raw = np.asarray(action)
            arr = raw.astype(np.float64) if raw.dtype.kind in "iuf" else None
        except (TypeError, ValueError):
            arr = None
        # strings, booleans, objects: not numbers, even where float() would take them
        if arr is None:
            raise ValueError(
                f"malformed action {short(action)}: expected two numbers "
                "[heading_correction_deg, speed_mps] or a Command"
            ) from None
        if arr.shape != (2,):
            raise ValueError(
                f"malformed action of shape {arr.shape}: expected shape (2,) = "
                "[heading_correction_deg, speed_mps]"
            )
        vals = (arr[0], arr[1])
    if any(isinstance(x, (bool, np.bool_, str, bytes)) for x in vals):
        raise ValueError(f"malformed action {short(action)}: its fields must be numbers")
    try:
        h, v = float(vals[0]), float(vals[1])
    except (TypeError, ValueError):
        raise ValueError(f"malformed action {short(action)}: its fields must be numbers") from None
    if not (math.isfinite(h) and math.isfinite(v)):
        raise ValueError(
            f"refused action with a non-finite value: heading_correction_deg={h}, speed_mps={v}"
        )
    return Command(h, v)


# ------------------------------------------------------------------------------------ pose
@dataclass(frozen=True)
class Pose2D:
    """A planar pose: position in metres, yaw in radians (counter-clockwise from +x)."""

    x_m: float
    y_m: float
    yaw_rad: float

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.x_m, self.y_m, self.yaw_rad)

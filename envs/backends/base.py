"""The seam between the env and a robot: commands in, readings out (DESIGN.md, Interfaces).

A backend is anything with ``control_hz``, ``reset``, ``apply`` and ``close``: the PyBullet
simulation (:class:`~envs.backends.pybullet_backend.PyBulletBackend`) or a real robot on a
serial line with a camera.  The env never needs to know which.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from shoslif_sim.worlds.geometry import Pose2D


class Command(NamedTuple):
    """One control period's command (DESIGN.md vocabulary).

    ``heading_correction_deg``: the change of heading wanted over the next control period,
    positive = left (counter-clockwise); ``speed_mps``: forward speed.  Any object with these
    two attributes is accepted where a Command is expected (agents define their own twin).
    """

    heading_correction_deg: float
    speed_mps: float


def as_command(action: Any) -> Command:
    """A Command from a Command-like object or a length-2 array; refuses NaN, inf and junk."""
    if isinstance(action, np.ndarray) and action.shape == (2,) and action.dtype.kind == "f":
        vals = (action[0], action[1])  # the common case, without conversions
    elif hasattr(action, "heading_correction_deg") and hasattr(action, "speed_mps"):
        vals = (action.heading_correction_deg, action.speed_mps)
    else:
        try:
            arr = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(
                f"malformed action {action!r}: expected [heading_correction_deg, "
                "speed_mps] or a Command"
            ) from None
        if arr.shape != (2,):
            raise ValueError(
                f"malformed action of shape {arr.shape}: expected shape (2,) = "
                "[heading_correction_deg, speed_mps]"
            )
        vals = (arr[0], arr[1])
    try:
        h, v = float(vals[0]), float(vals[1])
    except (TypeError, ValueError):
        raise ValueError(f"malformed action {action!r}: its fields must be numbers") from None
    if not (math.isfinite(h) and math.isfinite(v)):
        raise ValueError(
            f"refused action with a non-finite value: heading_correction_deg={h}, speed_mps={v}"
        )
    return Command(h, v)


@dataclass
class Reading:
    """What a backend reports after a reset or a control period."""

    image: np.ndarray  # uint8, (rows, cols) grayscale or (rows, cols, 3) colour
    pose: Pose2D | None  # ground truth in simulation; None when not known
    collided: bool  # contact with a wall (or off the road) in this period
    t_s: float  # time since the reset
    detail: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class RobotBackend(Protocol):
    control_hz: float

    def reset(self, pose: Pose2D | None = None) -> Reading: ...

    def apply(self, command: Command) -> Reading: ...

    def close(self) -> None: ...

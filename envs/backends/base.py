"""The seam between the env and a robot: commands in, readings out (DESIGN.md, Interfaces).

A backend is anything with ``control_hz``, ``reset``, ``apply`` and ``close``
(:class:`RobotBackend`): the PyBullet simulation
(:class:`~shoslif_sim.envs.backends.pybullet_backend.PyBulletBackend`) or a real robot on a
serial line with a camera.  The env never needs to know which.

What only some backends can do is declared as its own protocol and checked with
``isinstance``, so that work which needs it is refused by name on a backend that lacks it:

* :class:`Teleporting`: put the robot at a pose and look, without resetting time (the fan
  shots of teaching and collection, the image bank);
* :class:`EpisodeRandomizing`: per-episode appearance (lighting, texture variant,
  passers-by) and the sensor-noise stream, drawn by the env from its ``np_random``;
* :class:`WithPassersBy`: where the passers-by are (for ``render()``);
* :class:`Stoppable`: stop now and say why (a real robot's novelty stop).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from shoslif_sim.vocabulary import Command, Pose2D

from .camera import Exposure


@dataclass
class Reading:
    """What a backend reports after a reset or a control period."""

    image: np.ndarray  # uint8, (rows, cols) grayscale or (rows, cols, 3) colour
    pose: Pose2D | None  # ground truth in simulation; None when not known
    collided: bool  # contact with a wall (or off the road) in this period
    t_s: float  # time since the reset
    # extras by name; "odometry": (distance m, change of heading rad) since the last reading
    # by the robot's odometer, where the backend has one (the env's info odometry_* keys);
    # "sonar_m": the ring of range sensors' ranges, by vocabulary.SONAR_BEARINGS_DEG
    detail: dict[str, Any] = field(default_factory=dict)


def body_speeds(command: Command, robot, dt_s: float) -> tuple[float, float]:
    """(v, omega) of a command for a differential drive (DESIGN.md, Command): ``v`` the speed
    clipped to ``[0, robot.max_speed_mps]``, ``omega = radians(heading_correction_deg) /
    dt_s`` clipped to the yaw-rate limit. Every backend turns commands into speeds so."""
    v = min(max(float(command.speed_mps), 0.0), robot.max_speed_mps)
    wmax = math.radians(robot.max_yaw_rate_dps)
    omega = min(max(math.radians(command.heading_correction_deg) / dt_s, -wmax), wmax)
    return v, omega


@dataclass(frozen=True)
class Lighting:
    """An episode's light (TinyRenderer's directional light) and the camera's exposure."""

    direction: tuple[float, float, float] = (0.3, 0.2, 1.0)
    ambient: float = 0.65
    diffuse: float = 0.35
    specular: float = 0.02
    exposure: Exposure = Exposure()


@runtime_checkable
class RobotBackend(Protocol):
    """The core every backend has."""

    control_hz: float

    def reset(self, pose: Pose2D | None = None) -> Reading:
        """Start an episode with the robot at rest at ``pose`` (a simulation places it there;
        on a real robot the operator does, and ``pose`` may be ``None``), and look."""
        ...

    def apply(self, command: Command) -> Reading:
        """One control period of ``command``, then look."""
        ...

    def close(self) -> None:
        """Stop the robot and release the backend; closing twice is harmless."""
        ...


@runtime_checkable
class Teleporting(Protocol):
    """A backend that can put the robot anywhere at once (a simulation)."""

    def teleport(self, pose: Pose2D) -> Reading:
        """Place the robot at ``pose`` without resetting time or the passers-by, and look."""
        ...


@runtime_checkable
class EpisodeRandomizing(Protocol):
    """A backend whose appearance can be drawn anew for each episode."""

    def configure_episode(
        self,
        rng: np.random.Generator | None = None,
        *,
        lighting: Lighting | None = None,
        texture_variant: int = 0,
        passers_by: bool = False,
    ) -> None:
        """The appearance of the next episode; ``rng`` drives the sensor noise and the
        passers-by."""
        ...


@runtime_checkable
class Relighting(Protocol):
    """A backend whose light can change between two views of one episode (a simulation):
    teaching's fan shots can then each be taken under a lighting of their own, and a learner
    round's frames seen under other lightings too."""

    def relight(self, lighting: Lighting | None) -> None:
        """The light of the views taken from now on; ``None``: the episode's own again.  The
        sensor noise's and the passers-by's streams are not touched."""
        ...

    def look(self) -> np.ndarray:
        """The camera's image from where the robot is now, under the light ``relight`` set,
        without moving the robot, the passers-by or the time (a learner round's frame seen
        under another lighting).  The sensor noise is drawn as for any view."""
        ...


@runtime_checkable
class WithPassersBy(Protocol):
    """A backend with people walking its corridors."""

    def people_positions(self) -> np.ndarray:
        """(n, 2) world positions of the passers-by in view of the episode (empty if none)."""
        ...


@runtime_checkable
class Stoppable(Protocol):
    """A backend that can be told to stop now, and why (a real robot: the agent's novelty
    stop reaches the wheels, and the operator sees the reason)."""

    def stop(self, reason: str) -> None: ...


CAPABILITIES = {
    "teleport": Teleporting,
    "per-episode randomisation": EpisodeRandomizing,
    "relighting": Relighting,
    "passers-by": WithPassersBy,
    "stop with a reason": Stoppable,
}


class MissingCapability(ValueError):
    """Work that needs a capability the robot backend does not have."""


def require(backend: Any, capability: str, needed_for: str) -> None:
    """Refuse, by name, ``needed_for`` on a backend that lacks ``capability`` (a key of
    :data:`CAPABILITIES`)."""
    proto = CAPABILITIES[capability]
    if not isinstance(backend, proto):
        raise MissingCapability(
            f"{needed_for} needs a robot backend with {capability} ({proto.__name__}); "
            f"{type(backend).__name__} has none"
        )

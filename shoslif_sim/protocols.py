"""The protocols the rest of the project relies on, declared (DESIGN.md, Interfaces).

* :class:`Agent`: what every agent is (``fit``, ``partial_fit``, ``reset_state``, ``act``,
  ``save``, ``load``); ``drive``, ``train`` and the contract checks need nothing more.  An
  agent that also has scikit-learn's ``get_params``/``set_params`` takes parameters (and a
  seed, as ``random_state``) from the command line.
* :class:`Introspective`: a driving agent that can say what it thinks, frame by frame: its
  state, whether the view is novel (it asks to stop), its last answer.  The closed-loop
  driver records it where an agent has it.
* :class:`CameraAware`: an agent that remembers the camera it learned from;
  :class:`Summarized`: one that reports figures of what it learned.
* :class:`StateSettable`: an agent with states whose confirmed state can be set from outside
  (``drive``'s oracle-state diagnosis drives it with the teacher's states).
* :class:`OdometryAware`: an agent that uses the robot's odometer; the closed-loop driver and
  teaching's learner rounds give it each frame's motion where the backend has an odometer.
* :class:`RouteAware`: an agent that counts where on the route it is from its own states and
  odometer (the route's context); teaching tells it the route's start.
* :class:`PlaceAware`: an agent that keeps where each of its samples was taught (teaching
  tells it; the model keeps it; a drive's trace says where the retrieved sample came from).
* :class:`OnlineLearner`: what on-line teaching (thesis chapter 3, section 4.5) needs of a
  learner: one frame learned or rejected at a time, told what kind of frame it is.

The checks are ``isinstance`` checks (the protocols are runtime-checkable), so an agent from
another package takes part as soon as it has the methods.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .data import SampleBatch
from .vocabulary import Command

# what a frame presented to an on-line learner is (section 4.5):
#   drive       a frame of the teacher's drive, in driving order
#   shot        an extra view of the drive's current position (a fan shot, section 2.6.1)
#   correction  a frame of the learner's own drive, with the teacher's labels
#   recovery    a drive frame presented once more with another previous state
FRAME_KINDS = ("drive", "shot", "correction", "recovery")


@runtime_checkable
class Agent(Protocol):
    """An agent maps one camera image to a Command (DESIGN.md, Agent)."""

    name: str

    def fit(self, samples: SampleBatch) -> Agent:
        """Learn ``samples`` from scratch; returns the agent."""
        ...

    def partial_fit(self, samples: SampleBatch) -> Agent:
        """Learn ``samples`` on top of what the agent knows (as far as its method can)."""
        ...

    def reset_state(self) -> None:
        """Forget the state of a drive (the start of a new drive)."""
        ...

    def act(self, image: np.ndarray) -> Command:
        """One frame in, one command out."""
        ...

    def save(self, path) -> None:
        """Write the fitted agent to a model file (atomically)."""
        ...

    @classmethod
    def load(cls, path) -> Agent:
        """The agent saved in a model file, checked."""
        ...


@dataclass(frozen=True)
class Introspection:
    """What a driving agent thinks about the frame it answered last.

    ``state``: its confirmed state (a code of the vocabulary), ``None`` for a stateless agent;
    ``novel``: the view was unlike anything it learned, and it asks to stop;
    ``correlation``: how alike the view and the nearest learned sample were (1: the same,
    about 0: unrelated), where the agent measures it;
    ``answer``: the rest of its answer (predicted state, distance, attention ...).
    """

    state: int | None = None
    novel: bool = False
    correlation: float | None = None
    answer: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class Introspective(Protocol):
    def introspect(self) -> Introspection:
        """What the agent thinks about the frame of its last ``act``."""
        ...


@runtime_checkable
class StateSettable(Protocol):
    def force_state(self, state: int) -> None:
        """Make ``state`` the confirmed state, as if the agent's own decision had made it."""
        ...


@runtime_checkable
class OdometryAware(Protocol):
    def observe_odometry(self, ds_m: float, dyaw_rad: float) -> None:
        """The robot's motion since the last frame by its odometer (distance, change of
        heading; positive = left), given before ``act`` on the frame."""
        ...


@runtime_checkable
class RouteAware(Protocol):
    def remember_route(
        self,
        start_run_m: float,
        turns_per_lap: int,
        start_state: int,
        turn_states: Sequence[Collection[int]] = (),
        turn_deg: Sequence[float] = (),
        turn_m: Sequence[float] = (),
    ) -> None:
        """The route's start: the metres it has run there since its last turn, its turns per
        lap and its state there, and for each turn of a lap the turn states the route takes
        in it, how far its heading turns there and for how long (teaching gives it from the
        route; the model keeps it; a drive starts counting from it)."""
        ...


@runtime_checkable
class Summarized(Protocol):
    def learning_stats(self) -> dict[str, Any]:
        """Figures of what the agent learned (a tree's nodes and levels, a network's size)."""
        ...


# where a learned sample was taught, one row per sample in learning order (PlaceAware):
#   round    the teaching round (0: the teacher's lap; 1, 2, ...: learner rounds)
#   kind     the frame's kind, an index into FRAME_KINDS
#   x_m, y_m, yaw_deg   the pose the view was taken from (a fan shot's own pose)
#   s_m      the route's arc length of the drive frame the sample was presented at
PLACE_COLUMNS = ("round", "kind", "x_m", "y_m", "yaw_deg", "s_m")


@runtime_checkable
class PlaceAware(Protocol):
    """An agent that keeps, with its model, where each learned sample was taught (one row of
    :data:`PLACE_COLUMNS` per sample): what a diagnosis needs to tell whether a retrieved
    sample comes from the place the robot is at or from a place that looks alike."""

    def remember_places(self, places: np.ndarray) -> None:
        """The places of the samples learned so far (``(n_learned, 6)``, in learning order)."""
        ...

    def sample_places(self, indices) -> np.ndarray | None:
        """The rows of learned samples ``indices`` (None: the places are not known)."""
        ...


@runtime_checkable
class CameraAware(Protocol):
    """An agent that remembers the camera of the images it learned: it sees only images like
    those, so its model file keeps the camera and a drive uses it unless told otherwise."""

    def remember_camera(self, camera: dict[str, Any] | None) -> None:
        """The camera settings (``EnvConfig.camera``) of the images the agent learns."""
        ...

    def learned_camera(self) -> dict[str, Any] | None:
        """Those settings (None: the default camera)."""
        ...


@runtime_checkable
class OnlineLearner(Protocol):
    """What teaching needs of a learner (``shoslif-sim teach``)."""

    tolerance_deg: float

    def learn_frame(
        self,
        image: np.ndarray,
        prev_state: int,
        state: int,
        heading_correction_deg: float,
        speed_mps: float,
        kind: str = "drive",
    ) -> int:
        """Present one frame with the teacher's labels (``kind`` one of FRAME_KINDS); returns
        how many samples were learned from it (0: rejected, the learner already knew).

        A learner of states may also take ``near_states`` (teaching's
        ``transition_margin_m``): the states the route has near the frame, any of which its
        answer may give without the frame counting as a mistake."""
        ...

    def end_drive(self) -> None:
        """The end of a teacher drive: nothing carries over to the next."""
        ...

    def correction_needed(
        self, command: Command, heading_correction_deg: float, speed_mps: float
    ) -> bool:
        """Whether ``command`` differs from the teacher's by more than the learner's
        tolerance (the teacher then takes the joystick, in "gap" teaching)."""
        ...

    def teacher_watching(self) -> AbstractContextManager:
        """A context in which the learner drives under supervision (no novelty stops)."""
        ...

    @property
    def n_learned(self) -> int:
        """Samples learned so far."""
        ...

    @property
    def n_seen(self) -> int:
        """Frames presented so far (learned or rejected)."""
        ...

    def learning_stats(self) -> dict[str, Any]:
        """Figures of what was learned (the tree's nodes and levels ...)."""
        ...

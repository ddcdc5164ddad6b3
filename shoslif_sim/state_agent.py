"""State-based SHOSLIF-N (thesis chapter 4): states, attention and the stochastic tree.

The observation-driven Markov model (4.3): from the current image I_t and the previous state
s_{t-1}, one tree (an SRPT) retrieves the nearest learned (I, s_{t-1}) and answers with that
sample's current state s_t and control signal, and the attention signal a_{t+1} = 1 exactly
when s_t = A (4.6).

Input vector (Fig. 4.5), ``2 x 30 x 40 + 6`` long:

* the image part: in state A (attention on) the left and right 30 x 40 attention windows of the
  raw image, side by side; otherwise the 30 x 40 global view followed by zeros; each window
  normalised (zero mean, unit variance); with ``global_taper`` t > 0 the global view's columns
  are then weighted by 1 - t (1 - hann), 1 in the middle and nearly 1 - t at the edges, and
  the view normalised again (the fish-eye's edges show the near walls, whose doors otherwise
  outweigh the small shift of the vanishing point that a heading error makes); after a turn
  state (L, LZ, R, RZ) the taper is ``turn_taper`` when it is set, since in a turn the edges
  show the corridor being turned into (``docs/experiments/any_floor.md``);
* the previous state as six binary fields times ``state_weight``: two samples with different
  previous states are ``state_weight * sqrt(2)`` apart on top of their image distance (with
  chapter 4's 40, twice the image distance of views some metres apart), so that retrieval
  keeps to samples of the same previous state.

Edge views (``input_filter="gradient"``; a departure from the thesis, off by default): each
view (the global view, or each attention window) is replaced by the magnitude of its
intensity gradient before it is normalised (:func:`~shoslif_sim.preprocess.gradient_magnitude`),
so that the nearest sample is the one whose walls' and doors' edges lie where the view's do,
whatever the lighting (``docs/experiments/any_floor.md``, "Edge views").  ``window_filter``
(``None``: ``input_filter``'s) filters the attention windows alone, so that the global view
can stay the intensities while the A state's windows are edge views (off by default:
measured closed loop, it lost laps; ``docs/experiments/any_floor.md``, "Edge views of the A
windows alone").  Log views (``"log"``: :func:`~shoslif_sim.preprocess.log_intensity`, so
that a camera's gain and gamma are an offset and a scale the normalisation takes out;
``"log-shading"``: :func:`~shoslif_sim.preprocess.log_shading_removed`, that log minus its
quadratic surface, so that a light's smooth shading over the view goes too) are the same
kind of departure, off by default: on either view they tied the defaults or lost laps
(``docs/experiments/any_floor.md``, "The log of the views").

Alignment (``align_fov_deg`` > 0; a departure from the thesis, off by default): the retrieved
sample says where on the route the robot is and what the teacher did there, but not how the
robot's heading differs from the sample's, and a command is a change of heading, so an error
the answer does not undo grows (``docs/experiments/any_floor.md``, "drift on a straight").  With
alignment each learned sample keeps its image's :func:`~shoslif_sim.preprocess.bearing_strip`,
and the answer's heading is the sample's minus the sideways shift of the current strip against
the sample's (:func:`~shoslif_sim.preprocess.column_shift`, at most ``ALIGN_MAX_DEG``), in
degrees of an equidistant fish-eye of ``align_fov_deg`` across: a view turned left by a few
degrees of the sample's pose is answered with as many degrees more to the right, as bearing-only
teach-and-repeat steers.  Learning uses the aligned answer too, so a view is kept only where
the aligned answer is wrong.

A sample's heading once (``heading_once=True``; a departure from the thesis, off by
default): a command is a change of heading over the next frame, and in S the robot can turn
by a small sample's heading frame after frame while its view, turning with it, stays nearest
to that one sample, until it faces the wall (``docs/experiments/any_floor.md``, "A sample's
heading once").  With the option, in S a retrieved sample's heading is the turn from the
heading at which that sample became the nearest: while the same sample stays the nearest, the
command is its heading less what the robot has turned since, by its odometer
(:meth:`observe_odometry`).  Without an odometer nothing is taken off (the thesis's command).

The lag without the margin (``lag_margin=False``; off by default): teaching's transition
margin forgives an answer of a neighbouring state near a zone's boundary, also in the lag's
presentations of a frame with the old state, where that answer is what keeps a driving
agent in the old state; without the margin there, the first metre of each zone is taught
from the state before it (:meth:`StateAgent._lag_near`).

The route's context (``turn_weight`` > 0, ``run_weight_per_m`` > 0; departures from the
thesis's image-only input, off by default): junctions that look alike through the windows (a
T whose branches both open, a Z and a plain turn to the same side) are told apart by where
on the route they lie, which a robot on a taught loop knows from its own states and odometer:

* ``turn_weight``: how many turn states (L, LZ, R, RZ) have begun since the start, modulo
  the route's turns per lap n, as two fields (cosine and sine of ``2 pi i / n``), scaled so
  that the input vectors of consecutive indices are ``turn_weight`` apart (with
  ``state_weight * sqrt 2``, as far as two previous states): retrieval prefers the samples
  of the same stretch of the route;
* ``run_weight_per_m``: in S and A, the metres the odometer has run since the last turn
  state, times the weight; 0 after a turn state: where along the stretch the robot is.

A driving agent counts both from its own confirmed states and its odometer
(:meth:`observe_odometry`); teaching's frames count them from the teacher's states; a drive
starts from the route's start (its turns per lap, the metres it has run there since its last
turn and its state there), which teaching gives (:meth:`remember_route`) and the model keeps
(``docs/experiments/any_floor.md``, "The route's context").  A drive must start where
teaching did, as a taught route is repeated, and needs the odometer (:class:`RouteCount`).

The route's order of turns (``turn_order=True``; a departure from the thesis's image-only
navigator, off by default): a taught loop is a sequence of turns, and a robot that repeats it
knows which one comes next.  Teaching gives, for each turn of a lap, the turn states (L, LZ,
R, RZ) the teacher's route takes there (:meth:`remember_route`; the model keeps them).  An
answer whose state is a turn state the route's next turn does not take (by the count of
:class:`RouteCount`, from the robot's own confirmed states and odometer; the teacher's
while teaching) is passed over for the nearest retrieved sample whose state it takes:
retrieval is among every sample of the previous state, as the thesis's, so each kind of
turn's samples stay pooled over the route's alike turns, and the route only vetoes a turn
of the wrong side or kind (``docs/experiments/any_floor.md``, "The route's order of turns").
The same veto judges the teacher's frames while teaching, so a frame whose only error is
one the veto mends is not kept.  With ``turn_end`` as well, a corner's turn state is vetoed
once the odometer has both turned and run as far as the route's turn does there, so that a
turn state cannot outlast its turn.  Both measured on the any-floor yardstick, not the
defaults.

The straight held (``straight_hold_deg`` h > 0; a departure from the thesis's image-only
command, off by default): S is a straight corridor (on every world the centre line's heading
is constant over each S run), so a robot that has been in S for a while knows the
corridor's direction from its own odometer: the mean of its heading over the run, from
``HOLD_SETTLE_M`` after the run began (the turn before it is over) to the last
``HOLD_WINDOW_M``.  Once that covers a metre, an S answer in S (the confirmed state and the
retrieved one) is limited so that the heading it asks for stays within h of that direction.
Not while the teacher watches (teaching's rounds): the teacher takes over there, and a
learner round is to show the poses the learner's own answers reach.  The answers on a
straight come mostly from samples taught on other straights, whose heading follows the
robot's well on a lap that completes, but a view turned further than the fans' +-10
degrees finds none of its pose and the answers stop correcting it
(``docs/experiments/any_floor.md``, "Where the retrieved samples were taught").  Without an
odometer nothing is held.

Close calls kept (``state_margin`` m > 0; a departure from the thesis's learn-or-reject rule,
off by default): a teaching frame whose answer is right is learned too when the nearest
retrieved candidate of another state lies within ``1 + m`` times the distance of the nearest
of a right one, so that a place answered right by a hair is not left to the lighting
(:meth:`StateAgent._close_call`; ``docs/experiments/any_floor.md``, "Close calls kept").

Driving (section 4.5): the state is smoothed by voting over the last five predictions (a
transition needs more than two votes); the speed is the nominal 0.40 m/s, slower when the
correction exceeds 10 degrees or the state is not S; and when the input is farther from every
learned sample (its image part correlates less than ``novelty_correlation`` with the nearest
sample's) the robot stops and says so (``introspect().novel``).  The default 0.05 lies
between unrelated images (a correlation of about 0, e.g. noise) and the views of a taught
route under lighting changes and passers-by (see ``docs/experiments/chapter4.md``).
"""

from __future__ import annotations

import contextlib
from collections import deque
from collections.abc import Collection, Sequence
from functools import lru_cache

import numpy as np

from .agent import OnlineTreeAgent
from .base import not_fitted
from .data import SampleBatch
from .io import state_array
from .preprocess import (
    FILTERS,
    GLOBAL_SHAPE,
    attention_windows,
    bearing_strip,
    column_shift,
    global_view,
    normalise,
    view_filter,
)
from .protocols import Introspection
from .srpt import SRPTRegressor
from .vocabulary import (
    N_STATES,
    NOMINAL_SPEED_MPS,
    SLOW_CORRECTION_DEG,
    SLOW_SPEED_MPS,
    TURN_STATES,
    A,
    Command,
    S,
    speed_for,
)

MIN_TURN_M = 1.0  # a turn state shorter than this is not counted (RouteCount)
ALIGN_MAX_DEG = 18.0  # the largest heading difference alignment looks for
HOLD_SETTLE_M = 1.0  # straight_hold_deg: the first metre of an S run is the turn's end
HOLD_WINDOW_M = 4.0  # straight_hold_deg: the corridor's direction from the last 4 m in S
HOLD_MIN_M = 1.0  # straight_hold_deg: held once the direction is measured over 1 m


class RouteCount:
    """Where on the route a drive is, by its states and odometer (the route's context): the
    turn states begun since the start (``turns``) and the metres run since the last one
    (``run_m``).  ``advance`` is given the state of each frame after it (the teacher's while
    teaching, the confirmed one while driving), ``move`` the odometer's distance.

    A corridor junction's turn is metres long, so two rules keep the vote's gaps and flickers
    from moving the rest of the drive into the wrong stretch
    (``docs/experiments/any_floor.md``, "The route's context"):

    * a turn state that begins within ``MIN_TURN_M`` of the last one's end is that turn
      resumed (a gap of S or A inside a turn), not a new one;
    * a turn state that ends within ``MIN_TURN_M`` of its beginning was a flicker, not a
      turn: it is not counted, and the run goes on from the turn before it.

    ``start_state``: the route's state at its start; a turn state there is the lap's last
    turn going on (not counted again), as it is for the teacher and for a driving agent,
    whose vote starts in S.  Without an odometer no turn lasts ``MIN_TURN_M``, and none is
    counted.  ``turned_deg``: how far the odometer has turned since the last frame in S
    (through an approach and a turn), for ``turn_end``."""

    def __init__(self, start_run_m: float = 0.0, start_state: int = S):
        self.state = int(start_state)
        self.odo_m, self.turns = float(start_run_m), 0
        # the odometer at the last turn state's frame (the start counts as one)
        self.mark_m = self.odo_m if self.state in TURN_STATES else 0.0
        self._begun: tuple[float, float] | None = None  # (mark, odometer) at a turn's start
        self.turned_deg = 0.0  # the odometer's turn since the last frame in S (left positive)

    def move(self, ds_m: float, dyaw_deg: float = 0.0) -> None:
        self.odo_m += abs(ds_m) if np.isfinite(ds_m) else 0.0  # not finite: no motion
        self.turned_deg += float(dyaw_deg) if np.isfinite(dyaw_deg) else 0.0

    def context(self) -> tuple[float, int]:
        """(metres run since the last turn state, turn states begun) now."""
        return self.odo_m - self.mark_m, self.turns

    def in_turn_m(self) -> float:
        """The metres run since the turn the count is in began (0 before any)."""
        return self.odo_m - self._begun[1] if self._begun is not None else 0.0

    def advance(self, state: int) -> None:
        state = int(state)
        if state == S:
            self.turned_deg = 0.0
        if state in TURN_STATES:
            begins = self.state not in TURN_STATES
            if begins and self.odo_m - self.mark_m >= MIN_TURN_M:  # else the last resumed
                self.turns += 1
                self._begun = (self.mark_m, self.odo_m)
            self.mark_m = self.odo_m
        elif self.state in TURN_STATES and self._begun is not None:  # a turn state ends
            mark_m, start_m = self._begun
            if self.odo_m - start_m < MIN_TURN_M:  # a flicker: as if it had not been
                self.turns -= 1
                self.mark_m = mark_m
                self._begun = None
        self.state = state


@lru_cache(maxsize=8)
def _taper_weights(t: float) -> np.ndarray:
    """``1 - t * (1 - hann)`` over the global view's columns: 1 in the middle, falling to
    nearly ``1 - t`` at the left and right edges.  The fish-eye magnifies the near walls at the
    edges, where a dark door passing by outweighs the small shift of the vanishing point that
    a heading error makes in the middle.  Computed once per t (the input of every frame)."""
    hann = np.hanning(GLOBAL_SHAPE[1] + 2)[1:-1]
    w = (1.0 - t * (1.0 - hann)).astype(np.float32)
    w.flags.writeable = False
    return w


@contextlib.contextmanager
def _teacher_watching(agent):
    """No novelty stops and no straight held while the teacher watches: the teacher takes
    over instead, and a learner round is there to show the poses the learner's own answers
    reach (a hold would hide the drifts it is to teach)."""
    _number(agent, "straight_hold_deg", 90.0)  # checked before it is set aside
    old = agent.novelty_stop, agent.straight_hold_deg
    agent.novelty_stop, agent.straight_hold_deg = False, 0.0
    try:
        yield agent
    finally:
        agent.novelty_stop, agent.straight_hold_deg = old


def _flag(agent, name: str) -> bool:
    """The agent's on/off parameter ``name``, checked: true or false, nothing else."""
    v = getattr(agent, name)
    if not isinstance(v, (bool, np.bool_)):
        raise ValueError(f"{name} must be true or false; got {v!r}")
    return bool(v)


def _number(agent, name: str, upper: float | None = None) -> float:
    """The agent's numeric parameter ``name``, checked: a finite number >= 0 (and <= ``upper``
    when given), not a bool; 0 is off."""
    v = getattr(agent, name)
    ok = not isinstance(v, bool) and isinstance(v, (int, float, np.integer, np.floating))
    if not ok or not np.isfinite(v) or v < 0 or (upper is not None and v > upper):
        span = ">= 0" if upper is None else f"in [0, {upper:g}]"
        raise ValueError(f"{name} must be a number {span} (0: off); got {v!r}")
    return float(v)


def vote(history, confirmed: int, min_votes: int = 3) -> int:
    """The confirmed state after a new prediction: the most voted of the recent predictions
    replaces it only with at least ``min_votes`` votes (the thesis: "more than two")."""
    counts = np.bincount(np.asarray(history, dtype=np.int64), minlength=N_STATES)
    best = int(np.argmax(counts))
    if best != confirmed and counts[best] >= min_votes:
        return best
    return confirmed


class StateAgent(OnlineTreeAgent):
    """``shoslif-state``: state-based SHOSLIF-N, the navigator of chapter 4.

    The defaults are chapter 4's navigator (``experiments/configs/chapter4.yaml``: leaf size
    32, k = 8 paths, 8 degrees' tolerance, state weight 40, the global view tapered) with the
    turns untapered (``turn_taper=0``), the best the any-floor yardstick has measured
    (``docs/experiments/any_floor.md``)."""

    name = "shoslif-state"
    summary = "state-based SHOSLIF-N: states, attention windows, the stochastic tree (ch. 4)"
    capabilities = frozenset({"datasets", "teaching", "states"})
    check_params = {"leaf_size": 4}
    view = "global"  # the view of ``features`` (the input vector has its own, Fig. 4.5)

    def __init__(
        self,
        state_weight: float = 40.0,
        tolerance_deg: float = 8.0,
        leaf_size: int = 32,
        update: str = "oja",
        k: int = 8,
        vote_window: int = 5,
        vote_min: int = 3,
        nominal_speed_mps: float = NOMINAL_SPEED_MPS,
        slow_speed_mps: float = SLOW_SPEED_MPS,
        slow_correction_deg: float = SLOW_CORRECTION_DEG,
        novelty_correlation: float = 0.05,
        novelty_stop: bool = True,
        transition_lag: int = 30,
        normalize: str = "zscore",
        straight_tolerance_deg: float | None = None,
        discard_by: str = "nearest",
        global_taper: float = 1.0,
        turn_taper: float | None = 0.0,
        align_fov_deg: float = 0.0,
        input_filter: str = "none",
        window_filter: str | None = None,
        heading_once: bool = False,
        lag_margin: bool = True,
        turn_weight: float = 0.0,
        run_weight_per_m: float = 0.0,
        turn_order: bool = False,
        turn_end: bool = False,
        state_margin: float = 0.0,
        straight_hold_deg: float = 0.0,
        random_state: int = 0,
    ):
        self.state_weight = state_weight
        self.tolerance_deg = tolerance_deg
        self.straight_tolerance_deg = straight_tolerance_deg
        self.discard_by = discard_by
        self.leaf_size = leaf_size
        self.update = update
        self.k = k
        self.vote_window = vote_window
        self.vote_min = vote_min
        self.nominal_speed_mps = nominal_speed_mps
        self.slow_speed_mps = slow_speed_mps
        self.slow_correction_deg = slow_correction_deg
        self.novelty_correlation = novelty_correlation
        self.novelty_stop = novelty_stop
        self.transition_lag = transition_lag
        self.normalize = normalize
        self.global_taper = global_taper
        self.turn_taper = turn_taper
        self.align_fov_deg = align_fov_deg
        self.input_filter = input_filter
        self.window_filter = window_filter
        self.heading_once = heading_once
        self.lag_margin = lag_margin
        self.turn_weight = turn_weight
        self.run_weight_per_m = run_weight_per_m
        self.turn_order = turn_order
        self.turn_end = turn_end
        self.state_margin = state_margin
        self.straight_hold_deg = straight_hold_deg
        self.random_state = random_state

    # ------------------------------------------------------------------ the input vector
    def input_vector(
        self, image: np.ndarray, prev_state: int, context: tuple[float, int] = (0.0, 0)
    ) -> np.ndarray:
        """Fig. 4.5: the view chosen by the attention signal, then the previous-state fields;
        with the route's context on, then its fields for ``context`` (metres run since the
        last turn state, turn states begun; :class:`RouteCount`)."""
        img = self.check_image(image)
        f, wf = self._filters()
        if int(prev_state) == A:  # a = 1: the two attention windows
            left, right = attention_windows(img)
            part = np.concatenate(
                [
                    normalise(view_filter(left, wf).reshape(1, -1), self.normalize)[0],
                    normalise(view_filter(right, wf).reshape(1, -1), self.normalize)[0],
                ]
            )
        else:  # the global view, then zeros
            g = normalise(view_filter(global_view(img), f).reshape(1, -1), self.normalize)[0]
            t = self._taper_for(int(prev_state))
            if t:
                g = normalise((g.reshape(GLOBAL_SHAPE) * _taper_weights(t)).reshape(1, -1),
                              self.normalize)[0]  # fmt: skip
            part = np.concatenate([g, np.zeros_like(g)])
        fields = np.zeros(N_STATES)
        fields[int(prev_state)] = float(self.state_weight)
        return np.concatenate(
            [part.astype(np.float64), fields, self._context_fields(prev_state, context)]
        )

    def _filters(self) -> tuple[str, str]:
        """The global view's filter and the windows' (``input_filter``, ``window_filter``),
        both checked, whichever view this input uses."""
        f = self.input_filter
        wf = f if self.window_filter is None else self.window_filter
        for name, v in (("input_filter", f), ("window_filter", wf)):
            if not isinstance(v, str) or v not in FILTERS:
                raise ValueError(f"{name} {v!r}; expected one of {FILTERS}")
        return f, wf

    # ------------------------------------------------------------------ the route's context
    def _context_on(self) -> tuple[float, float]:
        """``turn_weight`` and ``run_weight_per_m``, checked (numbers >= 0; 0: off)."""
        return _number(self, "turn_weight"), _number(self, "run_weight_per_m")

    def _context_fields(self, prev_state: int, context: tuple[float, int]) -> np.ndarray:
        """The route's context fields: the turn index's two (cosine, sine), the run's one."""
        turn_w, w = self._context_on()
        run_m, turns = context
        out = []
        if turn_w:
            if not hasattr(self, "route_"):
                raise ValueError(
                    "turn_weight needs the route's turns per lap, which teaching gives "
                    "(remember_route); a model learned from a dataset has none"
                )
            n = self.route_[1]
            if n <= 1:  # one stretch (or none): every index is the same place
                out += [0.0, 0.0]
            else:  # consecutive indices turn_weight apart
                scale = turn_w / (2 * np.sin(np.pi / n))
                a = 2 * np.pi * (int(turns) % n) / n
                out += [scale * np.cos(a), scale * np.sin(a)]
        if w:
            out.append(w * float(run_m) if int(prev_state) not in TURN_STATES else 0.0)
        return np.asarray(out, np.float64)

    def _n_fields(self) -> int:
        """The fields after the image part: the six states', then the context's."""
        turn_w, w = self._context_on()
        return N_STATES + 2 * (turn_w > 0) + (w > 0)

    def remember_route(
        self,
        start_run_m: float,
        turns_per_lap: int,
        start_state: int = S,
        turn_states: Sequence[Collection[int]] = (),
        turn_deg: Sequence[float] = (),
        turn_m: Sequence[float] = (),
    ) -> None:
        """The route's start, for its context (``protocols.RouteAware``): the metres the route
        has run there since its last turn state (a loop's start lies on a straight after its
        last corner), its turn states per lap as :class:`RouteCount` counts them (a loop's
        index repeats with each lap), and its state there.  ``turn_states``: for each of the
        lap's turns in order, the turn states the route takes in it (``turn_order``; none: not
        given; an open route's last, which never comes, takes none); ``turn_deg``: how far
        the route's heading turns over each, and ``turn_m`` how long its turn states last
        there (``turn_end``).  Teaching gives it; the model keeps it; each drive starts from
        it.  Everything is checked before anything is kept."""
        r, n, st = float(start_run_m), int(turns_per_lap), int(start_state)
        if (
            not np.isfinite(r) or r < 0 or n != turns_per_lap or n < 0
            or st != start_state or not 0 <= st < N_STATES
        ):  # fmt: skip
            raise ValueError(
                f"a route's start is a run >= 0 m, a count >= 0 of turns and a state "
                f"0-{N_STATES - 1}; got {start_run_m!r}, {turns_per_lap!r}, {start_state!r}"
            )
        turns = tuple(frozenset(int(q) for q in t) for t in turn_states)
        if turns and (len(turns) != n or any(not t <= TURN_STATES for t in turns)):
            raise ValueError(
                f"a route's turn states are, for each of its {n} turns per lap, some of the "
                f"turn states {sorted(TURN_STATES)}; got {list(map(sorted, turns))}"
            )
        degs = tuple(float(d) for d in turn_deg)
        if degs and (len(degs) != n or not all(np.isfinite(d) and abs(d) <= 180 for d in degs)):
            raise ValueError(
                f"a route's turns are, for each of its {n} turns per lap, a heading change of "
                f"-180 to 180 degrees; got {list(turn_deg)}"
            )
        lens = tuple(float(d) for d in turn_m)
        if lens and (len(lens) != n or not all(np.isfinite(d) and d >= 0 for d in lens)):
            raise ValueError(
                f"a route's turns last, for each of its {n} turns per lap, a length >= 0 m; "
                f"got {list(turn_m)}"
            )
        self.route_ = (r, n, st)
        self.route_turns_ = turns
        self.route_turn_deg_ = degs
        self.route_turn_m_ = lens
        self._count = RouteCount(r, st)

    def _allowed(self, prev_state: int, context: tuple[float, int]) -> frozenset[int] | None:
        """The states an answer may have with ``turn_order`` on (else None): S, A, the
        previous state, and the turn states of the route's next turn by the count of
        ``context``; in a turn state, or within ``MIN_TURN_M`` of its end (a turn resumed,
        as :class:`RouteCount` counts it), also those of the turn the count is in.

        With ``turn_end``, in a turn state of a turn that changes the heading by 45 degrees
        or more (a corner, not a Z's jog), once the odometer has both turned as far as the
        route does there since the last frame in S (``RouteCount.turned_deg``) and run as
        far as the route's turn states last there since the turn began, neither that turn's
        states nor the previous state: the turn is done, and the answer is S, A or the next
        turn's."""
        end = _flag(self, "turn_end")
        if not _flag(self, "turn_order"):
            if end:
                raise ValueError("turn_end needs turn_order (the route's turns) on")
            return None
        turns = getattr(self, "route_turns_", ())
        if not turns:
            raise ValueError(
                "turn_order needs the route's turns, which teaching gives (remember_route); "
                "a model learned from a dataset has none: teach this agent (shoslif-sim teach)"
            )
        run_m, i = context
        n, prev = len(turns), int(prev_state)
        out = {S, A, prev} | turns[int(i) % n]
        current = turns[(int(i) - 1) % n]
        if prev in TURN_STATES or run_m < MIN_TURN_M:
            out |= current
        if end and prev in TURN_STATES:
            degs = getattr(self, "route_turn_deg_", ())
            lens = getattr(self, "route_turn_m_", ())
            if len(degs) != n or len(lens) != n:
                raise ValueError(
                    "turn_end needs how far the route turns at each turn and how long, which "
                    "teaching gives (remember_route)"
                )
            j, count = (int(i) - 1) % n, self._counter()
            d = degs[j]
            if (
                abs(d) >= 45.0 and np.sign(d) * count.turned_deg >= abs(d)
                and count.in_turn_m() >= lens[j]
            ):  # fmt: skip
                out -= current | {prev}
        return frozenset(out)

    def _counter(self) -> RouteCount:
        """The drive's :class:`RouteCount` (a new one at the route's start)."""
        if not hasattr(self, "_count"):
            r, _, st = getattr(self, "route_", (0.0, 0, S))
            self._count = RouteCount(r, st)
        return self._count

    def _taper_for(self, prev_state: int) -> float:
        """The taper of the global view after ``prev_state`` (see ``_taper_weights``):
        ``turn_taper`` in a turn state (L, LZ, R, RZ) when it is set, else
        ``global_taper``; checked."""
        for name in ("global_taper", "turn_taper"):
            v = getattr(self, name)
            if v is not None and not 0.0 <= float(v) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1]; got {v!r}")
        if prev_state in TURN_STATES and self.turn_taper is not None:
            return float(self.turn_taper)
        return float(self.global_taper)

    def _tree(self) -> SRPTRegressor:
        # outputs: [state, heading]; learn-or-reject is decided by learn() (same state and a
        # heading within tolerance), so the tree learns what it is given; the answer is the
        # nearest retrieved sample's (its state and its heading)
        return SRPTRegressor(
            leaf_size=self.leaf_size,
            update=self.update,
            k=1,
            interpolation="nearest",
            random_state=self.random_state,
        )

    # ------------------------------------------------------------------ learning
    def tolerance_for(self, state: int) -> float:
        """The heading tolerance of a sample whose current state is ``state``:
        ``straight_tolerance_deg`` in S when it is set, else ``tolerance_deg`` (the thesis's
        one tolerance).  A wider one in S keeps fewer of the straights' views, where the
        commands are small (Fig. 4.9(d)), and leaves the turns as dense as before."""
        if int(state) == S and self.straight_tolerance_deg is not None:
            return float(self.straight_tolerance_deg)
        return float(self.tolerance_deg)

    def _answer(
        self,
        x: np.ndarray,
        k: int | None = None,
        strip: np.ndarray | None = None,
        allowed: frozenset[int] | None = None,
    ) -> tuple[np.ndarray, np.ndarray, int, float]:
        """The tree's answer to ``x``: the nearest found over ``k`` competitive paths (default
        the agent's ``k``, as driving uses it; indices and distances, nearest first), its state
        and heading; with alignment on, the heading aligned by the image's ``strip``.

        ``allowed`` (``turn_order``): the states the answer may have; the nearest found of
        those answers, the others found are put after it; when none found has one, the
        nearest of every learned sample with an allowed state (an exact search)."""
        idx, dist = self.tree_.retrieve(x, k=self.k if k is None else k)
        if allowed is not None:
            y = self.tree_.y_
            ok = np.isin(y[idx, 0].astype(np.int64), sorted(allowed))
            if not ok.any():  # none found: the nearest allowed sample of all
                n = self.tree_.n_
                cand = np.flatnonzero(np.isin(y[:n, 0].astype(np.int64), sorted(allowed)))
                if len(cand):
                    d = np.sqrt(((self.tree_.X_[cand] - x) ** 2).sum(1))
                    j = int(np.argmin(d))
                    idx, dist, ok = np.r_[cand[j], idx], np.r_[d[j], dist], np.r_[True, ok]
            if not ok[0] and ok.any():
                order = np.r_[np.flatnonzero(ok), np.flatnonzero(~ok)]
                idx, dist = idx[order], dist[order]
        state = self.tree_.y_[idx[0], 0]
        heading = float(self.tree_.output(idx, dist)[1])  # the nearest's: the tree's
        if strip is not None:  # only with alignment on (``_strip``)
            heading -= self._shift_deg(strip, int(idx[0]))
        return idx, dist, int(state), heading  # interpolation is "nearest"

    def _aligning(self) -> bool:
        """Alignment is on (``align_fov_deg`` > 0); the value checked."""
        v = self.align_fov_deg
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= 360:
            raise ValueError(f"align_fov_deg must be in [0, 360] (0: off); got {v!r}")
        return float(v) > 0

    def _strip(self, image) -> np.ndarray | None:
        """The image's bearing strip when alignment is on, else None."""
        if not self._aligning():
            return None
        if hasattr(self, "tree_") and len(getattr(self, "strips_", ())) != self.tree_.n_:
            raise ValueError(
                f"align_fov_deg={self.align_fov_deg}: this model's {self.tree_.n_} samples were "
                "learned without alignment (no image strips); learn it again with alignment on"
            )
        return bearing_strip(self.check_image(image))[0]

    def _shift_deg(self, strip: np.ndarray, idx: int) -> float:
        """How many degrees to the left of learned sample ``idx``'s pose the view of ``strip``
        looks: its sideways shift against the sample's strip, in the fish-eye's degrees."""
        deg_per_col = float(self.align_fov_deg) / strip.shape[1]
        max_cols = int(round(ALIGN_MAX_DEG / deg_per_col))
        return deg_per_col * column_shift(strip, self.strips_[idx], max_cols)

    def answer(self, images, prev_states, return_index: bool = False):
        """The observation-driven model (4.3) as a mapping: for each (I_t, s_{t-1}), the
        current state s_t and the heading the tree retrieves, as driving retrieves them (over
        ``k`` competitive paths) but without the vote, the novelty stop or ``heading_once``'s
        odometer; the state prediction of section 4.6.3 (Table 4.1).  With ``return_index``,
        also the index of each retrieved sample (in learning order).  With the route's
        context on, every image is taken as seen at the route's start (no turn, no run);
        ``turn_order`` vetoes nothing here, since the images are not in the route's order."""
        if not hasattr(self, "tree_"):
            raise not_fitted(f"{self.name} agent has learned nothing yet")
        prev = np.asarray(prev_states).reshape(-1)
        if len(prev) != len(images):
            raise ValueError(f"{len(images)} images but {len(prev)} previous states")
        states = np.empty(len(prev), np.int64)
        headings = np.empty(len(prev), np.float64)
        index = np.empty(len(prev), np.int64)
        for i, (img, ps) in enumerate(zip(images, prev)):
            x = self.input_vector(img, int(ps))
            idx, _, states[i], headings[i] = self._answer(x, strip=self._strip(img))
            index[i] = idx[0]
        return (states, headings, index) if return_index else (states, headings)

    def learn(
        self,
        image,
        prev_state: int,
        state: int,
        heading_correction_deg: float,
        near_states: Collection[int] = (),
        context: tuple[float, int] = (0.0, 0),
    ) -> bool:
        """Section 4.5: discard the sample when the retrieved one has the same current state
        and a heading within tolerance (``tolerance_for(state)``); otherwise learn it.

        ``near_states``: states that also count as the same (the states the route has within
        teaching's ``transition_margin_m`` of the frame).  A zone's boundary is where the
        teacher draws it; a few frames either side of it, an answer of the neighbouring state
        is what the vote's delay absorbs when driving, not a mistake to learn.

        ``discard_by``: how "the retrieved one" is found.  ``"nearest"``: one path down the
        tree (a near-tie explores both sides).  ``"output"``: as driving finds it, over ``k``
        competitive paths, so that a sample is kept exactly where the driving agent would
        retrieve a wrong one.

        ``context``: the route's context of the frame (:meth:`input_vector`), and with
        ``turn_order`` the count that says which states the answer may have."""
        if self.discard_by not in ("nearest", "output"):
            raise ValueError(f"discard_by must be 'nearest' or 'output'; got {self.discard_by!r}")
        _flag(self, "lag_margin")  # checked before anything is learned
        self._margin()
        _number(self, "straight_hold_deg", 90.0)
        allowed = self._allowed(prev_state, context)
        x = self.input_vector(image, prev_state, context)
        strip = self._strip(image)
        c = np.array([float(state), float(heading_correction_deg)])
        if not hasattr(self, "tree_"):
            self._start_tree(self._tree(), image, len(x))
            self.transitions_ = np.zeros((N_STATES, N_STATES), np.int64)
            self.strips_ = []
        t = self.tree_
        if t.n_ > 0:
            k = None if self.discard_by == "output" else 1
            _, _, r_state, r_head = self._answer(x, k, strip, allowed)
            same = int(r_state) == int(state) or int(r_state) in near_states
            if (
                same and abs(r_head - heading_correction_deg) <= self.tolerance_for(state)
                and not self._close_call(x, state, near_states, allowed)
            ):  # fmt: skip
                t.skip_one()  # seen, and discarded
                return False
        self._learn_sample(x, c, strip, int(prev_state), int(state))
        return True

    def _margin(self) -> float:
        """``state_margin``, checked (a number in [0, 1]; 0: off)."""
        return _number(self, "state_margin", 1.0)

    def _close_call(
        self,
        x: np.ndarray,
        state: int,
        near_states: Collection[int],
        allowed: frozenset[int] | None,
    ) -> bool:
        """With ``state_margin`` m > 0: whether a frame whose answer is right is a close call,
        kept although the thesis's rule (section 4.5) would discard it.  Among the ``k``
        samples the driving agent retrieves for ``x`` (those ``allowed`` with ``turn_order``),
        it is one where the nearest of another state (neither ``state`` nor one of
        ``near_states``) lies within ``1 + m`` times the distance of the nearest of a right
        one: a view where the answer's state holds by a hair, which another lighting or a
        pose a little off the teacher's turns into the wrong one.  Keeping the teacher's
        frame there moves the boundary between the states away from the route, as a
        condensed nearest-neighbour set with a margin does
        (``docs/experiments/any_floor.md``, "Close calls kept").  A departure from the
        thesis; off by default."""
        m = self._margin()
        if not m:
            return False
        idx, dist = self.tree_.retrieve(x, k=self.k)
        st = self.tree_.y_[idx, 0].astype(np.int64)
        if allowed is not None:
            keep = np.isin(st, sorted(allowed))
            dist, st = dist[keep], st[keep]
        right = np.isin(st, sorted({int(state)} | {int(q) for q in near_states}))
        if not right.any() or right.all():
            return False  # the answer is not among them, or no other state is
        return bool(dist[~right].min() <= (1.0 + m) * dist[right].min())

    def _learn_sample(self, x, c, strip, prev_state: int, state: int) -> None:
        """Add one sample to the tree (and its strip, with alignment on)."""
        self.tree_.learn_one(x, c, force=True)  # counts it as seen
        self.transitions_[prev_state, state] += 1
        if strip is not None:
            self.strips_.append(np.asarray(strip, np.float32))

    def learn_drive_frame(
        self,
        image,
        prev_state: int,
        state: int,
        heading_correction_deg: float,
        near_states: Collection[int] = (),
    ) -> int:
        """Learn a frame of a teacher drive, in driving order; returns how many were learned.

        Besides (I_t, s_{t-1}, s_t, c_t), for ``transition_lag`` frames after each of the
        teacher's state transitions the frame is also presented with the state before the
        transition as the previous state: a driving agent confirms a transition only after
        the voting's delay, so it must know where to go when it still is in the old state.
        With ``lag_margin=False`` the old state is not among ``near_states`` in these
        presentations (:meth:`_lag_near`).

        The route's context is counted from the teacher's states (:class:`RouteCount`); in
        the lag's presentations it is the context a driving agent still in the old state
        has counted.  The frame's shots and recovery frames have the frame's.
        """
        count = self._counter()
        ctx = self._frame_ctx = count.context()
        n = int(self.learn(image, prev_state, state, heading_correction_deg, near_states, ctx))
        trace = getattr(self, "_trace", None)
        if int(prev_state) != int(state):
            trace = self._trace = [int(prev_state), int(state), 0, (count.mark_m, count.turns)]
        if trace is not None:
            old, new, age, _ = trace
            if int(state) == new and age < int(self.transition_lag):
                if age > 0:
                    near = self._lag_near(near_states, old)
                    lag = self._lag_context()
                    n += int(self.learn(image, old, state, heading_correction_deg, near, lag))
                trace[2] += 1
            else:
                self._trace = None
        count.advance(state)
        return n

    def _lag_context(self) -> tuple[float, int]:
        """The route's context of a lag presentation: counted as if the transition of
        ``_trace`` had not happened yet (the mark and turn count from before it)."""
        mark_m, turns = self._trace[3]
        return self._counter().odo_m - mark_m, turns

    def learn_shot(
        self,
        image,
        prev_state: int,
        state: int,
        heading_correction_deg: float,
        near_states: Collection[int] = (),
    ) -> int:
        """Learn an extra view of the drive's current position (a fan shot): like the drive's
        own frame, it is also presented with the old state while a transition is recent."""
        ctx = self._shot_context()
        n = int(self.learn(image, prev_state, state, heading_correction_deg, near_states, ctx))
        trace = getattr(self, "_trace", None)
        # the drive frame of this position has already advanced the trace's age
        if (
            trace is not None
            and int(state) == trace[1]
            and 1 <= trace[2] <= int(self.transition_lag)
            and int(prev_state) != trace[0]
        ):
            near = self._lag_near(near_states, trace[0])
            lag = self._lag_context()
            n += int(self.learn(image, trace[0], state, heading_correction_deg, near, lag))
        return n

    def _shot_context(self) -> tuple[float, int]:
        """The route's context of the drive frame a shot or recovery frame is taken at."""
        return getattr(self, "_frame_ctx", None) or self._counter().context()

    def _lag_near(self, near_states: Collection[int], old: int) -> Collection[int]:
        """The near states of a lag presentation (the frame again with the transition's old
        state ``old`` as the previous state): ``near_states`` less ``old`` with
        ``lag_margin=False``, so that an answer that keeps the old state is learned there.

        The lag teaches where to go while the vote still holds the old state; the margin
        forgives that answer within ``transition_margin_m`` of the boundary, which at the
        slow speed is most of the lag (30 frames at 6 Hz and 0.25 m/s: 1.25 m), and leaves
        the first metre of each zone untaught from the state before it
        (``docs/experiments/any_floor.md``, "The lag without the margin").  The margin is
        itself a departure from the thesis; without it in the lag, those presentations are
        judged as the thesis judged every frame.  Off by default."""
        if _flag(self, "lag_margin"):
            return near_states
        return frozenset(near_states) - {int(old)}

    def learn_frame(
        self,
        image,
        prev_state,
        state,
        heading_correction_deg,
        speed_mps=0.0,
        kind="drive",
        near_states: Collection[int] = (),
        context: tuple[float, int] | None = None,
    ) -> int:
        """One frame of teaching (the OnlineLearner protocol): a drive frame as
        :meth:`learn_drive_frame`, a fan shot as :meth:`learn_shot`, a frame of the learner's
        own drive or a recovery frame as :meth:`learn` (``near_states``: see there).  The
        speed is not learned: the navigator's speed follows from its state and heading
        (section 4.5).

        ``context`` (the route's context): a frame of the learner's own drive goes in with the
        context the learner counted from its own states, as its previous state is its own (by
        default that of its last ``act``); a recovery frame with its drive frame's."""
        kind = self._kind(kind)
        args = (image, prev_state, state, heading_correction_deg, frozenset(near_states))
        if kind == "drive":
            return self.learn_drive_frame(*args)
        if kind == "shot":
            return self.learn_shot(*args)
        if context is None:
            last = getattr(self, "_last", None) or {}
            own = last.get("context") if kind == "correction" else None
            context = own or self._shot_context()
        return int(self.learn(*args, context=tuple(context)))

    def correction_needed(self, command, heading_correction_deg, speed_mps) -> bool:
        """The heading differs from the teacher's by more than ``tolerance_deg``."""
        gap = abs(command.heading_correction_deg - heading_correction_deg)
        return bool(gap > float(self.tolerance_deg))

    def teacher_watching(self):
        """No novelty stops and no straight held while the teacher watches (it takes over
        instead)."""
        return _teacher_watching(self)

    def end_drive(self) -> None:
        """The end of a teacher drive (no transition carries over to the next, and the next
        drive's route context starts at the route's start)."""
        self._trace = None
        self.__dict__.pop("_frame_ctx", None)
        self.__dict__.pop("_count", None)

    def _counting(self) -> bool:
        """The route is counted (:class:`RouteCount`): its context is on, or ``turn_order``."""
        return any(self._context_on()) or _flag(self, "turn_order")

    def _no_context_in_datasets(self) -> None:
        if self._counting():
            raise ValueError(
                "turn_weight, run_weight_per_m and turn_order count a drive's states and "
                "odometer, which a dataset's samples do not carry: teach this agent "
                "(shoslif-sim teach)"
            )

    def partial_fit(self, samples: SampleBatch) -> StateAgent:
        self._no_context_in_datasets()
        self._learned_images(samples)
        last = None
        for img, ps, st, h, ep, step in zip(
            samples.image,
            samples.prev_state,
            samples.state,
            samples.heading_correction_deg,
            samples.episode,
            samples.step,
        ):
            if last is not None and (ep != last[0] or step != last[1] + 1):
                self.end_drive()
            self.learn_drive_frame(img, int(ps), int(st), float(h))
            last = (ep, step)
        self.end_drive()
        return self

    def memorize(self, samples: SampleBatch) -> StateAgent:
        """A tree of every sample given, none discarded: the tree "trained with" a set of
        (I_t, s_{t-1}, s_t, c_t) in section 4.6 (Set 1's ~500 samples), where teaching keeps
        only the samples it answers wrongly (:meth:`learn`)."""
        for a in ("tree_", "transitions_", "image_shape_", "strips_"):
            self.__dict__.pop(a, None)
        self._no_context_in_datasets()
        self._learned_images(samples)
        for img, ps, st, h in zip(
            samples.image, samples.prev_state, samples.state, samples.heading_correction_deg
        ):
            x = self.input_vector(img, int(ps))
            if not hasattr(self, "tree_"):
                self._start_tree(self._tree(), img, len(x))
                self.transitions_ = np.zeros((N_STATES, N_STATES), np.int64)
                self.strips_ = []
            c = np.array([float(st), float(h)])
            self._learn_sample(x, c, self._strip(img), int(ps), int(st))
        return self

    def fit(self, samples: SampleBatch) -> StateAgent:
        for a in ("tree_", "transitions_", "image_shape_", "strips_"):
            self.__dict__.pop(a, None)
        return self.partial_fit(samples)

    def sample_labels(self, indices) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The labels of learned samples (indices in learning order): their previous states
        (from the state fields of their input vectors), current states and headings."""
        if not hasattr(self, "tree_"):
            raise not_fitted(f"{self.name} agent has learned nothing yet")
        idx = np.asarray(indices, dtype=np.int64)
        X, y = self.tree_.X_, self.tree_.y_
        n = X.shape[1] - self._n_fields()  # the image part's length
        prev = np.argmax(np.asarray(X[idx])[:, n : n + N_STATES], axis=1)
        return prev.astype(np.int64), y[idx, 0].astype(np.int64), y[idx, 1].astype(np.float64)

    def correlation(self, x: np.ndarray, idx: int) -> float:
        """Correlation of the image parts of an input and a learned sample: with normalised
        windows, 1 - d^2 / (|x|^2 + |y|^2) over the image part (0 for unrelated images)."""
        n = len(x) - self._n_fields()
        a, b = x[:n], self.tree_.X_[idx][:n]
        den = float(a @ a + b @ b)
        return 1.0 - float(((a - b) ** 2).sum()) / den if den > 0 else 0.0

    # ------------------------------------------------------------------ driving
    def reset_state(self) -> None:
        """The start of a drive: state S, no votes, nothing answered yet."""
        self._state = S
        self._history = deque(maxlen=int(self.vote_window))
        self._novel = False
        self._last: dict | None = None
        self._run = (-1, 0.0)  # the nearest sample of the last frame, and the turn since
        self._turned_deg = 0.0  # the odometer's turn since the last frame
        self.__dict__.pop("_count", None)  # the route's context starts at its start
        self.__dict__.pop("_forced", None)
        self._yaw_deg = 0.0  # the odometer's heading since the start (its run: the count's)
        self._straight: deque | None = None  # (odometer m, heading) over this S run

    def observe_odometry(self, ds_m: float, dyaw_rad: float) -> None:
        """The odometer's motion since the last frame (``protocols.OdometryAware``): what
        ``heading_once`` takes off a sample's heading, and the distance the route's context
        counts (:class:`RouteCount`).  A value that is not finite counts as no motion."""
        if not hasattr(self, "_history"):
            self.reset_state()
        d, ds = float(dyaw_rad), float(ds_m)
        self._turned_deg = float(np.degrees(d)) if np.isfinite(d) else 0.0
        self._counter().move(ds, self._turned_deg)
        self._yaw_deg += self._turned_deg

    def _held(self, heading: float, predicted: int) -> float:
        """``straight_hold_deg``: ``heading`` limited so that the robot's heading after it
        stays within the hold of the corridor's direction measured over this S run (the
        class docstring); unchanged outside S, for an answer of another state, or before
        the direction is measured."""
        hold = _number(self, "straight_hold_deg", 90.0)
        if not hold:  # off (the default): nothing to keep per frame
            return heading
        if self._state != S:
            self._straight = None
            return heading
        odo_m = self._counter().odo_m  # the odometer's run, as the route's context counts it
        if self._straight is None:
            self._straight = deque()
            self._straight_from_m = odo_m + HOLD_SETTLE_M
        run = self._straight
        if odo_m >= self._straight_from_m:
            run.append((odo_m, self._yaw_deg))
            while run and run[0][0] < odo_m - HOLD_WINDOW_M:
                run.popleft()
        if predicted != S or not run or run[-1][0] - run[0][0] < HOLD_MIN_M:
            return heading
        ref = float(np.mean([yaw for _, yaw in run]))
        lo, hi = ref - hold - self._yaw_deg, ref + hold - self._yaw_deg
        return float(min(max(heading, lo), hi))

    def force_state(self, state: int) -> None:
        """Set the confirmed state, as if the vote had confirmed it (the votes are kept): a
        diagnosis that drives with the teacher's states (``drive(oracle_state=True)``)."""
        if not 0 <= int(state) < N_STATES:  # checked first: a bad state changes nothing
            raise ValueError(f"a state is 0 to {N_STATES - 1}; got {state!r}")
        if not hasattr(self, "_history"):
            self.reset_state()
        self._state = int(state)
        self._counter().advance(self._state)  # the route's context follows the forced states
        self._forced = True

    def introspect(self) -> Introspection:
        if not hasattr(self, "_history"):
            self.reset_state()
        last = dict(self._last or {})
        return Introspection(
            state=int(self._state),
            novel=bool(self._novel),
            correlation=last.get("correlation"),
            answer=last,
        )

    def act(self, image: np.ndarray) -> Command:
        if not hasattr(self, "tree_"):
            raise not_fitted(f"{self.name} agent has learned nothing yet")
        heading_once = _flag(self, "heading_once")  # checked before the state changes
        if not hasattr(self, "_history"):
            self.reset_state()
        ctx = self._counter().context()
        x = self.input_vector(image, self._state, ctx)
        allowed = self._allowed(self._state, ctx)
        idx, dist, predicted, heading = self._answer(x, strip=self._strip(image), allowed=allowed)
        corr = self.correlation(x, int(idx[0]))
        self._novel = bool(self.novelty_stop) and corr < float(self.novelty_correlation)
        self._history.append(int(predicted))
        self._state = vote(self._history, self._state, int(self.vote_min))
        if not self.__dict__.pop("_forced", False):  # else the next force_state counts
            self._counter().advance(self._state)
        nearest, turned = self._run
        turned = turned + self._turned_deg if int(idx[0]) == nearest else 0.0
        self._run, self._turned_deg = (int(idx[0]), turned), 0.0
        if heading_once and self._state == S:
            heading -= turned  # the sample's turn, less what was turned since it was nearest
        heading = self._held(heading, int(predicted))
        self._last = {
            "predicted_state": int(predicted),
            "index": int(idx[0]),  # the retrieved sample, in learning order
            "state": int(self._state),
            "distance": float(dist[0]),
            "correlation": corr,
            "attention": int(self._state == A),
        }
        if self._counting():
            self._last["context"] = ctx
        if self._novel:
            return Command(0.0, 0.0)
        speed = speed_for(
            self._state,
            heading,
            self.nominal_speed_mps,
            self.slow_speed_mps,
            self.slow_correction_deg,
        )
        return Command(float(heading), speed)

    # ------------------------------------------------------------------ persistence
    @classmethod
    def _tree_class(cls):
        return SRPTRegressor

    def _extra_arrays(self) -> dict[str, np.ndarray]:
        out = {"transitions": self.transitions_}
        if self._counting():
            out["route"] = np.array(getattr(self, "route_", (0.0, 0, S)), np.float64)
        if _flag(self, "turn_order"):  # a row per turn of a lap: its turn states
            turns = getattr(self, "route_turns_", ())
            mask = np.zeros((len(turns), N_STATES), np.int8)
            for row, t in zip(mask, turns):
                row[sorted(t)] = 1
            out["route_turns"] = mask
            if _flag(self, "turn_end"):
                out["route_turn_deg"] = np.array(getattr(self, "route_turn_deg_", ()), np.float64)
                out["route_turn_m"] = np.array(getattr(self, "route_turn_m_", ()), np.float64)
        if self._aligning():
            out["strips"] = np.asarray(self.strips_, np.float32).reshape(
                (len(self.strips_), *self._strip_shape())
            )
        return out

    def _strip_shape(self) -> tuple[int, int]:
        rows, cols = self.image_shape_[:2]
        return rows // 2, cols

    def _load_extra(self, arrays: dict[str, np.ndarray]) -> None:
        t = state_array(arrays, "transitions", (N_STATES, N_STATES), kinds="iu")
        if np.any(t < 0):
            raise ValueError(f"transitions: expected {N_STATES} x {N_STATES} counts")
        self.transitions_ = t
        if self._counting():
            r = state_array(arrays, "route", (3,))
            if (
                not np.all(np.isfinite(r)) or r[0] < 0 or r[1] < 0 or r[1] != int(r[1])
                or r[2] not in range(N_STATES)
            ):  # fmt: skip
                raise ValueError(
                    "route: expected a start run >= 0 m, a count of turns >= 0 and a state"
                )
            self.route_ = (float(r[0]), int(r[1]), int(r[2]))
        if _flag(self, "turn_order"):
            m = state_array(arrays, "route_turns", (self.route_[1], N_STATES), kinds="iu")
            if not np.isin(m, (0, 1)).all():
                raise ValueError("route_turns: expected 0 or 1 for each turn and state")
            turns = [np.flatnonzero(row).tolist() for row in m]
            degs = lens = ()
            if _flag(self, "turn_end"):
                degs = state_array(arrays, "route_turn_deg", (self.route_[1],)).tolist()
                lens = state_array(arrays, "route_turn_m", (self.route_[1],)).tolist()
            self.remember_route(
                *self.route_, turn_states=turns, turn_deg=degs, turn_m=lens
            )  # checked
        if self._aligning():  # a strip for every sample, as the image's
            shape = (int(self.tree_.n_), *self._strip_shape())
            self.strips_ = list(state_array(arrays, "strips", shape).astype(np.float32))

    def _input_size(self) -> int:
        return len(self.input_vector(np.zeros(self.image_shape_, np.uint8), 0))

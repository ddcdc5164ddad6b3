"""The route's context of state-based SHOSLIF-N (``turn_weight``, ``run_weight_per_m``): where
on a taught route the robot is, counted from its states and odometer, as fields of the input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shoslif_sim.state_agent import MIN_TURN_M, RouteCount, StateAgent
from shoslif_sim.vocabulary import LZ, A, L, R, S
from tests.conftest import random_view as _img

W = 5.0  # run_weight_per_m in these tests
TW = 40.0 * math.sqrt(2)  # turn_weight: stretches as far apart as two previous states


def _decode(ag: StateAgent, X: np.ndarray, n: int) -> list[tuple[int, float, int]]:
    """(previous state, run m, turn index) of input vectors, read back from their fields."""
    f = X[:, -(6 + 3) :]
    prev = np.argmax(f[:, :6], axis=1)
    idx = np.round(np.arctan2(f[:, 7], f[:, 6]) * n / (2 * np.pi)).astype(int) % n
    return [(int(p), round(float(r) / W, 6), int(i)) for p, r, i in zip(prev, f[:, 8], idx)]


def test_the_route_count_follows_turn_states_and_the_odometer():
    """A turn state's beginning counts one turn (a change between turn states does not); the
    run starts again at every frame of a turn state; distances count whatever their sign."""
    c = RouteCount(start_run_m=2.0)
    got = []
    for ds, state in [(0.5, S), (0.5, A), (-0.5, L), (0.5, L), (0.5, R), (0.5, S),
                      (float("nan"), S), (1.0, A), (0.5, LZ), (0.5, S)]:  # fmt: skip
        c.move(ds)
        run, turns = c.context()
        got.append((round(run, 9), turns))
        c.advance(state)
    want = [(2.5, 0), (3.0, 0), (3.5, 0), (0.5, 1), (0.5, 1), (0.5, 1), (0.5, 1), (1.5, 1),
            (2.0, 1), (0.5, 2)]  # fmt: skip
    assert got == want
    # a turn state shorter than MIN_TURN_M is a flicker of the vote: not counted, and the run
    # goes on from the turn before it; one as long as MIN_TURN_M counts
    for flicker_m, want_ctx in ((0.4, (2.9, 1)), (MIN_TURN_M, (0.5, 2))):
        c = RouteCount()
        for ds, state in [(1.0, L), (1.0, L), (1.0, S), (1.0, S), (0.0, R), (flicker_m, R),
                          (0.0, S)]:  # fmt: skip
            c.move(ds)
            c.advance(state)
        c.move(0.5)
        assert (round(c.context()[0], 9), c.context()[1]) == want_ctx
    # a gap of S or A shorter than MIN_TURN_M inside a turn is the turn resumed; a longer one
    # ends it, and the next turn state counts
    for gap_m, want_turns in ((0.5, 1), (MIN_TURN_M, 2)):
        c = RouteCount(start_run_m=5.0)
        for ds, state in [(0.0, L), (1.5, L), (gap_m / 2, S), (gap_m / 2, A), (0.0, L),
                          (1.0, L), (0.5, S)]:  # fmt: skip
            c.move(ds)
            c.advance(state)
        assert c.context() == (pytest.approx(0.5), want_turns)


def test_a_route_that_starts_in_a_turn_is_counted_alike_by_teacher_and_driver():
    """A route whose start lies in its lap's last turn (``square_road``): the teacher is in
    the turn from the first frame, a driving agent's vote confirms it frames later or not at
    all; neither counts it, and both count the next turn as the first."""
    frames = [R] * 10 + [S] * 80 + [A] * 15 + [R] * 30 + [S] * 10  # the teacher's, 0.1 m each
    lagged = [S] * 3 + frames[:-3]  # the vote's three frames late
    short = [S] * 10 + frames[10:]  # the start's turn never confirmed
    got = []
    for states in (frames, lagged, short):
        c = RouteCount(0.0, R)
        for st in states:
            c.move(0.1)
            c.advance(st)
        got.append(c.turns)
    assert got == [1, 1, 1]


def test_consecutive_turn_counts_are_turn_weight_apart():
    view = _img(np.random.default_rng(0))
    ag = StateAgent(turn_weight=TW, run_weight_per_m=W)
    ag.remember_route(3.0, 5)
    base = StateAgent().input_vector(view, S)
    vs = [ag.input_vector(view, S, (1.5, i)) for i in range(6)]
    assert all(len(v) == len(base) + 3 for v in vs)
    assert np.array_equal(vs[0][: len(base)], base)  # the image part and the state fields
    gaps = [np.linalg.norm(vs[i + 1] - vs[i]) for i in range(4)]
    assert gaps == pytest.approx([TW] * 4)  # turn_weight
    assert np.allclose(vs[5], vs[0])  # the index comes round with each lap
    # the run: w * metres in S and A, 0 after a turn state
    assert ag.input_vector(view, A, (1.5, 0))[-1] == pytest.approx(W * 1.5)
    assert ag.input_vector(view, L, (1.5, 0))[-1] == 0.0
    # off (the default): the thesis's input
    assert np.array_equal(StateAgent().input_vector(view, S, (1.5, 3)), base)
    only_run = StateAgent(run_weight_per_m=W)
    assert len(only_run.input_vector(view, S, (1.5, 3))) == len(base) + 1


def test_alike_views_at_different_stretches_are_told_apart_by_the_turn_count():
    """The same view taught A at the route's second stretch and S at its fourth (a junction
    that turns, and one passed straight, that look alike) is answered by the stretch the
    robot is in; without the index the two are one place.  The retrieval is checked against
    an exact nearest neighbour by brute force."""
    rng = np.random.default_rng(3)
    view = _img(rng)
    noisy = np.clip(view.astype(int) + rng.integers(-4, 5, view.shape), 0, 255).astype(np.uint8)
    ctx_a, ctx_s = (8.0, 1), (8.0, 3)
    answers = {}
    for on in (False, True):
        ag = StateAgent(turn_weight=TW if on else 0.0)
        ag.remember_route(0.0, 6)
        assert ag.learn(view, S, A, 0.0, context=ctx_a)
        assert ag.learn(view, S, S, 4.0, context=ctx_s)  # another state: learned
        for _ in range(30):  # other views, so that the tree has levels to descend
            ag.learn(_img(rng), S, S, float(rng.uniform(-20, 20)), context=(1.0, 0))
        got = []
        for ctx in (ctx_a, ctx_s):
            x = ag.input_vector(noisy, S, ctx)
            idx, _, state, heading = ag._answer(x, k=ag.tree_.n_)  # every path: exact
            X = ag.tree_.X_[: ag.tree_.n_]
            assert idx[0] == int(np.argmin(((X - x) ** 2).sum(axis=1)))
            got.append((state, heading))
        answers[on] = got
    assert answers[True] == [(A, 0.0), (S, 4.0)]
    assert answers[False][0] == answers[False][1] == (A, 0.0)


def test_teaching_counts_the_teachers_states_and_a_lag_the_count_before_the_transition():
    """Drive frames carry the context counted from the teacher's states; the lag's
    presentations (the frame again with the old state) the context of a driving agent still
    in the old state: the turn not yet counted, the run not started again.  An oracle-state
    drive (the teacher's states forced) counts the same as teaching did."""
    from shoslif_sim.experiments.drive import _TimedPilot

    rng = np.random.default_rng(5)
    ag = StateAgent(tolerance_deg=0.5, transition_lag=2, turn_weight=TW, run_weight_per_m=W)
    ag.remember_route(2.0, 3)
    states = [S, S, A, A, L, L, S, S]
    frames, prev = [], S
    for i, st in enumerate(states):
        frames.append((_img(rng), prev, st, 10.0 * i))  # every label differs: all learned
        prev = st
    for img, p, st, h in frames:
        ag.observe_odometry(0.5, 0.0)
        ag.learn_drive_frame(img, p, st, h)
    got = _decode(ag, ag.tree_.X_[: ag.tree_.n_], 3)
    want = [
        (S, 2.5, 0), (S, 3.0, 0), (S, 3.5, 0),
        (A, 4.0, 0), (S, 4.0, 0),  # the S -> A lag: the same count
        (A, 4.5, 0),  # A -> L's frame
        (L, 0.0, 1), (A, 5.0, 0),  # in L; the lag: not yet a turn, the run goes on
        (L, 0.0, 1),  # L -> S's frame
        (S, 1.0, 1), (L, 0.0, 1),  # the run since the turn's last frame; the lag in L
    ]  # fmt: skip
    assert got == want
    # an oracle drive with the same odometer and the teacher's previous states
    pilot = _TimedPilot(ag, oracle_state=True)
    ag.novelty_stop = False
    ag.end_drive()
    pilot.start(None, {})
    contexts = []
    for img, p, _, _ in frames:
        pilot.command(img, {"odometry_ds_m": 0.5, "odometry_dyaw_rad": 0.0}, p)
        contexts.append(ag.introspect().answer["context"])
    primary = [w for k, w in enumerate(want) if k not in (4, 7, 10)]
    X = np.stack([ag.input_vector(f[0], f[1], c) for f, c in zip(frames, contexts)])
    assert _decode(ag, X, 3) == primary


def test_a_driving_agent_counts_its_own_confirmed_states():
    """Driving, the count advances with the vote's confirmed state, not the prediction: a
    model that answers R everywhere confirms it at the third frame, and only then does the
    run start again and the turn count."""
    rng = np.random.default_rng(2)
    ag = StateAgent(turn_weight=TW, run_weight_per_m=W, novelty_stop=False)
    ag.remember_route(1.0, 4)
    ag.learn(_img(rng), S, R, -30.0, context=(1.0, 0))
    ag.reset_state()
    seen = []
    for _ in range(5):
        ag.observe_odometry(0.25, 0.0)
        ag.act(_img(rng))
        seen.append((ag.introspect().answer["context"], ag.introspect().state))
    assert [(round(c[0], 6), c[1], st) for c, st in seen] == [
        (1.25, 0, S), (1.5, 0, S), (1.75, 0, R), (0.25, 1, R), (0.25, 1, R)
    ]  # fmt: skip
    ag.reset_state()  # a new drive starts at the route's start
    ag.observe_odometry(0.25, 0.0)
    ag.act(_img(rng))
    assert ag.introspect().answer["context"] == pytest.approx((1.25, 0))


def test_a_route_model_round_trips_and_a_bad_route_is_refused(tmp_path):
    from tests.conftest import learn_and_reload, refuses_bad_arrays

    rng = np.random.default_rng(4)
    ag = StateAgent(turn_weight=TW, run_weight_per_m=W, novelty_stop=False)
    ag.remember_route(7.5, 9)
    path, again = learn_and_reload(tmp_path, ag, 12)
    assert again.route_ == (7.5, 9, S) and again.get_params() == ag.get_params()
    views = [_img(rng) for _ in range(8)]
    cmds = []
    for a in (ag, again):
        a.reset_state()
        out = []
        for v in views:
            a.observe_odometry(0.3, 0.0)
            out.append((a.act(v), a.introspect().answer["context"]))
        cmds.append(out)
    assert cmds[0] == cmds[1]
    bad_routes = ([-1.0, 9.0, 0.0], [7.5, 2.5, 0.0], [7.5, 9.0], [7.5, 9.0, 6.0],
                  [float("nan"), 9.0, 0.0])  # fmt: skip
    refuses_bad_arrays(tmp_path, ag, path, [("route", np.array(r)) for r in bad_routes], "route")


def test_the_context_needs_a_drive_and_checks_its_settings():
    from tests.conftest import random_samples

    view = _img(np.random.default_rng(0))
    with pytest.raises(ValueError, match="turns per lap"):
        StateAgent(turn_weight=TW).learn(view, S, S, 0.0)
    with pytest.raises(ValueError, match="teach this agent"):
        StateAgent(run_weight_per_m=W).fit(random_samples(0, (60, 80), n=10))
    for name in ("turn_weight", "run_weight_per_m"):
        for bad in (-1.0, float("nan"), True, "5"):
            with pytest.raises(ValueError, match=name):
                StateAgent(**{name: bad}).learn(view, S, S, 0.0)
    for start, n, st in ((-1.0, 3, S), (float("inf"), 3, S), (1.0, 2.5, S), (1.0, -1, S),
                         (1.0, 3, 6), (1.0, 3, 1.5)):  # fmt: skip
        with pytest.raises(ValueError, match="route's start"):
            StateAgent().remember_route(start, n, st)
    StateAgent(turn_weight=np.int64(20), run_weight_per_m=np.float32(5))._context_on()


def test_a_routes_start_is_the_run_since_its_last_turn():
    """``Layout.run_since_turn`` against the zones' arc lengths, and what teaching gives."""
    from shoslif_sim.experiments.teach import route_start
    from shoslif_sim.worlds import load_layout

    lay = load_layout("random:21")
    turns = [z for z in lay.zones if z.turns]
    last = max(turns, key=lambda z: z.s_clear)
    assert route_start(lay) == pytest.approx((lay.length_m - last.s_clear, len(turns), S))
    z = turns[2]
    assert lay.run_since_turn(z.s_clear + 1.25) == pytest.approx(1.25)
    assert lay.run_since_turn(0.5 * (z.s_enter + z.s_clear)) == 0.0
    sq = load_layout("square_road")  # its start lies in its last corner's turn
    assert route_start(sq) == (0.0, 4, L)
    assert sq.run_since_turn(sq.zones[0].s_clear + 2.0) == pytest.approx(2.0)


def test_teaching_gives_the_learner_the_routes_start(tiny_world_file, tmp_path):
    """``teach`` tells a route-aware learner its route's start and the odometer of the
    teacher's drive; the model keeps the start, and a drive with it counts the turn."""
    from shoslif_sim.experiments.drive import drive
    from shoslif_sim.experiments.teach import route_start, teach
    from shoslif_sim.worlds import load_layout

    ag = StateAgent(turn_weight=TW, run_weight_per_m=W)
    teach(ag, str(tiny_world_file), {"rounds": 1}, seed=1)  # a learner round: its own count
    lay = load_layout(str(tiny_world_file))
    assert ag.route_ == route_start(lay) == (0.0, 2, S)  # an open route: its one turn, plus one
    X = ag.tree_.X_[: ag.tree_.n_]
    got = _decode(ag, X, 2)
    runs = [r for p, r, i in got if p == S and i == 0]
    assert max(runs) > 6.0  # the odometer's metres before the corner (8 m corridor)
    assert {i for p, _, i in got if p == L} == {1}
    assert any(p == S and i == 1 for p, _, i in got)  # after the turn: the second stretch
    res = drive(ag, str(tiny_world_file), 1, seed=3)
    assert res["laps_completed"] == 1

"""The route's order of turns of state-based SHOSLIF-N (``turn_order``): an answer whose state
is a turn the route's next turn does not take is passed over for the nearest one it takes."""

from __future__ import annotations

import numpy as np
import pytest

from shoslif_sim.state_agent import MIN_TURN_M, StateAgent
from shoslif_sim.vocabulary import LZ, RZ, TURN_STATES, A, L, R, S
from tests.conftest import random_view as _img


def _put(ag: StateAgent, view, prev: int, state: int, heading: float) -> None:
    """Learn a sample whatever the tree answers (as ``memorize`` does)."""
    x = ag.input_vector(view, prev)
    if not hasattr(ag, "tree_"):
        ag._start_tree(ag._tree(), view, len(x))
        ag.transitions_ = np.zeros((6, 6), np.int64)
    ag._learn_sample(x, np.array([float(state), float(heading)]), None, prev, state)


def _agent(turns, **kw) -> StateAgent:
    ag = StateAgent(turn_order=True, novelty_stop=False, **kw)
    ag.remember_route(4.0, len(turns), S, turn_states=turns)
    return ag


@pytest.mark.parametrize("world", ["random:21", "random:98", "random:16", "eb3_loop"])
def test_a_loops_turns_are_its_turning_zones_in_order(world):
    """``route_turns`` against the layout's junction zones: one turn per turning zone (a Z's
    two bends are two zones), with that zone's state, in the order the route meets them."""
    from shoslif_sim.experiments.teach import route_start, route_turns
    from shoslif_sim.worlds import load_layout

    lay = load_layout(world)
    zones = sorted((z for z in lay.zones if z.turns), key=lambda z: z.s_enter)
    assert lay.state_at(0.0) == S
    assert route_turns(lay) == [frozenset({z.state}) for z in zones]
    assert route_start(lay)[1] == len(zones)


def test_a_route_that_starts_in_a_turn_has_that_turn_last(tiny_world_file):
    from shoslif_sim.experiments.teach import route_turns
    from shoslif_sim.worlds import load_layout

    sq = load_layout("square_road")  # its start lies in its last corner's turn
    assert route_turns(sq) == [frozenset({L})] * 4
    # an open route: its one corner, then the turn that never comes
    assert route_turns(load_layout(str(tiny_world_file))) == [frozenset({L}), frozenset()]


def test_the_states_an_answer_may_have_follow_the_count():
    """Hand-worked: the next turn's states; in a turn or within MIN_TURN_M of its end, the
    turn the count is in too; the previous state always; the index wraps with the lap."""
    ag = _agent([{L}, {R}, {LZ, RZ}])
    assert ag._allowed(S, (5.0, 0)) == {S, A, L}
    assert ag._allowed(A, (5.0, 1)) == {S, A, R}
    assert ag._allowed(L, (0.0, 1)) == {S, A, L, R}  # in turn 0 (an L): L, or the next
    assert ag._allowed(S, (MIN_TURN_M / 2, 1)) == {S, A, L, R}  # the L may resume
    assert ag._allowed(S, (MIN_TURN_M, 1)) == {S, A, R}
    assert ag._allowed(A, (9.0, 2)) == {S, A, LZ, RZ}
    assert ag._allowed(S, (9.0, 3)) == {S, A, L}  # the second lap
    assert ag._allowed(RZ, (9.0, 1)) == {S, A, L, R, RZ}  # a forced state is kept
    assert StateAgent()._allowed(S, (5.0, 0)) is None  # off: nothing vetoed


def test_the_vetoed_answer_is_the_nearest_allowed_sample():
    """With one leaf (the tree's candidate is the exact nearest) the answer is the brute-force
    nearest learned sample whose state is allowed; with a deep tree, the answer is allowed,
    and where the tree's own answer is allowed it is unchanged."""
    rng = np.random.default_rng(0)
    turns = [{L}, {R}, {RZ}]
    for leaf_size, k in ((10_000, 1), (4, 8)):
        ag = _agent(turns, leaf_size=leaf_size, k=k)
        free = StateAgent(leaf_size=leaf_size, k=k)
        states = rng.choice([S, A, L, R, RZ], 60)
        views = [_img(rng) for _ in states]
        for v, st in zip(views, states):
            h = rng.normal()
            for a in (ag, free):
                _put(a, v, A, int(st), h)
        X, y = ag.tree_.X_[: ag.tree_.n_], ag.tree_.y_[: ag.tree_.n_, 0].astype(int)
        changed = 0
        for q in range(40):
            view = views[q] if q % 2 else _img(rng)
            x = ag.input_vector(view, A)
            for ctx in ((5.0, 0), (5.0, 1), (5.0, 2)):
                allowed = ag._allowed(A, ctx)
                _, _, st, _ = ag._answer(x, allowed=allowed)
                _, _, st_free, _ = free._answer(x)
                assert st in allowed
                if st_free in allowed:
                    assert st == st_free
                else:
                    changed += 1
                if leaf_size > 1000:
                    ok = np.isin(y, sorted(allowed))
                    d = np.sqrt(((X - x) ** 2).sum(1))
                    want = np.flatnonzero(ok)[np.argmin(d[ok])]
                    idx, _, _, _ = ag._answer(x, allowed=allowed)
                    assert idx[0] == want
        assert changed > 10  # the veto was exercised


def test_driving_never_confirms_a_turn_the_route_does_not_take():
    """A view learned as A -> R retrieved where the route's next turn is an L: the agent's
    predictions and confirmed states are never R there; once the count reaches the R, the
    same views are answered R."""
    rng = np.random.default_rng(1)
    ag = _agent([{L}, {R}])
    views = [_img(rng) for _ in range(6)]
    for v in views:  # the junction's views: A -> R, and a poorer A -> L
        _put(ag, v, A, R, -30.0)
        _put(ag, np.clip(v.astype(int) + rng.integers(-60, 60, v.shape), 0, 255).astype(np.uint8),
             A, L, 30.0)  # fmt: skip
    free = StateAgent(novelty_stop=False)
    free.__dict__.update(tree_=ag.tree_, transitions_=ag.transitions_,
                         image_shape_=ag.image_shape_, strips_=[])  # fmt: skip
    for agent, want in ((free, R), (ag, L)):
        agent.reset_state()
        agent._state = A
        predicted, confirmed = [], []
        for v in views[:3]:  # the vote confirms on the third
            agent.observe_odometry(0.3, 0.0)
            agent.act(v)
            predicted.append(agent.introspect().answer["predicted_state"])
            confirmed.append(agent.introspect().state)
        assert predicted == [want] * 3 and confirmed == [A, A, want]
    ag.reset_state()
    ag._counter().turns, ag._state = 1, A  # past the L: the route's next turn is the R
    for v in views:
        ag.observe_odometry(0.3, 0.0)
        ag.act(v)
    assert ag.introspect().state == R


def test_teaching_judges_a_frame_by_the_vetoed_answer():
    """A frame whose nearest sample is a turn the route does not take there, and whose
    nearest allowed sample is right, is discarded; without the veto it is kept."""
    rng = np.random.default_rng(2)
    v, w = _img(rng), _img(rng)
    kept = []
    for order in (True, False):
        ag = StateAgent(turn_order=order, novelty_stop=False)
        ag.remember_route(4.0, 2, S, turn_states=[{L}, {R}])
        ag.learn(w, A, L, 20.0, context=(9.0, 0))
        ag.learn(v, A, R, -20.0, context=(9.0, 1))
        kept.append(ag.learn(v, A, L, 20.0, context=(9.0, 0)))  # v's nearest: the R
    assert kept == [False, True]


def test_the_turn_order_needs_the_routes_turns_and_checks_them(tmp_path):
    from tests.conftest import random_samples

    view = _img(np.random.default_rng(0))
    with pytest.raises(ValueError, match="route's turns"):
        StateAgent(turn_order=True).learn(view, S, S, 0.0)
    with pytest.raises(ValueError, match="teach this agent"):
        StateAgent(turn_order=True).fit(random_samples(0, (60, 80), n=10))
    with pytest.raises(ValueError, match="turn_order must be true or false"):
        StateAgent(turn_order="yes").learn(view, S, S, 0.0)
    for bad in ([{L}], [{L}, {S}], [{L}, {9}]):
        with pytest.raises(ValueError, match="turn states"):
            StateAgent().remember_route(1.0, 2, S, turn_states=bad)
    assert TURN_STATES == {L, LZ, R, RZ}


def _round_trip(tmp_path, ag: StateAgent, bad_arrays, match: str) -> StateAgent:
    """Teach ``ag`` a few frames, save and load it; each of ``bad_arrays`` (name, array) put
    in the saved file instead is refused with a ``ModelFormatError`` matching ``match``."""
    from shoslif_sim.io import load_model
    from tests.conftest import learn_and_reload, refuses_bad_arrays

    path, again = learn_and_reload(tmp_path, ag, 10, dyaw_rad=0.01)
    assert again.route_ == ag.route_ and again.get_params() == ag.get_params()
    _, arrays = load_model(path, ag.kind())
    refuses_bad_arrays(tmp_path, ag, path, bad_arrays(arrays), match)
    return again


def test_a_turn_order_model_round_trips_and_bad_turns_are_refused(tmp_path):
    def bad(arrays):
        mask = arrays["route_turns"]
        for m in (mask[:2], mask * 2, np.eye(3, 6, dtype=np.int8), mask.astype(float) + 0.5):
            yield "route_turns", m

    ag = _agent([{L}, {R, RZ}, {LZ}])
    again = _round_trip(tmp_path, ag, bad, "route_turns|turn states")
    assert again.route_turns_ == ag.route_turns_ == (
        frozenset({L}), frozenset({R, RZ}), frozenset({LZ})
    )  # fmt: skip


def test_teaching_gives_the_learner_the_routes_turns(tiny_world_file):
    from shoslif_sim.experiments.drive import drive
    from shoslif_sim.experiments.teach import teach

    ag = StateAgent(turn_order=True, turn_end=True)
    teach(ag, str(tiny_world_file), {"rounds": 1}, seed=1)
    assert ag.route_turns_ == (frozenset({L}), frozenset())
    assert ag.route_turn_deg_ == pytest.approx((90.0, 0.0), abs=1.0)
    assert ag.route_turn_m_[0] > 1.0 and ag.route_turn_m_[1] == 0.0
    res = drive(ag, str(tiny_world_file), 1, seed=3)
    assert res["laps_completed"] == 1


def test_a_loops_turns_turn_and_last_as_its_zones():
    """``route_turn_deg`` and ``route_turn_m`` against the zones: a corner turns the route's
    heading by its tangent's change from the approach to the turn's end (about 90 degrees in
    a grid world, left positive), a Z's jog by about 0; a turn lasts from the zone's entry to
    its clearing."""
    from shoslif_sim.experiments.teach import route_turn_deg, route_turn_m
    from shoslif_sim.worlds import load_layout

    lay = load_layout("random:98")
    zones = sorted((z for z in lay.zones if z.turns), key=lambda z: z.s_enter)
    want = {L: 90.0, R: -90.0, LZ: 0.0, RZ: 0.0}
    assert route_turn_deg(lay) == pytest.approx([want[z.state] for z in zones], abs=1.0)
    assert route_turn_m(lay) == pytest.approx([z.s_clear - z.s_enter for z in zones])
    sq = load_layout("square_road")  # its last corner goes on over the seam
    assert route_turn_deg(sq) == pytest.approx([90.0] * 4, abs=1.0)
    lens = route_turn_m(sq)
    assert lens[-1] == pytest.approx(lens[0], abs=0.5) and min(lens) > 2.0


def test_a_done_turn_is_not_answered():
    """``turn_end``, hand-worked: in the L of a 90-degree corner 3 m long, L is allowed until
    the odometer has both turned 90 degrees since the last S and run 3 m since the turn
    began; then only S, A and the next turn's states.  A Z's jog (0 degrees) never ends so."""
    ag = _agent([{L}, {RZ}], turn_end=True)
    ag.remember_route(4.0, 2, S, turn_states=[{L}, {RZ}], turn_deg=[90.0, 0.0],
                      turn_m=[3.0, 8.0])  # fmt: skip
    count = ag._counter()
    count.move(5.0)
    count.advance(A)
    count.move(2.0, 20.0)  # the approach turns a little
    count.advance(L)
    assert count.turns == 1 and count.turned_deg == 20.0
    for ds, dyaw, done in ((1.0, 30.0, False), (1.0, 40.0, False), (0.5, 0.0, False),
                           (0.6, 0.0, True)):  # fmt: skip
        count.move(ds, dyaw)
        count.advance(L)
        got = ag._allowed(L, count.context())
        assert got == ({S, A, RZ} if done else {S, A, L, RZ}), (ds, dyaw)
    count.move(2.0)
    count.advance(S)
    assert count.turned_deg == 0.0
    count.move(9.0)
    count.advance(A)
    count.advance(RZ)
    count.move(9.0, 95.0)
    assert RZ in ag._allowed(RZ, count.context())  # a jog is left to the views
    with pytest.raises(ValueError, match="turn_end needs turn_order"):
        StateAgent(turn_end=True)._allowed(S, (0.0, 0))
    bad = _agent([{L}, {RZ}], turn_end=True)
    with pytest.raises(ValueError, match="how far the route turns"):
        bad._allowed(L, (0.0, 1))
    bad_turns = [
        ([90.0], [3.0, 8.0]),
        ([200.0, 0.0], [3.0, 8.0]),
        ([90.0, 0.0], [-1.0, 8.0]),
        ([90.0, float("nan")], [3.0, 8.0]),
    ]
    for degs, lens in bad_turns:
        with pytest.raises(ValueError, match="route's turns"):
            StateAgent().remember_route(1.0, 2, S, [{L}, {RZ}], degs, lens)


def test_a_turn_end_model_round_trips_and_bad_turns_are_refused(tmp_path):
    def bad(arrays):
        yield "route_turn_deg", np.array([90.0])
        yield "route_turn_deg", np.array([90.0, 500.0])
        yield "route_turn_m", np.array([3.0, -2.0])
        yield "route_turn_m", np.array([3.0, np.inf])

    ag = StateAgent(turn_order=True, turn_end=True, novelty_stop=False)
    ag.remember_route(4.0, 2, S, [{L}, {R}], [90.0, -90.0], [3.2, 3.4])
    again = _round_trip(tmp_path, ag, bad, "route_turn|route's turns")
    assert again.route_turn_deg_ == (90.0, -90.0) and again.route_turn_m_ == (3.2, 3.4)


def test_a_bad_route_changes_nothing():
    ag = _agent([{L}, {R}])
    before = (ag.route_, ag.route_turns_, ag.route_turn_deg_, ag.route_turn_m_)
    with pytest.raises(ValueError, match="route's turns last"):
        ag.remember_route(9.0, 2, S, [{R}, {L}], [90.0, -90.0], [3.0, -1.0])
    assert (ag.route_, ag.route_turns_, ag.route_turn_deg_, ag.route_turn_m_) == before

"""Close calls kept (``StateAgent(state_margin)``): a teaching frame whose answer is right but
whose nearest sample of another state is within ``1 + state_margin`` times as far is learned."""

from __future__ import annotations

import numpy as np
import pytest

from shoslif_sim.state_agent import StateAgent
from shoslif_sim.vocabulary import A, L, R, S
from tests.conftest import random_view as _img
from tests.test_turn_order import _put


def _brute_close(ag: StateAgent, x, state: int, near=(), allowed=None) -> bool:
    """The rule by exact distances to every learned sample (every one is a candidate here);
    a margin of 0 is the option off."""
    if not ag.state_margin:
        return False
    n = ag.tree_.n_
    X, y = ag.tree_.X_[:n], ag.tree_.y_[:n, 0].astype(int)
    d = np.sqrt(((X - x) ** 2).sum(1))
    if allowed is not None:
        keep = np.isin(y, sorted(allowed))
        d, y = d[keep], y[keep]
    right = np.isin(y, sorted({state, *near}))
    if not right.any() or right.all():
        return False
    return bool(d[~right].min() <= (1 + ag.state_margin) * d[right].min())


def test_a_close_call_is_the_brute_force_one():
    """With leaves of one sample and more paths than samples, the candidates are every learned
    sample, and the rule is the brute-force one for every margin, state and near states."""
    rng = np.random.default_rng(3)
    base = [_img(rng) for _ in range(4)]
    ag = StateAgent(leaf_size=1, k=64, novelty_stop=False, state_margin=0.1)
    for i in range(40):  # noisy copies of four places, with mixed states
        v = np.clip(base[i % 4].astype(int) + rng.integers(-90, 90, (60, 80)), 0, 255)
        _put(ag, v.astype(np.uint8), S, int(rng.choice([S, A, L])), 0.0)
    assert ag.tree_.n_ == 40
    seen = {True: 0, False: 0}
    for q in range(30):
        mix = rng.uniform(0, 1)
        v = (mix * base[q % 4] + (1 - mix) * base[(q + 1) % 4]).astype(np.uint8)
        x = ag.input_vector(v, S)
        for m in (0.0, 0.05, 0.3):
            ag.state_margin = m
            for state, near in ((S, ()), (A, ()), (L, (A,)), (R, ())):
                got = ag._close_call(x, state, frozenset(near), None)
                assert got == _brute_close(ag, x, state, near)
                seen[got] += 1
            allowed = frozenset({S, A})
            assert ag._close_call(x, S, frozenset(), allowed) == _brute_close(
                ag, x, S, (), allowed
            )
    assert seen[True] > 20 and seen[False] > 20  # both outcomes exercised


def test_teaching_keeps_a_frame_the_thesis_discards_only_within_the_margin():
    """Two samples, S -> S and S -> L; a frame labelled S whose nearest is the S one is
    discarded by the thesis's rule; with the margin it is learned exactly when the L sample
    is within 1 + margin times the S one's distance (exact distances computed here)."""
    rng = np.random.default_rng(4)
    v_s, v_l = _img(rng), _img(rng)
    outcomes = set()
    for w in (0.40, 0.45, 0.48):  # nearer the S view: the answer is right
        frame = (w * v_l + (1 - w) * v_s).astype(np.uint8)
        ratios = []
        for m in (0.0, 0.05, 0.2, 0.5):
            ag = StateAgent(leaf_size=1, k=8, novelty_stop=False, state_margin=m)
            _put(ag, v_s, S, S, 0.0)
            _put(ag, v_l, S, L, 0.0)
            x = ag.input_vector(frame, S)
            d_s, d_l = (np.sqrt(((ag.tree_.X_[i] - x) ** 2).sum()) for i in (0, 1))
            assert d_s < d_l
            ratios.append(d_l / d_s)
            learned = ag.learn(frame, S, S, 0.0)
            assert learned == (d_l <= (1 + m) * d_s)
            outcomes.add(learned)
            assert ag.tree_.n_ == 2 + learned
        assert len(set(np.round(ratios, 9))) == 1  # the premise does not depend on m
        # a near state (the transition margin's) is not another state
        ag = StateAgent(leaf_size=1, k=8, novelty_stop=False, state_margin=0.5)
        _put(ag, v_s, S, S, 0.0)
        _put(ag, v_l, S, L, 0.0)
        assert not ag.learn(frame, S, S, 0.0, near_states=frozenset({L}))
    assert outcomes == {True, False}  # both sides of the margin exercised


def test_the_margin_off_learns_as_the_thesis():
    """``state_margin=0`` (the default) is section 4.5's rule, checked against it by exact
    search (one leaf: the tree's one path finds the exact nearest): a frame is learned exactly
    when the nearest learned sample has another state or a heading more than the tolerance
    away."""
    rng = np.random.default_rng(5)
    base = [_img(rng) for _ in range(3)]
    ag = StateAgent(leaf_size=10_000)
    learned = 0
    for _ in range(80):  # noisy copies of three places, so that some frames are discarded
        v = np.clip(base[int(rng.integers(3))].astype(int) + rng.integers(-40, 40, (60, 80)),
                    0, 255).astype(np.uint8)  # fmt: skip
        prev, st, h = int(rng.choice([S, A])), int(rng.choice([S, S, A])), rng.normal(0, 6)
        want = True
        if hasattr(ag, "tree_"):
            n = ag.tree_.n_
            d = ((ag.tree_.X_[:n] - ag.input_vector(v, prev)) ** 2).sum(1)
            j = int(np.argmin(d))
            y = ag.tree_.y_[j]
            want = int(y[0]) != st or abs(y[1] - h) > ag.tolerance_deg
        got = ag.learn(v, prev, st, h)
        assert got == want
        learned += got
    assert 5 < learned < 75  # both outcomes exercised


@pytest.mark.parametrize("bad", [-0.1, 1.5, float("nan"), True, "0.1", None])
def test_a_bad_margin_is_refused_before_anything_is_learned(bad):
    ag = StateAgent(state_margin=bad)
    rng = np.random.default_rng(6)
    _put(ag, _img(rng), S, S, 0.0)
    with pytest.raises(ValueError, match="state_margin must be a number in"):
        ag.learn(_img(rng), S, S, 0.0)
    assert ag.tree_.n_ == 1

"""State-based SHOSLIF-N (chapter 4): voting, attention, the stochastic tree, the agent."""

from __future__ import annotations

import numpy as np
import pytest

from shoslif_sim.srpt import SNode, SRPTRegressor
from shoslif_sim.state_agent import StateAgent, vote
from shoslif_sim.vocabulary import LZ, RZ, A, L, R, S


# ------------------------------------------------------------------ voting
def _run(preds, start=S):
    from collections import deque

    hist, state, out = deque(maxlen=5), start, []
    for p in preds:
        hist.append(p)
        state = vote(hist, state)
        out.append(state)
    return out


def test_voting_confirms_a_transition_only_with_more_than_two_votes():
    # a single spurious A does not change the state
    assert _run([S, S, A, S, S, S]) == [S] * 6
    # two isolated A's within five steps: still not enough
    assert _run([S, A, S, A, S, S]) == [S] * 6
    # the third vote within the window confirms
    assert _run([S, A, A, A, S]) == [S, S, S, A, A]
    assert _run([A, S, A, S, A]) == [S, S, S, S, A]
    # back from A to a turn state needs three votes too, then holds
    seq = _run([A, A, A, L, L, A, L, S, S, S, S, S], start=S)
    assert seq[:3] == [S, S, A] and seq[5] == A and seq[6] == L
    assert seq[-1] == S and seq[8] == L  # S needs three votes again
    # with the votes split among others nothing changes
    assert _run([LZ, RZ, R, LZ, RZ], start=A) == [A] * 5


# ------------------------------------------------------------------ attention and the input
def test_the_input_uses_the_attention_windows_in_state_a():
    ag = StateAgent(state_weight=20.0, normalize="none", global_taper=0.0)
    img = (np.arange(60 * 80) % 251).reshape(60, 80).astype(np.uint8)
    x_a = ag.input_vector(img, A)
    x_s = ag.input_vector(img, S)
    assert x_a.shape == x_s.shape == (2 * 1200 + 6,)
    assert np.array_equal(x_a[:1200], img[0:30, 2:42].ravel())  # left window, (15, 22)
    assert np.array_equal(x_a[1200:2400], img[0:30, 35:75].ravel())  # right window, (15, 55)
    g = img.reshape(30, 2, 40, 2).mean(axis=(1, 3))  # 2 x 2 averaging
    assert np.allclose(x_s[:1200], g.ravel()) and np.all(x_s[1200:2400] == 0)
    assert x_a[2400 + A] == 20.0 and x_a[2400:].sum() == 20.0
    assert x_s[2400 + S] == 20.0 and x_s[2400:].sum() == 20.0


def test_edge_views_are_the_gradient_magnitude_of_each_view():
    """input_filter="gradient": each view (the global view, each attention window) is the
    magnitude of its intensity gradient (central differences inside, one-sided at the
    borders) before normalising; checked against a closed form (a plane's gradient is
    constant) and against the differences written out by hand; a lighting's gain and offset
    change nothing; an unknown filter is refused."""
    from shoslif_sim.preprocess import gradient_magnitude

    r, c = np.mgrid[0:30, 0:40].astype(np.float64)
    assert np.allclose(gradient_magnitude(3.0 * r + 4.0 * c), 5.0)  # |(3, 4)| everywhere
    rng = np.random.default_rng(5)
    img = rng.integers(0, 256, (60, 80)).astype(np.uint8)
    ag = StateAgent(normalize="none", global_taper=0.0, turn_taper=None, input_filter="gradient")
    g = img.reshape(30, 2, 40, 2).mean(axis=(1, 3))

    def by_hand(v):
        gx, gy = np.empty_like(v), np.empty_like(v)
        gx[:, 1:-1] = (v[:, 2:] - v[:, :-2]) / 2
        gx[:, 0], gx[:, -1] = v[:, 1] - v[:, 0], v[:, -1] - v[:, -2]
        gy[1:-1] = (v[2:] - v[:-2]) / 2
        gy[0], gy[-1] = v[1] - v[0], v[-1] - v[-2]
        return np.sqrt(gx**2 + gy**2)

    x_s, x_a = ag.input_vector(img, S), ag.input_vector(img, A)
    assert np.allclose(x_s[:1200], by_hand(g).ravel(), atol=1e-4)
    assert np.all(x_s[1200:2400] == 0) and x_s[2400 + S] == 40.0
    left, right = img[0:30, 2:42].astype(np.float64), img[0:30, 35:75].astype(np.float64)
    assert np.allclose(x_a[:1200], by_hand(left).ravel(), atol=1e-4)
    assert np.allclose(x_a[1200:2400], by_hand(right).ravel(), atol=1e-4)
    # normalised (the default): a lighting's gain and offset leave the input as it was
    z = StateAgent(input_filter="gradient")
    dimmer = 0.5 * img.astype(np.float64) + 40.0  # half the gain, an offset
    for prev in (S, A):
        assert np.allclose(z.input_vector(dimmer, prev), z.input_vector(img, prev), atol=1e-4)
    assert not np.allclose(z.input_vector(img, S), StateAgent().input_vector(img, S))
    with pytest.raises(ValueError, match="input_filter"):
        StateAgent(input_filter="edges").input_vector(img, S)


def test_a_window_filter_filters_the_attention_windows_alone():
    """window_filter="gradient": the windows (state A) are the edge views, by the closed form
    of each window's gradient magnitude, while the global view stays the intensities; None
    takes input_filter's; an unknown value is refused whichever view an input uses."""
    from shoslif_sim.preprocess import gradient_magnitude, normalise

    rng = np.random.default_rng(8)
    img = rng.integers(0, 256, (60, 80)).astype(np.uint8)
    ag = StateAgent(window_filter="gradient")
    assert np.array_equal(ag.input_vector(img, S), StateAgent().input_vector(img, S))
    x_a = ag.input_vector(img, A)
    for part, cols in ((x_a[:1200], slice(2, 42)), (x_a[1200:2400], slice(35, 75))):
        w = img[0:30, cols].astype(np.float32)
        want = normalise(gradient_magnitude(w).reshape(1, -1))[0]
        assert np.allclose(part, want, atol=1e-5)
    assert not np.allclose(x_a, StateAgent().input_vector(img, A))
    both = StateAgent(input_filter="gradient")
    assert np.array_equal(StateAgent(input_filter="gradient", window_filter=None).input_vector(
        img, A), both.input_vector(img, A))  # fmt: skip
    plain_windows = StateAgent(input_filter="gradient", window_filter="none")
    assert np.array_equal(plain_windows.input_vector(img, A), StateAgent().input_vector(img, A))
    for bad in ("edges", 3, ""):
        for prev in (S, A):
            with pytest.raises(ValueError, match="window_filter"):
                StateAgent(window_filter=bad).input_vector(img, prev)


def test_log_views_take_out_a_gain_a_gamma_and_a_smooth_shading():
    """input_filter="log" is the z-scored log of the intensities (plus the dark level), so a
    camera's gain and gamma on (I + dark) leave the input as it was; "log-shading" is that
    log minus its least-squares quadratic surface, checked against ``numpy.linalg.lstsq``
    on the six monomials, so a shading field exp(quadratic) over the view changes nothing,
    while a shading of one half of the view (a surface's edge) does change it."""
    from shoslif_sim.preprocess import LOG_DARK, log_shading_removed, normalise

    rng = np.random.default_rng(11)
    img = rng.uniform(20, 230, (60, 80))
    y, x = np.meshgrid(np.linspace(-1, 1, 30), np.linspace(-1, 1, 40), indexing="ij")
    m = np.stack([v.ravel() for v in (x**0, x, y, x * x, x * y, y * y)], 1)
    g = np.log(img[0:30, 2:42] + LOG_DARK).ravel()  # the left attention window
    want = g - m @ np.linalg.lstsq(m, g, rcond=None)[0]
    assert np.allclose(log_shading_removed(img[0:30, 2:42]).ravel(), want, atol=1e-4)
    raw = StateAgent(normalize="none", global_taper=0.0, window_filter="log-shading")
    assert np.allclose(raw.input_vector(img, A)[:1200], want, atol=1e-4)
    glob = img.reshape(30, 2, 40, 2).mean(axis=(1, 3))
    plain_log = StateAgent(normalize="none", global_taper=0.0, turn_taper=None, input_filter="log")
    assert np.allclose(plain_log.input_vector(img, S)[:1200], np.log(glob + LOG_DARK).ravel(),
                       atol=1e-4)  # fmt: skip

    def lit(factor):  # the intensities of (I + dark) * factor, back in grey levels
        return (img + LOG_DARK) * factor - LOG_DARK

    def quadratic(r, c):
        v, u = np.meshgrid(np.linspace(-1, 1, r), np.linspace(-1, 1, c), indexing="ij")
        return np.exp(0.2 * u - 0.15 * v * v + 0.1 * u * v)

    # the global view averages 2 x 2 blocks first: a gain and a field constant on each block
    # commute with it; the windows are raw pixels, which a gamma and any quadratic keep
    changes = {
        S: ((img + LOG_DARK) * 1.3 - LOG_DARK, lit(np.kron(quadratic(30, 40), np.ones((2, 2))))),
        A: ((img + LOG_DARK) ** 0.9 * 1.3 - LOG_DARK, lit(quadratic(60, 80))),
    }
    half = np.ones((60, 80))
    half[:, 40:] = 1.25
    both = StateAgent(input_filter="log-shading")
    for prev, (gain_gamma, smooth) in changes.items():
        for ag in (StateAgent(input_filter="log"), both):
            assert np.allclose(ag.input_vector(gain_gamma, prev), ag.input_vector(img, prev),
                               atol=1e-4)  # fmt: skip
        assert np.allclose(both.input_vector(smooth, prev), both.input_vector(img, prev),
                           atol=1e-4)  # fmt: skip
        assert not np.allclose(both.input_vector(lit(half), prev), both.input_vector(img, prev),
                               atol=1e-2)  # fmt: skip
        z = StateAgent(input_filter="log")
        assert not np.allclose(z.input_vector(smooth, prev), z.input_vector(img, prev), atol=1e-2)
    assert np.allclose(normalise(want.reshape(1, -1))[0],
                       StateAgent(window_filter="log-shading").input_vector(img, A)[:1200],
                       atol=1e-4)  # fmt: skip


def test_a_window_filter_survives_saving_the_model(tmp_path):
    from shoslif_sim.data import SampleBatch
    from shoslif_sim.registry import load_agent

    rng = np.random.default_rng(2)
    n = 24
    states = np.array([S, A] * (n // 2))
    b = SampleBatch(
        image=rng.integers(0, 256, (n, 60, 80)).astype(np.uint8),
        prev_state=states, state=states, heading_correction_deg=rng.uniform(-5, 5, n),
        speed_mps=np.full(n, 0.3), pose=np.zeros((n, 3)), world=np.full(n, "w"),
        episode=np.zeros(n, int), step=np.arange(n), t_s=np.arange(n) / 6.0,
    )  # fmt: skip
    ag = StateAgent(window_filter="gradient", leaf_size=4).fit(b)
    ag.save(tmp_path / "w.shoslif")
    again = load_agent(tmp_path / "w.shoslif")
    assert again.window_filter == "gradient"
    img = b.image[3]
    assert np.array_equal(again.input_vector(img, A), ag.input_vector(img, A))


def test_the_global_taper_weights_the_columns_of_the_global_view():
    """global_taper t: the normalised global view times 1 - t (1 - hann) over its columns,
    normalised again (a closed form); the attention windows are untouched; t outside [0, 1]
    is refused."""
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (60, 80)).astype(np.uint8)
    g = img.reshape(30, 2, 40, 2).mean(axis=(1, 3))
    z = (g - g.mean()) / g.std()
    hann = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(1, 41) / 41)
    plain = StateAgent(global_taper=0.0, turn_taper=None)  # untapered
    for t in (0.0, 0.5, 1.0):
        w = z * (1 - t * (1 - hann))[None, :]
        want = (w - w.mean()) / w.std()
        x = StateAgent(global_taper=t).input_vector(img, S)
        assert np.allclose(x[:1200], want.ravel(), atol=1e-5)
        assert np.array_equal(x[:2400], plain.input_vector(img, S)[:2400]) == (t == 0)
        assert np.array_equal(
            StateAgent(global_taper=t).input_vector(img, A), plain.input_vector(img, A)
        )
    # a dark door passing at the edge moves the tapered input far less than the plain one
    door = img.copy()
    door[:, :6] = 0
    moved = [
        np.linalg.norm(
            StateAgent(global_taper=t).input_vector(door, S)
            - StateAgent(global_taper=t).input_vector(img, S)
        )
        for t in (0, 1)
    ]
    assert moved[1] < 0.3 * moved[0]
    with pytest.raises(ValueError, match="global_taper"):
        StateAgent(global_taper=1.5).input_vector(img, S)
    # turn_taper: the taper after a turn state (L, LZ, R, RZ); in S it is global_taper's
    for turn in (2, 3, 4, 5):
        tt = StateAgent(global_taper=1.0, turn_taper=0.0)
        assert np.array_equal(tt.input_vector(img, turn)[:2400],
                              plain.input_vector(img, turn)[:2400])  # fmt: skip
        assert np.array_equal(tt.input_vector(img, S), StateAgent(global_taper=1.0)
                              .input_vector(img, S))  # fmt: skip
        half = StateAgent(global_taper=0.0, turn_taper=0.5).input_vector(img, turn)
        assert np.array_equal(half[:2400], StateAgent(global_taper=0.5).input_vector(img, S)
                              [:2400])  # fmt: skip
    with pytest.raises(ValueError, match="turn_taper"):
        StateAgent(turn_taper=-0.1).input_vector(img, S)


# ------------------------------------------------------------------ Oja and the SRPT
@pytest.mark.parametrize("update", ["oja", "ccipca"])
def test_stochastic_updates_converge_to_eighs_dominant_eigenvector(update):
    rng = np.random.default_rng(0)
    d = 20
    q, _ = np.linalg.qr(rng.normal(size=(d, d)))
    spectrum = np.array([9.0, 3.0] + [1.0] * (d - 2))  # a known spectrum
    C = q @ np.diag(spectrum) @ q.T
    X = rng.multivariate_normal(np.zeros(d), C, size=20000)
    t = SRPTRegressor(update=update, lr_c=2.0, lr_k0=10.0)
    t._init(d, 1)
    node = SNode(depth=0, sum=np.zeros(d))
    node.u = rng.normal(size=d)
    node.u /= np.linalg.norm(node.u)
    node.v = node.u.copy()
    for i in range(len(X)):
        node.sum = node.sum + X[i]
        node.samples.append(i)
        t._step(node, X[i], +1.0)
    e1 = np.linalg.eigh(C)[1][:, -1]
    assert abs(node.u @ e1) > 0.99
    # the learning rate meets Theorem 1: sum mu diverges, sum mu^2 converges
    k = np.arange(1, 10**6)
    mu = 2.0 / (k + 10.0)
    assert mu.sum() > 20 and (mu**2).sum() < 1.0


def test_srpt_keeps_every_sample_in_the_leaf_its_path_reaches():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(300, 30)) @ rng.normal(size=(30, 60))
    y = rng.normal(size=300)
    t = SRPTRegressor(leaf_size=6, k=1).fit(X, y)  # the single path
    assert t.stats()["depth"] >= 4
    for i in range(300):
        assert t.retrieve(X[i])[0][0] == i
    # children's lists partition their parent's (steps 1-5 of section 4.3)
    for n in t.nodes():
        if not n.is_leaf:
            assert set(n.samples) == set(n.left.samples) | set(n.right.samples)
            assert not set(n.left.samples) & set(n.right.samples)
            assert np.allclose(n.mean, X[n.samples].mean(0))


# ------------------------------------------------------------------ the agent
def test_agent_learns_drives_and_round_trips(tmp_path):
    import tempfile

    from shoslif_sim.experiments.collect import collect
    from shoslif_sim.experiments.datasets import open_dataset
    from shoslif_sim.registry import load_agent

    with tempfile.TemporaryDirectory() as d:
        collect("eb2_corner", 1, "continuous", f"{d}/ds", seed=3, spacing_m=0.1)
        b = open_dataset(f"{d}/ds").load()
    # the thesis's navigator (untapered: with chapter 4's taper, the defaults, a noise image
    # can correlate above the novelty threshold with the nearest of many samples)
    ag = StateAgent(tolerance_deg=3.0, state_weight=20.0, leaf_size=8, k=1, global_taper=0.0,
                    turn_taper=None)  # fmt: skip
    ag.fit(b)
    n_trans = int(np.sum(b.prev_state != b.state))
    # every frame is presented, plus up to transition_lag frames again after a transition;
    # some of them are discarded
    assert len(b) <= ag.tree_.n_seen_ <= len(b) + ag.transition_lag * n_trans
    assert 0 < ag.tree_.n_ < ag.tree_.n_seen_ and ag.transitions_.sum() == ag.tree_.n_
    tr = ag.transitions_
    assert tr[S, A] > 0 and tr[A, L] > 0  # the corner's transitions
    seen = np.zeros((6, 6), int)  # those of the teacher
    np.add.at(seen, (b.prev_state.astype(int), b.state.astype(int)), 1)
    assert np.all((tr > 0) <= (seen > 0)) and tr[S, L] == 0
    ag.reset_state()
    cmds = [ag.act(img) for img in b.image[:30]]
    assert all(c.speed_mps in (ag.nominal_speed_mps, ag.slow_speed_mps) for c in cmds)
    st = ag.introspect()
    assert st.state == S and not st.novel
    # far from everything learned: a novelty stop
    ag.reset_state()
    noise = np.random.default_rng(0).integers(0, 255, (60, 80)).astype(np.uint8)
    c = ag.act(noise)
    assert ag.introspect().novel and c == (0.0, 0.0)
    ag.save(tmp_path / "s.shoslif")
    again = load_agent(tmp_path / "s.shoslif")
    again.reset_state()
    ag.reset_state()
    assert [again.act(img) for img in b.image[:30]] == [ag.act(img) for img in b.image[:30]]
    assert np.array_equal(again.transitions_, ag.transitions_)


def test_shots_of_a_recent_transition_are_also_learned_with_the_old_state():
    """A fan shot within ``transition_lag`` frames of a transition is presented with the
    state before the transition too (the driving agent is still there); later, only once."""
    rng = np.random.default_rng(1)
    img = lambda: rng.integers(0, 255, (60, 80)).astype(np.uint8)  # noqa: E731
    ag = StateAgent(tolerance_deg=1.0, transition_lag=3)
    heading = iter(range(0, 1000, 10))  # every label differs: nothing is rejected
    assert ag.learn_drive_frame(img(), S, S, next(heading)) == 1
    assert ag.learn_drive_frame(img(), S, A, next(heading)) == 1  # the transition
    assert ag.learn_shot(img(), A, A, next(heading)) == 2  # with S and A
    assert ag.transitions_[S, A] == 2 and ag.transitions_[A, A] == 1
    for _ in range(3):  # the lag runs out
        ag.learn_drive_frame(img(), A, A, next(heading))
    assert ag.learn_shot(img(), A, A, next(heading)) == 1
    ag.end_drive()
    assert ag.learn_shot(img(), A, A, next(heading)) == 1


def test_without_the_lag_margin_an_answer_that_keeps_the_old_state_is_learned():
    """lag_margin=False: in a lag presentation (the frame again with the transition's old
    state as the previous state) an answer of the old state is a mistake to learn, though
    the old state is among the frame's near states; the frame's own presentation, and the
    other near states, keep the margin.  With the default the answer is forgiven."""
    rng = np.random.default_rng(7)
    first = rng.integers(0, 255, (60, 80), dtype=np.uint8)
    other = rng.integers(0, 255, (60, 80), dtype=np.uint8)
    again = np.clip(first.astype(int) + rng.integers(-3, 4, first.shape), 0, 255).astype(np.uint8)
    near = frozenset({S, A})  # within the margin of the S/A boundary

    def teach_three(lag_margin):
        ag = StateAgent(tolerance_deg=5.0, transition_lag=3, lag_margin=lag_margin)
        assert ag.learn_drive_frame(first, S, S, 0.0) == 1  # the straight's view, S -> S
        assert ag.learn_drive_frame(other, S, A, 30.0) == 1  # the transition's frame
        # the next frame, just past the boundary, looks like the straight's: presented with
        # A (answered within the margin: discarded) and again with S (the lag), whose
        # nearest is the straight's S -> S sample at 0 degrees
        n = ag.learn_drive_frame(again, A, A, 0.0, near_states=near)
        return n, ag.transitions_.copy(), ag

    n_kept, t_kept, _ = teach_three(True)
    n_strict, t_strict, ag = teach_three(False)
    assert (n_kept, n_strict) == (0, 1)
    assert t_kept[S, A] == 1 and t_strict[S, A] == 2  # the lag's S -> A sample
    assert np.array_equal(np.delete(t_kept, S, 0), np.delete(t_strict, S, 0))
    # the lag's sample now answers the straight-looking view from S with A
    _, _, state, heading = ag._answer(ag.input_vector(again, S))
    assert (state, heading) == (A, 0.0)
    # a drive frame's own presentation keeps the margin: the transition's frame, answered S
    # near the boundary, is discarded
    ag2 = StateAgent(tolerance_deg=5.0, lag_margin=False)
    assert ag2.learn_drive_frame(first, S, S, 0.0) == 1
    assert ag2.learn_drive_frame(again, S, A, 0.0, near_states=near) == 0
    # other near states stay near; the old state alone goes
    assert ag._lag_near(frozenset({S, A, L}), S) == frozenset({A, L})
    assert StateAgent()._lag_near(near, S) == near
    with pytest.raises(ValueError, match="lag_margin"):
        StateAgent(lag_margin="no").learn(first, S, S, 0.0)


def test_teach_refuses_an_unknown_intervention_rule():
    from shoslif_sim.experiments.teach import teach

    with pytest.raises(ValueError, match="intervention.mode"):
        teach(StateAgent(), "eb2_corner", {"rounds": 1, "intervention.mode": "sometimes"})


def test_a_state_across_a_near_boundary_is_not_a_mistake():
    """near_states: a retrieved sample whose state is one of them, with the heading within
    tolerance, rejects the frame; a state not among them, or a heading beyond tolerance,
    is learned as without them."""
    rng = np.random.default_rng(5)
    first = rng.integers(0, 255, (60, 80), dtype=np.uint8)
    again = np.clip(first.astype(int) + rng.integers(-3, 4, first.shape), 0, 255).astype(np.uint8)

    def second(state, heading, near):
        ag = StateAgent(tolerance_deg=5.0)
        assert ag.learn(first, S, A, 0.0)  # the view was learned as A
        return ag.learn(again, S, state, heading, near_states=near), ag.n_learned

    assert second(S, 2.0, frozenset({S, A})) == (False, 1)
    assert second(S, 2.0, frozenset()) == (True, 2)
    assert second(S, 2.0, frozenset({S, L})) == (True, 2)
    assert second(S, 9.0, frozenset({S, A})) == (True, 2)  # 9 degrees: beyond tolerance
    assert second(A, 2.0, frozenset()) == (False, 1)  # the same state: known, as ever


def test_teaching_gives_the_learner_the_states_near_each_frame(tiny_world_file):
    """transition_margin_m: the teacher's drive frames carry the route's states within the
    margin of their arc length, their fan shots the same; a learner round's frames too."""
    from types import SimpleNamespace

    from shoslif_sim.experiments.teach import InterventionSettings, SupervisedPilot, teach
    from shoslif_sim.worlds import load_layout

    class Near(StateAgent):
        def learn_frame(self, *args, kind="drive", near_states=(), **kw):
            self.got.append((kind, frozenset(near_states)))
            return super().learn_frame(*args, kind=kind, near_states=near_states, **kw)

    agent, record = Near(tolerance_deg=3.0), []
    agent.got = []
    settings = {"rounds": 0, "transition_margin_m": 1.0, "fan.turn_every_m": 0.5,
                "fan.turn_offsets_deg": [10.0], "fan.turn_shift_m": None}  # fmt: skip
    teach(agent, str(tiny_world_file), settings, seed=2, record=record)
    lay = load_layout(str(tiny_world_file))
    got = [g for g in agent.got if g[0] in ("drive", "shot")]
    assert [g[0] for g in got] == [f.kind for f in record]
    last = None
    for (kind, near), f in zip(got, record):
        if kind == "drive":
            s = lay.centre.project(*f.pose[:2]).s_m
            last = lay.states_near(s, 1.0)
        assert near == last  # a shot: its drive frame's
        assert kind == "shot" or f.state in near
    assert sum(len(n) > 1 for k, n in got if k == "drive") >= 10  # the boundaries' frames
    # a learner round
    pilot = SupervisedPilot(agent, InterventionSettings(mode="gap"), transition_margin_m=1.0)
    pilot.start(SimpleNamespace(layout=lay), {})
    agent.got = []
    z = lay.zones[0]
    info = {"s_m": z.s_approach - 0.5, "state": S, "teacher_correction_deg": 0.0,
            "teacher_speed_mps": 0.4}  # fmt: skip
    pilot.command(record[0].image, info, S)
    assert agent.got == [("correction", frozenset({S, A}))]


def test_a_stateless_learner_is_taught_without_recovery_frames_or_a_margin(tiny_world_file):
    """recover_every_m and transition_margin_m are about states: asked for a learner without
    states they are refused before anything is learned; their defaults are dropped for it
    (its result says so), while a state-based learner taught alike gets its recovery frames."""
    from shoslif_sim.experiments.teach import TeachingSettings, teach
    from shoslif_sim.registry import make_agent

    agent = make_agent("shoslif-incremental", {})
    for key, value in (("recover_every_m", 5.0), ("transition_margin_m", 1.0)):
        with pytest.raises(ValueError, match=key):
            teach(agent, str(tiny_world_file), {"rounds": 0, key: value})
    assert not hasattr(agent, "tree_")  # refused before learning anything
    d = TeachingSettings()
    assert d.recover_every_m and d.transition_margin_m  # the defaults have both
    plain = teach(agent, str(tiny_world_file), {"rounds": 0}, seed=2)
    assert plain["teaching"]["recover_every_m"] is None
    assert plain["teaching"]["transition_margin_m"] == 0.0
    assert plain["rounds"][0]["accepted_by_kind"]["recovery"] == 0
    stated = teach(StateAgent(tolerance_deg=3.0), str(tiny_world_file), {"rounds": 0}, seed=2)
    assert stated["teaching"]["recover_every_m"] == d.recover_every_m
    assert stated["teaching"]["transition_margin_m"] == d.transition_margin_m
    assert stated["rounds"][0]["accepted_by_kind"]["recovery"] >= 1


def test_recovery_frames_at_a_junction_passed_straight(tmp_path, tiny_world_file):
    """``recover_junction_every_m``: from the route's approach distance before a junction
    passed straight to its end, every so many metres, the teacher's frame is also presented
    with A as the previous state, labelled S; a junction the route turns at has none."""
    import copy

    from shoslif_sim.experiments.teach import teach
    from shoslif_sim.worlds import load_layout

    from .conftest import TINY_WORLD, write_world

    class Log(StateAgent):
        def learn_frame(self, image, prev_state, state, *args, kind="drive", **kw):
            self.got.append((kind, prev_state, state))
            return super().learn_frame(image, prev_state, state, *args, kind=kind, **kw)

    def recoveries(world):
        agent, record = Log(tolerance_deg=3.0), []
        agent.got = []
        settings = {"rounds": 0, "recover_every_m": None, "recover_junction_every_m": 0.5,
                    "fan.every_m": None, "fan.turn_every_m": None}  # fmt: skip
        teach(agent, str(world), settings, seed=2, record=record)
        lay = load_layout(str(world))
        drive_s = iter(lay.centre.project(*f.pose[:2]).s_m for f in record)
        out, s = [], None
        for kind, prev, state in agent.got:
            if kind == "drive":
                s = next(drive_s)
            else:
                assert kind == "recovery" and (prev, state) == (A, S)
                out.append(s)
        return lay, np.array(out)

    data = copy.deepcopy(TINY_WORLD)
    data["route"]["segments"][1]["junction"] = {"type": "X"}
    lay, got = recoveries(write_world(tmp_path, data))
    (z,) = lay.zones
    lo, hi = z.s_enter - lay.spec.route.approach_m, z.s_clear
    assert not z.turns and got.size and np.all((got >= lo - 0.15) & (got <= hi))
    steps = np.diff(got)
    assert np.all(steps >= 0.5 - 1e-9) and np.all(steps < 0.5 + 0.15)  # every 0.5 m
    assert got[0] < lo + 0.65 and got[-1] > hi - 0.65  # over the whole stretch
    assert recoveries(tiny_world_file)[1].size == 0  # an L: the route turns there


def _fanned(world, **settings):
    """The frames a teacher's lap of ``world`` presents with fan shots (straight fans of
    +-10 deg every 2 m and turn fans every 0.5 m unless ``settings`` say otherwise), and the
    teaching's result."""
    from shoslif_sim.experiments.teach import teach

    record: list = []
    fans = {"rounds": 0, "fan.every_m": 2.0, "fan.offsets_deg": (-10.0, 10.0)}
    fans["fan.turn_every_m"], fans["fan.turn_shift_m"] = 0.5, None  # at the robot's position
    res = teach(StateAgent(tolerance_deg=3.0), str(world), {**fans, **settings}, seed=2,
                record=record)  # fmt: skip
    return record, res


def test_fan_shots_are_the_views_at_the_offsets_with_the_teachers_labels(tiny_world_file):
    """Section 2.6.1's fan during a teaching drive: at each fan position, views at the given
    heading offsets from the corridor direction, each labelled as the teacher labels it."""
    from shoslif_sim.envs import Teacher
    from shoslif_sim.vocabulary import Pose2D
    from shoslif_sim.worlds import load_layout

    record, _ = _fanned(tiny_world_file, **{"fan.turn_offsets_deg": (-20.0, 20.0)})
    lay = load_layout(str(tiny_world_file))
    teacher = Teacher(lay)
    by_place: dict = {}
    for f in record:
        x, y, yaw = f.pose
        by_place.setdefault((round(x, 6), round(y, 6)), []).append(
            (yaw, f.state, f.heading_correction_deg)
        )
    fans = {k: v for k, v in by_place.items() if len(v) == 3}  # the drive frame + 2 shots
    turning = {k for k, v in fans.items() if v[0][1] != S}  # by the drive frame's state
    assert len(fans) - len(turning) >= 3 and len(turning) >= 2  # 8 m + 6 m; ~2 m of turn
    for (x, y), views in fans.items():
        path_yaw = lay.centre.project(x, y).path_yaw_rad
        offs = sorted(round(float(np.degrees(v[0] - path_yaw)), 3) for v in views[1:])
        assert offs == ([-20.0, 20.0] if (x, y) in turning else [-10.0, 10.0])
        for yaw, state, head in views[1:]:
            lab = teacher.label(Pose2D(x, y, yaw))
            assert (
                lab.heading_correction_deg == pytest.approx(head, abs=1e-3) and lab.state == state
            )


def _shifted_pair(record, proj, i, shift_m):
    """The heading offsets (degrees) of recorded frames i+1 and i+2 when they are a fan pair
    shot ``shift_m`` left and right of the centre line beside drive frame i (asserted: at its
    arc length); else None."""
    a, b = proj[i + 1], proj[i + 2]
    if abs(a.lateral_m - shift_m) >= 1e-6 or abs(b.lateral_m + shift_m) >= 1e-6:
        return None
    assert abs(a.s_m - b.s_m) < 1e-6 and abs(a.s_m - proj[i].s_m) < 1e-6
    return [
        float(np.degrees(record[j].pose[2] - p.path_yaw_rad)) for j, p in ((i + 1, a), (i + 2, b))
    ]


def test_shifted_turn_fans_are_the_views_beside_the_centre_line(tiny_world_file):
    """fan_turn_shift_m: each turn-fan view is taken from the centre-line point beside the
    robot moved that far to the left (negative: right), at its heading offset from the
    corridor direction, and labelled as the teacher labels that pose; straight fans stay at
    the robot's position unless fan_shift_m moves them."""
    from shoslif_sim.envs import Teacher
    from shoslif_sim.experiments.teach import teach
    from shoslif_sim.vocabulary import Pose2D
    from shoslif_sim.worlds import load_layout

    record, _ = _fanned(
        tiny_world_file, **{"fan.turn_offsets_deg": (10.0, -10.0), "fan.turn_shift_m": (0.2, -0.2)}
    )
    lay = load_layout(str(tiny_world_file))
    teacher = Teacher(lay)
    proj = [lay.centre.project(*f.pose[:2]) for f in record]
    turn_fans = straight_fans = 0
    for i in range(len(record) - 2):
        offs = _shifted_pair(record, proj, i, 0.2)
        if offs is not None:
            turn_fans += 1
            assert record[i].state != S  # fanned where the drive turns
            assert offs == pytest.approx([10.0, -10.0], abs=1e-4)
            for j in (i + 1, i + 2):
                lab = teacher.label(Pose2D(*record[j].pose))
                assert lab.state == record[j].state
                assert lab.heading_correction_deg == pytest.approx(
                    record[j].heading_correction_deg, abs=1e-3
                )
        elif record[i + 1].pose[:2] == record[i].pose[:2] == record[i + 2].pose[:2]:
            straight_fans += 1
            offs = [
                float(np.degrees(record[j].pose[2] - proj[j].path_yaw_rad)) for j in (i + 1, i + 2)
            ]
            assert sorted(offs) == pytest.approx([-10.0, 10.0], abs=1e-4)
    assert turn_fans >= 3 and straight_fans >= 3
    refused = {
        "turn_shift_m needs one shift per offset": {
            "fan.turn_every_m": 0.5,
            "fan.turn_offsets_deg": (10.0, -10.0),
            "fan.turn_shift_m": (0.2,),
        },
        "shift_m must be finite": {
            "fan.every_m": 2.0,
            "fan.offsets_deg": (10.0, -10.0),
            "fan.shift_m": (0.2, np.nan),
        },
    }
    for message, settings in refused.items():
        agent = StateAgent()
        with pytest.raises(ValueError, match=message):
            teach(agent, str(tiny_world_file), {"rounds": 0, **settings})
        assert agent.n_learned == 0  # refused before learning anything


def test_late_turn_shots_are_the_poses_of_a_robot_that_stopped_turning(tiny_world_file):
    """late_turn_shots: in a turn, for each lag d, the view from the pose a robot reaches when
    it drives straight on from the centre line d metres back; outside the turn's bend
    (lateral offset to the outside, heading behind the corridor's by the bend over d), labelled
    by the teacher with a correction into the turn; none on a straight; the robot is put back.
    In teaching, turn_lag_m adds them at the turn fans."""
    from shoslif_sim.envs import CorridorEnv, Teacher
    from shoslif_sim.experiments.rollout import Episode, TeacherPilot, late_turn_shots
    from shoslif_sim.experiments.teach import teach
    from shoslif_sim.vocabulary import Pose2D
    from shoslif_sim.worlds import load_layout
    from shoslif_sim.worlds.geometry import wrap_angle

    lay = load_layout(str(tiny_world_file))
    teacher = Teacher(lay)
    env = CorridorEnv(str(tiny_world_file))
    ep = Episode(env, TeacherPilot(None), seed=0)
    bends = straights = 0
    for _obs, info, prev, _ in ep:
        here = (info["x_m"], info["y_m"], info["yaw_rad"])
        shots = late_turn_shots(env, info, prev, (0.5, 1.0))
        s_m = lay.centre.project(here[0], here[1], s_hint=info["s_m"]).s_m
        turned = [
            float(np.degrees(wrap_angle(lay.centre.at(s_m)[2] - lay.centre.at(s_m - d)[2])))
            for d in (0.5, 1.0)
        ]
        if max(abs(t) for t in turned) < 1e-6:
            assert shots == []  # a straight: no shot
            straights += 1
            continue
        for f in shots:
            x, y, yaw = f.pose
            p = lay.centre.project(x, y, s_hint=s_m)
            bend = wrap_angle(p.path_yaw_rad - yaw)  # how far the corridor turned past it
            assert abs(np.degrees(bend)) >= 5.0
            assert np.sign(p.lateral_m) == -np.sign(bend)  # outside the bend
            lab = teacher.label(Pose2D(x, y, yaw), s_hint=info["s_m"])
            assert f.heading_correction_deg == pytest.approx(lab.heading_correction_deg)
            assert f.state == lab.state and f.prev_state == prev and f.kind == "shot"
            assert np.sign(f.heading_correction_deg) == np.sign(bend)  # into the turn
            bends += 1
        back = env.backend.teleport(Pose2D(*here)).pose  # unchanged by the shots
        assert back.as_tuple() == pytest.approx(here, abs=1e-6)
    env.close()
    assert bends >= 4 and straights >= 20
    # in teaching: the turn fans' views plus these; refused without turn fans or out of range
    base = {"fan.turn_offsets_deg": (10.0, -10.0)}
    without, res0 = _fanned(tiny_world_file, **base)
    with_lag, res1 = _fanned(tiny_world_file, **base, **{"fan.turn_lag_m": (0.5, 1.0)})
    extra = len(with_lag) - len(without)
    assert 4 <= extra <= 2 * sum(f.kind == "drive" and f.state != S for f in without)
    for message, settings in {
        "turn_lag_m has no effect without turn_every_m": {
            "fan.turn_every_m": None,
            "fan.turn_lag_m": (0.5,),
        },
        r"turn_lag_m must be in \(0, 5\]": {"fan.turn_every_m": 0.5, "fan.turn_lag_m": (-1.0,)},
    }.items():
        agent = StateAgent()
        with pytest.raises(ValueError, match=message):
            teach(agent, str(tiny_world_file), {"rounds": 0, **settings})
        assert agent.n_learned == 0


def test_shifted_straight_fans_are_the_views_beside_the_centre_line(tiny_world_file):
    """fan_shift_m: straight-fan views beside the centre line (0 m: on it), with the teacher's
    labels at those poses, in S only (the turn fans stay at the robot's position)."""
    from shoslif_sim.envs import Teacher
    from shoslif_sim.vocabulary import Pose2D
    from shoslif_sim.worlds import load_layout

    record, res = _fanned(
        tiny_world_file,
        **{
            "fan.offsets_deg": (25.0, -25.0),
            "fan.shift_m": (0.3, -0.3),
            "fan.turn_every_m": 1.0,
            "fan.turn_offsets_deg": (10.0, -10.0),
        },
    )
    assert res["teaching"]["fan"]["shift_m"] == [0.3, -0.3]
    lay = load_layout(str(tiny_world_file))
    teacher = Teacher(lay)
    proj = [lay.centre.project(*f.pose[:2]) for f in record]
    fans = 0
    for i in range(len(record) - 2):
        offs = _shifted_pair(record, proj, i, 0.3)
        if offs is not None:
            fans += 1
            assert record[i].state == S
            assert offs == pytest.approx([25.0, -25.0], abs=1e-4)
            for j in (i + 1, i + 2):
                lab = teacher.label(Pose2D(*record[j].pose))
                assert lab.heading_correction_deg == pytest.approx(
                    record[j].heading_correction_deg, abs=1e-3
                )
                # turned towards the near wall: the teacher turns it back hard
                assert np.sign(lab.heading_correction_deg) == -np.sign(offs[j - i - 1])
    assert fans >= 3


class _Logged(StateAgent):
    """A StateAgent that logs every sample presented to learn()."""

    def learn(self, image, prev_state, state, heading, near_states=(), context=(0.0, 0)):
        kept = super().learn(image, prev_state, state, heading, near_states, context)
        self.log.append(
            (
                np.array(image, copy=True),
                int(prev_state),
                int(state),
                float(heading),
                bool(kept),
            )
        )
        return kept


def test_recovery_frames_are_straight_views_presented_after_a(tiny_world_file):
    """recover_every_m: every so many metres of straight, the teacher's frame is presented once
    more with A as the previous state, labelled S with the frame's own heading; everything
    else presented is as without it (the tiny world's lap has no A -> S of its own)."""
    from shoslif_sim.experiments.teach import teach

    logs, records, agents = [], [], []
    for every_m in (None, 2.0):
        agent = _Logged(tolerance_deg=3.0)
        agent.log, record = [], []
        teach(
            agent,
            str(tiny_world_file),
            {
                "rounds": 0,
                "recover_every_m": every_m,
                "transition_margin_m": 0.0,
                "fan.every_m": None,
                "fan.turn_every_m": None,
            },  # fmt: skip
            seed=2,
            record=record,
        )
        logs.append(agent.log), records.append(record), agents.append(agent)
    plain, log = logs
    assert not any(p == A and st == S for _, p, st, _, _ in plain)
    assert agents[0].transitions_[A, S] == 0
    rec = [i for i, (_, p, st, _, _) in enumerate(log) if p == A and st == S]
    rest = [log[i] for i in range(len(log)) if i not in set(rec)]
    assert len(rest) == len(plain)
    for a, b in zip(rest, plain):
        assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4]
    record = records[1]
    straight = [r for r in record if r.prev_state == S and r.state == S]
    # 8 m and the last corridor's S part, one frame every 2 m
    assert 5 <= len(rec) <= len(straight) // 10
    xy = []
    for i in rec:
        img, _, _, head, _ = log[i]
        j = max(j for j in range(i) if log[j][1:3] == (S, S))  # the drive frame it repeats
        assert np.array_equal(img, log[j][0]) and head == log[j][3]
        # in between, at most that frame's presentation with a recent transition's old state
        assert all(np.array_equal(img, log[m][0]) for m in range(j, i))
        xy.append(next(r.pose[:2] for r in straight if np.array_equal(r.image, img)))
    gaps = np.hypot(*np.diff(np.array(xy), axis=0).T)
    assert gaps.min() >= 2.0 - 0.1  # at least every_m of driving apart
    assert agents[1].transitions_[A, S] == sum(log[i][4] for i in rec) >= 1


def test_fig_4_10_counts_arrivals_and_failures_at_corner_4(tmp_path):
    from types import SimpleNamespace

    from shoslif_sim.experiments.chapters.chapter4 import fig_4_10
    from shoslif_sim.worlds import load_layout

    lay = load_layout("eb3_loop")
    z = next(z for z in lay.zones if z.corner == 4)

    def drive(corners, fails):
        n = len(corners)
        return {
            "trace": {
                "x_m": np.full(n, z.center[0]),
                "y_m": np.full(n, z.center[1]),
                "corner": np.array(corners),
            },
            "failures": [{"corner": c, "pose": [z.center[0], z.center[1], 0.0]} for c in fails],
        }

    r = {
        "stateless_drive": drive([1, 1, 1], [1]),
        "state_drive": drive([3, 4, 4, 5, 6, 1, 2, 3, 4, 4], [4]),
    }
    res = fig_4_10(SimpleNamespace(run=r, out=tmp_path, layout=lay, world="eb3_loop"))
    assert res["stateless shoslif-mdf"] == {
        "arrivals_at_corner_4": 0,
        "failures_at_corner_4": 0,
        "failures": 1,
    }
    assert res["state-based shoslif-state"] == {
        "arrivals_at_corner_4": 2,
        "failures_at_corner_4": 1,
        "failures": 1,
    }
    assert (tmp_path / "fig_4_10.png").exists()


def test_a_model_with_parameters_of_another_version_is_a_clear_error(tmp_path):
    from shoslif_sim.io import ModelFormatError, from_params

    assert from_params(StateAgent, {"k": 4}, "m.shoslif").k == 4
    with pytest.raises(ModelFormatError, match=r"novelty_factor.*another version"):
        from_params(StateAgent, {"k": 4, "novelty_factor": 2.0}, "m.shoslif")


@pytest.mark.parametrize(
    "straight_tol,discard_by,leaf_size",
    [(None, "nearest", 10_000), (6.0, "nearest", 10_000), (None, "output", 8)],
)
def test_learn_or_discard_follows_the_nearest_learned_sample(straight_tol, discard_by, leaf_size):
    """Section 4.5's rule against a brute-force reference: a sample is discarded exactly when
    the nearest learned (I, s_{t-1}) has the same current state and a heading within tolerance
    (with ``straight_tolerance_deg``, a wider one when that state is S).  The tree's retrieval
    is exact with one leaf, and, with ``discard_by="output"`` (driving's k-path search), in a
    tree of many leaves when k is at least their number."""
    rng = np.random.default_rng(4)
    bases = rng.integers(0, 255, (12, 60, 80)).astype(np.float64)
    ag = StateAgent(
        tolerance_deg=3.0,
        leaf_size=leaf_size,
        k=4 if discard_by == "nearest" else 300,
        straight_tolerance_deg=straight_tol,
        discard_by=discard_by,
    )
    X, Y = [], []
    for _ in range(300):
        b = int(rng.integers(12))
        img = np.clip(bases[b] + rng.normal(0, 25, (60, 80)), 0, 255).astype(np.uint8)
        prev, state = int(rng.integers(3)), int(rng.integers(3))
        head = float(b * 2.0 + rng.normal(0, 2.5))
        x = ag.input_vector(img, prev)
        if X:
            j = int(np.argmin(((np.array(X) - x) ** 2).sum(1)))
            tol = straight_tol if (straight_tol is not None and state == 0) else 3.0
            expect = not (Y[j][0] == state and abs(Y[j][1] - head) <= tol)
        else:
            expect = True
        got = ag.learn(img, prev, state, head)
        assert got == expect
        if got:
            X.append(x)
            Y.append((state, head))
    assert len(X) == ag.tree_.n_ and ag.tree_.n_seen_ == 300
    assert 20 < len(X) < 280  # both branches of the rule were taken
    if leaf_size < 300:
        assert ag.tree_.stats()["leaves"] > 4  # the search did cross many leaves
    with pytest.raises(ValueError, match="discard_by must be"):
        StateAgent(discard_by="closest").learn(bases[0].astype(np.uint8), 0, 0, 0.0)


def test_retrieval_caches_never_go_stale():
    """Retrieval keeps node means, leaf blocks and the beam's matrix of means between calls;
    interleaving learning (splits, rebalancing, collapses) with retrieval must answer as a
    tree rebuilt from the same state, whose caches are empty."""
    rng = np.random.default_rng(3)
    X = rng.normal(size=(600, 12))
    X[:, :2] *= 4
    y = np.c_[np.sin(X[:, 0]), X[:, 1]]
    t = SRPTRegressor(leaf_size=6, k=4, tolerance=None, random_state=0)
    t._init(12, 2)
    t.single_output_ = False
    t.learn_one(X[0], y[0], force=True)
    queries = rng.normal(size=(20, 12)) * 2
    for i in range(1, len(X)):
        t.learn_one(X[i], y[i], force=True)
        for q in queries[:2]:  # fill the caches
            t.retrieve(q, 4)
        if i % 97 == 0 or i == len(X) - 1:
            fresh = SRPTRegressor.from_state(
                t.get_params(), t.state_arrays(), {"seen": t.n_seen_, "single_output": False}
            )
            for q in queries:
                for k in (1, 4, 9):
                    a, b = t.retrieve(q, k), fresh.retrieve(q, k)
                    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    # and the k = 1 answer is an exact search within its leaf
    idx, dist = t.retrieve(queries[0], 1)
    assert np.isclose(dist[0], np.linalg.norm(t.X_[idx[0]] - queries[0]))


@pytest.mark.parametrize("learn, presented", [("all", [0, 1, 2, 3, 4]), ("taken", [1, 2])])
def test_a_learner_round_presents_every_frame_or_only_those_the_teacher_takes(learn, presented):
    """``intervention.learn``: ``all`` presents every frame of the learner's drive (DAgger);
    ``taken`` only those on which the safety rule has the teacher drive (HG-DAgger), with
    the teacher's labels.  The rule takes at 0.35 m off the centre line and hands back
    below half of it."""
    from shoslif_sim.experiments.teach import InterventionSettings, SupervisedPilot
    from shoslif_sim.vocabulary import Command

    class Fake:
        def __init__(self):
            self.frames = []

        def reset_state(self):
            pass

        def act(self, obs):
            return Command(0.0, 0.4)

        def learn_frame(self, image, prev, state, heading, speed, kind):
            self.frames.append((image, prev, state, heading, kind))
            return 1

    agent = Fake()
    pilot = SupervisedPilot(agent, InterventionSettings(mode="safety", learn=learn))
    pilot.start(None, {})
    cmds = []
    for i, lateral in enumerate([0.0, 0.5, 0.2, 0.1, 0.0]):
        info = {"lateral_m": lateral, "heading_error_deg": 0.0, "state": S,
                "teacher_correction_deg": -10.0 * i, "teacher_speed_mps": 0.5}  # fmt: skip
        cmds.append(pilot.command(i, info, S))
    assert [f[0] for f in agent.frames] == presented
    assert all(f[3] == -10.0 * f[0] and f[4] == "correction" for f in agent.frames)
    assert pilot.accepted == len(presented) and pilot.interventions == 2
    assert [c.heading_correction_deg for c in cmds] == [0.0, -10.0, -20.0, 0.0, 0.0]


@pytest.mark.parametrize(
    "settings, cmds",
    [({}, [0, 30, 30, 30, 30]), ({"delay_frames": 2}, [0, 0, 0, 30, 30]),
     ({"defer": True}, [0, 0, 0, 0, 0])],
)  # fmt: skip
def test_a_deferred_learner_round_drives_with_the_model_it_started_with(settings, cmds):
    """``intervention.defer``: the learner's frames are learned after the round, in driving
    order, so every command of the round is the starting model's (DAgger's roll-out);
    ``delay_frames``: each frame is learned so many frames after it was seen; without
    either a frame learned at once is retrieved at the next, alike, frame, and the learner's
    commands become the teacher's label.  Every way, the round ends with the teacher's label
    learned once (the repeats discarded as known) and answered."""
    from shoslif_sim.experiments.teach import InterventionSettings, SupervisedPilot

    rng = np.random.default_rng(3)
    known, seen = (rng.integers(0, 255, (60, 80)).astype(np.uint8) for _ in range(2))
    agent = StateAgent()
    agent.learn(known, S, S, 0.0)  # the starting model: one sample, straight on
    pilot = SupervisedPilot(agent, InterventionSettings(mode="safety", **settings))
    pilot.start(None, {})
    info = {"lateral_m": 0.0, "heading_error_deg": 0.0, "state": S,
            "teacher_correction_deg": 30.0, "teacher_speed_mps": 0.4}  # fmt: skip
    got = [pilot.command(seen, info, S).heading_correction_deg for _ in range(5)]
    assert got == [float(c) for c in cmds]
    learned_in_round = cmds[-1] == 30
    assert agent.n_learned == 1 + learned_in_round and pilot.accepted == learned_in_round
    pilot.finish()
    assert agent.n_learned == 2 and pilot.accepted == 1 and not pilot.pending
    assert agent.answer([seen], [S])[1][0] == 30.0


@pytest.mark.parametrize("script", [[[0], [1, 0], [1, 1]], [[0], [1, 1], [0]]])
def test_teaching_stops_only_once_every_drive_alone_completes(tiny_world_file, monkeypatch,
                                                              script):  # fmt: skip
    """``check_drives``: after each round the learner drives alone, each drive with a seed
    of its own (all among ``learning_draws``), until one fails; the round counts as driven
    alone only when all of them complete, and teaching stops early only after such a round
    that was also unaided.  The drives' outcomes are scripted: which of them run, and when
    teaching stops, is what is tested."""
    from shoslif_sim.experiments import teach as teach_mod

    outcomes, seeds = iter([done for rnd in script for done in rnd]), []

    def scripted(agent, world, laps, seed, env_config=None):
        seeds.append(seed)
        done = next(outcomes)
        return {"laps_completed": done, "route_completion": 1.0 if done else 0.5,
                "failures": []}  # fmt: skip

    monkeypatch.setattr(teach_mod, "drive", scripted)
    res = teach_mod.teach(StateAgent(tolerance_deg=3.0), str(tiny_world_file),
                          {"rounds": 2, "check_drives": 2}, seed=4)  # fmt: skip
    rounds = res["rounds"]
    # a round's drives stop at the first failure
    assert [r["learner_drives"] for r in rounds] == [len(rnd) for rnd in script][: len(rounds)]
    assert seeds == [teach_mod.check_seed(4, r, j) for r, rnd in enumerate(script[: len(rounds)])
                     for j in range(len(rnd))]  # fmt: skip
    assert len(set(seeds)) == len(seeds) and set(seeds) <= teach_mod.learning_draws(4, 2, 2)
    alone = [all(rnd) and len(rnd) == 2 for rnd in script]
    assert [r["learner_completed"] for r in rounds] == alone[: len(rounds)]
    first = rounds[1]
    unaided = first["interventions"] == 0 or first["accepted"] == 0
    stop = first["learner_completed"] and unaided
    assert len(rounds) == (2 if stop else 3)
    assert res["learner_completed"] == rounds[-1]["learner_completed"]


@pytest.mark.parametrize("keep", [False, True])
def test_a_learner_state_within_the_margin_is_kept_and_only_the_heading_taught(keep):
    """``margin_keeps_state``: a learner-round frame where the learner's state (S) is not
    the teacher's (A) but is one the route has within the margin is learned with the
    learner's state and the teacher's heading; without it, with the teacher's state."""
    from shoslif_sim.experiments.teach import InterventionSettings, SupervisedPilot

    rng = np.random.default_rng(4)
    known = rng.integers(0, 255, (60, 80)).astype(np.uint8)
    seen = np.clip(known.astype(int) + rng.integers(-3, 4, known.shape), 0, 255)
    agent = StateAgent()
    agent.learn(known, S, S, 0.0)
    pilot = SupervisedPilot(agent, InterventionSettings(mode="safety"), 1.0, keep)
    pilot.start(None, {})
    pilot.near = lambda info: {"near_states": frozenset({S, A})}  # the route's, within 1 m
    info = {"lateral_m": 0.0, "heading_error_deg": 0.0, "state": A,
            "teacher_correction_deg": 30.0, "teacher_speed_mps": 0.4}  # fmt: skip
    pilot.command(seen.astype(np.uint8), info, S)
    assert agent.introspect().state == S and pilot.accepted == 1
    state, heading = agent.answer([seen.astype(np.uint8)], [S])
    assert heading[0] == 30.0 and state[0] == (S if keep else A)
    assert agent.transitions_[S, S if keep else A] == (2 if keep else 1)
    # a state outside the margin is the teacher's either way
    pilot.near = lambda info: {"near_states": frozenset({A})}
    other = rng.integers(0, 255, (60, 80)).astype(np.uint8)
    pilot.command(other, {**info, "teacher_correction_deg": -30.0}, S)
    assert agent.answer([other], [S])[0][0] == A


# ------------------------------------------------------------------ alignment
def _panorama(seed: int = 0, width: int = 140) -> np.ndarray:
    """A smooth random scene wider than one view: a view is 80 of its columns."""
    from scipy.ndimage import gaussian_filter

    g = gaussian_filter(np.random.default_rng(seed).random((60, width)), (1.5, 2.0))
    return (255 * (g - g.min()) / (g.max() - g.min())).astype(np.uint8)


@pytest.mark.parametrize("k", [-9, -4, 0, 3, 7])
def test_column_shift_finds_a_known_sideways_shift_under_gain_and_offset(k):
    from shoslif_sim.preprocess import bearing_strip, column_shift

    pano = _panorama().astype(np.float64)
    b = pano[:, 30:110]
    a = 0.6 * pano[:, 30 - k : 110 - k] + 40  # column c + k of a shows column c of b
    got = column_shift(bearing_strip(a)[0], bearing_strip(b)[0], 12)
    assert got == pytest.approx(k, abs=0.05)
    # beyond the search: the answer stays within it
    assert abs(column_shift(bearing_strip(a)[0], bearing_strip(b)[0], 2)) <= 2


def test_alignment_answers_the_samples_heading_less_the_views_turn():
    from shoslif_sim.state_agent import ALIGN_MAX_DEG

    pano = _panorama(1)
    view = pano[:, 30:110]
    plain, aligned = StateAgent(), StateAgent(align_fov_deg=120.0)
    for ag in (plain, aligned):
        ag.learn(view, S, S, 5.0)
    deg_per_col = 120.0 / 80
    for k in (-6, -2, 3, 8):
        # the scene moved k columns to the right: the robot looks k * 1.5 degrees to the left
        turned = pano[:, 30 - k : 110 - k]
        _, h_plain = plain.answer(turned[None], [S])
        _, h_al = aligned.answer(turned[None], [S])
        assert h_plain[0] == 5.0
        assert h_al[0] == pytest.approx(5.0 - k * deg_per_col, abs=0.15)
    # a turn beyond the search is answered at most ALIGN_MAX_DEG from the sample's heading
    _, h_far = aligned.answer(pano[:, 5:85][None], [S])  # 25 columns: 37.5 degrees
    assert abs(h_far[0] - 5.0) <= ALIGN_MAX_DEG + 1e-9
    with pytest.raises(ValueError, match="align_fov_deg"):
        StateAgent(align_fov_deg=-1.0).learn(view, S, S, 0.0)


def test_an_oracle_state_drive_retrieves_with_the_teachers_previous_state():
    from types import SimpleNamespace

    from shoslif_sim.experiments.drive import _TimedPilot, drive

    view = _panorama(4)[:, 30:110]
    ag = StateAgent()
    ag.learn(view, S, S, 2.0)
    ag.learn(view, A, R, -30.0)
    oracle, own = _TimedPilot(ag, oracle_state=True), _TimedPilot(ag)
    oracle.start(None, {})
    for prev, want_state, want_heading in ((A, R, -30.0), (S, S, 2.0), (A, R, -30.0)):
        cmd = oracle.command(view, {}, prev)
        assert ag.introspect().answer["predicted_state"] == want_state
        assert cmd.heading_correction_deg == want_heading
    own.start(None, {})  # its own state: S, whatever the teacher's
    assert own.command(view, {}, A).heading_correction_deg == 2.0
    with pytest.raises(ValueError, match="a state is 0 to 5"):
        ag.force_state(6)
    with pytest.raises(ValueError, match="has no states"):
        drive(SimpleNamespace(name="flat"), "square_road", oracle_state=True)


def test_alignment_decides_what_is_learned_and_round_trips(tmp_path):
    from shoslif_sim.io import ModelFormatError, load_model, save_model
    from shoslif_sim.registry import load_agent

    pano = _panorama(2)
    view = pano[:, 30:110]
    turned = pano[:, 24:104]  # 6 columns: 9 degrees to the left of the first view's pose
    plain = StateAgent(tolerance_deg=3.0)
    aligned = StateAgent(tolerance_deg=3.0, align_fov_deg=120.0)
    for ag in (plain, aligned):
        ag.learn(view, S, S, 0.0)
        ag.learn(turned, S, S, -9.0)  # the teacher's answer there
    # the plain agent answers 0 (9 degrees off: learned); the aligned one answers -9 (known)
    assert plain.tree_.n_ == 2 and aligned.tree_.n_ == 1
    aligned.learn(pano[:, 50:130], S, S, -20.0)  # answered about +18: learned, with its strip
    assert aligned.tree_.n_ == len(aligned.strips_) == 2
    path = tmp_path / "a.shoslif"
    aligned.save(path)
    again = load_agent(path)
    imgs = np.stack([pano[:, c : c + 80] for c in (20, 28, 33, 45, 52)])
    prev = [S] * len(imgs)
    assert np.array_equal(again.answer(imgs, prev)[1], aligned.answer(imgs, prev)[1])
    # alignment switched on for a model learned without it: a clear error, not a wrong answer
    plain.set_params(align_fov_deg=120.0)
    with pytest.raises(ValueError, match="learned without alignment"):
        plain.answer(imgs, prev)
    # a file whose strips do not match its samples is refused with one line
    header, arrays = load_model(path, aligned.kind())
    bad = tmp_path / "bad.shoslif"
    arrays = {**arrays, "strips": arrays["strips"][:1]}
    save_model(bad, aligned.kind(), header["params"], arrays, header["meta"])
    with pytest.raises(ModelFormatError, match="strips"):
        load_agent(bad)


def _pilot_commands(ag, views, turns_deg, ds_m, odometer=True, state=None):
    """The headings an agent's pilot commands for ``views``, the odometer giving ``ds_m`` and
    ``turns_deg`` before each frame (none without ``odometer``); with ``state``, the agent's
    state is forced to it before each frame."""
    import math

    from shoslif_sim.experiments.rollout import AgentPilot

    pilot = AgentPilot(ag)
    pilot.start(None, {})
    out = []
    for view, d in zip(views, turns_deg):
        if state is not None:
            ag.force_state(state)
        info = {"odometry_ds_m": ds_m, "odometry_dyaw_rad": math.radians(d)}
        out.append(pilot.command(view, info if odometer else {}, S).heading_correction_deg)
    return out


def test_a_samples_heading_is_turned_once_while_it_stays_the_nearest():
    """heading_once: in S, while the same sample stays the nearest, the command is its heading
    less what the odometer says was turned since it became the nearest (the pilot gives the
    odometer's motion from ``info``); another nearest sample starts again; in a turn state,
    without the option, or without an odometer, the sample's heading is the command."""
    pano = _panorama(2)
    straight, other = pano[:, 30:110], _panorama(7)[:, 30:110]

    def agent(**kw):
        ag = StateAgent(**kw)
        ag.learn(straight, S, S, 5.0)
        ag.learn(other, S, S, -6.0)  # beyond the tolerance of the first: learned
        ag.learn(straight, R, R, -20.0)
        return ag

    def commands(ag, views, turns_deg, odometer=True, state=None):
        return _pilot_commands(ag, views, turns_deg, 0.07, odometer, state)

    views = [straight] * 4 + [other, other, straight]
    turns = [0.0, 5.0, 2.0, -1.0, 4.0, 3.0, 9.0]  # the odometer's turn before each frame
    want = [5.0, 0.0, -2.0, -1.0, -6.0, -9.0, 5.0]  # 5 - 5, 5 - 7, 5 - 6; -6, -6 - 3; anew
    assert commands(agent(heading_once=True), views, turns) == pytest.approx(want)
    assert commands(agent(), views, turns) == [5.0] * 4 + [-6.0, -6.0, 5.0]
    assert commands(agent(heading_once=True), views, turns, odometer=False) == (
        [5.0] * 4 + [-6.0, -6.0, 5.0]
    )
    # in a turn state (R) the sample's heading is turned as often as it is retrieved
    in_r = commands(agent(heading_once=True), [straight] * 3, [0.0, 5.0, 5.0], state=R)
    assert in_r == [-20.0] * 3
    with pytest.raises(ValueError, match="heading_once"):
        agent(heading_once="yes").act(straight)


def test_the_straight_is_held_within_the_hold_of_the_runs_direction():
    """straight_hold_deg: in S, once the odometer has measured the corridor's direction (the
    mean heading of the run from 1 m after it began, over the last 4 m, once it covers 1 m),
    an S answer is limited so that the heading it asks for stays within the hold of it,
    computed here from the odometer's readings alone; before that, for an answer of another
    state, in another state, without the option or without an odometer, the sample's heading
    is the command."""
    from shoslif_sim.state_agent import HOLD_MIN_M, HOLD_SETTLE_M, HOLD_WINDOW_M

    pano = _panorama(2)
    straight, turn = pano[:, 30:110], _panorama(7)[:, 30:110]

    def agent(**kw):
        ag = StateAgent(**kw)
        ag.learn(straight, S, S, 6.0)  # an answer that turns left frame after frame
        ag.learn(turn, S, L, 30.0)
        ag.learn(straight, R, R, 6.0)  # the same answer in a turn state
        return ag

    ds = 0.1
    turns = [0.0] * 15 + [2.0, -1.0] * 5 + [6.0] * 10  # the odometer's turn before each frame

    def commands(ag, views, odometer=True, state=None):
        return _pilot_commands(ag, views, turns, ds, odometer, state)

    # the reference: the run begins at the first frame (in S from the start)
    want, run, odo, yaw, start = [], [], 0.0, 0.0, None
    for d in turns:
        odo, yaw = odo + ds, yaw + d
        start = odo if start is None else start
        if odo >= start + HOLD_SETTLE_M:
            run = [(m, y) for m, y in run + [(odo, yaw)] if m >= odo - HOLD_WINDOW_M]
        if run and run[-1][0] - run[0][0] >= HOLD_MIN_M:
            ref = sum(y for _, y in run) / len(run)
            want.append(min(max(6.0, ref - 4.0 - yaw), ref + 4.0 - yaw))
        else:
            want.append(6.0)
    got = commands(agent(straight_hold_deg=4.0), [straight] * len(turns))
    assert got == pytest.approx(want)
    assert min(got) < 0 < max(got) and got[:20] == [6.0] * 20  # held late, then pulled back
    views = [straight] * len(turns)
    assert commands(agent(), views) == [6.0] * len(turns)
    assert commands(agent(straight_hold_deg=4.0), views, odometer=False) == [6.0] * len(turns)
    in_r = commands(agent(straight_hold_deg=4.0), views, state=R)
    assert in_r == [6.0] * len(turns)
    # an answer of another state (the turn's) is not held
    mixed = commands(agent(straight_hold_deg=4.0), [straight] * 28 + [turn] * 2)
    assert mixed[28] == 30.0
    for bad in (-1.0, "4", 120.0, float("nan")):
        with pytest.raises(ValueError, match="straight_hold_deg"):
            agent(straight_hold_deg=bad).act(straight)


def test_the_straight_is_not_held_while_the_teacher_watches():
    """Teaching's rounds drive the learner without the hold (the teacher takes over), and the
    hold is back after them; a bad hold is refused before teaching starts."""
    view = _panorama(2)[:, 30:110]
    ag = StateAgent(straight_hold_deg=2.0)
    ag.learn(view, S, S, 6.0)

    def drive(n=40):
        return _pilot_commands(ag, [view] * n, [6.0] * n, 0.1)

    with ag.teacher_watching():
        assert drive() == [6.0] * 40
    assert ag.straight_hold_deg == 2.0 and min(drive()) < 6.0
    ag.set_params(straight_hold_deg=-3.0)
    with pytest.raises(ValueError, match="straight_hold_deg"):
        with ag.teacher_watching():
            pass
    assert ag.straight_hold_deg == -3.0

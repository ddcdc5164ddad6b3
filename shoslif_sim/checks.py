"""The agents' contract, checked: what every registered agent must do, in the spirit of
scikit-learn's ``parametrize_with_checks``.

``agent_checks()`` lists the checks; each is ``check(spec, tmp_dir)`` for an
:class:`~shoslif_sim.registry.AgentSpec` and raises ``AssertionError`` (or the error the agent
should not have raised) when the agent breaks the contract.  ``check_agent(spec)`` runs them
all.  The test suite runs every check over every registered agent, so a newly registered
agent is checked without anyone editing a list.

The data are synthetic and need no simulator (:func:`synthetic_samples`): corridor-like
images whose bright vanishing band moves with the heading to correct, a darker wall side in
the states that turn, six-state label sequences and the teacher's speed rule.  An agent with
``check_params`` (class attribute) is checked with those parameters (small budgets).
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .data import SampleBatch
from .io import ModelFormatError
from .protocols import FRAME_KINDS, Agent, Introspection, Introspective, OnlineLearner
from .registry import CAPABILITIES, AgentSpec, agent_spec, load_agent
from .vocabulary import IMAGE_SHAPE, N_STATES, STATE_CODES, Command, speed_for

MAX_HEADING_DEG = 180.0

# a route's label sequence: straights, then a turn's approach (A) and the turn
_ROUTE = ["S"] * 12 + ["A"] * 4 + ["L"] * 4 + ["S"] * 10 + ["A"] * 4 + ["R"] * 4 + ["S"] * 6


def synthetic_samples(n: int = 160, seed: int = 0, shape=IMAGE_SHAPE) -> SampleBatch:
    """``n`` frames of a synthetic teacher drive (see the module docstring), in driving order
    (one episode), with a seeded sensor noise."""
    rng = np.random.default_rng(seed)
    rows, cols = shape
    states = np.array([STATE_CODES[_ROUTE[i % len(_ROUTE)]] for i in range(n)])
    prev = np.concatenate([[states[0]], states[:-1]])
    heading = np.clip(np.cumsum(rng.normal(0, 2.0, n)) * 0.5, -15.0, 15.0)
    heading[states >= 2] += np.where(states[states >= 2] % 2 == 0, 1.0, -1.0) * 20.0
    speed = np.array([speed_for(s, h) for s, h in zip(states, heading)])
    c = np.arange(cols)[None, :]
    r = np.arange(rows)[:, None]
    images = np.empty((n, rows, cols), np.uint8)
    for i in range(n):
        centre = cols / 2 - heading[i] * cols / 90.0  # the band moves against the correction
        img = 80.0 + 120.0 * np.exp(-(((c - centre) / (cols / 10)) ** 2)) + 0.5 * r
        if states[i] != STATE_CODES["S"]:  # a wall ahead on the turn's side, darker
            side = c < cols / 3 if states[i] in (2, 3) else c > 2 * cols / 3
            img = np.where(side, img * 0.5, img)
        images[i] = np.clip(img + rng.normal(0, 3.0, img.shape), 0, 255).astype(np.uint8)
    return SampleBatch(
        image=images,
        prev_state=prev,
        state=states,
        heading_correction_deg=heading,
        speed_mps=speed,
        pose=np.stack([np.arange(n) * 0.1, np.zeros(n), np.zeros(n)], axis=1),
        world=np.full(n, "synthetic"),
        episode=np.zeros(n),
        step=np.arange(n),
        t_s=np.arange(n) / 6.0,
    )


def _fitted(spec: AgentSpec, samples: SampleBatch | None = None, **params):
    agent = spec.make(**{**spec.check_params, **params})
    out = agent.fit(synthetic_samples() if samples is None else samples)
    assert out is agent, f"{spec.name}.fit must return the agent itself"
    return agent


def _drive(agent, images) -> list[Command]:
    agent.reset_state()
    return [agent.act(img) for img in images]


# ------------------------------------------------------------------------------ the checks


def check_declared(spec: AgentSpec, tmp: Path) -> None:
    """Registered under its own name, with known capabilities, and an Agent by protocol; a
    learner that says it can be taught is an OnlineLearner."""
    agent = spec.make(**spec.check_params)
    assert spec.cls.name == spec.name and agent.name == spec.name
    assert spec.capabilities <= set(CAPABILITIES) and spec.learns_from, spec.capabilities
    assert spec.summary, f"{spec.name} has no summary"
    assert isinstance(agent, Agent), f"{spec.name} lacks a method of the Agent protocol"
    if "teaching" in spec.capabilities:
        assert isinstance(agent, OnlineLearner), f"{spec.name} can be taught but lacks a method"


def check_not_fitted(spec: AgentSpec, tmp: Path) -> None:
    """Acting or saving before learning anything is refused (a ValueError)."""
    agent = spec.make(**spec.check_params)
    img = synthetic_samples(4).image[0]
    for what, call in (("act", lambda: agent.act(img)), ("save", lambda: agent.save(tmp / "x"))):
        try:
            call()
        except ValueError:
            continue
        raise AssertionError(f"{spec.name}.{what} before fit must raise a ValueError")
    assert not (tmp / "x").exists()


def check_commands_in_range(spec: AgentSpec, tmp: Path) -> None:
    """Commands are Commands with finite values: |heading| <= 180 deg, speed between 0 and
    the fastest speed learned; and the agent learned the mapping (on held-out frames of the
    same drive its headings are closer to the teacher's than the mean heading is)."""
    data = synthetic_samples(200, seed=1)
    train, test = data[np.arange(0, 200, 2)], data[np.arange(1, 200, 2)]
    agent = _fitted(spec, train)
    cmds = _drive(agent, test.image)
    vmax = float(train.speed_mps.max())
    for c in cmds:
        assert isinstance(c, Command), f"{spec.name}.act returned {type(c).__name__}"
        h, v = c.heading_correction_deg, c.speed_mps
        assert math.isfinite(h) and math.isfinite(v), c
        assert abs(h) <= MAX_HEADING_DEG and 0.0 <= v <= vmax + 1e-6, c
    truth = test.heading_correction_deg.astype(np.float64)
    err = np.mean(np.abs(np.array([c.heading_correction_deg for c in cmds]) - truth))
    trivial = np.mean(np.abs(truth - train.heading_correction_deg.mean()))
    assert err < trivial, f"{spec.name}: heading error {err:.2f} deg, the mean's {trivial:.2f}"


def check_save_load_round_trip(spec: AgentSpec, tmp: Path) -> None:
    """A saved agent loads (by its own class and by the registry's loader) with the same
    parameters and drives the same commands; the file is written whole, nothing left beside
    it."""
    data = synthetic_samples()
    agent = _fitted(spec, data)
    path = tmp / "agent.model"
    agent.save(path)
    assert [p.name for p in tmp.iterdir()] == ["agent.model"], list(tmp.iterdir())
    for loaded in (spec.load(path), load_agent(path)):
        assert type(loaded) is type(agent)
        if hasattr(agent, "get_params"):
            a, b = loaded.get_params(), agent.get_params()
            listed = {k: (list(v) if isinstance(v, tuple) else v) for k, v in b.items()}
            assert a in (b, listed), (a, b)
        assert _drive(loaded, data.image[:40]) == _drive(agent, data.image[:40])


def check_seeded_determinism(spec: AgentSpec, tmp: Path) -> None:
    """The same parameters and samples give the same agent, bit for bit."""
    data = synthetic_samples(seed=2)
    a, b = _fitted(spec, data), _fitted(spec, data)
    assert _drive(a, data.image[:40]) == _drive(b, data.image[:40])


def check_refuses_bad_input(spec: AgentSpec, tmp: Path) -> None:
    """NaN, wrongly shaped and non-numeric images, an empty training set and truncated or
    foreign model files are refused with a ValueError (a ModelFormatError for the files)."""
    data = synthetic_samples()
    agent = _fitted(spec, data)
    nan = data.image[0].astype(np.float32)
    nan[3, 4] = np.nan
    bad_images = {
        "NaN": nan,
        "wrong shape": data.image[0][:, : data.image.shape[2] // 2],
        "strings": np.full(data.image.shape[1:], "x"),
    }
    for what, img in bad_images.items():
        try:
            agent.act(img)
        except ValueError:
            continue
        raise AssertionError(f"{spec.name}.act accepted an image with {what}")
    try:
        spec.make(**spec.check_params).fit(data[np.zeros(0, np.int64)])
    except ValueError:
        pass
    else:
        raise AssertionError(f"{spec.name}.fit accepted an empty set of samples")
    path = tmp / "agent.model"
    agent.save(path)
    blob = path.read_bytes()
    (tmp / "truncated.model").write_bytes(blob[: len(blob) // 2])
    (tmp / "text.model").write_text("not a model")
    for bad in ("truncated.model", "text.model"):
        try:
            spec.load(tmp / bad)
        except ModelFormatError:
            continue
        raise AssertionError(f"{spec.name}.load accepted {bad}")
    other = next(n for n in ("shoslif-mdf", "shoslif-mef") if n != spec.name)
    foreign = tmp / "foreign.model"
    _fitted(agent_spec(other), data).save(foreign)
    try:
        spec.load(foreign)
    except ModelFormatError:
        pass
    else:
        raise AssertionError(f"{spec.name}.load accepted a {other} model")


def check_reset_state(spec: AgentSpec, tmp: Path) -> None:
    """After ``reset_state`` a drive replays exactly; ``partial_fit`` returns the agent and it
    still drives."""
    data = synthetic_samples()
    agent = _fitted(spec, data[np.arange(120)])
    first = _drive(agent, data.image[:50])
    assert _drive(agent, data.image[:50]) == first
    more = synthetic_samples(40, seed=5)
    assert agent.partial_fit(more) is agent
    assert all(isinstance(c, Command) for c in _drive(agent, more.image[:10]))


def check_introspection(spec: AgentSpec, tmp: Path) -> None:
    """An introspective agent says what it thinks: a state of the vocabulary (or None), a
    novelty flag and a correlation in [-1, 1] when it has one."""
    agent = _fitted(spec)
    if not isinstance(agent, Introspective):
        return
    agent.reset_state()
    for img in synthetic_samples(20, seed=3).image:
        agent.act(img)
        st = agent.introspect()
        assert isinstance(st, Introspection)
        assert st.state is None or 0 <= st.state < N_STATES
        assert isinstance(st.novel, bool)
        assert st.correlation is None or -1.0 - 1e-9 <= st.correlation <= 1.0 + 1e-9


def check_online_learning(spec: AgentSpec, tmp: Path) -> None:
    """An on-line learner learns frame by frame: the first frame is learned, every frame is
    counted as seen, a frame already known is rejected, and an unknown kind is refused."""
    agent = spec.make(**spec.check_params)
    if not isinstance(agent, OnlineLearner):
        return
    data = synthetic_samples(60, seed=4)
    assert agent.n_learned == 0 and agent.n_seen == 0
    learned = []
    for i in range(len(data)):
        f = (data.image[i], int(data.prev_state[i]), int(data.state[i]))
        n = agent.learn_frame(
            *f,
            float(data.heading_correction_deg[i]),
            float(data.speed_mps[i]),
            kind=FRAME_KINDS[0],
        )
        assert isinstance(n, int) and n >= 0
        learned.append(n)
    assert learned[0] >= 1 and agent.n_learned == sum(learned) > 0
    assert agent.n_seen >= len(data)
    before = agent.n_learned
    again = agent.learn_frame(
        data.image[0],
        int(data.prev_state[0]),
        int(data.state[0]),
        float(data.heading_correction_deg[0]),
        float(data.speed_mps[0]),
        kind="correction",
    )
    assert again == 0 and agent.n_learned == before, "a frame it knows is rejected"
    agent.end_drive()
    cmd = agent.act(data.image[0])
    assert agent.correction_needed(cmd, cmd.heading_correction_deg, cmd.speed_mps) is False
    assert agent.correction_needed(cmd, cmd.heading_correction_deg + 90.0, cmd.speed_mps) is True
    noise = np.random.default_rng(0).integers(0, 256, data.image.shape[1:]).astype(np.uint8)
    with agent.teacher_watching():  # no novelty stops while the teacher watches
        agent.act(noise)
        assert not (isinstance(agent, Introspective) and agent.introspect().novel)
    try:
        agent.learn_frame(data.image[0], 0, 0, 0.0, 0.4, kind="dream")
    except ValueError:
        pass
    else:
        raise AssertionError(f"{spec.name}.learn_frame accepted the kind 'dream'")


CHECKS: tuple[Callable[[AgentSpec, Path], None], ...] = (
    check_declared,
    check_not_fitted,
    check_commands_in_range,
    check_save_load_round_trip,
    check_seeded_determinism,
    check_refuses_bad_input,
    check_reset_state,
    check_introspection,
    check_online_learning,
)


def agent_checks() -> tuple[Callable[[AgentSpec, Path], None], ...]:
    return CHECKS


def check_agent(spec: AgentSpec | str) -> None:
    """Run every check on one agent (a spec or a registered name)."""
    spec = agent_spec(spec) if isinstance(spec, str) else spec
    for check in CHECKS:
        with tempfile.TemporaryDirectory() as d:
            check(spec, Path(d))

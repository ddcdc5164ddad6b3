"""A learner's frames judged under other lightings (``intervention.relit_views``): the view a
backend's ``look`` shows, and what a learner round then presents."""

import numpy as np
import pybullet as p
import pytest

from shoslif_sim.envs.backends import MissingCapability
from shoslif_sim.envs.config import ConfigError
from shoslif_sim.experiments.teach import SupervisedPilot, TeachingSettings, teach
from shoslif_sim.state_agent import StateAgent
from shoslif_sim.vocabulary import Pose2D


@pytest.fixture(scope="module")
def env(tiny_env):
    return tiny_env


def test_look_shows_the_view_from_where_the_robot_is_and_moves_nothing(env):
    """``look`` under a relit light is, bit for bit, the view a teleport to the same pose
    shows in an episode of that lighting (no sensor noise here); and on a moving robot it
    leaves the base's position, orientation and velocity and the time as they were."""
    env.reset(seed=4)
    b = env.backend
    for _ in range(5):
        env.step(np.array([3.0, 0.4], np.float32))
    b.configure_episode(None)  # no noise, the world's light

    def body():
        pos, q = p.getBasePositionAndOrientation(b.robot, physicsClientId=b.client)
        v, w = p.getBaseVelocity(b.robot, physicsClientId=b.client)
        return pos, q, v, w, b._t_s

    moving = body()
    lit = env.draw_lighting(np.random.default_rng(5))
    b.relight(lit)
    b.look()
    b.relight(None)
    assert body() == moving and np.linalg.norm(moving[2]) > 0.05
    pose = Pose2D(*b.pose().as_tuple())
    b.teleport(pose)
    own = np.array(b.look())
    b.relight(lit)
    seen = np.array(b.look())
    b.relight(None)
    assert np.abs(own.astype(int) - seen).mean() > 1.0  # the lighting shows
    b.configure_episode(None, lighting=lit)
    assert np.array_equal(b.teleport(pose).image, seen)
    b.configure_episode(None)
    assert np.array_equal(b.teleport(pose).image, own)


class _Agent:
    """Enough of a learner for SupervisedPilot._relit_views."""

    def reset_state(self):
        pass


def test_the_relit_views_are_the_pose_under_each_drawn_lighting_and_the_light_comes_back(env):
    env.reset(seed=2)
    b = env.backend
    b.configure_episode(None)
    lits = [env.draw_lighting(np.random.default_rng(k)) for k in (1, 2, 3)]
    draws = iter(lits)
    settings = TeachingSettings.from_overrides({"intervention.relit_views": 3}).intervention
    pilot = SupervisedPilot(_Agent(), settings, lightings=lambda: next(draws))
    pilot.start(env, {})
    before, pose = b.lighting, b.pose()
    views = pilot._relit_views()
    assert len(views) == 3 and b.lighting == before and b.pose() == pose
    for view, lit in zip(views, lits, strict=True):
        b.relight(lit)
        assert np.array_equal(view, b.look())
    b.relight(None)
    assert not np.array_equal(views[0], views[1])
    off = SupervisedPilot(_Agent(), TeachingSettings().intervention)
    off.start(env, {})
    assert off._relit_views() == []
    with pytest.raises(ValueError, match="relit_views needs"):
        SupervisedPilot(_Agent(), settings).start(env, {})  # no lightings to draw from


def _learner_round(world, relit: int):
    """Teach with one learner round; every frame presented to the learner, with its labels."""
    agent = StateAgent(tolerance_deg=3.0)
    seen = []
    learn = agent.learn_frame

    def spy(image, prev, state, heading, speed, kind="drive", **kw):
        seen.append((kind, np.array(image, copy=True), prev, state, heading, speed))
        return learn(image, prev, state, heading, speed, kind=kind, **kw)

    agent.learn_frame = spy
    settings = {"rounds": 1, "fan.every_m": None, "fan.turn_every_m": None,
                "intervention.relit_views": relit}  # fmt: skip
    out = teach(agent, str(world), settings, seed=3)
    return out, [f for f in seen if f[0] == "correction"]


def test_a_learner_round_presents_each_frame_again_under_each_drawn_lighting(tiny_world_file):
    """With ``relit_views`` 2, the learner round presents every frame three times in a row
    with the same labels and previous state, the two more views under other lights; and
    teaching again gives the same presentations, bit for bit."""
    out, shown = _learner_round(tiny_world_file, 2)
    frames = out["rounds"][1]["frames"]
    assert frames > 10 and len(shown) == 3 * frames
    shifts, steps = [], []
    for i in range(0, len(shown), 3):
        first, *relit = shown[i : i + 3]
        for r in relit:
            assert r[2:] == first[2:]  # the frame's previous state and labels
            shifts.append(abs(r[1].mean() - first[1].mean()))
        if i + 3 < len(shown):  # the next frame, under the round's own light
            steps.append(abs(shown[i + 3][1].mean() - first[1].mean()))
    # another light moves a view's mean brightness by more than the noise or the next frame
    assert np.median(shifts) > 1.0 and np.median(shifts) > 5 * np.median(steps)
    _, again = _learner_round(tiny_world_file, 2)
    assert len(again) == len(shown)
    assert all(np.array_equal(a[1], b[1]) for a, b in zip(shown, again, strict=True))
    plain, shown0 = _learner_round(tiny_world_file, 0)
    assert len(shown0) == plain["rounds"][1]["frames"]


class _NoRelight:
    """The sim's backend without its relighting."""

    def __init__(self, backend):
        self._b = backend

    def __getattr__(self, name):
        if name in ("relight", "look"):
            raise AttributeError(name)
        return getattr(self._b, name)


def test_relit_views_need_a_backend_that_relights_and_a_count_in_range(
    tiny_world_file, monkeypatch
):
    for bad in (-1, 17, 1.5, "two"):
        with pytest.raises(ConfigError, match="relit_views"):
            TeachingSettings.from_overrides({"intervention.relit_views": bad})
    import shoslif_sim.experiments.teach as teach_module

    real = teach_module.CorridorEnv

    def env_without_relighting(*a, **kw):
        e = real(*a, **kw)
        e.backend = _NoRelight(e.backend)
        return e

    monkeypatch.setattr(teach_module, "CorridorEnv", env_without_relighting)
    with pytest.raises(MissingCapability, match="relit_views"):
        teach(StateAgent(), str(tiny_world_file), {"intervention.relit_views": 1})

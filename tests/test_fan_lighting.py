"""Fan shots under lightings of their own (``fan.lighting="each"``): the lighting draw, the
backend's relighting, and what teaching then presents."""

import math

import numpy as np
import pytest

from shoslif_sim.envs.backends import MissingCapability
from shoslif_sim.envs.backends.base import Lighting
from shoslif_sim.envs.config import ConfigError
from shoslif_sim.experiments.rollout import fan_shots, shot
from shoslif_sim.experiments.teach import TeachingSettings, teach
from shoslif_sim.state_agent import StateAgent
from shoslif_sim.vocabulary import Pose2D


@pytest.fixture(scope="module")
def env(tiny_env):
    return tiny_env


def _start(env) -> tuple[Pose2D, dict]:
    _, info = env.reset(seed=4)
    return Pose2D(info["x_m"], info["y_m"], info["yaw_rad"]), info


def test_a_lighting_draw_keeps_to_its_stated_ranges(env):
    """Tilt of at most 20 degrees from the world's light, lights 0.65-1.25 times as strong
    (capped at 1), exposure gain 0.85-1.15, offset +-10, gamma 0.9-1.1; and one generator
    state gives one lighting."""
    w = env.layout.spec.lighting
    base = np.asarray(w.direction, float) / np.linalg.norm(w.direction)
    tilts, scales = [], []
    for seed in range(40):
        lit = env.draw_lighting(np.random.default_rng(seed))
        assert lit == env.draw_lighting(np.random.default_rng(seed))
        d = np.asarray(lit.direction)
        tilt = math.degrees(math.acos(np.clip(d @ base / np.linalg.norm(d), -1, 1)))
        tilts.append(tilt)
        assert tilt <= 20.0 + 1e-9
        scale = lit.ambient / w.ambient
        if lit.ambient < 1.0 and lit.diffuse < 1.0:
            assert lit.diffuse / w.diffuse == pytest.approx(scale)
        scales.append(scale)
        assert 0.65 - 1e-9 <= scale <= 1.25 + 1e-9 and lit.specular == w.specular
        e = lit.exposure
        assert 0.85 <= e.gain <= 1.15 and -10 <= e.offset <= 10 and 0.9 <= e.gamma <= 1.1
    assert max(tilts) > 10.0 and max(scales) - min(scales) > 0.3  # the ranges are used


def test_relighting_shows_the_view_an_episode_of_that_lighting_shows(env):
    """A view after ``relight(L)`` is, bit for bit, the view of an episode configured with L
    (no sensor noise here), and ``relight(None)`` brings the episode's own light back."""
    b = env.backend
    pose, _ = _start(env)
    lit = env.draw_lighting(np.random.default_rng(9))
    b.configure_episode(None, lighting=lit)
    under_lit = np.array(b.teleport(pose).image)
    b.configure_episode(None)  # the world's light
    own = np.array(b.teleport(pose).image)
    assert np.abs(own.astype(int) - under_lit).mean() > 1.0  # the lighting shows
    b.relight(lit)
    assert np.array_equal(b.teleport(pose).image, under_lit)
    b.relight(None)
    assert np.array_equal(b.teleport(pose).image, own)


def test_a_shot_under_its_own_lighting_leaves_the_episodes_light(env):
    pose, info = _start(env)
    b = env.backend
    before = b.lighting
    lit = env.draw_lighting(np.random.default_rng(3))
    shot(env, pose, info, 0, lighting=lit)
    assert b.lighting == before
    frames = fan_shots(env, info, 0, (-10.0, 10.0), lightings=lambda: lit)
    assert len(frames) == 2 and b.lighting == before


class _TeleportOnly:
    """A backend that can teleport but not relight."""

    def __init__(self, backend):
        self._b = backend

    def teleport(self, pose):
        return self._b.teleport(pose)


def test_a_shot_under_a_lighting_needs_a_backend_that_relights(env):
    pose, info = _start(env)
    real = env.backend
    env.backend = _TeleportOnly(real)
    try:
        assert shot(env, pose, info, 0).image.shape  # the plain shot does not need it
        with pytest.raises(MissingCapability, match="relighting"):
            shot(env, pose, info, 0, lighting=Lighting())
    finally:
        env.backend = real


def test_an_unknown_fan_lighting_is_refused_by_name():
    with pytest.raises(ConfigError, match="fan.lighting"):
        TeachingSettings.from_overrides({"fan.lighting": "every"})
    assert TeachingSettings().fan.lighting == "lap"


def _taught(world, lighting):
    record: list = []
    settings = {"rounds": 0, "fan.every_m": 2.0, "fan.offsets_deg": (-10.0, 10.0),
                "fan.lighting": lighting}  # fmt: skip
    teach(StateAgent(tolerance_deg=3.0), str(world), settings, seed=2, record=record)
    return record


def test_each_fan_shot_is_taken_under_a_lighting_of_its_own(tiny_world_file):
    """With ``each`` the drive's frames are the lap's own (the episode's draws untouched) and
    the shots are taken at the same poses with the same labels, but each under another
    light; the whole is the same, bit for bit, when taught again."""
    lap = _taught(tiny_world_file, "lap")
    each = _taught(tiny_world_file, "each")
    assert len(lap) == len(each) and sum(f.kind == "shot" for f in lap) >= 8
    changed = []
    for a, b in zip(lap, each, strict=True):
        assert (a.kind, a.pose, a.state, a.heading_correction_deg) == (
            b.kind, b.pose, b.state, b.heading_correction_deg
        )  # fmt: skip
        if a.kind == "shot":
            changed.append(np.abs(a.image.astype(int) - b.image).mean())
        else:
            assert np.array_equal(a.image, b.image)
    assert min(changed) > 1.0  # every shot under another light
    again = _taught(tiny_world_file, "each")
    assert all(np.array_equal(a.image, b.image) for a, b in zip(each, again, strict=True))

"""CorridorEnv: Gymnasium's checker, determinism, refused actions, rewards, termination."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from shoslif_sim import envs
from shoslif_sim.envs import ConfigError, CorridorEnv, time_limit_steps
from shoslif_sim.vocabulary import Command, Pose2D

# The one warning check_env gives, by design: the action is the Command of DESIGN.md in
# physical units (degrees, m/s), not a normalised [-1, 1] box.
ALLOWED_WARNINGS = ("symmetric and normalized space",)


@pytest.mark.parametrize("env_id", envs.env_ids())
def test_every_registered_id_passes_check_env(env_id):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gym.make(env_id)
        try:
            check_env(env.unwrapped)
        finally:
            env.close()
    unexpected = [
        str(w.message) for w in caught if not any(a in str(w.message) for a in ALLOWED_WARNINGS)
    ]
    assert unexpected == []


def test_time_limits_come_from_registration():
    for world, env_id in envs.SHIPPED_IDS.items():
        assert gym.spec(env_id).max_episode_steps == time_limit_steps(world)
    assert time_limit_steps("eb3_loop") > 3 * 440 / 0.4 * 6 * 0.9


def _rollout(env, seed, n=200):
    obs, info = env.reset(seed=seed)
    out_obs, rewards, infos = [obs.copy()], [], [info]
    for i in range(n):
        a = np.array(
            [info["teacher_correction_deg"] + 3 * math.sin(i / 9), info["teacher_speed_mps"]],
            np.float32,
        )
        obs, r, term, trunc, info = env.step(a)
        out_obs.append(obs.copy())
        rewards.append(r)
        infos.append(info)
        if term or trunc:
            break
    return np.array(out_obs), np.array(rewards), infos


RANDOM = {
    "randomize": {"lighting": True, "textures": True, "passers_by": True, "texture_variants": 3}
}


def test_same_seed_same_rollout_bit_for_bit_and_different_seeds_differ():
    e1 = CorridorEnv("eb3_loop", RANDOM)
    e2 = CorridorEnv("eb3_loop", RANDOM)
    try:
        a = _rollout(e1, 11)
        b = _rollout(e1, 11)  # same env again
        c = _rollout(e2, 11)  # another instance (another physics client)
        d = _rollout(e2, 12)
        assert len(a[0]) == 201
        for x in (b, c):
            assert np.array_equal(a[0], x[0]) and np.array_equal(a[1], x[1]) and a[2] == x[2]
        assert not np.array_equal(a[0], d[0])
        assert a[2][0]["x_m"] != d[2][0]["x_m"]
    finally:
        e1.close()
        e2.close()


def test_randomisation_changes_the_view():
    env = CorridorEnv("eb2_corner", RANDOM)
    plain = CorridorEnv("eb2_corner", {"camera": {"noise_std": 0}})
    try:
        views = [env.reset(seed=s, options={"pose": (5.0, 0.0, 0.0)})[0] for s in range(4)]
        diffs = [np.abs(views[0].astype(int) - v).mean() for v in views[1:]]
        assert min(diffs) > 3  # lighting/textures really vary
        base = [plain.reset(seed=s, options={"pose": (5.0, 0.0, 0.0)})[0] for s in range(2)]
        assert np.array_equal(base[0], base[1])  # off: the same view
    finally:
        env.close()
        plain.close()


@pytest.mark.parametrize(
    "bad",
    [
        [float("nan"), 0.3],
        [0.0, float("-inf")],
        [1.0, 2.0, 3.0],
        "fast",
        [[0.0, 0.3]],
        ["1", "0.4"],
        [True, False],
    ],
)
def test_bad_actions_never_reach_the_physics(bad):
    env = CorridorEnv("eb2_corner")
    try:
        env.reset(seed=0)
        before = env.backend.pose()
        t_before = env._reading.t_s
        with pytest.raises(ValueError):
            env.step(bad)
        assert env.backend.pose() == before and env._reading.t_s == t_before
        env.step(np.array([0.0, 0.3], np.float32))  # still usable afterwards
    finally:
        env.close()


def test_a_closed_env_says_so():
    env = CorridorEnv("eb2_corner")
    env.reset(seed=0)
    env.close()
    for call in (lambda: env.step([0.0, 0.3]), lambda: env.reset(seed=0)):
        with pytest.raises(RuntimeError, match="closed"):
            call()
    env.close()  # idempotent


def test_out_of_range_actions_are_clipped_and_commands_accepted():
    env = CorridorEnv("eb2_corner")
    try:
        env.reset(seed=0)
        _, _, _, _, info = env.step(np.array([500.0, 9.0], np.float32))
        speed, _ = env.backend.base_speed()
        assert speed <= env.config.robot.max_speed_mps + 0.05
        env.step(Command(0.0, 0.3))
    finally:
        env.close()


def test_rewards_are_progress_minus_collision_and_collision_terminates():
    env = CorridorEnv("eb2_corner")
    try:
        _, info = env.reset(seed=0, options={"pose": Pose2D(3.0, 0.0, 0.0)})
        s0 = info["s_m"]
        total = 0.0
        for _ in range(12):
            _, r, term, trunc, info = env.step(np.array([0.0, 0.4], np.float32))
            assert r == pytest.approx(sum(info["rewards"].values()))
            total += info["rewards"]["progress"]
        assert total == pytest.approx(info["s_m"] - s0, abs=1e-6) and total > 0.5
        env.reset(seed=0, options={"pose": Pose2D(5.0, 0.0, math.pi / 2)})
        for _ in range(40):
            _, r, term, trunc, info = env.step(np.array([0.0, 0.4], np.float32))
            if term:
                break
        assert term and info["collided"] and not trunc
        assert info["rewards"]["collision"] == -env.config.reward.collision_penalty
    finally:
        env.close()


def test_info_and_render():
    env = CorridorEnv("eb3_loop", render_mode="rgb_array")
    try:
        obs, info = env.reset(seed=0)
        for key in (
            "x_m",
            "y_m",
            "yaw_rad",
            "s_m",
            "lateral_m",
            "heading_error_deg",
            "teacher_correction_deg",
            "teacher_speed_mps",
            "state",
            "prev_state",
            "junction",
            "junction_type",
            "corner",
            "distance_to_junction_m",
            "lap",
            "lap_progress",
            "route_progress_m",
            "rewards",
            "t_s",
        ):
            assert key in info
        assert info["junction_type"] == "T" and info["corner"] == 1
        frame = env.render()
        assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
        assert frame.shape[0] == 240 and frame.shape[1] > 240 + 300
    finally:
        env.close()


def test_bad_config_key_is_a_clear_error():
    with pytest.raises(ConfigError, match="did you mean 'camera.fov_deg'"):
        CorridorEnv("eb2_corner", {"camera": {"fovv_deg": 70}})
    with pytest.raises(ConfigError, match="camera.width_px"):
        CorridorEnv("eb2_corner", {"camera.width_px": -3})
    with pytest.raises(ValueError, match="render_mode"):
        CorridorEnv("eb2_corner", render_mode="human")


@pytest.mark.parametrize(
    "key", ["camera.near_m", "reward.progress_per_m", "robot.max_speed_mps", "physics.control_hz"]
)
@pytest.mark.parametrize("value", [float("inf"), float("nan"), float("-inf")])
def test_non_finite_settings_are_refused_by_name(key, value):
    from shoslif_sim.envs.config import EnvConfig

    with pytest.raises(ConfigError, match=f"{key}.*finite"):
        EnvConfig.from_overrides({key: value})


@pytest.mark.parametrize("kind", ["hybrid", "async"])
def test_vector_env_runs_two_workers(kind):
    venv = envs.make_vector_env("eb2_corner", 2, kind=kind)
    try:
        obs, info = venv.reset(seed=0)
        assert obs.shape == (2, 60, 80)
        obs, r, term, trunc, info = venv.step(np.array([[0.0, 0.4], [0.0, 0.4]], np.float32))
        assert r.shape == (2,) and info["x_m"].shape == (2,)
    finally:
        venv.close()


def test_vector_env_kind_is_checked():
    with pytest.raises(ValueError, match="kind must be 'hybrid' or 'async'"):
        envs.make_vector_env("eb2_corner", 2, kind="threads")


def _tiny_env(path):
    return CorridorEnv(str(path))


def _assert_same_infos(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for key in a:
        if isinstance(a[key], dict):
            _assert_same_infos(a[key], b[key])
        else:
            assert a[key].dtype == b[key].dtype, key
            assert np.array_equal(a[key], b[key]), key


@pytest.mark.parametrize("pin_cpus", [False, True])
def test_hybrid_vector_env_matches_sync_vector_env(tiny_world_file, pin_cpus):
    """Step for step the results of a SyncVectorEnv over the same envs: observations (from
    the worker's shared memory), rewards, flags, and every info with its mask; pinned or not,
    and this process gets its CPUs back on close."""
    import functools
    import os

    from shoslif_sim.envs.vector import HybridVectorEnv

    before = os.sched_getaffinity(0)
    fns = [functools.partial(_tiny_env, tiny_world_file) for _ in range(2)]
    hyb, ref = HybridVectorEnv(fns, pin_cpus=pin_cpus), gym.vector.SyncVectorEnv(fns)
    try:
        if pin_cpus and len(before) > 1:
            assert os.sched_getaffinity(0) == {min(before)}
        o1, i1 = hyb.reset(seed=3)
        o2, i2 = ref.reset(seed=3)
        assert np.array_equal(o1, o2)
        _assert_same_infos(i1, i2)
        rng = np.random.default_rng(0)
        dones, kept = 0, []
        for _ in range(160):  # long enough for episodes to end and autoreset
            a = np.stack([[rng.uniform(-8, 8), 0.5], [rng.uniform(-8, 8), 0.5]]).astype(np.float32)
            r1, r2 = hyb.step(a), ref.step(a)
            assert np.array_equal(r1[0], r2[0])
            kept.append((r1[0], r2[0]))
            for k in (1, 2, 3):
                assert np.array_equal(r1[k], r2[k])
            _assert_same_infos(r1[4], r2[4])
            dones += int(r1[2].sum() + r1[3].sum())
        assert dones >= 1
        # each step's observations are its own array, not a view of the shared buffer
        assert all(np.array_equal(x, y) for x, y in kept)
    finally:
        hyb.close()
        ref.close()
    assert os.sched_getaffinity(0) == before


@pytest.mark.parametrize("pin_cpus", [False, True])
def test_hybrid_vector_env_reports_a_dead_worker(tiny_world_file, pin_cpus):
    """A killed worker is a clear error, not a hang or a bare EOFError (also while the
    parent polls its pipe)."""
    import functools

    from shoslif_sim.envs.vector import HybridVectorEnv

    hyb = HybridVectorEnv(
        [functools.partial(_tiny_env, tiny_world_file) for _ in range(2)], pin_cpus=pin_cpus
    )
    try:
        hyb.reset(seed=0)
        hyb.procs[0].kill()
        hyb.procs[0].join(timeout=10)
        with pytest.raises(RuntimeError, match="process died"):
            hyb.step(np.zeros((2, 2), np.float32))
    finally:
        hyb.close()


# ------------------------------------------------------------------ a backend with the core only
class KinematicBackend:
    """A robot backend with nothing but the core protocol: a unicycle integrated from the
    commands (the differential drive's kinematics of DESIGN.md), a grey gradient as its
    camera image, a collision when it leaves the floor."""

    control_hz = 6.0

    def __init__(self, layout):
        self.layout, self.closed = layout, 0

    def _reading(self, collided=False):
        from shoslif_sim.envs.backends import Reading

        img = np.tile(np.linspace(40, 200, 80, dtype=np.uint8), (60, 1))
        return Reading(img, self.pose, collided, self.t_s)

    def reset(self, pose=None):
        self.pose, self.t_s = pose or self.layout.start, 0.0
        return self._reading()

    def apply(self, command):
        dt = 1.0 / self.control_hz
        p = self.pose
        w = np.clip(np.radians(command.heading_correction_deg) / dt, -np.pi / 4, np.pi / 4)
        yaw = p.yaw_rad + w * dt
        v = command.speed_mps
        self.pose = Pose2D(p.x_m + v * np.cos(yaw) * dt, p.y_m + v * np.sin(yaw) * dt, yaw)
        self.t_s += dt
        return self._reading(not self.layout.on_floor(self.pose.x_m, self.pose.y_m))

    def close(self):
        self.closed += 1


def test_the_env_drives_a_backend_that_has_only_the_core_protocol(tiny_world_file):
    from shoslif_sim.envs.backends import RobotBackend, Teleporting
    from shoslif_sim.experiments.rollout import Episode, TeacherPilot, fan_shots
    from shoslif_sim.worlds import load_layout

    lay = load_layout(str(tiny_world_file))
    backend = KinematicBackend(lay)
    assert isinstance(backend, RobotBackend) and not isinstance(backend, Teleporting)
    env = CorridorEnv(lay, backend=backend)
    ep = Episode(env, TeacherPilot(np.random.default_rng(0)), seed=0)
    r = ep.run()
    assert r.outcome == "goal" and r.steps > 20 and max(r.lateral_m) < 0.5
    # what needs a missing capability is refused by name
    with pytest.raises(ValueError, match="fan shots.*teleport.*KinematicBackend"):
        fan_shots(env, r.info, 0, (-10.0, 10.0))
    env.close()
    assert backend.closed == 1
    for key in ("lighting", "textures", "passers_by"):
        with pytest.raises(ConfigError, match=f"randomize.{key}.*per-episode randomisation"):
            CorridorEnv(lay, {f"randomize.{key}": True}, backend=KinematicBackend(lay))


def test_a_registered_backend_is_a_choice_of_the_env_and_of_drive(tiny_world_file):
    from shoslif_sim.envs.backends import backend_names, register_backend, unregister_backend
    from shoslif_sim.experiments.drive import drive
    from shoslif_sim.registry import make_agent

    register_backend("kinematic", lambda layout, config: KinematicBackend(layout))
    assert "kinematic" in backend_names()
    env = CorridorEnv(str(tiny_world_file), backend="kinematic")
    assert isinstance(env.backend, KinematicBackend)
    env.close()
    with pytest.raises(ValueError, match="unknown robot backend 'nowhere'"):
        CorridorEnv(str(tiny_world_file), backend="nowhere")
    from shoslif_sim.checks import synthetic_samples

    agent = make_agent("shoslif-mdf").fit(synthetic_samples())
    try:
        res = drive(agent, str(tiny_world_file), 1, backend="kinematic")
    finally:
        unregister_backend("kinematic")
    assert res["laps"] == 1 and res["steps"] >= 1
    assert "kinematic" not in backend_names()


class BlindBackend(KinematicBackend):
    """The same robot, but it reports no pose (as a real robot without localisation)."""

    def _reading(self, collided=False):
        r = super()._reading(collided)
        r.pose = None
        return r


def test_an_agent_drives_a_backend_that_reports_no_pose(tiny_world_file, tmp_path):
    """Without a pose there is no teacher label and no route progress: the env's info has
    the time, the collision flag and the step, and the driver still drives, to its time
    limit, and reports what it can."""
    from shoslif_sim.checks import synthetic_samples
    from shoslif_sim.envs.backends import register_backend, unregister_backend
    from shoslif_sim.experiments.drive import drive
    from shoslif_sim.registry import make_agent
    from shoslif_sim.worlds import load_layout

    env = CorridorEnv(
        str(tiny_world_file), backend=BlindBackend(load_layout(str(tiny_world_file)))
    )
    obs, info = env.reset(seed=0)
    assert set(info) == {"t_s", "collided", "goal_reached", "rewards", "step"}
    env.close()
    agent = make_agent("shoslif-mdf").fit(synthetic_samples())
    register_backend("blind", lambda layout, config: BlindBackend(layout))
    try:
        res = drive(
            agent, str(tiny_world_file), 1, backend="blind", trajectory_png=tmp_path / "t.png"
        )
    finally:
        unregister_backend("blind")
    assert res["laps_completed"] == 0 and res["failures"][0]["kind"] in ("time_limit", "collision")
    assert res["route_completion"] == 0.0 and res["mean_abs_lateral_m"] is None
    assert "trajectory_png" not in res  # no pose, no trajectory to draw


def test_stable_baselines3_trains_ppo_with_a_cnn_policy_on_the_env(tiny_world_file):
    """Image libraries take the grey observation with a channel axis through Gymnasium's own
    wrapper; SB3's checker then finds nothing to say about the observation, and PPO with
    CnnPolicy trains for a few hundred steps."""
    from gymnasium.wrappers import ReshapeObservation
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = ReshapeObservation(CorridorEnv(str(tiny_world_file)), (60, 80, 1))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env)
    said = [str(w.message) for w in caught]
    assert not [m for m in said if "bservation" in m or "unconventional" in m], said
    model = PPO("CnnPolicy", env, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=192)
    obs, _ = env.reset(seed=1)
    assert obs.shape == (60, 80, 1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action.astype(np.float32))
    env.close()


@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_only_an_env_that_renders_keeps_the_path_and_the_drawing_shows_it(render_mode):
    """The floor plan's trail is the path driven since the reset (x, y of every step); an env
    that does not render keeps nothing per step, so a long episode does not grow."""
    env = CorridorEnv("eb2_corner", render_mode=render_mode)
    try:
        _, info = env.reset(seed=0)
        xy = [(info["x_m"], info["y_m"])]
        for _ in range(40):
            _, _, _, _, info = env.step([info["teacher_correction_deg"], 0.4])
            xy.append((info["x_m"], info["y_m"]))
        kept = np.array(env._trail).reshape(-1, 2)
        if render_mode is None:
            assert len(kept) == 0 and env.render() is None
        else:
            assert np.array_equal(kept, np.array(xy))
            before = env.render()
            env._trail = type(env._trail)("d", kept[:1].ravel())  # the path gone: not drawn
            assert not np.array_equal(env.render(), before)
    finally:
        env.close()


def test_the_sims_odometer_follows_the_robots_motion(tiny_world_file):
    """info's odometry_ds_m / odometry_dyaw_rad: the wheel encoders' motion since the last
    step, against the true pose's."""
    env = CorridorEnv(str(tiny_world_file), {"laps": 1})
    _, info = env.reset(seed=0)
    assert "odometry_ds_m" not in info  # nothing driven yet
    poses, odo = [(info["x_m"], info["y_m"], info["yaw_rad"])], []
    for k in range(40):  # straight, then turning left at 20 degrees/s
        _, _, _, _, info = env.step([0.0 if k < 20 else 20.0 / 6, 0.3])
        poses.append((info["x_m"], info["y_m"], info["yaw_rad"]))
        odo.append((info["odometry_ds_m"], info["odometry_dyaw_rad"]))
    env.close()
    p, o = np.array(poses), np.array(odo)
    moved = np.hypot(*np.diff(p[:, :2], axis=0).T)
    turned = (np.diff(p[:, 2]) + np.pi) % (2 * np.pi) - np.pi
    assert o[:, 0].sum() == pytest.approx(moved.sum(), rel=0.03)
    assert abs(np.degrees(o[:20, 1].sum() - turned[:20].sum())) < 1.0
    # turning, the wheels slip: the encoders' turn is the body's to within a third
    assert o[20:, 1].sum() == pytest.approx(turned[20:].sum(), rel=0.33)
    assert turned[20:].sum() > np.radians(50)


def test_the_sims_sonar_ranges_are_the_distances_to_the_walls_by_ray_casting(tiny_world_file):
    """Each sensor's range is the nearest of its cone's three rays (its bearing and +-7.5
    degrees) from the base's edge to the corridor's walls: checked against the closed-form
    distance to the straight corridor's side walls (y = +-1.2 m), for the sensors whose rays
    all meet a side wall within the straight; and in info."""
    from shoslif_sim.vocabulary import BASE_WIDTH_M, SONAR_BEARINGS_DEG, SONAR_MAX_RANGE_M

    env = CorridorEnv(str(tiny_world_file))
    env.reset(seed=0)
    half_w, checked = 1.2, 0
    for pose in (Pose2D(3.0, 0.0, 0.0), Pose2D(4.0, 0.5, 0.3), Pose2D(3.5, -0.6, -0.5)):
        ranges = env.backend.teleport(pose).detail["sonar_m"]
        assert len(ranges) == 24 and all(0 < r <= SONAR_MAX_RANGE_M for r in ranges)
        for b, got in zip(SONAR_BEARINGS_DEG, ranges, strict=True):
            br = math.radians(b)
            edge = (BASE_WIDTH_M / 2) / max(abs(math.cos(br)), abs(math.sin(br)))
            hits = []
            for off in (-7.5, 0.0, 7.5):
                a = pose.yaw_rad + math.radians(b + off)
                if abs(math.sin(a)) < 1e-6:
                    break
                wall = half_w if math.sin(a) > 0 else -half_w
                t = (wall - pose.y_m) / math.sin(a)  # from the centre to the side wall
                x = pose.x_m + t * math.cos(a)
                if not 0.5 < x < 7.0 or t - edge > SONAR_MAX_RANGE_M:
                    break
                hits.append(t - edge)
            else:
                assert got == pytest.approx(min(hits), abs=0.011), (pose, b)
                checked += 1
    assert checked >= 24
    _, _, _, _, info = env.step(Command(0.0, 0.4))
    assert len(info["sonar_m"]) == 24 and min(info["sonar_m"]) < 1.2
    env.close()

"""The PyBullet backend: rates, drive kinematics and limits, collisions, camera, isolation."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from shoslif_sim.envs.backends.base import RobotBackend
from shoslif_sim.envs.backends.camera import view_matrix
from shoslif_sim.envs.backends.pybullet_backend import PyBulletBackend
from shoslif_sim.envs.config import (
    CameraConfig,
    ConfigError,
    EnvConfig,
    PhysicsConfig,
    RobotConfig,
)
from shoslif_sim.vocabulary import Command, Pose2D, as_command


@pytest.fixture(scope="module")
def backend(tiny_world_file):
    b = PyBulletBackend(str(tiny_world_file))
    yield b
    b.close()


def test_physics_rate_must_divide_the_control_rate(tiny_world_file):
    with pytest.raises(ValueError, match="whole multiple"):
        PhysicsConfig(control_hz=7.0, physics_hz=120.0)
    with pytest.raises(ConfigError, match="whole multiple"):
        EnvConfig.from_overrides({"physics.control_hz": 7})
    # a divisible pair is accepted and gives that many substeps
    b = PyBulletBackend(str(tiny_world_file), physics=PhysicsConfig(control_hz=5, physics_hz=100))
    try:
        assert b.substeps == 20 and b.control_hz == 5
    finally:
        b.close()


def test_satisfies_the_protocol_and_uses_direct_mode(backend):
    assert isinstance(backend, RobotBackend)
    info = p.getConnectionInfo(physicsClientId=backend.client)
    assert info["isConnected"] == 1 and info["connectionMethod"] == p.DIRECT


def test_command_to_wheel_speeds_is_the_differential_drive_of_design_md(backend):
    rc = backend.robot_cfg
    v, omega, left, right = backend.wheel_targets(Command(3.0, 0.4))
    assert omega == pytest.approx(math.radians(3.0) * backend.control_hz)
    assert left == pytest.approx((0.4 - omega * rc.wheel_base_m / 2) / rc.wheel_radius_m)
    assert right == pytest.approx((0.4 + omega * rc.wheel_base_m / 2) / rc.wheel_radius_m)
    _, omega, _, _ = backend.wheel_targets(Command(90.0, 0.4))  # clipped to the limit
    assert omega == pytest.approx(math.radians(rc.max_yaw_rate_dps))
    v, _, _, _ = backend.wheel_targets(Command(0.0, 5.0))
    assert v == rc.max_speed_mps


def test_the_robot_drives_at_the_commanded_speed_and_turn_rate(backend):
    backend.reset(Pose2D(0.5, 0.0, 0.0))
    for _ in range(12):  # 2 s at 0.4 m/s
        r = backend.apply(Command(0.0, 0.4))
    speed, yaw_rate = backend.base_speed()
    assert speed == pytest.approx(0.4, abs=0.02)
    assert abs(r.pose.y_m) < 0.05 and abs(r.pose.yaw_rad) < math.radians(2)
    assert r.pose.x_m == pytest.approx(0.5 + 0.4 * 2.0, abs=0.12)
    assert r.t_s == pytest.approx(2.0)
    # turning on the spot at the yaw-rate limit for 1 s
    backend.reset(Pose2D(0.5, 0.0, 0.0))
    for _ in range(6):
        r = backend.apply(Command(60.0, 0.0))
    lim = math.radians(backend.robot_cfg.max_yaw_rate_dps)
    assert r.pose.yaw_rad == pytest.approx(lim * 1.0, rel=0.15)
    assert math.hypot(r.pose.x_m - 0.5, r.pose.y_m) < 0.05


def test_driving_into_a_wall_is_reported_as_a_collision(backend):
    r = backend.reset(Pose2D(4.0, 0.0, math.pi / 2))  # facing the side wall, 1.2 m away
    assert not r.collided
    hit = False
    for _ in range(30):
        r = backend.apply(Command(0.0, 0.4))
        if r.collided:
            hit = True
            break
    assert hit
    # the body's edge is at the wall when the contact is first reported
    assert r.pose.y_m == pytest.approx(1.2 - 0.38, abs=0.08)


def test_camera_images(backend, tiny_world_file):
    r = backend.reset()
    assert r.image.shape == (60, 80) and r.image.dtype == np.uint8
    assert 20 < r.image.mean() < 235 and r.image.std() > 5  # a scene, not a blank
    colour = PyBulletBackend(str(tiny_world_file), camera=CameraConfig(color=True, noise_std=0))
    fish = PyBulletBackend(
        str(tiny_world_file), camera=CameraConfig(fisheye=True, fov_deg=120, noise_std=0)
    )
    plain = PyBulletBackend(str(tiny_world_file), camera=CameraConfig(noise_std=0))
    try:
        c = colour.reset().image
        assert c.shape == (60, 80, 3)
        assert np.abs(c[..., 0].astype(int) - c[..., 2]).mean() > 1  # really colour
        f, g = fish.reset().image, plain.reset().image
        assert f.shape == g.shape == (60, 80)
        assert np.abs(f.astype(int) - g).mean() > 5  # a different lens
        # noise-free rendering is deterministic
        assert np.array_equal(plain.reset().image, g)
    finally:
        for b in (colour, fish, plain):
            b.close()


def test_view_matrix_matches_pybullet():
    eye, fwd, up = (1.0, 2.0, 1.2), (0.9, 0.1, -0.2), (0.2, 0.0, 1.0)
    ours = view_matrix(eye, fwd, up)
    target = [e + f for e, f in zip(eye, fwd)]
    # pybullet orthogonalises 'up' the same way
    theirs = p.computeViewMatrix(eye, target, up)
    assert np.allclose(ours, theirs, atol=1e-5)


def test_two_backends_do_not_share_a_client(tiny_world_file):
    a = PyBulletBackend(str(tiny_world_file))
    b = PyBulletBackend(str(tiny_world_file))
    try:
        assert a.client != b.client
        a.reset(Pose2D(1.0, 0.0, 0.0))
        b.reset(Pose2D(1.0, 0.0, 0.0))
        for _ in range(6):
            a.apply(Command(0.0, 0.4))
        assert a.pose().x_m > 1.3 and b.pose().x_m == pytest.approx(1.0, abs=0.01)
    finally:
        a.close()
        b.close()
    a.close()  # idempotent
    assert a.client == -1


@pytest.mark.parametrize(
    "bad",
    [
        [float("nan"), 0.4],
        [0.0, float("inf")],
        [1.0],
        "left",
        [[1.0, 2.0]],
        None,
        ["1", "0.4"],  # strings that float() would take
        [True, False],  # booleans are not numbers here
        np.array([1, 0], bool),
        [1.0, "0.4"],
        Command(True, 0.4),
        Command("1", 0.4),
        ["x" * 10_000, 0.4],
    ],
)
def test_bad_commands_are_refused(bad):
    with pytest.raises(ValueError) as e:
        as_command(bad)
    assert len(str(e.value)) < 300  # one short line, whatever the input


@pytest.mark.parametrize("good", [[1, 0], np.array([1.5, 0.4], np.float32), (2.0, np.int64(0))])
def test_numbers_of_any_numeric_type_are_commands(good):
    assert as_command(good) == Command(float(good[0]), float(good[1]))


def test_robot_limits_are_validated():
    with pytest.raises(ValueError):
        RobotConfig(nominal_speed_mps=0.9, max_speed_mps=0.6)


@pytest.mark.parametrize("world", ["eb3_loop", "random:5"])
def test_every_wall_has_a_collision_box(world):
    """PyBullet keeps only 16 shapes of a compound; every floor-level wall must still be
    solid: a ray from 0.5 m inside each wall's midpoint towards it hits a wall body."""
    b = PyBulletBackend(world)
    try:
        walls = [w for w in b.layout.walls if w.z0_m < 1e-6]
        assert len(walls) > 16
        starts, ends = [], []
        for w in walls:
            mx, my = (w.p0[0] + w.p1[0]) / 2, (w.p0[1] + w.p1[1]) / 2
            nx, ny = w.normal
            starts.append([mx + nx * 0.5, my + ny * 0.5, 0.3])
            ends.append([mx - nx * 0.05, my - ny * 0.05, 0.3])
        hits = []
        for i in range(0, len(starts), 256):
            hits += p.rayTestBatch(
                starts[i : i + 256], ends[i : i + 256], physicsClientId=b.client
            )
        missed = [walls[i].p0 for i, h in enumerate(hits) if h[0] not in b.world.wall_bodies]
        assert missed == []
    finally:
        b.close()


def test_driving_into_the_end_of_a_branch_is_a_collision():
    """eb3_loop's corner-6 branch stub (its 20-somethingth wall) stops the robot."""
    b = PyBulletBackend("eb3_loop")
    try:
        b.reset(Pose2D(-66.2, -5.0, -math.pi / 2))
        for _ in range(120):  # 20 s at 0.4 m/s: 8 m, the cap at 4 m
            r = b.apply(Command(0.0, 0.4))
            if r.collided:
                break
        assert r.collided and -9.2 + 0.3 < r.pose.y_m < -7.5
    finally:
        b.close()


def _phase_shift_px(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Sub-pixel translation between two images (OpenCV's phase correlation, Hann window)."""
    import cv2

    win = cv2.createHanningWindow((a.shape[1], a.shape[0]), cv2.CV_64F)
    return cv2.phaseCorrelate(a.astype(np.float64), b.astype(np.float64), win)[0]


def test_the_fisheye_is_the_reference_renderer_within_tolerance():
    """The default fish-eye (two yawed renders) against one wide render (the reference): the
    same geometry (no shift, by phase correlation) and grey levels within the difference
    that the reference itself shows to its own 2x supersampled render (its aliasing).

    Phase correlation of one aliased 80 x 60 frame scatters by up to about 0.4 px (as much
    between the reference and its own supersampled render), so the shift is bounded on the
    mean over frames (0.15 px) and loosely per frame (0.5 px)."""
    kw = dict(fisheye=True, fov_deg=120, noise_std=0)
    new = PyBulletBackend("eb2_corner", camera=CameraConfig(**kw))
    ref = PyBulletBackend("eb2_corner", camera=CameraConfig(fisheye_renders=1, **kw))
    fine = PyBulletBackend(
        "eb2_corner", camera=CameraConfig(fisheye_renders=1, supersample=2, **kw)
    )
    try:
        assert len(new.camera.renders) == 2 and len(ref.camera.renders) == 1
        assert new.camera.render_px < 2 * new.camera.out_w * new.camera.out_h
        rng = np.random.default_rng(1)
        centre = new.layout.centre
        diffs, alias, shifts = [], [], []
        for s in np.linspace(0, centre.length_m, 12, endpoint=False):
            x, y, yaw = centre.at(float(s))
            d, dyaw = rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3)
            pose = Pose2D(x - d * math.sin(yaw), y + d * math.cos(yaw), yaw + dyaw)
            a, r, f = (b.teleport(pose).image.astype(int) for b in (new, ref, fine))
            diffs.append(np.abs(a - r))
            alias.append(np.abs(r - f).mean())
            shifts.append(_phase_shift_px(a, r))
        per_frame = [float(dd.mean()) for dd in diffs]
        # tolerance: a frame's mean |difference| at most 6 grey levels, at most 10 % of its
        # pixels more than 16 levels apart, and no shift
        assert max(per_frame) <= 6.0, per_frame
        assert max(float((dd > 16).mean()) for dd in diffs) <= 0.10
        shifts = np.array(shifts)
        assert np.hypot(*shifts.mean(axis=0)) <= 0.15, shifts
        assert np.hypot(shifts[:, 0], shifts[:, 1]).max() <= 0.5, shifts
        # and of the order of the reference's own aliasing
        assert np.mean(per_frame) <= 2.0 * np.mean(alias)
    finally:
        for b in (new, ref, fine):
            b.close()


def test_one_fisheye_render_is_the_reference_wide_render():
    """fisheye_renders=1 renders one pinhole centred on the axis, wide enough for the frame's
    corners (75 deg off axis for a 120 deg lens on a 4:3 frame) at the fish-eye's focal length."""
    from shoslif_sim.envs.backends.camera import CameraModel

    m = CameraModel(CameraConfig(fisheye=True, fov_deg=120, fisheye_renders=1))
    (r,) = m.renders
    f = 40 / math.radians(60)  # the fish-eye's focal length, pixels
    u, v = 39.5, 29.5  # the corner pixel's centre
    corner = math.hypot(u, v) / f  # rad off the axis
    half_w = math.tan(corner) * u / math.hypot(u, v) * f
    assert r.width_px == int(2 * math.ceil(half_w)) + 2 and r.yaw_rad == 0.0
    assert m.maps[0].min() >= 0 and m.maps[0].max() <= r.width_px - 1
    assert m.maps[1].min() >= 0 and m.maps[1].max() <= r.height_px - 1

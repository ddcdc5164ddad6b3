"""The simulated robot: a Labmate-like base with a mast camera in a PyBullet corridor world.

The backend owns its physics client (DIRECT unless a window is asked for) and passes
``physicsClientId`` on every call.  A control period is ``physics_hz / control_hz`` physics
steps (a whole number, refused otherwise) with the wheel velocity motors held at the targets
of the command, then one camera render.  The command becomes wheel speeds of a differential
drive (DESIGN.md): ``omega = radians(heading_correction_deg) / dt_s``, clipped to the yaw-rate
limit, and wheels at ``v -/+ omega * wheel_base_m / 2``.  A collision is a contact between the
robot and a wall (on a road world: the robot's centre off the road).
"""

from __future__ import annotations

import math
from importlib import resources

import numpy as np
import pybullet as p

from shoslif_sim.vocabulary import (
    BASE_WIDTH_M,
    SONAR_BEARINGS_DEG,
    SONAR_MAX_RANGE_M,
    Command,
    Pose2D,
    as_command,
)
from shoslif_sim.worlds import Layout, WorldSpec, load_layout
from shoslif_sim.worlds.builder import World, build, hide_collision_geometry

from ..config import CameraConfig, PhysicsConfig, RobotConfig
from .base import Lighting, Reading, body_speeds
from .camera import CameraModel
from .pybullet_people import PassersBy

AXLE_HEIGHT_M = 0.10
SETTLE_STEPS = 10


def configure_physics(cid: int, physics: PhysicsConfig) -> None:
    """A fresh simulation in client ``cid``: the time step, gravity and the solver."""
    p.resetSimulation(physicsClientId=cid)
    p.setTimeStep(1.0 / physics.physics_hz, physicsClientId=cid)
    p.setGravity(0, 0, -9.81, physicsClientId=cid)
    p.setPhysicsEngineParameter(
        numSolverIterations=physics.solver_iterations,
        deterministicOverlappingPairs=1,
        physicsClientId=cid,
    )


def load_robot(cid: int, layout: Layout) -> int:
    """The Labmate body at the route's start, on its axle."""
    start = layout.start
    return p.loadURDF(
        urdf_path(),
        [start.x_m, start.y_m, AXLE_HEIGHT_M],
        p.getQuaternionFromEuler([0, 0, start.yaw_rad]),
        flags=p.URDF_USE_INERTIA_FROM_FILE,
        physicsClientId=cid,
    )


def urdf_path() -> str:
    return str(resources.files("shoslif_sim.envs.backends") / "assets" / "labmate.urdf")


SONAR_CONE_DEG = 15.0  # each ultrasonic sensor's cone: the ring's spacing
SONAR_HEIGHT_M = 0.3  # above the floor: the walls and the passers-by, not the floor


def _edge_m(bearing_rad: float) -> float:
    """Distance from the base's centre to its edge (a BASE_WIDTH_M square) along a bearing."""
    return (BASE_WIDTH_M / 2) / max(abs(math.cos(bearing_rad)), abs(math.sin(bearing_rad)))


# the ring's rays in the body frame, computed once: three per sensor (its bearing and +-half
# the cone), each from just beyond the base's edge at its sensor's bearing
_SONAR_RAY_RAD = np.radians(
    [b + off for b in SONAR_BEARINGS_DEG for off in (-SONAR_CONE_DEG / 2, 0.0, SONAR_CONE_DEG / 2)]
)
_SONAR_EDGE_M = np.repeat([_edge_m(math.radians(b)) for b in SONAR_BEARINGS_DEG], 3)


class PyBulletBackend:
    """A :class:`~shoslif_sim.envs.backends.base.RobotBackend` in simulation, with every
    optional capability: ``teleport``, ``configure_episode`` and ``people_positions``."""

    pose_source = "ground truth"

    def __init__(
        self,
        world: str | WorldSpec | Layout,
        robot: RobotConfig | None = None,
        camera: CameraConfig | None = None,
        physics: PhysicsConfig | None = None,
        n_people: int | None = None,
    ):
        self.robot_cfg = robot or RobotConfig()
        self.camera_cfg = camera or CameraConfig()
        self.physics_cfg = physics or PhysicsConfig()
        ratio = self.physics_cfg.physics_hz / self.physics_cfg.control_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"physics_hz ({self.physics_cfg.physics_hz}) must be a whole multiple "
                f"of control_hz ({self.physics_cfg.control_hz})"
            )
        self.substeps = int(round(ratio))
        self.control_hz = float(self.physics_cfg.control_hz)
        self.dt_s = 1.0 / self.control_hz
        self.layout = world if isinstance(world, Layout) else load_layout(world)
        self.camera = CameraModel(self.camera_cfg)
        self.client = -1
        self.client = p.connect(p.GUI if self.physics_cfg.gui else p.DIRECT)
        if self.client < 0:
            raise RuntimeError("could not connect to a PyBullet physics server")
        try:
            self._setup(n_people)
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ set-up
    def _setup(self, n_people: int | None) -> None:
        cid = self.client
        configure_physics(cid, self.physics_cfg)
        self.world: World = build(self.layout, cid, n_people=n_people)
        self.robot = load_robot(cid, self.layout)
        names = {
            p.getJointInfo(self.robot, j, physicsClientId=cid)[1].decode(): j
            for j in range(p.getNumJoints(self.robot, physicsClientId=cid))
        }
        self.wheels = [names["left_wheel"], names["right_wheel"]]
        self.casters = [names["caster_front_mount"], names["caster_back_mount"]]
        for j in self.casters:
            p.changeDynamics(
                self.robot,
                j,
                lateralFriction=0.0,
                rollingFriction=0.0,
                spinningFriction=0.0,
                physicsClientId=cid,
            )
        for j in self.wheels:
            p.changeDynamics(self.robot, j, lateralFriction=1.0, physicsClientId=cid)
        for j in self.wheels + self.casters:  # links with no visual shape
            hide_collision_geometry(self.robot, cid, j)
        self.people = PassersBy(self.world)
        self.lighting = Lighting(
            tuple(self.layout.spec.lighting.direction),
            self.layout.spec.lighting.ambient,
            self.layout.spec.lighting.diffuse,
            self.layout.spec.lighting.specular,
        )
        self._noise_rng: np.random.Generator | None = None
        self._people_rng: np.random.Generator | None = None
        self._t_s = 0.0
        self._s_hint = 0.0
        self._base_lighting = self._episode_lighting = self.lighting

    # ------------------------------------------------------------------ episode
    def configure_episode(
        self,
        rng: np.random.Generator | None = None,
        *,
        lighting: Lighting | None = None,
        texture_variant: int = 0,
        passers_by: bool = False,
    ) -> None:
        """Appearance of the next episode; ``rng`` drives the sensor noise and the people."""
        self.lighting = self._episode_lighting = lighting or self._base_lighting
        self.world.set_texture_variant(int(texture_variant))
        self._noise_rng = rng
        self._people_rng = rng if passers_by else None

    def relight(self, lighting: Lighting | None) -> None:
        """The light of the next views (``None``: the episode's, as ``configure_episode`` set
        it); noise and passers-by go on as they were."""
        self.lighting = lighting or self._episode_lighting

    def look(self) -> np.ndarray:
        """The camera's image from the robot's pose now, under the current light; nothing
        moves (the physics is not stepped, the robot not placed)."""
        return self.render_camera()

    def reset(self, pose: Pose2D | None = None) -> Reading:
        """Put the robot at ``pose`` (default: the route's start), at rest, and look."""
        pose = pose or self.layout.start
        self._place(pose)
        for _ in range(SETTLE_STEPS):  # let the wheels settle onto the floor
            self._hold(0.0, 0.0)
            p.stepSimulation(physicsClientId=self.client)
        self._t_s = 0.0
        proj = self.layout.centre.project(pose.x_m, pose.y_m)
        self._s_hint = proj.s_m
        self.people.reset(self._people_rng, proj.s_m)
        self._wheels_rad = self._wheel_angles()  # the encoders count from here
        return self._reading(collided=self._contact())

    def teleport(self, pose: Pose2D) -> Reading:
        """Place the robot without resetting time or the people (for the fan protocol)."""
        self._place(pose)
        self._hold(0.0, 0.0)
        self._wheels_rad = self._wheel_angles()  # a teleport is not driven
        return self._reading(collided=False)

    def people_positions(self) -> np.ndarray:
        """(n, 2) positions of the active passers-by (empty when they are parked)."""
        return self.people.positions()

    def _place(self, pose: Pose2D) -> None:
        cid = self.client
        p.resetBasePositionAndOrientation(
            self.robot,
            [pose.x_m, pose.y_m, AXLE_HEIGHT_M],
            p.getQuaternionFromEuler([0, 0, pose.yaw_rad]),
            physicsClientId=cid,
        )
        p.resetBaseVelocity(self.robot, [0, 0, 0], [0, 0, 0], physicsClientId=cid)
        for j in self.wheels:
            p.resetJointState(self.robot, j, 0.0, 0.0, physicsClientId=cid)

    def _hold(self, left: float, right: float) -> None:
        f = self.robot_cfg.max_wheel_torque_nm
        p.setJointMotorControlArray(
            self.robot,
            self.wheels,
            p.VELOCITY_CONTROL,
            targetVelocities=[left, right],
            forces=[f, f],
            physicsClientId=self.client,
        )

    def wheel_targets(self, command: Command) -> tuple[float, float, float, float]:
        """(v, omega, left, right): the command as body and wheel speeds, within the limits."""
        rc = self.robot_cfg
        v, omega = body_speeds(command, rc, self.dt_s)
        left = (v - omega * rc.wheel_base_m / 2) / rc.wheel_radius_m
        right = (v + omega * rc.wheel_base_m / 2) / rc.wheel_radius_m
        return v, omega, left, right

    def apply(self, command: Command) -> Reading:
        """One control period: hold the wheel speeds of ``command``, step, look."""
        command = as_command(command)
        _, _, left, right = self.wheel_targets(command)
        self._hold(left, right)
        for _ in range(self.substeps):
            p.stepSimulation(physicsClientId=self.client)
        self._t_s += self.dt_s
        pos, q = p.getBasePositionAndOrientation(self.robot, physicsClientId=self.client)
        pose = self._pose(pos, q)
        collided = self._contact(pose)
        if self.people.active:
            proj = self.layout.centre.project(pose.x_m, pose.y_m, s_hint=self._s_hint)
            self._s_hint = proj.s_m
            self.people.step(self.dt_s, proj.s_m, proj.lateral_m)
        detail = {"odometry": self._odometry(), "sonar_m": self.sonar(pose)}
        return Reading(self.render_camera(pos, q), pose, bool(collided), self._t_s, detail)

    def sonar(self, pose: Pose2D | None = None) -> tuple[float, ...]:
        """The ring of ultrasonic sensors (``vocabulary.SONAR_BEARINGS_DEG``): each one's range (m)
        from the base's edge to the nearest wall or passer-by within its cone (three rays,
        the middle and +-half the spacing), at most ``SONAR_MAX_RANGE_M``, to the
        centimetre.  Deterministic: it draws no noise, so the camera's noise and every drive's
        draws are the same with it or without."""
        pose = pose or self.pose()
        a = pose.yaw_rad + _SONAR_RAY_RAD
        c, s_ = np.cos(a), np.sin(a)
        z = np.full(a.shape, SONAR_HEIGHT_M)

        def points(r):
            return np.column_stack((pose.x_m + r * c, pose.y_m + r * s_, z)).tolist()

        hits = p.rayTestBatch(
            points(_SONAR_EDGE_M + 0.005),
            points(_SONAR_EDGE_M + SONAR_MAX_RANGE_M),
            physicsClientId=self.client,
        )
        ranges = np.array(
            [0.005 + (SONAR_MAX_RANGE_M - 0.005) * h[2] if h[0] >= 0 else SONAR_MAX_RANGE_M
             for h in hits]
        )  # fmt: skip
        return tuple(round(float(r), 2) for r in ranges.reshape(-1, 3).min(axis=1))

    def _wheel_angles(self) -> tuple[float, float]:
        """The left and right wheels' angles (rad): the encoders."""
        cid = self.client
        return tuple(float(p.getJointState(self.robot, j, physicsClientId=cid)[0])
                     for j in self.wheels)  # fmt: skip

    def _odometry(self) -> tuple[float, float]:
        """Wheel odometry since the last reading: (distance m, change of heading rad), from
        the wheels' turns at the configured radius and base, as the robot's encoders give it
        (wheel slip included)."""
        rc = self.robot_cfg
        (l0, r0), (l1, r1) = self._wheels_rad, self._wheel_angles()
        self._wheels_rad = (l1, r1)
        dl, dr = (l1 - l0) * rc.wheel_radius_m, (r1 - r0) * rc.wheel_radius_m
        return (dl + dr) / 2, (dr - dl) / rc.wheel_base_m

    def _contact(self, pose: Pose2D | None = None) -> bool:
        if self.layout.spec.surface == "road":
            pose = pose or self.pose()
            return not self.layout.on_floor(pose.x_m, pose.y_m)
        walls = self.world.wall_bodies
        if not walls:
            return False
        return any(
            c[2] in walls for c in p.getContactPoints(self.robot, physicsClientId=self.client)
        )

    @staticmethod
    def _pose(pos, q) -> Pose2D:
        # yaw of a quaternion (x, y, z, w)
        x, y, z, w = q
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        return Pose2D(pos[0], pos[1], yaw)

    def pose(self) -> Pose2D:
        pos, q = p.getBasePositionAndOrientation(self.robot, physicsClientId=self.client)
        return self._pose(pos, q)

    def base_speed(self) -> tuple[float, float]:
        """Forward speed (m/s) and yaw rate (rad/s) of the base."""
        lin, ang = p.getBaseVelocity(self.robot, physicsClientId=self.client)
        yaw = self.pose().yaw_rad
        return lin[0] * math.cos(yaw) + lin[1] * math.sin(yaw), ang[2]

    # ------------------------------------------------------------------ camera
    def render_camera(self, pos=None, q=None) -> np.ndarray:
        """The camera's image from the robot's current pose (or the base pose given)."""
        cid = self.client
        if pos is None:
            pos, q = p.getBasePositionAndOrientation(self.robot, physicsClientId=cid)
        lt = self.lighting
        rgba = [
            p.getCameraImage(
                r.width_px,
                r.height_px,
                view,
                r.proj,
                lightDirection=list(lt.direction),
                lightColor=[1, 1, 1],
                lightAmbientCoeff=lt.ambient,
                lightDiffuseCoeff=lt.diffuse,
                lightSpecularCoeff=lt.specular,
                shadow=int(self.camera_cfg.shadows),
                renderer=p.ER_TINY_RENDERER,
                flags=p.ER_NO_SEGMENTATION_MASK,
                physicsClientId=cid,
            )[2]
            for r, view in zip(
                self.camera.renders, self.camera.views(pos, p.getMatrixFromQuaternion(q))
            )
        ]
        return self.camera.form_image(rgba, lt.exposure, self._noise_rng)

    def _reading(self, collided: bool) -> Reading:
        pose = self.pose()
        detail = {"sonar_m": self.sonar(pose)}
        return Reading(self.render_camera(), pose, bool(collided), self._t_s, detail)

    def close(self) -> None:
        """Disconnect (idempotent); the robot stops with the simulation."""
        if getattr(self, "client", -1) >= 0:
            try:
                if p.isConnected(physicsClientId=self.client):
                    p.disconnect(physicsClientId=self.client)
            finally:
                self.client = -1

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

"""The bare PyBullet loop that ``bench env`` measures the env against: the same world and
robot, wheel motors, physics steps and one camera render per step, and nothing else."""

from __future__ import annotations

import numpy as np
import pybullet as p

from shoslif_sim.worlds import load_layout
from shoslif_sim.worlds.builder import build, hide_collision_geometry

from ..config import EnvConfig
from .camera import CameraModel
from .pybullet_backend import AXLE_HEIGHT_M, configure_physics, load_robot


class RawLoop:
    """The bare loop: the same world and robot, wheel motors, physics steps, one render."""

    def __init__(self, world: str, cfg: EnvConfig, speed_mps: float = 0.4):
        self.cfg = cfg
        self.lay = load_layout(world)
        self.cid = p.connect(p.DIRECT)
        cid = self.cid
        configure_physics(cid, cfg.physics)
        build(self.lay, cid)
        self.robot = load_robot(cid, self.lay)
        joints = range(p.getNumJoints(self.robot, physicsClientId=cid))
        self.wheels = [
            j
            for j in joints
            if p.getJointInfo(self.robot, j, physicsClientId=cid)[2] == p.JOINT_REVOLUTE
        ]
        for j in range(p.getNumJoints(self.robot, physicsClientId=cid)):
            hide_collision_geometry(self.robot, cid, j)
        self.substeps = int(round(cfg.physics.physics_hz / cfg.physics.control_hz))
        self.camera = CameraModel(cfg.camera)  # the same lens, so the same render
        v = speed_mps / cfg.robot.wheel_radius_m
        self.targets = [v, v]

    def reset(self) -> None:
        st = self.lay.start
        p.resetBasePositionAndOrientation(
            self.robot,
            [st.x_m, st.y_m, AXLE_HEIGHT_M],
            p.getQuaternionFromEuler([0, 0, st.yaw_rad]),
            physicsClientId=self.cid,
        )

    def step(self) -> np.ndarray:
        cid = self.cid
        p.setJointMotorControlArray(
            self.robot,
            self.wheels,
            p.VELOCITY_CONTROL,
            targetVelocities=self.targets,
            forces=[self.cfg.robot.max_wheel_torque_nm] * 2,
            physicsClientId=cid,
        )
        for _ in range(self.substeps):
            p.stepSimulation(physicsClientId=cid)
        pos, q = p.getBasePositionAndOrientation(self.robot, physicsClientId=cid)
        views = self.camera.views(pos, p.getMatrixFromQuaternion(q))
        return [
            p.getCameraImage(
                r.width_px,
                r.height_px,
                view,
                r.proj,
                renderer=p.ER_TINY_RENDERER,
                flags=p.ER_NO_SEGMENTATION_MASK,
                physicsClientId=cid,
            )[2]
            for r, view in zip(self.camera.renders, views)
        ]

    def close(self) -> None:
        p.disconnect(physicsClientId=self.cid)

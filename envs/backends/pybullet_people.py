"""Passers-by: people walking the route's corridors at walking speed, as visual distractors.

They walk along the centre line in either direction, keeping to their right as people do.
When the robot is near they step to the side away from it and, if it is still too close,
wait until it has passed: the thesis's robot did no obstacle avoidance, so people got out of
its way (section 2.6.6: "there were people walking along the corridors, but Rome was not
bothered").  Their bodies have no collision shape, so they can never block the robot.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as p

from shoslif_sim.worlds.builder import World
from shoslif_sim.worlds.geometry import wrap_angle

CLEAR_AHEAD_M = 5.0  # start stepping aside when the robot is this close along the corridor
PASS_GAP_M = 0.95  # centre-to-centre sideways gap kept while passing
WALL_GAP_M = 0.30  # a person's centre stays this far from a wall
SIDE_SPEED_MPS = 0.8
PARK = [0.0, 0.0, -50.0]


def corridor_half_width(world: World) -> np.ndarray:
    """Half the corridor width at every sample of the centre line."""
    lay = world.layout
    xy = lay.centre.xy
    half = np.full(len(xy), np.inf)
    for c in lay.cells:
        r = c.rect
        inside = (
            (xy[:, 0] >= r.x0 - 1e-6)
            & (xy[:, 0] <= r.x1 + 1e-6)
            & (xy[:, 1] >= r.y0 - 1e-6)
            & (xy[:, 1] <= r.y1 + 1e-6)
        )
        if c.kind == "junction":
            width = min(r.x1 - r.x0, r.y1 - r.y0)
        else:
            width = (r.y1 - r.y0) if c.axis % 2 == 0 else (r.x1 - r.x0)
        half[inside] = np.minimum(half[inside], width / 2)
    half[~np.isfinite(half)] = 1.0
    return half


class PassersBy:
    """State and motion of the passers-by of one world; moved once per control period."""

    def __init__(self, world: World):
        self.world = world
        self.n = len(world.people)
        self.half = corridor_half_width(world)
        self.active = False
        self.s = np.zeros(self.n)
        self.direction = np.ones(self.n)
        self.speed = np.ones(self.n)
        self.lat = np.zeros(self.n)

    def _half_at(self, s: float) -> float:
        c = self.world.layout.centre
        return float(self.half[int(round(c.wrap_s(s) / c.ds_m)) % len(self.half)])

    def reset(self, rng: np.random.Generator | None, robot_s: float) -> None:
        """Scatter the people over the route (or park them out of sight when ``rng`` is None)."""
        self.active = rng is not None and self.n > 0
        if not self.active:
            for pair in self.world.people:
                for b in pair:
                    p.resetBasePositionAndOrientation(
                        b, PARK, [0, 0, 0, 1], physicsClientId=self.world.client
                    )
            return
        c = self.world.layout.centre
        lo, hi = self.world.layout.spec.passers_by.speed_mps
        for i in range(self.n):
            # not right on top of the robot at the start
            s = robot_s + rng.uniform(6.0, max(6.5, c.length_m - 6.0))
            self.s[i] = c.wrap_s(s) if c.closed else float(rng.uniform(0, c.length_m))
            self.direction[i] = 1.0 if rng.random() < 0.5 else -1.0
            self.speed[i] = rng.uniform(lo, hi)
            self.lat[i] = -self.direction[i] * 0.35 * self._half_at(self.s[i])
            rgb = rng.uniform(0.1, 0.9, 3)
            p.changeVisualShape(
                self.world.people[i][0],
                -1,
                rgbaColor=list(rgb) + [1.0],
                physicsClientId=self.world.client,
            )
        self._place()

    def step(self, dt_s: float, robot_s: float, robot_lat: float) -> None:
        if not self.active:
            return
        c = self.world.layout.centre
        length = c.length_m
        for i in range(self.n):
            ds = self.s[i] - robot_s
            if c.closed:
                ds = (ds + length / 2) % length - length / 2
            ahead = ds * self.direction[i] < 0  # walking towards the robot
            half = self._half_at(self.s[i])
            side_max = max(half - WALL_GAP_M, 0.0)
            want = -self.direction[i] * 0.35 * half  # keep right
            move = True
            if abs(ds) < CLEAR_AHEAD_M:
                away = -1.0 if robot_lat > 0 else 1.0
                want = away * side_max
                if (
                    abs(self.lat[i] - robot_lat) < PASS_GAP_M
                    and abs(ds) < 1.6
                    and (ahead or abs(ds) < 1.0)
                ):
                    move = False  # wait for the robot to pass
            step = np.clip(want - self.lat[i], -SIDE_SPEED_MPS * dt_s, SIDE_SPEED_MPS * dt_s)
            self.lat[i] += step
            if move:
                nxt = self.s[i] + self.direction[i] * self.speed[i] * dt_s
                # never walk into the robot from behind or ahead
                nds = nxt - robot_s
                if c.closed:
                    nds = (nds + length / 2) % length - length / 2
                if abs(nds) < 1.0 and abs(self.lat[i] - robot_lat) < PASS_GAP_M:
                    nxt = self.s[i]
                if not c.closed and not (0.0 <= nxt <= length):
                    self.direction[i] *= -1.0
                    nxt = min(max(nxt, 0.0), length)
                self.s[i] = c.wrap_s(nxt) if c.closed else nxt
        self._place()

    def _place(self) -> None:
        c = self.world.layout.centre
        for i in range(self.n):
            x, y, yaw = c.at(self.s[i])
            px, py = x - math.sin(yaw) * self.lat[i], y + math.cos(yaw) * self.lat[i]
            heading = wrap_angle(yaw + (0.0 if self.direction[i] > 0 else math.pi))
            q = p.getQuaternionFromEuler([0, 0, heading])
            for b in self.world.people[i]:
                p.resetBasePositionAndOrientation(
                    b, [px, py, 0.0], q, physicsClientId=self.world.client
                )

    def positions(self) -> np.ndarray:
        """(n, 2) world positions of the active people (empty when parked)."""
        if not self.active:
            return np.zeros((0, 2))
        c = self.world.layout.centre
        out = []
        for i in range(self.n):
            x, y, yaw = c.at(self.s[i])
            out.append((x - math.sin(yaw) * self.lat[i], y + math.cos(yaw) * self.lat[i]))
        return np.array(out)

"""The one place that turns a world into PyBullet bodies.

``build`` makes, in the physics client it is given (``physicsClientId`` on every call):

* one static body holding the collision boxes of every wall, and an infinite floor plane;
* visual-only meshes for the walls, floor and ceiling, textured from generated atlases
  (:mod:`~shoslif_sim.worlds.textures`); texture variants can be swapped per episode;
* people-sized bodies for the passers-by (visual only, so that they never block the robot).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from .layout import Layout
from .textures import atlas_files

MAX_MESH_VERTICES = 4000
WALL_THICKNESS_M = 0.10
PERSON_PARTS = 2  # clothes (torso and legs) and head, as two bodies


@dataclass
class World:
    """A built world in one physics client."""

    layout: Layout
    client: int
    wall_bodies: tuple[int, ...]  # static bodies holding the walls' collision boxes
    floor_body: int  # the ground plane
    meshes: dict[str, list[int]]  # surface -> visual bodies
    people: list[tuple[int, int]]  # (clothes body, head body)
    person_heights_m: np.ndarray
    variant: int = 0
    _textures: dict[int, dict[str, int]] = field(default_factory=dict)

    def set_texture_variant(self, variant: int, files=None) -> None:
        """Apply texture variant ``variant`` (loaded once per client, then reused)."""
        if variant == self.variant and variant in self._textures:
            return
        tex = self._textures.get(variant)
        if tex is None:
            files = files or atlas_files(self.layout, variant)
            tex = {
                k: p.loadTexture(str(path), physicsClientId=self.client)
                for k, (_, path, _) in files.items()
            }
            if any(t < 0 for t in tex.values()):
                raise RuntimeError(f"PyBullet could not load the texture atlases {files}")
            self._textures[variant] = tex
        for k, bodies in self.meshes.items():
            for b in bodies:
                p.changeVisualShape(b, -1, textureUniqueId=tex[k], physicsClientId=self.client)
        self.variant = variant


def _mesh_bodies(panels, uvs: np.ndarray, client: int) -> list[int]:
    """Visual-only bodies for a list of textured quads (split to bound the mesh size)."""
    bodies = []
    per = MAX_MESH_VERTICES // 4
    for start in range(0, len(panels), per):
        chunk = panels[start : start + per]
        verts, idx, uv, nrm = [], [], [], []
        for j, pnl in enumerate(chunk):
            b = 4 * j
            verts.extend(pnl.corners.tolist())
            uv.extend(uvs[start + j].tolist())
            nrm.extend([pnl.normal.tolist()] * 4)
            idx.extend([b, b + 1, b + 2, b, b + 2, b + 3])
        vs = p.createVisualShape(
            p.GEOM_MESH,
            vertices=verts,
            indices=idx,
            uvs=uv,
            normals=nrm,
            rgbaColor=[1, 1, 1, 1],
            specularColor=[0.05, 0.05, 0.05],
            physicsClientId=client,
        )
        if vs < 0:
            raise RuntimeError("PyBullet refused a mesh visual shape")
        bodies.append(p.createMultiBody(0, -1, vs, physicsClientId=client))
    return bodies


def hide_collision_geometry(body: int, client: int, link: int = -1) -> None:
    """TinyRenderer draws the collision shapes of a link that has no visual shape (and pays
    for every triangle of them); a transparent colour makes it skip them."""
    p.changeVisualShape(body, link, rgbaColor=[1, 1, 1, 0], physicsClientId=client)


def _ground_quad(lay: Layout, client: int, color) -> int:
    """A large dark quad under a road world (the non-road area of Fig. 2.19)."""
    x0, y0, x1, y1 = lay.bounds
    m = 60.0
    verts = [
        [x0 - m, y0 - m, -0.03],
        [x1 + m, y0 - m, -0.03],
        [x1 + m, y1 + m, -0.03],
        [x0 - m, y1 + m, -0.03],
    ]
    rgba = [c / 255.0 for c in color] + [1.0]
    vs = p.createVisualShape(
        p.GEOM_MESH,
        vertices=verts,
        indices=[0, 1, 2, 0, 2, 3],
        normals=[[0, 0, 1]] * 4,
        uvs=[[0, 0], [1, 0], [1, 1], [0, 1]],
        rgbaColor=rgba,
        physicsClientId=client,
    )
    return p.createMultiBody(0, -1, vs, physicsClientId=client)


# PyBullet keeps at most 16 shapes of a createCollisionShapeArray compound
# (MAX_COMPOUND_COLLISION_SHAPES in SharedMemoryPublic.h) and silently drops the rest
MAX_COMPOUND_SHAPES = 16


def _wall_collision(lay: Layout, client: int) -> tuple[int, ...]:
    """Static bodies holding a collision box per wall, at most 16 boxes each."""
    boxes, frames = [], []
    for w in lay.walls:
        if w.z0_m > 1e-6:
            continue
        mx, my = (w.p0[0] + w.p1[0]) / 2, (w.p0[1] + w.p1[1]) / 2
        nx, ny = w.normal
        half_len = w.length_m / 2 + WALL_THICKNESS_M / 2
        h = (w.z1_m - w.z0_m) / 2
        if abs(nx) > 0.5:  # wall runs along y
            boxes.append([WALL_THICKNESS_M / 2, half_len, h])
        else:
            boxes.append([half_len, WALL_THICKNESS_M / 2, h])
        frames.append([mx - nx * WALL_THICKNESS_M / 2, my - ny * WALL_THICKNESS_M / 2, h])
    bodies = []
    for i in range(0, len(boxes), MAX_COMPOUND_SHAPES):
        b, f = boxes[i : i + MAX_COMPOUND_SHAPES], frames[i : i + MAX_COMPOUND_SHAPES]
        col = p.createCollisionShapeArray(
            shapeTypes=[p.GEOM_BOX] * len(b),
            halfExtents=b,
            collisionFramePositions=f,
            physicsClientId=client,
        )
        body = p.createMultiBody(0, col, -1, physicsClientId=client)
        hide_collision_geometry(body, client)
        bodies.append(body)
    return tuple(bodies)


def _person(height_m: float, client: int) -> tuple[int, int]:
    """A person about ``height_m`` tall: torso and legs in one body, the head in another.

    Boxes rather than cylinders: TinyRenderer pays for every triangle, seen or not.
    """
    leg = 0.47 * height_m
    torso = 0.33 * height_m
    clothes = p.createVisualShapeArray(
        shapeTypes=[p.GEOM_BOX, p.GEOM_BOX, p.GEOM_BOX],
        halfExtents=[[0.12, 0.21, torso / 2], [0.08, 0.07, leg / 2], [0.08, 0.07, leg / 2]],
        visualFramePositions=[[0, 0, leg + torso / 2], [0, 0.1, leg / 2], [0, -0.1, leg / 2]],
        physicsClientId=client,
    )
    head = p.createVisualShape(
        p.GEOM_BOX,
        halfExtents=[0.1, 0.09, 0.115],
        rgbaColor=[0.85, 0.7, 0.58, 1],
        visualFramePosition=[0, 0, height_m - 0.115],
        physicsClientId=client,
    )
    park = [0, 0, -50.0]
    return (
        p.createMultiBody(0, -1, clothes, basePosition=park, physicsClientId=client),
        p.createMultiBody(0, -1, head, basePosition=park, physicsClientId=client),
    )


def build(lay: Layout, client: int, variant: int = 0, n_people: int | None = None) -> World:
    """Create every body of world ``lay`` in physics client ``client``."""
    if not p.isConnected(physicsClientId=client):
        raise RuntimeError(f"physics client {client} is not connected")
    files = atlas_files(lay, variant)
    meshes = {}
    for k, (panels, _path, uvs) in files.items():
        meshes[k] = _mesh_bodies(panels, uvs, client)
    plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
    floor = p.createMultiBody(0, plane, -1, physicsClientId=client)
    hide_collision_geometry(floor, client)
    p.changeDynamics(floor, -1, lateralFriction=1.0, physicsClientId=client)
    if lay.spec.surface == "road":
        _ground_quad(lay, client, lay.spec.appearance.floor.ground_color)
        walls: tuple[int, ...] = ()
    else:
        walls = _wall_collision(lay, client)
    spec = lay.spec.passers_by
    count = spec.count if n_people is None else n_people
    rng = np.random.default_rng([lay.spec.seed, 0xB0D1])
    heights = rng.uniform(*spec.height_m, size=count)
    people = [_person(float(h), client) for h in heights]
    world = World(lay, client, walls, floor, meshes, people, heights, variant=-1)
    world.set_texture_variant(variant, files)
    return world

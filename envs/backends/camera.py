"""The mast camera's geometry and image formation (no simulation here, just arithmetic).

A pinhole camera with a horizontal field of view, tilted down, or an equidistant fish-eye
(image radius proportional to the angle off the axis, r = f * theta) made by remapping
pinhole renders yawed across its field.  Image formation after the render: optional
supersampling, exposure (gain, offset, gamma), grey conversion (ITU-R 601 weights, as a CCD
frame grabber), sensor noise, and rounding to uint8.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..config import CameraConfig


@dataclass(frozen=True)
class Exposure:
    """Per-episode camera response: out = 255 * (gain * in / 255) ** gamma + offset."""

    gain: float = 1.0
    offset: float = 0.0
    gamma: float = 1.0


def projection_matrix(vfov_deg: float, aspect: float, near: float, far: float) -> list[float]:
    """OpenGL perspective matrix, column-major (as PyBullet expects)."""
    f = 1.0 / math.tan(math.radians(vfov_deg) / 2)
    m = np.zeros((4, 4))
    m[0, 0], m[1, 1] = f / aspect, f
    m[2, 2], m[2, 3] = (far + near) / (near - far), 2 * far * near / (near - far)
    m[3, 2] = -1.0
    return m.T.reshape(-1).tolist()


def view_matrix(eye, forward, up) -> list[float]:
    """OpenGL look-at matrix from an eye position and forward/up vectors, column-major.

    Plain float arithmetic: this runs once per frame and numpy's overhead would dominate.
    """
    fx, fy, fz = forward
    n = math.sqrt(fx * fx + fy * fy + fz * fz)
    fx, fy, fz = fx / n, fy / n, fz / n
    ux, uy, uz = up
    sx, sy, sz = fy * uz - fz * uy, fz * ux - fx * uz, fx * uy - fy * ux  # s = f x up
    n = math.sqrt(sx * sx + sy * sy + sz * sz)
    sx, sy, sz = sx / n, sy / n, sz / n
    vx, vy, vz = sy * fz - sz * fy, sz * fx - sx * fz, sx * fy - sy * fx  # u = s x f
    ex, ey, ez = eye
    return [
        sx,
        vx,
        -fx,
        0.0,
        sy,
        vy,
        -fy,
        0.0,
        sz,
        vz,
        -fz,
        0.0,
        -(sx * ex + sy * ey + sz * ez),
        -(vx * ex + vy * ey + vz * ez),
        fx * ex + fy * ey + fz * ez,
        1.0,
    ]


def frustum_matrix(
    left: float, right: float, bottom: float, top: float, near: float, far: float
) -> list[float]:
    """OpenGL perspective matrix of an off-centre frustum, column-major; the bounds are on
    the plane one unit in front of the lens (tangents of the angles), as in ``glFrustum``."""
    m = np.zeros((4, 4))
    m[0, 0], m[0, 2] = 2 / (right - left), (right + left) / (right - left)
    m[1, 1], m[1, 2] = 2 / (top - bottom), (top + bottom) / (top - bottom)
    m[2, 2], m[2, 3] = (far + near) / (near - far), 2 * far * near / (near - far)
    m[3, 2] = -1.0
    return m.T.reshape(-1).tolist()


# A fish-eye frame is made from one pinhole render per STRIP_DEG of its horizontal field (at
# most MAX_FISHEYE_RENDERS), each at FISHEYE_DENSITY of the fish-eye's focal length.  A pinhole
# stretches a ray a off its axis by 1 / cos(a)^2, so over a strip of 60 deg the renders sample the
# horizon at 0.9 to 1.2 of the fish-eye's density (0.9 only within 18 deg of their axes); every
# TinyRenderer call also pays for all the world's triangles, which makes two renders cheaper
# than three.  docs/benchmarks.md has the measured cost and difference to one wide render.
STRIP_DEG = 60.0
MAX_FISHEYE_RENDERS = 4
FISHEYE_DENSITY = 0.9


@dataclass(frozen=True)
class Render:
    """One pinhole render an image is made from: its size and projection, and its axes in
    the robot's base frame (``body_fwd`` yawed ``yaw_rad`` to the right of the lens axis)."""

    width_px: int
    height_px: int
    proj: list[float]
    yaw_rad: float
    body_fwd: tuple[float, float, float]
    body_up: tuple[float, float, float]


@dataclass
class _Strip:
    cols: slice  # the output columns this render serves
    yaw_rad: float
    xq: np.ndarray  # their rays on the render's plane z = 1
    yq: np.ndarray
    left: float  # the render's left bound on that plane
    width_px: int
    height_px: int


class CameraModel:
    """Everything about the camera that does not change during a run.

    A pinhole image is one render.  The equidistant fish-eye (r = f * theta) is remapped from
    ``renders``: pinhole renders side by side, each yawed to the centre of one vertical strip
    of the output and just large enough for that strip's rays (see ``FISHEYE_DENSITY``), so
    that the renders sample the scene about as finely as the fish-eye does.  One wide render
    (``fisheye_renders=1``, the reference, rendered at the fish-eye's focal length) needs about
    7 times the output's pixels for the thesis's 120 deg lens, as its corners lie 75 deg off
    the axis; the two yawed renders of the default need 1.7 times.
    """

    def __init__(self, cfg: CameraConfig):
        self.cfg = cfg
        self.out_w, self.out_h = cfg.width_px, cfg.height_px
        k = cfg.supersample
        aspect = cfg.width_px / cfg.height_px
        tilt = math.radians(cfg.tilt_deg)
        # lens pose in the robot's base frame (base frame on the axle, 0.10 m above the floor)
        self.eye_body = (cfg.forward_m, 0.0, cfg.height_m - 0.10)
        self.fwd_body = (math.cos(tilt), 0.0, -math.sin(tilt))
        self.up_body = (math.sin(tilt), 0.0, math.cos(tilt))
        if not cfg.fisheye:
            w, h = cfg.width_px * k, cfg.height_px * k
            hfov = math.radians(cfg.fov_deg)
            vfov = 2 * math.degrees(math.atan(math.tan(hfov / 2) / aspect))
            proj = projection_matrix(vfov, aspect, cfg.near_m, cfg.far_m)
            self.renders = (Render(w, h, proj, 0.0, self.fwd_body, self.up_body),)
            self.maps = None
        else:
            self._fisheye(cfg, k)

    @property
    def render_px(self) -> int:
        """Pixels rendered per frame, over all renders."""
        return sum(r.width_px * r.height_px for r in self.renders)

    # ------------------------------------------------------------------ the fish-eye
    @staticmethod
    def _rays(cfg: CameraConfig, k: int) -> tuple[np.ndarray, np.ndarray, float]:
        """Every output (super)pixel's ray on the lens's plane z = 1 (x right, y down), and
        the fish-eye's focal length in pixels."""
        W, H = cfg.width_px * k, cfg.height_px * k
        f_fish = (W / 2) / (math.radians(cfg.fov_deg) / 2)
        u, v = np.meshgrid(np.arange(W) + 0.5 - W / 2, np.arange(H) + 0.5 - H / 2)
        r = np.hypot(u, v)
        theta = r / f_fish
        if theta.max() >= math.radians(80):
            raise ValueError(
                f"fish-eye field of view {cfg.fov_deg} deg is too wide for this "
                "aspect ratio: the corners would be more than 80 deg off axis"
            )
        with np.errstate(invalid="ignore", divide="ignore"):
            scale = np.where(r > 0, np.tan(theta) / np.maximum(r, 1e-12), 1 / f_fish)
        return u * scale, v * scale, f_fish

    @staticmethod
    def _strips(xp: np.ndarray, yp: np.ndarray, f: float, n: int, fr: float) -> list[_Strip]:
        """The output's columns in ``n`` equal strips, each seen by a pinhole yawed to the
        strip's centre ray and just large enough for its rays at focal length ``fr`` (pixels),
        with a one-pixel margin so that bilinear sampling stays inside."""
        W = xp.shape[1]
        edges = np.linspace(0, W, n + 1).round().astype(int)
        strips = []
        for a, b in zip(edges[:-1], edges[1:]):
            yaw = ((a + b) / 2 - W / 2) / f  # the centre column's angle (equidistant)
            ca, sa = math.cos(yaw), math.sin(yaw)
            xs, ys = xp[:, a:b], yp[:, a:b]
            z = xs * sa + ca  # the rays in the yawed render's frame, on its plane z = 1
            xq, yq = (xs * ca - sa) / z, ys / z
            if n == 1:  # one render, centred on the axis
                w = int(2 * math.ceil(float(np.abs(xq).max()) * fr)) + 2
                left = -w / (2 * fr)
            else:  # columns on the one-render grid (integer multiples of 1 / fr), 1 px margin
                c0 = math.floor(float(xq.min()) * fr) - 1
                w = int(math.ceil(float(xq.max()) * fr + 1.0)) - c0
                left = c0 / fr
            h = int(2 * math.ceil(float(np.abs(yq).max()) * fr)) + 2  # symmetric about the horizon
            strips.append(_Strip(slice(int(a), int(b)), yaw, xq, yq, left, w, h))
        return strips

    def _fisheye(self, cfg: CameraConfig, k: int) -> None:
        xp, yp, f = self._rays(cfg, k)
        n = cfg.fisheye_renders
        if n is None:
            n = min(MAX_FISHEYE_RENDERS, math.ceil(cfg.fov_deg / STRIP_DEG - 1e-9))
        fr = f * (1.0 if n == 1 else FISHEYE_DENSITY)
        strips = self._strips(xp, yp, f, n, fr)
        # the renders sit side by side in one canvas, each centred on its rows
        self._canvas_h = max(s.height_px for s in strips)
        renders, map_x, map_y, x0 = [], np.empty_like(xp), np.empty_like(yp), 0
        self._slots = []
        for s in strips:
            right, top = s.left + s.width_px / fr, s.height_px / (2 * fr)
            proj = frustum_matrix(s.left, right, -top, top, cfg.near_m, cfg.far_m)
            ca, sa = math.cos(s.yaw_rad), math.sin(s.yaw_rad)
            fx, _, fz = self.fwd_body
            fwd = (ca * fx, -sa, ca * fz)  # yawed to the right, the body's -y
            renders.append(Render(s.width_px, s.height_px, proj, s.yaw_rad, fwd, self.up_body))
            y0 = (self._canvas_h - s.height_px) // 2
            self._slots.append((slice(y0, y0 + s.height_px), slice(x0, x0 + s.width_px)))
            # pixel centres: column c lies at left + (c + 0.5) / fr, row r at -top + (r + 0.5) / fr
            map_x[:, s.cols] = x0 + (s.xq - s.left) * fr - 0.5
            map_y[:, s.cols] = y0 + (s.yq + top) * fr - 0.5
            x0 += s.width_px
        self._canvas_w = x0
        self.renders = tuple(renders)
        self.maps = (map_x.astype(np.float32), map_y.astype(np.float32))

    # ------------------------------------------------------------------ per frame
    def views(self, pos, rot) -> list[list[float]]:
        """View matrices of the renders for a base at ``pos`` with row-major 3 x 3 rotation
        ``rot`` (a flat sequence of 9, as ``pybullet.getMatrixFromQuaternion`` returns)."""
        r = rot

        def apply(v):  # r @ v
            return (
                r[0] * v[0] + r[1] * v[1] + r[2] * v[2],
                r[3] * v[0] + r[4] * v[1] + r[5] * v[2],
                r[6] * v[0] + r[7] * v[1] + r[8] * v[2],
            )

        e = apply(self.eye_body)
        eye = (pos[0] + e[0], pos[1] + e[1], pos[2] + e[2])
        return [view_matrix(eye, apply(x.body_fwd), apply(x.body_up)) for x in self.renders]

    def form_image(self, rgba, exposure: Exposure, rng: np.random.Generator | None) -> np.ndarray:
        """From TinyRenderer's RGBA buffers (one per render, or one buffer) to the camera's
        uint8 image."""
        if len(self.renders) == 1:
            r = self.renders[0]
            rgba = rgba[0] if isinstance(rgba, (list, tuple)) else rgba
            buf = np.asarray(rgba, dtype=np.uint8).reshape(r.height_px, r.width_px, 4)
            if self.cfg.color:
                img = buf[..., :3].astype(np.float32)
            else:
                img = cv2.cvtColor(buf, cv2.COLOR_RGBA2GRAY)
                if self.maps is None and self.cfg.supersample == 1 and exposure == Exposure():
                    return self._add_noise(img, rng)  # the common case, kept lean
                img = img.astype(np.float32)
        else:  # each render into its slot of the canvas the maps address
            shape = (self._canvas_h, self._canvas_w) + ((3,) if self.cfg.color else ())
            img = np.zeros(shape, np.float32)
            for b, r, slot in zip(rgba, self.renders, self._slots, strict=True):
                buf = np.asarray(b, dtype=np.uint8).reshape(r.height_px, r.width_px, 4)
                img[slot] = (
                    buf[..., :3] if self.cfg.color else cv2.cvtColor(buf, cv2.COLOR_RGBA2GRAY)
                )
        if self.maps is not None:
            img = cv2.remap(
                img, self.maps[0], self.maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
            )
        if self.cfg.supersample > 1:
            img = cv2.resize(img, (self.out_w, self.out_h), interpolation=cv2.INTER_AREA)
        if exposure.gain != 1.0 or exposure.gamma != 1.0:
            img = 255.0 * np.power(np.clip(img * (exposure.gain / 255.0), 0, None), exposure.gamma)
        if exposure.offset:
            img = img + exposure.offset
        return self._add_noise(img, rng)

    def _add_noise(self, img: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """Gaussian sensor noise (``noise_std`` grey levels), rounded and clipped to uint8."""
        if self.cfg.noise_std <= 0 or rng is None:
            return np.clip(np.rint(img), 0, 255).astype(np.uint8) if img.dtype != np.uint8 else img
        noise = rng.standard_normal(img.shape, dtype=np.float32)
        noise *= self.cfg.noise_std
        noise += img
        np.rint(noise, out=noise)
        np.clip(noise, 0, 255, out=noise)
        return noise.astype(np.uint8)

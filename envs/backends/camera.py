"""The mast camera's geometry and image formation (no simulation here, just arithmetic).

A pinhole camera with a horizontal field of view, tilted down, or an equidistant fish-eye
(image radius proportional to the angle off the axis, r = f * theta) made by remapping a
wider pinhole render.  Image formation after the render: optional supersampling, exposure
(gain, offset, gamma), grey conversion (ITU-R 601 weights, as a CCD frame grabber), sensor
noise, and rounding to uint8.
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


class CameraModel:
    """Everything about the camera that does not change during a run."""

    def __init__(self, cfg: CameraConfig):
        self.cfg = cfg
        self.out_w, self.out_h = cfg.width_px, cfg.height_px
        k = cfg.supersample
        aspect = cfg.width_px / cfg.height_px
        if not cfg.fisheye:
            self.render_w, self.render_h = cfg.width_px * k, cfg.height_px * k
            hfov = math.radians(cfg.fov_deg)
            vfov = 2 * math.degrees(math.atan(math.tan(hfov / 2) / aspect))
            self.proj = projection_matrix(vfov, aspect, cfg.near_m, cfg.far_m)
            self.maps = None
        else:
            self._fisheye_maps(cfg, k)
        tilt = math.radians(cfg.tilt_deg)
        # lens pose in the robot's base frame (base frame on the axle, 0.10 m above the floor)
        self.eye_body = (cfg.forward_m, 0.0, cfg.height_m - 0.10)
        self.fwd_body = (math.cos(tilt), 0.0, -math.sin(tilt))
        self.up_body = (math.sin(tilt), 0.0, math.cos(tilt))

    def _fisheye_maps(self, cfg: CameraConfig, k: int) -> None:
        """Equidistant fish-eye: output pixel -> pixel of a wide pinhole render."""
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
        xp, yp = u * scale, v * scale  # on the plane z = 1 (pinhole at f = 1)
        half_w, half_h = np.abs(xp).max(), np.abs(yp).max()
        f_p = f_fish  # same resolution on the axis
        self.render_w = int(2 * math.ceil(half_w * f_p)) + 2
        self.render_h = int(2 * math.ceil(half_h * f_p)) + 2
        vfov = 2 * math.degrees(math.atan((self.render_h / 2) / f_p))
        self.proj = projection_matrix(vfov, self.render_w / self.render_h, cfg.near_m, cfg.far_m)
        self.maps = (
            (xp * f_p + self.render_w / 2 - 0.5).astype(np.float32),
            (yp * f_p + self.render_h / 2 - 0.5).astype(np.float32),
        )

    def view(self, pos, rot) -> list[float]:
        """View matrix of the lens for a base at ``pos`` with row-major 3 x 3 rotation ``rot``
        (a flat sequence of 9, as ``pybullet.getMatrixFromQuaternion`` returns)."""
        r = rot

        def apply(v):  # r @ v, for vectors in the x-z plane of the body (v[1] == 0)
            return (
                r[0] * v[0] + r[2] * v[2],
                r[3] * v[0] + r[5] * v[2],
                r[6] * v[0] + r[8] * v[2],
            )

        e = apply(self.eye_body)
        return view_matrix(
            (pos[0] + e[0], pos[1] + e[1], pos[2] + e[2]),
            apply(self.fwd_body),
            apply(self.up_body),
        )

    def form_image(
        self, rgba: np.ndarray, exposure: Exposure, rng: np.random.Generator | None
    ) -> np.ndarray:
        """From TinyRenderer's RGBA buffer to the camera's uint8 image."""
        buf = np.asarray(rgba, dtype=np.uint8).reshape(self.render_h, self.render_w, 4)
        if self.cfg.color:
            img = buf[..., :3].astype(np.float32)
        else:
            img = cv2.cvtColor(buf, cv2.COLOR_RGBA2GRAY)
            if self.maps is None and self.cfg.supersample == 1 and exposure == Exposure():
                return self._add_noise(img, rng)  # the common case, kept lean
            img = img.astype(np.float32)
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

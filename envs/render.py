"""Pictures for ``render()``: the camera view beside a top-down map with the trajectory."""

from __future__ import annotations

import math

import cv2
import numpy as np

from shoslif_sim.vocabulary import BASE_WIDTH_M, N_STATES, STATE_NAMES
from shoslif_sim.worlds import Layout

FLOOR = (205, 205, 200)
WALL = (40, 40, 40)
ROUTE = (120, 160, 230)
TRAIL = (220, 60, 40)
ROBOT = (30, 120, 30)
PERSON = (200, 120, 0)


class FloorPlan:
    """A raster of the floor at ``px_per_m``, drawn once, cropped around the robot."""

    def __init__(self, layout: Layout, px_per_m: float = 8.0, margin_m: float = 20.0):
        self.layout, self.ppm = layout, px_per_m
        x0, y0, x1, y1 = layout.bounds
        self.x0, self.y0 = x0 - margin_m, y0 - margin_m
        self.w = int(math.ceil((x1 - x0 + 2 * margin_m) * px_per_m))
        self.h = int(math.ceil((y1 - y0 + 2 * margin_m) * px_per_m))
        img = np.full((self.h, self.w, 3), 255, np.uint8)
        for c in layout.cells:
            r = c.rect
            cv2.rectangle(img, self.px(r.x0, r.y1), self.px(r.x1, r.y0), FLOOR, -1)
        for w in layout.walls:
            if w.z0_m < 1e-6:
                cv2.line(img, self.px(*w.p0), self.px(*w.p1), WALL, 2)
        pts = np.array([self.px(x, y) for x, y in layout.centre.xy[::10]], np.int32)
        cv2.polylines(img, [pts], layout.closed, ROUTE, 1, cv2.LINE_AA)
        self.image = img

    def px(self, x: float, y: float) -> tuple[int, int]:
        return (
            int(round((x - self.x0) * self.ppm)),
            int(round(self.h - (y - self.y0) * self.ppm)),
        )

    def draw(
        self,
        trail: np.ndarray,
        pose,
        people: np.ndarray | None = None,
        window_m: float = 30.0,
        size_px: int = 240,
    ) -> np.ndarray:
        img = self.image.copy()
        if len(trail) > 1:
            pts = np.array([self.px(x, y) for x, y in trail], np.int32)
            cv2.polylines(img, [pts], False, TRAIL, 1, cv2.LINE_AA)
        for x, y in people if people is not None else []:
            cv2.circle(img, self.px(x, y), max(2, int(0.25 * self.ppm)), PERSON, -1)
        if pose is not None:
            x, y, yaw = pose
            c, s = math.cos(yaw), math.sin(yaw)
            r = BASE_WIDTH_M / 2  # the robot as a triangle pointing ahead
            corners = [
                (x + c * dx - s * dy, y + s * dx + c * dy)
                for dx, dy in ((1.3 * r, 0), (-r, r), (-r, -r))
            ]
            cv2.fillPoly(img, [np.array([self.px(*q) for q in corners], np.int32)], ROBOT)
            cx, cy = self.px(x, y)
        else:
            cx, cy = self.w // 2, self.h // 2
        half = int(window_m * self.ppm / 2)
        pad = np.pad(img, ((half, half), (half, half), (0, 0)), constant_values=255)
        crop = pad[cy : cy + 2 * half, cx : cx + 2 * half]
        return cv2.resize(crop, (size_px, size_px), interpolation=cv2.INTER_AREA)


def compose(camera: np.ndarray, plan: np.ndarray, text: str) -> np.ndarray:
    """Camera view (scaled to the map's height) beside the map, with a caption."""
    h = plan.shape[0]
    cam = camera if camera.ndim == 3 else np.repeat(camera[..., None], 3, axis=2)
    scale = h / cam.shape[0]
    cam = cv2.resize(cam, (int(round(cam.shape[1] * scale)), h), interpolation=cv2.INTER_NEAREST)
    out = np.concatenate([cam, np.full((h, 4, 3), 255, np.uint8), plan], axis=1)
    cv2.putText(
        out, text, (4, h - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 0), 1, cv2.LINE_AA
    )
    return out


def caption(info: dict) -> str:
    st = info.get("state")
    name = STATE_NAMES[st] if isinstance(st, (int, np.integer)) and 0 <= st < N_STATES else "?"
    return (
        f"t={info.get('t_s', 0):.1f}s  state={name}  "
        f"teacher={info.get('teacher_correction_deg', float('nan')):+.1f}deg  "
        f"lap={info.get('lap_progress', 0):.3f}"
    )

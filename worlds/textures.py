"""Generated textures: walls with doors, posters, notice boards and baseboards; tiled or carpeted
floors; acoustic ceilings with fluorescent light panels; a painted road on dark ground.

Every surface of the floor is cut into panels (at most ``PANEL_M`` long) and each panel gets a
cell of its own in a texture atlas, so that the ceiling lights can be *baked* into it: the
brightness of a texel is the light it receives from the nearby ceiling panels (Lambertian
emitter and receiver, inverse-square fall-off), which TinyRenderer's single directional light
cannot do.  An atlas is a pure function of the world, the variant number and this module's
source, and is cached on disk under that key.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from shoslif_sim.io import atomic_file

from .layout import Cell, Layout

PANEL_M = 2.0
WALL_PPM = 32.0  # texels per metre
FLOOR_PPM = 20.0
CEIL_PPM = 12.0
ATLAS_W = 2048
LIGHT_RANGE_M = 12.0


@dataclass
class Panel:
    """One textured quad: four corners (counter-clockwise as seen from its front), normal."""

    corners: np.ndarray  # (4, 3): bottom-left, bottom-right, top-right, top-left
    normal: np.ndarray  # (3,)
    cell: int
    size_m: tuple[float, float]  # (width, height) in metres, along u and v


@dataclass
class Atlas:
    image: np.ndarray  # (H, W, 3) uint8, RGB
    uvs: np.ndarray  # (n_panels, 4, 2)


def _cell_grid(n: int, cw: int, ch: int) -> tuple[int, int]:
    cols = max(1, ATLAS_W // cw)
    rows = max(1, math.ceil(n / cols))
    return cols, rows


def wall_panels(lay: Layout) -> list[Panel]:
    out = []
    for w in lay.walls:
        n = max(1, math.ceil(w.length_m / PANEL_M - 1e-9))
        p0, p1 = np.array(w.p0), np.array(w.p1)
        for i in range(n):
            a = p0 + (p1 - p0) * (i / n)
            b = p0 + (p1 - p0) * ((i + 1) / n)
            corners = np.array(
                [
                    [a[0], a[1], w.z0_m],
                    [b[0], b[1], w.z0_m],
                    [b[0], b[1], w.z1_m],
                    [a[0], a[1], w.z1_m],
                ]
            )
            out.append(
                Panel(
                    corners,
                    np.array([w.normal[0], w.normal[1], 0.0]),
                    w.cell,
                    (w.length_m / n, w.z1_m - w.z0_m),
                )
            )
    return out


def _pieces(c: Cell) -> list[tuple[float, float, float, float]]:
    r = c.rect
    along_x = c.axis % 2 == 0
    length = (r.x1 - r.x0) if along_x else (r.y1 - r.y0)
    n = max(1, math.ceil(length / PANEL_M - 1e-9))
    out = []
    for i in range(n):
        if along_x:
            out.append((r.x0 + length * i / n, r.y0, r.x0 + length * (i + 1) / n, r.y1))
        else:
            out.append((r.x0, r.y0 + length * i / n, r.x1, r.y0 + length * (i + 1) / n))
    return out


def floor_panels(lay: Layout, ceiling: bool = False) -> list[Panel]:
    """Floor (seen from above) or ceiling (seen from below) pieces of every cell."""
    out = []
    for ci, c in enumerate(lay.cells):
        if ceiling and c.appearance.ceiling.style == "none":
            continue
        z = c.wall_height_m if ceiling else 0.0
        for x0, y0, x1, y1 in _pieces(c):
            if ceiling:  # seen from below: mirror the winding; u runs along -x
                corners = np.array([[x1, y0, z], [x0, y0, z], [x0, y1, z], [x1, y1, z]])
                normal = np.array([0.0, 0.0, -1.0])
            else:
                corners = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]])
                normal = np.array([0.0, 0.0, 1.0])
            out.append(Panel(corners, normal, ci, (x1 - x0, y1 - y0)))
    return out


def _texel_positions(p: Panel, h: int, w: int) -> np.ndarray:
    """World position (h, w, 3) of every texel centre of a panel (row 0 = top = v 1)."""
    u = (np.arange(w) + 0.5) / w
    v = 1.0 - (np.arange(h) + 0.5) / h
    bl, br, _, tl = p.corners
    return bl + u[None, :, None] * (br - bl) + v[:, None, None] * (tl - bl)


def _neighbours(lay: Layout) -> list[set[int]]:
    """Cells that touch each cell (light from them is not blocked by a wall)."""
    n = len(lay.cells)
    out = [{i} for i in range(n)]
    for i in range(n):
        a = lay.cells[i].rect
        for j in range(i + 1, n):
            b = lay.cells[j].rect
            if (
                a.x0 <= b.x1 + 1e-6
                and b.x0 <= a.x1 + 1e-6
                and a.y0 <= b.y1 + 1e-6
                and b.y0 <= a.y1 + 1e-6
            ):
                out[i].add(j)
                out[j].add(i)
    return out


def _light_cells(lay: Layout) -> np.ndarray:
    idx = np.full(len(lay.lights), -1)
    for li, (x, y, _) in enumerate(lay.lights):
        for ci, c in enumerate(lay.cells):
            if c.rect.contains(x, y, 1e-6):
                idx[li] = ci
                break
    return idx


class _Baker:
    """Irradiance from the ceiling lights, normalised so that a floor texel under a light is 1."""

    def __init__(self, lay: Layout, strength: float, on: np.ndarray):
        self.lay = lay
        self.lights = lay.lights[on] if len(lay.lights) else lay.lights
        self.cells = _light_cells(lay)[on] if len(lay.lights) else np.zeros(0, int)
        self.nbrs = _neighbours(lay)
        self.strength = strength
        h = float(np.median([c.wall_height_m for c in lay.cells]))
        self.norm = 1.0 / (h * h)  # a point right under a light at floor level

    def __call__(self, p: Panel, shape: tuple[int, int]) -> np.ndarray:
        """Brightness factor (h, w) of a panel's texels.

        Light varies slowly, so it is computed on a grid 4 times coarser and interpolated;
        lights more than ``LIGHT_RANGE_M`` from the panel contribute under 1 % and are skipped.
        """
        h, w = shape
        if self.strength <= 0 or len(self.lights) == 0:
            return np.ones((h, w), np.float32)
        centre = p.corners.mean(axis=0)
        sel = np.isin(self.cells, list(self.nbrs[p.cell])) & (
            np.abs(self.lights[:, :2] - centre[:2]).max(axis=1) < LIGHT_RANGE_M
        )
        L = self.lights[sel]
        if len(L) == 0:
            return np.full((h, w), 0.55, np.float32)
        hc, wc = max(2, h // 4), max(2, w // 4)
        pos = _texel_positions(p, hc, wc)
        d = L[None, None, :, :] - pos[:, :, None, :]  # (hc, wc, n, 3)
        dist2 = np.maximum((d**2).sum(-1), 0.05)
        dist = np.sqrt(dist2)
        cos_r = np.clip((d * p.normal).sum(-1) / dist, 0.0, 1.0)  # receiver
        cos_e = np.clip(d[..., 2] / dist, 0.0, 1.0)  # emitter faces down
        e = (cos_r * cos_e / dist2).sum(-1) / self.norm
        b = (0.55 + 0.6 * self.strength * np.minimum(e, 1.6)).astype(np.float32)
        return cv2.resize(b, (w, h), interpolation=cv2.INTER_LINEAR)


def _noise(rng: np.random.Generator, h: int, w: int, amp: float) -> np.ndarray:
    return rng.normal(0.0, amp, (h, w, 1))


def _rect(
    img: np.ndarray,
    x0: float,
    y0: float,
    x1: float,
    y1: float,
    color,
    ppm_x,
    ppm_y,
    height_m: float,
):
    """Fill a rectangle given in metres (x from the left, y up from the floor)."""
    h = img.shape[0]
    c0, c1 = int(round(x0 * ppm_x)), int(round(x1 * ppm_x))
    r0, r1 = int(round(h - y1 * ppm_y)), int(round(h - y0 * ppm_y))
    c0, c1 = max(c0, 0), min(c1, img.shape[1])
    r0, r1 = max(r0, 0), min(r1, h)
    if c1 > c0 and r1 > r0:
        img[r0:r1, c0:c1] = color


POSTER_MIN_WIDTH_M = 0.65  # a poster is 0.45-0.8 m wide, 0.1 m from either edge of its panel


def paint_wall(
    p: Panel, ap, rng: np.random.Generator, h: int, w: int, user: np.ndarray | None
) -> np.ndarray:
    """Albedo of a wall panel: paint, baseboard, and at most one door, poster or notice board.

    A feature that cannot fit on the panel is left out (a door needs 1.05 m by 2.2 m, a
    notice board 1.2 m of width, a poster ``POSTER_MIN_WIDTH_M``); one that fits only in
    part of a low wall is cut at its top."""
    width_m, height_m = p.size_m
    if ap.style == "file" and user is not None:
        return cv2.resize(user, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32)
    ppx, ppy = w / width_m, h / height_m
    base = np.array(ap.color, np.float32)
    img = np.empty((h, w, 3), np.float32)
    img[:] = base * rng.uniform(0.96, 1.04)
    img += _noise(rng, h, w, 3.0)
    if ap.style == "panels":
        for x in np.arange(1.2, width_m, 1.2):
            _rect(img, x - 0.015, 0, x + 0.015, height_m, base * 0.8, ppx, ppy, height_m)
    elif ap.style == "brick":
        for row, y in enumerate(np.arange(0, height_m, 0.075)):
            _rect(img, 0, y, width_m, y + 0.012, base * 0.75, ppx, ppy, height_m)
            off = 0.11 if row % 2 else 0.0
            for x in np.arange(off, width_m, 0.22):
                _rect(img, x, y, x + 0.012, y + 0.075, base * 0.75, ppx, ppy, height_m)
    z0 = p.corners[0, 2]
    if z0 > 1e-6:  # a soffit strip: plain paint only
        return img
    # one feature per panel at most, chosen by the densities per 10 m
    dens = np.array([ap.doors_per_10m, ap.posters_per_10m, ap.notice_boards_per_10m])
    total = dens.sum()
    if total > 0 and rng.random() < 1.0 - math.exp(-total * width_m / 10.0):
        kind = int(rng.choice(3, p=dens / total))
        if kind == 0 and width_m >= 1.05 and height_m >= 2.2:
            dw = 0.9
            x0 = rng.uniform(0.05, max(0.06, width_m - dw - 0.05))
            frame = np.array(ap.door_color, np.float32) * 0.6
            _rect(img, x0 - 0.05, 0, x0 + dw + 0.05, 2.15, frame, ppx, ppy, height_m)
            door = np.array(ap.door_color, np.float32) * rng.uniform(0.85, 1.15)
            _rect(img, x0, 0, x0 + dw, 2.1, door, ppx, ppy, height_m)
            _rect(img, x0 + 0.12, 0.3, x0 + dw - 0.12, 1.8, door * 0.92, ppx, ppy, height_m)
            hx = x0 + dw - 0.12 if rng.random() < 0.5 else x0 + 0.06
            _rect(img, hx, 0.95, hx + 0.06, 1.02, (225, 220, 200), ppx, ppy, height_m)
            if rng.random() < 0.7:  # a window in the door
                _rect(img, x0 + 0.3, 1.3, x0 + dw - 0.3, 1.8, (70, 80, 90), ppx, ppy, height_m)
            px = x0 + dw + 0.12 if x0 + dw + 0.3 < width_m else x0 - 0.27
            _rect(img, px, 1.45, px + 0.15, 1.6, (235, 235, 230), ppx, ppy, height_m)
        elif kind == 2 and width_m >= 1.2:
            bw, bh = rng.uniform(0.9, min(1.4, width_m - 0.2)), rng.uniform(0.7, 1.0)
            x0 = rng.uniform(0.1, width_m - bw - 0.1)
            y0 = rng.uniform(0.9, 1.1)
            _rect(
                img,
                x0 - 0.03,
                y0 - 0.03,
                x0 + bw + 0.03,
                y0 + bh + 0.03,
                (90, 70, 50),
                ppx,
                ppy,
                height_m,
            )
            _rect(img, x0, y0, x0 + bw, y0 + bh, (176, 136, 92), ppx, ppy, height_m)
            for _ in range(int(rng.integers(4, 10))):
                pw, ph = rng.uniform(0.15, 0.3), rng.uniform(0.2, 0.3)
                px, py = rng.uniform(x0, x0 + bw - pw), rng.uniform(y0, y0 + bh - ph)
                col = rng.choice(
                    [(240, 240, 235), (245, 240, 160), (200, 225, 245), (245, 200, 200)]
                )
                _rect(img, px, py, px + pw, py + ph, col, ppx, ppy, height_m)
        elif width_m >= POSTER_MIN_WIDTH_M:  # a poster (or what did not fit above)
            pw, ph = rng.uniform(0.45, min(0.8, width_m - 0.2)), rng.uniform(0.6, 1.0)
            x0 = rng.uniform(0.1, max(0.11, width_m - pw - 0.1))
            y0 = rng.uniform(1.0, 1.3)
            _rect(img, x0, y0, x0 + pw, y0 + ph, (235, 235, 230), ppx, ppy, height_m)
            for _ in range(int(rng.integers(2, 5))):
                bw, bh = rng.uniform(0.1, pw - 0.06), rng.uniform(0.1, ph * 0.6)
                bx, by = (
                    rng.uniform(x0 + 0.03, x0 + pw - bw - 0.03),
                    rng.uniform(y0 + 0.03, y0 + ph - bh - 0.03),
                )
                _rect(img, bx, by, bx + bw, by + bh, rng.integers(20, 235, 3), ppx, ppy, height_m)
    if ap.baseboard_m > 0:
        _rect(img, 0, 0, width_m, ap.baseboard_m, ap.baseboard_color, ppx, ppy, height_m)
    return img


def paint_floor(
    p: Panel, pos: np.ndarray, ap, rng: np.random.Generator, user: np.ndarray | None
) -> np.ndarray:
    """Albedo of a floor panel, drawn in world coordinates so tiles line up across panels."""
    h, w = pos.shape[:2]
    if ap.style == "file" and user is not None:
        return cv2.resize(user, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32)
    x, y = pos[..., 0], pos[..., 1]
    if ap.style == "road":
        img = np.empty((h, w, 3), np.float32)
        img[:] = np.array(ap.road_color, np.float32)
        return img + _noise(rng, h, w, 4.0)
    c0, c1 = (np.array(c, np.float32) for c in ap.colors)
    if ap.style == "carpet":
        t = 0.5 + 0.5 * np.sin(x * 9.0 + y * 7.0) * np.sin(x * 3.1 - y * 4.3)
        img = c0 * (1 - t[..., None]) + c1 * t[..., None]
        return img + _noise(rng, h, w, 5.0)
    tile = ap.tile_m
    ix, iy = np.floor(x / tile), np.floor(y / tile)
    checker = ((ix + iy) % 2)[..., None]
    img = c0 * (1 - checker) + c1 * checker
    fx, fy = x / tile - ix, y / tile - iy
    grout = (np.minimum(fx, 1 - fx) < 0.06) | (np.minimum(fy, 1 - fy) < 0.06)
    img = np.where(grout[..., None], img * 0.7, img)
    return img + _noise(rng, h, w, 3.0)


def paint_ceiling(
    p: Panel,
    pos: np.ndarray,
    ap,
    lights: np.ndarray,
    across_y: np.ndarray,
    user: np.ndarray | None,
) -> np.ndarray:
    """Ceiling tiles with 0.6 x 1.2 m light panels, the long side across the corridor."""
    h, w = pos.shape[:2]
    if ap.style == "file" and user is not None:
        return cv2.resize(user, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32)
    img = np.empty((h, w, 3), np.float32)
    img[:] = np.array(ap.color, np.float32)
    x, y = pos[..., 0], pos[..., 1]
    if ap.style == "acoustic":
        fx, fy = (x / 0.6) % 1.0, (y / 0.6) % 1.0
        grid = (np.minimum(fx, 1 - fx) < 0.05) | (np.minimum(fy, 1 - fy) < 0.05)
        img[grid] *= 0.8
    cx, cy = pos[..., 0].mean(), pos[..., 1].mean()
    near = (np.abs(lights[:, 0] - cx) < PANEL_M * 2) & (np.abs(lights[:, 1] - cy) < PANEL_M * 2)
    for (lx, ly, _), ay in zip(lights[near], across_y[near]):
        dx, dy = np.abs(x - lx), np.abs(y - ly)
        on = ((dx < 0.3) & (dy < 0.6)) if ay else ((dx < 0.6) & (dy < 0.3))
        img[on] = (255, 255, 250)
    return img


def _load_user(path: str | None) -> np.ndarray | None:
    if path is None:
        return None
    img = cv2.imread(path, cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"texture file {path!r} is not a readable image")
    return img[:, :, ::-1].copy()


def _atlas(panels: list[Panel], cw: int, ch: int, paint) -> Atlas:
    cols, rows = _cell_grid(len(panels), cw, ch)
    W, H = cols * cw, rows * ch
    img = np.zeros((H, W, 3), np.uint8)
    uvs = np.zeros((len(panels), 4, 2))
    for i, p in enumerate(panels):
        r, c = divmod(i, cols)
        img[r * ch : (r + 1) * ch, c * cw : (c + 1) * cw] = np.clip(paint(i, p), 0, 255)
        u0, u1 = (c * cw + 0.5) / W, ((c + 1) * cw - 0.5) / W
        v_top, v_bot = 1.0 - (r * ch + 0.5) / H, 1.0 - ((r + 1) * ch - 0.5) / H
        uvs[i] = [(u0, v_bot), (u1, v_bot), (u1, v_top), (u0, v_top)]
    return Atlas(img, uvs)


def _source_hash() -> str:
    """Hash of the code that decides what an atlas holds (painters, panels, layout)."""
    h = hashlib.sha256()
    here = Path(__file__).parent
    for name in ("textures.py", "layout.py", "centerline.py"):
        h.update((here / name).read_bytes())
    return h.hexdigest()[:16]


def build_atlases(lay: Layout, variant: int = 0) -> dict[str, tuple[list[Panel], Atlas]]:
    """Walls, floor and ceiling panels with their atlases for texture ``variant``."""
    spec = lay.spec
    seed = np.random.SeedSequence([spec.seed, int(variant), 0x5E1F])
    r_wall, r_floor, r_light = (np.random.default_rng(s) for s in seed.spawn(3))
    lit = spec.lighting
    on = np.ones(len(lay.lights), bool)
    if not lit.ceiling_lights:
        on[:] = False
    elif variant:  # a texture variant also has a few lights out
        on = r_light.random(len(lay.lights)) > 0.12
    bake = _Baker(lay, lit.light_strength if lit.ceiling_lights else 0.0, on)
    out = {}
    users: dict[str, np.ndarray | None] = {}

    def user(path):
        if path not in users:
            users[path] = _load_user(path)
        return users[path]

    if spec.surface == "walls":
        wp = wall_panels(lay)
        hmax = max([p.size_m[1] for p in wp] + [1.0])
        cw, ch = int(PANEL_M * WALL_PPM), int(math.ceil(hmax * WALL_PPM))

        def paint_w(i, p):
            ap = lay.cells[p.cell].appearance.wall
            alb = paint_wall(p, ap, r_wall, ch, cw, user(ap.file))
            return alb * bake(p, (ch, cw))[..., None]

        out["walls"] = (wp, _atlas(wp, cw, ch, paint_w))
    fp = floor_panels(lay)
    wmax = max(max(p.size_m) for p in fp)
    cw, ch = int(PANEL_M * FLOOR_PPM), int(math.ceil(wmax * FLOOR_PPM))

    def paint_f(i, p):
        ap = lay.cells[p.cell].appearance.floor
        pos = _texel_positions(p, ch, cw)
        alb = paint_floor(p, pos, ap, r_floor, user(ap.file))
        return alb * bake(p, (ch, cw))[..., None]

    out["floor"] = (fp, _atlas(fp, cw, ch, paint_f))
    cp = floor_panels(lay, ceiling=True)
    if cp:
        wmax = max(max(p.size_m) for p in cp)
        cw2, ch2 = int(PANEL_M * CEIL_PPM), int(math.ceil(wmax * CEIL_PPM))
        lights = lay.lights[on]
        across_y = np.array([lay.cells[c].axis % 2 == 0 for c in _light_cells(lay)[on]], bool)

        def paint_c(i, p):
            ap = lay.cells[p.cell].appearance.ceiling
            pos = _texel_positions(p, ch2, cw2)
            return paint_ceiling(p, pos, ap, lights, across_y, user(ap.file)) * 0.9

        out["ceiling"] = (cp, _atlas(cp, cw2, ch2, paint_c))
    return out


def cache_dir() -> Path:
    from . import cache_dir as project_cache

    return project_cache("textures")


def atlas_key(lay: Layout, variant: int) -> str:
    blob = json.dumps(lay.spec.to_dict(), sort_keys=True) + f"|{variant}|{_source_hash()}"
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


SUMS = "sums.json"  # the cache entry's checksums, written last: an entry without it is unfinished


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _cached(lay: Layout, root: Path):
    """The atlases of a cache entry, or None (with a warning when the entry is there but
    corrupt: a file missing, truncated or changed since it was written)."""
    sums_path = root / SUMS
    if not sums_path.is_file():
        return None
    try:
        sums = json.loads(sums_path.read_text())
        bad = [name for name, digest in sums.items() if _sha(root / name) != digest]
        if bad or "uvs.npz" not in sums:
            raise ValueError(f"{', '.join(bad) or 'uvs.npz'} changed or missing")
        with np.load(root / "uvs.npz", allow_pickle=False) as z:
            uvs = {k: z[k] for k in z.files}
        panels = {
            "walls": wall_panels(lay) if lay.spec.surface == "walls" else [],
            "floor": floor_panels(lay),
            "ceiling": floor_panels(lay, ceiling=True),
        }
        if any(f"{k}.png" not in sums or len(panels[k]) != len(uvs[k]) for k in uvs):
            raise ValueError("the atlases do not match the world's panels")
    except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile, EOFError, RuntimeError,
            NotImplementedError) as exc:  # fmt: skip
        warnings.warn(f"texture cache {root} is corrupt ({exc}); rebuilding it", stacklevel=3)
        return None
    return {k: (panels[k], root / f"{k}.png", uvs[k]) for k in uvs}


def atlas_files(lay: Layout, variant: int = 0) -> dict[str, tuple[list[Panel], Path, np.ndarray]]:
    """PNG files of the atlases (cached on disk) with panels and UVs, for the builder.

    A cache entry is checksummed (``sums.json``, written last); a corrupt one is rebuilt with
    a warning, and a cache that cannot be written is replaced by a private temporary folder
    (the builder needs the PNG files on disk)."""
    key = atlas_key(lay, variant)
    root = cache_dir() / key
    cached = _cached(lay, root)
    if cached is not None:
        return cached
    built = build_atlases(lay, variant)
    try:
        return _write_entry(root, built)
    except OSError as exc:
        root = Path(tempfile.mkdtemp(prefix="shoslif-sim-textures-"))
        warnings.warn(f"texture cache not writable ({exc}); using {root}", stacklevel=2)
        return _write_entry(root, built)


def _write_entry(root: Path, built) -> dict[str, tuple[list[Panel], Path, np.ndarray]]:
    root.mkdir(parents=True, exist_ok=True)
    (root / SUMS).unlink(missing_ok=True)  # unfinished until the sums are written again
    out = {}
    for k, (panels, atlas) in built.items():
        path = root / f"{k}.png"
        fd, tmp = tempfile.mkstemp(suffix=".png", dir=root)
        os.close(fd)
        if not cv2.imwrite(tmp, atlas.image[:, :, ::-1]):
            os.unlink(tmp)
            raise OSError(f"cannot write texture atlas {tmp}")
        os.replace(tmp, path)
        out[k] = (panels, path, atlas.uvs)
    with atomic_file(root / "uvs.npz") as f:
        np.savez(f, **{k: v[2] for k, v in out.items()})
    sums = {name: _sha(root / name) for name in ["uvs.npz", *(f"{k}.png" for k in out)]}
    with atomic_file(root / SUMS, "w") as f:
        json.dump(sums, f)
    return out

"""Pictures of a world: the floor plan with the route, and camera views along it.

``view_world(..., out="x.png")`` draws the plan (corridors, walls, the route's centre line,
junctions with their types and corner numbers, the start) beside a grid of camera views taken
before each corner and along the straights.  ``out="x.gif"`` instead animates a teacher drive
(camera view and map, as ``env.render()`` draws them).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from shoslif_sim.envs import CorridorEnv  # noqa: E402
from shoslif_sim.experiments.report import save_figure, save_gif  # noqa: E402
from shoslif_sim.experiments.rollout import Episode, TeacherPilot  # noqa: E402
from shoslif_sim.vocabulary import STATE_NAMES  # noqa: E402
from shoslif_sim.worlds import Layout  # noqa: E402

KIND_COLORS = {
    "corridor": "#e4e4e0",
    "junction": "#f6cf9a",
    "connector": "#bcd8f0",
    "branch": "#cfe8c4",
}


def draw_plan(ax, lay: Layout, trail: np.ndarray | None = None) -> None:
    for c in lay.cells:
        r = c.rect
        ax.add_patch(
            plt.Rectangle(
                (r.x0, r.y0), r.x1 - r.x0, r.y1 - r.y0, color=KIND_COLORS.get(c.kind, "#ddd"), lw=0
            )
        )
    for w in lay.walls:
        if w.z0_m < 1e-6:
            ax.plot([w.p0[0], w.p1[0]], [w.p0[1], w.p1[1]], color="k", lw=0.8)
    xy = lay.centre.xy
    ax.plot(xy[:, 0], xy[:, 1], color="#3070d0", lw=0.6, ls="--")
    if trail is not None and len(trail):
        ax.plot(trail[:, 0], trail[:, 1], color="#d03020", lw=0.8)
    for z in lay.zones:
        if z.type == "S":
            continue
        label = f"{z.corner}: {z.type}" if z.corner else f"{z.type} (S)"
        ax.annotate(
            label,
            z.center,
            fontsize=8,
            color="#802000",
            ha="center",
            va="center",
            bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="#802000", lw=0.5),
        )
    st = lay.start
    ax.annotate(
        "",
        (st.x_m + 4 * math.cos(st.yaw_rad), st.y_m + 4 * math.sin(st.yaw_rad)),
        (st.x_m, st.y_m),
        arrowprops=dict(arrowstyle="->", color="green", lw=1.5),
    )
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def view_positions(lay: Layout, n_straight: int = 4) -> list[float]:
    """Arc lengths for the views: 2 m before each corner and inside it, plus some straights."""
    out = []
    for z in lay.zones:
        if z.turns:
            out += [max(z.s_enter - 2.0, 0.0), (z.s_enter + z.s_exit) / 2]
    L = lay.length_m
    out += [L * (k + 0.5) / n_straight for k in range(n_straight)]
    return sorted(set(round(s, 2) for s in out if s < L - 0.5))[:16]


def view_world(
    world: str,
    out: str | Path,
    seed: int = 0,
    env_config: dict | None = None,
    gif_steps: int = 240,
) -> dict[str, Any]:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    render_mode = "rgb_array" if out.suffix.lower() == ".gif" else None
    env = CorridorEnv(world, env_config or {}, render_mode=render_mode)
    try:
        if out.suffix.lower() == ".gif":
            return _gif(env, out, seed, gif_steps)
        if out.suffix.lower() != ".png":
            raise ValueError(f"--out must end in .png or .gif; got {out.name}")
        lay = env.layout
        positions = view_positions(lay)
        views = []
        for s in positions:
            obs, info = env.reset(seed=seed, options={"start_s_m": s})
            views.append((s, obs, info))
        cols = 4
        rows = int(math.ceil(len(views) / cols))
        fig = plt.figure(figsize=(6 + 2.2 * cols, max(5.0, 1.8 * rows)))
        gs = fig.add_gridspec(rows, cols + 3)
        ax = fig.add_subplot(gs[:, :3])
        draw_plan(ax, lay)
        for _s, _, info in views:
            x, y = info["x_m"], info["y_m"]
            ax.plot(x, y, "o", ms=3, color="#d03020")
        ax.set_title(
            f"{lay.spec.name}: route {lay.length_m:.0f} m, "
            f"{sum(z.turns for z in lay.zones)} corners"
        )
        for k, (s, obs, info) in enumerate(views):
            a = fig.add_subplot(gs[k // cols, 3 + k % cols])
            a.imshow(obs, cmap="gray", vmin=0, vmax=255)
            a.set_title(f"s={s:.0f} m, {STATE_NAMES[info['state']]}", fontsize=8)
            a.axis("off")
        fig.tight_layout()
        save_figure(fig, out)
        return {
            "path": str(out),
            "views": len(views),
            "world": lay.spec.name,
            "route_length_m": round(lay.length_m, 2),
            "corners": [
                {
                    "corner": z.corner,
                    "type": z.type,
                    "turn": z.turn,
                    "s_enter_m": round(z.s_enter, 2),
                }
                for z in lay.zones
                if z.turns
            ],
        }
    finally:
        env.close()


def _gif(env: CorridorEnv, out: Path, seed: int, steps: int) -> dict[str, Any]:
    frames = []
    ep = Episode(
        env,
        TeacherPilot(np.random.default_rng(seed)),
        seed=seed,
        max_steps=steps,
        on_step=lambda info: frames.append(env.render()),
    )
    for tick in ep:
        if tick.index == 0:  # the first view, before the first command
            frames.append(env.render())
    save_gif(frames, out, env.config.physics.control_hz)
    return {"path": str(out), "frames": len(frames), "world": env.layout.spec.name}

"""The offline lighting probe of any_floor.md ("What the lighting moves, offline").

Views along a loop's centre line every STEP_M at headings DB_DEG under the world's own
lighting are the database; views between them (STEP_M / 2 on, at Q_DEG, 0.15 m to alternate
sides) under the world's lighting and under N_LIGHTINGS drawn ones are the queries.  For each
view (the tapered global view, or the two attention windows) and filter, it prints how often
a drawn lighting changes the nearest database sample (flips) and how often the nearest under
the world's lighting lies more than 1.5 STEP_M from the query's place (far).

    .venv/bin/python docs/experiments/scripts/lighting_probe.py random:135
"""

import math
import sys

import numpy as np

from shoslif_sim.envs.corridor_env import CorridorEnv
from shoslif_sim.preprocess import (
    attention_windows,
    gaussian_smooth,
    global_view,
    gradient_magnitude,
    log_intensity,
    log_minus_surface,
    log_shading_removed,
    normalise,
)
from shoslif_sim.state_agent import _taper_weights
from shoslif_sim.vocabulary import Pose2D

STEP_M, DB_DEG, Q_DEG, N_LIGHTINGS = 1.0, (-6.0, -3.0, 0.0, 3.0, 6.0), (-4.5, -1.5, 1.5, 4.5), 6


def log_minus_blur(a, sigma):
    g = np.log1p(np.maximum(a, 0))
    return g - gaussian_smooth(g, sigma)


def local_contrast(a, sigma):
    m = gaussian_smooth(a, sigma)
    return (a - m) / np.sqrt(gaussian_smooth((a - m) ** 2, sigma) + 4.0)


def ranks(a):
    f = a.reshape(len(a), -1)
    return np.argsort(np.argsort(f, axis=1), axis=1).astype(np.float32).reshape(a.shape)


FILTERS = {
    "none": lambda a: a,
    "gradient": gradient_magnitude,
    "log": log_intensity,
    "log-poly1": lambda a: log_minus_surface(a, 1),
    "log-shading": log_shading_removed,  # the quadratic surface
    "log-poly3": lambda a: log_minus_surface(a, 3),
    "log-blur2": lambda a: log_minus_blur(a, 2.0),
    "log-blur4": lambda a: log_minus_blur(a, 4.0),
    "lcn2": lambda a: local_contrast(a, 2.0),
    "ranks": ranks,
}


def main(world: str) -> None:
    env = CorridorEnv(world, {"camera.fisheye": True, "camera.fov_deg": 120.0})
    c = env.layout.centre

    def views(places, headings, lighting, lateral_m=0.0):
        env.reset(seed=0)
        env.backend.configure_episode(None, lighting=lighting)  # no noise, no people
        out = []
        for i, s in enumerate(places):
            for j, dh in enumerate(headings):
                x, y, yaw = c.at(s % c.length_m)
                lat = lateral_m * (-1) ** (i + j)
                x, y = x - math.sin(yaw) * lat, y + math.cos(yaw) * lat
                pose = Pose2D(x, y, yaw + math.radians(dh))
                a = np.asarray(env.backend.teleport(pose).image, np.float32)
                out.append(a @ [0.299, 0.587, 0.114] if a.ndim == 3 else a)
        return np.array(out)

    db_s = np.arange(0.0, c.length_m, STEP_M)
    q_s = db_s + STEP_M / 2
    base = views(db_s, DB_DEG, None)
    q_base = views(q_s, Q_DEG, None, 0.15)
    drawn = [views(q_s, Q_DEG, env.draw_lighting(np.random.default_rng(k)), 0.15)
             for k in range(N_LIGHTINGS)]  # fmt: skip
    place_db, place_q = np.repeat(db_s, len(DB_DEG)), np.repeat(q_s, len(Q_DEG))
    taper = _taper_weights(1.0)

    def features(imgs, f, view):
        if view == "global":
            g = normalise(f(global_view(imgs)).reshape(len(imgs), -1))
            return normalise((g.reshape(-1, 30, 40) * taper).reshape(len(imgs), -1))
        left, right = attention_windows(imgs)
        return np.hstack([normalise(f(w).reshape(len(imgs), -1)) for w in (left, right)])

    def nearest(q, db):
        return ((q**2).sum(1)[:, None] - 2 * q @ db.T + (db**2).sum(1)[None]).argmin(1)

    for view in ("global", "windows"):
        for name, f in FILTERS.items():
            db = features(base, f, view)
            own = nearest(features(q_base, f, view), db)
            flips = np.mean([nearest(features(d, f, view), db) != own for d in drawn])
            gap = np.abs(place_db[own] - place_q)
            far = np.mean(np.minimum(gap, c.length_m - gap) > 1.5 * STEP_M)
            print(f"{world} {view:8s} {name:10s} flips {flips:.3f} far {far:.2f}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1])

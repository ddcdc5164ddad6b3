"""Where the retrieved samples were taught, along a replayed drive (any_floor.md, "Where the
retrieved samples were taught").

Loads a taught model (one whose file keeps its samples' places: taught with this version),
drives it as the yardstick's cells do (lighting and passers-by, the model's camera) and says,
for the frames where the robot and the teacher are both in S:

* how often the retrieved sample was taught more than FAR_M from the robot (by position);
* how well the retrieved sample's pose relative to its corridor (heading off the centre
  line's direction, lateral offset) follows the robot's own: the correlation over the frames,
  for the near and the far retrievals apart;
* the correlation of the retrieved heading with the teacher's correction.

With an arc-length window (S0 S1) it also prints those frames one by one.

    .venv/bin/python docs/experiments/scripts/where_taught.py MODEL WORLD DRIVE_SEED LAPS [S0 S1]
"""

import json
import math
import sys

import numpy as np

from shoslif_sim.envs.corridor_env import CorridorEnv
from shoslif_sim.experiments.drive import drive
from shoslif_sim.protocols import FRAME_KINDS
from shoslif_sim.registry import load_agent

FAR_M = 1.5
RANDOMISED = {"randomize.lighting": True, "randomize.passers_by": True}


def relative(lay, x, y, yaw_deg, s):
    """(heading off the centre line's direction at ``s``, degrees; lateral offset, m, left +)."""
    cx, cy, th = lay.centre.at(float(s))
    d = (math.radians(yaw_deg) - th + math.pi) % (2 * math.pi) - math.pi
    return math.degrees(d), -(x - cx) * math.sin(th) + (y - cy) * math.cos(th)


def corr(a, b) -> float | None:
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) < 3 or a.std() == 0 or b.std() == 0:
        return None
    return round(float(np.corrcoef(a, b)[0, 1]), 3)


def main(model, world, seed, laps, window=None):
    agent = load_agent(model)
    r = drive(agent, world, int(laps), seed=int(seed), env_config=RANDOMISED, trace=True)
    env = CorridorEnv(world)
    lay = env.layout
    env.close()
    tr = r["trace"]
    idx = tr["retrieved"].astype(np.int64)
    places = agent.sample_places(np.maximum(idx, 0))
    if places is None:
        sys.exit(f"{model}: the model does not keep its samples' places (teach it again)")
    prev, state, heading = agent.sample_labels(np.maximum(idx, 0))
    dxy = np.hypot(places[:, 2] - tr["x_m"], places[:, 3] - tr["y_m"])
    ok = idx >= 0
    in_s = ok & (tr["agent_state"] == 0) & (tr["teacher_state"] == 0)
    rows = np.flatnonzero(in_s)
    q = np.array([relative(lay, tr["x_m"][i], tr["y_m"][i], math.degrees(tr["yaw_rad"][i]),
                           tr["s_m"][i]) for i in rows]).reshape(-1, 2)  # fmt: skip
    p = np.array([relative(lay, *places[i, 2:6]) for i in rows]).reshape(-1, 2)
    far = dxy[rows] > FAR_M
    kinds = np.bincount(places[ok, 1].astype(np.int64), minlength=len(FRAME_KINDS))
    summary = {
        "world": world,
        "drive_seed": int(seed),
        "laps_completed": r["laps_completed"],
        "failures": [(f["kind"], f["s_m"], f["junction_type"]) for f in r["failures"]],
        "frames": int(ok.sum()),
        "retrieved_far": round(float(np.mean(dxy[ok] > FAR_M)), 3),
        "retrieved_by_round": np.bincount(places[ok, 0].astype(np.int64)).tolist(),
        "retrieved_by_kind": dict(zip(FRAME_KINDS, kinds.tolist())),
        "s_frames": int(in_s.sum()),
        "s_retrieved_far": round(float(far.mean()), 3) if len(far) else None,
        "s_heading_corr": {
            "all": corr(q[:, 0], p[:, 0]),
            "near": corr(q[~far, 0], p[~far, 0]),
            "far": corr(q[far, 0], p[far, 0]),
        },  # fmt: skip
        "s_lateral_corr": {
            "all": corr(q[:, 1], p[:, 1]),
            "near": corr(q[~far, 1], p[~far, 1]),
            "far": corr(q[far, 1], p[far, 1]),
        },  # fmt: skip
        "s_answer_vs_teacher_corr": corr(tr["teacher_correction_deg"][in_s], heading[in_s]),
    }
    if window is not None:
        s0, s1 = window
        for i in np.flatnonzero(ok & (tr["s_m"] >= s0) & (tr["s_m"] <= s1)):
            print(
                f"s={tr['s_m'][i]:7.2f} yaw={math.degrees(tr['yaw_rad'][i]):7.1f} "
                f"state={int(tr['agent_state'][i])} "
                f"teacher={tr['teacher_correction_deg'][i]:6.1f} "
                f"| #{idx[i]} round {int(places[i, 0])} {FRAME_KINDS[int(places[i, 1])]} "
                f"{prev[i]}->{state[i]} {heading[i]:+.1f} deg, taught at s={places[i, 5]:.2f} "
                f"yaw={places[i, 4]:.1f}, {dxy[i]:.2f} m away"
            )
    print(json.dumps(summary))


if __name__ == "__main__":
    args = sys.argv[1:]
    if len(args) not in (4, 6):
        sys.exit(__doc__)
    main(*args[:4], window=tuple(map(float, args[4:])) if len(args) == 6 else None)

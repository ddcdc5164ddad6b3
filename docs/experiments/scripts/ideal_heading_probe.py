"""The straight hold fed a heading that does not slip (any_floor.md, "The straight held by the
odometer"): a probe, not an option.

The drive gives the agent, instead of the odometer's change of heading, the robot's true one
(the pose's yaw from frame to frame), as an ideal gyro would; the odometer's distance is kept.
Each drive is 5 laps with lighting and passers-by, as the yardstick's cells drive.

    .venv/bin/python docs/experiments/scripts/ideal_heading_probe.py MODEL WORLD SEEDS HOLD_DEG
    (SEEDS: drive seeds, comma-separated; HOLD_DEG: straight_hold_deg)
"""

import json
import math
import sys

import shoslif_sim.experiments.rollout as rollout
from shoslif_sim.experiments.drive import drive
from shoslif_sim.registry import load_agent

RANDOMISED = {"randomize.lighting": True, "randomize.passers_by": True}
_last_yaw: dict[int, float] = {}


def true_heading_feed(agent, info: dict) -> None:
    """``rollout.feed_odometry`` with the true change of heading (0 on an episode's first
    frame)."""
    if "odometry_ds_m" not in info:
        return
    yaw, key = float(info["yaw_rad"]), id(agent)
    d = 0.0
    if key in _last_yaw and info.get("step", 1) != 0:
        d = (yaw - _last_yaw[key] + math.pi) % (2 * math.pi) - math.pi
    _last_yaw[key] = yaw
    agent.observe_odometry(float(info["odometry_ds_m"]), d)


def main(model: str, world: str, seeds: str, hold_deg: str) -> None:
    rollout.feed_odometry = true_heading_feed  # what the drive's pilot calls
    for seed in (int(s) for s in seeds.split(",")):
        agent = load_agent(model)
        agent.set_params(straight_hold_deg=float(hold_deg))
        _last_yaw.clear()
        r = drive(agent, world, 5, seed=seed, env_config=RANDOMISED)
        failures = [(f["lap"], f["s_m"], f["junction_type"]) for f in r["failures"]]
        print(json.dumps({"world": world, "seed": seed, "laps": r["laps_completed"],
                          "failures": failures}), flush=True)  # fmt: skip


if __name__ == "__main__":
    if len(sys.argv) != 5:
        sys.exit(__doc__)
    main(*sys.argv[1:])

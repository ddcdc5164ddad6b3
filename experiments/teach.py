"""Teaching while driving (thesis chapter 3): the incremental learner learns from the teacher
on the fly, first while the teacher drives, then while it drives itself.

Round 0: the teacher drives the route (with the human's wobble) and every frame is learned or
rejected.  Rounds 1, 2, ...: the learner drives; at every frame the teacher's correction is
compared with the learner's command, and where they differ by more than the tolerance the
teacher's correction is learned and executed (the teacher takes the joystick), otherwise the
learner's command is executed.  This is the thesis's "continue to learn at each location until
all presented samples are rejected", and the DAgger scheme of aggregating expert labels on the
learner's own states.  After each round the learner drives the route alone, and teaching stops
once a round learned nothing and the learner completed the route.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from envs import CorridorEnv, Driver

from .drive import drive


def teach(agent, world: str, rounds: int = 8, seed: int = 0, env_config: dict | None = None,
          progress: bool = False) -> dict[str, Any]:
    env = CorridorEnv(world, {**(env_config or {}), "laps": 1})
    dt = 1.0 / env.config.physics.control_hz
    L = env.layout.length_m
    max_steps = int(3 * L / env.config.robot.nominal_speed_mps * env.config.physics.control_hz)
    tol = float(agent.tolerance_deg)
    w_speed = float(agent.speed_weight)
    ss = np.random.SeedSequence(seed)
    history = []
    t0 = time.perf_counter()
    try:
        for rnd, child in enumerate(ss.spawn(rounds + 1)):
            obs, info = env.reset(seed=int(child.generate_state(1)[0]))
            driver = Driver(env.teacher, np.random.default_rng(child.spawn(1)[0]), dt)
            frames = accepted = interventions = 0
            outcome = "time_limit"
            for _ in range(max_steps):
                c_t = (info["teacher_correction_deg"], info["teacher_speed_mps"])
                frames += 1
                if rnd == 0 or not hasattr(agent, "tree_"):
                    accepted += agent.learn(obs, *c_t)
                    action = driver.command(*c_t)
                else:
                    c_l = agent.act(obs)
                    gap = np.hypot(c_l.heading_correction_deg - c_t[0],
                                   w_speed * (c_l.speed_mps - c_t[1]))
                    if gap > tol:
                        accepted += agent.learn(obs, *c_t)
                        interventions += 1
                        action = c_t
                    else:
                        action = (c_l.heading_correction_deg, c_l.speed_mps)
                obs, _, term, trunc, info = env.step(np.array(action, np.float32))
                if term:
                    outcome = "collision" if info["collided"] else "goal"
                    break
            check = drive(agent, world, 1, seed=seed + 100 + rnd, env_config=env_config)
            history.append({"round": rnd, "driver": "teacher" if rnd == 0 else "learner",
                            "frames": frames, "accepted": int(accepted),
                            "interventions": interventions,
                            "accepted_total": int(agent.tree_.n_), "outcome": outcome,
                            "learner_completed": check["laps_completed"] == 1,
                            "learner_route_completion": check["route_completion"],
                            "learner_failures": check["failures"]})
            if progress:
                print(f"round {rnd}: {accepted} of {frames} frames learned "
                      f"({agent.tree_.n_} in all); learner alone: "
                      f"{'completed' if check['laps_completed'] else 'failed'} "
                      f"({check['route_completion']:.0%})", flush=True)
            if rnd > 0 and accepted == 0 and check["laps_completed"] == 1:
                break
    finally:
        env.close()
    final = history[-1]
    return {"world": env.layout.spec.name, "rounds": history,
            "accepted_samples": int(agent.tree_.n_), "seen_samples": int(agent.tree_.n_seen_),
            "learner_completed": final["learner_completed"],
            "converged": final["accepted"] == 0 and final["round"] > 0,
            "tree": agent.tree_.stats(), "seconds": round(time.perf_counter() - t0, 2)}

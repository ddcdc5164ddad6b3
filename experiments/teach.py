"""Teaching while driving (thesis chapter 3): the incremental learner learns from the teacher
on the fly, first while the teacher drives, then while it drives itself.

Round 0: the teacher drives the route (with the human's wobble) and every frame is learned or
rejected.  Rounds 1, 2, ...: the learner drives; at every frame the teacher's correction is
compared with the learner's command, and where they differ by more than the tolerance the
teacher's correction is learned and executed (the teacher takes the joystick), otherwise the
learner's command is executed.  This is the thesis's "continue to learn at each location until
all presented samples are rejected", and the DAgger scheme of aggregating expert labels on the
learner's own states.  With ``intervene="safety"`` the teacher takes the joystick only when
the robot strays from the centre line, so that the learner drives into its own mistakes and is
taught there.  After each round the learner drives the route alone, and teaching stops
once a round learned nothing and the learner completed the route.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from shoslif_sim.data import A, S
from shoslif_sim.envs import CorridorEnv, Driver

from .drive import drive


def _learn(agent, obs, prev_state: int, info: dict, how: str) -> int:
    """Present one frame with the teacher's labels to the learner (learned or rejected);
    ``how``: "drive" (a frame of the teacher's drive), "shot" (a fan shot of that drive's
    position), "correction" (a frame of the learner's own drive) or "recovery" (a drive frame
    presented once more with another previous state)."""
    if agent.name == "shoslif-state":
        args = (obs, prev_state, info["state"], info["teacher_correction_deg"])
        if how == "drive":
            return agent.learn_drive_frame(*args)
        if how == "shot":
            return agent.learn_shot(*args)
        return int(agent.learn(*args))
    return int(agent.learn(obs, info["teacher_correction_deg"], info["teacher_speed_mps"]))


def _record(record, image, prev_state: int, info: dict) -> None:
    if record is not None:
        record.append(
            (
                np.array(image, copy=True),
                int(prev_state),
                int(info["state"]),
                float(info["teacher_correction_deg"]),
                float(info["teacher_speed_mps"]),
                (float(info["x_m"]), float(info["y_m"]), float(info["yaw_rad"])),
            )
        )


TURN_OFFSETS_DEG = (-20.0, -10.0, 10.0, 20.0)  # teach's default turn-fan offsets
FAN_OFFSETS_DEG = (-10.0, -5.0, 5.0, 10.0)  # teach's default straight-fan offsets


def fan_shifts(shifts_m, offsets_deg, name: str) -> tuple[float, ...]:
    """``shifts_m`` as floats, checked: one finite shift per fan offset (``ValueError``)."""
    out = tuple(float(d) for d in shifts_m)
    if len(out) != len(offsets_deg) or not all(np.isfinite(out)):
        raise ValueError(
            f"{name} needs one finite shift per fan offset {tuple(offsets_deg)}; got {out}"
        )
    return out


def _fan_shots(env, agent, info, prev_state: int, offsets_deg, record=None, shifts_m=None) -> int:
    """Section 2.6.1's fan: views of the current position at heading offsets, each with the
    teacher's corrected heading, presented to the learner; then back to driving.

    ``shifts_m`` (one per offset, left of the corridor direction positive): the views are
    taken instead from the centre-line point beside the robot moved that far sideways, i.e.
    the fan also shows the robot off the centre line, as the robot finds itself when it
    turns early or late."""
    from shoslif_sim.worlds import Pose2D

    here = Pose2D(info["x_m"], info["y_m"], info["yaw_rad"])
    proj = env.layout.centre.project(here.x_m, here.y_m, s_hint=info["s_m"])
    if shifts_m is not None:
        cx, cy, yaw = env.layout.centre.at(proj.s_m)
        places = [(cx - d * np.sin(yaw), cy + d * np.cos(yaw)) for d in shifts_m]
    else:
        places = [(here.x_m, here.y_m)] * len(offsets_deg)
    n = 0
    for off, (x_m, y_m) in zip(offsets_deg, places):
        pose = Pose2D(float(x_m), float(y_m), float(proj.path_yaw_rad + np.radians(off)))
        reading = env.backend.teleport(pose)
        lab = env.teacher.label(pose, s_hint=info["s_m"])
        shot = dict(
            info,
            state=lab.state,
            teacher_correction_deg=lab.heading_correction_deg,
            teacher_speed_mps=lab.speed_mps,
            x_m=pose.x_m,
            y_m=pose.y_m,
            yaw_rad=pose.yaw_rad,
        )
        n += _learn(agent, reading.image, prev_state, shot, "shot")
        _record(record, reading.image, prev_state, shot)
    env.backend.teleport(here)
    return n


def teach(
    agent,
    world: str,
    rounds: int = 8,
    seed: int = 0,
    env_config: dict | None = None,
    progress: bool = False,
    check_env_config: dict | None = None,
    fan_every_m: float | None = None,
    fan_offsets_deg=FAN_OFFSETS_DEG,
    fan_shift_m=None,
    fan_turn_every_m: float | None = None,
    fan_turn_offsets_deg=TURN_OFFSETS_DEG,
    fan_turn_shift_m=None,
    record: list | None = None,
    intervene: str = "gap",
    safe_lateral_m: float = 0.35,
    safe_heading_deg: float = 25.0,
    recover_every_m: float | None = None,
) -> dict[str, Any]:
    """Teach ``agent`` (``shoslif-incremental`` or ``shoslif-state``) on ``world``; after each
    round the learner drives alone under ``check_env_config`` (default: ``env_config``).

    ``fan_every_m``: during the teacher's drive, every so many metres, also show the views at
    ``fan_offsets_deg`` from the corridor direction (the fan protocol of section 2.6.1);
    ``fan_turn_every_m`` and ``fan_turn_offsets_deg`` do the same where the state is not S;
    ``fan_turn_shift_m`` (one per turn offset, metres left of the centre line) takes those
    views beside the centre line instead of at the robot's position (see ``_fan_shots``);
    ``fan_shift_m`` does the same for the straight fans.
    ``record``: a list that receives every frame the teacher's drive presented (image,
    previous state, state, heading, speed, pose), e.g. to train another agent on the same
    drive.

    ``recover_every_m`` (``shoslif-state`` only): during the teacher's drive, every so many
    metres of a straight (S after S), the frame is also presented with A as the previous
    state and labelled S: section 4.5's "train all the state transitions" for the one
    transition a straight-corridor view can be mistaken into.  A driving agent that confirms
    a false A in a corridor then looks through the attention windows at corridor views that
    say S, and the vote takes it back (without them it only meets A -> A and A -> turn
    samples there).

    ``intervene``: when the teacher takes the joystick in the learner's rounds: ``"gap"``,
    at every frame where the learner's command differs from its own by more than the
    tolerance; ``"safety"``, only once the robot is more than ``safe_lateral_m`` off the
    centre line or ``safe_heading_deg`` off its direction, until it is back within half of
    both (the learner then meets, and is taught, its own mistakes, as in DAgger).  In both,
    every frame of the learner's drive is presented with the teacher's labels, and learned
    where the learner's retrieval is wrong."""
    if intervene not in ("gap", "safety"):
        raise ValueError(f"intervene must be 'gap' or 'safety'; got {intervene!r}")
    if recover_every_m and agent.name != "shoslif-state":
        raise ValueError(
            f"recovery frames (recover_every_m) are for shoslif-state, not {agent.name}"
        )
    if fan_turn_shift_m is not None:
        fan_turn_shift_m = fan_shifts(fan_turn_shift_m, fan_turn_offsets_deg, "fan_turn_shift_m")
    if fan_shift_m is not None:
        fan_shift_m = fan_shifts(fan_shift_m, fan_offsets_deg, "fan_shift_m")
    env = CorridorEnv(world, {**(env_config or {}), "laps": 1})
    # the model remembers its camera; the check drives below use it from here on
    agent.camera_ = env.config.camera.model_dump()
    dt = 1.0 / env.config.physics.control_hz
    L = env.layout.length_m
    max_steps = int(3 * L / env.config.robot.nominal_speed_mps * env.config.physics.control_hz)
    tol = float(agent.tolerance_deg)
    w_speed = float(getattr(agent, "speed_weight", 0.0))
    novelty = getattr(agent, "novelty_stop", None)
    if novelty is not None:
        agent.novelty_stop = False  # no stops while the teacher is watching
    ss = np.random.SeedSequence(seed)
    history = []
    t0 = time.perf_counter()
    try:
        for rnd, child in enumerate(ss.spawn(rounds + 1)):
            obs, info = env.reset(seed=int(child.generate_state(1)[0]))
            driver = Driver(env.teacher, np.random.default_rng(child.spawn(1)[0]), dt)
            frames = accepted = interventions = 0
            outcome = "time_limit"
            agent.reset_state()
            teacher_prev = info["state"]
            last_fan = last_recover = -np.inf
            taking = False
            for _ in range(max_steps):
                c_t = (info["teacher_correction_deg"], info["teacher_speed_mps"])
                frames += 1
                if rnd == 0 or not hasattr(agent, "tree_"):
                    # the teacher drives; the previous state is the teacher's
                    accepted += _learn(agent, obs, teacher_prev, info, "drive")
                    _record(record, obs, teacher_prev, info)
                    if (
                        recover_every_m
                        and info["state"] == S == teacher_prev
                        and info["route_progress_m"] - last_recover >= float(recover_every_m)
                    ):
                        accepted += _learn(agent, obs, A, info, "recovery")
                        last_recover = info["route_progress_m"]
                    in_turn = bool(info["state"] != S and fan_turn_every_m)
                    every = fan_turn_every_m if in_turn else fan_every_m
                    if every and info["route_progress_m"] - last_fan >= float(every):
                        accepted += _fan_shots(
                            env,
                            agent,
                            info,
                            teacher_prev,
                            fan_turn_offsets_deg if in_turn else fan_offsets_deg,
                            record,
                            fan_turn_shift_m if in_turn else fan_shift_m,
                        )
                        last_fan = info["route_progress_m"]
                    action = driver.command(*c_t)
                else:
                    # the learner drives; the previous state is the learner's own
                    prev = getattr(agent, "state", teacher_prev)
                    c_l = agent.act(obs)
                    gap = np.hypot(
                        c_l.heading_correction_deg - c_t[0], w_speed * (c_l.speed_mps - c_t[1])
                    )
                    accepted += _learn(agent, obs, prev, info, "correction")
                    if intervene == "safety":
                        lat = abs(info["lateral_m"]) / float(safe_lateral_m)
                        err = abs(info["heading_error_deg"]) / float(safe_heading_deg)
                        taking = max(lat, err) > (0.5 if taking else 1.0)
                    else:
                        taking = gap > tol
                    if taking:  # the teacher takes the joystick
                        interventions += 1
                        action = c_t
                    else:
                        action = (c_l.heading_correction_deg, c_l.speed_mps)
                teacher_prev = info["state"]
                obs, _, term, trunc, info = env.step(np.array(action, np.float32))
                if term:
                    outcome = "collision" if info["collided"] else "goal"
                    break
            if hasattr(agent, "end_drive"):
                agent.end_drive()
            if novelty is not None:
                agent.novelty_stop = novelty
            check = drive(
                agent,
                world,
                1,
                seed=seed + 100 + rnd,
                env_config=check_env_config if check_env_config is not None else env_config,
            )
            if novelty is not None:
                agent.novelty_stop = False
            history.append(
                {
                    "round": rnd,
                    "driver": "teacher" if rnd == 0 else "learner",
                    "frames": frames,
                    "accepted": int(accepted),
                    "interventions": interventions,
                    "accepted_total": int(agent.tree_.n_),
                    "outcome": outcome,
                    "learner_completed": check["laps_completed"] == 1,
                    "learner_route_completion": check["route_completion"],
                    "learner_failures": check["failures"],
                }
            )
            if progress:
                print(
                    f"round {rnd}: {accepted} of {frames} frames learned "
                    f"({agent.tree_.n_} in all); learner alone: "
                    f"{'completed' if check['laps_completed'] else 'failed'} "
                    f"({check['route_completion']:.0%})",
                    flush=True,
                )
            if rnd > 0 and accepted == 0 and check["laps_completed"] == 1:
                break
    finally:
        env.close()
        if novelty is not None:
            agent.novelty_stop = novelty
    final = history[-1]
    return {
        "world": env.layout.spec.name,
        "rounds": history,
        "accepted_samples": int(agent.tree_.n_),
        "seen_samples": int(agent.tree_.n_seen_),
        "learner_completed": final["learner_completed"],
        "converged": final["accepted"] == 0 and final["round"] > 0,
        "tree": agent.tree_.stats(),
        "seconds": round(time.perf_counter() - t0, 2),
        "laps_taught": len(history),
        "teaching": {
            "fan_every_m": fan_every_m,
            "fan_offsets_deg": list(fan_offsets_deg),
            "fan_shift_m": None if fan_shift_m is None else list(fan_shift_m),
            "fan_turn_every_m": fan_turn_every_m,
            "fan_turn_offsets_deg": list(fan_turn_offsets_deg),
            "fan_turn_shift_m": None if fan_turn_shift_m is None else list(fan_turn_shift_m),
            "recover_every_m": recover_every_m,
            "intervene": intervene,
            "safe_lateral_m": safe_lateral_m,
            "safe_heading_deg": safe_heading_deg,
        },
    }

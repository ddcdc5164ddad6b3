"""The teacher: labels of known poses, and full teacher laps without collision."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shoslif_sim.envs import CorridorEnv, Teacher
from shoslif_sim.vocabulary import LZ, RZ, STATE_NAMES, A, L, Pose2D, R, S
from shoslif_sim.worlds import load_layout
from tests.conftest import teacher_drive


@pytest.fixture(scope="module")
def teacher():
    return Teacher(load_layout("eb3_loop"))


def test_corrected_heading_of_known_poses(teacher):
    look = teacher.cfg.lookahead_m
    # on the centre line, rotated 10 degrees left of the corridor: correct 10 degrees right
    lab = teacher.label(Pose2D(20.0, 0.0, math.radians(10)))
    assert lab.heading_correction_deg == pytest.approx(-10.0, abs=0.01)
    assert lab.state == S and lab.lateral_m == pytest.approx(0.0, abs=1e-9)
    assert lab.heading_error_deg == pytest.approx(10.0, abs=1e-6)
    # 0.1 m left of the centre line, heading along it: steer right by atan(0.1 / lookahead)
    lab = teacher.label(Pose2D(20.0, 0.1, 0.0))
    assert lab.heading_correction_deg == pytest.approx(
        -math.degrees(math.atan(0.1 / look)), abs=0.01
    )
    assert lab.lateral_m == pytest.approx(0.1)
    assert lab.speed_mps == teacher.robot.nominal_speed_mps
    # a big correction slows the robot down
    lab = teacher.label(Pose2D(20.0, 0.0, math.radians(-25)))
    assert lab.heading_correction_deg > 10 and lab.speed_mps == teacher.cfg.slow_speed_mps


def test_states_and_speed_around_a_corner(teacher):
    lay = teacher.layout
    z = lay.zones[0]  # corner 1, a T turning left
    x, y, yaw = lay.centre.at(z.s_enter - 1.0)
    lab = teacher.label(Pose2D(x, y, yaw))
    assert lab.state == A and lab.speed_mps == teacher.cfg.slow_speed_mps
    assert lab.corner == 1 and lab.junction_type == "T"
    x, y, yaw = lay.centre.at((z.s_enter + z.s_exit) / 2)
    lab = teacher.label(Pose2D(x, y, yaw))
    assert lab.state == L and lab.heading_correction_deg > 5  # still turning left
    x, y, yaw = lay.centre.at(lay.zones[3].s_enter + 1.0)  # inside the RZ
    assert teacher.label(Pose2D(x, y, yaw)).state == RZ


def _laps(world, seed=0):
    env = CorridorEnv(world)
    try:
        infos = teacher_drive(env, seed=seed)
    finally:
        env.close()
    return env, infos


def _state_runs(infos):
    seq = []
    for i in infos:
        if not seq or seq[-1] != i["state"]:
            seq.append(i["state"])
    return seq


def test_teacher_lap_of_eb2_corner():
    env, infos = _laps("eb2_corner")
    last = infos[-1]
    assert last["goal_reached"] and not any(i["collided"] for i in infos)
    assert [STATE_NAMES[s] for s in _state_runs(infos)] == ["S", "A", "L", "S", "A", "L", "S"]
    assert max(abs(i["lateral_m"]) for i in infos) < 0.5


def test_teacher_lap_of_eb3_loop_labels_every_junction_in_order():
    env, infos = _laps("eb3_loop", seed=1)
    assert infos[-1]["goal_reached"] and not any(i["collided"] for i in infos)
    assert infos[-1]["lap"] == 1
    passed = []
    for i in infos:
        if i["distance_to_junction_m"] <= 0 and (not passed or passed[-1] != i["junction"]):
            passed.append(i["junction"])
    assert passed == [0, 1, 2, 3, 4, 5]
    corners = []
    for i in infos:
        if i["state"] not in (S, A) and (not corners or corners[-1] != i["corner"]):
            corners.append(i["corner"])
    assert corners == [1, 2, 3, 4, 5, 6]
    runs = [STATE_NAMES[s] for s in _state_runs(infos)]
    assert runs == "S A L S A L S A LZ S A RZ S A L S A L S".split()
    counts = np.bincount([i["state"] for i in infos], minlength=6)
    # every state of the loop is there; R cannot be: a simple loop with one L and three T
    # junctions must turn left at all four of them (#left - #right turns = 4)
    assert all(counts[k] > 20 for k in (S, A, L, LZ, RZ)) and counts[R] == 0
    assert max(abs(i["lateral_m"]) for i in infos) < 0.5


def test_teacher_lap_of_square_road_stays_on_the_road():
    env, infos = _laps("square_road")
    assert infos[-1]["goal_reached"] and not any(i["collided"] for i in infos)


def test_right_turns_and_a_t_taken_right_are_labelled_r(tmp_path):
    """The state that eb3_loop cannot have: a right corner and a T junction turned right."""
    from tests.conftest import write_world

    path = write_world(
        tmp_path,
        {
            "schema": "shoslif-sim/world-1",
            "name": "rights",
            "seed": 2,
            "start": {"x_m": 0.0, "y_m": 0.0, "yaw_deg": 0},
            "route": {
                "closed": False,
                "segments": [
                    {"corridor": {"length_m": 7.0}},
                    {"junction": {"type": "R"}},
                    {"corridor": {"length_m": 7.0}},
                    {"junction": {"type": "T", "turn": "R", "branch": "S"}},
                    {"corridor": {"length_m": 6.0}},
                ],
            },
        },
    )
    env, infos = _laps(str(path))
    assert infos[-1]["goal_reached"] and not any(i["collided"] for i in infos)
    assert [STATE_NAMES[s] for s in _state_runs(infos)] == ["S", "A", "R", "S", "A", "R", "S"]
    # two right turns: corrections to the right (negative) and the robot ends facing -x
    turns = [i["teacher_correction_deg"] for i in infos if i["state"] == R]
    assert min(turns) < -3 and np.mean(turns) < 0
    assert abs(abs(infos[-1]["yaw_rad"]) - math.pi) < math.radians(10)

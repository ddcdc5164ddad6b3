"""The closed-loop driver's per-lap figures (issue 21's soak): laps split where the env's lap
count goes up or an episode ends, the agent's own time per decision, the process's memory."""

from __future__ import annotations

import numpy as np
import pytest

from shoslif_sim.experiments.closed_loop import failure_key
from shoslif_sim.experiments.drive import _LapMeter, _TimedPilot, rss_mib
from shoslif_sim.experiments.rollout import failure_place
from shoslif_sim.vocabulary import Command
from shoslif_sim.worlds import load_layout


class _Agent:
    name = "fake"

    def reset_state(self):
        pass

    def act(self, obs):
        return Command(0.0, 0.5)


def _steps(meter, laps):
    """An episode whose env reports the lap counts ``laps`` after its steps."""
    pilot, step = meter.pilot, meter.on_step()
    for lap in laps:
        pilot.command(None, {}, 0)
        step({"lap": lap})


def test_a_loops_laps_close_where_the_lap_count_goes_up_and_a_failed_lap_where_it_ends():
    meter = _LapMeter(_TimedPilot(_Agent()), closed=True)
    _steps(meter, [0, 0, 0, 1, 1, 1])  # a lap of 4 steps, then 2 steps and a collision
    meter.end_episode("collision")
    _steps(meter, [0, 0, 1])  # the next episode: a lap of 3 steps, its goal
    meter.end_episode("goal")  # closed by the lap count already: not counted twice
    s = meter.summary()
    rows = s["per_lap"]
    assert [r["outcome"] for r in rows] == ["goal", "collision", "goal"]
    assert [r["steps"] for r in rows] == [4, 2, 3]
    assert [r["lap"] for r in rows] == [0, 1, 2]
    assert all(r["retrievals_per_s"] > 0 and r["wall_s"] >= 0 for r in rows)
    if rss_mib() is not None:  # Linux
        rss = [r["rss_mib"] for r in rows]
        assert s["memory_growth"] == pytest.approx(rss[-1] / rss[0] - 1.0, abs=1e-3)
    rates = [r["retrievals_per_s"] for r in rows]
    assert s["retrieval_rate_ratio"] == pytest.approx(np.mean(rates[1:]) / rates[0], rel=1e-3)


def test_an_open_routes_lap_is_its_episode_and_one_lap_has_no_growth_figures():
    meter = _LapMeter(_TimedPilot(_Agent()), closed=False)
    _steps(meter, [0, 0, 0])
    meter.end_episode("goal")
    s = meter.summary()
    assert [(r["outcome"], r["steps"]) for r in s["per_lap"]] == [("goal", 3)]
    assert s["memory_growth"] is None and s["retrieval_rate_ratio"] is None


def test_rss_is_the_resident_memory_the_kernel_reports():
    got = rss_mib()
    if got is None:
        pytest.skip("no /proc/self/statm here")
    with open("/proc/self/status") as f:
        vm = next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))
    assert got == pytest.approx(vm / 1024, rel=0.05)


def test_a_failure_is_placed_at_its_junction_only_inside_the_junctions_zone():
    """The env attributes a failure to the *next* junction; its place says whether it was in
    that junction's zone (approach to clear) or on the straight before it."""
    lay = load_layout("eb3_loop")
    z = next(z for z in lay.zones if z.type == "LZ")
    inside = [z.s_approach + 0.01, (z.s_enter + z.s_exit) / 2, z.s_clear - 0.01]
    before = [z.s_approach - 0.5, z.s_approach - 3.0]
    assert [failure_place(lay, {"s_m": s}) for s in inside] == ["junction"] * 3
    for s in before:
        assert lay.next_zone(s)[0] is z  # the env names the LZ for these too
        assert failure_place(lay, {"s_m": s}) == "straight"
    assert failure_place(lay, {}) == "unknown"
    assert failure_key({"junction_type": "LZ", "place": "straight"}) == "S>LZ"
    assert failure_key({"junction_type": "LZ", "place": "junction"}) == "LZ"
    assert failure_key({"junction_type": "LZ"}) == "LZ"  # results written before places
    assert failure_key({"junction_type": "", "place": "straight"}) == "none"  # none ahead
    # a junction passed straight (random:135's T, turn S) has no A: its zone starts at its entry
    gen = load_layout("random:135")
    t = next(z for z in gen.zones if z.type == "T" and not z.turns)
    assert failure_place(gen, {"s_m": t.s_enter - 0.5}) == "straight"
    assert failure_place(gen, {"s_m": t.s_enter + 0.1}) == "junction"

"""Chapter 4's artefacts from given figures: Table B.1 beside the thesis's, the failures of a
drive by corner, the networks on the loop (section 4.6.3), and every claim of the chapter
evaluated both ways on hand-made figures (no teaching, no driving)."""

from __future__ import annotations

import csv
import json
from types import SimpleNamespace

import numpy as np
import pytest

from shoslif_sim.experiments.chapters import chapter4 as ch4
from shoslif_sim.worlds import load_layout

EB3 = {1: "T", 2: "L", 3: "LZ", 4: "RZ", 5: "T", 6: "T"}


def verdict(claims, n: int, figures: dict) -> bool:
    got = claims[n].check(figures)
    assert got["ours"] != "-", got  # measured from these figures
    return got["holds"]


def fail(lap: int, corner: int, kind: str = "collision", s_m: float = 0.0) -> dict:
    return {
        "lap": lap,
        "kind": kind,
        "corner": corner,
        "junction": corner - 1,
        "junction_type": EB3.get(corner, ""),
        "s_m": s_m,
        "pose": [0.0, 0.0, 0.0],
    }


def drive_result(laps: int, failures: list[dict], route_completion: float = 0.5) -> dict:
    return {
        "laps": laps,
        "laps_completed": laps - len(failures),
        "collisions": sum(f["kind"] == "collision" for f in failures),
        "novelty_stops": sum(f["kind"] == "novelty_stop" for f in failures),
        "route_completion": route_completion,
        "failures": failures,
        "steps": 6 * 3600,
        "trajectories": [([[0.0, 0.0], [1.0, 0.0]], "collision")] * len(failures),
    }


# ------------------------------------------------------------------------------ Table B.1
def test_table_b1_writes_ours_and_the_thesiss_matrix_with_their_sums(tmp_path):
    ours = np.arange(36).reshape(6, 6)
    files = ch4.write_transition_table(tmp_path / "t", ours, ch4.THESIS_TABLE_B1, title="B.1")
    rows = list(csv.reader(open(files["csv"])))
    assert rows[0] == ["matrix", "previous \\ current", "S", "A", "L", "LZ", "R", "RZ", "sum"]
    assert len(rows) == 1 + 2 * 7
    assert rows[1] == ["ours", "S", "0", "1", "2", "3", "4", "5", "15"]
    assert rows[7] == ["ours", "sum"] + [str(v) for v in ours.sum(0)] + [str(ours.sum())]
    assert rows[9] == ["thesis", "A", "0", "21", "18", "6", "3", "3", "51"]
    assert rows[14] == ["thesis", "sum", "111", "44", "62", "15", "26", "14", "272"]
    md = open(files["markdown"]).read()
    assert "| thesis | RZ | 3 | 0 | 0 | 0 | 0 | 11 | 14 |" in md and md.startswith("### B.1")


def test_the_thesiss_table_b1_is_appendix_bs():
    t = np.array(ch4.THESIS_TABLE_B1)
    assert t.sum() == ch4.THESIS["learned_samples"] == 272
    assert t.sum(1).tolist() == [117, 51, 52, 12, 26, 14]
    assert t.sum(0).tolist() == [111, 44, 62, 15, 26, 14]


def test_transition_structure_names_the_transitions_one_matrix_lacks():
    same = ch4.transition_structure(ch4.THESIS_TABLE_B1, ch4.THESIS_TABLE_B1)
    assert same["only_ours"] == same["only_thesis"] == [] and same["turn_not_from_A"] == {}
    assert same["diagonal_share"] == same["thesis_diagonal_share"] == round(202 / 272, 3)
    ours = np.array(ch4.THESIS_TABLE_B1)
    ours[1, 0] = 7  # A -> S (recovery frames)
    ours[0, 2] = 2  # S -> L, straight into a turn
    ours[1, 5] = ours[5, 5] = ours[5, 0] = 0  # no RZ at all
    got = ch4.transition_structure(ours, ch4.THESIS_TABLE_B1)
    assert got["only_ours"] == ["S->L", "A->S"]
    assert got["only_thesis"] == ["A->RZ", "RZ->S", "RZ->RZ"]
    assert got["turn_not_from_A"] == {"S->L": 2}


def table_figures(ours) -> dict:
    ours = np.asarray(ours)
    return {
        "transitions": ours.tolist(),
        "learned": int(ours.sum()),
        "thesis_learned": 272,
        **ch4.transition_structure(ours, ch4.THESIS_TABLE_B1),
    }


def test_table_b1_claims_hold_for_the_thesiss_own_matrix_and_fail_for_another():
    claims = ch4.TABLE_B1_CLAIMS
    good = table_figures(ch4.THESIS_TABLE_B1)
    assert all(verdict(claims, i, good) for i in range(len(claims)))
    bad = np.array(ch4.THESIS_TABLE_B1) * 10
    bad[1, 0], bad[0, 2] = 5, 4  # A -> S, S -> L
    np.fill_diagonal(bad, 1)  # 715 samples, 6 of them on the diagonal
    f = table_figures(bad)
    assert not any(verdict(claims, i, f) for i in range(len(claims)))
    assert "A->S" in claims[1].check(f)["why"] and "S->L x4" in claims[2].check(f)["why"]


# ---------------------------------------------------------------------- failures by corner
def test_failures_by_corner_counts_kinds_and_the_laps_past_each_corner():
    d = drive_result(
        5,
        [fail(0, 1, s_m=61.0), fail(1, 4, "novelty_stop"), fail(2, 1), fail(4, 3, "time_limit")],
    )
    got = ch4.failures_by_corner(d, EB3)
    assert list(got["by_corner"]) == ["1", "3", "4"]  # in driving order
    assert got["by_corner"]["1"] == {
        "type": "T",
        "failures": 2,
        "collisions": 2,
        "novelty_stops": 0,
        "time_limits": 0,
    }
    assert got["by_corner"]["4"]["novelty_stops"] == 1 and got["by_corner"]["3"]["time_limits"]
    # 1 completed lap passed every corner; the lap failing at 4 passed 1-3, the one at 3, 1-2
    assert got["passed"] == {"1": 3, "2": 3, "3": 2, "4": 1, "5": 1, "6": 1}
    assert got["passed_first_corner"] is True
    assert got["failures"][0] == {"lap": 0, "kind": "collision", "corner": 1, "type": "T",
                                  "s_m": 61.0}  # fmt: skip
    stuck = ch4.failures_by_corner(drive_result(2, [fail(0, 1), fail(1, 1)]), EB3)
    assert stuck["passed_first_corner"] is False and stuck["passed"]["1"] == 0
    assert ch4.where_failed(stuck["by_corner"]) == "corner 1 (T) x2"
    assert ch4.where_failed({}) == "no failure"


def test_failures_past_the_last_corner_of_an_open_route_passed_every_corner():
    got = ch4.failures_by_corner(drive_result(1, [fail(0, 0)]), {1: "L", 2: "L"})
    assert got["passed"] == {"1": 1, "2": 1} and got["by_corner"]["0"]["type"] == "-"


# ------------------------------------------------------------------- networks on the loop
def network_figures(per_net: dict[str, list[dict]], laps: int = 3, state_rc: float = 1.0):
    nets = {}
    for name, fails in per_net.items():
        d = drive_result(laps, fails, route_completion=0.3)
        nets[name] = {**d, **ch4.failures_by_corner(d, EB3), "fit_s": 1.0}
    return {
        "world": "eb3_loop",
        "corner_types": {str(c): t for c, t in EB3.items()},
        "state_based_route_completion": state_rc,
        "networks": nets,
    }


def test_networks_loop_claims_on_failures_at_corners_3_and_4():
    claims = ch4.NETWORKS_LOOP_CLAIMS
    f = network_figures({"alvinn": [fail(0, 3), fail(1, 4)], "robin": [fail(0, 4), fail(1, 2)]})
    assert [verdict(claims, i, f) for i in range(4)] == [True, True, True, True]
    assert "alvinn: corner 3 (LZ) x1; corner 4 (RZ) x1" in claims[1].check(f)["ours"]


def test_networks_loop_claims_fail_where_the_networks_fail_elsewhere_or_drive_well():
    claims = ch4.NETWORKS_LOOP_CLAIMS
    at1 = network_figures({"alvinn": [fail(i, 1) for i in range(3)], "robin": [fail(0, 2)]})
    assert verdict(claims, 0, at1)  # they fail ...
    assert not verdict(claims, 1, at1)  # ... but not at corners 3 and 4
    why = claims[1].check(at1)["why"]
    assert "0 of 4 failures at corners 3 and 4" in why and "alvinn 0" in why
    assert not verdict(claims, 2, at1)  # alvinn never got past corner 1
    assert claims[2].check(at1)["ours"] == (
        "alvinn: past corner 1 in 0 of 3 laps; robin: past corner 1 in 3 of 3 laps"
    )
    assert claims[2].check(at1)["why"] == "never past the first corner: alvinn"
    clean = network_figures({"alvinn": [], "robin": [fail(0, 4)]}, state_rc=0.2)
    assert not verdict(claims, 0, clean) and "alvinn" in claims[0].check(clean)["why"]
    assert not verdict(claims, 3, clean)  # shoslif-state did not get farther
    eb2 = network_figures({"alvinn": [fail(0, 2)]})
    eb2["corner_types"] = {"1": "L", "2": "L"}
    eb2["world"] = "eb2_corner"
    assert "eb2_corner has no corner 3 or 4" in claims[1].check(eb2)["why"]


def test_the_networks_loop_artefact_reports_each_network_by_corner(tmp_path):
    lay = load_layout("eb3_loop")
    drives = {
        "alvinn": drive_result(3, [fail(0, 1), fail(1, 1), fail(2, 3, "novelty_stop")], 0.1),
        "robin": drive_result(3, [fail(0, 2), fail(1, 4), fail(2, 4)], 0.3),
    }
    ctx = SimpleNamespace(
        networks={"networks": {n: {"fit_s": 2.0, "drive": d} for n, d in drives.items()}},
        run={"teacher_frames": 100, "state_drive": {"route_completion": 1.0}},
        out=tmp_path,
        layout=lay,
        world="eb3_loop",
        settings=SimpleNamespace(network_laps=3),
    )
    res = ch4.networks_loop(ctx)
    assert res["corner_types"] == {str(c): t for c, t in EB3.items()}
    a, r = res["networks"]["alvinn"], res["networks"]["robin"]
    assert a["by_corner"]["1"]["collisions"] == 2 and a["by_corner"]["3"]["novelty_stops"] == 1
    assert a["passed_first_corner"] and r["passed"]["4"] == 0 and r["passed"]["3"] == 2
    md = open(res["files"]["markdown"]).read()
    assert "| MLP (alvinn) | 3 | 0 | 2 | 1 | 0.1 | corner 1 (T) x2; corner 3 (LZ) x1 |" in md
    assert "| RBFN (robin) | 3 | 0 | 3 | 0 | 0.3 | corner 2 (L) x1; corner 4 (RZ) x2 |" in md
    assert (tmp_path / "networks_loop.png").stat().st_size > 1000
    assert json.loads((tmp_path / "networks_loop.json").read_text())["networks"]["robin"][
        "by_corner"
    ] == json.loads(json.dumps(r["by_corner"]))
    held = [c.check(res)["holds"] for c in ch4.NETWORKS_LOOP_CLAIMS]
    assert held == [True, False, True, True]  # 3 of 6 failures at corners 3 and 4: not most
    assert ch4.NETWORKS_LOOP_CLAIMS[1].check(res)["ours"].startswith("alvinn: corner 1")


# ------------------------------------------------------------------------------ closed loop
def closed_figures(state_fails, stateless_fails, laps: int = 10) -> dict:
    sb = drive_result(laps, state_fails, 1.0 if not state_fails else 0.5)
    sl = drive_result(3, stateless_fails, 0.1)
    fb, fl = ch4.failures_by_corner(sb, EB3), ch4.failures_by_corner(sl, EB3)
    return {
        "state_based": {**sb, "driven_h": 1.0},
        "stateless": {**sl, "driven_h": 0.1},
        "state_based_by_corner": fb["by_corner"],
        "stateless_by_corner": fl["by_corner"],
        "stateless_passed": fl["passed"],
    }


def test_closed_loop_claims_both_ways():
    claims = ch4.CLOSED_LOOP_CLAIMS
    thesis_like = closed_figures([], [fail(0, 4), fail(1, 4), fail(2, 1)])
    assert [verdict(claims, i, thesis_like) for i in range(4)] == [True] * 4
    ours_like = closed_figures([fail(5, 3)], [fail(i, 1) for i in range(3)])
    assert [verdict(claims, i, ours_like) for i in range(4)] == [False, True, False, True]
    assert "corner 3 (LZ) x1" in claims[0].check(ours_like)["why"]
    why = claims[2].check(ours_like)["why"]
    assert "corner 1 (T) x3" in why and "laps past corner 3: 0" in why
    sl_fine = closed_figures([], [])
    sl_fine["stateless"]["route_completion"] = 1.0
    assert not verdict(claims, 1, sl_fine) and not verdict(claims, 3, sl_fine)


# ------------------------------------------------------------------------------- Fig. 4.8
def test_state_sequence_figures_and_the_fig_4_8_claims():
    S, A, L, RZ = 0, 1, 2, 5
    clean = [S, S, A, A, L, L, S, S, A, RZ, RZ, S]
    f = {**ch4.state_sequence_figures(clean, clean), "laps_shown": 3}
    assert f == {
        "state_changes": 6,
        "turn_entries": 2,
        "turn_entries_from_A": 2,
        "teacher_turn_entries": 2,
        "laps_shown": 3,
    }
    claims = ch4.FIG_4_8_CLAIMS
    assert [verdict(claims, i, f) for i in range(3)] == [True, True, True]
    flicker = [S, A, S, A, S, L, L, S, A, S, A, RZ, S]  # S -> L straight, and false As
    g = {**ch4.state_sequence_figures(flicker, clean + [S]), "laps_shown": 1}
    assert g["turn_entries"] == 2 and g["turn_entries_from_A"] == 1
    assert [verdict(claims, i, g) for i in range(3)] == [False, False, False]
    assert "1 entries into a turn state came from another state" in claims[0].check(g)["why"]


# ------------------------------------------------------------------------------- Fig. 4.9
def test_turn_order_reads_the_commands_sign_sequence():
    assert ch4.turn_order([0, -3, -20, -8, 4, 25, 10, 0]) == "right then left"
    assert ch4.turn_order([0, 20, 3, -15]) == "left then right"
    assert ch4.turn_order([1, 30, 2]) == "left" and ch4.turn_order([-9]) == "right"
    assert ch4.turn_order([-7, 0, 23, 10]) == "left"  # a small correction is not a turn
    assert ch4.turn_order([-12, 0, 23, 10]) == "right then left"
    assert ch4.turn_order([1, -2, 4]) is None and ch4.turn_order([]) is None


def test_the_longest_straight_of_the_loop_is_between_corners_6_and_1():
    lay = load_layout("eb3_loop")
    a, b = ch4.longest_straight(lay)
    z = {z.corner: z for z in lay.zones}
    assert a == pytest.approx(z[6].s_clear + 2.0)
    assert b == pytest.approx(z[1].s_approach + lay.length_m - 2.0)  # round the loop
    a, b = ch4.longest_straight(load_layout("eb2_corner"))  # an open route
    zs = load_layout("eb2_corner").zones
    assert a >= 0 and b > a and not any(z.s_approach < b and z.s_clear > a for z in zs)


def test_fig_4_9_claims_both_ways():
    claims = ch4.FIG_4_9_CLAIMS

    def figs(peaks: dict, order, straight_max: float) -> dict:
        corners = {c: {"type": t, "peak_command_deg": p} for c, (t, p) in peaks.items()}
        return {
            "world": "eb3_loop",
            "corners": corners,
            "left_turns": [c for c, v in corners.items() if v["type"] == "L"],
            "rz_turn_order": order,
            "rz_on_route": "RZ" in [t for t, _ in peaks.values()],
            "straight_max_abs_deg": straight_max,
            "straight_std_deg": 1.0,
        }

    good = figs({"1": ("T", 30.0), "2": ("L", 40.0), "4": ("RZ", -30.0)}, "right then left", 5)
    assert [verdict(claims, i, good) for i in range(3)] == [True, True, True]
    bad = figs({"1": ("T", 30.0), "2": ("L", -40.0), "4": ("RZ", 8.0)}, "left then right", 5)
    assert [verdict(claims, i, bad) for i in range(3)] == [False, False, False]
    assert claims[1].check(bad)["why"] == "its commands turned left then right"
    eb2 = {**figs({"1": ("L", 30.0)}, None, 1), "world": "eb2_corner"}
    assert claims[1].check(eb2) == {
        "holds": False,
        "thesis": "right then left",
        "ours": "no RZ on eb2_corner",
        "why": "eb2_corner has no RZ",
    }
    short = {**figs({"1": ("T", 30.0)}, None, 1), "rz_on_route": True}  # stopped before it
    assert claims[1].check(short)["why"] == "the drive shown did not reach the RZ"
    assert claims[1].check(short)["ours"] == "not reached"


# ------------------------------------------------------------------------------ Fig. 4.10
def test_fig_4_10_claims_both_ways_and_skipped():
    claims = ch4.FIG_4_10_CLAIMS

    def figs(sl, sb) -> dict:
        def one(a, n, total):
            return {"arrivals_at_corner_4": a, "failures_at_corner_4": n, "failures": total}

        return {ch4.STATELESS_4: one(*sl), ch4.STATE_4: one(*sb)}

    assert [verdict(claims, i, figs((3, 2, 3), (10, 0, 0))) for i in range(2)] == [True, True]
    never = figs((0, 0, 3), (10, 1, 1))
    assert [verdict(claims, i, never) for i in range(2)] == [False, False]
    assert claims[0].check(never)["why"] == "it did not fail at corner 4 (it never got there)"
    skipped = claims[0].check({"skipped": "eb2_corner has no corner 4"})
    assert skipped["holds"] is False and skipped["why"] == "eb2_corner has no corner 4"


# ------------------------------------------------------------------------------ Fig. 4.13
def test_fig_4_13_claims_both_ways():
    claims = ch4.FIG_4_13_CLAIMS
    fast = {"max_ms": 40.0, "median_ms": 8.0, "share_under_300ms": 1.0, "total_s": 5.0,
            "samples": 589, "retrieval_hz": 350.0}  # fmt: skip
    assert [verdict(claims, i, fast) for i in range(4)] == [True] * 4
    slow = {"max_ms": 1500.0, "median_ms": 400.0, "share_under_300ms": 0.2, "total_s": 100.0,
            "samples": 272, "retrieval_hz": 4.0}  # fmt: skip
    assert [verdict(claims, i, slow) for i in range(4)] == [False] * 4


def test_every_chapter_4_claim_needs_its_figures():
    for claims in (
        ch4.CLOSED_LOOP_CLAIMS,
        ch4.FIG_4_8_CLAIMS,
        ch4.FIG_4_9_CLAIMS,
        ch4.FIG_4_10_CLAIMS,
        ch4.TABLE_B1_CLAIMS,
        ch4.FIG_4_13_CLAIMS,
        ch4.NETWORKS_LOOP_CLAIMS,
    ):
        for c in claims:
            for probe in ({}, {"skipped": "x"}):
                with pytest.raises((KeyError, IndexError, TypeError)):
                    c.holds(probe)


def test_the_networks_are_registered_agents_that_learn_from_drives():
    from shoslif_sim.experiments.chapters import chapter_settings
    from shoslif_sim.experiments.config import CONFIG_DIR, load_config

    shipped = load_config(CONFIG_DIR / "chapter4.yaml").settings
    s = chapter_settings("chapter4", shipped)
    assert list(s.networks) == ["alvinn", "robin"] and s.network_laps >= 1
    assert chapter_settings("chapter4", shipped, quick=True).network_laps == 1
    with pytest.raises(ValueError, match="settings.networks.*alvinn"):
        chapter_settings("chapter4", {**shipped, "networks": {"alvin": {}}})


def test_fig_4_10_on_a_route_without_corner_4_is_skipped_with_a_note(tmp_path):
    ctx = SimpleNamespace(
        run={}, out=tmp_path, layout=load_layout("eb2_corner"), world="eb2_corner"
    )
    res = ch4.fig_4_10(ctx)
    assert res["skipped"] == "eb2_corner has no corner 4"
    assert "Not drawn: eb2_corner has no corner 4." in open(res["markdown"]).read()
    assert not (tmp_path / "fig_4_10.png").exists()

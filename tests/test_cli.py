"""Smoke tests of every CLI command on tiny budgets, and its error handling."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest


def run(*args, ok=True):
    proc = subprocess.run(
        [sys.executable, "-m", "shoslif_sim.experiments.cli", *args],
        capture_output=True,
        text=True,
        env={**os.environ},
        timeout=600,
    )
    if ok:
        assert proc.returncode == 0, proc.stderr[-2000:]
    return proc


def last_json(proc) -> dict:
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_collect(tmp_path, tiny_world_file):
    out = tmp_path / "ds"
    res = last_json(
        run(
            "collect",
            "--world",
            str(tiny_world_file),
            "--laps",
            "2",
            "--protocol",
            "continuous",
            "--out",
            str(out),
            "--seed",
            "3",
            "--json",
        )
    )
    for key in ("samples", "episodes", "laps", "collisions", "states", "path", "seed", "versions"):
        assert key in res
    assert res["episodes"] == 2 and res["laps"] == 2 and res["collisions"] == 0
    assert res["samples"] == sum(res["states"].values()) > 100
    assert set(res["states"]) == {str(i) for i in range(6)}
    assert res["seed"] == 3 and res["path"] == str(out)
    # an existing dataset is not overwritten without --overwrite
    proc = run("collect", "--world", str(tiny_world_file), "--out", str(out), ok=False)
    assert proc.returncode == 2 and "--overwrite" in proc.stderr


def test_view_png_and_gif(tmp_path, tiny_world_file):
    res = last_json(
        run("view", "--world", str(tiny_world_file), "--out", str(tmp_path / "v.png"), "--json")
    )
    assert res["views"] >= 3 and (tmp_path / "v.png").stat().st_size > 10_000
    res = last_json(
        run(
            "view",
            "--world",
            str(tiny_world_file),
            "--out",
            str(tmp_path / "v.gif"),
            "--steps",
            "12",
            "--json",
        )
    )
    assert res["frames"] == 13 and (tmp_path / "v.gif").exists()


def test_bench_env_tiny(tiny_world_file):
    res = last_json(
        run(
            "bench",
            "env",
            "--world",
            str(tiny_world_file),
            "--steps",
            "20",
            "--blocks",
            "1",
            "--workers",
            "2",
            "--json",
        )
    )
    for key in (
        "env_steps_per_s",
        "raw_steps_per_s",
        "ratio",
        "vector_steps_per_s",
        "image_shape",
    ):
        assert key in res
    assert res["image_shape"] == [60, 80]
    assert 0 < res["ratio"] < 5 and res["vector_steps_per_s"] > 0
    # one block: the efficiency is that block's speedup over that block's bare ceiling
    assert res["raw_parallel_speedup"] > 0
    assert res["vector_efficiency"] == pytest.approx(
        res["vector_speedup"] / res["raw_parallel_speedup"], abs=0.01
    )


def test_user_errors_exit_2_with_a_message(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "schema: shoslif-sim/world-1\nname: x\nroute: {segments: [{corridor: {length_m: -1}}]}\n"
    )
    proc = run("collect", "--world", str(bad), "--out", str(tmp_path / "o"), ok=False)
    assert proc.returncode == 2
    assert "route.segments[0].corridor.length_m" in proc.stderr
    proc = run(
        "collect",
        "--world",
        "eb2_corner",
        "--out",
        str(tmp_path / "o2"),
        "--set",
        "camera.fovv_deg=3",
        ok=False,
    )
    assert proc.returncode == 2 and "did you mean 'camera.fov_deg'" in proc.stderr


def test_train_and_an_unknown_agent_refused(tmp_path, tiny_world_file):
    data = tmp_path / "ds"
    run("collect", "--world", str(tiny_world_file), "--out", str(data), "--laps", "2")
    res = last_json(
        run(
            "train",
            "--agent",
            "shoslif-mdf",
            "--data",
            str(data),
            "--out",
            str(tmp_path / "m.shoslif"),
            "--set",
            "k=4",
            "--json",
        )
    )
    assert res["samples"] > 100 and res["params"]["k"] == 4 and res["learned"]["leaves"] >= 2
    assert (tmp_path / "m.shoslif").stat().st_size > 1000
    proc = run(
        "train", "--agent", "nope", "--data", str(data), "--out", str(tmp_path / "x"), ok=False
    )
    assert proc.returncode == 2 and "'nope' is not one of" in proc.stderr
    assert "shoslif-state" in proc.stderr  # the choices come from the registry


def test_bench_retrieval_tiny():
    res = last_json(run("bench", "retrieval", "--sizes", "50,200", "--queries", "40", "--json"))
    rows = res["results"]
    assert [r["n"] for r in rows] == [50, 200]
    for r in rows:
        for key in (
            "n",
            "tree_us",
            "tree_k4_us",
            "flat_image_us",
            "flat_mef_us",
            "speedup_vs_flat_image",
            "speedup_vs_flat_mef",
            "recall_at_1",
            "heading_err_deg_tree",
            "heading_err_deg_exact",
        ):
            assert key in r
        assert 0 <= r["recall_at_1"] <= 1 and r["d"] == 1200


def test_teach_then_drive(tmp_path, tiny_world_file):
    model = tmp_path / "inc.shoslif"
    res = last_json(
        run(
            "teach",
            "--world",
            str(tiny_world_file),
            "--out",
            str(model),
            "--rounds",
            "1",
            "--set",
            "tolerance_deg=3",
            "--json",
        )
    )
    assert res["rounds"][0]["driver"] == "teacher" and res["rounds"][1]["driver"] == "learner"
    assert 0 < res["rounds"][0]["accepted"] <= res["rounds"][0]["frames"]
    assert res["accepted_samples"] == sum(r["accepted"] for r in res["rounds"])
    # teach's defaults: chapter 4's fans and safety interventions; no recovery frames or
    # margin for a learner without states
    from shoslif_sim.experiments.teach import TeachingSettings

    want = TeachingSettings(rounds=1, recover_every_m=None, transition_margin_m=0.0)
    assert res["teaching"] == want.model_dump(mode="json")
    assert res["teaching"]["fan"]["every_m"] == 5.0
    assert res["teaching"]["intervention"]["mode"] == "safety"
    out = last_json(
        run(
            "drive",
            "--model",
            str(model),
            "--world",
            str(tiny_world_file),
            "--laps",
            "2",
            "--trajectory",
            str(tmp_path / "t.png"),
            "--json",
        )
    )
    for key in (
        "laps",
        "laps_completed",
        "collisions",
        "route_completion",
        "mean_abs_lateral_m",
        "max_abs_lateral_m",
        "mean_abs_heading_err_deg",
        "novelty_stops",
        "failures",
    ):
        assert key in out
    assert out["laps"] == 2 and out["laps_completed"] + len(out["failures"]) == 2
    assert 0 < out["route_completion"] <= 1 and (tmp_path / "t.png").exists()
    # a row per lap: an open route's lap is an episode; its outcome is the failure's kind
    rows = out["per_lap"]
    assert [r["lap"] for r in rows] == [0, 1] and sum(r["steps"] for r in rows) == out["steps"]
    kinds = {f["lap"]: f["kind"] for f in out["failures"]}
    assert [r["outcome"] for r in rows] == [kinds.get(i, "goal") for i in (0, 1)]
    assert all(r["retrievals_per_s"] > 0 for r in rows)


def test_teach_the_state_agent_with_fan_shots_and_safety_interventions(tmp_path, tiny_world_file):
    model = tmp_path / "state.shoslif"
    res = last_json(
        run(
            "teach",
            "--agent",
            "shoslif-state",
            "--world",
            str(tiny_world_file),
            "--out",
            str(model),
            "--rounds",
            "1",
            "--intervene",
            "safety",
            "--fan-every",
            "1.0",
            "--fan-turn-every",
            "0.5",
            "--fan-turn-offsets",
            "-15,15",
            "--fan-turn-shift",
            "0.2,-0.2",
            "--fan-offsets",
            "-10,25",
            "--fan-shift",
            "0,0.3",
            "--recover-every",
            "2",
            "--transition-margin",
            "0.5",
            "--randomize",
            "lighting",
            "--env-set",
            "camera.fisheye=true",
            "--env-set",
            "camera.fov_deg=120",
            "--json",
        )
    )
    r0, r1 = res["rounds"]
    assert res["accepted_samples"] == r0["accepted"] + r1["accepted"]
    # the teacher's samples by where they came from: its drive frames, recovery frames, fans
    kinds = r0["accepted_by_kind"]
    assert set(kinds) == {"drive", "recovery", "shot"} and sum(kinds.values()) == r0["accepted"]
    assert kinds["drive"] > 0 and kinds["shot"] > 0 and kinds["recovery"] > 0
    assert r1["accepted_by_kind"] == {"correction": r1["accepted"]}
    fan = res["teaching"]["fan"]
    assert fan["turn_offsets_deg"] == [-15.0, 15.0] and fan["turn_shift_m"] == [0.2, -0.2]
    assert fan["offsets_deg"] == [-10.0, 25.0] and fan["shift_m"] == [0.0, 0.3]
    assert res["teaching"]["recover_every_m"] == 2.0
    assert res["teaching"]["transition_margin_m"] == 0.5
    assert res["teaching"]["intervention"]["mode"] == "safety"
    assert 0 <= r1["interventions"] < r1["frames"]
    # the model keeps the camera it learned with, and a drive uses it unless overridden
    from shoslif_sim.registry import load_agent

    taught = load_agent(model)
    cam = taught.learned_camera()
    assert cam["fisheye"] is True and cam["fov_deg"] == 120
    assert taught.transitions_[1, 0] >= 1  # recovery frames: A -> S
    trace = tmp_path / "trace.csv"
    out = last_json(run("drive", "--model", str(model), "--world", str(tiny_world_file),
                        "--trace", str(trace), "--json"))  # fmt: skip
    assert out["laps_completed"] + len(out["failures"]) == 1
    assert out["camera"]["fisheye"] is True and out["camera"]["fov_deg"] == 120
    # the trace: every step, with the retrieved sample's labels as the model holds them
    import csv

    rows = list(csv.DictReader(trace.open()))
    assert out["trace"] == str(trace) and len(rows) == out["steps"] + len(out["failures"])
    idx = np.array([int(r["retrieved"]) for r in rows])
    prev, state, heading = taught.sample_labels(idx)
    assert (idx >= 0).all() and idx.max() < taught.n_learned
    assert [int(r["retrieved_state"]) for r in rows] == state.tolist()
    assert [int(r["retrieved_prev_state"]) for r in rows] == prev.tolist()
    # the tree answers with the retrieved sample's state, before the vote
    assert [int(r["predicted_state"]) for r in rows] == state.tolist()
    assert np.allclose([float(r["retrieved_heading_deg"]) for r in rows], heading, atol=1e-4)
    # the labels of every sample against the transitions the agent counted as it learned
    p_all, s_all, _ = taught.sample_labels(np.arange(taught.n_learned))
    counts = np.zeros((6, 6), np.int64)
    np.add.at(counts, (p_all, s_all), 1)
    assert np.array_equal(counts, taught.transitions_)
    out = last_json(
        run(
            "drive",
            "--model",
            str(model),
            "--world",
            str(tiny_world_file),
            "--set",
            "camera.fov_deg=100",
            "--json",
        )
    )
    assert out["camera"]["fisheye"] is True and out["camera"]["fov_deg"] == 100
    # the evaluation benchmark on this model: its three figures, before and after
    ev = last_json(
        run(
            "bench",
            "evaluation",
            "--model",
            str(model),
            "--world",
            str(tiny_world_file),
            "--steps",
            "20",
            "--blocks",
            "1",
            "--json",
        )
    )
    cam = ev["camera"]
    assert cam["renders"] == 2
    assert cam["rendered_px"]["fisheye"] < cam["rendered_px"]["fisheye_reference"] / 3
    assert set(cam["ratio_to_pinhole"]) == set(ev["act"]["act_ms"]) == {"before", "after"}
    assert ev["act"]["samples"] == res["accepted_samples"]
    assert set(ev["drive"]["drive_steps_per_s"]) == {"before", "after"}
    assert ev["drive"]["env_steps_per_s"] > 0 and ev["drive"]["ratio"] > 0


def test_bench_evaluation_teaches_chapter4s_model_once(monkeypatch):
    """Without --model the benchmark teaches chapter 4's model (here its quick one) with the
    chapter's settings, keeps it in the cache, and finds it there the next time."""
    from shoslif_sim.experiments.benchmarks import evaluation
    from shoslif_sim.worlds import cache_dir

    ev = last_json(
        run("bench", "evaluation", "--quick", "--world", "eb2_corner", "--steps", "10",
            "--blocks", "1", "--json")
    )  # fmt: skip
    path = Path(ev["model"])
    assert path.exists() and path.parent == cache_dir("models")
    assert ev["act"]["samples"] > 0 and ev["camera"]["renders"] == 2
    import shoslif_sim.experiments.teach as teach_module

    monkeypatch.setattr(teach_module, "teach", lambda *a, **k: pytest.fail("taught again"))
    assert evaluation.chapter4_model(quick=True) == path


def test_bench_incremental_and_chapter3_quick(tmp_path):
    res = last_json(
        run(
            "bench",
            "incremental",
            "--incr-n",
            "120",
            "--incr-large",
            "300",
            "--figures",
            str(tmp_path),
            "--json",
        )
    )
    for key in (
        "n",
        "P1",
        "P2",
        "ila0_max_ms",
        "ila1_max_ms",
        "ila2_max_ms",
        "ila0_median_ms",
        "ila1_median_ms",
        "ila2_median_ms",
        "n_large",
        "ila2_median_ms_large",
    ):
        assert key in res
    assert (
        res["n"] == 120 and res["n_large"] == 300 and (tmp_path / "incremental_times.png").exists()
    )
    out = tmp_path / "rep"
    res = last_json(run("reproduce", "--quick", "table-3.1", "--out", str(out), "--json"))
    t = res["artefacts"]["table-3.1"]["figures"]["ours"]
    assert res["artefacts"]["table-3.1"]["claims"] and res["seconds"] > 0
    assert t["accepted"] == 90 and t["macro"] >= 1 and t["nodes"] == t["macro"] + t["micro"]
    assert (out / "chapter3" / "table_3_1.md").exists()


@pytest.mark.parametrize(
    "args, hint",
    [
        (("--agent", "shoslif-incremental", "--recover-every", "5"), "--recover-every"),
        (("--agent", "shoslif-state", "--recover-every", "0"), "--recover-every"),
        (("--agent", "shoslif-state", "--fan-turn-offsets", "-15,x"), "--fan-turn-offsets"),
        (
            (
                "--agent",
                "shoslif-state",
                "--fan-turn-offsets",
                "-15,15",
                "--fan-turn-shift",
                "0.2",
            ),
            "--fan-turn-shift",
        ),
        (("--agent", "shoslif-state", "--fan-turn-shift", "0.2,nan,0,0"), "--fan-turn-shift"),
        (
            ("--agent", "shoslif-state", "--fan-offsets", "-10,25", "--fan-shift", "0.3"),
            "--fan-shift",
        ),
        (("--agent", "shoslif-state", "--fan-shift", "0,0,inf,0"), "--fan-shift"),
    ],
)
def test_teach_refuses_bad_teaching_options_before_writing(tmp_path, tiny_world_file, args, hint):
    model = tmp_path / "m.shoslif"
    proc = run("teach", "--world", str(tiny_world_file), "--out", str(model), *args, ok=False)
    assert proc.returncode == 2 and hint in proc.stderr and not model.exists()


@pytest.mark.parametrize(
    "args, says",
    [
        (["view", "--world", "eb2_corner", "--out", "x.png", "--seed", "-1"], "error: --seed: "),
        (["drive", "--bogus"], "error: --bogus: no such option"),
        (["drive", "--worl", "w"], "did you mean --world?"),
        (["no-such-command"], "no-such-command"),
        (["view", "--world", "eb2_corner"], "error: --out: missing"),
        (["collect", "--world", "eb2_corner", "--laps", "zero", "--out", "d"], "error: --laps: "),
        (["drive", "--model", "m", "--world", "w", "--laps"], "error: --laps: requires"),
        (["train", "--agent", "nope", "--data", "d", "--out", "m"], "error: --agent: 'nope'"),
    ],
)
def test_usage_errors_are_one_line(args, says, tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "shoslif_sim.experiments.cli", *args],
        capture_output=True, text=True, timeout=120, cwd=tmp_path,
    )  # fmt: skip
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: ") and says in lines[0] and "Usage" not in proc.stderr
    assert not list(tmp_path.iterdir())  # nothing written


def test_outputs_are_checked_before_the_work(tmp_path, tiny_world_file):
    """An --out that would lose a file or fail at the end is refused at once, in one line,
    and the file is untouched."""
    notes = tmp_path / "notes.txt"
    notes.write_text("mine")
    folder = tmp_path / "folder"
    folder.mkdir()
    world = str(tiny_world_file)
    cases = [
        (["teach", "--world", world, "--out", str(notes)], "not a shoslif-sim model"),
        (["teach", "--world", world, "--out", str(folder)], "is a folder"),
        (["teach", "--world", world, "--out", str(notes / "m.shoslif")], "is a file"),
        (["view", "--world", world, "--out", str(notes)], ".png or .gif"),
        (["view", "--world", world, "--out", str(tmp_path / "v.txt.png")], None),
        (["collect", "--world", world, "--out", str(notes)], "is a file"),
    ]
    (tmp_path / "v.txt.png").write_text("not an image")
    cases[-2] = (cases[-2][0], "not a .png image")
    cases.append((["drive", "--model", "m", "--world", world, "--trace", str(notes)], ".csv"))
    for args, says in cases:
        proc = run(*args, ok=False)
        lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
        assert proc.returncode == 2 and len(lines) == 1 and says in lines[0], proc.stderr
    assert notes.read_text() == "mine" and (tmp_path / "v.txt.png").read_text() == "not an image"

"""Smoke tests of every CLI command on tiny budgets, and its error handling."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest


def run(*args, ok=True):
    proc = subprocess.run([sys.executable, "-m", "experiments.cli", *args], capture_output=True,
                          text=True, env={**os.environ}, timeout=600)
    if ok:
        assert proc.returncode == 0, proc.stderr[-2000:]
    return proc


def last_json(proc) -> dict:
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_collect(tmp_path, tiny_world_file):
    out = tmp_path / "ds"
    res = last_json(run("collect", "--world", str(tiny_world_file), "--laps", "2", "--protocol",
                        "continuous", "--out", str(out), "--seed", "3", "--json"))
    for key in ("samples", "episodes", "laps", "collisions", "states", "path", "seed",
                "versions"):
        assert key in res
    assert res["episodes"] == 2 and res["laps"] == 2 and res["collisions"] == 0
    assert res["samples"] == sum(res["states"].values()) > 100
    assert set(res["states"]) == {str(i) for i in range(6)}
    assert res["seed"] == 3 and res["path"] == str(out)
    # an existing dataset is not overwritten without --overwrite
    proc = run("collect", "--world", str(tiny_world_file), "--out", str(out), ok=False)
    assert proc.returncode == 2 and "--overwrite" in proc.stderr


def test_view_png_and_gif(tmp_path, tiny_world_file):
    res = last_json(run("view", "--world", str(tiny_world_file), "--out",
                        str(tmp_path / "v.png"), "--json"))
    assert res["views"] >= 3 and (tmp_path / "v.png").stat().st_size > 10_000
    res = last_json(run("view", "--world", str(tiny_world_file), "--out",
                        str(tmp_path / "v.gif"), "--steps", "12", "--json"))
    assert res["frames"] == 13 and (tmp_path / "v.gif").exists()


def test_bench_env_tiny(tiny_world_file):
    res = last_json(run("bench", "env", "--world", str(tiny_world_file), "--steps", "20",
                        "--blocks", "1", "--workers", "2", "--json"))
    for key in ("env_steps_per_s", "raw_steps_per_s", "ratio", "vector_steps_per_s",
                "image_shape"):
        assert key in res
    assert res["image_shape"] == [60, 80]
    assert 0 < res["ratio"] < 5 and res["vector_steps_per_s"] > 0


def test_user_errors_exit_2_with_a_message(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("schema: shoslif-sim/world-1\nname: x\nroute: {segments: [{corridor: "
                   "{length_m: -1}}]}\n")
    proc = run("collect", "--world", str(bad), "--out", str(tmp_path / "o"), ok=False)
    assert proc.returncode == 2
    assert "route.segments[0].corridor.length_m" in proc.stderr
    proc = run("collect", "--world", "eb2_corner", "--out", str(tmp_path / "o2"), "--set",
               "camera.fovv_deg=3", ok=False)
    assert proc.returncode == 2 and "did you mean 'camera.fov_deg'" in proc.stderr

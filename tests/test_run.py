"""Experiment configs and ``shoslif-sim run``: every shipped config on a tiny budget, the
errors of a bad config, resuming a killed run, and Ray against local workers."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from shoslif_sim.experiments.config import (
    ConfigFileError,
    load_config,
    parse_override,
    shipped_configs,
)
from shoslif_sim.experiments.runner import run_experiment
from tests.conftest import TINY_WORLD, write_world

# what makes a shipped config tiny: one seed, the tiny worlds, one short lap, no teaching round
TINY = {
    "closed_loop": ["seeds=[0]", "laps=1", "data.laps=1", "teaching.rounds=0",
                    "outputs.gif_steps=4", "drive_seeds=[1, 2]"],
    "memory_loss": ["seeds=[0]", "data.laps=1"],
}  # fmt: skip


@pytest.fixture(scope="module")
def worlds(tmp_path_factory):
    d = tmp_path_factory.mktemp("run-worlds")
    right = {**TINY_WORLD, "name": "tiny-right"}
    right["route"] = {**TINY_WORLD["route"], "segments": [
        {"corridor": {"length_m": 7.0, "width_m": 2.6}}, {"junction": {"type": "R"}},
        {"corridor": {"length_m": 6.0, "width_m": 2.6}}]}  # fmt: skip
    return str(write_world(d, TINY_WORLD, "tiny.yaml")), str(write_world(d, right, "right.yaml"))


@pytest.mark.parametrize(
    "path",
    [p for p in shipped_configs() if yaml.safe_load(p.read_text())["kind"] != "artefacts"],
    ids=lambda p: p.stem,
)
def test_every_shipped_config_runs_on_a_tiny_budget(path, worlds, tmp_path):
    """(The artefact configs run with --quick in tests/test_chapters.py.)"""
    kind = yaml.safe_load(path.read_text())["kind"]
    tiny, right = worlds
    where = (
        [f"worlds=[{tiny}]"] if kind == "closed_loop" else [f"world_a={tiny}", f"world_b={right}"]
    )
    res = run_experiment(path, [*TINY[kind], *where], tmp_path, workers=2, quiet=True)
    config = load_config(path)
    assert res["experiment"] == config.experiment and not res["failed"]
    agents = {a.key for a in config.agents}
    assert {c["agent"] for c in res["cells"]} == agents and all(
        c["status"] == "done" for c in res["cells"]
    )
    run = Path(res["run_dir"])
    saved = json.loads((run / "results.json").read_text())
    assert saved["config"]["seeds"] == [0] and saved["versions"]["numpy"]
    assert (run / "config.yaml").is_file() and len(list((run / "cells").glob("*.json"))) == len(
        res["cells"]
    )
    assert all((run / "logs" / f"{c['id']}.log").is_file() for c in res["cells"])
    rows = {r["agent"] for r in res["table"]}
    assert rows == agents
    if kind == "closed_loop":
        for r in res["table"]:
            assert 0 <= r["route_completion"]["mean"] <= 1 and r["seeds"] == 1
            assert (r["autonomy"]["mean"] is not None) == config.supervised
        assert list(run.glob("trajectories_*.png")) and list((run / "gifs").glob("*.gif"))
        # every cell drove once per drive seed, and the table says how many laps each did
        assert {(r["world"], r["agent"]) for r in res["drive_seeds"]} == {
            (w, a) for w in [tiny] for a in agents
        }
        assert all(set(r["laps"]) == {"1", "2"} for r in res["drive_seeds"])
    else:
        for r in res["table"]:
            assert r["a_before"]["mean"] >= 0 and r["retention"]["mean"] > 0
    index = (tmp_path / "index.md").read_text()
    assert run.name in index and config.experiment in index


def test_a_bad_config_is_refused_naming_the_key_the_file_and_the_line(tmp_path):
    cfg = tmp_path / "bad.yaml"
    text = (Path(shipped_configs()[0]).parent / "demo.yaml").read_text()
    cfg.write_text(text.replace("laps: 1\n", "laps: 1\nlpas: 2\n"))
    line = next(i for i, t in enumerate(cfg.read_text().splitlines(), 1) if t.startswith("lpas"))
    with pytest.raises(
        ConfigFileError, match=rf"bad.yaml:{line}: lpas: unknown key 'lpas'; did you mean 'laps'"
    ):
        load_config(cfg)
    demo = Path(shipped_configs()[0]).parent / "demo.yaml"
    cases = {
        "teaching.fan.turn_evry_m=0.5": r"turn_evry_m: unknown key '.*'; did you mean "
        r"'teaching.fan.turn_every_m'.*override",
        "laps=0": r"laps: Input should be greater than or equal to 1",
        "agents=[alvinnn]": r"agents\[0\].*unknown agent 'alvinnn'; did you mean 'alvinn'",
        "agents.0.params.leaf_sise=3": r"agents\[0\].*leaf_sise",
        "env.camera.fov_dg=70": r"env.*did you mean 'camera.fov_deg'",
        "worlds=[nowhere]": r"worlds.*unknown world",
        "seeds=range(2,2)": r"seeds",
    }
    for override, message in cases.items():
        with pytest.raises(ConfigFileError, match=message):
            load_config(demo, [override])
    with pytest.raises(ConfigFileError, match=r"missing.yaml: \(file\): cannot read it"):
        load_config(tmp_path / "missing.yaml")
    (tmp_path / "notyaml.yaml").write_text("a: [1, 2\n")
    with pytest.raises(ConfigFileError, match=r"notyaml.yaml:\d+: \(syntax\)"):
        load_config(tmp_path / "notyaml.yaml")
    assert parse_override("seeds=range(3)") == (["seeds"], [0, 1, 2])
    assert parse_override("agents.1.params.k=4") == (["agents", 1, "params", "k"], 4)
    assert load_config(demo, ["seeds=range(1,4)", "agents=[alvinn, robin]"]).seeds == [1, 2, 3]


def _tiny_config(tmp_path, tiny, seeds="[0, 1]") -> Path:
    data = {
        "experiment": "tiny",
        "kind": "closed_loop",
        "seeds": yaml.safe_load(seeds),
        "worlds": [tiny],
        "agents": [{"name": "shoslif-mdf", "params": {"k": 2}}, {"name": "elvis"}],
        "data": {"laps": 1},
        "supervised": False,
        "outputs": {"gif_steps": 0},
    }
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_a_killed_run_resumes_without_redoing_finished_cells(worlds, tmp_path):
    tiny, _ = worlds
    cfg, out = _tiny_config(tmp_path, tiny), tmp_path / "results"
    cmd = [sys.executable, "-m", "shoslif_sim.experiments.cli", "run", str(cfg), "--out",
           str(out), "--quiet"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)  # fmt: skip
    deadline = time.time() + 300
    while time.time() < deadline and not list(out.glob("tiny/*/cells/*.json")):
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)  # killed mid-run, after its first cell
    proc.wait()
    (first,) = list(out.glob("tiny/*/cells/*.json"))
    before = first.read_bytes()
    res = json.loads(
        subprocess.run([*cmd, "--resume", "--json"], capture_output=True, text=True, timeout=600,
                       check=True).stdout.splitlines()[-1]
    )  # fmt: skip
    run = Path(res["run_dir"])
    assert first.parent.parent == run  # the same run, continued
    assert first.read_bytes() == before  # the finished cell was not run again
    assert len(res["cells"]) == 4 and all(c["status"] == "done" for c in res["cells"])
    assert len(list(run.glob("cells/*.json"))) == 4
    first_wall = json.loads(before)["wall_s"]  # run by the killed invocation
    assert res["cells_wall_s"] == pytest.approx(sum(c["wall_s"] for c in res["cells"]), abs=0.05)
    assert res["cells_wall_s"] >= first_wall > 0


def test_drive_seeds_drive_each_learned_agent_once_per_seed(worlds, tmp_path):
    """With ``drive_seeds`` each cell drives once per drive seed: its figures are the drives'
    mean, its failures carry their drive seed, and the per-drive-seed table counts the laps
    of each; one drive seed equal to the cell's seed + 1 gives the default's figures."""
    from shoslif_sim.experiments.closed_loop import learn
    from shoslif_sim.experiments.drive import drive

    tiny, _ = worlds
    cfg = _tiny_config(tmp_path, tiny, "[0]")
    two = run_experiment(cfg, ["drive_seeds=[1, 5]", "laps=2", "agents=[shoslif-mdf]"],
                         tmp_path / "two", quiet=True)  # fmt: skip
    (cell,) = [json.loads(p.read_text()) for p in Path(two["run_dir"]).glob("cells/*.json")]
    plain = cell["result"]["drives"]["plain"]
    by = plain["by_drive_seed"]
    assert set(by) == {"1", "5"} and all(v["laps"] == 2 for v in by.values())
    # each drive seed's drive is the drive of the cell's agent with that seed
    config = load_config(cfg, ["drive_seeds=[1, 5]", "laps=2", "agents=[shoslif-mdf]"])
    agent, _ = learn(config.agents[0], config, config.worlds[0], 0)
    alone = {s: drive(agent, config.worlds[0], 2, seed=s) for s in (1, 5)}
    for s, d in alone.items():
        assert by[str(s)]["laps_completed"] == d["laps_completed"]
        assert by[str(s)]["route_completion"] == d["route_completion"]
        # each drive's laps, one row each, as the drive itself splits them
        rows = by[str(s)]["per_lap"]
        assert [r["outcome"] for r in rows] == [r["outcome"] for r in d["per_lap"]]
        assert [r["steps"] for r in rows] == [r["steps"] for r in d["per_lap"]]
    mean = (alone[1]["route_completion"] + alone[5]["route_completion"]) / 2
    assert plain["route_completion"] == pytest.approx(mean)
    assert len(plain["failures"]) == sum(len(d["failures"]) for d in alone.values())
    assert all(f["drive_seed"] in (1, 5) for f in plain["failures"])
    (row,) = two["drive_seeds"]
    full = sum(d["laps_completed"] == 2 for d in alone.values())
    assert row["laps"] == {"1": alone[1]["laps_completed"], "5": alone[5]["laps_completed"]}
    assert row["full_drives"] == full and row["of_laps"] == 2
    assert (Path(two["run_dir"]) / "drive_seeds.md").is_file()
    assert not (Path(two["run_dir"]) / "models").exists()  # kept only with outputs.models
    one = run_experiment(cfg, ["drive_seeds=[1]", "agents=[shoslif-mdf]"], tmp_path / "one",
                         quiet=True)  # fmt: skip
    default = run_experiment(cfg, ["agents=[shoslif-mdf]"], tmp_path / "default", quiet=True)
    assert one["table"] == default["table"] and "drive_seeds" not in default
    with pytest.raises(ConfigFileError, match="drive seeds must be distinct"):
        load_config(cfg, ["drive_seeds=[1, 1]"])


def test_a_run_keeps_each_cells_model_which_drives_as_the_cell_did(worlds, tmp_path):
    """With ``outputs.models`` each cell's learned agent is in the run's directory: loaded, it
    drives the cell's drive step for step; a taught cell's has the cell's samples, and the
    cell records its teaching rounds, whose samples add up to the model's."""
    from shoslif_sim.experiments.drive import drive
    from shoslif_sim.registry import load_agent

    tiny, _ = worlds
    cfg = _tiny_config(tmp_path, tiny, "[0]")
    agents = ('agents=[{name: shoslif-state, params: {leaf_size: 4}}, '
              '{name: shoslif-mdf, params: {k: 2}, learn: train}]')  # fmt: skip
    over = [agents, "drive_seeds=[1]", "teaching.rounds=1"]
    res = run_experiment(cfg, [*over, "outputs.models=true"], tmp_path / "kept", quiet=True)
    run = Path(res["run_dir"])
    cells = {c["id"]: c for c in (json.loads(p.read_text()) for p in run.glob("cells/*.json"))}
    assert {c["result"]["learned"]["how"] for c in cells.values()} == {"teach", "train"}
    for cid, cell in cells.items():
        learned, by = cell["result"]["learned"], cell["result"]["drives"]["plain"]["by_drive_seed"]
        agent = load_agent(run / "models" / f"{cid}.shoslif")
        d = drive(agent, tiny, 1, seed=1)
        assert d["route_completion"] == by["1"]["route_completion"]
        assert [r["steps"] for r in d["per_lap"]] == [r["steps"] for r in by["1"]["per_lap"]]
        if learned["how"] == "teach":
            assert agent.n_learned == learned["samples"] > 0
            rounds = learned["teaching"]
            assert [r["driver"] for r in rounds] == ["teacher", "learner"][: len(rounds)]
            assert set(rounds[0]["accepted_by_kind"]) == {"drive", "recovery", "shot"}
            assert sum(r["accepted"] for r in rounds) == learned["samples"]


def test_a_drive_seed_that_repeats_what_learning_drew_is_refused():
    """Teaching with seed s draws its rounds' episodes as a drive with seed s draws its laps,
    so that drive would start as the teacher's lap did, in its lighting and passers-by; the
    check drives after each round use s + 100 + round.  A config whose drive seeds include
    one of them is refused, naming the seeds; the shipped yardstick's are apart."""
    from shoslif_sim.experiments.rollout import episode_seeds
    from shoslif_sim.experiments.teach import learning_draws

    assert episode_seeds(1, 4)[0][0] == episode_seeds(1, 5)[0][0]  # the teacher's lap's draw
    assert learning_draws(1, 3) == {1, 101, 102, 103, 104}
    assert learning_draws(1, 1, check_drives=2) == {1, 101, 102, 1101, 1102}
    path = Path(shipped_configs()[0]).parent / "any_floor.yaml"
    base = load_config(path)
    for seed in base.seeds:
        assert not set(base.drive_seeds) & learning_draws(seed, base.teaching.rounds)
    with pytest.raises(ConfigFileError, match=r"drive seeds \[1\] repeat the draws of learning "
                       r"with seed 1"):  # fmt: skip
        load_config(path, ["drive_seeds=[1, 5]"])
    rounds = base.teaching.rounds
    with pytest.raises(ConfigFileError, match=r"repeat the draws of learning with seed 0"):
        load_config(path, [f"drive_seeds=[7, {100 + rounds}]"])
    assert load_config(path, ["seeds=[0, 1]", "drive_seeds=[11, 12]"]).drive_seeds == [11, 12]


def test_ray_gives_the_figures_of_local_workers(worlds, tmp_path):
    tiny, _ = worlds
    cfg = _tiny_config(tmp_path, tiny, "[3]")
    local = run_experiment(cfg, [], tmp_path / "local", workers=2, quiet=True)
    on_ray = run_experiment(cfg, [], tmp_path / "ray", workers=2, executor="ray", quiet=True)
    assert local["table"] == on_ray["table"] and not on_ray["failed"]
    assert local["failures_by_corner"] == on_ray["failures_by_corner"]


def test_intervals_are_students_t():
    from shoslif_sim.experiments.closed_loop import interval

    s = interval([1.0, 2.0, 3.0])
    # Student's t with 2 degrees of freedom has the closed-form quantile (2p - 1) /
    # sqrt(2 p (1 - p)); sd = 1, n = 3
    p = 0.975
    t = (2 * p - 1) / math.sqrt(2 * p * (1 - p))
    assert s["mean"] == 2.0 and s["std"] == 1.0 and s["n"] == 3
    assert math.isclose(s["ci95"], t / math.sqrt(3), rel_tol=1e-12)
    assert interval([None, 5.0]) == {"mean": 5.0, "std": None, "ci95": None, "n": 1}
    assert interval([])["mean"] is None

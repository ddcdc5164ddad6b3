"""Every registered artefact of every chapter, made once with ``--quick`` budgets (a new
artefact is run here with no edit), and what the chapters' numbers must say."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from shoslif_sim.experiments.chapters import _paths, artefact_names, chapters, reproduce, resolve

CHAPTER_OF = {a.name: c for c, arts in chapters().items() for a in arts}


@pytest.fixture(scope="session")
def made(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    return out, reproduce(out, (), seed=0, quick=True)


@pytest.fixture(scope="session")
def quick(made):
    """The run's figures by chapter: what the chapter shared, then each artefact's figures."""
    out, res = made
    by = {c: dict(shared) for c, shared in res["chapters"].items()}
    for name, a in res["artefacts"].items():
        by[a["chapter"]][name] = a["figures"]
    return out, by


@pytest.mark.parametrize("name", artefact_names())
def test_every_artefact_runs_and_writes_what_it_says(quick, name):
    out, res = quick
    chapter = CHAPTER_OF[name]
    r = res[chapter][name]
    assert isinstance(r, dict) and r.get("wall_s", -1) >= 0
    saved = json.loads((out / chapter / "results.json").read_text())
    assert {k: v for k, v in saved[name].items() if k != "claims"} == json.loads(json.dumps(r))
    if "skipped" in r:  # the quick world lacks what it draws (fig-4.10: corner 4)
        assert name == "fig-4.10" and "corner 4" in r["skipped"], r
        return
    paths = list(_paths(r))
    assert paths, f"{name} names no file it wrote"
    for p in paths:
        assert (out / chapter) in Path(p).parents
        assert Path(p).stat().st_size > 100, p


@pytest.mark.parametrize("name", artefact_names())
def test_every_artefact_states_claims_that_its_figures_decide(made, name):
    """At least one claim; each is decided by the artefact's figures: with no figures it
    cannot be evaluated (no constant), and on the quick run's it gives a verdict, the thesis's
    figure and ours, in the JSON and in the Markdown."""
    from shoslif_sim.experiments.chapters import _ARTEFACTS

    out, res = made
    claims = _ARTEFACTS[name].claims
    assert claims, f"{name} declares no claim"
    a = res["artefacts"][name]
    assert "skipped" in a["figures"] or (a["path"] and Path(a["path"]).exists())
    assert list(a["claims"]) == [c.text for c in claims]
    md = (out / "claims.md").read_text()
    for c in claims:
        for probe in ({}, {"skipped": "x"}):
            with pytest.raises((KeyError, IndexError, TypeError)):
                c.holds(probe)
        got = a["checks"][c.text]
        assert isinstance(got["holds"], bool) and got["holds"] == a["claims"][c.text]
        assert got["thesis"] and got["ours"]
        if "skipped" not in a["figures"]:
            assert got["ours"] != "-", got  # measured
            assert got["holds"] == bool(c.holds(a["figures"]))
        mark = "✓" if got["holds"] else "✗"
        assert f"| {name} | {c.text.replace('|', chr(92) + '|')} | {mark} |" in md


def test_a_chapters_name_stands_for_its_artefacts_and_unknown_names_are_refused():
    assert resolve(["chapter4"]) == [
        "closed-loop", "fig-4.8", "fig-4.9", "fig-4.10", "table-b.1", "fig-4.13",
        "networks-loop",
    ]  # fmt: skip
    assert resolve(["fig-2.14", "chapter3", "fig-2.14"]) == [
        "fig-2.14", "fig-3.4", "table-3.1", "fig-3.5", "fig-3.8",
    ]  # fmt: skip
    assert resolve([]) == artefact_names()
    with pytest.raises(ValueError, match="unknown artefact.*fig-9.99"):
        resolve(["fig-9.99"])


def test_chapter2_and_3_numbers(quick):
    _, res = quick
    t21 = res["chapter2"]["table-2.1"]
    assert t21["ours"]["mef"]["leaves"] == t21["learning_images"]  # one sample per leaf
    assert t21["ours"]["mdf"]["nodes"] < t21["ours"]["mef"]["nodes"]
    t31 = res["chapter3"]["table-3.1"]["ours"]
    assert t31["accepted"] == 90 and t31["nodes"] == t31["macro"] + t31["micro"]
    f35 = res["chapter3"]["fig-3.5"]["errors"]
    assert f35["linear search (all accepted)"]["mean_deg"] <= f35["single path"]["mean_deg"]


def test_chapter4_numbers_and_models(quick):
    out, res = quick
    ch4 = res["chapter4"]
    cl = ch4["closed-loop"]
    for agent in ("state_based", "stateless"):
        assert cl[agent]["laps"] == 1 and 0 < cl[agent]["route_completion"] <= 1
    # the quick teaching: the teacher's lap alone
    assert cl["laps_taught"] == 1 and cl["learned_samples"] == ch4["table-b.1"]["learned"]
    tr = np.array(ch4["table-b.1"]["transitions"])
    # the loop's states: S -> A, then A -> L (corners 1, 2, 5, 6), LZ (3) and RZ (4)
    assert tr[0, 1] > 0 and tr[1, 2] > 0 and tr[1, 3] > 0 and tr[1, 5] > 0
    assert ch4["fig-4.13"]["samples"] == cl["learned_samples"]
    from shoslif_sim.experiments.chapters import chapter_settings
    from shoslif_sim.experiments.config import CONFIG_DIR, load_config

    shipped = load_config(CONFIG_DIR / "chapter4.yaml").settings  # the settings it ran with
    assert ch4["settings"] == chapter_settings("chapter4", shipped, quick=True).model_dump(
        mode="json"
    )
    # quick mode runs the full run's protocol on the full run's loop, smaller
    full = chapter_settings("chapter4", shipped).model_dump(mode="json")
    assert ch4["settings"]["world"] == full["world"] == "eb3_loop"
    assert ch4["settings"]["agent"] == full["agent"] and ch4["settings"]["laps"] == 1
    # both agents learned, and keep, the thesis's fish-eye camera
    from shoslif_sim.registry import load_agent

    for f in ("shoslif_state.shoslif", "shoslif_mdf.shoslif"):
        cam = load_agent(out / "chapter4" / f).learned_camera()
        assert cam["fisheye"] is True and cam["fov_deg"] == 120


def test_ann_comparison_numbers(quick):
    from shoslif_sim.registry import agent_names

    _, res = quick
    ann = res["ann"]
    t41 = ann["table-4.1"]
    assert set(t41["ours_percent"]) == {"set1->set1", "set1->set2", "set2->set1", "set2->set2"}
    for acc in t41["ours_percent"].values():
        assert set(acc) == {"MLP", "RBFN", "SHOSLIF", "majority"}
        assert all(0 <= v <= 100 for v in acc.values())
    # Set 2 is what the taught navigator kept; the same loop and states in quick mode
    assert t41["sizes"]["set2"] == t41["shoslif_kept"]["set2"] > 0
    assert t41["teaching"]["world"] == "eb3_loop"
    # one teaching of the loop, shared with chapter 4: its navigator kept the same samples
    assert t41["shoslif_kept"]["set2"] == res["chapter4"]["table-b.1"]["learned"]
    assert ann["fig-2.22"]["errors"]["SHOSLIF-N"]["train"]["mean_deg"] == 0.0
    assert ann["fig-4.16"]["sse_final"] < ann["fig-4.16"]["sse_initial"]
    assert set(ann["table-4.2"]["ours_ms"]) == set(agent_names())
    assert set(ann["table-4.3"]["exponents"]) == {"MLP", "RBFN", "SHOSLIF-N"}

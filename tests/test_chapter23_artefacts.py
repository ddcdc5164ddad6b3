"""Chapters 2 and 3's artefacts on small inputs: the timing tables (2.2, 2.3), the retrieval
examples (2.15), the sample navigation (2.16) and the timing record (3.4), each writing its
files, and the claims that decide them from their figures."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from shoslif_sim.data import SampleBatch
from shoslif_sim.experiments.chapters import chapter2 as ch2
from shoslif_sim.experiments.chapters import chapter3 as ch3
from shoslif_sim.experiments.chapters import chapter_settings
from shoslif_sim.experiments.config import CONFIG_DIR, load_config
from shoslif_sim.experiments.rollout import Frame
from shoslif_sim.vocabulary import IMAGE_SHAPE


def _settings(chapter: str, **update):
    shipped = load_config(CONFIG_DIR / f"{chapter}.yaml").settings
    return chapter_settings(chapter, shipped, quick=True).model_copy(update=update)


def _batch(n: int, rng, classes: np.ndarray) -> SampleBatch:
    """Random images in Table 2.1's classes: 0-4 straight (headings 10 ... -10), 5 corner."""
    heading = np.where(classes < 5, 10.0 - 5.0 * classes, 30.0) + rng.normal(0, 0.5, n)
    x = np.where(classes < 5, rng.uniform(0, 20, n), 21.0)
    return SampleBatch(
        image=rng.integers(0, 256, (n, *IMAGE_SHAPE), dtype=np.uint8),
        prev_state=np.where(classes < 5, 0, 2),
        state=np.where(classes < 5, 0, 2),
        heading_correction_deg=heading,
        speed_mps=np.full(n, 0.4),
        pose=np.stack([x, np.zeros(n), np.zeros(n)], axis=1),
        world=np.full(n, "eb2_corner"),
        episode=np.zeros(n),
        step=np.arange(n),
        t_s=np.arange(n) * 0.2,
    )


@pytest.fixture(scope="module")
def data():
    """Chapter 2's data of 48 random learning images; the test set is the learning set."""
    from shoslif_sim.preprocess import Preprocessor

    rng = np.random.default_rng(3)
    cls = np.repeat(np.arange(6), 8)
    learn = _batch(len(cls), rng, cls)
    X = Preprocessor("global", "zscore").transform(learn.image)
    return ch2.Chapter2Data(learn, cls, learn, cls, X, X)


@pytest.fixture(scope="module")
def trees(data):
    y = data.learn.heading_correction_deg.astype(np.float64)
    times, trees = ch2.learning_times(data.learn.image, y, data.learn_class, 0, repeats=2)
    return times, trees


def _context(module, tmp_path, settings, **cached):
    ctx = module.Context(tmp_path, seed=0, quick=True, settings=settings)
    ctx.__dict__.update(cached)  # what the chapter would have computed, given
    return ctx


def _checks(claims, figures):
    """Each claim's verdict on the figures, as the runner checks them (and JSON-clean)."""
    assert json.loads(json.dumps(figures)) is not None
    return [c.check(figures) for c in claims]


# ------------------------------------------------------------------ Tables 2.2 and 2.3
def test_learning_times_time_each_tree_and_keep_it(trees, data):
    times, t = trees
    assert set(times) == set(t) == {"mef", "mdf"}
    for kind in ("mef", "mdf"):
        assert 0 < times[kind]["min_s"] <= times[kind]["median_s"]
        assert times[kind]["nodes"] == t[kind].tree_.stats()["nodes"]
    assert times["mef"]["leaves"] == len(data.learn)  # one image per leaf
    assert times["mdf"]["leaves"] < len(data.learn)  # leaves of one class


def test_retrieval_times_are_medians_per_query_with_the_trees_leaf_sizes(trees, data):
    _, t = trees
    r = ch2.retrieval_times(t, data.test.image, reps=40, rounds=4)
    assert r["reps"] == 40 and r["queries"] == len(data.test)
    for kind in ("mef", "mdf"):
        assert (
            0 < r[f"{kind}_retrieval_ms"] < r[f"{kind}_frame_ms"]
        )  # the frame adds preprocessing
    assert r["mef_leaf_images"] == 1.0 and r["mdf_leaf_images"] > 1.0


def test_tables_2_2_and_2_3_write_the_thesis_beside_ours(tmp_path, trees, data):
    times, t = trees
    rr = {"batch": data.learn, "classes": data.learn_class, "times": times, "trees": t}
    ctx = _context(ch2, tmp_path, _settings("chapter2"), data=data, real_runs=rr)
    t22 = ch2.table_2_2(ctx)
    assert t22["images"] == 48 and t22["corner"] == 8 and t22["straight"] == 40
    assert t22["total_s"] == pytest.approx(times["mef"]["min_s"] + times["mdf"]["min_s"])
    md = (tmp_path / "table_2_2.md").read_text()
    assert "SPARC-20 (thesis)" in md and "4.5" in md and t22["machine"] in md
    (c22,) = _checks(ch2.TABLE_2_2_CLAIMS, t22)
    assert c22["holds"] and "48 images" in c22["ours"]
    t23 = ch2.table_2_3(ctx)
    assert t23["mef_over_mdf"] == pytest.approx(
        t23["ours"]["mef_retrieval_ms"] / t23["ours"]["mdf_retrieval_ms"], rel=1e-2
    )
    assert "SPARC-1 (thesis)" in (tmp_path / "table_2_3.md").read_text()
    real_time, faster = _checks(ch2.TABLE_2_3_CLAIMS, t23)
    assert real_time["holds"]  # microseconds against the SPARC-1's 74.7 ms
    assert faster["holds"] == (t23["ours"]["mdf_retrieval_ms"] < t23["ours"]["mef_retrieval_ms"])


def test_the_real_runs_drives_must_have_been_collected():
    shipped = load_config(CONFIG_DIR / "chapter2.yaml").settings
    bad = {**shipped, "real_runs": {**shipped["real_runs"], "drives": 9}}
    with pytest.raises(ValueError, match="real_runs.drives"):
        chapter_settings("chapter2", bad)


# ------------------------------------------------------------------------- Fig. 2.15
def test_retrieval_examples_show_each_tree_retrieving_its_own_images(tmp_path, trees, data):
    _, t = trees
    ctx = _context(ch2, tmp_path, _settings("chapter2"), data=data, trees=t)
    f = ch2.fig_2_15(ctx)
    assert (tmp_path / "fig_2_15.png").stat().st_size > 1000
    ex = f["examples"]
    assert len(ex) == ctx.settings.examples.straight + ctx.settings.examples.corner
    assert [e["class"] == 5 for e in ex].count(True) == ctx.settings.examples.corner
    # the queries are learning images: the MEF tree (a leaf per image) finds each exactly
    assert all(e["mef"]["learn_index"] == e["test_index"] for e in ex)
    assert f["mean_error_deg"]["mef"] == 0.0 and f["scene_match"]["mef"] == 1.0
    scene, closer = _checks(ch2.FIG_2_15_CLAIMS, f)
    assert scene["holds"] == (f["scene_match"]["mdf"] == 1.0)
    assert closer["holds"] == (f["mean_error_deg"]["mdf"] == 0.0)


def test_the_scene_claim_names_the_query_that_retrieved_the_other_scene():
    ex = {"test_index": 7, "class": 5, "mdf": {"class": 2, "error_deg": 4.0}}
    ex["mef"] = {"class": 5, "error_deg": 0.0}
    f = {"examples": [ex], "scene_match": {"mdf": 0.0, "mef": 1.0}}
    f["mean_error_deg"] = {"mdf": 4.0, "mef": 0.0}
    scene, closer = _checks(ch2.FIG_2_15_CLAIMS, f)
    assert (
        not scene["holds"] and "query 7 (corner): MDF retrieved a corridor image" in scene["why"]
    )
    assert not closer["holds"] and "4.0/0.0" in closer["why"]


# ------------------------------------------------------------------------- Fig. 2.16
def test_the_trained_part_of_eb2_corner_ends_at_its_second_corner():
    from shoslif_sim.worlds import load_layout

    lay = load_layout("eb2_corner")
    end, length = ch2.trained_part_m(lay)
    second = next(z for z in lay.zones if z.turns and not z.train)
    assert end == pytest.approx(second.s_enter, abs=0.02) and end < length


def test_lap_rows_split_the_trace_between_drives():
    t = np.array([0.0, 0.2, 0.4, 1.6, 1.8, 3.2, 3.4])  # drive's clock: a second between two
    rows = ch2._lap_rows({"t_s": t, "s_m": np.array([0.0, 1.0, 2.0, 0.1, 0.5, 0.0, 3.0])})
    assert [r.tolist() for r in rows] == [[0, 1, 2], [3, 4], [5, 6]]


def test_the_navigation_claims_fail_where_a_drive_did_and_say_where():
    f = {
        "laps": 2,
        "laps_completed": 0,
        "reached_s_m": [60.0, 20.0],
        "trained_end_m": 56.8,
        "route_length_m": 78.7,
        "failures": [
            {"lap": 0, "kind": "collision", "s_m": 60.0, "corner": 2, "junction_type": "L"},
            {"lap": 1, "kind": "novelty_stop", "s_m": 20.0, "corner": 0},
        ],
    }
    trained, whole = _checks(ch2.FIG_2_16_CLAIMS, f)
    assert not trained["holds"] and trained["ours"].startswith("1 of 2 drives")
    assert "1 of 2 drives: novelty_stop, s = 20.0 m" in trained["why"]
    assert "1 of 2 drives: collision at corner 2 (L), s = 60.0 m" in trained["why"]
    assert not whole["holds"]
    f["failures"] = [dict(x, kind="collision", corner=1, junction_type="L") for x in f["failures"]]
    for x, cmd in zip(f["failures"], (2.0, -1.0)):
        x.update(last_command_deg=cmd, last_teacher_deg=-45.0)
    why = ch2.FIG_2_16_CLAIMS[0].check(f)["why"]
    assert "2 of 2 drives: collision at corner 1 (L), s = 20.0 to 60.0 m" in why
    assert (
        "the last command -1.0 to +2.0 deg where the teacher would have corrected by -45.0" in why
    )
    f.update(reached_s_m=[78.7, 78.7], laps_completed=2, failures=[])
    assert [c["holds"] for c in _checks(ch2.FIG_2_16_CLAIMS, f)] == [True, True]


def test_fig_2_16_drives_the_route_and_draws_it_over_the_plan(tmp_path, data):
    """An agent of random images on a short route whose last corridor was never learned."""
    world = {
        "schema": "shoslif-sim/world-1",
        "name": "tiny-untrained",
        "seed": 5,
        "start": {"x_m": 0.0, "y_m": 0.0, "yaw_deg": 0},
        "route": {
            "closed": False,
            "segments": [
                {"corridor": {"length_m": 6.0, "width_m": 2.4}},
                {"junction": {"type": "L", "train": False}},
                {"corridor": {"length_m": 4.0, "width_m": 2.4, "train": False}},
            ],
        },
    }
    path = tmp_path / "tiny_untrained.yaml"
    path.write_text(yaml.safe_dump(world, sort_keys=False))
    st = _settings("chapter2")
    st = st.model_copy(update={"sets": st.sets.model_copy(update={"world": str(path)})})
    ctx = _context(ch2, tmp_path, st, data=data, real_runs={"batch": data.learn})
    f = ch2.fig_2_16(ctx)
    assert f["learning_images"] == len(data.learn)  # the real runs' set
    assert (tmp_path / "fig_2_16.png").stat().st_size > 1000
    assert len(f["reached_s_m"]) == f["laps"] == st.navigation.laps
    assert f["trained_end_m"] == pytest.approx(6.0, abs=0.05)
    assert len(f["failures"]) == f["laps"] - f["laps_completed"]
    for x in f["failures"]:
        assert f["reached_s_m"][x["lap"]] == x["s_m"] and "last_command_deg" in x
    trained, whole = _checks(ch2.FIG_2_16_CLAIMS, f)
    assert whole["holds"] == (f["laps_completed"] == f["laps"])
    if not whole["holds"]:
        assert "the trained part ends at 6.0 m" in whole["why"]


# ---------------------------------------------------------------------------- Fig. 3.4
def _frames(n: int, seed: int = 0) -> list[Frame]:
    """Frames of random images whose headings are far apart (so that each is learned)."""
    rng = np.random.default_rng(seed)
    return [
        Frame(
            rng.integers(0, 256, IMAGE_SHAPE, dtype=np.uint8),
            0,
            0,
            float(h),
            0.4,
            (0.0, 0.0, 0.0),
        )
        for h in rng.permutation(np.linspace(-60, 60, n))
    ]


def test_a_timing_record_times_each_accepted_image_and_marks_the_fixes():
    frames = _frames(40)
    r = ch3.timing_record(frames, 30, P1=10, P2=4, tolerance_deg=0.5, seed=0, variant="ila1")
    assert r["accepted"] == len(r["times_ms"]) == 30 and r["seen"] >= 30
    assert r["rebuilds"][0] == 9  # the root is fixed by the P1-th accepted image
    assert all(0 <= i < 30 for i in r["rebuilds"]) and r["rebuilds"] == sorted(r["rebuilds"])
    s = ch3.timing_summary(r["times_ms"], r["rebuilds"], r["seen"])
    assert s["max_ms"] >= s["p90_ms"] >= s["median_ms"] > 0
    assert s["max_at_rebuild"] == (s["argmax"] in r["rebuilds"])


def test_the_timing_summary_finds_the_slowest_image_among_the_rebuilds():
    t = np.array([1.0, 1.0, 9.0, 1.0, 5.0])
    assert ch3.timing_summary(t, [2], 9)["max_at_rebuild"]
    s = ch3.timing_summary(t, [4], 9)
    assert not s["max_at_rebuild"] and s["argmax"] == 2 and s["seen"] == 9


def test_fig_3_4_replays_the_same_frames_for_each_ila(tmp_path):
    tr = ch3.TimingRecord(accepted=24, P1=10, P2=4, repeats=2)
    st = _settings("chapter3", timing_record=tr)
    ctx = _context(ch3, tmp_path, st, frames=_frames(40, seed=1))  # the drive's, given
    f = ch3.fig_3_4(ctx)
    assert (tmp_path / "fig_3_4.png").stat().st_size > 1000
    assert set(f["variants"]) == {"ila0", "ila1", "ila2"}
    for r in f["variants"].values():
        assert r["accepted"] == len(r["times_ms"]) == 24 and r["rebuilds"][0] == 9
    checks = _checks(ch3.FIG_3_4_CLAIMS, f)
    assert len(checks) == 3 and all(c["ours"] != "-" for c in checks)
    assert json.loads((tmp_path / "fig_3_4.json").read_text())["P1"] == 10


def test_teacher_frames_are_driven_once_and_kept(monkeypatch):
    drawn = []

    def fake_drive(self):
        for i in range(5):
            drawn.append(i)
            yield i

    monkeypatch.setattr(ch3.TeacherFrames, "_drive", fake_drive)
    frames = ch3.TeacherFrames("eb2_corner", 0)
    assert list(zip(range(3), frames)) == [(0, 0), (1, 1), (2, 2)]
    assert list(frames) == [0, 1, 2, 3, 4] and drawn == [0, 1, 2, 3, 4]  # none driven twice
    assert list(frames) == [0, 1, 2, 3, 4]


# --------------------------------------------------------------- Table 3.1, Fig. 3.8
def test_every_accepted_image_retrieves_itself():
    frames = _frames(30, seed=2)
    agent = ch3.learn_frames(frames, 25, 0, 0.5, P1=10, P2=4)
    assert agent.n_learned == 25 and ch3.self_retrieval(agent.tree_) == 1.0


def test_eigenvector_times_time_each_ilas_solver():
    X = np.random.default_rng(0).normal(size=(30, 50))
    e = ch3.eigenvector_times(X, P1=20, reps=3)
    assert set(e) == {"power_ms", "rqcg_ms", "rqcg_warm_ms"} and all(v > 0 for v in e.values())


def test_the_ila2_claim_says_how_much_of_the_peak_the_eigenvector_is():
    f = {"P1": 150, "ila1_max_ms": 17.2, "ila1_argmax": 283, "ila1_median_ms": 0.5}
    f.update(ila2_max_ms=19.9, ila2_argmax=315, ila2_median_ms=0.8)
    f["eigenvector_ms"] = {"power_ms": 2.0, "rqcg_ms": 0.4, "rqcg_warm_ms": 0.1}
    check = ch3.FIG_3_8_CLAIMS[1].check(f)
    assert not check["holds"] and check["ours"] == "19.9 ms against 17.2 ms"
    assert "save at most 0.300 ms, 1.7% of ILA1's peak" in check["why"]

"""Section 4.6's sets and the pieces of the ANN comparison, against independent references:
the recorder of kept samples against the tree's own stored vectors, the state mapping
against an exact nearest-neighbour search, the complexity fits against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from shoslif_sim.data import SampleBatch
from shoslif_sim.experiments.chapter4_sets import KeptRecorder, heading_classes
from shoslif_sim.experiments.chapters import Claim, write_claims
from shoslif_sim.experiments.chapters.ann import _exponent, log_exponent
from shoslif_sim.registry import make_agent


def _batch(n: int, seed: int = 0) -> SampleBatch:
    """A drive-ordered batch of smooth random images with states and headings."""
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 255, (8, 60, 80)).astype(np.float64)
    img = np.clip(base[rng.integers(0, 8, n)] + rng.normal(0, 25, (n, 60, 80)), 0, 255)
    state = np.repeat(rng.integers(0, 6, n // 10 + 1), 10)[:n]
    prev = np.concatenate([[0], state[:-1]])
    return SampleBatch(
        image=img.astype(np.uint8),
        prev_state=prev,
        state=state,
        heading_correction_deg=rng.uniform(-30, 30, n),
        speed_mps=np.full(n, 0.4),
        pose=np.zeros((n, 3)),
        world=np.full(n, "synthetic"),
        episode=np.zeros(n, np.int64),
        step=np.arange(n),
        t_s=np.arange(n) * 0.1,
    )


def test_the_recorder_keeps_exactly_the_samples_the_tree_holds():
    agent = make_agent("shoslif-state", {"leaf_size": 8, "tolerance_deg": 10.0})
    b = _batch(120)
    with KeptRecorder(agent) as kept:
        agent.partial_fit(b)
    assert "learn" not in agent.__dict__  # unwrapped
    assert 0 < len(kept.frames) == agent.n_learned <= 2 * len(b)  # with the transition lag
    X = np.array([agent.input_vector(img, p) for img, p, _, _ in kept.frames])
    np.testing.assert_array_equal(X, agent.tree_.X_[: agent.n_learned])
    y = np.array([[s, h] for _, _, s, h in kept.frames])
    np.testing.assert_array_equal(y, agent.tree_.y_[: agent.n_learned])
    assert len(kept.batch("synthetic", (60, 80))) == agent.n_learned


def test_memorize_keeps_every_sample_and_answer_is_the_nearest_neighbour():
    b = _batch(90, seed=1)
    agent = make_agent("shoslif-state", {"leaf_size": 4, "k": 64})
    agent.memorize(b)
    assert agent.n_learned == len(b)
    assert agent.transitions_.sum() == len(b)
    q = _batch(30, seed=2)
    states, headings = agent.answer(q.image, q.prev_state)
    X = agent.tree_.X_[: agent.n_learned]
    for img, p, s, h in zip(q.image, q.prev_state, states, headings):
        x = agent.input_vector(img, int(p))
        j = int(np.argmin(((X - x) ** 2).sum(axis=1)))  # exact nearest neighbour
        assert (s, h) == (int(b.state[j]), pytest.approx(float(b.heading_correction_deg[j])))
    with pytest.raises(ValueError, match="previous states"):
        agent.answer(q.image, q.prev_state[:-1])


def test_heading_classes_are_the_nearest_of_the_five():
    got = heading_classes([11.0, 7.4, 7.6, 0.3, -2.6, -12.0])
    np.testing.assert_array_equal(got, [0, 1, 0, 2, 3, 4])


def test_complexity_fits_against_closed_forms():
    x = np.array([64, 128, 256, 512, 1024], float)
    assert _exponent(x, 3.0 * x**1.7) == pytest.approx(1.7, abs=1e-3)
    assert _exponent(x, np.full(5, 2.0)) == pytest.approx(0.0, abs=1e-9)
    # log n over [64, 1024]: the slope of log(log n) against log n, as a fit finds it
    assert log_exponent(64, 1024) == pytest.approx(
        (np.log(np.log(1024)) - np.log(np.log(64))) / np.log(16)
    )
    assert _exponent([64, 1024], np.log([64, 1024])) == pytest.approx(
        log_exponent(64, 1024), abs=1e-3
    )


def test_a_claim_reports_its_verdict_and_why_and_the_markdown_marks_it(tmp_path):
    c = Claim("a | b is small", "thesis: 1", lambda f: f["a"] < 1, lambda f: f"a = {f['a']}",
              lambda f: f"a is {f['a']}")  # fmt: skip
    assert c.check({"a": 0.5}) == {"holds": True, "thesis": "thesis: 1", "ours": "a = 0.5"}
    assert c.check({"a": 2})["why"] == "a is 2" and not c.check({"a": 2})["holds"]
    missing = c.check({"skipped": "no corner 4"})
    assert missing["holds"] is False and missing["why"] == "no corner 4"
    md = write_claims(tmp_path / "c.md", {"x": {"claims": {c.text: c.check({"a": 2})}}})
    text = md.read_text()
    assert "0 of 1 hold" in text and "| x | a \\| b is small | ✗ | thesis: 1 | a = 2 |" in text


def test_draw_per_class_draws_so_many_of_each_class_without_replacement():
    from shoslif_sim.data import draw_per_class

    labels = np.array([0] * 7 + [1] * 2 + [2] * 9)
    idx = draw_per_class(labels, 3, np.random.default_rng(0), 3)
    assert np.bincount(labels[idx]).tolist() == [3, 2, 3]  # class 1 has only 2
    assert len(set(idx.tolist())) == len(idx)


def _ann_claims(name):
    from shoslif_sim.experiments.chapters import _ARTEFACTS, artefact_names

    assert name in artefact_names()
    return {c.text: c for c in _ARTEFACTS[name].claims}


def _restarts(within_2x, best_within):
    return {"restarts": 100, "trials_within_2x_best": within_2x, "sse_min": 1.0,
            "sse_median": 9.0, "best_errors": {"within_2_5_deg": best_within}}  # fmt: skip


def test_the_ann_claims_decide_both_ways_from_the_figures():
    # Table 4.1: SHOSLIF above both networks in every crossing, else the rows say where not
    [better, own, redundant] = _ann_claims("table-4.1").values()
    rows = {k: {"MLP": 80.0, "RBFN": 85.0, "SHOSLIF": 90.0, "majority": 50.0}
            for k in ("set1->set1", "set1->set2", "set2->set1", "set2->set2")}  # fmt: skip
    f = {"ours_percent": rows}
    assert better.check(f)["holds"]
    rows["set2->set1"]["MLP"] = 90.0  # a tie is not "better"
    got = better.check(f)
    assert not got["holds"] and "set2->set1 (SHOSLIF 90.0, best other 90.0 %)" in got["why"]
    assert not own.check(f)["holds"]
    rows["set1->set1"]["SHOSLIF"] = rows["set2->set2"]["SHOSLIF"] = 100.0
    assert own.check(f)["holds"]
    rows["set1->set2"].update(MLP=95.0, RBFN=95.0, SHOSLIF=99.0)
    assert redundant.check(f)["holds"]
    rows["set1->set2"]["RBFN"] = 10.0
    assert not redundant.check(f)["holds"]
    # Table 4.2: the ordering of the act times
    fastest, slowest, realtime = _ann_claims("table-4.2").values()
    f = {"ours_ms": {"alvinn": 1.0, "shoslif-state": 2.0, "robin": 3.0}, "robin_centres": 60,
         "network_inputs": 1200, "shoslif_k": 8, "n_train": 5, "shoslif_inputs": 2406}  # fmt: skip
    assert fastest.check(f)["holds"] and slowest.check(f)["holds"] and realtime.check(f)["holds"]
    f["ours_ms"].update(robin=0.5, **{"shoslif-state": 200.0})
    assert not fastest.check(f)["holds"] and not slowest.check(f)["holds"]
    assert not realtime.check(f)["holds"]  # 5 Hz
    # the restarts: the best must fit and under half come within 2x of it
    few = _ann_claims("fig-2.20")[next(iter(_ann_claims("fig-2.20")))]
    assert few.check({"set1": _restarts(10, 0.95)})["holds"]
    assert not few.check({"set1": _restarts(60, 0.95)})["holds"]
    assert not few.check({"set1": _restarts(10, 0.5)})["holds"]  # the best does not fit


def test_the_exponent_claims_tell_log_n_from_sqrt_n():
    claims = list(_ann_claims("table-4.3").values())
    time_n = claims[0]
    exps = {m: {"time": {"n": 0.0, "d": 1.0}, "space": {"n": 0.0, "d": 1.0}}
            for m in ("MLP", "RBFN")}  # fmt: skip
    exps["SHOSLIF-N"] = {"time": {"n": 0.18, "d": 1.0}, "space": {"n": 1.0, "d": 1.0}}
    import copy

    f = {"exponents": copy.deepcopy(exps), "expected": exps,
         "by_n": {"64": {m: {"act_ms": 1.0, "bytes": 1} for m in exps},
                  "1024": {m: {"act_ms": 2.0, "bytes": 1} for m in exps}}}  # fmt: skip
    assert all(c.check(f)["holds"] for c in claims)
    f["exponents"]["SHOSLIF-N"]["time"]["n"] = 0.5  # sqrt n is not log n
    got = time_n.check(f)
    assert not got["holds"] and got["why"].startswith("SHOSLIF-N: 1 at n = 64, 2 at n = 1024")

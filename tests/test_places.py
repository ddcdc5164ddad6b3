"""Where each sample was taught (``PlaceAware``): teaching records it, the model keeps it, a
drive's trace says where the retrieved sample came from, and a file whose places are crafted
is refused with one line."""

from __future__ import annotations

import numpy as np
import pytest

from shoslif_sim.experiments.drive import drive, write_trace
from shoslif_sim.experiments.teach import teach
from shoslif_sim.io import ModelFormatError
from shoslif_sim.protocols import FRAME_KINDS, PLACE_COLUMNS, PlaceAware
from shoslif_sim.state_agent import StateAgent
from shoslif_sim.vocabulary import N_STATES
from tests.conftest import random_samples
from tests.test_hostile_models import tamper

SETTINGS = {"rounds": 1, "fan.every_m": 2.0, "fan.offsets_deg": (-10.0, 10.0)}


@pytest.fixture(scope="module")
def taught(tiny_world_file):
    """A state agent taught a teacher's lap with fan shots and one learner round, with every
    frame the teacher's lap presented."""
    record: list = []
    agent = StateAgent(tolerance_deg=3.0)
    report = teach(agent, str(tiny_world_file), SETTINGS, seed=2, record=record)
    return agent, record, report


def _image_part(agent, x: np.ndarray) -> np.ndarray:
    return x[: len(x) - agent._n_fields()]


def test_every_sample_has_its_place_and_its_view_is_the_frame_taken_there(taught):
    """Row i of the places is sample i's: the frame recorded at that pose, of that kind,
    gives sample i's image part (the learned vector itself, not a count), so the rows are
    aligned with learning order; the arc lengths of the teacher's lap never go back."""
    agent, record, report = taught
    assert isinstance(agent, PlaceAware)
    n = agent.n_learned
    places = agent.sample_places(np.arange(n))
    assert places.shape == (n, len(PLACE_COLUMNS))
    rec_kind = np.array([FRAME_KINDS.index(f.kind) for f in record])
    rec_pose = np.array([(f.pose[0], f.pose[1], np.degrees(f.pose[2])) for f in record])
    lap = places[:, 0] == 0
    assert lap.sum() == report["rounds"][0]["accepted"]
    kinds = {int(k) for k in places[lap, 1]}
    assert kinds >= {FRAME_KINDS.index("drive"), FRAME_KINDS.index("shot")}
    assert np.all(np.diff(places[lap, 5]) >= 0)
    X = agent.tree_.X_
    for i in np.flatnonzero(lap):
        rnd, kind, x, y, yaw_deg, _ = places[i]
        if kind == FRAME_KINDS.index("recovery"):
            kind = FRAME_KINDS.index("drive")  # a drive frame presented again
        at = (rec_kind == kind) & (np.abs(rec_pose - (x, y, yaw_deg)).max(axis=1) < 1e-9)
        assert at.any(), i
        f = record[int(np.flatnonzero(at)[0])]
        # a lag's presentation has the transition's old state, whose taper may differ
        views = [_image_part(agent, agent.input_vector(f.image, p)) for p in range(N_STATES)]
        assert any(np.array_equal(_image_part(agent, X[i]), v) for v in views), i


def test_the_learner_rounds_corrections_are_placed_on_the_route(taught, tiny_world_file):
    agent, _, report = taught
    places = agent.sample_places(np.arange(agent.n_learned))
    later = places[places[:, 0] >= 1]
    assert len(later) > 0  # the learner round kept corrections, so the checks below bite
    assert len(later) == sum(r["accepted"] for r in report["rounds"][1:])
    assert set(later[:, 1].astype(int)) <= {FRAME_KINDS.index("correction")}
    from shoslif_sim.envs import CorridorEnv

    env = CorridorEnv(str(tiny_world_file))
    try:
        x0, y0, x1, y1 = env.layout.bounds
        length = env.layout.length_m
    finally:
        env.close()
    assert np.all((later[:, 2] >= x0) & (later[:, 2] <= x1))
    assert np.all((later[:, 3] >= y0) & (later[:, 3] <= y1))
    assert np.all((later[:, 5] >= 0) & (later[:, 5] <= length + 1e-6))


def test_places_survive_a_save_and_are_dropped_once_a_dataset_adds_samples(taught, tmp_path):
    agent, _, _ = taught
    path = tmp_path / "m.shoslif"
    agent.save(path)
    back = StateAgent.load(path)
    n = agent.n_learned
    everything = np.arange(n)
    np.testing.assert_array_equal(back.sample_places(everything), agent.sample_places(everything))
    batch = random_samples(1, agent.image_shape_[:2], n=6)
    back.partial_fit(batch)
    assert back.n_learned > n  # samples with no place
    assert back.sample_places([0]) is None
    back.save(tmp_path / "more.shoslif")
    assert StateAgent.load(tmp_path / "more.shoslif").sample_places([0]) is None


def test_the_trace_says_where_the_retrieved_sample_was_taught(taught, tiny_world_file, tmp_path):
    agent, _, _ = taught
    r = drive(agent, str(tiny_world_file), 1, seed=5, trace=True)
    path = write_trace(tmp_path / "t.csv", r["trace"], agent)
    rows = np.genfromtxt(path, delimiter=",", names=True)
    idx = rows["retrieved"].astype(int)
    assert (idx >= 0).any()
    got = agent.sample_places(idx[idx >= 0])
    for j, name in enumerate(PLACE_COLUMNS):
        np.testing.assert_allclose(rows[f"retrieved_{name}"][idx >= 0], got[:, j], rtol=1e-5)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda p: p[:-1], "rows"),
        (lambda p: np.where(np.arange(p.size).reshape(p.shape) == 4, np.nan, p), "not finite"),
        (lambda p: np.concatenate([[[0, 9, 0, 0, 0, 0]], p[1:]]), "kind"),
        (lambda p: np.concatenate([[[-1, 0, 0, 0, 0, 0]], p[1:]]), "round"),
        (lambda p: p.astype(str), "rows"),
    ],
    ids=["a-row-short", "nan", "bad-kind", "negative-round", "strings"],
)
def test_crafted_places_are_refused_with_one_line(taught, tmp_path, change, message):
    agent, _, _ = taught
    src = tmp_path / "m.shoslif"
    agent.save(src)

    def edit(header, arrays):
        arrays["places"] = change(arrays["places"].astype(np.float64))

    bad = tamper(src, tmp_path / "bad.shoslif", edit)
    with pytest.raises(ModelFormatError, match=message) as err:
        StateAgent.load(bad)
    assert "\n" not in str(err.value) and "places" in str(err.value)

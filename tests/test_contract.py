"""The agents' contract over every registered agent (shoslif_sim.checks), and a new agent
registered at run time: checked, trained and driven from the CLI with no other edit."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from shoslif_sim.agent import ImageAgent
from shoslif_sim.checks import agent_checks, check_agent, synthetic_samples
from shoslif_sim.registry import agent_names, agent_specs, register_agent, unregister_agent
from shoslif_sim.vocabulary import Command

CASES = [(spec, check) for spec in agent_specs() for check in agent_checks()]


@pytest.mark.parametrize(
    "spec, check", CASES, ids=[f"{s.name}-{c.__name__.removeprefix('check_')}" for s, c in CASES]
)
def test_registered_agent(spec, check, tmp_path):
    check(spec, tmp_path)


def test_every_agent_of_the_design_is_registered():
    expected = {"shoslif-mef", "shoslif-mdf", "shoslif-incremental", "shoslif-state"}
    assert expected | {"alvinn", "robin", "elvis"} <= set(agent_names())
    assert set(agent_names("teaching")) == {"shoslif-incremental", "shoslif-state"}


class ToyAgent(ImageAgent):
    """Nearest neighbour over 10 x 10 block averages, for the test below."""

    name = "toy-nearest"
    summary = "a nearest-neighbour toy, registered by a test"

    def __init__(self, block: int = 10, view: str = "global", normalize: str = "none"):
        self.block = block
        self.view = view
        self.normalize = normalize

    def _vec(self, images) -> np.ndarray:
        a = np.asarray(images, np.float64)
        n, r, c = a.shape
        b = int(self.block)
        return a[:, : r // b * b, : c // b * b].reshape(n, r // b, b, c // b, b).mean((2, 4))

    def fit(self, samples):
        self.__dict__.pop("image_shape_", None)
        self._learned_images(samples)
        self.X_ = self._vec(samples.image).reshape(len(samples), -1)
        self.y_ = np.stack([samples.heading_correction_deg, samples.speed_mps], 1).astype(float)
        return self

    def partial_fit(self, samples):
        if not hasattr(self, "X_"):
            return self.fit(samples)
        self._learned_images(samples)
        self.X_ = np.vstack([self.X_, self._vec(samples.image).reshape(len(samples), -1)])
        self.y_ = np.vstack(
            [self.y_, np.stack([samples.heading_correction_deg, samples.speed_mps], 1)]
        )
        return self

    def act(self, image) -> Command:
        self._check_fitted("X_")
        x = self._vec(self.check_image(image)[None]).reshape(-1)
        h, v = self.y_[int(np.argmin(((self.X_ - x) ** 2).sum(1)))]
        return Command(float(h), float(v))

    def save(self, path) -> None:
        self._check_fitted("X_")
        self._save(path, {"X": self.X_, "y": self.y_}, {})

    @classmethod
    def load(cls, path):
        agent, _, arrays = cls._open(path)
        agent.X_, agent.y_ = arrays["X"], arrays["y"]
        return agent


@pytest.fixture
def toy():
    register_agent(ToyAgent)
    yield ToyAgent
    unregister_agent(ToyAgent.name)


def test_a_new_agent_is_checked_and_driven_from_the_cli_with_no_other_edit(
    toy, tmp_path, tiny_world_file
):
    from shoslif_sim.experiments.cli import main

    check_agent(toy.name)  # the whole contract
    runner = CliRunner()
    data, model = tmp_path / "ds", tmp_path / "toy.model"
    res = runner.invoke(main, ["collect", "--world", str(tiny_world_file), "--out", str(data)])
    assert res.exit_code == 0, res.output
    res = runner.invoke(
        main, ["train", "--agent", toy.name, "--data", str(data), "--out", str(model), "--json"]
    )
    assert res.exit_code == 0, res.output
    assert json.loads(res.output.strip().splitlines()[-1])["agent"] == toy.name
    res = runner.invoke(
        main, ["drive", "--model", str(model), "--world", str(tiny_world_file), "--json"]
    )
    assert res.exit_code == 0, res.output
    out = json.loads(res.output.strip().splitlines()[-1])
    assert out["laps"] == 1 and out["laps_completed"] + len(out["failures"]) == 1
    assert out["steps"] > 10 and 0 < out["route_completion"] <= 1


def test_a_broken_agent_fails_the_contract(toy):
    """The checks can fail: an agent whose commands ignore the image learns nothing."""

    class Blind(toy):
        name = "toy-blind"

        def act(self, image) -> Command:
            self.check_image(image)
            self._check_fitted("X_")
            return Command(30.0, 0.4)

    register_agent(Blind)
    try:
        with pytest.raises(AssertionError, match="heading error"):
            check_agent(Blind.name)
    finally:
        unregister_agent(Blind.name)


def test_synthetic_samples_are_learnable_and_seeded():
    a, b = synthetic_samples(seed=3), synthetic_samples(seed=3)
    assert all(np.array_equal(x, y) for x, y in zip(a.as_dict().values(), b.as_dict().values()))
    assert set(np.unique(a.state)) == {0, 1, 2, 4} and np.all(a.prev_state[1:] == a.state[:-1])
    # the band moves with the heading: the brightest column follows it
    col = a.image[a.state == 0].astype(float).mean(1).argmax(1)
    h = a.heading_correction_deg[a.state == 0]
    assert np.corrcoef(col, h)[0, 1] < -0.9

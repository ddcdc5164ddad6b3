"""The agents by name (DESIGN.md, CLI contract), and loading any saved agent."""

from __future__ import annotations

from typing import Any

from shoslif_sim import baselines
from shoslif_sim.agent import IncrementalAgent, SHOSLIFAgent
from shoslif_sim.io import read_header
from shoslif_sim.state_agent import StateAgent

AGENTS = {
    "shoslif-mef": lambda **p: SHOSLIFAgent("shoslif-mef", **p),
    "shoslif-mdf": lambda **p: SHOSLIFAgent("shoslif-mdf", **p),
    "shoslif-incremental": lambda **p: IncrementalAgent(**p),
    "shoslif-state": lambda **p: StateAgent(**p),
    **baselines.AGENTS,
}
LOADERS = {
    "agent/shoslif-mef": SHOSLIFAgent,
    "agent/shoslif-mdf": SHOSLIFAgent,
    "agent/shoslif-incremental": IncrementalAgent,
    "agent/shoslif-state": StateAgent,
    **baselines.LOADERS,
}


def make_agent(name: str, params: dict[str, Any] | None = None):
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; expected one of {', '.join(AGENTS)}")
    agent = AGENTS[name]()
    if params:
        agent.set_params(**params)
    return agent


def load_agent(path):
    """Any saved agent, by the kind in its model header."""
    header = read_header(path)
    cls = LOADERS.get(header["kind"])
    if cls is None:
        raise ValueError(
            f"{path}: a {header['kind']!r} model is not an agent this version "
            f"can load (known: {', '.join(LOADERS)})"
        )
    return cls.load(path)

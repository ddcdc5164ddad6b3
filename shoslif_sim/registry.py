"""The one registry of agents: name, class, loader, capabilities, what each can learn from.

An agent class says what it is in class attributes: ``name`` (``"shoslif-state"``),
``summary`` (one line), ``capabilities`` (a subset of :data:`CAPABILITIES`) and
``check_params`` (small budgets for the contract checks).  It is registered

* by an entry point in the group ``shoslif_sim.agents`` (how the built-in agents are
  registered, in ``pyproject.toml``, and how another package adds its own), or
* at run time, with :func:`register_agent`.

The CLI's choices, ``teach``'s dispatch, the model loader and the contract suite all read
this registry, so a registered agent is trained, taught, driven and checked with no other
edit.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from .io import LOAD_ERRORS, ModelFormatError, read_header, refused, short

ENTRY_POINT_GROUP = "shoslif_sim.agents"
KIND_PREFIX = "agent/"
CAPABILITIES = {
    "datasets": "learns from recorded teacher drives (train)",
    "teaching": "learns on-line, frame by frame, while the teacher watches (teach)",
    "states": "its input holds the previous state (state-based: recovery frames, transitions)",
}


@dataclass(frozen=True)
class AgentSpec:
    """A registered agent."""

    name: str
    cls: type

    @property
    def summary(self) -> str:
        return str(getattr(self.cls, "summary", ""))

    @property
    def capabilities(self) -> frozenset[str]:
        return frozenset(getattr(self.cls, "capabilities", ()))

    @property
    def learns_from(self) -> tuple[str, ...]:
        """``datasets`` and/or ``teaching``."""
        return tuple(c for c in ("datasets", "teaching") if c in self.capabilities)

    @property
    def check_params(self) -> dict[str, Any]:
        return dict(getattr(self.cls, "check_params", {}))

    def make(self, seed: int | None = None, **params) -> Any:
        """A new, unfitted agent with ``params`` (unknown ones refused by name); ``seed`` is
        its ``random_state`` where it has one and ``params`` do not set it."""
        agent = self.cls()
        get_params = getattr(agent, "get_params", None)
        if seed is not None and get_params is not None and "random_state" in get_params():
            params = {"random_state": int(seed), **params}
        if params:
            if not hasattr(agent, "set_params"):
                raise ValueError(f"{self.name} takes no parameters; got {sorted(params)}")
            agent.set_params(**params)
        return agent

    def load(self, path) -> Any:
        """The agent saved in ``path``; a file whose fields the agent's loader cannot use (a
        missing field, a malformed or out-of-range value) is a one-line ModelFormatError."""
        try:
            return self.cls.load(path)
        except (ModelFormatError, OSError):
            raise
        except (*LOAD_ERRORS, AttributeError) as exc:
            raise refused(path, exc) from None


_REGISTERED: dict[str, type] = {}
_DISCOVERED = [False]


def _check(cls: type) -> str:
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name:
        raise ValueError(f"{cls.__name__} has no agent name (a class attribute 'name')")
    unknown = set(getattr(cls, "capabilities", ())) - set(CAPABILITIES)
    if unknown:
        raise ValueError(
            f"agent {name!r}: unknown capabilities {sorted(unknown)}; known: {list(CAPABILITIES)}"
        )
    return name


def register_agent(cls: type) -> type:
    """Register an agent class (usable as a class decorator); a second class with the name of
    a registered one is refused."""
    _discover()
    name = _check(cls)
    old = _REGISTERED.get(name)
    if old is not None and old is not cls:
        raise ValueError(f"an agent named {name!r} is registered already ({old.__qualname__})")
    _REGISTERED[name] = cls
    return cls


def unregister_agent(name: str) -> None:
    _REGISTERED.pop(name, None)


def _discover() -> None:
    """Load the agents of the entry-point group (once)."""
    if _DISCOVERED[0]:
        return
    _DISCOVERED[0] = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        cls = ep.load()
        name = _check(cls)
        if name != ep.name:
            raise ValueError(
                f"entry point {ep.name!r} of {ENTRY_POINT_GROUP} names {cls.__qualname__}, "
                f"whose agent name is {name!r}"
            )
        _REGISTERED.setdefault(name, cls)


def agent_specs() -> list[AgentSpec]:
    _discover()
    return [AgentSpec(n, c) for n, c in _REGISTERED.items()]


def agent_names(capability: str | None = None) -> list[str]:
    """Registered names (those with ``capability``, when given)."""
    return [s.name for s in agent_specs() if capability is None or capability in s.capabilities]


def agent_spec(name: str) -> AgentSpec:
    """The registered agent ``name``; an unknown name is refused with the nearest one."""
    _discover()
    if name not in _REGISTERED:
        close = difflib.get_close_matches(str(name), list(_REGISTERED), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ValueError(f"unknown agent {name!r}{hint} (registered: {', '.join(_REGISTERED)})")
    return AgentSpec(name, _REGISTERED[name])


def spec_of(agent: Any) -> AgentSpec:
    """The registered spec of an agent object (by its name)."""
    spec = agent_spec(getattr(agent, "name", ""))
    if not isinstance(agent, spec.cls):
        raise ValueError(
            f"{type(agent).__name__} is named {spec.name!r}, a name registered for "
            f"{spec.cls.__name__}"
        )
    return spec


def make_agent(name: str, params: dict[str, Any] | None = None, seed: int | None = None) -> Any:
    return agent_spec(name).make(seed=seed, **(params or {}))


def load_agent(path: str | Path) -> Any:
    """Any saved agent, by the kind in its model file's header."""
    kind = read_header(path).get("kind")
    name = kind[len(KIND_PREFIX) :] if isinstance(kind, str) else ""
    if not (isinstance(kind, str) and kind.startswith(KIND_PREFIX)) or name not in (agent_names()):
        raise ModelFormatError(
            f"{path}: a {short(kind, 60)} model is not an agent this version can load "
            f"(registered: {', '.join(agent_names())})"
        )
    return agent_spec(name).load(path)

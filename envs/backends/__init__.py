"""Robot backends behind one interface, and the registry the env builds them from.

``make_backend("sim", layout, config)`` builds the PyBullet simulation and
``make_backend("serial", layout, config)`` a real robot on a serial line with a camera
(``config.serial``: the port, camera, codec and safety limits); a new backend is
registered with :func:`register_backend` (a name and a factory ``(layout, config) ->
RobotBackend``) and is then a choice of ``CorridorEnv(backend=...)``.  Factories import their
backend's module only when called, so the env imports no simulator itself.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from .base import (
    CAPABILITIES,
    EpisodeRandomizing,
    Lighting,
    MissingCapability,
    Reading,
    Relighting,
    RobotBackend,
    Teleporting,
    WithPassersBy,
    require,
)

BackendFactory = Callable[[Any, Any], RobotBackend]  # (Layout, EnvConfig) -> backend
_BACKENDS: dict[str, BackendFactory] = {}


def register_backend(name: str, factory: BackendFactory) -> None:
    """Make ``name`` a robot backend: ``factory(layout, env_config)`` builds one."""
    _BACKENDS[str(name)] = factory


def unregister_backend(name: str) -> None:
    _BACKENDS.pop(str(name), None)


def backend_names() -> list[str]:
    return list(_BACKENDS)


def make_backend(name: str, layout, config) -> RobotBackend:
    """The backend registered as ``name``, for ``layout`` under the env config ``config``."""
    if name not in _BACKENDS:
        raise ValueError(f"unknown robot backend {name!r}; expected one of {', '.join(_BACKENDS)}")
    return _BACKENDS[name](layout, config)


def _pybullet(layout, config) -> RobotBackend:
    from .pybullet_backend import PyBulletBackend

    return PyBulletBackend(layout, config.robot, config.camera, config.physics)


def _serial(layout, config) -> RobotBackend:
    from .serial_backend import SerialBackend

    return SerialBackend(config.serial, config.robot, config.camera, config.physics.control_hz)


register_backend("sim", _pybullet)
register_backend("serial", _serial)

__all__ = [
    "CAPABILITIES",
    "EpisodeRandomizing",
    "Lighting",
    "MissingCapability",
    "Reading",
    "Relighting",
    "RobotBackend",
    "Teleporting",
    "WithPassersBy",
    "backend_names",
    "make_backend",
    "register_backend",
    "require",
    "unregister_backend",
]

"""World descriptions (YAML) and the one builder that turns them into PyBullet bodies.

``load_world("eb3_loop")``, ``load_world("random:7")`` or ``load_world("path/to/floor.yaml")``
returns a validated :class:`~shoslif_sim.worlds.spec.WorldSpec`;
:func:`~shoslif_sim.worlds.layout.layout` gives its geometry and
:func:`~shoslif_sim.worlds.builder.build` its bodies.
"""

from __future__ import annotations

import os
from functools import lru_cache
from importlib import resources
from pathlib import Path

from .layout import Layout, layout
from .spec import WorldSpec, WorldSpecError, load_world_file, parse_world

SHIPPED = ("eb3_loop", "eb2_corner", "square_road")

__all__ = [
    "Layout",
    "WorldSpec",
    "WorldSpecError",
    "SHIPPED",
    "load_world",
    "load_layout",
    "layout",
    "parse_world",
    "world_path",
    "cache_dir",
]


def cache_dir(name: str) -> Path:
    """Where the project keeps what it computes once (texture atlases, image banks, drives):
    ``$SHOSLIF_SIM_CACHE/name``, else ``$XDG_CACHE_HOME/shoslif-sim/name`` (``~/.cache``)."""
    root = os.environ.get("SHOSLIF_SIM_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "shoslif-sim"
    )
    return Path(root) / name


def world_path(name: str) -> Path:
    """Path of a shipped world's YAML file."""
    return Path(str(resources.files("shoslif_sim.worlds") / "data" / f"{name}.yaml"))


def load_world(name_or_file: str | Path) -> WorldSpec:
    """A shipped world by name, a generated one as ``random:SEED``, or a YAML file."""
    key = str(name_or_file)
    if key.startswith("random:"):
        from .generator import random_world

        try:
            seed = int(key.split(":", 1)[1])
        except ValueError:
            raise WorldSpecError(
                key, "(name)", "expected random:SEED with an integer SEED"
            ) from None
        return random_world(seed)
    if key in SHIPPED:
        return load_world_file(world_path(key))
    path = Path(key)
    if path.suffix in (".yaml", ".yml") or path.exists():
        return load_world_file(path)
    raise WorldSpecError(
        key,
        "(name)",
        f"unknown world; expected one of {', '.join(SHIPPED)}, random:SEED or a .yaml file",
    )


@lru_cache(maxsize=16)
def _cached_layout(key: str) -> Layout:
    return layout(load_world(key), key)


def load_layout(name_or_file: str | Path | WorldSpec) -> Layout:
    """Layout of a world (cached by name for shipped and generated worlds)."""
    if isinstance(name_or_file, WorldSpec):
        return layout(name_or_file, name_or_file.name)
    key = str(name_or_file)
    if key in SHIPPED or key.startswith("random:"):
        return _cached_layout(key)
    return layout(load_world(key), key)

"""The thesis's tables and figures (artefacts), registered by name, one module per chapter.

A chapter is a module of this package: its ``Context`` (an :class:`ArtefactContext`: the
output folder, the seed, quick or full, and whatever its artefacts share, computed once) and
its artefacts, each a function ``ctx -> dict`` registered with ``@artefact("fig-2.14")``.
Chapters are discovered, not listed: a new module here is a new chapter, and a new
registered function is a new artefact of ``shoslif-sim reproduce``.
"""

from __future__ import annotations

import importlib
import pkgutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..report import write_json


class ArtefactContext:
    """What one chapter's artefacts share in one run: ``out`` (the chapter's folder),
    ``seed`` and ``quick`` (smaller sets, for a smoke test).  Subclasses add what their
    artefacts compute once (with ``functools.cached_property``) and may report figures of
    the whole run in :meth:`summary`."""

    def __init__(self, out: str | Path, seed: int = 0, quick: bool = False):
        self.out = Path(out)
        self.seed = int(seed)
        self.quick = bool(quick)

    def summary(self) -> dict[str, Any]:
        return {}


@dataclass(frozen=True)
class Artefact:
    name: str
    chapter: str
    fn: Callable[[ArtefactContext], dict[str, Any]]

    @property
    def summary(self) -> str:
        return (self.fn.__doc__ or "").strip().split("\n")[0]


_ARTEFACTS: dict[str, Artefact] = {}
_DISCOVERED = [False]


def artefact(name: str):
    """Register ``fn(ctx) -> dict`` as the artefact ``name`` of its module's chapter."""

    def register(fn):
        chapter = fn.__module__.rsplit(".", 1)[-1]
        old = _ARTEFACTS.get(name)
        if old is not None and old.fn is not fn:
            raise ValueError(f"artefact {name!r} is registered already (chapter {old.chapter})")
        _ARTEFACTS[name] = Artefact(name, chapter, fn)
        return fn

    return register


def _discover() -> None:
    if not _DISCOVERED[0]:
        _DISCOVERED[0] = True
        for mod in pkgutil.iter_modules(__path__):
            importlib.import_module(f"{__name__}.{mod.name}")


def chapters() -> dict[str, list[Artefact]]:
    """Every chapter's artefacts, in the order they were registered; the thesis's chapters
    first, in order, then any other."""
    _discover()
    out: dict[str, list[Artefact]] = {}
    for a in _ARTEFACTS.values():
        out.setdefault(a.chapter, []).append(a)
    order = sorted(out, key=lambda c: (not c.startswith("chapter"), c))
    return {c: out[c] for c in order}


def artefact_names() -> list[str]:
    return [a.name for arts in chapters().values() for a in arts]


def resolve(names) -> list[str]:
    """Artefact names, a chapter's name standing for all of its artefacts (none: all);
    unknown names are refused, with the known ones."""
    chs = chapters()
    wanted: list[str] = []
    for n in names:
        wanted += [a.name for a in chs[n]] if n in chs else [n]
    wanted = wanted or artefact_names()
    unknown = [n for n in wanted if n not in _ARTEFACTS]
    if unknown:
        raise ValueError(
            f"unknown artefact(s) {unknown}; chapters: {', '.join(chs)}; artefacts: "
            f"{', '.join(artefact_names())}"
        )
    return list(dict.fromkeys(wanted))


def reproduce(out: str | Path, names=(), seed: int = 0, quick: bool = False) -> dict[str, Any]:
    """Make the artefacts ``names`` (see :func:`resolve`) under ``out/<chapter>/``; each
    chapter's numbers also go to its ``results.json``.  Returns them by chapter."""
    wanted = set(resolve(names))
    results: dict[str, Any] = {}
    for chapter, arts in chapters().items():
        mine = [a for a in arts if a.name in wanted]
        if not mine:
            continue
        module = importlib.import_module(f"{__name__}.{chapter}")
        ctx = module.Context(Path(out) / chapter, seed=seed, quick=quick)
        ctx.out.mkdir(parents=True, exist_ok=True)
        res: dict[str, Any] = {}
        for a in mine:
            t0 = time.perf_counter()
            res[a.name] = a.fn(ctx)
            res[a.name]["wall_s"] = round(time.perf_counter() - t0, 2)
        res = {**ctx.summary(), **res}
        write_json(ctx.out / "results.json", res)
        results[chapter] = res
    return results

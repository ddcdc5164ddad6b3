"""The thesis's tables and figures (artefacts), registered by name, one module per chapter.

A chapter is a module of this package: its ``Settings`` (a pydantic model of every number
its artefacts use, given by its config, ``experiments/configs/<chapter>.yaml``), its
``Context`` (an :class:`ArtefactContext`: the output folder, the seed, quick or full, the
settings, and whatever its artefacts share, computed once) and its artefacts, each a function
``ctx -> dict`` registered with ``@artefact("fig-2.14")``.  Chapters are discovered, not
listed: a new module here is a new chapter, and a new registered function is a new artefact.

``shoslif-sim reproduce`` runs the shipped configs of kind ``artefacts``; ``run CONFIG``
runs one.  A chapter's ``Settings`` may have a ``quick`` field: overrides of the others for
``--quick`` (smaller sets, for a smoke test).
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

    def __init__(self, out: str | Path, seed: int = 0, quick: bool = False, settings=None):
        self.out = Path(out)
        self.seed = int(seed)
        self.quick = bool(quick)
        self.settings = settings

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


def _merged(base: dict, over: dict) -> dict:
    """``base`` with ``over`` merged in, section by section."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def chapter_settings(chapter: str, data: dict[str, Any] | None, quick: bool = False):
    """The chapter's ``Settings`` from a config's ``settings`` (with ``--quick``, its
    ``quick`` overrides applied); a bad key or value is a ``ValueError`` naming it."""
    from pydantic import ValidationError

    module = importlib.import_module(f"{__name__}.{chapter}")
    model = getattr(module, "Settings", None)
    data = dict(data or {})
    if model is None:
        if data:
            raise ValueError(f"chapter {chapter} takes no settings; got {sorted(data)}")
        return None
    try:
        settings = model.model_validate(data)
        if quick and getattr(settings, "quick", None):
            settings = model.model_validate({**_merged(data, settings.quick), "quick": {}})
        return settings
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(p) for p in err["loc"])
        raise ValueError(f"settings.{key}: {err['msg'].removeprefix('Value error, ')}") from None


def run_artefacts(config, out: str | Path, names=(), quick: bool | None = None) -> dict:
    """Make the artefacts ``names`` (default: the config's, or all of its chapter's) of an
    ``artefacts`` config under ``out``; their numbers, the settings and the config also go
    to ``out/results.json``."""
    from ..config import resolved

    chapter = config.chapter
    quick = config.quick if quick is None else bool(quick)
    wanted = list(names) or list(config.artefacts) or [a.name for a in chapters()[chapter]]
    module = importlib.import_module(f"{__name__}.{chapter}")
    settings = chapter_settings(chapter, config.settings, quick)
    ctx = module.Context(out, seed=config.seeds[0], quick=quick, settings=settings)
    ctx.out.mkdir(parents=True, exist_ok=True)
    res: dict[str, Any] = {}
    for a in chapters()[chapter]:
        if a.name in wanted:
            t0 = time.perf_counter()
            res[a.name] = a.fn(ctx)
            res[a.name]["wall_s"] = round(time.perf_counter() - t0, 2)
    res = {"config": resolved(config), **ctx.summary(), **res}
    write_json(ctx.out / "results.json", res)
    return res


def reproduce(out: str | Path, names=(), seed: int = 0, quick: bool = False) -> dict[str, Any]:
    """The thesis's artefacts ``names`` (see :func:`resolve`) from the shipped configs, each
    chapter's under ``out/<chapter>/``; returns their numbers by chapter.  ``seed`` replaces
    the configs' seed."""
    from ..config import load_config, shipped_configs

    wanted = set(resolve(names))
    results: dict[str, Any] = {}
    for path in shipped_configs():
        config = load_config(path, [f"seeds=[{int(seed)}]"])
        if config.kind != "artefacts":
            continue
        mine = [a.name for a in chapters()[config.chapter] if a.name in wanted]
        if mine:
            res = run_artefacts(config, Path(out) / config.chapter, mine, quick)
            results[config.chapter] = {k: v for k, v in res.items() if k != "config"}
    missing = wanted - {n for r in results.values() for n in r}
    if missing:
        raise ValueError(f"no shipped config makes {sorted(missing)}")
    return results

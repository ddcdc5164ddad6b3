"""The thesis's tables and figures (artefacts), registered by name, one module per chapter.

A chapter is a module of this package: its ``Settings`` (a pydantic model of every number
its artefacts use, given by its config, ``experiments/configs/<chapter>.yaml``), its
``Context`` (an :class:`ArtefactContext`: the output folder, the seed, quick or full, the
settings, and whatever its artefacts share, computed once) and its artefacts, each a function
``ctx -> dict`` registered with ``@artefact("fig-2.14")``.  Chapters are discovered, not
listed: a new module here is a new chapter, and a new registered function is a new artefact.

Every artefact states what the thesis claims of it, in words, as :class:`Claim` objects
given to ``@artefact(name, claims=[...])``: each is checked from the artefact's figures (the
dict its function returns), with the thesis's figure and ours beside it.  A claim that does
not hold is reported as failing, with what the figures say; no setting is changed to make one
hold.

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
class Claim:
    """A claim of the thesis about one artefact, checked from that artefact's figures.

    ``text``: the claim, in words; ``thesis``: the thesis's figure behind it (as the thesis
    gives it); ``holds(figures) -> bool``; ``ours(figures) -> str``: our figure, in the same
    terms; ``why(figures) -> str`` (optional): what the figures say about why it fails."""

    text: str
    thesis: str
    holds: Callable[[dict[str, Any]], bool]
    ours: Callable[[dict[str, Any]], str]
    why: Callable[[dict[str, Any]], str] | None = None

    def check(self, figures: dict[str, Any]) -> dict[str, Any]:
        """``{"holds", "thesis", "ours"}`` (and ``"why"`` when it fails); a figure the
        artefact did not make (a skipped artefact) makes the claim not hold, saying so."""
        try:
            holds, ours = bool(self.holds(figures)), str(self.ours(figures))
        except (KeyError, IndexError, TypeError) as exc:
            reason = figures.get("skipped") or f"the figure {exc} was not measured"
            return {"holds": False, "thesis": self.thesis, "ours": "-", "why": str(reason)}
        except Exception as exc:  # noqa: BLE001 - a claim that cannot be decided is reported
            why = f"not decided: {type(exc).__name__}: {exc}"
            return {"holds": False, "thesis": self.thesis, "ours": "-", "why": why}
        out = {"holds": holds, "thesis": self.thesis, "ours": ours}
        if not holds and self.why is not None:
            try:
                out["why"] = str(self.why(figures))
            except Exception as exc:  # noqa: BLE001
                out["why"] = f"(the reason could not be computed: {type(exc).__name__}: {exc})"
        return out


@dataclass(frozen=True)
class Artefact:
    name: str
    chapter: str
    fn: Callable[[ArtefactContext], dict[str, Any]]
    claims: tuple[Claim, ...] = ()

    @property
    def summary(self) -> str:
        return (self.fn.__doc__ or "").strip().split("\n")[0]


_ARTEFACTS: dict[str, Artefact] = {}
_DISCOVERED = [False]


def artefact(name: str, claims=()):
    """Register ``fn(ctx) -> dict`` (its figures) as the artefact ``name`` of its module's
    chapter, with the thesis's ``claims`` about it (:class:`Claim`)."""

    def register(fn):
        chapter = fn.__module__.rsplit(".", 1)[-1]
        old = _ARTEFACTS.get(name)
        if old is not None and old.fn is not fn:
            raise ValueError(f"artefact {name!r} is registered already (chapter {old.chapter})")
        bad = [c for c in claims if not isinstance(c, Claim)]
        if bad:
            raise TypeError(f"artefact {name!r}: claims must be Claim objects; got {bad[0]!r}")
        _ARTEFACTS[name] = Artefact(name, chapter, fn, tuple(claims))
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


def _paths(obj):
    """Every file path an artefact's figures name (``png``, ``markdown``, ``csv``, ...)."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            if k in ("png", "markdown", "csv", "figure") and isinstance(v, str):
                yield v
            else:
                yield from _paths(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _paths(v)


def main_path(figures: dict[str, Any]) -> str | None:
    """The artefact's own file: its figure (PNG) or its table (Markdown)."""
    paths = list(_paths(figures))
    for suffix in (".png", ".md"):
        for p in paths:
            if p.endswith(suffix):
                return p
    return paths[0] if paths else None


def write_claims(path: str | Path, results: dict[str, dict[str, Any]]) -> Path:
    """The claims of ``results`` (artefact name -> figures with their ``claims``) as a
    Markdown table: the claim, whether it holds (✓/✗), the thesis's figure and ours, and
    why a failing one fails."""
    from ..report import atomic_write_text

    def cell(v) -> str:
        return str(v).replace("|", "\\|").replace("\n", " ")

    held = sum(c["holds"] for r in results.values() for c in r.get("claims", {}).values())
    total = sum(len(r.get("claims", {})) for r in results.values())
    md = [
        "### The thesis's claims, checked",
        "",
        f"{held} of {total} hold.",
        "",
        "| artefact | claim | holds | thesis | ours | why it fails |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in results.items():
        for text, c in r.get("claims", {}).items():
            mark = "✓" if c["holds"] else "✗"
            md.append(
                f"| {name} | {cell(text)} | {mark} | {cell(c['thesis'])} | {cell(c['ours'])} "
                f"| {cell(c.get('why', ''))} |"
            )
    return atomic_write_text(path, "\n".join(md) + "\n")


def run_artefacts(config, out: str | Path, names=(), quick: bool | None = None) -> dict:
    """Make the artefacts ``names`` (default: the config's, or all of its chapter's) of an
    ``artefacts`` config under ``out``, and check their claims; their figures and claims, the
    settings and the config also go to ``out/results.json``, the claims to ``out/claims.md``."""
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
            res[a.name]["claims"] = {c.text: c.check(res[a.name]) for c in a.claims}
    write_claims(ctx.out / "claims.md", res)
    res = {"config": resolved(config), **ctx.summary(), **res}
    write_json(ctx.out / "results.json", res)
    return res


def reproduce(out: str | Path, names=(), seed: int = 0, quick: bool = False) -> dict[str, Any]:
    """The thesis's artefacts ``names`` (see :func:`resolve`) from the shipped configs, each
    chapter's under ``out/<chapter>/``, their claims checked (all of them in
    ``out/claims.md``).  Returns ``{"artefacts": {name: {"chapter", "path", "claims": {text:
    holds}, "checks": {text: {holds, thesis, ours[, why]}}, "figures"}}, "chapters": {chapter:
    what the run shared}, "seconds"}``.  ``seed`` replaces the configs' seed."""
    from ..config import load_config, shipped_configs

    t0 = time.perf_counter()
    wanted = set(resolve(names))
    by_chapter: dict[str, Any] = {}
    for path in shipped_configs():
        config = load_config(path, [f"seeds=[{int(seed)}]"])
        if config.kind != "artefacts":
            continue
        mine = [a.name for a in chapters()[config.chapter] if a.name in wanted]
        if mine:
            by_chapter[config.chapter] = run_artefacts(
                config, Path(out) / config.chapter, mine, quick
            )
    arts = {a.name: a for arts in chapters().values() for a in arts}
    made = {n: r for res in by_chapter.values() for n, r in res.items() if n in arts}
    missing = wanted - set(made)
    if missing:
        raise ValueError(f"no shipped config makes {sorted(missing)}")
    ordered = {n: made[n] for n in artefact_names() if n in made}
    write_claims(Path(out) / "claims.md", ordered)
    artefacts = {}
    for n, r in ordered.items():
        figures = {k: v for k, v in r.items() if k != "claims"}
        artefacts[n] = {
            "chapter": arts[n].chapter,
            "path": main_path(figures),
            "claims": {t: c["holds"] for t, c in r["claims"].items()},
            "checks": r["claims"],
            "figures": figures,
        }
    shared = {
        c: {k: v for k, v in res.items() if k not in arts and k != "config"}
        for c, res in by_chapter.items()
    }
    return {
        "artefacts": artefacts,
        "chapters": shared,
        "seconds": round(time.perf_counter() - t0, 1),
    }

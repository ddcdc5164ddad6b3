"""The experiment runner behind ``shoslif-sim run CONFIG``: run folders, sweeps of cells,
resuming, the results index.

A run of a config writes ``results/<experiment>/<run-id>/``: ``config.yaml`` (the resolved
config), ``cells/`` (one JSON per finished cell, written when the cell finishes, so that an
interrupted run keeps them), ``logs/`` (one log per cell), tables (Markdown and CSV), figures
(PNG, GIF) and ``results.json``.  ``--resume`` continues the newest run of the same resolved
config, and runs only the cells it lacks.  ``results/index.md`` lists every run.

Cells run in this process (one worker), in local worker processes (``workers > 1``) or as
Ray tasks (``executor="ray"``, on the local machine or on the cluster at ``address``).  A cell
is a pure function of its description: the seeds it uses come from the config, not from the
order in which cells run, so every executor gives the same figures.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import platform
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from shoslif_sim.io import atomic_file

from .config import config_hash, resolved
from .report import atomic_write_text, write_json

EXECUTORS = ("local", "ray")


def versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for name in ("shoslif-sim", "numpy", "pybullet", "gymnasium", "torch", "scikit-learn"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "?"
    return out


def machine() -> dict[str, Any]:
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"platform": platform.platform(), "processor": platform.machine(), "cpus": cpus}


# ------------------------------------------------------------------------------ run folders
def new_run_dir(root: Path, config) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    run = root / config.experiment / f"{stamp}-{config_hash(config)}"
    n = 1
    while run.exists():  # two runs in one second
        run = root / config.experiment / f"{stamp}-{config_hash(config)}-{n}"
        n += 1
    return run


def resumable_run_dir(root: Path, config) -> Path | None:
    """The newest run folder of the same resolved config, if there is one."""
    folder = root / config.experiment
    runs = sorted(folder.glob(f"*-{config_hash(config)}*")) if folder.is_dir() else []
    runs = [r for r in runs if (r / "config.json").is_file()]
    return runs[-1] if runs else None


def prepare_run(root: str | Path, config, resume: bool = False) -> Path:
    """The run folder (a new one, or with ``resume`` the newest of this config), with the
    resolved config written in it."""
    root = Path(root)
    run = (resumable_run_dir(root, config) if resume else None) or new_run_dir(root, config)
    (run / "cells").mkdir(parents=True, exist_ok=True)
    (run / "logs").mkdir(exist_ok=True)
    write_json(run / "config.json", resolved(config))
    import yaml

    atomic_write_text(run / "config.yaml", yaml.safe_dump(resolved(config), sort_keys=False))
    return run


# ----------------------------------------------------------------------------------- cells
def cell_call(fn: Callable[[dict], dict], cell: dict) -> dict:
    """Run one cell, its output captured as its log; a failure is a result too."""
    out = io.StringIO()
    t0 = time.perf_counter()
    os.environ.setdefault("PYTHONHASHSEED", "0")
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            result = fn(cell)
        status, error = "done", None
    except Exception as exc:  # the sweep goes on; the cell says what went wrong
        result, status = {}, "failed"
        error = f"{type(exc).__name__}: {exc}"
        out.write(traceback.format_exc())
    return {
        "id": cell["id"],
        "status": status,
        "error": error,
        "wall_s": round(time.perf_counter() - t0, 2),
        "result": result,
        "log": out.getvalue(),
    }


def _record(run: Path, outcome: dict) -> dict:
    """Write a finished cell's log and result (its JSON last: it marks the cell done)."""
    atomic_write_text(run / "logs" / f"{outcome['id']}.log", outcome.pop("log", ""))
    files = outcome["result"].pop("_files", {}) if outcome["status"] == "done" else {}
    for rel, blob in files.items():  # files made by the cell (figures, models), as bytes
        with atomic_file(run / rel) as f:
            f.write(blob)
    if outcome["status"] == "done":
        write_json(run / "cells" / f"{outcome['id']}.json", outcome)
    return outcome


def done_cells(run: Path) -> dict[str, dict]:
    out = {}
    for p in sorted((run / "cells").glob("*.json")):
        try:
            d = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError):
            continue  # a damaged file: that cell runs again
        if d.get("status") == "done":
            out[d["id"]] = d
    return out


def sweep(
    run: Path,
    cells: Sequence[dict],
    fn: Callable[[dict], dict],
    workers: int = 1,
    executor: str = "local",
    address: str | None = None,
    quiet: bool = False,
    desc: str = "cells",
) -> list[dict]:
    """Every cell's outcome, in the order of ``cells``: those already done in ``run`` are
    read back, the others run (``workers`` at a time, locally or on Ray) and recorded as
    they finish."""
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}; got {executor!r}")
    have = done_cells(run)
    todo = [c for c in cells if c["id"] not in have]
    from tqdm import tqdm

    bar = tqdm(total=len(cells), initial=len(cells) - len(todo), desc=desc, unit="cell",
               disable=quiet, dynamic_ncols=True)  # fmt: skip
    failed = 0

    def finished(outcome: dict, running: int) -> None:
        nonlocal failed
        have[outcome["id"]] = _record(run, outcome)
        failed += outcome["status"] == "failed"
        bar.update(1)
        bar.set_postfix(running=running, failed=failed)

    try:
        if not todo:
            pass
        elif executor == "ray":
            _ray_sweep(todo, fn, workers, address, finished)
        elif workers <= 1:
            for c in todo:
                bar.set_postfix(running=1, failed=failed)
                finished(cell_call(fn, c), 0)
        else:
            import multiprocessing as mp

            with ProcessPoolExecutor(
                max_workers=workers, mp_context=mp.get_context("spawn")
            ) as pool:
                pending = {pool.submit(cell_call, fn, c) for c in todo}
                while pending:
                    ready, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for f in ready:  # running: the pool's workers busy; the rest wait
                        finished(f.result(), min(workers, len(pending)))
    finally:
        bar.close()
    return [have[c["id"]] for c in cells if c["id"] in have]


def _ray_sweep(todo, fn, workers, address, finished) -> None:
    import ray

    started_here = not ray.is_initialized()
    if started_here:
        kw: dict[str, Any] = {
            "include_dashboard": False,
            "log_to_driver": False,
            "runtime_env": {"env_vars": {"PYTHONHASHSEED": "0"}},
        }
        if address:
            kw["address"] = address
        else:
            kw["num_cpus"] = max(1, int(workers))
        ray.init(**kw)
    try:
        task = ray.remote(num_cpus=1)(cell_call)
        pending = [task.remote(fn, c) for c in todo]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                finished(ray.get(ref), min(workers, len(pending)))
    finally:
        if started_here:
            ray.shutdown()


# ------------------------------------------------------------------------------- the index
def write_index(root: str | Path) -> Path:
    """``results/index.md``: every run with its config, its headline figures and links."""
    root = Path(root)
    rows = []
    for res in sorted(root.glob("*/*/results.json")):
        try:
            r = json.loads(res.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        run = res.parent
        links = ", ".join(
            f"[{p.name}]({p.relative_to(root).as_posix()})"
            for p in sorted(run.iterdir())
            if p.suffix in (".md", ".png", ".gif") and p.name != "index.md"
        )
        rows.append(
            f"| {r.get('experiment', run.parent.name)} | [{run.name}]"
            f"({(run / 'results.json').relative_to(root).as_posix()}) | "
            f"{r.get('kind', '')} | {r.get('config_file', '')} | "
            f"{r.get('headline', '')} | {links} |"
        )
    text = "\n".join(
        [
            "# Results",
            "",
            "Every run under this folder (made by `shoslif-sim run` and `reproduce`).",
            "",
            "| experiment | run | kind | config | headline | tables and figures |",
            "|---|---|---|---|---|---|",
            *rows,
            "",
        ]
    )
    return atomic_write_text(root / "index.md", text)


# ------------------------------------------------------------------------------ a whole run
def run_experiment(
    config_path: str | Path,
    overrides: Sequence[str] = (),
    out: str | Path = "results",
    workers: int = 1,
    executor: str = "local",
    address: str | None = None,
    resume: bool = False,
    quiet: bool = False,
) -> dict[str, Any]:
    """Run a config (``shoslif-sim run``): returns its results (also in
    ``run_dir/results.json``) and updates ``out/index.md``."""
    from .config import load_config

    config = load_config(config_path, overrides)
    run = prepare_run(out, config, resume)
    t0 = time.perf_counter()
    started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    base = {
        "experiment": config.experiment,
        "kind": config.kind,
        "run_dir": str(run),
        "config_file": str(config_path),
        "overrides": list(overrides),
        "config": resolved(config),
        "seeds": list(config.seeds),
        "versions": versions(),
        "machine": machine(),
        "started": started,
    }
    if config.kind == "artefacts":
        from .chapters import run_artefacts

        res = run_artefacts(config, run)
        body = {"artefacts": {k: v for k, v in res.items() if k != "config"}, "cells": [],
                "headline": f"{len(res) - 1} artefacts of {config.chapter}"}  # fmt: skip
    else:
        module = _module(config.kind)
        outcomes = sweep(run, module.cells(config), module.run_cell, workers, executor,
                         address, quiet, desc=config.experiment)  # fmt: skip
        body = module.results(run, config, outcomes, time.perf_counter() - t0)
        body["cells"] = [
            {"id": o["id"], "status": o["status"], "error": o["error"], "wall_s": o["wall_s"],
             **{k: v for k, v in o["result"].items() if k in ("world", "agent", "seed")}}
            for o in outcomes
        ]  # fmt: skip
        failed = [o["id"] for o in outcomes if o["status"] == "failed"]
        body["failed"] = failed
        # the cells' own times, whichever invocation ran them (wall_s is this invocation's)
        body["cells_wall_s"] = round(sum(o["wall_s"] or 0.0 for o in outcomes), 2)
    result = {**base, **body, "wall_s": round(time.perf_counter() - t0, 2),
              "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}  # fmt: skip
    write_json(run / "results.json", result)
    write_index(out)
    return result


def _module(kind: str):
    import importlib

    return importlib.import_module(f"{__package__}.{kind}")

"""The ``shoslif-sim`` command line (DESIGN.md, CLI contract).

Every command takes ``--seed``, shows a progress bar on long work (on standard error), and with
``--json`` prints one JSON object as the last line of standard output: the figures, the paths
written, the versions and the seed.  Errors in what the user gave (a bad world file, a bad
config key, an existing output) end with a one-line message and exit status 2.

The choices come from the registries: agents (:mod:`shoslif_sim.registry`), robot backends
(:mod:`shoslif_sim.envs.backends`), artefacts (:mod:`.chapters`) and benchmarks
(:mod:`.benchmarks`); a newly registered one is a choice here with no other edit.
"""

from __future__ import annotations

import contextlib
import json
import math
import platform
import re
import sys
from functools import wraps
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

if TYPE_CHECKING:
    from .teach import TeachingSettings

EXIT_USAGE = 2
RANDOMIZE = ("lighting", "textures", "passers-by")


def versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    import gymnasium
    import numpy

    def v(name):
        try:
            return version(name)
        except PackageNotFoundError:
            return "?"

    return {
        "shoslif-sim": v("shoslif-sim"),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "pybullet": v("pybullet"),
        "gymnasium": gymnasium.__version__,
    }


def emit(result: dict[str, Any], as_json: bool, seed: int | None) -> None:
    """Human-readable lines, or one JSON object as the last line of standard output."""
    if as_json:
        payload = {**result, "seed": seed, "versions": versions()}
        click.echo(json.dumps(payload, sort_keys=False, default=_jsonable))
    else:
        for k, val in result.items():
            click.echo(f"{k}: {val if not isinstance(val, (dict, list)) else json.dumps(val)}")


def _jsonable(o):
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def common(fn):
    """--seed and --json on every command, and user errors as clean messages."""

    @click.option(
        "--seed",
        type=click.IntRange(0, 2**63 - 1),
        default=0,
        show_default=True,
        help="random seed (a non-negative integer, as numpy's generators take)",
    )
    @click.option("--json", "as_json", is_flag=True, help="print one JSON object as the last line")
    @wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except (FileExistsError, ValueError) as exc:  # every error of what the user gave
            click.echo(f"error: {exc}", err=True)
            sys.exit(EXIT_USAGE)

    return wrapper


class RegistryChoice(click.Choice):
    """A choice among the names of a registry, read when the command runs (so a name
    registered after this module was imported is a choice too)."""

    def __init__(self, names):
        self._names = names
        super().__init__([], case_sensitive=True)

    @property
    def choices(self):
        return tuple(self._names())

    @choices.setter
    def choices(self, value):
        pass


def _agents(capability: str | None = None):
    def names():
        from shoslif_sim.registry import agent_names

        return agent_names(capability)

    return RegistryChoice(names)


def _backends():
    from shoslif_sim.envs.backends import backend_names

    return RegistryChoice(backend_names)


def _codecs():
    from shoslif_sim.envs.backends.codecs import codec_names

    return RegistryChoice(codec_names)


def parse_sets(items: tuple[str, ...], hint: str = "--set") -> dict[str, Any]:
    """``key=value`` pairs (values parsed as YAML scalars) as a flat override dict."""
    from shoslif_sim.envs.config import parse_value

    out = {}
    for item in items:
        if "=" not in item:
            raise click.BadParameter(f"expected key=value; got {item!r}", param_hint=hint)
        k, v = item.split("=", 1)
        out[k.strip()] = parse_value(v)
    return out


def _numbers(unit: str):
    """Click callback: a comma list of finite numbers in ``unit``, e.g. ``-15,15``."""

    def parse(ctx, param, text: str | None) -> tuple[float, ...] | None:
        if text is None:
            return None
        try:
            out = tuple(float(t) for t in text.split(",") if t.strip())
        except ValueError:
            out = ()
        if not out or not all(math.isfinite(v) for v in out):
            raise click.BadParameter(f"expected a comma list of {unit}; got {text!r}")
        return out

    return parse


def parse_randomize(text: str | None) -> dict[str, bool]:
    if not text:
        return {}
    parts = [t.strip() for t in text.split(",") if t.strip()]
    bad = [t for t in parts if t not in RANDOMIZE]
    if bad:
        raise click.BadParameter(
            f"unknown {bad}; expected a comma list of {', '.join(RANDOMIZE)}",
            param_hint="--randomize",
        )
    return {f"randomize.{t.replace('-', '_')}": True for t in parts}


WORLD_HELP = "eb3_loop, eb2_corner, square_road, random:SEED or a .yaml file"
IMAGE_MAGIC = {".png": b"\x89PNG", ".gif": b"GIF8"}


def check_out(path: str, option: str, kind: str, overwrite: bool = False) -> None:
    """Check an output path before any work is done (raises ValueError, one line):
    ``kind`` "model" (an existing file is replaced only with --overwrite, and only if it is
    a model this project wrote), "figure" (.png or .gif; an existing file is replaced only
    if it is such an image) or "trace" (.csv; only a drive trace is replaced).  The folder
    it goes in must be a folder that can be written."""
    import os

    from shoslif_sim.io import ModelFormatError, read_header

    p = Path(path)
    if p.is_dir():
        raise ValueError(f"{option} {path}: is a folder; expected a file")
    if kind == "figure" and p.suffix.lower() not in IMAGE_MAGIC:
        raise ValueError(f"{option} {path}: expected a .png or .gif file")
    if kind == "trace" and p.suffix.lower() != ".csv":
        raise ValueError(f"{option} {path}: expected a .csv file")
    parent = p.parent if str(p.parent) else Path(".")
    ancestor = parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise ValueError(f"{option} {path}: {ancestor} is a file, not a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise ValueError(f"{option} {path}: {ancestor} cannot be written")
    if not p.exists():
        return
    if kind == "model":
        try:
            read_header(p)
        except ModelFormatError:
            raise ValueError(
                f"{option} {path}: exists and is not a shoslif-sim model; refusing to replace it"
            ) from None
        if not overwrite:
            raise ValueError(f"{option} {path}: exists; pass --overwrite to replace it")
    elif kind == "trace":
        from .drive import TRACE_CSV_HEADER

        with open(p, "rb") as f:
            head = f.read(len(TRACE_CSV_HEADER))
        if head != TRACE_CSV_HEADER:
            raise ValueError(
                f"{option} {path}: exists and is not a drive trace; refusing to replace it"
            )
    else:
        with open(p, "rb") as f:
            head = f.read(8)
        if not head.startswith(IMAGE_MAGIC[p.suffix.lower()]):
            raise ValueError(
                f"{option} {path}: exists and is not a {p.suffix} image; refusing to replace it"
            )


def usage_line(exc: click.exceptions.UsageError) -> str:
    """A click usage error as ``<option>: <what>`` on one line (the option or argument it is
    about first, as every other user error names its file or option first)."""
    ex = click.exceptions
    if isinstance(exc, ex.MissingParameter) and exc.param is not None:
        what = (
            f"{exc.param.opts[0] if exc.param.opts else exc.param.name}: missing; it is required"
        )
        extra = exc.param.type.get_missing_message(param=exc.param, ctx=exc.ctx)
        text = f"{what} ({extra})" if extra else what
    elif isinstance(exc, ex.BadParameter) and exc.param is not None:
        text = f"{exc.param.get_error_hint(exc.ctx).strip(chr(39))}: {exc.message}"
    elif isinstance(exc, ex.BadParameter) and exc.param_hint:
        hint = exc.param_hint
        text = f"{hint if isinstance(hint, str) else ' / '.join(hint)}: {exc.message}"
    elif isinstance(exc, ex.BadOptionUsage) and not isinstance(exc, ex.NoSuchOption):
        what = exc.message.replace(f"Option {exc.option_name!r} ", "")
        text = f"{exc.option_name}: {what}"
    elif isinstance(exc, ex.NoSuchOption):
        text = f"{exc.option_name}: no such option"
        if exc.possibilities:
            import difflib

            best = difflib.get_close_matches(exc.option_name, list(exc.possibilities), n=1)
            text += f"; did you mean {(best or sorted(exc.possibilities))[0]}?"
    else:
        text = exc.format_message()
    return " ".join(text.split())


class OneLineErrors(click.Group):
    """Usage errors (an unknown option, a bad value, a missing argument) as one line,
    ``error: <option>: <what>``, exit code 2, like every other user error of the CLI."""

    def main(self, *args, **kwargs):
        kwargs["standalone_mode"] = False
        try:
            rv = super().main(*args, **kwargs)
        except click.exceptions.UsageError as exc:
            click.echo(f"error: {usage_line(exc)}", err=True)
            sys.exit(EXIT_USAGE)
        except click.exceptions.Abort:
            click.echo("error: aborted", err=True)
            sys.exit(1)
        except click.exceptions.ClickException as exc:
            click.echo(f"error: {' '.join(exc.format_message().split())}", err=True)
            sys.exit(exc.exit_code)
        sys.exit(rv if isinstance(rv, int) else 0)


@click.group(cls=OneLineErrors, context_settings={"help_option_names": ["-h", "--help"]})
def main():
    """shoslif-sim: learning-based vision navigation (SHOSLIF-N and baselines) in simulation."""


@main.command()
@click.option("--world", required=True, help=WORLD_HELP)
@click.option("--laps", type=click.IntRange(min=1), default=1, show_default=True)
@click.option(
    "--protocol",
    type=click.Choice(["continuous", "fan"]),
    default="continuous",
    show_default=True,
)
@click.option("--out", required=True, help="dataset directory to write")
@click.option("--overwrite", is_flag=True, help="replace an existing dataset at --out")
@click.option(
    "--spacing-m",
    type=float,
    default=None,
    help="record a frame every so many metres (default: every frame; fan: 0.4 at turns)",
)
@click.option("--include-untrained", is_flag=True, help="also record the route's untrained part")
@click.option("--randomize", default=None, help="comma list: lighting,textures,passers-by")
@click.option("--set", "sets", multiple=True, help="env config override key=value")
@common
def collect(
    world,
    laps,
    protocol,
    out,
    overwrite,
    spacing_m,
    include_untrained,
    randomize,
    sets,
    seed,
    as_json,
):
    """Drive teacher laps and record them as a dataset."""
    from .collect import collect as run

    cfg = {**parse_sets(sets), **parse_randomize(randomize)}
    res = run(
        world,
        laps,
        protocol,
        out,
        seed=seed,
        overwrite=overwrite,
        spacing_m=spacing_m,
        include_untrained=include_untrained,
        env_config=cfg,
        progress=True,
    )
    emit({"world": world, "protocol": protocol, **res.as_dict()}, as_json, seed)


@main.command()
@click.option("--agent", "agent_name", required=True, type=_agents("datasets"))
@click.option(
    "--data", "data", required=True, multiple=True, help="dataset directory (repeatable)"
)
@click.option("--out", required=True, help="model file to write")
@click.option("--set", "sets", multiple=True, help="agent parameter key=value")
@click.option(
    "--allow-incomplete",
    is_flag=True,
    help="train on a dataset whose collection was interrupted (its missing episodes named)",
)
@click.option("--overwrite", is_flag=True, help="replace an existing model file")
@common
def train(agent_name, data, out, sets, allow_incomplete, overwrite, seed, as_json):
    """Train an agent on recorded teacher drives."""
    import time

    from shoslif_sim.data import SampleBatch
    from shoslif_sim.protocols import Summarized
    from shoslif_sim.registry import make_agent

    from .datasets import open_dataset

    check_out(out, "--out", "model", overwrite)
    agent = make_agent(agent_name, parse_sets(sets), seed=seed)
    sets_ = [open_dataset(d) for d in data]
    for d in sets_:
        if not d.complete:
            gone = d.missing_episodes()
            what = f"episodes {gone} are missing" if gone else "it was not closed"
            if not allow_incomplete:
                raise ValueError(
                    f"{d.path}: an interrupted collection ({what}); collect it again or "
                    "pass --allow-incomplete"
                )
            click.echo(f"warning: {d.path}: an interrupted collection ({what})", err=True)
    batch = SampleBatch.concatenate(d.load() for d in sets_)
    t0 = time.perf_counter()
    agent.fit(batch)
    fit_s = time.perf_counter() - t0
    agent.save(out)
    result = {
        "agent": agent_name,
        "samples": len(batch),
        "data": list(data),
        "path": out,
        "fit_s": round(fit_s, 3),
        "params": agent.get_params(),
    }
    if isinstance(agent, Summarized):
        result["learned"] = agent.learning_stats()
    emit(result, as_json, seed)


@main.command()
@click.argument("config")
@click.argument("overrides", nargs=-1)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="cells at a time (local worker processes, or Ray tasks)",
)
@click.option("--executor", type=click.Choice(["local", "ray"]), default="local",
              show_default=True, help="where the cells run")  # fmt: skip
@click.option("--address", default=None, help="ray: the cluster's address (default: a local Ray)")
@click.option("--resume", is_flag=True, help="continue the newest run of this config")
@click.option("--quiet", is_flag=True, help="no progress bar")
@click.option("--out", default="results", show_default=True, help="the results folder")
@common
def run(config, overrides, workers, executor, address, resume, quiet, out, seed, as_json):
    """Run an experiment config (YAML; key=value overrides, e.g. seeds=range(3)), writing
    results/<experiment>/<run-id>/; the seeds are the config's."""
    from .runner import run_experiment

    res = run_experiment(config, overrides, out, workers, executor, address, resume, quiet)
    if not as_json:
        click.echo(res.get("table_markdown", ""))
    brief = {k: v for k, v in res.items() if k not in ("table_markdown",)}
    emit(brief if as_json else {"run_dir": res["run_dir"], "headline": res["headline"]},
         as_json, None)  # fmt: skip
    if res.get("failed"):
        click.echo(f"error: {len(res['failed'])} cells failed: {res['failed']} "
                   f"(their logs: {res['run_dir']}/logs)", err=True)  # fmt: skip
        sys.exit(1)


@main.command()
@click.argument("artefacts", nargs=-1)
@click.option("--quick", is_flag=True, help="smaller sets, for a smoke test")
@click.option("--out", default="results/reproduce", show_default=True)
@common
def reproduce(artefacts, quick, out, seed, as_json):
    """Regenerate the thesis's tables and figures, ours beside the thesis's numbers
    (ARTEFACT: an artefact's name, or a chapter's name for all of its artefacts)."""
    from .chapters import reproduce as run
    from .chapters import resolve

    try:
        wanted = resolve(artefacts)
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="ARTEFACT") from None
    res = run(out, wanted, seed=seed, quick=quick)
    if as_json:
        emit({"out": out, **res}, as_json, seed)
        return
    for name, a in res["artefacts"].items():
        click.echo(f"{name}: {a['path']}")
        for text, c in a["checks"].items():
            mark = "✓" if c["holds"] else "✗"
            click.echo(f"  {mark} {text} (thesis: {c['thesis']}; ours: {c['ours']})")
    held = sum(v for a in res["artefacts"].values() for v in a["claims"].values())
    total = sum(len(a["claims"]) for a in res["artefacts"].values())
    click.echo(f"claims: {held} of {total} hold ({Path(out) / 'claims.md'}); {res['seconds']} s")


@main.command()
@click.option("--model", required=True, help="a model file written by train or teach")
@click.option("--world", required=True, help=WORLD_HELP)
@click.option("--laps", type=click.IntRange(min=1), default=1, show_default=True)
@click.option("--randomize", default=None, help="comma list: lighting,textures,passers-by")
@click.option("--backend", type=_backends(), default="sim", show_default=True)
@click.option("--port", default=None, help="serial backend: a device path or pyserial URL")
@click.option("--camera", default=None, help="serial backend: an OpenCV source (index, file, URL)")
@click.option("--codec", type=_codecs(), default=None, help="serial backend: the wire protocol")
@click.option(
    "--operator",
    default=None,
    help="serial backend: who places the robot at reset: prompt (default), none, or the "
    "emulator's URL",
)
@click.option("--trajectory", default=None, help="write the trajectory over the plan (PNG)")
@click.option(
    "--trace",
    default=None,
    help="write every step (CSV): the pose, the command, the teacher's and the agent's state, "
    "and the retrieved sample with its labels",
)
@click.option(
    "--oracle-state",
    is_flag=True,
    help="diagnosis: the agent's previous state is the teacher's at every frame (agents "
    "with states), so the failures left are its headings'",
)
@click.option("--set", "sets", multiple=True, help="env config override key=value")
@common
def drive(model, world, laps, randomize, backend, port, camera, codec, operator, trajectory,
          trace, oracle_state, sets, seed, as_json):  # fmt: skip
    """Drive laps with a trained agent; failures by lap, corner and pose."""
    from shoslif_sim.envs.backends.capture import CameraError
    from shoslif_sim.envs.backends.serial_backend import BackendFinalized, LinkError
    from shoslif_sim.registry import load_agent

    from .drive import drive as run

    if trajectory:
        check_out(trajectory, "--trajectory", "figure")
    if trace:
        check_out(trace, "--trace", "trace")
    serial = {f"serial.{k}": v for k, v in
              (("port", port), ("camera", camera), ("codec", codec), ("operator", operator))
              if v is not None}  # fmt: skip
    overrides = parse_sets(sets)
    if backend == "serial":
        for key, option in (("port", "--port"), ("camera", "--camera")):
            if f"serial.{key}" not in serial and f"serial.{key}" not in overrides:
                raise click.BadParameter("the serial backend needs it", param_hint=option)
    elif serial:
        raise click.BadParameter(f"only with --backend serial; got {backend}",
                                 param_hint=" / ".join(f"--{k[7:]}" for k in serial))  # fmt: skip

    agent = load_agent(model)
    cfg = {**overrides, **parse_randomize(randomize), **serial}
    try:
        res = run(
            agent,
            world,
            laps,
            seed=seed,
            env_config=cfg,
            trajectory_png=trajectory,
            progress=True,
            backend=backend,
            trace=bool(trace),
            oracle_state=oracle_state,
        )
    except (LinkError, BackendFinalized, CameraError) as exc:  # the robot, not the user
        msg = " ".join(str(exc).split())
        where = port or "serial backend"
        click.echo(f"error: {msg if msg.startswith(where) else f'{where}: {msg}'}", err=True)
        sys.exit(1)
    if trace:
        from .drive import write_trace

        res["trace"] = write_trace(trace, res.pop("trace"), agent)
    emit({"model": model, **res}, as_json, seed)


@main.command()
@click.option("--world", required=True, help=WORLD_HELP)
@click.option("--codec", type=_codecs(), default="labmate", show_default=True)
@click.option("--model", default=None, help="render with the camera this model learned from")
@click.option(
    "--fault",
    default=None,
    help="comma list of fault probabilities per frame: drop=P,delay=P,corrupt=P,truncate=P,"
    "delay_s=S",
)
@click.option("--http-port", type=click.IntRange(0, 65535), default=0, help="0: any free port")
@click.option("--set", "sets", multiple=True, help="env config override key=value")
@common
def emulate(world, codec, model, fault, http_port, sets, seed, as_json):
    """A device emulator: the simulated robot of WORLD behind a serial line (a pty speaking
    CODEC) and an MJPEG camera on 127.0.0.1, until stopped (Ctrl-C)."""
    import signal

    from shoslif_sim.envs.backends.emulator import DeviceEmulator, Faults

    cfg = parse_sets(sets)
    if model:
        from shoslif_sim.io import read_header

        cam = read_header(model).get("meta", {}).get("camera") or {}
        cfg = {**{f"camera.{k}": v for k, v in cam.items()}, **cfg}
    faults = parse_sets(tuple(i for i in (fault or "").split(",") if i.strip()), "--fault")
    for key, val in faults.items():
        if key not in ("drop", "delay", "corrupt", "truncate", "delay_s"):
            raise click.BadParameter(f"{key}: expected drop, delay, corrupt, truncate or delay_s",
                                     param_hint="--fault")  # fmt: skip
        number = None
        if not isinstance(val, bool):
            with contextlib.suppress(TypeError, ValueError):  # "1e-2" is a string to YAML
                number = float(val)
        if number is None:
            raise click.BadParameter(f"{key}: not a number: {val!r}", param_hint="--fault")
        faults[key] = number
    emu = DeviceEmulator(world, codec, cfg, Faults(**faults, seed=seed), http_port)
    ready = {"port": emu.port, "camera": emu.camera_url, "operator": emu.url, "codec": codec}
    if as_json:
        click.echo(json.dumps(ready), nl=True)
    else:
        click.echo(f"serial port: {emu.port}\ncamera: {emu.camera_url}\noperator: {emu.url}")
    sys.stdout.flush()
    # Ctrl-C and SIGTERM stop it, whatever disposition this process inherited (a parent
    # may have left SIGINT ignored, as pytest-xdist's workers do)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *a: emu.stopped.set())
    try:
        emu.serve()
    except KeyboardInterrupt:
        pass
    finally:
        status = emu.status()
        emu.close()
    emit({"emulated": world, **status}, as_json, seed)


_POSITIVE = click.FloatRange(min=0, min_open=True)
# the teach options: (option, the teaching setting it sets, click's keywords); defaults are
# the settings' own (TeachingSettings)
TEACH_OPTIONS = (
    ("--rounds", "rounds", dict(type=click.IntRange(min=0), help="at most so many learner "
     "rounds after the teacher's (fewer once the learner drives a round unaided)")),
    ("--intervene", "intervention.mode", dict(type=click.Choice(["gap", "safety"]),
     help="when the teacher takes the joystick in learner rounds")),
    ("--fan-every", "fan.every_m", dict(type=_POSITIVE, help="fan shots every so many metres "
     "of the teacher's drive")),
    ("--fan-turn-every", "fan.turn_every_m", dict(type=_POSITIVE, help="fan shots every so "
     "many metres where the state is not S")),
    ("--fan-offsets", "fan.offsets_deg", dict(callback=_numbers("degrees"), help="comma list "
     "of the fan's heading offsets (degrees) in S")),
    ("--fan-turn-offsets", "fan.turn_offsets_deg", dict(callback=_numbers("degrees"),
     help="comma list of the fan's heading offsets (degrees) where the state is not S")),
    ("--fan-turn-shift", "fan.turn_shift_m", dict(callback=_numbers("metres"), help="comma "
     "list, one per turn offset: take each turn view this far left of the centre line "
     "(negative: right) instead of at the robot's position")),
    ("--fan-turn-lag", "fan.turn_lag_m", dict(callback=_numbers("metres"), help="comma "
     "list: at each turn fan, also the view of a robot that stopped turning so many metres "
     "back")),
    ("--fan-shift", "fan.shift_m", dict(callback=_numbers("metres"), help="comma list, one "
     "per straight offset: the same for the straight fans")),
    ("--recover-every", "recover_every_m", dict(type=_POSITIVE, help="state-based learners: "
     "every so many metres of straight, the frame also with A as the previous state, "
     "labelled S")),
    ("--recover-junction-every", "recover_junction_every_m", dict(type=_POSITIVE,
     help="state-based learners: the same this often from the approach to the end of a "
     "junction passed straight")),
    ("--transition-margin", "transition_margin_m", dict(type=click.FloatRange(min=0),
     help="state-based learners: an answer of a state the route has within so many metres "
     "of the frame is not a mistake")),
)  # fmt: skip


def _dest(key: str) -> str:
    return "teach_" + key.replace(".", "_")


def teaching_options(fn):
    """The teach options, each setting one key of the teaching settings."""
    for option, key, kw in reversed(TEACH_OPTIONS):
        rest = {k: v for k, v in kw.items() if k != "help"}
        fn = click.option(option, _dest(key), default=None, help=f"{kw['help']} [{key}]", **rest)(
            fn
        )
    return fn


def _teaching(options: dict[str, Any], teach_sets) -> tuple[TeachingSettings, set[str]]:
    """The teaching settings the options ask for (the rest: the defaults), and the keys they
    set; a bad value is refused naming the options that set it."""
    from .teach import TeachingSettings

    overrides = {
        k: options[_dest(k)] for _, k, _ in TEACH_OPTIONS if options[_dest(k)] is not None
    }
    overrides.update(parse_sets(teach_sets, "--teach-set"))
    try:
        return TeachingSettings.from_overrides(overrides), set(overrides)
    except ValueError as e:
        named = [o for o, k, _ in TEACH_OPTIONS if re.search(rf"\b{k.split('.')[-1]}\b", str(e))]
        raise click.BadParameter(str(e), param_hint=" / ".join(named) or "--teach-set") from None


@main.command()
@click.option(
    "--agent",
    "agent_name",
    default="shoslif-incremental",
    show_default=True,
    type=_agents("teaching"),
)
@click.option("--world", required=True, help=WORLD_HELP)
@click.option("--out", required=True, help="model file to write")
@click.option("--randomize", default=None, help="comma list: lighting,textures,passers-by")
@teaching_options
@click.option(
    "--teach-set",
    "teach_sets",
    multiple=True,
    help="teaching setting key=value, e.g. intervention.safe_lateral_m=0.3",
)
@click.option("--set", "sets", multiple=True, help="agent parameter key=value")
@click.option(
    "--env-set",
    "env_sets",
    multiple=True,
    help="env config override key=value, e.g. camera.fisheye=true (the model keeps its "
    "camera for later drives)",
)
@click.option("--overwrite", is_flag=True, help="replace an existing model file")
@common
def teach(
    agent_name, world, out, randomize, teach_sets, sets, env_sets, overwrite, seed, as_json, **opts
):
    """On-line learning while the teacher, then the learner, drives."""
    from shoslif_sim.registry import agent_spec, make_agent

    from .teach import check_teachable
    from .teach import teach as run

    check_out(out, "--out", "model", overwrite)
    settings, explicit = _teaching(opts, teach_sets)
    try:
        check_teachable(agent_spec(agent_name), settings, explicit)
    except ValueError as e:
        raise click.BadParameter(
            str(e), param_hint="--agent / --recover-every / --transition-margin"
        ) from None
    agent = make_agent(agent_name, parse_sets(sets), seed=seed)
    res = run(
        agent,
        world,
        settings,
        seed=seed,
        progress=not as_json,
        env_config={**parse_sets(env_sets, "--env-set"), **parse_randomize(randomize)},
    )
    agent.save(out)
    emit({"agent": agent_name, "path": out, **res}, as_json, seed)


@main.command()
@click.option("--world", required=True, help=WORLD_HELP)
@click.option("--out", required=True, help="FILE.png (plan and views) or FILE.gif (a drive)")
@click.option("--steps", type=int, default=240, show_default=True, help="frames of a .gif")
@click.option("--set", "sets", multiple=True, help="env config override key=value")
@common
def view(world, out, steps, sets, seed, as_json):
    """Draw the floor plan with the route and camera views along it."""
    from .view import view_world

    check_out(out, "--out", "figure")

    emit(
        view_world(world, out, seed=seed, env_config=parse_sets(sets), gif_steps=steps),
        as_json,
        seed,
    )


def _bench_names():
    from .benchmarks import benchmark_names

    return [*benchmark_names(), "all"]


def bench_options(fn):
    """One option per field of BenchOptions (its default, its help)."""
    import dataclasses

    from .benchmarks import BenchOptions

    for f in reversed([f for f in dataclasses.fields(BenchOptions) if f.name != "seed"]):
        flag = "--" + f.name.replace("_", "-")
        kw: dict[str, Any] = {
            "default": f.default,
            "show_default": True,
            "help": f.metadata["help"],
        }
        if isinstance(f.default, bool):
            flag = f"{flag}/--no-{f.name.replace('_', '-')}"
        else:
            kw["type"] = type(f.default)
        fn = click.option(flag, f.name, **kw)(fn)
    return fn


@main.command()
@click.argument("what", type=RegistryChoice(_bench_names))
@bench_options
@common
def bench(what, seed, as_json, **options):
    """Speed figures as JSON, each against a baseline measured in the same run."""
    from .benchmarks import BenchOptions, benchmark_names, run_benchmark

    opts = BenchOptions(seed=seed, **options)
    names = benchmark_names() if what == "all" else [what]
    res = {name: run_benchmark(name, opts) for name in names}
    emit(res if what == "all" else res[what], as_json, seed)


if __name__ == "__main__":
    main()

"""Typed experiment configs: YAML files under ``experiments/configs/``, validated here.

An experiment's whole configuration is one typed object, written beside its results. There
are three kinds (the ``kind`` key):

* ``closed_loop`` (:class:`ClosedLoopConfig`): agents x worlds x seeds; each agent learns
  (trains on a collected dataset, or is taught on line) and drives under each condition;
* ``artefacts`` (:class:`ArtefactsConfig`): tables and figures of one chapter of the thesis,
  with the chapter's settings;
* ``memory_loss`` (:class:`MemoryLossConfig`): learn world A, then world B; how much of A is
  kept.

``load_config(path, ["teaching.fan.turn_every_m=0.5", "agents=[alvinn,robin]",
"seeds=range(5)"])`` reads a file and applies overrides. An unknown key, a bad value or a
missing file is refused with one line naming the file (and the line, or the override), the
key, and for an unknown key the nearest valid one.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import re
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    TypeAdapter,
    ValidationError,
    field_validator,
    model_validator,
)

from shoslif_sim.envs.config import EnvConfig, parse_value
from shoslif_sim.worlds import load_layout
from shoslif_sim.worlds.yamlfile import YamlFileError, explain, line_of, loc_to_field, read_yaml

from .teach import TeachingSettings

CONFIG_DIR = Path(__file__).resolve().parent / "configs"


class ConfigFileError(YamlFileError):
    """An experiment config that cannot be used."""


class _Cfg(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _env_overrides(value: dict[str, Any]) -> dict[str, Any]:
    """Env settings (``camera.fisheye: true``), checked against the env's config."""
    EnvConfig.from_overrides(value)
    return dict(value)


class AgentEntry(_Cfg):
    """An agent of an experiment: its registered ``name``, its ``params``, how it learns
    (``train`` on a collected dataset, or ``teach`` on line; by default taught when it can
    be), and, for teaching, overrides of the experiment's teaching settings.  ``label`` tells
    two entries of the same agent apart."""

    name: str
    label: str | None = None
    params: dict[str, Any] = {}
    learn: Literal["train", "teach"] | None = None
    teaching: dict[str, Any] = {}

    @model_validator(mode="before")
    @classmethod
    def _from_name(cls, v):
        return {"name": v} if isinstance(v, str) else v

    @model_validator(mode="after")
    def _registered(self):
        from shoslif_sim.registry import agent_spec

        spec = agent_spec(self.name)  # an unknown name: the nearest registered one
        spec.make(**self.params)  # unknown parameters, by name
        if self.learn == "teach" and "teaching" not in spec.capabilities:
            raise ValueError(f"{self.name} cannot be taught; use learn: train")
        if self.learn == "train" and "datasets" not in spec.capabilities:
            raise ValueError(f"{self.name} cannot be trained on a dataset; use learn: teach")
        if self.teaching:
            TeachingSettings.from_overrides(self.teaching)
        return self

    @property
    def key(self) -> str:
        return self.label or self.name

    @property
    def how(self) -> str:
        """``train`` or ``teach``."""
        from shoslif_sim.registry import agent_spec

        if self.learn is not None:
            return self.learn
        return "teach" if "teaching" in agent_spec(self.name).capabilities else "train"


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


class _Teaches:
    """What the experiments that teach share: each agent's own teaching settings."""

    def teaching_for(self, entry: AgentEntry) -> TeachingSettings:
        """The experiment's teaching settings with the agent's overrides."""
        if not entry.teaching:
            return self.teaching
        return TeachingSettings.from_overrides({**_flat(self.teaching.model_dump()),
                                                **entry.teaching})  # fmt: skip

    def _teachable(self):
        from shoslif_sim.registry import agent_spec

        from .teach import check_teachable

        for i, entry in enumerate(self.agents):
            if entry.how == "teach":
                try:
                    check_teachable(agent_spec(entry.name), self.teaching_for(entry))
                except ValueError as e:
                    raise ValueError(f"agents[{i}] ({entry.key}): {e}") from None
        return self


class DataSettings(_Cfg):
    """The teacher drives recorded for the agents that train: ``laps`` laps of the world by
    ``protocol`` (section 2.6.1's ``fan``, or ``continuous``), a frame every ``spacing_m``."""

    protocol: Literal["continuous", "fan"] = "continuous"
    laps: int = Field(2, ge=1, le=100)
    spacing_m: float | None = Field(0.2, gt=0)


class Outputs(_Cfg):
    """What a closed-loop run draws: the trajectories over each floor plan, and a GIF of the
    first ``gif_steps`` steps of each agent's first drive (0: none).  ``models``: also keep
    each cell's learned agent, ``models/<cell id>.shoslif`` in the run's directory, so that a
    failing drive can be replayed (``drive --model ... --trace``) without learning again."""

    trajectories: bool = True
    gif_steps: int = Field(48, ge=0, le=2000)
    models: bool = False


def _worlds_exist(worlds: list[str]) -> list[str]:
    for w in worlds:
        load_layout(w)  # a bad name or file: the world's own error, naming it
    return worlds


class _Base(_Cfg):
    experiment: str = Field(pattern=r"^[A-Za-z0-9_.-]+$", max_length=80)
    description: str = ""
    seeds: list[int] = Field([0], min_length=1, max_length=1000)

    @field_validator("seeds")
    @classmethod
    def _distinct(cls, v):
        if len(set(v)) != len(v) or min(v) < 0:
            raise ValueError("seeds must be distinct, and >= 0")
        return v


class ClosedLoopConfig(_Teaches, _Base):
    """Agents x worlds x seeds in closed loop (see the module docstring).

    ``env``: env settings of every drive, collection and teaching; ``learn_env``: more of them
    while learning (collection and teaching); ``conditions``: the drives' conditions by name,
    each env settings on top of ``env`` (e.g. ``randomised: {randomize.lighting: true}``);
    ``laps``: consecutive laps per drive; ``drive_seeds``: the drives of each learned agent
    under each condition, one per seed (each its own start, lighting and passers-by; default:
    one drive, with the cell's seed + 1; none may repeat what learning drew, see
    ``_new_conditions``); ``supervised``: also one supervised lap per
    condition, the teacher taking over when the robot strays, for the autonomy figure."""

    kind: Literal["closed_loop"]
    worlds: list[str] = Field(min_length=1)
    agents: list[AgentEntry] = Field(min_length=1)
    env: dict[str, Any] = {}
    learn_env: dict[str, Any] = {}
    conditions: dict[str, dict[str, Any]] = {"plain": {}}
    teaching: TeachingSettings = TeachingSettings()
    data: DataSettings = DataSettings()
    laps: int = Field(1, ge=1, le=1000)
    drive_seeds: list[Annotated[int, Field(ge=0)]] | None = Field(None, min_length=1)
    supervised: bool = True
    outputs: Outputs = Outputs()

    _worlds = field_validator("worlds")(_worlds_exist)
    _env = field_validator("env", "learn_env")(_env_overrides)

    @field_validator("conditions")
    @classmethod
    def _conditions(cls, v):
        if not v:
            raise ValueError("at least one condition is needed (e.g. plain: {})")
        for overrides in v.values():
            _env_overrides(overrides)
        return v

    _teach = model_validator(mode="after")(_Teaches._teachable)

    @field_validator("drive_seeds")
    @classmethod
    def _distinct_drives(cls, v):
        if v is not None and len(set(v)) != len(v):
            raise ValueError("drive seeds must be distinct")
        return v

    @field_validator("agents")
    @classmethod
    def _unique(cls, v):
        keys = [a.key for a in v]
        dup = sorted({k for k in keys if keys.count(k) > 1})
        if dup:
            raise ValueError(f"agents {dup} appear twice; give them labels")
        return v

    @model_validator(mode="after")
    def _new_conditions(self):
        """A drive seed must not repeat what learning drew: with a seed of ``seeds``, the
        teaching rounds (or the agents' collection) draw their episodes as a drive with that
        seed does, and teaching's check drives use ``teach.learning_draws``'s others."""
        from .teach import learning_draws

        if not self.drive_seeds:
            return self
        taught = [self.teaching_for(a) for a in self.agents if a.how == "teach"]
        for seed in self.seeds:
            used = {seed}.union(*(learning_draws(seed, t.rounds, t.check_drives) for t in taught))
            clash = sorted(used & set(self.drive_seeds))
            if clash:
                raise ValueError(
                    f"drive seeds {clash} repeat the draws of learning with seed {seed} "
                    f"(its start, lighting and passers-by); choose drive seeds apart from "
                    f"{sorted(used)}"
                )
        return self


class ArtefactsConfig(_Base):
    """Tables and figures of one chapter (``shoslif-sim reproduce`` runs these configs):
    ``artefacts`` (default: all of the chapter's), ``quick`` budgets, and ``settings``, which
    the chapter's own ``Settings`` model validates."""

    kind: Literal["artefacts"]
    chapter: str
    artefacts: list[str] = []
    quick: bool = False
    settings: dict[str, Any] = {}

    @model_validator(mode="after")
    def _chapter(self):
        from .chapters import chapter_settings, chapters

        chs = chapters()
        if self.chapter not in chs:
            close = difflib.get_close_matches(self.chapter, list(chs), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ValueError(f"unknown chapter {self.chapter!r}{hint} (chapters: {list(chs)})")
        names = [a.name for a in chs[self.chapter]]
        bad = [a for a in self.artefacts if a not in names]
        if bad:
            raise ValueError(f"{bad} are not artefacts of {self.chapter} ({names})")
        chapter_settings(self.chapter, self.settings)  # the chapter's own model
        return self


class MemoryLossConfig(_Teaches, _Base):
    """The thesis's flexibility problem: each agent learns ``world_a``, then ``world_b``;
    its heading error on a held-out teacher lap of each world is measured before and after
    (retention: A's error after / before)."""

    kind: Literal["memory_loss"]
    world_a: str
    world_b: str
    agents: list[AgentEntry] = Field(min_length=1)
    env: dict[str, Any] = {}
    data: DataSettings = DataSettings()
    teaching: TeachingSettings = TeachingSettings(rounds=0)

    _worlds = field_validator("world_a", "world_b")(lambda v: _worlds_exist([v])[0])
    _env = field_validator("env")(_env_overrides)
    _teach = model_validator(mode="after")(_Teaches._teachable)


ExperimentConfig = Annotated[
    ClosedLoopConfig | ArtefactsConfig | MemoryLossConfig, Field(discriminator="kind")
]
_ADAPTER = TypeAdapter(ExperimentConfig)
KINDS = {"closed_loop": ClosedLoopConfig, "artefacts": ArtefactsConfig,
         "memory_loss": MemoryLossConfig}  # fmt: skip


# ------------------------------------------------------------------------------- overrides
_RANGE = re.compile(r"^range\(\s*(-?\d+)\s*(?:,\s*(-?\d+)\s*)?\)$")


def parse_override(item: str) -> tuple[list[str | int], Any]:
    """``key=value`` as (the key's path, the value): dotted keys, ``agents.1.params.k`` for
    a list's item; values as YAML (``[alvinn, robin]``, ``0.5``, ``true``) or
    ``range(a[, b])``."""
    if "=" not in item:
        raise ValueError(f"override {item!r}: expected key=value")
    key, text = item.split("=", 1)
    key = key.strip()
    if not re.fullmatch(r"[A-Za-z_][\w.-]*", key):
        raise ValueError(f"override {item!r}: {key!r} is not a key")
    m = _RANGE.match(text.strip())
    if m:
        a, b = int(m.group(1)), m.group(2)
        value: Any = list(range(a)) if b is None else list(range(a, int(b)))
    else:
        value = parse_value(text)
    path = [int(p) if p.isdigit() else p for p in key.split(".")]
    return path, value


def apply_override(data: dict, path: list, value: Any) -> None:
    node: Any = data
    for i, part in enumerate(path[:-1]):
        nxt = path[i + 1]
        if isinstance(part, int):
            if not isinstance(node, list) or part >= len(node):
                raise ValueError(f"{'.'.join(map(str, path))}: no item {part} to set")
            node = node[part]
            continue
        if not isinstance(node, dict):
            raise ValueError(f"{'.'.join(map(str, path[: i + 1]))}: not a section")
        if part not in node or node[part] is None:
            node[part] = [] if isinstance(nxt, int) else {}
        node = node[part]
    last = path[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise ValueError(f"{'.'.join(map(str, path))}: no item {last} to set")
        node[last] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise ValueError(f"{'.'.join(map(str, path))}: not a section")


# --------------------------------------------------------------------------------- loading
def _keys(model: type[BaseModel], prefix: str = "") -> list[str]:
    out = []
    for name, f in model.model_fields.items():
        ann = f.annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            out += _keys(ann, f"{prefix}{name}.")
        out.append(f"{prefix}{name}")
    return out


def _explain(err: dict, kind_model: type[BaseModel] | None) -> str:
    kind = err.get("type", "")
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        return f"kind must be one of {', '.join(KINDS)}"
    loc = tuple(p for p in err["loc"] if p not in KINDS)
    valid = _keys(kind_model) if kind_model else ["experiment", "kind"]
    return explain(err, valid, key=re.sub(r"\[\d+\]", "", loc_to_field(loc)))


def config_from_data(data: Any, source: str, node=None, overridden: dict | None = None):
    """Validate plain data as an experiment config; errors name ``source``, the key and its
    line in the file (or the override that set it)."""
    if not isinstance(data, dict):
        raise ConfigFileError(source, "(top level)", "expected a mapping of config keys")
    try:
        return _ADAPTER.validate_python(data)
    except ValidationError as exc:
        err = max(exc.errors(), key=lambda e: len(e["loc"]))
        loc = tuple(p for p in err["loc"] if p not in KINDS)
        field = loc_to_field(loc)
        model = KINDS.get(data.get("kind")) if isinstance(data.get("kind"), str) else None
        msg = _explain(err, model)
        top = loc[0] if loc else None
        for key, item in (overridden or {}).items():
            if field == key or field.startswith(key + ".") or field.startswith(key + "["):
                raise ConfigFileError(source, field, f"{msg} (override {item!r})") from None
        line = line_of(node, loc) if top is not None else None
        raise ConfigFileError(source, field, msg, line) from None


def load_config(path: str | Path, overrides=()):
    """Read, override and validate an experiment config (see the module docstring)."""
    path = Path(path)
    data, node = read_yaml(path, ConfigFileError)
    if not isinstance(data, dict):
        raise ConfigFileError(str(path), "(top level)", "expected a mapping of config keys")
    overridden = {}
    for item in overrides:
        try:
            keys, value = parse_override(item)
            apply_override(data, keys, value)
        except ValueError as e:
            raise ConfigFileError(str(path), "(override)", str(e)) from None
        overridden[
            ".".join(str(k) if not isinstance(k, int) else f"[{k}]" for k in keys).replace(
                ".[", "["
            )
        ] = item
    return config_from_data(data, str(path), node, overridden)


def resolved(config) -> dict[str, Any]:
    """The config as plain data, every default filled in (written beside the results)."""
    return config.model_dump(mode="json")


def config_hash(config) -> str:
    """A short content hash of the resolved config (runs of the same config share it).
    ``outputs.models`` enters it only when on, so that a run made before the key existed
    resumes with it off."""
    data = resolved(config)
    outputs = data.get("outputs")  # closed-loop configs only
    if outputs is not None and not outputs["models"]:
        del outputs["models"]
    blob = json.dumps(data, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:12]


def shipped_configs() -> list[Path]:
    """The configs under ``experiments/configs/``."""
    return sorted(CONFIG_DIR.glob("*.yaml"))

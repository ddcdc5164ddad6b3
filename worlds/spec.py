"""Declarative, validated description of a floor (thesis Figs. 4.3 and 4.6).

A world is written as a *route*: a start pose and a list of segments, each either a
corridor (a straight piece of given length and width) or a junction of one of the thesis's
corridor types (S, L, R, LZ, RZ, T, X; Fig. 4.3) with the turn the route takes there.
Junction geometry, branch stubs, walls, the centre line and the junction zones are derived
from it by :mod:`~shoslif_sim.worlds.layout`.  Every error names the file, the field and what was
expected, e.g. ``eb3.yaml:14: route.segments[3].junction.type: expected one of ...``.
"""

from __future__ import annotations

import math
import typing
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from shoslif_sim.io import short

from .yamlfile import YamlFileError, explain, line_of, loc_to_field, read_yaml

SCHEMA = "shoslif-sim/world-1"

# Upper bounds of a world (a world file is exchanged, so its sizes are bounded before the
# layout is built): the shipped and generated worlds stay far inside them (their longest
# corridor is 92 m, their longest route 339 m and 61 segments).
MAX_LENGTH_M = 500.0  # one corridor, a branch or a zig-zag's offset
MAX_WIDTH_M = 20.0  # a corridor's width or a jog's
MAX_HEIGHT_M = 20.0  # a wall
MAX_SEGMENTS = 500
MAX_ROUTE_M = 3000.0  # the corridors of a route together
JUNCTION_TYPES = ("S", "L", "R", "LZ", "RZ", "T", "X")
TURNS = ("L", "R", "S")

RGB = tuple[
    Annotated[int, Field(ge=0, le=255)],
    Annotated[int, Field(ge=0, le=255)],
    Annotated[int, Field(ge=0, le=255)],
]


class WorldSpecError(YamlFileError):
    """A world description that cannot be used; the message names file, field and expectation."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def _check_texture_file(value: str | None, info: ValidationInfo) -> str | None:
    """Resolve a texture file relative to the world file; refuse a missing one."""
    if value is None:
        return None
    base = (info.context or {}).get("base_dir")
    if len(value) > 4096 or "\x00" in value:
        raise ValueError("texture file: not a path (longer than 4096 characters or with NUL)")
    path = Path(value)
    if not path.is_absolute() and base is not None:
        path = Path(base) / path
    if not path.is_file():
        raise ValueError(
            f"texture file not found: {short(str(path), 200)} (expected an image file "
            "relative to the world file)"
        )
    return str(path.resolve())


class WallAppearance(_Model):
    """Generated wall texture: paint, baseboard, doors, posters and notice boards."""

    style: Literal["painted", "panels", "brick", "file"] = "painted"
    color: RGB = (196, 192, 180)
    file: str | None = None
    baseboard_m: float = Field(0.12, ge=0.0, le=0.5)
    baseboard_color: RGB = (60, 56, 52)
    doors_per_10m: float = Field(1.0, ge=0.0, le=5.0)
    door_color: RGB = (120, 84, 52)
    posters_per_10m: float = Field(0.8, ge=0.0, le=5.0)
    notice_boards_per_10m: float = Field(0.3, ge=0.0, le=5.0)

    _file = field_validator("file")(_check_texture_file)

    @model_validator(mode="after")
    def _file_needed(self):
        if self.style == "file" and self.file is None:
            raise ValueError("style 'file' needs a 'file' with the texture image")
        return self


class FloorAppearance(_Model):
    """Floor: tiles (a corridor floor) or a painted road on dark ground (chapter 2's set 3)."""

    style: Literal["tiles", "carpet", "road", "file"] = "tiles"
    tile_m: float = Field(0.3, gt=0.05, le=2.0)
    colors: tuple[RGB, RGB] = ((150, 148, 140), (118, 116, 110))
    road_color: RGB = (235, 235, 235)
    ground_color: RGB = (40, 40, 40)
    file: str | None = None

    _file = field_validator("file")(_check_texture_file)

    @model_validator(mode="after")
    def _file_needed(self):
        if self.style == "file" and self.file is None:
            raise ValueError("style 'file' needs a 'file' with the texture image")
        return self


class CeilingAppearance(_Model):
    """Ceiling: acoustic tiles with fluorescent light panels every ``light_spacing_m``."""

    style: Literal["acoustic", "plain", "file", "none"] = "acoustic"
    color: RGB = (215, 215, 210)
    light_spacing_m: float = Field(4.0, gt=0.5, le=50.0)
    file: str | None = None

    _file = field_validator("file")(_check_texture_file)

    @model_validator(mode="after")
    def _file_needed(self):
        if self.style == "file" and self.file is None:
            raise ValueError("style 'file' needs a 'file' with the texture image")
        return self


class Appearance(_Model):
    wall: WallAppearance = WallAppearance()
    floor: FloorAppearance = FloorAppearance()
    ceiling: CeilingAppearance = CeilingAppearance()


class AppearanceOverride(_Model):
    """Per-segment changes to the world's appearance (only the keys given are changed)."""

    wall: dict[str, Any] | None = None
    floor: dict[str, Any] | None = None
    ceiling: dict[str, Any] | None = None


class Lighting(_Model):
    """Lighting: baked ceiling-light pools plus TinyRenderer's one directional light."""

    ambient: float = Field(0.65, ge=0.0, le=1.0)
    diffuse: float = Field(0.35, ge=0.0, le=1.0)
    specular: float = Field(0.02, ge=0.0, le=1.0)
    direction: tuple[float, float, float] = (0.3, 0.2, 1.0)
    ceiling_lights: bool = True
    light_strength: float = Field(0.45, ge=0.0, le=2.0)

    @field_validator("direction")
    @classmethod
    def _nonzero(cls, v):
        if math.hypot(*v) < 1e-9:
            raise ValueError("light direction must be a non-zero vector")
        return v


class PassersBy(_Model):
    """People walking the corridors: visual distractors that keep out of the robot's way."""

    count: int = Field(0, ge=0, le=200)
    speed_mps: tuple[float, float] = (1.0, 1.4)
    height_m: tuple[float, float] = (1.55, 1.90)

    @field_validator("speed_mps", "height_m")
    @classmethod
    def _range(cls, v):
        if not (0 < v[0] <= v[1]):
            raise ValueError("expected a range [low, high] with 0 < low <= high")
        return v


class Pose(_Model):
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_deg: float = 0.0

    @field_validator("yaw_deg")
    @classmethod
    def _axis(cls, v):
        if abs(v / 90.0 - round(v / 90.0)) > 1e-9:
            raise ValueError("floors are rectilinear: expected a multiple of 90 degrees")
        return v


class Defaults(_Model):
    width_m: float = Field(2.4, gt=0, le=MAX_WIDTH_M)
    wall_height_m: float = Field(2.7, gt=0, le=MAX_HEIGHT_M)
    branch_length_m: float = Field(6.0, gt=0, le=MAX_LENGTH_M)


class Corridor(_Model):
    """A straight corridor piece; ``length_m: auto`` lets the layout close a loop."""

    length_m: Annotated[float, Field(gt=0, le=MAX_LENGTH_M)] | Literal["auto"]
    width_m: Annotated[float, Field(gt=0, le=MAX_WIDTH_M)] | None = None
    wall_height_m: Annotated[float, Field(gt=0, le=MAX_HEIGHT_M)] | None = None
    appearance: AppearanceOverride | None = None
    train: bool = True


class Junction(_Model):
    """A junction of one of the thesis's corridor types (Fig. 4.3).

    ``turn`` is the way the route leaves (L, R or S).  L and R corners turn that way; a T
    has two exits, the one taken (``turn``) and the other (``branch``); an X has all three;
    LZ/RZ shift the corridor sideways by ``offset_m`` (left then right, or right then left).
    """

    type: Literal["S", "L", "R", "LZ", "RZ", "T", "X"]
    turn: Literal["L", "R", "S"] | None = None
    branch: Literal["L", "R", "S"] | None = None
    branch_length_m: Annotated[float, Field(gt=0, le=MAX_LENGTH_M)] | None = None
    branch_width_m: Annotated[float, Field(gt=0, le=MAX_WIDTH_M)] | None = None
    offset_m: Annotated[float, Field(gt=0, le=MAX_LENGTH_M)] | None = None
    jog_width_m: Annotated[float, Field(gt=0, le=MAX_WIDTH_M)] | None = None
    appearance: AppearanceOverride | None = None
    train: bool = True

    @model_validator(mode="after")
    def _consistent(self):
        t = self.type
        turn, branch = self.turn, self.branch
        if t in ("L", "R"):
            if turn not in (None, t):
                raise ValueError(f"an {t} corner turns {t}; got turn {turn!r}")
            if branch is not None:
                raise ValueError(f"an {t} corner has no branch; remove 'branch'")
        elif t == "T":
            if turn is None:
                raise ValueError("a T junction needs 'turn': one of L, R, S")
            if branch is None:
                branch = {"L": "R", "R": "L"}.get(turn)
                if branch is None:
                    raise ValueError(
                        "a T passed straight through needs 'branch': L or R (the side of the stem)"
                    )
            if branch == turn:
                raise ValueError("'branch' must be the exit the route does not take")
        elif t == "X":
            if branch is not None:
                raise ValueError("an X has all three exits; remove 'branch'")
        elif t in ("LZ", "RZ"):
            if self.offset_m is None:
                raise ValueError(f"an {t} junction needs 'offset_m', the sideways shift")
            if turn is not None or branch is not None:
                raise ValueError(f"an {t} junction takes no 'turn' or 'branch'")
        elif t == "S":
            if turn not in (None, "S") or branch is not None:
                raise ValueError("an S junction is a straight join: no turn, no branch")
        if t not in ("LZ", "RZ") and (self.offset_m is not None or self.jog_width_m is not None):
            raise ValueError("'offset_m' and 'jog_width_m' belong to LZ/RZ junctions")
        object.__setattr__(self, "branch", branch)
        if turn is None:
            object.__setattr__(self, "turn", {"L": "L", "R": "R", "S": "S", "X": "S"}.get(t))
        return self


class CorridorItem(_Model):
    corridor: Corridor


class JunctionItem(_Model):
    junction: Junction


def _segment_kind(v: Any) -> str | None:
    if isinstance(v, dict):
        keys = set(v)
        if keys == {"corridor"}:
            return "corridor"
        if keys == {"junction"}:
            return "junction"
        return None
    if isinstance(v, CorridorItem):
        return "corridor"
    if isinstance(v, JunctionItem):
        return "junction"
    return None


Segment = Annotated[
    Annotated[CorridorItem, Tag("corridor")] | Annotated[JunctionItem, Tag("junction")],
    Discriminator(
        _segment_kind,
        custom_error_type="segment_kind",
        custom_error_message="expected a mapping with exactly one key, 'corridor' or 'junction'",
    ),
]


class Route(_Model):
    closed: bool = True
    approach_m: float = Field(3.0, gt=0, le=30)
    exit_m: float = Field(1.0, ge=0, le=30)
    segments: list[Segment] = Field(min_length=1, max_length=MAX_SEGMENTS)

    @model_validator(mode="after")
    def _bounded(self):
        total = sum(
            seg.corridor.length_m
            for seg in self.segments
            if hasattr(seg, "corridor") and seg.corridor.length_m != "auto"
        )
        if total > MAX_ROUTE_M:
            raise ValueError(
                f"the route's corridors are {total:.0f} m long together; at most {MAX_ROUTE_M:.0f}"
            )
        return self


class WorldSpec(_Model):
    """A whole floor: geometry (route), appearance, lighting and passers-by."""

    schema_: Literal["shoslif-sim/world-1"] = Field(SCHEMA, alias="schema")
    name: str = Field(min_length=1, max_length=200)
    description: str = ""
    seed: int = Field(0, ge=0, description="seed of the generated appearance")
    surface: Literal["walls", "road"] = "walls"
    start: Pose = Pose()
    defaults: Defaults = Defaults()
    appearance: Appearance = Appearance()
    lighting: Lighting = Lighting()
    passers_by: PassersBy = PassersBy()
    route: Route

    model_config = ConfigDict(
        extra="forbid", frozen=True, populate_by_name=True, allow_inf_nan=False
    )

    def to_dict(self) -> dict:
        return self.model_dump(mode="json", by_alias=True, exclude_none=True)


# ---------------------------------------------------------------------------------------------
# loading and error reporting


def _model_fields() -> list[str]:
    names: set[str] = set()
    for model in (
        WorldSpec,
        Route,
        Corridor,
        Junction,
        WallAppearance,
        FloorAppearance,
        CeilingAppearance,
        Lighting,
        PassersBy,
        Pose,
        Defaults,
        Appearance,
    ):
        names.update(model.model_fields)
    names.add("schema")
    return sorted(names)


def parse_world(
    data: Any,
    source: str = "<world>",
    node: yaml.Node | None = None,
    base_dir: str | Path | None = None,
) -> WorldSpec:
    """Validate a parsed YAML mapping into a :class:`WorldSpec` (errors name field and line)."""
    if not isinstance(data, dict):
        raise WorldSpecError(
            source, "(top level)", f"expected a mapping of world fields; got {type(data).__name__}"
        )
    try:
        return WorldSpec.model_validate(data, context={"base_dir": base_dir})
    except ValidationError as exc:
        errs = exc.errors()
        # a union's first branch error is the informative one; keep the deepest location
        # an unknown key first: it often explains a missing one (a misspelt required key)
        unknown = [e for e in errs if e.get("type") == "extra_forbidden"]
        err = max(unknown or errs, key=lambda e: len(e["loc"]))
        loc = _strip_tags(err["loc"])
        field = loc_to_field(loc)
        raise WorldSpecError(
            source, field, explain(err, _fields_at(loc)), line_of(node, loc)
        ) from None


def _models_in(annotation) -> list[type[BaseModel]]:
    """The models an annotation can hold (through Optional, lists, unions, Annotated)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for arg in typing.get_args(annotation) for m in _models_in(arg)]


def _fields_at(loc: tuple) -> list[str]:
    """The keys valid where ``loc``'s last key stands (its parent's model's fields, by their
    YAML names), so that 'did you mean' never suggests a key of another level; every
    model's keys where the level cannot be told."""
    models: list[type[BaseModel]] = [WorldSpec]
    for part in loc[:-1]:
        if isinstance(part, int):
            continue  # a list's items: the models are already those of its element type
        nxt = [m2 for m in models if part in _yaml_names(m)
               for m2 in _models_in(m.model_fields[_yaml_names(m)[part]].annotation)]  # fmt: skip
        if not nxt:
            return _model_fields()
        models = nxt
    return sorted({name for m in models for name in _yaml_names(m)})


def _yaml_names(model: type[BaseModel]) -> dict[str, str]:
    """{key as written in YAML: field name} of a model (aliases such as 'schema')."""
    return {(f.alias or name): name for name, f in model.model_fields.items()}


def _strip_tags(loc: tuple) -> tuple:
    """Drop the discriminator tags pydantic inserts ('corridor' tag before 'corridor' key)."""
    out: list = []
    for i, part in enumerate(loc):
        if part in ("corridor", "junction") and i + 1 < len(loc) and loc[i + 1] == part:
            continue
        out.append(part)
    return tuple(out)


def load_world_file(path: str | Path) -> WorldSpec:
    """Read and validate a world YAML file."""
    path = Path(path)
    data, node = read_yaml(path, WorldSpecError)
    return parse_world(data, str(path), node, base_dir=path.parent)

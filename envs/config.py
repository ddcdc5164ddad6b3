"""One place for the env's configuration defaults; user overrides are merged in and validated.

``EnvConfig.from_overrides({"camera": {"fov_deg": 70}, "physics.control_hz": 5})`` returns the
defaults with those keys changed.  An unknown key is refused with the list of valid ones and a
"did you mean" (HighwayEnv style: defaults in one place, overrides merged in).
"""

from __future__ import annotations

import difflib
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from shoslif_sim import vocabulary as V


class ConfigError(ValueError):
    """A configuration key or value that cannot be used."""


class _Cfg(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class RobotConfig(_Cfg):
    """Labmate-like differential drive (thesis section 1.6; DESIGN.md, Robot)."""

    wheel_base_m: float = Field(V.WHEEL_BASE_M, gt=0)
    wheel_radius_m: float = Field(V.WHEEL_RADIUS_M, gt=0)
    nominal_speed_mps: float = Field(V.NOMINAL_SPEED_MPS, gt=0)
    max_speed_mps: float = Field(V.MAX_SPEED_MPS, gt=0)
    max_yaw_rate_dps: float = Field(V.MAX_YAW_RATE_DPS, gt=0)
    max_wheel_torque_nm: float = Field(40.0, gt=0)

    @model_validator(mode="after")
    def _speeds(self):
        if self.nominal_speed_mps > self.max_speed_mps:
            raise ValueError("nominal_speed_mps must not exceed max_speed_mps")
        return self


class CameraConfig(_Cfg):
    """Mast camera: pinhole (or equidistant fish-eye) rendered with TinyRenderer."""

    width_px: int = Field(V.IMAGE_SHAPE[1], ge=8, le=1280)
    height_px: int = Field(V.IMAGE_SHAPE[0], ge=6, le=960)
    fov_deg: float = Field(60.0, gt=5, lt=170, description="horizontal field of view")
    height_m: float = Field(1.22, gt=0.1, lt=3.0, description="lens above the floor")
    forward_m: float = Field(0.10, ge=-0.5, le=0.5, description="lens ahead of the axle")
    tilt_deg: float = Field(12.0, ge=-30, le=80, description="downwards tilt")
    color: bool = False
    fisheye: bool = False
    fisheye_renders: int | None = Field(
        None,
        ge=1,
        le=4,
        description="pinhole renders a fish-eye frame is made from (None: one per 60 deg; "
        "1: one wide render, the reference renderer)",
    )
    noise_std: float = Field(1.5, ge=0, le=50, description="sensor noise, grey levels")
    shadows: bool = False
    supersample: int = Field(1, ge=1, le=4, description="render at k x the size, then average")
    near_m: float = Field(0.05, gt=0)
    far_m: float = Field(150.0, gt=1)


class PhysicsConfig(_Cfg):
    control_hz: float = Field(V.CONTROL_HZ, gt=0, le=100, description="the thesis: about 6 Hz")
    physics_hz: float = Field(120.0, gt=0, le=2000)
    solver_iterations: int = Field(20, ge=1, le=500)
    gui: bool = False

    @model_validator(mode="after")
    def _divides(self):
        ratio = self.physics_hz / self.control_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"physics_hz ({self.physics_hz}) must be a whole multiple of "
                f"control_hz ({self.control_hz}); the ratio is {ratio:.4f}"
            )
        return self


class TeacherConfig(_Cfg):
    """The teacher that drives like the human with the joystick did (sections 2.6.1, 4.5)."""

    lookahead_m: float = Field(1.0, gt=0.1, le=10)
    slow_speed_mps: float = Field(V.SLOW_SPEED_MPS, gt=0)
    slow_correction_deg: float = Field(
        V.SLOW_CORRECTION_DEG, ge=0, description="slow down above this |correction|"
    )
    max_correction_deg: float = Field(45.0, gt=0, le=180)
    wander_deg: float = Field(3.0, ge=0, le=30, description="std of the human's steering wobble")
    wander_tau_s: float = Field(2.0, gt=0)


class RewardConfig(_Cfg):
    progress_per_m: float = 1.0
    collision_penalty: float = Field(10.0, ge=0)


class RandomizeConfig(_Cfg):
    """What ``reset(seed=...)`` draws from ``np_random`` besides the start pose."""

    lighting: bool = False
    textures: bool = False
    passers_by: bool = False
    texture_variants: int = Field(8, ge=1, le=64)
    start: Literal["route", "anywhere"] = "route"
    start_lateral_m: float = Field(0.15, ge=0, le=1.0)
    start_yaw_deg: float = Field(5.0, ge=0, le=45)


class SerialConfig(_Cfg):
    """The serial backend (``backend="serial"``): the link, the camera and the safety limits
    (ROS 2 ``diff_drive_controller``'s: a command watchdog, velocity and acceleration
    limits)."""

    port: str | None = Field(
        None, description="a device path or a pyserial URL (socket://, loop://)"
    )
    camera: str | None = Field(None, description="an OpenCV source: device index, file or URL")
    codec: str = Field("labmate", description="the base's wire protocol (a registered codec)")
    operator: str = Field(
        "prompt", description="who places the robot at reset: prompt, none, or the emulator's URL"
    )
    baudrate: int = Field(115200, ge=300, le=4_000_000)
    watchdog_s: float = Field(0.5, gt=0, le=10, description="no command this long: stop")
    max_accel_mps2: float = Field(0.5, gt=0, le=10)
    max_yaw_accel_dps2: float = Field(180.0, gt=0, le=3600)
    link_timeout_s: float = Field(0.5, gt=0, le=10, description="no reply this long: link lost")
    reconnect_attempts: int = Field(6, ge=0, le=100)
    backoff_s: float = Field(0.2, gt=0, le=10, description="the first reconnect delay (doubling)")
    max_backoff_s: float = Field(3.0, gt=0, le=60)
    healthy_s: float = Field(
        30.0, gt=0, description="an error after this long without one is a first"
    )
    camera_max_age_s: float = Field(0.5, gt=0, le=10)
    camera_wait_s: float = Field(3.0, gt=0, le=60, description="stopped, waiting for the camera")
    counts_per_rev: int = Field(2000, ge=1, le=1_000_000, description="encoder counts (roboclaw)")


class EnvConfig(_Cfg):
    robot: RobotConfig = RobotConfig()
    camera: CameraConfig = CameraConfig()
    physics: PhysicsConfig = PhysicsConfig()
    teacher: TeacherConfig = TeacherConfig()
    reward: RewardConfig = RewardConfig()
    randomize: RandomizeConfig = RandomizeConfig()
    serial: SerialConfig = SerialConfig()
    laps: int = Field(1, ge=1, le=1000, description="a loop episode ends after this many laps")
    max_action_deg: float = Field(45.0, gt=0, le=180, description="action space bound")

    @classmethod
    def from_overrides(cls, overrides: dict[str, Any] | None = None) -> EnvConfig:
        return build_config(cls, overrides)


def _nest(flat: dict[str, Any]) -> dict[str, Any]:
    """{'camera.fov_deg': 70} -> {'camera': {'fov_deg': 70}} (nested dicts merged)."""
    out: dict[str, Any] = {}
    for key, val in flat.items():
        if isinstance(val, BaseModel):
            val = val.model_dump()
        parts = str(key).split(".")
        d = out
        for part in parts[:-1]:
            d = d.setdefault(part, {})
            if not isinstance(d, dict):
                raise ConfigError(f"config key {key!r}: {part!r} is a value, not a section")
        leaf = parts[-1]
        if isinstance(val, dict) and isinstance(d.get(leaf), dict):
            d[leaf] = {**d[leaf], **_nest(val)}
        elif isinstance(val, dict):
            d[leaf] = _nest(val)
        else:
            d[leaf] = val
    return out


def _keys(model: type[BaseModel], prefix: str = "") -> list[str]:
    out = []
    for name, f in model.model_fields.items():
        ann = f.annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            out.extend(_keys(ann, f"{prefix}{name}."))
        else:
            out.append(f"{prefix}{name}")
    return out


def build_config(model: type[BaseModel], overrides: dict[str, Any] | None):
    """Defaults of ``model`` with ``overrides`` merged in; a clear error for a bad key or value."""
    data = _nest(dict(overrides or {}))
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(p) for p in err["loc"])
        valid = _keys(model)
        if err["type"] == "extra_forbidden":
            close = difflib.get_close_matches(key, valid, n=1, cutoff=0.6)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(
                f"unknown config key {key!r}{hint} (valid keys: {', '.join(valid)})"
            ) from None
        msg = err["msg"].removeprefix("Value error, ")
        raise ConfigError(
            f"config key {key or '(top level)'!r}: {msg}; got {err.get('input')!r}"
        ) from None


def parse_value(text: str) -> Any:
    """A ``key=value`` command-line value: YAML scalars (numbers, booleans, lists)."""
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text

"""The real robot: a :class:`~.base.RobotBackend` over a serial line, with a camera.

``SerialBackend`` drives a differential-drive base through a wire codec (:mod:`.codecs`:
``labmate`` or ``roboclaw``, or one a user registers) on a link opened with pyserial's
``serial_for_url`` (a device path, ``socket://``, ``loop://`` or a pty), and sees through
:class:`~.capture.CaptureCamera`. The env, the agents and the closed-loop driver are the
simulation's; the reading's pose is the base's odometry (``detail["pose_source"]``), not
ground truth.

Lifecycle (as ros2_control's hardware components)
    ``unconfigured`` -> :meth:`configure` (open the link and the camera, set the device's
    watchdog) -> ``inactive`` -> :meth:`activate` (enable the motors) -> ``active`` ->
    :meth:`deactivate` (stop) -> ``inactive``. The first read or write error moves to
    ``error`` and through recovery: the link is closed and opened again with exponential
    back-off, configured and activated again. A second error within ``healthy_s`` of the
    first, or a failed recovery, leaves the backend ``finalized``: it sends nothing more
    (the device's own watchdog stops the base) and every later call raises
    :class:`BackendFinalized`.
Safety (as ROS 2 ``diff_drive_controller``)
    * a command becomes ``v`` and ``omega = radians(heading_correction_deg) / dt_s`` as in the
      simulation, clamped to the robot's speed and yaw-rate limits, then ramped at
      ``max_accel_mps2`` and ``max_yaw_accel_dps2`` from the last speeds sent;
    * NaN or infinite commands are refused before anything is encoded (and the base is
      stopped);
    * a command computed from a frame older than ``watchdog_s`` is not sent: a stop is sent
      instead; a host watchdog thread stops the base when no command has been sent for
      ``watchdog_s``, and the device's watchdog (set at configure) does the same on the
      device if the host goes silent;
    * a bumper (or emergency stop) report is latched: until the next :meth:`reset` (the
      operator placing the robot and re-enabling it) only stops are sent;
    * no valid report for ``link_timeout_s`` is a link loss: the base is stopped, commands
      are blocked, and the link is reconnected with back-off;
    * :meth:`close` (and an exception leaving a ``with`` block, and SIGINT) stop the base
      once; closing twice is harmless;
    * :meth:`stop` (the agent's novelty stop) stops the base and tells the operator why.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import signal
import sys
import threading
import time
import urllib.request
from typing import Any

from shoslif_sim.vocabulary import Command, Pose2D, as_command
from shoslif_sim.worlds.geometry import wrap_angle

from ..config import CameraConfig, RobotConfig, SerialConfig
from .base import Reading, body_speeds
from .capture import CameraError, CaptureCamera
from .codecs import CodecError, LinkTimeout, WheelGeometry, make_codec

log = logging.getLogger("shoslif_sim.serial")

STATES = ("unconfigured", "inactive", "active", "error", "finalized")


class LinkError(OSError):
    """The serial link failed (a read or write error, or the port went away)."""


class BackendFinalized(RuntimeError):
    """The backend gave up after a second error; it sends nothing more."""


class SerialLink:
    """A pyserial port opened with ``serial_for_url``, its errors as :class:`LinkError`.

    Reads, writes and ``close`` hold one lock: the host watchdog's thread sends its stop
    through the same link that a recovery closes, and a port closed under a read in progress
    (pyserial's descriptor gone) would fail with an error that is not a link error and end
    the watchdog's thread.  A ``close`` waits for the read in progress (at most its
    timeout); what comes after it finds the link not open (:class:`LinkError`)."""

    def __init__(self, url: str, baudrate: int = 115200):
        self.url, self.baudrate = str(url), int(baudrate)
        self.port = None
        self.bytes_written = 0
        self._io = threading.RLock()

    def open(self) -> None:
        import serial

        try:
            port = serial.serial_for_url(
                self.url, baudrate=self.baudrate, timeout=0, write_timeout=0.5
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            errno = getattr(exc, "errno", None)
            why = os.strerror(errno) if isinstance(errno, int) else " ".join(str(exc).split())
            raise LinkError(f"{self.url}: cannot open it ({why})") from None
        with self._io:
            self.port = port

    def _port(self):
        if self.port is None:
            raise LinkError(f"{self.url}: not open")
        return self.port

    def write(self, data: bytes) -> None:
        import serial

        with self._io:
            try:
                self._port().write(data)
                self._port().flush()
                self.bytes_written += len(data)
            except (serial.SerialException, OSError) as exc:
                raise LinkError(f"{self.url}: write failed ({exc})") from None

    def read(self, n: int, timeout_s: float) -> bytes:
        import serial

        out = bytearray()
        with self._io:  # the timeout runs from when the link is free
            deadline = time.monotonic() + max(timeout_s, 0.0)
            try:
                port = self._port()
                while len(out) < n:
                    port.timeout = max(deadline - time.monotonic(), 0.0)
                    chunk = port.read(n - len(out))
                    if chunk:
                        out += chunk
                    elif time.monotonic() >= deadline:
                        break
            except (serial.SerialException, OSError) as exc:
                raise LinkError(f"{self.url}: read failed ({exc})") from None
        return bytes(out)

    def read_available(self) -> bytes:
        import serial

        with self._io:
            try:
                port = self._port()
                port.timeout = 0
                n = port.in_waiting
                return port.read(n) if n else b""
            except (serial.SerialException, OSError) as exc:
                raise LinkError(f"{self.url}: read failed ({exc})") from None

    def close(self) -> None:
        with self._io:
            if self.port is not None:
                with contextlib.suppress(Exception):
                    self.port.close()
                self.port = None


class PromptOperator:
    """A person at the robot: asked on the terminal to place it and press Enter."""

    def place(self, pose: Pose2D | None) -> None:
        where = "at the start" if pose is None else f"at x={pose.x_m:.2f} m, y={pose.y_m:.2f} m, "
        where += "" if pose is None else f"heading {math.degrees(pose.yaw_rad):.0f} deg"
        print(f"place the robot {where}, then press Enter", file=sys.stderr, flush=True)
        sys.stdin.readline()

    def tell(self, message: str) -> None:
        print(f"robot: {message}", file=sys.stderr, flush=True)


class NoOperator(PromptOperator):
    """Nobody to ask: the robot is where it is."""

    def place(self, pose: Pose2D | None) -> None:
        return None


class EmulatedOperator(PromptOperator):
    """The device emulator's operator (``emulate``): places the simulated robot over HTTP."""

    def __init__(self, url: str):
        self.url = url.rstrip("/")

    def place(self, pose: Pose2D | None) -> None:
        body = json.dumps(None if pose is None else list(pose.as_tuple())).encode()
        req = urllib.request.Request(f"{self.url}/operator/place", body, method="POST")
        with urllib.request.urlopen(req, timeout=10) as r:
            r.read()


def make_operator(spec: str):
    if spec == "prompt":
        return PromptOperator()
    if spec == "none":
        return NoOperator()
    if spec.startswith(("http://", "https://")):
        return EmulatedOperator(spec)
    raise ValueError(f"serial.operator: expected prompt, none or an http:// URL; got {spec!r}")


class SerialBackend:
    """A robot base on a serial line, with a camera (module docstring)."""

    pose_source = "odometry"  # the readings' pose: dead reckoning, drifting as it does

    def __init__(
        self,
        config: SerialConfig | None = None,
        robot: RobotConfig | None = None,
        camera: CameraConfig | None = None,
        control_hz: float = 6.0,
        *,
        link: Any = None,
        camera_source: Any = None,
        operator: Any = None,
        codec: Any = None,
        install_sigint: bool = True,
    ):
        self.cfg = config or SerialConfig()
        self.robot_cfg = robot or RobotConfig()
        self.camera_cfg = camera or CameraConfig()
        self.control_hz = float(control_hz)
        self.dt_s = 1.0 / self.control_hz
        if link is None and not self.cfg.port:
            raise ValueError("serial.port: the serial backend needs a port (--port)")
        if camera_source is None and not self.cfg.camera:
            raise ValueError("serial.camera: the serial backend needs a camera (--camera)")
        self.geometry = WheelGeometry(
            self.robot_cfg.wheel_base_m, self.robot_cfg.wheel_radius_m, self.cfg.counts_per_rev
        )
        self.codec = codec or make_codec(self.cfg.codec, self.geometry)
        self.link = link or SerialLink(self.cfg.port, self.cfg.baudrate)
        self._camera_source = camera_source
        self.operator = operator or make_operator(self.cfg.operator)
        self.install_sigint = install_sigint
        self.state = "unconfigured"
        self.camera: Any = None
        self._camera_stats: dict = {}
        self.stats = {"commands_sent": 0, "stops_sent": 0, "stale_commands": 0,
                      "watchdog_stops": 0, "refused_non_finite": 0, "bumper_events": 0,
                      "errors": 0, "recoveries": 0, "reconnect_attempts": 0}  # fmt: skip
        self._lock = threading.RLock()
        self._sent = (0.0, 0.0)  # the last speeds sent (v, omega)
        self._moving = False
        self._latched = False
        self._odo_pose: Pose2D | None = None  # the odometry's pose at the last reading
        self._last_send = time.monotonic()
        self._last_frame_t: float | None = None
        self._next_tick = 0.0
        self._t0 = time.monotonic()
        self._last_error_t: float | None = None
        self._watchdog: threading.Thread | None = None
        self._quit = threading.Event()
        self._old_sigint = None

    # ------------------------------------------------------------------ lifecycle
    def configure(self) -> SerialBackend:
        """Open the link and the camera and set the device's watchdog (-> ``inactive``)."""
        self._require("unconfigured", "error")
        self.link.open()
        self.codec.configure(self.link, self.cfg.watchdog_s)
        if self.camera is None:
            src = self._camera_source
            self.camera = src if src is not None and not isinstance(src, str) else CaptureCamera(
                src or self.cfg.camera, self.camera_cfg.height_px, self.camera_cfg.width_px,
                self.camera_cfg.color, self.cfg.camera_max_age_s,
            )  # fmt: skip
        if self._watchdog is None:
            self._watchdog = threading.Thread(target=self._watch, name="watchdog", daemon=True)
            self._watchdog.start()
        if self.install_sigint and threading.current_thread() is threading.main_thread():
            self._old_sigint = signal.signal(signal.SIGINT, self._on_sigint)
            self.install_sigint = False
        self.state = "inactive"
        return self

    def activate(self) -> SerialBackend:
        """Enable the motors (-> ``active``); clears a latched bumper."""
        self._require("inactive")
        with self._lock:
            self.codec.enable(self.link)
            self._latched = False
            self._sent = (0.0, 0.0)
        self.state = "active"
        return self

    def deactivate(self) -> SerialBackend:
        """Stop (-> ``inactive``)."""
        self._require("active")
        self._send_stop()
        self.state = "inactive"
        return self

    def _require(self, *states: str) -> None:
        if self.state == "finalized":
            raise BackendFinalized(
                "the serial backend is finalized after a second error; it sends nothing more"
            )
        if self.state not in states:
            raise RuntimeError(f"serial backend is {self.state}; expected {' or '.join(states)}")

    def _error(self, exc: BaseException) -> None:
        """A read or write error: recover once, finalize on the second (module docstring)."""
        now = time.monotonic()
        self.stats["errors"] += 1
        again = self._last_error_t is not None and now - self._last_error_t < self.cfg.healthy_s
        self._last_error_t = now
        was_active = self.state == "active"
        self.state = "error"
        log.warning("serial backend error: %s", exc)
        if again:
            self._finalize(f"a second error within {self.cfg.healthy_s:g} s: {exc}")
        delay = self.cfg.backoff_s
        for attempt in range(self.cfg.reconnect_attempts):
            self.stats["reconnect_attempts"] += 1
            self.link.close()
            time.sleep(delay)
            delay = min(delay * 2, self.cfg.max_backoff_s)
            try:
                self.configure()
                self.codec.read_state(self.link, self.cfg.link_timeout_s)  # the link is back
                if was_active:
                    self.codec.stop(self.link)
                    self.state = "inactive"
                    self.activate()
                self.stats["recoveries"] += 1
                self._moving, self._sent = False, (0.0, 0.0)
                log.warning("serial backend recovered after %d attempt(s)", attempt + 1)
                return
            except (LinkError, LinkTimeout, CodecError, OSError) as exc2:
                self.state = "error"
                exc = exc2
        self._finalize(f"recovery failed: {exc}")

    def _finalize(self, why: str) -> None:
        self.state = "finalized"
        self.link.close()
        self.operator.tell(f"serial backend finalized ({why}); the device watchdog stops the base")
        raise BackendFinalized(f"serial backend finalized: {why}")

    def _guarded(self, fn, *args):
        """``fn(*args)`` with a link or codec error going through :meth:`_error`."""
        try:
            return fn(*args)
        except (LinkError, LinkTimeout, CodecError) as exc:
            self._error(exc)
            return None

    # ------------------------------------------------------------------ sending
    def _send_stop(self) -> None:
        """A stop, unless the base is already stopped (so that close, an exception and
        SIGINT together send one)."""
        with self._lock:
            if self.state == "finalized" or (not self._moving and self.stats["stops_sent"]):
                return
            self.codec.stop(self.link)
            self.stats["stops_sent"] += 1
            self._moving, self._sent = False, (0.0, 0.0)
            self._last_send = time.monotonic()

    def _send_speeds(self, v: float, omega: float) -> None:
        with self._lock:
            if v == 0.0 and omega == 0.0:
                self._send_stop()
                return
            self.codec.drive(self.link, v, omega)
            self.stats["commands_sent"] += 1
            self._moving, self._sent = True, (v, omega)
            self._last_send = time.monotonic()

    def speeds(self, command: Command, dt_s: float) -> tuple[float, float]:
        """(v, omega) to send for ``command``: the simulation's conversion, clamped to the
        robot's limits, then ramped at the acceleration limits over ``dt_s`` from the last
        speeds sent."""
        v, omega = body_speeds(command, self.robot_cfg, self.dt_s)
        dv = self.cfg.max_accel_mps2 * dt_s
        dw = math.radians(self.cfg.max_yaw_accel_dps2) * dt_s
        v0, w0 = self._sent
        return min(max(v, v0 - dv), v0 + dv), min(max(omega, w0 - dw), w0 + dw)

    def _watch(self) -> None:
        """The host watchdog: no command sent for ``watchdog_s`` while moving -> stop."""
        while not self._quit.wait(min(self.cfg.watchdog_s / 4, 0.1)):
            if self.state != "active" or not self._moving:
                continue
            if time.monotonic() - self._last_send > self.cfg.watchdog_s:
                with contextlib.suppress(LinkError, LinkTimeout, CodecError, BackendFinalized):
                    self.stats["watchdog_stops"] += 1
                    self._send_stop()

    # ------------------------------------------------------------------ RobotBackend
    def reset(self, pose: Pose2D | None = None) -> Reading:
        """The operator places the robot at ``pose`` and re-enables it (a latched bumper is
        cleared); the odometry starts there; then look."""
        if self.state == "unconfigured":
            self.configure()
        self._require("inactive", "active", "error")
        if self.state == "active":
            self._guarded(self._send_stop)
            self.state = "inactive"
        self.operator.place(pose)
        origin = pose or Pose2D(0.0, 0.0, 0.0)
        self._guarded(self.codec.reset_odometry, self.link, origin)
        if self.state == "inactive":
            self._guarded(self.activate)
        self._t0 = time.monotonic()
        self._odo_pose = None  # the odometry starts again at the operator's pose
        time.sleep(self.dt_s)  # a report from after the reset
        self._next_tick = time.monotonic()
        return self._look(time.monotonic() - self.dt_s, collided=False)

    def apply(self, command: Command) -> Reading:
        """One control period of ``command`` (module docstring, Safety), then look."""
        self._require("active", "error")
        try:
            command = as_command(command)
        except ValueError:
            self.stats["refused_non_finite"] += 1
            self._guarded(self._send_stop)
            raise
        now = time.monotonic()
        dt = min(max(now - self._last_send, 0.0), 2 * self.dt_s)
        if self._latched:
            self._guarded(self._send_stop)
        elif self._last_frame_t is not None and now - self._last_frame_t > self.cfg.watchdog_s:
            self.stats["stale_commands"] += 1  # computed from a frame too old to act on
            self._guarded(self._send_stop)
        else:
            self._guarded(self._send_speeds, *self.speeds(command, dt))
        sent_t = time.monotonic()
        self._next_tick = max(self._next_tick + self.dt_s, sent_t)
        time.sleep(max(self._next_tick - time.monotonic(), 0.0))
        return self._look(sent_t, collided=None)

    def _look(self, after_s: float, collided: bool | None) -> Reading:
        state = None
        for _ in range(2):  # once more after a recovered error
            with self._lock:  # a request and its reply are not interleaved with a stop
                state = self._guarded(self.codec.read_state, self.link, self.cfg.link_timeout_s)
            if state is not None:
                break
        if state is None:
            raise BackendFinalized("serial backend: no state from the base after recovery")
        bumped = False
        if state.bumper and not self._latched:
            self._latched, bumped = True, True
            self.stats["bumper_events"] += 1
            self._guarded(self._send_stop)
            self.operator.tell("bumper pressed: stopped until the robot is reset")
        image = self._frame(after_s)
        last = self._odo_pose
        odometry = {}
        if state.pose is not None:
            if last is not None:  # the motion since the last reading with a pose
                dyaw = wrap_angle(state.pose.yaw_rad - last.yaw_rad)
                mid = last.yaw_rad + dyaw / 2  # signed: along the mid heading, as dead reckoning
                dx, dy = state.pose.x_m - last.x_m, state.pose.y_m - last.y_m
                odometry = {"odometry": (dx * math.cos(mid) + dy * math.sin(mid), dyaw)}
            self._odo_pose = state.pose
        return Reading(
            image,
            state.pose,
            bool(bumped if collided is None else collided),
            time.monotonic() - self._t0,
            {"pose_source": "odometry", "v_mps": state.v_mps, "omega_radps": state.omega_radps,
             "latched": self._latched, "device_watchdog": state.watchdog_tripped, **odometry},
        )  # fmt: skip

    def _frame(self, after_s: float):
        deadline = time.monotonic() + self.cfg.camera_wait_s
        while True:
            try:
                t, img = self.camera.frame(after_s, self.dt_s + self.cfg.camera_max_age_s)
                self._last_frame_t = t
                return img
            except CameraError:
                self._guarded(self._send_stop)  # blind: stand still while the camera reopens
                if time.monotonic() >= deadline:
                    raise

    def link_stats(self) -> dict[str, Any]:
        """What the link went through: commands, stops and refusals sent or held back, errors
        and recoveries, the host parser's drops and the camera's reads and reopens."""
        cam = self.camera.stats if self.camera is not None else self._camera_stats
        return {**self.stats, "parser": self.codec.stats.as_dict(), "camera": dict(cam or {})}

    def stop(self, reason: str) -> None:
        """Stop the base now and tell the operator why (the agent's novelty stop)."""
        if self.state in ("active", "error"):
            self._guarded(self._send_stop)
        self.operator.tell(f"stopped: {reason}")

    def _on_sigint(self, signum, frame) -> None:
        with contextlib.suppress(Exception):
            self._send_stop()
        old = self._old_sigint
        if callable(old):
            old(signum, frame)
        else:
            raise KeyboardInterrupt

    def close(self) -> None:
        """Stop the base once, disable it, release the link and the camera; idempotent."""
        if self.state == "closed":
            return
        try:
            if self.state in ("active", "inactive", "error"):
                with contextlib.suppress(LinkError, LinkTimeout, CodecError, OSError):
                    self._send_stop()
                    self.codec.disable(self.link)
        finally:
            self.state = "closed" if self.state != "finalized" else "finalized"
            self._quit.set()
            if self._watchdog is not None:
                self._watchdog.join(timeout=2)
            self.link.close()
            if self.camera is not None:
                self._camera_stats = dict(getattr(self.camera, "stats", {}))
                with contextlib.suppress(Exception):
                    self.camera.close()
                self.camera = None
            if self._old_sigint is not None:
                with contextlib.suppress(ValueError):
                    signal.signal(signal.SIGINT, self._old_sigint)
                self._old_sigint = None
            if self.state == "finalized":
                self.state = "closed"

    def __enter__(self) -> SerialBackend:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

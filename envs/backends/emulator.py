"""The device emulator: the simulated Labmate-like robot behind a serial line and a camera.

``DeviceEmulator(world, codec)`` opens a pseudo-terminal and speaks the codec's device side on
it (:mod:`.codecs`), as the base's motor controller would; the robot it drives is the
PyBullet simulation (:class:`~.pybullet_backend.PyBulletBackend`) of the world. The camera is
served as an MJPEG stream over HTTP on 127.0.0.1, a form OpenCV's ``VideoCapture`` reads. With
it, :class:`~.serial_backend.SerialBackend` runs the whole closed loop through the real serial
and capture code, and nothing about the host side knows it is a simulation.

The device (:class:`EmulatedDevice`)
    Runs its own control loop at ``control_hz`` on the wall clock: each period it applies the
    last wheel speeds commanded (zero when disabled, latched by the bumper, or when no valid
    command arrived within the device watchdog's timeout), steps the simulation one period,
    and renders the camera. The encoders are the simulated wheels' joint angles; the
    ``labmate`` device integrates them into its odometry on board, a ``roboclaw`` reports
    the counts. A contact with a wall is the bumper: the motors stop and stay stopped until
    the host enables them again.
The operator
    ``POST /operator/place`` with a JSON ``[x_m, y_m, yaw_rad]`` (or ``null``: the route's
    start) places the simulated robot there at rest, as the person at a real robot would
    before an episode (:class:`~.serial_backend.EmulatedOperator`).
Faults (:class:`Faults`)
    Frames either way are dropped, delayed, corrupted (a bit flipped) or truncated with the
    given probabilities, from a seeded generator; ``pull_cable(seconds)`` (or ``POST
    /fault/pull`` with ``{"seconds": s}``) silences the line both ways, and ``POST
    /fault/camera`` stops the camera stream for a while. Every injected fault is counted
    (``GET /status``).
"""

from __future__ import annotations

import contextlib
import heapq
import json
import math
import os
import queue
import select
import threading
import time
import tty
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import numpy as np

from shoslif_sim.vocabulary import Command, Pose2D

from ..config import EnvConfig
from .codecs import DeviceState, Request, WheelGeometry, make_codec

JPEG_QUALITY = 95


@dataclass
class Faults:
    """Fault probabilities per frame (either way), the delay of a delayed frame, the seed."""

    drop: float = 0.0
    delay: float = 0.0
    corrupt: float = 0.0
    truncate: float = 0.0
    delay_s: float = 0.3
    seed: int = 0
    injected: dict[str, int] = field(
        default_factory=lambda: {
            "dropped": 0,
            "delayed": 0,
            "corrupted": 0,
            "truncated": 0,
            "pulled_s": 0,
        }  # fmt: skip
    )

    def __post_init__(self):
        for k in ("drop", "delay", "corrupt", "truncate"):
            v = getattr(self, k)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"fault {k}: a probability in [0, 1]; got {v}")
        self.rng = np.random.default_rng(self.seed)

    def apply(self, data: bytes) -> tuple[bytes, bool]:
        """(the frame as it goes on the wire, whether it is delayed)."""
        r = self.rng
        if not data:
            return data, False
        if r.random() < self.drop:
            self.injected["dropped"] += 1
            return b"", False
        if r.random() < self.corrupt:
            b = bytearray(data)
            b[int(r.integers(len(b)))] ^= 1 << int(r.integers(8))
            data = bytes(b)
            self.injected["corrupted"] += 1
        if r.random() < self.truncate:
            data = data[: int(r.integers(len(data)))]
            self.injected["truncated"] += 1
        if r.random() < self.delay:
            self.injected["delayed"] += 1
            return data, True
        return data, False


class EmulatedDevice:
    """The base's motor controller, driving the simulated robot (module docstring)."""

    def __init__(self, sim, geometry: WheelGeometry, control_hz: float, enabled: bool = False):
        self.sim, self.geometry = sim, geometry
        self.dt_s = 1.0 / float(control_hz)
        self.enabled = bool(enabled)  # a RoboClaw has no enable: it drives when commanded
        self.bumper = False
        self.watchdog_s = 0.0
        self.watchdog_tripped = False
        self.setpoint = (0.0, 0.0)  # v, omega
        self.last_command_t = time.monotonic()
        self.t0 = time.monotonic()
        self.speeds = (0.0, 0.0)
        self.counts = {"requests": 0, "velocity": 0, "stop": 0, "watchdog_trips": 0,
                       "bumper_events": 0}  # fmt: skip
        self.place(None)

    # -------------------------------------------------------------- the operator
    def place(self, pose: Pose2D | None) -> None:
        """The robot at ``pose`` (default: the route's start), at rest; encoders at zero."""
        self.sim.reset(pose)
        self.setpoint, self.speeds = (0.0, 0.0), (0.0, 0.0)
        self._angles0 = self._wheel_angles()
        self._odom = pose or self.sim.layout.start
        self._last_counts = (0, 0)

    def _wheel_angles(self) -> tuple[float, float]:
        import pybullet as p

        sim = self.sim
        return tuple(  # type: ignore[return-value]
            p.getJointState(sim.robot, j, physicsClientId=sim.client)[0] for j in sim.wheels
        )

    def encoder_counts(self) -> tuple[int, int]:
        a = self._wheel_angles()
        cpr = self.geometry.counts_per_rev
        return tuple(  # type: ignore[return-value]
            int(round((x - x0) / (2 * math.pi) * cpr)) for x, x0 in zip(a, self._angles0)
        )

    # -------------------------------------------------------------- requests
    def handle(self, req: Request) -> None:
        self.counts["requests"] += 1
        kind, v = req.kind, req.values
        if kind == "velocity":
            if "left_cps" in v:  # roboclaw: wheel speeds in counts per second
                speed = self.geometry.body_speeds(v["left_cps"], v["right_cps"])
            else:
                speed = (v["v_mps"], v["omega_radps"])
            self.setpoint = speed
            self.counts["velocity" if speed != (0.0, 0.0) else "stop"] += 1
        elif kind == "stop":
            self.setpoint = (0.0, 0.0)
            self.counts["stop"] += 1
        elif kind == "enable":
            self.enabled, self.bumper = True, False
        elif kind == "disable":
            self.enabled, self.setpoint = False, (0.0, 0.0)
        elif kind == "watchdog":
            self.watchdog_s = float(v["timeout_s"])
        elif kind == "reset_odometry":
            self._odom = v.get("pose", self.sim.pose())
            self._angles0 = self._wheel_angles()
            self._last_counts = (0, 0)
        if kind in ("velocity", "stop"):
            self.last_command_t = time.monotonic()
            self.watchdog_tripped = False

    # -------------------------------------------------------------- the control period
    def tick(self) -> np.ndarray:
        """One control period of the simulation at the commanded speeds; the camera image."""
        now = time.monotonic()
        if self.watchdog_s > 0 and now - self.last_command_t > self.watchdog_s:
            if self.setpoint != (0.0, 0.0):
                self.counts["watchdog_trips"] += 1
            self.setpoint, self.watchdog_tripped = (0.0, 0.0), True
        v, omega = self.setpoint if self.enabled and not self.bumper else (0.0, 0.0)
        reading = self.sim.apply(Command(math.degrees(omega * self.dt_s), max(v, 0.0)))
        if reading.collided and not self.bumper:
            self.bumper = True
            self.counts["bumper_events"] += 1
            self.setpoint = (0.0, 0.0)
        self.speeds = self.sim.base_speed()
        self._integrate()
        return reading.image

    def _integrate(self) -> None:
        left, right = self.encoder_counts()
        dl, dr = left - self._last_counts[0], right - self._last_counts[1]
        self._last_counts = (left, right)
        self._odom = self.geometry.advance(self._odom, dl, dr)[0]

    def state(self) -> DeviceState:
        return DeviceState(time.monotonic() - self.t0, self._odom, self.speeds[0], self.speeds[1],
                           self.enabled and not self.bumper, self.bumper,
                           self.watchdog_tripped)  # fmt: skip


class _Stream:
    """The newest JPEG frame, and a condition to wait for the next one."""

    def __init__(self):
        self.cond = threading.Condition()
        self.jpeg: bytes | None = None
        self.seq = 0
        self.paused_until = 0.0

    def publish(self, image: np.ndarray) -> None:
        import cv2

        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        if not ok:
            return
        with self.cond:
            self.jpeg, self.seq = buf.tobytes(), self.seq + 1
            self.cond.notify_all()


def _handler(emu: DeviceEmulator):
    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *args):  # quiet
            return

        def _json(self, code: int, obj: Any) -> None:
            body = json.dumps(obj).encode()
            self.send_response(code)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def _body(self) -> Any:
            n = int(self.headers.get("Content-Length") or 0)
            return json.loads(self.rfile.read(min(n, 4096)) or b"null")

        def do_GET(self):
            if self.path.startswith("/stream.mjpg"):
                return self._stream()
            if self.path.startswith("/status"):
                return self._json(200, emu.status())
            self._json(404, {"error": "no such path"})

        def _stream(self):
            s = emu.stream
            self.send_response(200)
            self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
            self.end_headers()
            seen = 0
            try:
                while not emu.stopped.is_set():
                    with s.cond:
                        s.cond.wait_for(lambda n=seen: s.seq != n or emu.stopped.is_set(), 1.0)
                        jpeg, seen = s.jpeg, s.seq
                    if jpeg is None or time.monotonic() < s.paused_until:
                        if time.monotonic() < s.paused_until:
                            return  # the camera is unplugged: the stream ends
                        continue
                    self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\n")
                    self.wfile.write(f"Content-Length: {len(jpeg)}\r\n\r\n".encode())
                    self.wfile.write(jpeg + b"\r\n")
                    self.wfile.flush()
            except (BrokenPipeError, ConnectionResetError):
                return

        def do_POST(self):
            try:
                body = self._body()
            except (ValueError, UnicodeDecodeError):
                return self._json(400, {"error": "expected JSON"})
            if self.path.startswith("/operator/place"):
                pose = None
                if body is not None:
                    try:
                        x, y, yaw = (float(v) for v in body)
                        pose = Pose2D(x, y, yaw)
                    except (TypeError, ValueError):
                        return self._json(400, {"error": "expected [x_m, y_m, yaw_rad] or null"})
                done = threading.Event()
                emu.requests.put(("place", pose, done))
                done.wait(10)
                return self._json(200, {"placed": None if pose is None else list(pose.as_tuple())})
            if self.path.startswith("/fault/pull"):
                emu.pull_cable(float((body or {}).get("seconds", 1.0)))
                return self._json(200, {"pulled": True})
            if self.path.startswith("/fault/camera"):
                emu.stream.paused_until = time.monotonic() + float(
                    (body or {}).get("seconds", 1.0)
                )
                return self._json(200, {"camera": "off"})
            self._json(404, {"error": "no such path"})

    return Handler


class DeviceEmulator:
    """A pty speaking ``codec`` and an MJPEG camera on 127.0.0.1, driving the simulated
    robot of ``world`` (module docstring). ``start()`` serves in a thread; ``serve()`` in
    the calling thread until ``close()``."""

    def __init__(
        self,
        world,
        codec: str = "labmate",
        config: dict | EnvConfig | None = None,
        faults: Faults | None = None,
        http_port: int = 0,
    ):
        from .pybullet_backend import PyBulletBackend

        cfg = config if isinstance(config, EnvConfig) else EnvConfig.from_overrides(config or {})
        self.config = cfg
        self.sim = PyBulletBackend(world, cfg.robot, cfg.camera, cfg.physics)
        self.geometry = WheelGeometry(cfg.robot.wheel_base_m, cfg.robot.wheel_radius_m,
                                      cfg.serial.counts_per_rev)  # fmt: skip
        self.codec = make_codec(codec, self.geometry)
        self.faults = faults or Faults()
        self.device = EmulatedDevice(self.sim, self.geometry, cfg.physics.control_hz,
                                     enabled=codec == "roboclaw")  # fmt: skip
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.port = os.ttyname(self.slave)
        self.stream = _Stream()
        self.stopped = threading.Event()
        self.requests: queue.Queue = queue.Queue()
        self._pulled_until = 0.0
        self._delayed: list[tuple[float, int, bytes]] = []  # to the host, and to the device
        self._delayed_in: list[tuple[float, int, bytes]] = []
        self._n = 0
        self.server = ThreadingHTTPServer(("127.0.0.1", int(http_port)), _handler(self))
        self.server.daemon_threads = True
        host, port = self.server.server_address[:2]
        self.url = f"http://{host}:{port}"
        self.camera_url = f"{self.url}/stream.mjpg"
        self._http = threading.Thread(target=self.server.serve_forever, daemon=True)
        self._http.start()
        self._thread: threading.Thread | None = None
        self.stream.publish(self.sim.render_camera())

    def status(self) -> dict[str, Any]:
        return {"port": self.port, "camera": self.camera_url, "device": dict(self.device.counts),
                "parser": self.codec.stats.as_dict(), "faults": dict(self.faults.injected),
                "enabled": self.device.enabled, "bumper": self.device.bumper,
                "setpoint": list(self.device.setpoint)}  # fmt: skip

    def pull_cable(self, seconds: float) -> None:
        """Silence the line both ways for ``seconds``."""
        self._pulled_until = time.monotonic() + float(seconds)
        self.faults.injected["pulled_s"] += int(math.ceil(seconds))

    def _pulled(self) -> bool:
        return time.monotonic() < self._pulled_until

    def _send(self, data: bytes) -> None:
        if not data or self._pulled():
            return
        data, delayed = self.faults.apply(data)
        if delayed:
            self._n += 1
            heapq.heappush(self._delayed, (time.monotonic() + self.faults.delay_s, self._n, data))
            return
        self._write(data)

    def _write(self, data: bytes) -> None:
        with contextlib.suppress(BlockingIOError, OSError):
            os.write(self.master, data)

    def _receive(self, data: bytes) -> None:
        if self._pulled():
            return
        data, delayed = self.faults.apply(data)
        if delayed:  # it reaches the device later
            self._n += 1
            heapq.heappush(
                self._delayed_in, (time.monotonic() + self.faults.delay_s, self._n, data)
            )
            return
        self._feed(data)

    def _feed(self, data: bytes) -> None:
        for req in self.codec.feed(data):
            self.device.handle(req)
            self._send(self.codec.reply(req, self.device))

    def serve(self) -> None:
        dt = self.device.dt_s
        next_tick = time.monotonic() + dt
        while not self.stopped.is_set():
            while not self.requests.empty():
                what, pose, done = self.requests.get()
                if what == "place":
                    self.device.place(pose)
                    next_tick = time.monotonic() + dt
                done.set()
            now = time.monotonic()
            while self._delayed and self._delayed[0][0] <= now:
                self._write(heapq.heappop(self._delayed)[2])
            while self._delayed_in and self._delayed_in[0][0] <= now:
                self._feed(heapq.heappop(self._delayed_in)[2])
            wait = max(min(next_tick - now, 0.02), 0.0)
            r, _, _ = select.select([self.master], [], [], wait)
            if r:
                try:
                    data = os.read(self.master, 4096)
                except (BlockingIOError, OSError):
                    data = b""
                if data:
                    self._receive(data)
            if time.monotonic() >= next_tick:
                self.stream.publish(self.device.tick())
                self._send(self.codec.report(self.device))
                next_tick += dt
                if time.monotonic() > next_tick + dt:  # fell behind: keep the period
                    next_tick = time.monotonic() + dt

    def start(self) -> DeviceEmulator:
        self._thread = threading.Thread(target=self.serve, name="emulator", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self.stopped.set()
        with self.stream.cond:
            self.stream.cond.notify_all()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5)
        self.server.shutdown()
        self.server.server_close()
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)
        self.sim.close()

    def __enter__(self) -> DeviceEmulator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

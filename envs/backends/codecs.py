"""Wire codecs of the serial backend: how a base's motor controller is spoken to.

A codec has two sides. The host side (:class:`HostCodec`) is what
:class:`~shoslif_sim.envs.backends.serial_backend.SerialBackend` uses: set the device's
command watchdog, enable and disable the motors, send wheel speeds, stop, reset the
odometry, and read the device's state (:class:`DeviceState`). The device side
(:class:`DeviceCodec`) is what the emulator (:mod:`.emulator`) uses: parse the host's bytes
into :class:`Request` objects and answer them. Both sides parse a byte stream with a
resynchronising parser that drops and counts corrupted and truncated frames
(:class:`ParserStats`); nothing is acted on unless its checksum matches.

Codecs are registered by name (:func:`register_codec`), so a user adds their base's protocol
without touching the backend. Two are built in; their wire formats are in ``docs/serial.md``:

``labmate``
    The project's own packet protocol for a Labmate-like base. No public record of TRC's own
    Labmate wire protocol was found, so this one is ours. A frame is
    ``A5 5A | LEN | CMD | PAYLOAD | CRC``: LEN counts CMD and PAYLOAD (1 to 64 bytes), the
    CRC is CRC-16/CCITT-FALSE (polynomial 0x1021, initial value 0xFFFF, as
    ``binascii.crc_hqx(data, 0xFFFF)``) over LEN, CMD and PAYLOAD, big-endian. Numbers are
    big-endian. The device streams an odometry and status report every control period.
``roboclaw``
    Basicmicro RoboClaw packet serial: ``ADDRESS | CMD | DATA | CRC`` with CRC-16/XMODEM
    (polynomial 0x1021, initial value 0) over every byte before it; a write is answered
    with ``FF``; a read is answered with its data and a CRC over the request's address and
    command and the reply's data. Speeds are encoder counts per second, signed 32-bit
    (command 37, M1 and M2 with signed speed). The device-side serial timeout (command 14,
    tenths of a second) stops the motors when no valid packet arrives in time. Odometry
    is integrated on the host from the encoder counts (commands 16 and 17); the bumper is
    wired to the controller's E-stop input, latching, and read from the status word
    (command 90, bit 0x0004 as in the RoboClaw user manual, rev. 5.6); command 200
    clears the latch.
"""

from __future__ import annotations

import binascii
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from shoslif_sim.vocabulary import Pose2D

MAX_PAYLOAD = 63


class CodecError(ValueError):
    """A reply that is not what the request asked for (a wrong ack, a CRC mismatch)."""


class LinkTimeout(OSError):
    """No (valid) reply within the time allowed."""


def crc_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (check value of ``b"123456789"``: 0x29B1)."""
    return binascii.crc_hqx(data, 0xFFFF)


def crc_xmodem(data: bytes) -> int:
    """CRC-16/XMODEM, RoboClaw's (check value of ``b"123456789"``: 0x31C3)."""
    return binascii.crc_hqx(data, 0)


@dataclass
class ParserStats:
    """What a parser threw away: frames with a bad checksum, a bad length or an unknown
    command or size, and the bytes skipped while looking for the next frame."""

    frames: int = 0
    crc_errors: int = 0
    malformed: int = 0
    skipped_bytes: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass
class Request:
    """One thing the host asked the device, as the device side parsed it."""

    kind: str  # velocity, stop, enable, disable, watchdog, reset_odometry, read_*
    values: dict[str, Any] = field(default_factory=dict)
    raw: bytes = b""


@dataclass
class DeviceState:
    """The device's report: its odometry (on the device for labmate, from the encoders on
    the host for roboclaw), speeds and flags."""

    t_s: float
    pose: Pose2D
    v_mps: float
    omega_radps: float
    enabled: bool
    bumper: bool
    watchdog_tripped: bool


class Link(Protocol):
    """What a codec needs of a serial link (see :class:`.serial_backend.SerialLink`)."""

    def write(self, data: bytes) -> None: ...
    def read(self, n: int, timeout_s: float) -> bytes: ...
    def read_available(self) -> bytes: ...


class DeviceModel(Protocol):
    """What a device-side codec answers from (the emulator's device)."""

    def state(self) -> DeviceState: ...
    def encoder_counts(self) -> tuple[int, int]: ...


class HostCodec(Protocol):
    name: str

    def configure(self, link: Link, watchdog_s: float) -> None: ...
    def enable(self, link: Link) -> None: ...
    def disable(self, link: Link) -> None: ...
    def drive(self, link: Link, v_mps: float, omega_radps: float) -> None: ...
    def stop(self, link: Link) -> None: ...
    def reset_odometry(self, link: Link, pose: Pose2D) -> None: ...
    def read_state(self, link: Link, timeout_s: float) -> DeviceState: ...


class DeviceCodec(Protocol):
    stats: ParserStats

    def feed(self, data: bytes) -> list[Request]: ...
    def reply(self, request: Request, device: DeviceModel) -> bytes: ...
    def report(self, device: DeviceModel) -> bytes: ...


def _finite(*values: float) -> None:
    """NaN and infinite numbers are never encoded."""
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"refusing to encode non-finite values {values}")


def _clamp_int(v: float, bits: int) -> int:
    hi = (1 << (bits - 1)) - 1
    return int(round(max(-hi, min(hi, v))))  # clamped first: a huge finite value saturates


# ====================================================================== labmate
SYNC = b"\xa5\x5a"
# command id: (name, payload struct); host to device below 0x80, device to host from 0x80
LABMATE = {
    0x01: ("velocity", ">hh"),  # v mm/s, omega mrad/s
    0x02: ("stop", ""),
    0x03: ("enable", ""),  # motors on; clears a latched bumper
    0x04: ("disable", ""),
    0x05: ("watchdog", ">H"),  # ms; 0 turns it off
    0x06: ("reset_odometry", ">iii"),  # x mm, y mm, yaw microradians
    0x81: ("report", ">Iiiihhb"),  # t ms, x mm, y mm, yaw urad, v mm/s, omega mrad/s, flags
    0x82: ("ack", ">B"),
}
LABMATE_IDS = {name: cid for cid, (name, _) in LABMATE.items()}
FLAG_ENABLED, FLAG_BUMPER, FLAG_WATCHDOG = 0x01, 0x02, 0x04


def labmate_frame(cmd: int, payload: bytes = b"") -> bytes:
    body = bytes([1 + len(payload), cmd]) + payload
    return SYNC + body + struct.pack(">H", crc_ccitt_false(body))


class LabmateParser:
    """The resynchronising frame parser of the labmate protocol (either side)."""

    def __init__(self):
        self.buf = bytearray()
        self.stats = ParserStats()

    def feed(self, data: bytes) -> list[tuple[str, tuple, bytes]]:
        """(name, values, raw frame) for every whole, valid frame in the stream so far."""
        self.buf += data
        out = []
        while True:
            i = self.buf.find(SYNC)
            if i < 0:  # keep a last A5 that may start a frame
                keep = 1 if self.buf[-1:] == SYNC[:1] else 0
                self.stats.skipped_bytes += len(self.buf) - keep
                del self.buf[: len(self.buf) - keep]
                return out
            if i:
                self.stats.skipped_bytes += i
                del self.buf[:i]
            if len(self.buf) < 3:
                return out
            n = self.buf[2]
            if not 1 <= n <= MAX_PAYLOAD + 1:
                self.stats.malformed += 1
                del self.buf[:1]
                continue
            if len(self.buf) < 3 + n + 2:
                return out
            body = bytes(self.buf[2 : 3 + n])
            (crc,) = struct.unpack(">H", self.buf[3 + n : 5 + n])
            if crc != crc_ccitt_false(body):
                self.stats.crc_errors += 1
                del self.buf[:1]  # resynchronise on the next sync
                continue
            raw = bytes(self.buf[: 5 + n])
            del self.buf[: 5 + n]
            spec = LABMATE.get(body[1])
            if spec is None or struct.calcsize(spec[1] or "") != n - 1:
                self.stats.malformed += 1
                continue
            self.stats.frames += 1
            out.append((spec[0], struct.unpack(spec[1], body[2:]) if spec[1] else (), raw))


class LabmateCodec:
    """The ``labmate`` protocol (module docstring; ``docs/serial.md``)."""

    name = "labmate"

    def __init__(self, geometry: WheelGeometry | None = None):  # odometry is on the device
        self.parser = LabmateParser()
        self.stats = self.parser.stats

    # -------------------------------------------------------------- host side
    def _send(self, link: Link, name: str, *values) -> None:
        cid = LABMATE_IDS[name]
        fmt = LABMATE[cid][1]
        link.write(labmate_frame(cid, struct.pack(fmt, *values) if fmt else b""))

    def configure(self, link: Link, watchdog_s: float) -> None:
        _finite(watchdog_s)
        self._send(link, "watchdog", int(min(max(watchdog_s, 0.0), 65.535) * 1000))

    def enable(self, link: Link) -> None:
        self._send(link, "enable")

    def disable(self, link: Link) -> None:
        self._send(link, "disable")

    def drive(self, link: Link, v_mps: float, omega_radps: float) -> None:
        _finite(v_mps, omega_radps)
        self._send(
            link, "velocity", _clamp_int(v_mps * 1000, 16), _clamp_int(omega_radps * 1000, 16)
        )

    def stop(self, link: Link) -> None:
        self._send(link, "stop")

    def reset_odometry(self, link: Link, pose: Pose2D) -> None:
        _finite(pose.x_m, pose.y_m, pose.yaw_rad)
        x, y = _clamp_int(pose.x_m * 1000, 32), _clamp_int(pose.y_m * 1000, 32)
        self._send(link, "reset_odometry", x, y, _clamp_int(pose.yaw_rad * 1e6, 32))

    def read_state(self, link: Link, timeout_s: float) -> DeviceState:
        """The newest report the device streamed (waiting up to ``timeout_s`` for one)."""
        import time

        deadline = time.monotonic() + timeout_s
        newest, chunk = None, link.read_available()
        while True:
            for name, v, _ in self.parser.feed(chunk):
                if name == "report":
                    newest = _labmate_state(v)
            if newest is not None:
                return newest
            left = deadline - time.monotonic()
            if left <= 0:
                raise LinkTimeout(f"no report from the labmate base within {timeout_s:.2f} s")
            chunk = link.read(1, min(left, 0.05)) + link.read_available()

    # -------------------------------------------------------------- device side
    def feed(self, data: bytes) -> list[Request]:
        reqs = []
        for name, v, raw in self.parser.feed(data):
            if name == "velocity":
                reqs.append(Request(name, {"v_mps": v[0] / 1000, "omega_radps": v[1] / 1000}, raw))
            elif name == "watchdog":
                reqs.append(Request(name, {"timeout_s": v[0] / 1000}, raw))
            elif name == "reset_odometry":
                reqs.append(
                    Request(name, {"pose": Pose2D(v[0] / 1000, v[1] / 1000, v[2] / 1e6)}, raw)
                )
            elif name in ("stop", "enable", "disable"):
                reqs.append(Request(name, {}, raw))
            else:  # a device-to-host frame sent to the device
                self.stats.malformed += 1
        return reqs

    def reply(self, request: Request, device: DeviceModel) -> bytes:
        return labmate_frame(LABMATE_IDS["ack"], bytes([request.raw[3]]))

    def report(self, device: DeviceModel) -> bytes:
        s = device.state()
        flags = (
            (FLAG_ENABLED * s.enabled)
            | (FLAG_BUMPER * s.bumper)
            | (FLAG_WATCHDOG * s.watchdog_tripped)
        )
        payload = struct.pack(
            ">Iiiihhb",
            int(s.t_s * 1000) & 0xFFFFFFFF,
            _clamp_int(s.pose.x_m * 1000, 32),
            _clamp_int(s.pose.y_m * 1000, 32),
            _clamp_int(math.remainder(s.pose.yaw_rad, 2 * math.pi) * 1e6, 32),
            _clamp_int(s.v_mps * 1000, 16),
            _clamp_int(s.omega_radps * 1000, 16),
            flags,
        )
        return labmate_frame(LABMATE_IDS["report"], payload)


def _labmate_state(v: tuple) -> DeviceState:
    t, x, y, yaw, vel, om, flags = v
    return DeviceState(t / 1000, Pose2D(x / 1000, y / 1000, yaw / 1e6), vel / 1000, om / 1000,
                       bool(flags & FLAG_ENABLED), bool(flags & FLAG_BUMPER),
                       bool(flags & FLAG_WATCHDOG))  # fmt: skip


# ====================================================================== roboclaw
ROBOCLAW_ADDRESS = 0x80
RC_SET_TIMEOUT, RC_GET_M1_ENC, RC_GET_M2_ENC, RC_RESET_ENC = 14, 16, 17, 20
RC_MIXED_SPEED, RC_GET_STATUS, RC_RESET_ESTOP = 37, 90, 200
RC_ESTOP = 0x0004
# command: (request name, request data struct, reply data struct or None for an ack)
ROBOCLAW = {
    RC_SET_TIMEOUT: ("watchdog", ">B", None),
    RC_GET_M1_ENC: ("read_m1", "", ">IB"),
    RC_GET_M2_ENC: ("read_m2", "", ">IB"),
    RC_RESET_ENC: ("reset_odometry", "", None),
    RC_MIXED_SPEED: ("velocity", ">ii", None),
    RC_GET_STATUS: ("read_status", "", ">I"),
    RC_RESET_ESTOP: ("enable", "", None),
}
ACK = 0xFF


@dataclass
class WheelGeometry:
    """What turns body speeds into encoder counts and back (host and emulator must agree)."""

    wheel_base_m: float = 0.60
    wheel_radius_m: float = 0.10
    counts_per_rev: int = 2000

    @property
    def m_per_count(self) -> float:
        return 2 * math.pi * self.wheel_radius_m / self.counts_per_rev

    def wheel_counts_per_s(self, v_mps: float, omega_radps: float) -> tuple[float, float]:
        """The left and right wheels' speeds, in counts per second, of body speeds."""
        half = omega_radps * self.wheel_base_m / 2
        return (v_mps - half) / self.m_per_count, (v_mps + half) / self.m_per_count

    def body_speeds(self, left_cps: float, right_cps: float) -> tuple[float, float]:
        """(v, omega) of the wheels' speeds in counts per second."""
        left, right = left_cps * self.m_per_count, right_cps * self.m_per_count
        return (left + right) / 2, (right - left) / self.wheel_base_m

    def advance(self, pose: Pose2D, d_left: int, d_right: int) -> tuple[Pose2D, float, float]:
        """Dead reckoning: (the pose after the wheels turned ``d_left`` and ``d_right``
        counts, the distance and the turn), the arc taken at its mid heading."""
        dl, dr = d_left * self.m_per_count, d_right * self.m_per_count
        ds, dth = (dl + dr) / 2, (dr - dl) / self.wheel_base_m
        mid = pose.yaw_rad + dth / 2
        moved = Pose2D(pose.x_m + ds * math.cos(mid), pose.y_m + ds * math.sin(mid),
                       pose.yaw_rad + dth)  # fmt: skip
        return moved, ds, dth


class RoboClawCodec:
    """The ``roboclaw`` packet serial protocol (module docstring; ``docs/serial.md``).
    M1 is the left wheel, M2 the right; positive counts move the robot forward."""

    name = "roboclaw"

    def __init__(self, geometry: WheelGeometry | None = None, address: int = ROBOCLAW_ADDRESS,
                 clock: Callable[[], float] | None = None):  # fmt: skip
        import time

        self.geometry = geometry or WheelGeometry()
        self.address = int(address)
        self.clock = clock or time.monotonic
        self.stats = ParserStats()
        self.buf = bytearray()
        self._origin: Pose2D | None = None
        self._last: tuple[int, int, float] | None = None
        self._pose = Pose2D(0.0, 0.0, 0.0)
        self._t0 = self.clock()
        self._speed = (0.0, 0.0)
        self._enabled = False

    # -------------------------------------------------------------- host side
    RETRIES = 3  # a garbled or missing reply is asked again (as Basicmicro's drivers do)

    def _write(self, link: Link, cmd: int, data: bytes = b"", timeout_s: float = 0.2) -> None:
        pkt = bytes([self.address, cmd]) + data
        pkt += struct.pack(">H", crc_xmodem(pkt))
        for _ in range(self.RETRIES + 1):
            link.read_available()  # a late reply to an earlier request is not this one's
            link.write(pkt)
            ack = link.read(1, timeout_s)
            if ack and ack[0] == ACK:
                return
            self.stats.malformed += 1
            link.read_available()  # whatever is left of a garbled reply
        if not ack:
            raise LinkTimeout(f"roboclaw: no ack to command {cmd}")
        raise CodecError(f"roboclaw: command {cmd} answered {ack[0]:#04x}, not an ack")

    def _read(self, link: Link, cmd: int, fmt: str, timeout_s: float = 0.2) -> tuple:
        pkt = bytes([self.address, cmd])
        n = struct.calcsize(fmt) + 2
        for _ in range(self.RETRIES + 1):
            link.read_available()
            link.write(pkt)
            data = link.read(n, timeout_s)
            if len(data) == n:
                body, (crc,) = data[:-2], struct.unpack(">H", data[-2:])
                if crc == crc_xmodem(pkt + body):
                    return struct.unpack(fmt, body)
                self.stats.crc_errors += 1
            else:
                self.stats.malformed += 1
            link.read_available()
        if len(data) < n:
            raise LinkTimeout(f"roboclaw: {len(data)} of {n} bytes in reply to command {cmd}")
        raise CodecError(f"roboclaw: reply to command {cmd} fails its CRC")

    def configure(self, link: Link, watchdog_s: float) -> None:
        _finite(watchdog_s)
        link.read_available()  # whatever an earlier session left in the line
        self._write(link, RC_SET_TIMEOUT, bytes([int(min(max(round(watchdog_s * 10), 1), 255))]))

    def enable(self, link: Link) -> None:
        self._write(link, RC_RESET_ESTOP)
        self._enabled = True

    def disable(self, link: Link) -> None:
        self._enabled = False  # a RoboClaw has no disable: the host's stop is the last word

    def _counts_per_s(self, v_mps: float, omega_radps: float) -> tuple[int, int]:
        left, right = self.geometry.wheel_counts_per_s(v_mps, omega_radps)
        return _clamp_int(left, 32), _clamp_int(right, 32)

    def drive(self, link: Link, v_mps: float, omega_radps: float) -> None:
        _finite(v_mps, omega_radps)
        self._write(
            link, RC_MIXED_SPEED, struct.pack(">ii", *self._counts_per_s(v_mps, omega_radps))
        )

    def stop(self, link: Link) -> None:
        self._write(link, RC_MIXED_SPEED, struct.pack(">ii", 0, 0))

    def reset_odometry(self, link: Link, pose: Pose2D) -> None:
        _finite(pose.x_m, pose.y_m, pose.yaw_rad)
        self._write(link, RC_RESET_ENC)
        self._origin, self._pose, self._last = pose, pose, None
        self._t0 = self.clock()

    def read_state(self, link: Link, timeout_s: float) -> DeviceState:
        """Encoder counts and status read now; the odometry integrated from the counts."""
        m1, _ = self._read(link, RC_GET_M1_ENC, ">IB", timeout_s)
        m2, _ = self._read(link, RC_GET_M2_ENC, ">IB", timeout_s)
        (status,) = self._read(link, RC_GET_STATUS, ">I", timeout_s)
        now = self.clock()
        left, right = _signed32(m1), _signed32(m2)
        if self._last is not None:
            self._pose, ds, dth = self.geometry.advance(
                self._pose, left - self._last[0], right - self._last[1]
            )
            dt = max(now - self._last[2], 1e-6)
            self._speed = (ds / dt, dth / dt)
        self._last = (left, right, now)
        estop = bool(status & RC_ESTOP)
        return DeviceState(now - self._t0, self._pose, *self._speed, self._enabled and not estop,
                           estop, False)  # fmt: skip

    # -------------------------------------------------------------- device side
    def feed(self, data: bytes) -> list[Request]:
        """Requests of whole, valid packets. Reads carry no CRC from the host; a packet
        starts at our address with a known command; a write's CRC must match."""
        self.buf += data
        out = []
        while self.buf:
            if self.buf[0] != self.address or (len(self.buf) >= 2 and self.buf[1] not in ROBOCLAW):
                self.stats.skipped_bytes += 1
                del self.buf[:1]
                continue
            if len(self.buf) < 2:
                break
            name, fmt, reply_fmt = ROBOCLAW[self.buf[1]]
            if reply_fmt is not None:  # a read: address and command alone
                out.append(Request(name, {}, bytes(self.buf[:2])))
                self.stats.frames += 1
                del self.buf[:2]
                continue
            n = 2 + struct.calcsize(fmt or "") + 2
            if len(self.buf) < n:
                break
            pkt = bytes(self.buf[:n])
            (crc,) = struct.unpack(">H", pkt[-2:])
            if crc != crc_xmodem(pkt[:-2]):
                self.stats.crc_errors += 1
                del self.buf[:1]
                continue
            del self.buf[:n]
            self.stats.frames += 1
            v = struct.unpack(fmt, pkt[2:-2]) if fmt else ()
            values: dict[str, Any] = {}
            if name == "velocity":
                values = {"left_cps": v[0], "right_cps": v[1]}
            elif name == "watchdog":
                values = {"timeout_s": v[0] / 10}
            out.append(Request(name, values, pkt))
        return out

    def reply(self, request: Request, device: DeviceModel) -> bytes:
        name, _, reply_fmt = ROBOCLAW[request.raw[1]]
        if reply_fmt is None:
            return bytes([ACK])
        if name == "read_status":
            body = struct.pack(">I", RC_ESTOP if device.state().bumper else 0)
        else:
            left, right = device.encoder_counts()
            body = struct.pack(">IB", (left if name == "read_m1" else right) & 0xFFFFFFFF, 0)
        return body + struct.pack(">H", crc_xmodem(request.raw[:2] + body))

    def report(self, device: DeviceModel) -> bytes:
        return b""  # a RoboClaw speaks only when spoken to


def _signed32(u: int) -> int:
    return u - (1 << 32) if u & 0x80000000 else u


# ====================================================================== the registry
CodecFactory = Callable[..., Any]
_CODECS: dict[str, CodecFactory] = {"labmate": LabmateCodec, "roboclaw": RoboClawCodec}


def register_codec(name: str, factory: CodecFactory) -> None:
    """Make ``name`` a codec of ``drive --backend serial --codec`` and ``emulate --codec``:
    ``factory(geometry=WheelGeometry)`` builds one with both sides (host and device)."""
    _CODECS[str(name)] = factory


def codec_names() -> list[str]:
    return list(_CODECS)


def make_codec(name: str, geometry: WheelGeometry | None = None):
    if name not in _CODECS:
        raise ValueError(f"unknown codec {name!r}; expected one of {', '.join(_CODECS)}")
    return _CODECS[name](geometry=geometry)

"""The serial backend against the device emulator, without hardware (issue: the real robot).

Each numbered test is one of the issue's "done when" items. The emulator (a pty speaking the
codec, the simulated robot of a world, an MJPEG camera on 127.0.0.1) runs in a thread of the
test process; the backend opens the pty with pyserial and reads the camera with OpenCV, as it
would a real base."""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shoslif_sim.envs.backends.capture import CameraError, CaptureCamera
from shoslif_sim.envs.backends.codecs import (
    SYNC,
    LabmateCodec,
    LabmateParser,
    RoboClawCodec,
    crc_ccitt_false,
    crc_xmodem,
    labmate_frame,
    make_codec,
)
from shoslif_sim.envs.backends.emulator import DeviceEmulator, Faults
from shoslif_sim.envs.backends.serial_backend import BackendFinalized, SerialBackend, SerialLink
from shoslif_sim.envs.config import RobotConfig, SerialConfig
from shoslif_sim.vocabulary import Command, Pose2D

FUZZ_CASES = int(os.environ.get("FUZZ_CASES", "700"))


# ------------------------------------------------------------------ the codecs alone
def test_the_crcs_have_their_published_check_values():
    assert crc_ccitt_false(b"123456789") == 0x29B1  # CRC-16/CCITT-FALSE
    assert crc_xmodem(b"123456789") == 0x31C3  # CRC-16/XMODEM, RoboClaw's


class Recorder:
    """A link that records what is written and answers nothing."""

    def __init__(self):
        self.written = bytearray()

    def write(self, data: bytes) -> None:
        self.written += data

    def read(self, n, timeout_s):
        return b"\xff" * n  # acks, for roboclaw writes

    def read_available(self):
        return b""


@pytest.mark.parametrize("name", ["labmate", "roboclaw"])
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(v=st.floats(allow_nan=True, allow_infinity=True), w=st.floats(allow_nan=True,
       allow_infinity=True))  # fmt: skip
def test_3_non_finite_speeds_never_reach_the_wire(name, v, w):
    codec, link = make_codec(name), Recorder()
    if math.isfinite(v) and math.isfinite(w):
        codec.drive(link, v, w)
        assert link.written
    else:
        with pytest.raises(ValueError, match="non-finite"):
            codec.drive(link, v, w)
        assert not link.written


def _labmate_velocity(v_mmps: int, w_mradps: int) -> bytes:
    return labmate_frame(0x01, struct.pack(">hh", v_mmps, w_mradps))


def test_7_corrupted_and_truncated_frames_are_dropped_counted_and_resynchronised():
    good = [_labmate_velocity(100 * i, -5 * i) for i in range(1, 6)]
    flipped = bytearray(_labmate_velocity(999, 999))
    flipped[5] ^= 0x10
    stream = (good[0] + bytes(flipped) + good[1] + _labmate_velocity(7, 7)[:6] + good[2]
              + b"\x00\xa5\x13garbage" + good[3] + good[4])  # fmt: skip
    parser = LabmateParser()
    got = []
    for i in range(0, len(stream), 3):  # in pieces, as a serial line delivers them
        got += parser.feed(stream[i : i + 3])
    assert [g[2] for g in got] == good
    assert parser.stats.crc_errors >= 2 and parser.stats.frames == 5


def test_7_roboclaw_packets_with_a_bad_crc_are_dropped():
    dev = RoboClawCodec()
    pkt = bytes([0x80, 37]) + struct.pack(">ii", 100, 200)
    ok = pkt + struct.pack(">H", crc_xmodem(pkt))
    bad = bytearray(ok)
    bad[4] ^= 1
    reqs = dev.feed(bytes(bad) + b"\x13\x37" + ok[:5] + ok + ok)
    vel = [r for r in reqs if r.kind == "velocity"]
    assert [(r.values["left_cps"], r.values["right_cps"]) for r in vel] == [(100, 200)] * 2
    assert dev.stats.crc_errors >= 1


def _fuzz_settings(n):
    slow = [HealthCheck.too_slow, HealthCheck.data_too_large]
    return settings(max_examples=n, deadline=1000, derandomize=True, database=None,
                    suppress_health_check=slow)  # fmt: skip


BUDGETS = [
    pytest.param(FUZZ_CASES, id="short"),
    pytest.param(50_000, id="long", marks=[pytest.mark.slow, pytest.mark.timeout(0)]),
]


@pytest.mark.parametrize("budget", BUDGETS)
@pytest.mark.parametrize("name", ["labmate", "roboclaw"])
def test_7_random_bytes_never_produce_motion_or_a_crash(name, budget):
    """Random bytes to a device's parser give no velocity request; to the host's, no
    crash (a reply is accepted or refused with the codec's own errors)."""
    from shoslif_sim.envs.backends.codecs import CodecError, LinkTimeout

    class Reply(Recorder):
        def __init__(self, data):
            super().__init__()
            self.data = data

        def read(self, n, timeout_s):
            out, self.data = self.data[:n], self.data[n:]
            return out

        def read_available(self):
            out, self.data = self.data, b""
            return out

    @_fuzz_settings(budget)
    @given(st.binary(max_size=256), st.integers(0, 2**31))
    def case(data, split):
        dev = make_codec(name)
        k = split % (len(data) + 1)
        reqs = dev.feed(data[:k]) + dev.feed(data[k:])
        assert not [r for r in reqs if r.kind == "velocity" and any(r.values.values())]
        host = make_codec(name)
        try:
            host.read_state(Reply(data), 0.0)
        except (CodecError, LinkTimeout):
            pass

    case()


# ------------------------------------------------------------------ with the emulator
@pytest.fixture(params=["labmate", "roboclaw"])
def emulator(request):
    emu = DeviceEmulator("eb2_corner", request.param).start()
    yield emu
    emu.close()


def backend_for(emu: DeviceEmulator, **cfg) -> SerialBackend:
    sc = SerialConfig(port=emu.port, camera=emu.camera_url, codec=emu.codec.name,
                      operator=emu.url, **cfg)  # fmt: skip
    return SerialBackend(sc, control_hz=6.0, install_sigint=False)


def moving(emu: DeviceEmulator, **cfg) -> SerialBackend:
    """A backend on ``emu``, reset and driving straight at 0.4 m/s for one period."""
    b = backend_for(emu, **cfg)
    b.reset(None)
    b.apply(Command(0.0, 0.4))
    return b


def _wait(cond, timeout_s=5.0):
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout_s:
            return False
        time.sleep(0.02)
    return True


def test_1_no_command_for_the_watchdog_time_stops_the_device(emulator):
    """The device's own watchdog: a velocity sent by hand, then silence."""
    link = SerialLink(emulator.port)
    link.open()
    codec = make_codec(emulator.codec.name)
    codec.configure(link, 0.5)
    codec.enable(link)
    codec.drive(link, 0.3, 0.0)
    assert _wait(lambda: emulator.device.setpoint[0] > 0.25)
    t0 = time.monotonic()
    assert _wait(lambda: emulator.device.setpoint == (0.0, 0.0), 3.0)
    assert 0.45 <= time.monotonic() - t0 <= 1.2
    assert _wait(lambda: abs(emulator.device.state().v_mps) < 0.02, 3.0)  # the wheels stopped
    assert emulator.device.counts["watchdog_trips"] == 1
    link.close()


def test_1_the_host_watchdog_stops_the_base_when_the_host_stops_commanding(emulator):
    b = moving(emulator)
    stops = emulator.device.counts["stop"]
    time.sleep(1.0)  # no command: the host's watchdog sends a stop
    assert b.stats["watchdog_stops"] == 1 and emulator.device.counts["stop"] == stops + 1
    assert emulator.device.setpoint == (0.0, 0.0)
    b.close()


def test_2_a_command_older_than_the_watchdog_time_is_not_sent(emulator):
    b = moving(emulator)
    sent = b.stats["commands_sent"]
    time.sleep(0.7)  # the next command would be computed from a frame 0.7 s old
    b.apply(Command(0.0, 0.4))
    assert b.stats["stale_commands"] == 1 and b.stats["commands_sent"] == sent
    b.apply(Command(0.0, 0.4))  # computed from a fresh frame again: sent
    assert b.stats["commands_sent"] == sent + 1
    b.close()


def test_3_a_nan_command_is_refused_and_the_base_stopped(emulator):
    b = moving(emulator)
    n = emulator.device.counts["velocity"]
    for bad in (Command(math.nan, 0.4), Command(0.0, math.inf), [1.0, float("-inf")]):
        with pytest.raises(ValueError):
            b.apply(bad)
    time.sleep(0.3)
    assert emulator.device.counts["velocity"] == n and emulator.device.setpoint == (0.0, 0.0)
    b.close()


def test_4_a_step_command_ramps_at_the_acceleration_limit_and_is_clamped():
    robot = RobotConfig()
    b = SerialBackend(SerialConfig(max_accel_mps2=0.5, max_yaw_accel_dps2=90.0), robot,
                      link=Recorder(), camera_source=object(), operator=object(),
                      codec=LabmateCodec(), install_sigint=False)  # fmt: skip
    dt = b.dt_s
    vs, ws = [], []
    for _ in range(12):  # a step to far beyond the limits
        v, w = b.speeds(Command(90.0, 5.0), dt)
        b._sent = (v, w)
        vs.append(v)
        ws.append(w)
    ramp = [min((i + 1) * 0.5 * dt, robot.max_speed_mps) for i in range(12)]
    assert np.allclose(vs, ramp)  # 0.083 m/s per period up to 0.6 m/s, then clamped
    wmax = math.radians(robot.max_yaw_rate_dps)
    assert np.allclose(ws, [min((i + 1) * math.radians(90.0) * dt, wmax) for i in range(12)])


def test_4_the_device_receives_the_ramp(emulator):
    b = backend_for(emulator, max_accel_mps2=0.3)
    b.reset(None)
    seen = []
    for _ in range(6):
        b.apply(Command(0.0, 0.6))
        seen.append(emulator.device.setpoint[0])
    steps = np.diff([0.0, *seen])
    assert seen[-1] <= RobotConfig().max_speed_mps + 1e-3
    assert np.all(steps <= 0.3 * 2 / 6 + 0.01)  # at most a * dt a period (dt capped at 2 periods)
    assert seen[-1] > seen[0] > 0
    b.close()


def test_5_close_an_exception_and_sigint_each_send_one_stop(emulator):
    dev = emulator.device
    # close
    b = backend_for(emulator)
    b.reset(None)
    b.apply(Command(0.0, 0.4))
    n = dev.counts["stop"]
    b.close()
    b.close()  # harmless
    assert _wait(lambda: dev.counts["stop"] == n + 1) and dev.setpoint == (0.0, 0.0)
    time.sleep(0.3)
    assert dev.counts["stop"] == n + 1
    # an exception leaving a with block
    n = dev.counts["stop"]
    with pytest.raises(ZeroDivisionError), backend_for(emulator) as b:
        b.reset(None)
        b.apply(Command(0.0, 0.4))
        raise ZeroDivisionError("a bug in the caller")
    assert _wait(lambda: dev.counts["stop"] >= n + 1)
    time.sleep(0.3)
    assert dev.counts["stop"] == n + 1
    # SIGINT (its handler is installed in the main thread)
    if threading.current_thread() is not threading.main_thread():
        pytest.skip("SIGINT handlers live in the main thread")
    sc = SerialConfig(port=emulator.port, camera=emulator.camera_url, codec=emulator.codec.name,
                      operator=emulator.url)  # fmt: skip
    b = SerialBackend(sc, control_hz=6.0, install_sigint=True)
    b.reset(None)
    b.apply(Command(0.0, 0.4))
    n = dev.counts["stop"]
    with pytest.raises(KeyboardInterrupt):
        signal.raise_signal(signal.SIGINT)
    b.close()
    assert _wait(lambda: dev.counts["stop"] >= n + 1)
    time.sleep(0.3)
    assert dev.counts["stop"] == n + 1


def test_6_8_link_loss_stops_the_base_recovers_once_then_finalizes(emulator):
    dev = emulator.device
    b = backend_for(emulator, healthy_s=60.0, link_timeout_s=0.3, backoff_s=0.2)
    b.reset(None)
    for _ in range(3):
        b.apply(Command(0.0, 0.4))
    emulator.pull_cable(2.5)
    t0 = time.monotonic()
    b.apply(Command(0.0, 0.4))  # blocks through recovery: reconnects with back-off
    assert time.monotonic() - t0 >= 2.0
    assert b.stats["errors"] == 1 and b.stats["recoveries"] == 1
    assert b.stats["reconnect_attempts"] >= 2
    assert dev.counts["watchdog_trips"] >= 1  # the base stopped while the line was dead
    b.apply(Command(0.0, 0.4))  # driving again
    assert _wait(lambda: dev.setpoint[0] > 0)
    emulator.pull_cable(30.0)
    with pytest.raises(BackendFinalized):
        for _ in range(20):
            b.apply(Command(0.0, 0.4))
    assert b.state == "finalized"
    n = dev.counts["requests"]
    emulator.pull_cable(0.0)  # the line is back, but the backend sends nothing more
    with pytest.raises(BackendFinalized):
        b.apply(Command(0.0, 0.4))
    with pytest.raises(BackendFinalized):
        b.reset(None)
    b.close()
    time.sleep(0.4)
    assert dev.counts["requests"] == n


def test_9_a_bumper_report_is_surfaced_and_latched(emulator):
    b = backend_for(emulator)
    lay = emulator.sim.layout
    start = lay.start
    wall = Pose2D(start.x_m, start.y_m, start.yaw_rad + math.pi / 2)  # facing a side wall
    b.reset(wall)
    hits = []
    for _ in range(40):
        r = b.apply(Command(0.0, 0.4))
        hits.append(r.collided)
        if r.collided:
            break
    assert hits[-1] and sum(hits) == 1
    n = emulator.device.counts["velocity"]
    for _ in range(3):
        r = b.apply(Command(0.0, 0.4))
        assert r.detail["latched"] and not r.collided
    assert emulator.device.counts["velocity"] == n  # only stops while latched
    r = b.reset(None)  # the operator puts it back and re-enables it
    r = b.apply(Command(0.0, 0.4))
    assert not r.detail["latched"] and emulator.device.counts["velocity"] == n + 1
    b.close()


# ------------------------------------------------------------------ the camera
class ScriptedCapture:
    """A capture whose reads follow a script: a frame, or None for a failed read."""

    def __init__(self, script, log):
        self.script, self.log = script, log

    def isOpened(self):
        return True

    def read(self):
        time.sleep(0.01)
        item = self.script.pop(0) if self.script else None
        return (item is not None), item

    def release(self):
        self.log.append("released")


def test_10_a_dropped_camera_never_yields_a_stale_frame_and_reopens():
    frame = np.full((60, 80, 3), 100, np.uint8)
    log: list = []
    scripts = [[frame] * 3 + [None] * 20, [frame * 2] * 1000]

    def opener(source):
        log.append("opened")
        return ScriptedCapture(scripts.pop(0) if scripts else [], log)

    cam = CaptureCamera("scripted", max_age_s=0.3, reopen_after=5, backoff_s=0.05, opener=opener)
    try:
        t, img = cam.frame(0.0, 2.0)
        assert img.shape == (60, 80) and img[0, 0] == 100
        assert _wait(lambda: cam.stats["failed_reads"] >= 1, 2.0)
        # the reads now fail: the last good frame is not handed back, however old a frame
        # the caller would take
        with pytest.raises(CameraError):
            cam.frame(0.0, 0.05)
        assert _wait(lambda: cam.stats["reopens"] >= 1, 3.0)
        t2, img2 = cam.frame(t, 3.0)  # reopened: fresh frames again
        assert t2 > t and img2[0, 0] == 200
        assert log.count("opened") == 2 and "released" in log
    finally:
        cam.close()


def test_10_the_backend_waits_stopped_while_the_camera_is_out(emulator):
    import json
    import urllib.request

    b = backend_for(emulator, camera_wait_s=5.0)
    b.reset(None)
    b.apply(Command(0.0, 0.4))
    body = json.dumps({"seconds": 1.0}).encode()
    req = urllib.request.Request(f"{emulator.url}/fault/camera", body, method="POST")
    urllib.request.urlopen(req, timeout=5).read()
    t0 = time.monotonic()
    r = b.apply(Command(0.0, 0.4))
    assert r.image.shape == (60, 80)
    assert b.camera.stats["reopens"] >= 1 or time.monotonic() - t0 >= 0.9
    assert b.stats["stops_sent"] >= 1
    b.close()


@pytest.mark.parametrize("codec", ["labmate", "roboclaw"])
def test_7_faults_injected_on_the_line_are_counted_and_survived(codec):
    faults = Faults(drop=0.03, corrupt=0.03, truncate=0.03, delay=0.03, seed=3)
    emu = DeviceEmulator("eb2_corner", codec, faults=faults).start()
    try:
        b = backend_for(emu)
        b.reset(None)
        for _ in range(30):
            b.apply(Command(0.0, 0.3))
        b.close()
        inj = emu.faults.injected
        assert sum(inj[k] for k in ("dropped", "corrupted", "truncated", "delayed")) > 0
        host, dev = b.codec.stats, emu.codec.stats
        assert host.crc_errors + host.malformed + dev.crc_errors + dev.skipped_bytes > 0
        assert b.state == "closed" and emu.device.counts["velocity"] >= 20
    finally:
        emu.close()


def test_the_sync_bytes_are_the_documented_ones():
    assert SYNC == b"\xa5\x5a"
    f = labmate_frame(0x02)
    assert f[:3] == b"\xa5\x5a\x01" and struct.unpack(">H", f[-2:])[0] == crc_ccitt_false(f[2:4])


# ------------------------------------------------------------------ the closed loop, by the CLI
CLI = [sys.executable, "-m", "shoslif_sim.experiments.cli"]


@contextlib.contextmanager
def emulate(*args):
    """``shoslif-sim emulate ... --json`` in a subprocess: (its ready line, the process)."""
    proc = subprocess.Popen([*CLI, "emulate", *args, "--json"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        ready = json.loads(proc.stdout.readline())
        yield ready, proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=30)


def serial_drive(model, world, ready, *extra):
    return subprocess.run(
        [*CLI, "drive", "--model", str(model), "--world", str(world), "--laps", "1",
         "--backend", "serial", "--port", ready["port"], "--camera", ready["camera"],
         "--codec", ready["codec"], "--operator", ready["operator"], "--json", *extra],
        capture_output=True, text=True, timeout=900,
    )  # fmt: skip


@pytest.mark.parametrize("codec", ["labmate", "roboclaw"])
def test_emulate_and_drive_run_the_closed_loop_through_the_cli(tmp_path, tiny_world_file, codec):
    """The commands of the issue, end to end: emulate prints its port and camera, drive
    --backend serial drives a lap through them, and the emulator stops on SIGINT with its
    status as its last line."""
    from shoslif_sim.registry import make_agent
    from tests.conftest import random_samples

    model = tmp_path / "m.shoslif"
    make_agent("shoslif-mdf", {"k": 2}, seed=0).fit(random_samples(0, (60, 80))).save(model)
    with emulate("--world", str(tiny_world_file), "--codec", codec) as (ready, proc):
        assert ready["port"].startswith("/dev/") and ready["camera"].startswith("http://127.0.0.1")
        out = serial_drive(model, tiny_world_file, ready, "--set", "laps=1")
        assert out.returncode == 0, out.stderr[-2000:]
        res = json.loads(out.stdout.strip().splitlines()[-1])
        assert res["laps"] == 1 and res["laps_completed"] + len(res["failures"]) == 1
        assert res["steps"] > 3 and res["pose_source"] == "odometry"
        assert res["link"]["commands_sent"] > 3 and res["link"]["camera"]["frames"] > 3
        proc.send_signal(signal.SIGINT)
        stdout, _ = proc.communicate(timeout=30)
    status = json.loads(stdout.strip().splitlines()[-1])
    assert proc.returncode == 0 and status["device"]["velocity"] > 3
    assert status["parser"]["crc_errors"] == 0


def test_drive_without_a_port_or_with_a_dead_one_is_one_line(tmp_path):
    from shoslif_sim.registry import make_agent
    from tests.conftest import random_samples

    model = tmp_path / "m.shoslif"
    make_agent("shoslif-mdf", {"k": 2}, seed=0).fit(random_samples(0, (60, 80))).save(model)
    base = [*CLI, "drive", "--model", str(model), "--world", "eb2_corner", "--backend", "serial"]
    cases = [
        (base + ["--camera", "0"], 2, "error: --port: "),
        (base + ["--port", str(tmp_path / "no-such-tty"), "--camera", "0", "--operator", "none"],
         1, "no-such-tty: cannot open it (No such file or directory)"),
        ([*CLI, "drive", "--model", str(model), "--world", "eb2_corner", "--port", "x"], 2,
         "only with --backend serial"),
    ]  # fmt: skip
    for args, code, says in cases:
        proc = subprocess.run(args, capture_output=True, text=True, timeout=120)
        lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("error")]
        assert proc.returncode == code and len(lines) == 1 and says in lines[0], proc.stderr
        assert "Traceback" not in proc.stderr


@pytest.mark.slow
@pytest.mark.timeout(0)
def test_a_taught_navigator_drives_eb2_corner_through_the_emulator_as_in_the_sim(tmp_path):
    """The issue's closed-loop lap: SHOSLIF-N taught on line on eb2_corner (the closed-loop
    benchmark's teaching), one lap in the simulation, then one through emulate + drive
    --backend serial; laps completed and collisions the same."""
    model = tmp_path / "inc.shoslif"
    teach = subprocess.run(
        [*CLI, "teach", "--agent", "shoslif-incremental", "--world", "eb2_corner", "--out",
         str(model), "--rounds", "1", "--intervene", "gap", "--fan-every", "5",
         "--fan-turn-every", "0.5", "--fan-turn-offsets", "10,-10", "--fan-turn-shift",
         "0.2,-0.2", "--set", "k=4", "--set", "tolerance_deg=3", "--env-set",
         "camera.fisheye=true", "--env-set", "camera.fov_deg=120", "--json"],
        capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert teach.returncode == 0, teach.stderr[-2000:]
    args = [*CLI, "drive", "--model", str(model), "--world", "eb2_corner", "--laps", "1", "--json"]
    sim = subprocess.run(args, capture_output=True, text=True, timeout=900)
    sim_res = json.loads(sim.stdout.strip().splitlines()[-1])
    for codec in ("labmate", "roboclaw"):
        with emulate("--world", "eb2_corner", "--codec", codec, "--model", str(model)) as (
            ready,
            _,
        ):
            out = serial_drive(model, "eb2_corner", ready)
        assert out.returncode == 0, out.stderr[-2000:]
        res = json.loads(out.stdout.strip().splitlines()[-1])
        print(codec, {k: res[k] for k in ("laps_completed", "collisions", "route_completion",
                                          "steps", "mean_abs_lateral_m", "seconds")})  # fmt: skip
        assert (res["laps_completed"], res["collisions"]) == (
            sim_res["laps_completed"],
            sim_res["collisions"],
        )


def test_10_a_video_file_is_a_camera_and_is_reopened_at_its_end(tmp_path):
    """OpenCV's own capture on a file: frames in the model's geometry; at the end of the
    file the reads fail, nothing stale is handed back, and the file is opened again."""
    import cv2

    path = tmp_path / "clip.avi"
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (160, 120))
    for i in range(10):
        out.write(np.full((120, 160, 3), 20 * i, np.uint8))
    out.release()
    cam = CaptureCamera(str(path), 60, 80, max_age_s=1.0, reopen_after=3, backoff_s=0.05)
    try:
        t, img = cam.frame(0.0, 5.0)
        assert img.shape == (60, 80) and img.dtype == np.uint8
        assert _wait(lambda: cam.stats["reopens"] >= 1, 5.0)
        assert cam.stats["frames"] >= 10 and cam.stats["failed_reads"] >= 3
        t2, _ = cam.frame(t, 5.0)
        assert t2 > t
    finally:
        cam.close()


def test_the_agents_novelty_stop_reaches_the_wheels_and_the_operator_sees_why(emulator):
    """The one rollout with a real robot behind the env: an agent that finds the view novel
    on its fifth frame ends the episode, the base gets a stop at once, and the operator is
    told the reason."""
    from shoslif_sim.envs import CorridorEnv
    from shoslif_sim.experiments.rollout import AgentPilot, Episode
    from shoslif_sim.protocols import Introspection

    class Wary:
        def __init__(self):
            self.n = 0

        def reset_state(self):
            self.n = 0

        def act(self, image):
            self.n += 1
            return Command(0.0, 0.4)

        def introspect(self):
            return Introspection(novel=self.n >= 5, correlation=0.31)

    told = []

    class Operator:
        def place(self, pose):
            pass

        def tell(self, message):
            told.append(message)

    sc = SerialConfig(port=emulator.port, camera=emulator.camera_url, codec=emulator.codec.name)
    backend = SerialBackend(sc, control_hz=6.0, install_sigint=False, operator=Operator())
    env = CorridorEnv("eb2_corner", backend=backend)
    try:
        r = Episode(env, AgentPilot(Wary()), seed=0).run()
        assert r.outcome == "novelty_stop" and r.steps == 4
        assert _wait(lambda: emulator.device.setpoint == (0.0, 0.0), 1.0)
        assert backend.stats["stops_sent"] >= 1
        assert any("novelty stop" in m and "0.31" in m for m in told), told
    finally:
        env.close()


def test_a_pyserial_url_is_a_link():
    """``serial_for_url``: the same link code on a ``loop://`` port."""
    link = SerialLink("loop://")
    link.open()
    link.write(labmate_frame(0x02))
    assert link.read(6, 1.0) == labmate_frame(0x02)
    link.close()


def test_a_close_waits_for_the_read_in_progress_on_another_thread():
    """The host watchdog's stop reads its ack on one thread while a recovery closes the link
    on another: the close waits for the read, which ends as a read (not as pyserial's error
    for a descriptor gone), and what comes after the close finds the link not open."""

    class BlockingPort:  # a port whose read waits until released
        def __init__(self):
            self.timeout, self.in_waiting = 0, 0
            self.reading, self.release = threading.Event(), threading.Event()
            self.events = []

        def read(self, n):
            self.reading.set()
            self.release.wait(5.0)
            self.events.append("read")
            return b"\x01" * n

        def write(self, data):
            return len(data)

        def flush(self):
            pass

        def close(self):
            self.events.append("close")

    link, port = SerialLink("fake://"), BlockingPort()
    link.port = port
    got = []
    reader = threading.Thread(target=lambda: got.append(link.read(2, 1.0)))
    reader.start()
    assert port.reading.wait(5.0)
    closer = threading.Thread(target=link.close)
    closer.start()
    closer.join(0.2)
    assert closer.is_alive()  # waiting for the read in progress
    port.release.set()
    reader.join(5.0)
    closer.join(5.0)
    assert not reader.is_alive() and not closer.is_alive()
    assert got == [b"\x01\x01"] and port.events == ["read", "close"]
    assert link.port is None
    with pytest.raises(OSError, match="not open"):  # LinkError
        link.read(1, 0.1)


def test_the_reading_has_the_odometers_motion_since_the_last_reading(emulator):
    b = backend_for(emulator)
    first = b.reset(None)
    assert "odometry" not in first.detail  # nothing driven since the reset
    last = first.pose
    for cmd in (Command(0.0, 0.4), Command(6.0, 0.3), Command(-6.0, 0.3)):
        r = b.apply(cmd)
        ds, dyaw = r.detail["odometry"]
        # forward: the distance along the mid heading is the displacement's length (to the
        # codecs' rounding of the pose)
        moved = np.hypot(r.pose.x_m - last.x_m, r.pose.y_m - last.y_m)
        assert ds > 0 and ds == pytest.approx(moved, rel=1e-3)
        assert dyaw == pytest.approx(r.pose.yaw_rad - last.yaw_rad, abs=1e-12)
        last = r.pose
    b.close()

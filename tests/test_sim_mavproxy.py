"""MAVProxy (PyPI, run without a terminal) connects to a simulated ArduCopter, sets GUIDED, arms, takes off.

MAVProxy is driven the way a user types: one command per line on its stdin (``--cmd`` runs
before the first heartbeat, so it cannot sequence a flight). A separate pymavlink observer
on the same vehicle (the simulator answers every recent peer) checks the result on the wire
and the simulator's ``--report`` JSON checks it from the simulator's side. MAVProxy listens
on 127.0.0.1 (``--master=udp:127.0.0.1:Q``) and the simulator sends to it with ``--out-base Q``.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("MAVProxy")
pytest.importorskip("sim_bridge.cli")

from pymavlink import mavutil  # noqa: E402

pytestmark = pytest.mark.integration

MAVPROXY = shutil.which("mavproxy.py")
COPTER_GUIDED = 4
PREARM_OK = 0x10000000  # MAV_SYS_STATUS_PREARM_CHECK
ARMED = mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED


# --------------------------------------------------------------------------- processes


class LineReader:
    """Drains a text pipe on a thread; ``expect`` waits for a matching line with a timeout."""

    def __init__(self, pipe: Any) -> None:
        self.lines: list[str] = []
        self._queue: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._drain, args=(pipe,), daemon=True).start()

    def _drain(self, pipe: Any) -> None:
        for line in pipe:
            self._queue.put(line.rstrip("\n"))
        self._queue.put(None)

    def expect(self, pattern: str, timeout_s: float) -> re.Match[str]:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                line = self._queue.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError(f"no line matching {pattern!r} in {timeout_s} s: {self.lines[-15:]}") from None
            if line is None:
                raise AssertionError(f"process ended before {pattern!r}: {self.lines[-15:]}")
            self.lines.append(line)
            if m := re.search(pattern, line):
                return m

    def drain(self) -> list[str]:
        """Every line read so far, without waiting."""
        with contextlib.suppress(queue.Empty):
            while (line := self._queue.get_nowait()) is not None:
                self.lines.append(line)
        return self.lines


def stop_group(proc: subprocess.Popen[str], first: int, timeout_s: float = 5.0) -> None:
    """Send ``first`` to the process, then SIGKILL its whole process group if it lingers."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(first)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout_s)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)  # also any children it left
    proc.wait(timeout_s)


def spawn(cmd: list[str], cwd: Path, stdin: Any = subprocess.DEVNULL) -> subprocess.Popen[str]:
    return subprocess.Popen(
        cmd, stdin=stdin, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=cwd, start_new_session=True
    )


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def running_sim(workdir: Path, *args: str) -> Iterator[tuple[int, LineReader, subprocess.Popen[str]]]:
    """sim-bridge with one vehicle; yields (vehicle port, its stdout, process)."""
    exe = shutil.which("sim-bridge")
    proc = spawn([*([exe] if exe else [sys.executable, "-m", "sim_bridge"]), *args], workdir)
    out = LineReader(proc.stdout)
    try:
        port = int(out.expect(r"^vehicle sysid=1 .*port=(\d+)", 20.0).group(1))
        out.expect(r"^ready$", 10.0)
        yield port, out, proc
    finally:
        stop_group(proc, signal.SIGINT)


@contextlib.contextmanager
def running_mavproxy(workdir: Path, listen_port: int) -> Iterator[tuple[subprocess.Popen[str], LineReader]]:
    assert MAVPROXY, "mavproxy.py not on PATH"
    proc = spawn(
        [MAVPROXY, f"--master=udp:127.0.0.1:{listen_port}", "--no-state", "--streamrate=4"],
        workdir,
        stdin=subprocess.PIPE,
    )
    try:
        yield proc, LineReader(proc.stdout)
    finally:
        with contextlib.suppress(BrokenPipeError, OSError):
            assert proc.stdin is not None
            proc.stdin.close()
        stop_group(proc, signal.SIGTERM, timeout_s=3.0)


def type_line(proc: subprocess.Popen[str], line: str) -> None:
    assert proc.stdin is not None
    proc.stdin.write(line + "\n")
    proc.stdin.flush()


# --------------------------------------------------------------------------- observer


class Observer:
    """A pymavlink peer of the same vehicle (sysid 250), bound to 127.0.0.1."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=250, source_component=190)
        self.conn.port.bind(("127.0.0.1", 0))
        self._stop = threading.Event()
        self._beat = threading.Thread(target=self._heartbeats, daemon=True)  # stays a "recent peer"
        self._beat.start()
        for msg_id, hz in (
            (mavutil.mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 10),
            (mavutil.mavlink.MAVLINK_MSG_ID_SYS_STATUS, 2),
        ):
            self.conn.mav.command_long_send(
                1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e6 / hz, 0, 0, 0, 0, 0
            )

    def _heartbeats(self) -> None:
        while True:
            self.conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            if self._stop.wait(1.0):
                return

    def wait(self, msg_type: str, pred: Callable[[Any], bool], timeout_s: float, what: str) -> Any:
        deadline = time.monotonic() + timeout_s
        last = None
        while (left := deadline - time.monotonic()) > 0:
            msg = self.conn.recv_match(type=msg_type, blocking=True, timeout=min(left, 0.5))
            if msg is None or msg.get_srcSystem() != 1:
                continue
            last = msg
            if pred(msg):
                return msg
        raise AssertionError(f"no {what} within {timeout_s} s; last {msg_type}: {last}")

    def close(self) -> None:
        self._stop.set()
        self._beat.join(2.0)
        self.conn.close()


# --------------------------------------------------------------------------- test


def test_mavproxy_guided_arm_takeoff(tmp_path: Path) -> None:
    report_path = tmp_path / "report.json"
    mp_port = free_udp_port()
    with running_sim(
        tmp_path,
        "--vehicles",
        "1",
        "--base-port",
        "0",
        "--personality",
        "ardupilot",
        "--ready-after-s",
        "2",
        "--out-base",
        str(mp_port),
        "--report",
        str(report_path),
    ) as (port, _sim_out, sim_proc):
        observer = Observer(port)
        try:
            with running_mavproxy(tmp_path, mp_port) as (mavproxy, mp_out):
                mp_out.expect(r"online system 1", 20.0)
                t0 = time.monotonic()
                mp_out.expect(r"Received \d+ parameters", 30.0)  # as a user waits for the parameter count
                print(f"MAVProxy had its parameters after {time.monotonic() - t0:.1f} s")
                observer.wait("SYS_STATUS", lambda m: m.onboard_control_sensors_health & PREARM_OK, 20.0, "pre-arm ok")

                type_line(mavproxy, "mode GUIDED")
                observer.wait("HEARTBEAT", lambda m: m.custom_mode == COPTER_GUIDED, 10.0, "GUIDED in heartbeat")
                type_line(mavproxy, "arm throttle")
                observer.wait("HEARTBEAT", lambda m: m.base_mode & ARMED, 10.0, "armed heartbeat")
                type_line(mavproxy, "takeoff 10")
                climbing = observer.wait(
                    "GLOBAL_POSITION_INT", lambda m: m.relative_alt > 3000 and m.vz < -50, 10.0, "climb above 3 m"
                )
                top = observer.wait("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 9500, 20.0, "10 m altitude")
                assert top.time_boot_ms > climbing.time_boot_ms
                hold = observer.wait("GLOBAL_POSITION_INT", lambda m: abs(m.vz) < 20, 10.0, "hover at 10 m")
                assert 9500 < hold.relative_alt < 10500, f"hovers at {hold.relative_alt / 1000} m"
                hb = observer.wait("HEARTBEAT", lambda m: True, 3.0, "heartbeat")
                assert hb.custom_mode == COPTER_GUIDED and hb.base_mode & ARMED
                assert mavproxy.poll() is None, "MAVProxy exited"
                # MAVProxy's own view: every command acknowledged, the copter's arming checks on.
                mp_out.expect(r"Got COMMAND_ACK: NAV_TAKEOFF: ACCEPTED", 5.0)
                said = mp_out.drain()
                for command in ("DO_SET_MODE", "COMPONENT_ARM_DISARM"):
                    assert f"Got COMMAND_ACK: {command}: ACCEPTED" in "\n".join(said), said
                assert not any("Arming checks disabled" in line for line in said), said
        finally:
            observer.close()
        assert sim_proc.poll() is None, "simulator died"
    # The simulator wrote its ground truth at SIGINT.
    report = json.loads(report_path.read_text())
    (vehicle,) = (v for v in report["per_vehicle"].values() if v["sysid"] == 1)
    assert vehicle["armed"] is True and vehicle["flying"] is True
    assert vehicle["mode"] == "GUIDED"
    assert 9.5 < vehicle["position_enu_m"][2] < 10.5, vehicle
    assert report["collisions"] == 0


def test_ftp_reply_fields() -> None:
    """The simulator's MAVFTP answer: NAK FileNotFound to an open, ACK to a session end, seq + 1."""
    from sim_bridge.messages import ftp_reply

    open_ro = bytes([0x34, 0x12, 0, 4, 17, 0, 0, 0, 0, 0, 0, 0]) + b"@PARAM/param.pck"
    nak = ftp_reply(open_ro, 255, 230)
    assert nak.name == "FILE_TRANSFER_PROTOCOL"
    assert (nak.fields["target_system"], nak.fields["target_component"]) == (255, 230)
    payload = nak.fields["payload"]
    assert len(payload) == 251
    assert payload[:2] == [0x35, 0x12] and payload[3] == 129 and payload[4] == 1 and payload[5] == 4
    assert payload[12] == 10  # FileNotFound
    terminate = ftp_reply(bytes([0xFF, 0xFF, 3, 1] + [0] * 8), 255, 230).fields["payload"]
    assert terminate[:4] == [0, 0, 3, 128] and terminate[4] == 0 and terminate[5] == 1

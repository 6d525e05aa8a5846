"""Helpers of the loopback integration tests: the simulator and the companion as separate
processes on 127.0.0.1 (ports read from the simulator's own printout)."""

from __future__ import annotations

import json
import os
import re
import selectors
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
MISSIONS = REPO / "missions"
SPEEDUP = 5  # 1 s of vehicle time = 0.2 s wall: PX4 offboard loss (1 s) survives a loaded 2-core machine
_LINE = re.compile(r"^vehicle sysid=(\d+) name=(\S+) port=(\d+)$")


def free_udp_port() -> int:
    """A free UDP port on 127.0.0.1."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(predicate, timeout_s: float = 30.0, what: str = "the condition", proc=None):
    """Wait for an event seen in the file system (an events.log line, trajectory rows);
    fails the test on time-out or when ``proc`` exits first. Returns predicate's value."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        assert proc is None or proc.poll() is None, f"the process exited (code {proc.returncode}) before {what}"
        assert time.monotonic() < deadline, f"no {what} within {timeout_s:g} s"
        time.sleep(0.02)


def events_text(out: Path) -> str:
    path = out / "events.log"
    return path.read_text() if path.exists() else ""


def trajectory_time_s(out: Path) -> float:
    """The latest time_s in a trajectory.csv being written (0 while there is none)."""
    path = out / "trajectory.csv"
    if not path.exists():
        return 0.0
    lines = [ln for ln in path.read_text().splitlines()[1:] if ln.count(",") == 12]
    return float(lines[-1].split(",")[0]) if lines else 0.0


class Sim:
    """A sim_bridge process; ``ports`` maps vehicle name to its UDP port."""

    def __init__(self, mission: Path, report: Path, *args: str, speedup: float = SPEEDUP) -> None:
        self.report_path = report
        # the ideal vehicle model: these tests compare live flights with the offline run of the controller's own
        # model; the realistic autopilot models (sim_bridge's default) need the control law of issue 7 part 2
        self.proc = subprocess.Popen([sys.executable, "-m", "sim_bridge", "--mission", str(mission), "--base-port",
                                      "0", "--speedup", str(speedup), "--report", str(report),
                                      "--vehicle-model", "ideal", *args],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=REPO)
        self.ports: dict[str, int] = {}
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + 30
        buf = b""
        while b"ready\n" not in buf:
            assert time.monotonic() < deadline, "simulator did not print ready"
            if sel.select(1.0):
                chunk = os.read(self.proc.stdout.fileno(), 4096)
                assert chunk, f"simulator exited: {self.proc.stderr.read().decode()}"
                buf += chunk
        sel.close()
        for line in buf.decode().splitlines():
            m = _LINE.match(line.strip())
            if m:
                self.ports[m.group(2)] = int(m.group(3))

    def connects(self, **override: str) -> list[str]:
        out = []
        for name, port in self.ports.items():
            out += ["--connect", f"{name}={override.get(name, f'udpout:127.0.0.1:{port}')}"]
        return out

    def stop(self) -> dict:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc.stdout.close()
        self.proc.stderr.close()
        return json.loads(self.report_path.read_text())


def companion(mission: Path, out: Path, *args: str, timeout_s: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "companion", "--mission", str(mission), "--out", str(out),
                           "--no-status", *args], capture_output=True, text=True, timeout=timeout_s, cwd=REPO)


def summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def small_mission(path: Path, **top) -> Path:
    """Three vehicles, ground start, a 30 m leg: a short mission for the fault tests."""
    data = {
        "scene": "small", "time_step_s": 0.05, "duration_s": 120, "hold_s": 2, "start": "ground", "end": "land",
        "abort": "brake",
        "groups": [{"name": "g", "goal_m": [30, 0], "altitude_m": 6, "topology": "complete", "vehicles": [
            {"name": "lead", "role": "leader", "position_m": [0, 0], "sysid": 1},
            {"name": "left", "role": "follower", "position_m": [-6, 8], "offset_m": [-8, 8], "sysid": 2},
            {"name": "right", "role": "follower", "position_m": [-6, -8], "offset_m": [-8, -8], "sysid": 3},
        ]}],
    }
    data.update(top)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path

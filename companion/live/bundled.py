"""The newcomer's path: the bundled simulator as a child process.

When no mission vehicle names a connection, the companion starts
``python -m sim_bridge --mission PATH --base-port 0 --report REPORT`` (plus the
options given), reads its ``vehicle sysid=.. name=.. port=..`` lines up to ``ready``,
connects to each vehicle with ``udpout:127.0.0.1:PORT``, and at the end stops it with
SIGINT and folds its report (the simulator is the ground truth for collisions and
separations) into the summary under ``sim_*`` keys.

The child runs in its own session (``start_new_session``): a Ctrl-C at the terminal
reaches the companion only, which brakes the vehicles before it stops the simulator.
On Linux the child also gets SIGTERM when the companion dies (PR_SET_PDEATHSIG), so a
killed companion leaves no simulator behind.
"""

from __future__ import annotations

import json
import os
import re
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from companion.live.errors import LinkError

_VEHICLE_LINE = re.compile(r"^vehicle sysid=(?P<sysid>\d+) name=(?P<name>\S+) port=(?P<port>\d+)\s*$")


class BundledSim:
    """A running sim_bridge child; ``urls`` maps vehicle name to its connection string."""

    def __init__(self, mission_path: Path, report_path: Path, *, speedup: float = 1.0,
                 personality: str = "ardupilot", extra_args: list[str] | None = None,
                 start_timeout_s: float = 30.0, log_path: Path | None = None) -> None:
        self.report_path = Path(report_path)
        cmd = [sys.executable, "-m", "sim_bridge", "--mission", str(mission_path), "--base-port", "0",
               "--personality", personality, "--speedup", f"{speedup:g}", "--report", str(self.report_path),
               *(extra_args or [])]
        self.cmd = cmd
        self._stderr = open(log_path, "wb") if log_path is not None else subprocess.DEVNULL
        try:
            self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=self._stderr, stdin=subprocess.DEVNULL,
                                         start_new_session=True, preexec_fn=_die_with_parent(os.getpid()))
        except OSError as exc:
            raise LinkError(f"cannot start the bundled simulator: {exc.strerror or exc}") from None
        self.urls: dict[str, str] = {}
        self.sysids: dict[str, int] = {}
        try:
            self._read_ports(start_timeout_s)
        except BaseException:
            self.stop()
            raise

    def _read_ports(self, timeout_s: float) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + timeout_s
        buf = b""
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise LinkError(f"the bundled simulator printed no 'ready' within {timeout_s:g} s")
            if not sel.select(left):
                continue
            chunk = os.read(self.proc.stdout.fileno(), 4096)
            if not chunk:
                code = self.proc.wait(timeout=5)
                raise LinkError(f"the bundled simulator exited with code {code} before 'ready' "
                                f"(command: {' '.join(self.cmd)})")
            buf += chunk
            *lines, buf = buf.split(b"\n")
            for raw in lines:
                line = raw.decode("utf-8", "replace").strip()
                match = _VEHICLE_LINE.match(line)
                if match:
                    self.urls[match["name"]] = f"udpout:127.0.0.1:{match['port']}"
                    self.sysids[match["name"]] = int(match["sysid"])
                elif line == "ready":
                    sel.close()
                    return

    def stop(self, timeout_s: float = 10.0) -> dict[str, Any]:
        """SIGINT the simulator, wait for it, and return its report (empty if none)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.proc.stdout:
            self.proc.stdout.close()
        if hasattr(self._stderr, "close"):
            self._stderr.close()
        try:
            return json.loads(self.report_path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return {}


def _die_with_parent(parent_pid: int):
    """A preexec_fn asking Linux to SIGTERM the child when its parent dies (elsewhere None)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes

        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None

    def preexec() -> None:
        prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG
        if os.getppid() != parent_pid:  # the parent died before prctl
            os.kill(os.getpid(), signal.SIGTERM)

    return preexec


def fold_report(report: dict[str, Any]) -> dict[str, Any]:
    """The simulator report's safety figures as summary keys (sim_*), plus the full report."""
    if not report:
        return {"sim_report": None}
    return {"sim_collisions": report.get("collisions"), "sim_min_separation_m": report.get("min_separation_m"),
            "sim_min_obstacle_clearance_m": report.get("min_obstacle_clearance_m"),
            "sim_time_s": report.get("sim_time_s"), "sim_report": report}

"""Start ``python -m sim_bridge`` as a child process and read its endpoints (for tests and tools).

with SimProcess(["--vehicles", "2", "--base-port", "0"]) as sim:
    sim.ports  # {sysid: port}
sim.report  # the JSON report, read after a clean SIGTERM exit
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_LINE = re.compile(r"^vehicle sysid=(\d+) name=(\S+) port=(\d+)$")


class SimProcess:
    """A running simulator child; ``ports``/``names`` keyed by sysid, ``report`` after ``stop()``."""

    def __init__(self, args: list[str], timeout_s: float = 20.0, report: bool = True) -> None:
        self.report_path = None
        argv = [sys.executable, "-m", "sim_bridge", *args]
        if report and "--report" not in args:
            fd, path = tempfile.mkstemp(prefix="sim_report_", suffix=".json")
            os.close(fd)
            self.report_path = Path(path)
            argv += ["--report", path]
        self.stderr = tempfile.TemporaryFile(mode="w+")  # a file, so a chatty child never blocks on a full pipe
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=self.stderr, text=True)
        self.ports: dict[int, int] = {}
        self.names: dict[int, str] = {}
        self.report: dict | None = None
        deadline = time.monotonic() + timeout_s
        while True:
            line = self.proc.stdout.readline()
            if not line:
                self.proc.wait()
                raise RuntimeError(f"sim_bridge exited before ready: {self.stderr_text().strip()}")
            line = line.strip()
            if line == "ready":
                break
            match = _LINE.match(line)
            if match:
                sysid = int(match.group(1))
                self.names[sysid], self.ports[sysid] = match.group(2), int(match.group(3))
            if time.monotonic() > deadline:
                self.proc.kill()
                raise RuntimeError("sim_bridge did not print ready in time")

    def stderr_text(self) -> str:
        """What the child wrote to stderr so far."""
        self.stderr.flush()
        self.stderr.seek(0)
        return self.stderr.read()

    def stop(self, timeout_s: float = 10.0) -> dict | None:
        """SIGTERM, wait, and return the report (None without one)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.report_path is not None and self.report_path.exists() and self.report_path.stat().st_size:
            self.report = json.loads(self.report_path.read_text())
            self.report_path.unlink()
        return self.report

    def __enter__(self) -> SimProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

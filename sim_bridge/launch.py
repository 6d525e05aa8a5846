"""Start ``python -m sim_bridge`` as a child process and read its endpoints: the project's one
launcher of the simulator (the companion's bundled simulator, the tests, the benchmarks).

The child prints a ``vehicle sysid=S name=N port=P`` line per vehicle, then ``ready``, and
nothing more on stdout (cli.main). ``wait_ready`` reads those lines with a selector and a
deadline, so a child that hangs never blocks the caller. Its stderr goes to a file opened
for appending (a chatty child never blocks on a full pipe, and reading the file never
moves where the child writes). ``stop`` sends SIGINT: the simulator writes its report and
exits. A child that does not exit in time is killed; its report is read and its stderr
file closed (``stderr_text`` still gives what it wrote).

    with SimProcess(["--vehicles", "2", "--base-port", "0"]) as sim:
        sim.ports  # {sysid: port}
    sim.report  # the JSON report, read at stop()
"""

from __future__ import annotations

import json
import os
import re
import selectors
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO

_LINE = re.compile(r"^vehicle sysid=(?P<sysid>\d+) name=(?P<name>\S+) port=(?P<port>\d+)$")


class SimStartError(RuntimeError):
    """The simulator did not get to ``ready``: one line that says why."""


class SimProcess:
    """A running simulator child: ``ports`` and ``names`` by sysid once ready, ``report`` after ``stop()``.

    ``report_path``: where the child writes its report (None: a temporary file, removed
    once read; ``report=False``: no report). ``stderr_path``: the child's stderr (None: a
    temporary file, see ``stderr_text``). ``new_session``: the child in its own session, so
    a Ctrl-C at the terminal reaches the parent only. ``preexec_fn``: run in the child
    before the exec (bundled.py asks Linux to end the child with its parent).
    ``ready_timeout_s`` None: the caller calls ``wait_ready`` itself (several simulators
    started together)."""

    def __init__(
        self,
        args: list[str],
        *,
        report: bool = True,
        report_path: Path | None = None,
        stderr_path: Path | None = None,
        cwd: Path | None = None,
        new_session: bool = False,
        preexec_fn: Callable[[], None] | None = None,
        ready_timeout_s: float | None = 20.0,
    ) -> None:
        self.argv = [sys.executable, "-m", "sim_bridge", *args]
        self.report_path: Path | None = None
        self._temporary_report = False
        if report and "--report" not in args:
            if report_path is None:
                fd, path = tempfile.mkstemp(prefix="sim_report_", suffix=".json")
                os.close(fd)
                report_path, self._temporary_report = Path(path), True
            self.report_path = Path(report_path)
            self.argv += ["--report", str(self.report_path)]
        self._stderr_path = stderr_path
        if stderr_path is not None:
            Path(stderr_path).write_bytes(b"")  # a fresh log, appended to from here
        self._stderr: IO[bytes] = open(stderr_path, "ab+") if stderr_path is not None else tempfile.TemporaryFile("ab+")
        self._stderr_kept = ""  # a temporary stderr's text once the file is closed
        try:
            self.proc = subprocess.Popen(
                self.argv,
                stdout=subprocess.PIPE,
                stderr=self._stderr,
                stdin=subprocess.DEVNULL,
                cwd=cwd,
                start_new_session=new_session,
                preexec_fn=preexec_fn,
            )
        except BaseException:
            self._stderr.close()
            raise
        self.ports: dict[int, int] = {}
        self.names: dict[int, str] = {}
        self.report: dict | None = None
        if ready_timeout_s is not None:
            self.wait_ready(ready_timeout_s)

    @property
    def ports_by_name(self) -> dict[str, int]:
        return {self.names[sysid]: port for sysid, port in self.ports.items()}

    def wait_ready(self, timeout_s: float) -> None:
        """Read the endpoint lines up to ``ready``; SimStartError (the child stopped) if it
        exits first or prints no ``ready`` within ``timeout_s``."""
        try:
            self._read_endpoints(timeout_s)
        except BaseException:
            self._halt(timeout_s=10.0)
            self._close_stderr()
            raise

    def _read_endpoints(self, timeout_s: float) -> None:
        assert self.proc.stdout is not None
        with selectors.DefaultSelector() as sel:
            sel.register(self.proc.stdout, selectors.EVENT_READ)
            deadline = time.monotonic() + timeout_s
            buf = b""
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise SimStartError(f"the simulator printed no 'ready' within {timeout_s:g} s")
                if not sel.select(left):
                    continue
                chunk = os.read(self.proc.stdout.fileno(), 4096)
                if not chunk:
                    try:
                        code = self.proc.wait(timeout=5)
                    except subprocess.TimeoutExpired:
                        raise SimStartError("the simulator closed its stdout before 'ready' but did not exit") from None
                    tail = self.stderr_text().strip().splitlines()[-1:] or [f"command: {' '.join(self.argv)}"]
                    raise SimStartError(f"the simulator exited with code {code} before 'ready': {tail[0]}")
                buf += chunk
                *lines, buf = buf.split(b"\n")
                for raw in lines:
                    line = raw.decode("utf-8", "replace").strip()
                    if line == "ready":
                        return
                    match = _LINE.match(line)
                    if match:
                        sysid = int(match["sysid"])
                        self.names[sysid], self.ports[sysid] = match["name"], int(match["port"])

    def stderr_text(self) -> str:
        """What the child wrote to stderr so far (all of it, once it was stopped)."""
        if not self._stderr.closed:
            self._stderr.flush()
            self._stderr.seek(0)
            return self._stderr.read().decode("utf-8", "replace")
        if self._stderr_path is not None:
            return Path(self._stderr_path).read_text(encoding="utf-8", errors="replace")
        return self._stderr_kept

    def _close_stderr(self) -> None:
        if not self._stderr.closed:
            if self._stderr_path is None:
                self._stderr_kept = self.stderr_text()
            self._stderr.close()

    def interrupt(self) -> None:
        """SIGINT the simulator (it writes its report and exits)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)

    def _halt(self, timeout_s: float) -> None:
        """SIGINT, wait, kill after ``timeout_s``."""
        self.interrupt()
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        if self.proc.stdout is not None:
            self.proc.stdout.close()

    def stop(self, timeout_s: float = 10.0) -> dict | None:
        """SIGINT, wait (kill after ``timeout_s``), close the stderr file and return the
        report (None without one)."""
        self._halt(timeout_s)
        self._close_stderr()
        path = self.report_path
        if self.report is None and path is not None and path.exists() and path.stat().st_size:
            try:
                self.report = json.loads(path.read_text(encoding="utf-8"))
            except ValueError:
                self.report = None
        if self._temporary_report and path is not None:
            path.unlink(missing_ok=True)
        return self.report

    def close(self) -> None:
        """Stop the child if it runs (its report read, its stderr file closed), whatever a
        subclass's ``stop`` checks besides."""
        SimProcess.stop(self)

    def __enter__(self) -> SimProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

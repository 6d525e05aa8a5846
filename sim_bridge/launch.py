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

How to start it is one typed value, :class:`SimLaunch`: the command line's options as
fields (argparse in sim_bridge/cli.py stays the command line; ``SimLaunch.to_args`` writes
it, ``SimLaunch.from_args`` reads it with cli.build_parser, each the other's inverse).
The bundled simulator (companion/live/bundled.py) and the tests (tests/live_procs.py)
build their command lines from it:

    launch = SimLaunch(mission=Path("m.yaml"), base_port=0, speedup=5, outages=[Outage(2, 5.0, 15.0)])
    with SimProcess(launch) as sim: ...
    launch.with_args("--loss", "0.1")  # raw options (a user's) parsed into the same value
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import selectors
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from sim_bridge.errors import SimBridgeError
from sim_bridge.faults import (
    GpsGlitch,
    Outage,
    parse_deny_mode,
    parse_directional,
    parse_failure,
    parse_gps_glitch,
    parse_outage,
)
from sim_bridge.wind import GUST_LENGTH_M, parse_wind

if TYPE_CHECKING:
    from sim_bridge.server import SimConfig

_LINE = re.compile(r"^vehicle sysid=(?P<sysid>\d+) name=(?P<name>\S+) port=(?P<port>\d+)$")


class SimStartError(SimBridgeError, RuntimeError):
    """The simulator did not get to ``ready``: one line that says why."""


Directional = float | tuple[float, float] | None  # both directions, or (up, down); None: the option not given


@dataclass(frozen=True)
class SimLaunch:
    """How to start ``python -m sim_bridge``: one field per command-line option of
    sim_bridge/cli.py (meaning and units there and in sim_bridge/README.md), its default
    the option's. Values are typed (paths, numbers, faults.Outage, faults.GpsGlitch, ...);
    repeatable options are tuples (lists given are made tuples). ``to_args`` gives the
    command line (options at their default left out), ``from_args`` reads one back with
    the CLI's own parser: ``SimLaunch.from_args(launch.to_args()) == launch``
    (tests/test_sim_launch_args.py, which also checks every CLI option has its field).

    Directional faults (``loss``, ``latency_ms``, ``jitter_ms``; wall ms for the latter
    two, as on the command line): a number for both directions or (up, down).
    ``signing_key``: the key file (the CLI reads it). ``config()``: the SimConfig the
    simulator would run (cli.config_from_args)."""

    vehicles: int | None = None
    mission: Path | None = None
    network: str | None = None
    base_port: int = 14560
    shared_port: int | None = None
    pack_bytes: int = 0
    out_base: int | None = None
    personality: str = "ardupilot"
    speedup: float = 1.0
    rate_hz: float = 50.0
    report: Path | None = None
    ready_after_s: float = 3.0
    home_spread_m: float = 0.0
    seed: int = 0
    loss: Directional = None
    latency_ms: Directional = None
    jitter_ms: Directional = None
    outages: tuple[Outage, ...] = ()
    failures: tuple[tuple[int, float], ...] = ()  # (sysid, sim time)
    faults_from: str = "start"  # or "first-setpoint" (faults.FAULT_CLOCKS)
    gps_noise_m: float = 0.0
    gps_glitches: tuple[GpsGlitch, ...] = ()
    wind_m_s: tuple[float, float] | None = None  # (east, north)
    gust_std_m_s: float = 0.0
    gust_tau_s: float = 3.0
    gust_length_m: float = GUST_LENGTH_M
    vehicle_model: str = "realistic"
    vehicle_params: dict[str, float] = field(default_factory=dict)
    nav_params: dict[str, float] = field(default_factory=dict)
    signing_key: Path | None = None
    require_signing: bool = False
    refuse_arm: tuple[int, ...] = ()
    deny_modes: tuple[tuple[int, str], ...] = ()  # (sysid, mode)

    def __post_init__(self) -> None:
        for name in _REPEATED:
            object.__setattr__(self, name, tuple(getattr(self, name)))
        for name in ("mission", "report", "signing_key"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, Path):
                object.__setattr__(self, name, Path(value))
        for name in ("loss", "latency_ms", "jitter_ms", "wind_m_s"):
            value = getattr(self, name)
            if isinstance(value, list):
                object.__setattr__(self, name, tuple(value))
        for name in ("vehicle_params", "nav_params"):
            object.__setattr__(self, name, dict(getattr(self, name)))

    def to_args(self) -> list[str]:
        """The sim-bridge command line (after ``python -m sim_bridge``) of this launch."""
        out: list[str] = []
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value == _default(f):
                continue
            flag = _FLAGS[f.name]
            if isinstance(value, bool):
                out.append(flag)
                continue
            for text in _ENCODE.get(f.name, _one)(value):
                # a value that starts with "-" (a negative wind, say) is not taken for an option
                out += [f"{flag}={text}"] if text.startswith("-") else [flag, text]
        return out

    @classmethod
    def from_args(cls, argv: Sequence[str]) -> SimLaunch:
        """The launch of a sim-bridge command line, read by the CLI's parser; ValueError
        (one line naming the option) if that parser or a fault's format rejects it."""
        ns = _parse(argv)
        return cls(**{name: _DECODE.get(name, _same)(getattr(ns, _dest(flag))) for name, flag in _FLAGS.items()})

    def with_args(self, *args: str) -> SimLaunch:
        """This launch with raw command-line options after its own (a later scalar option
        wins, repeatable ones add), read into the same typed value; ValueError as ``from_args``."""
        return SimLaunch.from_args([*self.to_args(), *args]) if args else self

    def config(self) -> SimConfig:
        """The simulator's SimConfig for this launch, built by the CLI (cli.config_from_args:
        its checks; the signing key file read)."""
        from sim_bridge.cli import config_from_args

        return config_from_args(_parse(self.to_args()))


def _parse(argv: Sequence[str]) -> argparse.Namespace:
    from sim_bridge.cli import build_parser

    parser = build_parser()

    def error(message: str):
        raise ValueError(f"sim-bridge: {message}")

    parser.error = error  # type: ignore[method-assign]  # a ValueError, not a usage text and SystemExit
    return parser.parse_args([str(a) for a in argv])


def _dest(flag: str) -> str:
    return flag[2:].replace("-", "_")


def _default(f: dataclasses.Field) -> Any:
    return f.default_factory() if f.default is dataclasses.MISSING else f.default  # type: ignore[misc]


def _num(x: float) -> str:
    """A number as short as it reads back exactly (5 not 5.0; repr if %g would round)."""
    text = f"{x:g}"
    return text if float(text) == x else repr(float(x))


def _one(value: Any) -> list[str]:
    return [_num(value) if isinstance(value, float) else str(value)]


def _directional(value: Directional) -> list[str]:
    if isinstance(value, tuple):
        up, down = value
        return [f"up={_num(up)},down={_num(down)}"]
    return [_num(value)]  # type: ignore[arg-type]


def _read_directional(option: str):
    def read(text: str | None) -> Directional:
        if text is None or text == "":
            return None
        up, down = parse_directional(text, option)  # its checks and messages
        return up if "=" not in text else (up, down)

    return read


def _read_assignments(option: str):
    def read(items: list[str]) -> dict[str, float]:
        from sim_bridge.cli import parse_assignments

        return parse_assignments(items, option)

    return read


def _read_each(parse: Callable[[str], Any]):
    return lambda items: tuple(parse(item) for item in items)


def _same(value: Any) -> Any:
    return value


def _path(value: str | None) -> Path | None:
    return None if value is None else Path(value)


_FLAGS = {  # SimLaunch field -> its sim-bridge option (dest: the flag's name with "_")
    "vehicles": "--vehicles",
    "mission": "--mission",
    "network": "--network",
    "base_port": "--base-port",
    "shared_port": "--shared-port",
    "pack_bytes": "--pack-bytes",
    "out_base": "--out-base",
    "personality": "--personality",
    "speedup": "--speedup",
    "rate_hz": "--rate-hz",
    "report": "--report",
    "ready_after_s": "--ready-after-s",
    "home_spread_m": "--home-spread-m",
    "seed": "--seed",
    "loss": "--loss",
    "latency_ms": "--latency-ms",
    "jitter_ms": "--jitter-ms",
    "outages": "--outage",
    "failures": "--fail",
    "faults_from": "--faults-from",
    "gps_noise_m": "--gps-noise-m",
    "gps_glitches": "--gps-glitch",
    "wind_m_s": "--wind-m-s",
    "gust_std_m_s": "--gust-std-m-s",
    "gust_tau_s": "--gust-tau-s",
    "gust_length_m": "--gust-length-m",
    "vehicle_model": "--vehicle-model",
    "vehicle_params": "--vehicle-param",
    "nav_params": "--nav-param",
    "signing_key": "--signing-key",
    "require_signing": "--require-signing",
    "refuse_arm": "--refuse-arm",
    "deny_modes": "--deny-mode",
}
_REPEATED = ("outages", "failures", "gps_glitches", "refuse_arm", "deny_modes")
_ENCODE: dict[str, Callable[[Any], list[str]]] = {
    "loss": _directional,
    "latency_ms": _directional,
    "jitter_ms": _directional,
    "outages": lambda os_: [f"{o.sysid}:{_num(o.t0_s)}:{_num(o.t1_s)}" for o in os_],
    "failures": lambda fs: [f"{sysid}:{_num(t)}" for sysid, t in fs],
    "gps_glitches": lambda gs: [
        f"{g.sysid}:{_num(g.t0_s)}:{_num(g.t1_s)}:{_num(g.offset_en_m[0])},{_num(g.offset_en_m[1])}" for g in gs
    ],
    "wind_m_s": lambda w: [f"{_num(w[0])},{_num(w[1])}"],
    "vehicle_params": lambda d: [f"{k}={_num(v)}" for k, v in d.items()],
    "nav_params": lambda d: [f"{k}={_num(v)}" for k, v in d.items()],
    "refuse_arm": lambda ids: [str(i) for i in ids],
    "deny_modes": lambda ds: [f"{sysid}:{mode}" for sysid, mode in ds],
}
_DECODE: dict[str, Callable[[Any], Any]] = {
    "mission": _path,
    "report": _path,
    "signing_key": _path,
    "loss": _read_directional("--loss"),
    "latency_ms": _read_directional("--latency-ms"),
    "jitter_ms": _read_directional("--jitter-ms"),
    "outages": _read_each(parse_outage),
    "failures": _read_each(parse_failure),
    "gps_glitches": _read_each(parse_gps_glitch),
    "wind_m_s": parse_wind,
    "vehicle_params": _read_assignments("--vehicle-param"),
    "nav_params": _read_assignments("--nav-param"),
    "refuse_arm": tuple,
    "deny_modes": _read_each(parse_deny_mode),
}


class SimProcess:
    """A running simulator child: ``ports`` and ``names`` by sysid once ready, ``report`` after ``stop()``.

    ``args``: a :class:`SimLaunch` (kept as ``launch``, with the report path filled in; its
    own ``report``, if set, wins) or a sim-bridge command line. ``report_path``: where the
    child writes its report (None: a temporary file, removed once read; ``report=False``:
    no report). ``stderr_path``: the child's stderr (None: a
    temporary file, see ``stderr_text``). ``new_session``: the child in its own session, so
    a Ctrl-C at the terminal reaches the parent only. ``preexec_fn``: run in the child
    before the exec (bundled.py asks Linux to end the child with its parent).
    ``ready_timeout_s`` None: the caller calls ``wait_ready`` itself (several simulators
    started together)."""

    def __init__(
        self,
        args: SimLaunch | list[str],
        *,
        report: bool = True,
        report_path: Path | None = None,
        stderr_path: Path | None = None,
        cwd: Path | None = None,
        new_session: bool = False,
        preexec_fn: Callable[[], None] | None = None,
        ready_timeout_s: float | None = 20.0,
    ) -> None:
        self.launch: SimLaunch | None = None
        self.report_path: Path | None = None
        self._temporary_report = False
        if isinstance(args, SimLaunch):
            self.launch = args
            if report and args.report is not None:
                self.report_path = args.report  # its own report path, read at stop()
            elif report:
                report_path = report_path if report_path is not None else self._temporary_path()
                self.launch = dataclasses.replace(args, report=Path(report_path))
                self.report_path = self.launch.report
            args = self.launch.to_args()
        elif report and "--report" not in args:
            self.report_path = Path(report_path) if report_path is not None else self._temporary_path()
            args = [*args, "--report", str(self.report_path)]
        self.argv = [sys.executable, "-m", "sim_bridge", *args]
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

    def _temporary_path(self) -> Path:
        """A temporary report file, removed once read."""
        fd, path = tempfile.mkstemp(prefix="sim_report_", suffix=".json")
        os.close(fd)
        self._temporary_report = True
        return Path(path)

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

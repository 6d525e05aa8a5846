"""Benchmark of a first run: wall time from process start to the first setpoint.

Run: python benchmarks/bench_first_setpoint.py [--mission missions/static.yaml] [--profile]

Runs the README's first command (``companion --mission missions/static.yaml``: the bundled
simulator, real MAVLink) as ``python -m companion`` from this checkout, first with an empty
numba cache (NUMBA_CACHE_DIR, a temporary directory: the kernels are compiled, as on a fresh
install), then again with the cache that run wrote (loaded). The first setpoint goes out in
the tick that records the first sample, and that sample opens the run directory's
trajectory.csv (companion.live.trajectory_stream): the time to the file's appearance is the
time to the first setpoint (polled every 10 ms). The first sample's leader state is printed
too: a run flies from the mission's start state only if nothing slow came between the
simulator's start and the first setpoint.

The warm run is interrupted (SIGINT: its safe stop brakes the vehicles and stops the
simulator) once it has two samples. The cold run flies on until the companion says the
control step is compiled (companion.compile_law: it flies the law interpreted while a child
process compiles it into the cache), then SWITCH_TAIL_S more, so that the cache is whole
for the warm run; its summary.json gives the formation phase's ticks (interpreted, the
switch, compiled): the longest tick latency and control step; and its trajectory.csv the
ticks missed (a late loop skips ticks: their samples are missing) and the longest interval
between samples within SWITCH_WINDOW_S of the switch.

``--profile`` also compiles the kernels in a fresh process on an empty cache and prints the
time of each top-level kernel (numba's own timers, callees included) and of the two parts of
formation.warmup.prepare.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SWITCH_TAIL_S = 5.0  # flown after the switch to the compiled kernels
SWITCH_WINDOW_S = 2.0  # the samples this far either side of the switch
COMPILED, FAILED = "the control step is compiled", "compiling the control step failed"
UP_FRONT = "before anything flies"  # a fleet too large to fly interpreted: compiled first, no switch

_PROFILE = """
import json, time
from formation import kernels, warmup
t = time.perf_counter()
warmup.prepare(flight=False)
step = time.perf_counter() - t
t = time.perf_counter()
warmup.prepare(flight=True)
flight = time.perf_counter() - t
timers = {}
for d in kernels.dispatchers():
    for sig in d.signatures:
        timers[d.__name__] = d.get_metadata(sig).get("timers", {}).get("compiler_lock", 0.0)
print(json.dumps({"step_s": step, "flight_s": flight, "timers": timers}))
"""


def _env(cache: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["NUMBA_CACHE_DIR"] = str(cache)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])  # this checkout
    return env


class _Lines:
    """A process's stderr read as it comes, each line with the monotonic time it came at."""

    def __init__(self, stream) -> None:
        self.lines: list[tuple[float, str]] = []
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream) -> None:
        for line in stream:
            self.lines.append((time.monotonic(), line.rstrip("\n")))

    def first(self, needle: str) -> float | None:
        return next((t for t, line in self.lines if needle in line), None)

    def text(self) -> str:
        self._thread.join()
        return "\n".join(line for _, line in self.lines)


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def first_setpoint(mission: Path, cache: Path, out: Path, timeout_s: float, until_compiled: bool) -> dict:
    """One run of the companion up to its first setpoint (``until_compiled``: on to the switch
    to the compiled kernels and SWITCH_TAIL_S after it); the seconds from its start, the
    first sample and, with ``until_compiled``, the switch's figures."""
    argv = [sys.executable, "-m", "companion", "--mission", str(mission), "--out", str(out), "--no-figures"]
    traj = out / "trajectory.csv"
    start = time.monotonic()
    proc = subprocess.Popen(
        argv, cwd=ROOT, env=_env(cache), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    err = _Lines(proc.stderr)
    switched = None
    try:
        while not traj.exists():
            if proc.poll() is not None:
                raise RuntimeError(f"companion exited ({proc.returncode}) before its first setpoint: {err.text()}")
            if time.monotonic() - start > timeout_s:
                raise RuntimeError(f"no setpoint within {timeout_s:g} s")
            time.sleep(0.01)
        elapsed = time.monotonic() - start
        rows = []
        while len(rows) < 2 and time.monotonic() - start < elapsed + 5.0:  # the rows are flushed once a second
            time.sleep(0.1)
            rows = _rows(traj)
        until_compiled = until_compiled and err.first(UP_FRONT) is None
        while until_compiled and proc.poll() is None and err.first(COMPILED) is None and err.first(FAILED) is None:
            if time.monotonic() - start > timeout_s:
                raise RuntimeError(f"not compiled within {timeout_s:g} s")
            time.sleep(0.1)
        switched = err.first(COMPILED)
        if until_compiled and switched is None and proc.poll() is not None:
            raise RuntimeError(f"companion exited ({proc.returncode}) before the switch: {err.text()}")
        if switched is not None:
            time.sleep(SWITCH_TAIL_S)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)  # the safe stop: brake, stop the simulator, save the run
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    stderr = err.text()
    leader = next((r for r in rows if r["role"] == "leader"), None)
    got = {
        "first_setpoint_s": elapsed,
        "leader": None
        if leader is None
        else {k: float(leader[k]) for k in ("time_s", "x_m", "y_m", "vx_m_s", "vy_m_s")} | {"name": leader["vehicle"]},
        "compile_notice": "compiling the control step" in stderr,
        "compiled_up_front": UP_FRONT in stderr,
    }
    if until_compiled:
        got["compiled_s"] = None if switched is None else switched - start
        got["compile_failed"] = FAILED in stderr
        if switched is not None:
            got["switch"] = _switch(out, switched - start - elapsed)
    return got


def _switch(out: Path, after_first_s: float) -> dict:
    """The formation phase's timing (summary.json: ticks interpreted, the switch, compiled) and
    the longest interval between samples within SWITCH_WINDOW_S of the switch, ``after_first_s``
    after the first setpoint."""
    timing = json.loads((out / "summary.json").read_text())["timing"]
    times = sorted({float(r["time_s"]) for r in _rows(out / "trajectory.csv")})
    dt = min(b - a for a, b in zip(times, times[1:]))  # the control period: ticks come on its grid
    at = times[0] + after_first_s
    near = [t for t in times if abs(t - at) <= SWITCH_WINDOW_S]
    return {
        "at_sample_s": round(at, 2),
        "longest_sample_interval_s": round(max(b - a for a, b in zip(near, near[1:])), 3),
        "ticks": timing["ticks"],
        "missed_ticks": round((times[-1] - times[0]) / dt) + 1 - len(times),
        "tick_latency_ms": timing["tick_latency_ms"],
        "control_step_ms": timing["control_step_ms"],
    }


def profile(cache: Path) -> dict:
    done = subprocess.run(
        [sys.executable, "-c", _PROFILE], cwd=ROOT, env=_env(cache), capture_output=True, text=True, check=True
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--mission", type=Path, default=Path("missions/static.yaml"))
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds to wait for the first setpoint")
    parser.add_argument("--profile", action="store_true", help="also time the compilation of each kernel")
    args = parser.parse_args()
    mission = args.mission if args.mission.is_absolute() else ROOT / args.mission
    with tempfile.TemporaryDirectory(prefix="bench-first-setpoint-") as tmp:
        cache = Path(tmp) / "numba-cache"
        cache.mkdir()
        results = {}
        for label in ("cold", "warm"):
            out = Path(tmp) / f"run-{label}"
            results[label] = got = first_setpoint(mission, cache, out, args.timeout, until_compiled=label == "cold")
            lead = got["leader"]
            state = (
                f"; {lead['name']} at ({lead['x_m']:.1f}, {lead['y_m']:.1f}) moving ({lead['vx_m_s']:.2f}, "
                f"{lead['vy_m_s']:.2f}) m/s at t={lead['time_s']:.2f} s"
                if lead
                else ""
            )
            print(f"{label} cache: first setpoint {got['first_setpoint_s']:.1f} s after the start{state}", flush=True)
            if got.get("switch"):
                sw = got["switch"]
                print(
                    f"  compiled {got['compiled_s']:.1f} s after the start, switched at t={sw['at_sample_s']:.1f} s; "
                    f"longest interval between samples within {SWITCH_WINDOW_S:g} s of it "
                    f"{sw['longest_sample_interval_s'] * 1e3:.0f} ms; over {sw['ticks']} ticks: tick latency max "
                    f"{sw['tick_latency_ms']['max']:.1f} ms (p99 {sw['tick_latency_ms']['p99']:.1f}), control step "
                    f"max {sw['control_step_ms']['max']:.1f} ms (p99 {sw['control_step_ms']['p99']:.1f}), "
                    f"{sw['missed_ticks']} missed",
                    flush=True,
                )
            elif got["compiled_up_front"]:
                print("  compiled before anything flew: too many vehicles to fly the law interpreted", flush=True)
            elif label == "cold":
                print("  the companion did not say the control step was compiled", flush=True)
        if args.profile:
            fresh = Path(tmp) / "numba-cache-profile"
            fresh.mkdir()
            prof = profile(fresh)
            print(f"compile, empty cache: control step {prof['step_s']:.1f} s, offline flight {prof['flight_s']:.1f} s")
            top = sorted(prof["timers"].items(), key=lambda kv: -kv[1])[:8]
            print("  per kernel (callees included): " + ", ".join(f"{name} {s:.1f} s" for name, s in top))
            results["profile"] = prof
    print(json.dumps({k: v for k, v in results.items() if k != "profile"}, indent=2))


if __name__ == "__main__":
    main()

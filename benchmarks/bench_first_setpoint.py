"""Benchmark of a first run: wall time from process start to the first setpoint.

Run: python benchmarks/bench_first_setpoint.py [--mission missions/static.yaml] [--profile]

Runs the README's first command (``companion --mission missions/static.yaml``: the bundled
simulator, real MAVLink) as ``python -m companion`` from this checkout, first with an empty
numba cache (NUMBA_CACHE_DIR, a temporary directory: the kernels are compiled, as on a fresh
install), then again with the cache that run wrote (loaded). The first setpoint goes out in
the tick that records the first sample, and that sample opens the run directory's
trajectory.csv (companion.live.trajectory_stream): the time to the file's appearance is the
time to the first setpoint (polled every 10 ms). The companion is then interrupted (SIGINT:
its safe stop brakes the vehicles and stops the simulator). The first sample's leader state
is printed too: a run flies from the mission's start state only if nothing slow came between
the simulator's start and the first setpoint.

``--profile`` also compiles the kernels in a fresh process on an empty cache and prints the
time of each top-level kernel (numba's own timers, callees included) and of the two parts of
formation.kernels.prepare.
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
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_PROFILE = """
import json, time
from formation import kernels
t = time.perf_counter()
kernels.prepare(flight=False)
step = time.perf_counter() - t
t = time.perf_counter()
kernels.prepare(flight=True)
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


def first_setpoint(mission: Path, cache: Path, out: Path, timeout_s: float) -> dict:
    """One run of the companion up to its first setpoint; the seconds from its start and the first sample."""
    argv = [sys.executable, "-m", "companion", "--mission", str(mission), "--out", str(out), "--no-figures"]
    traj = out / "trajectory.csv"
    start = time.monotonic()
    proc = subprocess.Popen(
        argv, cwd=ROOT, env=_env(cache), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    try:
        while not traj.exists():
            if proc.poll() is not None:
                raise RuntimeError(
                    f"companion exited ({proc.returncode}) before its first setpoint: {proc.stderr.read()}"
                )
            if time.monotonic() - start > timeout_s:
                raise RuntimeError(f"no setpoint within {timeout_s:g} s")
            time.sleep(0.01)
        elapsed = time.monotonic() - start
        rows = []
        while len(rows) < 2 and time.monotonic() - start < elapsed + 5.0:  # the rows are flushed once a second
            time.sleep(0.1)
            with open(traj, newline="") as fh:
                rows = list(csv.DictReader(fh))
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)  # the safe stop: brake, stop the simulator, save the run
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        stderr = proc.stderr.read() if proc.stderr else ""
    leader = next((r for r in rows if r["role"] == "leader"), None)
    return {
        "first_setpoint_s": elapsed,
        "leader": None
        if leader is None
        else {k: float(leader[k]) for k in ("time_s", "x_m", "y_m", "vx_m_s", "vy_m_s")} | {"name": leader["vehicle"]},
        "compile_notice": "compiling the control step" in stderr,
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
            results[label] = got = first_setpoint(mission, cache, Path(tmp) / f"run-{label}", args.timeout)
            lead = got["leader"]
            state = (
                f"; {lead['name']} at ({lead['x_m']:.1f}, {lead['y_m']:.1f}) moving ({lead['vx_m_s']:.2f}, "
                f"{lead['vy_m_s']:.2f}) m/s at t={lead['time_s']:.2f} s"
                if lead
                else ""
            )
            print(f"{label} cache: first setpoint {got['first_setpoint_s']:.1f} s after the start{state}", flush=True)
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

"""The companion flying N vehicles over MAVLink against the bundled simulator, on this machine.

For each N this writes a fleet mission (groups of eight in a 3 x 3 block, 12 m apart,
blocks 60 m apart, all cruising east at 3 m/s from an airborne start, goals far away,
so every run lasts ``--mission-s`` of mission time and ends by ``duration_s``), runs

    companion --mission M --no-status --no-figures

(the companion starts one sim-bridge per network of at most 254 vehicles, in other
processes; ``--sim-ports`` auto: a port per vehicle for a mission without networks, each
network's vehicles behind one port with packed datagrams (as a radio or router) for one
with networks, which these fleet missions have from 255 vehicles on, split by the
companion; ``vehicle`` or ``network`` for every case) and reads what the run reports in
summary.json (``timing``: ticks, missed ticks, tick latency, control step, CPU and peak
memory of the companion during the formation phase; the simulators' own CPU from their
reports). In the same run, a third of the way through the formation phase and so under
the same load, it measures the raw pymavlink cost of the same messages: the datagrams
the companion received (read back from telemetry.tlog) parsed with pymavlink alone, one
parser per vehicle as a plain client would, and the messages it sent packed with
pymavlink alone, N of each per tick period as a client's loop would (the companion works
in bursts too, with its caches cold between them), so the companion's cost per vehicle
per tick is given as a ratio. The same figures timed in one tight loop after the run are
kept as parse_us_after / pack_us_after (ratio_hot): the lower bound of what pymavlink
costs.

    python benchmarks/bench_live.py                              # N = 10 ... 1000 at 20 Hz, 1000 at 10 Hz
    python benchmarks/bench_live.py --cases 250@20,1000@10 --mission-s 30
    python benchmarks/bench_live.py --swarm missions/swarm-100.yaml   # the shipped swarm, too
    python benchmarks/bench_live.py --cases 500@20,1000@10 --law-stub    # the MAVLink shell alone
    python benchmarks/bench_live.py --cases 500@20 --sim-ports vehicle   # a UDP port per vehicle

Definitions (docs/benchmarks.md repeats them): missed ticks = ticks the control loop
skipped because it fell more than a period behind, over the ticks due; tick latency =
from the wake-up that brought the tick's newest telemetry in to the last setpoint of the
tick written to its socket; companion cost per vehicle per tick = companion CPU in the
formation phase minus the control step, over ticks x N; raw cost = pymavlink's parse of
the datagrams received plus its pack of the setpoints sent, over ticks x N.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from companion.live.bundled import PORT_LAYOUTS
from companion.mission_file import load_mission

REPO = Path(__file__).resolve().parents[1]
DEFAULT_CASES = "10@20,50@20,100@20,250@20,500@20,1000@20,1000@10"
GROUP = 8
SLOT_M = 12.0
BLOCK_M = 60.0
CRUISE_M_S = 3.0


def fleet_mission(n: int, rate_hz: float, mission_s: float) -> dict:
    """N vehicles in groups of eight (leader and seven followers in a 3 x 3 block), blocks
    on a square grid BLOCK_M apart, all cruising east from an airborne start."""
    groups = []
    n_groups = math.ceil(n / GROUP)
    side = math.ceil(math.sqrt(n_groups))
    slots = [(-SLOT_M * (k % 3), -SLOT_M * (k // 3)) for k in range(9)]
    for g in range(n_groups):
        east, north = BLOCK_M * (g % side), BLOCK_M * (g // side)
        vehicles = []
        for k in range(min(GROUP, n - GROUP * g)):
            de, dn = slots[k]
            vehicles.append(
                {
                    "name": f"u{GROUP * g + k}",
                    "role": "leader" if k == 0 else "follower",
                    "position_m": [east + de, north + dn],
                    "velocity_m_s": [CRUISE_M_S, 0.0],
                    "offset_m": [de, dn],
                }
            )
        groups.append(
            {
                "name": f"g{g}",
                "goal_m": [east + 100_000.0, north],
                "altitude_m": 20.0,
                "topology": "complete",
                "vehicles": vehicles,
            }
        )
    return {
        "scene": f"fleet-{n}",
        "start": "airborne",
        "end": "hold",
        "time_step_s": round(1.0 / rate_hz, 6),
        "duration_s": float(mission_s),
        "hold_s": 1.0,
        "leader": {"cruise_speed_m_s": CRUISE_M_S},
        "groups": groups,
    }


# --------------------------------------------------------------------------- the raw pymavlink cost


def tlog_packets(path: Path, own_sysid: int = 255) -> tuple[list[bytes], list[bytes]]:
    """(received, sent) packets of a telemetry.tlog (8-byte stamp + one frame each)."""
    data = path.read_bytes()
    received, sent, i = [], [], 0
    while i + 8 + 12 <= len(data):
        j = i + 8
        if data[j] == 0xFD:
            size = 12 + data[j + 1] + (13 if data[j + 2] & 1 else 0)
            src = data[j + 5]
        elif data[j] == 0xFE:
            size, src = 8 + data[j + 1], data[j + 3]
        else:
            break
        (sent if src == own_sysid else received).append(data[j : j + size])
        i = j + size
    return received, sent


def raw_costs_us(
    received: list[bytes], sent: list[bytes], sample: int, paced: tuple[int, float] | None = None
) -> tuple[float, float]:
    """pymavlink alone: CPU microseconds to parse one received datagram (a parser per
    vehicle, as a plain client would keep) and to pack one of the sent messages again,
    over the last ``sample`` of each. ``paced`` = (messages per tick, tick period s): one
    tick's worth at a time, then a sleep to the next tick, as a client's loop runs (and
    as the companion's caches go cold between ticks); None: in one tight loop."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    rx, tx = received[-sample:], sent[-sample:]
    parsers: dict[int, object] = {}
    for frame in rx:
        if frame[5] not in parsers:
            p = mavlink.MAVLink(None)
            p.robust_parsing = True
            parsers[frame[5]] = p
    decoder = mavlink.MAVLink(None)
    decoder.robust_parsing = True
    messages = [m for frame in tx for m in (decoder.parse_buffer(frame) or []) if m.get_type() != "BAD_DATA"]
    sender = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    rebuilt = [(type(m), {name: getattr(m, name) for name in m.get_fieldnames()}) for m in messages]

    def parse(chunk):
        for frame in chunk:
            parsers[frame[5]].parse_buffer(frame)

    def pack(chunk):
        for cls, fields in chunk:
            cls(**fields).pack(sender)
            sender.seq = (sender.seq + 1) & 0xFF

    costs = []
    for items, work in ((rx, parse), (rebuilt, pack)):
        per_tick, period = paced if paced is not None else (len(items) or 1, 0.0)
        cpu = 0.0
        for k in range(0, len(items), per_tick):
            t0, c0 = time.perf_counter(), time.process_time()
            work(items[k : k + per_tick])
            cpu += time.process_time() - c0
            time.sleep(max(0.0, period - (time.perf_counter() - t0)))
        costs.append(cpu / max(len(items), 1) * 1e6)
    return costs[0], costs[1]


# --------------------------------------------------------------------------- one case


def load_now() -> str:
    return "/".join(f"{x:.1f}" for x in os.getloadavg())


def _in_run_costs(
    proc: subprocess.Popen, out: Path, mission_s: float, sample: int, n: int, rate_hz: float, speedup: float
) -> tuple[float, float] | None:
    """The raw costs timed while the run goes on (the same machine, the same load), once the
    formation phase is a third through, on the datagrams of telemetry.tlog so far, paced
    one tick's worth per tick period."""
    events, started = out / "events.log", None
    while proc.poll() is None:
        text = events.read_text() if events.exists() else ""
        if started is None and "formation flight" in text:
            started = time.monotonic()
        if started is not None and time.monotonic() - started >= mission_s / 3:
            received, sent = tlog_packets(out / "telemetry.tlog")
            return raw_costs_us(received, sent, sample, paced=(max(1, n), 1.0 / (rate_hz * speedup)))
        time.sleep(0.2)
    return None


def run_case(
    mission: Path,
    out: Path,
    rate_hz: float,
    speedup: float,
    sample: int,
    timeout_s: float,
    law_stub: bool = False,
    sim_ports: str = "auto",
) -> dict:
    """Fly ``mission`` with the companion against its bundled simulators; the figures of the run
    (``law_stub``: the control law replaced by stub_law.py's cruise hold)."""
    load_before = load_now()
    t0 = time.monotonic()
    program = [str(REPO / "benchmarks" / "stub_law.py")] if law_stub else ["-m", "companion"]
    err_path = out.with_name(out.name + ".stderr")  # a file, not a pipe: a run that logs much never blocks on it
    err = open(err_path, "w")
    proc = subprocess.Popen(
        [
            sys.executable,
            *program,
            "--mission",
            str(mission),
            "--out",
            str(out),
            "--no-status",
            "--no-figures",
            "--sim-speedup",
            f"{speedup:g}",
            "--sim-ports",
            sim_ports,
        ],
        stdout=subprocess.DEVNULL,
        stderr=err,
        cwd=REPO,
    )
    try:
        planned = load_mission(mission)
        in_run = _in_run_costs(proc, out, planned.duration_s / speedup, sample, len(planned.vehicles), rate_hz, speedup)
        proc.wait(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
        err.close()
    stderr = err_path.read_text(errors="replace")
    wall = time.monotonic() - t0
    summary = json.loads((out / "summary.json").read_text())
    timing = summary.get("timing") or {}
    report = summary.get("sim_report") or {}
    received, sent = tlog_packets(out / "telemetry.tlog")
    after = raw_costs_us(received, sent, sample)
    parse_us, pack_us = in_run or after
    n, ticks = timing.get("vehicles", 0), timing.get("ticks", 0)
    per_tick = max(ticks, 1) * max(n, 1)
    cpu, step_cpu = timing.get("formation_cpu_s") or 0.0, timing.get("control_step_cpu_s") or 0.0
    companion_us = (cpu - step_cpu) / per_tick * 1e6
    kernel_us = (timing.get("formation_kernel_cpu_s") or 0.0) / per_tick * 1e6
    counts = (timing.get("messages_in") or 0, timing.get("messages_out") or 0)
    raw_us = (parse_us * counts[0] + pack_us * counts[1]) / per_tick
    raw_hot_us = (after[0] * counts[0] + after[1] * counts[1]) / per_tick
    sims = report.get("networks") or ({None: report} if report else {})
    phase_s = timing.get("formation_wall_s") or 0.0
    return {
        "vehicles": n,
        "rate_hz": rate_hz,
        "exit_code": proc.returncode,
        "end_reason": summary.get("end_reason"),
        "wall_s": round(wall, 1),
        "ticks": ticks,
        "skipped": timing.get("skipped_ticks"),
        "missed_pct": timing.get("missed_ticks_pct"),
        "latency_ms": timing.get("tick_latency_ms"),
        "latency_without_step_ms": timing.get("tick_latency_without_step_ms"),
        "step_ms": timing.get("control_step_ms"),
        "companion_cpu_pct": round(100 * cpu / phase_s, 1) if phase_s else None,
        "step_cpu_pct": round(100 * step_cpu / phase_s, 1) if phase_s else None,
        "sim_processes": len(sims),
        "sim_ports": sim_ports,
        "sim_cpu_pct": round(100 * (report.get("cpu_s") or 0.0) / wall, 1),
        "sim_max_lag_s": report.get("max_lag_s"),
        "sim_collisions": summary.get("sim_collisions"),
        "rss_peak_mb": timing.get("rss_peak_mb"),
        "messages_in": timing.get("messages_in"),
        "messages_out": timing.get("messages_out"),
        "parse_us": round(parse_us, 2),
        "pack_us": round(pack_us, 2),
        "raw_timed": "in the run" if in_run else "after the run",
        "parse_us_after": round(after[0], 2),
        "pack_us_after": round(after[1], 2),
        "companion_us_per_vehicle_tick": round(companion_us, 1),
        "kernel_us_per_vehicle_tick": round(kernel_us, 1),
        "raw_us_per_vehicle_tick": round(raw_us, 1),
        "ratio": round(companion_us / raw_us, 2) if raw_us else None,
        "ratio_hot": round(companion_us / raw_hot_us, 2) if raw_hot_us else None,
        "ratio_user": round((companion_us - kernel_us) / raw_us, 2) if raw_us else None,
        "load_before": load_before,
        "load_after": load_now(),
        "stderr_tail": stderr[-400:] if proc.returncode > 1 else "",
    }


# --------------------------------------------------------------------------- output


def machine() -> str:
    cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")), "?")
    import numpy

    return (
        f"{os.cpu_count()} CPUs ({cpu}), Python {platform.python_version()}, numpy {numpy.__version__}, "
        f"{platform.platform()}"
    )


def others() -> str:
    """The busiest processes not of this benchmark (what else was running)."""
    try:
        out = subprocess.run(
            ["ps", "-eo", "pcpu,comm", "--sort=-pcpu", "--no-headers"], capture_output=True, text=True, timeout=5
        ).stdout.splitlines()
    except (OSError, subprocess.SubprocessError):
        return "?"
    return ", ".join(" ".join(line.split()[::-1]) + "%" for line in out[:5])


def _ms(d: dict | None, key: str) -> str:
    return "-" if not d else f"{d[key]:.1f}"


def table(rows: list[dict]) -> str:
    head = (
        "| vehicles | rate | sims | missed ticks | tick latency p50 / p99 | without the step p50 / p99 "
        "| control step p50 / p99 | companion CPU (step) | sims CPU | companion (kernel) / raw per vehicle-tick "
        "| ratio (without the kernel) | peak RSS | load |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        lines.append(
            f"| {r['label']} | {r['rate_hz']:g} Hz | {r['sim_processes']} | {r['missed_pct']} % "
            f"| {_ms(r['latency_ms'], 'p50')} / {_ms(r['latency_ms'], 'p99')} ms "
            f"| {_ms(r['latency_without_step_ms'], 'p50')} / {_ms(r['latency_without_step_ms'], 'p99')} ms "
            f"| {_ms(r['step_ms'], 'p50')} / {_ms(r['step_ms'], 'p99')} ms "
            f"| {r['companion_cpu_pct']} % ({r['step_cpu_pct']} %) | {r['sim_cpu_pct']} % "
            f"| {r['companion_us_per_vehicle_tick']} ({r['kernel_us_per_vehicle_tick']}) "
            f"/ {r['raw_us_per_vehicle_tick']} us "
            f"| {r['ratio']} ({r['ratio_user']}) "
            f"| {r['rss_peak_mb']} MiB | {r['load_before']} |"
        )
    return "\n".join(lines)


def parse_cases(text: str) -> list[tuple[int, float]]:
    cases = []
    for item in text.split(","):
        n, _, hz = item.partition("@")
        cases.append((int(n), float(hz or 20)))
    return cases


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=DEFAULT_CASES, help="N@Hz,... (default %(default)s)")
    ap.add_argument("--mission-s", type=float, default=30.0, help="mission seconds of each run")
    ap.add_argument("--swarm", metavar="PATH", help="also fly this shipped mission (e.g. missions/swarm-100.yaml)")
    ap.add_argument("--swarm-speedup", type=float, default=1.0)
    ap.add_argument("--sample", type=int, default=20000, help="messages of each direction timed with pymavlink")
    ap.add_argument(
        "--sim-ports",
        choices=PORT_LAYOUTS,
        default="auto",
        help="the companion's --sim-ports: a port per vehicle, or per network (packed datagrams); auto: "
        "per network from 255 vehicles on (the runs with networks)",
    )
    ap.add_argument("--json", metavar="PATH", help="write every figure here too")
    ap.add_argument(
        "--law-stub",
        action="store_true",
        help="the control law replaced by a cruise hold (benchmarks/stub_law.py): the MAVLink shell alone",
    )
    args = ap.parse_args()
    print(f"machine: {machine()}", flush=True)
    print(f"busiest processes at the start: {others()}", flush=True)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_live_") as tmp:
        cases: list[tuple[str, float, Path | None]] = [(f"{n}", hz, None) for n, hz in parse_cases(args.cases)]
        if args.swarm:
            rate = 1.0 / load_mission(args.swarm).time_step_s
            cases.append((Path(args.swarm).stem, rate, Path(args.swarm)))
        for label, hz, path in cases:
            if path is None:
                path = Path(tmp) / f"fleet-{label}-{hz:g}.yaml"
                path.write_text(yaml.safe_dump(fleet_mission(int(label), hz, args.mission_s), sort_keys=False))
                timeout, speedup = args.mission_s * 4 + 180, 1.0
            else:
                timeout, speedup = 1200.0, args.swarm_speedup
            row = run_case(
                path,
                Path(tmp) / f"run-{label}-{hz:g}",
                hz,
                speedup,
                args.sample,
                timeout,
                args.law_stub,
                args.sim_ports,
            )
            row["label"] = (
                label + ("" if speedup == 1.0 else f" ({speedup:g}x)") + (" (law stub)" if args.law_stub else "")
            )
            rows.append(row)
            print(json.dumps(row), flush=True)
    print(f"busiest processes at the end: {others()}", flush=True)
    print(table(rows))
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": machine(), "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()

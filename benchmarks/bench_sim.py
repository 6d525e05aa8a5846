"""How many vehicles one sim-bridge process serves in real time (50 Hz physics, 10 Hz position each).

For each vehicle count N this starts ``sim-bridge --vehicles N --base-port 0`` (ArduPilot
personality: nothing streams until asked), and one client socket per vehicle, bound to
127.0.0.1, asks each vehicle for GLOBAL_POSITION_INT and LOCAL_POSITION_NED at 10 Hz with
MAV_CMD_SET_MESSAGE_INTERVAL, as a real client must, and keeps sending a 1 Hz GCS heartbeat.
Over a measurement window it counts what arrives (raw MAVLink framing, so the client stays
cheap) and derives:

- the delivered rate of each stream per vehicle (mean and the worst vehicle),
- the real-time factor: advance of GLOBAL_POSITION_INT.time_boot_ms (the vehicle's clock, divided
  by its clock rate: PX4's runs 2.4 % slow) over the advance of the wall clock, averaged over
  vehicles (1.00 = real time),
- the simulator's CPU use from /proc/PID/stat, and its own counters from the --report JSON.

A count is "real time" when the real-time factor is at least 0.98 and the worst vehicle gets
at least 9 Hz of both streams. Usage::

    python benchmarks/bench_sim.py                      # N = 25, 50, 100, 200, 254, 300

System ids are one byte and 255 is the GCS, so one MAVLink simulator process has at most
254 vehicles; 300 is tried to show the simulator's own refusal.
    python benchmarks/bench_sim.py --counts 50,100 --personality ardupilot,px4 --write-docs docs/benchmarks.md
    python benchmarks/bench_sim.py --counts 254 --headroom-hz 25,50   # faster streams at the largest count
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import selectors
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

MSG_LOCAL_POSITION_NED = 32
MSG_GLOBAL_POSITION_INT = 33
MSG_COMMAND_ACK = 77
STREAM_IDS = (MSG_GLOBAL_POSITION_INT, MSG_LOCAL_POSITION_NED)
CLK_TCK = os.sysconf("SC_CLK_TCK")


# --------------------------------------------------------------------------- wire helpers


def iter_frames(data: bytes):
    """(msgid, payload) of each MAVLink v1/v2 frame in a datagram; stops at garbage."""
    i, n = 0, len(data)
    while i + 8 <= n:
        magic = data[i]
        if magic == 0xFD:
            plen, incompat = data[i + 1], data[i + 2]
            msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            yield msgid, data[i + 10 : i + 10 + plen]
            i += 12 + plen + (13 if incompat & 1 else 0)
        elif magic == 0xFE:
            plen = data[i + 1]
            yield data[i + 5], data[i + 6 : i + 6 + plen]
            i += 8 + plen
        else:
            return


def stream_requests(codec: mavlink.MAVLink, sysid: int, rate_hz: float) -> list[bytes]:
    """Packed SET_MESSAGE_INTERVAL commands for both position streams of one vehicle."""
    return [
        codec.command_long_encode(
            sysid, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e6 / rate_hz, 0, 0, 0, 0, 0
        ).pack(codec)
        for msg_id in STREAM_IDS
    ]


def heartbeat(codec: mavlink.MAVLink) -> bytes:
    return codec.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(codec)


# --------------------------------------------------------------------------- per-vehicle counting


@dataclass
class VehicleStats:
    sysid: int
    port: int
    sock: socket.socket
    requests: list[bytes]
    acks: int = 0
    seen: set[int] = field(default_factory=set)
    counts: dict[int, int] = field(default_factory=lambda: {m: 0 for m in STREAM_IDS})
    first_boot_ms: int | None = None
    first_wall_s: float = 0.0
    last_boot_ms: int | None = None
    last_wall_s: float = 0.0

    def take(self, data: bytes, now_s: float, counting: bool) -> None:
        for msgid, payload in iter_frames(data):
            if msgid == MSG_COMMAND_ACK:
                self.acks += 1
            elif msgid in self.counts:
                self.seen.add(msgid)
                if not counting:
                    continue
                self.counts[msgid] += 1
                if msgid == MSG_GLOBAL_POSITION_INT and len(payload) >= 4:
                    boot_ms = int.from_bytes(payload[:4], "little")
                    if self.first_boot_ms is None:
                        self.first_boot_ms, self.first_wall_s = boot_ms, now_s
                    self.last_boot_ms, self.last_wall_s = boot_ms, now_s

    def rtf(self) -> float | None:
        if self.first_boot_ms is None or self.last_wall_s - self.first_wall_s < 1.0:
            return None
        return (self.last_boot_ms - self.first_boot_ms) / 1000.0 / (self.last_wall_s - self.first_wall_s)


# --------------------------------------------------------------------------- one run


def sim_command() -> list[str]:
    exe = shutil.which("sim-bridge")
    return [exe] if exe else [sys.executable, "-m", "sim_bridge"]


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def start_sim(n: int, personality: str, rate_hz: float, report: Path) -> tuple[subprocess.Popen[str], dict[int, int]]:
    cmd = [
        *sim_command(),
        "--vehicles",
        str(n),
        "--base-port",
        "0",
        "--personality",
        personality,
        "--ready-after-s",
        "0",
        "--rate-hz",
        str(rate_hz),
        "--report",
        str(report),
    ]
    err_path = report.with_suffix(".stderr")
    with err_path.open("w") as err:
        proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=err, stdin=subprocess.DEVNULL, text=True, start_new_session=True
        )
    ports: dict[int, int] = {}
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + 30.0 + 0.1 * n
    buf = ""
    assert proc.stdout is not None
    while "ready" not in buf.splitlines():
        if time.monotonic() > deadline or proc.poll() is not None:
            stop_sim(proc)
            why = err_path.read_text().strip().splitlines()[-1:] or ["no output"]
            raise RuntimeError(f"sim-bridge with {n} vehicles did not get ready: {why[0]}")
        if sel.select(timeout=0.5):
            chunk = os.read(proc.stdout.fileno(), 65536).decode()
            if not chunk:
                continue
            buf += chunk
    sel.close()
    for line in buf.splitlines():
        if line.startswith("vehicle "):
            kv = dict(t.split("=", 1) for t in line.split()[1:] if "=" in t)
            ports[int(kv["sysid"])] = int(kv["port"])
    return proc, ports


def stop_sim(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(10.0)
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(5.0)


def run_count(n: int, personality: str, rate_hz: float, stream_hz: float, warmup_s: float, measure_s: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        report_path = Path(tmp) / "report.json"
        proc, ports = start_sim(n, personality, rate_hz, report_path)
        codec = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        sel = selectors.DefaultSelector()
        vehicles: list[VehicleStats] = []
        try:
            if len(ports) != n:
                raise RuntimeError(f"sim-bridge printed {len(ports)} vehicle lines for {n} vehicles")
            for sysid, port in sorted(ports.items()):
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sock.bind(("127.0.0.1", 0))
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
                sock.setblocking(False)
                v = VehicleStats(sysid, port, sock, stream_requests(codec, sysid, stream_hz))
                vehicles.append(v)
                sel.register(sock, selectors.EVENT_READ, v)
            hb = heartbeat(codec)
            t_start = time.monotonic()
            t_measure = t_end = None
            next_hb = next_req = t_start
            cpu0 = client_cpu0 = 0.0
            while True:
                now = time.monotonic()
                if proc.poll() is not None:
                    raise RuntimeError(f"sim-bridge exited with {proc.returncode} during the run")
                if now >= next_hb:
                    for v in vehicles:
                        v.sock.sendto(hb, ("127.0.0.1", v.port))
                    next_hb += 1.0
                if t_measure is None and now >= next_req:  # (re)request until every vehicle acked
                    for v in vehicles:
                        if v.acks < len(STREAM_IDS):
                            for pkt in v.requests:
                                v.sock.sendto(pkt, ("127.0.0.1", v.port))
                    next_req = now + 1.0
                if t_measure is None:
                    ready = all(v.acks >= len(STREAM_IDS) and v.seen >= set(STREAM_IDS) for v in vehicles)
                    if (ready and now - t_start >= warmup_s) or now - t_start > warmup_s + 20.0:
                        t_measure, t_end = now, now + measure_s
                        cpu0, client_cpu0 = cpu_s(proc.pid), time.process_time()
                elif now >= t_end:
                    break
                for key, _ in sel.select(timeout=0.05):
                    v = key.data
                    while True:
                        try:
                            data = v.sock.recv(65536)
                        except (BlockingIOError, ConnectionRefusedError):
                            break
                        v.take(data, time.monotonic(), t_measure is not None)
            window_s = time.monotonic() - t_measure
            sim_cpu = (cpu_s(proc.pid) - cpu0) / window_s
            client_cpu = (time.process_time() - client_cpu0) / window_s
        finally:
            sel.close()
            for v in vehicles:
                v.sock.close()
            stop_sim(proc)
        report = json.loads(report_path.read_text()) if report_path.exists() else {}
    rates = {m: [v.counts[m] / window_s for v in vehicles] for m in STREAM_IDS}
    # a PX4 vehicle's clock runs slow by design (time_boot_ms and its stream periods): measure the simulator against it
    clock_rate = report.get("model", {}).get("nav_params", {}).get("clock_rate", 1.0)
    rtfs = [r / clock_rate for v in vehicles if (r := v.rtf()) is not None]
    result = {
        "n": n,
        "gpi_mean_hz": sum(rates[MSG_GLOBAL_POSITION_INT]) / n,
        "gpi_min_hz": min(rates[MSG_GLOBAL_POSITION_INT]),
        "lpn_mean_hz": sum(rates[MSG_LOCAL_POSITION_NED]) / n,
        "lpn_min_hz": min(rates[MSG_LOCAL_POSITION_NED]),
        "rtf": sum(rtfs) / len(rtfs) if rtfs else 0.0,
        "sim_cpu": sim_cpu,
        "client_cpu": client_cpu,
        "acked": sum(v.acks >= len(STREAM_IDS) for v in vehicles),
        "counters": report.get("counters", {}),
        "sim_time_s": report.get("sim_time_s"),
        "max_lag_s": report.get("max_lag_s"),
    }
    result["stream_hz"] = stream_hz
    result["clock_rate"] = clock_rate
    want_hz = 0.9 * stream_hz * clock_rate  # the vehicle streams at stream_hz of its own clock
    result["real_time"] = bool(
        result["rtf"] >= 0.98 and result["gpi_min_hz"] >= want_hz and result["lpn_min_hz"] >= want_hz
    )
    return result


# --------------------------------------------------------------------------- output


def machine() -> dict[str, str]:
    model = "unknown"
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return {
        "nproc": str(os.cpu_count()),
        "cpu": model,
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


HEADER = (
    "| vehicles | GPI Hz mean / worst | LPN Hz mean / worst | real-time factor | sim max lag | sim CPU "
    "| client CPU | streams acked | real time |"
)


def _lag(lag_s: float | None) -> str:
    return "n/a" if lag_s is None else f"{1000 * lag_s:.0f} ms"


def table(results: list[dict]) -> str:
    rows = [HEADER, "|" + "---|" * 9]
    for r in results:
        rows.append(
            f"| {r['n']} | {r['gpi_mean_hz']:.1f} / {r['gpi_min_hz']:.1f} "
            f"| {r['lpn_mean_hz']:.1f} / {r['lpn_min_hz']:.1f} | {r['rtf']:.3f} | {_lag(r['max_lag_s'])} "
            f"| {100 * r['sim_cpu']:.0f} % | {100 * r['client_cpu']:.0f} % | {r['acked']}/{r['n']} "
            f"| {'yes' if r['real_time'] else 'no'} |"
        )
    return "\n".join(rows)


def headroom_table(rows: list[tuple[str, dict]]) -> str:
    out = [
        "| personality | vehicles | requested Hz per stream | GPI Hz mean / worst | LPN Hz mean / worst "
        "| position msgs/s | real-time factor | sim CPU | real time |",
        "|" + "---|" * 9,
    ]
    for name, r in rows:
        out.append(
            f"| {name} | {r['n']} | {r['stream_hz']:g} | {r['gpi_mean_hz']:.1f} / {r['gpi_min_hz']:.1f} "
            f"| {r['lpn_mean_hz']:.1f} / {r['lpn_min_hz']:.1f} | {r['n'] * (r['gpi_mean_hz'] + r['lpn_mean_hz']):.0f} "
            f"| {r['rtf']:.3f} | {100 * r['sim_cpu']:.0f} % | {'yes' if r['real_time'] else 'no'} |"
        )
    return "\n".join(out)


def run_headroom(runs: dict[str, tuple[list[dict], list[str]]], args: argparse.Namespace) -> list[tuple[str, dict]]:
    """The largest count served in real time again, with faster position streams."""
    rows: list[tuple[str, dict]] = []
    for name, (results, _) in runs.items():
        served = [r["n"] for r in results if r["real_time"]]
        if not served:
            continue
        for hz in (float(h) for h in args.headroom_hz.split(",") if h):
            try:
                r = run_count(max(served), name, args.rate_hz, hz, args.warmup_s, args.measure_s)
            except RuntimeError as e:
                print(f"{name} headroom {hz:g} Hz: {e}", file=sys.stderr)
                continue
            rows.append((name, r))
            print(f"{name} N={r['n']} at {hz:g} Hz: rtf {r['rtf']:.3f}, sim CPU {100 * r['sim_cpu']:.0f} %", flush=True)
    return rows


SECTION = "## Simulator: vehicles served in real time (`bench_sim.py`)"


def write_docs(
    path: Path,
    runs: dict[str, tuple[list[dict], list[str]]],
    args: argparse.Namespace,
    headroom: list[tuple[str, dict]] | None = None,
) -> None:
    """Replace (or append) the SECTION of ``path`` (docs/benchmarks.md) with these runs."""
    m = machine()
    lines = [
        SECTION,
        "",
        f"`python benchmarks/bench_sim.py --counts {args.counts} --personality {args.personality} "
        f"--measure-s {args.measure_s:g}`.",
        f"One sim-bridge process, {args.rate_hz:g} Hz physics; one client socket per vehicle asks for "
        f"GLOBAL_POSITION_INT (GPI) and LOCAL_POSITION_NED (LPN) at {args.stream_hz:g} Hz with SET_MESSAGE_INTERVAL "
        "and sends a 1 Hz heartbeat. Real-time factor = simulator time (GPI time_boot_ms over the vehicle clock rate: "
        "PX4's runs 2.4 % slow, so it streams 9.76 Hz of host time) over wall time; sim max "
        "lag = the simulator's own worst lag of physics behind the clock over the whole run (report `max_lag_s`, "
        "startup included); CPU = share of one core. Client and simulator share the machine. PX4 also streams "
        "its default set (ATTITUDE 10 Hz, VFR_HUD 4 Hz, SYS_STATUS, GPS_RAW_INT, ...), ArduPilot only what is asked.",
        "",
        f"Machine: {m['nproc']} CPUs ({m['cpu']}), Python {m['python']}, {m['platform']}.",
        "",
        "System ids are one byte and 255 is the GCS, so one simulator process serves at most 254 vehicles "
        "(the simulator refuses more); past that, run several processes.",
    ]
    for personality, (results, failures) in runs.items():
        served = [r["n"] for r in results if r["real_time"]]
        lines += [
            "",
            f"### {personality}",
            "",
            table(results),
            "",
            f"Largest count served in real time: {max(served) if served else 'none'}.",
        ]
        lines += ([""] + [f"- {f}" for f in failures]) if failures else []
    if headroom:
        lines += [
            "",
            "### Headroom",
            "",
            "The largest real-time count again with faster position streams (`--headroom-hz "
            f"{args.headroom_hz}`): the position messages per second one process sustains.",
            "",
            headroom_table(headroom),
        ]
    lines.append("")
    section = "\n".join(lines)
    text = path.read_text() if path.exists() else "# Benchmarks\n\n"
    start = text.find(SECTION)
    if start >= 0:
        end = text.find("\n## ", start + 1)
        text = text[:start] + section + (text[end + 1 :] if end >= 0 else "")
    else:
        text = text.rstrip("\n") + "\n\n" + section
    path.write_text(text)


def run_personality(personality: str, args: argparse.Namespace) -> tuple[list[dict], list[str]]:
    results: list[dict] = []
    failures: list[str] = []
    for n in (int(c) for c in args.counts.split(",")):
        try:
            r = run_count(n, personality, args.rate_hz, args.stream_hz, args.warmup_s, args.measure_s)
        except RuntimeError as e:
            print(f"{personality} N={n}: {e}", file=sys.stderr)
            failures.append(f"N={n}: {e}")
            continue
        results.append(r)
        print(
            f"{personality} N={n}: rtf {r['rtf']:.3f}, GPI worst {r['gpi_min_hz']:.1f} Hz, "
            f"sim CPU {100 * r['sim_cpu']:.0f} %, max lag {_lag(r['max_lag_s'])}",
            flush=True,
        )
    return results, failures


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--counts", default="25,50,100,200,254,300", help="vehicle counts, comma-separated")
    p.add_argument("--personality", default="ardupilot", help="ardupilot, px4 or both, comma-separated")
    p.add_argument("--rate-hz", type=float, default=50.0, help="physics rate (default 50)")
    p.add_argument("--stream-hz", type=float, default=10.0, help="requested rate of each position stream")
    p.add_argument("--warmup-s", type=float, default=3.0)
    p.add_argument("--measure-s", type=float, default=6.0)
    p.add_argument(
        "--headroom-hz",
        default="25,50",
        help="stream rates to retry the largest real-time count at (comma-separated, empty: none)",
    )
    p.add_argument("--write-docs", type=Path, default=None, help="update the 'Simulator' section of this file")
    args = p.parse_args(argv)
    personalities = args.personality.split(",")
    if not set(personalities) <= {"ardupilot", "px4"}:
        p.error(f"--personality: ardupilot or px4, got {args.personality}")
    runs = {name: run_personality(name, args) for name in personalities}
    for name, (results, failures) in runs.items():
        print(f"\n{name}\n{table(results)}")
        for f in failures:
            print(f)
    headroom = run_headroom(runs, args)
    if headroom:
        print(f"\n{headroom_table(headroom)}")
    print(json.dumps(machine()))
    if args.write_docs and any(results for results, _ in runs.values()):
        write_docs(args.write_docs, runs, args, headroom)
    return 0


if __name__ == "__main__":
    sys.exit(main())

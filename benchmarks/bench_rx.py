"""The companion's live loop on N vehicles without sockets or simulator: CPU per vehicle-tick.

The companion's own code from the link up (codec.Link decoding, the tlog, the router,
the vehicle states and their checks, the mission clock, the runtime's poll, the control
tick, the setpoint batch and its packing, trajectory.csv, the recorder and the hold
test: LiveRun's formation phase as ``companion --mission`` builds it) runs on fake byte
transports. Each hands the link the datagrams an ArduPilot airborne in the bundled
simulator sends after the companion's stream requests, pre-encoded before the clock
starts: GLOBAL_POSITION_INT at the tick rate (cruising east at 3 m/s, stamped with the
vehicle's time_boot_ms), HEARTBEAT (GUIDED, armed) and EXTENDED_SYS_STATE at 1 Hz,
SYS_STATUS, GPS_RAW_INT, EKF_STATUS_REPORT and HOME_POSITION every 5 s; the setpoints
written to them are only counted. The wall clock is simulated: each ``poll`` is one
wake-up that brings 1 / ``--wakeups`` of the fleet's positions, stamped at that instant.

Reported per vehicle-tick (CPU time, ``time.process_time``, minimum over ``--repeats``
runs of ``--ticks`` ticks each): the companion's cost without the control step (as
bench_live.py counts it: summary.json's ``timing``), and pymavlink's parse of the same
received datagrams plus its pack of the same sent messages (bench_live.raw_costs_us, in
one tight loop, on this run's telemetry.tlog, the least of RAW_REPEATS passes), so the ratio is
bench_live.py's without the sockets' system calls. The control law is the stub of stub_law.py (a cruise
hold; its step is subtracted either way) unless ``--law``.

    python benchmarks/bench_rx.py --vehicles 250,500
    py-spy record -r 500 -f raw -o rx.txt -- python benchmarks/bench_rx.py --vehicles 500 --repeats 20
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_live import fleet_mission, load_now, machine, raw_costs_us, tlog_packets  # noqa: E402
from stub_law import hold_velocity  # noqa: E402

from companion.live import codec, flight, phases  # noqa: E402
from companion.live.clock import MissionClock  # noqa: E402
from companion.live.codec import Tlog  # noqa: E402
from companion.live.events import EventLog  # noqa: E402
from companion.live.flight import FORMATION, ControlLoop  # noqa: E402
from companion.live.runner import EVENTS, TLOG, LiveOptions, LiveRun  # noqa: E402
from companion.live.signals import SignalTrap  # noqa: E402
from companion.offline import initial_airborne_state  # noqa: E402
from formation.frames import enu_to_geodetic  # noqa: E402
from formation.mission import parse_mission  # noqa: E402
from mavlink_wire.mavframe import FrameEncoder  # noqa: E402
from mavlink_wire.mavlink_enums import (  # noqa: E402
    EKF_POS_HORIZ_ABS,
    SENSOR_PREARM_CHECK,
    LandedState,
    MavAutopilot,
    MavModeFlag,
    MavState,
    MavType,
)

WALL0_S = 1000.0  # the simulated wall clock at the start
BOOT0_S = 50.0  # the vehicles' time_boot_ms at the start (seconds)
GUIDED = 4  # ArduCopter custom mode
RAW_REPEATS = 3  # pymavlink's figures: the least of this many passes
CONNECT_TICKS = 25  # ticks' worth of datagrams for the heartbeat wait (every vehicle's first within 1 s)
SLOW_PERIOD_S = 5.0  # the pre-arm status of an airborne start (phases.AIRBORNE_PREARM_S)


class SimulatedWall:
    """The simulated wall clock: each wake-up sets ``t``."""

    def __init__(self, t: float) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


class FeedTransport:
    """A byte transport (transport.py's interface) that reads what ``feed`` queued and counts what is written."""

    datagrams = True
    fixed_fd = True
    generation = 0

    def __init__(self, peer: tuple[str, int]) -> None:
        self.peer = peer
        self.inbox: list[tuple[bytes, tuple[str, int], float]] = []  # data, peer, receive wall time
        self.written = 0

    def fileno(self) -> None:
        return None

    def read(self, limit: int) -> list[tuple[bytes, tuple[str, int], float]]:
        out, self.inbox = self.inbox, []
        return out

    def write(self, data: bytes, peer=None) -> int:
        self.written += 1
        return 1

    def close(self) -> None:
        pass


def _transport(kind: str, device: str, baud: int, on_error, wall=None) -> FeedTransport:
    host, _, port = device.split(":", 1)[1].rpartition(":")
    return FeedTransport((host, int(port)))


class Fleet:
    """The datagrams the vehicles send, wake-up by wake-up: ``batches[k]`` = [(vehicle, datagram)]."""

    def __init__(self, mission, n: int, rate_hz: float, ticks: int, wakeups: int) -> None:
        self.n, self.dt, self.wakeups = n, 1.0 / rate_hz, wakeups
        pos, vel = initial_airborne_state(mission)
        origin = mission.origin
        self.sysids = mission.sysids
        self._seq = [0] * n
        self._mav = [mavlink.MAVLink(None, srcSystem=s, srcComponent=1) for s in self.sysids]
        gpi = FrameEncoder(codec._layout(mavlink.MAVLink_global_position_int_message))
        slice_of = np.arange(n) * wakeups // n  # which wake-up of a tick brings each vehicle's position
        home_alt_mm = round(origin.alt_m * 1000)
        vel_cm = np.round(vel * 100).astype(int)
        self.batches: list[list[tuple[int, bytes]]] = []
        for k in range(ticks * wakeups):
            t = (k + 1) * self.dt / wakeups  # seconds since the start, for the vehicles and the wall alike
            rows = np.flatnonzero(slice_of == k % wakeups)
            lla = enu_to_geodetic(pos[rows] + vel[rows] * t, origin)
            boot_ms = round((BOOT0_S + t) * 1000)
            batch = []
            for j, i in enumerate(rows.tolist()):
                values = (
                    boot_ms,
                    round(lla[j, 0] * 1e7),
                    round(lla[j, 1] * 1e7),
                    round(lla[j, 2] * 1000),
                    round(lla[j, 2] * 1000) - home_alt_mm,
                    int(vel_cm[i, 1]),
                    int(vel_cm[i, 0]),
                    -int(vel_cm[i, 2]),
                    9000,
                )
                batch.append((i, gpi.encode(values, self._next(i), self.sysids[i], 1)))
                batch.extend((i, data) for data in self._slow(i, k // wakeups, boot_ms))
            self.batches.append(batch)

    def _next(self, i: int) -> int:
        seq, self._seq[i] = self._seq[i], (self._seq[i] + 1) & 0xFF
        return seq

    def _pack(self, i: int, msg) -> bytes:
        mav = self._mav[i]
        mav.seq = self._next(i)
        return msg.pack(mav)

    def _slow(self, i: int, tick: int, boot_ms: int) -> list[bytes]:
        """The vehicle's 1 Hz and 0.2 Hz messages due at this tick (spread over the vehicles)."""
        per_s, per_slow = round(1.0 / self.dt), round(SLOW_PERIOD_S / self.dt)
        out = []
        if (tick + i) % per_s == 0:
            base = MavModeFlag.SAFETY_ARMED | MavModeFlag.CUSTOM_MODE_ENABLED | MavModeFlag.GUIDED_ENABLED
            out.append(
                mavlink.MAVLink_heartbeat_message(
                    MavType.QUADROTOR, MavAutopilot.ARDUPILOTMEGA, base, GUIDED, MavState.ACTIVE, 3
                )
            )
            out.append(mavlink.MAVLink_extended_sys_state_message(0, LandedState.IN_AIR))
        if (tick + i) % per_slow == 0:
            out.append(
                mavlink.MAVLink_sys_status_message(
                    SENSOR_PREARM_CHECK, SENSOR_PREARM_CHECK, SENSOR_PREARM_CHECK, 100, 12000, -1, -1, 0, 0, 0, 0, 0, 0
                )
            )
            out.append(mavlink.MAVLink_gps_raw_int_message(boot_ms * 1000, 3, 0, 0, 0, 80, 120, 300, 9000, 12))
            out.append(mavlink.MAVLink_ekf_status_report_message(EKF_POS_HORIZ_ABS | 0x1F, 0.1, 0.1, 0.1, 0.1, 0.1))
            out.append(mavlink.MAVLink_home_position_message(0, 0, 0, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0, 0, 0))
        return [self._pack(i, m) for m in out]


def run(n: int, rate_hz: float, ticks: int, repeats: int, warmup: int, wakeups: int, law: bool, out: Path) -> dict:
    """Fly N vehicles through ``warmup`` + ``repeats`` x ``ticks`` ticks; the figures of each repeat."""
    mission = parse_mission(fleet_mission(n, rate_hz, 1e6))
    total = CONNECT_TICKS + warmup + repeats * ticks + 2
    fleet = Fleet(mission, n, rate_hz, total, wakeups)
    urls = {v.name: f"udpout:127.0.0.1:{20000 + i}" for i, v in enumerate(mission.vehicles)}
    networks = {urls[v.name]: v.network for v in mission.vehicles if v.network is not None}
    live = LiveRun(mission, None, urls, out, LiveOptions(status=False, figures=False), networks=networks)
    wall = SimulatedWall(WALL0_S)
    live.clock = MissionClock(wall)
    out.mkdir(parents=True, exist_ok=True)
    events = live.events = EventLog(out / EVENTS, live.clock.now)
    tlog = Tlog(out / TLOG)
    vehicles = live._vehicles(events)
    codec.open_transport = _transport
    if not law:
        flight.control_step = hold_velocity
    rt = live._open(vehicles, tlog, events, SignalTrap())
    transports = [rt.links[urls[v.name]].transport for v in vehicles]
    wake = iter(enumerate(fleet.batches))

    def wait(links, timeout_s: float) -> list:
        """One wake-up: the wall clock to its instant, its datagrams queued on their links."""
        k, batch = next(wake)
        wall.t = WALL0_S + (k + 1) * fleet.dt / wakeups
        ready = []
        for i, data in batch:
            tr = transports[i]
            if not tr.inbox:
                ready.append(rt.links[urls[vehicles[i].name]])
            tr.inbox.append((data, tr.peer, wall.t))
        return ready

    rt._wait = wait
    crew = live.crew = live._crew(vehicles, phases.connect(rt, vehicles, 5.0))
    rt.jobs.append(live._identity_settle(rt, vehicles))
    loop = ControlLoop(
        rt,
        crew,
        live.plan,
        mission.time_step_s,
        stale_s=live.opt.stale_s,
        release_s=live.opt.release_s,
        accel_ff=live.opt.accel_ff,
        velocity_lag_s=live.opt.velocity_lag_s,
        tracking=live.opt.tracking,
        on_tick=live._on_tick,
        log=events.log,
        timing=live.timing,
    )
    live.loop = loop
    loop.set_mode(FORMATION)
    loop.guard_modes = True
    rt.jobs.append(loop)
    live.timing.start(rt.links.values(), loop.pacer.skipped)

    def counts() -> tuple[int, int]:
        links = rt.links.values()
        return sum(link.counters["received"] for link in links), sum(link.counters["sent"] for link in links)

    def fly(k: int) -> None:
        goal = loop.stats.ticks + k
        while loop.stats.ticks < goal:
            rt.poll()

    fly(warmup)
    figures = []
    for _ in range(repeats):
        (in0, out0), steps0 = counts(), len(live.timing.step_cpu_s)
        c0 = time.process_time()
        fly(ticks)
        cpu = time.process_time() - c0
        (in1, out1), step_cpu = counts(), float(sum(live.timing.step_cpu_s[steps0:]))
        figures.append({"cpu_s": cpu - step_cpu, "step_s": step_cpu, "in": in1 - in0, "out": out1 - out0})
    rt.close()
    tlog.close()
    live.stream.close()
    events.close()
    if loop.released or any(sum(v.rejected.values()) for v in vehicles) or loop.pacer.skipped:
        raise RuntimeError(
            f"the synthetic flight went wrong: released {sorted(loop.released)}, skipped {loop.pacer.skipped}, "
            f"rejected {sum(sum(v.rejected.values()) for v in vehicles)}"
        )
    best = min(figures, key=lambda f: f["cpu_s"])
    per_tick = ticks * n
    received, sent = tlog_packets(out / TLOG)
    sample = min(len(received), len(sent), 20000)
    parse_us, pack_us = (min(c) for c in zip(*(raw_costs_us(received, sent, sample) for _ in range(RAW_REPEATS))))
    companion_us = best["cpu_s"] / per_tick * 1e6
    raw_us = (parse_us * best["in"] + pack_us * best["out"]) / per_tick
    return {
        "vehicles": n,
        "rate_hz": rate_hz,
        "ticks": ticks,
        "repeats": repeats,
        "wakeups_per_tick": wakeups,
        "messages_in_per_vehicle_tick": round(best["in"] / per_tick, 3),
        "messages_out_per_vehicle_tick": round(best["out"] / per_tick, 3),
        "companion_us_per_vehicle_tick": round(companion_us, 2),
        "companion_us_all_repeats": [round(f["cpu_s"] / per_tick * 1e6, 2) for f in figures],
        "step_us_per_vehicle_tick": round(best["step_s"] / per_tick * 1e6, 2),
        "parse_us": round(parse_us, 2),
        "pack_us": round(pack_us, 2),
        "raw_us_per_vehicle_tick": round(raw_us, 2),
        "ratio": round(companion_us / raw_us, 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", default="250,500", help="fleet sizes, comma-separated (default %(default)s)")
    ap.add_argument("--rate-hz", type=float, default=20.0)
    ap.add_argument("--ticks", type=int, default=40, help="ticks per repeat")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=20, help="ticks before the first repeat")
    ap.add_argument("--wakeups", type=int, default=4, help="loop wake-ups per tick, each bringing a share of the fleet")
    ap.add_argument("--law", action="store_true", help="the real control law (default: stub_law's cruise hold)")
    ap.add_argument("--json", metavar="PATH", help="write the figures here too")
    args = ap.parse_args()
    print(f"machine: {machine()}; load {load_now()}", flush=True)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_rx_") as tmp:
        for n in (int(x) for x in args.vehicles.split(",")):
            row = run(
                n, args.rate_hz, args.ticks, args.repeats, args.warmup, args.wakeups, args.law, Path(tmp) / f"run-{n}"
            )
            row["load_after"] = load_now()
            rows.append(row)
            print(json.dumps(row), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": machine(), "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()

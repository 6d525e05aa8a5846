"""``sim-bridge``: the MAVLink point-mass simulator of many vehicles (options and behaviour: sim_bridge/README.md)."""

from __future__ import annotations

import argparse
import gc
import json
import signal
import sys
import time
from pathlib import Path

from formation.mission import MissionError
from formation.version import version
from mavlink_wire.signing import load_key
from sim_bridge import response
from sim_bridge.faults import (
    FAULT_CLOCKS,
    FaultSpecError,
    link_faults,
    parse_deny_mode,
    parse_failure,
    parse_gps_glitch,
    parse_outage,
)
from sim_bridge.mission_file import load_mission
from sim_bridge.server import SimConfig, Simulator
from sim_bridge.spawn import grid_spawn, mission_spawn, spread_homes
from sim_bridge.wind import GUST_LENGTH_M, parse_wind

MIN_PACK_BYTES = 280  # the longest MAVLink 2 frame: header 10, payload 255, CRC 2, signature 13
MAX_PACK_BYTES = 65507  # the largest UDP payload over IPv4


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="sim-bridge",
        description="MAVLink point-mass simulator of many vehicles (ArduCopter or PX4 personality) on UDP 127.0.0.1.",
    )
    ap.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--vehicles", type=int, metavar="N", help="N vehicles on a 10 m grid, sysid k+1")
    src.add_argument("--mission", metavar="PATH", help="one vehicle per mission vehicle, at its start state")
    ap.add_argument(
        "--network",
        metavar="NAME",
        help="with --mission: serve only the vehicles of this mission network (one process per network)",
    )
    ap.add_argument(
        "--base-port",
        type=int,
        default=14560,
        metavar="P",
        help="vehicle k listens on 127.0.0.1:P+k (0: ports chosen by the OS; default 14560)",
    )
    ap.add_argument("--shared-port", type=int, metavar="P", help="all vehicles behind one UDP port (0: OS chooses)")
    ap.add_argument(
        "--pack-bytes",
        type=int,
        default=0,
        metavar="B",
        help="send what goes to one peer in a wake-up or tick as datagrams of whole frames of up to B "
        "bytes (as ArduPilot SITL and radios do; with --shared-port, a network's telemetry in a few "
        "datagrams); 0: one message per datagram (default)",
    )
    ap.add_argument("--out-base", type=int, metavar="Q", help="vehicle k also sends to 127.0.0.1:Q+k")
    ap.add_argument("--personality", choices=("ardupilot", "px4"), default="ardupilot")
    ap.add_argument("--speedup", type=float, default=1.0, metavar="K", help="sim time runs K times wall time")
    ap.add_argument("--rate-hz", type=float, default=50.0, help="physics rate in sim Hz (default 50)")
    ap.add_argument("--report", metavar="PATH", help="write the JSON report here at exit")
    ap.add_argument(
        "--ready-after-s",
        type=float,
        default=3.0,
        metavar="S",
        help="not ready to arm (no GPS fix, no EKF origin) for S sim seconds (default 3)",
    )
    ap.add_argument(
        "--home-spread-m",
        type=float,
        default=0.0,
        metavar="D",
        help="home/EKF origin at a seeded random point D/2..D from the spawn point",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--loss", metavar="P|up=P,down=P", help="datagram loss probability per direction")
    ap.add_argument("--latency-ms", metavar="MS|up=MS,down=MS", help="one-way latency per direction (wall ms)")
    ap.add_argument("--jitter-ms", metavar="MS|up=MS,down=MS", help="uniform +-jitter per direction (wall ms)")
    ap.add_argument(
        "--outage",
        action="append",
        default=[],
        metavar="SYSID:T0:T1",
        help="cut the link of SYSID from sim time T0 to T1 (repeatable)",
    )
    ap.add_argument(
        "--fail",
        action="append",
        default=[],
        metavar="SYSID:T",
        help="SYSID stops responding and descends at sim time T (repeatable)",
    )
    ap.add_argument(
        "--faults-from",
        choices=FAULT_CLOCKS,
        default="start",
        help="what the times of --outage, --fail and --gps-glitch count from, and when the wind starts: the "
        "simulator's start (default) or the first setpoint any vehicle accepts (a client's own start-up, however "
        "slow the machine, is then not part of them)",
    )
    ap.add_argument("--gps-noise-m", type=float, default=0.0, help="std dev of reported position noise, m")
    ap.add_argument(
        "--gps-glitch",
        action="append",
        default=[],
        metavar="SYSID:T0:T1:DE,DN",
        help="SYSID reports its position DE m east, DN m north off from sim time T0 to T1 (repeatable)",
    )
    ap.add_argument("--wind-m-s", metavar="E,N", help="mean wind, m/s east and north")
    ap.add_argument(
        "--gust-std-m-s",
        type=float,
        default=0.0,
        metavar="S",
        help="std of the Gauss-Markov gust per horizontal axis (half vertically), m/s",
    )
    ap.add_argument("--gust-tau-s", type=float, default=3.0, metavar="T", help="gust correlation time, s (3)")
    ap.add_argument(
        "--gust-length-m",
        type=float,
        default=GUST_LENGTH_M,
        metavar="L",
        help=f"gust correlation length, m: exp(-r/L) between points r apart; 0: independent per vehicle "
        f"({GUST_LENGTH_M:g})",
    )
    ap.add_argument(
        "--vehicle-model",
        choices=("realistic", "ideal"),
        default="realistic",
        help="realistic: the personality's velocity loop and estimator (default); ideal: the "
        "controller's own model, exact telemetry",
    )
    ap.add_argument(
        "--vehicle-param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a velocity-loop parameter (repeatable; names in sim_bridge/README.md)",
    )
    ap.add_argument(
        "--nav-param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override an estimator parameter (repeatable; names in sim_bridge/README.md)",
    )
    ap.add_argument(
        "--signing-key",
        metavar="FILE",
        help="MAVLink 2 signing: every vehicle signs with this key (64 hex digits or a passphrase)",
    )
    ap.add_argument(
        "--require-signing",
        action="store_true",
        help="drop (and count) unsigned messages; wrongly signed ones are always dropped",
    )
    ap.add_argument(
        "--refuse-arm",
        action="append",
        type=int,
        default=[],
        metavar="SYSID",
        help="test fault: SYSID refuses every arming request with a PreArm reason (repeatable)",
    )
    ap.add_argument(
        "--deny-mode",
        action="append",
        default=[],
        metavar="SYSID:MODE",
        help="test fault: SYSID refuses to enter MODE, e.g. 2:GUIDED or 3:OFFBOARD (repeatable)",
    )
    return ap


def inject_refusals(sim: Simulator, refuse_arm: list[int], deny_mode: list[str]) -> None:
    """Test faults: the chosen vehicles refuse arming / entering the given modes (as the autopilot would)."""
    denied: dict[int, set[str]] = {}
    for item in deny_mode:
        sysid, mode = parse_deny_mode(item)
        denied.setdefault(sysid, set()).add(mode)
    for v in sim.vehicles:
        v.refuse_arm = v.sysid in refuse_arm
        v.denied_modes = frozenset(denied.get(v.sysid, ()))


def parse_assignments(items: list[str], option: str) -> dict[str, float]:
    """NAME=VALUE items into a dict; ValueError naming the option and the item on a malformed one."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"{option}: expected NAME=VALUE, got {item!r}")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise ValueError(f"{option}: {name.strip()}: not a number: {value!r}") from None
    return out


def config_from_args(args: argparse.Namespace) -> SimConfig:
    """Validate the options into a SimConfig; raises ValueError with a one-line message."""
    if args.speedup <= 0:
        raise ValueError(f"--speedup: must be > 0, got {args.speedup}")
    if args.rate_hz <= 0:
        raise ValueError(f"--rate-hz: must be > 0, got {args.rate_hz}")
    if args.vehicles is not None and not 1 <= args.vehicles <= 254:
        raise ValueError(f"--vehicles: must be 1..254, got {args.vehicles}")
    for name in ("base_port", "shared_port", "out_base"):
        port = getattr(args, name)
        if port is not None and not 0 <= port <= 65535:
            raise ValueError(f"--{name.replace('_', '-')}: not a port number: {port}")
    if args.pack_bytes and not MIN_PACK_BYTES <= args.pack_bytes <= MAX_PACK_BYTES:
        raise ValueError(
            f"--pack-bytes: must be 0 or {MIN_PACK_BYTES}..{MAX_PACK_BYTES} (a MAVLink 2 frame is up to "
            f"{MIN_PACK_BYTES} bytes, a UDP datagram up to {MAX_PACK_BYTES}), got {args.pack_bytes}"
        )
    up, down = link_faults(args.loss, args.latency_ms, args.jitter_ms)
    wind = parse_wind(args.wind_m_s)
    key = None
    if args.signing_key:
        key = load_key(args.signing_key)
    elif args.require_signing:
        raise ValueError("--require-signing: needs --signing-key FILE")
    return SimConfig(
        personality=args.personality,
        base_port=args.base_port,
        shared_port=args.shared_port,
        pack_bytes=args.pack_bytes,
        out_base=args.out_base,
        speedup=args.speedup,
        rate_hz=args.rate_hz,
        ready_after_s=args.ready_after_s,
        seed=args.seed,
        up=up,
        down=down,
        outages=[parse_outage(o) for o in args.outage],
        failures=[parse_failure(f) for f in args.fail],
        gps_noise_m=args.gps_noise_m,
        wind_m_s=wind,
        gust_std_m_s=args.gust_std_m_s,
        gust_tau_s=args.gust_tau_s,
        gust_length_m=args.gust_length_m,
        vehicle_model=args.vehicle_model,
        vehicle_params=parse_assignments(args.vehicle_param, "--vehicle-param"),
        nav_params=parse_assignments(args.nav_param, "--nav-param"),
        gps_glitches=[parse_gps_glitch(g) for g in args.gps_glitch],
        faults_from=args.faults_from,
        signing_key=key,
        require_signing=args.require_signing,
    )


def spawn_of(args: argparse.Namespace):
    """The vehicles to serve: a grid, the mission's, or one network of the mission's."""
    if not args.mission:
        if args.network is not None:
            raise ValueError("--network: needs --mission")
        return grid_spawn(args.vehicles)
    mission = load_mission(args.mission)
    names = [n.name for n in mission.networks]
    if args.network is None and len(names) > 1:
        raise ValueError(f"--mission: its vehicles are on networks {', '.join(names)}: serve one with --network NAME")
    if args.network is not None and args.network not in names:
        raise ValueError(
            f"--network: the mission has no network {args.network!r} (networks: {', '.join(names) or 'none'})"
        )
    return mission_spawn(mission, args.network if args.network is not None or not names else names[0])


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = config_from_args(args)
        spawn = spawn_of(args)
        spread_homes(spawn, args.home_spread_m, args.seed)
        response.prepare()  # the vehicle models' kernels, before the simulator's clock starts
        sim = Simulator(spawn, cfg)
        inject_refusals(sim, args.refuse_arm, args.deny_mode)
    except (ValueError, MissionError, FaultSpecError) as exc:
        print(f"sim-bridge: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"sim-bridge: cannot open UDP port: {exc.strerror or exc}", file=sys.stderr)
        return 2
    stop = {"now": False}

    def on_signal(signum, frame):  # noqa: ARG001
        stop["now"] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    gc.collect()
    gc.freeze()  # numba's loaded code out of the collector: a full collection walking it pauses the clock 0.1-0.2 s
    for line in sim.endpoint_lines():
        print(line)
    print("ready", flush=True)
    try:
        sim.run(lambda: stop["now"])
    finally:
        if args.report:
            report = {
                **sim.report(),
                "network": args.network,
                "cpu_s": round(time.process_time(), 3),
                "gc_tracked_objects": len(gc.get_objects()),
            }
            Path(args.report).write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
        sim.link.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""CLI glue of the live mode: its options and ``run_live`` (companion.cli calls them).

    companion --mission PATH [--connect NAME=URL ...] [--out DIR] [--sim-speedup K]
              [--sim-personality ardupilot|px4] [--sim-arg ARG ...] [--connect-timeout S]
              [--ready-timeout S] [--gcs-sysid ID] [--no-status] [--accel-ff auto|on|off]
              [--velocity-lag auto|S]
              [--signing-key FILE [--allow-unsigned]] [--forward URL ... [--forward-commands]]
    companion signing setup (--mission PATH | --connect NAME=URL ...) --signing-key FILE

Without any connection (none in the mission, no --connect) the bundled simulator is
started as a child process, one per mission network; see bundled.py. Exit codes: runner.py.
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from pathlib import Path

from companion.live.bundled import PORT_LAYOUTS, BundledFleet, fold_report
from companion.live.clock import RATE_MAX, RATE_MIN
from companion.live.codec import parse_connection
from companion.live.errors import ConnectionStringError, SigningError
from companion.live.flight import ACCEL_FF_CHOICES
from companion.live.link_delay import DEFAULT_BOUND_S
from companion.live.signing_stamp import load_stamp, save_stamp, stamp_path
from companion.summary_print import print_summary
from formation.mission import Mission
from mavlink_wire.mavlink_enums import GCS_SYSID


def add_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("live MAVLink run (without --offline)")
    g.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="NAME=URL",
        help="connection of a mission vehicle (overrides the mission's), e.g. "
        "leader=tcp:127.0.0.1:5760; several vehicles may share one URL",
    )
    g.add_argument(
        "--sim-speedup",
        type=clock_rate,
        default=1.0,
        metavar="K",
        help="bundled simulator only: run it K times faster than real time (default 1)",
    )
    g.add_argument(
        "--clock-rate",
        type=clock_rate,
        default=None,
        metavar="K",
        help="the vehicles' clocks run K times the wall clock (a SITL's --speedup; default: --sim-speedup "
        "with the bundled simulator, else 1); mission time never runs more than 10 %% faster, and a vehicle "
        "whose clock does is refused",
    )
    g.add_argument(
        "--max-link-delay",
        type=positive_seconds,
        default=DEFAULT_BOUND_S,
        metavar="S",
        help=f"a vehicle whose TIMESYNC round trip exceeds S seconds of its own time is treated as stale: "
        f"its setpoints ramp it to a stop, it is released and braked (default {DEFAULT_BOUND_S:g})",
    )
    g.add_argument(
        "--sim-personality",
        choices=("ardupilot", "px4"),
        default="ardupilot",
        help="bundled simulator only: autopilot it imitates (default ardupilot)",
    )
    g.add_argument(
        "--sim-ports",
        choices=PORT_LAYOUTS,
        default="auto",
        help="bundled simulator only: a UDP port per vehicle (as SITL instances have), or one per "
        "network with its traffic packed into few datagrams (as a radio or router); auto (default): "
        "per network when the mission has networks",
    )
    g.add_argument(
        "--sim-arg",
        action="append",
        default=[],
        metavar="ARG",
        help="bundled simulator only: extra sim-bridge arguments, e.g. --sim-arg='--home-spread-m 200'",
    )
    g.add_argument(
        "--connect-timeout",
        type=float,
        default=15.0,
        metavar="S",
        help="wall seconds to wait for every vehicle's heartbeat (default 15)",
    )
    g.add_argument(
        "--ready-timeout",
        type=float,
        default=120.0,
        metavar="S",
        help="seconds (vehicle time) to wait for pre-arm readiness and arming (default 120)",
    )
    g.add_argument(
        "--gcs-sysid",
        type=int,
        default=GCS_SYSID,
        metavar="ID",
        help=f"the companion's own MAVLink system id (default {GCS_SYSID}, ArduPilot's SYSID_MYGCS)",
    )
    g.add_argument(
        "--signing-key",
        metavar="FILE",
        help="MAVLink 2 signing: sign everything sent and check what comes in with this key (a file of "
        "64 hex digits or a passphrase); overrides the mission's signing section",
    )
    g.add_argument(
        "--allow-unsigned",
        action="store_true",
        help="with a signing key: take unsigned messages too, from system ids never heard signing with the key "
        "(wrongly signed and replayed ones are still dropped)",
    )
    g.add_argument(
        "--forward",
        action="append",
        default=[],
        metavar="URL",
        help="relay every vehicle's telemetry to a ground station, e.g. udpout:127.0.0.1:14550 for "
        "QGroundControl (repeatable); read-only unless --forward-commands",
    )
    g.add_argument(
        "--forward-commands",
        action="store_true",
        help="pass messages from the --forward links to the vehicle they target (take-over by the GCS): "
        "mode changes, arm and disarm, land, RTL, loiter, pause, take-off, go-to, speed, manual control "
        "(companion/live/forward.py); the rest is refused and counted",
    )
    g.add_argument(
        "--forward-signing",
        action="store_true",
        help="sign the --forward links with the vehicles' key, and take only signed messages from them",
    )
    g.add_argument(
        "--forward-allow",
        action="append",
        default=[],
        metavar="NAME,...",
        help="with --forward-commands: pass these too, message types (PARAM_SET, MISSION_ITEM_INT, ...) or "
        "MAV_CMD names (MAV_CMD_DO_SET_HOME, ...)",
    )
    g.add_argument("--no-status", action="store_true", help="no live status display (events still logged)")
    g.add_argument(
        "--accel-ff",
        choices=ACCEL_FF_CHOICES,
        default="auto",
        help="send the acceleration feed-forward with the velocity setpoints: auto (default) to the autopilots "
        "that add it once (PX4; not ArduPilot, which counts it twice: mavlink_wire/autopilot_modes.py), on, off",
    )
    g.add_argument(
        "--velocity-lag",
        type=velocity_lag,
        default=None,
        metavar="auto|S",
        help="the vehicles' velocity lag the safety filter plans with where longer than the mission's "
        "vel_time_constant_s: auto (default) the autopilots' (ArduPilot 0.9 s; with --offline the vehicle "
        "model's), or S seconds (0: the mission's)",
    )


def positive_seconds(text: str) -> float:
    """A number of seconds > 0 (argparse's one-line error otherwise)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected seconds > 0, got {text!r}")
    return value


def clock_rate(text: str) -> float:
    """--clock-rate: a speed-up within the clock's bounds (argparse's one-line error otherwise)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not RATE_MIN <= value <= RATE_MAX:
        raise argparse.ArgumentTypeError(f"expected a speed-up within {RATE_MIN:g}..{RATE_MAX:g}, got {text!r}")
    return value


def velocity_lag(text: str) -> float | None:
    """--velocity-lag: None for auto, else seconds >= 0 (argparse's one-line error otherwise)."""
    if text == "auto":
        return None
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"expected auto or seconds >= 0, got {text!r}")
    return value


def connections(mission: Mission, overrides: list[str]) -> dict[str, str | None]:
    """Vehicle name -> connection string (mission's, or its network's first, overridden by --connect)."""
    first = {n.name: n.connections[0] if n.connections else None for n in mission.networks}
    urls: dict[str, str | None] = {
        v.name: v.connection if v.network is None else first[v.network] for v in mission.vehicles
    }
    for net in mission.networks:
        for url in net.connections:
            try:
                parse_connection(url)
            except ConnectionStringError as exc:
                raise ConnectionStringError(f"network {net.name}: {exc}") from None
    for item in overrides:
        name, sep, url = item.partition("=")
        if not sep or not name or not url:
            raise ConnectionStringError(f"--connect {item!r}: expected NAME=URL")
        if name not in urls:
            raise ConnectionStringError(f"--connect {item!r}: no vehicle named {name!r} (vehicles: {', '.join(urls)})")
        urls[name] = url
    for name, url in urls.items():
        if url is not None:
            try:
                parse_connection(url)
            except ConnectionStringError as exc:
                raise ConnectionStringError(f"vehicle {name}: {exc}") from None
    return urls


def network_links(mission: Mission, urls: dict[str, str | None]) -> dict[str, str]:
    """Connection string -> mission network: every connection of each network, and the
    --connect URL of a vehicle on a network (it stays in its network's id space)."""
    out = {url: net.name for net in mission.networks for url in net.connections}
    for v in mission.vehicles:
        url = urls[v.name]
        if v.network is not None and url is not None:
            if out.setdefault(url, v.network) != v.network:
                raise ConnectionStringError(
                    f"--connect {v.name}={url}: that connection is network {out[url]}'s, "
                    f"and {v.name} is on network {v.network}"
                )
    return out


def run_live(mission: Mission, mission_path: Path, args: argparse.Namespace, out_dir: Path) -> int:
    from companion.live.signals import SignalTrap

    check_gcs_sysid(mission, args.gcs_sysid)
    urls = connections(mission, args.connect)
    networks = network_links(mission, urls)
    forward = forward_links(args.forward, args.forward_commands, tuple(n.name for n in mission.networks))
    policy = forward_policy(args.forward_commands, args.forward_allow)
    sign, key_path = signing_of(mission, mission_path, args.signing_key, args.allow_unsigned)
    nets = network_signing(mission, mission_path, args.allow_unsigned)
    if args.forward_signing and (sign is None or not forward):
        raise SigningError(
            "--forward-signing: needs --forward links and a signing key (--signing-key or the mission's)"
        )
    missing = [n for n, u in urls.items() if u is None]
    if missing and len(missing) < len(urls):
        raise ConnectionStringError(
            f"vehicle {missing[0]} has no connection: give it one in the mission or with "
            f"--connect {missing[0]}=URL (or give none to fly the bundled simulator)"
        )
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    from companion.live.bundled import prepare_law

    rate = args.clock_rate if args.clock_rate is not None else args.sim_speedup if missing else 1.0  # as _fly's
    # the control law loaded (or compiled, or its compile started) before a simulator starts or a vehicle is connected
    law = prepare_law(mission, rate)
    trap = SignalTrap().install()  # before the simulator starts: a Ctrl-C from here on ends in the safe stop
    sim = None
    try:
        if missing:
            signed = ["--signing-key", str(key_path), "--require-signing"] if key_path is not None else []
            own = {net: ["--signing-key", str(p), "--require-signing"] for net, (_, p) in nets.items() if p is not None}
            sim = _start_sim(mission, mission_path, args, out_dir, urls, signed, own)
            urls, networks = dict(sim.urls), dict(sim.networks)
        keys = [(sign, key_path), *nets.values()]
        return _fly(
            mission, mission_path, args, out_dir, urls, sim, trap, sign, networks, keys, policy, forward,
            {net: ls for net, (ls, _) in nets.items()},
        )  # fmt: skip
    finally:
        if law is not None:
            law.stop()
        if sim is not None and sim.running():
            sim.stop()
        trap.restore()


def forward_links(items: list[str], commands: bool, networks: tuple[str, ...] = ()) -> dict[str, str | None]:
    """--forward URL or NET=URL (a ground station of one mission network) as url -> network (None:
    every network's). With --forward-commands and several networks, whose system ids repeat,
    every ground station must be bound to one: its commands route by (network, sysid)."""
    out: dict[str, str | None] = {}
    for item in items:
        net, _, rest = item.partition("=")
        url, network = (rest, net) if rest and net in networks else (item, None)
        try:
            parse_connection(url)
        except ConnectionStringError as exc:
            raise ConnectionStringError(f"--forward: {exc}") from None
        out[url] = network
    if commands and not out:
        raise ConnectionStringError("--forward-commands: needs at least one --forward URL")
    unbound = [url for url, net in out.items() if net is None]
    if commands and len(networks) > 1 and unbound:
        raise ConnectionStringError(
            f"--forward-commands: the mission's vehicles are on {len(networks)} networks, whose system ids "
            f"repeat; bind each ground station to one, --forward NET=URL ({', '.join(networks)}), not {unbound[0]}"
        )
    return out


def forward_policy(commands: bool, allow: list[str]):
    """--forward-commands and --forward-allow as a forward.ForwardPolicy (None: read-only)."""
    from companion.live.forward import ForwardPolicy

    names = [n.strip() for item in allow for n in item.split(",") if n.strip()]
    if names and not commands:
        raise ConnectionStringError("--forward-allow: needs --forward-commands")
    if not commands:
        return None
    try:
        return ForwardPolicy.with_allowed(names)
    except ValueError as exc:
        raise ConnectionStringError(f"--forward-allow: {exc}") from None


def signing_of(mission: Mission, mission_path: Path | None, key_file: str | None, allow_unsigned: bool):
    """The links' signing (None: unsigned) from --signing-key or the mission's signing section,
    and the key file it came from (None for a variable): the bundled simulator signs with it too.
    Timestamps sent start above the one saved beside the key file (signing_stamp.py)."""
    from mavlink_wire.signing import SigningKeyError, load_key

    section = mission.signing
    if key_file is None and section is None:
        if allow_unsigned and not any(n.signing for n in mission.networks):
            raise SigningError("--allow-unsigned: needs a signing key (--signing-key or the mission's signing)")
        return None, None
    if key_file is None:
        return _section_signing(section, mission_path, allow_unsigned)
    try:
        key = load_key(key_file)
    except SigningKeyError as exc:
        raise SigningError(str(exc)) from None
    require = not allow_unsigned and (section.require if section is not None else True)
    return _signing(key, section.link_id if section is not None else 0, require, Path(key_file))


def network_signing(mission: Mission, mission_path: Path | None, allow_unsigned: bool) -> dict[str, tuple]:
    """Each mission network with a signing section of its own: its (LinkSigning, key file)."""
    return {
        n.name: _section_signing(n.signing, mission_path, allow_unsigned)
        for n in mission.networks
        if n.signing is not None
    }


def _section_signing(section, mission_path: Path | None, allow_unsigned: bool):
    """A mission signing section's (LinkSigning, key file or None for a variable)."""
    from mavlink_wire.signing import SigningKeyError, key_from_env, load_key

    key_file = None
    try:
        if section.key_env is not None:
            key = key_from_env(section.key_env)
        else:
            key_file = Path(section.key_file)
            if not key_file.is_absolute() and mission_path is not None:
                key_file = Path(mission_path).parent / key_file
            key = load_key(key_file)
    except SigningKeyError as exc:
        raise SigningError(str(exc)) from None
    return _signing(key, section.link_id, not allow_unsigned and section.require, key_file)


def _signing(key: bytes, link_id: int, require: bool, key_file: Path | None):
    from companion.live.codec import LinkSigning, SentStamps

    floor = load_stamp(stamp_path(key_file)) + 1 if key_file is not None else 0
    return LinkSigning(key, link_id, require, SentStamps(floor)), key_file


def check_gcs_sysid(mission: Mission, gcs_sysid: int) -> None:
    if not 1 <= gcs_sysid <= 255:
        raise ConnectionStringError(f"--gcs-sysid: must be 1..255, got {gcs_sysid}")
    if gcs_sysid in mission.sysids:
        raise ConnectionStringError(f"--gcs-sysid {gcs_sysid}: a mission vehicle has that system id")


def _start_sim(
    mission: Mission,
    mission_path: Path,
    args: argparse.Namespace,
    out_dir: Path,
    urls: dict[str, str | None],
    signed: list[str] | None = None,
    network_signed: dict[str, list[str]] | None = None,
):
    """``signed``: the simulators' signing arguments; ``network_signed``: a network's own instead."""
    extra = [a for item in args.sim_arg for a in shlex.split(item)]
    sim = BundledFleet(
        mission,
        mission_path,
        out_dir,
        speedup=args.sim_speedup,
        personality=args.sim_personality,
        extra_args=extra + (signed or []),
        network_args={net: extra + a for net, a in (network_signed or {}).items()},
        ports=args.sim_ports,
    )
    for name in urls:
        if name not in sim.urls:
            sim.stop()
            raise ConnectionStringError(f"the bundled simulator did not report vehicle {name}")
    return sim


def _fly(
    mission: Mission,
    mission_path: Path,
    args: argparse.Namespace,
    out_dir: Path,
    urls: dict[str, str],
    sim,
    trap,
    sign,
    networks: dict[str, str],
    keys: list[tuple],
    policy,
    forward: dict[str, str | None],
    network_signs: dict,
) -> int:
    """``keys``: each signing key's (LinkSigning, key file) whose last timestamp is saved after the run;
    ``network_signs``: the networks' own signing (network name -> LinkSigning)."""
    from companion.live.runner import LiveOptions, LiveRun

    options = LiveOptions(
        apf_method=args.apf,
        connect_timeout_s=args.connect_timeout,
        ready_timeout_s=args.ready_timeout,
        status=not args.no_status,
        accel_ff=args.accel_ff,
        velocity_lag_s=args.velocity_lag,
        tracking=args.tracking,
        max_link_delay_s=args.max_link_delay,
        clock_rate=args.clock_rate if args.clock_rate is not None else args.sim_speedup if sim is not None else 1.0,
        figures=not args.no_figures,
        gcs_sysid=args.gcs_sysid,
        signing=sign,
        forward=tuple(forward),
        forward_networks={url: net for url, net in forward.items() if net is not None},
        forward_signing=args.forward_signing,
        network_signing=dict(network_signs),
        forward_commands=policy,
    )
    finalize = (lambda: fold_report(sim.stop())) if sim is not None else None
    run = LiveRun(mission, mission_path, urls, out_dir, options, finalize, signals=trap, networks=networks)
    code, summary = run.run()
    for ls, key_path in keys:
        if key_path is None or ls is None or not ls.sent.latest_10us:
            continue
        try:
            save_stamp(stamp_path(key_path), ls.sent.latest_10us)
        except OSError as exc:
            print(f"companion: warning: signing timestamp not saved to {stamp_path(key_path)}: {exc}", file=sys.stderr)
    if run.crash_traceback:  # a bug: the vehicles are stopped and the outputs saved; show where
        print(run.crash_traceback, file=sys.stderr, end="", flush=True)
    print_summary(summary, out_dir)  # its last line: the error of a run that did not exit 0
    return code

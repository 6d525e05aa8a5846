"""Command line of the companion.

    companion --mission PATH --offline [--apf improved|classic|paper[+filter|-filter|-smoothing|-routes]] [--out DIR]
    companion --mission PATH [live options] [--apf ...] [--out DIR]     # live MAVLink run
    companion report DIR
    companion sweep --out DIR [...]     # seeded random missions flown offline (companion/sweep_cli.py)
    companion schema    # the JSON Schema of mission files (missions/mission.schema.json)
    companion signing setup --mission PATH --signing-key FILE   # SETUP_SIGNING to the vehicles

The subcommands are :data:`SUBCOMMANDS` (``companion --help`` lists them, each ``--help`` its own).

Every run writes a run directory (default ``runs/<scene>-<UTC timestamp>``) and prints
its summary as JSON on stdout; progress and the directory go to stderr. User errors
(a bad mission, a bad path) are one line on stderr and exit code 2.

The live MAVLink run's options and glue are in ``companion.live.entry`` (imported when a
run is parsed, so ``report`` and ``sweep`` start without pymavlink).

MissionError, RunDirError, UsageError and OSError become one-line messages with exit
code 2; any other exception with an integer ``exit_code`` attribute (the live mode's
LiveError) becomes a one-line message with that exit code.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
from pathlib import Path

import yaml

from companion.errors import CompanionError
from companion.mission_file import load_mission, mission_data
from companion.rundir import EXIT_OK, MISSION_COPY, SUMMARY_JSON, TRAJECTORY_CSV, RunDirError, fence_error
from companion.summary_print import print_summary
from companion.sweep import SweepError
from formation import kernel_cache
from formation.mission import Mission, MissionError, apf_variant
from formation.version import version
from sim_bridge.fleet_model import MODELS

EXIT_USAGE = 2

# the subcommands (the words before any option: main() dispatches on them) and their line in
# ``companion --help``
SUBCOMMANDS = {
    "report": "re-draw the figures of a run directory (DIR) and print its summary",
    "sweep": "fly seeded random missions offline, in parallel (docs/sweep.md)",
    "schema": "print the JSON Schema of mission files (missions/mission.schema.json)",
    "signing setup": "put a MAVLink 2 signing key on the vehicles (SETUP_SIGNING)",
}


def _subcommands_help() -> str:
    width = max(map(len, SUBCOMMANDS)) + 2
    lines = [f"  {name:<{width}}{line}" for name, line in SUBCOMMANDS.items()]
    return "subcommands (companion COMMAND --help for each):\n" + "\n".join(lines)


class UsageError(CompanionError):
    """A bad path or argument on the command line: one line, exit code 2."""

    exit_code = EXIT_USAGE


def run_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="companion",
        usage="%(prog)s --mission PATH [options]\n       %(prog)s {" + ",".join(SUBCOMMANDS) + "} ...",
        description="Fly UAV groups in formation (second-order consensus + improved APF): offline "
        "(--offline) or over MAVLink.",
        epilog=_subcommands_help(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    parser.add_argument(
        "--mission", required=True, metavar="PATH", help="mission YAML file, or a QGroundControl plan (FILE.plan)"
    )
    parser.add_argument(
        "--formation",
        metavar="F.yaml",
        help="with a .plan mission: the formation that flies it (a mission YAML without origin, geofence, goal and "
        "waypoints; default: a leader and three followers in the static scene's shape)",
    )
    parser.add_argument(
        "--offline", action="store_true", help="simulate with the core and the vehicle model only (no MAVLink)"
    )
    parser.add_argument(
        "--apf",
        default=None,
        metavar="METHOD",
        help="override the mission's method: improved, classic or paper (the paper as written), "
        "optionally with +filter, -filter, -smoothing or -routes (the ablation's variants)",
    )
    parser.add_argument(
        "--out", metavar="DIR", type=Path, default=None, help="run directory (default: runs/<scene>-<UTC timestamp>)"
    )
    parser.add_argument("--no-figures", action="store_true", help="skip drawing the PNG figures")
    parser.add_argument(
        "--vehicle-model",
        choices=MODELS,
        default="ideal",
        help="with --offline: the vehicles' response and navigation errors (default ideal: the "
        "core's own model, exact reports; ardupilot/px4: the bundled simulator's autopilot models)",
    )
    parser.add_argument("--seed", type=int, default=0, help="with --offline: seed of the vehicle model's noise")
    parser.add_argument(
        "--tracking",
        choices=("auto", "on", "off"),
        default="auto",
        help="boost the autopilot's velocity loop from the reported velocities (formation/tracking.py); "
        "auto (default): for PX4 vehicles (their heartbeat; offline: --vehicle-model px4)",
    )
    from companion.live.entry import add_arguments

    add_arguments(parser)
    return parser


def report_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="companion report", description="re-draw the figures of a run directory and print its summary"
    )
    parser.add_argument("run_dir", metavar="DIR", type=Path, help="a run directory written by companion")
    return parser


def signing_parser() -> argparse.ArgumentParser:
    """``companion signing``: its help and its errors (``companion signing setup`` has its own
    parser, companion.live.signing_setup)."""
    parser = argparse.ArgumentParser(prog="companion signing", description="MAVLink 2 signing of the vehicles")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    commands.add_parser("setup", help=SUBCOMMANDS["signing setup"], add_help=False)
    return parser


def schema_parser() -> argparse.ArgumentParser:
    return argparse.ArgumentParser(
        prog="companion schema",
        description="print the JSON Schema of mission files (formation/mission_schema.py); the shipped missions "
        "name its copy, missions/mission.schema.json, for editors with the YAML language server",
    )


def print_schema() -> int:
    from formation.mission_schema import json_schema

    print(json.dumps(json_schema(), indent=2))
    return EXIT_OK


def default_out_dir(scene: str, now: _dt.datetime | None = None, base: Path = Path("runs")) -> Path:
    """runs/<scene>-<UTC timestamp>, with -2, -3 ... appended if that directory exists."""
    now = now or _dt.datetime.now(_dt.timezone.utc)
    stem = f"{scene}-{now.strftime('%Y%m%dT%H%M%SZ')}"
    path, k = base / stem, 2
    while path.exists():
        path, k = base / f"{stem}-{k}", k + 1
    return path


def _run_offline(mission: Mission, mission_path: Path, args: argparse.Namespace, out_dir: Path) -> int:
    from companion.offline import run_offline, tracks
    from companion.rundir import save_run
    from formation.metrics import ground_truth
    from formation.warmup import prepare

    if not kernel_cache.ready():  # compiled up front (a live run does it in the background: companion.compile_law)
        print("companion: compiling the control step (once after an install or an update, about half a minute)",
              file=sys.stderr, flush=True)  # fmt: skip
    prepare(flight=args.vehicle_model == "ideal")  # compiled (first run) or loaded now, not within the flight's wall_s
    tracking = None if args.tracking == "auto" else args.tracking == "on"
    result = run_offline(
        mission,
        args.apf,
        vehicle_model=args.vehicle_model,
        seed=args.seed,
        tracking=tracking,
        accel_ff=args.accel_ff,
        velocity_lag_s=args.velocity_lag,
    )
    extra = {
        "mode": "offline",
        "apf_method": args.apf or result.plan.apf.method,
        "vehicle_model": args.vehicle_model,
        "tracking": tracks(args.vehicle_model, tracking),
        "seed": args.seed,
        "end_reason": result.end_reason,
        "exit_code": result.exit_code,
        "error": None
        if result.exit_code == EXIT_OK
        else fence_error(list(result.fence_breaches))
        if result.fence_breaches
        else f"the goal was not held within duration_s = {mission.duration_s:g} s",
        "mission_file": str(mission_path),
    }
    if mission.geofence is not None:
        extra["geofence"] = {"breaches": list(result.fence_breaches)}
    if result.true_pos_m is not None:
        extra["truth"] = ground_truth(result.plan, result.trajectory.t_s, result.true_pos_m)
    summary = save_run(
        out_dir,
        plan=result.plan,
        trajectory=result.trajectory,
        scene=mission.scene,
        mission_path=mission_path,
        wall_s=result.wall_s,
        extra=extra,
        figures=not args.no_figures,
    )
    print_summary(summary, out_dir)
    return summary["exit_code"]


def _run(argv: list[str]) -> int:
    args = run_parser().parse_args(argv)
    mission_path = Path(args.mission)
    mission = load_mission(mission_path, args.formation)
    if args.apf is not None:
        apf_variant(mission.apf, args.apf)  # a wrong name is one line (MissionError), before anything runs
    out_dir = args.out if args.out is not None else default_out_dir(mission.scene)
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError(f"--out {out_dir}: exists and is not a directory")
    data, ignored = mission_data(mission_path, args.formation)
    if ignored is not None:  # from a plan: the mission flown is written out (the run's copy), its omissions said
        out_dir.mkdir(parents=True, exist_ok=True)
        mission_path = out_dir / MISSION_COPY
        mission_path.write_text(yaml.safe_dump(data, sort_keys=False))
        if ignored:
            print(f"companion: plan: not flown: {', '.join(ignored)}", file=sys.stderr, flush=True)
    if args.offline:
        return _run_offline(mission, mission_path, args, out_dir)
    from companion.live.entry import run_live

    return run_live(mission, mission_path, args, out_dir)


def report(run_dir: Path) -> int:
    """Re-draw the figures of ``run_dir`` from trajectory.csv and its mission copy; print the summary."""
    from companion.figures import draw_figures
    from companion.rundir import read_summary, read_trajectory
    from formation.plan import plan_from_mission

    if not run_dir.is_dir():
        raise UsageError(f"{run_dir}: not a run directory")
    summary = read_summary(run_dir / SUMMARY_JSON)
    traj = read_trajectory(run_dir / TRAJECTORY_CSV)
    mission = load_mission(run_dir / MISSION_COPY)
    method = summary.get("apf_method")
    plan = plan_from_mission(mission, method if isinstance(method, str) else None)
    if tuple(plan.names) != traj.names:
        raise UsageError(
            f"{run_dir / TRAJECTORY_CSV}: vehicles {', '.join(traj.names)} do not match "
            f"the mission's {', '.join(plan.names)}"
        )
    draw_figures(run_dir, traj, plan, title=f"{mission.scene}, {method} APF" if method else mission.scene)
    print_summary(summary, run_dir)
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """Console entry point; returns (and, as a script, exits with) the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv[:1] == ["report"]:
            return report(report_parser().parse_args(argv[1:]).run_dir)
        if argv[:1] == ["sweep"]:
            from companion.sweep_cli import sweep

            return sweep(argv[1:])
        if argv[:1] == ["schema"]:
            schema_parser().parse_args(argv[1:])
            return print_schema()
        if argv[:1] == ["signing"]:
            # anything but "signing setup ...": the signing parser's help, or its error (exit 2)
            rest = argv[2:] if argv[1:2] == ["setup"] else signing_parser().parse_known_args(argv[1:])[1]
            from companion.live.signing_setup import main as signing_setup

            return signing_setup(rest)
        return _run(argv)
    except (MissionError, RunDirError, UsageError, SweepError) as exc:
        print(f"companion: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"companion: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("companion: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # errors of the live mode that carry their own exit code
        code = getattr(exc, "exit_code", None)
        if isinstance(code, int) and not isinstance(code, bool):
            print(f"companion: error: {exc}", file=sys.stderr)
            return code
        raise


if __name__ == "__main__":
    sys.exit(main())

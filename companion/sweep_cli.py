"""The command line of ``companion sweep`` (docs/sweep.md)::

    companion sweep [--families F,...] [--count N] [--seed S] --out DIR [--apf M,...]
                    [--workers K] [--ray ADDRESS] [--keep-missions] [--max-duration-s S]

Wrong options are one-line :class:`companion.sweep.SweepError` messages (exit code 2).
Progress goes to stderr, summary.md to stdout; the exit code is 0 once every job has
its row, whatever the missions' outcomes (they are the sweep's result, in its files).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from companion import sweep_report
from companion.sweep import ORCA, Progress, SweepError, plan_jobs, run_jobs
from formation.families import FAMILIES
from formation.mission import ApfParams, MissionError, apf_variant
from sim_bridge.fleet_model import MODELS


def check_methods(names: Sequence[str]) -> None:
    """Raise SweepError unless every name is "orca" or a method (or ablation variant) the
    mission schema accepts (formation.mission.apf_variant)."""
    for name in names:
        if name == ORCA:
            continue
        try:
            apf_variant(ApfParams(), name)
        except MissionError as exc:
            raise SweepError(f"--apf {name}: {exc} (or {ORCA})") from None


def sweep_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="companion sweep",
        description="Fly seeded random missions of several families offline, in parallel, and write "
        "results.csv, results.json, summary.md and histograms (docs/sweep.md).",
    )
    parser.add_argument(
        "--families", default=",".join(FAMILIES), help=f"comma-separated families (default: all: {','.join(FAMILIES)})"
    )
    parser.add_argument("--count", type=int, default=10, help="missions per family (default 10)")
    parser.add_argument("--seed", type=int, default=0, help="sweep seed; mission seeds derive from it (default 0)")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    parser.add_argument(
        "--apf",
        default="improved",
        help="comma-separated methods: improved, classic, paper, their ablation variants (e.g. "
        "improved-filter, paper+filter) and 'orca' (default improved)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="processes (default: all cores); 1 runs in this process",
    )
    parser.add_argument(
        "--ray",
        metavar="ADDRESS",
        default=None,
        help="run the jobs on a Ray cluster at ADDRESS ('local' starts one; needs the ray extra)",
    )
    parser.add_argument(
        "--keep-missions", action="store_true", help="write every mission flown as DIR/missions/<family>-<seed>.yaml"
    )
    parser.add_argument(
        "--max-duration-s",
        type=float,
        default=None,
        metavar="S",
        help="cap every mission's duration_s at S (a quick look; longer missions end 'duration')",
    )
    parser.add_argument(
        "--uncertainty-sigmas",
        type=float,
        default=None,
        metavar="K",
        help="every mission's uncertainty_sigmas (default: the mission's, 3): how many reported position "
        "standard deviations widen the safety distance; 0 flies blind to the estimators' errors",
    )
    parser.add_argument(
        "--vehicle-model",
        choices=MODELS,
        default="ideal",
        help="the vehicles' response and estimator errors (default ideal); safety figures are "
        "then of the true positions",
    )
    parser.add_argument("--no-figures", action="store_true", help="skip the histograms")
    return parser


def _names(text: str, option: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise SweepError(f"{option}: expected a comma-separated list, got {text!r}")
    if len(set(names)) != len(names):
        raise SweepError(f"{option}: {text!r} names one twice")
    return names


def _methods(text: str) -> list[str]:
    methods = _names(text, "--apf")
    check_methods(methods)
    if ORCA in methods:
        from companion.orca import available

        if not available():
            print(
                "companion sweep: orca skipped: pyrvo is not installed (pip install 'formation-companion[orca]')",
                file=sys.stderr,
            )
            methods.remove(ORCA)
            if not methods:
                raise SweepError("--apf: nothing left to fly without orca")
    return methods


def sweep(argv: Sequence[str]) -> int:
    """``companion sweep ...``; returns the exit code."""
    args = sweep_parser().parse_args(list(argv))
    families = _names(args.families, "--families")
    for family in families:
        if family not in FAMILIES:
            raise SweepError(f"--families: unknown family {family!r} (known: {', '.join(FAMILIES)})")
    for option, value in (("--count", args.count), ("--workers", args.workers)):
        if value < 1:
            raise SweepError(f"{option}: must be >= 1, got {value}")
    if args.max_duration_s is not None and not args.max_duration_s > 0:
        raise SweepError(f"--max-duration-s: must be > 0, got {args.max_duration_s}")
    if args.uncertainty_sigmas is not None and not args.uncertainty_sigmas >= 0:
        raise SweepError(f"--uncertainty-sigmas: must be >= 0, got {args.uncertainty_sigmas}")
    if args.out.exists() and not args.out.is_dir():
        raise SweepError(f"--out {args.out}: exists and is not a directory")
    methods = _methods(args.apf)
    jobs = plan_jobs(
        families, args.count, args.seed, methods, args.max_duration_s, args.vehicle_model, args.uncertainty_sigmas
    )
    progress = Progress(len(jobs))
    started = time.perf_counter()
    rows = run_jobs(jobs, args.workers, progress.update, args.ray)
    meta = {
        "families": families,
        "count": args.count,
        "seed": args.seed,
        "methods": methods,
        "workers": args.workers,
        "ray": args.ray,
        "max_duration_s": args.max_duration_s,
        "uncertainty_sigmas": args.uncertainty_sigmas,
        "vehicle_model": args.vehicle_model,
        "jobs": len(jobs),
        "wall_s": round(time.perf_counter() - started, 3),
        "cpu_count": os.cpu_count(),
    }
    sweep_report.write_all(args.out, rows, meta, figures=not args.no_figures, keep_missions=args.keep_missions)
    print((args.out / sweep_report.SUMMARY_MD).read_text(encoding="utf-8"), end="")
    print(f"sweep directory: {args.out}", file=sys.stderr)
    return 0

"""A run's summary on the terminal: the offline run, the live run and ``companion report`` end with it."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from companion.rundir import SUMMARY_JSON


def print_summary(summary: dict[str, Any], run_dir: Path | None = None) -> None:
    """The summary as JSON on stdout, the directory on stderr, and last, for a run that did not
    exit 0, its error (an unsafe run's says how: formation.metrics.safety_verdict). Long lists
    and nested records (the simulator's per-vehicle report) are shortened; summary.json has
    them whole."""
    shown = dict(summary)
    events = shown.get("collision_events")
    if isinstance(events, list) and len(events) > 10:
        shown["collision_events"] = events[:10] + [f"... {len(events) - 10} more in {SUMMARY_JSON}"]
    for key, value in summary.items():
        if isinstance(value, dict) and any(isinstance(v, dict) for v in value.values()):
            shown[key] = f"(in {SUMMARY_JSON})"
    print(json.dumps(shown, indent=2), flush=True)
    if run_dir is not None:
        print(f"run directory: {run_dir}", file=sys.stderr, flush=True)
    if summary.get("exit_code") and summary.get("error"):  # the last line says why, whatever scrolled past
        print(f"companion: error: {summary['error']}", file=sys.stderr, flush=True)

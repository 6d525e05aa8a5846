"""What ``companion sweep`` writes into its directory:

- ``results.csv``: one row per (mission, method), columns :data:`companion.sweep.COLUMNS`
  (an empty cell is "none": no such pair, never arrived, no error);
- ``results.json``: ``{"sweep": {options, wall_s, ...}, "columns": [...], "rows": [...]}``;
- ``summary.md``: a table per family x method, and example seeds of every kind of failure;
- ``hist_min_separation.png``, ``hist_time_to_goal.png``: histograms per method;
- ``missions/<family>-<seed>.yaml`` with ``--keep-missions``: the missions as flown.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from companion.sweep import COLUMNS, mission_data
from formation.families import SAFETY_M, FamilyError

RESULTS_CSV, RESULTS_JSON, SUMMARY_MD = "results.csv", "results.json", "summary.md"
HIST_SEPARATION, HIST_TIME_TO_GOAL = "hist_min_separation.png", "hist_time_to_goal.png"
EXAMPLES = 5  # seeds listed per kind of failure


def write_csv(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    with open(path, "w", encoding="utf-8", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows({k: ("" if row[k] is None else row[k]) for k in COLUMNS} for row in rows)


def write_json(path: Path, rows: Sequence[dict[str, Any]], meta: dict[str, Any]) -> None:
    data = {"sweep": meta, "columns": list(COLUMNS), "rows": [{k: row[k] for k in COLUMNS} for row in rows]}
    path.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")


def _fmt(value: float | None, digits: int = 2) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _values(rows: Sequence[dict], key: str) -> np.ndarray:
    return np.array([r[key] for r in rows if r[key] is not None], dtype=float)


def _cells(rows: Sequence[dict]) -> list[str]:
    n = len(rows)
    held = sum(r["end_reason"] == "hold" for r in rows)
    flown = [r for r in rows if r["end_reason"] != "error"]
    sep, clear, ttg = (
        _values(flown, "min_separation_m"),
        _values(flown, "min_obstacle_clearance_m"),
        _values(flown, "time_to_goal_s"),
    )
    worst = _values(flown, "worst_breach_m")
    p50, p95 = np.percentile(ttg, [50, 95]) if ttg.size else (None, None)
    return [
        str(n),
        f"{100 * held / n:.0f} %",
        str(n - len(flown)),
        f"{sum(r['collisions'] for r in flown)} ({sum(r['collisions'] > 0 for r in flown)})",
        f"{sum(r['safety_breaches'] for r in flown)} ({sum(r['safety_breaches'] > 0 for r in flown)})",
        _fmt(worst.max() if worst.size else None),
        _fmt(sep.min() if sep.size else None),
        _fmt(clear.min() if clear.size else None),
        f"{ttg.size}",
        _fmt(p50, 1),
        _fmt(p95, 1),
        _fmt(float(np.mean([r["wall_s"] for r in rows])), 1),
    ]


HEADER = (
    "family",
    "method",
    "missions",
    "hold",
    "errors",
    "collisions (missions)",
    "breaches (missions)",
    "worst breach m",
    "min sep m",
    "min clearance m",
    "arrived",
    "p50 time to goal s",
    "p95 time to goal s",
    "wall s / mission",
)


def _failures(rows: Sequence[dict]) -> list[str]:
    """Example seeds of every kind of failure, per family and method."""
    kinds = (
        ("error", lambda r: r["end_reason"] == "error"),
        ("collision", lambda r: r["end_reason"] != "error" and r["collisions"] > 0),
        ("breach", lambda r: r["end_reason"] != "error" and r["safety_breaches"] > 0),
        ("no hold", lambda r: r["end_reason"] == "duration"),
    )
    lines = []
    for (family, method), group in _by_cell(rows).items():
        for kind, test in kinds:
            bad = [r for r in group if test(r)]
            if not bad:
                continue
            shown = ", ".join(str(r["seed"]) for r in bad[:EXAMPLES]) + (", ..." if len(bad) > EXAMPLES else "")
            line = f"- {family} / {method}: {len(bad)} {kind}: seeds {shown}"
            if kind == "error":
                messages = sorted({r["error"] for r in bad})
                line += "; " + "; ".join(f"`{m}`" for m in messages[:3]) + (" ..." if len(messages) > 3 else "")
            lines.append(line)
    return lines or ["- none"]


def _by_cell(rows: Sequence[dict]) -> dict[tuple[str, str], list[dict]]:
    cells: dict[tuple[str, str], list[dict]] = {}
    for row in rows:
        cells.setdefault((row["family"], row["method"]), []).append(row)
    return cells


def _truth_line(model: str) -> str:
    """Which figures are true and which reported, for the vehicle model flown."""
    if model == "ideal":
        return "Vehicle model ideal: the vehicles report their true positions, so every figure is true."
    return (
        f"Vehicle model {model}: collisions, breaches, separations and clearances are of the TRUE positions "
        "(the model's ground truth); the formation and time figures are of the positions the vehicles "
        "reported, which the controller saw."
    )


def summary_markdown(rows: Sequence[dict[str, Any]], meta: dict[str, Any]) -> str:
    """summary.md: the options, the table per family x method and the failures."""
    runner = f"Ray at {meta['ray']}" if meta.get("ray") else f"{meta['workers']} worker process(es)"
    rate = meta["jobs"] / meta["wall_s"] if meta["wall_s"] > 0 else float("nan")
    lines = [
        "# Sweep",
        "",
        f"Families {', '.join(meta['families'])}; {meta['count']} missions each; seed {meta['seed']}; methods "
        f"{', '.join(meta['methods'])}; {runner}"
        + (f"; durations capped at {meta['max_duration_s']} s" if meta.get("max_duration_s") else "")
        + (f"; uncertainty_sigmas {meta['uncertainty_sigmas']:g}" if meta.get("uncertainty_sigmas") is not None else "")
        + ".",
        f"{meta['jobs']} runs in {meta['wall_s']:.1f} s wall time ({rate:.2f} runs/s).",
        "",
        "hold: share of missions that reached the hold; collisions and breaches: events (missions with one);"
        " worst breach: how far inside the safety distance the closest approach came; arrived: missions whose"
        " leaders all reached their goals, over which the times to goal are taken.",
        "",
        _truth_line(meta.get("vehicle_model") or "ideal"),
        "",
        "| " + " | ".join(HEADER) + " |",
        "|" + "---|" * len(HEADER),
    ]
    for (family, method), group in _by_cell(rows).items():
        lines.append("| " + " | ".join([family, method] + _cells(group)) + " |")
    lines += ["", "## Failures (example seeds)", "", *_failures(rows), ""]
    return "\n".join(lines)


def draw_histograms(out: Path, rows: Sequence[dict[str, Any]]) -> list[Path]:
    """Histograms per method of min separation and time to goal (all families together)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    methods = list(dict.fromkeys(r["method"] for r in rows))
    paths = []
    for key, name, label, title in (
        ("min_separation_m", HIST_SEPARATION, "min separation (m)", "closest UAV pair of each mission"),
        ("time_to_goal_s", HIST_TIME_TO_GOAL, "time to goal (s)", "time until the last leader reached its goal"),
    ):
        fig = Figure(figsize=(8, 4.5), dpi=100, layout="constrained")
        ax = fig.add_subplot(1, 1, 1)
        data = [_values([r for r in rows if r["method"] == m], key) for m in methods]
        pooled = np.concatenate(data) if data else np.array([])
        bins = np.histogram_bin_edges(pooled, bins=30) if pooled.size else 10
        for method, values in zip(methods, data):
            ax.hist(values, bins=bins, histtype="step", lw=1.8, label=f"{method} ({values.size})")
        if key == "min_separation_m":
            ax.axvline(SAFETY_M, color="k", ls="--", lw=1, label="safety distance")
        ax.set_xlabel(label)
        ax.set_ylabel("missions")
        ax.set_title(title)
        ax.legend(fontsize=8)
        fig.savefig(out / name)
        paths.append(out / name)
    return paths


def write_missions(
    folder: Path, rows: Sequence[dict[str, Any]], max_duration_s: float | None, uncertainty_sigmas: float | None = None
) -> list[Path]:
    """Each distinct (family, seed) of the rows as YAML that ``companion --mission`` flies."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for family, seed in dict.fromkeys((r["family"], r["seed"]) for r in rows):
        try:
            data = mission_data(family, seed, max_duration_s, uncertainty_sigmas)
        except FamilyError:
            continue  # its rows carry the error
        path = folder / f"{family}-{seed}.yaml"
        head = f"# family {family}, seed {seed} (formation.families.generate)"
        if max_duration_s is not None:
            head += f", duration_s capped at {max_duration_s}"
        path.write_text(head + "\n" + yaml.safe_dump(data, sort_keys=False, default_flow_style=None), encoding="utf-8")
        paths.append(path)
    return paths


def write_all(
    out: Path, rows: Sequence[dict[str, Any]], meta: dict[str, Any], figures: bool = True, keep_missions: bool = False
) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / RESULTS_CSV, rows)
    write_json(out / RESULTS_JSON, rows, meta)
    (out / SUMMARY_MD).write_text(summary_markdown(rows, meta), encoding="utf-8")
    if figures:
        draw_histograms(out, rows)
    if keep_missions:
        write_missions(out / "missions", rows, meta.get("max_duration_s"), meta.get("uncertainty_sigmas"))

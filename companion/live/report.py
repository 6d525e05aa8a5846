"""What a live run reports: summary.json (saved with the run's figures), the released
vehicles' end states, the mission networks."""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from companion.live.flight import ControlLoop
from companion.live.phases import Crew
from companion.live.vehicle_state import VehicleState
from companion.rundir import FLOWN_EXIT_CODES, SUMMARY_JSON, TrajectoryRecorder, save_run, write_summary
from formation.mission import Mission
from formation.plan import FormationPlan


def end_reason(code: int, flown_reason: str | None) -> str | None:
    """summary.json's ``end_reason``: the formation phase's when flown, else aborted (a signal) or error."""
    if code in FLOWN_EXIT_CODES:
        return flown_reason
    return "aborted" if code >= 128 else "error"


def tracked_names(plan: FormationPlan, loop: ControlLoop | None) -> list[str]:
    """The vehicles whose setpoints went through formation.tracking (none before the flight)."""
    if loop is None:
        return []
    return [n for n, on in zip(plan.names, loop.tracked()) if on]


def released_facts(
    vehicles: list[VehicleState], loop: ControlLoop | None, crew: Crew | None
) -> dict[str, dict[str, Any]]:
    """Why, when (mission s into the formation flight) and in what state each released vehicle ended."""
    if loop is None:
        return {}
    t0 = loop.t_start or 0.0
    out = {}
    for v in vehicles:
        if v.name not in loop.released:
            continue
        t_s, why = loop.release_why[v.name]
        ap = crew.ap(v) if crew is not None else None
        out[v.name] = {
            "why": why,
            "released_at_s": round(t_s - t0, 3),
            "end_mode": ap.mode_name(v.custom_mode) if ap is not None and v.heartbeats else None,
            "end_armed": v.armed,
            "end_in_air": v.in_air,
            "last_heard_s_before_end": _rounded(v.link_age_s()),
        }
    return out


def network_report(mission: Mission, urls: dict[str, str], networks: dict[str, str]) -> dict[str, Any]:
    """Mission network -> its links and its vehicles (empty when every link is its own network)."""
    out: dict[str, Any] = {}
    for url, net in networks.items():
        out.setdefault(net, {"connections": [], "vehicles": []})["connections"].append(url)
    for v in mission.vehicles:
        net = networks.get(urls[v.name])
        if net is not None:
            out[net]["vehicles"].append(v.name)
    return out


def networks_text(mission: Mission, urls: dict[str, str], networks: dict[str, str]) -> str:
    """ "; networks net1 (248 vehicles on 248 links), ..." when the vehicles are on mission networks."""
    if not networks:
        return ""
    links = Counter(networks.values())
    count = Counter(networks.get(urls[v.name]) for v in mission.vehicles)
    return "; networks " + ", ".join(
        f"{net} ({count[net]} vehicles on {n} link{'s' if n > 1 else ''})" for net, n in links.items()
    )


def save_summary(
    out_dir: Path,
    mission: Mission,
    mission_path: Path | None,
    plan: FormationPlan,
    recorder: TrajectoryRecorder,
    facts: dict[str, Any],
    released: dict[str, dict[str, Any]],
    wall_s: float,
    figures: bool,
) -> dict[str, Any]:
    """Write summary.json (and the figures, when asked and anything was recorded); returns it.
    A failing figure is retried without figures (its error in ``figures_error``)."""
    if len(recorder):
        for fig in (figures, False) if figures else (False,):
            try:
                return save_run(
                    out_dir,
                    plan=plan,
                    trajectory=recorder.trajectory(),
                    scene=mission.scene,
                    mission_path=mission_path,
                    wall_s=wall_s,
                    extra=facts,
                    figures=fig,
                    released=released,
                    write_csv=False,
                )  # streamed while flying
            except Exception as exc:  # never lose the record over a figure
                facts["figures_error"] = f"{type(exc).__name__}: {exc}"
    summary = {**_empty_summary(mission, plan), "wall_s": wall_s, **facts, "released": released}
    write_summary(out_dir / SUMMARY_JSON, summary)
    return summary


def _empty_summary(mission: Mission, plan: FormationPlan) -> dict[str, Any]:
    """The offline summary's keys, all None (no formation flight took place)."""
    from companion.offline import initial_airborne_state
    from formation import metrics

    pos, vel = initial_airborne_state(mission)
    keys = metrics.summarise(plan, np.array([0.0]), pos[None], vel[None], vel[None], scene=mission.scene, wall_s=0.0)
    out = {k: None for k in keys}
    out.update(scene=mission.scene, uavs=plan.n, collisions=None, collision_events=[])
    return out


def _rounded(value: float) -> float | None:
    return round(value, 3) if math.isfinite(value) else None

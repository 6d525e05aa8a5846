"""Live terminal status: a redrawn block on a TTY, plain log lines otherwise.

On a terminal the block (phase, per-vehicle position, speed, link age, mode, plus the
minimum separation and obstacle clearance over the interval since the last status, formation
error and progress) is redrawn at most every
``period_s`` wall seconds and events scroll above it; when stdout/stderr is not a
terminal a one-line summary is printed every ``line_period_s`` mission seconds. The
caller asks ``due()`` first and computes the figures only then; the block lists at most
BLOCK_VEHICLES vehicles (a fleet: the worst links first).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import TextIO

import numpy as np

BLOCK_VEHICLES = 20


@dataclass
class Progress:
    """Formation-wide figures: of the latest tick, but the separation and obstacle clearance,
    which are the smallest since the last status (companion.live.separation)."""

    t_s: float = 0.0
    min_separation_m: float | None = None
    min_clearance_m: float | None = None
    formation_rms_m: float | None = None
    goal_distance_m: float | None = None
    hold_s: float = 0.0
    link_delay_s: float | None = None  # the worst vehicle's link delay now (link_delay.py)


class StatusDisplay:
    """Status output to ``stream`` (stderr by default: stdout carries the summary JSON)."""

    def __init__(
        self,
        stream: TextIO | None = None,
        tty: bool | None = None,
        period_s: float = 0.25,
        line_period_s: float = 5.0,
        enabled: bool = True,
    ) -> None:
        self.stream = stream or sys.stderr
        self.tty = (self.stream.isatty() if tty is None else tty) and enabled
        self.enabled = enabled
        self.period_s, self.line_period_s = period_s, line_period_s
        self._last_draw = 0.0
        self._last_line_t = -1e9
        self._drawn_lines = 0
        self.phase = "start"

    def event(self, text: str) -> None:
        """An event line (always shown, also without the status display)."""
        self._clear()
        self.stream.write(text + "\n")
        self.stream.flush()

    def _clear(self) -> None:
        if self.tty and self._drawn_lines:
            self.stream.write(f"\x1b[{self._drawn_lines}F\x1b[J")
            self._drawn_lines = 0

    def due(self, mission_t_s: float) -> bool:
        """Would ``update`` draw now? (The figures of a fleet are worth computing only then.)"""
        if not self.enabled:
            return False
        if self.tty:
            return time.monotonic() - self._last_draw >= self.period_s
        return mission_t_s - self._last_line_t >= self.line_period_s

    def update(self, vehicles, mission_t_s: float, progress: Progress | None, modes: dict[str, str]) -> None:
        if not self.due(mission_t_s):
            return
        if self.tty:
            self._last_draw = time.monotonic()
            self._clear()
            lines = self.block(vehicles, mission_t_s, progress, modes)
            self.stream.write("\n".join(lines) + "\n")
            self.stream.flush()
            self._drawn_lines = len(lines)
        else:
            self._last_line_t = mission_t_s
            self.stream.write(self.line(vehicles, mission_t_s, progress) + "\n")
            self.stream.flush()

    def block(self, vehicles, mission_t_s: float, progress: Progress | None, modes: dict[str, str]) -> list[str]:
        head = f"phase {self.phase}  t={mission_t_s:7.1f} s"
        if progress is not None:
            head += "  " + _progress_text(progress)
        lines = [
            head,
            f"{'vehicle':<14}{'sysid':>5} {'mode':<12}{'east':>8}{'north':>8}{'up':>6}{'speed':>7}{'link':>7}",
        ]
        shown = list(vehicles)
        if len(shown) > BLOCK_VEHICLES:
            shown = sorted(shown, key=lambda v: -v.link_age_s(mission_t_s))[:BLOCK_VEHICLES]
        for v in shown:
            if v.pos_enu_m is None:
                e = n = u = float("nan")
            else:
                e, n, u = v.pos_enu_m
            speed = float(np.linalg.norm(v.vel_enu_m_s)) if v.vel_enu_m_s is not None else float("nan")
            age = v.link_age_s(mission_t_s)
            lines.append(
                f"{v.name:<14}{v.sysid:>5} {modes.get(v.name, '?'):<12}{e:8.1f}{n:8.1f}{u:6.1f}{speed:7.2f}{age:6.1f}s"
            )
        if len(shown) < len(vehicles):
            lines.append(f"... and {len(vehicles) - len(shown)} more (these {len(shown)}: the oldest links)")
        return lines

    def line(self, vehicles, mission_t_s: float, progress: Progress | None) -> str:
        worst = max((v.link_age_s(mission_t_s) for v in vehicles), default=0.0)
        text = f"[{self.phase}] t={mission_t_s:.1f} s, worst link age {worst:.1f} s"
        return text + (", " + _progress_text(progress) if progress is not None else "")

    def close(self) -> None:
        self._drawn_lines = 0


def _progress_text(p: Progress) -> str:
    parts = [f"flight {p.t_s:.1f} s"]
    if p.min_separation_m is not None:
        parts.append(f"min sep {p.min_separation_m:.1f} m")
    if p.min_clearance_m is not None:
        parts.append(f"min clearance {p.min_clearance_m:.1f} m")
    if p.formation_rms_m is not None:
        parts.append(f"formation err {p.formation_rms_m:.2f} m")
    if p.goal_distance_m is not None:
        parts.append(f"to goal {p.goal_distance_m:.1f} m")
    if p.hold_s > 0:
        parts.append(f"holding {p.hold_s:.1f} s")
    if p.link_delay_s is not None:
        parts.append(f"link delay {p.link_delay_s:.2f} s")
    return ", ".join(parts)


def progress_of(
    plan, t_s: float, pos_m: np.ndarray, hold_s: float, min_separation_m: float | None, min_clearance_m: float | None
) -> Progress:
    """Formation RMS error and worst leader goal distance of one sample, with the smallest
    separation and clearance of the interval (companion.live.separation.SeparationWatch.take)."""
    pos = np.asarray(pos_m, dtype=float)
    followers = ~plan.is_leader
    rms = None
    if followers.any():
        err = pos[followers, :2] - (pos[plan.leader_index[followers], :2] + plan.offsets_m[followers])
        rms = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    steer = plan.is_leader & plan.steer_leader
    goal = float(np.linalg.norm(pos[steer, :2] - plan.goals_m[steer], axis=1).max()) if steer.any() else None
    return Progress(t_s, min_separation_m, min_clearance_m, rms, goal, hold_s)

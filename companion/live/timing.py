"""What the formation phase cost: summary.json's ``timing`` (benchmarks/bench_live.py reads it).

Per formation tick: the tick latency, from the wake-up of the loop that brought the
tick's newest telemetry in (Runtime.woke_s) to the last setpoint of the tick written to
its socket, and the control step's wall and CPU time (and the latency without the step).
Over the phase: the companion process's CPU time (and the part of it spent in the
kernel: system calls, the UDP stack, which any MAVLink program pays per datagram) and
wall time, the messages in and out, the peak resident memory (VmHWM, so far in the run)
and the resident memory at its end; the garbage collector's: the objects it tracks at the
phase's end (those frozen before the flight, companion.compile_law, not counted), its full
collections and its longest pause, during which no thread of the companion runs. Times come
from time.perf_counter, time.process_time and os.times: they measure, they never decide.
"""

from __future__ import annotations

import gc
import os
import time
from array import array
from collections.abc import Iterable
from typing import Any

import numpy as np


def _status_mb(field: str) -> float | None:
    """A memory figure of /proc/self/status in MiB (VmRSS: resident now, VmHWM: its peak;
    ru_maxrss would also count the parent's peak from before the exec)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) / 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


class PhaseTiming:
    """Collects the figures of one formation phase (one float per tick and series)."""

    def __init__(self) -> None:
        self.latency_s = array("d")
        self.step_wall_s = array("d")
        self.step_cpu_s = array("d")
        self._start: tuple[float, float, float, int, int, int] | None = None
        self._stop: tuple[float, float, float, int, int, int] | None = None
        self.rss_end_mb: float | None = None
        self.gc_tracked: int | None = None
        self.gc_full = 0
        self.gc_pause_max_s = 0.0
        self._gc_began_s = 0.0

    def _on_gc(self, phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            self._gc_began_s = time.perf_counter()
            return
        self.gc_pause_max_s = max(self.gc_pause_max_s, time.perf_counter() - self._gc_began_s)
        self.gc_full += info["generation"] == 2

    @staticmethod
    def _now(links: Iterable[Any], skipped: int) -> tuple[float, float, float, int, int, int]:
        counters = [getattr(link, "counters", {}) for link in links]
        return (
            time.perf_counter(),
            time.process_time(),
            os.times().system,
            sum(c.get("received", 0) for c in counters),
            sum(c.get("sent", 0) for c in counters),
            skipped,
        )

    def start(self, links: Iterable[Any], skipped: int) -> None:
        """The phase begins (``skipped``: the pacer's count of skipped ticks so far)."""
        self._start = self._now(links, skipped)
        gc.callbacks.append(self._on_gc)

    def stop(self, links: Iterable[Any], skipped: int) -> None:
        if self._start is not None and self._stop is None:
            self._stop = self._now(links, skipped)
            self.rss_end_mb = _status_mb("VmRSS")
            self.gc_tracked = len(gc.get_objects())
            if self._on_gc in gc.callbacks:
                gc.callbacks.remove(self._on_gc)

    def step(self, wall_s: float, cpu_s: float) -> None:
        self.step_wall_s.append(wall_s)
        self.step_cpu_s.append(cpu_s)

    def tick(self, latency_s: float) -> None:
        self.latency_s.append(latency_s)

    def report(self, n_vehicles: int) -> dict[str, Any]:
        """JSON-ready figures (milliseconds, seconds, MiB); None where the phase did not run."""
        ticks = len(self.latency_s)
        skipped = self._stop[5] - self._start[5] if self._start is not None and self._stop is not None else None
        out: dict[str, Any] = {
            "vehicles": n_vehicles,
            "ticks": ticks,
            "skipped_ticks": skipped,
            "missed_ticks_pct": round(100.0 * skipped / (ticks + skipped), 3)
            if skipped is not None and ticks + skipped
            else None,
        }
        latency, step = np.frombuffer(self.latency_s, dtype=float), np.frombuffer(self.step_wall_s, dtype=float)
        # a step and a latency per formation tick: what the tick takes besides the law
        besides = latency - step if len(latency) == len(step) else latency[:0]
        for key, series in (
            ("tick_latency_ms", latency),
            ("control_step_ms", step),
            ("tick_latency_without_step_ms", besides),
        ):
            values = series * 1e3 if len(series) else None
            out[key] = (
                None
                if values is None
                else {
                    "p50": round(float(np.percentile(values, 50)), 3),
                    "p99": round(float(np.percentile(values, 99)), 3),
                    "max": round(float(values.max()), 3),
                    "mean": round(float(values.mean()), 3),
                }
            )
        if self._start is not None and self._stop is not None:
            (w0, c0, k0, in0, out0, _), (w1, c1, k1, in1, out1, _) = self._start, self._stop
            out.update(
                formation_wall_s=round(w1 - w0, 3),
                formation_cpu_s=round(c1 - c0, 3),
                formation_kernel_cpu_s=round(k1 - k0, 3),
                control_step_cpu_s=round(float(sum(self.step_cpu_s)), 3),
                messages_in=in1 - in0,
                messages_out=out1 - out0,
            )
        out["gc"] = {
            "tracked_objects": self.gc_tracked,
            "full_collections": self.gc_full,
            "pause_max_ms": round(self.gc_pause_max_s * 1e3, 3),
        }
        peak = _status_mb("VmHWM")
        out["rss_peak_mb"] = None if peak is None else round(peak, 1)
        out["rss_end_mb"] = None if self.rss_end_mb is None else round(self.rss_end_mb, 1)
        return out

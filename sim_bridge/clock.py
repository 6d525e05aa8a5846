"""Simulated time: ``--speedup K`` makes sim seconds pass K times faster than wall seconds.

Physics, every timeout of the autopilot rules and every timestamp sent on the wire
use sim time; only the link's latency/jitter and peer expiry are in wall time.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class SimClock:
    """Maps a monotonic wall clock onto sim time (seconds since the simulator started)."""

    def __init__(self, speedup: float = 1.0, wall_s: Callable[[], float] = time.monotonic) -> None:
        if speedup <= 0:
            raise ValueError(f"speedup must be > 0, got {speedup}")
        self.speedup = float(speedup)
        self.wall_s = wall_s
        self.wall_start_s = wall_s()
        self.unix_start_s = time.time()

    def now_s(self) -> float:
        """Current sim time in seconds."""
        return (self.wall_s() - self.wall_start_s) * self.speedup

    def wall_at(self, sim_s: float) -> float:
        """Wall-clock instant (monotonic seconds) at which sim time reaches ``sim_s``."""
        return self.wall_start_s + sim_s / self.speedup

    def unix_usec(self, sim_s: float) -> int:
        """Unix time in microseconds of sim instant ``sim_s`` (the sim's calendar runs K times faster too)."""
        return int((self.unix_start_s + sim_s) * 1e6)

"""Mission time from the vehicles' own timestamps.

The companion keeps its control law, heartbeat and time-outs in the vehicles' time,
so that against a simulator run ``--speedup K`` times faster than the wall clock it
behaves exactly as in real time. Mission time:

- before any vehicle timestamp: the wall clock (from the start);
- then: the freshest sample's vehicle time (time_boot_ms, shifted by a per-vehicle
  offset so vehicles that booted at different times share one clock), extrapolated
  between samples with the measured rate of vehicle time over wall time, but never more
  than MAX_EXTRAPOLATION_S ahead of it: when every vehicle falls silent (or a sped-up
  simulator lags) mission time waits for them, so ages between vehicles stay honest and
  no tick runs on a clock the vehicles have not reached.

The first vehicle sampled is the reference: its offset is fixed at its first sample.
Another vehicle's offset is the smallest (mission time at reception - its time_boot_ms)
seen, the estimate least affected by link delay; a reboot (time going back) resets it.
The rate comes from raw vehicle time over wall time, so it cannot drift with the offsets.
The wall clock is injectable (``wall``) so tests run on simulated time.
"""

from __future__ import annotations

import time
from collections import deque
from typing import Callable

RATE_WINDOW_S = 2.0  # wall seconds of samples for the rate estimate
RATE_MIN, RATE_MAX = 0.05, 200.0
MAX_EXTRAPOLATION_S = 0.25  # mission seconds the clock runs ahead of the freshest sample


class MissionClock:
    """``now()`` is mission time in seconds; ``observe(key, boot_s)`` feeds a sample of the
    vehicle ``key``, (network, sysid) in a live run: system ids repeat across networks."""

    def __init__(self, wall: Callable[[], float] = time.monotonic) -> None:
        self.wall = wall
        self._wall0 = wall()
        self._offset: dict[int, float] = {}
        self._last_boot: dict[int, float] = {}
        self._anchor_t: float | None = None  # mission time of the freshest sample
        self._anchor_wall = 0.0
        self._samples: dict[int, deque[tuple[float, float]]] = {}
        self._reference: int | None = None
        self.rate = 1.0
        self._floor = 0.0

    def now(self) -> float:
        wall = self.wall()
        if self._anchor_t is None:
            t = wall - self._wall0
        else:
            t = self._anchor_t + min(self.rate * (wall - self._anchor_wall), MAX_EXTRAPOLATION_S)
        self._floor = max(self._floor, t)  # never runs backwards
        return self._floor

    def vehicle_time(self, sysid: int, boot_s: float) -> float:
        """Mission time of a vehicle timestamp (its boot time plus its offset)."""
        return boot_s + self._offset.get(sysid, 0.0)

    def observe(self, sysid: int, boot_s: float) -> float:
        """Take one timestamped sample; returns its mission time."""
        wall = self.wall()
        t_rx = self.now()
        last = self._last_boot.get(sysid)
        if last is not None and boot_s < last - 1.0:  # the vehicle rebooted
            self._offset.pop(sysid, None)
            self._samples.pop(sysid, None)
        self._last_boot[sysid] = boot_s
        candidate = t_rx - boot_s
        if sysid not in self._offset or (sysid != self._reference and candidate < self._offset[sysid]):
            self._offset[sysid] = candidate
            if self._reference is None:
                self._reference = sysid
        t = boot_s + self._offset[sysid]
        samples = self._samples.setdefault(sysid, deque())
        samples.append((wall, boot_s))
        while len(samples) > 2 and wall - samples[0][0] > RATE_WINDOW_S:
            samples.popleft()
        if t >= (self._anchor_t if self._anchor_t is not None else -float("inf")):
            self._anchor_t, self._anchor_wall = t, wall
            w0, b0 = samples[0]
            if wall - w0 > 0.2:  # the rate from raw vehicle time, never from mission time
                self.rate = min(max((boot_s - b0) / (wall - w0), RATE_MIN), RATE_MAX)
        return t


class FakeWall:
    """A wall clock for tests: ``advance(dt)`` moves it."""

    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, dt_s: float) -> None:
        self.t += dt_s

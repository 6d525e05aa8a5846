"""Mission time from the vehicles' own timestamps, robust to any one vehicle's clock.

The companion keeps its control law, heartbeat and time-outs in the vehicles' time,
so that against a simulator run ``--speedup K`` times faster than the wall clock it
behaves exactly as in real time. Mission time:

- before any vehicle timestamp: the wall clock (from the start);
- then: the vehicles' time. Each vehicle's latest accepted sample (time_boot_ms plus
  its offset) is extrapolated at the mission rate, never more than MAX_EXTRAPOLATION_S;
  mission time is the lower median of these over the vehicles heard within
  SOURCE_AGE_S (over all of them when none is), and never runs backwards. When every
  vehicle falls silent (or a sped-up simulator lags) mission time waits for them, so
  ages between vehicles stay honest and no tick runs on a clock the vehicles have not
  reached; when they are heard again, the time they were silent has passed (their own
  stamps say so). One vehicle out of two or more cannot move the lower median ahead.
- its rate: the lower median of the vehicles' rates (raw time_boot_ms over wall time
  over RATE_WINDOW_S, within [RATE_MIN, RATE_MAX]); it extrapolates and bounds stamps.

A vehicle's offset is set at its first sample so that it reads the others' time then
(or the wall clock, for the first vehicle), and then follows the others with a time
constant of DRIFT_TAU_S of its own seconds: clocks that run at different rates (PX4 SIH
runs 2.4 % slow against the host) stay together; alone, a vehicle is the mission clock.

A stamp is judged against the vehicle's last accepted one: earlier is ``out_of_order``
(within REORDER_S) or ``time_back``; further ahead than the mission rate (+ RATE_TOL)
allows over the wall time between them (+ DELAY_ALLOWANCE_S for link delay) is
``time_jump``: so one vehicle's clock, alone or not, can never jump mission time. A
rejected stamp costs that sample only. Rejected stamps that agree with each other,
RESYNC_SAMPLES in a row with nothing accepted meanwhile (a reboot: time_boot_ms back to
0; a clock step), start the vehicle on a new offset (``Stamp.resync``).
The wall clock is injectable (``wall``) so tests run on simulated time.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

RATE_WINDOW_S = 2.0  # wall seconds of samples for a vehicle's rate
RATE_MIN_SPAN_S = 0.2  # wall seconds of samples before a vehicle's rate counts
RATE_MIN, RATE_MAX = 0.05, 200.0
RATE_TOL = 0.1  # a vehicle's clock may run this much faster than the mission rate (drift, rate noise)
MAX_EXTRAPOLATION_S = 0.25  # mission seconds the clock runs ahead of a vehicle's latest sample
SOURCE_AGE_S = 0.5  # mission seconds (wall x rate) since a vehicle's last sample for it to steer the clock
DRIFT_TAU_S = 1.0  # vehicle seconds over which an offset follows the other vehicles' time
DELAY_ALLOWANCE_S = 0.5  # wall seconds by which the previous sample may have been delayed more than this one
REORDER_S = 1.0  # a stamp this little before the last one is a reordered datagram
RESYNC_SAMPLES = 5


class Stamp(NamedTuple):
    """A judged timestamp: its mission time, or None and the reason it was rejected;
    ``resync`` when it started the vehicle on a new offset (reboot, clock step)."""

    t_s: float | None
    reject: str | None = None
    resync: bool = False


@dataclass
class _Track:
    """One vehicle's clock: offset, last accepted stamp, rate window, rejected-but-consistent chain."""

    offset_s: float
    boot_s: float
    wall_s: float
    t_s: float
    window: deque[tuple[float, float]] = field(default_factory=deque)  # (wall, boot)
    rate: float | None = None
    chain: list[tuple[float, float]] = field(default_factory=list)  # (wall, boot)


class MissionClock:
    """``now()`` is mission time in seconds; ``observe(sysid, boot_s)`` judges and feeds a sample."""

    def __init__(self, wall: Callable[[], float] = time.monotonic) -> None:
        self.wall = wall
        self._wall0 = wall()
        self._tracks: dict[int, _Track] = {}
        self.rate = 1.0
        self._rate_known = False
        self._floor = 0.0
        self._sources_cache: list[_Track] = []
        self._sources_until = -float("inf")  # wall time until which _sources_cache holds

    def _sources(self, wall: float, exclude: int | None = None) -> list[_Track]:
        """The vehicles heard within SOURCE_AGE_S (all when none is), less ``exclude``. The
        full set is cached until a sample is accepted or a source ages out (now() runs far
        more often than either)."""
        if exclude is None and wall <= self._sources_until:
            return self._sources_cache
        tracks = [tr for sysid, tr in self._tracks.items() if sysid != exclude]
        fresh = [tr for tr in tracks if self.rate * (wall - tr.wall_s) <= SOURCE_AGE_S]
        if exclude is None:
            self._sources_cache = fresh or tracks
            # fresh ones age out, in order; stale ones come back only with a sample (which clears this)
            self._sources_until = min(tr.wall_s for tr in fresh) + SOURCE_AGE_S / self.rate if fresh else float("inf")
        return fresh or tracks

    def _median_time(self, wall: float, exclude: int | None = None, cap_s: float = float("inf")) -> float | None:
        """Lower median of the sources' latest times extrapolated to ``wall`` (by at most cap_s)."""
        ests = sorted(tr.t_s + min(self.rate * (wall - tr.wall_s), cap_s) for tr in self._sources(wall, exclude))
        return ests[(len(ests) - 1) // 2] if ests else None

    def now(self) -> float:
        wall = self.wall()
        t = self._median_time(wall, cap_s=MAX_EXTRAPOLATION_S)
        self._floor = max(self._floor, wall - self._wall0 if t is None else t)  # never runs backwards
        return self._floor

    def vehicle_time(self, sysid: int, boot_s: float) -> float:
        """Mission time of a vehicle timestamp (its boot time plus its offset)."""
        tr = self._tracks.get(sysid)
        return boot_s + (tr.offset_s if tr is not None else 0.0)

    def observe(self, sysid: int, boot_s: float) -> Stamp:
        """Judge one timestamped sample; its mission time if accepted."""
        wall = self.wall()
        tr = self._tracks.get(sysid)
        if tr is None:
            others = self._median_time(wall)
            t0 = max(self.now(), others if others is not None else -float("inf"))
            tr = self._tracks[sysid] = _Track(t0 - boot_s, boot_s, wall, t0)
            tr.window.append((wall, boot_s))
            self._sources_until = -float("inf")
            return Stamp(t0)
        reason = self._judge(tr.boot_s, tr.wall_s, boot_s, wall)
        if reason is None:
            tr.chain.clear()
            others = self._median_time(wall, exclude=sysid)
            if others is not None:  # follow the others' time (drift), over DRIFT_TAU_S of this vehicle's time
                gain = min(1.0, (boot_s - tr.boot_s) / DRIFT_TAU_S)
                tr.offset_s += gain * (others - (boot_s + tr.offset_s))
            self._accept(tr, wall, boot_s)
            return Stamp(tr.t_s)
        if tr.chain and self._judge(tr.chain[-1][1], tr.chain[-1][0], boot_s, wall) is not None:
            tr.chain.clear()
        tr.chain.append((wall, boot_s))
        if len(tr.chain) < RESYNC_SAMPLES:
            return Stamp(None, reason)
        others = self._median_time(wall, exclude=sysid)  # else its own old time, run on by the wall clock
        t_new = others if others is not None else tr.t_s + self.rate * (wall - tr.wall_s)
        tr.offset_s = t_new - boot_s
        tr.window = deque(tr.chain[:-1])
        tr.chain.clear()
        self._accept(tr, wall, boot_s)
        return Stamp(tr.t_s, None, True)

    def _judge(self, boot0_s: float, wall0_s: float, boot_s: float, wall_s: float) -> str | None:
        """Why ``boot_s`` (received at ``wall_s``) cannot follow ``boot0_s`` (at ``wall0_s``), or None."""
        if boot_s < boot0_s:
            return "out_of_order" if boot_s >= boot0_s - REORDER_S else "time_back"
        rate_hi = self.rate * (1.0 + RATE_TOL) if self._rate_known else RATE_MAX
        if boot_s - boot0_s > rate_hi * (wall_s - wall0_s + DELAY_ALLOWANCE_S):
            return "time_jump"
        return None

    def _accept(self, tr: _Track, wall: float, boot_s: float) -> None:
        tr.boot_s, tr.wall_s, tr.t_s = boot_s, wall, boot_s + tr.offset_s
        self._sources_until = -float("inf")
        tr.window.append((wall, boot_s))
        while len(tr.window) > 2 and wall - tr.window[0][0] > RATE_WINDOW_S:
            tr.window.popleft()
        w0, b0 = tr.window[0]
        if wall - w0 > RATE_MIN_SPAN_S:  # the rate from raw vehicle time, never from mission time
            tr.rate = min(max((boot_s - b0) / (wall - w0), RATE_MIN), RATE_MAX)
            rates = sorted(t.rate for t in self._tracks.values() if t.rate is not None)
            self.rate, self._rate_known = rates[(len(rates) - 1) // 2], True
            self._sources_until = -float("inf")


class FakeWall:
    """A wall clock for tests: ``advance(dt)`` moves it."""

    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, dt_s: float) -> None:
        self.t += dt_s

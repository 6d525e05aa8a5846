"""Mission time from the vehicles' own timestamps, robust to any one vehicle's clock.

The companion keeps its control law, heartbeat and time-outs in the vehicles' time,
so that against a simulator run ``--speedup K`` times faster than the wall clock it
behaves exactly as in real time. Mission time:

- runs at the mission rate times the wall clock: at 1 before any vehicle has a rate,
  then at the lower median of the vehicles' rates (raw time_boot_ms over wall time
  over RATE_WINDOW_S, within [RATE_MIN, RATE_MAX]);
- but never more than MAX_EXTRAPOLATION_S ahead of the vehicles: of the lower median of
  their latest accepted samples (in mission time), over the vehicles heard within
  SOURCE_AGE_S (over all of them when none is). When every vehicle falls silent mission
  time waits for them, so ages between vehicles stay honest and no tick runs on a clock
  the vehicles have not reached; when they are heard again, the time they were silent
  has passed (their own stamps say so). Samples that arrive behind it (a sped-up
  simulator that lags) pull the clock back to them;
- never runs backwards, and no single vehicle moves it ahead: it depends on the
  vehicles only through a median rate and a median cap, and a sample is never mapped
  to a mission time later than its reception.

Each vehicle's samples map to mission time by its own offset (the mission rate times
the wall clock at reception, minus its time_boot_ms): the smallest seen, the estimate least affected by link delay,
allowed to rise by MAX_DRIFT of the vehicle seconds elapsed, so a clock that runs slower
than the others (PX4 SIH runs 2.4 % slow against the host) is followed.

A stamp is judged against the vehicle's last accepted one: earlier is ``out_of_order``
(within REORDER_S) or ``time_back``; further ahead than the mission rate (+ RATE_TOL)
allows over the wall time between them (+ DELAY_ALLOWANCE_S for link delay) is
``time_jump``. A rejected stamp costs that sample only. Rejected stamps that agree with
each other, RESYNC_SAMPLES in a row with nothing accepted meanwhile (a reboot: time_boot_ms
back to 0; a clock step), start the vehicle on a new offset (``Stamp.resync``).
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
MAX_DRIFT = 0.05  # mission seconds an offset may rise per vehicle second (clock drift between vehicles)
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
    chain: list[tuple[float, float, float]] = field(default_factory=list)  # (wall, boot, mission time at rx)


class MissionClock:
    """``now()`` is mission time in seconds; ``observe(sysid, boot_s)`` judges and feeds a sample."""

    def __init__(self, wall: Callable[[], float] = time.monotonic) -> None:
        self.wall = wall
        self._tracks: dict[int, _Track] = {}
        self.rate = 1.0
        self._rate_known = False
        self._w_a, self._t_a = wall(), 0.0  # the virtual clock: t_a at wall time w_a, then at ``rate``
        self._floor = 0.0

    def _virtual(self, wall: float) -> float:
        """The mission clock before it waits for the vehicles: ``rate`` times the wall clock."""
        return self._t_a + self.rate * (wall - self._w_a)

    def _cap(self, wall: float) -> float | None:
        """MAX_EXTRAPOLATION_S past the lower median of the latest samples of the vehicles heard
        within SOURCE_AGE_S (of all when none is); None before any sample."""
        tracks = list(self._tracks.values())
        sources = [tr for tr in tracks if self.rate * (wall - tr.wall_s) <= SOURCE_AGE_S] or tracks
        if not sources:
            return None
        latest = sorted(tr.t_s for tr in sources)
        return latest[(len(latest) - 1) // 2] + MAX_EXTRAPOLATION_S

    def now(self) -> float:
        wall = self.wall()
        t = self._virtual(wall)
        cap = self._cap(wall)
        if cap is not None:
            t = min(t, cap)  # wait for the vehicles
        self._floor = max(self._floor, t)  # never runs backwards
        return self._floor

    def vehicle_time(self, sysid: int, boot_s: float) -> float:
        """Mission time of a vehicle timestamp (its boot time plus its offset)."""
        tr = self._tracks.get(sysid)
        return boot_s + (tr.offset_s if tr is not None else 0.0)

    def observe(self, sysid: int, boot_s: float) -> Stamp:
        """Judge one timestamped sample; its mission time if accepted."""
        wall = self.wall()
        t_rx = self._virtual(wall)  # not now(): time the clock spent waiting for silent vehicles passed
        tr = self._tracks.get(sysid)
        if tr is None:
            tr = self._tracks[sysid] = _Track(t_rx - boot_s, boot_s, wall, t_rx)
            tr.window.append((wall, boot_s))
            return Stamp(t_rx)
        reason = self._judge(tr.boot_s, tr.wall_s, boot_s, wall)
        if reason is None:
            tr.chain.clear()
            tr.offset_s = min(tr.offset_s + MAX_DRIFT * (boot_s - tr.boot_s), t_rx - boot_s)
            self._accept(tr, wall, boot_s)
            return Stamp(tr.t_s)
        if tr.chain and self._judge(tr.chain[-1][1], tr.chain[-1][0], boot_s, wall) is not None:
            tr.chain.clear()
        tr.chain.append((wall, boot_s, t_rx))
        if len(tr.chain) < RESYNC_SAMPLES:
            return Stamp(None, reason)
        tr.offset_s = min(t - b for _, b, t in tr.chain)
        tr.window = deque((w, b) for w, b, _ in tr.chain[:-1])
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
        cap = self._cap(wall)
        if cap is not None and self._virtual(wall) > cap:  # the vehicles lag (a slow simulator): so does the clock
            self._w_a, self._t_a = wall, cap
        tr.window.append((wall, boot_s))
        while len(tr.window) > 2 and wall - tr.window[0][0] > RATE_WINDOW_S:
            tr.window.popleft()
        w0, b0 = tr.window[0]
        if wall - w0 > RATE_MIN_SPAN_S:  # the rate from raw vehicle time, never from mission time
            tr.rate = min(max((boot_s - b0) / (wall - w0), RATE_MIN), RATE_MAX)
            rates = sorted(t.rate for t in self._tracks.values() if t.rate is not None)
            self._w_a, self._t_a = wall, self._virtual(wall)  # re-anchored where it is, to change its rate
            self.rate, self._rate_known = rates[(len(rates) - 1) // 2], True


class FakeWall:
    """A wall clock for tests: ``advance(dt)`` moves it."""

    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, dt_s: float) -> None:
        self.t += dt_s

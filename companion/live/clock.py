"""Mission time from the vehicles' own timestamps, robust to any one vehicle's clock.

The companion keeps its control law, heartbeat and time-outs in the vehicles' time,
so that against a simulator run ``--speedup K`` times faster than the wall clock it
behaves exactly as in real time. Mission time:

- before any vehicle timestamp: the wall clock (from the start);
- then: the freshest sample's time over the vehicles heard within SOURCE_AGE_S (all of
  them when none is), extrapolated at the reference vehicle's rate but never more than
  MAX_EXTRAPOLATION_S ahead of it, and never backwards. When every vehicle falls silent
  (or a sped-up simulator lags) mission time waits for them, so ages between vehicles
  stay honest and no tick runs on a clock the vehicles have not reached; when they are
  heard again, the time they were silent has passed (their own stamps say so).

Each vehicle's samples map to mission time by its own offset. The reference vehicle
(the first heard; another one when it falls silent) keeps the offset of its first
sample: its time_boot_ms is mission time, as long as its rate stays within RATE_TOL of
the lower median of the vehicles' rates (else the vehicle with that rate takes over).
Every other offset is the smallest (the reference's time at reception - time_boot_ms)
seen, the estimate least affected by link delay, allowed to rise by MAX_DRIFT of the
vehicle seconds elapsed, so a clock that runs slower than the reference (PX4 SIH runs
2.4 % slow against the host) is followed; a sample is so never mapped after the
reference's time, and no vehicle but the reference moves mission time.
(A median of the vehicles' times, each offset estimated against it, was measured to
lose time: every estimate least affected by delay lowers the median it is taken against.)

The wall time of a sample is when its datagram was received (the kernel's stamp, carried
from the transport: ``observe(key, boot_s, wall_s)``; the time of ``observe`` where a
link has no such stamp), not when the companion read it: a companion seconds behind reads
a backlog in one wake-up, and judged at the read every sample of it would share one wall
time, the rates would collapse and every stamp after it would be a jump. A receive time
is taken as at least the vehicle's last one (a vehicle heard on two links, one link's
backlog read after the other's), so no span between two samples of a vehicle is negative.

A stamp is judged against the vehicle's last accepted one: earlier is ``out_of_order``
(within REORDER_S) or ``time_back``; further ahead than ``max_rate`` (the expected rate plus
RATE_TOL) allows over the wall time between them (+ DELAY_ALLOWANCE_S for link delay) is
``time_jump`` (the measured rates, raw time_boot_ms over receive wall time over RATE_WINDOW_S,
choose the reference and pace the clock, but never judge a stamp: a burst read at one receive
time collapses them, and judged by them every later stamp of a lone vehicle was a jump).
So no stamp, the reference's included, jumps mission time: a rejected stamp costs that
sample only. Rejected stamps that agree with each other, RESYNC_SAMPLES in a row with
nothing accepted meanwhile (a reboot: time_boot_ms back to 0; a clock step), start the
vehicle on a new offset that continues the time it had (``Stamp.resync``).
The bound, from the first sample on: the vehicles' clocks are expected to run ``rate`` times
the wall clock (1 for real autopilots; a SITL's or the bundled simulator's speed-up:
``--clock-rate``), and no vehicle's stamps run faster than ``max_rate`` = (1 + RATE_TOL) x
``rate`` against the wall times they were received: over any two of its accepted samples,
received at w1 < w2, t2 - t1 <= max_rate x (w2 - w1 + DELAY_ALLOWANCE_S) (its ``line``, through
its slowest sample). A stamp past the line is a ``time_jump``: a vehicle's first ones too
(before any rate is measured), a lone vehicle's (no median to out-vote it), one that leads by
the per-sample allowance every time. Mission time, its freshest sources run on by at most
MAX_EXTRAPOLATION_S, so never passes max_rate x the receive walls by more than ``lead_s`` =
max_rate x DELAY_ALLOWANCE_S + MAX_EXTRAPOLATION_S (0.8 s at rate 1), whatever a vehicle, forged
or fast, sends. The receive walls are the kernel's, which a sender cannot advance: a backlog
read at once, a clock that fell behind, a link whose delay drains catch up under the line
(mission time waited meanwhile), and a resync continues a vehicle's time under it. A vehicle
whose clock runs faster than max_rate is named by ``fast_vehicles`` (its raw rate), so a run
refuses it.
The wall clock is injectable (``wall``) so tests run on simulated time; the links' receive
times must be on it (codec.Link's ``wall``; time.monotonic for both in a run).
"""

from __future__ import annotations

import math
import time
from array import array
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

RATE_WINDOW_S = 2.0  # wall seconds of samples for a vehicle's rate
RATE_MIN_SPAN_S = 0.2  # wall seconds of samples before a vehicle's rate counts
RATE_MIN, RATE_MAX = 0.05, 200.0
RATE_TOL = 0.1  # a vehicle's clock may run this much faster than the mission rate (drift, rate noise)
MAX_EXTRAPOLATION_S = 0.25  # mission seconds the clock runs ahead of a vehicle's latest sample
SOURCE_AGE_S = 0.5  # mission seconds (wall x rate) since a vehicle's last sample for it to steer the clock
MAX_DRIFT = 0.2  # mission seconds an offset may rise per vehicle second (drift, vehicles that paused)
DELAY_ALLOWANCE_S = 0.5  # wall seconds by which the previous sample may have been delayed more than this one
REORDER_S = 1.0  # a stamp this little before the last one is a reordered datagram
RESYNC_SAMPLES = 5
FAST_SPAN_S = 1.0  # wall seconds of a vehicle's samples before its clock is judged too fast
FAST_FACTOR = 1.5  # ... faster than this times max_rate since its first sample
NOW_REFRESH_S = 0.005  # wall seconds between full passes over the sources in now() (samples fold in at once)
RATE_REFRESH_S = 0.1  # wall seconds between recomputations of the vehicles' median rate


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
    first: tuple[float, float] = (0.0, 0.0)  # (wall, boot) of its first sample, or its first after a reboot
    last: tuple[float, float] = (0.0, 0.0)  # (wall, boot) of its latest sample, accepted or not
    line: float = math.inf  # min over its accepted samples of (mission time - max_rate x receive wall)
    slot: int = 0  # its place in the clock's arrays (MissionClock._t_s, _wall_s, _is_source)


class MissionClock:
    """``now()`` is mission time in seconds; ``observe(key, boot_s, wall_s)`` judges and feeds a
    sample of the vehicle ``key`` received at ``wall_s``, (network, sysid) in a live run: system
    ids repeat across networks.
    ``rate`` (argument): how many times the wall clock the vehicles' clocks are expected to run;
    ``rate`` (attribute): mission seconds per wall second (the reference vehicle's, at most
    ``max_rate``); ``rate_bound``: the lower median of the vehicles' raw rates, which the
    reference's rate must stay within RATE_TOL of."""

    def __init__(self, wall: Callable[[], float] = time.monotonic, rate: float = 1.0) -> None:
        if not RATE_MIN <= rate <= RATE_MAX:
            raise ValueError(f"clock rate: must be within {RATE_MIN:g}..{RATE_MAX:g}, got {rate:g}")
        self.wall = wall
        self._wall0 = wall()
        self._tracks: dict[int, _Track] = {}
        self._reference: int | None = None
        self.expected_rate = rate
        self.max_rate = rate * (1.0 + RATE_TOL)
        self.lead_s = self.max_rate * DELAY_ALLOWANCE_S + MAX_EXTRAPOLATION_S
        self.rate = rate
        self.rate_bound: float | None = None
        # how fast a stamp may advance: the expected rate + RATE_TOL, never less (the measured rates only
        # lower it for the reference's choice; judged by them, a burst that collapsed a lone vehicle's rate
        # made every later stamp a jump, for good)
        self._rate_hi = self.max_rate
        self._floor = 0.0
        self._sources_cache: dict[int, _Track] = {}
        self._sources_until = -math.inf  # wall time until which _sources_cache holds
        self._now_wall, self._now_t = -math.inf, 0.0  # the last full pass of now()
        self._rated_wall = -math.inf  # the last recomputation of rate_bound
        # t_s and wall_s of every track by slot, and which are sources: now()'s full pass in one numpy
        # expression. The stamps are array.arrays, written once per sample (a float stored at about a
        # quarter of a numpy item assignment's cost), which numpy reads in place (_views)
        self._t_s, self._wall_s = array("d", bytes(8 * 16)), array("d", bytes(8 * 16))
        self._is_source = np.zeros(16, dtype=bool)
        self._views()

    def _views(self) -> None:
        """numpy's views of the stamps (remade when they grow: an array.array cannot resize while viewed)."""
        self._t_view, self._wall_view = np.frombuffer(self._t_s), np.frombuffer(self._wall_s)

    def _refresh_sources(self, wall: float) -> None:
        """The vehicles heard within SOURCE_AGE_S (all when none is), by key, in _sources_cache:
        its users call this once ``wall`` is past _sources_until, when the oldest of them may
        have aged out; an accepted sample joins at once (``_join``), so the cost per sample
        does not grow with the fleet."""
        fresh = {k: tr for k, tr in self._tracks.items() if self.rate * (wall - tr.wall_s) <= SOURCE_AGE_S}
        self._sources_cache = fresh or dict(self._tracks)
        self._is_source[:] = False
        self._is_source[[tr.slot for tr in self._sources_cache.values()]] = True
        # fresh ones age out, in order; stale ones come back only with a sample (_join)
        self._sources_until = min(tr.wall_s for tr in fresh.values()) + SOURCE_AGE_S / self.rate if fresh else math.inf
        self._now_wall = -math.inf

    def _join(self, key: int, tr: _Track, wall: float, now_wall: float) -> None:
        """A sample of ``key`` received at ``wall`` was accepted: it is a source, and now() sees it.
        Every source stale: a fresh sample alone steers (a stale one, out of a backlog, joins them)."""
        if self._sources_until == math.inf and self.rate * (now_wall - wall) <= SOURCE_AGE_S:
            self._sources_until = -math.inf
        elif key not in self._sources_cache:
            self._sources_cache[key] = tr
            self._is_source[tr.slot] = True
        if self._now_wall > -math.inf:  # its time at now()'s last pass, as that pass runs a source on
            self._now_t = max(self._now_t, tr.t_s + min(self.rate * (self._now_wall - wall), MAX_EXTRAPOLATION_S))

    def now(self) -> float:
        wall = self.wall()
        if wall > self._sources_until:
            self._refresh_sources(wall)
        if not self._sources_cache:
            t = wall - self._wall0
        elif wall - self._now_wall <= NOW_REFRESH_S and wall >= self._now_wall:
            t = self._now_t + min(self.rate * (wall - self._now_wall), MAX_EXTRAPOLATION_S)
        else:
            n = len(self._tracks)
            t_s, wall_s, on = self._t_view[:n], self._wall_view[:n], self._is_source[:n]
            # each source's latest time run on at the rate, at most MAX_EXTRAPOLATION_S: the latest of them
            t = float(np.max(t_s[on] + np.minimum(self.rate * (wall - wall_s[on]), MAX_EXTRAPOLATION_S)))
            self._now_wall, self._now_t = wall, t
        self._floor = max(self._floor, t)  # never runs backwards
        return self._floor

    def _cap(self, tr: _Track, wall: float) -> float:
        """The latest mission time a sample of ``tr`` received at ``wall`` may have: its line
        (max_rate x wall through its slowest accepted sample) plus the delay allowance."""
        return tr.line + self.max_rate * (wall + DELAY_ALLOWANCE_S)

    def clock_spans(self) -> dict[int, float]:
        """Wall seconds over which each vehicle's clock has been heard (since its first sample or reboot)."""
        return {k: tr.last[0] - tr.first[0] for k, tr in self._tracks.items()}

    def fast_vehicles(self, min_span_s: float = FAST_SPAN_S) -> dict[int, float]:
        """The vehicles whose clocks ran more than FAST_FACTOR x max_rate since their first sample
        (raw time_boot_ms over receive wall time, every sample counted, accepted or not; over at
        least ``min_span_s``): their rates. A sped-up SITL flown without its --clock-rate, or a
        forger. (A clock that lagged and caught up never passes its own rate over such a span;
        the factor covers a first sample sent late by a busy simulator.)"""
        fast = {}
        for key, tr in self._tracks.items():
            (w0, b0), (w1, b1) = tr.first, tr.last
            if w1 - w0 >= min_span_s and (b1 - b0) / (w1 - w0) > FAST_FACTOR * self.max_rate:
                fast[key] = (b1 - b0) / (w1 - w0)
        return fast

    def vehicle_time(self, sysid: int, boot_s: float) -> float:
        """Mission time of a vehicle timestamp (its boot time plus its offset)."""
        tr = self._tracks.get(sysid)
        return boot_s + (tr.offset_s if tr is not None else 0.0)

    def observe(self, sysid: int, boot_s: float, wall_s: float | None = None) -> Stamp:
        """Judge one timestamped sample received at ``wall_s`` (None: now); its mission time if accepted."""
        now_wall = self.wall()
        tr = self._tracks.get(sysid)
        # never after now; never before the vehicle's last sample (on two links, one link's backlog read
        # after the other's): no span between two samples of it is negative
        wall = now_wall if wall_s is None or wall_s > now_wall else wall_s
        if tr is not None:
            wall = max(wall, tr.chain[-1][0] if tr.chain else tr.wall_s)
            tr.last = (wall, boot_s)
            if boot_s < tr.first[1]:  # a reboot: its time_boot_ms starts again
                tr.first = tr.last
        ref = self._reference
        if ref is not None:
            if now_wall > self._sources_until:
                self._refresh_sources(now_wall)
            if ref not in self._sources_cache:
                ref = self._reference = None  # silent: the next vehicle heard takes over
        # the time of reception: the reference's now; another vehicle's, the reference's time at ``wall``
        # (its latest sample run on, or back, at its rate), else mission time then (now, less the wall
        # time since at the rate). Written out here: this runs for every sample
        if sysid == ref:
            t_rx = self.now()
        elif ref is not None:
            ref_tr = self._tracks[ref]
            t_rx = ref_tr.t_s + self.rate * (wall - ref_tr.wall_s)
        else:
            t_rx = self.now() - self.rate * (now_wall - wall)
        if tr is None:
            tr = self._tracks[sysid] = _Track(t_rx - boot_s, boot_s, wall, t_rx, slot=len(self._tracks))
            tr.line = t_rx - self.max_rate * wall
            if tr.slot == self._is_source.size:  # room for twice as many
                del self._t_view, self._wall_view  # their buffers released, so the arrays may grow
                self._t_s.extend(array("d", bytes(8 * tr.slot)))
                self._wall_s.extend(array("d", bytes(8 * tr.slot)))
                self._is_source = np.concatenate([self._is_source, np.zeros_like(self._is_source)])
                self._views()
            self._t_s[tr.slot], self._wall_s[tr.slot] = t_rx, wall
            tr.window.append((wall, boot_s))
            tr.first = tr.last = (wall, boot_s)
            self._reference = sysid if self._reference is None else self._reference
            self._join(sysid, tr, wall, now_wall)
            return Stamp(t_rx)
        reason = self._judge(tr.boot_s, tr.wall_s, boot_s, wall)
        offset = tr.offset_s
        if self._reference is not None and sysid != self._reference:
            offset = min(offset + MAX_DRIFT * (boot_s - tr.boot_s), t_rx - boot_s)
        if reason is None and boot_s + offset > self._cap(tr, wall):
            reason = "time_jump"  # ahead of the vehicle's line, however small the step
        if reason is None:
            tr.chain.clear()
            self._reference = sysid if self._reference is None else self._reference
            tr.offset_s = offset
            self._accept(sysid, tr, wall, now_wall, boot_s)
            return Stamp(tr.t_s)
        if tr.chain and self._judge(tr.chain[-1][1], tr.chain[-1][0], boot_s, wall) is not None:
            tr.chain.clear()
        tr.chain.append((wall, boot_s))
        if len(tr.chain) < RESYNC_SAMPLES:
            return Stamp(None, reason)
        t_new = t_rx if sysid != self._reference else tr.t_s + self.rate * (wall - tr.wall_s)  # its time went on
        tr.offset_s = min(t_new, self._cap(tr, wall)) - boot_s
        tr.window = deque(tr.chain[:-1])
        tr.chain.clear()
        self._accept(sysid, tr, wall, now_wall, boot_s)
        return Stamp(tr.t_s, None, True)

    def _judge(self, boot0_s: float, wall0_s: float, boot_s: float, wall_s: float) -> str | None:
        """Why ``boot_s`` (received at ``wall_s``) cannot follow ``boot0_s`` (at ``wall0_s``), or None."""
        if boot_s < boot0_s:
            return "out_of_order" if boot_s >= boot0_s - REORDER_S else "time_back"
        if boot_s - boot0_s > self._rate_hi * (wall_s - wall0_s + DELAY_ALLOWANCE_S):
            return "time_jump"
        return None

    def _accept(self, sysid: int, tr: _Track, wall: float, now_wall: float, boot_s: float) -> None:
        tr.boot_s, tr.wall_s, tr.t_s = boot_s, wall, boot_s + tr.offset_s
        tr.line = min(tr.line, tr.t_s - self.max_rate * wall)
        self._t_s[tr.slot], self._wall_s[tr.slot] = tr.t_s, wall
        self._join(sysid, tr, wall, now_wall)
        tr.window.append((wall, boot_s))
        while len(tr.window) > 2 and wall - tr.window[0][0] > RATE_WINDOW_S:
            tr.window.popleft()
        w0, b0 = tr.window[0]
        if wall - w0 > RATE_MIN_SPAN_S:  # the rate from raw vehicle time, never from mission time
            first = tr.rate is None
            tr.rate = min(max((boot_s - b0) / (wall - w0), RATE_MIN), RATE_MAX)
            if sysid == self._reference:
                self.rate = min(tr.rate, self.max_rate)
            if not first and wall - self._rated_wall < RATE_REFRESH_S:
                return  # the median moves slowly: a full pass per RATE_REFRESH_S, not per sample
            self._rated_wall = wall
            rated = sorted((t.rate, s) for s, t in self._tracks.items() if t.rate is not None)
            self.rate_bound, median = rated[(len(rated) - 1) // 2]
            ref = self._tracks[self._reference] if self._reference is not None else None
            if (
                ref is None
                or ref.rate is None
                or not (self.rate_bound / (1.0 + RATE_TOL) <= ref.rate <= self.rate_bound * (1.0 + RATE_TOL))
            ):
                self._reference, ref = median, self._tracks[median]  # a clock off the others' hands over
            self.rate = min(ref.rate, self.max_rate) if ref.rate is not None else self.rate

"""Each vehicle's link delay, measured by MAVLink TIMESYNC.

Every PERIOD_S of mission time (at least every PERIOD_S of wall time) the companion sends a
TIMESYNC request (tc1 = 0, ts1 = its own wall clock in ns) on every link; ArduPilot, PX4
and the bundled simulator answer each with tc1 = their time and ts1 echoed. A reply whose
ts1 is one the companion sent, newer than any the vehicle answered before (a forged or a
replayed reply is not), gives that vehicle's round trip, at the reply's receive time. A
vehicle's delay is that round trip, in mission seconds (wall x the clock rate: what the
vehicle's own time lost), or, once none of the requests sent over the last ``bound_s`` has
been answered, the age of the oldest unanswered one: a link that backs up (a ground-station
relay's backlog, a radio that queues) is seen growing before any late reply arrives (a
vehicle that never answered is not judged: an autopilot without TIMESYNC). A vehicle whose
delay exceeds ``bound_s`` is ``late``: the control loop treats it as stale (flight.py: the
others avoid it at its last known place, its setpoints ramp it to a stop as a silent one's
do, and it is released and sent BRAKE after the release time), since it would act on every
setpoint that late. The delays go to the status line and the summary.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections import deque
from dataclasses import dataclass, field

PERIOD_S = 0.25  # mission seconds between requests: with the default bound, 8 a window (a lost one costs nothing)
DEFAULT_BOUND_S = 2.0  # mission seconds; a setpoint acted on this late is 16 m off at 8 m/s
SAMPLES = 1000  # round trips kept per vehicle for the summary's median (the latest)
KEEP_S = 60.0  # wall seconds of requests remembered (a reply to an older one is too late to count anyway)


@dataclass
class VehicleDelay:
    """One vehicle's round trips: the latest, the worst, how many, the last request it answered."""

    last_s: float | None = None
    max_s: float = 0.0
    replies: int = 0
    answered_ns: int = -1  # ts1 of the newest request it answered
    samples: deque[float] = field(default_factory=lambda: deque(maxlen=SAMPLES))  # the latest, for the median


class LinkDelays:
    """The requests sent (their ts1 and wall time) and each vehicle's round trips (by key)."""

    def __init__(self, bound_s: float = DEFAULT_BOUND_S) -> None:
        if not bound_s > 0:
            raise ValueError(f"link delay bound: must be > 0, got {bound_s:g}")
        self.bound_s = bound_s
        self._ts1: list[int] = []  # the requests sent: ts1 (ns, growing) and wall time, oldest first
        self._wall: list[float] = []
        self._sent_ns: set[int] = set()
        self.vehicles: dict[object, VehicleDelay] = {}
        self._last_t, self._last_wall = -math.inf, -math.inf

    def due(self, t_s: float, wall_s: float) -> int | None:
        """The ts1 (ns) of a request to send now, or None: PERIOD_S of mission or of wall time since the last."""
        if t_s - self._last_t < PERIOD_S and wall_s - self._last_wall < PERIOD_S:
            return None
        self._last_t, self._last_wall = t_s, wall_s
        ts1 = max(int(wall_s * 1e9), self._ts1[-1] + 1 if self._ts1 else 0)  # unique, growing
        self._ts1.append(ts1)
        self._wall.append(wall_s)
        self._sent_ns.add(ts1)
        if wall_s - self._wall[0] > 2 * KEEP_S:  # forget the old ones, a batch at a time
            cut = bisect_right(self._wall, wall_s - KEEP_S)
            self._sent_ns.difference_update(self._ts1[:cut])
            del self._ts1[:cut], self._wall[:cut]
        return ts1

    def reply(self, key: object, ts1_ns: int, rx_wall_s: float, rate: float) -> float | None:
        """A vehicle's TIMESYNC reply echoing ``ts1_ns``, received at ``rx_wall_s``: its round trip
        in mission seconds (``rate``: the clock's), or None if ``ts1_ns`` is none of ours."""
        d = self.vehicles.get(key)
        if ts1_ns not in self._sent_ns or (d is not None and ts1_ns <= d.answered_ns):
            return None  # not ours, or not newer than one it answered (a replayed reply)
        rtt = max(rx_wall_s - ts1_ns * 1e-9, 0.0) * max(rate, 1.0)
        d = self.vehicles.setdefault(key, VehicleDelay())
        d.last_s, d.max_s, d.replies = rtt, max(d.max_s, rtt), d.replies + 1
        d.answered_ns = max(d.answered_ns, ts1_ns)
        d.samples.append(rtt)
        return rtt

    def delay_s(self, key: object, wall_s: float, rate: float) -> float:
        """The vehicle's delay now (module docstring), mission seconds; 0 before any request."""
        d = self.vehicles.get(key)
        if d is None or d.last_s is None:
            return 0.0  # never answered (an autopilot without TIMESYNC): not judged
        last = d.last_s
        first = bisect_right(self._ts1, d.answered_ns)  # its oldest unanswered request
        if first < len(self._ts1):
            age_s = (wall_s - self._wall[first]) * max(rate, 1.0)
            if age_s > self.bound_s:  # every request of the last bound unanswered: it is at least that late
                return max(last, age_s)
        return last

    def last_rtt_s(self, key: object) -> float:
        """The vehicle's last measured round trip, mission seconds (0 before any)."""
        d = self.vehicles.get(key)
        return d.last_s if d is not None and d.last_s is not None else 0.0

    def late(self, keys: list, wall_s: float, rate: float) -> list[bool]:
        """Whether each vehicle's delay exceeds the bound."""
        return [self.delay_s(k, wall_s, rate) > self.bound_s for k in keys]

    def report(self, names: dict[object, str]) -> dict[str, dict[str, float | int | None]]:
        """Per vehicle name: round trips in mission seconds (last, median of the latest SAMPLES, max) and
        the count."""
        out: dict[str, dict[str, float | int | None]] = {}
        for key, name in names.items():
            d = self.vehicles.get(key)
            if d is None:
                out[name] = {"replies": 0, "last_s": None, "median_s": None, "max_s": None}
                continue
            s = sorted(d.samples)
            out[name] = {
                "replies": d.replies,
                "last_s": round(d.last_s, 4) if d.last_s is not None else None,
                "median_s": round(s[len(s) // 2], 4) if s else None,
                "max_s": round(d.max_s, 4),
            }
        return out

"""Periodic message streams, per link as on the real autopilots: one slot per (peer, vehicle).

Every peer that talks to a vehicle gets a slot with the personality's default rates:
ArduPilot sends only HEARTBEAT (and, here, a HOME_POSITION every 5 s once home is set)
until that link asks with SET_MESSAGE_INTERVAL or REQUEST_DATA_STREAM; PX4 streams its
normal set. Intervals and due times are arrays over all slots, so finding what is due
is a few vectorised operations per tick whatever the number of links. Times are the
vehicle's seconds; an optional ``send_time`` maps each nominal due instant onto the
autopilot's own send grid (navigation.send_time_s), and that instant stamps the message.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from mavlink_wire.mavlink_enums import DataStream, MsgId

STREAMABLE = (
    MsgId.HEARTBEAT,
    MsgId.SYS_STATUS,
    MsgId.SYSTEM_TIME,
    MsgId.GPS_RAW_INT,
    MsgId.ATTITUDE,
    MsgId.LOCAL_POSITION_NED,
    MsgId.GLOBAL_POSITION_INT,
    MsgId.VFR_HUD,
    MsgId.EKF_STATUS_REPORT,
    MsgId.HOME_POSITION,
    MsgId.EXTENDED_SYS_STATE,
)

DEFAULT_HZ = {
    "ardupilot": {MsgId.HEARTBEAT: 1.0, MsgId.HOME_POSITION: 0.2},
    "px4": {
        MsgId.HEARTBEAT: 1.0,
        MsgId.SYS_STATUS: 1.0,
        MsgId.SYSTEM_TIME: 1.0,
        MsgId.GPS_RAW_INT: 1.0,
        MsgId.ATTITUDE: 10.0,
        MsgId.LOCAL_POSITION_NED: 10.0,
        MsgId.GLOBAL_POSITION_INT: 10.0,
        MsgId.VFR_HUD: 4.0,
        MsgId.HOME_POSITION: 0.5,
        MsgId.EXTENDED_SYS_STATE: 1.0,
    },
}

# ArduPilot's REQUEST_DATA_STREAM groups restricted to what is simulated
DATA_STREAMS = {
    DataStream.EXTENDED_STATUS: (MsgId.SYS_STATUS, MsgId.GPS_RAW_INT, MsgId.EXTENDED_SYS_STATE),
    DataStream.POSITION: (MsgId.GLOBAL_POSITION_INT, MsgId.LOCAL_POSITION_NED),
    DataStream.EXTRA1: (MsgId.ATTITUDE,),
    DataStream.EXTRA2: (MsgId.VFR_HUD,),
    DataStream.EXTRA3: (MsgId.SYSTEM_TIME, MsgId.EKF_STATUS_REPORT),
}
DATA_STREAMS[DataStream.ALL] = tuple(sorted({mid for ids in DATA_STREAMS.values() for mid in ids}))


class StreamTable:
    """Intervals (sim seconds, inf = off) and next due times of every link slot."""

    def __init__(self, personality: str, send_time: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        self.defaults = {mid: _interval(DEFAULT_HZ[personality].get(mid, 0.0)) for mid in STREAMABLE}
        self.vehicle = np.zeros(0, dtype=int)  # the vehicle (world row) of each slot
        self.interval_s = {mid: np.zeros(0) for mid in STREAMABLE}
        self.next_s = {mid: np.zeros(0) for mid in STREAMABLE}
        self.send_time = send_time
        # per message id a lower bound of its slots' next send instants (-inf: not known), so that a stream no
        # slot has due (one that is off everywhere) costs nothing per tick; lowered wherever next_s can fall
        self._earliest_s = dict.fromkeys(STREAMABLE, -math.inf)

    def __len__(self) -> int:
        return len(self.vehicle)

    def add_slots(self, vehicles: list[int], t_s: float) -> int:
        """New slots (default rates) for the given vehicles; returns the first slot's index."""
        first, k = len(self), len(vehicles)
        phase = ((first + np.arange(k)) * 0.6180339887) % 1.0  # spreads the links over each period
        self.vehicle = np.concatenate([self.vehicle, np.asarray(vehicles, dtype=int)])
        for mid, default in self.defaults.items():
            iv = np.full(k, default)
            nxt = t_s + phase * default if math.isfinite(default) else np.full(k, math.inf)
            self.interval_s[mid] = np.concatenate([self.interval_s[mid], iv])
            self.next_s[mid] = np.concatenate([self.next_s[mid], nxt])
            self._earliest_s[mid] = -math.inf
        return first

    def free(self, slot: int) -> None:
        """Stop every stream of a slot (its peer went away)."""
        for mid in self.interval_s:
            self.interval_s[mid][slot] = math.inf
            self.next_s[mid][slot] = math.inf

    def set_interval(self, slot: int, msg_id: int, interval_s: float | None, t_s: float) -> bool:
        """Set a slot's interval for msg_id (None: the default rate; inf: off). False if not streamable."""
        if msg_id not in self.interval_s:
            return False
        iv = self.defaults[msg_id] if interval_s is None else interval_s
        self.interval_s[msg_id][slot] = iv
        self.next_s[msg_id][slot] = t_s if math.isfinite(iv) else math.inf
        self._earliest_s[msg_id] = -math.inf
        return True

    def set_rate_hz(self, slot: int, msg_id: int, hz: float, t_s: float) -> None:
        self.set_interval(slot, msg_id, _interval(hz), t_s)

    def interval_us(self, slot: int, msg_id: int) -> int:
        """MESSAGE_INTERVAL's interval_us: -1 off, 0 not available."""
        if msg_id not in self.interval_s:
            return 0
        iv = self.interval_s[msg_id][slot]
        return -1 if not math.isfinite(iv) else int(min(round(iv * 1e6), 2**31 - 1))

    def due(self, t_s: float) -> dict[int, np.ndarray]:
        """Slots due for each message id at time ``t_s``; advances their next due time."""
        return {mid: slots for mid, (slots, _) in self.due_stamped(t_s).items()}

    def due_stamped(self, t_s: float) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Like :meth:`due`, with each slot's send instant (``t_s`` itself without a send grid)."""
        out = {}
        for mid, nxt in self.next_s.items():
            if self._earliest_s[mid] > t_s:
                continue
            send = nxt if self.send_time is None else self.send_time(nxt)
            slots = np.flatnonzero(send <= t_s)
            if not slots.size:
                self._earliest_s[mid] = float(send.min()) if send.size else math.inf
            else:
                stamps = np.full(slots.size, t_s) if self.send_time is None else send[slots]
                iv = self.interval_s[mid][slots]
                nxt[slots] = np.maximum(nxt[slots] + iv, t_s + 0.5 * iv)
                out[mid] = (slots, stamps)
        return out


def _interval(hz: float) -> float:
    return 1.0 / hz if hz > 0 else math.inf

"""Periodic message streams: one interval per (vehicle, message id), vectorised over vehicles.

Defaults follow the autopilot: ArduPilot sends only HEARTBEAT (and, here, a HOME_POSITION
every 5 s once home is set) until streams are requested with SET_MESSAGE_INTERVAL or
REQUEST_DATA_STREAM; PX4 streams its normal set by default. Rates are kept per
vehicle (shared by all its links), a simplification of ArduPilot's per-link rates.
"""

from __future__ import annotations

import math

import numpy as np

HEARTBEAT, SYS_STATUS, SYSTEM_TIME, GPS_RAW_INT, ATTITUDE = 0, 1, 2, 24, 30
LOCAL_POSITION_NED, GLOBAL_POSITION_INT, VFR_HUD, TIMESYNC = 32, 33, 74, 111
AUTOPILOT_VERSION, EKF_STATUS_REPORT, HOME_POSITION, EXTENDED_SYS_STATE = 148, 193, 242, 245

STREAMABLE = (HEARTBEAT, SYS_STATUS, SYSTEM_TIME, GPS_RAW_INT, ATTITUDE, LOCAL_POSITION_NED,
              GLOBAL_POSITION_INT, VFR_HUD, EKF_STATUS_REPORT, HOME_POSITION, EXTENDED_SYS_STATE)

DEFAULT_HZ = {
    "ardupilot": {HEARTBEAT: 1.0, HOME_POSITION: 0.2},
    "px4": {HEARTBEAT: 1.0, SYS_STATUS: 1.0, SYSTEM_TIME: 1.0, GPS_RAW_INT: 1.0, ATTITUDE: 10.0,
            LOCAL_POSITION_NED: 10.0, GLOBAL_POSITION_INT: 10.0, VFR_HUD: 4.0, HOME_POSITION: 0.5,
            EXTENDED_SYS_STATE: 1.0},
}

# ArduPilot's REQUEST_DATA_STREAM groups (MAV_DATA_STREAM ids) restricted to what is simulated
DATA_STREAMS = {
    2: (SYS_STATUS, GPS_RAW_INT, EXTENDED_SYS_STATE),  # EXTENDED_STATUS
    6: (GLOBAL_POSITION_INT, LOCAL_POSITION_NED),       # POSITION
    10: (ATTITUDE,),                                    # EXTRA1
    11: (VFR_HUD,),                                     # EXTRA2
    12: (SYSTEM_TIME, EKF_STATUS_REPORT),               # EXTRA3
}
DATA_STREAMS[0] = tuple(sorted({mid for ids in DATA_STREAMS.values() for mid in ids}))  # ALL


class StreamTable:
    """Intervals (sim seconds, inf = off) and next due times for N vehicles."""

    def __init__(self, n: int, personality: str, t_s: float = 0.0) -> None:
        self.n = n
        self.defaults = {mid: DEFAULT_HZ[personality].get(mid, 0.0) for mid in STREAMABLE}
        self.phase = (np.arange(n) * 0.6180339887) % 1.0  # spreads vehicles over each period
        self.interval_s = {mid: np.full(n, _interval(hz)) for mid, hz in self.defaults.items()}
        self.next_s = {mid: np.where(np.isfinite(iv), t_s + self.phase * np.where(np.isfinite(iv), iv, 0.0), np.inf)
                       for mid, iv in self.interval_s.items()}

    def set_interval(self, i: int, msg_id: int, interval_s: float | None, t_s: float) -> bool:
        """Set vehicle i's interval for msg_id (None: the default rate; inf: off). False if not streamable."""
        if msg_id not in self.interval_s:
            return False
        iv = _interval(self.defaults[msg_id]) if interval_s is None else interval_s
        self.interval_s[msg_id][i] = iv
        self.next_s[msg_id][i] = t_s + iv * self.phase[i] if math.isfinite(iv) else math.inf
        return True

    def set_rate_hz(self, i: int, msg_id: int, hz: float, t_s: float) -> None:
        self.set_interval(i, msg_id, _interval(hz), t_s)

    def interval_us(self, i: int, msg_id: int) -> int:
        """MESSAGE_INTERVAL's interval_us: -1 off, 0 not available."""
        if msg_id not in self.interval_s:
            return 0
        iv = self.interval_s[msg_id][i]
        return -1 if not math.isfinite(iv) else int(round(iv * 1e6))

    def due(self, t_s: float) -> dict[int, np.ndarray]:
        """Vehicle indices due for each message id at sim time ``t_s``; advances their next due time."""
        out = {}
        for mid, nxt in self.next_s.items():
            idx = np.flatnonzero(nxt <= t_s)
            if idx.size:
                iv = self.interval_s[mid][idx]
                nxt[idx] = np.maximum(nxt[idx] + iv, t_s + 0.5 * iv)
                out[mid] = idx
        return out


def _interval(hz: float) -> float:
    return 1.0 / hz if hz > 0 else math.inf

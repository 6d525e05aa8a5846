"""Per-vehicle telemetry, updated by ``handle_message_<type>`` methods.

Wire units are converted here and only here: GLOBAL_POSITION_INT (degE7, mm, cm/s NED)
becomes ``pos_enu_m`` / ``vel_enu_m_s`` in the mission frame (formation.frames, pymap3d),
so vehicles whose EKF origins differ share one frame. Times: ``t_rx_s`` are the
mission-clock times of reception, ``boot_s`` the vehicle's own time_boot_ms / 1000.

A position sample is believed only if it is plausible (plausibility.py; its timestamp
judged by the mission clock): a rejected one changes nothing (position, velocity, sample
time, the count of positions), so a vehicle whose telemetry stays implausible goes stale
like a silent one. Rejections are counted per reason (``rejected``) and logged: the first
of each reason with its detail, then one line of counts per REJECT_LOG_S (or REJECT_LOG_N
rejections) while they go on.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass
from itertools import chain

import numpy as np

from companion.live import plausibility
from companion.live.clock import Stamp
from formation.frames import displacement_enu_m, geodetic_to_enu
from formation.mission import Origin
from formation.vehicle_model import VehicleLimits
from mavlink_wire.mavlink_enums import (
    AUTOPILOT_COMPID,
    EKF_CONST_POS_MODE,
    EKF_POS_HORIZ_ABS,
    GCS_SYSID,
    SENSOR_PREARM_CHECK,
    LandedState,
    MavModeFlag,
    MavResult,
)

REJECT_LOG_S = 10.0  # mission seconds between two lines of rejection counts of one vehicle...
REJECT_LOG_N = 200  # ...or this many rejections (mission time waits while no sample is believed)
# the GLOBAL_POSITION_INT fields read, in its wire order (its first eight: the fast path gives them as they are)
GPS_FIX_3D = 3  # GPS_FIX_TYPE_3D_FIX: ready to fly, and what GPS_RAW_INT h_acc is taken from
MAX_H_ACC_M = 10.0  # a reported horizontal accuracy is taken as at most this (VehicleState._accuracy)
POSITION_FIELDS = ("time_boot_ms", "lat", "lon", "alt", "relative_alt", "vx", "vy", "vz")


@dataclass(frozen=True)
class Ack:
    """A COMMAND_ACK: result (MAV_RESULT), when (mission time) and its progress field."""

    result: int
    t_s: float
    progress: int = 0


class VehicleState:
    """What the companion knows about one vehicle.

    index: position in the mission's vehicle order; sysid: expected system id;
    network: the MAVLink network it is on (set by the runtime; ``key`` = (network, sysid)
    is its identity); on_position(key, boot_s, rx_wall_s) -> Stamp judges the timestamp of
    every plausible position sample, received at rx_wall_s (the mission clock's observe;
    None: now); limits: the mission's, for the plausibility bounds; gcs_sysid: the
    companion's own system id (acks addressed to another ground station are not ours).
    State and acks count only from the autopilot (component 1), never from a camera or
    companion computer sharing the system id."""

    def __init__(
        self,
        name: str,
        sysid: int,
        index: int,
        origin: Origin,
        now: Callable[[], float],
        on_position: Callable[[tuple[str | None, int], float, float | None], Stamp] | None = None,
        log: Callable[[str], None] = lambda s: None,
        gcs_sysid: int = GCS_SYSID,
        limits: VehicleLimits = VehicleLimits(),
        network: str | None = None,
    ) -> None:
        self.name, self.sysid, self.index, self.origin = name, sysid, index, origin
        self.network = network
        self.gcs_sysid = gcs_sysid
        self.bounds = plausibility.Bounds.from_limits(limits)
        self._now, self._on_position, self._log = now, on_position, log
        self.on_timesync: Callable[[tuple, int, float | None], None] | None = None  # TIMESYNC replies (Runtime)
        self.landing = False  # sent LAND (the mission's end, the fence's action): a safe stop lands it too
        self.returning = False  # sent RTL (the fence's action): a safe stop sends it RTL again, never BRAKE
        self.link: str | None = None
        # heartbeat
        self.autopilot: int | None = None
        self.mav_type: int | None = None
        self.base_mode = 0
        self.custom_mode = 0
        self.system_status = 0
        self.heartbeats = 0
        # position
        self.lla: tuple[float, float, float] | None = None  # lat_deg, lon_deg, alt_m AMSL
        self._pos_enu_m: np.ndarray | None = None
        self.vel_enu_m_s: tuple[float, float, float] | None = None
        self.home_alt_amsl_m: float | None = None
        self.t_sample_s: float | None = None  # mission time of the position sample (its own stamp)
        self._relative_alt_m = 0.0
        self.positions = 0
        self.rejected: Counter[str] = Counter()  # position samples not believed, by reason
        self._rejected_logged: Counter[str] = Counter()  # the counts at the last log line
        self._t_reject_log_s: float | None = None
        # health
        self.gps_fix = 0
        self.gps_h_acc_m: float | None = None  # GPS_RAW_INT h_acc (None: never reported)
        self.estimator_h_acc_m: float | None = None  # PX4's ESTIMATOR_STATUS pos_horiz_accuracy
        self.prearm_ok: bool | None = None
        self.ekf_ok: bool | None = None
        self.landed_state = int(LandedState.UNDEFINED)
        self.t_any_s: float | None = None
        self.statustext: deque[str] = deque(maxlen=20)
        self.texts_seen = 0
        self.acks: dict[int, Ack] = {}

    # ------------------------------------------------------------ derived state

    @property
    def network(self) -> str | None:
        return self._network

    @network.setter
    def network(self, value: str | None) -> None:
        self._network = value
        self.key = (value, self.sysid)  # the vehicle's identity: system ids repeat across networks

    @property
    def pos_enu_m(self) -> np.ndarray | None:
        """Position in the mission frame (east, north, up metres about the mission origin)."""
        if self._pos_enu_m is None and self.lla is not None:
            self._pos_enu_m = geodetic_to_enu(np.array([self.lla]), self.origin)[0]
        return self._pos_enu_m

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & MavModeFlag.SAFETY_ARMED)

    @property
    def in_air(self) -> bool:
        if self.landed_state in (LandedState.IN_AIR, LandedState.TAKEOFF, LandedState.LANDING):
            return True
        if self.landed_state == LandedState.ON_GROUND:
            return False
        return self.armed and self.lla is not None and self.relative_alt_m > 0.5

    @property
    def relative_alt_m(self) -> float:
        """Height above home (from GLOBAL_POSITION_INT relative_alt); 0 before any sample."""
        return self._relative_alt_m

    def link_age_s(self, now_s: float | None = None) -> float:
        """Mission-clock seconds since the last message of any kind (inf before the first)."""
        if self.t_any_s is None:
            return float("inf")
        return (self._now() if now_s is None else now_s) - self.t_any_s

    def sample_age_s(self, now_s: float | None = None) -> float:
        """Mission seconds since the latest position sample was taken (by its stamp)."""
        if self.t_sample_s is None:
            return float("inf")
        return (self._now() if now_s is None else now_s) - self.t_sample_s

    def ready_to_arm(self) -> bool:
        """GPS 3-D fix, a position, and (where reported) pre-arm checks and EKF good."""
        fixed = self.gps_fix >= GPS_FIX_3D and self.lla is not None
        return fixed and self.prearm_ok is not False and self.ekf_ok is not False

    def not_ready_reason(self) -> str:
        if self.pos_enu_m is None:
            return "no position yet"
        if self.gps_fix < GPS_FIX_3D:
            return f"GPS fix type {self.gps_fix} (need 3-D)"
        reason = "pre-arm checks failing" if self.prearm_ok is False else "EKF not ready"
        return f"{reason}: {self.last_text()}" if self.statustext else reason

    def last_text(self) -> str:
        return self.statustext[-1] if self.statustext else ""

    def texts_since(self, count: int) -> list[str]:
        """STATUSTEXTs received after ``texts_seen`` was ``count``."""
        new = min(self.texts_seen - count, len(self.statustext))
        return list(self.statustext)[-new:] if new > 0 else []

    # ------------------------------------------------------------ dispatch

    def handle(self, msg) -> None:
        if msg.compid != AUTOPILOT_COMPID:  # another component is not the vehicle: not even its liveness
            if msg.type == "STATUSTEXT":
                self.handle_message_statustext(msg)  # its reasons are still shown
            return
        self.t_any_s = self._now()
        if self.link is None:
            self.link = msg.link
        method = _HANDLERS.get(msg.type)
        if method is not None:
            method(self, msg)

    def handle_message_timesync(self, msg) -> None:
        """A reply to the companion's TIMESYNC request (tc1 set): to the runtime's link delays;
        a request (tc1 = 0, PX4 sends them) is not answered."""
        if msg.fields.get("tc1") and self.on_timesync is not None:
            self.on_timesync(self.key, int(msg.fields["ts1"]), msg.rx_wall_s)

    def handle_message_heartbeat(self, msg) -> None:
        self.autopilot, self.mav_type = msg.autopilot, msg.fields["type"]  # msg.type is the message's name
        self.base_mode, self.custom_mode, self.system_status = msg.base_mode, msg.custom_mode, msg.system_status
        self.heartbeats += 1

    def handle_message_global_position_int(self, msg) -> None:
        # the hot message: its values as the frame has them (Incoming.take, no dict), plain floats, no arrays
        boot_ms, lat, lon, alt, relative_alt, vx, vy, vz = msg.take(POSITION_FIELDS)
        lla = (lat * 1e-7, lon * 1e-7, alt * 1e-3)
        vel = (vy * 0.01, vx * 0.01, -(vz * 0.01))  # NED cm/s -> ENU m/s
        bad = plausibility.check_fix(*lla) or plausibility.check_velocity(vel, self.bounds)
        if bad is not None:
            return self._reject(bad)
        stamp = self._on_position(self.key, boot_ms * 1e-3, msg.rx_wall_s) if self._on_position else Stamp(self.t_any_s)
        if stamp.t_s is None:
            return self._reject(plausibility.Rejection(stamp.reject, f"time_boot_ms {boot_ms}"))
        if self.lla is not None and self.vel_enu_m_s is not None and self.t_sample_s is not None:
            bad = plausibility.check_jump(
                displacement_enu_m(self.lla, lla), self.vel_enu_m_s, vel, stamp.t_s - self.t_sample_s, self.bounds
            )
            if bad is not None:
                return self._reject(bad)
        if stamp.resync:
            self._log(f"{self.name}: vehicle clock restarted (reboot or clock step): time_boot_ms now {boot_ms}")
        self.lla, self.vel_enu_m_s = lla, vel
        self._pos_enu_m = None  # converted on first use (vectorised at the control tick)
        self._relative_alt_m = relative_alt * 1e-3
        if self.home_alt_amsl_m is None:
            self.home_alt_amsl_m = (alt - relative_alt) * 1e-3
        self.positions += 1
        self.t_sample_s = stamp.t_s

    def _reject(self, why: plausibility.Rejection) -> None:
        """Count a sample not believed; log the first of each reason, then counts every
        REJECT_LOG_S or REJECT_LOG_N."""
        first = self.rejected[why.reason] == 0
        self.rejected[why.reason] += 1
        now = self._now()
        if first:
            self._log(f"{self.name}: position rejected ({why.reason}: {why.detail})")
            self._rejected_logged[why.reason] += 1
            if self._t_reject_log_s is None:
                self._t_reject_log_s = now
            return
        new = self.rejected - self._rejected_logged
        if now - self._t_reject_log_s >= REJECT_LOG_S or sum(new.values()) >= REJECT_LOG_N:
            self._log(
                f"{self.name}: {sum(new.values())} more positions rejected ("
                + ", ".join(f"{k} {n}" for k, n in sorted(new.items()))
                + ")"
            )
            self._rejected_logged = Counter(self.rejected)
            self._t_reject_log_s = now

    def handle_message_home_position(self, msg) -> None:
        self.home_alt_amsl_m = msg.altitude * 1e-3

    def handle_message_gps_raw_int(self, msg) -> None:
        self.gps_fix = msg.fix_type
        h_acc_mm = getattr(msg, "h_acc", 0)  # a MAVLink 2 extension: 0 when not sent
        if msg.fix_type >= GPS_FIX_3D and 0 < h_acc_mm < 0xFFFFFFFF:  # without a fix it is no position's
            self.gps_h_acc_m = self._accuracy(h_acc_mm * 1e-3, "GPS_RAW_INT h_acc", self.gps_h_acc_m)

    def handle_message_estimator_status(self, msg) -> None:
        accuracy = float(msg.pos_horiz_accuracy)
        if math.isfinite(accuracy) and accuracy > 0.0:
            self.estimator_h_acc_m = self._accuracy(accuracy, "ESTIMATOR_STATUS", self.estimator_h_acc_m)

    def _accuracy(self, accuracy_m: float, source: str, before: float | None) -> float:
        """A reported horizontal accuracy, at most MAX_H_ACC_M (a larger one, or a forged one, would
        widen the margins past any formation); its first value and any cap are logged."""
        if accuracy_m > MAX_H_ACC_M:
            if before is None or before < MAX_H_ACC_M:
                self._log(f"{self.name}: {source} says {accuracy_m:.1f} m, taken as {MAX_H_ACC_M:g} m")
            return MAX_H_ACC_M
        if before is None:
            self._log(f"{self.name}: horizontal accuracy {accuracy_m:.2f} m ({source})")
        return accuracy_m

    @property
    def horizontal_accuracy_m(self) -> float:
        """The reported horizontal accuracy: the estimator's where it says it, else the GPS's,
        else 0 (none reported: the margin is the safety distance alone)."""
        if self.estimator_h_acc_m is not None:
            return self.estimator_h_acc_m
        return 0.0 if self.gps_h_acc_m is None else self.gps_h_acc_m

    def handle_message_sys_status(self, msg) -> None:
        if msg.onboard_control_sensors_present & SENSOR_PREARM_CHECK:
            self.prearm_ok = bool(msg.onboard_control_sensors_health & SENSOR_PREARM_CHECK)

    def handle_message_ekf_status_report(self, msg) -> None:
        self.ekf_ok = bool(msg.flags & EKF_POS_HORIZ_ABS) and not msg.flags & EKF_CONST_POS_MODE

    def handle_message_extended_sys_state(self, msg) -> None:
        self.landed_state = msg.landed_state

    def handle_message_statustext(self, msg) -> None:
        text = msg.text
        if isinstance(text, (bytes, bytearray)):
            text = text.decode("utf-8", "replace")
        text = str(text).rstrip("\x00").strip()
        if text:
            self.statustext.append(text)
            self.texts_seen += 1
            self._log(f"{self.name}: {text}")

    def handle_message_command_ack(self, msg) -> None:
        if getattr(msg, "target_system", 0) not in (0, self.gcs_sysid):
            return  # an answer to another ground station's command
        self.acks[msg.command] = Ack(msg.result, self.t_any_s, getattr(msg, "progress", 0) or 0)
        if msg.result not in (MavResult.ACCEPTED, MavResult.IN_PROGRESS):
            result = MavResult(msg.result).name if msg.result in MavResult._value2member_map_ else msg.result
            self._log(f"{self.name}: command {msg.command} result {result}")


_HANDLERS = {  # message type -> its handler ("GLOBAL_POSITION_INT" -> handle_message_global_position_int)
    name.removeprefix("handle_message_").upper(): fn
    for name, fn in vars(VehicleState).items()
    if name.startswith("handle_message_")
}


def velocities_enu(vehicles: list[VehicleState]) -> np.ndarray:
    """(N, 3) mission-frame velocities of all vehicles (NaN where none yet)."""
    none = (math.nan, math.nan, math.nan)
    rows = [none if v.vel_enu_m_s is None else v.vel_enu_m_s for v in vehicles]
    return np.fromiter(chain.from_iterable(rows), float, 3 * len(rows)).reshape(-1, 3)  # floats, not tuples, to numpy


def positions_enu(vehicles: list[VehicleState], origin: Origin) -> np.ndarray:
    """(N, 3) mission-frame positions of all vehicles in one geodesy call (NaN where none yet).
    The rows converted now go to the result as one block (at a control tick: nearly all of
    them), and each vehicle keeps its own for ``pos_enu_m``."""
    out = np.full((len(vehicles), 3), np.nan)
    known = [i for i, v in enumerate(vehicles) if v._pos_enu_m is not None]
    todo = [i for i, v in enumerate(vehicles) if v.lla is not None and v._pos_enu_m is None]
    if known:
        out[known] = [vehicles[i]._pos_enu_m for i in known]
    if todo:
        enu = geodetic_to_enu(np.array([vehicles[i].lla for i in todo]), origin)
        out[todo] = enu
        for i, row in zip(todo, enu):
            vehicles[i]._pos_enu_m = row
    return out

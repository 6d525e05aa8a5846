"""Autopilot strategies: how ArduPilot and PX4 name modes, take off and hold.

Each strategy maps the companion's abstract modes (:class:`Mode`) to custom modes,
builds the DO_SET_MODE message for them and reads the mode back from a heartbeat. The
mode numbers are mavlink_wire/autopilot_modes.py's, the tables the simulator imitates.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from companion.live import messages
from companion.live.messages import Outgoing
from mavlink_wire.autopilot_modes import (
    ARDUCOPTER_ACCEL_FEED_FORWARD,
    ARDUCOPTER_GUID_TIMEOUT_S,
    ARDUCOPTER_MODES,
    ARDUCOPTER_VELOCITY_LAG_S,
    PX4_ACCEL_FEED_FORWARD,
    PX4_COM_OF_LOSS_T_S,
    PX4_MODES,
    PX4_VELOCITY_LAG_S,
    px4_main_sub,
)
from mavlink_wire.mavlink_enums import AUTOPILOT_COMPID, MavAutopilot


class Mode(Enum):
    """What the companion asks of a vehicle: its velocity-setpoint mode, hold, brake, land."""

    OFFBOARD = "offboard"  # ArduPilot GUIDED, PX4 OFFBOARD
    HOLD = "hold"  # ArduPilot LOITER, PX4 AUTO.LOITER
    BRAKE = "brake"  # ArduPilot BRAKE, PX4 AUTO.LOITER (it brakes to a hold)
    LAND = "land"  # ArduPilot LAND, PX4 AUTO.LAND
    RTL = "rtl"  # ArduPilot RTL, PX4 AUTO.RTL (a vehicle found outside the geofence, if the mission says so)


@dataclass(frozen=True)
class Autopilot:
    """One autopilot family.

    modes: Mode -> (main custom mode, sub mode); mode_names: (main, sub) -> name for logs;
    takeoff_by_command: True when NAV_TAKEOFF is the way up (ArduPilot GUIDED);
    False when velocity setpoints climb from the ground (PX4 OFFBOARD);
    setpoints_before_offboard_s: how long setpoints must stream before OFFBOARD is accepted;
    takeoff_alt_amsl: NAV_TAKEOFF param7 is AMSL (PX4) rather than above home (ArduPilot);
    setpoint_timeout_s: how long a vehicle flies on at its last velocity setpoint when they
    stop coming, by default (mavlink_wire.autopilot_modes: ArduPilot GUID_TIMEOUT, then it
    brakes; PX4 COM_OF_LOSS_T, then Hold);
    boost_velocity_loop: its velocity setpoints go through formation.tracking's outer loop
    (``tracking: auto``): PX4 OFFBOARD's velocity control is a velocity PID alone that lags
    steps and gusts for seconds, where the law assumes a first-order lag; ArduPilot GUIDED
    integrates the setpoints into a position target and holds it, which flies that lag;
    accel_feed_forward: its setpoints carry the law's acceleration feed-forward
    (mavlink_wire.autopilot_modes: PX4 yes, ArduPilot no, where it would be counted twice);
    velocity_lag_s: the lag of its velocity response that the law's safety filter plans with
    where it is longer than the mission's (mavlink_wire.autopilot_modes: ArduPilot 0.9 s)."""

    name: str
    modes: dict[Mode, tuple[int, int]]
    mode_names: dict[tuple[int, int], str]
    takeoff_by_command: bool
    setpoints_before_offboard_s: float
    takeoff_alt_amsl: bool
    setpoint_timeout_s: float
    boost_velocity_loop: bool
    accel_feed_forward: bool
    velocity_lag_s: float

    def mode_of(self, custom_mode: int) -> tuple[int, int]:
        return (custom_mode, 0)

    def mode_name(self, custom_mode: int) -> str:
        key = self.mode_of(custom_mode)
        return self.mode_names.get(key, f"mode {key[0]}" + (f".{key[1]}" if key[1] else ""))

    def is_mode(self, custom_mode: int, mode: Mode) -> bool:
        return self.mode_of(custom_mode) == self.modes[mode]

    def set_mode(self, target_system: int, mode: Mode, target_component: int = AUTOPILOT_COMPID) -> Outgoing:
        main, sub = self.modes[mode]
        return messages.set_mode(target_system, target_component, main, sub)

    def wanted_name(self, mode: Mode) -> str:
        return self.mode_names[self.modes[mode]]


_ARDUCOPTER = {name: (number, 0) for name, number in ARDUCOPTER_MODES.items()}

ARDUPILOT = Autopilot(
    name="ArduPilot",
    modes={
        Mode.OFFBOARD: _ARDUCOPTER["GUIDED"],
        Mode.HOLD: _ARDUCOPTER["LOITER"],
        Mode.BRAKE: _ARDUCOPTER["BRAKE"],
        Mode.LAND: _ARDUCOPTER["LAND"],
        Mode.RTL: _ARDUCOPTER["RTL"],
    },
    mode_names={key: name for name, key in _ARDUCOPTER.items()},
    takeoff_by_command=True,
    setpoints_before_offboard_s=0.0,
    takeoff_alt_amsl=False,
    setpoint_timeout_s=ARDUCOPTER_GUID_TIMEOUT_S,
    boost_velocity_loop=False,
    accel_feed_forward=ARDUCOPTER_ACCEL_FEED_FORWARD,
    velocity_lag_s=ARDUCOPTER_VELOCITY_LAG_S,
)


class _Px4(Autopilot):
    def mode_of(self, custom_mode: int) -> tuple[int, int]:
        """PX4 custom_mode = main << 16 | sub << 24."""
        return px4_main_sub(custom_mode)


PX4 = _Px4(
    name="PX4",
    modes={
        Mode.OFFBOARD: PX4_MODES["OFFBOARD"],
        Mode.HOLD: PX4_MODES["AUTO.LOITER"],
        Mode.BRAKE: PX4_MODES["AUTO.LOITER"],
        Mode.LAND: PX4_MODES["AUTO.LAND"],
        Mode.RTL: PX4_MODES["AUTO.RTL"],
    },
    mode_names={key: name for name, key in PX4_MODES.items()},
    takeoff_by_command=False,
    setpoints_before_offboard_s=1.0,
    takeoff_alt_amsl=True,
    setpoint_timeout_s=PX4_COM_OF_LOSS_T_S,
    boost_velocity_loop=True,
    accel_feed_forward=PX4_ACCEL_FEED_FORWARD,
    velocity_lag_s=PX4_VELOCITY_LAG_S,
)


def for_heartbeat(autopilot: int) -> Autopilot | None:
    """The strategy for a HEARTBEAT autopilot field, None if unsupported."""
    if autopilot == MavAutopilot.ARDUPILOTMEGA:
        return ARDUPILOT
    if autopilot == MavAutopilot.PX4:
        return PX4
    return None

"""Flight-mode numbers of ArduCopter and PX4, how a HEARTBEAT's custom_mode packs them,
the default time-outs of their velocity setpoints, and whether their setpoints carry the
acceleration feed-forward.

The one home of these tables: the companion (companion/live/autopilots.py) asks for
modes and reads them back with them, the simulator (sim_bridge/personality.py) imitates
the autopilots with them. Plain data and integer arithmetic; no pymavlink.

ArduCopter: custom_mode is the mode number (ArduCopter's ``Mode::Number``).
PX4: a mode is a main mode and, under AUTO only, a sub mode (``px4_custom_mode.h``);
HEARTBEAT carries them packed as ``main << 16 | sub << 24``, DO_SET_MODE as param2, param3.
"""

from __future__ import annotations

ARDUCOPTER_MODES: dict[str, int] = {
    "STABILIZE": 0,
    "ACRO": 1,
    "ALT_HOLD": 2,
    "AUTO": 3,
    "GUIDED": 4,
    "LOITER": 5,
    "RTL": 6,
    "CIRCLE": 7,
    "LAND": 9,
    "POSHOLD": 16,
    "BRAKE": 17,
    "SMART_RTL": 21,
}

PX4_MAIN: dict[str, int] = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6, "STABILIZED": 7}
PX4_AUTO_SUB: dict[str, int] = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6, "PRECLAND": 9}
PX4_MODES: dict[str, tuple[int, int]] = {
    **{name: (main, 0) for name, main in PX4_MAIN.items() if name != "AUTO"},
    **{f"AUTO.{name}": (PX4_MAIN["AUTO"], sub) for name, sub in PX4_AUTO_SUB.items()},
}
"""Every PX4 mode by name ("POSCTL", "AUTO.LOITER"): (main mode, sub mode)."""

# How long a vehicle flies on at its last velocity setpoint when they stop coming, by default:
# ArduCopter's GUID_TIMEOUT (then it brakes), PX4's COM_OF_LOSS_T (then it holds)
ARDUCOPTER_GUID_TIMEOUT_S = 3.0
PX4_COM_OF_LOSS_T_S = 1.0

# ArduCopter GUIDED adds a setpoint's acceleration to its own S-curve's saturated correction (AC_PosControl
# input_vel_accel_xy with limit_output false) and integrates the velocity target with it between setpoints:
# the law's feed-forward, the change of its own command, is then counted twice, and the vehicle overshoots
# a changing command by about half its swing (tests/data/sitl-flights/ardupilot-sitl-dynamic-2026-12-24.csv.gz;
# docs/method.md, interpretation 19). Velocity alone is the response the step traces measure. PX4 OFFBOARD adds the
# feed-forward once, to its velocity PID's output.
ARDUCOPTER_ACCEL_FEED_FORWARD = False
PX4_ACCEL_FEED_FORWARD = True

# The velocity lag the law's safety filter plans with (formation.plan.with_velocity_lag), where it is longer
# than the mission's vel_time_constant_s. ArduCopter GUIDED shapes a velocity change into a jerk-limited
# S-curve (10 % of a 3 m/s step after 0.44 s, 58 % after 1 s): a first-order lag of the same mean delay
# (the area above the step-response curve of tests/data/step-response-ardupilot.csv.gz, 3 m/s: 0.93 s) is 0.9 s. With
# the mission's 0.3 s, the filter let pairs close three times as fast as ArduCopter can stop them
# (docs/method.md, interpretation 19). PX4's velocity setpoints go through formation.tracking, which makes
# the vehicle follow the mission's lag: none of its own (0).
ARDUCOPTER_VELOCITY_LAG_S = 0.9
PX4_VELOCITY_LAG_S = 0.0

_ARDUCOPTER_NAMES = {number: name for name, number in ARDUCOPTER_MODES.items()}
_PX4_NAMES = {key: name for name, key in PX4_MODES.items()}


def arducopter_mode_name(custom_mode: int) -> str | None:
    """The ArduCopter mode of a custom_mode number, None if it names none."""
    return _ARDUCOPTER_NAMES.get(custom_mode)


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """A PX4 (main, sub) mode packed into a HEARTBEAT custom_mode."""
    return (main << 16) | (sub << 24)


def px4_main_sub(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a packed PX4 custom_mode (inverse of :func:`px4_custom_mode`)."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def px4_mode_name(main: int, sub: int) -> str | None:
    """The PX4 mode of a (main, sub) pair, None if it names none; the sub mode counts only under AUTO."""
    return _PX4_NAMES.get((main, sub if main == PX4_MAIN["AUTO"] else 0))

"""What differs between the ArduCopter and PX4 personalities: ids, mode encodings, results, parameters.

Modes are strings inside the simulator ("GUIDED", "AUTO.LOITER"); each maps to a
behaviour the vehicle logic understands: hold, guided (external setpoints),
takeoff, land, rtl, brake.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from mavlink_wire.autopilot_modes import (
    ARDUCOPTER_GUID_TIMEOUT_S,
    ARDUCOPTER_MODES,
    PX4_COM_OF_LOSS_T_S,
    PX4_MODES,
    arducopter_mode_name,
    px4_custom_mode,
    px4_main_sub,
    px4_mode_name,
)
from mavlink_wire.mavlink_enums import GCS_SYSID, MavAutopilot, MavModeFlag, MavParamType, MavResult

ARDUCOPTER_BEHAVIOUR = {
    "STABILIZE": "hold",
    "ALT_HOLD": "hold",
    "LOITER": "hold",
    "POSHOLD": "hold",
    "GUIDED": "guided",
    "RTL": "rtl",
    "SMART_RTL": "rtl",
    "LAND": "land",
    "BRAKE": "brake",
}

PX4_BEHAVIOUR = {
    "AUTO.LOITER": "hold",
    "OFFBOARD": "guided",
    "AUTO.TAKEOFF": "takeoff",
    "AUTO.LAND": "land",
    "AUTO.RTL": "rtl",
}


@dataclass(frozen=True)
class Param:
    """A parameter's default value and MAVLink type (MavParamType.INT32 or REAL32)."""

    default: float
    type: int = MavParamType.REAL32


@dataclass(frozen=True)
class Personality:
    """One autopilot's identity and rules."""

    name: str
    autopilot: int
    modes: tuple[str, ...]
    behaviour: dict[str, str]
    boot_mode: str
    hold_mode: str
    land_mode: str
    rtl_mode: str
    airborne_mode: str
    armable_modes: frozenset[str]
    position_modes: frozenset[str]  # modes that need a position estimate (refused before ready)
    refused_result: int  # result of a command that is understood but not allowed now
    params: dict[str, Param] = field(default_factory=dict)
    sysid_param: str = "SYSID_THISMAV"
    bytewise_params: bool = False
    version: tuple[int, int, int] = (4, 6, 0)

    def encode_mode(self, mode: str) -> int:
        """The HEARTBEAT custom_mode of ``mode``."""
        if self.autopilot == MavAutopilot.ARDUPILOTMEGA:
            return ARDUCOPTER_MODES[mode]
        return px4_custom_mode(*PX4_MODES[mode])

    def decode_mode(self, custom_mode: int, custom_sub: int | None = None) -> str | None:
        """Mode name of a custom mode (ArduPilot number; PX4 main in param2, sub in param3 or packed)."""
        if self.autopilot == MavAutopilot.ARDUPILOTMEGA:
            return arducopter_mode_name(custom_mode)
        if custom_sub is None:  # packed, as in HEARTBEAT and SET_MODE
            return px4_mode_name(*px4_main_sub(custom_mode))
        return px4_mode_name(custom_mode, custom_sub)

    def base_mode(self, mode: str, armed: bool) -> int:
        """HEARTBEAT base_mode flags."""
        flags = MavModeFlag.CUSTOM_MODE_ENABLED | MavModeFlag.STABILIZE_ENABLED
        behaviour = self.behaviour.get(mode, "hold")
        if behaviour in ("guided", "takeoff", "land", "rtl") or mode.startswith("AUTO"):
            flags |= MavModeFlag.GUIDED_ENABLED
        if mode.startswith("AUTO"):
            flags |= MavModeFlag.AUTO_ENABLED
        if self.autopilot == MavAutopilot.ARDUPILOTMEGA:
            flags |= MavModeFlag.MANUAL_INPUT_ENABLED
        if armed:
            flags |= MavModeFlag.SAFETY_ARMED
        return flags

    def param_to_wire(self, value: float, ptype: int) -> float:
        """Value field of PARAM_VALUE: PX4 sends int32 bytewise inside the float."""
        if self.bytewise_params and ptype == MavParamType.INT32:
            return struct.unpack("<f", struct.pack("<i", int(value)))[0]
        return float(value)

    def param_from_wire(self, value: float, ptype: int) -> float:
        """Inverse of :meth:`param_to_wire` for PARAM_SET."""
        if self.bytewise_params and ptype == MavParamType.INT32:
            return float(struct.unpack("<i", struct.pack("<f", value))[0])
        return float(int(round(value))) if ptype == MavParamType.INT32 else float(value)


_I = MavParamType.INT32

ARDUPILOT = Personality(
    name="ardupilot",
    autopilot=MavAutopilot.ARDUPILOTMEGA,
    modes=tuple(ARDUCOPTER_MODES),
    behaviour=ARDUCOPTER_BEHAVIOUR,
    boot_mode="STABILIZE",
    hold_mode="LOITER",
    land_mode="LAND",
    rtl_mode="RTL",
    airborne_mode="GUIDED",
    armable_modes=frozenset({"STABILIZE", "ALT_HOLD", "LOITER", "POSHOLD", "GUIDED"}),
    position_modes=frozenset({"AUTO", "GUIDED", "LOITER", "RTL", "CIRCLE", "POSHOLD", "BRAKE", "SMART_RTL"}),
    refused_result=MavResult.FAILED,
    params={
        "SYSID_THISMAV": Param(1, _I),
        "SYSID_MYGCS": Param(GCS_SYSID, _I),
        "GUID_TIMEOUT": Param(ARDUCOPTER_GUID_TIMEOUT_S),
        "ARMING_CHECK": Param(1, _I),  # all checks on; MAVProxy announces "Arming checks disabled" without it
        "FS_GCS_ENABLE": Param(0, _I),
        "FS_GCS_TIMEOUT": Param(5.0),
        "DISARM_DELAY": Param(10, _I),
        "RTL_ALT": Param(1500, _I),
        "LAND_SPEED": Param(50, _I),
        "LAND_ALT_LOW": Param(1000, _I),
    },
)

PX4 = Personality(
    name="px4",
    autopilot=MavAutopilot.PX4,
    modes=(
        "MANUAL",
        "ALTCTL",
        "POSCTL",
        "ACRO",
        "STABILIZED",
        "OFFBOARD",
        "AUTO.TAKEOFF",
        "AUTO.LOITER",
        "AUTO.MISSION",
        "AUTO.RTL",
        "AUTO.LAND",
    ),
    behaviour=PX4_BEHAVIOUR,
    boot_mode="AUTO.LOITER",
    hold_mode="AUTO.LOITER",
    land_mode="AUTO.LAND",
    rtl_mode="AUTO.RTL",
    airborne_mode="AUTO.LOITER",
    armable_modes=frozenset(
        {"AUTO.LOITER", "AUTO.TAKEOFF", "OFFBOARD", "POSCTL", "ALTCTL", "MANUAL", "STABILIZED", "ACRO"}
    ),
    position_modes=frozenset(
        {"POSCTL", "OFFBOARD", "AUTO.TAKEOFF", "AUTO.LOITER", "AUTO.MISSION", "AUTO.RTL", "AUTO.LAND"}
    ),
    refused_result=MavResult.TEMPORARILY_REJECTED,
    params={
        "MAV_SYS_ID": Param(1, _I),
        "COM_OF_LOSS_T": Param(PX4_COM_OF_LOSS_T_S),
        "COM_OBL_RC_ACT": Param(0, _I),
        "COM_DISARM_PRFLT": Param(10.0),
        "COM_DISARM_LAND": Param(2.0),
        "MIS_TAKEOFF_ALT": Param(2.5),
        "RTL_RETURN_ALT": Param(60.0),
        "MPC_LAND_SPEED": Param(0.7),
        "NAV_DLL_ACT": Param(0, _I),
        "COM_DL_LOSS_T": Param(10, _I),
    },
    sysid_param="MAV_SYS_ID",
    bytewise_params=True,
    version=(1, 15, 0),
)

PERSONALITIES = {"ardupilot": ARDUPILOT, "px4": PX4}

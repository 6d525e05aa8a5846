"""mavlink_wire/mavlink_enums.py: its copies of the MAVLink numbers are pymavlink's (common.xml, ardupilotmega.xml)."""

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_wire import mavlink_enums as e


@pytest.mark.parametrize(
    ("enum", "prefix"),
    [
        (e.MavCmd, "MAV_CMD_"),
        (e.MavResult, "MAV_RESULT_"),
        (e.MavAutopilot, "MAV_AUTOPILOT_"),
        (e.MavType, "MAV_TYPE_"),
        (e.MavState, "MAV_STATE_"),
        (e.MavModeFlag, "MAV_MODE_FLAG_"),
        (e.MavParamType, "MAV_PARAM_TYPE_"),
        (e.MavFrame, "MAV_FRAME_"),
        (e.LandedState, "MAV_LANDED_STATE_"),
        (e.MsgId, "MAVLINK_MSG_ID_"),
        (e.DataStream, "MAV_DATA_STREAM_"),
    ],
)
def test_every_member_has_the_value_pymavlink_gives_its_name(enum, prefix):
    known = {m.name: int(m) for m in enum if hasattr(mavlink, prefix + m.name)}
    assert known == {name: getattr(mavlink, prefix + name) for name in known}
    # MAV_RESULT_CANCELLED (6, common.xml) is not in the pymavlink this project pins (2.4.x)
    assert {prefix + m.name for m in enum} - {prefix + name for name in known} <= {"MAV_RESULT_CANCELLED"}


def test_the_bit_masks_are_pymavlinks():
    mask = {axis: getattr(mavlink, f"POSITION_TARGET_TYPEMASK_{axis}_IGNORE") for axis in ("X", "Y", "Z")}
    velocity = {axis: getattr(mavlink, f"POSITION_TARGET_TYPEMASK_V{axis}_IGNORE") for axis in ("X", "Y", "Z")}
    accel = {axis: getattr(mavlink, f"POSITION_TARGET_TYPEMASK_A{axis}_IGNORE") for axis in ("X", "Y", "Z")}
    assert e.IGNORE_POSITION == sum(mask.values()) and e.IGNORE_VELOCITY == sum(velocity.values())
    assert e.IGNORE_ACCEL == sum(accel.values()) and e.FORCE_SET == mavlink.POSITION_TARGET_TYPEMASK_FORCE_SET
    assert e.IGNORE_YAW == mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    assert e.IGNORE_YAW_RATE == mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
    assert e.SENSOR_PREARM_CHECK == mavlink.MAV_SYS_STATUS_PREARM_CHECK
    assert e.EKF_POS_HORIZ_ABS == mavlink.EKF_POS_HORIZ_ABS and e.EKF_CONST_POS_MODE == mavlink.EKF_CONST_POS_MODE


def test_the_autopilot_component_id_is_pymavlinks():
    assert e.AUTOPILOT_COMPID == mavlink.MAV_COMP_ID_AUTOPILOT1

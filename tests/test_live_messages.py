"""Outgoing message builders: field-exact, and they encode to what pymavlink decodes."""

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.live import messages
from companion.live.autopilots import ARDUPILOT, PX4, Mode, for_heartbeat
from companion.live.codec import encode
from mavlink_wire.autopilot_modes import px4_custom_mode
from mavlink_wire.mavlink_enums import DataStream, MsgId


def _roundtrip(out):
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    buf = encode(out, mav)
    parser = mavlink.MAVLink(None)
    (m,) = parser.parse_buffer(buf)
    assert m.get_srcSystem() == 255 and m.get_srcComponent() == 190
    return m


def test_heartbeat_is_a_gcs():
    out = messages.heartbeat_gcs()
    assert out.type == "HEARTBEAT"
    assert out.fields == {
        "type": 6,
        "autopilot": 8,
        "base_mode": 0,
        "custom_mode": 0,
        "system_status": 4,
        "mavlink_version": 3,
    }
    assert _roundtrip(out).type == 6


def test_velocity_setpoint_with_feed_forward_field_exact():
    out = messages.velocity_setpoint(3, 1, 12345, (1.0, -2.0, 0.5), (0.1, 0.2, -0.3))
    assert out.type == "SET_POSITION_TARGET_LOCAL_NED"
    assert out.fields == {
        "time_boot_ms": 12345,
        "target_system": 3,
        "target_component": 1,
        "coordinate_frame": 1,
        "type_mask": 0x0C07,
        "x": 0.0,
        "y": 0.0,
        "z": 0.0,
        "vx": 1.0,
        "vy": -2.0,
        "vz": 0.5,
        "afx": 0.1,
        "afy": 0.2,
        "afz": -0.3,
        "yaw": 0.0,
        "yaw_rate": 0.0,
    }
    m = _roundtrip(out)
    assert m.type_mask == 0x0C07 and m.coordinate_frame == 1 and m.target_system == 3
    assert m.vx == pytest.approx(1.0) and m.afz == pytest.approx(-0.3)


def test_velocity_only_mask_is_ardupilot_documented_value():
    out = messages.velocity_setpoint(1, 1, 0, (0, 0, 0))
    assert out.fields["type_mask"] == 0x0DC7
    assert (out.fields["afx"], out.fields["afy"], out.fields["afz"]) == (0.0, 0.0, 0.0)


def test_velocity_setpoint_refuses_nan():
    with pytest.raises(ValueError, match="non-finite"):
        messages.velocity_setpoint(1, 1, 0, (math.nan, 0, 0))


def test_command_long_params_padded_and_confirmation():
    out = messages.command_long(2, 1, 400, [1], confirmation=2)
    assert out.fields == {
        "target_system": 2,
        "target_component": 1,
        "command": 400,
        "confirmation": 2,
        "param1": 1.0,
        "param2": 0.0,
        "param3": 0.0,
        "param4": 0.0,
        "param5": 0.0,
        "param6": 0.0,
        "param7": 0.0,
    }
    with pytest.raises(ValueError):
        messages.command_long(1, 1, 400, [0] * 8)


def test_arm_disarm_takeoff_land():
    assert messages.arm(5).fields["param1"] == 1.0 and messages.arm(5).fields["command"] == 400
    assert messages.arm(5, armed=False).fields["param1"] == 0.0
    t = messages.takeoff(4, 1, 12.5)
    assert t.fields["command"] == 22 and t.fields["param7"] == 12.5 and math.isnan(t.fields["param5"])
    assert messages.land(4).fields["command"] == 21
    m = _roundtrip(t)
    assert m.command == 22 and m.param7 == pytest.approx(12.5)


def test_message_interval_and_request_data_stream():
    out = messages.set_message_interval(1, 1, MsgId.GLOBAL_POSITION_INT, 0.05)
    assert out.fields["command"] == 511 and out.fields["param1"] == 33.0 and out.fields["param2"] == 50000.0
    assert messages.set_message_interval(1, 1, 33, None).fields["param2"] == -1.0
    r = messages.request_data_stream(7, 1, DataStream.POSITION, 20)
    assert r.fields == {
        "target_system": 7,
        "target_component": 1,
        "req_stream_id": 6,
        "req_message_rate": 20,
        "start_stop": 1,
    }
    assert _roundtrip(r).req_message_rate == 20


def test_set_mode_per_autopilot():
    guided = ARDUPILOT.set_mode(3, Mode.OFFBOARD)
    assert (guided.fields["command"], guided.fields["param1"], guided.fields["param2"], guided.fields["param3"]) == (
        176,
        1.0,
        4.0,
        0.0,
    )
    assert ARDUPILOT.set_mode(3, Mode.BRAKE).fields["param2"] == 17.0
    assert ARDUPILOT.set_mode(3, Mode.HOLD).fields["param2"] == 5.0
    assert ARDUPILOT.set_mode(3, Mode.LAND).fields["param2"] == 9.0
    off = PX4.set_mode(2, Mode.OFFBOARD)
    assert (off.fields["param2"], off.fields["param3"]) == (6.0, 0.0)
    hold = PX4.set_mode(2, Mode.HOLD)
    assert (hold.fields["param2"], hold.fields["param3"]) == (4.0, 3.0)


def test_mode_decoding():
    assert px4_custom_mode(6) == 393216
    assert PX4.is_mode(393216, Mode.OFFBOARD)
    assert PX4.mode_name(px4_custom_mode(4, 3)) == "AUTO.LOITER"
    assert ARDUPILOT.is_mode(4, Mode.OFFBOARD) and ARDUPILOT.mode_name(17) == "BRAKE"
    assert for_heartbeat(3) is ARDUPILOT and for_heartbeat(12) is PX4 and for_heartbeat(0) is None

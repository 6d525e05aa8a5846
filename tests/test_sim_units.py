"""Unit tests of the simulator's pure parts: message builders, modes, setpoint rules, faults, world, streams."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from formation.mission import Obstacle, Origin
from formation.vehicle_model import VehicleLimits
from mavlink_wire.mavlink_enums import MavParamType, MsgId
from sim_bridge import messages as m
from sim_bridge import streams as s
from sim_bridge.faults import (
    FaultChannel,
    FaultSpecError,
    LinkFaults,
    in_outage,
    link_faults,
    parse_directional,
    parse_failure,
    parse_outage,
)
from sim_bridge.geo import LocalFrame
from sim_bridge.personality import ARDUPILOT, PX4
from sim_bridge.setpoints import Refused, Target, global_int_target, local_ned_target
from sim_bridge.world import World

ORIGIN = Origin(47.397742, 8.545594, 488.0)


# ---------------------------------------------------------------- messages


def test_heartbeat_ardupilot_guided_armed():
    msg = m.heartbeat(ARDUPILOT, "GUIDED", armed=True)
    assert msg.name == "HEARTBEAT"
    f = msg.fields
    assert (f["type"], f["autopilot"], f["custom_mode"], f["system_status"]) == (2, 3, 4, 4)
    assert f["base_mode"] & 128 and f["base_mode"] & 1 and f["base_mode"] & 8


def test_heartbeat_px4_offboard_and_disarmed_flags():
    f = m.heartbeat(PX4, "OFFBOARD", armed=False).fields
    assert (f["autopilot"], f["custom_mode"], f["system_status"]) == (12, 393216, 3)
    assert f["base_mode"] & 1 and not f["base_mode"] & 128


def test_sys_status_health_bits_follow_readiness():
    before, after = m.sys_status(False).fields, m.sys_status(True).fields
    for f in (before, after):
        assert f["onboard_control_sensors_present"] & 0x10000027 == 0x10000027
        assert f["onboard_control_sensors_health"] & 0x7 == 0x7
    assert not before["onboard_control_sensors_health"] & (0x20 | 0x10000000)
    assert after["onboard_control_sensors_health"] & 0x10000020 == 0x10000020


def test_global_position_int_wire_units():
    f = m.global_position_int(1234, 47.5, 8.25, 500.25, 12.5, (1.0, -2.0, 0.5), math.radians(90)).fields
    assert (f["time_boot_ms"], f["lat"], f["lon"]) == (1234, 475000000, 82500000)
    assert (f["alt"], f["relative_alt"]) == (500250, 12500)
    assert (f["vx"], f["vy"], f["vz"], f["hdg"]) == (100, -200, 50, 9000)


def test_local_position_home_gps_and_text_builders():
    f = m.local_position_ned(10, (1.0, 2.0, -3.0), (0.1, 0.2, 0.3)).fields
    assert (f["x"], f["y"], f["z"], f["vz"]) == (1.0, 2.0, -3.0, 0.3)
    h = m.home_position(5, 47.0, 8.0, 488.0, (1.0, 2.0, 0.0)).fields
    assert (h["latitude"], h["longitude"], h["altitude"], h["x"], h["q"]) == (
        470000000,
        80000000,
        488000,
        1.0,
        [1.0, 0.0, 0.0, 0.0],
    )
    assert m.gps_raw_int(0, False, 47, 8, 488, 0, 0).fields["fix_type"] == 1
    g = m.gps_raw_int(0, True, 47, 8, 488, 3.0, 450.0).fields
    assert (g["fix_type"], g["lat"], g["vel"], g["cog"]) == (3, 470000000, 300, 9000)
    assert m.statustext(2, "x" * 80).fields["text"] == b"x" * 50
    ack = m.command_ack(400, 4, 255, 190).fields
    assert (ack["command"], ack["result"], ack["target_system"], ack["target_component"]) == (400, 4, 255, 190)
    assert m.extended_sys_state(2).fields["landed_state"] == 2
    assert m.ekf_status_report(True).fields["flags"] & 0x10 and not m.ekf_status_report(True).fields["flags"] & 0x80
    assert m.ekf_status_report(False).fields["flags"] & 0x80


def test_messages_encode_and_parse_round_trip():
    from sim_bridge.link import encode, encoder, new_parser, parse_datagram

    codec, parser, counters = encoder(7), new_parser(), Counter()
    msgs = [
        m.heartbeat(ARDUPILOT, "LAND", False),
        m.statustext(4, "hello"),
        m.global_position_int(1, 47.0, 8.0, 488.0, 0.0, (0, 0, 0), 0.0),
        m.autopilot_version(ARDUPILOT, 7),
        m.param_value("GUID_TIMEOUT", 3.0, MavParamType.REAL32, 9, 2),
    ]
    datagrams = [encode(codec, msg) for msg in msgs]
    decoded = [parse_datagram(parser, d, counters)[0] for d in datagrams]
    assert [d.get_type() for d in decoded] == [msg.name for msg in msgs]
    assert [d.get_seq() for d in decoded] == [0, 1, 2, 3, 4]
    assert all(d.get_srcSystem() == 7 and d.get_srcComponent() == 1 for d in decoded)
    assert decoded[0].custom_mode == 9 and decoded[1].text == "hello" and decoded[2].lat == 470000000
    assert decoded[4].param_id == "GUID_TIMEOUT"
    assert counters == Counter()


def test_every_builder_encodes():
    from sim_bridge.link import encode, encoder, new_parser, parse_datagram

    msgs = [
        m.sys_status(True),
        m.gps_raw_int(1, True, 47, 8, 488, 1, 2),
        m.local_position_ned(1, (1, 2, 3), (0, 0, 0)),
        m.attitude(1, 0.1, 0.2, 4.0, 0.0),
        m.vfr_hud(1.0, 0.5, 490.0, 0.1, True),
        m.home_position(1, 47, 8, 488, (0, 0, 0)),
        m.extended_sys_state(1),
        m.ekf_status_report(False),
        m.command_ack(22, 0, 255, 190),
        m.timesync_reply(5, 6),
        m.system_time(7, 8),
        m.message_interval(33, -1),
        m.heartbeat(PX4, "AUTO.LOITER", True),
    ]
    codec, parser, counters = encoder(3), new_parser(), Counter()
    for msg in msgs:
        (decoded,) = parse_datagram(parser, encode(codec, msg), counters)
        assert decoded.get_type() == msg.name
        for key, value in msg.fields.items():
            got = getattr(decoded, key)
            if isinstance(value, float):
                assert got == pytest.approx(value, rel=1e-6), key
            elif not isinstance(value, list):
                assert got == value, key


def test_parse_datagram_counts_garbage_corrupt_truncated_unknown():
    from sim_bridge.link import encode, encoder, new_parser, parse_datagram

    good = encode(encoder(1), m.heartbeat(ARDUPILOT, "GUIDED", False))
    parser, counters = new_parser(), Counter()
    assert parse_datagram(parser, b"\x00\x01garbage!", counters) == []
    corrupt = bytearray(good)
    corrupt[-1] ^= 0xFF
    assert parse_datagram(parser, bytes(corrupt), counters) == []
    assert parse_datagram(parser, good[:7], counters) == []
    unknown = bytearray(good)
    unknown[7:10] = b"\x39\x30\x00"  # message id 12345
    assert parse_datagram(parser, bytes(unknown), counters) == []
    assert counters["bad_data"] == 2 and counters["truncated"] == 1 and counters["unknown_messages"] == 1
    assert [x.get_type() for x in parse_datagram(parser, good, counters)] == ["HEARTBEAT"]  # parser unharmed


# ---------------------------------------------------------------- personalities


@pytest.mark.parametrize(
    "mode,number", [("STABILIZE", 0), ("GUIDED", 4), ("LOITER", 5), ("RTL", 6), ("LAND", 9), ("BRAKE", 17)]
)
def test_arducopter_mode_numbers(mode, number):
    assert ARDUPILOT.encode_mode(mode) == number
    assert ARDUPILOT.decode_mode(number) == mode


@pytest.mark.parametrize(
    "mode,packed",
    [
        ("OFFBOARD", 6 << 16),
        ("AUTO.TAKEOFF", 4 << 16 | 2 << 24),
        ("AUTO.LOITER", 4 << 16 | 3 << 24),
        ("AUTO.RTL", 4 << 16 | 5 << 24),
        ("AUTO.LAND", 4 << 16 | 6 << 24),
        ("POSCTL", 3 << 16),
    ],
)
def test_px4_mode_encoding(mode, packed):
    assert PX4.encode_mode(mode) == packed
    assert PX4.decode_mode(packed) == mode
    main, sub = (packed >> 16) & 0xFF, (packed >> 24) & 0xFF
    assert PX4.decode_mode(main, sub) == mode  # DO_SET_MODE: main in param2, sub in param3


def test_unknown_modes_decode_to_none():
    assert ARDUPILOT.decode_mode(99) is None
    assert PX4.decode_mode(42 << 16) is None


def test_px4_int_params_travel_bytewise_ardupilot_cast():
    wire = PX4.param_to_wire(255, MavParamType.INT32)
    assert wire != 255.0 and PX4.param_from_wire(wire, MavParamType.INT32) == 255
    assert ARDUPILOT.param_to_wire(255, MavParamType.INT32) == 255.0
    assert PX4.param_to_wire(1.5, MavParamType.REAL32) == 1.5


# ---------------------------------------------------------------- setpoints

FLAT = LocalFrame(np.zeros(3), ORIGIN)
HERE = np.array([10.0, 20.0, 5.0])


def _local(ardupilot, frame, mask, pos=(0, 0, 0), vel=(0, 0, 0), acc=(0, 0, 0), yaw_now=0.0):
    return local_ned_target(ardupilot, frame, mask, pos, vel, acc, 0.0, 0.0, FLAT, lambda: HERE, yaw_now)


def test_ardupilot_velocity_only_mask():
    t = _local(True, 1, 0x0DC7, pos=(9, 9, 9), vel=(2.0, 1.0, -0.5))
    assert isinstance(t, Target)
    assert np.isnan(t.pos_enu_m).all() and np.isnan(t.acc_enu_m_s2).all()
    assert t.vel_enu_m_s == pytest.approx([1.0, 2.0, 0.5])
    assert t.timed_out_by_guid_timeout


@pytest.mark.parametrize(
    "mask,pos,vel,acc",
    [
        (0x09F8, True, False, False),
        (0x09C0, True, True, False),
        (0x0C3F, False, False, True),
        (0x0C07, False, True, True),
        (0x0000, True, True, True),
    ],
)
def test_ardupilot_accepted_combinations(mask, pos, vel, acc):
    t = _local(True, 1, mask, pos=(1, 2, -3), vel=(1, 0, 0), acc=(0, 1, 0))
    assert isinstance(t, Target)
    assert (np.isfinite(t.pos_enu_m).all(), np.isfinite(t.vel_enu_m_s).all(), np.isfinite(t.acc_enu_m_s2).all()) == (
        pos,
        vel,
        acc,
    )
    if pos:
        assert t.pos_enu_m == pytest.approx([2.0, 1.0, 3.0], abs=1e-6)
    assert t.timed_out_by_guid_timeout == (vel or acc)


def test_ardupilot_offset_and_body_frames():
    t = _local(True, 7, 0x09F8, pos=(1.0, 0.0, -1.0))  # LOCAL_OFFSET_NED: relative to the vehicle
    assert t.pos_enu_m == pytest.approx(HERE + [0.0, 1.0, 1.0], abs=1e-6)
    t = _local(True, 8, 0x0DC7, vel=(2.0, 0.0, 0.0), yaw_now=math.pi / 2)  # BODY_NED, nose east
    assert t.vel_enu_m_s == pytest.approx([2.0, 0.0, 0.0], abs=1e-9)
    t = _local(True, 9, 0x09F8, pos=(3.0, 0.0, 0.0), yaw_now=math.pi / 2)  # BODY_OFFSET_NED
    assert t.pos_enu_m == pytest.approx(HERE + [3.0, 0.0, 0.0], abs=1e-6)


@pytest.mark.parametrize(
    "frame,mask,stop",
    [(0, 0x0DC7, True), (12, 0x0DC7, True), (1, 0x0DF8 & ~0x1C0, True), (1, 0x0FFF, True), (1, 0x0200 | 0x0007, True)],
)
def test_ardupilot_refusals(frame, mask, stop):
    t = _local(True, frame, mask)
    assert isinstance(t, Refused) and t.stop == stop


def test_px4_local_ned_per_axis_mask():
    mask = 0x1 | 0x2 | 0x20 | 0x1C0 | 0x400 | 0x800  # vx, vy and z
    t = _local(False, 1, mask, pos=(5, 5, -4.0), vel=(1.0, 2.0, 9.0))
    assert np.isnan(t.pos_enu_m[:2]).all() and t.pos_enu_m[2] == pytest.approx(4.0)
    assert t.vel_enu_m_s[:2] == pytest.approx([2.0, 1.0]) and np.isnan(t.vel_enu_m_s[2])


def test_px4_body_ned_rotates_velocity_and_ignores_position():
    t = _local(False, 8, 0x05C7, pos=(9, 9, 9), vel=(1.0, 0.0, 0.0), yaw_now=math.pi / 2)
    assert np.isnan(t.pos_enu_m).all()
    assert t.vel_enu_m_s == pytest.approx([1.0, 0.0, 0.0], abs=1e-9)


@pytest.mark.parametrize(
    "frame,mask,text",
    [
        (7, 0x0DC7, "coordinate frame 7 unsupported"),
        (9, 0x0DC7, "coordinate frame 9 unsupported"),
        (1, 0x0FFF, "invalid"),
        (1, 0x023F, "force not supported"),
    ],
)
def test_px4_refusals_carry_statustext(frame, mask, text):
    t = _local(False, frame, mask)
    assert isinstance(t, Refused) and text in t.text and not t.stop


@pytest.mark.parametrize(
    "ardupilot,mask,pos,vel,refused",
    [
        (True, 0x0DC7, (0, 0, 0), (999.0, 0, 0), False),  # at the limit of 1,000 m/s
        (True, 0x0DC7, (0, 0, 0), (0, -1001.0, 0), True),
        (True, 0x0DC7, (math.inf, 0, 0), (1, 0, 0), False),  # absurd position, but ignored by the mask
        (True, 0x0DF8, (2e7, 0, 0), (0, 0, 0), True),  # 20,000 km
        (True, 0x0DC7, (0, 0, 0), (0, 0, math.nan), True),  # ArduPilot refuses NaN
        (False, 0x0DC7, (0, 0, 0), (0, 0, math.nan), False),  # PX4 reads NaN as unset
        (False, 0x0DC7, (0, 0, 0), (0, 0, -math.inf), True),
    ],
)
def test_out_of_range_values_in_used_fields_are_refused(ardupilot, mask, pos, vel, refused):
    assert isinstance(_local(ardupilot, 1, mask, pos=pos, vel=vel), Refused) == refused


def test_global_int_relative_alt_and_refusal():
    def geo(lat, lon, alt):
        return np.array([1.0, 2.0, alt - 488.0])

    t = global_int_target(True, 6, 0x0DF8, 47.4, 8.5, 10.0, (0, 0, 0), (0, 0, 0), 0, 0, geo, 488.0, FLAT)
    assert t.pos_enu_m == pytest.approx([1.0, 2.0, 10.0])
    t = global_int_target(False, 5, 0x0DF8, 47.4, 8.5, 498.0, (0, 0, 0), (0, 0, 0), 0, 0, geo, 488.0, FLAT)
    assert t.pos_enu_m[2] == pytest.approx(10.0)
    r = global_int_target(False, 0, 0x0DF8, 47.4, 8.5, 10.0, (0, 0, 0), (0, 0, 0), 0, 0, geo, 488.0, FLAT)
    assert isinstance(r, Refused) and "invalid coordinate frame" in r.text


# ---------------------------------------------------------------- faults


def test_fault_channel_is_reproducible_and_near_its_loss_rate():
    faults = LinkFaults(loss=0.2, latency_s=0.05, jitter_s=0.01)
    a = [FaultChannel(faults, 42).delay_s() for _ in range(1)]
    ch1, ch2, ch3 = FaultChannel(faults, 42), FaultChannel(faults, 42), FaultChannel(faults, 43)
    seq1 = [ch1.delay_s() for _ in range(5000)]
    seq2 = [ch2.delay_s() for _ in range(5000)]
    assert seq1 == seq2 and seq1 != [ch3.delay_s() for _ in range(5000)] and a
    lost = sum(d is None for d in seq1) / len(seq1)
    assert lost == pytest.approx(0.2, abs=0.02)
    delays = [d for d in seq1 if d is not None]
    assert min(delays) >= 0.04 - 1e-12 and max(delays) <= 0.06 + 1e-12
    assert np.mean(delays) == pytest.approx(0.05, abs=0.001)


def test_fault_option_parsing():
    assert parse_directional("0.1", "--loss") == (0.1, 0.1)
    assert parse_directional("up=0.1,down=0.05", "--loss") == (0.1, 0.05)
    up, down = link_faults("down=0.5", "up=20", None)
    assert (up.loss, down.loss, up.latency_s, down.latency_s) == (0.0, 0.5, 0.02, 0.0)
    with pytest.raises(FaultSpecError, match="--loss"):
        link_faults("sideways=0.1", None, None)
    with pytest.raises(FaultSpecError, match="<= 1"):
        link_faults("1.5", None, None)
    with pytest.raises(FaultSpecError, match="--outage"):
        parse_outage("1:5")
    with pytest.raises(FaultSpecError, match="after"):
        parse_outage("1:5:4")
    out = parse_outage("2:1.5:3")
    assert in_outage([out], 2, 2.0) and not in_outage([out], 2, 3.0) and not in_outage([out], 1, 2.0)
    assert parse_failure("3:12.5") == (3, 12.5)
    with pytest.raises(FaultSpecError, match="--fail"):
        parse_failure("x")


# ---------------------------------------------------------------- world


def _world(pos, vel=None, obstacles=()):
    pos = np.array(pos, dtype=float)
    return World(
        pos,
        np.zeros_like(pos) if vel is None else np.array(vel, dtype=float),
        VehicleLimits(),
        [f"v{i}" for i in range(len(pos))],
        obstacles,
        0.5,
    )


def test_two_vehicles_flown_into_each_other_count_one_collision():
    w = _world([[0, 0, 10], [20, 0, 10], [0, 50, 10]])
    w.tgt_vel[:] = np.nan
    w.tgt_pos[:] = np.nan
    w.tgt_vel[0], w.tgt_vel[1], w.tgt_vel[2] = (2, 0, 0), (-2, 0, 0), (0, 0, 0)
    for _ in range(400):
        w.step(0.02)
    events = [e for e in w.log.events if e["kind"] == "vehicle"]
    assert len(events) == 1 and {events[0]["a"], events[0]["b"]} == {"v0", "v1"}
    assert w.log.min_separation_m < 1.0


def test_obstacle_collision_and_clearance():
    w = _world([[0, 0, 10]], obstacles=(Obstacle((10.0, 0.0), 3.0),))
    assert w.log.min_obstacle_clearance_m == pytest.approx(7.0)
    w.go_to(0, (20.0, 0.0, 10.0))
    for _ in range(1000):
        w.step(0.02)
    assert [e["b"] for e in w.log.events] == ["obstacle0"]
    assert w.log.min_obstacle_clearance_m < 0


def test_no_collision_when_passing_apart_and_ground_contact():
    w = _world([[0, 0, 10], [0, 5, 10]])
    w.tgt_pos[:] = np.nan
    w.tgt_vel[:] = (0, 0, -3.0)
    touchdowns = 0
    for _ in range(600):
        touchdowns += int(w.step(0.02)["touchdown"].sum())
    assert w.log.events == [] and w.log.min_separation_m == pytest.approx(5.0)
    assert (w.pos[:, 2] == 0).all() and touchdowns == 2 and not w.flying.any()  # the land detector
    w.land(0)
    for _ in range(50):
        touchdowns += int(w.step(0.02)["touchdown"].sum())
    assert touchdowns == 2 and (w.pos[:, 2] == 0).all()  # on the ground already: no second touchdown


def test_landing_and_brake():
    w = _world([[0, 0, 3.0]], vel=[[4.0, 0, 0]])
    w.brake(0)
    done = False
    for _ in range(200):
        done |= bool(w.step(0.02)["brake_done"][0])
    assert done and np.linalg.norm(w.vel[0]) < 0.05
    stop_x = w.pos[0, 0]
    for _ in range(100):
        w.step(0.02)
    assert w.pos[0, 0] == pytest.approx(stop_x, abs=0.05)


# ---------------------------------------------------------------- streams and frames


def test_stream_slots_defaults_and_intervals():
    ap, px = s.StreamTable("ardupilot"), s.StreamTable("px4")
    assert ap.add_slots([0, 1, 2], 0.0) == 0 and px.add_slots([0, 1, 2], 0.0) == 0
    assert ap.add_slots([1], 0.0) == 3 and list(ap.vehicle) == [0, 1, 2, 1]  # a second link to vehicle 1
    assert (
        math.isinf(ap.interval_s[MsgId.GLOBAL_POSITION_INT][0]) and px.interval_s[MsgId.GLOBAL_POSITION_INT][0] == 0.1
    )
    assert ap.interval_us(0, MsgId.HEARTBEAT) == 1_000_000 and ap.interval_us(0, MsgId.LOCAL_POSITION_NED) == -1
    assert ap.set_interval(1, MsgId.GLOBAL_POSITION_INT, 0.05, 0.0)
    assert not ap.set_interval(1, 9999, 0.05, 0.0)
    counts = Counter()
    t = 0.0
    for _ in range(99):  # 1.98 s at 50 Hz
        t += 0.02
        for mid, slots in ap.due(t).items():
            counts.update((mid, int(k)) for k in slots)
    assert counts[(MsgId.GLOBAL_POSITION_INT, 1)] == pytest.approx(40, abs=1)
    assert counts[(MsgId.GLOBAL_POSITION_INT, 3)] == 0  # the other link to the same vehicle did not ask
    assert counts[(MsgId.GLOBAL_POSITION_INT, 0)] == 0 and counts[(MsgId.HEARTBEAT, 0)] == 2
    ap.set_interval(1, MsgId.GLOBAL_POSITION_INT, None, t)  # default: off again for ArduPilot
    assert ap.interval_us(1, MsgId.GLOBAL_POSITION_INT) == -1
    ap.free(3)
    assert ap.interval_us(3, MsgId.HEARTBEAT) == -1
    assert set(s.DATA_STREAMS[6]) == {MsgId.GLOBAL_POSITION_INT, MsgId.LOCAL_POSITION_NED}


def test_local_frame_about_a_distant_origin():
    frame = LocalFrame(np.array([500.0, -300.0, 0.0]), ORIGIN)
    assert frame.to_local_enu(np.array([[500.0, -300.0, 0.0]]))[0] == pytest.approx([0, 0, 0], abs=1e-6)
    p = np.array([[520.0, -290.0, 10.0]])
    local = frame.to_local_enu(p)[0]
    assert local == pytest.approx([20.0, 10.0, 10.0], abs=0.01)
    assert frame.to_mission_enu(local) == pytest.approx(p[0], abs=1e-6)
    assert frame.origin.lat_deg < ORIGIN.lat_deg and frame.origin.lon_deg > ORIGIN.lon_deg

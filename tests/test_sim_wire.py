"""The simulator's struct fast paths are byte for byte pymavlink's frames, both ways."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_wire.mavlink_enums import LandedState
from sim_bridge import messages as m
from sim_bridge.faults import LinkFaults
from sim_bridge.link import DECODER, ENCODERS, Link, encode, encoder, pack_payloads
from sim_bridge.personality import PERSONALITIES
from sim_bridge.wire import Frame

I32_MAX, I32_MIN = 2**31 - 1, -(2**31)
NAN = float("nan")


def _pymavlink_pack(msg: m.Msg, seq: int, sysid: int, compid: int = 1) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    return mavlink.mavlink_map[_ids()[msg.name]](**msg.fields).pack(mav)


def _ids() -> dict[str, int]:
    return {cls.msgname: msg_id for msg_id, cls in mavlink.mavlink_map.items()}


def _outgoing() -> list[m.Msg]:
    """Every builder the simulator sends from, at ordinary and edge values."""
    ap, px4 = PERSONALITIES["ardupilot"], PERSONALITIES["px4"]
    return [
        m.heartbeat(ap, "GUIDED", True),
        m.heartbeat(px4, "AUTO.LOITER", False, critical=True),
        m.sys_status(True),
        m.sys_status(False, 0, 100.0),
        m.gps_raw_int(2**63, True, -33.9, 151.2, -12.0, 7.5, -45.0),
        m.gps_raw_int(0, False, 0, 0, 0, 0, 0),
        m.global_position_int(2**32 - 1, 47.397, 8.5456, 488.25, 20.0, (-3.0, 2.5, -0.4), -1.2),
        m.global_position_int(0, 0.0, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0), 0.0),  # all-zero payload: one byte sent
        m.global_position_int(5, 1e9, -1e9, 3e6, -3e6, (1e5, -1e5, NAN), NAN),  # saturated, NaN to 0
        m.local_position_ned(12, (1.5, -2.25, -20.0), (0.1, -0.2, 0.3)),
        m.local_position_ned(13, (NAN, -NAN, 1e38), (-0.0, float("inf"), -float("inf"))),
        m.attitude(1, 0.1, -0.2, 7.0, 0.3),
        m.attitude(2, NAN, NAN, 0.0, NAN),
        m.vfr_hud(4.0, -0.5, 490.0, -1.0, True),
        m.extended_sys_state(LandedState.IN_AIR),
        m.ekf_status_report(True),
        m.command_ack(400, 4, 255, 190),
        m.timesync_reply(2**63 - 1, -(2**63)),
        m.system_time(1_765_000_000_000_000, 123),
        m.message_interval(33, -1),
        m.home_position(9, 47.0, 8.0, 488.0, (1.0, 2.0, 3.0)),  # array field: pymavlink
        m.statustext(4, "hello"),  # text: pymavlink
        m.autopilot_version(ap, 7),  # arrays: pymavlink
        m.param_value("GUID_TIMEOUT", 3.0, 9, 10, 2),  # text: pymavlink
    ]


@pytest.mark.parametrize("msg", _outgoing(), ids=lambda msg: msg.name)
def test_encode_gives_pymavlinks_bytes_and_steps_the_sequence(msg):
    for seq, sysid in ((0, 1), (254, 17), (255, 254)):
        codec = encoder(sysid)
        codec.seq = seq
        assert encode(codec, msg) == _pymavlink_pack(msg, seq, sysid)
        assert codec.seq == (seq + 1) & 0xFF


def test_plain_messages_take_the_fast_path_and_arrays_and_text_do_not():
    fast = {"GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "SYS_STATUS", "HEARTBEAT", "GPS_RAW_INT", "ATTITUDE"}
    assert fast <= ENCODERS.keys()
    assert {"SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT", "HEARTBEAT"} <= DECODER.names
    assert not {"HOME_POSITION", "STATUSTEXT", "AUTOPILOT_VERSION", "PARAM_VALUE"} & ENCODERS.keys()


def test_a_signing_codec_goes_through_pymavlink():
    key = bytes(range(32))
    msg = m.global_position_int(1, 47.0, 8.0, 488.0, 0.0, (0.0, 0.0, 0.0), 0.0)
    codec = encoder(3)
    codec.signing.secret_key, codec.signing.sign_outgoing, codec.signing.timestamp = key, True, 10**12
    frame = encode(codec, msg)
    assert frame[2] == 0x01 and len(frame) == frame[1] + 12 + 13  # signed: flag and 13-byte signature
    ref = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    ref.signing.secret_key, ref.signing.sign_outgoing, ref.signing.timestamp = key, True, 10**12
    assert frame == mavlink.MAVLink_global_position_int_message(**msg.fields).pack(ref)


def test_a_message_with_a_missing_or_unknown_field_is_an_encode_error():
    gpi = m.global_position_int(1, 47.0, 8.0, 488.0, 0.0, (0.0, 0.0, 0.0), 0.0)
    missing = m.Msg(gpi.name, {k: v for k, v in gpi.fields.items() if k != "hdg"})
    with pytest.raises(KeyError):
        encode(encoder(1), missing)
    with pytest.raises(ValueError, match="unknown fields.*'speed'"):
        encode(encoder(1), m.Msg(gpi.name, {**gpi.fields, "speed": 3}))
    with pytest.raises(TypeError):  # pymavlink refuses the same: the link counts both as encode errors
        mavlink.MAVLink_global_position_int_message(**missing.fields)


def _incoming(rng: random.Random) -> list:
    """Setpoints and heartbeats as a GCS sends them: random, edge and all-zero values."""
    floats = [0.0, -0.0, 1.5, -3.25, 1e38, NAN, float("inf")]
    msgs = []
    for k in range(40):
        f = [rng.choice(floats) if k % 3 == 0 else rng.uniform(-1e3, 1e3) for _ in range(11)]
        msgs.append(
            mavlink.MAVLink_set_position_target_local_ned_message(
                rng.randrange(2**32),
                rng.randrange(256),
                rng.randrange(256),
                rng.randrange(256),
                rng.randrange(2**16),
                *f,
            )
        )
        lat, lon = rng.choice([(I32_MAX, I32_MIN), (-473_977_420, 85_455_940), (0, 0)])
        msgs.append(
            mavlink.MAVLink_set_position_target_global_int_message(
                rng.randrange(2**32), rng.randrange(256), 1, 6, rng.randrange(2**16), lat, lon, *f[:9]
            )
        )
        msgs.append(mavlink.MAVLink_heartbeat_message(6, 8, rng.randrange(256), rng.randrange(2**32), 4, 3))
    msgs.append(mavlink.MAVLink_set_position_target_local_ned_message(0, 0, 0, 0, 0, *[0.0] * 11))  # 1-byte payload
    msgs.append(mavlink.MAVLink_command_long_message(1, 1, 511, 0, 33, 50000.0, NAN, 0, 0, 0, -1.0))
    return msgs


def _same(a, b) -> bool:
    return a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b))


def test_decode_gives_pymavlinks_fields():
    rng = random.Random(10)
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    parser = mavlink.MAVLink(None)
    for msg in _incoming(rng):
        data = msg.pack(gcs)
        gcs.seq = (gcs.seq + 1) & 0xFF
        ref = parser.parse_char(data)
        got = DECODER.decode(data)
        assert isinstance(got, Frame), msg.get_type()
        assert got.get_type() == ref.get_type()
        assert (got.get_srcSystem(), got.get_srcComponent()) == (255, 190)
        assert got.get_msgbuf() == bytes(ref.get_msgbuf())
        for name in ref.get_fieldnames():
            assert _same(getattr(got, name), getattr(ref, name)), (ref.get_type(), name)


def _frame(msg, key: bytes | None = None) -> bytes:
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    if key is not None:
        gcs.signing.secret_key, gcs.signing.sign_outgoing, gcs.signing.timestamp = key, True, 10**12
    return msg.pack(gcs)


def test_what_is_not_one_plain_frame_is_left_to_pymavlink():
    hb = _frame(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
    bad_crc = hb[:-1] + bytes([hb[-1] ^ 0xFF])
    text = _frame(mavlink.MAVLink_statustext_message(4, b"hi"))
    for data in (
        hb + hb,  # two frames (decode_all takes them)
        hb[:-1],  # truncated
        bad_crc,
        _frame(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), key=bytes(32)),  # signed
        hb[:7] + b"\xff\xff\xff" + hb[10:],  # unknown message id
        text,  # text field
        b"\xfe" + hb[1:],  # not MAVLink 2
        b"",
    ):
        assert DECODER.decode(data) is None


def test_the_link_delivers_fast_and_general_frames_alike():
    link = Link(LinkFaults(), LinkFaults(), 0)
    try:
        ep = link.open(0, [0], 1)
        sp = mavlink.MAVLink_set_position_target_local_ned_message(5, 1, 1, 1, 0xDC7, *[0.0] * 3, 3.0, *[0.0] * 7)
        out: list = []
        link._deliver(ep, ("127.0.0.1", 9), _frame(sp), out)
        link._deliver(ep, ("127.0.0.1", 9), _frame(sp) * 2, out)  # two frames back to back: split, fast
        link._deliver(ep, ("127.0.0.1", 9), _frame(sp) + _frame(sp)[:-1], out)  # a cut one: pymavlink's parser
        signed = _frame(sp, key=bytes(32))
        link._deliver(ep, ("127.0.0.1", 9), _frame(sp) + signed, out)  # a signed one: that frame to pymavlink
        link._deliver(ep, ("127.0.0.1", 9), b"\xfd\x00garbage", out)
        assert [type(msg).__name__ for _, _, msg in out] == [
            *["Frame"] * 3,
            "MAVLink_set_position_target_local_ned_message",
            "Frame",
            "MAVLink_set_position_target_local_ned_message",
        ]
        assert all(msg.vx == 3.0 and msg.type_mask == 0xDC7 for _, _, msg in out)
        assert [msg.get_msgbuf() for _, _, msg in out[1:3]] == [_frame(sp)] * 2  # each frame its own bytes
        assert bytes(out[5][2].get_msgbuf()) == signed
        assert link.counters["messages_in"] == 6
        assert link.counters["truncated"] + link.counters["bad_data"] >= 1  # the garbage, counted by pymavlink
    finally:
        link.close()


def test_global_position_ints_are_the_scalar_builders_fields():
    rng = np.random.default_rng(3)
    n = 64
    lat, lon = rng.uniform(-90, 90, n), rng.uniform(-180, 180, n)
    alt, rel = rng.uniform(-500, 9000, n), rng.uniform(-100, 400, n)
    vel, yaw = rng.uniform(-40, 40, (n, 3)), rng.uniform(-10, 10, n)
    edges = {  # saturation, NaN and infinities to 0, halves rounded to even, headings at 0 / 360
        0: (1e9, -1e9, 3e6, -3e6, (400.0, -400.0, NAN), NAN),
        1: (NAN, float("inf"), -float("inf"), NAN, (float("inf"), 0.0, -0.0), float("inf")),
        2: (2.5e-7, -2.5e-7, 0.0005, -0.0015, (0.005, -0.015, 0.025), -1e-12),
        3: (0.0, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0), 2 * math.pi),
    }
    for k, (la, lo, al, re, v, y) in edges.items():
        lat[k], lon[k], alt[k], rel[k], vel[k], yaw[k] = la, lo, al, re, v, y
    boot = rng.integers(0, 2**32, n).tolist()
    many = m.global_position_ints(boot, lat, lon, alt, rel, vel, yaw)
    for k, msg in enumerate(many):
        one = m.global_position_int(boot[k], lat[k], lon[k], alt[k], rel[k], tuple(vel[k]), yaw[k])
        assert msg == one, k
        assert all(type(x) is int for x in msg.fields.values())  # struct packs them as pymavlink does
    packed = m.global_position_ints(boot, lat, lon, alt, rel, vel, yaw, pack_payloads)
    for k, (msg, fast) in enumerate(zip(many, packed)):  # all at once: pymavlink's frame of the same fields
        assert fast.fields is None and fast.payload is not None
        for seq, sysid in ((0, 1), (255, 254)):
            codec = encoder(sysid)
            codec.seq = seq
            assert encode(codec, fast) == _pymavlink_pack(msg, seq, sysid), k


def test_a_packed_payload_is_never_signed():
    (fast,) = m.global_position_ints([1], *np.zeros((4, 1)), np.zeros((1, 3)), np.zeros(1), pack_payloads)
    codec = encoder(3)
    codec.signing.secret_key, codec.signing.sign_outgoing = bytes(range(32)), True
    with pytest.raises(ValueError, match="unsigned only"):  # the link counts it as an encode error
        encode(codec, fast)

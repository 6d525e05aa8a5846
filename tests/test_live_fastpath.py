"""The fast paths of the hot messages are byte for byte pymavlink's frames, both ways."""

from __future__ import annotations

import random
import socket

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.live import messages
from companion.live.codec import FAST_DECODER, SETPOINT_ENCODER, Link, LinkSigning, _layout, _plain
from companion.live.codec import _packed as packed_setpoints
from mavlink_wire.mavframe import FrameDecoder, FrameEncoder


def _gpi(rng: random.Random, zeros: bool = False) -> dict:
    fields = {
        "time_boot_ms": rng.randrange(2**32),
        "lat": rng.randrange(-900_000_000, 900_000_000),
        "lon": rng.randrange(-1_800_000_000, 1_800_000_000),
        "alt": rng.randrange(-(10**6), 10**7),
        "relative_alt": rng.randrange(-(10**6), 10**6),
        "vx": rng.randrange(-3000, 3000),
        "vy": rng.randrange(-3000, 3000),
        "vz": rng.randrange(-300, 300),
        "hdg": rng.randrange(36000),
    }
    if zeros:  # MAVLink 2 drops the trailing zero bytes of the payload
        fields.update(vy=0, vz=0, hdg=0)
    return fields


def _packed(fields: dict, seq: int = 7, sysid: int = 3, key: bytes | None = None) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    mav.seq = seq
    if key is not None:
        mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = key, True, 10**12
    return mavlink.MAVLink_global_position_int_message(**fields).pack(mav)


def _parsed(frame: bytes):
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    return parser.parse_buffer(frame)


@pytest.mark.parametrize("zeros", [False, True])
def test_position_frames_decode_to_pymavlinks_fields(zeros):
    rng = random.Random(4)
    for k in range(200):
        fields = _gpi(rng, zeros)
        frame = _packed(fields, seq=k % 256, sysid=1 + k % 254)
        name, sysid, compid, got = FAST_DECODER.decode(frame)
        (msg,) = _parsed(frame)
        assert name == "GLOBAL_POSITION_INT"
        assert (sysid, compid) == (msg.get_srcSystem(), msg.get_srcComponent()) == (1 + k % 254, 1)
        assert got == {name: getattr(msg, name) for name in msg.get_fieldnames()} == fields


def test_signed_position_frames_are_taken_too_and_the_signature_left_to_the_caller():
    fields = _gpi(random.Random(1))
    frame = _packed(fields, key=bytes(range(32)))
    assert frame[2] & 1 and FAST_DECODER.decode(frame)[3] == fields


_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}


def test_every_plain_message_decodes_to_pymavlinks_fields():
    """Each message without arrays or text, random values (and often zeros at the end, which
    MAVLink 2 drops): the fast decoder gives pymavlink's name, ids and fields."""
    rng = random.Random(7)
    plain = [cls for cls in mavlink.mavlink_map.values() if _plain(cls)]
    assert len(plain) > 100 and {"HEARTBEAT", "SYS_STATUS", "COMMAND_ACK", "GPS_RAW_INT"} <= {c.msgname for c in plain}
    for cls in plain:
        for k in range(3):
            values = {}
            for name, kind in zip(cls.fieldnames, cls.fieldtypes):
                if kind in ("float", "double"):
                    values[name] = float(round(rng.uniform(-1e4, 1e4), 2)) if k < 2 else 0.0
                else:
                    lo, hi = _RANGES[kind]
                    values[name] = rng.randint(lo, hi) if k < 2 else 0
            frame = cls(**values).pack(mavlink.MAVLink(None, srcSystem=5, srcComponent=1))
            (msg,) = _parsed(frame)
            assert FAST_DECODER.decode(frame) == (msg.get_type(), 5, 1, {n: getattr(msg, n) for n in cls.fieldnames})


def test_anything_but_one_good_plain_frame_goes_to_the_parser():
    fields = _gpi(random.Random(2))
    frame = _packed(fields)
    bad_crc = frame[:-1] + bytes([frame[-1] ^ 0xFF])
    text = mavlink.MAVLink_statustext_message(6, b"PreArm: no GPS").pack(mavlink.MAVLink(None, 1, 1))
    mavlink1 = mavlink.MAVLink_global_position_int_message(**fields).pack(
        mavlink.MAVLink(None, 3, 1), force_mavlink1=True
    )
    unknown_id = frame[:7] + b"\xff\xff\x00" + frame[10:]
    for data in (
        bad_crc,
        frame + frame,
        frame[:-3],
        text,
        mavlink1,
        unknown_id,
        b"",
        b"\xfd" * 12,
        frame[:2] + b"\x04" + frame[3:],
    ):  # an unknown incompatibility flag
        assert FAST_DECODER.decode(data) is None, data.hex()


def test_setpoint_frames_are_pymavlinks_bytes():
    rng = random.Random(3)
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    for with_acc in (False, True):
        rows = 200
        vel = [[rng.uniform(-8, 8) for _ in range(3)] if k % 7 else [0.0, 0.0, 0.0] for k in range(rows)]
        acc = [[rng.uniform(-3, 3) for _ in range(3)] if k % 5 else [0.0, -0.0, 1e-30] for k in range(rows)]
        sysids = [1 + k % 254 for k in range(rows)]
        batch = messages.velocity_setpoints(sysids, 1, rng.randrange(2**32), vel, acc if with_acc else None)
        payloads = packed_setpoints(batch).payloads  # every row at once, as Link.send_setpoints sends them
        for k in range(rows):
            out = batch.outgoing(k)
            mav.seq = k % 256
            expected = mavlink.MAVLink_set_position_target_local_ned_message(**out.fields).pack(mav)
            row = tuple(out.fields[name] for name in SETPOINT_ENCODER.layout.fieldnames)
            assert SETPOINT_ENCODER.encode(row, k % 256, 255, 190) == expected
            assert SETPOINT_ENCODER.frame(payloads[k], k % 256, 255, 190) == expected


def test_payloads_at_once_drop_trailing_zero_bytes_as_pymavlink_does():
    encoder = FrameEncoder(_layout(mavlink.MAVLink_global_position_int_message))
    rng = random.Random(8)
    fields = [_gpi(rng, zeros=k % 2 == 0) for k in range(20)]
    columns = {name: [f[name] for f in fields] for name in encoder.layout.fieldnames}
    frames = [encoder.frame(p, 7, 3, 1) for p in encoder.payloads(columns, len(fields))]
    assert frames == [_packed(f) for f in fields] and min(f[1] for f in frames) < 28


def test_payloads_at_once_refuse_a_layout_with_arrays():
    with pytest.raises(ValueError, match="HOME_POSITION: format"):
        FrameEncoder(_layout(mavlink.MAVLink_home_position_message)).payloads({}, 1)


def test_the_encoder_drops_trailing_zero_bytes_as_pymavlink_does():
    encoder = FrameEncoder(_layout(mavlink.MAVLink_global_position_int_message))
    decoder = FrameDecoder([_layout(mavlink.MAVLink_global_position_int_message)])
    fields = _gpi(random.Random(5), zeros=True)
    frame = encoder.encode(tuple(fields[n] for n in encoder.layout.fieldnames), 7, 3, 1)
    assert frame == _packed(fields) and frame[1] < 28 and decoder.decode(frame)[3] == fields


def _udp_pair(**link_kw) -> tuple[Link, socket.socket]:
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(5.0)
    return Link(f"udpout:127.0.0.1:{peer.getsockname()[1]}", **link_kw), peer


def _frames(sock: socket.socket, n: int) -> list[bytes]:
    return [sock.recvfrom(4096)[0] for _ in range(n)]


def test_a_links_setpoints_share_the_sequence_of_its_other_messages():
    link, peer = _udp_pair()
    try:
        link.send(messages.heartbeat_gcs())
        batch = messages.velocity_setpoints([1, 2, 3], 1, 1000, [[1, 2, 3], [4, 5, 6], [0, 0, 0]])
        link.send_setpoints(batch, [0, 1, 2], [None] * 3)
        link.send(messages.heartbeat_gcs())
        datagrams = _frames(peer, 3)  # the three setpoints to the one peer in one datagram
        parsed = [m for f in datagrams for m in _parsed(f)]
    finally:
        link.close()
        peer.close()
    assert [len(_parsed(f)) for f in datagrams] == [1, 3, 1]
    assert [m.get_seq() for m in parsed] == [0, 1, 2, 3, 4] and link.counters["sent"] == 5
    sp = parsed[1:4]
    assert [m.target_system for m in sp] == [1, 2, 3] and (sp[1].vx, sp[1].vy, sp[1].vz) == (4.0, 5.0, 6.0)
    assert all(m.type_mask == messages.TYPE_MASK_VELOCITY for m in sp)


def test_a_signing_link_signs_its_setpoints():
    key = bytes(range(32))
    link, peer = _udp_pair(sign=LinkSigning(key))
    try:
        batch = messages.velocity_setpoints([4], 1, 5, [[1, 0, 0]], [[0.5, 0, 0]])
        link.send_setpoints(batch, [0], [None])
        (frame,) = _frames(peer, 1)
    finally:
        link.close()
        peer.close()
    from mavlink_wire.signing import is_signed, signature_ok

    assert is_signed(frame) and signature_ok(key, frame) and _parsed(frame)[0].afx == 0.5


def test_a_link_decodes_a_position_datagram_as_the_parser_would():
    link, peer = _udp_pair()
    fields = _gpi(random.Random(6))
    try:
        link.send(messages.heartbeat_gcs())  # so the link has a peer to hear
        _frames(peer, 1)
        frame = _packed(fields, sysid=9)
        peer.sendto(frame, ("127.0.0.1", link.transport.sock.getsockname()[1]))
        msgs = []
        while not msgs:
            msgs = link.receive()
    finally:
        link.close()
        peer.close()
    (msg,) = msgs
    assert (msg.type, msg.sysid, msg.compid, msg.raw, msg.signed) == ("GLOBAL_POSITION_INT", 9, 1, frame, False)
    assert msg.fields == fields and msg.lat == fields["lat"] and link.counters["received"] == 1


def test_a_datagram_of_several_frames_splits_into_pymavlinks_messages():
    """Frames back to back (ArduPilot SITL's serial buffer over UDP, a shared port's packed
    tick): each plain one decoded as the parser decodes it, with its own bytes, signed ones
    included; a frame the fast path does not take (text, a bad CRC) is left alone for the
    parser; what is not whole MAVLink 2 frames goes to the parser whole."""
    rng = random.Random(8)
    key = bytes(range(32))
    hb = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mavlink.MAVLink(None, 4, 1))
    frames = [_packed(_gpi(rng, zeros=k % 3 == 0), seq=k, sysid=1 + k) for k in range(30)]
    frames[5] = _packed(_gpi(rng), sysid=6, key=key)  # signed (the link checks it)
    frames[9] = hb
    data = b"".join(frames)
    got = FAST_DECODER.frames(data)
    assert [raw for raw, _ in got] == frames
    for (_, (name, sysid, compid, names, values)), msg in zip(got, _parsed(data)):
        assert (name, sysid, compid) == (msg.get_type(), msg.get_srcSystem(), msg.get_srcComponent())
        assert dict(zip(names, values)) == {n: getattr(msg, n) for n in msg.get_fieldnames()}
    text = mavlink.MAVLink_statustext_message(6, b"PreArm: no GPS").pack(mavlink.MAVLink(None, 1, 1))
    bad_crc = frames[1][:-1] + bytes([frames[1][-1] ^ 0xFF])
    for mixed in (frames[0] + text + frames[2], frames[0] + bad_crc):
        got = FAST_DECODER.frames(mixed)
        assert b"".join(raw for raw, _ in got) == mixed and [one is None for _, one in got][:2] == [False, True]
    mavlink1 = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(
        mavlink.MAVLink(None, 4, 1), force_mavlink1=True
    )
    for bad in (
        data[:-1],  # the last frame cut
        data + b"\x00",  # a byte after the last frame
        frames[0] + mavlink1,
        frames[0] + frames[0][:5],  # a header cut
        b"",
    ):
        assert FAST_DECODER.frames(bad) is None, bad[-16:].hex()


def _tlog_frames(path) -> list[bytes]:
    """The packets of a tlog (8-byte stamp + one MAVLink 2 frame each, unsigned)."""
    data, out, i = path.read_bytes(), [], 0
    while i < len(data):
        size = 12 + data[i + 9]
        out.append(data[i + 8 : i + 8 + size])
        i += 8 + size
    return out


def test_a_link_takes_a_packed_datagram_as_its_frames_each_logged(tmp_path):
    """20 positions and a STATUSTEXT (which the fast path leaves to pymavlink) in one
    datagram: 21 messages in order, each with its own bytes, each a record of the tlog."""
    from companion.live.codec import Tlog

    tlog = Tlog(tmp_path / "t.tlog")
    link, peer = _udp_pair(tlog=tlog)
    rng = random.Random(9)
    frames = [_packed(_gpi(rng), sysid=1 + k) for k in range(20)]
    frames.insert(7, mavlink.MAVLink_statustext_message(6, b"PreArm: no GPS").pack(mavlink.MAVLink(None, 30, 1)))
    try:
        link.send(messages.heartbeat_gcs())  # so the link has a peer to hear
        _frames(peer, 1)
        peer.sendto(b"".join(frames), ("127.0.0.1", link.transport.sock.getsockname()[1]))
        msgs = []
        while not msgs:
            msgs = link.receive()
    finally:
        link.close()
        peer.close()
        tlog.close()
    assert [m.raw for m in msgs] == frames and msgs[7].type == "STATUSTEXT" and msgs[7].text == "PreArm: no GPS"
    assert [m.sysid for m in msgs] == [1 + k for k in range(7)] + [30] + [1 + k for k in range(7, 20)]
    assert len({m.rx_wall_s for m in msgs}) == 1 and link.counters["received"] == 21
    assert _tlog_frames(tmp_path / "t.tlog")[1:] == frames  # after the heartbeat sent


def _sent_to_one_peer(link: Link, peer: socket.socket, batch) -> list[bytes]:
    """Every row of ``batch`` sent to the link's one peer; the datagrams that peer received,
    read until they hold as many frames as the batch has rows."""
    n = len(batch)
    link.send_setpoints(batch, list(range(n)), [None] * n)
    datagrams: list[bytes] = []
    while sum(len(_parsed(d)) for d in datagrams) < n:
        datagrams += _frames(peer, 1)
    return datagrams


def test_setpoints_to_one_peer_go_in_datagrams_of_whole_frames_under_the_limit(tmp_path):
    """A network's shared port: 40 vehicles behind one peer get their tick in a few datagrams,
    each whole frames of at most SETPOINT_WRITE_BYTES, in row order; the frames are the ones
    sent one by one would be (ids, sequence), and the tlog has each frame."""
    from companion.live.codec import SETPOINT_WRITE_BYTES, Tlog

    tlog = Tlog(tmp_path / "t.tlog")
    link, peer = _udp_pair(tlog=tlog)
    try:
        n = 40
        batch = messages.velocity_setpoints(list(range(1, n + 1)), 1, 1000, [[k, -k, 0.5] for k in range(n)])
        datagrams = _sent_to_one_peer(link, peer, batch)
    finally:
        link.close()
        peer.close()
        tlog.close()
    assert _tlog_frames(tmp_path / "t.tlog") == [bytes(m.get_msgbuf()) for d in datagrams for m in _parsed(d)]
    frame_len = len(SETPOINT_ENCODER.frame(packed_setpoints(batch).payloads[1], 0, 255, 190))
    assert all(len(d) <= SETPOINT_WRITE_BYTES for d in datagrams)
    assert len(datagrams) == -(-n // (SETPOINT_WRITE_BYTES // frame_len))  # as full as the limit allows
    parsed = [m for d in datagrams for m in _parsed(d)]
    assert [m.target_system for m in parsed] == list(range(1, n + 1))
    assert [m.get_seq() for m in parsed] == list(range(n)) and [m.vx for m in parsed] == [float(k) for k in range(n)]
    assert link.counters["sent"] == n


def test_a_failed_write_of_packed_setpoints_counts_and_logs_none_of_them(tmp_path):
    """A datagram that does not go out (the peer's port unreachable is reported on a later
    send; here a transport that refuses) leaves `sent` and the tlog without its frames."""
    from companion.live.codec import Tlog

    tlog = Tlog(tmp_path / "t.tlog")
    link, peer = _udp_pair(tlog=tlog)
    try:
        link.transport.write = lambda data, peer=None: 0
        batch = messages.velocity_setpoints([1, 2, 3], 1, 1000, [[1, 0, 0]] * 3)
        link.send_setpoints(batch, [0, 1, 2], [None] * 3)
    finally:
        link.close()
        peer.close()
        tlog.close()
    assert link.counters["sent"] == 0 and _tlog_frames(tmp_path / "t.tlog") == []


def test_signed_setpoints_to_one_peer_are_packed_each_signed():
    key = bytes(range(32))
    link, peer = _udp_pair(sign=LinkSigning(key))
    try:
        n = 12
        batch = messages.velocity_setpoints(list(range(1, n + 1)), 1, 5, [[1, 0, 0]] * n, [[0.5, 0, 0]] * n)
        datagrams = _sent_to_one_peer(link, peer, batch)
    finally:
        link.close()
        peer.close()
    from companion.live.codec import SETPOINT_WRITE_BYTES
    from mavlink_wire.signing import signature_ok

    parsed = [m for d in datagrams for m in _parsed(d)]
    assert len(datagrams) > 1 and all(len(d) <= SETPOINT_WRITE_BYTES for d in datagrams)
    assert [m.target_system for m in parsed] == list(range(1, n + 1))
    assert all(signature_ok(key, bytes(m.get_msgbuf())) for m in parsed)


def test_pack_frames_keeps_order_and_fills_each_run_to_the_limit():
    from mavlink_wire.mavframe import pack_frames

    frames = [bytes([k]) * size for k, size in enumerate([40, 40, 20, 100, 10, 10, 10])]
    assert pack_frames(frames, 100) == [frames[0:3], frames[3:4], frames[4:7]]
    assert pack_frames([b"x" * 150, b"y"], 100) == [[b"x" * 150], [b"y"]]  # a frame over the limit: alone
    assert pack_frames([], 100) == []

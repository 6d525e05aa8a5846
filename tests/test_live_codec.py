"""Connection strings, links on 127.0.0.1 and the tlog."""

import select
import socket
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.live import messages
from companion.live.codec import Link, Tlog, parse_connection
from companion.live.errors import ConnectionStringError, LinkError
from live_fakes import FakeWall


@pytest.mark.parametrize(
    "text,kind,device,baud",
    [
        ("udpin:0.0.0.0:14540", "udpin", "udpin:0.0.0.0:14540", 115200),
        ("udpout:127.0.0.1:14560", "udpout", "udpout:127.0.0.1:14560", 115200),
        ("udp:127.0.0.1:14550", "udpin", "udpin:127.0.0.1:14550", 115200),
        ("tcp:127.0.0.1:5760", "tcp", "tcp:127.0.0.1:5760", 115200),
        ("tcpin:0.0.0.0:5760", "tcpin", "tcpin:0.0.0.0:5760", 115200),
        ("serial:/dev/ttyUSB0:57600", "serial", "/dev/ttyUSB0", 57600),
        ("serial:/dev/ttyACM0", "serial", "/dev/ttyACM0", 57600),
        ("/dev/ttyAMA0,921600", "serial", "/dev/ttyAMA0", 921600),
    ],
)
def test_good_connection_strings(text, kind, device, baud):
    spec = parse_connection(text)
    assert (spec.kind, spec.device, spec.baud) == (kind, device, baud)


@pytest.mark.parametrize(
    "text,match",
    [
        ("", "expected udpin"),
        ("14550", "expected udpin"),
        ("http://x:1", "expected udpin"),
        ("udpout:127.0.0.1", "udpout needs HOST:PORT"),
        ("tcp:127.0.0.1:0", "port 1-65535"),
        ("tcp:127.0.0.1:70000", "port 1-65535"),
        ("udpin::14550", "udpin needs HOST:PORT"),
        ("serial:", "serial needs a device"),
    ],
)
def test_bad_connection_strings_are_one_line_errors(text, match):
    with pytest.raises(ConnectionStringError, match=match) as info:
        parse_connection(text)
    assert "\n" not in str(info.value) and repr(text) in str(info.value)


def test_tcp_to_closed_port_is_a_link_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(LinkError, match=f"cannot open tcp:127.0.0.1:{port}"):
        Link(f"tcp:127.0.0.1:{port}")


def test_unresolvable_host_is_a_one_line_link_error():
    with pytest.raises(LinkError) as info:
        Link("udpout:no-such-host.invalid:14550")
    assert str(info.value).startswith(
        "cannot open udpout:no-such-host.invalid:14550: host 'no-such-host.invalid' does not resolve"
    )
    assert "\n" not in str(info.value)


def test_udp_link_roundtrip_and_tlog_readable_by_mavutil(tmp_path):
    path = tmp_path / "t.tlog"
    tlog = Tlog(path)
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(2.0)
    link = Link(f"udpout:127.0.0.1:{peer.getsockname()[1]}", tlog)
    try:
        link.send(messages.heartbeat_gcs())
        data, addr = peer.recvfrom(1024)
        (hb,) = mavlink.MAVLink(None).parse_buffer(data)
        assert hb.get_type() == "HEARTBEAT" and hb.get_srcSystem() == 255 and hb.type == 6
        vehicle = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
        two = (
            mavlink.MAVLink_heartbeat_message(2, 3, 129, 4, 4, 3).pack(vehicle)
            + mavlink.MAVLink_global_position_int_message(
                1500, 473977420, 85455940, 498000, 10000, 100, -200, 0, 0
            ).pack(vehicle)
            + b"\xfe\x00garbage"
        )
        peer.sendto(two, addr)
        got = _receive(link, 2)
        assert [m.type for m in got] == ["HEARTBEAT", "GLOBAL_POSITION_INT"]
        assert got[0].sysid == 7 and got[0].custom_mode == 4 and got[1].lat == 473977420
        assert got[1].link == link.url and got[1].peer == peer.getsockname()
    finally:
        link.close()
        tlog.close()
        peer.close()
    assert [m.get_type() for m in _tlog_messages(path)] == ["HEARTBEAT", "HEARTBEAT", "GLOBAL_POSITION_INT"]


def _tlog_messages(path):
    """The messages of a tlog as mavutil reads it back (each with its ``_timestamp``)."""
    log = mavutil.mavlink_connection(str(path))
    out = []
    while (m := log.recv_match()) is not None:
        out.append(m)
    return out


def test_a_backlog_read_at_once_keeps_its_receive_times_in_the_tlog(tmp_path):
    """Datagrams received 0.5 s apart and read in one go (a companion that fell behind) are
    stamped at their receive times, not all at the read's."""
    path = tmp_path / "t.tlog"
    tlog, wall = Tlog(path), FakeWall(5000.0)
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    link = Link(f"udpout:127.0.0.1:{peer.getsockname()[1]}", tlog, wall=wall)
    vehicle = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    packets = [
        mavlink.MAVLink_global_position_int_message(1000 * k, 1, 2, 3, 4, 5, 6, 7, 8).pack(vehicle) for k in range(5)
    ]
    backlog = [(p, ("127.0.0.1", 1), wall.t - 2.0 + 0.5 * k) for k, p in enumerate(packets)]  # the last: now
    link.transport.read = lambda limit: backlog  # type: ignore[method-assign]
    try:
        before = time.time()
        assert len(link.receive()) == 5
        after = time.time()
    finally:
        link.close()
        tlog.close()
        peer.close()
    stamps = [m._timestamp for m in _tlog_messages(path)]
    # the tlog's stamps are whole microseconds rounded down to 4: 10 us covers them; the last
    # was received at the read (the fake wall's now), so it lies between the times around it
    assert [b - a for a, b in zip(stamps, stamps[1:])] == pytest.approx([0.5] * 4, abs=1e-5)
    assert before - 1e-5 <= stamps[-1] <= after


def _vehicle_packet(sysid=3):
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return mavlink.MAVLink_heartbeat_message(2, 12, 129, 6 << 16, 4, 3).pack(mav)


def _receive(link, n=1, timeout_s=5.0):
    """Messages from ``link`` until ``n`` arrived: waits on its socket (select), not on sleeps."""
    got = []
    deadline = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < deadline:
        select.select([link.fileno()], [], [], deadline - time.monotonic())
        got += link.receive()
    return got


def test_udpin_link_answers_the_vehicle_that_sent_to_it():
    from live_procs import free_udp_port

    port = free_udp_port()
    link = Link(f"udpin:127.0.0.1:{port}")
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(2.0)
    try:
        vehicle.sendto(_vehicle_packet(), ("127.0.0.1", port))
        (hb,) = _receive(link)
        assert hb.sysid == 3 and hb.autopilot == 12 and hb.peer == vehicle.getsockname()
        link.send(messages.arm(3))
        data, _ = vehicle.recvfrom(1024)
        (cmd,) = mavlink.MAVLink(None).parse_buffer(data)
        assert cmd.get_type() == "COMMAND_LONG" and cmd.command == 400 and cmd.target_system == 3
    finally:
        link.close()
        vehicle.close()


def test_tcp_link_to_a_listening_autopilot():
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]
    link = Link(f"tcp:127.0.0.1:{port}")
    conn, _ = server.accept()
    conn.settimeout(2.0)
    try:
        conn.sendall(_vehicle_packet(1) + _vehicle_packet(2))
        got = _receive(link, 2)
        assert [m.sysid for m in got] == [1, 2] and got[0].peer is None
        link.send(messages.heartbeat_gcs())
        (hb,) = mavlink.MAVLink(None).parse_buffer(conn.recv(1024))
        assert hb.type == 6 and hb.get_srcSystem() == 255
    finally:
        link.close()
        conn.close()
        server.close()


def _frame_of_unknown_id(msgid: int, sysid: int = 3) -> bytes:
    """A MAVLink 2 frame of a message id the dialect lacks (as PX4 v1.17 sends: 8, 380), its CRC
    computed as the sender would (over a made-up CRC_EXTRA: nobody here knows it)."""
    payload = bytes(range(1, 13))
    header = bytes([0xFD, len(payload), 0, 0, 7, sysid, 1, msgid & 0xFF, (msgid >> 8) & 0xFF, msgid >> 16])
    crc = mavutil.x25crc(header[1:] + payload)
    crc.accumulate(bytes([42]))
    return header + payload + crc.crc.to_bytes(2, "little")


def _through_udpin(data: bytes):
    """``data`` sent in one datagram to a udpin Link: the link, its log lines and what it read."""
    from live_procs import free_udp_port

    port = free_udp_port()
    lines: list[str] = []
    link = Link(f"udpin:127.0.0.1:{port}", log=lines.append)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    try:
        vehicle.sendto(data, ("127.0.0.1", port))
        return link, lines, _receive(link)
    finally:
        link.close()
        vehicle.close()


def _px4_development_frames(sysid: int = 3) -> bytes:
    """CURRENT_MODE (436) and GNSS_INTEGRITY (441), as PX4 v1.17 sends them: messages of the
    development dialect, which ardupilotmega lacks."""
    from pymavlink.dialects.v20 import all as dialect

    mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=1)
    mode = dialect.MAVLink_current_mode_message(0, 0x04030000, 0x04030000)
    integrity = dialect.MAVLink_gnss_integrity_message(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    return mode.pack(mav) + integrity.pack(mav)


def test_px4s_messages_are_decoded_and_the_ids_no_dialect_holds_are_counted_apart_from_bad_frames():
    """PX4 v1.17's CURRENT_MODE and GNSS_INTEGRITY are decoded (companion.live.dialect);
    LINK_NODE_STATUS (8) and TIME_ESTIMATE_TO_TARGET (380), in no pymavlink dialect, are
    counted by id and logged once each: a healthy link counts no bad frame, and the
    heartbeat beside them in the same datagram is read."""
    unknown = b"".join(_frame_of_unknown_id(i) for i in (8, 380, 380))
    link, lines, got = _through_udpin(_px4_development_frames() + unknown + _vehicle_packet())
    assert [m.type for m in got] == ["CURRENT_MODE", "GNSS_INTEGRITY", "HEARTBEAT"]
    assert link.counters["bad"] == 0 and link.counters["unknown_id"] == 3
    assert dict(link.unknown_ids) == {"8": 1, "380": 2}
    assert sum("is not in the dialect" in line for line in lines) == 2


def test_a_flood_of_unknown_ids_keeps_the_table_and_the_log_bounded():
    """Noise, or a forger, can make a frame of any 24-bit id (their CRC cannot be checked): past
    UNKNOWN_IDS_KEPT distinct ids the rest count as "other", and no more lines are logged."""
    from companion.live.codec import UNKNOWN_IDS_KEPT

    flood = b"".join(_frame_of_unknown_id(100_000 + i) for i in range(300))
    link, lines, (hb,) = _through_udpin(flood + _vehicle_packet())
    assert hb.type == "HEARTBEAT"
    assert len(link.unknown_ids) == UNKNOWN_IDS_KEPT + 1 and link.unknown_ids["other"] == 300 - UNKNOWN_IDS_KEPT
    assert sum("is not in the dialect" in line for line in lines) == UNKNOWN_IDS_KEPT

"""The links' own transports on 127.0.0.1: sequence numbers on the wire (checked by an
independent pymavlink peer), errors counted and logged (never printed), TCP reconnection,
a TCP server with several clients, serial through a pseudo-terminal."""

from __future__ import annotations

import os
import select
import socket
import sys
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.live import messages
from companion.live.codec import Link
from companion.live.transport import PEER_TIMEOUT_S, RECONNECT_S
from live_fakes import FakeWall
from live_procs import free_udp_port


def _receive(link, n=1, timeout_s=5.0):
    got = []
    deadline = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < deadline:
        fd = link.fileno()
        select.select([fd] if fd is not None else [], [], [], min(0.05, deadline - time.monotonic()))
        got += link.receive()
    return got


def _vehicle_hb(sysid=1):
    return mavlink.MAVLink_heartbeat_message(2, 3, 129, 4, 4, 3).pack(mavlink.MAVLink(None, sysid, 1))


def _vehicle_frame(sysid: int, k: int) -> bytes:
    """Frame k of a datagram: heartbeats, the third a STATUSTEXT (not the fast path's)."""
    if k < 2:
        return _vehicle_hb(sysid)
    return mavlink.MAVLink_statustext_message(6, b"hello").pack(mavlink.MAVLink(None, sysid, 1))


def test_sequence_numbers_advance_by_one_per_packet_on_the_wire():
    """An independent pymavlink peer (mavutil udpin) sees 600 packets (more than two wraps
    of the 8-bit sequence) with no gap: loopback UDP loses nothing at this rate and size."""
    port = free_udp_port()
    peer = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1)
    link = Link(f"udpout:127.0.0.1:{port}", source_system=255)
    try:
        seqs = []
        for i in range(600):
            link.send(messages.heartbeat_gcs() if i % 2 else messages.arm(1))
            m = peer.recv_match(blocking=True, timeout=2.0)
            assert m is not None, f"packet {i} not received"
            assert (m.get_srcSystem(), m.get_srcComponent()) == (255, 190)
            seqs.append(m.get_seq())
        gaps = sum((b - a) % 256 != 1 for a, b in zip(seqs, seqs[1:]))
        assert seqs[0] == 0 and gaps == 0, seqs[:20]
        assert link.counters["sent"] == 600
    finally:
        link.close()
        peer.close()


def test_each_own_component_has_its_own_sequence():
    port = free_udp_port()
    peer = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1)
    link = Link(f"udpout:127.0.0.1:{port}")
    try:
        for source in [(255, 190), (255, 191), (255, 190), (255, 191), (255, 190)]:
            link.send(messages.heartbeat_gcs(), source=source)
        got = [peer.recv_match(blocking=True, timeout=2.0) for _ in range(5)]
        assert [(m.get_srcComponent(), m.get_seq()) for m in got] == [(190, 0), (191, 0), (190, 1), (191, 1), (190, 2)]
    finally:
        link.close()
        peer.close()


def test_send_errors_are_counted_and_logged_not_printed(capfd):
    logs = []
    link = Link("udpout:127.0.0.1:9", log=logs.append)
    try:
        link.transport.sock.close()  # any send now fails with EBADF
        for _ in range(3):
            link.send(messages.heartbeat_gcs())
        assert link.counters["send_errors"] == 3 and link.counters["sent"] == 0
        assert len(logs) == 3 and "send to 127.0.0.1:9" in logs[0] and "(3 send errors so far)" in logs[2]
    finally:
        link.close()
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_udpout_link_reads_only_its_own_peer():
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.1", 0))
    logs = []
    link = Link(f"udpout:127.0.0.1:{peer.getsockname()[1]}", log=logs.append)
    try:
        link.send(messages.heartbeat_gcs())
        _, addr = peer.recvfrom(1024)
        stranger.sendto(_vehicle_hb(9), addr)
        peer.sendto(_vehicle_hb(1), addr)
        (m,) = _receive(link)
        assert m.sysid == 1 and link.counters["foreign_datagrams"] == 1 and "ignored" in logs[0]
    finally:
        link.close()
        peer.close()
        stranger.close()


# the kernel's stamp turned into wall time: both clocks read once, back to back (microseconds);
# CLOCK_REALTIME slewed by NTP drifts at most 500 ppm from CLOCK_MONOTONIC (0.25 ms over the
# test); a loopback datagram is stamped inside sendto, which the send times bracket
RX_TOL_S = 0.002


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="kernel receive stamps (SO_TIMESTAMPNS) are Linux's")
@pytest.mark.parametrize("frames", [1, 2, 3], ids=["one-frame", "two-frames", "with-text"])
def test_udp_datagrams_read_late_carry_the_time_the_kernel_received_them(frames):
    """Two datagrams 0.25 s apart, read together 0.25 s after the second: each message's
    rx_wall_s is its own send time, not the read's (several frames in a datagram: each the
    datagram's; the third frame a STATUSTEXT, which pymavlink's parser decodes)."""
    port = free_udp_port()
    link = Link(f"udpin:127.0.0.1:{port}")
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sent = []
        for sysid in (1, 2):
            before = time.monotonic()
            tx.sendto(b"".join(_vehicle_frame(sysid + 10 * k, k) for k in range(frames)), ("127.0.0.1", port))
            sent.append((before, time.monotonic()))
            time.sleep(0.25)  # the companion busy elsewhere: this sleep is the backlog under test, no synchronisation
        assert select.select([link.fileno()], [], [], 2.0)[0]  # both arrived long ago
        read_at = time.monotonic()
        got = link.receive()
        assert sorted(m.sysid for m in got) == sorted(s + 10 * k for s in (1, 2) for k in range(frames))
        for m in got:
            before, after = sent[(m.sysid % 10) - 1]
            assert before - RX_TOL_S <= m.rx_wall_s <= after + RX_TOL_S
        assert read_at - min(m.rx_wall_s for m in got) >= 0.5 - RX_TOL_S
    finally:
        link.close()
        tx.close()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="kernel receive stamps (SO_TIMESTAMPNS) are Linux's")
def test_udp_receive_times_are_on_the_links_own_wall_clock():
    """A fake wall clock (a test's, standing still at 1000): a datagram received 0.3 s
    before the read is stamped 0.3 s before 1000, its age, whatever the clocks' epochs."""
    port = free_udp_port()
    link = Link(f"udpin:127.0.0.1:{port}", wall=FakeWall(1000.0))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        before = time.monotonic()
        tx.sendto(_vehicle_hb(1), ("127.0.0.1", port))
        after = time.monotonic()
        time.sleep(0.3)  # the backlog under test, no synchronisation
        assert select.select([link.fileno()], [], [], 2.0)[0]
        read_before = time.monotonic()
        (m,) = link.receive()
        read_after = time.monotonic()
        assert 1000.0 - (read_after - before) - RX_TOL_S <= m.rx_wall_s <= 1000.0 - (read_before - after) + RX_TOL_S
    finally:
        link.close()
        tx.close()


def test_a_control_message_that_is_not_the_receive_stamp_gives_the_reads_time():
    """Ancillary data other than a whole SO_TIMESTAMPNS timespec (another option, a
    truncated one) is no stamp: the datagram gets the read's time, never an error."""
    from companion.live.transport import SO_TIMESTAMPNS, UdpTransport

    class FakeSock:
        def __init__(self, anc) -> None:
            self.queue = [(_vehicle_hb(1), anc, 0, ("127.0.0.1", 5))]

        def recvmsg(self, size, ancbufsize):
            if not self.queue:
                raise BlockingIOError
            return self.queue.pop()

    transport = UdpTransport("udpin", "127.0.0.1", free_udp_port(), lambda what, text: None, wall=FakeWall(1000.0))
    real = transport.sock
    try:
        other = (socket.SOL_SOCKET, SO_TIMESTAMPNS + 1, bytes(16))
        truncated = (socket.SOL_SOCKET, SO_TIMESTAMPNS, bytes(3))
        for anc in ([other], [truncated]):
            transport.sock = FakeSock(anc)
            ((_, _, rx),) = transport.read(8)
            assert rx == 1000.0
    finally:
        real.close()


def test_tcp_client_reconnects_after_the_autopilot_restarts(capfd):
    """EOF is logged (not printed), the link reconnects within RECONNECT_S of the new listener
    and traffic flows both ways again."""
    server = socket.socket()
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]
    logs = []
    link = Link(f"tcp:127.0.0.1:{port}", log=logs.append)
    conn, _ = server.accept()
    try:
        conn.sendall(_vehicle_hb(1))
        assert [m.sysid for m in _receive(link)] == [1]
        conn.close()  # the autopilot goes away
        deadline = time.monotonic() + 5
        while link.counters["disconnects"] == 0 and time.monotonic() < deadline:
            _receive(link, timeout_s=0.05)
        assert any("EOF on tcp 127.0.0.1" in line for line in logs)
        server.settimeout(RECONNECT_S * 3 + 2)  # one attempt per RECONNECT_S; slack for a loaded machine
        while True:
            link.receive()
            r, _, _ = select.select([server], [], [], 0.05)
            if r:
                break
        conn, _ = server.accept()
        while link.counters["reconnects"] == 0:
            link.receive()
        conn.sendall(_vehicle_hb(2)[:5])  # half a frame, then the rest: a stream keeps parser state
        conn.sendall(_vehicle_hb(2)[5:])
        assert [m.sysid for m in _receive(link)] == [2]
        link.send(messages.heartbeat_gcs())
        conn.settimeout(2.0)
        (hb,) = mavlink.MAVLink(None).parse_buffer(conn.recv(1024))
        assert hb.get_srcSystem() == 255
    finally:
        link.close()
        conn.close()
        server.close()
    out, err = capfd.readouterr()
    assert "EOF" not in out + err and "reconnect" not in (out + err).lower()


def test_tcp_server_link_serves_several_clients():
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    link = Link(f"tcpin:127.0.0.1:{port}")
    a, b = socket.create_connection(("127.0.0.1", port)), socket.create_connection(("127.0.0.1", port))
    try:
        a.sendall(_vehicle_hb(1))
        b.sendall(_vehicle_hb(2))
        got = _receive(link, 2)
        assert sorted(m.sysid for m in got) == [1, 2]
        assert all(m.rx_wall_s is None for m in got)  # a stream has no datagram stamps: handled at the read
        by_sysid = {m.sysid: m.peer for m in got}
        assert by_sysid[2] == b.getsockname()
        link.send(messages.arm(2), peer=by_sysid[2])  # to one client
        link.send(messages.heartbeat_gcs())  # to all
        b.settimeout(2.0)
        a.settimeout(2.0)
        types_b = [m.get_type() for m in mavlink.MAVLink(None).parse_buffer(_recv_n(b, 2))]
        types_a = [m.get_type() for m in mavlink.MAVLink(None).parse_buffer(_recv_n(a, 1))]
        assert types_b == ["COMMAND_LONG", "HEARTBEAT"] and types_a == ["HEARTBEAT"]
    finally:
        link.close()
        a.close()
        b.close()


def _recv_n(sock, n):
    """Bytes from a TCP socket until ``n`` whole MAVLink frames have arrived."""
    data = b""
    while True:
        data += sock.recv(4096)
        if len(mavlink.MAVLink(None).parse_buffer(data) or []) >= n:
            return data


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a pseudo-terminal")
def test_serial_link_through_a_pseudo_terminal():
    import tty

    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    link = Link(f"serial:{os.ttyname(slave)}:57600")
    try:
        os.write(master, _vehicle_hb(4))
        assert [m.sysid for m in _receive(link)] == [4]
        link.send(messages.heartbeat_gcs())
        r, _, _ = select.select([master], [], [], 2.0)
        assert r
        (hb,) = mavlink.MAVLink(None).parse_buffer(os.read(master, 1024))
        assert hb.get_srcSystem() == 255 and hb.get_seq() == 0
    finally:
        link.close()
        os.close(master)
        os.close(slave)


def test_a_truncated_datagram_costs_itself_only():
    port = free_udp_port()
    logs = []
    link = Link(f"udpin:127.0.0.1:{port}", log=logs.append)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        frame = _vehicle_hb(5)
        vehicle.sendto(frame + frame[:7], ("127.0.0.1", port))  # a whole frame, then half of one
        vehicle.sendto(_vehicle_hb(6), ("127.0.0.1", port))
        got = _receive(link, 2)
        assert [m.sysid for m in got] == [5, 6] and link.counters["truncated"] == 1
        assert "partial frame" in logs[0]
    finally:
        link.close()
        vehicle.close()


def test_a_udp_read_stops_after_read_bytes_of_packed_datagrams():
    """Packed datagrams (35 frames each) bound a read by bytes, not only by count: a link's
    drain under a backlog stays as short as 512 one-frame datagrams made it."""
    from companion.live.transport import READ_BYTES, UdpTransport

    port = free_udp_port()
    errors: list = []
    rx = UdpTransport("udpin", "127.0.0.1", port, lambda kind, text: errors.append(kind))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        datagram = bytes(1400)
        for _ in range(40):
            tx.sendto(datagram, ("127.0.0.1", port))
        assert select.select([rx.fileno()], [], [], 2.0)[0]
        first = rx.read(512)
        rest = []
        while len(first) + len(rest) < 40 and select.select([rx.fileno()], [], [], 2.0)[0]:
            rest += rx.read(512)
    finally:
        rx.close()
        tx.close()
    assert len(first) == -(-READ_BYTES // 1400) and len(first) + len(rest) == 40 and not errors


def test_a_udpin_peer_silent_for_the_peer_timeout_gets_no_broadcast_and_is_forgotten():
    """Two sources send once; one keeps sending. After PEER_TIMEOUT_S (on the link's clock) the
    silent one (a ground station that went away, or a spoofed source address) gets nothing
    more and is dropped from the peers, so spoofed addresses cannot pile up."""
    port = free_udp_port()
    wall = FakeWall(0.0)
    link = Link(f"udpin:127.0.0.1:{port}", wall=wall)
    a, b = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    try:
        for s in (a, b):
            s.bind(("127.0.0.1", 0))
            s.settimeout(2.0)
            s.sendto(_vehicle_hb(1), ("127.0.0.1", port))
        _receive_n(link, 2)
        wall.advance(PEER_TIMEOUT_S - 1.0)
        a.sendto(_vehicle_hb(1), ("127.0.0.1", port))
        _receive_n(link, 1)
        wall.advance(2.0)  # b silent for PEER_TIMEOUT_S + 1 s, a for 2 s
        link.send(messages.heartbeat_gcs())
        assert a.recvfrom(1024)[0]
        b.settimeout(0.2)
        with pytest.raises(TimeoutError):
            b.recvfrom(1024)
        assert list(link.transport.peers) == [a.getsockname()]
    finally:
        link.close()
        a.close()
        b.close()


def _receive_n(link, n, timeout_s=2.0):
    got = []
    deadline = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < deadline:
        select.select([link.fileno()], [], [], deadline - time.monotonic())
        got += link.receive()
    assert len(got) == n

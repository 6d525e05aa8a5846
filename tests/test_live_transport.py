"""The links' own transports on 127.0.0.1: sequence numbers on the wire (checked by an
independent pymavlink peer), errors counted and logged (never printed), TCP reconnection,
a TCP server with several clients, serial through a pseudo-terminal."""

from __future__ import annotations

import os
import select
import socket
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.live import messages
from companion.live.codec import Link
from companion.live.transport import RECONNECT_S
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

"""Faults and robustness over MAVLink: bad input, loss, latency, outages, failures, collisions, shared port, speedup."""

from __future__ import annotations

import math
import socket
import statistics
import textwrap
import time

import pytest

from sim_bridge.launch import SimProcess
from test_sim_client import ARMED, MavClient

pytestmark = pytest.mark.integration


def _sim(*args: str) -> SimProcess:
    return SimProcess(["--base-port", "0", *args])


def test_garbage_corrupt_and_foreign_commands_are_counted_and_ignored():
    with _sim("--vehicles", "2") as sim:
        cli = MavClient(sim.ports[1])
        cli.wait("HEARTBEAT")
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        raw.sendto(b"\x00\x01 not mavlink at all \xff" * 3, ("127.0.0.1", sim.ports[1]))
        raw.sendto(b"\xfd\x09\x00\x00\x07\xff\xbe\x00\x00\x00garbage", ("127.0.0.1", sim.ports[1]))  # truncated
        frame = bytearray(cli.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(cli.mav))
        frame[-2] ^= 0x55  # corrupt CRC: must not arm
        raw.sendto(bytes(frame), ("127.0.0.1", sim.ports[1]))
        cli.mav.command_long_send(9, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0)  # sysid 9 is not behind this port
        cli.mav.command_long_send(2, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0)  # nor is sysid 2
        assert cli.command(511, 33, 100000) == 0  # still serving
        cli.wait("GLOBAL_POSITION_INT")
        assert not cli.wait("HEARTBEAT").base_mode & ARMED
        assert not any(m.get_type() == "COMMAND_ACK" and m.command == 400 for m in cli.received)
        raw.close()
        report = sim.stop()
    counters = report["counters"]
    assert counters["bad_data"] >= 2 and counters["truncated"] >= 1 and counters["foreign_target"] == 2
    assert not report["per_vehicle"]["vehicle1"]["armed"] and not report["per_vehicle"]["vehicle2"]["armed"]


def _seq_loss(cli: MavClient, msg_type: str, count: int) -> float:
    seqs = [cli.wait(msg_type, timeout_s=5).get_seq() for _ in range(count)]
    sent = sum((b - a) % 256 for a, b in zip(seqs, seqs[1:]))
    return 1.0 - (len(seqs) - 1) / sent


def test_measured_uplink_loss_matches_the_configured_rate():
    with _sim("--vehicles", "1", "--loss", "up=0.25", "--seed", "3", "--speedup", "10") as sim:
        cli = MavClient(sim.ports[1])
        cli.set_interval(33, 50)
        loss = _seq_loss(cli, "GLOBAL_POSITION_INT", 1200)
    assert loss == pytest.approx(0.25, abs=0.05)  # every message has its own seq: gaps are losses


def test_downlink_loss_drops_requests():
    with _sim("--vehicles", "1", "--loss", "down=0.3", "--seed", "5") as sim:
        cli = MavClient(sim.ports[1], heartbeat=False)
        n, answered = 300, 0
        for k in range(n):
            cli.mav.param_request_read_send(1, 1, b"", k % 5)
            time.sleep(0.002)
        while cli.conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5) is not None:
            answered += 1
        report = sim.stop()
    assert answered / n == pytest.approx(0.7, abs=0.08)
    assert report["counters"]["dropped_down"] == n - answered


def _rtt_s(cli: MavClient, samples: int = 8) -> list[float]:
    rtts = []
    for _ in range(samples):
        t0 = time.monotonic()
        assert cli.command(510, 0) == 0  # GET_MESSAGE_INTERVAL: answered at once
        rtts.append(time.monotonic() - t0)
    return rtts


def test_latency_and_jitter_are_measured():
    with _sim("--vehicles", "1") as sim:
        base = statistics.median(_rtt_s(MavClient(sim.ports[1])))
    with _sim("--vehicles", "1", "--latency-ms", "up=60,down=40") as sim:
        rtts = _rtt_s(MavClient(sim.ports[1]))
    assert statistics.median(rtts) - base == pytest.approx(0.100, abs=0.03)
    with _sim("--vehicles", "1", "--latency-ms", "50", "--jitter-ms", "40", "--seed", "1") as sim:
        jittered = _rtt_s(MavClient(sim.ports[1]), 12)
    assert min(jittered) >= 0.0099 and max(jittered) - min(jittered) > 0.03


def test_outage_silences_one_vehicle_for_its_window():
    with _sim("--vehicles", "2", "--outage", "1:2:4", "--speedup", "4") as sim:
        one, two = MavClient(sim.ports[1]), MavClient(sim.ports[2], sysid=2)
        one.set_interval(33, 10)
        two.set_interval(33, 10)
        two.wait("GLOBAL_POSITION_INT", lambda m: m.time_boot_ms > 5000, 10)
        one.wait("GLOBAL_POSITION_INT", lambda m: m.time_boot_ms > 5000, 10)
        times = [m.time_boot_ms for m in one.received if m.get_type() == "GLOBAL_POSITION_INT"]
        assert not [t for t in times if 2000 <= t < 4000] and [t for t in times if t < 2000]
        assert [m for m in two.received if m.get_type() == "GLOBAL_POSITION_INT" and 2000 <= m.time_boot_ms < 4000]


def test_faults_from_the_first_setpoint_wait_for_it_however_late_it_comes(tmp_path):
    """--faults-from first-setpoint: an outage at 1-3 s counts from the first accepted setpoint.
    None while the client is slow to start (4 s of sim time without one); then the link is cut
    from 1 s after the setpoint to 3 s after it. The setpoint's sim time is known within the
    stream's 0.1 s period around the last position heard before sending it, plus its trip at 4x
    (a few ms of wall, tens of sim ms): 0.3 s of slack each side."""
    path = _mission(tmp_path, HEAD_ON)
    with _sim("--mission", path, "--outage", "1:1:3", "--faults-from", "first-setpoint", "--speedup", "4") as sim:
        one = MavClient(sim.ports[1])
        one.set_interval(33, 10)
        one.wait("GLOBAL_POSITION_INT", lambda m: m.time_boot_ms > 4000, 10)
        before = [m.time_boot_ms for m in one.received if m.get_type() == "GLOBAL_POSITION_INT"]
        assert max(b - a for a, b in zip(before, before[1:])) < 500, before  # no outage without a setpoint
        t0 = before[-1]
        one.velocity(0.0, 3.0, 0.0)
        one.wait("GLOBAL_POSITION_INT", lambda m: m.time_boot_ms > t0 + 5000, 20)
        after = [m.time_boot_ms - t0 for m in one.received if m.get_type() == "GLOBAL_POSITION_INT"]
        assert not [t for t in after if 1300 <= t < 2700], after
        assert [t for t in after if 0 < t < 700] and [t for t in after if t >= 3300], after


def _mission(tmp_path, body: str) -> str:
    path = tmp_path / "mission.yaml"
    path.write_text(textwrap.dedent(body))
    return str(path)


HEAD_ON = """
    scene: head_on
    start: airborne
    obstacles:
      - {center_m: [0, 60], radius_m: 5}
    groups:
      - name: a
        goal_m: [100, 0]
        altitude_m: 10
        vehicles:
          - {name: east, role: leader, position_m: [0, 0], velocity_m_s: [3, 0], sysid: 1}
          - {name: north, role: follower, position_m: [0, 40], velocity_m_s: [0, 4], offset_m: [0, 10], sysid: 2}
      - name: b
        goal_m: [0, 0]
        altitude_m: 10
        vehicles:
          - {name: west, role: leader, position_m: [12, 0], velocity_m_s: [-3, 0], sysid: 3}
"""


def test_collisions_are_counted_in_the_report(tmp_path):
    with SimProcess(["--mission", _mission(tmp_path, HEAD_ON), "--base-port", "0", "--speedup", "4"]) as sim:
        assert sim.names == {1: "east", 2: "north", 3: "west"}
        cli = MavClient(sim.ports[1])
        hb = cli.wait("HEARTBEAT")
        assert hb.base_mode & ARMED and hb.custom_mode == 4  # airborne: armed, GUIDED
        cli.set_interval(33, 10)
        cli.wait("GLOBAL_POSITION_INT", lambda m: m.time_boot_ms > 6000, 10)
        report = sim.stop()
    kinds = sorted((e["kind"], e["a"], e["b"]) for e in report["collision_events"])
    assert kinds == [("obstacle", "north", "obstacle0"), ("vehicle", "east", "west")]
    assert report["collisions"] == 2
    assert report["min_separation_m"] < 1.0 and report["min_obstacle_clearance_m"] < 0.5


def test_failed_vehicle_stops_responding_and_descends(tmp_path):
    with SimProcess(
        ["--mission", _mission(tmp_path, HEAD_ON), "--base-port", "0", "--speedup", "8", "--fail", "2:1.0"]
    ) as sim:
        cli = MavClient(sim.ports[2], sysid=2)
        cli.wait("HEARTBEAT")
        watch = MavClient(sim.ports[3], sysid=3)
        watch.set_interval(33, 10)
        watch.wait("GLOBAL_POSITION_INT", lambda m: m.time_boot_ms > 12000, 10)  # 10 m at 1.5 m/s: down by then
        late = [m for m in cli.received if m.get_type() == "HEARTBEAT"]
        report = sim.stop()
    assert len(late) <= 2
    state = report["per_vehicle"]["north"]
    assert state["failed"] and not state["flying"] and not state["armed"] and state["position_enu_m"][2] == 0.0


def test_shared_port_serves_several_sysids():
    with SimProcess(["--vehicles", "3", "--shared-port", "0", "--ready-after-s", "0.5"]) as sim:
        assert len(set(sim.ports.values())) == 1
        cli = MavClient(sim.ports[1])
        seen = set()
        while seen != {1, 2, 3}:
            msg = cli.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=3)
            assert msg is not None
            seen.add(msg.get_srcSystem())
        cli.set_interval(1, 5, sysid=2)
        cli.wait_ready(sysid=2)
        assert cli.command(400, 1, sysid=2) == 0
        cli.wait("HEARTBEAT", lambda m: m.base_mode & ARMED, sysid=2)
        others = [cli.wait("HEARTBEAT", sysid=s) for s in (1, 3)]
        assert not any(h.base_mode & ARMED for h in others)


def test_a_packed_shared_port_sends_whole_frames_and_splits_what_it_gets():
    """--pack-bytes: a tick's telemetry of three vehicles to one peer in datagrams of whole
    frames under the limit (a fresh pymavlink parser per datagram ends each empty), several
    frames in most; and three requests packed in one datagram are each answered."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    args = ["--vehicles", "3", "--shared-port", "0", "--pack-bytes", "300", "--ready-after-s", "0.5"]
    with SimProcess(args) as sim:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.settimeout(5.0)
        gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        requests = b"".join(
            mavlink.MAVLink_command_long_message(s, 1, 511, 0, 33, 50_000, 0, 0, 0, 0, 0).pack(gcs) for s in (1, 2, 3)
        )  # SET_MESSAGE_INTERVAL GLOBAL_POSITION_INT 20 Hz, to each vehicle, in one datagram
        sock.sendto(requests, ("127.0.0.1", sim.ports[1]))
        acks, positions, sizes, frames_per = set(), set(), [], []
        while not (acks == {1, 2, 3} and positions == {1, 2, 3} and len(sizes) >= 40):
            data = sock.recv(65536)
            parser = mavlink.MAVLink(None)
            msgs = parser.parse_buffer(data) or []
            assert parser.buf_len() == 0 and all(m.get_type() != "BAD_DATA" for m in msgs)
            sizes.append(len(data))
            frames_per.append(len(msgs))
            acks |= {m.get_srcSystem() for m in msgs if m.get_type() == "COMMAND_ACK" and m.command == 511}
            positions |= {m.get_srcSystem() for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"}
        sock.close()
        report = sim.stop()
    assert max(sizes) <= 300 and statistics.median(frames_per) >= 2, (sizes, frames_per)
    assert report["counters"]["messages_in"] == 3 and report["counters"]["datagrams_in"] == 1


def test_pack_bytes_below_a_frame_is_a_one_line_error():
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-m", "sim_bridge", "--vehicles", "1", "--pack-bytes", "100"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and proc.stderr.strip().count("\n") == 0, proc.stderr
    assert "--pack-bytes: must be 0 or 280..65507" in proc.stderr


def test_speedup_scales_timestamps():
    with _sim("--vehicles", "1", "--speedup", "5") as sim:
        cli = MavClient(sim.ports[1])
        cli.set_interval(2, 10)  # SYSTEM_TIME
        first = cli.wait("SYSTEM_TIME")
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.0:
            last = cli.wait("SYSTEM_TIME")
        wall = time.monotonic() - t0
    assert (last.time_boot_ms - first.time_boot_ms) / 1000 / wall == pytest.approx(5.0, rel=0.1)
    assert (last.time_unix_usec - first.time_unix_usec) / 1e6 / wall == pytest.approx(5.0, rel=0.1)


def test_home_spread_puts_each_origin_elsewhere():
    with _sim("--vehicles", "2", "--home-spread-m", "100", "--seed", "7", "--ready-after-s", "0.5") as sim:
        one = MavClient(sim.ports[1])
        one.set_interval(32, 10)
        local = one.wait("LOCAL_POSITION_NED")
        two = MavClient(sim.ports[2], sysid=2)
        two.set_interval(32, 10)
        local2 = two.wait("LOCAL_POSITION_NED")
    assert 50 <= math.hypot(local.x, local.y) <= 100 and 50 <= math.hypot(local2.x, local2.y) <= 100
    assert local.z == pytest.approx(0.0, abs=0.01)  # on the ground (the earth's curvature: ~1 mm)


def test_out_base_sends_to_a_listening_client_and_ardupilot_starts_quiet():
    listen = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listen.bind(("127.0.0.1", 0))
    listen.settimeout(3)
    port = listen.getsockname()[1]
    with _sim("--vehicles", "1", "--out-base", str(port), "--speedup", "4") as sim:
        names = set()
        deadline = time.monotonic() + 1.2
        while time.monotonic() < deadline:
            data, addr = listen.recvfrom(4096)
            assert addr == ("127.0.0.1", sim.ports[1])
            names.add(data[7] | data[8] << 8 | data[9] << 16)  # MAVLink 2 message id
    listen.close()
    assert 0 in names and 33 not in names and 32 not in names  # heartbeats, no position until asked


def test_gps_noise_has_the_configured_spread():
    args = ("--vehicles", "1", "--gps-noise-m", "2.0", "--seed", "4", "--speedup", "10", "--ready-after-s", "0")
    with _sim(*args) as sim:
        cli = MavClient(sim.ports[1])
        cli.set_interval(32, 50)
        xs = [cli.wait("LOCAL_POSITION_NED").x for _ in range(300)]
        report = sim.stop()
    assert statistics.pstdev(xs) == pytest.approx(2.0, rel=0.2) and abs(statistics.mean(xs)) < 0.5
    assert report["per_vehicle"]["vehicle1"]["position_enu_m"] == [0.0, 0.0, 0.0]  # the truth is not noisy


def test_random_valid_messages_never_break_the_simulator():
    import random

    rng = random.Random(11)
    weird = [0.0, 1.0, -1.0, 1e30, -1e30, math.nan, math.inf, -math.inf, 21196.0, 4.0, 33.0, 1e6]

    def val():
        return rng.choice(weird) if rng.random() < 0.5 else rng.uniform(-100, 100)

    with _sim("--vehicles", "1", "--ready-after-s", "0", "--speedup", "4") as sim:
        cli = MavClient(sim.ports[1])
        cli.wait("HEARTBEAT")
        assert cli.command(176, 1, 4) == 0 and cli.command(400, 1) == 0 and cli.command(22, 0, 0, 0, 0, 0, 0, 5) == 0
        cli.heartbeat = False  # only the random traffic from now on
        for k in range(600):
            if k % 100 == 99:  # a round trip now and then: still serving, and the socket buffer never overflows
                cli.mav.timesync_send(0, k)
                cli.wait("TIMESYNC", lambda m, k=k: m.ts1 == k)
            kind = k % 6
            if kind == 0:
                cmd = rng.choice([20, 21, 22, 176, 179, 192, 400, 410, 510, 511, 512, 520, rng.randrange(65536)])
                cli.mav.command_long_send(1, 1, cmd, 0, *[val() for _ in range(7)])
            elif kind == 1:
                cli.mav.set_position_target_local_ned_send(
                    0, 1, 1, rng.randrange(22), rng.randrange(4096), *[val() for _ in range(11)]
                )
            elif kind == 2:
                cli.mav.set_position_target_global_int_send(
                    0,
                    1,
                    1,
                    rng.randrange(22),
                    rng.randrange(4096),
                    rng.randrange(-900000000, 900000000),
                    rng.randrange(-1800000000, 1800000000),
                    *[val() for _ in range(9)],
                )
            elif kind == 3:
                name = rng.choice([b"GUID_TIMEOUT", b"LAND_SPEED", b"RTL_ALT", b"FS_GCS_ENABLE", b"BOGUS"])
                cli.mav.param_set_send(1, 1, name, val(), rng.choice([6, 9]))
            elif kind == 4:
                cli.mav.set_mode_send(1, rng.randrange(256), rng.randrange(2**32))
            else:
                cli.mav.request_data_stream_send(1, 1, rng.randrange(16), rng.randrange(100), rng.randrange(2))
        cli.mav.timesync_send(0, 987654321)
        cli.wait("TIMESYNC", lambda m: m.ts1 == 987654321)  # still serving (HEARTBEAT may have been switched off)
        report = sim.stop()
    counters = report["counters"]
    assert counters["messages_in"] >= 600 and counters.get("errors", 0) == 0 and counters.get("encode_errors", 0) == 0
    state = report["per_vehicle"]["vehicle1"]
    assert all(math.isfinite(x) for x in state["position_enu_m"] + state["velocity_enu_m_s"])

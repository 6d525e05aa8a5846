"""Protocol details over MAVLink: SET_MODE, COMMAND_INT, data streams, TIMESYNC, params, global setpoints."""

from __future__ import annotations

import math

import pytest

from sim_bridge.launch import SimProcess
from test_sim_client import ARMED, GUIDED, MavClient, guided_takeoff

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def sim():
    with SimProcess(["--vehicles", "1", "--base-port", "0", "--speedup", "4", "--ready-after-s", "3"]) as proc:
        cli = MavClient(proc.ports[1])
        yield proc, cli
        cli.close()


def test_a_fresh_ardupilot_link_is_quiet_and_local_position_waits_for_the_origin(sim):
    _, cli = sim
    mark = len(cli.received)
    assert cli.command(510, 33) == 0
    interval = cli.wait("MESSAGE_INTERVAL", since=mark)
    assert (interval.message_id, interval.interval_us) == (33, -1)
    cli.mav.request_data_stream_send(1, 1, 6, 10, 1)  # MAV_DATA_STREAM_POSITION at 10 Hz
    gpi = cli.wait("GLOBAL_POSITION_INT")
    early = [m for m in cli.received if m.get_type() == "LOCAL_POSITION_NED"]
    assert gpi.time_boot_ms < 3000 and not early  # global from the start, local only once the origin is set
    local = cli.wait("LOCAL_POSITION_NED", timeout_s=5)
    assert local.time_boot_ms >= 3000
    assert not any(m.get_type() == "SYS_STATUS" for m in cli.received)


def test_timesync_is_answered(sim):
    _, cli = sim
    cli.mav.timesync_send(0, 123456789)
    reply = cli.wait("TIMESYNC", lambda m: m.ts1 == 123456789)
    assert reply.tc1 > 0


def test_set_mode_message_and_command_int(sim):
    _, cli = sim
    cli.wait("LOCAL_POSITION_NED", lambda m: m.time_boot_ms > 3100, 5)  # ready now
    mark = len(cli.received)
    cli.mav.set_mode_send(1, 1, 5)  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, LOITER
    ack = cli.wait("COMMAND_ACK", lambda m: m.command == 11, since=mark)
    assert ack.result == 0
    cli.wait("HEARTBEAT", lambda m: m.custom_mode == 5)
    cli.mav.command_int_send(1, 1, 0, 176, 0, 0, 1, GUIDED, 0, 0, 0, 0, 0)
    assert cli.wait("COMMAND_ACK", lambda m: m.command == 176).result == 0
    cli.wait("HEARTBEAT", lambda m: m.custom_mode == GUIDED)
    assert cli.command(176, 1, 99) == 4  # no such mode
    assert cli.command(176, math.nan, math.nan) == 4


def test_parameters_read_and_unknown_set(sim):
    proc, cli = sim
    mark = len(cli.received)
    cli.mav.param_request_read_send(1, 1, b"GUID_TIMEOUT", -1)
    value = cli.wait("PARAM_VALUE", since=mark)
    assert (value.param_id, value.param_value, value.param_type) == ("GUID_TIMEOUT", 3.0, 9)
    cli.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, 9)
    cli.mav.param_request_read_send(1, 1, b"", 0)
    first = cli.wait("PARAM_VALUE", lambda m: m.param_index == 0)
    assert first.param_id != "NO_SUCH_PARAM"
    assert not [m for m in cli.received[mark:] if m.get_type() == "PARAM_VALUE" and m.param_id == "NO_SUCH_PARAM"]


def test_global_int_setpoint_flies_to_a_relative_altitude(sim):
    _, cli = sim
    cli.set_interval(245, 5)
    assert cli.wait("EXTENDED_SYS_STATE").landed_state == 1
    guided_takeoff(cli, 3.0)
    start = cli.wait("GLOBAL_POSITION_INT")
    lat, lon = start.lat + 1000, start.lon - 1500  # ~11 m north, ~11 m west
    cli.mav.set_position_target_global_int_send(0, 1, 1, 6, 0x0DF8, lat, lon, 6.0, 0, 0, 0, 0, 0, 0, 0, 0)
    there = cli.wait(
        "GLOBAL_POSITION_INT",
        lambda m: (
            abs(m.lat - lat) < 5
            and abs(m.lon - lon) < 5
            and abs(m.relative_alt - 6000) < 100
            and abs(m.vx) + abs(m.vy) < 10
        ),
        20,
    )
    assert there.alt - there.relative_alt == pytest.approx(488000, abs=2)
    assert cli.wait("EXTENDED_SYS_STATE").landed_state == 2
    assert cli.wait("HEARTBEAT").base_mode & ARMED
    cli.mav.set_position_target_global_int_send(0, 1, 1, 2, 0x0DF8, lat, lon, 6.0, 0, 0, 0, 0, 0, 0, 0, 0)
    cli.wait("HEARTBEAT")
    proc_report = sim[0].stop()
    assert proc_report["counters"]["setpoints_refused"] == 1  # MAV_FRAME_MISSION (2) is no position frame


def test_message_rates_are_per_link():
    with SimProcess(["--vehicles", "1", "--base-port", "0", "--speedup", "4"]) as proc:
        fast, quiet = MavClient(proc.ports[1]), MavClient(proc.ports[1], source_system=254)
        fast.set_interval(33, 20)
        fast.wait("GLOBAL_POSITION_INT")
        quiet.wait("HEARTBEAT")
        for _ in range(20):
            fast.wait("GLOBAL_POSITION_INT")
            quiet.pump()
        quiet.wait("HEARTBEAT")
        assert not [m for m in quiet.received if m.get_type() == "GLOBAL_POSITION_INT"]
        mark = len(quiet.received)
        assert quiet.command(510, 33) == 0
        assert quiet.wait("MESSAGE_INTERVAL", since=mark).interval_us == -1
        fast.close()
        quiet.close()

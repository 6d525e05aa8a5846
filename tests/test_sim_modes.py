"""Mode rules and failsafes over MAVLink: PX4 OFFBOARD, DISARM_DELAY, GCS failsafe, RTL, parameters."""

from __future__ import annotations

import math
import time

import pytest

from sim_bridge.launch import SimProcess
from test_sim_client import ARMED, GUIDED, LAND_MODE, MavClient, guided_takeoff

pytestmark = pytest.mark.integration

PX4_OFFBOARD = 6 << 16
PX4_LOITER = 4 << 16 | 3 << 24
PX4_TAKEOFF = 4 << 16 | 2 << 24
RTL = 6


def _param_set(cli: MavClient, name: str, value: float, ptype: int = 6) -> float:
    mark = len(cli.received)
    cli.mav.param_set_send(cli.sysid, 1, name.encode(), value, ptype)
    return cli.wait("PARAM_VALUE", lambda m: m.param_id == name, since=mark).param_value


def test_px4_offboard_needs_a_setpoint_stream_and_falls_back_to_hold():
    # mode rules, not physics: the ideal model, whose takeoff stops on MIS_TAKEOFF_ALT exactly
    with SimProcess(
        [
            "--vehicles",
            "1",
            "--base-port",
            "0",
            "--personality",
            "px4",
            "--speedup",
            "4",
            "--ready-after-s",
            "1",
            "--vehicle-model",
            "ideal",
        ]
    ) as sim:
        cli = MavClient(sim.ports[1])
        hb = cli.wait("HEARTBEAT")
        assert (hb.autopilot, hb.custom_mode) == (12, PX4_LOITER)
        cli.wait("GLOBAL_POSITION_INT")  # PX4 streams without being asked
        cli.wait_ready()
        assert cli.command(400, 1) == 0
        assert cli.command(22, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0  # NaN: MIS_TAKEOFF_ALT
        cli.wait("HEARTBEAT", lambda m: m.custom_mode == PX4_TAKEOFF)
        cli.wait("HEARTBEAT", lambda m: m.custom_mode == PX4_LOITER, 15)
        pos = cli.wait("LOCAL_POSITION_NED")
        assert pos.z == pytest.approx(-2.5, abs=0.2)
        assert cli.command(176, 1, 6, 0) == 1  # OFFBOARD before any setpoint: TEMPORARILY_REJECTED
        cli.wait("STATUSTEXT", lambda m: "Offboard" in m.text, since=cli.mark)
        for _ in range(5):
            cli.velocity(0.0, 2.0, 0.0)
            cli.wait("LOCAL_POSITION_NED")
        assert cli.command(176, 1, 6, 0) == 0
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline:
            cli.velocity(0.0, 2.0, 0.0)
            msg = cli.wait("LOCAL_POSITION_NED")
        assert msg.vy == pytest.approx(2.0, abs=0.1)
        assert cli.wait("HEARTBEAT").custom_mode == PX4_OFFBOARD
        last_sp_ms = msg.time_boot_ms
        cli.wait("HEARTBEAT", lambda m: m.custom_mode == PX4_LOITER, 5)  # COM_OF_LOSS_T = 1 s later
        loiter = cli.wait("LOCAL_POSITION_NED")
        assert 1000 <= loiter.time_boot_ms - last_sp_ms <= 2500
        cli.wait("STATUSTEXT", lambda m: "offboard" in m.text.lower(), since=0)
        assert cli.command(21) == 0
        hb = cli.wait("HEARTBEAT", lambda m: not m.base_mode & ARMED, 20)  # lands, then COM_DISARM_LAND
        assert hb.custom_mode == 4 << 16 | 6 << 24
        report = sim.stop()
    assert report["per_vehicle"]["vehicle1"]["mode"] == "AUTO.LAND"


def test_px4_prearm_refusal_has_a_reason():
    with SimProcess(["--vehicles", "1", "--base-port", "0", "--personality", "px4", "--ready-after-s", "30"]) as sim:
        cli = MavClient(sim.ports[1])
        assert cli.command(400, 1) == 1
        assert "Preflight Fail" in cli.wait("STATUSTEXT", since=cli.mark).text
        assert cli.command(400, 1, 21196) == 0  # force-arm bypasses the checks


def test_ardupilot_disarm_delay_and_parameters():
    with SimProcess(["--vehicles", "2", "--base-port", "0", "--speedup", "8", "--ready-after-s", "1"]) as sim:
        cli = MavClient(sim.ports[2], sysid=2)
        mark = len(cli.received)
        cli.mav.param_request_list_send(2, 1)
        cli.wait("PARAM_VALUE", lambda m: m.param_index == m.param_count - 1, since=mark)
        params = {m.param_id: m.param_value for m in cli.received[mark:] if m.get_type() == "PARAM_VALUE"}
        assert params["SYSID_THISMAV"] == 2 and params["DISARM_DELAY"] == 10 and params["GUID_TIMEOUT"] == 3
        assert params["FS_GCS_TIMEOUT"] == 5 and params["SYSID_MYGCS"] == 255
        cli.set_interval(33, 20)
        cli.set_interval(1, 5)
        cli.wait_ready()
        assert cli.command(176, 1, GUIDED) == 0
        assert cli.command(400, 1) == 0
        armed_ms = cli.wait("GLOBAL_POSITION_INT").time_boot_ms
        cli.wait("HEARTBEAT", lambda m: not m.base_mode & ARMED, 5)
        disarmed_ms = cli.wait("GLOBAL_POSITION_INT").time_boot_ms
        assert 9500 <= disarmed_ms - armed_ms <= 11000
        assert _param_set(cli, "DISARM_DELAY", 2) == 2
        assert cli.command(400, 1) == 0
        armed_ms = cli.wait("GLOBAL_POSITION_INT").time_boot_ms
        cli.wait("HEARTBEAT", lambda m: not m.base_mode & ARMED, 5)
        assert 1500 <= cli.wait("GLOBAL_POSITION_INT").time_boot_ms - armed_ms <= 3000


def test_ardupilot_gcs_failsafe_counts_only_sysid_mygcs():
    with SimProcess(["--vehicles", "1", "--base-port", "0", "--speedup", "2", "--ready-after-s", "1"]) as sim:
        cli = MavClient(sim.ports[1])
        other = MavClient(sim.ports[1], source_system=200)  # heartbeats from a non-GCS system do not count
        cli.request_position_streams()
        cli.wait_ready()
        assert _param_set(cli, "FS_GCS_ENABLE", 5) == 5  # 5: land
        guided_takeoff(cli, 4.0)
        cli.heartbeat = False
        quiet_since = cli.wait("LOCAL_POSITION_NED").time_boot_ms
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            other.pump()
            msg = cli.wait(["STATUSTEXT", "LOCAL_POSITION_NED"], timeout_s=2)
            if msg.get_type() == "STATUSTEXT" and "GCS Failsafe" in msg.text:
                break
        else:
            pytest.fail("no GCS failsafe")
        fs = cli.wait("LOCAL_POSITION_NED")
        assert 4400 <= fs.time_boot_ms - quiet_since <= 6500  # the last GCS heartbeat went up to 0.5 s before
        cli.wait("HEARTBEAT", lambda m: m.custom_mode == LAND_MODE, 3)
        cli.heartbeat = True
        cli.wait("STATUSTEXT", lambda m: "Cleared" in m.text, 5)
        other.close()


def test_ardupilot_rtl_returns_home_and_lands():
    with SimProcess(["--vehicles", "1", "--base-port", "0", "--speedup", "8", "--ready-after-s", "1"]) as sim:
        cli = MavClient(sim.ports[1])
        cli.request_position_streams()
        cli.wait_ready()
        guided_takeoff(cli, 5.0)
        target = (30.0, -20.0, -8.0)
        cli.mav.set_position_target_local_ned_send(0, 1, 1, 1, 0x0DF8, *target, 0, 0, 0, 0, 0, 0, 0, 0)
        cli.wait("LOCAL_POSITION_NED", lambda m: math.dist((m.x, m.y, m.z), target) < 0.3, 15)
        assert cli.command(20) == 0
        cli.wait("HEARTBEAT", lambda m: m.custom_mode == RTL)
        climbed = cli.wait("LOCAL_POSITION_NED", lambda m: m.z < -14.7, 10)  # RTL_ALT 15 m before returning
        assert math.hypot(climbed.x - 30, climbed.y + 20) < 1.0
        cli.wait("HEARTBEAT", lambda m: not m.base_mode & ARMED, 30)
        final = cli.wait("LOCAL_POSITION_NED")
        assert math.hypot(final.x, final.y) < 0.6 and final.z == pytest.approx(0, abs=0.05)

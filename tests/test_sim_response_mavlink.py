"""The realistic vehicle models seen over MAVLink: a pymavlink client steps the velocity of a simulator process.

Times are the vehicle's own (LOCAL_POSITION_NED time_boot_ms), so a busy machine that delays the
client's setpoints or the simulator's ticks does not change what is measured: the shape of the
response after it began. Reference figures: the real SITL step responses of tests/data (see test_sim_response.py).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from sim_bridge.launch import SimProcess
from test_sim_client import MavClient, guided_takeoff

pytestmark = pytest.mark.integration

PX4_LOITER, PX4_OFFBOARD = (4 << 16) | (3 << 24), 6 << 16
STEP_M_S = 3.0


def fly_step(cli: MavClient, seconds_wall: float) -> tuple[list, int]:
    """Stream a 3 m/s north step at 20 Hz (wall) for ``seconds_wall``; (LPN messages received, boot ms before it)."""
    before = cli.wait("LOCAL_POSITION_NED").time_boot_ms
    mark = len(cli.received)
    deadline = time.monotonic() + seconds_wall
    while time.monotonic() < deadline:
        cli.velocity(STEP_M_S, 0.0, 0.0)
        cli.wait("LOCAL_POSITION_NED", timeout_s=2)
    lpn = [m for m in cli.received[mark:] if m.get_type() == "LOCAL_POSITION_NED" and m.time_boot_ms > before]
    return lpn, before


def crossing_s(t_s: np.ndarray, frac: np.ndarray, level: float) -> float:
    k = int(np.argmax(frac >= level))
    assert k > 0, f"never reached {level:.0%} of the step"
    return float(np.interp(level, frac[k - 1 : k + 1], t_s[k - 1 : k + 1]))


def test_ardupilot_velocity_step_over_mavlink_is_the_jerk_limited_s_curve():
    with SimProcess(
        ["--vehicles", "1", "--base-port", "0", "--speedup", "4", "--ready-after-s", "1", "--seed", "2"]
    ) as sim:
        cli = MavClient(sim.ports[1])
        cli.request_position_streams(20.0)
        cli.wait_ready()
        guided_takeoff(cli)
        lpn, _ = fly_step(cli, 1.5)  # 6 s of vehicle time
        t = np.array([m.time_boot_ms for m in lpn]) / 1000.0
        frac = np.array([m.vx for m in lpn]) / STEP_M_S
        rise_s = crossing_s(t, frac, 0.9) - crossing_s(t, frac, 0.1)
        # README 1.16 (1.13-1.20) s: its range, plus a quarter of the 50 ms sample period for each interpolated
        # crossing (the curve is smooth at both)
        assert rise_s == pytest.approx(1.16, abs=0.07)
        assert frac.max() == pytest.approx(1.021, abs=0.01)  # 2.1 (1.4-2.6) % overshoot; noise 0.005 m/s << 1 %
        gpi = cli.wait("GLOBAL_POSITION_INT")
        sample = cli.wait(
            "LOCAL_POSITION_NED", lambda m: m.time_boot_ms == gpi.time_boot_ms, since=len(cli.received) - 3
        )
        assert gpi.vx == round(sample.vx * 100)  # GPI and LPN are the same estimator sample (cm/s)
        report = sim.stop()
    assert (
        report["model"]["vehicle_model"] == "ardupilot" and report["model"]["vehicle_params"]["jerk_max_xy_m_s3"] == 5
    )


def test_px4_offboard_velocity_step_over_mavlink_covers_two_thirds_in_a_second_then_creeps():
    # speedup 2: PX4 drops OFFBOARD after COM_OF_LOSS_T = 1 s of vehicle time without a setpoint, 0.5 s of wall time.
    # The wander (0.08 m/s, 3 points of the step, at the start and at every sample) is off: its statistics are
    # test_sim_navigation's; here the shape of the step is the point.
    with SimProcess(
        [
            "--vehicles",
            "1",
            "--base-port",
            "0",
            "--personality",
            "px4",
            "--speedup",
            "2",
            "--ready-after-s",
            "1",
            "--seed",
            "2",
            "--vehicle-param",
            "wander_std_m_s=0",
            "--vehicle-param",
            "wander_z_std_m_s=0",
        ]
    ) as sim:
        cli = MavClient(sim.ports[1])
        cli.request_position_streams(20.0)
        cli.wait_ready()
        assert cli.command(400, 1) == 0
        assert cli.command(22, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0
        cli.wait("HEARTBEAT", lambda m: m.custom_mode == PX4_LOITER, 20)
        for _ in range(10):  # PX4 enters OFFBOARD only while setpoints stream
            cli.velocity(0.0, 0.0, 0.0)
            time.sleep(0.05)
        assert cli.command(176, 1, 6, 0) == 0
        lpn, _ = fly_step(cli, 3.0)  # 6 s of vehicle time
        assert cli.wait("HEARTBEAT").custom_mode == PX4_OFFBOARD
        t = np.array([m.time_boot_ms for m in lpn]) / 1000.0
        frac = np.array([m.vx for m in lpn]) / STEP_M_S
        t10 = crossing_s(t, frac, 0.1)
        # README: 67 (62-73) % 1 s after the setpoint, 10 % after 0.26 s; so 0.74 s after the 10 % crossing.
        # +-10 points: the README's across-step spread for PX4
        assert 100 * np.interp(t10 + 0.74, t, frac) == pytest.approx(67, abs=10)
        # still creeping 5 s later: README 86 % at 5 s; not there yet (below 95 %), and no overshoot: the white
        # velocity noise left is 0.012 m/s, 0.4 points; 4 sigma of it on the largest sample
        late = frac[(t > t10 + 4.5) & (t < t10 + 5.5)]
        assert late.size and late.mean() < 0.95 and frac.max() < 1.016
        report = sim.stop()
    assert report["model"]["vehicle_model"] == "px4" and report["model"]["nav_params"]["clock_rate"] == 0.976
    assert report["vehicle_time_s"] == pytest.approx(0.976 * report["sim_time_s"], abs=0.03)

"""Plausibility of telemetry: the pure checks, and a vehicle state that believes only plausible samples."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.live import plausibility as pl
from companion.live.clock import MissionClock
from companion.live.vehicle_state import REJECT_LOG_N, VehicleState
from formation.frames import enu_to_geodetic
from formation.mission import Origin
from formation.vehicle_model import VehicleLimits
from live_fakes import FakeWall, msg

ORIGIN = Origin()
LIMITS = VehicleLimits()  # 8 m/s, 3 m/s^2, climb 2.5, descent 1.5
INT32_MAX = 2**31 - 1


def _sample(boot_ms, enu_m, vel_enu_m_s=(0.0, 0.0, 0.0), sysid=1):
    lat, lon, alt = enu_to_geodetic(np.array([enu_m], dtype=float), ORIGIN)[0]
    ve, vn, vu = vel_enu_m_s
    return msg(
        "GLOBAL_POSITION_INT",
        sysid,
        time_boot_ms=int(boot_ms),
        lat=round(lat * 1e7),
        lon=round(lon * 1e7),
        alt=round(alt * 1000),
        relative_alt=round(enu_m[2] * 1000),
        vx=round(vn * 100),
        vy=round(ve * 100),
        vz=round(-vu * 100),
        hdg=0,
    )


class Flight:
    """One vehicle state fed by a mission clock on a fake wall clock (vehicle time = wall time)."""

    def __init__(self):
        self.wall = FakeWall(0.0)
        self.clock = MissionClock(self.wall)
        self.logs: list[str] = []
        self.v = VehicleState("v1", 1, 0, ORIGIN, self.clock.now, self.clock.observe, self.logs.append, limits=LIMITS)
        self.boot_ms = 1000

    def feed(self, enu_m, vel=(0.0, 0.0, 0.0), dt_s=0.05, boot_ms=None, **fields):
        self.wall.advance(dt_s)
        self.boot_ms += round(dt_s * 1000)
        m = _sample(self.boot_ms if boot_ms is None else boot_ms, enu_m, vel)
        m.fields.update(fields)
        self.v.handle(m)


# ---------------------------------------------------------------- the pure checks


def test_wgs84_range_altitude_and_the_no_fix_position():
    assert pl.check_fix(INT32_MAX * 1e-7, 8.5, 500.0).reason == "out_of_range"
    assert pl.check_fix(47.0, -180.0001, 500.0).reason == "out_of_range"
    assert pl.check_fix(47.0, 8.5, 2**31 * 1e-3).reason == "out_of_range"  # 2,147 km AMSL
    assert pl.check_fix(47.0, 8.5, float("nan")).reason == "out_of_range"
    assert pl.check_fix(0.0, 0.0, 0.0).reason == "no_fix"
    assert pl.check_fix(0.0, 1e-7, 0.0) is None  # a real position on the equator
    assert pl.check_fix(-90.0, 180.0, -400.0) is None


def test_velocity_beyond_limits_and_margin():
    b = pl.Bounds.from_limits(LIMITS)
    assert pl.check_velocity(np.array([8.0 + pl.SPEED_MARGIN_M_S - 0.1, 0.0, 0.0]), b) is None
    assert pl.check_velocity(np.array([10.0, 10.0, 0.0]), b).reason == "velocity"  # 14.1 m/s > 8 + 5
    assert pl.check_velocity(np.array([0.0, 0.0, 2.5 + pl.SPEED_MARGIN_M_S + 0.1]), b).reason == "velocity"
    assert pl.check_velocity(np.array([0.0, 0.0, -(1.5 + pl.SPEED_MARGIN_M_S + 0.1)]), b).reason == "velocity"


def test_jump_bound_grows_with_the_time_since_the_last_sample():
    b = pl.Bounds.from_limits(LIMITS)
    zero = np.zeros(3)
    jump = np.array([20.0, 0.0, 0.0])
    for dt in (0.05, 1.0, 2.0, 2.9):  # a 20 m jump of a hovering vehicle: not within 3 s (module docstring)
        assert pl.check_jump(jump, zero, zero, dt, b).reason == "jump"
    # the same 20 m over 10 s of a vehicle that reports 2 m/s at both ends: it flew there
    assert pl.check_jump(jump, np.array([2.0, 0, 0]), np.array([2.0, 0, 0]), 10.0, b) is None
    # 100 m in 10 s while reporting zero velocity at both ends: possible only by accelerating
    # at 4 m/s^2 and braking again, within the 6 m/s^2 allowed (a dt^2 / 4 = 150 m)
    assert pl.check_jump(np.array([100.0, 0, 0]), zero, zero, 10.0, b) is None
    assert pl.check_jump(np.array([200.0, 0, 0]), zero, zero, 10.0, b).reason == "jump"  # 20 m/s on average
    assert pl.check_jump(np.array([0.0, 0.0, -9.0]), zero, zero, 0.05, b).reason == "jump"  # a 9 m drop in a tick


# ---------------------------------------------------------------- the vehicle state


def test_int32_max_latitude_is_counted_and_changes_nothing():
    f = Flight()
    f.feed((0.0, 0.0, 10.0))
    before = f.v.pos_enu_m.copy(), f.v.t_sample_s
    for _ in range(3):
        f.feed((0.0, 0.0, 10.0), lat=INT32_MAX)
    assert f.v.rejected == {"out_of_range": 3}
    assert np.array_equal(f.v.pos_enu_m, before[0]) and f.v.t_sample_s == before[1] and f.v.positions == 1
    assert sum("position rejected (out_of_range" in line for line in f.logs) == 1


def test_no_fix_position_is_not_a_position():
    f = Flight()
    for _ in range(40):  # ArduPilot before its first fix
        f.feed((0.0, 0.0, 0.0), lat=0, lon=0)
    assert f.v.positions == 0 and f.v.lla is None and f.v.pos_enu_m is None and not f.v.ready_to_arm()
    assert f.v.rejected == {"no_fix": 40}
    f.feed((0.0, 0.0, 0.0))
    assert f.v.positions == 1


def test_gps_glitch_of_20_m_for_2_s_is_not_believed_and_the_vehicle_goes_stale_then_comes_back():
    f = Flight()
    vel = (3.0, 0.0, 0.0)  # flying east steadily at 3 m/s
    east = 0.0
    seen = []
    for k in range(200):  # 10 s at 20 Hz; the glitch from 4 s to 6 s: 20 m north-east
        east += 3.0 * 0.05
        glitch = 20.0 / math.sqrt(2) if 80 <= k < 120 else 0.0
        f.feed((east + glitch, glitch, 10.0), vel)
        seen.append((f.clock.now(), f.v.pos_enu_m.copy(), f.v.sample_age_s()))
    assert f.v.rejected == {"jump": 40}
    steps = [np.linalg.norm(b[1] - a[1]) for a, b in zip(seen, seen[1:])]
    assert max(steps) <= 3.0 * 2.05 + 0.05  # only as it flew (+ 1e-7 deg rounding on the wire, 1 cm)
    assert max(age for _, _, age in seen) == pytest.approx(2.0, abs=0.051)  # stale (> stale_s) for a while
    assert seen[-1][2] <= 1e-9 and seen[-1][1][0] == pytest.approx(east, abs=0.01)


def test_vehicle_heard_again_after_a_long_gap_is_believed_where_it_flew():
    f = Flight()
    f.feed((0.0, 0.0, 10.0), (4.0, 0.0, 0.0))
    f.feed((0.2, 0.0, 10.0), (4.0, 0.0, 0.0))
    f.feed((40.2, 0.0, 10.0), (4.0, 0.0, 0.0), dt_s=10.0)  # 10 s outage: 40 m on at 4 m/s
    assert f.v.rejected == {} and f.v.pos_enu_m[0] == pytest.approx(40.2, abs=0.01)


def test_one_future_timestamp_is_rejected_by_the_clock_and_the_next_sample_is_believed():
    f = Flight()
    for _ in range(20):
        f.feed((0.0, 0.0, 10.0))
    t = f.v.t_sample_s
    f.feed((0.0, 0.0, 10.0), boot_ms=f.boot_ms + 3_600_000)
    assert f.v.rejected == {"time_jump": 1} and f.v.t_sample_s == t
    f.feed((0.0, 0.0, 10.0))
    assert f.v.t_sample_s > t and f.clock.now() < 2.0


def test_noisy_vehicle_turning_at_its_limits_is_never_rejected():
    """Full speed, full acceleration (a circle of 8 m/s at 3 m/s^2, radius 21 m), climbing at
    the climb limit, white position noise of 0.5 m (the simulator's --gps-noise-m): one
    minute at 20 Hz, and not one sample rejected (the noise allowance holds 7.4 sigma)."""
    f = Flight()
    rng = np.random.default_rng(7)
    radius, speed = 8.0**2 / 3.0, 8.0
    for k in range(1200):
        t = k * 0.05
        a = speed / radius * t
        pos = np.array([radius * math.cos(a), radius * math.sin(a), 10.0 + 2.5 * t])
        vel = (-speed * math.sin(a), speed * math.cos(a), 2.5)
        f.feed(pos + rng.normal(0.0, 0.5, 3), vel)
    assert f.v.rejected == {}


def test_rejections_are_logged_without_a_flood():
    f = Flight()
    f.feed((0.0, 0.0, 10.0))
    for k in range(2000):  # 100 s of bad samples: out of range, with a no-fix one now and then
        f.feed((0.0, 0.0, 10.0), lat=0 if k % 100 == 0 else INT32_MAX, lon=0 if k % 100 == 0 else 85455940)
    lines = [line for line in f.logs if "rejected" in line]
    assert f.v.rejected == {"out_of_range": 1980, "no_fix": 20}
    # the first of each reason, then a line of counts per REJECT_LOG_N (mission time waits
    # while no sample is believed, so REJECT_LOG_S never comes)
    assert 3 <= len(lines) <= 2 + 2000 / REJECT_LOG_N
    assert "more positions rejected (no_fix" in lines[-1]


def test_sample_displacement_is_pymap3ds_within_a_centimetre_over_100_m():
    # The jump check's tangent-plane displacement against pymap3d's exact one, at random places up to
    # 85 deg of latitude and moves up to 100 m: the terms it leaves out grow as d^2 tan(lat) / R,
    # 100^2 * 11.4 / 6.4e6 = 1.8e-2 m at worst in theory, under 1 cm in practice (half of that: mid-point
    # latitude), and far below the check's own allowance for noise (NOISE_H_M).
    import pymap3d

    from companion.live.plausibility import NOISE_H_M
    from formation.frames import displacement_enu_m

    rng = np.random.default_rng(1)
    for _ in range(2000):
        lat, lon, alt = rng.uniform(-85, 85), rng.uniform(-180, 180), rng.uniform(-100, 5000)
        move = rng.uniform(-1, 1, 3) * [1.0, 1.0, 0.2]
        move *= rng.uniform(0, 100) / np.linalg.norm(move)
        to = tuple(float(x) for x in pymap3d.enu2geodetic(*move, lat, lon, alt))
        got = np.array(displacement_enu_m((lat, lon, alt), to))
        assert np.max(np.abs(got - move)) < 0.01 < NOISE_H_M, (lat, lon, move, got)

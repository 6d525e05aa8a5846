"""Telemetry from the world arrays, checked against pymap3d: each vehicle's own origin and home."""

from __future__ import annotations

import numpy as np
import pymap3d
import pytest

from mavlink_wire.mavlink_enums import MsgId
from sim_bridge import commands as c
from sim_bridge.server import SimConfig, Simulator
from sim_bridge.spawn import grid_spawn, spread_homes


@pytest.fixture
def sim_px4():  # frames and units, not physics: the ideal model reports the truth exactly
    spawn = grid_spawn(2)
    spread_homes(spawn, 300.0, seed=1)
    sim = Simulator(spawn, SimConfig(personality="px4", base_port=0, ready_after_s=0.0, vehicle_model="ideal"))
    yield sim
    sim.link.close()


def _one(sim, msg_id, i=0, t=1.0):
    ((idx, msg),) = sim.telemetry.build(msg_id, np.array([i]), t)
    assert idx == i
    return msg.fields


def test_local_position_is_about_the_vehicles_own_origin(sim_px4):
    sim = sim_px4
    sim.world.pos[0] = (30.0, 40.0, 12.0)
    sim.world.vel[0] = (1.0, 2.0, -0.5)
    gpi, lpn = _one(sim, MsgId.GLOBAL_POSITION_INT), _one(sim, MsgId.LOCAL_POSITION_NED)
    origin = sim.frames[0].origin
    north, east, down = pymap3d.geodetic2ned(
        gpi["lat"] * 1e-7, gpi["lon"] * 1e-7, gpi["alt"] * 1e-3, origin.lat_deg, origin.lon_deg, origin.alt_m
    )
    assert (lpn["x"], lpn["y"], lpn["z"]) == pytest.approx((north, east, down), abs=0.02)
    assert 150 < np.hypot(lpn["x"], lpn["y"]) < 350  # the origin is 150..300 m from the spawn point
    assert (lpn["vx"], lpn["vy"], lpn["vz"]) == pytest.approx((2.0, 1.0, 0.5), abs=1e-3)
    assert (gpi["vx"], gpi["vy"], gpi["vz"]) == (200, 100, 50)
    assert gpi["relative_alt"] == pytest.approx(12000, abs=20)
    other = _one(sim, MsgId.LOCAL_POSITION_NED, i=1)
    assert np.hypot(other["x"] - lpn["x"], other["y"] - lpn["y"]) > 1.0  # two vehicles, two frames


def test_home_moves_to_the_arming_point_and_the_origin_stays(sim_px4):
    sim = sim_px4
    home = _one(sim, MsgId.HOME_POSITION)
    assert (home["x"], home["y"], home["z"]) == pytest.approx((0, 0, 0), abs=1e-6)  # home = origin at start
    v = sim.vehicles[0]
    assert v.arm(1.0) == 0
    lpn = _one(sim, MsgId.LOCAL_POSITION_NED)
    home = _one(sim, MsgId.HOME_POSITION)
    assert (home["x"], home["y"]) == pytest.approx((lpn["x"], lpn["y"]), abs=0.01)
    gpi = _one(sim, MsgId.GLOBAL_POSITION_INT)
    assert (home["latitude"], home["longitude"]) == (gpi["lat"], gpi["lon"]) and gpi["relative_alt"] == 0


def test_reposition_flies_a_px4_vehicle_in_hold(sim_px4):
    sim = sim_px4
    v = sim.vehicles[0]
    replies = []
    assert c.handle_command(sim.ctx, v, 192, [-1, 0, 0, 0, 47.3978, 8.5457, 500.0], 1.0, replies.append) == 1
    v.arm(1.0)
    v.takeoff(float("nan"), 1.0)
    for _ in range(400):
        sim.tick()
    assert v.mode == "AUTO.LOITER"
    lat, lon = 47.3979, 8.5457
    assert c.handle_command(sim.ctx, v, 192, [-1, 0, 0, 0, lat, lon, 495.0], 9.0, replies.append) == 0
    for _ in range(2000):
        sim.tick()
    gpi = _one(sim, MsgId.GLOBAL_POSITION_INT, t=sim.world.time_s)
    assert gpi["lat"] == pytest.approx(lat * 1e7, abs=3) and gpi["lon"] == pytest.approx(lon * 1e7, abs=3)
    assert gpi["alt"] == pytest.approx(495000, abs=50) and v.mode == "AUTO.LOITER"


def test_gps_glitch_offsets_the_reported_position_only_while_it_lasts():
    from sim_bridge.faults import FaultSpecError, parse_gps_glitch

    glitch = parse_gps_glitch("1:5:7:20,-3.5")
    assert (glitch.sysid, glitch.t0_s, glitch.t1_s, glitch.offset_en_m) == (1, 5.0, 7.0, (20.0, -3.5))
    for bad in ("1:5:7", "1:5:7:20", "x:5:7:1,1", "1:7:5:1,1"):
        with pytest.raises(FaultSpecError, match="--gps-glitch"):
            parse_gps_glitch(bad)
    spawn = grid_spawn(2)
    sim = Simulator(spawn, SimConfig(base_port=0, ready_after_s=0.0, gps_glitches=[glitch]))
    try:
        sim.world.vel[0] = (1.0, 0.0, 0.0)
        clean = {t: _one(sim, MsgId.GLOBAL_POSITION_INT, t=t) for t in (4.9, 7.0)}
        during = _one(sim, MsgId.GLOBAL_POSITION_INT, t=5.0)
        other = _one(sim, MsgId.GLOBAL_POSITION_INT, i=1, t=5.0)
        assert (clean[4.9]["lat"], clean[4.9]["lon"]) == (clean[7.0]["lat"], clean[7.0]["lon"])  # T1 excluded
        e, n, _ = pymap3d.geodetic2enu(
            during["lat"] * 1e-7,
            during["lon"] * 1e-7,
            during["alt"] * 1e-3,
            clean[7.0]["lat"] * 1e-7,
            clean[7.0]["lon"] * 1e-7,
            clean[7.0]["alt"] * 1e-3,
        )
        assert (e, n) == pytest.approx((20.0, -3.5), abs=0.02)
        assert during["vx"] == clean[7.0]["vx"] and during["vy"] == clean[7.0]["vy"] == 100  # velocity untouched
        assert other["lat"] == _one(sim, MsgId.GLOBAL_POSITION_INT, i=1, t=4.9)["lat"]  # the other vehicle: no glitch
        assert sim.world.pos[0].tolist() == spawn.pos_enu_m[0].tolist()  # the truth is untouched
    finally:
        sim.link.close()

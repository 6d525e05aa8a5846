"""The geofence (formation/geofence.py): clearances, the setpoint limit, the mission section."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from formation import vehicle_model
from formation.frames import enu_to_geodetic
from formation.geofence import Geofence, approach_limit_m_s, clearance_m, limit_to_fence
from formation.mission import MissionError, parse_mission
from formation.vehicle_model import VehicleLimits
from live_procs import MISSIONS

SQUARE = ((0.0, 0.0), (100.0, 0.0), (100.0, 100.0), (0.0, 100.0))
L_SHAPE = ((0.0, 0.0), (100.0, 0.0), (100.0, 40.0), (40.0, 40.0), (40.0, 100.0), (0.0, 100.0))  # non-convex


def test_clearance_is_the_signed_distance_to_the_nearest_edge_of_every_area():
    fence = Geofence(inclusion=(SQUARE,), exclusion_circles=((50.0, 50.0, 10.0),), min_alt_m=2.0, max_alt_m=30.0)
    pos = np.array([[50, 5, 10], [-5, 50, 10], [50, 38, 10], [50, 50, 10], [5, 5, 29], [5, 5, 1]], dtype=float)
    assert clearance_m(fence, pos) == pytest.approx([5, -5, 2, -10, 1, -1])
    assert clearance_m(fence, pos[:, :2])[4] == pytest.approx(5)  # no altitude given, none judged
    inner_corner = clearance_m(Geofence(inclusion=(L_SHAPE,)), np.array([[60.0, 60.0], [50.0, 35.0], [35.0, 35.0]]))
    # in the L's notch, 20 m from both its edges; inside, 5 m under one; diagonal from the reflex corner (40, 40)
    assert inner_corner == pytest.approx([-20, 5, math.hypot(5, 5)])


def test_a_vehicle_at_full_speed_towards_an_edge_is_cut_to_its_stopping_speed_and_slides_along_it():
    lim = VehicleLimits()
    fence = Geofence(inclusion=(SQUARE,), margin_m=2.0)
    pos = np.array([[50.0, 10.0, 10.0], [50.0, 50.0, 10.0], [1.5, 1.5, 10.0]])
    vel = np.array([[3.0, -8.0, 0.0], [0.0, -8.0, 0.0], [-6.0, -6.0, 0.0]])
    acc = np.ones((3, 3))
    out_v, out_a = limit_to_fence(fence, pos, vel, acc, lim)
    # 8 m of room beyond the margin, braking straight from the setpoint's 8.54 m/s
    u = approach_limit_m_s(np.array([8.0]), np.hypot(3.0, 8.0), lim.max_accel_m_s2, lim.vel_time_constant_s)[0]
    assert out_v[0] == pytest.approx([3.0, -u, 0.0])  # the edge's normal only: it slides east
    assert out_v[1] == pytest.approx(vel[1])  # 48 m of room: untouched
    assert out_v[2, :2] == pytest.approx([0.0, 0.0], abs=1e-9)  # a corner within the margin: both ways cut
    assert (out_a[0] == 0).all() and (out_a[1] == 1).all()  # a cut vehicle's feed-forward is dropped


def test_a_vehicle_flown_at_full_speed_into_a_sharp_corner_stops_inside_it():
    """A 60 degree vertex straight ahead at full speed: braking into it, the acceleration is
    shared between the two edges' normals (each gets a sin 30 deg = a / 2), so a bound that gives
    each edge all of a ran 0.11 m outside. Margin 2 m; the vehicle must stay at least inside."""
    lim = VehicleLimits()
    angles = np.linspace(0.0, 2 * math.pi, 3, endpoint=False)
    fence = Geofence(inclusion=(tuple((20.0 * math.cos(t), 20.0 * math.sin(t)) for t in angles),), margin_m=2.0)
    pos, vel = np.zeros((1, 3)), np.zeros((1, 3))
    wanted = np.array([[lim.max_speed_m_s, 0.0, 0.0]])
    lowest = math.inf
    for _ in range(120):  # 6 s of ticks at 20 Hz
        cmd, ff = limit_to_fence(fence, pos, wanted, np.zeros((1, 3)), lim)
        for _ in range(5):
            pos, vel = vehicle_model.step(pos, vel, cmd, ff, 0.01, lim)
        lowest = min(lowest, float(clearance_m(fence, pos)[0]))
    assert lowest >= 0.0
    assert np.abs(vel).max() < 0.1  # and it stopped there rather than sliding out along an edge


def test_a_vehicle_that_slides_along_an_edge_and_is_told_to_stop_stops_inside_the_margin():
    """Towards a long straight edge at 45 degrees, at full speed, then a stop command at every
    moment of the approach: the vehicle brakes straight back along its velocity, so its normal
    takes only part of the acceleration. A bound that gave the normal all of a ran 0.17 m
    outside. The model is the law's own, so nothing but the bound can eat the margin: it
    must be kept whole, to 1 cm (a 10 ms physics step at 8 m/s is 8 cm of travel, of which the
    clearance sees at most the last sub-step's overshoot of the stopping point)."""
    lim = VehicleLimits()
    fence = Geofence(inclusion=(((-500.0, -100.0), (500.0, -100.0), (500.0, 100.0), (-500.0, 100.0)),), margin_m=2.0)
    lowest = math.inf
    for stop_tick in range(200, 400, 10):
        pos, vel = np.zeros((1, 3)), np.zeros((1, 3))
        wanted = np.array([[1.0, 1.0, 0.0]]) * lim.max_speed_m_s / math.sqrt(2.0)
        for k in range(500):  # 25 s at 20 Hz
            cmd, ff = limit_to_fence(fence, pos, wanted if k < stop_tick else np.zeros((1, 3)), np.zeros((1, 3)), lim)
            for _ in range(5):
                pos, vel = vehicle_model.step(pos, vel, cmd, ff, 0.01, lim)
            lowest = min(lowest, float(clearance_m(fence, pos)[0]))
    assert lowest >= fence.margin_m - 0.01


@settings(max_examples=60, deadline=None)
@given(
    radii=st.lists(st.floats(20.0, 120.0), min_size=3, max_size=9),
    commands=st.lists(st.tuples(st.floats(-math.pi, math.pi), st.floats(0.0, 1.0)), min_size=5, max_size=30),
    hole=st.booleans(),
)
def test_no_command_flies_the_laws_vehicle_model_out_of_a_random_fence(radii, commands, hole):
    """Star-shaped fences (often non-convex) about a vehicle at the origin, an exclusion circle
    beside it or not; every second a new command, any direction up to the speed limit; through
    the limit, the law's own vehicle model (first-order lag, capped acceleration) never leaves
    the fence. Margin 2 m: one tick at 8 m/s is 0.4 m of it."""
    lim = VehicleLimits()
    angles = np.linspace(0.0, 2 * math.pi, len(radii), endpoint=False)
    poly = tuple((float(r * math.cos(a)), float(r * math.sin(a))) for r, a in zip(radii, angles))
    fence = Geofence(inclusion=(poly,), exclusion_circles=((12.0, 0.0, 5.0),) if hole else ())
    pos, vel = np.zeros((1, 3)), np.zeros((1, 3))
    lowest = math.inf
    for heading, speed in commands:
        wanted = np.array([[math.cos(heading), math.sin(heading), 0.0]]) * speed * lim.max_speed_m_s
        for _ in range(20):  # 1 s of ticks
            cmd, ff = limit_to_fence(fence, pos, wanted, np.zeros((1, 3)), lim)
            for _ in range(5):  # the offline runs' physics sub-steps
                pos, vel = vehicle_model.step(pos, vel, cmd, ff, 0.01, lim)
            lowest = min(lowest, float(clearance_m(fence, pos)[0]))
    assert lowest >= 0.0


def _static(**fence):
    data = yaml.safe_load((MISSIONS / "static.yaml").read_text())
    data["geofence"] = fence
    return data


BOX = [[-30, -30], [260, -30], [260, 260], [-30, 260]]


@pytest.mark.parametrize(
    "fence, message",
    [
        (
            {"inclusion": [{"polygon_m": [[-30, -30], [190, -30], [190, 190], [-30, 190]]}]},
            "groups[0].goal_m: the goal at (200.0, 200.0) is outside the geofence",
        ),
        (
            {"exclusion": [{"center_m": [100, 100], "radius_m": 5}]},
            "groups[0].goal_m: the leader's straight leg to its goal at",
        ),
        (
            {"inclusion": [{"polygon_m": BOX}], "max_alt_m": 5},
            "groups[0].altitude_m: 10 m is not inside geofence.max_alt_m (5 m)",
        ),
        (
            {"inclusion": [{"polygon_m": [[0, 0], [1, 1]]}]},
            "geofence.inclusion[0].polygon_m: expected a list of at least 3 vertices",
        ),
        ({"inclusion": [{"center_m": [0, 0]}]}, "geofence.inclusion[0].radius_m: missing"),
        (
            {"inclusion": [{"polygon_latlon": [[47.39, 8.54], [47.40, 8.54], [95, 8.55]]}]},
            r"geofence.inclusion[0].polygon_latlon[2][0]: must be <= 90",
        ),
        ({}, "geofence: an empty fence"),
        ({"max_alt_m": 50, "action": "explode"}, "geofence.action: expected one of brake, rtl, land"),
        ({"max_alt_m": 50, "colour": "red"}, "geofence.colour: unknown field"),
    ],
)
def test_a_mission_outside_its_fence_or_with_a_bad_fence_is_refused_in_one_line(fence, message):
    with pytest.raises(MissionError) as err:
        parse_mission(_static(**fence))
    assert str(err.value).startswith(message), str(err.value)
    assert "\n" not in str(err.value)


def test_a_fence_in_lat_lon_is_the_same_fence_in_metres():
    """The box's corners in lat/lon (formation.frames, the conversion the live run uses for
    positions) read back as the box, to the millimetre."""
    m = parse_mission(_static(inclusion=[{"polygon_m": BOX}]))
    lla = enu_to_geodetic(np.array([[e, n, 0.0] for e, n in BOX]), m.origin)
    g = parse_mission(_static(inclusion=[{"polygon_latlon": lla[:, :2].tolist()}])).geofence
    assert np.array(g.inclusion[0]) == pytest.approx(np.array(BOX, dtype=float), abs=1e-3)


def test_a_mission_inside_its_fence_keeps_it():
    data = _static(inclusion=[{"polygon_m": BOX}], exclusion=[{"center_m": [160, 60], "radius_m": 15}], max_alt_m=40)
    m = parse_mission(copy.deepcopy(data))
    assert m.geofence.exclusion_circles == ((160.0, 60.0, 15.0),) and m.geofence.max_alt_m == 40.0


@pytest.mark.parametrize("seed", range(4))
def test_offline_the_static_scene_stays_inside_random_tight_fences(seed):
    """The static scene in a box 12-30 m around its starts and final slots, with two exclusion
    circles dropped at random where validation allows them (off the leader's leg): offline, on
    ideal vehicles, no vehicle is ever outside, none collides, and the run is never a breach."""
    from companion.offline import run_offline
    from formation.metrics import summarise

    rng = np.random.default_rng(seed)
    base = yaml.safe_load((MISSIONS / "static.yaml").read_text())
    group = base["groups"][0]
    points = [v["position_m"] for v in group["vehicles"]]
    points += [
        [group["goal_m"][0] + v.get("offset_m", [0, 0])[0], group["goal_m"][1] + v.get("offset_m", [0, 0])[1]]
        for v in group["vehicles"]
    ]
    lo, hi = np.min(points, axis=0) - rng.uniform(12, 30, 2), np.max(points, axis=0) + rng.uniform(12, 30, 2)
    box = [[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]]
    holes = []
    while len(holes) < 2:
        hole = {"center_m": rng.uniform(lo, hi).tolist(), "radius_m": float(rng.uniform(3, 8))}
        trial = copy.deepcopy(base)
        trial["geofence"] = {"inclusion": [{"polygon_m": box}], "exclusion": [*holes, hole]}
        try:
            parse_mission(trial)
        except MissionError:
            continue
        holes.append(hole)
    mission = parse_mission(trial)
    result = run_offline(mission)
    pos = result.trajectory.pos_m
    assert clearance_m(mission.geofence, pos.reshape(-1, 3)).min() >= 0.0
    assert result.fence_breaches == () and result.exit_code in (0, 1)
    s = summarise(
        result.plan, result.trajectory.t_s, pos, result.trajectory.vel_m_s, result.trajectory.cmd_vel_m_s, scene="s"
    )
    assert s["collisions"] == 0

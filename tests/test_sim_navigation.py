"""What the simulated estimators report against the real autopilots' traces (sim_bridge.navigation, fleet_model).

The trace statistics are re-derived here from tests/data/step-response-*.csv.gz (trimmed from
real ArduCopter 4.7.0-dev and PX4 v1.17.0 SIH SITL flights recorded 2026-12-15): hover noise
and drift, stream intervals, PX4's clock rate and relative_alt, ArduPilot's lat = lon = 0 start.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from csv_columns import Columns, read_csv, stack, where
from mavlink_wire.mavlink_enums import MsgId
from sim_bridge import navigation as nav
from sim_bridge import streams as s
from sim_bridge.fleet_model import FleetModel
from sim_bridge.mission_file import load_mission
from sim_bridge.server import SimConfig, Simulator
from sim_bridge.spawn import grid_spawn, mission_spawn

DATA = Path(__file__).resolve().parent / "data"
MISSIONS = Path(__file__).resolve().parents[1] / "missions"


def trace(name: str) -> Columns:
    return read_csv(DATA / f"step-response-{name}.csv.gz")


def lpn(df: Columns) -> Columns:
    return where(df, df["msg"] == "LPN")


def hover(df: Columns) -> Columns:
    return where(df, df["phase"] == "hover")


def window_stats(pos: np.ndarray, vel: np.ndarray) -> dict[str, np.ndarray]:
    """Per-window statistics of (samples, ..., 2) horizontal arrays, as the README computes them over the hover."""
    return {"pos_std": pos.std(axis=0), "pos_range": pos.max(axis=0) - pos.min(axis=0), "vel_std": vel.std(axis=0)}


@pytest.mark.parametrize("name", ["ardupilot", "px4"])
def test_the_traces_hover_noise_and_drift_are_a_typical_window_of_the_model(name):
    still = hover(lpn(trace(name)))
    measured = window_stats(stack(still, "e_m", "n_m"), stack(still, "vy_m_s", "vx_m_s"))
    # 100 vehicles hovering 30 s under v = 0 (PX4: offboard velocity, no position loop), sampled at 20 Hz
    n, dt = 100, 0.025
    fleet = FleetModel(name, np.tile([0.0, 0.0, 10.0], (n, 1)), np.zeros((n, 3)), seed=3, dt_s=dt)
    pos, vel = [], []
    for k in range(int(30 / dt)):
        fleet.step(np.zeros((n, 3)), np.zeros((n, 3)), dt)
        if k % 2:
            pos.append(fleet.reported_pos_enu_m[:, :2].copy()), vel.append(fleet.reported_vel_enu_m_s[:, :2].copy())
    model = window_stats(np.array(pos), np.array(vel))
    # The trace is one 30 s window of a correlated process, so its statistics scatter as much as one window's do:
    # each must lie within the 2.5-97.5 % range of the same statistic over the model's 200 windows (100 vehicles x
    # 2 axes; a quantile from 200 draws is good to about +-1.5 percentile points).
    for key, values in measured.items():
        lo, hi = np.percentile(model[key], [2.5, 97.5])
        assert ((lo <= values) & (values <= hi)).all(), (key, values, (lo, hi))


def test_px4_velocity_noise_sample_to_sample_matches_the_trace():
    still = hover(lpn(trace("px4")))
    measured = np.sqrt(np.mean(np.diff(stack(still, "vx_m_s", "vy_m_s"), axis=0).std(axis=0) ** 2))
    n, dt = 50, 0.025
    fleet = FleetModel("px4", np.tile([0.0, 0.0, 10.0], (n, 1)), np.zeros((n, 3)), seed=4, dt_s=dt)
    vel = []
    for k in range(int(30 / dt)):
        fleet.step(np.zeros((n, 3)), np.zeros((n, 3)), dt)
        if k % 2:
            vel.append(fleet.reported_vel_enu_m_s[:, :2].copy())
    model = np.sqrt(np.mean(np.diff(np.array(vel), axis=0).std(axis=0) ** 2))
    # the difference of white noise dominates; a std from 600 samples is good to 1/sqrt(2 x 600) = 3 %, the trace's
    # two axes differ (0.007 / 0.024 m/s): 15 % covers the RMS of both
    assert model == pytest.approx(measured, rel=0.15)


@pytest.mark.parametrize("name", ["ardupilot", "px4"])
def test_stream_intervals_are_the_traces(name):
    samples = lpn(trace(name))["time_boot_ms"]
    values, counts = np.unique(np.diff(samples), return_counts=True)
    p = nav.NAV_DEFAULTS[name]
    table = s.StreamTable(name, lambda t: nav.send_time_s(p, t))
    table.add_slots([0], 0.0)
    table.set_rate_hz(0, MsgId.LOCAL_POSITION_NED, 20.0, 0.0)
    stamps, t = [], 0.0
    while t < 60.0:
        t += 0.02 * p.clock_rate  # 50 Hz physics on the vehicle's clock
        due = table.due_stamped(t).get(MsgId.LOCAL_POSITION_NED)
        if due is not None:
            stamps.extend(due[1].tolist())
    intervals_ms = np.round(np.diff(stamps) * 1000).astype(int)
    assert abs(intervals_ms.mean() - np.diff(samples).mean()) < 0.5  # 20 Hz on the vehicle clock: 50 ms mean
    if name == "px4":  # the two most common intervals of the trace (48 / 56 ms), nothing else
        assert set(intervals_ms) == set(values[np.argsort(counts)[-2:]])
        share_56 = np.mean(intervals_ms == 56)
        assert share_56 == pytest.approx(counts[values == 56][0] / counts.sum(), abs=0.05)  # 25 % vs the trace's 28 %
    else:  # ArduPilot: 50 ms +- 1
        assert intervals_ms.min() >= values.min() and intervals_ms.max() <= values.max()


def test_px4_clock_runs_slow_like_the_trace():
    df = lpn(trace("px4"))
    rate = np.polyfit(df["wall_time_s"], df["time_boot_ms"] / 1000.0, 1)[0]
    # the trace's slope over 3 minutes; the README gives 0.972-0.987 over shorter spans
    assert nav.NAV_DEFAULTS["px4"].clock_rate == pytest.approx(rate, abs=0.002)
    sim = Simulator(grid_spawn(1), SimConfig(personality="px4", base_port=0, ready_after_s=0.0))
    try:
        for _ in range(500):
            sim.tick()
        assert sim.host_time_s == pytest.approx(10.0)
        assert sim.world.time_s == pytest.approx(10.0 * 0.976)  # everything the vehicle stamps is on its clock
        ((_, gpi),) = sim.telemetry.build(MsgId.GLOBAL_POSITION_INT, np.array([0]), sim.world.time_s)
        assert gpi.fields["time_boot_ms"] == int(sim.world.time_s * 1000)
        assert sim.report()["vehicle_time_s"] == pytest.approx(9.76)
    finally:
        sim.link.close()


def test_ardupilot_sends_lat_lon_zero_before_it_has_a_position():
    df = trace("ardupilot")
    gpi = where(df, (df["msg"] == "GPI") & (df["phase"] == "init"))
    zero = where(gpi, (gpi["lat_deg"] == 0) & (gpi["lon_deg"] == 0))
    seconds = (zero["time_boot_ms"].max() - gpi["time_boot_ms"].min()) / 1000
    assert nav.NAV_DEFAULTS["ardupilot"].no_position_s == pytest.approx(seconds, abs=0.1)  # one 50 ms sample either way
    sim = Simulator(grid_spawn(1), SimConfig(personality="ardupilot", base_port=0, ready_after_s=10.0))
    try:
        for t_s, has_position in ((0.0, False), (7.4, False), (7.6, True)):
            ((_, msg),) = sim.telemetry.build(MsgId.GLOBAL_POSITION_INT, np.array([0]), t_s)
            assert (msg.fields["lat"] != 0 and msg.fields["lon"] != 0) == has_position, t_s
        assert sim.telemetry.build(MsgId.LOCAL_POSITION_NED, np.array([0]), 7.6) == []  # LPN only once ready
    finally:
        sim.link.close()


def test_px4_relative_alt_jumps_against_the_local_z_while_alt_stays_with_it():
    df = trace("px4")
    g, loc = where(df, df["msg"] == "GPI"), lpn(df)
    trace_dev = g["rel_alt_m"] - np.interp(g["time_boot_ms"], loc["time_boot_ms"], -loc["d_m"])
    trace_dev = trace_dev - np.median(trace_dev)
    sim = Simulator(mission_spawn(load_mission(MISSIONS / "static.yaml")), SimConfig(personality="px4", base_port=0))
    try:
        frame = sim.frames[0]
        dev, alt_err = [], []
        for k in range(int(150 / 0.02)):
            sim.tick()
            if k % 25:
                continue
            t = sim.world.time_s
            ((_, gpi),) = sim.telemetry.build(MsgId.GLOBAL_POSITION_INT, np.array([0]), t)
            ((_, lp),) = sim.telemetry.build(MsgId.LOCAL_POSITION_NED, np.array([0]), t)
            alt_m, rel_m = gpi.fields["alt"] / 1000, gpi.fields["relative_alt"] / 1000
            alt_err.append(alt_m - (frame.origin.alt_m - lp.fields["z"]))
            dev.append((t, rel_m - (alt_m - sim.telemetry.home_lla(sim.vehicles[0])[2])))
    finally:
        sim.link.close()
    t, d = np.array(dev).T
    assert np.abs(alt_err).max() < 0.005  # alt (AMSL) is the local z on the origin's altitude (mm wire units)
    early = d[t < 110]  # the home altitude moves for 120 s after takeoff (airborne start: from t = 0)
    assert np.abs(early).max() <= np.abs(trace_dev).max() + 0.01 and np.abs(early).max() > 0.5
    # std of a piecewise-constant process sampled 220 times, ~75 changes: sampling error about 0.46 / sqrt(75 / 2)
    assert early.std() == pytest.approx(trace_dev.std(ddof=1), abs=0.2)  # the trace's sample std
    late = d[t > 125]
    assert np.ptp(late) < 0.002  # "in final0 the difference was constant again"


def test_gauss_markov_position_error_has_its_std_and_correlation_time_and_is_independent_per_vehicle():
    p = nav.NavParams(pos_err_std_xy_m=0.5, pos_err_std_z_m=0.8, pos_err_tau_s=20.0)
    n, dt = 4000, 0.5
    rng = np.random.default_rng(11)
    state = nav.initial_nav_state(p, np.zeros((n, 3)), np.zeros((n, 3)), dt, rng)
    start = state.pos_err_enu_m.copy()
    for _ in range(int(20.0 / dt)):
        state = nav.nav_step(p, state, np.zeros((n, 3)), np.zeros((n, 3)), dt, rng)
    err = state.pos_err_enu_m
    # std estimated from 4000 draws: relative error 1/sqrt(2 x 4000) = 1.1 %; 4 % is over 3 sigma
    assert err.std(axis=0) == pytest.approx([0.5, 0.5, 0.8], rel=0.04)
    # correlation after one tau is exp(-1) = 0.37; its estimate from 4000 pairs has std (1 - 0.37^2) / sqrt(4000)
    corr = [np.corrcoef(start[:, a], err[:, a])[0, 1] for a in range(3)]
    assert np.allclose(corr, np.exp(-1), atol=0.05)
    # vehicles are independent: correlation of neighbours within 4 / sqrt(n)
    assert abs(np.corrcoef(err[:-1, 0], err[1:, 0])[0, 1]) < 4 / np.sqrt(n)


def test_runs_repeat_with_a_seed_and_differ_without_it():
    def reported(seed: int) -> np.ndarray:
        fleet = FleetModel("px4", np.zeros((3, 3)), np.zeros((3, 3)), seed=seed)
        for _ in range(50):
            fleet.step(np.ones((3, 3)), np.zeros((3, 3)), 0.02)
        return fleet.reported_pos_enu_m

    assert (reported(7) == reported(7)).all() and not np.allclose(reported(7), reported(8))


def test_report_latency_delays_the_reported_truth():
    dt = 0.02
    fleet = FleetModel(
        "ardupilot",
        np.zeros((1, 3)),
        np.zeros((1, 3)),
        seed=1,
        dt_s=dt,
        vehicle_params={"wander_std_m_s": 0.0},
        nav_params={"latency_s": 0.1, "pos_err_std_xy_m": 0.0, "pos_err_std_z_m": 0.0, "vel_noise_std_m_s": 0.0},
    )
    truth = []
    for _ in range(100):
        fleet.step(np.array([[2.0, 0.0, 0.0]]), np.zeros((1, 3)), dt)
        truth.append(fleet.pos_enu_m.copy())
    assert fleet.reported_pos_enu_m == pytest.approx(truth[-6], abs=1e-12)  # 5 steps of 0.02 s before the last


def test_ideal_navigation_reports_the_truth_exactly():
    fleet = FleetModel("ideal", np.array([[1.0, 2.0, 3.0]]), np.array([[0.5, 0.0, 0.0]]))
    fleet.step(np.array([[1.0, 0.0, 0.0]]), np.zeros((1, 3)), 0.02)
    fleet.pos_enu_m[0] = (7.0, 8.0, 9.0)  # written in place, read back at once
    assert (fleet.reported_pos_enu_m == fleet.pos_enu_m).all() and (
        fleet.reported_vel_enu_m_s == fleet.vel_enu_m_s
    ).all()


def test_nav_overrides_name_the_option_and_the_field():
    with pytest.raises(ValueError, match=r"--nav-param: unknown name 'gps_m'"):
        nav.with_nav_overrides(nav.NavParams(), {"gps_m": 1.0})
    with pytest.raises(ValueError, match=r"--nav-param: clock_rate must be a finite number > 0"):
        nav.with_nav_overrides(nav.NavParams(), {"clock_rate": 0.0})

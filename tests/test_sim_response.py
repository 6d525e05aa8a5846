"""The velocity-loop models against the real autopilots' step responses (sim_bridge.response, pure numpy).

The reference numbers were measured on real ArduCopter 4.7.0-dev and PX4 v1.17.0 SIH SITL
step responses recorded 2026-12-15, whose data is in tests/data/step-response-*.csv.gz: a
normalised curve table and per-step figures, written out below. Each tolerance says why it is what it is.
"""

from __future__ import annotations

import numpy as np
import pytest

from formation.vehicle_model import VehicleLimits
from formation.vehicle_model import step as ideal_step
from sim_bridge import response as r

DT = 0.02
T_TABLE = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 7.0, 9.5]
CURVES = {  # % of the step at T_TABLE after the setpoint change (vehicle clock), means over 6 (3 m/s) / 2 (1 m/s) steps
    ("ardupilot", 3): [0, 1, 4, 8, 14, 22, 40, 58, 77, 87, 95, 98, 99, 102, 102, 101, 100],
    ("ardupilot", 1): [2, 4, 11, 23, 38, 51, 72, 85, 93, 97, 99, 100, 101, 103, 103, 102, 101],
    ("px4", 3): [0, 5, 15, 27, 38, 47, 60, 67, 72, 74, 77, 80, 81, 85, 86, 90, 93],
    ("px4", 1): [-1, 4, 13, 26, 38, 49, 63, 71, 76, 77, 79, 82, 83, 87, 88, 92, 89],
}
# The README's across-step spread is +-1-2 points for ArduPilot: 4 points is twice it (the 1 m/s row is the mean of
# only two steps, so its own uncertainty is that spread again). For PX4 the spread is +-5-10 points: 10 points.
CURVE_TOL_POINTS = {"ardupilot": 4.0, "px4": 10.0}


def run(params, schedule, v0=0.0, axis=1):
    """One vehicle flown through [(velocity, seconds), ...] along ``axis`` (ENU; 1 = north); (t, v, pos) arrays."""
    state = r.initial_state(params, np.array([[0.0, 0.0, 10.0]]), np.eye(3)[axis][None] * v0, DT)
    ts, vs, ps = [], [], []
    t = 0.0
    for vel, seconds in schedule:
        cmd = np.eye(3)[axis][None] * vel
        for _ in range(int(round(seconds / DT))):
            state = r.step(params, state, cmd, np.zeros((1, 3)), DT)
            t += DT
            ts.append(t), vs.append(state.vel_enu_m_s[0, axis]), ps.append(state.pos_enu_m[0, axis])
    return np.array(ts), np.array(vs), np.array(ps)


def crossing_s(t, frac, level):
    """First time the fraction of the step reaches ``level`` (linear interpolation between physics ticks)."""
    k = int(np.argmax(frac >= level))
    return float(np.interp(level, frac[k - 1 : k + 1], t[k - 1 : k + 1]))


def peak_accel_20hz(t, v):
    """The README's acceleration: central difference over +-2 samples of a 20 Hz stream (+-100 ms)."""
    v20 = np.interp(np.arange(0.05, t[-1], 0.05), t, v)
    return float(np.max(np.abs(v20[4:] - v20[:-4]) / 0.2))


@pytest.mark.parametrize("name,amp", sorted(CURVES))
def test_step_response_follows_the_autopilots_normalised_curve(name, amp):
    t, v, _ = run(r.DEFAULTS[name], [(amp, 10.0)])
    model = 100 * np.interp(T_TABLE, t, v) / amp
    assert np.abs(model - CURVES[(name, amp)]).max() <= CURVE_TOL_POINTS[name], np.round(model)


@pytest.mark.parametrize(
    "amp,delay_s,rise_s,overshoot_pct,accel_m_s2",
    [
        (3.0, 0.44, 1.16, 2.1, 2.77),  # README, mean (min-max): 0.44 (0.43-0.45), 1.16 (1.13-1.20), 2.1 (1.4-2.6), 2.77
        (1.0, 0.28, 0.85, 2.9, 1.40),  # 0.28 (0.26-0.30), 0.85 (0.82-0.88), 2.9 (2.8-3.0), 1.40
    ],
)
def test_ardupilot_s_curve_delay_rise_overshoot_and_acceleration(amp, delay_s, rise_s, overshoot_pct, accel_m_s2):
    t, v, _ = run(r.ArduPilotParams(), [(amp, 10.0)])
    frac = v / amp
    t10 = crossing_s(t, frac, 0.1)
    # times: the README's min-max half-width (0.01-0.04 s) plus the 50 ms sample period it timed them on, halved
    assert t10 == pytest.approx(delay_s, abs=0.05)
    assert crossing_s(t, frac, 0.9) - t10 == pytest.approx(rise_s, abs=0.06)
    # overshoot: the README's 1.4-3.0 % over all steps: +-1 point
    assert 100 * (frac.max() - 1) == pytest.approx(overshoot_pct, abs=1.0)
    # acceleration: the peak of a noise-free 20 Hz central difference; the README's range is 2.72-2.81 (+-0.05),
    # plus 0.1 for the 1 m/s peak that the lag-shaped model rounds off
    assert peak_accel_20hz(t, v) == pytest.approx(accel_m_s2, abs=0.12)


def test_ardupilot_reversals_every_2_s_reach_the_traces_speed():
    t, v, _ = run(r.ArduPilotParams(), [(2.0, 2.0), (-2.0, 2.0)] * 4)
    at_reversal = [abs(np.interp(2.0 * k, t, v)) for k in range(2, 8)]  # the 0 -> +2 step excluded, as in the README
    assert np.allclose(at_reversal, 1.66, atol=0.06)  # README 1.66 (1.63-1.70): the range plus 0.02


def test_ardupilot_velocity_commands_hold_position_and_return_to_the_same_spot():
    t, v, pos = run(r.ArduPilotParams(), [(0.0, 10.0), (3.0, 10.0), (0.0, 10.0), (-3.0, 10.0), (0.0, 10.0)])
    assert np.abs(pos[t <= 10.0]).max() < 1e-6  # v = 0 from rest: no drift at all without noise
    assert pos.max() > 29.0  # it did fly 30 m north
    # the command integrates to zero, and the position target with it; the vehicle ends on it to within
    # the tracking error that is left 10 s after a stop (the trace: "back at the same north coordinate")
    assert abs(pos[-1]) < 0.02


def test_px4_creeps_on_the_integrator_pole_without_overshoot_or_position_hold():
    t, v, pos = run(r.Px4Params(), [(3.0, 10.0), (0.0, 10.0), (-3.0, 10.0), (0.0, 10.0)])
    first = t <= 10.0
    frac = v[first] / 3.0
    assert frac.max() < 1.0  # no overshoot (README: 0 % on every step)
    assert 100 * np.interp(1.0, t, v) / 3.0 == pytest.approx(67, abs=10)  # "two thirds in 1 s", +-10 points spread
    err = 1.0 - frac
    tau_s = 4.0 / np.log(np.interp(3.0, t[first], err) / np.interp(7.0, t[first], err))
    assert 6.0 <= tau_s <= 7.0  # "creeps the rest with a 6-7 s time constant" (pole -0.15 1/s: 6.7 s)
    # no position loop: after +3 / -3 m/s the lag of the creep is never made up
    assert abs(pos[-1]) > 0.5


def test_px4_delay_reversals_and_acceleration_match_the_trace():
    t, v, _ = run(r.Px4Params(), [(3.0, 10.0)])
    # README 0.26 (0.23-0.31) s: the range, plus half a 50 ms sample
    assert crossing_s(t, v / 3.0, 0.1) == pytest.approx(0.26, abs=0.06)
    # README 3.31 (3.08-3.53) m/s^2 on 3 m/s steps: the model must lie in that range
    assert 3.08 <= peak_accel_20hz(t, v) <= 3.53
    t, v, _ = run(r.Px4Params(), [(2.0, 2.0), (-2.0, 2.0)] * 4)
    at_reversal = [abs(np.interp(2.0 * k, t, v)) for k in range(2, 8)]
    # README 1.42 (1.39-1.45): the model alternates by +-0.05 around it (the slow pole is excited one way, then the
    # other), so the range widened by that
    assert np.allclose(at_reversal, 1.42, atol=0.1)


@pytest.mark.parametrize("name", ["ardupilot", "px4"])
def test_acceleration_feed_forward_shortens_the_lag_on_a_ramp(name):
    p = r.DEFAULTS[name]
    ramp_m_s2 = 1.0

    def lag_s(with_ff: bool) -> float:
        state = r.initial_state(p, np.zeros((1, 3)), np.zeros((1, 3)), DT)
        for k in range(1, 201):  # a 4 s ramp at 1 m/s^2
            cmd = np.array([[0.0, ramp_m_s2 * k * DT, 0.0]])
            ff = np.array([[0.0, ramp_m_s2 if with_ff else 0.0, 0.0]])
            state = r.step(p, state, cmd, ff, DT)
        return (ramp_m_s2 * 200 * DT - state.vel_enu_m_s[0, 1]) / ramp_m_s2

    if name == "ardupilot":  # the feed-forward enters the shaping: most of the lag goes
        assert lag_s(True) < 0.5 * lag_s(False)
    else:  # PX4 adds it to the PID output, but has no drag feed-forward: the growing drag (k_d v) that only the
        # integrator cancels keeps most of the lag; the feed-forward removes part of the a / (P + k_d) share (0.36 s)
        assert lag_s(True) < lag_s(False) - 0.1


def test_ideal_model_is_the_controllers_own_step():
    limits = VehicleLimits()
    pos, vel = np.array([[0.0, 0.0, 5.0], [3.0, 1.0, 8.0]]), np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.5]])
    cmd, ff = np.array([[2.0, 1.0, 0.0], [-1.0, 0.0, 0.5]]), np.array([[0.1, 0.0, 0.0], [0.0, 0.2, 0.0]])
    wind = np.array([3.0, 0.0, 0.0])
    state = r.step(
        r.IdealParams(limits),
        r.initial_state(r.IdealParams(limits), pos, vel, DT),
        cmd,
        ff,
        DT,
        r.Disturbance(air_vel_enu_m_s=wind),
    )
    want_pos, want_vel = ideal_step(pos, vel, cmd, ff, DT, limits, wind)
    assert (state.pos_enu_m == want_pos).all() and (state.vel_enu_m_s == want_vel).all()


@pytest.mark.parametrize("name", ["ardupilot", "px4"])
def test_vehicles_are_independent_and_reset_touches_only_the_masked_one(name):
    p = r.DEFAULTS[name]
    pos = np.array([[0.0, 0.0, 10.0], [20.0, 0.0, 10.0]])
    both = r.initial_state(p, pos, np.zeros((2, 3)), DT)
    alone = r.initial_state(p, pos[:1], np.zeros((1, 3)), DT)
    cmd = np.array([[1.0, 2.0, 0.0], [-3.0, 0.0, 0.5]])
    for _ in range(100):
        both = r.step(p, both, cmd, np.zeros((2, 3)), DT)
        alone = r.step(p, alone, cmd[:1], np.zeros((1, 3)), DT)
    assert np.allclose(both.pos_enu_m[0], alone.pos_enu_m[0]) and np.allclose(both.vel_enu_m_s[0], alone.vel_enu_m_s[0])
    reset = r.reset(p, both, np.array([False, True]), keep_integrator=False)
    assert (reset.tgt_pos_enu_m[1] == both.pos_enu_m[1]).all() and (
        reset.tgt_vel_enu_m_s[1] == both.vel_enu_m_s[1]
    ).all()
    for field in ("tgt_pos_enu_m", "tgt_vel_enu_m_s", "tgt_acc_enu_m_s2", "vel_integ_m", "acc_enu_m_s2"):
        assert (getattr(reset, field)[0] == getattr(both, field)[0]).all(), field


def test_wind_is_rejected_by_ardupilot_position_hold_and_slowly_by_px4():
    wind = r.Disturbance(air_vel_enu_m_s=np.array([[5.0, 0.0, 0.0]]))
    out = {}
    for name in ("ardupilot", "px4"):
        p = r.DEFAULTS[name]
        state = r.initial_state(p, np.zeros((1, 3)), np.zeros((1, 3)), DT)
        east = []
        for _ in range(int(60 / DT)):
            state = r.step(p, state, np.zeros((1, 3)), np.zeros((1, 3)), DT, wind)
            east.append(state.pos_enu_m[0, 0])
        out[name] = np.array(east)
    # ArduPilot: the integrator takes over the drag (0.3 x 5 = 1.5 m/s^2) and the position loop brings it back
    assert out["ardupilot"].max() < 2.0 and abs(out["ardupilot"][-1]) < 0.05
    # PX4 under v = 0: pushed downwind at first (5 m/s^2 of drag against P + k_d = 2.8 1/s: about 1.8 m/s), the
    # integrator brings the speed back to zero on its slow pole, but the distance is never made up
    speed = np.diff(out["px4"]) / DT
    assert speed.max() > 1.0 and abs(speed[-1]) < 0.1 and out["px4"][-1] > 5.0


def test_overrides_name_the_option_and_the_field():
    assert r.with_overrides(r.Px4Params(), {"dead_time_s": 0.2}).dead_time_s == 0.2
    with pytest.raises(ValueError, match=r"--vehicle-param: unknown name 'dead_time_s' for the ardupilot model"):
        r.with_overrides(r.ArduPilotParams(), {"dead_time_s": 0.2})
    with pytest.raises(ValueError, match=r"--vehicle-param: jerk_max_xy_m_s3 must be a finite number > 0"):
        r.with_overrides(r.ArduPilotParams(), {"jerk_max_xy_m_s3": 0.0})
    with pytest.raises(ValueError, match="ideal model has no parameters"):
        r.with_overrides(r.IdealParams(), {"drag_1_s": 1.0})


def test_every_model_parameter_is_in_the_readme_table_with_its_defaults():
    from dataclasses import fields
    from pathlib import Path

    from sim_bridge.navigation import NAV_DEFAULTS, NavParams

    doc = (Path(__file__).resolve().parents[1] / "sim_bridge" / "README.md").read_text()
    rows = {
        line.split("`")[1]: [c.strip() for c in line.split("|")] for line in doc.splitlines() if line.startswith("| `")
    }
    for cls, defaults in (
        (r.ArduPilotParams, (r.ArduPilotParams(), None)),
        (r.Px4Params, (None, r.Px4Params())),
        (NavParams, (NAV_DEFAULTS["ardupilot"], NAV_DEFAULTS["px4"])),
    ):
        for f in fields(cls):
            assert f.name in rows, f"{cls.__name__}.{f.name} is not in sim_bridge/README.md"
            for column, obj in zip((3, 4), defaults):
                if obj is not None:
                    assert rows[f.name][column] == f"{getattr(obj, f.name):g}", (f.name, rows[f.name])

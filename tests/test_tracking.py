"""formation.tracking: the boost of an autopilot's velocity loop, on the simulator's PX4 model."""

from __future__ import annotations

import numpy as np

from formation.tracking import initial_tracking, track
from formation.vehicle_model import VehicleLimits, clip_norm
from sim_bridge import wind
from sim_bridge.fleet_model import FleetModel

LIMITS = VehicleLimits(max_speed_m_s=8.0, max_accel_m_s2=3.0, vel_time_constant_s=0.3)
DT, PHYS_DT = 0.05, 0.01  # the shipped missions' 20 Hz control period; the simulator's physics step


def fly(want, n, seconds, tracking, wind_params=wind.WindParams(), seed=3):
    """n PX4-model vehicles flown for ``seconds`` with the law's command ``want(t)`` (N, 3),
    through tracking or not; (true velocities, setpoints sent) per control tick."""
    fleet = FleetModel(
        "px4", np.tile([0.0, 0.0, 10.0], (n, 1)), np.zeros((n, 3)), seed=seed, wind=wind_params, dt_s=PHYS_DT
    )
    state = initial_tracking(np.zeros((n, 3)))
    vels, sents = [], []
    for k in range(int(round(seconds / DT))):
        _, vel = fleet.reported()
        cmd = want(k * DT)
        sent = cmd
        if tracking:
            sent, state = track(LIMITS, state, cmd, vel, DT, np.ones(n, dtype=bool))
        for _ in range(int(round(DT / PHYS_DT))):
            fleet.step(sent, np.zeros((n, 3)), PHYS_DT)
        vels.append(fleet.state.vel_enu_m_s.copy())
        sents.append(sent.copy())
    return np.array(vels), np.array(sents)


def test_tracking_cuts_the_px4_models_velocity_error_in_gusts_by_a_third_or_more():
    # Hovering in 5 m/s wind with 1.5 m/s gusts. The gust reaches the velocity error through the drag
    # (1 /s) against the loop's P (1.8 /s): error ~ drag / (P + drag) of the gust; tracking doubles P,
    # so ~ 2.8 / 4.6 = 0.61 of it at the frequencies the loop covers. 0.75 leaves room for the
    # higher frequencies, which the dead time and the reports' lag leave uncorrected.
    gusty = wind.WindParams(mean_enu_m_s=(3.536, -3.536, 0.0), gust_std_m_s=1.5)
    n, settle = 24, int(40 / DT)  # the wind's onset creeps out on PX4's integrator (6.7 s) by 40 s

    def hover(t):
        return np.zeros((n, 3))

    plain, _ = fly(hover, n, 160.0, tracking=False, wind_params=gusty)
    boosted, _ = fly(hover, n, 160.0, tracking=True, wind_params=gusty)
    err_plain = np.median(np.linalg.norm(plain[settle:, :, :2], axis=-1))
    err_boosted = np.median(np.linalg.norm(boosted[settle:, :, :2], axis=-1))
    assert err_boosted < 0.75 * err_plain, (err_plain, err_boosted)


def test_tracking_step_response_is_faster_and_does_not_oscillate():
    # A 3 m/s step in still air: PX4's own loop covers P / (P + drag) = 64 % at once and creeps after on
    # its integrator (the traces). Doubled P covers 3.6 / 4.6 = 78 %, so the creep starts 22 % short
    # rather than 36 %: on one exponential, 10 % short comes after ln(2.2) / ln(3.6) = 0.62 of the time;
    # < 0.7. The overshoot stays below 10 % (a loop with its phase margin, about 55 deg, overshoots by
    # a few per cent; a ringing one by far more).
    def step(t):
        return np.tile([0.0, 3.0 if t >= 1.0 else 0.0, 0.0], (1, 1))

    plain, _ = fly(step, 1, 12.0, tracking=False)
    boosted, _ = fly(step, 1, 12.0, tracking=True)
    t = np.arange(len(plain)) * DT

    def rise_90(v):
        return t[np.argmax(v[:, 0, 1] >= 2.7)] - 1.0

    assert rise_90(boosted) < 0.7 * rise_90(plain), (rise_90(plain), rise_90(boosted))
    assert boosted[:, 0, 1].max() < 3.3


def test_tracking_keeps_setpoints_within_the_speed_and_per_tick_acceleration_limits():
    rng = np.random.default_rng(5)
    n = 50
    state = initial_tracking(np.zeros((n, 3)))
    previous = np.zeros((n, 2))
    for _ in range(200):
        cmd = clip_norm(rng.normal(0.0, 6.0, (n, 3)), LIMITS.max_speed_m_s)
        vel = rng.normal(0.0, 6.0, (n, 3))  # reports far from the commands: the boost is large
        sent, state = track(LIMITS, state, cmd, vel, DT, np.ones(n, dtype=bool))
        assert np.all(np.linalg.norm(sent[:, :2], axis=1) <= LIMITS.max_speed_m_s + 1e-9)
        assert np.all(np.linalg.norm(sent[:, :2] - previous, axis=1) <= LIMITS.max_accel_m_s2 * DT + 1e-9)
        assert np.array_equal(sent[:, 2], cmd[:, 2])  # the vertical axis is the law's
        previous = sent[:, :2]


def test_untracked_rows_are_the_commands_and_unknown_reports_give_no_nan():
    n = 4
    state = initial_tracking(np.zeros((n, 3)))
    cmd = np.tile([1.0, 2.0, 0.5], (n, 1))
    vel = np.zeros((n, 3))
    vel[2] = np.nan  # a vehicle never heard
    on = np.array([True, False, True, True])
    sent, state = track(LIMITS, state, cmd, vel, DT, on)
    assert np.array_equal(sent[1], cmd[1])
    assert np.isfinite(sent).all() and np.isfinite(state.model_vel_m_s).all()

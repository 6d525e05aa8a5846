"""The shared point-mass model: limits, tracking, exact integration."""

import numpy as np
import pytest

from formation.vehicle_model import VehicleLimits, clip_norm, limit_velocity, step

LIM = VehicleLimits(
    max_speed_m_s=5.0, max_accel_m_s2=2.0, max_climb_m_s=2.0, max_descent_m_s=1.0, vel_time_constant_s=0.3
)


def test_tracks_a_commanded_velocity():
    pos, vel = np.zeros((1, 3)), np.zeros((1, 3))
    for _ in range(500):
        pos, vel = step(pos, vel, np.array([[3.0, -1.0, 0.5]]), np.zeros((1, 3)), 0.02, LIM)
    np.testing.assert_allclose(vel[0], [3.0, -1.0, 0.5], atol=1e-6)


def test_limits_hold_whatever_is_asked():
    pos, vel = np.zeros((2, 3)), np.zeros((2, 3))
    cmd = np.array([[100.0, 0, 10.0], [0, -100.0, -10.0]])
    for _ in range(300):
        new_pos, new_vel = step(pos, vel, cmd, np.full((2, 3), 50.0), 0.02, LIM)
        acc = np.linalg.norm(new_vel - vel, axis=1) / 0.02
        assert acc.max() <= LIM.max_accel_m_s2 + 1e-9
        pos, vel = new_pos, new_vel
        assert np.linalg.norm(vel[:, :2], axis=1).max() <= 5.0 + 1e-9
        assert vel[:, 2].max() <= 2.0 + 1e-9 and vel[:, 2].min() >= -1.0 - 1e-9


def test_constant_acceleration_is_integrated_exactly():
    pos, vel = np.zeros((1, 3)), np.array([[1.0, 0, 0]])
    lim = VehicleLimits(max_speed_m_s=100, max_accel_m_s2=100, vel_time_constant_s=1e9)
    new_pos, new_vel = step(pos, vel, vel, np.array([[2.0, 0, 0]]), 0.5, lim)
    np.testing.assert_allclose(new_pos[0, 0], 1.0 * 0.5 + 0.5 * 2.0 * 0.25)
    np.testing.assert_allclose(new_vel[0, 0], 2.0)


def test_large_step_does_not_overshoot():
    pos, vel = np.zeros((1, 3)), np.zeros((1, 3))
    lim = VehicleLimits(max_accel_m_s2=100.0, vel_time_constant_s=0.1)
    _, vel = step(pos, vel, np.array([[2.0, 0, 0]]), np.zeros((1, 3)), 0.5, lim)
    assert vel[0, 0] <= 2.0 + 1e-12


def test_wind_pushes_and_the_loop_rejects_most_of_it():
    pos, vel = np.zeros((1, 3)), np.zeros((1, 3))
    for _ in range(500):
        pos, vel = step(pos, vel, np.zeros((1, 3)), np.zeros((1, 3)), 0.02, LIM, wind_m_s=np.array([5.0, 0, 0]))
    assert 0.2 < vel[0, 0] < 1.5


def test_clip_norm_rows():
    out = clip_norm(np.array([[3.0, 4.0], [0.3, 0.4]]), 1.0)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), [1.0, 0.5])


def test_clip_norm_takes_a_limit_per_row_and_keeps_a_nan():
    vec = np.array([[3.0, 4.0], [3.0, 4.0], [np.nan, 1.0]])
    out = clip_norm(vec, np.array([1.0, 10.0, 1.0]))
    np.testing.assert_allclose(np.linalg.norm(out[:2], axis=1), [1.0, 5.0])
    assert np.isnan(out[2, 0]) and out[2, 1] == 1.0
    assert vec[0, 0] == 3.0  # the input is left as it was
    with pytest.raises(ValueError, match="one limit or 3"):
        clip_norm(vec, np.ones(2))


def test_limit_velocity_caps_the_horizontal_speed_and_the_climb_and_descent():
    out = limit_velocity(np.array([[6.0, 8.0, 5.0], [0.3, 0.4, -5.0]]), LIM)
    np.testing.assert_allclose(out, [[3.0, 4.0, 2.0], [0.3, 0.4, -1.0]])


def test_the_step_leaves_its_inputs_and_takes_one_wind_or_one_per_vehicle():
    pos, vel = np.zeros((2, 3)), np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.5]])
    cmd, ff = np.array([[3.0, 0.0, 0.0], [0.0, -1.0, 0.0]]), np.zeros((2, 3))
    wind = np.array([4.0, -2.0, 0.0])
    one = step(pos, vel, cmd, ff, 0.02, LIM, wind_m_s=wind)
    each = step(pos, vel, cmd, ff, 0.02, LIM, wind_m_s=np.tile(wind, (2, 1)))
    still = step(pos, vel, cmd, ff, 0.02, LIM)
    assert all(np.array_equal(a, b) for a, b in zip(one, each))
    assert not np.array_equal(one[1], still[1])  # no wind is still air, not a zero wind's drag
    assert np.array_equal(pos, np.zeros((2, 3))) and vel[1, 1] == 2.0


def test_dead_reckoned_flies_on_for_the_time_out_then_brakes_to_a_stop():
    from formation.vehicle_model import dead_reckoned

    pos = np.array([[0.0, 0.0, 10.0]] * 4)
    vel = np.array([[4.0, 0.0, 0.5]] * 4)
    age = np.array([0.5, 3.0, 4.0, 60.0])
    pos2, vel2 = dead_reckoned(pos, vel, age, np.full(4, 3.0), decel_m_s2=2.0)
    # on at 4 m/s for min(age, 3 s); then 2 m/s^2 of braking: 1 s of it leaves 2 m/s after 3 m,
    # a full stop takes 2 s and 4 m
    assert pos2[:, 0].tolist() == pytest.approx([2.0, 12.0, 15.0, 16.0])
    assert vel2[:, 0].tolist() == pytest.approx([4.0, 4.0, 2.0, 0.0])
    assert np.all(pos2[:, 2] == 10.0) and np.all(vel2[:, 2] == 0.0)  # the height is taken as held
    assert np.all(dead_reckoned(pos, np.zeros((4, 3)), age, np.full(4, 3.0), 2.0)[0] == pos)  # hovering stays

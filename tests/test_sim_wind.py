"""The simulator's gust field: its variance everywhere, its correlation in space and in time."""

import numpy as np
import pytest

from sim_bridge import wind
from sim_bridge.cli import main

DRAWS = 3000  # independent fields per statistic


def gusts_at(params: wind.WindParams, points: np.ndarray, draws: int = DRAWS) -> np.ndarray:
    """(draws, P, 3) gusts at (P, 3) points, each draw a new field (new wavevectors and amplitudes)."""
    rng = np.random.default_rng(7)
    return np.stack([wind.initial_gusts(params, len(points), rng).at(points) for _ in range(draws)])


def correlation(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.corrcoef(a, b)[0, 1])


GUSTY = wind.WindParams(mean_enu_m_s=(5.657, -5.657, 0.0), gust_std_m_s=2.0, gust_length_m=30.0)


def test_the_gust_std_is_the_configured_one_at_every_point_and_half_of_it_vertically():
    points = np.array([[0.0, 0.0, 10.0], [250.0, -40.0, 10.0], [1e4, 3e3, 50.0]])
    std = gusts_at(GUSTY, points).std(axis=0)
    # a sample std of DRAWS normal draws scatters by 1/sqrt(2 DRAWS) = 1.3 %: 5 % is four of those
    np.testing.assert_allclose(std, np.tile([2.0, 2.0, 1.0], (3, 1)), rtol=0.05)


@pytest.mark.parametrize("r_m", [5.0, 12.0, 30.0, 90.0])
def test_gusts_r_apart_are_correlated_by_exp_minus_r_over_l(r_m):
    points = np.array([[0.0, 0.0, 10.0], [r_m * 0.6, r_m * 0.8, 10.0]])
    g = gusts_at(GUSTY, points)
    want = np.exp(-r_m / GUSTY.gust_length_m)
    # over draws of the field the expected correlation is exp(-r/L) exactly; an estimate from DRAWS pairs
    # scatters by (1 - rho^2) / sqrt(DRAWS) < 0.02: 0.06 is three of those at worst
    for axis in range(3):
        assert correlation(g[:, 0, axis], g[:, 1, axis]) == pytest.approx(want, abs=0.06)


def test_length_zero_gives_each_vehicle_its_own_gust():
    independent = wind.WindParams(gust_std_m_s=2.0, gust_length_m=0.0)
    g = gusts_at(independent, np.array([[0.0, 0.0, 10.0], [1.0, 0.0, 10.0]]))
    # uncorrelated: the estimate scatters by 1/sqrt(DRAWS) = 0.018 around 0
    assert abs(correlation(g[:, 0, 0], g[:, 1, 0])) < 0.06
    assert g.std(axis=0)[0, 0] == pytest.approx(2.0, rel=0.05)


def test_a_gust_decorrelates_over_its_time_constant():
    rng = np.random.default_rng(3)
    point = np.array([[10.0, 20.0, 10.0]])
    dt, steps = 0.02, int(round(GUSTY.gust_tau_s / 0.02))
    before, after = [], []
    for _ in range(400):
        field = wind.initial_gusts(GUSTY, 1, rng)
        before.append(field.at(point)[0])
        for _ in range(steps):
            field = wind.gusts_step(GUSTY, field, dt, rng)
        after.append(field.at(point)[0])
    b, a = np.array(before) / GUSTY.gust_std(), np.array(after) / GUSTY.gust_std()
    # a Gauss-Markov process: correlation exp(-1) one time constant apart; 1,200 pairs (3 axes of 400
    # fields) scatter the estimate by (1 - rho^2) / sqrt(1200) = 0.025: 0.1 is four of those
    assert correlation(b.ravel(), a.ravel()) == pytest.approx(np.exp(-1.0), abs=0.1)


def test_nearby_vehicles_in_the_field_drift_together_where_independent_gusts_pull_them_apart():
    # the relative gust of two vehicles 5 m apart: sigma sqrt(2 (1 - exp(-5/30))) = 1.1 m/s, against
    # sigma sqrt(2) = 2.8 m/s for independent gusts
    points = np.array([[0.0, 0.0, 10.0], [5.0, 0.0, 10.0]])
    together = gusts_at(GUSTY, points)
    apart = gusts_at(wind.WindParams(gust_std_m_s=2.0, gust_length_m=0.0), points)
    rel_together = (together[:, 1, 0] - together[:, 0, 0]).std()
    rel_apart = (apart[:, 1, 0] - apart[:, 0, 0]).std()
    assert rel_together == pytest.approx(2.0 * np.sqrt(2.0 * (1.0 - np.exp(-5.0 / 30.0))), rel=0.1)
    assert rel_apart == pytest.approx(2.0 * np.sqrt(2.0), rel=0.05)


def test_still_air_has_no_air_velocity_and_no_field():
    still = wind.WindParams()
    field = wind.initial_gusts(still, 3, np.random.default_rng(0))
    assert wind.air_velocity(still, field, np.zeros((3, 3))) is None


@pytest.mark.parametrize(
    "option,value,message",
    [("--gust-length-m", "-1", "--gust-length-m: must be >= 0"), ("--gust-tau-s", "0", "--gust-tau-s: must be > 0")],
)
def test_bad_gust_options_are_refused_in_one_line_naming_the_option(option, value, message, capsys):
    assert main(["--vehicles", "2", "--base-port", "0", "--gust-std-m-s", "1", option, value]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"sim-bridge: {message}") and err.count("\n") == 1


def test_a_held_back_wind_leaves_the_air_still_until_it_is_let_blow():
    """wind_on False (sim-bridge --faults-from first-setpoint before the first setpoint): a
    hovering ideal vehicle in a 10 m/s wind stays put; let blow, it is carried off (the ideal
    model drifts with the air at its velocity loop's rate: metres within 2 s)."""
    from sim_bridge.fleet_model import FleetModel

    fleet = FleetModel("ideal", np.array([[0.0, 0.0, 10.0]]), np.zeros((1, 3)), wind=wind.WindParams((10.0, 0.0, 0.0)))
    fleet.wind_on = False
    for _ in range(100):
        fleet.step(np.zeros((1, 3)), np.zeros((1, 3)), 0.02)
    assert np.abs(fleet.state.pos_enu_m[0, :2]).max() < 1e-9
    fleet.wind_on = True
    for _ in range(100):
        fleet.step(np.zeros((1, 3)), np.zeros((1, 3)), 0.02)
    assert fleet.state.pos_enu_m[0, 0] > 1.0

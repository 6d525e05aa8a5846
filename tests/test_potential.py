"""Potential fields: eqs 7, 8, 17, 18, the smoothing, and the heading choice."""

import numpy as np
import pytest

from formation import potential
from formation.pairs import eq18_sigma


def test_headings_and_candidate_points_of_eq_17():
    eta = potential.headings(4)
    np.testing.assert_allclose(eta, [0, np.pi / 2, np.pi, 3 * np.pi / 2])
    pts = potential.candidate_points(np.array([[1.0, 2.0]]), eta, 2.0)
    np.testing.assert_allclose(pts[0], [[3, 2], [1, 4], [-1, 2], [1, 0]], atol=1e-12)


def test_attraction_is_eq_7():
    pts = np.array([[[3.0, 4.0], [0.0, 0.0]]])
    np.testing.assert_allclose(potential.attraction(pts, np.zeros((1, 2)), 2.0), [[50.0, 0.0]])


def test_gaussian_repulsion_is_eq_18_and_sums_over_pairs():
    pts = np.array([[[3.0, 0.0]], [[0.0, 0.0]]])
    pair_i = np.array([0, 0, 1])
    centres = np.array([[0.0, 0.0], [6.0, 0.0], [100.0, 0.0]])
    radii = np.array([1.0, 1.0, 2.0])
    sigma = np.array([2.0, 3.0, 2.0])
    u = potential.gaussian_repulsion(pts, pair_i, centres, radii, sigma, 0.5, 10.0)
    expected0 = 10 * np.exp(-(9 - 0.25 - 1) / 4) + 10 * np.exp(-(9 - 0.25 - 1) / 9)
    assert u[0, 0] == pytest.approx(expected0)
    assert u[1, 0] == pytest.approx(10 * np.exp(-(1e4 - 0.25 - 4) / 4), abs=1e-300)


def test_eq18_sigma_gives_one_over_e_at_the_clearance_scale_for_any_radius():
    for radius in (0.5, 5.0, 30.0):
        c = 4.0
        sigma = eq18_sigma(np.array(c), np.array(radius))
        d = radius + c
        expo = (d**2 - radius**2) / sigma**2  # r_u = 0
        assert expo == pytest.approx(1.0)


def test_classic_repulsion_is_eq_8_with_its_gradient():
    pos = np.array([[5.0, 0.0]])
    pot, grad = potential.classic_repulsion(pos, np.array([0]), np.array([[0.0, 0.0]]), np.array([1.0]), 2.0, 10.0, 1)
    lam = 4.0
    assert pot[0] == pytest.approx(0.5 * 2.0 * (1 / lam - 1 / 10) ** 2)
    # finite difference of the potential along x
    h = 1e-6
    pot_h, _ = potential.classic_repulsion(
        pos + [h, 0], np.array([0]), np.array([[0.0, 0.0]]), np.array([1.0]), 2.0, 10.0, 1
    )
    assert grad[0, 0] == pytest.approx((pot_h[0] - pot[0]) / h, rel=1e-4)
    assert grad[0, 1] == pytest.approx(0.0)


def test_classic_repulsion_is_zero_beyond_the_influence_distance():
    pot, grad = potential.classic_repulsion(
        np.array([[20.0, 0.0]]), np.array([0]), np.zeros((1, 2)), np.array([1.0]), 2.0, 10.0, 1
    )
    assert pot[0] == 0 and np.all(grad == 0)


def test_smoothing_blends_with_the_previous_step():
    now, prev = np.array([[1.0, 3.0]]), np.array([[5.0, 1.0]])
    np.testing.assert_allclose(potential.smooth(now, prev, 0.25), [[4.0, 1.5]])
    np.testing.assert_array_equal(potential.smooth(now, None, 0.25), now)


def test_best_heading_refines_between_samples():
    eta = potential.headings(36)
    true = np.deg2rad(47.0)
    pot = -np.cos(eta - true)[None, :]
    got = potential.best_heading(pot, eta)[0]
    assert abs(got - true) < np.deg2rad(0.3)  # grid step is 10 degrees


@pytest.mark.parametrize("gain", [100.0, 400.0])
def test_sampled_field_steers_around_an_obstacle_in_the_way(gain):
    eta = potential.headings(72)
    pos = np.array([[0.0, 0.0]])
    pts = potential.candidate_points(pos, eta, 2.0)
    target = np.array([[5.0, 0.0]])  # the attraction point lookahead_m ahead
    centre, radius = np.array([[10.0, 0.5]]), np.array([2.0])
    total = potential.attraction(pts, target, 1.0) + potential.gaussian_repulsion(
        pts, np.array([0]), centre, radius, eq18_sigma(np.array([4.0]), radius), 0.5, gain
    )
    heading = np.angle(np.exp(1j * potential.best_heading(total, eta)[0]))
    # the obstacle sits slightly left of the straight line: the UAV turns right, not into
    # it, and does not turn back
    assert np.deg2rad(-100) < heading < np.deg2rad(-5)

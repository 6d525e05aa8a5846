"""Routes around the static obstacles: the graph built at plan time (formation.routes.build)
and the query every tick flies (formation.kernels.geometry.route)."""

import numpy as np
import pytest

from formation import kernels, routes
from formation.kernels.geometry import ROUTE_EPS as EPS
from formation.kernels.geometry import route as kernel_route

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed")


def _route(graph, pos, target):
    """First leg's direction (K, 2) and the route's length (K,) from each pos to its target."""
    pos, target = np.ascontiguousarray(pos, dtype=float), np.ascontiguousarray(target, dtype=float)
    direction, length = np.empty((len(pos), 2)), np.empty(len(pos))
    n_corner = len(graph.corner_m)
    kernel_route(
        np.ascontiguousarray(graph.centre_m, dtype=float).reshape(-1, 2),
        np.ascontiguousarray(graph.radius_m, dtype=float),
        np.ascontiguousarray(graph.corner_m, dtype=float).reshape(-1, 2),
        np.ascontiguousarray(graph.corner_dist_m, dtype=float).reshape(n_corner, n_corner),
        pos, target, EPS, direction, length,
    )  # fmt: skip
    return direction, length


def test_a_clear_line_is_its_own_route():
    graph = routes.build(np.array([[0.0, 50.0]]), np.array([5.0]), 5.0)
    d, length = _route(graph, np.array([[-30.0, 0.0]]), np.array([[30.0, 0.0]]))
    np.testing.assert_allclose(d, [[1.0, 0.0]])
    np.testing.assert_allclose(length, [60.0])


def test_without_obstacles_every_line_is_its_own_route():
    graph = routes.build(np.zeros((0, 2)), np.zeros(0), 5.0)
    d, length = _route(graph, np.array([[0.0, 0.0], [1.0, 1.0]]), np.array([[3.0, 4.0], [1.0, 1.0]]))
    np.testing.assert_allclose(d, [[0.6, 0.8], [0.0, 0.0]])  # at its target: no direction
    np.testing.assert_allclose(length, [5.0, 0.0])


def test_a_blocked_line_goes_round_and_keeps_the_clearance():
    graph = routes.build(np.array([[0.0, 0.0]]), np.array([5.0]), 5.0)
    d, length = _route(graph, np.array([[-30.0, 0.0]]), np.array([[30.0, 0.0]]))
    assert length[0] > 60.0 and abs(d[0, 1]) > 0.2  # it turns off the straight line
    # the first leg's line passes the obstacle at no less than radius + clearance
    p, c = np.array([-30.0, 0.0]), np.zeros(2)
    t = np.clip(np.dot(c - p, d[0]), 0, None)
    assert np.linalg.norm(p + t * d[0] - c) >= 10.0 - 1e-6


def test_a_wall_is_passed_round_its_end():
    centre = np.array([[0.0, y] for y in range(-60, 61, 10)])
    graph = routes.build(centre, np.full(len(centre), 5.0), 5.0)
    d, length = _route(graph, np.array([[-40.0, 0.0]]), np.array([[40.0, 0.0]]))
    assert length[0] > 2 * np.hypot(40, 70) - 1.0  # up and round an end (60 m + radius + clearance)
    assert abs(d[0, 1]) > abs(d[0, 0])


def test_a_passage_wide_enough_for_one_uav_is_used():
    # surfaces 11 m apart: 0.5 m either side of the centre line beyond the 5 m clearance
    graph = routes.build(np.array([[0.0, -10.5], [0.0, 10.5]]), np.array([5.0, 5.0]), 5.0)
    d, length = _route(graph, np.array([[-30.0, 0.0]]), np.array([[30.0, 0.0]]))
    np.testing.assert_allclose(length, [60.0])


def test_a_target_or_a_uav_inside_a_grown_obstacle_still_has_a_route():
    graph = routes.build(np.array([[0.0, 0.0]]), np.array([5.0]), 5.0)
    d, length = _route(graph, np.array([[-7.0, 0.0], [-30.0, 0.0]]), np.array([[-30.0, 0.0], [7.0, 0.0]]))
    assert np.isfinite(length).all() and np.allclose(np.linalg.norm(d, axis=1), 1.0)
    assert d[0, 0] < 0  # from inside the margin: straight out, away from the obstacle

"""Second-order consensus (eqs 5, 10-12 corrected) and its exact discretisation (eqs 14-16)."""

import numpy as np
import scipy.linalg

from formation.consensus import compact_matrix, consensus_accel, discretise, double_integrator, step_state
from formation.graph import adjacency_from_edges, laplacian


def test_double_integrator_is_the_corrected_eq_9():
    k, z = double_integrator()
    np.testing.assert_array_equal(k, [[0, 1], [0, 0]])
    np.testing.assert_array_equal(z, [[0], [1]])


def test_discretisation_is_exact():
    period = 0.37
    kd, zd = discretise(period)
    k, z = double_integrator()
    np.testing.assert_allclose(kd, scipy.linalg.expm(k * period))
    # Zd = integral_0^T e^{K y} Z dy, numerically
    ys = np.linspace(0, period, 2001)
    integrand = np.array([scipy.linalg.expm(k * y) @ z for y in ys])[:, :, 0]
    np.testing.assert_allclose(zd[:, 0], np.trapezoid(integrand, ys, axis=0), rtol=1e-6)


def test_step_state_matches_kd_zd():
    kd, zd = discretise(0.1)
    x, v, a = np.array([[1.0, 2.0]]), np.array([[0.5, -1.0]]), np.array([[0.2, 0.3]])
    nx, nv = step_state(x, v, a, 0.1)
    for axis in range(2):
        s = kd @ np.array([x[0, axis], v[0, axis]]) + zd[:, 0] * a[0, axis]
        np.testing.assert_allclose([nx[0, axis], nv[0, axis]], s)


def test_compact_matrix_reproduces_leaderless_eq_5():
    lap = laplacian(adjacency_from_edges(3, [(0, 1), (1, 2)]))
    m = compact_matrix(lap, omega=0.5, phi=1.2, dims=2)
    rng = np.random.default_rng(0)
    x, v = rng.normal(size=(3, 2)), rng.normal(size=(3, 2))
    deriv = m @ np.concatenate([x.ravel(), v.ravel()])
    np.testing.assert_allclose(deriv[6:].reshape(3, 2), -0.5 * lap @ x - 1.2 * lap @ v)
    np.testing.assert_allclose(deriv[:6].reshape(3, 2), v)


def _simulate(lap, pinning, offsets, steps=4000, dt=0.05, omega=0.3, phi=1.0):
    n = len(pinning) + 1
    big_lap = np.zeros((n, n))
    big_lap[1:, 1:] = lap
    pin = np.concatenate([[0.0], pinning])
    rng = np.random.default_rng(3)
    x, v = rng.normal(scale=20, size=(n, 2)), rng.normal(scale=3, size=(n, 2))
    v[0] = [1.0, 0.5]
    leader = np.zeros(n, dtype=int)
    for _ in range(steps):
        a = consensus_accel(x, v, offsets, leader, big_lap, pin, omega, phi)
        a[0] = 0.0
        x, v = step_state(x, v, a, dt)
    return x, v


def test_followers_converge_to_offsets_of_a_moving_leader():
    lap = laplacian(adjacency_from_edges(3, [(0, 1), (1, 2)]))  # chain among followers
    offsets = np.array([[0, 0], [-10, 0], [0, -10], [-10, -10]], dtype=float)
    x, v = _simulate(lap, np.array([1.0, 0.0, 0.0]), offsets)  # only the first follower hears the leader
    np.testing.assert_allclose(x[1:] - x[0], offsets[1:], atol=1e-3)
    np.testing.assert_allclose(v[1:], np.tile(v[0], (3, 1)), atol=1e-4)


def test_leader_rows_get_no_consensus_acceleration():
    offsets = np.zeros((2, 2))
    a = consensus_accel(
        np.array([[0, 0], [5, 5]], float),
        np.zeros((2, 2)),
        offsets,
        np.array([0, 0]),
        np.zeros((2, 2)),
        np.array([0.0, 1.0]),
        0.3,
        1.0,
    )
    np.testing.assert_array_equal(a[0], [0, 0])
    np.testing.assert_allclose(a[1], [-1.5, -1.5])


def test_inactive_follower_leaves_the_graph_and_cut_off_followers_are_pinned():
    from formation.consensus import without_inactive

    # leader 0; chain 0-1-2-3 among followers (pinning only on 1)
    lap = np.zeros((4, 4))
    lap[1:, 1:] = laplacian(adjacency_from_edges(3, [(0, 1), (1, 2)]))
    pinning = np.array([0.0, 1.0, 0.0, 0.0])
    leader = np.zeros(4, dtype=int)
    new_lap, new_pin = without_inactive(lap, pinning, leader, np.array([True, True, False, True]))
    np.testing.assert_array_equal(new_lap[2], 0.0)
    np.testing.assert_array_equal(new_lap[:, 2], 0.0)
    np.testing.assert_array_equal(new_pin, [0.0, 1.0, 0.0, 1.0])  # 3 lost its path through 2
    same = without_inactive(lap, pinning, leader, np.ones(4, dtype=bool))
    assert same[0] is lap and same[1] is pinning


def test_followers_of_an_inactive_leader_are_pinned_and_hold():
    from formation.consensus import without_inactive

    lap = np.zeros((3, 3))
    lap[1:, 1:] = laplacian(adjacency_from_edges(2, [(0, 1)]))
    _, pin = without_inactive(lap, np.array([0.0, 1.0, 1.0]), np.zeros(3, dtype=int), np.array([False, True, True]))
    np.testing.assert_array_equal(pin, [0.0, 1.0, 1.0])

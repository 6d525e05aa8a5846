"""Second-order consensus (eqs 5, 10-12 corrected) and its exact discretisation (eqs 14-16):
the paper's matrices (tests/paper_oracle.py), and the flown acceleration
(formation.kernels.step._consensus_accel, in control_step) against them.

Tolerance: the kernel sums L_ij (omega (x_j - F_j) + phi v_j) over a group where the oracle
sums the differences pair by pair; the terms (at most omega x 100 m = 45 m/s^2 here) then
round differently, by a few ulp of 45, about 1e-14. ATOL = 1e-12 m/s^2 leaves a factor 100.
"""

import numpy as np
import pytest
import scipy.linalg

import paper_oracle as oracle
from formation import kernels
from formation.control import ControlState, control_step, initial_state, kernel_plan
from formation.graph import adjacency_from_edges, laplacian
from formation.kernels.step import _consensus_accel
from formation.mission import parse_mission
from formation.plan import plan_from_mission
from formation.vehicle_model import step

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed")

ATOL = 1e-12  # m/s^2 (module docstring)


def _mission(groups, omega=0.3, phi=1.0, leader_weight=0.0):
    """Groups given as (leader position, [(follower position, offset)], edges between names
    or None for a complete graph); the leader is "L<g>", followers "f<g>_<k>"."""
    data = []
    for g, (lead, followers, edges) in enumerate(groups):
        names = [f"L{g}"] + [f"f{g}_{k}" for k in range(len(followers))]
        vehicles = [{"name": names[0], "role": "leader", "position_m": list(lead)}] + [
            {"name": names[k + 1], "role": "follower", "position_m": list(p), "offset_m": list(o)}
            for k, (p, o) in enumerate(followers)
        ]
        group = {"name": f"g{g}", "goal_m": list(lead), "altitude_m": 10, "vehicles": vehicles}
        if edges is not None:
            group.update(topology="edges", edges=[[names[a], names[b]] for a, b in edges])
        data.append(group)
    consensus = {"omega": omega, "phi": phi, "leader_weight": leader_weight}
    return parse_mission({"scene": "t", "groups": data, "consensus": consensus})


def _accel(plan, pos2, vel2, active=None):
    """The flown consensus acceleration (N, 2)."""
    active = np.ones(plan.n, dtype=bool) if active is None else np.asarray(active, dtype=bool)
    f = np.ascontiguousarray
    return _consensus_accel(kernel_plan(plan), f(pos2, dtype=float), f(vel2, dtype=float), active)


# --- the oracle against the paper's equations ----------------------------------------------


def test_double_integrator_is_the_corrected_eq_9():
    k, z = oracle.double_integrator()
    np.testing.assert_array_equal(k, [[0, 1], [0, 0]])
    np.testing.assert_array_equal(z, [[0], [1]])


def test_discretisation_is_exact():
    period = 0.37
    kd, zd = oracle.discretise(period)
    k, z = oracle.double_integrator()
    np.testing.assert_allclose(kd, scipy.linalg.expm(k * period))
    # Zd = integral_0^T e^{K y} Z dy, numerically (trapezoid error ~ T^3 / n^2, linear integrand: exact)
    ys = np.linspace(0, period, 2001)
    integrand = np.array([scipy.linalg.expm(k * y) @ z for y in ys])[:, :, 0]
    np.testing.assert_allclose(zd[:, 0], np.trapezoid(integrand, ys, axis=0), rtol=1e-6)


def test_step_is_kd_s_plus_zd_a_and_exact_for_a_constant_acceleration():
    """Eq 16 over one period reproduces x + v T + a T^2 / 2, v + a T: the double integrator's
    own solution, so the discretisation adds no error."""
    x, v, a = np.array([[1.0, 2.0]]), np.array([[0.5, -1.0]]), np.array([[0.2, 0.3]])
    nx, nv = oracle.step(x, v, a, 0.1)
    np.testing.assert_allclose(nx, x + 0.1 * v + 0.5 * 0.01 * a, rtol=1e-15)
    np.testing.assert_allclose(nv, v + 0.1 * a, rtol=1e-15)


def test_compact_matrix_reproduces_leaderless_eq_5():
    edges = [(0, 1), (1, 2)]
    lap = laplacian(adjacency_from_edges(3, edges))
    m = oracle.compact_matrix(lap, omega=0.5, phi=1.2, dims=2)
    rng = np.random.default_rng(0)
    x, v = rng.normal(size=(3, 2)), rng.normal(size=(3, 2))
    deriv = m @ np.concatenate([x.ravel(), v.ravel()])
    # eq 5 written out: v_i' = -omega sum_j L_ij x_j - phi sum_j L_ij v_j
    expected = np.array([sum(-0.5 * lap[i, j] * x[j] - 1.2 * lap[i, j] * v[j] for j in range(3)) for i in range(3)])
    # sums of a few O(1) terms in another order: within a few ulp
    np.testing.assert_allclose(deriv[6:].reshape(3, 2), expected, rtol=0, atol=1e-14)
    np.testing.assert_allclose(deriv[:6].reshape(3, 2), v)
    # eqs 10-12 with no offsets and no pinning are eq 5 (a leader, node 3, that nobody hears)
    x4, v4 = np.vstack([x, np.zeros(2)]), np.vstack([v, np.zeros(2)])
    a = oracle.consensus_accel(x4, v4, np.zeros((4, 2)), np.full(4, 3), edges, np.zeros(4), 0.5, 1.2)
    np.testing.assert_allclose(a[:3], expected, rtol=0, atol=1e-14)


# --- the flown acceleration against the oracle ----------------------------------------------


def _two_groups():
    """Group 0: L0 and three followers, the graph L0-a, a-b, b-c, c-L0 (a and c hear the
    leader); group 1: L1 and two followers, complete."""
    g0 = (
        (0.0, 0.0),
        [((-14.0, 3.0), (-10.0, 0.0)), ((-21.0, -9.0), (-20.0, 0.0)), ((3.0, -12.0), (0.0, -10.0))],
        [(0, 1), (1, 2), (2, 3), (3, 0)],
    )
    g1 = ((80.0, 40.0), [((70.0, 52.0), (-10.0, 10.0)), ((91.0, 37.0), (10.0, 10.0))], None)
    return g0, g1


@pytest.mark.parametrize("leader_weight", [0.0, 0.25])
def test_the_flown_consensus_acceleration_is_eqs_10_to_12(leader_weight):
    """Each follower by eqs 10-12 over its own group's graph (groups never couple), the
    pinning 1 where it hears the leader, else the weak leader term (interpretation 3)."""
    mission = _mission(_two_groups(), omega=0.45, phi=1.3, leader_weight=leader_weight)
    plan = plan_from_mission(mission)
    rng = np.random.default_rng(7)
    pos2 = np.array([v.position_m for v in mission.vehicles]) + rng.normal(scale=2.0, size=(7, 2))
    vel2 = rng.normal(scale=3.0, size=(7, 2))
    leader = np.array([0, 0, 0, 0, 4, 4, 4])
    edges = [(1, 2), (2, 3), (5, 6)]  # among followers
    pinning = np.array([0.0, 1.0, leader_weight, 1.0, 0.0, 1.0, 1.0])
    expected = oracle.consensus_accel(pos2, vel2, plan.offsets_m, leader, edges, pinning, 0.45, 1.3)
    np.testing.assert_allclose(_accel(plan, pos2, vel2), expected, rtol=0, atol=ATOL)


def test_leader_rows_get_no_consensus_acceleration():
    plan = plan_from_mission(_mission([((0.0, 0.0), [((-5.0, 5.0), (-10.0, 0.0))], None)]))
    a = _accel(plan, np.array([[0.0, 0.0], [-5.0, 5.0]]), np.zeros((2, 2)))
    np.testing.assert_array_equal(a[0], [0, 0])
    np.testing.assert_allclose(a[1], [-1.5, -1.5], rtol=1e-15)  # -omega ((x - F) - x_L), 5 m off in each axis


def test_a_followers_consensus_reference_is_the_velocity_row_of_eq_16():
    """The velocity state a follower's tick passes on is eq 16's velocity row, v + T a, with a
    the consensus acceleration of eqs 10-12 on the measured positions and the reference
    velocities (interpretation 4); positions come measured, so the position row is not kept."""
    mission = _mission(_two_groups(), omega=0.15, phi=1.5, leader_weight=0.25)
    plan = plan_from_mission(mission)
    rng = np.random.default_rng(11)
    pos = np.array([[*v.position_m, 10.0] for v in mission.vehicles])
    ref = rng.normal(scale=1.0, size=(7, 2))
    state = ControlState(smoothed=None, cmd_vel_m_s=np.zeros((7, 3)), ref_vel_m_s=ref)
    period = 0.05
    _, nxt = control_step(plan, pos, np.zeros((7, 3)), state, period)
    pinning = np.array([0.0, 1.0, 0.25, 1.0, 0.0, 1.0, 1.0])
    a = oracle.consensus_accel(
        pos[:, :2], ref, plan.offsets_m, np.array([0, 0, 0, 0, 4, 4, 4]), [(1, 2), (2, 3), (5, 6)], pinning, 0.15, 1.5
    )
    _, v_next = oracle.step(pos[:, :2], ref, a, period)
    followers = ~plan.is_leader
    np.testing.assert_allclose(nxt.ref_vel_m_s[followers], v_next[followers], rtol=0, atol=ATOL)


def test_followers_converge_to_offsets_of_a_moving_leader():
    """Eqs 10-12 (flown) stepped by eq 16 (the oracle's Kd, Zd) for 200 s: a chain among the
    followers, only the first hearing the leader, which flies on at constant velocity."""
    offsets = [(-10.0, 0.0), (0.0, -10.0), (-10.0, -10.0)]
    rng = np.random.default_rng(3)
    start = rng.normal(scale=20, size=(4, 2))
    followers = [(tuple(start[k + 1]), offsets[k]) for k in range(3)]
    mission = _mission([(tuple(start[0]), followers, [(0, 1), (1, 2), (2, 3)])])
    plan = plan_from_mission(mission)
    x, v = start.copy(), rng.normal(scale=3, size=(4, 2))
    v[0] = [1.0, 0.5]
    for _ in range(4000):
        a = _accel(plan, x, v)
        assert np.all(a[0] == 0.0)
        x, v = oracle.step(x, v, a, 0.05)
    np.testing.assert_allclose(x[1:] - x[0], offsets, atol=1e-3)
    np.testing.assert_allclose(v[1:], np.tile(v[0], (3, 1)), atol=1e-4)


def _chain():
    """Leader 0 and the chain 0-1-2-3: only follower 1 hears the leader."""
    offsets = [(-10.0, 0.0), (-20.0, 0.0), (-30.0, 0.0)]
    followers = [((-11.0 * (k + 1), 2.0 * k), offsets[k]) for k in range(3)]
    return _mission([((0.0, 0.0), followers, [(0, 1), (1, 2), (2, 3)])])


def test_inactive_follower_leaves_the_graph_and_cut_off_followers_are_pinned():
    mission = _chain()
    plan = plan_from_mission(mission)
    rng = np.random.default_rng(5)
    pos2 = np.array([v.position_m for v in mission.vehicles]) + rng.normal(size=(4, 2))
    vel2 = rng.normal(size=(4, 2))
    active = np.array([True, True, False, True])
    a = _accel(plan, pos2, vel2, active)
    leader = np.zeros(4, dtype=int)
    # 2 leaves the graph (no edge to it, no pinning); 3 lost its path through 2 and is pinned
    expected = oracle.consensus_accel(pos2, vel2, plan.offsets_m, leader, [], np.array([0, 1, 0, 1.0]), 0.3, 1.0)
    expected[2] = 0.0
    np.testing.assert_allclose(a, expected, rtol=0, atol=ATOL)
    moved = pos2.copy()
    moved[2] += 50.0  # the stale follower's state pulls on nobody
    np.testing.assert_array_equal(_accel(plan, moved, vel2, active), a)
    # all active: the graph as planned
    full = oracle.consensus_accel(
        pos2, vel2, plan.offsets_m, leader, [(1, 2), (2, 3)], np.array([0, 1, 0, 0.0]), 0.3, 1.0
    )
    np.testing.assert_allclose(_accel(plan, pos2, vel2), full, rtol=0, atol=ATOL)


def test_followers_of_an_inactive_leader_are_pinned_and_hold():
    """Followers of a stale leader are pinned to it directly, and hold their slots around its
    last known position instead of flying on with its stale velocity."""
    followers = [((-12.0, 0.0), (-12.0, 0.0)), ((0.0, -12.0), (0.0, -12.0))]
    mission = _mission([((0.0, 0.0), followers, [(1, 2), (0, 1)])])  # only follower 1 hears the leader
    plan = plan_from_mission(mission)
    rng = np.random.default_rng(9)
    pos2 = np.array([v.position_m for v in mission.vehicles]) + rng.normal(size=(3, 2))
    vel2 = rng.normal(size=(3, 2))
    active = np.array([False, True, True])
    expected = oracle.consensus_accel(
        pos2, vel2, plan.offsets_m, np.zeros(3, dtype=int), [(1, 2)], np.ones(3), 0.3, 1.0
    )
    np.testing.assert_allclose(_accel(plan, pos2, vel2, active)[1:], expected[1:], rtol=0, atol=ATOL)

    pos = np.array([[*v.position_m, 10.0] for v in mission.vehicles])
    vel = np.array([[3.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # the leader's last report: 3 m/s east
    state = initial_state(vel)
    for _ in range(200):  # 10 s
        cmd, state = control_step(plan, pos, vel, state, 0.05, active=active)
        new_pos, new_vel = step(pos, vel, cmd.vel_m_s, cmd.acc_m_s2, 0.05, mission.limits)
        pos[1:], vel[1:] = new_pos[1:], new_vel[1:]  # the leader is heard no more: its report stays
    slots = pos[0, :2] + plan.offsets_m
    np.testing.assert_allclose(pos[1:, :2], slots[1:], atol=1e-6)
    np.testing.assert_allclose(vel[1:], 0.0, atol=1e-6)

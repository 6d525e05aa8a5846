"""Potential fields as flown (formation.kernels): eqs 7, 8, 17, 18, the smoothing and the
heading choice, against the paper's equations at points (tests/paper_oracle.py).

Tolerances: the kernels evaluate the same expressions as the oracle; their exponential is
within 1 ulp of numpy's (formation.kernels.field._exp) and their sums over pairs and
mirrored headings are taken in another order (a heading k + n/2 stands for -u_k, whose
cosine and sine differ from -cos, -sin in the last bit). So a potential differs by a few
ulp of its terms: rtol 1e-12 leaves a factor of 1e3 over that and is far below any
difference between two candidate headings.
"""

import math

import numpy as np
import pytest

import paper_oracle as oracle
from formation import kernels
from formation.control import kernel_plan
from formation.kernels import step as law
from formation.kernels.field import gaussian_repulsion, improved_heading
from formation.kernels.step import _apf_heading
from formation.mission import parse_mission
from formation.pairs import OBSTACLE
from formation.plan import plan_from_mission

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed")

REL = 1e-12  # a few ulp of each term (module docstring)


def _plan(method="improved", obstacles=(), **apf):
    """One UAV at the origin, its goal 60 m east."""
    vehicles = [{"name": "u", "role": "leader", "position_m": [0.0, 0.0]}]
    return plan_from_mission(
        parse_mission(
            {
                "scene": "t",
                "groups": [{"name": "g", "goal_m": [60.0, 0.0], "altitude_m": 10, "vehicles": vehicles}],
                "obstacles": list(obstacles),
                "apf": {"method": method, **apf},
            }
        )
    )


def _offsets(n, step_m):
    """Eq 17's steps l (cos eta_k, sin eta_k) by the oracle, as the kernels take them."""
    return oracle.candidate_points(np.zeros(2), oracle.headings(n), step_m)


def _heading(pos2, potential, nominal=0.0, keep_right=0.0, previous=None, ratio=1.0, target=None, gain=0.0):
    """formation.kernels.field.improved_heading for UAVs at ``pos2`` whose summed repulsion
    is ``potential`` (N, n) (with attraction ``gain`` to ``target``): (heading, smoothed)."""
    n, k = potential.shape
    eta = oracle.headings(k)
    smoothed, heading = np.empty((n, k)), np.empty(n)
    improved_heading(
        np.ascontiguousarray(pos2, dtype=float), _offsets(k, 2.0), eta,
        np.zeros((n, 2)) if target is None else np.ascontiguousarray(target, dtype=float), gain,
        np.ascontiguousarray(potential, dtype=float), np.full(n, nominal), keep_right,
        np.zeros((n, k)) if previous is None else np.ascontiguousarray(previous, dtype=float), previous is not None,
        ratio, smoothed, heading,
    )  # fmt: skip
    return heading, smoothed


def test_the_oracles_eq_17_and_eq_7_by_hand():
    eta = oracle.headings(4)
    np.testing.assert_allclose(eta, [0, np.pi / 2, np.pi, 3 * np.pi / 2])
    pts = oracle.candidate_points(np.array([1.0, 2.0]), eta, 2.0)
    np.testing.assert_allclose(pts, [[3, 2], [1, 4], [-1, 2], [1, 0]], atol=1e-12)
    assert oracle.attraction(np.array([3.0, 4.0]), np.zeros(2), 2.0) == 50.0
    assert oracle.attraction(np.zeros(2), np.zeros(2), 2.0) == 0.0


@pytest.mark.parametrize("n, step_m", [(72, 2.0), (36, 0.5)])
def test_the_flown_headings_and_steps_are_eq_17(n, step_m):
    tick = kernel_plan(_plan(headings=n, step_m=step_m))
    # the same arithmetic, 2 pi k / n and l cos, l sin of it: equal to the last bit or one ulp
    np.testing.assert_allclose(tick.eta, oracle.headings(n), rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(tick.offset, _offsets(n, step_m), rtol=0, atol=1e-15)


def test_gaussian_repulsion_is_eq_18_summed_over_pairs():
    """Obstacles, a UAV pair seen alike both ways (evaluated once and mirrored), a UAV pair
    seen with its own sigma from each side, and a far pair that adds nothing."""
    k_count, r_u, gain = 8, 0.5, 10.0
    offset = _offsets(k_count, 2.0)
    pos2 = np.array([[3.0, 0.0], [0.0, 7.0], [20.0, 20.0], [24.0, 21.0]])
    # (uav, other UAV or -1, centre, radius, sigma): obstacles first, then UAV pairs (i, j) and (j, i)
    pairs = [
        (0, -1, (0.0, 0.0), 1.0, 2.0),
        (0, -1, (6.0, 0.0), 1.0, 3.0),
        (1, -1, (100.0, 0.0), 2.0, 2.0),  # exponent about -2500: exp is 0 in double precision
        (0, 1, tuple(pos2[1]), r_u, 4.0),
        (2, 3, tuple(pos2[3]), r_u, 3.0),
        (1, 0, tuple(pos2[0]), r_u, 4.0),
        (3, 2, tuple(pos2[2]), r_u, 5.0),  # 3 sees 2 with another sigma than 2 sees 3
    ]
    pair_i = np.array([p[0] for p in pairs])
    pair_j = np.array([p[1] for p in pairs])
    centre = np.array([p[2] for p in pairs])
    radius = np.array([p[3] for p in pairs])
    sigma = np.array([p[4] for p in pairs])
    got = gaussian_repulsion(pos2, offset, pair_i, pair_j, centre, radius, sigma, r_u, gain)
    expected = np.zeros((len(pos2), k_count))
    for i, _, c, r, s in pairs:
        for k, point in enumerate(oracle.candidate_points(pos2[i], oracle.headings(k_count), 2.0)):
            expected[i, k] += oracle.gaussian_repulsion(point, np.array(c), r_u, r, s, gain)
    np.testing.assert_allclose(got, expected, rtol=REL, atol=0)
    assert expected[1].min() > 0 and np.all(expected[2:] > 0)  # every row was exercised


def test_eq18_sigma_gives_one_over_e_at_the_clearance_scale_for_any_radius():
    """Interpretation 8: sigma^2 = c^2 + 2 r c per body makes eq 18 fall to 1/e at clearance c
    from any surface (r_u aside); the paper's method takes sigma as printed."""
    obstacles = [
        {"center_m": [10.5, 0.0], "radius_m": 0.5},
        {"center_m": [0.0, 15.0], "radius_m": 5.0},
        {"center_m": [-40.0, 0.0], "radius_m": 30.0},
    ]
    c = 2.0
    for method in ("improved", "paper"):
        plan = _plan(method, obstacles, sigma_obstacle_m=c)
        pairs = law.find_pairs(kernel_plan(plan), np.zeros((1, 2)), np.ones(1, dtype=bool), np.zeros((1, 2)))
        assert sorted(pairs.other.tolist()) == [0, 1, 2] and np.all(pairs.kind == OBSTACLE)
        for radius, sigma in zip(pairs.radius_m, pairs.sigma_m):
            if method == "paper":
                assert sigma == c
                continue
            u = oracle.gaussian_repulsion(np.array([radius + c, 0.0]), np.zeros(2), 0.0, radius, sigma, 1.0)
            assert u == pytest.approx(math.exp(-1.0), rel=REL)


def test_classic_repulsion_is_eq_8_with_its_gradient():
    centre, radius, psi, influence = np.zeros(2), 1.0, 2.0, 10.0
    point = np.array([5.0, 0.0])
    assert oracle.classic_repulsion(point, centre, radius, psi, influence) == pytest.approx(
        0.5 * 2.0 * (1 / 4.0 - 1 / 10) ** 2
    )
    grad = oracle.classic_repulsion_gradient(point, centre, radius, psi, influence)
    h = 1e-6  # central differences: error ~ h^2 U''' ~ 1e-12, rounding ~ 1e-16 U / h ~ 1e-12
    for axis in range(2):
        e = np.eye(2)[axis] * h
        fd = (
            oracle.classic_repulsion(point + e, centre, radius, psi, influence)
            - oracle.classic_repulsion(point - e, centre, radius, psi, influence)
        ) / (2 * h)
        assert grad[axis] == pytest.approx(fd, rel=1e-6, abs=1e-12)
    assert oracle.classic_repulsion(np.array([20.0, 0.0]), centre, radius, psi, influence) == 0.0
    assert np.all(oracle.classic_repulsion_gradient(np.array([20.0, 0.0]), centre, radius, psi, influence) == 0)


def test_the_classic_field_steers_down_the_gradient_of_eq_7_plus_eq_8():
    """The classic baseline's heading is that of -(grad U_a + sum grad U_rep); an obstacle
    beyond the influence distance adds nothing."""
    obstacles = [{"center_m": [30.0, 4.0], "radius_m": 3.0}, {"center_m": [0.0, -40.0], "radius_m": 3.0}]
    plan = _plan("classic", obstacles)
    tick = kernel_plan(plan)
    apf = plan.apf
    pos2 = np.array([[20.0, 0.0]])
    target = np.array([[60.0, 0.0]])  # eq 7 as written: the goal
    uav, kind, other = np.zeros(2, dtype=np.int64), np.full(2, OBSTACLE, dtype=np.int64), np.arange(2)
    centre, radius = plan.obstacle_center_m.copy(), plan.obstacle_radius_m.copy()
    heading, smoothed = _apf_heading(
        tick, pos2, target, np.zeros(1), np.zeros((0, 0)), False, uav, kind, other, centre, radius, np.ones(2)
    )
    pull = -oracle.attraction_gradient(pos2[0], target[0], apf.attraction_gain)
    push = [
        -oracle.classic_repulsion_gradient(pos2[0], c, r, apf.classic_gain, apf.influence_m)
        for c, r in zip(centre, radius)
    ]
    assert np.linalg.norm(push[0]) > np.linalg.norm(pull) and np.all(push[1] == 0)  # the near one acts, the far not
    force = pull + push[0] + push[1]
    # an atan2 of sums of a few terms that differ by ulps: 1e-12 rad
    assert heading[0] == pytest.approx(math.atan2(force[1], force[0]), abs=1e-12)
    assert heading[0] < 0  # away from the obstacle north of the line
    assert smoothed.size == 0  # the classic field samples no headings


def test_smoothing_blends_with_the_previous_step():
    """Section 3.3 on the sampled eq 7 + eq 18: U_s = b U + (1 - b) U_s(previous); the first
    step takes U as it is."""
    pos2, target = np.array([[1.0, 2.0]]), np.array([[6.0, 2.0]])
    rng = np.random.default_rng(1)
    repulsion = rng.uniform(0.0, 5.0, size=(1, 12))
    previous = rng.uniform(0.0, 30.0, size=(1, 12))
    points = oracle.candidate_points(pos2[0], oracle.headings(12), 2.0)
    now = np.array([[oracle.attraction(p, target[0], 1.5) for p in points]]) + repulsion
    _, first = _heading(pos2, repulsion, target=target, gain=1.5)
    np.testing.assert_allclose(first, oracle.smooth(now, None, 0.25), rtol=REL)
    _, blended = _heading(pos2, repulsion, target=target, gain=1.5, previous=previous, ratio=0.25)
    np.testing.assert_allclose(blended, oracle.smooth(now, previous, 0.25), rtol=REL)


def test_best_heading_refines_between_samples():
    eta = oracle.headings(36)
    true = np.deg2rad(47.0)
    heading, _ = _heading(np.zeros((1, 2)), -np.cos(eta - true)[None, :])
    assert abs(heading[0] - true) < np.deg2rad(0.3)  # the grid step is 10 degrees


def test_an_exact_tie_is_broken_to_the_right_of_the_nominal_heading():
    """Interpretation 10: two equal minima 30 degrees either side of the nominal heading (two
    UAVs head-on on one line); the keep-right tilt picks the right-hand one, where without it
    the first on the grid, the left-hand one, wins."""
    eta = oracle.headings(72)  # 5 degree steps
    nominal, right, left = 2, 2 - 6 + 72, 2 + 6  # grid indices: 10, -20 and 40 degrees
    k = np.arange(72)
    gap = np.minimum.reduce([np.abs(k - m) % 72 for m in (right, left)] + [72 - np.abs(k - m) for m in (right, left)])
    tie = (gap.astype(float) ** 2)[None, :]  # an exact tie of integers
    plain, _ = _heading(np.zeros((1, 2)), tie, nominal=eta[nominal])
    tilted, _ = _heading(np.zeros((1, 2)), tie, nominal=eta[nominal], keep_right=1e-3)
    assert plain[0] == eta[left]
    assert tilted[0] == pytest.approx(eta[right], abs=np.deg2rad(0.5))


@pytest.mark.parametrize("gain", [100.0, 400.0])
def test_sampled_field_steers_around_an_obstacle_in_the_way(gain):
    k_count, step_m = 72, 2.0
    pos = np.array([[0.0, 0.0]])
    target = np.array([[5.0, 0.0]])  # the attraction point lookahead_m ahead
    centre, radius = np.array([[10.0, 0.5]]), np.array([2.0])
    sigma = np.sqrt(4.0**2 + 2 * radius * 4.0)  # interpretation 8 at a clearance scale of 4 m
    repulsion = gaussian_repulsion(
        pos, _offsets(k_count, step_m), np.zeros(1, dtype=np.int64), np.full(1, -1), centre, radius, sigma, 0.5, gain
    )
    heading, _ = _heading(pos, repulsion, target=target, gain=1.0)
    heading = np.angle(np.exp(1j * heading[0]))
    # the obstacle sits slightly left of the straight line: the UAV turns right, not into
    # it, and does not turn back
    assert np.deg2rad(-100) < heading < np.deg2rad(-5)

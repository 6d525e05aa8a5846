"""An oracle of the paper's equations for the tests, written from the paper
(Huang, Tang, Lao, Symmetry 2022) and docs/method.md's corrections, not from formation/.

Plain functions, at one point or on a small graph, each as the equation reads: eq 9's
double integrator and its exact discretisation (eqs 14-16), the compact form (eq 6,
corrected), the leader-following consensus acceleration (eqs 5, 10-12 corrected), the
sampled headings and candidate points (eq 17), attraction (eq 7), classic repulsion and
its gradient (eq 8), Gaussian repulsion (eq 18) and the smoothing of section 3.3. Nothing
of the control law built on them: no pairs search, no blend, no safety filter, no limits.
"""

from __future__ import annotations

import math

import numpy as np

# --- eqs 9, 14-16: the double integrator and its exact discretisation -------------------


def double_integrator() -> tuple[np.ndarray, np.ndarray]:
    """K and Z of eq 9, s' = K s + Z a for s = (x, v): the printed K = [[0, 1], [0, 1]] is a
    typo for the double integrator the text describes (docs/method.md, interpretation 2)."""
    return np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])


def discretise(period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Kd = e^{K T} and Zd = integral_0^T e^{K y} Z dy of eqs 14-15 in closed form: K^2 = 0,
    so e^{K y} = I + y K, Kd = I + T K and Zd = [T^2 / 2, T]^T, exactly."""
    k, _ = double_integrator()
    return np.eye(2) + period_s * k, np.array([[0.5 * period_s**2], [period_s]])


def step(x: np.ndarray, v: np.ndarray, a: np.ndarray, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq 16, s((k+1)T) = Kd s(kT) + Zd a(kT), applied to every row and axis of (N, d)
    positions, velocities and accelerations."""
    kd, zd = discretise(period_s)
    new_x, new_v = np.empty_like(x), np.empty_like(v)
    for i in range(x.shape[0]):
        for c in range(x.shape[1]):
            s = kd @ np.array([x[i, c], v[i, c]]) + zd[:, 0] * a[i, c]
            new_x[i, c], new_v[i, c] = s
    return new_x, new_v


# --- eqs 5, 6, 10-12: second-order consensus ---------------------------------------------


def compact_matrix(lap: np.ndarray, omega: float, phi: float, dims: int) -> np.ndarray:
    """Eq 6 corrected (docs/method.md, interpretation 1): m' = ([[0, I], [-omega L, -phi L]] (x) I_d) m for
    m = (x, v), each vehicle's d coordinates adjacent."""
    n = lap.shape[0]
    block = np.block([[np.zeros((n, n)), np.eye(n)], [-omega * lap, -phi * lap]])
    return np.kron(block, np.eye(dims))


def consensus_accel(
    x: np.ndarray,
    v: np.ndarray,
    offsets: np.ndarray,
    leader: np.ndarray,
    edges: list[tuple[int, int]],
    pinning: np.ndarray,
    omega: float,
    phi: float,
) -> np.ndarray:
    """Eqs 10-12 with the leader term (docs/method.md, interpretation 3), for
    follower i with follower neighbours N_i (from the undirected ``edges``) and pinning b_i:

        a_i = -sum_{j in N_i} [omega ((x_i - F_i) - (x_j - F_j)) + phi (v_i - v_j)]
              - b_i [omega ((x_i - F_i) - x_L) + phi (v_i - v_L)]

    (N, d) rows; a leader (leader[i] == i) gets none."""
    a = np.zeros_like(x)
    for i in range(x.shape[0]):
        lead = leader[i]
        if lead == i:
            continue
        neighbours = [q for p, q in edges if p == i] + [p for p, q in edges if q == i]
        for j in neighbours:
            a[i] -= omega * ((x[i] - offsets[i]) - (x[j] - offsets[j])) + phi * (v[i] - v[j])
        a[i] -= pinning[i] * (omega * ((x[i] - offsets[i]) - x[lead]) + phi * (v[i] - v[lead]))
    return a


# --- eq 17: the sampled headings ---------------------------------------------------------


def headings(n: int) -> np.ndarray:
    """n direction angles eta_k = 2 pi k / n (radians from east), evenly spaced."""
    return np.array([2.0 * math.pi * k / n for k in range(n)])


def candidate_points(pos: np.ndarray, eta: np.ndarray, step_m: float) -> np.ndarray:
    """Eq 17's next positions P + l (cos eta_k, sin eta_k) of a UAV at ``pos`` (2,) -> (n, 2)."""
    return np.array([[pos[0] + step_m * math.cos(e), pos[1] + step_m * math.sin(e)] for e in eta])


# --- eqs 7, 8, 18: the potentials at a point ---------------------------------------------


def attraction(point: np.ndarray, goal: np.ndarray, gain: float) -> float:
    """Eq 7, U_a = zeta_a |P_goal - P|^2."""
    return gain * float(np.sum((np.asarray(goal) - np.asarray(point)) ** 2))


def attraction_gradient(point: np.ndarray, goal: np.ndarray, gain: float) -> np.ndarray:
    """The gradient of eq 7 in P: 2 zeta_a (P - P_goal)."""
    return 2.0 * gain * (np.asarray(point, dtype=float) - np.asarray(goal, dtype=float))


def classic_repulsion(point: np.ndarray, centre: np.ndarray, radius: float, psi: float, influence: float) -> float:
    """Eq 8, U = 1/2 psi (1/lambda - 1/lambda_0)^2 within lambda_0 and 0 beyond, lambda the
    distance from the UAV to the obstacle (a cylinder: to its surface)."""
    lam = math.dist(point, centre) - radius
    return 0.5 * psi * (1.0 / lam - 1.0 / influence) ** 2 if lam < influence else 0.0


def classic_repulsion_gradient(
    point: np.ndarray, centre: np.ndarray, radius: float, psi: float, influence: float
) -> np.ndarray:
    """The gradient of eq 8 in P: -psi (1/lambda - 1/lambda_0) / lambda^2 along the unit
    vector from the obstacle's centre to P (lambda grows along it), 0 beyond lambda_0."""
    away = np.asarray(point, dtype=float) - np.asarray(centre, dtype=float)
    dist = math.hypot(*away)
    lam = dist - radius
    if lam >= influence:
        return np.zeros(2)
    return -psi * (1.0 / lam - 1.0 / influence) / lam**2 * away / dist


def gaussian_repulsion(
    point: np.ndarray, centre: np.ndarray, r_u: float, r_ob: float, sigma: float, gain: float
) -> float:
    """Eq 18, U_rep = zeta_rep exp(-((x_u - x_ob)^2 + (y_u - y_ob)^2 - r_u^2 - r_ob^2) / sigma^2)."""
    dx, dy = point[0] - centre[0], point[1] - centre[1]
    return gain * math.exp(-(dx * dx + dy * dy - r_u * r_u - r_ob * r_ob) / sigma**2)


# --- section 3.3: the smoothing ----------------------------------------------------------


def smooth(now: np.ndarray, previous: np.ndarray | None, ratio: float) -> np.ndarray:
    """U_s(t) = b U(t) + (1 - b) U_s(t - 1); the first step takes U as it is."""
    return np.asarray(now) if previous is None else ratio * np.asarray(now) + (1.0 - ratio) * np.asarray(previous)

"""Second-order leader-following consensus with formation offsets.

Paper eqs 5 and 10-12 in the corrected form of docs/method.md, interpretation 3:

    a_i = -sum_j L_ij [w (x_j - F_j) + p v_j] - b_i [w ((x_i - F_i) - x_L) + p (v_i - v_L)]

where L is the Laplacian among followers, b_i = 1 for followers that hear the
leader, and F_i the offset of follower i from its leader. The compact form (eq 6
corrected, interpretation 1) is m' = ([[0, I], [-wL, -pL]] (x) I_d) m. The discretisation
of the double integrator (eqs 14-16, with eq 9's K corrected, interpretation 2) is exact:
Kd = I + T K, Zd = [T^2/2, T]^T.
"""

from __future__ import annotations

import numpy as np


def double_integrator() -> tuple[np.ndarray, np.ndarray]:
    """K and Z of eq 9 (the printed K = [[0, 1], [0, 1]] is a typo: with it the velocity
    state would feed back into itself as a position)."""
    return np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])


def discretise(period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Kd = e^{K T} = I + T K (the series of eq 15 ends: K^2 = 0) and Zd = [T^2/2, T]^T (eq 16)."""
    k, _ = double_integrator()
    return np.eye(2) + period_s * k, np.array([[0.5 * period_s**2], [period_s]])


def compact_matrix(lap: np.ndarray, omega: float, phi: float, dims: int) -> np.ndarray:
    """System matrix of m' = M m for m = (x, v) stacked per axis (corrected eq 6)."""
    n = lap.shape[0]
    block = np.block([[np.zeros((n, n)), np.eye(n)], [-omega * lap, -phi * lap]])
    return np.kron(block, np.eye(dims))


def consensus_accel(
    pos_m: np.ndarray,
    vel_m_s: np.ndarray,
    offsets_m: np.ndarray,
    leader_index: np.ndarray,
    laplacian: np.ndarray,
    pinning: np.ndarray,
    omega: float,
    phi: float,
) -> np.ndarray:
    """Consensus acceleration (N, d) of every vehicle (zero rows for leaders).

    pos_m, vel_m_s, offsets_m: (N, d); leader_index (N,): each vehicle's leader;
    laplacian (N, N): follower-follower Laplacian (zero rows/columns for leaders);
    pinning (N,): b_i.
    """
    err = pos_m - offsets_m  # x_i - F_i
    y = omega * err + phi * vel_m_s
    coupling = -(laplacian @ y)
    lead_pos = pos_m[leader_index]
    lead_vel = vel_m_s[leader_index]
    pinned = -pinning[:, None] * (omega * (err - lead_pos) + phi * (vel_m_s - lead_vel))
    return coupling + pinned


def without_inactive(
    laplacian: np.ndarray, pinning: np.ndarray, leader_index: np.ndarray, active: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The follower Laplacian and pinning with inactive vehicles taken out of the graph.

    Edges to an inactive follower are dropped (its stale state must not pull on the
    others). A follower left with no path to its leader through active followers,
    or whose leader is inactive, is pinned to its leader directly (b_i = 1): the
    companion knows every state, so this degraded graph still has a spanning tree.
    """
    if active.all():
        return laplacian, pinning
    adj = np.diag(np.diag(laplacian)) - laplacian
    adj[~active, :] = 0.0
    adj[:, ~active] = 0.0
    pin = np.where(active & active[leader_index], pinning, 0.0)
    # followers reachable from a pinned follower through active edges keep their graph
    reached = pin > 0
    frontier = reached.copy()
    while frontier.any():
        frontier = (adj[frontier].sum(axis=0) > 0) & ~reached
        reached |= frontier
    is_follower = np.arange(len(pin)) != leader_index
    pin = np.where(is_follower & active & ~reached, 1.0, pin)
    return np.diag(adj.sum(axis=1)) - adj, pin


def step_state(
    pos_m: np.ndarray, vel_m_s: np.ndarray, accel_m_s2: np.ndarray, period_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """One step of eq 16, s((k+1)T) = Kd s(kT) + Zd a(kT), for (N, d) arrays, with the Kd
    and Zd of :func:`discretise` (the control law's consensus step)."""
    kd, zd = discretise(period_s)
    return (
        kd[0, 0] * pos_m + kd[0, 1] * vel_m_s + zd[0, 0] * accel_m_s2,
        kd[1, 0] * pos_m + kd[1, 1] * vel_m_s + zd[1, 0] * accel_m_s2,
    )

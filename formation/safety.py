"""The safety filter: the horizontal commands made safe and flyable (not in the paper).

With n the unit vector from a body to the UAV and h the clearance beyond the safety
distance, the closing speed may not exceed min(k h, v_stop(h)): k h brings the UAV to
the safety distance without overshoot through its velocity loop's lag, v_stop is the
speed from which it still stops within h, reacting after that lag and braking at half
its acceleration limit (the other half is left for steering). The companion
commands both UAVs of a pair, so that constraint is on their relative velocity and the
correction is shared half and half; a UAV it does not command (stale, released, or a
leader that flies its own mission) is taken to keep its measured velocity, and a static
obstacle cannot yield: there the UAV takes the whole correction.

Each constraint is a half-plane in velocity; so are the limits of one tick, as discs:
the change from the previous command is at most a_max dt, the speed at most v_max. The
command is the wanted velocity moved into their intersection by alternating
projections (the half-planes of UAV pairs averaged per vehicle, each UAV's static
obstacles one at a time, then the two discs), which converge when the intersection is
not empty and stay bounded when it is. The discs come last: a limit is physics, so when
no command within them keeps every clearance, the one kept is the closest to it.
"""

from __future__ import annotations

import numpy as np

from formation.pairs import Pairs, clearance
from formation.plan import FormationPlan
from formation.potential import sum_by
from formation.vehicle_model import clip_norm

ITERATIONS = 16
RIGHT_HAND = 0.5
_TOL_M_S = 1e-6


def stopping_speed(distance_m: np.ndarray, decel_m_s2: float, lag_s: float) -> np.ndarray:
    """The speed v from which a vehicle that reacts after ``lag_s`` and then brakes at
    ``decel_m_s2`` stops within ``distance_m``: v lag + v^2 / (2 decel) = distance."""
    reach = decel_m_s2 * lag_s
    return np.sqrt(reach * reach + 2.0 * decel_m_s2 * distance_m) - reach


def closing_budget(plan: FormationPlan, clearance_m: np.ndarray, dt_s: float) -> np.ndarray:
    """The largest closing speed allowed at each clearance (module docstring).

    The linear part k h makes the clearance approach the safety distance like
    h' = -k h, through the vehicle's velocity loop (time constant tau, plus the tick):
    tau h'' + h' + k h = 0 has no overshoot (no breach) for k <= 1 / (4 tau).

    Inside the safety distance (h < 0) the budget is k h < 0: the pair must open again at
    that rate. With a budget of 0 there, what the velocity loop's lag lets in on a
    command change is kept, and a jammed pair crept 7 cm inside over 15 s (the beside
    family, seed 1110109511)."""
    h = clearance_m - plan.safety_distance_m
    lim = plan.limits
    lag_s = lim.vel_time_constant_s + dt_s
    outside = np.maximum(h, 0.0)
    budget = np.minimum(outside / (4.0 * lag_s), stopping_speed(outside, 0.5 * lim.max_accel_m_s2, lag_s))
    return np.where(h < 0.0, h / (4.0 * lag_s), budget)


def _obstacle_rounds(who: np.ndarray) -> list[np.ndarray]:
    """Index sets of constraints such that each UAV appears at most once per set, its
    constraints in order: round r holds every UAV's r-th."""
    order = np.argsort(who, kind="stable")
    first = np.flatnonzero(np.r_[True, who[order][1:] != who[order][:-1]])
    rank = np.empty(len(who), dtype=int)
    rank[order] = np.arange(len(who)) - np.repeat(first, np.diff(np.r_[first, len(who)]))
    return [np.flatnonzero(rank == r) for r in range(int(rank.max()) + 1)]


def safe_velocity(
    plan: FormationPlan,
    wanted2: np.ndarray,
    previous2: np.ndarray,
    pos2: np.ndarray,
    pairs: Pairs,
    measured_vel2: np.ndarray,
    commanded: np.ndarray,
    dt_s: float,
) -> np.ndarray:
    """(N, 2) horizontal commands: ``wanted2`` within the clearance constraints of ``pairs``
    and the limits of one tick from ``previous2`` (module docstring). Rows of vehicles not
    ``commanded`` are returned as wanted."""
    lim = plan.limits
    step_m_s = lim.max_accel_m_s2 * dt_s
    out = wanted2.copy()
    normal, gap = clearance(pos2, pairs)
    budget = closing_budget(plan, gap, dt_s)
    who, other, uav = pairs.uav, pairs.other, pairs.is_uav
    mine = commanded[who]
    theirs = np.zeros(len(who), dtype=bool)
    theirs[uav] = commanded[other[uav]]
    joint = uav & mine & theirs & (who < other)  # each commanded pair once
    rhs = -budget
    moving = uav & mine & ~theirs
    rhs[moving] += np.einsum("pd,pd->p", measured_vel2[other[moving]], normal[moving])
    # a half-plane that no velocity within the speed limit can cross is dropped
    keep = (joint | moving | (~uav & mine)) & (rhs > -np.where(joint, 2.0, 1.0) * lim.max_speed_m_s)
    soft = keep & uav
    hard = keep & ~uav
    s_who, s_other, s_n, s_rhs, s_joint = who[soft], other[soft], normal[soft], rhs[soft], joint[soft]
    s_share = np.where(s_joint, 0.5, 1.0)
    s_partner = np.where(s_joint, s_other, s_who)
    s_right = np.column_stack([-s_n[:, 1], s_n[:, 0]])  # to the right of the UAV's line of sight to the other
    h_who, h_n, h_rhs = who[hard], normal[hard], rhs[hard]
    rounds = _obstacle_rounds(h_who) if h_who.size else []
    n = len(out)
    idx = np.flatnonzero(commanded)
    for _ in range(ITERATIONS):
        if s_who.size:
            along = np.einsum("pd,pd->p", out[s_who], s_n) - s_joint * np.einsum("pd,pd->p", out[s_partner], s_n)
            deficit = np.maximum(s_rhs - along, 0.0)
            hit = (deficit > _TOL_M_S).astype(float)
            owed = (deficit * s_share)[:, None] * (s_n + RIGHT_HAND * s_right)
            count = sum_by(s_who, hit, n) + sum_by(s_partner[s_joint], hit[s_joint], n)
            delta = sum_by(s_who, owed, n) - sum_by(s_partner[s_joint], owed[s_joint], n)
            out = out + delta / np.maximum(count, 1.0)[:, None]
        for sel in rounds:
            i = h_who[sel]
            deficit = np.maximum(h_rhs[sel] - np.einsum("pd,pd->p", out[i], h_n[sel]), 0.0)
            out[i] += deficit[:, None] * h_n[sel]
        before = out[idx]
        out[idx] = clip_norm(previous2[idx] + clip_norm(out[idx] - previous2[idx], step_m_s), lim.max_speed_m_s)
        if np.all(np.abs(out[idx] - before) < _TOL_M_S) and not _violated(
            out, s_who, s_partner, s_joint, s_n, s_rhs, h_who, h_n, h_rhs
        ):
            break
    return out


def _violated(
    out: np.ndarray,
    s_who: np.ndarray,
    s_partner: np.ndarray,
    s_joint: np.ndarray,
    s_n: np.ndarray,
    s_rhs: np.ndarray,
    h_who: np.ndarray,
    h_n: np.ndarray,
    h_rhs: np.ndarray,
) -> bool:
    if s_who.size:
        along = np.einsum("pd,pd->p", out[s_who], s_n) - s_joint * np.einsum("pd,pd->p", out[s_partner], s_n)
        if np.any(s_rhs - along > _TOL_M_S):
            return True
    return bool(h_who.size and np.any(h_rhs - np.einsum("pd,pd->p", out[h_who], h_n) > _TOL_M_S))

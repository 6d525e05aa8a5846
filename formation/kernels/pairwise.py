"""What each (UAV, body) pair asks for: the blend weight (step 3 of formation.control)
and the safety filter (step 4; not in the paper).

With n the unit vector from a body to the UAV and h the clearance beyond the safety
distance, the closing speed may not exceed min(k h, v_stop(h)): k h brings the UAV to
the safety distance without overshoot through its velocity loop's lag, v_stop is the
speed from which it still stops within h, reacting after that lag and braking at half
its acceleration limit (the other half is left for steering). The companion
commands both UAVs of a pair, so that constraint is on their relative velocity and the
correction is shared half and half; a UAV it does not command (stale, released, or a
leader that flies its own mission) is taken to keep its measured velocity, and a static
obstacle cannot yield: there the UAV takes the whole correction.

The distance kept is the safety distance widened by each UAV's position margin m_i (how far
its true position may be from the one it reports: formation.control.control_step's
``pos_sigma_m`` times the mission's ``uncertainty_sigmas``): m_i from an obstacle,
hypot(m_i, m_j) between two UAVs, whose errors are independent. The true clearance is then
at least the safety distance while each error is within its margin.

Each constraint is a half-plane in velocity; so are the limits of one tick, as discs:
the change from the previous command is at most a_max dt, the speed at most v_max. The
command is the wanted velocity moved into their intersection by alternating
projections (the half-planes of UAV pairs averaged per vehicle, each UAV's static
obstacles one at a time, then the two discs), which converge when the intersection is
not empty and stay bounded when it is. The discs come last: a limit is physics, so when
no command within them keeps every clearance, the one kept is the closest to it.
"""

from __future__ import annotations

import math

import numpy as np

from formation.kernels.base import jit
from formation.kernels.vehicle import shrink

ITERATIONS = 16  # alternating projections per tick
RIGHT_HAND = 0.5  # share of a UAV pair's correction turned to the right of the normal
TOL_M_S = 1e-6


@jit
def _relu(x: float) -> float:
    """np.maximum(x, 0.0): a NaN stays NaN."""
    return 0.0 if x < 0.0 else x


@jit
def _max_nan(a: float, b: float) -> float:
    """np.maximum: NaN wins."""
    if a != a or b != b:
        return np.nan
    return a if a > b else b


@jit
def _clearance(pos2: np.ndarray, i: int, centre: np.ndarray, radius: float, is_uav: bool) -> tuple[float, float, float]:
    """The unit normal from a body to UAV i and the clearance: to an obstacle's surface, or
    the centre distance to another UAV (the safety distance is centre to centre)."""
    dx, dy = pos2[i, 0] - centre[0], pos2[i, 1] - centre[1]
    dist = math.sqrt(dx * dx + dy * dy)
    scale = max(dist, 1e-9)
    return dx / scale, dy / scale, (dist if is_uav else dist - radius)


@jit
def blend_weight(
    n: int,
    uav: np.ndarray,
    kind: np.ndarray,
    other: np.ndarray,
    pos2: np.ndarray,
    centre: np.ndarray,
    radius: np.ndarray,
    short: np.ndarray,
    offsets: np.ndarray,
    starts: np.ndarray,
    fulls: np.ndarray,
    safety_m: float,
    mate_band_share: float,
    method: int,
    mate_kind: int,
    obstacle_kind: int,
) -> np.ndarray:
    """Step 3's APF weight (n,) in [0, 1] of each UAV: the largest over its pairs of a
    smoothstep from the blend start (weight 0) to the full blend (weight 1) of that pair's
    kind. Group mates blend from min(2 s, s + mate_band_share (|F_i - F_j| - s)) to s (s the
    safety distance), so two mates whose slots are closer than twice the safety distance
    are outside the band when they hold their slots (validation keeps slots at least s
    apart); a UAV of another group moves from the other groups' band towards the mates'
    default, 2 s to s, by the pair's short-range share (formation.kernels.step._pairs).
    ``starts`` and ``fulls`` by kind (the mates' from their slots); method 0 improved (the
    smoothstep), 1 classic and 2 paper: a switch, as the paper switches to the field on
    meeting an obstacle (the paper's obstacles are static ones and the other group: not
    for mates)."""
    w = np.zeros(n)
    for p in range(uav.shape[0]):
        i, kd = uav[p], kind[p]
        gap = _clearance(pos2, i, centre[p], radius[p], kd != obstacle_kind)[2]
        start, full = starts[kd], fulls[kd]
        if kd != mate_kind and kd != obstacle_kind:  # another group's UAV, by its short-range share
            start += short[p] * (2.0 * safety_m - start)
            full += short[p] * (safety_m - full)
        if kd == mate_kind:
            dx = offsets[i, 0] - offsets[other[p], 0]
            dy = offsets[i, 1] - offsets[other[p], 1]
            slot_gap = math.sqrt(dx * dx + dy * dy)
            start = min(2.0 * safety_m, safety_m + mate_band_share * (slot_gap - safety_m))
        x = (start - gap) / max(start - full, 1e-9)
        if method == 0:  # improved: a smoothstep
            x = 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)
            value = x * x * (3.0 - 2.0 * x)
        else:  # classic, paper: a switch (the paper's not for mates)
            value = 1.0 if x > 0.0 and not (method == 2 and kd == mate_kind) else 0.0
        w[i] = _max_nan(w[i], value)
    return w


@jit
def _clip_norm2(x: float, y: float, limit: float) -> tuple[float, float]:
    """(x, y) scaled down to norm ``limit`` where longer (formation.kernels.vehicle.shrink)."""
    scale = shrink(math.sqrt(x * x + y * y), limit)
    return x * scale, y * scale


@jit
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
    tol: float,
) -> bool:
    for p in range(s_who.shape[0]):
        w, q = s_who[p], s_partner[p]
        a = out[w, 0] * s_n[p, 0] + out[w, 1] * s_n[p, 1]
        b = out[q, 0] * s_n[p, 0] + out[q, 1] * s_n[p, 1]
        if s_rhs[p] - (a - (1.0 if s_joint[p] else 0.0) * b) > tol:
            return True
    for p in range(h_who.shape[0]):
        w = h_who[p]
        if h_rhs[p] - (out[w, 0] * h_n[p, 0] + out[w, 1] * h_n[p, 1]) > tol:
            return True
    return False


@jit
def _project(
    out: np.ndarray,
    previous2: np.ndarray,
    idx: np.ndarray,
    step_m_s: float,
    max_speed_m_s: float,
    s_who: np.ndarray,
    s_partner: np.ndarray,
    s_joint: np.ndarray,
    s_share: np.ndarray,
    s_n: np.ndarray,
    s_right: np.ndarray,
    s_rhs: np.ndarray,
    h_who: np.ndarray,
    h_n: np.ndarray,
    h_rhs: np.ndarray,
    iterations: int,
    right_hand: float,
    tol: float,
) -> None:
    n = out.shape[0]
    count, count_j = np.zeros(n), np.zeros(n)
    delta, delta_j = np.zeros((n, 2)), np.zeros((n, 2))
    for _ in range(iterations):
        if s_who.shape[0]:
            count[:], count_j[:], delta[:], delta_j[:] = 0.0, 0.0, 0.0, 0.0
            for p in range(s_who.shape[0]):
                w, q = s_who[p], s_partner[p]
                a = out[w, 0] * s_n[p, 0] + out[w, 1] * s_n[p, 1]
                b = out[q, 0] * s_n[p, 0] + out[q, 1] * s_n[p, 1]
                deficit = _relu(s_rhs[p] - (a - (1.0 if s_joint[p] else 0.0) * b))
                hit = 1.0 if deficit > tol else 0.0
                f = deficit * s_share[p]
                o0 = f * (s_n[p, 0] + right_hand * s_right[p, 0])
                o1 = f * (s_n[p, 1] + right_hand * s_right[p, 1])
                count[w] += hit
                delta[w, 0] += o0
                delta[w, 1] += o1
                if s_joint[p]:
                    count_j[q] += hit
                    delta_j[q, 0] += o0
                    delta_j[q, 1] += o1
            for i in range(n):
                c = max(count[i] + count_j[i], 1.0)
                out[i, 0] = out[i, 0] + (delta[i, 0] - delta_j[i, 0]) / c
                out[i, 1] = out[i, 1] + (delta[i, 1] - delta_j[i, 1]) / c
        for p in range(h_who.shape[0]):  # each UAV's obstacles in order, as the reference's rounds
            w = h_who[p]
            deficit = _relu(h_rhs[p] - (out[w, 0] * h_n[p, 0] + out[w, 1] * h_n[p, 1]))
            out[w, 0] += deficit * h_n[p, 0]
            out[w, 1] += deficit * h_n[p, 1]
        settled = True
        for i in idx:
            x0, x1 = out[i, 0], out[i, 1]
            dx, dy = _clip_norm2(x0 - previous2[i, 0], x1 - previous2[i, 1], step_m_s)
            out[i, 0], out[i, 1] = _clip_norm2(previous2[i, 0] + dx, previous2[i, 1] + dy, max_speed_m_s)
            settled = settled and abs(out[i, 0] - x0) < tol and abs(out[i, 1] - x1) < tol
        if settled and not _violated(out, s_who, s_partner, s_joint, s_n, s_rhs, h_who, h_n, h_rhs, tol):
            break


@jit
def safe_velocity(
    wanted2: np.ndarray,
    previous2: np.ndarray,
    pos2: np.ndarray,
    who: np.ndarray,
    is_uav: np.ndarray,
    other: np.ndarray,
    centre: np.ndarray,
    radius: np.ndarray,
    commanded: np.ndarray,
    measured_vel2: np.ndarray,
    safety_m: float,
    margin_m: np.ndarray,
    lag_s: float,
    max_accel_m_s2: float,
    dt_s: float,
    max_speed_m_s: float,
    iterations: int,
    right_hand: float,
    tol: float,
) -> np.ndarray:
    """The wanted horizontal commands (N, 2) made safe (module docstring): the constraints
    of the pairs built and projected in one pass. ``who``/``other``/``centre``/``radius``:
    the pairs; ``commanded`` (N,): the UAVs the companion commands (the others keep their
    ``measured_vel2``); ``margin_m`` (N,): each UAV's position margin (module docstring);
    ``lag_s``: the velocity loop's time constant plus the tick."""
    n_pairs = who.shape[0]
    s_who, s_partner = np.empty(n_pairs, dtype=np.int64), np.empty(n_pairs, dtype=np.int64)
    s_joint, s_share = np.empty(n_pairs, dtype=np.bool_), np.empty(n_pairs)
    s_n, s_right, s_rhs = np.empty((n_pairs, 2)), np.empty((n_pairs, 2)), np.empty(n_pairs)
    h_who, h_n, h_rhs = np.empty(n_pairs, dtype=np.int64), np.empty((n_pairs, 2)), np.empty(n_pairs)
    decel = 0.5 * max_accel_m_s2
    reach = decel * lag_s
    soft = hard = 0
    for p in range(n_pairs):
        w, o, uav = who[p], other[p], is_uav[p]
        mine = commanded[w]
        theirs = uav and commanded[o]
        joint = uav and mine and theirs and w < o
        moving = uav and mine and not theirs
        if not (joint or moving or (not uav and mine)):
            continue
        n0, n1, gap = _clearance(pos2, w, centre[p], radius[p], uav)
        widen = math.sqrt(margin_m[w] * margin_m[w] + margin_m[o] * margin_m[o]) if uav else margin_m[w]
        h = gap - safety_m - widen  # the closing budget min(k h, v_stop(h)); inside the distance k h < 0
        if h < 0.0:
            budget = h / (4.0 * lag_s)
        else:
            h = _relu(h)
            budget = min(h / (4.0 * lag_s), math.sqrt(reach * reach + 2.0 * decel * h) - reach)
        rhs = -budget
        if moving:
            rhs += measured_vel2[o, 0] * n0 + measured_vel2[o, 1] * n1
        if not rhs > -(2.0 if joint else 1.0) * max_speed_m_s:  # no velocity within the limit crosses it
            continue
        if uav:
            s_who[soft], s_partner[soft], s_joint[soft] = w, (o if joint else w), joint
            s_share[soft], s_rhs[soft] = (0.5 if joint else 1.0), rhs
            s_n[soft, 0], s_n[soft, 1], s_right[soft, 0], s_right[soft, 1] = n0, n1, -n1, n0
            soft += 1
        else:
            h_who[hard], h_n[hard, 0], h_n[hard, 1], h_rhs[hard] = w, n0, n1, rhs
            hard += 1
    out = wanted2.copy()
    idx = np.flatnonzero(commanded)
    _project(
        out, previous2, idx, max_accel_m_s2 * dt_s, max_speed_m_s,
        s_who[:soft], s_partner[:soft], s_joint[:soft], s_share[:soft], s_n[:soft], s_right[:soft], s_rhs[:soft],
        h_who[:hard], h_n[:hard], h_rhs[:hard], iterations, right_hand, tol,
    )  # fmt: skip
    return out

"""Summary metrics and per-time series of a flown (or simulated) trajectory.

Pure numpy functions of the sampled run: times ``t_s`` (T,), positions ``pos_m``,
velocities ``vel_m_s`` and commanded velocities ``cmd_vel_m_s``, each (T, N, 3) ENU
(z up). Definitions (docs/method.md repeats them):

- UAV-UAV distance: 3-D distance between centres. A collision is the pair closer
  than twice the UAV radius; obstacles are vertical cylinders, and the clearance of a
  UAV is its horizontal centre distance to the axis minus the obstacle radius; a
  collision is a clearance below the UAV radius.
- Collisions are counted as *events*: a pair (UAV-UAV or UAV-obstacle) entering the
  collision condition counts once, until it leaves it. A run that starts in collision
  counts that as one event at the first sample.
- Formation error of follower i: horizontal |x_i - (x_L + F_i)|, with x_L its group
  leader's position and F_i its offset. ``formation_error_final_rms_m`` is the RMS
  over the followers still flown (not ``released``) at the last sample.
- ``released``: the vehicles a live run lost or released, each with its own final
  formation error (None for a leader) and speed; they count in the collisions and
  separations (they are still there) but not in the formation error, the time to
  formation, the leader goal error or the final speed, which describe the vehicles
  still flown. Empty offline.
- ``time_to_formation_s``: time from the first sample after which the formation RMS
  error stays below ``formation_threshold_m`` (default 1 m) for the rest of the run;
  None if it is not below at the end (or there are no followers).
- ``heading_jitter_rad_s``: commanded horizontal heading atan2(v_n, v_e); the mean
  over vehicles and samples of |wrapped heading change| / sample interval, counted
  only between samples whose commanded horizontal speed both exceed
  ``jitter_min_speed_m_s`` (default 0.5 m/s).
- ``leader_goal_error_m``: final horizontal distance of each companion-steered leader
  to its group's goal, worst group (None without a steered leader).
- ``final_speed_max_mps``: largest 3-D speed of any vehicle at the last sample.

Every (T, N) or (T, pairs) intermediate is computed in time chunks of about
_CHUNK_ELEMENTS values, so the memory of ``summarise`` stays bounded (a few tens of
megabytes) whatever T: a memory-mapped trajectory (companion.rundir) is read chunk by
chunk, never whole. Only (T,) series and (pairs,) minima are kept. Above _TREE_PAIRS
pairs the separations come from a k-d tree per sample (the same figures, with a cost
that grows with N log N, not N^2).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from formation.plan import FormationPlan

FORMATION_THRESHOLD_M = 1.0
JITTER_MIN_SPEED_M_S = 0.5
_CHUNK_ELEMENTS = 1_000_000  # pair-distance elements per time chunk (8 MB of float64)
_TREE_PAIRS = 50_000  # above this many pairs (N > 316) the separations come from a k-d tree per sample


# ---------------------------------------------------------------- input checks


def _check_series(t_s: np.ndarray, *arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    t_s = np.asarray(t_s, dtype=float)
    if t_s.ndim != 1 or t_s.size == 0:
        raise ValueError(f"t_s: expected a non-empty (T,) array, got shape {t_s.shape}")
    out = [t_s]
    for a in arrays:
        a = np.asarray(a, dtype=float)
        if a.ndim != 3 or a.shape[0] != t_s.size or a.shape[2] != 3:
            raise ValueError(f"expected a (T, N, 3) array with T = {t_s.size}, got shape {a.shape}")
        out.append(a)
    return tuple(out)


def _time_chunks(n_t: int, per_sample: int) -> Iterator[slice]:
    step = max(1, _CHUNK_ELEMENTS // max(per_sample, 1))
    for start in range(0, n_t, step):
        yield slice(start, min(start + step, n_t))


def _nanmin(values: np.ndarray) -> float | None:
    finite = values[np.isfinite(values)]
    return float(finite.min()) if finite.size else None


# ---------------------------------------------------------------- pairs and distances


def pair_indices(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Unordered pairs (i < j) of n vehicles, in row-major order: both (P,)."""
    i, j = np.triu_indices(n, 1)
    return i.astype(int), j.astype(int)


def _pair_sq_distances(pos_m: np.ndarray, pair_i: np.ndarray, pair_j: np.ndarray) -> np.ndarray:
    """Squared 3-D distances (T, P) of pairs (a transposed view of a (P, T) array).

    One coordinate at a time, gathering whole rows of a vehicle-major (N, T) copy:
    several times faster than fancy indexing along the vehicle axis of (T, N, 3)."""
    coords = np.ascontiguousarray(np.moveaxis(pos_m, 0, -1))  # (N, 3, T)
    d2 = np.zeros((len(pair_i), pos_m.shape[0]))
    for c in range(coords.shape[1]):
        rows = coords[:, c]
        diff = rows[pair_i] - rows[pair_j]
        d2 += diff * diff
    return d2.T


def pair_distance_series(
    pos_m: np.ndarray, pair_i: np.ndarray | None = None, pair_j: np.ndarray | None = None
) -> np.ndarray:
    """3-D distances (T, P) of the given pairs (default: all pairs i < j) over time.

    Meant for figures with a modest number of pairs; the summary uses the chunked
    reductions below, which never hold all pairs at all times."""
    pos_m = np.asarray(pos_m, dtype=float)
    if pair_i is None or pair_j is None:
        pair_i, pair_j = pair_indices(pos_m.shape[1])
    out = np.empty((pos_m.shape[0], len(pair_i)))
    for sl in _time_chunks(pos_m.shape[0], len(pair_i)):
        out[sl] = np.sqrt(_pair_sq_distances(pos_m[sl], pair_i, pair_j))
    return out


def min_separation_series(pos_m: np.ndarray, group_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smallest distance at each sample between UAVs of the same group and of different
    groups: two (T,) arrays, NaN where no such pair exists."""
    pos_m = np.asarray(pos_m, dtype=float)
    group_index = np.asarray(group_index)
    pi, pj = pair_indices(pos_m.shape[1])
    same = group_index[pi] == group_index[pj]
    n_t = pos_m.shape[0]
    out_same, out_other = np.full(n_t, np.nan), np.full(n_t, np.nan)
    for sl in _time_chunks(n_t, len(pi)):
        d = np.sqrt(_pair_sq_distances(pos_m[sl], pi, pj))
        if same.any():
            out_same[sl] = d[:, same].min(axis=1)
        if (~same).any():
            out_other[sl] = d[:, ~same].min(axis=1)
    return out_same, out_other


def obstacle_clearance_series(pos_m: np.ndarray, center_m: np.ndarray, radius_m: np.ndarray) -> np.ndarray:
    """Clearance (T, N, M) of each UAV centre to each cylinder surface (horizontal, metres;
    negative inside)."""
    pos_m = np.asarray(pos_m, dtype=float)
    center_m = np.asarray(center_m, dtype=float).reshape(-1, 2)
    radius_m = np.asarray(radius_m, dtype=float)
    rel = pos_m[:, :, None, :2] - center_m[None, None]
    return np.linalg.norm(rel, axis=-1) - radius_m


def count_events(condition: np.ndarray, previous: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Entries into a boolean condition over time.

    condition (T, P): True while pair p is in the condition; previous (P,): the
    condition just before the first row (default all False). Returns the (T, P)
    boolean array of entries (False -> True transitions) and the last row, to chain chunks."""
    condition = np.asarray(condition, dtype=bool)
    if previous is None:
        previous = np.zeros(condition.shape[1], dtype=bool)
    before = np.vstack([previous[None], condition[:-1]])
    return condition & ~before, condition[-1].copy()


# ---------------------------------------------------------------- separation and collisions


def _separation_summary(
    t_s: np.ndarray, pos_m: np.ndarray, names: Sequence[str], group_index: np.ndarray, collide_m: float
) -> dict[str, Any]:
    if pos_m.shape[1] * (pos_m.shape[1] - 1) // 2 > _TREE_PAIRS:
        return _separation_summary_tree(t_s, pos_m, names, group_index, collide_m)
    n_t, n = pos_m.shape[:2]
    pi, pj = pair_indices(n)
    same = group_index[pi] == group_index[pj]
    min_sq = np.full(len(pi), np.inf)
    prev = np.zeros(len(pi), dtype=bool)
    events: list[dict[str, Any]] = []
    for sl in _time_chunks(n_t, len(pi)):
        d2 = _pair_sq_distances(pos_m[sl], pi, pj)
        min_sq = np.fmin(min_sq, np.fmin.reduce(d2, axis=0))  # fmin skips NaN samples
        entered, prev = count_events(d2 < collide_m * collide_m, prev)
        for k, p in zip(*np.nonzero(entered)):
            events.append({"time_s": float(t_s[sl][k]), "kind": "uav", "vehicle": names[pi[p]], "other": names[pj[p]]})
    min_pair = np.where(np.isfinite(min_sq), np.sqrt(min_sq), np.nan)
    return {
        "all": _nanmin(min_pair),
        "same": _nanmin(min_pair[same]),
        "other": _nanmin(min_pair[~same]) if (~same).any() else None,
        "events": events,
    }


def _separation_summary_tree(
    t_s: np.ndarray, pos_m: np.ndarray, names: Sequence[str], group_index: np.ndarray, collide_m: float
) -> dict[str, Any]:
    """_separation_summary for a fleet, sample by sample: the same-group pairs directly (a
    group's own pairs only), the closest pair of different groups and the pairs in contact
    from a k-d tree of the known positions (each UAV's k nearest, k one more than the
    largest group, hold its nearest UAV of another group). The cost grows with N log N
    and the groups' own pairs per sample, not with all N^2 / 2 pairs."""
    n = pos_m.shape[1]
    group_index = np.asarray(group_index)
    mates = [np.flatnonzero(group_index == g) for g in np.unique(group_index)]
    pairs = [np.triu_indices(len(m), 1) for m in mates]
    si = np.concatenate([m[a] for m, (a, _) in zip(mates, pairs)]).astype(int)
    sj = np.concatenate([m[b] for m, (_, b) in zip(mates, pairs)]).astype(int)
    k = min(n, max(len(m) for m in mates) + 1)
    best_same = best_other = np.inf
    before: set[tuple[int, int]] = set()
    events: list[dict[str, Any]] = []
    for step in range(pos_m.shape[0]):
        sample = np.asarray(pos_m[step], dtype=float)
        if len(si):
            d2 = ((sample[si] - sample[sj]) ** 2).sum(axis=1)
            best_same = float(np.fmin(best_same, np.fmin.reduce(d2)))  # fmin skips NaN
        known = np.flatnonzero(np.isfinite(sample).all(axis=1))
        contact: set[tuple[int, int]] = set()
        if len(known) >= 2:
            tree = cKDTree(sample[known])
            dist, idx = tree.query(sample[known], k=min(k, len(known)))
            other = np.where(group_index[known][idx[:, 1:]] != group_index[known][:, None], dist[:, 1:], np.inf)
            a, b = np.unravel_index(np.argmin(other), other.shape)  # column 0 of idx: the UAV itself
            if np.isfinite(other[a, b]):  # its distance as the pair sums compute it, for the same figure
                d2 = float(((sample[known[a]] - sample[known[idx[a, b + 1]]]) ** 2).sum())
                best_other = min(best_other, math.sqrt(d2))
            close = tree.query_pairs(collide_m, output_type="ndarray")
            for a, b in close:
                i, j = sorted((int(known[a]), int(known[b])))
                if float(np.sum((sample[i] - sample[j]) ** 2)) < collide_m * collide_m:  # strictly closer
                    contact.add((i, j))
        for i, j in sorted(contact - before):
            events.append({"time_s": float(t_s[step]), "kind": "uav", "vehicle": names[i], "other": names[j]})
        before = contact
    same_m = math.sqrt(best_same) if np.isfinite(best_same) else None
    other_m = best_other if np.isfinite(best_other) else None
    values = [v for v in (same_m, other_m) if v is not None]
    return {"all": min(values) if values else None, "same": same_m, "other": other_m, "events": events}


def _obstacle_summary(
    t_s: np.ndarray,
    pos_m: np.ndarray,
    names: Sequence[str],
    center_m: np.ndarray,
    radius_m: np.ndarray,
    uav_radius_m: float,
) -> dict[str, Any]:
    n_t, n = pos_m.shape[:2]
    m = len(radius_m)
    if m == 0:
        return {"min": None, "events": []}
    lowest = np.inf
    prev = np.zeros(n * m, dtype=bool)
    events: list[dict[str, Any]] = []
    for sl in _time_chunks(n_t, 3 * n * m):
        c = obstacle_clearance_series(pos_m[sl], center_m, radius_m).reshape(-1, n * m)
        finite = c[np.isfinite(c)]
        if finite.size:
            lowest = min(lowest, float(finite.min()))
        entered, prev = count_events(c < uav_radius_m, prev)
        for k, p in zip(*np.nonzero(entered)):
            events.append(
                {
                    "time_s": float(t_s[sl][k]),
                    "kind": "obstacle",
                    "vehicle": names[p // m],
                    "other": f"obstacle[{p % m}]",
                }
            )
    return {"min": lowest if np.isfinite(lowest) else None, "events": events}


# ---------------------------------------------------------------- formation and heading


def formation_error_series(pos_m: np.ndarray, leader_index: np.ndarray, offsets_m: np.ndarray) -> np.ndarray:
    """Horizontal formation error (T, N): |x_i - (x_L(i) + F_i)|; zero for leaders."""
    pos_m = np.asarray(pos_m, dtype=float)
    slot = pos_m[:, leader_index, :2] + np.asarray(offsets_m, dtype=float)[None]
    return np.linalg.norm(pos_m[:, :, :2] - slot, axis=-1)


def formation_rms_series(
    pos_m: np.ndarray, leader_index: np.ndarray, offsets_m: np.ndarray, is_follower: np.ndarray
) -> np.ndarray:
    """RMS formation error (T,) over the followers ``is_follower`` (N,) bool; NaN without followers."""
    is_follower = np.asarray(is_follower, dtype=bool)
    if not is_follower.any():
        return np.full(np.asarray(pos_m).shape[0], np.nan)
    err = formation_error_series(pos_m, leader_index, offsets_m)[:, is_follower]
    return np.sqrt(np.mean(err**2, axis=1))


def time_to_formation(t_s: np.ndarray, rms_m: np.ndarray, threshold_m: float = FORMATION_THRESHOLD_M) -> float | None:
    """Time from t_s[0] after which ``rms_m`` stays below ``threshold_m`` to the end; None if
    it is not below at the last sample."""
    t_s = np.asarray(t_s, dtype=float)
    below = np.asarray(rms_m, dtype=float) < threshold_m  # NaN counts as not below
    if below.size == 0 or not below[-1]:
        return None
    above = np.nonzero(~below)[0]
    first = 0 if above.size == 0 else above[-1] + 1
    return round(float(t_s[first] - t_s[0]), 6)


def heading_rate_series(
    t_s: np.ndarray, cmd_vel_m_s: np.ndarray, min_speed_m_s: float = JITTER_MIN_SPEED_M_S
) -> np.ndarray:
    """|rate of change| (T-1, N) of the commanded horizontal heading, rad/s; NaN between
    samples where either commanded horizontal speed is at most ``min_speed_m_s`` or the
    time does not advance."""
    t_s = np.asarray(t_s, dtype=float)
    cmd = np.asarray(cmd_vel_m_s, dtype=float)
    heading = np.arctan2(cmd[:, :, 1], cmd[:, :, 0])
    speed = np.linalg.norm(cmd[:, :, :2], axis=-1)
    dt = np.diff(t_s)[:, None]
    change = np.abs(np.angle(np.exp(1j * np.diff(heading, axis=0))))
    ok = (speed[1:] > min_speed_m_s) & (speed[:-1] > min_speed_m_s) & (dt > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(ok, change / np.where(dt > 0, dt, 1.0), np.nan)


def heading_jitter(
    t_s: np.ndarray, cmd_vel_m_s: np.ndarray, min_speed_m_s: float = JITTER_MIN_SPEED_M_S
) -> float | None:
    """Mean absolute rate of change of the commanded heading (rad/s), see module docs;
    in time chunks (each sharing its first sample with the previous chunk's last), summed
    exactly (math.fsum), so the figure does not depend on the chunk size."""
    t_s = np.asarray(t_s, dtype=float)
    count = 0

    def rates() -> Iterator[list[float]]:
        nonlocal count
        for sl in _time_chunks(max(len(t_s) - 1, 0), 4 * np.shape(cmd_vel_m_s)[1]):
            rate = heading_rate_series(t_s[sl.start : sl.stop + 1], cmd_vel_m_s[sl.start : sl.stop + 1], min_speed_m_s)
            rate = rate[np.isfinite(rate)]
            count += rate.size
            yield rate.tolist()

    total = math.fsum(itertools.chain.from_iterable(rates()))
    return total / count if count else None


def _formation_rms(
    pos_m: np.ndarray, leader_index: np.ndarray, offsets_m: np.ndarray, is_follower: np.ndarray
) -> np.ndarray:
    """formation_rms_series in time chunks: (T,), never a (T, N) array of the whole run."""
    out = np.empty(pos_m.shape[0])
    for sl in _time_chunks(pos_m.shape[0], 4 * pos_m.shape[1]):
        out[sl] = formation_rms_series(pos_m[sl], leader_index, offsets_m, is_follower)
    return out


# ---------------------------------------------------------------- the summary

SUMMARY_KEYS = (
    "scene",
    "uavs",
    "collisions",
    "min_separation_m",
    "min_separation_same_group_m",
    "min_separation_other_group_m",
    "min_obstacle_clearance_m",
    "leader_goal_error_m",
    "final_speed_max_mps",
    "formation_error_final_rms_m",
    "time_to_formation_s",
    "formation_threshold_m",
    "heading_jitter_rad_s",
    "sim_duration_s",
    "wall_s",
    "collision_events",
    "released",
)


def summarise(
    plan: FormationPlan,
    t_s: np.ndarray,
    pos_m: np.ndarray,
    vel_m_s: np.ndarray,
    cmd_vel_m_s: np.ndarray,
    *,
    scene: str,
    wall_s: float | None = None,
    formation_threshold_m: float = FORMATION_THRESHOLD_M,
    jitter_min_speed_m_s: float = JITTER_MIN_SPEED_M_S,
    released: Sequence[str] = (),
) -> dict[str, Any]:
    """Every summary key of a run (SUMMARY_KEYS, offline and live alike), JSON-ready (floats,
    ints, None, lists, dicts).

    The plan supplies names, groups, leaders, offsets, goals, obstacles and the UAV
    radius; wall_s is the wall-clock time of the run, passed through; released: names of
    the vehicles no longer flown (see the module docstring)."""
    t_s, pos_m, vel_m_s, cmd_vel_m_s = _check_series(t_s, pos_m, vel_m_s, cmd_vel_m_s)
    if pos_m.shape[1] != plan.n:
        raise ValueError(f"expected {plan.n} vehicles, got {pos_m.shape[1]}")
    names = list(plan.names)
    unknown = sorted(set(released) - set(names))
    if unknown:
        raise ValueError(f"released: unknown vehicle(s) {', '.join(unknown)}")
    flown = np.array([name not in released for name in names], dtype=bool)
    sep = _separation_summary(t_s, pos_m, names, plan.group_index, 2.0 * plan.uav_radius_m)
    obs = _obstacle_summary(t_s, pos_m, names, plan.obstacle_center_m, plan.obstacle_radius_m, plan.uav_radius_m)
    events = sorted(sep["events"] + obs["events"], key=lambda e: e["time_s"])

    steered = plan.is_leader & plan.steer_leader & flown
    goal_err = np.linalg.norm(pos_m[-1, steered, :2] - plan.goals_m[steered], axis=1)
    rms = _formation_rms(pos_m, plan.leader_index, plan.offsets_m, ~plan.is_leader & flown)
    final_rms = float(rms[-1]) if np.isfinite(rms[-1]) else None
    final_err = formation_error_series(pos_m[-1:], plan.leader_index, plan.offsets_m)[0]
    final_speed = np.linalg.norm(vel_m_s[-1], axis=1)
    return {
        "scene": scene,
        "uavs": int(plan.n),
        "collisions": len(events),
        "min_separation_m": sep["all"],
        "min_separation_same_group_m": sep["same"],
        "min_separation_other_group_m": sep["other"],
        "min_obstacle_clearance_m": obs["min"],
        "leader_goal_error_m": _max_or_none(goal_err),
        "final_speed_max_mps": _max_or_none(final_speed[flown]),
        "formation_error_final_rms_m": final_rms,
        "time_to_formation_s": time_to_formation(t_s, rms, formation_threshold_m),
        "formation_threshold_m": float(formation_threshold_m),
        "heading_jitter_rad_s": heading_jitter(t_s, cmd_vel_m_s, jitter_min_speed_m_s),
        "sim_duration_s": round(float(t_s[-1] - t_s[0]), 6),
        "wall_s": None if wall_s is None else float(wall_s),
        "collision_events": events,
        "released": {
            name: {
                "formation_error_final_m": None if plan.is_leader[i] else _float_or_none(final_err[i]),
                "final_speed_mps": _float_or_none(final_speed[i]),
            }
            for i, name in enumerate(names)
            if not flown[i]
        },
    }


def _float_or_none(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def _max_or_none(values: np.ndarray) -> float | None:
    finite = values[np.isfinite(values)]
    return float(finite.max()) if finite.size else None


# ---------------------------------------------------------------- safety distance and arrival (the sweep)


BREACH_TOLERANCE_M = 0.01


def safety_breaches(
    plan: FormationPlan, pos_m: np.ndarray, tolerance_m: float = BREACH_TOLERANCE_M
) -> tuple[int, float | None]:
    """Breaches of the safety distance and the deepest approach. pos_m (T, N, 3).

    Counted as collisions are (an entry counts once until it is left): a UAV pair whose 3-D
    centre distance falls below ``plan.safety_distance_m - tolerance_m``, or a UAV whose
    clearance to an obstacle surface does. The default tolerance of 1 cm is the resolution
    of GLOBAL_POSITION_INT (1e-7 degree), through which live runs are measured; it keeps a
    pair that holds exactly at the safety distance from counting float rounding as entries.
    The second value is the safety distance minus the smallest such distance, whatever its
    depth (None if nothing came closer than the safety distance)."""
    pos_m = np.asarray(pos_m, dtype=float)
    n_t, n = pos_m.shape[:2]
    s = plan.safety_distance_m
    inside = s - tolerance_m
    pi, pj = pair_indices(n)
    count, closest = 0, np.inf
    prev = np.zeros(len(pi), dtype=bool)
    for sl in _time_chunks(n_t, len(pi)):
        d = np.sqrt(_pair_sq_distances(pos_m[sl], pi, pj))
        entered, prev = count_events(d < inside, prev)
        count += int(entered.sum())
        closest = min(closest, float(np.nanmin(d, initial=np.inf)))
    m = len(plan.obstacle_radius_m)
    prev = np.zeros(n * m, dtype=bool)
    for sl in _time_chunks(n_t, 3 * n * m) if m else ():
        c = obstacle_clearance_series(pos_m[sl], plan.obstacle_center_m, plan.obstacle_radius_m).reshape(-1, n * m)
        entered, prev = count_events(c < inside, prev)
        count += int(entered.sum())
        closest = min(closest, float(np.nanmin(c, initial=np.inf)))
    return count, (s - closest if closest < s else None)


def time_to_goal(plan: FormationPlan, t_s: np.ndarray, pos_m: np.ndarray) -> float | None:
    """Time from t_s[0] at which the last companion-steered leader first came within its goal
    tolerance (horizontally); None if one never did, or no leader is steered."""
    t_s, pos_m = np.asarray(t_s, dtype=float), np.asarray(pos_m, dtype=float)
    steered = np.flatnonzero(plan.is_leader & plan.steer_leader)
    if steered.size == 0:
        return None
    err = np.linalg.norm(pos_m[:, steered, :2] - plan.goals_m[steered][None], axis=-1)
    arrived = err <= plan.leader.goal_tolerance_m
    if not arrived.any(axis=0).all():
        return None
    first = arrived.argmax(axis=0)
    return round(float(t_s[first.max()] - t_s[0]), 6)


def ground_truth(plan: FormationPlan, t_s: np.ndarray, true_pos_m: np.ndarray) -> dict[str, Any]:
    """The safety figures of the true positions (T, N, 3) where they differ from the reported
    ones (a vehicle model with estimator errors): collisions (events), the smallest
    separation and obstacle clearance, breaches of the safety distance and the deepest one."""
    t_s, pos_m = _check_series(t_s, true_pos_m)
    names = list(plan.names)
    sep = _separation_summary(t_s, pos_m, names, plan.group_index, 2.0 * plan.uav_radius_m)
    obs = _obstacle_summary(t_s, pos_m, names, plan.obstacle_center_m, plan.obstacle_radius_m, plan.uav_radius_m)
    breaches, worst = safety_breaches(plan, pos_m)
    return {
        "collisions": len(sep["events"]) + len(obs["events"]),
        "min_separation_m": sep["all"],
        "min_obstacle_clearance_m": obs["min"],
        "safety_breaches": breaches,
        "worst_breach_m": worst,
    }


# ---------------------------------------------------------------- the run's safety verdict

# (label, collisions key, separation key, clearance key) of each set of safety figures a summary may hold:
# the reported positions, a live run's vehicles as heard (its "heard" block: the samples of vehicles
# whose telemetry was fresh), the bundled simulator's ground truth, an offline vehicle model's truth
SAFETY_FIGURES = (
    ("reported", "collisions", "min_separation_m", "min_obstacle_clearance_m"),
    ("heard", None, "heard.min_separation_m", "heard.min_obstacle_clearance_m"),
    ("simulator truth", "sim_collisions", "sim_min_separation_m", "sim_min_obstacle_clearance_m"),
    ("truth", "truth.collisions", "truth.min_separation_m", "truth.min_obstacle_clearance_m"),
)


def _figure(summary: dict[str, Any], key: str) -> Any:
    head, _, tail = key.partition(".")
    value = summary.get(head)
    return value.get(tail) if tail and isinstance(value, dict) else (None if tail else value)


def safety_verdict(
    summary: dict[str, Any], safety_distance_m: float, tolerance_m: float = BREACH_TOLERANCE_M
) -> str | None:
    """One line naming every way the run was unsafe, or None: a collision, or a pair or an obstacle
    closer than the safety distance (less ``tolerance_m``, see :func:`safety_breaches`), in any set of
    safety figures the summary holds (SAFETY_FIGURES). A live run's "heard" figures stand in for its
    reported ones: those hold a vehicle's last heard position while it is not heard, which it has
    left while the others may fly there (its collisions are within its separation: 2 r < s)."""
    found = []
    inside = safety_distance_m - tolerance_m
    judged = SAFETY_FIGURES[1:] if isinstance(summary.get("heard"), dict) else SAFETY_FIGURES
    for label, collisions, separation, clearance in judged:
        parts = []
        count = _figure(summary, collisions) if collisions else None
        if count:
            parts.append(f"{count} collision{'s' if count != 1 else ''}")
        for key, what in ((separation, "closest pair"), (clearance, "closest obstacle")):
            value = _figure(summary, key)
            if value is not None and value < inside:
                parts.append(f"{what} {value:.2f} m")
        if parts:
            found.append(f"{label}: {', '.join(parts)}")
    if not found:
        return None
    return f"unsafe (safety distance {safety_distance_m:g} m): " + "; ".join(found)

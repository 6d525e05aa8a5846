"""The hold at the goal, written once (docs/method.md, interpretation 14): the low-pass
filter of the reported positions and velocities, the test of the filtered ones, and how
long they must pass it. formation.kernels.step's offline flight calls it compiled, with
every vehicle flown; formation.hold, its numpy face, calls it for the live run (which
releases vehicles) and for the offline runs of the other vehicle models; with
NUMBA_DISABLE_JIT=1 it runs as plain Python.
"""

from __future__ import annotations

import math

import numpy as np

from formation.kernels.base import jit

SLACK_S = 1e-9  # held once settled for hold_s less this, so that ticks of k dt rounded to the ns count


@jit
def filter_gain(dt: float, filter_s: float) -> float:
    """The first-order filter's gain 1 - e^(-dt / filter_s) for a sample ``dt`` after the
    last (sample-time exact, so irregular ticks filter like regular ones); 1 (the raw
    samples) for ``filter_s`` 0."""
    return 1.0 - math.exp(-dt / filter_s) if filter_s > 0.0 else 1.0


@jit
def filter_gains(t: np.ndarray, filter_s: float) -> np.ndarray:
    """:func:`filter_gain` of each sample of times ``t`` (T,) after the one before (the
    first's: of none)."""
    out = np.empty(t.shape[0])
    for k in range(t.shape[0]):
        out[k] = filter_gain(max(t[k] - t[k - 1], 0.0) if k > 0 else 0.0, filter_s)
    return out


@jit
def _filter(old: np.ndarray, new: np.ndarray, alpha: float, first: bool) -> None:
    """old += alpha (new - old), in place on (N, 3). The first sample (``first``) sets the
    filter; afterwards a vehicle's first finite value starts its own, and an unknown
    (non-finite) value leaves it where it was."""
    for i in range(old.shape[0]):
        for c in range(old.shape[1]):
            x, o = new[i, c], old[i, c]
            if first or (not math.isfinite(o) and math.isfinite(x)):
                old[i, c] = x
            elif math.isfinite(x):
                old[i, c] = o + alpha * (x - o)


@jit
def settled(
    is_leader: np.ndarray,
    steer_leader: np.ndarray,
    leader_index: np.ndarray,
    goals: np.ndarray,
    offsets: np.ndarray,
    pos: np.ndarray,
    vel: np.ndarray,
    flown: np.ndarray,
    tolerances: tuple[float, float, float],
) -> bool:
    """The hold condition on (N, 3) positions and velocities: every steered leader flown
    within the goal tolerance of its goal (horizontal), every follower flown within the
    formation tolerance of its slot (its leader's position plus its offset, horizontal),
    every vehicle flown slower than the speed (3-D); ``tolerances``: (goal m, formation m,
    speed m/s). NaN compares False: an unknown state is not settled."""
    goal_tol, formation_tol, speed = tolerances
    for i in range(pos.shape[0]):
        if not flown[i]:
            continue
        if is_leader[i]:
            if steer_leader[i]:
                dx, dy = pos[i, 0] - goals[i, 0], pos[i, 1] - goals[i, 1]
                if not math.sqrt(dx * dx + dy * dy) <= goal_tol:
                    return False
        else:
            lead = leader_index[i]
            dx = pos[i, 0] - (pos[lead, 0] + offsets[i, 0])
            dy = pos[i, 1] - (pos[lead, 1] + offsets[i, 1])
            if not math.sqrt(dx * dx + dy * dy) <= formation_tol:
                return False
        if not math.sqrt(vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1] + vel[i, 2] * vel[i, 2]) < speed:
            return False
    return True


@jit
def settled_since(
    is_leader: np.ndarray,
    steer_leader: np.ndarray,
    leader_index: np.ndarray,
    goals: np.ndarray,
    offsets: np.ndarray,
    hold_pos: np.ndarray,
    hold_vel: np.ndarray,
    pos: np.ndarray,
    vel: np.ndarray,
    flown: np.ndarray,
    tolerances: tuple[float, float, float],
    alpha: float,
    first: bool,
    since: float,
    t: float,
) -> float:
    """Take the sample (positions, velocities (N, 3)) of time ``t`` with the filter's gain
    ``alpha`` (:func:`filter_gain`; ``first``: the first sample): the filtered state
    ``hold_pos``, ``hold_vel`` is advanced in place and :func:`settled` tested on it.
    Returns since when settled without a break (``since``: until now; NaN: not settled)."""
    _filter(hold_pos, pos, alpha, first)
    _filter(hold_vel, vel, alpha, first)
    if not settled(is_leader, steer_leader, leader_index, goals, offsets, hold_pos, hold_vel, flown, tolerances):
        return np.nan
    return t if math.isnan(since) else since


@jit
def held(since: float, t: float, hold_s: float) -> bool:
    """Whether, settled since ``since`` (NaN: not settled), the flight has held at ``t``:
    for ``hold_s`` without a break."""
    return not math.isnan(since) and t - since >= hold_s - SLACK_S

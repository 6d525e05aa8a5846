"""The live flight's separation watch: every tick's pairs and obstacles closer than the safety distance.

The summary judges the whole flight at its end (formation.metrics.safety_verdict); this watch
says it while flying. Each tick it finds the UAV pairs (3-D centre distance, as
formation.metrics.safety_breaches counts them) and the UAV-obstacle clearances below the
safety distance, and returns one event line for each that has just come inside (a pair or
obstacle already inside is not repeated until it has left). It also keeps the smallest
separation and clearance since the status line last asked (:meth:`SeparationWatch.take`), so
the 5 s status line reports the minimum over its interval, not one sample, and the whole
flight's (:meth:`SeparationWatch.flight`: the summary's ``heard`` block, which the verdict
judges in place of the reported figures, whose vehicles not heard sit at their last heard
position). The pairs come from a k-d tree: O(N log N) a tick, not all pairs; at most
MAX_LINES lines a tick (a jammed swarm's first tick would flood the log).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from formation.metrics import BREACH_TOLERANCE_M
from formation.plan import FormationPlan

MAX_LINES = 10


class SeparationWatch:
    """Breaches of ``plan.safety_distance_m`` (less ``tolerance_m``) as they happen."""

    def __init__(self, plan: FormationPlan, tolerance_m: float = BREACH_TOLERANCE_M) -> None:
        self.names = list(plan.names)
        self.safety_distance_m = plan.safety_distance_m
        self.inside_m = plan.safety_distance_m - tolerance_m
        self.obstacle_center_m = np.asarray(plan.obstacle_center_m, dtype=float).reshape(-1, 2)
        self.obstacle_radius_m = np.asarray(plan.obstacle_radius_m, dtype=float)
        self._pairs_inside: set[tuple[int, int]] = set()
        self._obstacles_inside: set[tuple[int, int]] = set()
        self._min_separation_m = math.inf
        self._min_clearance_m = math.inf
        self._flight_separation_m = math.inf
        self._flight_clearance_m = math.inf
        self.breaches = 0  # entries inside the safety distance, pairs and obstacles

    def observe(self, t_s: float, pos_m: np.ndarray) -> list[str]:
        """Event lines of the pairs and obstacles that came inside the safety distance at ``t_s``
        (formation time, s), from the (N, 3) positions (rows with NaN: vehicles not heard, skipped)."""
        pos = np.asarray(pos_m, dtype=float)
        known = np.flatnonzero(np.isfinite(pos).all(axis=1))
        lines = self._pair_events(t_s, pos[known], known) if len(known) > 1 else []
        if len(self.obstacle_radius_m) and len(known):
            lines += self._obstacle_events(t_s, pos[known], known)
        self.breaches += len(lines)
        if len(lines) > MAX_LINES:
            lines = lines[: MAX_LINES - 1] + [f"... and {len(lines) - MAX_LINES + 1} more breaches at t={t_s:.2f} s"]
        return lines

    def _pair_events(self, t_s: float, pos: np.ndarray, index: np.ndarray) -> list[str]:
        tree = cKDTree(pos)
        nearest = float(tree.query(pos, k=2)[0][:, 1].min())
        self._min_separation_m = min(self._min_separation_m, nearest)
        self._flight_separation_m = min(self._flight_separation_m, nearest)
        if nearest >= self.inside_m:
            self._pairs_inside.clear()
            return []
        close = tree.query_pairs(self.inside_m, output_type="ndarray")
        dist = np.linalg.norm(pos[close[:, 0]] - pos[close[:, 1]], axis=1)
        now = dict(zip(zip(index[close[:, 0]].tolist(), index[close[:, 1]].tolist()), dist.tolist()))
        entered = _entered(now, self._pairs_inside)
        self._pairs_inside = set(now)
        return [
            f"separation breach at t={t_s:.2f} s: {self.names[i]} and {self.names[j]} {d:.2f} m apart "
            f"(safety distance {self.safety_distance_m:g} m)"
            for (i, j), d in entered
        ]

    def _obstacle_events(self, t_s: float, pos: np.ndarray, index: np.ndarray) -> list[str]:
        gap = np.linalg.norm(pos[:, None, :2] - self.obstacle_center_m[None], axis=2) - self.obstacle_radius_m[None]
        self._min_clearance_m = min(self._min_clearance_m, float(gap.min()))
        self._flight_clearance_m = min(self._flight_clearance_m, float(gap.min()))
        rows, cols = np.nonzero(gap < self.inside_m)
        now = {(int(index[r]), int(c)): float(gap[r, c]) for r, c in zip(rows, cols)}
        entered = _entered(now, self._obstacles_inside)
        self._obstacles_inside = set(now)
        return [
            f"obstacle breach at t={t_s:.2f} s: {self.names[i]} {d:.2f} m from obstacle{k}'s surface "
            f"(safety distance {self.safety_distance_m:g} m)"
            for (i, k), d in entered
        ]

    def flight(self) -> dict[str, float | int | None]:
        """The whole flight's smallest separation and obstacle clearance (m; None: none seen) and breaches."""
        return {
            "min_separation_m": _finite(self._flight_separation_m),
            "min_obstacle_clearance_m": _finite(self._flight_clearance_m),
            "breaches": self.breaches,
        }

    def take(self) -> tuple[float | None, float | None]:
        """The smallest separation and obstacle clearance (m) since the last call (None: none seen), then reset."""
        sep, clear = self._min_separation_m, self._min_clearance_m
        self._min_separation_m = self._min_clearance_m = math.inf
        return _finite(sep), _finite(clear)


def _entered(now: dict[tuple[int, int], float], before: set[tuple[int, int]]) -> list[tuple[tuple[int, int], float]]:
    """The (key, distance) of ``now`` not in ``before`` (just come inside), closest first."""
    return sorted(((key, d) for key, d in now.items() if key not in before), key=lambda item: item[1])


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None

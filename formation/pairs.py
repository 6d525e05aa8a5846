"""Which bodies are near each UAV: the (UAV, body) pairs that the potential field, the blend
and the safety filter act on, and the kinds of body.

A body is a static obstacle (a vertical cylinder), a UAV of another group or a group
mate. The control tick finds the pairs (formation.kernels.step._pairs) within each kind's
reach (formation.control.reach), so the cost grows with the number of close pairs,
not with N^2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

OBSTACLE, OTHER_UAV, MATE = 0, 1, 2
PARKED_SPEED_M_S = (0.5, 1.5)  # parked at its slot: fully at or below the first, not from the second


@dataclass(frozen=True)
class Pairs:
    """(UAV, body) pairs within reach, one entry each: ``uav`` index, ``kind`` (OBSTACLE,
    OTHER_UAV of another group, MATE of the same group), ``other`` index into the
    obstacles or the UAVs, ``centre_m`` (P, 2), ``radius_m`` (P,), ``sigma_m`` (P,) of eq 18,
    ``short`` (P,): how far the range of a UAV of another group is cut to the mates' one
    (formation.kernels.step._pairs; 0 for the other kinds)."""

    uav: np.ndarray
    kind: np.ndarray
    other: np.ndarray
    centre_m: np.ndarray
    radius_m: np.ndarray
    sigma_m: np.ndarray
    short: np.ndarray

    @property
    def is_uav(self) -> np.ndarray:
        return self.kind != OBSTACLE

"""Each vehicle's own geodetic origin and local frame, via formation.frames (pymap3d).

An ENU frame is a rigid transform of ECEF, so the vehicle's local ENU frame (about
its own EKF origin) is an exact rotation and shift of the mission's ENU frame:
``local = R (p - o)``. R and o are found once per origin by pymap3d; the per-message
work is then a matrix product (for one setpoint's vector: nine float products, no numpy).
"""

from __future__ import annotations

import numpy as np

from formation.frames import enu_to_geodetic, geodetic_to_enu
from formation.mission import Origin

Vec3 = tuple[float, float, float]


class LocalFrame:
    """The local ENU frame about one vehicle's origin, given in mission-ENU metres."""

    def __init__(self, origin_enu_m: np.ndarray, mission_origin: Origin) -> None:
        self.offset_m = np.asarray(origin_enu_m, dtype=float).copy()
        lla = enu_to_geodetic(self.offset_m[None], mission_origin)[0]
        self.origin = Origin(float(lla[0]), float(lla[1]), float(lla[2]))
        probe = self.offset_m + np.vstack([np.zeros(3), 100.0 * np.eye(3)])
        local = geodetic_to_enu(enu_to_geodetic(probe, mission_origin), self.origin)
        self.rot = ((local[1:] - local[0]) / 100.0).T  # columns: images of the mission axes
        self._rows = tuple(tuple(row) for row in self.rot.tolist())
        self._off = tuple(self.offset_m.tolist())

    def to_local_enu(self, pos_enu_m: np.ndarray) -> np.ndarray:
        """(N, 3) mission-ENU positions to this frame's ENU metres."""
        return (np.asarray(pos_enu_m) - self.offset_m) @ self.rot.T

    def to_mission_enu(self, local_enu_m: Vec3) -> Vec3:
        """One point of this frame's ENU metres in mission ENU."""
        x, y, z = self.vec_to_mission(local_enu_m)
        ox, oy, oz = self._off
        return (x + ox, y + oy, z + oz)

    def vec_to_mission(self, vec_local: Vec3) -> Vec3:
        """One vector of this frame in mission axes (``vec @ rot``)."""
        x, y, z = vec_local
        (a, b, c), (d, e, f), (g, h, i) = self._rows
        return (x * a + y * d + z * g, x * b + y * e + z * h, x * c + y * f + z * i)

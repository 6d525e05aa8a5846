"""Conversions between the mission frame (east-north-up metres about the mission
origin) and WGS-84 geodetic coordinates, done by pymap3d (no hand-written earth maths).

ENU is the mission's frame; MAVLink's local frames are NED: ``ned = (n, e, -u)``.
"""

from __future__ import annotations

import numpy as np
import pymap3d

from formation.mission import Origin


def enu_to_geodetic(enu_m: np.ndarray, origin: Origin) -> np.ndarray:
    """(N, 3) east-north-up metres about ``origin`` to (N, 3) lat_deg, lon_deg, alt_m (ellipsoid = AMSL here)."""
    enu = np.atleast_2d(np.asarray(enu_m, dtype=float))
    lat, lon, alt = pymap3d.enu2geodetic(enu[:, 0], enu[:, 1], enu[:, 2], origin.lat_deg, origin.lon_deg, origin.alt_m)
    return np.column_stack([lat, lon, alt])


def geodetic_to_enu(lla: np.ndarray, origin: Origin) -> np.ndarray:
    """(N, 3) lat_deg, lon_deg, alt_m to (N, 3) east-north-up metres about ``origin``."""
    lla = np.atleast_2d(np.asarray(lla, dtype=float))
    e, n, u = pymap3d.geodetic2enu(lla[:, 0], lla[:, 1], lla[:, 2], origin.lat_deg, origin.lon_deg, origin.alt_m)
    return np.column_stack([e, n, u])


def displacement_enu_m(
    lla_from: tuple[float, float, float], lla_to: tuple[float, float, float]
) -> tuple[float, float, float]:
    """East, north, up metres from one (lat_deg, lon_deg, alt_m) point to another (scalars: one sample's check)."""
    e, n, u = pymap3d.geodetic2enu(lla_to[0], lla_to[1], lla_to[2], lla_from[0], lla_from[1], lla_from[2])
    return float(e), float(n), float(u)


_SWAP_AXES = np.array([1, 0, 2])
_SWAP_SIGN = np.array([1.0, 1.0, -1.0])


def enu_to_ned(vec_enu: np.ndarray) -> np.ndarray:
    """Swap an (..., 3) ENU vector to NED (north, east, down)."""
    return np.asarray(vec_enu, dtype=float)[..., _SWAP_AXES] * _SWAP_SIGN


# the swap of the first two axes and the sign of the third is its own inverse
ned_to_enu = enu_to_ned

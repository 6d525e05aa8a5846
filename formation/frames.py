"""Conversions between the mission frame (east-north-up metres about the mission
origin) and WGS-84 geodetic coordinates, done by pymap3d; only the short displacement
between two samples of one vehicle (every sample's plausibility check) is the local
tangent plane's, about 15 times cheaper.

ENU is the mission's frame; MAVLink's local frames are NED: ``ned = (n, e, -u)``.
"""

from __future__ import annotations

import math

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


WGS84_A_M = 6378137.0
WGS84_E2 = 6.69437999014e-3


def displacement_enu_m(
    lla_from: tuple[float, float, float], lla_to: tuple[float, float, float]
) -> tuple[float, float, float]:
    """East, north, up metres from one (lat_deg, lon_deg, alt_m) point to another (scalars: one
    sample's check), on the tangent plane at their mid-point: the WGS-84 radii of curvature
    there (meridian M, prime vertical N) times the angle differences. What it leaves out (the
    curvature across the move, the meridians' convergence) grows as d^2 / R: within 1 cm of
    pymap3d for the 100 m a vehicle may cover between two samples, up to 85 deg of latitude
    (0.75 m at 1 km there; tests compare the two)."""
    lat = math.radians(0.5 * (lla_from[0] + lla_to[0]))
    s = math.sin(lat)
    w = 1.0 - WGS84_E2 * s * s
    n_m = WGS84_A_M / math.sqrt(w)
    m_m = n_m * (1.0 - WGS84_E2) / w
    h = 0.5 * (lla_from[2] + lla_to[2])
    east = math.radians(lla_to[1] - lla_from[1]) * (n_m + h) * math.cos(lat)
    return east, math.radians(lla_to[0] - lla_from[0]) * (m_m + h), float(lla_to[2] - lla_from[2])


_SWAP_AXES = np.array([1, 0, 2])
_SWAP_SIGN = np.array([1.0, 1.0, -1.0])


def enu_to_ned(vec_enu: np.ndarray) -> np.ndarray:
    """Swap an (..., 3) ENU vector to NED (north, east, down)."""
    return np.asarray(vec_enu, dtype=float)[..., _SWAP_AXES] * _SWAP_SIGN


# the swap of the first two axes and the sign of the third is its own inverse
ned_to_enu = enu_to_ned

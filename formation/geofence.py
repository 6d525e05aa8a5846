"""The geofence: where the vehicles may fly, and the setpoint limit that keeps them there.

A fence is inclusion areas (polygons and circles: a vehicle must be inside every one, as
ArduPilot and the MAVLink fence items mean it), exclusion areas (polygons and circles: never
inside any), and an altitude band, all in the mission frame (east-north-up metres about the
origin; the mission file may give lat/lon, converted when it is read). Each area is a
constraint with a signed clearance c(p): the distance to its edge, positive on the allowed
side. ``margin_m`` is kept from every edge.

The setpoint limit (``limit_to_fence``): from every setpoint it lets through, the vehicle
still stops ``margin_m`` short of every edge when it is told to stop. Told to stop, the law's
vehicle model (a first-order lag tau, the acceleration vector capped at a) brakes straight
back along its velocity of speed s, within s tau + s^2 / (2 a) (at most s^2 / (2 a) + a tau^2 / 2
once the cap binds); towards an edge, whose normal takes u of the s, that is u (tau + s / (2 a)).
So a setpoint at clearance c may approach an edge at most at u = (c - margin) / (tau + s / (2 a))
(0 within the margin), s its 3-D speed. Beside one edge a vehicle could brake along the normal
alone, with all of a, but a stop command after a slide does not (a slide at 45 degrees then a
stop ran 0.17 m outside under that bound), and at a corner the braking is shared between the
two normals. Each polygon edge and each circle is a constraint; the excess is removed along
each one's normal (a corner's two cuts summed, twice over), so the setpoint slides along the
fence instead of through it; what the passes leave (each cut re-adds half of the other's at a
60 degree corner) is removed by scaling the setpoint down; the altitude band is a constraint
along the vertical. A cut vehicle's acceleration feed-forward is dropped (it would carry it
past the cut). A vehicle found outside the fence (c < 0) is the shell's to handle (the
mission's ``geofence.action``).

Pure functions of arrays: no I/O, no clock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation.vehicle_model import VehicleLimits

ACTIONS = ("brake", "rtl", "land")  # what a vehicle found outside is sent to


@dataclass(frozen=True)
class Geofence:
    """The mission's ``geofence`` section, in the mission frame (metres; altitudes above the
    origin). Polygons are tuples of (east, north) vertices; circles (east, north, radius)."""

    inclusion: tuple[tuple[tuple[float, float], ...], ...] = ()
    inclusion_circles: tuple[tuple[float, float, float], ...] = ()
    exclusion: tuple[tuple[tuple[float, float], ...], ...] = ()
    exclusion_circles: tuple[tuple[float, float, float], ...] = ()
    min_alt_m: float | None = None
    max_alt_m: float | None = None
    margin_m: float = 2.0
    action: str = "brake"
    first_fix_margin_m: float = 50.0


def _polygon_clearance(poly: np.ndarray, xy: np.ndarray, inside_is_allowed: bool) -> tuple[np.ndarray, np.ndarray]:
    """Signed clearance (N, K) of points ``xy`` (N, 2) to each edge of polygon ``poly`` (K, 2),
    the sign the polygon's (positive on its allowed side), and its gradient (N, K, 2). Each edge
    is its own constraint, so a corner limits both ways; the polygon's clearance is their least."""
    a, b = poly, np.roll(poly, -1, axis=0)
    ab = b - a  # (K, 2)
    ap = xy[:, None, :] - a[None]  # (N, K, 2)
    t = np.clip(np.einsum("nkj,kj->nk", ap, ab) / np.maximum(np.einsum("kj,kj->k", ab, ab), 1e-12), 0.0, 1.0)
    away = ap - t[..., None] * ab[None]  # from each edge's nearest point to the point
    dist = np.sqrt(np.einsum("nkj,nkj->nk", away, away))
    # even-odd rule: the edges that a ray to the east of each point crosses
    ay, by = a[None, :, 1], b[None, :, 1]
    py = xy[:, None, 1]
    straddles = (ay > py) != (by > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = a[None, :, 0] + (py - ay) * ab[None, :, 0] / (by - ay)
    inside = np.count_nonzero(straddles & (xy[:, None, 0] < x_cross), axis=1) % 2 == 1
    sign = np.where(inside == inside_is_allowed, 1.0, -1.0)[:, None]
    return sign * dist, sign[..., None] * away / np.maximum(dist, 1e-9)[..., None]


def _circle_clearance(circle: np.ndarray, xy: np.ndarray, inside_is_allowed: bool) -> tuple[np.ndarray, np.ndarray]:
    """Signed clearance (N, 1) of points ``xy`` to a circle (east, north, radius), and its gradient (N, 1, 2)."""
    rel = xy - circle[None, :2]
    r = np.sqrt(np.einsum("nj,nj->n", rel, rel))
    out = rel / np.maximum(r, 1e-9)[:, None]
    if inside_is_allowed:
        return (circle[2] - r)[:, None], -out[:, None]
    return (r - circle[2])[:, None], out[:, None]


def clearances(fence: Geofence, xy: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each area's signed clearance (N, K) of ``xy`` (N, 2) (K: a polygon's edges, 1 for a circle)
    and its gradient (N, K, 2)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    out = [_polygon_clearance(np.asarray(p, dtype=float), xy, True) for p in fence.inclusion]
    out += [_circle_clearance(np.asarray(c, dtype=float), xy, True) for c in fence.inclusion_circles]
    out += [_polygon_clearance(np.asarray(p, dtype=float), xy, False) for p in fence.exclusion]
    out += [_circle_clearance(np.asarray(c, dtype=float), xy, False) for c in fence.exclusion_circles]
    return out


def clearance_m(fence: Geofence, pos_m: np.ndarray) -> np.ndarray:
    """The clearance (N,) of positions (N, 2 or 3) to the fence: the least over its areas and
    (with a third column) its altitude band; inf with no constraint; negative outside."""
    pos = np.asarray(pos_m, dtype=float)
    pos = pos.reshape(-1, pos.shape[-1])
    c = np.full(len(pos), np.inf)
    for ck, _ in clearances(fence, pos[:, :2]):  # an area's: its nearest edge's, signed
        c = np.minimum(c, np.sign(ck[:, 0]) * np.abs(ck).min(axis=1))
    if pos.shape[1] > 2:
        if fence.max_alt_m is not None:
            c = np.minimum(c, fence.max_alt_m - pos[:, 2])
        if fence.min_alt_m is not None:
            c = np.minimum(c, pos[:, 2] - fence.min_alt_m)
    return c


def approach_limit_m_s(room_m: np.ndarray, speed_m_s: np.ndarray, accel_m_s2: float, lag_s: float) -> np.ndarray:
    """The most a setpoint of speed ``speed_m_s`` may approach an edge ``room_m`` beyond the
    margin: braking straight after ``lag_s`` at ``accel_m_s2``, it stops within the room (0
    where there is none; module docstring)."""
    return np.maximum(room_m, 0.0) / (lag_s + speed_m_s / (2.0 * accel_m_s2))


def _speed(v: np.ndarray, vz: np.ndarray) -> np.ndarray:
    """The 3-D speed (N,) of horizontal (N, 2) and vertical (N,) setpoints."""
    return np.sqrt(np.einsum("nj,nj->n", v, v) + vz * vz)


def limit_to_fence(
    fence: Geofence,
    pos_m: np.ndarray,
    vel_m_s: np.ndarray,
    acc_m_s2: np.ndarray,
    limits: VehicleLimits,
    active: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and acceleration setpoints (N, 3) with the approach to every fence edge (and to
    the altitude band) cut so that braking straight stops short of ``margin_m``, and the
    acceleration of a cut vehicle dropped (module docstring); rows not ``active`` and positions
    that are not finite are left as they are."""
    pos = np.asarray(pos_m, dtype=float)
    vel, acc = np.array(vel_m_s, dtype=float), np.array(acc_m_s2, dtype=float)
    ok = np.isfinite(pos).all(axis=1) & (np.ones(len(pos), dtype=bool) if active is None else active)
    if not ok.any():
        return vel, acc
    a, lag, m = limits.max_accel_m_s2, limits.vel_time_constant_s, fence.margin_m
    idx = np.flatnonzero(ok)
    xy, v, z, vz = pos[idx, :2], vel[idx, :2], pos[idx, 2], vel[idx, 2]
    cut = np.zeros(len(idx), dtype=bool)
    constraints = clearances(fence, xy)
    for _ in range(2):  # at a corner each edge's cut is summed; the second pass takes most of what the first re-added
        for c, grad in constraints:
            approach = -np.einsum("nj,nkj->nk", v, grad)  # speed towards each edge
            excess = np.maximum(approach - approach_limit_m_s(c - m, _speed(v, vz)[:, None], a, lag), 0.0)
            v = v + np.einsum("nk,nkj->nj", excess, grad)
            cut |= (excess > 0.0).any(axis=1)
    scale = np.ones(len(idx))  # what the passes left: slower is within every bound (it loosens each)
    for c, grad in constraints:
        approach, allowed = -np.einsum("nj,nkj->nk", v, grad), approach_limit_m_s(c - m, _speed(v, vz)[:, None], a, lag)
        over = approach > allowed  # allowed >= 0, so approach > 0 here
        scale = np.minimum(scale, np.where(over, allowed / np.where(over, approach, 1.0), 1.0).min(axis=1))
    cut |= scale < 1.0
    v = v * scale[:, None]
    if fence.max_alt_m is not None:
        top = approach_limit_m_s(fence.max_alt_m - m - z, _speed(v, vz), a, lag)
        cut |= vz > top
        vz = np.minimum(vz, top)
    if fence.min_alt_m is not None:
        bottom = -approach_limit_m_s(z - fence.min_alt_m - m, _speed(v, vz), a, lag)
        cut |= vz < bottom
        vz = np.maximum(vz, bottom)
    vel[idx, :2], vel[idx, 2] = v, vz
    acc[idx[cut]] = 0.0
    return vel, acc

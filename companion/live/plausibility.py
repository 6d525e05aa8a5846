"""Is a position sample believable? Pure checks of one GLOBAL_POSITION_INT against the last one accepted.

Reasons a sample is rejected (the keys counted per vehicle in summary.json):

- ``out_of_range``: latitude beyond +-90 deg, longitude beyond +-180 deg, or an altitude
  AMSL outside [ALT_MIN_M, ALT_MAX_M] (below the Dead Sea shore, above any multicopter's ceiling);
- ``no_fix``: lat = lon = 0 exactly, what ArduPilot and PX4 send before their first fix
  (0 N 0 E is open sea);
- ``velocity``: a reported velocity beyond the mission's limits plus SPEED_MARGIN_M_S;
- ``jump``: a position no vehicle within the limits could have reached from the last
  accepted sample in the (mission) time between them;
- ``out_of_order`` / ``time_back`` / ``time_jump``: its time_boot_ms, judged by the
  mission clock (clock.py).

The jump check allows for the time since the last accepted sample, so a vehicle heard
again after a long gap is believed wherever it could physically be by then. Over dt the
displacement d must satisfy both
  |d| <= noise + (v_max + SPEED_MARGIN_M_S) dt                       (speed), and
  |d - (v0 + v1) dt / 2| <= noise + VEL_NOISE_M_S dt + a_max' dt^2 / 4   (acceleration),
horizontally and vertically apart (climb and descent limits up and down), where v0, v1
are the velocities reported with the two samples and a_max' = max_accel + ACCEL_MARGIN_M_S2:
with |acceleration| <= a over dt, the path integral of the velocity differs from the
trapezoid of its end values by at most a dt^2 / 4 (bang-bang). A 20 m glitch of a vehicle
flying steadily with the default limits (3 m/s^2) stays rejected for 3 s.

The allowances, stated: NOISE_H_M = 5 m is about two CEP of a consumer GNSS receiver
(u-blox M8 class, CEP 2.5 m), the step a fix makes when its satellite set changes; it also
covers the bundled simulator's white ``--gps-noise-m`` up to 0.65 m (two independent 2-D
samples differ by more than 7.4 sigma with probability 1e-6). NOISE_V_M = 8 m: GNSS
vertical error is 1.5 to 2 times the horizontal. VEL_NOISE_M_S = 0.5 m/s: the EKF's
velocity under vibration (GNSS Doppler alone is about 0.1 m/s). SPEED_MARGIN_M_S = 5 m/s
and ACCEL_MARGIN_M_S2 = 3 m/s^2 (0.3 g): what a gust or the velocity loop's overshoot adds
to a vehicle commanded within its limits before the autopilot answers.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from formation.vehicle_model import VehicleLimits

ALT_MIN_M, ALT_MAX_M = -1000.0, 12000.0
NOISE_H_M, NOISE_V_M = 5.0, 8.0
VEL_NOISE_M_S = 0.5
SPEED_MARGIN_M_S = 5.0
ACCEL_MARGIN_M_S2 = 3.0
REASONS = ("out_of_range", "no_fix", "velocity", "jump", "out_of_order", "time_back", "time_jump")


@dataclass(frozen=True)
class Bounds:
    """What a vehicle flown within the mission's limits can do, allowances included (m, m/s, m/s^2)."""

    speed_m_s: float
    climb_m_s: float
    descent_m_s: float
    accel_m_s2: float

    @classmethod
    def from_limits(cls, limits: VehicleLimits) -> Bounds:
        return cls(
            limits.max_speed_m_s + SPEED_MARGIN_M_S,
            limits.max_climb_m_s + SPEED_MARGIN_M_S,
            limits.max_descent_m_s + SPEED_MARGIN_M_S,
            limits.max_accel_m_s2 + ACCEL_MARGIN_M_S2,
        )


@dataclass(frozen=True)
class Rejection:
    """Why a sample was not believed: ``reason`` (one of REASONS) and a short detail for events.log."""

    reason: str
    detail: str


def check_fix(lat_deg: float, lon_deg: float, alt_m: float) -> Rejection | None:
    """WGS-84 range, a sane altitude, and not the 0/0 no-fix position."""
    if not (abs(lat_deg) <= 90.0 and abs(lon_deg) <= 180.0):  # NaN fails too
        return Rejection("out_of_range", f"lat {lat_deg:.7g}, lon {lon_deg:.7g} outside WGS-84")
    if not ALT_MIN_M <= alt_m <= ALT_MAX_M:
        return Rejection("out_of_range", f"altitude {alt_m:.6g} m AMSL outside [{ALT_MIN_M:g}, {ALT_MAX_M:g}]")
    if lat_deg == 0.0 and lon_deg == 0.0:
        return Rejection("no_fix", "lat = lon = 0 (no GPS fix yet)")
    return None


def check_velocity(vel_enu_m_s: Iterable[float], bounds: Bounds) -> Rejection | None:
    """Horizontal speed and climb/descent rate within the bounds."""
    ve, vn, vu = vel_enu_m_s
    speed = math.hypot(ve, vn)
    if speed > bounds.speed_m_s or not -bounds.descent_m_s <= vu <= bounds.climb_m_s:
        return Rejection("velocity", f"velocity {speed:.1f} m/s horizontal, {vu:+.1f} m/s up beyond the limits")
    return None


def check_jump(
    dpos_enu_m: Iterable[float],
    vel0_enu_m_s: Iterable[float],
    vel1_enu_m_s: Iterable[float],
    dt_s: float,
    bounds: Bounds,
) -> Rejection | None:
    """A displacement ``dpos_enu_m`` (3 metres) over ``dt_s`` that a vehicle within the
    bounds could make, given the velocities reported at both ends (see the module docstring).
    Plain floats (tuples) in: this runs for every sample."""
    dt = max(dt_s, 0.0)
    de, dn, du = dpos_enu_m
    e0, n0, u0 = vel0_enu_m_s
    e1, n1, u1 = vel1_enu_m_s
    slack = VEL_NOISE_M_S * dt + bounds.accel_m_s2 * dt * dt / 4.0
    horiz = math.hypot(de, dn)
    resid_h = math.hypot(de - 0.5 * (e0 + e1) * dt, dn - 0.5 * (n0 + n1) * dt)
    resid_u = du - 0.5 * (u0 + u1) * dt
    if (
        horiz > NOISE_H_M + bounds.speed_m_s * dt
        or resid_h > NOISE_H_M + slack
        or not -(NOISE_V_M + bounds.descent_m_s * dt) <= du <= NOISE_V_M + bounds.climb_m_s * dt
        or abs(resid_u) > NOISE_V_M + slack
    ):
        return Rejection("jump", f"moved {horiz:.1f} m horizontally, {du:+.1f} m up in {dt:.2f} s")
    return None

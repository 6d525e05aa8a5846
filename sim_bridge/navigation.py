"""What a vehicle's estimator reports versus the truth, per personality: pure numpy, seeded Generator.

Per vehicle and axis: a Gauss-Markov position error (slow, of the order of a metre over
minutes on PX4 SIH's GNSS, millimetres on ArduPilot SITL), white position and velocity
noise, and a report latency (the reported sample is the truth of ``latency_s`` ago plus
the errors). Besides the state, the vehicle's clock and stream timing: PX4 SIH's clock
runs 2.4 % slow (its time_boot_ms, timers and streams), PX4 sends a 20 Hz stream at 48/56 ms
intervals (the first 8 ms main-loop turn after the nominal instant less 2.4 ms), ArduPilot
at 50 ms. PX4 also keeps moving its HOME altitude (GLOBAL_POSITION_INT ``relative_alt``
jumps while ``alt`` AMSL stays with the local z), and ArduPilot sends lat = lon = 0 before
it has a position. ``ideal`` reports the truth exactly, on the simulator's clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np


@dataclass(frozen=True)
class NavParams:
    """One estimator's errors and timing. Each field: unit, meaning, what it was fitted to.

    pos_err_std_xy_m / pos_err_std_z_m: std of the Gauss-Markov position error, horizontal / vertical (m);
    PX4 0.5 / 0.8 (GNSS-grade drift: hover position std 0.34 / 0.64 m N / E over 30 s, of which the
    vehicle's own wander is part; altitude std 0.83 m), ArduPilot 0.005 / 0.01 (hover 0.004 / 0.005 m).
    pos_err_tau_s: its correlation time (s); 60 s for both ("a metre over minutes"; not in the 30 s traces).
    pos_noise_std_m: white position noise per sample (m); PX4 0.01 (GPI vs LPN residual 0.8-1.6 cm), ArduPilot 0.
    vel_noise_std_m_s: white velocity noise per sample (m/s); PX4 0.012 (sample-to-sample 0.017 m/s = sqrt 2 x
    0.012), ArduPilot 0.0001 (sample-to-sample 0.0001 m/s).
    latency_s: the report is the truth of this long ago (s); 0: in the traces GPI and LPN carry the estimator's
    current-time output, and the setpoint-to-response delay is the loop's dead time (see response.py).
    clock_rate: vehicle seconds per simulator second; PX4 0.976 (time_boot_ms advanced 0.976 s per host
    second), ArduPilot 1.0 (matched the host to 0.02 %).
    stream_quantum_s / stream_lead_s: a stream message goes out at the first multiple of the quantum after its
    nominal instant less the lead (s); PX4 0.008 / 0.0024 (48/56 ms intervals, median 48, mean 50), ArduPilot
    0.001 / 0 (50 ms +- 1); 0 / 0: at the physics tick (ideal).
    no_position_s: GLOBAL_POSITION_INT carries lat = lon = 0 this long after boot (s), on a ground start and
    while the vehicle is not yet ready; ArduPilot 7.5 (the first ~7.5 s), PX4 0.
    home_alt_jump_std_m / home_alt_jump_max_m: std and bound of PX4's HOME altitude offset from the true home
    (m); 0.46 / 1.87 (relative_alt minus -LPN z: residual std 0.46 m, max 1.87 m).
    home_alt_jump_rate_hz: how often that offset takes a new value (1/s); 0.71 (59 changes in 83 s).
    home_alt_jump_window_s: it moves on the ground and until this long after takeoff (s); 120 (COM_HOME_EN:
    117.5 s in the trace).
    """

    pos_err_std_xy_m: float = 0.0
    pos_err_std_z_m: float = 0.0
    pos_err_tau_s: float = 60.0
    pos_noise_std_m: float = 0.0
    vel_noise_std_m_s: float = 0.0
    latency_s: float = 0.0
    clock_rate: float = 1.0
    stream_quantum_s: float = 0.0
    stream_lead_s: float = 0.0
    no_position_s: float = 0.0
    home_alt_jump_std_m: float = 0.0
    home_alt_jump_max_m: float = 0.0
    home_alt_jump_rate_hz: float = 0.0
    home_alt_jump_window_s: float = 0.0


NAV_DEFAULTS: dict[str, NavParams] = {
    "ideal": NavParams(),
    "ardupilot": NavParams(
        pos_err_std_xy_m=0.005,
        pos_err_std_z_m=0.01,
        vel_noise_std_m_s=0.0001,
        stream_quantum_s=0.001,
        no_position_s=7.5,
    ),
    "px4": NavParams(
        pos_err_std_xy_m=0.5,
        pos_err_std_z_m=0.8,
        pos_noise_std_m=0.01,
        vel_noise_std_m_s=0.012,
        clock_rate=0.976,
        stream_quantum_s=0.008,
        stream_lead_s=0.0024,
        home_alt_jump_std_m=0.46,
        home_alt_jump_max_m=1.87,
        home_alt_jump_rate_hz=0.71,
        home_alt_jump_window_s=120.0,
    ),
}
POSITIVE = ("pos_err_tau_s", "clock_rate")


@dataclass(frozen=True)
class NavState:
    """Per-vehicle estimator errors, (N, 3) ENU unless noted.

    pos_err_enu_m: the Gauss-Markov position error; pos_noise_enu_m, vel_noise_enu_m_s: this sample's white noise.
    home_alt_offset_m: (N,) PX4's HOME altitude minus the true home's (m).
    truth_delay: (N, K + 1, 6) the true positions and velocities of the last K steps and this one, oldest first.
    """

    pos_err_enu_m: np.ndarray
    pos_noise_enu_m: np.ndarray
    vel_noise_enu_m_s: np.ndarray
    home_alt_offset_m: np.ndarray
    truth_delay: np.ndarray


def gauss_markov_step(
    x: np.ndarray, std: np.ndarray | float, tau_s: np.ndarray | float, dt_s: float, rng: np.random.Generator
) -> np.ndarray:
    """Exact discrete first-order Gauss-Markov step: stationary std ``std``, correlation time ``tau_s``
    (scalars or per-axis arrays)."""
    phi = np.exp(-dt_s / np.asarray(tau_s, dtype=float))
    return phi * x + np.asarray(std) * np.sqrt(1.0 - phi * phi) * rng.standard_normal(x.shape)


def _axis_std(p: NavParams) -> np.ndarray:
    return np.array([p.pos_err_std_xy_m, p.pos_err_std_xy_m, p.pos_err_std_z_m])


def initial_nav_state(
    p: NavParams, pos_enu_m: np.ndarray, vel_enu_m_s: np.ndarray, dt_s: float, rng: np.random.Generator
) -> NavState:
    """Errors drawn from their stationary distributions; the latency line filled with the initial state."""
    n = pos_enu_m.shape[0]
    std = _axis_std(p)
    err = std * rng.standard_normal((n, 3)) if std.any() else np.zeros((n, 3))
    k = int(round(p.latency_s / dt_s))
    truth = np.concatenate([pos_enu_m, vel_enu_m_s], axis=1)
    line = np.repeat(truth[:, None], k + 1 if k else 0, axis=1)  # this step's truth and the k before it
    return NavState(err, np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n), line)


def nav_step(
    p: NavParams,
    s: NavState,
    true_pos_enu_m: np.ndarray,
    true_vel_enu_m_s: np.ndarray,
    dt_s: float,
    rng: np.random.Generator,
    home_moving: np.ndarray | None = None,
) -> NavState:
    """Advance the errors by dt_s (vehicle seconds) and take this step's truth into the latency line.

    home_moving: (N,) where PX4's home-altitude correction is active (on the ground and early in flight).
    """
    n = true_pos_enu_m.shape[0]
    std = _axis_std(p)
    err = gauss_markov_step(s.pos_err_enu_m, std, p.pos_err_tau_s, dt_s, rng) if std.any() else s.pos_err_enu_m
    pos_noise = p.pos_noise_std_m * rng.standard_normal((n, 3)) if p.pos_noise_std_m else s.pos_noise_enu_m
    vel_noise = p.vel_noise_std_m_s * rng.standard_normal((n, 3)) if p.vel_noise_std_m_s else s.vel_noise_enu_m_s
    home = s.home_alt_offset_m
    if p.home_alt_jump_rate_hz > 0 and home_moving is not None and home_moving.any():
        jump = home_moving & (rng.random(n) < p.home_alt_jump_rate_hz * dt_s)
        if jump.any():
            new = np.clip(p.home_alt_jump_std_m * rng.standard_normal(n), -p.home_alt_jump_max_m, p.home_alt_jump_max_m)
            home = np.where(jump, new, home)
    delay = s.truth_delay
    if delay.shape[1]:
        truth = np.concatenate([true_pos_enu_m, true_vel_enu_m_s], axis=1)
        delay = np.concatenate([delay[:, 1:], truth[:, None]], axis=1)
    return NavState(err, pos_noise, vel_noise, home, delay)


def horizontal_accuracy_m(p: NavParams, extra_noise_std_m: float = 0.0) -> float:
    """The horizontal position accuracy a vehicle with these errors reports (GPS_RAW_INT h_acc):
    the RMS of its 2-D position error, sqrt 2 times the per-axis standard deviation of the drift
    and the white noise (and of ``extra_noise_std_m``, a white noise added on top)."""
    return math.sqrt(2.0 * (p.pos_err_std_xy_m**2 + p.pos_noise_std_m**2 + extra_noise_std_m**2))


def reported(s: NavState, true_pos_enu_m: np.ndarray, true_vel_enu_m_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position, velocity) (N, 3) as the estimator reports them now."""
    if s.truth_delay.shape[1]:
        past = s.truth_delay[:, 0]
        pos, vel = past[:, :3], past[:, 3:]
    else:
        pos, vel = true_pos_enu_m, true_vel_enu_m_s
    return pos + s.pos_err_enu_m + s.pos_noise_enu_m, vel + s.vel_noise_enu_m_s


def send_time_s(p: NavParams, nominal_s: np.ndarray) -> np.ndarray:
    """When a stream message with nominal instant ``nominal_s`` (vehicle s) goes out, on the vehicle's loop grid."""
    if p.stream_quantum_s <= 0:
        return nominal_s
    q = p.stream_quantum_s
    return np.ceil(np.round((np.asarray(nominal_s) - p.stream_lead_s) / q, 6)) * q


def with_nav_overrides(p: NavParams, overrides: dict[str, float], option: str = "--nav-param") -> NavParams:
    """``p`` with named fields replaced; ValueError naming the option and the field on a bad name or value."""
    known = {f.name for f in fields(p)}
    for name, value in overrides.items():
        if name not in known:
            raise ValueError(f"{option}: unknown name {name!r} (known: {', '.join(sorted(known))})")
        if not (math.isfinite(value) and (value > 0 if name in POSITIVE else value >= 0)):
            need = "> 0" if name in POSITIVE else ">= 0"
            raise ValueError(f"{option}: {name} must be a finite number {need}, got {value!r}")
    return replace(p, **overrides)

"""How each autopilot's velocity loop moves the airframe: pure numpy over N vehicles, ENU frame.

Three models share one state (:class:`ResponseState`, (N, ...) arrays) and one pure
:func:`step`; the parameter object picks the model:

- :class:`IdealParams`: ``formation.vehicle_model.step``, the controller's own first-order
  model (the simulator's behaviour before it had autopilot models).
- :class:`ArduPilotParams`: ArduCopter GUIDED velocity control (AC_PosControl). The command
  is shaped by a jerk- and acceleration-limited S-curve (``shape_vel_accel``: correction
  acceleration = velocity error x J/A, capped at A, slewed at J) whose velocity is
  integrated into a position target; a position P loop and a velocity PI loop track that
  target, and the airframe follows the demanded acceleration with a first-order lag.
  Velocity commands therefore hold position: v = 0 stays put, +3 then -3 m/s returns.
  As GUIDED's input_vel_accel_xy (limit_output false): the setpoint's velocity is moved by
  its acceleration until the next setpoint; the shaping's correction is limited along and
  across the target velocity (limit_accel_corner_xy) and the feed-forward added uncapped;
  the demanded acceleration is cut to the lean limit keeping its cross-track part
  (limit_accel_xy), and while it is cut the targets stop running on along the cut.
- :class:`Px4Params`: PX4 offboard velocity control on SIH: the velocity PID
  (MPC_XY_VEL_P/I/D_ACC, D on the measured acceleration) on SIH's linear drag, after a dead
  time. Closed loop (P s + I) / ((1 + D) s^2 + (P + k_d) s + I): two thirds of a step within
  a second, then a creep on the integrator's pole. No position loop: positions wander.
  Acceleration feed-forward is added to the PID output (PX4's acceleration setpoint).
  The vertical axis is the same loop with the MPC_Z_VEL_*_ACC gains; it has no position
  loop either, so the altitude wanders too, as in the trace. Vehicles flagged
  ``position_control`` (Hold, Land, Takeoff, RTL, offboard position setpoints) take PX4's
  position-mode path instead: a jerk-limited trajectory (MPC_ACC_HOR, MPC_JERK_AUTO) and the
  MPC_XY_P / MPC_Z_P position loop in front of the same velocity PID, so they hold position.

Disturbances (:class:`Disturbance`): the air velocity (mean wind plus gusts) acts through
each airframe's linear drag, and a "wander" velocity offset enters the loop where the
autopilot's velocity error is formed (standing for sensor noise driving the controller):
ArduPilot's position loop removes it, PX4's offboard velocity loop lets it move the vehicle.
Position-controlled modes (hold, go-to, land) reach these models as velocity commands from
the world's guidance, so they hold position through that outer loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from formation.vehicle_model import VehicleLimits, clip_norm
from formation.vehicle_model import step as ideal_step

G_M_S2 = 9.81


@dataclass(frozen=True)
class IdealParams:
    """The controller's own model: ``formation.vehicle_model.step`` with the mission's limits."""

    limits: VehicleLimits = VehicleLimits()


@dataclass(frozen=True)
class ArduPilotParams:
    """ArduCopter 4.7 GUIDED velocity control. Defaults: stock copter parameters, the lag fitted to the traces.

    accel_max_xy_m_s2: shaping acceleration limit A (WPNAV_ACCEL 2.5); fitted: 2.77 m/s^2 peak on 3 m/s steps.
    jerk_max_xy_m_s3: shaping jerk limit J (PSC_JERK_XY 5); fitted: 10 % of a 3 m/s step after 0.44 s.
    accel_max_z_m_s2 / jerk_max_z_m_s3: the same for the vertical axis (PILOT_ACCEL_Z 2.5, PSC_JERK_Z 5).
    pos_p_xy_1_s / pos_p_z_1_s: position-loop gains (PSC_POSXY_P 1, PSC_POSZ_P 1).
    vel_p_xy_1_s / vel_i_xy_1_s2: velocity-loop gains (PSC_VELXY_P 2, PSC_VELXY_I 1); the 2 % overshoot.
    vel_p_z_1_s / vel_i_z_1_s2: vertical velocity-loop gains (PSC_VELZ_P 5; I 1 stands for the accel loop's I).
    accel_tau_s: airframe acceleration lag (attitude and motors); fitted to the curve table (3 and 1 m/s steps
    within 3 points) and the 2.8 / 1.4 m/s^2 peaks; with it the first response comes 0.13 s after the setpoint.
    max_speed_xy_m_s / max_climb_m_s / max_descent_m_s: speed limits (WPNAV_SPEED 10, _UP 2.5, _DN 1.5).
    max_tilt_deg: lean-angle limit of the demanded acceleration (ANGLE_MAX 30 deg).
    drag_1_s: linear drag per unit mass, the coupling to wind (assumed; SITL's quad is not in the traces).
    wander_std_m_s / wander_tau_s: velocity offset entering the loop (hover velocity std 0.005 m/s; held by
    the position loop to the hover position std of 0.004-0.005 m).
    """

    accel_max_xy_m_s2: float = 2.5
    jerk_max_xy_m_s3: float = 5.0
    accel_max_z_m_s2: float = 2.5
    jerk_max_z_m_s3: float = 5.0
    pos_p_xy_1_s: float = 1.0
    pos_p_z_1_s: float = 1.0
    vel_p_xy_1_s: float = 2.0
    vel_i_xy_1_s2: float = 1.0
    vel_p_z_1_s: float = 5.0
    vel_i_z_1_s2: float = 1.0
    accel_tau_s: float = 0.15
    max_speed_xy_m_s: float = 10.0
    max_climb_m_s: float = 2.5
    max_descent_m_s: float = 1.5
    max_tilt_deg: float = 30.0
    drag_1_s: float = 0.3
    wander_std_m_s: float = 0.007
    wander_tau_s: float = 0.5


@dataclass(frozen=True)
class Px4Params:
    """PX4 v1.17 offboard velocity control on SIH quadx. Defaults: PX4's and SIH's parameters, the dead time fitted.

    vel_p_xy_1_s / vel_i_xy_1_s2 / vel_d_xy: MPC_XY_VEL_P_ACC 1.8, _I_ACC 0.4, _D_ACC 0.2 (D on the measured
    acceleration); with drag_1_s they place the poles at -2.2 and -0.15 1/s (the README's linear model).
    vel_p_z_1_s / vel_i_z_1_s2 / vel_d_z: MPC_Z_VEL_P_ACC 4, _I_ACC 2, _D_ACC 0.
    drag_1_s: SIH_KDV / SIH_MASS = 1 N per m/s on 1 kg: the drag that only the integrator cancels (the creep).
    dead_time_s / accel_tau_s: dead time and airframe acceleration lag, fitted together to the curve table and the
    3.3 m/s^2 peak: 0.075 s + 0.13 s follow the 3 m/s curve within 4 points, where the README's 0.12 s dead
    time alone is 8 points off in the first 0.4 s (onset visible 0.10-0.15 s after the setpoint).
    max_speed_xy_m_s / max_climb_m_s / max_descent_m_s: MPC_XY_VEL_MAX 12, MPC_Z_VEL_MAX_UP 3, _DN 1.5.
    max_tilt_deg: MPC_TILTMAX_AIR 45 deg (no fixed acceleration cap was seen: 4.6 m/s^2 on 4 m/s reversals).
    max_accel_z_m_s2: vertical acceleration limit (thrust margin, assumed).
    wander_std_m_s / wander_tau_s: horizontal velocity offset in the loop; fitted: hover velocity std
    0.032 / 0.078 m/s N / E and position drift 1.1 / 2.2 m in 30 s under v = 0.
    wander_z_std_m_s / wander_z_tau_s: vertical offset; fitted: D std 0.043 m/s, altitude 8.2-15.7 m in 132 s.
    pos_p_xy_1_s / pos_p_z_1_s: position-loop gains in position-controlled modes (MPC_XY_P 0.95, MPC_Z_P 1).
    accel_max_xy_m_s2 / jerk_max_xy_m_s3 / accel_max_z_m_s2 / jerk_max_z_m_s3: the trajectory limits of those
    modes (MPC_ACC_HOR 3, MPC_JERK_AUTO 4, MPC_ACC_DOWN_MAX 3, 4); not in the traces (offboard velocity only).
    """

    vel_p_xy_1_s: float = 1.8
    vel_i_xy_1_s2: float = 0.4
    vel_d_xy: float = 0.2
    vel_p_z_1_s: float = 4.0
    vel_i_z_1_s2: float = 2.0
    vel_d_z: float = 0.0
    drag_1_s: float = 1.0
    dead_time_s: float = 0.075
    accel_tau_s: float = 0.13
    max_speed_xy_m_s: float = 12.0
    max_climb_m_s: float = 3.0
    max_descent_m_s: float = 1.5
    max_tilt_deg: float = 45.0
    max_accel_z_m_s2: float = 5.0
    wander_std_m_s: float = 0.08
    wander_tau_s: float = 6.0
    wander_z_std_m_s: float = 0.06
    wander_z_tau_s: float = 30.0
    pos_p_xy_1_s: float = 0.95
    pos_p_z_1_s: float = 1.0
    accel_max_xy_m_s2: float = 3.0
    jerk_max_xy_m_s3: float = 4.0
    accel_max_z_m_s2: float = 3.0
    jerk_max_z_m_s3: float = 4.0


Params = IdealParams | ArduPilotParams | Px4Params
DEFAULTS: dict[str, Params] = {"ideal": IdealParams(), "ardupilot": ArduPilotParams(), "px4": Px4Params()}
POSITIVE = (
    "accel_max_xy_m_s2",
    "jerk_max_xy_m_s3",
    "accel_max_z_m_s2",
    "jerk_max_z_m_s3",
    "max_tilt_deg",
    "max_accel_z_m_s2",
    "wander_tau_s",
    "wander_z_tau_s",
)


@dataclass(frozen=True)
class Disturbance:
    """What acts on the vehicles besides the commands, (N, 3) ENU.

    air_vel_enu_m_s: velocity of the air mass (mean wind plus gust); it pushes through the drag.
    wander_enu_m_s: velocity offset entering the loop where the velocity error is formed.
    """

    air_vel_enu_m_s: np.ndarray | None = None
    wander_enu_m_s: np.ndarray | None = None


@dataclass(frozen=True)
class ResponseState:
    """Per-vehicle state, all (N, 3) ENU arrays except ``sp_delay`` (N, K, 3).

    pos_enu_m, vel_enu_m_s, acc_enu_m_s2: the true airframe state (acc: the lagged control acceleration).
    tgt_pos_enu_m, tgt_vel_enu_m_s, tgt_acc_enu_m_s2: the shaped target of the position-controlled path.
    vel_integ_m: the velocity loop's integral of velocity error (m).
    sp_delay: PX4's last K velocity setpoints (the dead time), oldest first.
    cmd_vel_enu_m_s, cmd_seen_enu_m_s: ArduPilot's velocity command as GUIDED moves it by its acceleration
    between setpoints, and the last setpoint it was given (NaN before the first: a new one restarts it).
    limit_xy: ArduPilot's limit vector (N, 2): the horizontal acceleration demand that the lean-angle limit
    cut at the last step, zero where none was cut.
    """

    pos_enu_m: np.ndarray
    vel_enu_m_s: np.ndarray
    acc_enu_m_s2: np.ndarray
    tgt_pos_enu_m: np.ndarray
    tgt_vel_enu_m_s: np.ndarray
    tgt_acc_enu_m_s2: np.ndarray
    vel_integ_m: np.ndarray
    sp_delay: np.ndarray
    cmd_vel_enu_m_s: np.ndarray
    cmd_seen_enu_m_s: np.ndarray
    limit_xy: np.ndarray


def _vec3(value: np.ndarray, n: int, name: str) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.shape != (n, 3):
        raise ValueError(f"{name} must be ({n}, 3), got {arr.shape}")
    return arr


def initial_state(params: Params, pos_enu_m: np.ndarray, vel_enu_m_s: np.ndarray, dt_s: float) -> ResponseState:
    """A fleet in steady flight at its initial velocity (the integrators already cancel the drag)."""
    pos = np.array(pos_enu_m, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"pos_enu_m must be (N, 3), got {pos.shape}")
    n = pos.shape[0]
    vel = _vec3(vel_enu_m_s, n, "vel_enu_m_s")
    k = int(round(params.dead_time_s / dt_s)) if isinstance(params, Px4Params) else 0
    zeros = np.zeros((n, 3))
    state = ResponseState(
        pos,
        vel,
        zeros,
        pos.copy(),
        vel.copy(),
        zeros.copy(),
        zeros.copy(),
        np.repeat(vel[:, None, :], k, axis=1),
        vel.copy(),
        np.full((n, 3), np.nan),
        np.zeros((n, 2)),
    )
    return reset(params, state, np.ones(n, dtype=bool), keep_integrator=False)


def reset(params: Params, state: ResponseState, mask: np.ndarray, keep_integrator: bool = True) -> ResponseState:
    """Re-initialise the loops of the vehicles in ``mask`` on their current true state.

    A mode switch keeps the integrator (the autopilots keep it across their controllers'
    re-initialisation); otherwise (``keep_integrator=False``: start, ground) the loops are set
    to the steady state that holds the current velocity against the drag (zero at rest).
    """
    mask = np.asarray(mask, dtype=bool)
    if not mask.any() or isinstance(params, IdealParams):
        return state
    m = mask[:, None]
    pos, vel = state.pos_enu_m, state.vel_enu_m_s
    integ, acc = state.vel_integ_m, state.acc_enu_m_s2
    if not keep_integrator:
        gain_i = _per_axis(params.vel_i_xy_1_s2, params.vel_i_z_1_s2)
        integ = np.where(m & (gain_i > 0), params.drag_1_s * vel / np.maximum(gain_i, 1e-9), integ)
        acc = np.where(m, params.drag_1_s * vel, acc)
    return replace(
        state,
        acc_enu_m_s2=acc,
        tgt_pos_enu_m=np.where(m, pos, state.tgt_pos_enu_m),
        tgt_vel_enu_m_s=np.where(m, vel, state.tgt_vel_enu_m_s),
        tgt_acc_enu_m_s2=np.where(m, 0.0, state.tgt_acc_enu_m_s2),
        vel_integ_m=integ,
        sp_delay=np.where(mask[:, None, None], vel[:, None, :], state.sp_delay),
        cmd_seen_enu_m_s=np.where(m, np.nan, state.cmd_seen_enu_m_s),
        limit_xy=np.where(m[:, :1], 0.0, state.limit_xy),
    )


def _per_axis(xy: float, z: float) -> np.ndarray:
    return np.array([xy, xy, z])


def _clip_hv(vec: np.ndarray, lim_xy: float, lim_down: float, lim_up: float | None = None) -> np.ndarray:
    """Limit the horizontal norm to ``lim_xy`` and z to [-lim_down, lim_up] (lim_up defaults to lim_down)."""
    out = np.empty_like(vec)
    out[:, :2] = clip_norm(vec[:, :2], lim_xy)
    out[:, 2] = np.clip(vec[:, 2], -lim_down, lim_down if lim_up is None else lim_up)
    return out


def _lag(value: np.ndarray, target: np.ndarray, tau_s: float, dt_s: float) -> np.ndarray:
    """Exact first-order lag of ``value`` towards ``target`` over dt_s (tau 0: no lag)."""
    if tau_s <= 0:
        return target
    return target + (value - target) * math.exp(-dt_s / tau_s)


def _zero_if_none(value: np.ndarray | None, like: np.ndarray) -> np.ndarray:
    return np.zeros_like(like) if value is None else value


def _corner_limit(vel_xy: np.ndarray, acc_xy: np.ndarray, acc_max: float) -> np.ndarray:
    """ArduPilot's limit_accel_corner_xy: (N, 2) accelerations (within 2 ``acc_max``) brought within
    ``acc_max``, split along and across the velocity ``vel_xy``. Speeding up, the cross-track part is kept
    (up to the limit) and the along-track part gets what is left; braking, the along-track part is kept and
    the cross-track part gets the rest. Without a velocity, the plain norm limit."""
    speed = np.hypot(vel_xy[:, 0], vel_xy[:, 1])
    moving = speed > 1e-6
    u = np.where(moving[:, None], vel_xy / np.maximum(speed, 1e-6)[:, None], 0.0)
    along = np.sum(acc_xy * u, axis=1)
    cross_vec = acc_xy - along[:, None] * u
    cross = np.hypot(cross_vec[:, 0], cross_vec[:, 1])
    speeding = along > 0
    cross_kept = np.where(speeding, np.minimum(cross, acc_max), 0.0)
    along_l = np.where(speeding, np.minimum(along, np.sqrt(np.maximum(acc_max**2 - cross_kept**2, 0.0))), 0.0)
    along_l = np.where(speeding, along_l, np.maximum(along, -acc_max))
    cross_l = np.where(speeding, cross_kept, np.minimum(cross, np.sqrt(np.maximum(acc_max**2 - along_l**2, 0.0))))
    split = along_l[:, None] * u + cross_vec * (cross_l / np.maximum(cross, 1e-12))[:, None]
    return np.where(moving[:, None], split, clip_norm(acc_xy, acc_max))


def _shape(
    p: ArduPilotParams | Px4Params,
    s: ResponseState,
    cmd: np.ndarray,
    acc_ff: np.ndarray,
    dt_s: float,
    guided: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ArduPilot's shape_vel_accel and update_pos_vel_accel: the jerk-limited target (pos, vel, acc).

    Correction acceleration = velocity error x J/A, limited to A, plus the feed-forward, then slewed at J;
    the target velocity is integrated into the position target. ``guided``: ArduCopter GUIDED's velocity
    input (input_vel_accel_xy with limit_output false): the correction is limited along and across the
    target velocity (:func:`_corner_limit`) and the sum is not limited, so a feed-forward adds to a saturated
    correction. Otherwise (PX4's position-mode trajectory) the correction and the sum are each limited to A.
    """
    acc_max = _per_axis(p.accel_max_xy_m_s2, p.accel_max_z_m_s2)
    jerk = _per_axis(p.jerk_max_xy_m_s3, p.jerk_max_z_m_s3)
    corr = (cmd - s.tgt_vel_enu_m_s) * (jerk / acc_max)
    if guided:
        corr = _clip_hv(corr, 2.0 * p.accel_max_xy_m_s2, p.accel_max_z_m_s2)
        corr[:, :2] = _corner_limit(s.tgt_vel_enu_m_s[:, :2], corr[:, :2], p.accel_max_xy_m_s2)
        want = corr + acc_ff
    else:
        corr = _clip_hv(corr, p.accel_max_xy_m_s2, p.accel_max_z_m_s2)
        want = _clip_hv(corr + acc_ff, p.accel_max_xy_m_s2, p.accel_max_z_m_s2)
    tgt_acc = s.tgt_acc_enu_m_s2 + _clip_hv(
        want - s.tgt_acc_enu_m_s2, p.jerk_max_xy_m_s3 * dt_s, p.jerk_max_z_m_s3 * dt_s
    )
    tgt_pos = s.tgt_pos_enu_m + dt_s * s.tgt_vel_enu_m_s + 0.5 * dt_s * dt_s * tgt_acc
    return tgt_pos, s.tgt_vel_enu_m_s + dt_s * tgt_acc, tgt_acc


def _velocity_demand(p: ArduPilotParams | Px4Params, s: ResponseState) -> np.ndarray:
    """Target velocity plus the position loop's correction (capped at the speed limits), both at the step's start."""
    corr = _per_axis(p.pos_p_xy_1_s, p.pos_p_z_1_s) * (s.tgt_pos_enu_m - s.pos_enu_m)
    return s.tgt_vel_enu_m_s + _clip_hv(corr, p.max_speed_xy_m_s, p.max_descent_m_s, p.max_climb_m_s)


def _integrate(
    p: ArduPilotParams | Px4Params, s: ResponseState, vel_err: np.ndarray, dt_s: float, a_lim_xy: float, a_lim_z: float
) -> tuple[np.ndarray, np.ndarray]:
    """The velocity error's integral with anti-windup (I term within the acceleration limits), and the I gains."""
    gain_i = _per_axis(p.vel_i_xy_1_s2, p.vel_i_z_1_s2)
    integ = _clip_hv((s.vel_integ_m + dt_s * vel_err) * gain_i, a_lim_xy, a_lim_z) / np.maximum(gain_i, 1e-9)
    return integ, gain_i


def _airframe(
    p: ArduPilotParams | Px4Params, s: ResponseState, acc_cmd: np.ndarray, dt_s: float, air_vel: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The airframe: control acceleration (lagged) plus drag relative to the air; exact for constant acceleration."""
    acc_ctrl = _lag(s.acc_enu_m_s2, acc_cmd, p.accel_tau_s, dt_s)
    rel = s.vel_enu_m_s if air_vel is None else s.vel_enu_m_s - air_vel
    acc = acc_ctrl - p.drag_1_s * rel
    vel = s.vel_enu_m_s + dt_s * acc
    pos = s.pos_enu_m + dt_s * s.vel_enu_m_s + 0.5 * dt_s * dt_s * acc
    return pos, vel, acc_ctrl


def _lean_limit(vel_xy: np.ndarray, acc_xy: np.ndarray, acc_max: float) -> tuple[np.ndarray, np.ndarray]:
    """ArduPilot's limit_accel_xy: (N, 2) accelerations within the lean-angle limit ``acc_max``, the part across
    the velocity ``vel_xy`` kept first (the along-track part gets what is left), and the limit vector: the
    demand where it was cut, zero elsewhere. Without a velocity, the plain norm limit."""
    over = np.hypot(acc_xy[:, 0], acc_xy[:, 1]) > acc_max
    if not over.any():
        return acc_xy, np.zeros_like(acc_xy)
    speed = np.hypot(vel_xy[:, 0], vel_xy[:, 1])
    moving = speed > 1e-6
    u = np.where(moving[:, None], vel_xy / np.maximum(speed, 1e-6)[:, None], 0.0)
    along = np.sum(acc_xy * u, axis=1)
    cross = clip_norm(acc_xy - along[:, None] * u, acc_max)
    room = np.sqrt(np.maximum(acc_max**2 - np.sum(cross * cross, axis=1), 0.0))
    split = cross + np.clip(along, -room, room)[:, None] * u
    limited = np.where(moving[:, None], split, clip_norm(acc_xy, acc_max))
    return np.where(over[:, None], limited, acc_xy), np.where(over[:, None], acc_xy, 0.0)


def _frozen(step_xy: np.ndarray, error_xy: np.ndarray, limit_xy: np.ndarray) -> np.ndarray:
    """(N,) where ArduPilot skips a target's step: it and the error it would grow both point along the limit."""
    return (np.sum(step_xy * limit_xy, axis=1) > 0) & (np.sum(error_xy * limit_xy, axis=1) > 0)


def _step_ardupilot(
    p: ArduPilotParams, s: ResponseState, vel_cmd: np.ndarray, acc_ff: np.ndarray, dt_s: float, d: Disturbance
) -> ResponseState:
    # GUIDED moves the setpoint's velocity by its acceleration every loop until a new setpoint replaces it;
    # a new one is told by its value (a setpoint re-sent unchanged with an acceleration is taken as the old
    # one, which a law whose acceleration is its command's change never sends)
    new = ~(vel_cmd == s.cmd_seen_enu_m_s).all(axis=1)
    given = np.where(new[:, None], vel_cmd, s.cmd_vel_enu_m_s + dt_s * acc_ff)
    cmd = _clip_hv(given, p.max_speed_xy_m_s, p.max_descent_m_s, p.max_climb_m_s)
    tgt_pos, tgt_vel, tgt_acc = _shape(p, s, cmd, acc_ff, dt_s, guided=True)
    demand = _velocity_demand(p, s)
    vel_err = demand + _zero_if_none(d.wander_enu_m_s, cmd) - s.vel_enu_m_s
    if s.limit_xy.any():  # the lean limit cut the last demand: the targets do not run on along it
        pos_err = (s.tgt_pos_enu_m - s.pos_enu_m)[:, :2]
        hold_pos = _frozen((tgt_pos - s.tgt_pos_enu_m)[:, :2], pos_err, s.limit_xy)
        step_v = (tgt_vel - s.tgt_vel_enu_m_s)[:, :2]
        hold_vel = _frozen(step_v, vel_err[:, :2], s.limit_xy) & ~(np.sum(s.tgt_vel_enu_m_s[:, :2] * s.limit_xy, 1) < 0)
        tgt_pos[hold_pos, :2] = s.tgt_pos_enu_m[hold_pos, :2]
        tgt_vel[hold_vel, :2] = s.tgt_vel_enu_m_s[hold_vel, :2]
    a_lim_xy = G_M_S2 * math.tan(math.radians(p.max_tilt_deg))
    integ, gain_i = _integrate(p, s, vel_err, dt_s, a_lim_xy, G_M_S2)
    acc_cmd = tgt_acc + _per_axis(p.vel_p_xy_1_s, p.vel_p_z_1_s) * vel_err + gain_i * integ
    acc_cmd[:, :2], limit_xy = _lean_limit(tgt_vel[:, :2], acc_cmd[:, :2], a_lim_xy)
    acc_cmd[:, 2] = np.clip(acc_cmd[:, 2], -G_M_S2, G_M_S2)
    pos, vel, acc = _airframe(p, s, acc_cmd, dt_s, d.air_vel_enu_m_s)
    return replace(
        s,
        pos_enu_m=pos,
        vel_enu_m_s=vel,
        acc_enu_m_s2=acc,
        tgt_pos_enu_m=tgt_pos,
        tgt_vel_enu_m_s=tgt_vel,
        tgt_acc_enu_m_s2=tgt_acc,
        vel_integ_m=integ,
        cmd_vel_enu_m_s=given,
        cmd_seen_enu_m_s=vel_cmd.copy(),
        limit_xy=limit_xy,
    )


def _step_px4(
    p: Px4Params,
    s: ResponseState,
    vel_cmd: np.ndarray,
    acc_ff: np.ndarray,
    dt_s: float,
    d: Disturbance,
    position_control: np.ndarray | None,
) -> ResponseState:
    sp_now = _clip_hv(vel_cmd, p.max_speed_xy_m_s, p.max_descent_m_s, p.max_climb_m_s)
    if s.sp_delay.shape[1]:
        sp = s.sp_delay[:, 0]
        delay = np.concatenate([s.sp_delay[:, 1:], sp_now[:, None]], axis=1)
    else:
        sp, delay = sp_now, s.sp_delay
    ff = acc_ff
    pc = np.zeros((len(sp), 1), dtype=bool) if position_control is None else position_control[:, None]
    tgt_pos, tgt_vel, tgt_acc = s.tgt_pos_enu_m, s.tgt_vel_enu_m_s, s.tgt_acc_enu_m_s2
    if pc.any():
        tgt_pos, tgt_vel, tgt_acc = _shape(p, s, sp, acc_ff, dt_s, guided=False)
        sp = np.where(pc, _velocity_demand(p, s), sp)
        ff = np.where(pc, tgt_acc, acc_ff)
    vel_err = sp + _zero_if_none(d.wander_enu_m_s, sp) - s.vel_enu_m_s
    a_lim_xy = G_M_S2 * math.tan(math.radians(p.max_tilt_deg))
    integ, gain_i = _integrate(p, s, vel_err, dt_s, a_lim_xy, p.max_accel_z_m_s2)
    rel = s.vel_enu_m_s if d.air_vel_enu_m_s is None else s.vel_enu_m_s - d.air_vel_enu_m_s
    measured_acc = s.acc_enu_m_s2 - p.drag_1_s * rel  # the velocity derivative PX4 differentiates
    acc_cmd = (
        ff
        + _per_axis(p.vel_p_xy_1_s, p.vel_p_z_1_s) * vel_err
        + gain_i * integ
        - _per_axis(p.vel_d_xy, p.vel_d_z) * measured_acc
    )
    pos, vel, acc = _airframe(p, s, _clip_hv(acc_cmd, a_lim_xy, p.max_accel_z_m_s2), dt_s, d.air_vel_enu_m_s)
    # without position control the targets follow the vehicle, so a switch to it starts from here
    return replace(
        s,
        pos_enu_m=pos,
        vel_enu_m_s=vel,
        acc_enu_m_s2=acc,
        tgt_pos_enu_m=np.where(pc, tgt_pos, pos),
        tgt_vel_enu_m_s=np.where(pc, tgt_vel, vel),
        tgt_acc_enu_m_s2=np.where(pc, tgt_acc, 0.0),
        vel_integ_m=integ,
        sp_delay=delay,
    )


def step(
    params: Params,
    state: ResponseState,
    vel_cmd_enu_m_s: np.ndarray,
    acc_ff_enu_m_s2: np.ndarray,
    dt_s: float,
    disturbance: Disturbance = Disturbance(),
    position_control: np.ndarray | None = None,
) -> ResponseState:
    """Advance every vehicle by ``dt_s`` under (N, 3) velocity commands and acceleration feed-forward.

    position_control: (N,) vehicles in a position-controlled mode (PX4 only; ArduPilot always is).
    """
    n = state.pos_enu_m.shape[0]
    vel_cmd = _vec3(vel_cmd_enu_m_s, n, "vel_cmd_enu_m_s")
    acc_ff = _vec3(acc_ff_enu_m_s2, n, "acc_ff_enu_m_s2")
    if not dt_s > 0:
        raise ValueError(f"dt_s must be > 0, got {dt_s}")
    if isinstance(params, IdealParams):
        pos, vel = ideal_step(
            state.pos_enu_m, state.vel_enu_m_s, vel_cmd, acc_ff, dt_s, params.limits, disturbance.air_vel_enu_m_s
        )
        return replace(state, pos_enu_m=pos, vel_enu_m_s=vel, acc_enu_m_s2=(vel - state.vel_enu_m_s) / dt_s)
    if isinstance(params, ArduPilotParams):
        return _step_ardupilot(params, state, vel_cmd, acc_ff, dt_s, disturbance)
    return _step_px4(params, state, vel_cmd, acc_ff, dt_s, disturbance, position_control)


def prepare() -> None:
    """Load the vehicle models' kernels (formation.vehicle_model: numba, cached on disk; after
    an install, compiled) now, before the simulator's clock starts: else its first physics
    tick pauses for them (0.3-0.8 s loaded, seconds compiled)."""
    one = np.zeros((1, 3))
    clip_norm(one[:, :2], 1.0)
    ideal_step(one, one, one, one, 0.01, VehicleLimits(), None)


def with_overrides(params: Params, overrides: dict[str, float], option: str = "--vehicle-param") -> Params:
    """``params`` with named fields replaced; ValueError naming the option and field on a bad name or value."""
    known = {f.name for f in fields(params) if f.type in ("float", float)}
    model = {IdealParams: "ideal", ArduPilotParams: "ardupilot", Px4Params: "px4"}[type(params)]
    for name, value in overrides.items():
        if not known:
            raise ValueError(
                f"{option}: the ideal model has no parameters of its own (it flies the mission's limits), got {name!r}"
            )
        if name not in known:
            raise ValueError(
                f"{option}: unknown name {name!r} for the {model} model (known: {', '.join(sorted(known))})"
            )
        if not (math.isfinite(value) and (value > 0 if name in POSITIVE else value >= 0)):
            need = "> 0" if name in POSITIVE else ">= 0"
            raise ValueError(f"{option}: {name} must be a finite number {need}, got {value!r}")
        if name == "max_tilt_deg" and value >= 90:
            raise ValueError(f"{option}: max_tilt_deg must be < 90, got {value!r}")
    return replace(params, **overrides)

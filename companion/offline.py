"""The offline run: the control law and a vehicle model in one loop, no MAVLink.

Vehicles start as "airborne" whatever the mission's ``start`` says: at their mission
positions, at their group's altitude, with their initial velocities. Each control
period the controller computes setpoints from what the vehicles report (recorded with
that state), then the vehicle model advances by the period in ``physics_dt_s`` substeps
with the setpoint held, as an autopilot holds the last setpoint between ticks, and its
acceleration feed-forward where the live run sends it (FEED_FORWARD: not to ArduPilot); the law plans
with each model's velocity lag as the live run does for its autopilot (VELOCITY_LAG_S: ArduPilot 0.9 s).

The vehicle model is the simulator's (``sim_bridge.fleet_model``): ``ideal`` (the
core's own first-order model, exact reports) or ``ardupilot`` / ``px4`` (each
autopilot's velocity loop, estimator errors and report latency, seeded). The
trajectory holds the reported state, as a live run's does; with a model other than
``ideal`` the true positions are kept beside it for the ground truth (collisions,
separations).

With the ``ideal`` model and the core's own law (no controller given, no tracking, the
feed-forward sent) the loop runs compiled (formation.kernels.step.IdealFlight: the same control tick, model and hold,
many ticks a call), the same trajectory as the Python loop, which flies the others.

The run ends once the hold condition of :mod:`formation.hold` has held for
``mission.hold_s`` (end_reason "hold"), or at ``mission.duration_s`` (end_reason
"duration", exit code 1 as in a live run); the run directory's summary then judges its
safety (companion.rundir.save_run: exit 6 for a collision or a breach of the safety
distance, reported or true).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from companion.rundir import (
    EXIT_DURATION,
    EXIT_FENCE,
    EXIT_OK,
    SPOOL_BUFFER_BYTES,
    Trajectory,
    TrajectoryRecorder,
    recorder_for,
)
from formation import geofence, hold, kernels, waypoints
from formation.control import axis_sigma_m, control_step, initial_state, kernel_plan
from formation.kernels import step as law
from formation.mission import Mission
from formation.plan import FormationPlan, plan_from_mission, with_velocity_lag
from formation.tracking import initial_tracking, track
from formation.vehicle_model import VehicleLimits
from mavlink_wire.autopilot_modes import (
    ARDUCOPTER_ACCEL_FEED_FORWARD,
    ARDUCOPTER_VELOCITY_LAG_S,
    PX4_ACCEL_FEED_FORWARD,
    PX4_VELOCITY_LAG_S,
)
from sim_bridge.fleet_model import MODELS, FleetModel

PHYSICS_DT_S = 0.02  # 50 Hz, the simulator's default physics rate
EXIT_CODES = {"hold": EXIT_OK, "duration": EXIT_DURATION}
FEED_FORWARD = {"ardupilot": ARDUCOPTER_ACCEL_FEED_FORWARD, "px4": PX4_ACCEL_FEED_FORWARD}
VELOCITY_LAG_S = {"ardupilot": ARDUCOPTER_VELOCITY_LAG_S, "px4": PX4_VELOCITY_LAG_S}

# (plan, reported pos (N, 3), reported vel (N, 3), dt_s, reported position sigma (N,); control_step's pos_sigma_m)
# -> (velocity, acceleration) setpoints (N, 3)
Controller = Callable[[FormationPlan, np.ndarray, np.ndarray, float, np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class OfflineResult:
    """A finished offline run: its trajectory (the reported state), the plan flown, why it
    ended ("hold" or "duration"), the wall-clock time of the loop, and the true positions
    (T, N, 3) where the vehicle model's reports differ from the truth (None for ``ideal``)."""

    trajectory: Trajectory
    plan: FormationPlan
    end_reason: str
    wall_s: float
    true_pos_m: np.ndarray | None = None
    fence_breaches: tuple[dict, ...] = ()  # vehicles found outside the geofence (then braked and held)

    @property
    def exit_code(self) -> int:
        return EXIT_FENCE if self.fence_breaches else EXIT_CODES[self.end_reason]


def initial_airborne_state(mission: Mission) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) ENU positions at group altitude and (N, 3) initial velocities, mission order."""
    pos = np.array([[*v.position_m, g.altitude_m] for g in mission.groups for v in g.vehicles], dtype=float)
    vel = np.array([[*v.velocity_m_s, 0.0] for g in mission.groups for v in g.vehicles], dtype=float)
    return pos.reshape(-1, 3), vel.reshape(-1, 3)


def formation_controller(
    vel_m_s: np.ndarray,
    tracking: bool = False,
    track_limits: VehicleLimits | None = None,
    fence: geofence.Geofence | None = None,
) -> Controller:
    """The core's control law as a controller, its state kept between calls; with
    ``tracking``, every vehicle's setpoint goes through formation.tracking, towards the lag of
    ``track_limits`` (default: the plan's; the live run tracks the mission's lag while the law
    may plan with a longer one); with ``fence``, the setpoints are cut to it as the live loop
    cuts them (formation.geofence.limit_to_fence), the cut written back into the law's command."""
    state = initial_state(vel_m_s)
    tracker = initial_tracking(vel_m_s)

    def control(plan: FormationPlan, pos_m: np.ndarray, vel_m_s: np.ndarray, dt_s: float, pos_sigma_m: np.ndarray):
        nonlocal state, tracker
        command, state = control_step(plan, pos_m, vel_m_s, state, dt_s, pos_sigma_m=pos_sigma_m)
        sent, acc = command.vel_m_s, command.acc_m_s2
        if tracking:
            limits = plan.limits if track_limits is None else track_limits
            sent, tracker = track(limits, tracker, sent, vel_m_s, dt_s, np.ones(plan.n, dtype=bool))
        if fence is not None:
            fenced, acc = geofence.limit_to_fence(fence, pos_m, sent, acc, plan.limits)
            cut = (fenced != sent).any(axis=1)
            if cut.any():  # the law ramps on from what was sent
                law_cmd = state.cmd_vel_m_s.copy()
                law_cmd[cut] = fenced[cut]
                state = replace(state, cmd_vel_m_s=law_cmd)
            sent = fenced
        return sent, acc

    return control


def tracks(vehicle_model: str, tracking: bool | None) -> bool:
    """Whether the setpoints go through formation.tracking: as asked, or (None) for the px4
    model, as the live run does for vehicles whose heartbeat says PX4."""
    return vehicle_model == "px4" if tracking is None else tracking


def run_offline(
    mission: Mission,
    apf_method: str | None = None,
    physics_dt_s: float = PHYSICS_DT_S,
    *,
    vehicle_model: str = "ideal",
    seed: int = 0,
    controller: Controller | None = None,
    plan: FormationPlan | None = None,
    tracking: bool | None = None,
    accel_ff: str = "auto",
    velocity_lag_s: float | None = None,
) -> OfflineResult:
    """Fly ``mission`` offline (``apf_method`` overrides the mission's APF method) with
    ``controller`` (default: the core's law, through formation.tracking as :func:`tracks`
    says) on ``vehicle_model`` (seeded by ``seed``); ``accel_ff``: the acceleration
    feed-forward reaches the model as the live run sends it (auto: FEED_FORWARD), always (on)
    or never (off); ``velocity_lag_s``: the law's velocity lag where longer than the mission's
    (None: as the live run plans for the model's autopilot, VELOCITY_LAG_S)."""
    if vehicle_model not in MODELS:
        raise ValueError(f"vehicle model: expected one of {', '.join(MODELS)}, got {vehicle_model!r}")
    given = plan if plan is not None else plan_from_mission(mission, apf_method)
    lag_s = VELOCITY_LAG_S.get(vehicle_model, 0.0) if velocity_lag_s is None else velocity_lag_s
    plan = with_velocity_lag(given, lag_s)  # as the live run plans for the model's autopilot
    dt = mission.time_step_s
    substeps = max(1, math.ceil(dt / physics_dt_s - 1e-9))
    sub_dt = dt / substeps
    n_ticks = math.ceil(mission.duration_s / dt - 1e-9)
    recorder = recorder_for(plan, tuple(g.name for g in mission.groups))
    pos0, vel0 = initial_airborne_state(mission)
    feed_forward = FEED_FORWARD.get(vehicle_model, True) if accel_ff == "auto" else accel_ff == "on"
    tracked = tracks(vehicle_model, tracking)
    fence = mission.geofence
    route_wps = tuple(g.waypoints_m for g in mission.groups)
    routes = waypoints.route_points(plan, route_wps) if any(route_wps) else []
    compiled = vehicle_model == "ideal" and controller is None and not tracked and fence is None and not routes
    if compiled and feed_forward and kernels.AVAILABLE:  # the compiled flight's model takes the feed-forward
        end_reason, wall_s = _fly_compiled(mission, plan, recorder, pos0, vel0, n_ticks, substeps)
        return OfflineResult(recorder.trajectory(), plan, end_reason, wall_s)
    fleet = FleetModel(vehicle_model, pos0, vel0, mission.limits, seed=seed, dt_s=sub_dt)
    sigma = np.full(plan.n, float(axis_sigma_m(fleet.horizontal_accuracy_m())))  # what the model's vehicles report
    control = controller if controller is not None else formation_controller(vel0, tracked, given.limits, fence)
    truth = [] if vehicle_model != "ideal" else None
    tracker = hold.HoldTracker()
    flown = np.ones(plan.n, dtype=bool)
    breaches: list[dict] = []
    route_index = np.zeros(len(routes), dtype=int)
    route_leaders = waypoints.leader_rows(plan)
    steered = waypoints.steered_plan(plan, routes, route_index) if routes else plan
    end_reason = "duration"
    start = time.perf_counter()
    for k, t in enumerate(tick_times(mission, n_ticks).tolist()):
        pos, vel = fleet.reported()
        if routes:  # as the live loop: each leader on to its next waypoint (the hold is judged at the goal)
            index = waypoints.advance(routes, route_index, pos[route_leaders, :2], plan.leader.waypoint_radius_m)
            if (index != route_index).any():
                route_index, steered = index, waypoints.steered_plan(plan, routes, index)
        vel_cmd, acc_cmd = control(steered, pos, vel, dt, sigma)
        if fence is not None:  # as the live loop: no setpoint leads out; one found outside brakes and holds
            out = flown & (geofence.clearance_m(fence, pos) < 0.0)
            for i in np.flatnonzero(out):
                where = [round(float(x), 2) for x in pos[i]]
                breaches.append({"vehicle": plan.names[i], "t_s": round(t, 3), "position_m": where, "action": "brake"})
            flown &= ~out
            if controller is not None:  # the core's law is fenced inside formation_controller
                vel_cmd, acc_cmd = geofence.limit_to_fence(fence, pos, vel_cmd, acc_cmd, plan.limits)
            vel_cmd[~flown], acc_cmd[~flown] = 0.0, 0.0
        recorder.add(t, pos, vel, vel_cmd)
        if truth is not None:
            truth.append(fleet.pos_enu_m.copy())
        tracker = hold.update(tracker, plan, mission.hold, mission.leader.goal_tolerance_m, t, pos, vel, flown)
        if tracker.held(t, mission.hold_s):
            end_reason = "hold"
            break
        if k == n_ticks:
            break
        if not feed_forward:
            acc_cmd = np.zeros_like(acc_cmd)
        for _ in range(substeps):
            fleet.step(vel_cmd, acc_cmd, sub_dt)
    wall_s = time.perf_counter() - start
    true_pos = None if truth is None else np.stack(truth)
    return OfflineResult(recorder.trajectory(), plan, end_reason, wall_s, true_pos, tuple(breaches))


def tick_times(mission: Mission, n_ticks: int) -> np.ndarray:
    """The times (n_ticks + 1,) of the ticks of :func:`run_offline` (k dt rounded to the ns)."""
    return np.array([round(k * mission.time_step_s, 9) for k in range(n_ticks + 1)])


def _fly_compiled(
    mission: Mission,
    plan: FormationPlan,
    recorder: TrajectoryRecorder,
    pos0: np.ndarray,
    vel0: np.ndarray,
    n_ticks: int,
    substeps: int,
) -> tuple[str, float]:
    """The loop of :func:`run_offline` for the ideal model and the core's law, compiled
    (formation.kernels.step.IdealFlight): a spool buffer's worth of ticks a call. Returns the
    end reason and the wall-clock time."""
    t = tick_times(mission, n_ticks)
    alpha = hold.filter_gains(t, mission.hold)  # as hold.update takes them
    start = time.perf_counter()
    flight = law.IdealFlight(
        kernel_plan(plan), pos0, vel0, t, alpha, mission.hold, mission.leader.goal_tolerance_m, mission.hold_s,
        mission.time_step_s, substeps, mission.limits,
    )  # fmt: skip
    chunk = max(1, SPOOL_BUFFER_BYTES // (8 * (1 + 9 * plan.n)))
    held = False
    while not held and flight.next_tick < len(t):
        first = flight.next_tick
        pos, vel, cmd, held = flight.fly(chunk)
        recorder.extend(t[first : flight.next_tick], pos, vel, cmd)
    return ("hold" if held else "duration"), time.perf_counter() - start

"""Into the formation phase: a ground start's take-off, or an airborne start's join.

Ground start: preflight (ground heights, readiness, ids settled, clocks), the take-off modes,
arming (each vehicle takes off as soon as it is armed), then the climb to the group altitudes.
Airborne start: the clocks are guarded while flying, and the vehicles not in OFFBOARD switch to it.
"""

from __future__ import annotations

from functools import partial

from companion.live import messages, phases
from companion.live.autopilots import Mode
from companion.live.errors import NotReadyError
from companion.live.events import EventLog
from companion.live.flight import CLIMB, HOVER, ControlLoop
from companion.live.options import LiveOptions
from companion.live.phases import Crew
from companion.live.router import IDENTITY_SETTLE_S
from companion.live.runtime import Runtime
from companion.live.vehicle_state import VehicleState
from formation.mission import Mission
from formation.plan import FormationPlan
from mavlink_wire.mavlink_enums import AUTOPILOT_COMPID


def take_off(
    rt: Runtime,
    crew: Crew,
    loop: ControlLoop,
    plan: FormationPlan,
    mission: Mission,
    opt: LiveOptions,
    events: EventLog,
) -> None:
    """Ground start: readiness, mode, arm (each vehicle takes off as soon as it is armed), climb."""
    _preflight(rt, crew, plan, mission, opt, events)
    by_command = _takeoff_modes(rt, crew, loop, events)
    takeoffs: list = []
    phases.arm_all(
        rt,
        crew.commanded,
        opt.ready_timeout_s,
        opt.arm_retry_s,
        partial(_launch, rt, crew, loop, plan, mission, events, takeoffs),
    )
    rt.wait_until(lambda: all(p.done for p in takeoffs), 30.0, wall=True)
    for p in takeoffs:
        if p.error is not None:
            raise p.error
    events.phase = "takeoff"
    if len(by_command) < len(crew.commanded) and loop.mode != CLIMB:
        loop.set_mode(CLIMB)
    _climb(rt, crew, plan, mission, opt.altitude_tolerance_m)
    loop.excluded = set()


def join_airborne(rt: Runtime, crew: Crew, loop: ControlLoop, events: EventLog) -> None:
    """Airborne start: guard the clocks, then switch the commanded vehicles not in OFFBOARD to it."""
    _clock_guard(rt, crew.vehicles)
    events.phase = "mode"
    phases.check_airborne(crew)
    todo = [v for v in crew.commanded if not crew.ap(v).is_mode(v.custom_mode, Mode.OFFBOARD)]
    if todo:
        events.log("switching to " + ", ".join(f"{v.name} {crew.ap(v).wanted_name(Mode.OFFBOARD)}" for v in todo))
        _offboard_prestream(rt, crew, loop, todo)


def _clock_guard(rt: Runtime, vehicles: list[VehicleState]) -> None:
    """Airborne: the clocks are judged as soon as they have been heard long enough, without
    waiting (phases.check_clocks); a fast one then ends the run (exit 3, a safe stop)."""

    def guard() -> None:
        if phases.check_clocks(rt, vehicles):
            rt.jobs.remove(guard)

    rt.jobs.append(guard)


def _offboard_prestream(rt: Runtime, crew: Crew, loop: ControlLoop, vehicles: list[VehicleState]) -> None:
    """PX4 takes OFFBOARD only once setpoints stream: stream zero velocity first."""
    wait_s = max((crew.ap(v).setpoints_before_offboard_s for v in vehicles), default=0.0)
    if wait_s > 0:
        loop.set_mode(HOVER)
        if loop not in rt.jobs:
            rt.jobs.append(loop)
        rt.wait_until(lambda: False, wait_s)
    phases.set_modes(rt, vehicles, crew, Mode.OFFBOARD)


def _preflight(
    rt: Runtime, crew: Crew, plan: FormationPlan, mission: Mission, opt: LiveOptions, events: EventLog
) -> None:
    events.phase = "preflight"
    phases.check_ground_heights(crew, plan.altitude_m, mission.origin.alt_m, events.log)
    if not phases.wait_ready(rt, crew, opt.ready_timeout_s, events.log):
        events.log("readiness not reported in time; trying to arm anyway")
    rt.wait_until(lambda: not rt.router.strict, IDENTITY_SETTLE_S + 1.0, wall=True)  # ids settled before arming
    phases.check_clocks(rt, crew.vehicles, opt.position_timeout_s)  # before arming: a fast clock is refused


def _takeoff_modes(rt: Runtime, crew: Crew, loop: ControlLoop, events: EventLog) -> list[VehicleState]:
    """GUIDED / OFFBOARD before arming; returns the vehicles that take off by NAV_TAKEOFF."""
    events.phase = "mode"
    by_command = [v for v in crew.commanded if crew.ap(v).takeoff_by_command]
    by_setpoint = [v for v in crew.commanded if not crew.ap(v).takeoff_by_command]
    loop.excluded = {v.name for v in by_command}  # a velocity setpoint would cancel NAV_TAKEOFF
    if by_setpoint:
        _offboard_prestream(rt, crew, loop, by_setpoint)
    if by_command:
        phases.set_modes(rt, by_command, crew, Mode.OFFBOARD)
    events.phase = "arm"
    return by_command


def _launch(
    rt: Runtime,
    crew: Crew,
    loop: ControlLoop,
    plan: FormationPlan,
    mission: Mission,
    events: EventLog,
    takeoffs: list,
    v: VehicleState,
) -> None:
    """Take off at once once armed (ArduPilot disarms an idle armed copter after 10 s)."""
    ap = crew.ap(v)
    if ap.takeoff_by_command:
        alt = phases.takeoff_altitude_m(v, ap, plan.altitude_m[v.index], mission.origin.alt_m)
        events.log(f"{v.name}: armed, take-off to {alt:.1f} m")
        takeoffs.append(rt.commands.submit(v, messages.takeoff(v.sysid, AUTOPILOT_COMPID, alt), "take-off"))
    else:
        events.log(f"{v.name}: armed, climbing")
        loop.set_mode(CLIMB)


def _climb(rt: Runtime, crew: Crew, plan: FormationPlan, mission: Mission, tolerance_m: float) -> None:
    """Wait (mission time) until every commanded vehicle is at its group altitude."""
    timeout = float(plan.altitude_m.max()) / mission.limits.max_climb_m_s * 3.0 + 30.0
    seen_armed: set[str] = set()
    if not rt.wait_until(partial(_at_altitude, crew, plan, tolerance_m, seen_armed), timeout):
        low = ", ".join(f"{v.name} at {v.pos_enu_m[2]:.1f} m" for v in crew.commanded)
        raise NotReadyError(f"take-off not done within {timeout:.0f} s: {low}")


def _at_altitude(crew: Crew, plan: FormationPlan, tolerance_m: float, seen_armed: set[str]) -> bool:
    """Every commanded vehicle within the tolerance of its altitude; a vehicle that
    disarms during the climb (after it was seen armed) is an error."""
    for v in crew.commanded:
        if v.armed:
            seen_armed.add(v.name)
        elif v.name in seen_armed:
            raise NotReadyError(
                f"vehicle {v.name} disarmed during take-off" + (f": {v.last_text()}" if v.statustext else "")
            )
    return all(abs(v.pos_enu_m[2] - plan.altitude_m[v.index]) <= tolerance_m for v in crew.commanded)

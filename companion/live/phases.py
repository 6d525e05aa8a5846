"""The phases of a live run before and after formation flight, on a :class:`Runtime`.

connect -> request_streams -> wait_positions -> (ground start) wait_ready, arm and
take off | (airborne start) check_airborne -> [formation flight: flight.py] -> finish
(hold or land, disarm). ``safe_stop`` brings every vehicle heard to a safe state
(brake/hold or land in the air, disarm on the ground) and never raises.
Mission-time time-outs follow the vehicles' clocks (a sped-up simulator is waited
for in its own time) and are bounded in wall time (Runtime.wait_until); ack and
heartbeat time-outs are wall seconds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from companion.live import messages
from companion.live.autopilots import Autopilot, Mode, for_heartbeat
from companion.live.clock import FAST_SPAN_S
from companion.live.errors import CommandError, HeartbeatTimeout, NotReadyError
from companion.live.events import LISTED, short_list
from companion.live.runtime import Runtime, check_unexpected
from companion.live.vehicle_state import VehicleState
from formation.geofence import Geofence, clearance_m
from mavlink_wire.mavlink_enums import AUTOPILOT_COMPID, DataStream, LandedState, MavAutopilot, MsgId

# message -> interval (s); GLOBAL_POSITION_INT's comes from the control period. Status at 1 Hz,
# as the heartbeat: readiness and the landed state need no more, and a fleet's links carry positions first
STREAMS_S = {
    MsgId.SYS_STATUS: 1.0,
    MsgId.GPS_RAW_INT: 1.0,
    MsgId.EXTENDED_SYS_STATE: 1.0,
    MsgId.HOME_POSITION: 2.0,
}
ARDUPILOT_ONLY_STREAMS_S = {MsgId.EKF_STATUS_REPORT: 1.0}
PREARM_STREAMS = (MsgId.SYS_STATUS, MsgId.GPS_RAW_INT, MsgId.EKF_STATUS_REPORT, MsgId.HOME_POSITION)
AIRBORNE_PREARM_S = 5.0  # an airborne start never arms: the pre-arm status is only shown, at this interval
# PX4 streams these at 10 Hz and more by default: 1 Hz keeps the tlog useful and the link light
PX4_ONLY_STREAMS_S = {MsgId.ATTITUDE: 1.0, MsgId.LOCAL_POSITION_NED: 1.0, MsgId.VFR_HUD: 1.0}


@dataclass
class Crew:
    """The vehicles of a run and what the companion may do with each.

    commanded: vehicles the companion commands (all but ``leader: autopilot`` leaders);
    autopilot_of: strategy per vehicle name (learned from its heartbeat)."""

    vehicles: list[VehicleState]
    commanded: list[VehicleState]
    autopilot_of: dict[str, Autopilot]

    def ap(self, v: VehicleState) -> Autopilot:
        return self.autopilot_of[v.name]


def connect(rt: Runtime, vehicles: list[VehicleState], timeout_s: float) -> dict[str, Autopilot]:
    """Wait (wall seconds) for every vehicle's heartbeat and learn its autopilot."""
    ok = rt.wait_until(lambda: all(v.heartbeats > 0 for v in vehicles), timeout_s, wall=True)
    if not ok:
        missing = [v for v in vehicles if v.heartbeats == 0]
        names = short_list(
            f"{v.name} (sysid {v.sysid}{rt.router.on_network(v.network)}) on {rt.urls[v.name]}" for v in missing
        )
        raise HeartbeatTimeout(f"no heartbeat from {names} within {timeout_s:g} s{check_unexpected(rt)}")
    out = {}
    alike: dict[str, list[str]] = {}  # a fleet: one line per kind of vehicle, not one per vehicle
    for v in vehicles:
        ap = for_heartbeat(v.autopilot)
        if ap is None:
            raise HeartbeatTimeout(
                f"vehicle {v.name} (sysid {v.sysid}) reports autopilot {v.autopilot}: "
                f"only ArduPilot ({int(MavAutopilot.ARDUPILOTMEGA)}) and PX4 "
                f"({int(MavAutopilot.PX4)}) are supported"
            )
        out[v.name] = ap
        state = f"{ap.name}, mode {ap.mode_name(v.custom_mode)}, {'armed' if v.armed else 'disarmed'}"
        if len(vehicles) <= LISTED:
            rt.events.log(
                f"{v.name}: sysid {v.sysid}{rt.router.on_network(v.network)}, {state}, on {rt.link_of(v).url}"
            )
        else:
            alike.setdefault(state, []).append(f"{v.name} ({v.sysid}{rt.router.on_network(v.network)})")
    for state, names in alike.items():
        rt.events.log(f"{len(names)} vehicles {state}: {short_list(names)}")
    return out


def request_streams(rt: Runtime, crew: Crew, position_interval_s: float, airborne: bool = False) -> None:
    """SET_MESSAGE_INTERVAL for what the companion reads (``airborne``: the pre-arm status
    slower); REQUEST_DATA_STREAM as the fallback when an ArduPilot refuses or ignores the
    position interval."""
    items = []
    for v in crew.vehicles:
        streams = {MsgId.GLOBAL_POSITION_INT: position_interval_s, **STREAMS_S}
        streams.update(ARDUPILOT_ONLY_STREAMS_S if crew.ap(v).name == "ArduPilot" else PX4_ONLY_STREAMS_S)
        if airborne:
            streams.update({m: AIRBORNE_PREARM_S for m in PREARM_STREAMS if m in streams})
        for msg_id, interval in streams.items():
            items.append(
                (
                    v,
                    messages.set_message_interval(v.sysid, AUTOPILOT_COMPID, int(msg_id), interval),
                    f"SET_MESSAGE_INTERVAL {msg_id.name}",
                )
            )
    results = rt.run_commands(items, raise_errors=False)
    for p in results:
        if p.error is None:
            continue
        position = p.message.fields["param1"] == MsgId.GLOBAL_POSITION_INT
        if position and crew.ap(p.vehicle).name == "ArduPilot":
            rt.events.log(f"{p.error}; falling back to REQUEST_DATA_STREAM")
            rate = max(1, round(1.0 / position_interval_s))
            for stream, hz in ((DataStream.POSITION, rate), (DataStream.EXTENDED_STATUS, 2), (DataStream.EXTRA3, 2)):
                rt.send_to(p.vehicle, messages.request_data_stream(p.vehicle.sysid, AUTOPILOT_COMPID, stream, hz))
        elif position:
            raise p.error
        else:
            rt.events.log(f"{p.error} (ignored)")


def wait_positions(rt: Runtime, vehicles: list[VehicleState], timeout_s: float) -> None:
    """Wait (wall seconds) until every vehicle has sent a position."""
    if not rt.wait_until(lambda: all(v.positions > 0 for v in vehicles), timeout_s, wall=True):
        missing = ", ".join(v.name for v in vehicles if v.positions == 0)
        raise NotReadyError(f"no position (GLOBAL_POSITION_INT) from {missing} within {timeout_s:g} s")


def check_first_fixes(vehicles: list[VehicleState], fence: Geofence | None) -> None:
    """Refuse, before flight, a vehicle whose first fix lies outside the geofence by more than its
    ``first_fix_margin_m`` (horizontally: on the ground a vehicle is below any altitude band): the
    absolute plausibility bound of a position, which relative checks alone cannot give."""
    if fence is None:
        return
    pos = np.array([v.pos_enu_m[:2] for v in vehicles], dtype=float)
    clear = clearance_m(fence, pos)
    for v, c, p in zip(vehicles, clear, pos):
        if c < -fence.first_fix_margin_m:
            raise NotReadyError(
                f"vehicle {v.name}'s first fix ({p[0]:.0f}, {p[1]:.0f}) m is {-c:.0f} m outside the geofence, "
                f"beyond geofence.first_fix_margin_m ({fence.first_fix_margin_m:g} m): refused"
            )


def check_clocks(rt: Runtime, vehicles: list[VehicleState], timeout_s: float = 0.0) -> bool:
    """Refuse a vehicle whose clock runs too fast for the clock rate the run was given
    (clock.fast_vehicles: a sped-up SITL without its --clock-rate, or a forger), once every
    vehicle has been heard over FAST_SPAN_S: True when judged. ``timeout_s``: wait (wall) that
    long at most for it (before arming); 0: judge only if it can be now (a job of an airborne
    start, which must not wait: its flight is under way)."""
    clock = rt.clock

    def heard_long_enough() -> bool:
        return min(clock.clock_spans().values(), default=0.0) >= FAST_SPAN_S

    if timeout_s > 0:
        rt.wait_until(heard_long_enough, timeout_s, wall=True)
    if not heard_long_enough():
        return False
    fast = clock.fast_vehicles()
    if fast:
        v = next(v for v in vehicles if v.key in fast)
        raise NotReadyError(
            f"vehicle {v.name}'s clock runs {fast[v.key]:.1f}x the wall clock; --clock-rate "
            f"{clock.expected_rate:g} allows at most {clock.max_rate:g}x (give a sped-up SITL's speed-up)"
        )
    return True


def wait_ready(rt: Runtime, crew: Crew, timeout_s: float, report: Callable[[str], None]) -> bool:
    """Wait (mission seconds) until every commanded vehicle reports ready to arm; False
    on time-out (arming is still tried: some autopilots do not report readiness)."""
    last_report = [-1e9]

    def ready() -> bool:
        waiting = [v for v in crew.commanded if not v.ready_to_arm()]
        now = rt.clock.now()
        if waiting and now - last_report[0] >= 5.0:
            last_report[0] = now
            report("waiting for " + "; ".join(f"{v.name}: {v.not_ready_reason()}" for v in waiting))
        return not waiting

    return rt.wait_until(ready, timeout_s)


def set_modes(rt: Runtime, vehicles: list[VehicleState], crew: Crew, mode: Mode, *, raise_errors: bool = True):
    """Switch every vehicle to ``mode``. A refusal raises at once; a command never
    acknowledged (its acks lost on a lossy link, or the autopilot's own failsafe already
    switching it) counts as done when the vehicle's heartbeat shows the mode within 3 s;
    the heartbeat must show it in every case (``raise_errors``)."""
    items = [(v, crew.ap(v).set_mode(v.sysid, mode), f"mode {crew.ap(v).wanted_name(mode)}") for v in vehicles]
    pending = rt.run_commands(items, raise_errors=False)
    if not raise_errors:
        return pending
    for p in pending:
        if p.error is not None and p.error.result != "TIMEOUT":
            raise p.error
    ok = rt.wait_until(lambda: all(crew.ap(v).is_mode(v.custom_mode, mode) for v in vehicles), 3.0, wall=True)
    for p in pending:
        if p.error is not None:
            if not crew.ap(p.vehicle).is_mode(p.vehicle.custom_mode, mode):
                raise p.error
            rt.events.log(f"{p.error}; its heartbeat shows the mode: taken as done")
    if not ok:
        bad = [v for v in vehicles if not crew.ap(v).is_mode(v.custom_mode, mode)]
        v = bad[0]
        raise CommandError(
            v.name,
            f"mode {crew.ap(v).wanted_name(mode)}",
            "NOT APPLIED",
            f"heartbeat still shows {crew.ap(v).mode_name(v.custom_mode)}",
        )
    return pending


def arm_all(
    rt: Runtime,
    vehicles: list[VehicleState],
    timeout_s: float,
    retry_s: float,
    on_armed: Callable[[VehicleState], None],
) -> None:
    """Arm every vehicle, retrying refusals every ``retry_s`` mission seconds until
    ``timeout_s``; ``on_armed(v)`` runs as soon as each one is armed (take off promptly)."""
    expired = rt.expiry(timeout_s - retry_s)  # a retry must fit before the time-out
    todo = list(vehicles)
    while todo:
        pending = {v.name: rt.commands.submit(v, messages.arm(v.sysid), "arm") for v in todo}
        rt.wait_until(lambda: all(p.done for p in pending.values()), 30.0, wall=True)  # noqa: B023 - called here
        failed = []
        for v in todo:
            p = pending[v.name]
            if p.ok:
                on_armed(v)
            else:
                failed.append((v, p.error))
        todo = [v for v, _ in failed]
        if not todo:
            return
        retryable = all(
            e is not None and e.result in ("TEMPORARILY_REJECTED", "FAILED", "DENIED", "TIMEOUT") for _, e in failed
        )
        if expired() or not retryable:
            raise failed[0][1]
        rt.events.log("arming refused, retrying: " + "; ".join(str(e) for _, e in failed))
        rt.wait_until(lambda: False, retry_s)


def takeoff_altitude_m(v: VehicleState, ap: Autopilot, altitude_m: float, origin_alt_m: float) -> float:
    """NAV_TAKEOFF param7 for a group altitude (metres above the mission origin)."""
    target_amsl = origin_alt_m + altitude_m
    if ap.takeoff_alt_amsl:
        return target_amsl
    home = v.home_alt_amsl_m if v.home_alt_amsl_m is not None else origin_alt_m
    return max(1.0, target_amsl - home)


def check_ground_heights(
    crew: Crew, altitude_m, origin_alt_m: float, log: Callable[[str], None], min_clearance_m: float = 2.0
) -> None:
    """Refuse a take-off whose group altitude (metres above the mission origin) would put a
    vehicle less than ``min_clearance_m`` above its own home: origin.alt_m is probably not
    the site's ground altitude AMSL."""
    for v in crew.commanded:
        if v.home_alt_amsl_m is None:
            continue
        ground_m = v.home_alt_amsl_m - origin_alt_m
        if altitude_m[v.index] - ground_m < min_clearance_m:
            raise NotReadyError(
                f"vehicle {v.name}: its home is {ground_m:.1f} m above the mission origin, so the "
                f"group altitude {altitude_m[v.index]:g} m is only "
                f"{altitude_m[v.index] - ground_m:.1f} m above it; set origin.alt_m to the "
                f"site's ground altitude AMSL"
            )
        if abs(ground_m) > 5.0:
            log(f"{v.name}: home {ground_m:+.1f} m from the mission origin's altitude")


def check_airborne(crew: Crew) -> None:
    bad = [v for v in crew.commanded if not (v.armed and v.in_air)]
    if bad:
        names = ", ".join(
            f"{v.name} ({'armed' if v.armed else 'disarmed'}, {v.relative_alt_m:.1f} m above home)" for v in bad
        )
        raise NotReadyError(f"mission start is 'airborne' but {names} not flying; use start: ground")


def finish(rt: Runtime, crew: Crew, end: str, land_timeout_s: float) -> None:
    """End of the mission: hold where they are, or land and disarm."""
    if end == "hold":
        set_modes(rt, crew.commanded, crew, Mode.HOLD)
        return
    land(rt, crew, crew.commanded, land_timeout_s)


def land(rt: Runtime, crew: Crew, vehicles: list[VehicleState], timeout_s: float) -> None:
    airborne = [v for v in vehicles if v.armed]
    for v in airborne:
        v.landing = True  # from now on no safe stop sends it anything but LAND (safe_stop)
    rt.run_commands([(v, messages.land(v.sysid), "land") for v in airborne])
    if not rt.wait_until(
        lambda: all(not v.armed or v.landed_state == LandedState.ON_GROUND for v in airborne), timeout_s
    ):
        names = ", ".join(v.name for v in airborne if v.armed)
        raise NotReadyError(f"{names} still airborne {timeout_s:g} s after the land command")
    still = [v for v in airborne if v.armed]
    if still:
        rt.run_commands([(v, messages.arm(v.sysid, armed=False), "disarm") for v in still])


def safe_stop(
    rt: Runtime,
    crew: Crew | None,
    vehicles: list[VehicleState],
    policy: str,
    log: Callable[[str], None],
    timeout_s: float = 4.0,
) -> None:
    """Brake-and-hold (or land, ``policy`` "land") every airborne vehicle heard (the
    autopilot-led leaders too), disarm armed ones on the ground. A vehicle already sent LAND
    (or RTL: the fence's action) is sent that again, never BRAKE: over a slow link the two
    would arrive in that order and leave it braking in the air (outside the fence). Commands
    still in flight (mode, arm, take-off retries) are cancelled first. Best effort, bounded,
    never raises."""
    rt.jobs.clear()
    rt.abort_armed = False
    rt.commands.cancel_all("safe stop")
    try:  # a fresh look first: heartbeats lag behind acks
        rt.wait_until(lambda: False, 0.3, wall=True)
    except Exception:
        pass
    items = []
    for v in vehicles:
        ap = for_heartbeat(v.autopilot) if v.heartbeats else None
        if ap is None:  # never heard, or not a supported autopilot: nothing to command
            continue
        if v.armed and (v.in_air or v.landed_state != LandedState.ON_GROUND):
            if policy == "land" or v.landing:
                items.append((v, messages.land(v.sysid), "land"))
            elif v.returning:
                items.append((v, ap.set_mode(v.sysid, Mode.RTL), f"mode {ap.wanted_name(Mode.RTL)}"))
            else:
                items.append((v, ap.set_mode(v.sysid, Mode.BRAKE), f"mode {ap.wanted_name(Mode.BRAKE)}"))
        elif v.armed:
            items.append((v, messages.arm(v.sysid, armed=False), "disarm"))
    if not items:
        return
    if len(items) <= LISTED:
        log("safe stop: " + ", ".join(f"{v.name} {what}" for v, _, what in items))
    else:  # a fleet: one list per command
        by_what: dict[str, list[str]] = {}
        for v, _, what in items:
            by_what.setdefault(what, []).append(v.name)
        log("safe stop: " + "; ".join(f"{what} for {short_list(names)}" for what, names in by_what.items()))
    try:
        pending = [rt.commands.submit(v, msg, what, 0.5, 3) for v, msg, what in items]
        rt.wait_until(lambda: all(p.done for p in pending), timeout_s, wall=True)
        for p in pending:
            if not p.ok:
                log(f"safe stop: {p.error or f'{p.vehicle.name}: no answer to {p.what}'}")
    except Exception as exc:  # the stop must never raise over the original error
        log(f"safe stop interrupted: {type(exc).__name__}: {exc}")


__all__ = [
    "Crew",
    "connect",
    "request_streams",
    "wait_positions",
    "wait_ready",
    "set_modes",
    "arm_all",
    "takeoff_altitude_m",
    "check_airborne",
    "finish",
    "land",
    "safe_stop",
    "NotReadyError",
]

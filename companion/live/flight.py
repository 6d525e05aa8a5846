"""The control tick: fresh setpoints for every commanded vehicle, once per control period.

Pacing is in mission time (the vehicles' own clocks): tick k at t0 + k dt fires once
every vehicle with fresh telemetry has reported a sample at or after that time, or the
mission clock is half a period past it (late or lost telemetry never stops the loop).
A tick that fell more than a period behind is skipped, not run twice. Nothing is
resent between ticks: if the companion stalls, the autopilot's own setpoint
time-out acts (ArduPilot GUID_TIMEOUT, PX4 COM_OF_LOSS_T).

Telemetry-loss policy: a vehicle whose last position sample is older than
``stale_s`` is inactive in control_step: its setpoints ramp down to a stop at the
acceleration limit (in case it still hears us), the others avoid it where it is if our
setpoints do not reach it either (flown on at the setpoint it was sent when last heard,
for its autopilot's setpoint time-out, then braked), and it leaves the consensus graph
(followers cut off by it are pinned to their leader). After ``release_s`` of staleness
it is sent BRAKE/HOLD and released: it gets no more setpoints, even if it comes back (BRAKE is repeated when it is heard
again, in case it missed the first). Released followers do not count in the
hold-at-goal condition (runner.py). A vehicle never heard has an unknown (NaN) state,
which control_step leaves out of every pair.
A vehicle that leaves GUIDED/OFFBOARD by itself (pilot, failsafe) is released too.

Tracking (formation.tracking): the formation setpoints of the vehicles it is on for
(``tracking`` "auto": those whose autopilot strategy says its velocity loop needs it,
Autopilot.boost_velocity_loop: PX4; "on": all; "off": none) go through its boost of the
autopilot's velocity loop; what is recorded is what was sent.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from companion.live import messages
from companion.live.autopilots import Mode
from companion.live.phases import Crew
from companion.live.runtime import Runtime
from companion.live.timing import PhaseTiming
from companion.live.vehicle_state import VehicleState, positions_enu, velocities_enu
from formation import waypoints
from formation.control import ALTITUDE_GAIN_1_S, ControlState, axis_sigma_m, control_step, initial_state, limited_step
from formation.frames import enu_to_ned
from formation.geofence import Geofence, clearance_m, limit_to_fence
from formation.plan import FormationPlan, with_velocity_lag
from formation.tracking import TrackingState, initial_tracking, track
from formation.vehicle_model import dead_reckoned, limit_velocity
from mavlink_wire.mavlink_enums import AUTOPILOT_COMPID

HOVER, CLIMB, FORMATION = "hover", "climb", "formation"
MAX_BRAKE_TRIES = 3


ACCEL_FF_CHOICES = ("auto", "on", "off")  # --accel-ff: per autopilot (Autopilot.accel_feed_forward), all, none


class TickPacer:
    """Tick times t0 + k dt on the mission clock; see the module docstring."""

    def __init__(self, dt_s: float) -> None:
        self.dt_s = dt_s
        self.next_t: float | None = None
        self.skipped = 0

    def due(self, now_s: float, sample_times_s: Sequence[float] | np.ndarray) -> float | None:
        """The tick time if a tick is due now (``sample_times_s``: of the fresh vehicles), else None."""
        if self.next_t is None:
            self.next_t = now_s
        t = self.next_t
        samples = np.asarray(sample_times_s, dtype=float)
        fresh = samples.size > 0 and bool(samples.min() >= t - 1e-6)  # none fresh: by the clock
        if not (fresh or now_s >= t + 0.5 * self.dt_s):
            return None
        self.next_t = t + self.dt_s
        behind = now_s - self.next_t
        if behind > self.dt_s:
            skip = math.floor(behind / self.dt_s + 1e-9)
            self.skipped += skip
            self.next_t += skip * self.dt_s
        return t


@dataclass
class FlightStats:
    ticks: int = 0
    non_finite: int = 0  # ticks with a non-finite command (never sent: ramped to a stop instead)


class ControlLoop:
    """The control job registered with the runtime during flight phases.

    mode: HOVER (zero velocity: the stream PX4 needs before OFFBOARD), CLIMB (vertical
    only, to the group altitude: PX4 take-off) or FORMATION (control_step)."""

    def __init__(
        self,
        rt: Runtime,
        crew: Crew,
        plan: FormationPlan,
        dt_s: float,
        *,
        stale_s: float = 1.0,
        release_s: float = 3.0,
        accel_ff: str = "auto",
        velocity_lag_s: float | None = None,
        tracking: str = "auto",
        on_tick: Callable[[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray], None] | None = None,
        log: Callable[[str], None] = lambda s: None,
        timing: PhaseTiming | None = None,
        fence: Geofence | None = None,
        waypoints_m: tuple[tuple[tuple[float, float], ...], ...] = (),
    ) -> None:
        self.rt, self.crew, self.plan, self.dt_s = rt, crew, plan, dt_s
        self.fence = fence
        self.waypoints_m = waypoints_m if any(waypoints_m) else ()  # per group, before its goal (formation.waypoints)
        self._routes: list[np.ndarray] = []
        self._route_index = np.zeros(0, dtype=int)
        self._base_law_plan = plan
        self.fence_breaches: list[dict] = []  # each vehicle found outside the fence: when, where, what it was sent to
        self._fenced_out: set[str] = set()
        self._late_names: set[str] = set()  # vehicles whose link delay is over the bound (_late)
        self.law_plan = plan  # what control_step flies: the plan with the autopilots' velocity lag (_law_plan)
        self.plan_origin = crew.vehicles[0].origin if crew.vehicles else None
        self.stale_s, self.release_s, self.accel_ff = stale_s, release_s, accel_ff
        self.velocity_lag_s = velocity_lag_s
        self.tracking = tracking
        self.tracker: TrackingState | None = None
        self._tracked = np.zeros(plan.n, dtype=bool)
        self._feed_forward = np.zeros(plan.n, dtype=bool)  # whose setpoints carry the acceleration (Autopilot)
        self.on_tick, self.log, self.timing = on_tick, log, timing
        self.pacer = TickPacer(dt_s)
        self.mode = HOVER
        self.state: ControlState | None = None
        self.commanded = {v.name for v in crew.commanded}
        self.released: set[str] = set()
        self.release_why: dict[str, tuple[float, str]] = {}  # name -> (mission time, why)
        self.excluded: set[str] = set()  # get no setpoints for now (ArduPilot during NAV_TAKEOFF)
        self.guard_modes = False  # release vehicles that leave the offboard mode (set once it is confirmed)
        self._stale_since: dict[str, float] = {}
        self._brake_wanted: dict[str, object] = {}
        self._brake_mode: dict[str, Mode] = {}  # what each released vehicle is sent to (BRAKE; the fence's action)
        self._brake_tries: dict[str, int] = {}
        self._left_mode_since: dict[str, float] = {}
        self._mode_ok: list[tuple[int, int] | None] = [None] * len(crew.commanded)  # the modes each last passed with
        self.stats = FlightStats()
        self.t_start: float | None = None
        self._last_cmd: np.ndarray | None = None  # ENU velocity sent at the previous tick (N, 3)
        self._record: tuple | None = None  # the formation tick's state and command, for on_tick
        self._heard_cmd = np.full((plan.n, 3), np.nan)  # ENU setpoint of the last tick each vehicle was heard at
        self._index = {v.name: i for i, v in enumerate(crew.vehicles)}
        self._commanded = np.array([v.name in self.commanded for v in crew.vehicles], dtype=bool)
        self._sample_s = np.full(plan.n, -math.inf)  # the tick's sample times (_arrays)
        self._masks_of: tuple | None = None  # the released and excluded sets the masks were built from
        self._released_mask = np.zeros(plan.n, dtype=bool)
        self._send_rows = np.zeros(0, dtype=int)  # the rows sent, their vehicles and ids (built by _masks)
        self._targets: list[VehicleState] = []
        self._target_sysids: list[int] = []

    def set_mode(self, mode: str) -> None:
        self.mode = mode
        if mode == FORMATION:
            self.state = None
            self.tracker = None
            self.t_start = None

    # ------------------------------------------------------------ state gathering

    def _sample_times(self) -> np.ndarray:
        """(N,) mission time of each vehicle's latest position sample (-inf: none yet): the
        tick's ages are taken from it (fresh, heard, dead reckoning)."""
        return np.array([-math.inf if v.t_sample_s is None else v.t_sample_s for v in self.crew.vehicles])

    def _arrays(self, now: float, sample_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities and the fresh mask at ``now`` (``sample_s``: the tick's sample times)."""
        vs = self.crew.vehicles
        pos = positions_enu(vs, self.plan_origin)
        vel = np.nan_to_num(velocities_enu(vs))  # never heard: at rest (it is out of every pair anyway)
        self._sample_s = sample_s
        return pos, vel, (now - self._sample_s <= self.stale_s) & ~self._late()

    def _late(self) -> np.ndarray:
        """The vehicles whose link delay is over the bound (link_delay.py): stale, however fresh their
        samples look (a backed-up link delivers old samples in order, and takes setpoints as late)."""
        late = self.rt.late()
        names = {self.crew.vehicles[i].name for i in np.flatnonzero(late)}
        for name in sorted(names ^ self._late_names):
            v = self.crew.vehicles[self._index[name]]
            delay = self.rt.delays.delay_s(v.key, self.rt.clock.wall(), self.rt.clock.rate)
            bound = self.rt.delays.bound_s
            if name in names:
                self.log(f"{name}: link delay {delay:.1f} s, over the {bound:g} s bound: treated as stale")
            else:
                self.log(f"{name}: link delay {delay:.2f} s, back under the {bound:g} s bound")
        self._late_names = names
        return late

    def _masks(self) -> None:
        """The released mask and the rows sent (their vehicles, their ids), rebuilt when the released or
        excluded vehicles change."""
        of = (frozenset(self.released), frozenset(self.excluded))
        if of == self._masks_of:
            return
        self._masks_of = of
        vs = self.crew.vehicles
        self._released_mask = np.array([v.name in self.released for v in vs], dtype=bool)
        excluded = np.array([v.name in self.excluded for v in vs], dtype=bool)
        self._send_rows = np.flatnonzero(self._commanded & ~self._released_mask & ~excluded)
        self._targets = [vs[i] for i in self._send_rows]
        self._target_sysids = [v.sysid for v in self._targets]

    def _update_liveness(self, fresh: np.ndarray, now: float) -> None:
        vs = self.crew.vehicles
        todo = set(np.flatnonzero(~fresh).tolist()).union(self._index[name] for name in self._stale_since)
        for i in sorted(todo):  # the stale ones and those that were: in vehicle order
            v, ok = vs[i], fresh[i]
            if v.name not in self.commanded or v.name in self.released:
                continue
            if ok:
                if v.name in self._stale_since:
                    self.log(f"{v.name}: telemetry back after {now - self._stale_since.pop(v.name):.1f} s")
                continue
            since = self._stale_since.setdefault(v.name, now)
            if since == now:
                self.log(f"{v.name}: telemetry stale ({v.sample_age_s(now):.1f} s): excluded, commanded to stop")
            if now - since >= self.release_s:
                self.release(v, f"no telemetry for {now - since:.1f} s")
        if self.guard_modes:
            self._guard_modes(now)

    def _guard_modes(self, now: float) -> None:
        """Release a commanded vehicle out of the offboard mode (or disarmed) for 1 s. The
        check is a function of (custom_mode, base_mode): a vehicle whose pair is the one it
        last passed with is not looked at again (the same verdict), so a tick visits only
        the vehicles whose mode changed and those out of it."""
        vs, ok = self.crew.commanded, self._mode_ok
        modes = [(v.custom_mode, v.base_mode) for v in vs]
        if modes == ok:  # every vehicle as it last passed: the common case
            return
        for k in [k for k, (m, o) in enumerate(zip(modes, ok)) if m != o]:
            v = vs[k]
            if v.name in self.released or v.name in self._stale_since:
                continue
            if self.crew.ap(v).is_mode(v.custom_mode, Mode.OFFBOARD) and v.armed:
                self._left_mode_since.pop(v.name, None)
                ok[k] = modes[k]
                continue
            ok[k] = None
            since = self._left_mode_since.setdefault(v.name, now)
            if now - since >= 1.0:
                what = self.crew.ap(v).mode_name(v.custom_mode) + ("" if v.armed else ", disarmed")
                self.release(
                    v, f"left {self.crew.ap(v).wanted_name(Mode.OFFBOARD)} by itself (now {what})", command=False
                )

    def release(self, v: VehicleState, why: str, command: bool = True, mode: Mode = Mode.BRAKE) -> None:
        """Take a vehicle out of the formation (it stays an obstacle for the others), sending it
        to ``mode`` (BRAKE, or the geofence's action) unless not ``command``."""
        self.released.add(v.name)
        self.release_why[v.name] = (self.rt.clock.now(), why)
        self.log(f"{v.name}: released from the formation: {why}")
        if command:
            self._brake_wanted[v.name] = None
            self._brake_mode[v.name] = mode
            self._brake(v)

    def _brake(self, v: VehicleState) -> None:
        ap, mode = self.crew.ap(v), self._brake_mode.get(v.name, Mode.BRAKE)
        self._brake_wanted[v.name] = self.rt.commands.submit(
            v, ap.set_mode(v.sysid, mode), f"mode {ap.wanted_name(mode)}", 0.5, 3
        )
        self._brake_tries[v.name] = self._brake_tries.get(v.name, 0) + 1

    def _rebrake(self, fresh: np.ndarray) -> None:
        """A vehicle released for lost telemetry may not have heard BRAKE: say it again
        once it is heard from (at most MAX_BRAKE_TRIES times)."""
        for i in sorted(self._index[name] for name in self._brake_wanted):
            v, ok = self.crew.vehicles[i], fresh[i]
            pending = self._brake_wanted[v.name]
            if not ok or self.crew.ap(v).is_mode(v.custom_mode, self._brake_mode.get(v.name, Mode.BRAKE)):
                continue
            missed = pending is None or (pending.done and not pending.ok)
            if missed and self._brake_tries.get(v.name, 0) < MAX_BRAKE_TRIES:
                mode = self._brake_mode.get(v.name, Mode.BRAKE)
                self.log(f"{v.name}: heard again after its release, commanding {mode.name} again")
                self._brake(v)

    # ------------------------------------------------------------ the tick

    def __call__(self) -> None:
        now = self.rt.clock.now()
        if self.pacer.next_t is not None and now < self.pacer.next_t - 1e-6:
            return  # the clock has not reached the samples of tick t yet: none is due (spares an O(N) look per wake-up)
        sample_s = self._sample_times()
        t = self.pacer.due(now, sample_s[now - sample_s <= self.stale_s])
        if t is None:
            return
        pos, vel, fresh = self._arrays(now, sample_s)
        self._update_liveness(fresh, now)
        self._rebrake(fresh)
        if self._last_cmd is None:  # ramp from what the vehicles do now
            self._last_cmd = limit_velocity(np.nan_to_num(vel), self.plan.limits)
        if self.mode == FORMATION:
            vel_cmd, acc_cmd = self._formation(t, pos, vel, fresh)
        else:
            vel_cmd, acc_cmd = self._simple(pos, fresh)
        vel_cmd, acc_cmd = self._finite(vel_cmd, acc_cmd)
        if self.fence is not None:
            fenced, acc_cmd = self._fenced(t, now, pos, vel, vel_cmd, acc_cmd, fresh)
            cut = (fenced != vel_cmd).any(axis=1)
            if cut.any() and self.mode == FORMATION and self.state is not None:  # the law ramps on from what was sent
                law_cmd = self.state.cmd_vel_m_s.copy()
                law_cmd[cut] = fenced[cut]
                self.state = replace(self.state, cmd_vel_m_s=law_cmd)
            vel_cmd = fenced
        vel_cmd = limit_velocity(vel_cmd, self.plan.limits)  # a guard: the core keeps the limits itself
        self._last_cmd = vel_cmd
        self._send(vel_cmd, acc_cmd, t)
        self.stats.ticks += 1
        record, self._record = self._record, None
        if record is not None:  # the setpoints are out: now the bookkeeping (trajectory, hold, timing)
            if self.timing is not None:
                self.timing.tick(time.perf_counter() - self.rt.woke_s)
            if self.on_tick is not None:
                self.on_tick(*record)

    def _fenced(
        self,
        t: float,
        now: float,
        pos: np.ndarray,
        vel: np.ndarray,
        vel_cmd: np.ndarray,
        acc_cmd: np.ndarray,
        fresh: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The setpoints cut so that none leads out of the geofence (formation.geofence, with the
        lag the law plans with); a commanded vehicle found outside it (its altitude band: in
        formation flight) is released to the fence's action (BRAKE, RTL or LAND) once, and the
        breach kept for the summary."""
        fence = self.fence
        assert fence is not None
        # the altitude band is judged in formation flight only: climbing from the ground (and landing
        # once the formation is over) a vehicle is below it, as ArduPilot's FENCE_ALT_MIN allows
        inside = clearance_m(fence, pos if self.mode == FORMATION else pos[:, :2]) >= 0.0
        for i in np.flatnonzero(fresh & ~inside & self._commanded):
            v = self.crew.vehicles[i]
            if v.name in self._fenced_out:
                continue
            self._fenced_out.add(v.name)
            mode = {"brake": Mode.BRAKE, "rtl": Mode.RTL, "land": Mode.LAND}[fence.action]
            where = [round(float(x), 2) for x in pos[i]]
            self.fence_breaches.append(
                {"vehicle": v.name, "t_s": round(t, 3), "position_m": where, "action": fence.action}
            )
            self.log(
                f"geofence breach: {v.name} at ({where[0]:.1f}, {where[1]:.1f}, {where[2]:.1f}) m, outside the fence"
            )
            v.landing, v.returning = v.landing or mode == Mode.LAND, v.returning or mode == Mode.RTL
            self.release(v, f"outside the geofence (sent to {fence.action})", mode=mode)
        # every row with a known position is cut (a stale or late one gets its braking ramp, which must
        # not lead out either), each where it is by now: its sample run on at its velocity over the
        # sample's age and half its link's round trip (what the vehicle flies before this setpoint acts)
        ages = np.clip(now - self._sample_s, 0.0, None)
        rtt = np.array([self.rt.delays.last_rtt_s(v.key) for v in self.crew.vehicles])
        ahead = pos + vel * np.where(np.isfinite(ages), ages + 0.5 * rtt, 0.0)[:, None]
        return limit_to_fence(fence, ahead, vel_cmd, acc_cmd, self.law_plan.limits)

    def _ramp(self, wanted: np.ndarray) -> np.ndarray:
        """One tick from the previous command towards ``wanted`` at the acceleration limit,
        within the speed limits (the core's own step)."""
        return limited_step(self.plan, wanted, self._last_cmd, self.dt_s)[0]

    def _simple(self, pos: np.ndarray, fresh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """HOVER: ramp to zero velocity; CLIMB: ramp to the vertical speed that takes each
        fresh vehicle to its group altitude (zero for a stale one)."""
        wanted = np.zeros((self.plan.n, 3))
        if self.mode == CLIMB:
            lim = self.plan.limits
            z = np.nan_to_num(pos[:, 2], nan=self.plan.altitude_m.mean())
            wanted[:, 2] = np.clip(
                ALTITUDE_GAIN_1_S * (self.plan.altitude_m - z), -lim.max_descent_m_s, lim.max_climb_m_s
            )
            wanted[~fresh] = 0.0
        return self._ramp(wanted), np.zeros_like(wanted)

    def _finite(self, vel_cmd: np.ndarray, acc_cmd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A non-finite command is never sent: that vehicle ramps to a stop instead."""
        bad = ~(np.isfinite(vel_cmd).all(axis=1) & np.isfinite(acc_cmd).all(axis=1))
        if not bad.any():
            return vel_cmd, acc_cmd
        if self.stats.non_finite == 0:
            names = ", ".join(n for n, b in zip(self.plan.names, bad) if b)
            self.log(f"non-finite setpoint for {names}: ramping to a stop instead")
        self.stats.non_finite += 1
        vel_cmd, acc_cmd = vel_cmd.copy(), acc_cmd.copy()
        vel_cmd[bad] = self._ramp(np.zeros_like(vel_cmd))[bad]
        acc_cmd[bad] = 0.0
        return vel_cmd, acc_cmd

    def _formation(self, t: float, pos: np.ndarray, vel: np.ndarray, fresh: np.ndarray):
        if self.state is None or self.tracker is None:
            self.state = initial_state(vel)
            self.tracker = initial_tracking(vel)
            self._tracked = self.tracked()  # the autopilots are known from their heartbeats by now
            self._feed_forward = self.feeds_forward()
            self.law_plan = self._base_law_plan = self._law_plan()
            if self.waypoints_m:
                self._routes = waypoints.route_points(self.law_plan, self.waypoints_m)
                self._route_index = np.zeros(len(self._routes), dtype=int)
                self._leader_rows = waypoints.leader_rows(self.law_plan)
                self.law_plan = waypoints.steered_plan(self._base_law_plan, self._routes, self._route_index)
            self.t_start = t
        self._masks()  # after the liveness update: releases of this tick count
        active = fresh & ~self._released_mask
        if self._routes:
            self._next_waypoints(pos)
        wall0, cpu0 = time.perf_counter(), time.process_time()
        pos_now, vel_now = self._reckoned(pos, vel, fresh)
        sigma = axis_sigma_m([v.horizontal_accuracy_m for v in self.crew.vehicles])
        command, self.state = control_step(self.law_plan, pos_now, vel_now, self.state, self.dt_s, active, sigma)
        sent, self.tracker = track(
            self.plan.limits, self.tracker, command.vel_m_s, vel, self.dt_s, active & self._tracked
        )
        heard = self.rt.clock.now() - self._sample_s <= 1.5 * self.dt_s
        self._heard_cmd[heard] = sent[heard]  # what each vehicle heard last, as far as we know
        if self.timing is not None:
            self.timing.step(time.perf_counter() - wall0, time.process_time() - cpu0)
        self._record = (t - self.t_start, pos, vel, sent, active)  # for on_tick, once the setpoints are out
        return sent, command.acc_m_s2

    def _next_waypoints(self, pos: np.ndarray) -> None:
        """Each group's leader on to its next waypoint once within the radius (formation.waypoints)."""
        index = waypoints.advance(
            self._routes, self._route_index, pos[self._leader_rows, :2], self.plan.leader.waypoint_radius_m
        )
        for g in np.flatnonzero(index != self._route_index):
            name = self.plan.names[self._leader_rows[g]]
            last = index[g] == len(self._routes[g]) - 1
            self.log(
                f"{name}: waypoint {index[g]} of {len(self._routes[g]) - 1} passed, on to "
                + ("the goal" if last else f"waypoint {index[g] + 1}")
            )
        if (index != self._route_index).any():
            self._route_index = index
            self.law_plan = waypoints.steered_plan(self._base_law_plan, self._routes, index)

    def _reckoned(self, pos: np.ndarray, vel: np.ndarray, fresh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where the commanded vehicles not heard lately are now, for the law to avoid them
        there (formation.vehicle_model.dead_reckoned): flown on at the setpoint they were sent
        when last heard (what the autopilot tracks when nothing newer reaches it; their
        measured velocity if none) for their autopilot's setpoint time-out, then braked at
        the mission's acceleration limit. What is recorded stays what was heard."""
        lost = np.flatnonzero(~fresh & self._commanded)
        if not lost.size:
            return pos, vel
        age = self.rt.clock.now() - self._sample_s[lost]
        run_on = np.array([self.crew.ap(self.crew.vehicles[i]).setpoint_timeout_s for i in lost])
        pos, vel = pos.copy(), vel.copy()
        flying = np.where(np.isfinite(self._heard_cmd[lost]), self._heard_cmd[lost], vel[lost])
        pos[lost], vel[lost] = dead_reckoned(pos[lost], flying, age, run_on, self.plan.limits.max_accel_m_s2)
        return pos, vel

    def _law_plan(self) -> FormationPlan:
        """The plan with the slowest autopilot's velocity lag (Autopilot.velocity_lag_s; or the one
        given) where it is longer than the mission's (formation.plan.with_velocity_lag), logged when it is."""
        lag_s = self.velocity_lag_s
        if lag_s is None:
            lag_s = max((self.crew.ap(v).velocity_lag_s for v in self.crew.vehicles), default=0.0)
        plan = with_velocity_lag(self.plan, lag_s)
        if plan is not self.plan:
            self.log(
                f"safety filter: velocity lag {lag_s:g} s (the mission says {self.plan.limits.vel_time_constant_s:g} s)"
            )
        return plan

    def feeds_forward(self) -> np.ndarray:
        """(N,) vehicles whose setpoints carry the acceleration feed-forward (``accel_ff``: auto, on, off)."""
        if self.accel_ff != "auto":
            return np.full(self.plan.n, self.accel_ff == "on")
        return np.array([self.crew.ap(v).accel_feed_forward for v in self.crew.vehicles])

    def tracked(self) -> np.ndarray:
        """(N,) vehicles whose setpoints go through formation.tracking (module docstring)."""
        if self.tracking != "auto":
            return np.full(self.plan.n, self.tracking == "on")
        return np.array([self.crew.ap(v).boost_velocity_loop for v in self.crew.vehicles])

    def _send(self, vel_cmd: np.ndarray, acc_cmd: np.ndarray, t: float) -> None:
        """One setpoint to every commanded vehicle not released or excluded, as one batch."""
        self._masks()
        rows = self._send_rows
        if not rows.size:
            return
        vel_ned = enu_to_ned(vel_cmd[rows])
        ff = self._feed_forward[rows]
        # a zero acceleration is velocity alone to ArduPilot (nothing added, nothing integrated)
        acc_ned = enu_to_ned(acc_cmd[rows] * ff[:, None]) if (ff.any() and self.mode == FORMATION) else None
        batch = messages.velocity_setpoints(
            self._target_sysids, AUTOPILOT_COMPID, int(max(t, 0.0) * 1000), vel_ned, acc_ned
        )
        self.rt.send_setpoints(self._targets, batch)

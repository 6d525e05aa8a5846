"""One live run, start to finish: links, phases, formation flight, outputs.

Exit codes: 0 mission flown (held at the goal, then landed or holding); 1 the goal
was not held within ``duration_s`` (vehicles stopped per ``mission.abort``); 2 bad
input (connection string, options); 3 a vehicle failed or refused (no heartbeat,
arming or a mode refused, not ready, duplicate system id, telemetry lost); 4 an
internal error (any other exception: a bug; its traceback is kept in
``LiveRun.crash_traceback`` and events.log); 5 the formation flight ended (held at
the goal, or at ``duration_s``: ``end_reason`` says which) with vehicles lost or
released (telemetry lost, or out of the offboard mode by themselves): summary.json's
``released`` says which, why, when and in what state they ended; 6 flown (0, 1 or 5
otherwise) but unsafe: a collision or a breach of the safety distance among the vehicles
heard, or in the bundled simulator's truth (companion.rundir.save_run); 128 + signal number
when interrupted (130 Ctrl-C, 143 SIGTERM). Whatever happens, the vehicles heard are
brought to a safe state (``mission.abort``: brake-and-hold or land) and telemetry.tlog,
events.log, trajectory.csv and summary.json are closed and written (trajectory.csv and
the tlog are also written while flying, so a hard crash leaves them readable).
"""

from __future__ import annotations

import math
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from companion.live import phases, report
from companion.live.clock import MissionClock
from companion.live.codec import Tlog, open_links
from companion.live.errors import AbortRequested, LiveError
from companion.live.events import EventLog, short_list
from companion.live.flight import FORMATION, HOVER, ControlLoop
from companion.live.forward import Forwarder
from companion.live.options import LiveOptions
from companion.live.phases import Crew
from companion.live.router import IDENTITY_SETTLE_S
from companion.live.runtime import Runtime
from companion.live.separation import SeparationWatch
from companion.live.signals import SignalTrap
from companion.live.status import StatusDisplay, progress_of
from companion.live.takeoff import join_airborne, take_off
from companion.live.timing import PhaseTiming
from companion.live.trajectory_stream import TrajectoryStream
from companion.live.vehicle_state import VehicleState
from companion.rundir import (
    EXIT_DURATION,
    EXIT_FENCE,
    EXIT_OK,
    EXIT_RELEASED,
    EXIT_UNSAFE,
    TRAJECTORY_CSV,
    fence_error,
    recorder_for,
)
from formation import hold
from formation.mission import Mission
from formation.plan import FormationPlan, plan_from_mission
from mavlink_wire.signing import key_id

EXIT_INTERNAL = 4
TLOG, EVENTS = "telemetry.tlog", "events.log"
_DEFAULT_OPTIONS = LiveOptions()


@dataclass
class FlightRecord:
    """What the formation phase produced: end reason, hold bookkeeping, samples."""

    end_reason: str | None = None
    tracker: hold.HoldTracker = hold.HoldTracker()
    last_t: float = 0.0


class LiveRun:
    """A live run; ``run()`` returns (exit code, summary)."""

    def __init__(
        self,
        mission: Mission,
        mission_path: Path | None,
        urls: dict[str, str],
        out_dir: Path,
        options: LiveOptions = _DEFAULT_OPTIONS,
        finalize: Callable[[], dict[str, Any]] | None = None,
        signals: SignalTrap | None = None,
        networks: dict[str, str] | None = None,
    ) -> None:
        self.mission, self.mission_path, self.urls, self.out_dir = mission, mission_path, urls, Path(out_dir)
        self.networks = dict(networks or {})  # link url -> mission network (Runtime)
        self.opt, self._finalize = options, finalize
        self.signals = signals  # installed by the caller (before the bundled simulator starts), else by run()
        self.crash_traceback: str | None = None  # set when an unexpected exception ended the run
        self.plan: FormationPlan = plan_from_mission(mission, options.apf_method)
        self.recorder = recorder_for(self.plan, tuple(g.name for g in mission.groups))
        self.stream = TrajectoryStream(self.out_dir / TRAJECTORY_CSV, self.recorder)
        self.record = FlightRecord()
        self.status = StatusDisplay(enabled=options.status)
        self.clock = MissionClock(rate=options.clock_rate)
        self.crew: Crew | None = None
        self.loop: ControlLoop | None = None
        self._progress = None
        self.separation = SeparationWatch(self.plan)
        self.events: EventLog | None = None  # the run's (run() opens it)
        self._latest: tuple[float, np.ndarray, float] | None = None
        self.timing = PhaseTiming()

    # ------------------------------------------------------------ set-up

    def _vehicles(self, events: EventLog) -> list[VehicleState]:
        return [
            VehicleState(
                v.name,
                sysid,
                i,
                self.mission.origin,
                self.clock.now,
                self.clock.observe,
                events.log,
                gcs_sysid=self.opt.gcs_sysid,
                limits=self.mission.limits,
            )
            for i, (v, sysid) in enumerate(zip(self.mission.vehicles, self.mission.sysids))
        ]

    def _crew(self, vehicles, aps) -> Crew:
        autopilot_leaders = {g.leader_vehicle.name for g in self.mission.groups if g.leader == "autopilot"}
        return Crew(vehicles, [v for v in vehicles if v.name not in autopilot_leaders], aps)

    # ------------------------------------------------------------ the run

    def run(self) -> tuple[int, dict[str, Any]]:
        """Fly the mission; whatever happens, stop the vehicles safely and write the outputs."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        wall0 = time.monotonic()
        events = self.events = EventLog(
            self.out_dir / EVENTS, self.clock.now, echo=self.status.event, capture_logging=True
        )
        tlog = Tlog(self.out_dir / TLOG)
        vehicles = self._vehicles(events)
        own_trap = self.signals is None
        trap = SignalTrap().install() if own_trap else self.signals
        rt: Runtime | None = None
        code, error = EXIT_INTERNAL, "stopped before the end"  # only if a BaseException escapes
        try:
            rt = self._open(vehicles, tlog, events, trap)
            code, error = self._fly_and_judge(rt, vehicles, events)
        except Exception as exc:  # noqa: BLE001 - every failure ends in the safe stop
            code, error = self._failed(exc, events)
            if rt is not None:
                phases.safe_stop(rt, self.crew, vehicles, self.mission.abort, events.log)
        finally:  # signals keep being caught (not raised) until every output is written
            summary = self._close_and_save(rt, tlog, events, code, error, wall0, vehicles)
            if own_trap:
                trap.restore()
        return summary["exit_code"], summary

    def _open(self, vehicles: list[VehicleState], tlog: Tlog, events: EventLog, trap: SignalTrap) -> Runtime:
        sign = self.opt.signing
        if sign is not None:
            events.log(
                f"signing: key {key_id(sign.key)}, "
                + ("unsigned messages dropped" if sign.require else "unsigned messages taken")
            )
        urls = list(dict.fromkeys([*(self.urls[v.name] for v in vehicles), *self.networks]))
        own = {
            url: self.opt.network_signing[net] for url, net in self.networks.items() if net in self.opt.network_signing
        }
        for net, ls in self.opt.network_signing.items():
            events.log(f"signing: network {net} with its own key {key_id(ls.key)}")
        links = open_links(
            urls,
            tlog,
            source_system=self.opt.gcs_sysid,
            sign=sign,
            signs=own,
            scopes=self.networks,
            log=events.log,
            wall=self.clock.wall,
        )
        rt = Runtime(
            links,
            vehicles,
            self.urls,
            self.clock,
            events,
            own_sysid=self.opt.gcs_sysid,
            networks=self.networks,
            network_links={n.name: n.connections for n in self.mission.networks},
            delay_bound_s=self.opt.max_link_delay_s,
        )
        rt.source_stale_s = self.opt.stale_s
        if self.opt.forward:
            try:
                forward = open_links(
                    list(self.opt.forward),
                    tlog,
                    source_system=self.opt.gcs_sysid,
                    sign=sign if self.opt.forward_signing else None,
                    log=events.log,
                )
            except LiveError:
                rt.close()
                raise
            rt.forwarder = Forwarder(
                forward,
                self.opt.forward_commands,
                events.log,
                own_sysid=self.opt.gcs_sysid,
                networks=self.opt.forward_networks,
                network_of=rt.router.network,
            )
            events.log(
                f"forwarding to {', '.join(forward)} ("
                + ("commands passed" if self.opt.forward_commands is not None else "read-only")
                + ")"
            )
        rt.signals = trap
        rt.jobs.append(lambda: self._show(rt))
        rt.jobs.append(tlog.flush_if_due)
        rt.jobs.append(self.stream.flush_if_due)
        return rt

    def _fly_and_judge(self, rt: Runtime, vehicles: list[VehicleState], events: EventLog) -> tuple[int, str | None]:
        self._fly(rt, vehicles, events)
        code, error = EXIT_OK, None
        if self.record.end_reason == "duration":
            code, error = EXIT_DURATION, f"the goal was not held within duration_s = {self.mission.duration_s:g} s"
            events.log(error)
            phases.safe_stop(rt, self.crew, vehicles, self.mission.abort, events.log)
        if self.loop is not None and self.loop.released:
            lost = "; ".join(f"{name} ({why})" for name, (_, why) in sorted(self.loop.release_why.items()))
            code, error = EXIT_RELEASED, f"vehicles lost or released: {lost}" + (f"; {error}" if error else "")
            events.log(error)
        if self.loop is not None and self.loop.fence_breaches:
            code, error = EXIT_FENCE, fence_error(self.loop.fence_breaches) + (f"; {error}" if error else "")
        return code, error

    def _failed(self, exc: Exception, events: EventLog) -> tuple[int, str]:
        """Exit code and one-line error of what ended the run (logged; a bug keeps its traceback)."""
        if isinstance(exc, AbortRequested):
            error = f"interrupted by signal {exc.signum}"
            events.phase = "abort"
            events.log(f"{error}: {self.mission.abort} for every vehicle")
            return exc.exit_code, error
        events.phase = "failed"
        if isinstance(exc, LiveError):
            events.log(f"error: {exc}")
            return exc.exit_code, str(exc)
        self.crash_traceback = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
        error = f"internal error: {type(exc).__name__}: {exc}"
        events.log(f"{error}; safe stop, then the traceback:\n{self.crash_traceback}")
        return EXIT_INTERNAL, error

    def _close_and_save(
        self,
        rt: Runtime | None,
        tlog: Tlog,
        events: EventLog,
        code: int,
        error: str | None,
        wall0: float,
        vehicles: list[VehicleState],
    ) -> dict[str, Any]:
        link_report = rt.link_report() if rt is not None else None
        try:
            tlog.close()  # first: what the run logged is on disk whatever closing the links does
            self.stream.close()
        finally:
            if rt is not None:
                rt.close()
        events.log(f"telemetry.tlog: {tlog.count} messages")
        try:
            extra = self._finalize() if self._finalize is not None else {}
        except Exception as exc:  # the outputs must still be written
            extra = {"finalize_error": f"{type(exc).__name__}: {exc}"}
            events.log(extra["finalize_error"])
        if link_report is not None:
            extra["link"] = link_report
        summary = self._save(code, error, time.monotonic() - wall0, extra, vehicles)
        if summary["exit_code"] == EXIT_UNSAFE:
            events.log(summary["error"])
        events.close()
        self.status.close()
        return summary

    def _show(self, rt: Runtime) -> None:
        if not self.status.due(self.clock.now()):
            return
        if self._latest is not None:
            t_s, pos, held = self._latest
            progress = progress_of(self.plan, t_s, pos, held, *self.separation.take())
            wall, rate = self.clock.wall(), self.clock.rate
            delay = max((rt.delays.delay_s(v.key, wall, rate) for v in rt.vehicles), default=0.0)
            self._progress = replace(progress, link_delay_s=delay)
        if self.crew is None:
            modes = {}
        else:
            modes = {v.name: self.crew.ap(v).mode_name(v.custom_mode) for v in self.crew.vehicles}
        self.status.phase = rt.events.phase
        self.status.update(rt.vehicles, self.clock.now(), self._progress, modes)

    def _fly(self, rt: Runtime, vehicles: list[VehicleState], events: EventLog) -> None:
        """Connect, take off (or join in the air), fly the formation, then the mission's end once held."""
        m, opt = self.mission, self.opt
        events.phase = "connect"
        events.log(
            "waiting for heartbeats: "
            + short_list(
                f"{v.name} (sysid {v.sysid}{rt.router.on_network(v.network)}) on {self.urls[v.name]}" for v in vehicles
            )
            + report.networks_text(self.mission, self.urls, self.networks)
        )
        self.crew = crew = self._crew(vehicles, phases.connect(rt, vehicles, opt.connect_timeout_s))
        rt.jobs.append(self._identity_settle(rt, vehicles))
        events.phase = "streams"
        phases.request_streams(rt, crew, min(0.1, m.time_step_s), airborne=m.start == "airborne")
        phases.wait_positions(rt, vehicles, opt.position_timeout_s)
        phases.check_first_fixes(vehicles, m.geofence)
        loop = ControlLoop(
            rt,
            crew,
            self.plan,
            m.time_step_s,
            stale_s=opt.stale_s,
            release_s=opt.release_s,
            accel_ff=opt.accel_ff,
            velocity_lag_s=opt.velocity_lag_s,
            tracking=opt.tracking,
            on_tick=self._on_tick,
            log=events.log,
            timing=self.timing,
            fence=m.geofence,
            waypoints_m=tuple(g.waypoints_m for g in m.groups),
        )
        self.loop = loop
        if m.start == "ground":
            take_off(rt, crew, loop, self.plan, m, opt, events)
        else:
            join_airborne(rt, crew, loop, events)
        self._formation(rt, crew, loop, events)
        if self.record.end_reason == "hold":
            self._end(rt, crew, loop, events)
        else:
            rt.jobs.remove(loop)

    def _formation(self, rt: Runtime, crew: Crew, loop: ControlLoop, events: EventLog) -> None:
        """Formation flight until the goal is held or ``duration_s`` passed (``record.end_reason``)."""
        m = self.mission
        events.phase = "formation"
        events.log(f"formation flight: {len(crew.commanded)} commanded vehicle(s) at {1.0 / m.time_step_s:g} Hz")
        loop.set_mode(FORMATION)
        loop.guard_modes = True
        if loop not in rt.jobs:
            rt.jobs.append(loop)
        self.timing.start(rt.links.values(), loop.pacer.skipped)
        rt.wait_until(lambda: self.record.end_reason is not None, math.inf)
        self.timing.stop(rt.links.values(), loop.pacer.skipped)
        events.log(
            f"formation phase over ({self.record.end_reason}) after {self.record.last_t:.1f} s; "
            f"{loop.stats.ticks} ticks, {loop.pacer.skipped} skipped"
        )

    def _end(self, rt: Runtime, crew: Crew, loop: ControlLoop, events: EventLog) -> None:
        """Held at the goal: the mission's end (hold or land) for the commanded vehicles not released."""
        m = self.mission
        # zero-velocity setpoints go on until the end modes are confirmed: a gap in them longer than
        # PX4's COM_OF_LOSS_T (1 s) would trip its offboard-loss failsafe first
        loop.guard_modes = False
        loop.set_mode(HOVER)
        try:
            events.phase = "end"
            live = [v for v in crew.commanded if v.name not in loop.released]
            sub = Crew(crew.vehicles, live, crew.autopilot_of)
            events.log(f"mission end: {m.end}")
            land_timeout_s = float(self.plan.altitude_m.max()) / m.limits.max_descent_m_s * 2.0 + 30.0
            phases.finish(rt, sub, m.end, land_timeout_s)
        finally:
            rt.jobs.remove(loop)

    def _identity_settle(self, rt: Runtime, vehicles: list[VehicleState]) -> Callable[[], None]:
        """A job ending the router's strict phase: a second vehicle with one of the ids
        heartbeats within any full heartbeat period, so once each vehicle has sent two more
        heartbeats (or IDENTITY_SETTLE_S passed) a second source is logged and ignored, no
        longer a DuplicateSysidError. A ground start waits for it before arming."""
        beats = {v.name: v.heartbeats for v in vehicles}
        deadline = rt.clock.wall() + IDENTITY_SETTLE_S

        def job() -> None:
            if all(v.heartbeats >= beats[v.name] + 2 for v in vehicles) or rt.clock.wall() >= deadline:
                rt.router.strict = False
                rt.jobs.remove(job)

        return job

    # ------------------------------------------------------------ per tick

    def _on_tick(self, t_s: float, pos: np.ndarray, vel: np.ndarray, cmd: np.ndarray, active: np.ndarray) -> None:
        rec = self.record
        self.recorder.add(t_s, pos, vel, cmd)
        self.stream.add(t_s, pos, vel, cmd)
        rec.last_t = t_s
        released = self.loop.released if self.loop is not None else set()
        flown = np.array([name not in released for name in self.plan.names])
        rec.tracker = hold.update(
            rec.tracker, self.plan, self.mission.hold, self.mission.leader.goal_tolerance_m, t_s, pos, vel, flown
        )
        held = rec.tracker.held_for_s(t_s)
        if rec.tracker.held(t_s, self.mission.hold_s):
            rec.end_reason = "hold"
        if rec.end_reason is None and t_s >= self.mission.duration_s:
            rec.end_reason = "duration"
        self._latest = (t_s, pos, held)  # the status figures are computed when it draws (_show)
        breaches = self.separation.observe(t_s, np.where(active[:, None], pos, np.nan))  # not heard: not known
        for line in breaches if self.events is not None else ():
            self.events.log(line)  # events.log and, echoed, the terminal

    # ------------------------------------------------------------ outputs

    def _save(
        self, code: int, error: str | None, wall_s: float, extra: dict[str, Any], vehicles: list[VehicleState]
    ) -> dict[str, Any]:
        facts = {
            "mode": "live",
            "apf_method": self.opt.apf_method or self.plan.apf.method,
            "tracking": report.tracked_names(self.plan, self.loop),
            "end_reason": report.end_reason(code, self.record.end_reason),
            "exit_code": code,
            "error": error,
            "mission_file": str(self.mission_path) if self.mission_path else None,
            "connections": dict(self.urls),
            "networks": report.network_report(self.mission, self.urls, self.networks),
            "autopilots": {v: ap.name for v, ap in (self.crew.autopilot_of.items() if self.crew else [])},
            "rejected_positions": {v.name: dict(sorted(v.rejected.items())) for v in vehicles},
            # the last reported horizontal accuracy (m) of each vehicle: the law widened its margins by it
            "horizontal_accuracy_m": {v.name: round(v.horizontal_accuracy_m, 3) for v in vehicles},
            "skipped_ticks": self.loop.pacer.skipped if self.loop is not None else 0,
            "timing": self.timing.report(self.plan.n),
            "clock_rate": round(self.clock.rate, 3),
            "heard": self.separation.flight(),  # the vehicles whose telemetry was fresh (live/separation.py)
        }
        if self.mission.geofence is not None:
            facts["geofence"] = {"breaches": list(self.loop.fence_breaches) if self.loop is not None else []}
        facts.update(extra)
        released = report.released_facts(vehicles, self.loop, self.crew)
        return report.save_summary(
            self.out_dir,
            self.mission,
            self.mission_path,
            self.plan,
            self.recorder,
            facts,
            released,
            wall_s,
            self.opt.figures,
        )

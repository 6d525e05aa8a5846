"""The simulator process: one selector loop serving every vehicle.

Each loop turn waits for datagrams until the next physics tick (or delayed datagram)
is due, dispatches what arrived by message type to the vehicles it targets, then
runs the physics ticks that wall time asks for (sim time = wall time x speedup) and
sends the telemetry that became due. A failing handler costs one message only.
The world runs on the vehicles' clock (``world.time_s``): a PX4 SIH clock runs slow
(navigation ``clock_rate``), so each tick advances it by ``clock_rate / rate_hz``.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from formation.frames import geodetic_to_enu
from mavlink_wire.mavlink_enums import AUTOPILOT_COMPID, MsgId
from sim_bridge import commands as c
from sim_bridge import failsafes
from sim_bridge import messages as m
from sim_bridge import streams as s
from sim_bridge.autopilot import Vehicle
from sim_bridge.clock import SimClock
from sim_bridge.faults import GpsGlitch, LinkFaults, Outage, in_outage
from sim_bridge.fleet_model import FleetModel
from sim_bridge.geo import LocalFrame
from sim_bridge.handlers import MessageHandlers
from sim_bridge.link import Endpoint, Link, Peer, pack_payloads
from sim_bridge.navigation import NAV_DEFAULTS, send_time_s, with_nav_overrides
from sim_bridge.personality import PERSONALITIES
from sim_bridge.signing import VehicleSigning
from sim_bridge.spawn import Spawn
from sim_bridge.telemetry import Telemetry
from sim_bridge.wind import GUST_LENGTH_M, WindParams
from sim_bridge.world import World

log = logging.getLogger("sim_bridge")
MAX_CATCHUP_TICKS = 25
MAX_LOGGED_ERRORS = 10


@dataclass
class SimConfig:
    """Options of one simulator run (see the CLI for their meaning and units)."""

    personality: str = "ardupilot"
    base_port: int = 14560
    shared_port: int | None = None
    pack_bytes: int = 0
    out_base: int | None = None
    speedup: float = 1.0
    rate_hz: float = 50.0
    ready_after_s: float = 3.0
    seed: int = 0
    up: LinkFaults = field(default_factory=LinkFaults)
    down: LinkFaults = field(default_factory=LinkFaults)
    outages: list[Outage] = field(default_factory=list)
    failures: list[tuple[int, float]] = field(default_factory=list)
    gps_noise_m: float = 0.0
    gps_glitches: list[GpsGlitch] = field(default_factory=list)
    faults_from: str = "start"  # scheduled faults' times count from: "start" or "first-setpoint" (faults.FAULT_CLOCKS)
    wind_m_s: tuple[float, float] | None = None
    gust_std_m_s: float = 0.0
    gust_tau_s: float = 3.0
    gust_length_m: float = GUST_LENGTH_M
    vehicle_model: str = "realistic"  # realistic: the personality's response and navigation; ideal: exact
    vehicle_params: dict[str, float] = field(default_factory=dict)
    nav_params: dict[str, float] = field(default_factory=dict)
    signing_key: bytes | None = field(default=None, repr=False)
    require_signing: bool = False


class Simulator(MessageHandlers):
    """All vehicles, their world, their links and the loop that runs them."""

    def __init__(self, spawn: Spawn, cfg: SimConfig, wall_s=time.monotonic) -> None:
        self.cfg, self.wall_s = cfg, wall_s
        p = PERSONALITIES[cfg.personality]
        self.p = p
        n = len(spawn.names)
        if cfg.vehicle_model not in ("realistic", "ideal"):
            raise ValueError(f"--vehicle-model: expected realistic or ideal, got {cfg.vehicle_model!r}")
        mean = None if cfg.wind_m_s is None else (cfg.wind_m_s[0], cfg.wind_m_s[1], 0.0)
        wind = WindParams(mean, cfg.gust_std_m_s, cfg.gust_tau_s, cfg.gust_length_m)
        self.dt_s = 1.0 / cfg.rate_hz  # simulator (host) seconds per tick
        model = p.name if cfg.vehicle_model == "realistic" else "ideal"
        self.clock_rate = with_nav_overrides(NAV_DEFAULTS[model], cfg.nav_params).clock_rate
        self.vehicle_dt_s = self.dt_s * self.clock_rate
        fleet = FleetModel(
            model,
            spawn.pos_enu_m,
            spawn.vel_enu_m_s,
            spawn.limits,
            cfg.seed,
            cfg.vehicle_params,
            cfg.nav_params,
            wind,
            self.vehicle_dt_s,
        )
        self.host_time_s = 0.0
        self.origin = spawn.origin
        self.world = World(
            spawn.pos_enu_m,
            spawn.vel_enu_m_s,
            spawn.limits,
            spawn.names,
            spawn.obstacles,
            spawn.uav_radius_m,
            fleet=fleet,
        )
        self._flying_since_s = np.where(self.world.flying, 0.0, np.nan)
        self._timers_due_s = np.full(n, -math.inf)  # vehicle time from which each one's timers are due
        self.frames = [LocalFrame(spawn.home_enu_m[i], spawn.origin) for i in range(n)]
        ready_at = 0.0 if spawn.airborne else cfg.ready_after_s
        self.vehicles = [
            Vehicle(i, spawn.sysids[i], spawn.names[i], p, self.world, spawn.home_enu_m[i], ready_at) for i in range(n)
        ]
        self.by_sysid = {v.sysid: v for v in self.vehicles}
        if spawn.airborne:
            for v in self.vehicles:
                self._spawn_airborne(v)
        nav = fleet.nav
        self.streams = s.StreamTable(p.name, None if nav.stream_quantum_s <= 0 else lambda t: send_time_s(nav, t))
        self.slot_owner: list[tuple[Endpoint, Peer]] = []
        self.clock = SimClock(cfg.speedup, wall_s)
        self.telemetry = Telemetry(
            self.world,
            self.vehicles,
            self.frames,
            spawn.origin,
            self.clock,
            cfg.gps_noise_m,
            cfg.seed,
            nav.no_position_s,
            tuple(cfg.gps_glitches),
        )
        for v in self.vehicles:
            self.telemetry.home_lla(v)
        self.ctx = c.CommandContext(self.streams, self.build_one, self.enu_from_geodetic)
        self.link = Link(cfg.up, cfg.down, cfg.seed, wall_s)
        self.link.pack_bytes = cfg.pack_bytes
        self.signing = self.link.signing = VehicleSigning(spawn.sysids, cfg.signing_key, cfg.require_signing)
        self.signed_now = False  # was the message being handled signed with the vehicle's key?
        self.counters = self.link.counters
        self.endpoint_of: list[Endpoint] = []
        self._open_endpoints()
        for ep in self.link.endpoints:
            for peer in ep.peers.values():  # --out-base destinations
                self.attach(ep, peer)
        self.pending_failures = sorted(cfg.failures, key=lambda f: f[1])
        self.outage_sysids = {o.sysid for o in cfg.outages}
        # scheduled faults' times count from this vehicle time: 0, or (--faults-from first-setpoint) none fires
        # until the first accepted setpoint sets it (first_setpoint)
        self.fault_epoch_s = 0.0 if cfg.faults_from == "start" else math.inf
        self.world.fleet.wind_on = cfg.faults_from == "start"  # the wind blows from the same moment
        self.max_lag_s = 0.0
        self._refusal_said_s: dict[int, float] = {}
        self.handlers = {
            "HEARTBEAT": self.on_heartbeat,
            "COMMAND_LONG": self.on_command,
            "COMMAND_INT": self.on_command,
            "SET_MODE": self.on_set_mode,
            "SET_POSITION_TARGET_LOCAL_NED": self.on_local_target,
            "SET_POSITION_TARGET_GLOBAL_INT": self.on_global_target,
            "PARAM_REQUEST_LIST": self.on_param_list,
            "PARAM_REQUEST_READ": self.on_param_read,
            "PARAM_SET": self.on_param_set,
            "TIMESYNC": self.on_timesync,
            "REQUEST_DATA_STREAM": self.on_request_data_stream,
            "FILE_TRANSFER_PROTOCOL": self.on_ftp,
            "SETUP_SIGNING": self.on_setup_signing,
        }

    def _spawn_airborne(self, v: Vehicle) -> None:
        v.armed = True
        v.mode = self.p.airborne_mode
        i = v.idx
        if v.ardupilot:  # GUIDED flying its initial velocity until GUID_TIMEOUT
            self.world.clear_targets(i)
            self.world.tgt_vel[i] = self.world.vel[i]
            v.last_vel_sp_s = 0.0
        else:
            self.world.brake(i)

    def _open_endpoints(self) -> None:
        cfg = self.cfg
        if cfg.shared_port is not None:
            out = ("127.0.0.1", cfg.out_base) if cfg.out_base else None
            ep = self.link.open(cfg.shared_port, list(range(len(self.vehicles))), self.vehicles[0].sysid, out)
            self.endpoint_of = [ep] * len(self.vehicles)
            return
        for k, v in enumerate(self.vehicles):
            port = cfg.base_port + k if cfg.base_port else 0
            out = ("127.0.0.1", cfg.out_base + k) if cfg.out_base else None
            self.endpoint_of.append(self.link.open(port, [k], v.sysid, out))

    def attach(self, ep: Endpoint, peer: Peer) -> None:
        """Give a new peer stream slots (default rates) for every vehicle behind ``ep``."""
        first = self.streams.add_slots(ep.indices, self.world.time_s)
        peer.slots = {i: first + k for k, i in enumerate(ep.indices)}
        self.slot_owner.extend((ep, peer) for _ in ep.indices)

    def detach(self, peer: Peer) -> None:
        for slot in peer.slots.values():
            self.streams.free(slot)
        peer.slots = {}

    def endpoint_lines(self) -> list[str]:
        return [f"vehicle sysid={v.sysid} name={v.name} port={self.endpoint_of[v.idx].port}" for v in self.vehicles]

    # ------------------------------------------------------------------ loop
    def run(self, should_stop) -> None:
        dt = self.dt_s
        self.clock.wall_start_s = self.wall_s() - self.host_time_s / self.clock.speedup
        while not should_stop():
            wake = self.clock.wall_at(self.host_time_s + dt)
            due = self.link.next_due_s()
            if due is not None:
                wake = min(wake, due)
            for ep, peer, msg in self.link.poll(wake - self.wall_s()):
                self.dispatch(ep, peer, msg)
            self.flush_outboxes()
            ticks = 0
            while ticks < MAX_CATCHUP_TICKS and self.wall_s() >= self.clock.wall_at(self.host_time_s + dt):
                self.tick()
                ticks += 1
            if ticks:
                self.max_lag_s = max(self.max_lag_s, self.clock.now_s() - self.host_time_s)

    def tick(self) -> None:
        """One physics step, the timers of the vehicles whose timers are due, failures and due telemetry."""
        w = self.world
        window = self.world.fleet.nav.home_alt_jump_window_s
        since = np.where(w.flying, np.where(np.isnan(self._flying_since_s), w.time_s, self._flying_since_s), np.nan)
        self._flying_since_s = since
        events = w.step(self.vehicle_dt_s, home_moving=~w.flying | (w.time_s - since < window))
        self.host_time_s += self.dt_s
        t = w.time_s
        self.counters["ticks"] += 1
        while self.pending_failures and self.pending_failures[0][1] <= t - self.fault_epoch_s:
            sysid, _ = self.pending_failures.pop(0)
            if sysid in self.by_sysid:
                self.by_sysid[sysid].fail()
                self._reschedule(self.by_sysid[sysid])
        touchdown = events["touchdown"]
        for i in np.flatnonzero(touchdown | (self._timers_due_s <= t)).tolist():
            v = self.vehicles[i]
            try:
                failsafes.tick(v, t, bool(touchdown[i]))
            except Exception:  # noqa: BLE001 - a bug in one vehicle's timers must not stop the others
                self._error("timers of %s", v.name)
                self._timers_due_s[i] = -math.inf  # visited again next tick, as every vehicle was
                continue
            self._reschedule(v)
        now = self.wall_s()
        pack = None if self.signing.active else pack_payloads  # a signed message is packed by pymavlink
        for msg_id, (slots, stamps) in self.streams.due_stamped(t).items():
            owners = self.streams.vehicle[slots]
            try:
                unique, first = _first_of_each(owners)  # a vehicle's links share its sample
                built = dict(self.telemetry.build(msg_id, unique, stamps[first], pack))
            except Exception:  # noqa: BLE001 - costs this tick's messages of this type only
                self._error("telemetry %d", msg_id)
                continue
            for slot, i in zip(slots.tolist(), owners.tolist()):
                msg = built.get(i)
                if msg is None:
                    continue
                ep, peer = self.slot_owner[slot]
                if ep.alive(peer, now):
                    self.send(self.vehicles[i], msg, peer)
                else:
                    self.detach(peer)
        self.flush_outboxes()

    def _reschedule(self, v: Vehicle) -> None:
        """Note when ``v``'s timers are next due: after every change to it (a tick's visit, a message, a failure)."""
        try:
            self._timers_due_s[v.idx] = failsafes.next_due_s(v)
        except Exception:  # noqa: BLE001 - then every tick visits it, and counts what fails there
            self._timers_due_s[v.idx] = -math.inf

    def _error(self, what: str, *args) -> None:
        """Log an unexpected exception (the first few only) and count it."""
        self.counters["errors"] += 1
        if self.counters["errors"] <= MAX_LOGGED_ERRORS:
            log.exception("failed: " + what, *args)

    def flush_outboxes(self) -> None:
        """Send the vehicles' queued messages, then what the link packed (--pack-bytes)."""
        for v in self.vehicles:
            if v.outbox:
                for msg in v.outbox:
                    self.send(v, msg)
                v.outbox.clear()
        self.link.flush()

    def first_setpoint(self, t: float) -> None:
        """``--faults-from first-setpoint``: the scheduled faults' times count from vehicle time ``t``."""
        self.fault_epoch_s = self.telemetry.fault_epoch_s = t
        self.world.fleet.wind_on = True
        log.info("scheduled faults count from the first setpoint, at vehicle time %.3f s", t)

    def send(self, v: Vehicle, msg: m.Msg, peer: Peer | None = None) -> None:
        if v.failed:
            return
        t_fault = self.world.time_s - self.fault_epoch_s
        if v.sysid in self.outage_sysids and in_outage(self.cfg.outages, v.sysid, t_fault):
            self.counters["outage_dropped_up"] += 1
            return
        self.link.send(self.endpoint_of[v.idx], v.sysid, msg, peer)

    # ------------------------------------------------------------------ dispatch
    def dispatch(self, ep: Endpoint, peer: Peer, msg) -> None:
        """Route one message to the vehicles of ``ep`` it targets and run its handler for each."""
        if not peer.slots:
            self.attach(ep, peer)
        name = msg.get_type()
        handler = self.handlers.get(name)
        if handler is None:
            self.counters["ignored_messages"] += 1
            return
        target = getattr(msg, "target_system", None)
        comp = getattr(msg, "target_component", 0)
        if target:
            v = self.by_sysid.get(target)
            if v is None or v.idx not in ep.indices or comp not in (0, AUTOPILOT_COMPID):
                self.counters["foreign_target"] += 1
                return
            targets = [v]
        else:
            targets = [self.vehicles[i] for i in ep.indices]
        t = self.world.time_s
        for v in targets:
            if v.failed:
                continue
            if v.sysid in self.outage_sysids and in_outage(self.cfg.outages, v.sysid, t - self.fault_epoch_s):
                self.counters["outage_dropped_down"] += 1
                continue
            self.signed_now = False  # read by handlers that care (SETUP_SIGNING)
            if self.signing.active:
                verdict = self.signing.verdict(v.sysid, bytes(msg.get_msgbuf()))
                if not self.signing.accepts(v.sysid, verdict):
                    self.counters[f"{verdict}_dropped"] += 1
                    continue
                self.signed_now = verdict == "signed"
            try:
                handler(v, msg, peer, t)
            except Exception:  # noqa: BLE001 - one bad message must not stop the simulator
                self.counters["handler_errors"] += 1
                self._error("handler for %s", name)
            self._reschedule(v)

    # ------------------------------------------------------------------ helpers
    def build_one(self, v: Vehicle, msg_id: int, t: float) -> m.Msg | None:
        """One message on request (REQUEST_MESSAGE); None if this vehicle cannot send it now."""
        if msg_id == MsgId.HOME_POSITION:
            return self.telemetry.home_position(v, t)
        if msg_id == MsgId.AUTOPILOT_VERSION:
            return m.autopilot_version(v.p, v.sysid)
        if msg_id not in s.STREAMABLE:
            return None
        built = self.telemetry.build(msg_id, np.array([v.idx]), t)
        return built[0][1] if built else None

    def enu_from_geodetic(self, lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
        return geodetic_to_enu(np.array([[lat_deg, lon_deg, alt_m]]), self.origin)[0]

    def report(self) -> dict:
        """The ground truth at exit (keys the companion and the tests read), the clocks and the vehicle model."""
        w, logc = self.world, self.world.log
        per_vehicle = {}
        for v in self.vehicles:
            per_vehicle[v.name] = {
                "sysid": v.sysid,
                "mode": v.mode,
                "armed": v.armed,
                "failed": v.failed,
                "flying": v.flying,
                "position_enu_m": [round(x, 3) for x in w.pos[v.idx].tolist()],
                "velocity_enu_m_s": [round(x, 3) for x in w.vel[v.idx].tolist()],
            }
        return {
            "collisions": len(logc.events),
            "collision_events": logc.events,
            "min_separation_m": None if math.isinf(logc.min_separation_m) else round(logc.min_separation_m, 3),
            "min_obstacle_clearance_m": None
            if logc.min_obstacle_clearance_m is None
            else round(logc.min_obstacle_clearance_m, 3),
            "per_vehicle": per_vehicle,
            "counters": dict(self.counters),
            "sim_time_s": round(self.host_time_s, 3),
            "vehicle_time_s": round(w.time_s, 3),
            "personality": self.p.name,
            "max_lag_s": round(self.max_lag_s, 4),
            "model": w.fleet.describe(),
            "signing": {v.name: self.signing.summary()[v.sysid] for v in self.vehicles},
        }


def _first_of_each(owners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """np.unique(owners, return_index=True), without its sort when each owner has one slot (in order)."""
    if (owners[1:] > owners[:-1]).all():
        return owners, np.arange(owners.size)
    return np.unique(owners, return_index=True)

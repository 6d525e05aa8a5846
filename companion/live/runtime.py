"""The receive / heartbeat / command loop every phase runs on.

``poll(timeout_s)`` waits for data on any link (or the time-out), decodes and routes
everything that arrived, sends the GCS heartbeat when due, advances the command
tracker, runs the registered jobs (the control tick) and raises
:class:`AbortRequested` once a signal was caught. Phases are plain sequential code
built on ``wait_until`` and ``run_commands``. The wall clock and the wait are
injectable, so tests drive the loop on fake links and a fake clock.

Vehicles are sent to where the router hears them (their link and peer address); with
``forwarder`` set, their packets are relayed to ground stations alongside (forward.py).
A link whose socket fails is marked dead (its vehicles go stale, the others are served
on); every link dead, no message for SILENCE_TIMEOUT_S or no position for
POSITION_SILENCE_S (wall) stops the run.
"""

from __future__ import annotations

import select
import time
from typing import Callable, Iterable, Protocol

from companion.live import messages
from companion.live.clock import MissionClock
from companion.live.commands import CommandTracker, PendingCommand
from companion.live.errors import AbortRequested, LinkError, VehicleLostError
from companion.live.events import EventLog
from companion.live.forward import Forwarder
from companion.live.messages import Outgoing
from companion.live.router import Router
from companion.live.vehicle_state import VehicleState

HEARTBEAT_PERIOD_S = 1.0
SILENCE_TIMEOUT_S = 5.0  # wall seconds without any message from any vehicle: the run stops
POSITION_SILENCE_S = 5.0  # wall seconds without a position from any vehicle (heartbeats or not): stop
WALL_DEADLINE_SLACK = 1.25  # a mission-time wait also ends after this x its length in (rate-scaled) wall time
WALL_RATE_FLOOR = 0.5  # ...with the clock rate taken as at least this (a stuck vehicle clock reads ~0)


class LinkLike(Protocol):
    url: str

    def fileno(self) -> int | None: ...

    def receive(self) -> list: ...

    def send(self, out: Outgoing, peer: object = None) -> None: ...

    def write_raw(self, packet: bytes, peer: object = None) -> bool: ...

    def close(self) -> None: ...


def select_wait(links: Iterable[LinkLike], timeout_s: float) -> None:
    """Block until a link has data or ``timeout_s`` passed."""
    fds = [fd for fd in (link.fileno() for link in links) if fd is not None]
    if not fds:
        time.sleep(max(0.0, min(timeout_s, 0.01)))
        return
    try:
        select.select(fds, [], [], max(0.0, timeout_s))
    except (OSError, ValueError, InterruptedError):
        pass


class Runtime:
    """Links, vehicles (by sysid), the mission clock, the command tracker, the jobs."""

    def __init__(self, links: dict[str, LinkLike], vehicles: list[VehicleState], urls: dict[str, str],
                 clock: MissionClock, events: EventLog,
                 wait: Callable[[Iterable[LinkLike], float], None] = select_wait, own_sysid: int = 255) -> None:
        self.links, self.vehicles, self.urls = links, vehicles, urls
        self.clock, self.events, self._wait = clock, events, wait
        self.router = Router({(urls[v.name], v.sysid): v for v in vehicles}, log=events.log, own_sysid=own_sysid,
                             wall=clock.wall)
        self.source_stale_s = 1.0  # mission seconds a vehicle's source is silent before another may take over
        self.forwarder: Forwarder | None = None  # --forward: ground stations alongside
        self.commands = CommandTracker(self.send_to, clock.wall, events.log)
        self.jobs: list[Callable[[], None]] = []
        self.abort_signal: int | None = None
        self.abort_armed = True
        self._hb_mission = -1e9
        self._hb_wall = -1e9
        self.last_rx_wall: float | None = None
        self.silence_timeout_s = SILENCE_TIMEOUT_S
        self.position_silence_s = POSITION_SILENCE_S
        self.dead_links: dict[str, str] = {}  # url -> why (its vehicles go stale; the others fly on)
        self.signals = None  # a SignalTrap whose caught signal becomes abort_signal
        self._positions_seen = 0
        self._last_position_wall: float | None = None

    # ------------------------------------------------------------ sending

    def route(self, vehicle: VehicleState) -> tuple[LinkLike, object]:
        """The link and peer address a vehicle is heard from (the router's binding), else
        its configured link and every peer of it."""
        src = self.router.sources.get(self.router.key_of_vehicle(self.urls[vehicle.name], vehicle.sysid))
        if src is not None and src.link in self.links:
            return self.links[src.link], src.peer
        return self.links[self.urls[vehicle.name]], None

    def link_of(self, vehicle: VehicleState) -> LinkLike:
        return self.route(vehicle)[0]

    def send_to(self, vehicle: VehicleState, out: Outgoing) -> None:
        link, peer = self.route(vehicle)
        if link.url not in self.dead_links:
            link.send(out, peer)

    def deliver_raw(self, sysid: int, packet: bytes) -> bool:
        """Pass a ground station's packet unchanged to the mission vehicle(s) of ``sysid``."""
        done = False
        for v in self.vehicles:
            if v.sysid == sysid:
                link, peer = self.route(v)
                if link.url not in self.dead_links:
                    done = link.write_raw(packet, peer) or done
        return done

    def broadcast(self, out: Outgoing) -> None:
        for url, link in self.links.items():
            if url not in self.dead_links:
                link.send(out)
        if self.forwarder is not None:
            self.forwarder.broadcast(out)

    def _heartbeat(self) -> None:
        """1 Hz in mission time and at least 1 Hz of wall time (a sped-up simulator
        counts its GCS failsafe in its own time, a real vehicle in ours)."""
        t, w = self.clock.now(), self.clock.wall()
        if t - self._hb_mission >= HEARTBEAT_PERIOD_S or w - self._hb_wall >= HEARTBEAT_PERIOD_S:
            self._hb_mission, self._hb_wall = t, w
            self.broadcast(messages.heartbeat_gcs())

    # ------------------------------------------------------------ the loop

    def _receive_all(self) -> bool:
        """Receive and route from every live link; a link that fails is marked dead (its
        vehicles go stale) and the others are served on. True if anything arrived."""
        got = False
        for url, link in self.links.items():
            if url in self.dead_links:
                continue
            try:
                msgs = link.receive()
            except LinkError as exc:
                self.dead_links[url] = str(exc)
                names = ", ".join(v.name for v in self.vehicles if self.link_of(v) is link)
                self.events.log(f"{exc}: link closed, its vehicles ({names or 'none heard'}) go stale")
                continue
            if msgs:
                got = True
                accepted = self.router.dispatch_all(msgs)
                if self.forwarder is not None:
                    self.forwarder.relay(accepted)
        if self.forwarder is not None:
            for msg in self.forwarder.receive():
                self.forwarder.take(msg, self.deliver_raw)
        if self.dead_links and len(self.dead_links) == len(self.links) and self.abort_armed:
            raise LinkError("every link failed: " + "; ".join(self.dead_links.values()))
        return got

    def _check_silence(self, got: bool) -> None:
        wall = self.clock.wall()
        if got:
            self.last_rx_wall = wall
        elif self.last_rx_wall is not None and wall - self.last_rx_wall > self.silence_timeout_s and self.abort_armed:
            raise VehicleLostError(f"no message from any vehicle for {self.silence_timeout_s:g} s: all links lost")
        positions = sum(v.positions for v in self.vehicles)
        if positions != self._positions_seen:
            self._positions_seen, self._last_position_wall = positions, wall
        elif (self._last_position_wall is not None and wall - self._last_position_wall > self.position_silence_s
              and self.abort_armed):
            raise VehicleLostError(f"no position from any vehicle for {self.position_silence_s:g} s: "
                                   f"telemetry lost")

    def poll(self, timeout_s: float = 0.005) -> None:
        self._heartbeat()
        self.router.silence_s = self.source_stale_s / max(self.clock.rate, 1.0)  # wall, as the router counts
        waiting = [link for url, link in self.links.items() if url not in self.dead_links]
        self._wait(waiting + (self.forwarder.live() if self.forwarder is not None else []), timeout_s)
        got = self._receive_all()
        if self.router.duplicate is not None:
            raise self.router.duplicate
        self._check_silence(got)
        self._heartbeat()
        self.commands.poll()
        for job in list(self.jobs):
            job()
        if self.abort_signal is None and self.signals is not None:
            self.abort_signal = self.signals.signum
        if self.abort_signal is not None and self.abort_armed:
            raise AbortRequested(self.abort_signal)

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float, *, wall: bool = False,
                   poll_s: float = 0.005) -> bool:
        """Poll until ``predicate()`` holds (True) or ``timeout_s`` passed (False); the
        time-out counts mission seconds, or wall seconds with ``wall=True``.

        A mission-time wait also ends after WALL_DEADLINE_SLACK x ``timeout_s`` of wall
        time scaled by the clock rate at its start (at least WALL_RATE_FLOOR): mission time
        stands still while no fresh position arrives, and a wait must not outlive that."""
        expired = self.expiry(timeout_s, wall=wall)
        while not predicate():
            if expired():
                return False
            self.poll(poll_s)
        return True

    def expiry(self, timeout_s: float, *, wall: bool = False) -> Callable[[], bool]:
        """A check that turns True once ``timeout_s`` has passed (as in ``wait_until``)."""
        clock = self.clock
        if wall:
            deadline = clock.wall() + timeout_s
            return lambda: clock.wall() >= deadline
        deadline = clock.now() + timeout_s
        wall_deadline = clock.wall() + WALL_DEADLINE_SLACK * timeout_s / max(clock.rate, WALL_RATE_FLOOR)
        return lambda: clock.now() >= deadline or clock.wall() >= wall_deadline

    def run_commands(self, items: list[tuple[VehicleState, Outgoing, str]], *, raise_errors: bool = True,
                     timeout_s: float = 1.0, retries: int = 3) -> list[PendingCommand]:
        """Send commands to several vehicles at once and wait for all their acks.
        Raises the first failure (CommandError) unless ``raise_errors`` is False."""
        pending = [self.commands.submit(v, msg, what, timeout_s, retries) for v, msg, what in items]
        while not all(p.done for p in pending):
            self.poll()
        if raise_errors:
            for p in pending:
                if p.error is not None:
                    raise p.error
        return pending

    def close(self) -> None:
        for link in self.links.values():
            link.close()
        if self.forwarder is not None:
            self.forwarder.close()

    def link_report(self) -> dict:
        """Per-link counters, the router's identity figures and the forward relay, for summary.json."""
        out = {"links": {url: dict(getattr(link, "counters", {})) for url, link in self.links.items()},
               "identity": self.router.report()}
        if self.forwarder is not None:
            out["forward"] = self.forwarder.report()
        return out


def check_unexpected(rt: Runtime) -> str:
    """Hint naming system ids heard that no vehicle expects (a sysid mismatch), and messages
    dropped for want of a signature (a vehicle that does not sign, or another key)."""
    hint = ""
    if rt.router.unknown:
        ids = ", ".join(str(s) for s in sorted(rt.router.unknown))
        hint = f" (heard system id {ids} instead: check the mission's sysid fields)"
    for url, link in rt.links.items():
        counters = getattr(link, "counters", {})
        unsigned, bad = counters.get("unsigned_dropped", 0), counters.get("bad_signature_dropped", 0)
        if unsigned or bad:
            hint += (f" ({unsigned} unsigned and {bad} wrongly signed messages dropped on {url}: does the vehicle "
                     f"sign with this key? see 'companion signing setup')")
    return hint


__all__ = ["Runtime", "select_wait", "check_unexpected"]

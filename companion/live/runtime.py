"""The receive / heartbeat / command loop every phase runs on.

``poll(timeout_s)`` waits for data on any link (or the time-out), decodes and routes
everything that arrived, sends the GCS heartbeat when due, advances the command
tracker, runs the registered jobs (the control tick) and raises
:class:`AbortRequested` once a signal was caught. Phases are plain sequential code
built on ``wait_until`` and ``run_commands``. The wall clock and the wait are
injectable, so tests drive the loop on fake links and a fake clock.

Vehicles are sent to where the router hears them (their link and peer address; before
they are heard, their configured link and the other ``network_links`` of their network:
a mission network's radios); with ``forwarder`` set, their packets are relayed to
ground stations alongside (forward.py). A vehicle is known by (network, sysid):
``networks`` maps a link url to its mission network (a link not listed is its own
network). The links are fixed for the life of a Runtime (they are only marked dead).

The wait is one epoll selector over every link (:class:`LinkWaiter`; select.select
cannot watch more than 1,024 descriptors): each wake-up reads only the links that have
data, each of them drained, so the cost of a wake-up follows the traffic, not the
number of links. A wake-up starts no new link after RECEIVE_BUDGET_S of mission time: a
companion that fell behind (a backlog on every link) still sends its heartbeat and runs
its tick, and reads the links left first at the next wake-up (one link's own drain is
not cut).
A link whose socket fails is marked dead (its vehicles go stale, the others are served
on); every link dead, no message for SILENCE_TIMEOUT_S or no position for
POSITION_SILENCE_S (wall) stops the run.
"""

from __future__ import annotations

import selectors
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any, Protocol

import numpy as np

from companion.live import messages
from companion.live.clock import MissionClock
from companion.live.commands import CommandTracker, PendingCommand
from companion.live.errors import AbortRequested, LinkError, VehicleLostError
from companion.live.events import EventLog
from companion.live.forward import Forwarder
from companion.live.link_delay import DEFAULT_BOUND_S, LinkDelays
from companion.live.messages import Outgoing, SetpointBatch
from companion.live.router import Router
from companion.live.vehicle_state import VehicleState
from mavlink_wire.mavlink_enums import GCS_SYSID

HEARTBEAT_PERIOD_S = 1.0
SILENCE_TIMEOUT_S = 5.0  # wall seconds without any message from any vehicle: the run stops
POSITION_SILENCE_S = 5.0  # wall seconds without a position from any vehicle (heartbeats or not): stop
WALL_DEADLINE_SLACK = 1.25  # a mission-time wait also ends after this x its length in (rate-scaled) wall time
WALL_RATE_FLOOR = 0.5  # ...with the clock rate taken as at least this (a stuck vehicle clock reads ~0)
SILENCE_CHECK_S = 0.1  # wall seconds between two checks of the position silence (an O(N) count)
# mission seconds one wake-up may spend reading links before the heartbeat and the tick run (the links
# left are read first at the next wake-up): two 20 Hz ticks, well inside the tightest setpoint time-out
# (PX4's COM_OF_LOSS_T, 1 s) and the GCS failsafes, however far behind the companion fell. Checked between
# links: one link's drain (Link.receive's limit of datagrams, or one TCP read) is not cut
RECEIVE_BUDGET_S = 0.1


class LinkLike(Protocol):
    url: str

    def fileno(self) -> int | None: ...

    def receive(self) -> list: ...

    def send(self, out: Outgoing, peer: object = None) -> None: ...

    def send_setpoints(self, batch: SetpointBatch, rows: list[int], peers: list) -> None: ...

    def write_raw(self, packet: bytes, peer: object = None) -> bool: ...

    def close(self) -> None: ...


class LinkWaiter:
    """Waits for data on many links with one selector (epoll on Linux).

    ``waiter(links, timeout_s)`` returns the links that have data, plus every link without
    a descriptor (a TCP client between reconnections: it is read on each wake-up, which
    drives its reconnection). The descriptors are registered once per list of links (the
    runtime passes the same list until a link dies); only links whose descriptor can
    change (``fixed_fd`` false: TCP clients, serial ports) are checked on each call."""

    def __init__(self) -> None:
        self._sel = selectors.DefaultSelector()
        self._links: Sequence[LinkLike] | None = None
        self._fd: dict[int, int | None] = {}  # id(link) -> registered descriptor
        self._unstable: list[LinkLike] = []
        self._no_fd: list[LinkLike] = []

    def _register(self, link: LinkLike) -> None:
        fd = link.fileno()
        self._fd[id(link)] = fd
        if fd is None:
            self._no_fd.append(link)
        else:
            self._sel.register(fd, selectors.EVENT_READ, link)

    def _sync(self, links: Sequence[LinkLike]) -> None:
        if links is not self._links:
            for key in list(self._sel.get_map().values()):
                self._sel.unregister(key.fd)
            self._fd, self._no_fd = {}, []
            self._links = links
            self._unstable = [link for link in links if not getattr(link, "fixed_fd", False)]
            for link in links:
                self._register(link)
            return
        for link in self._unstable:
            fd = link.fileno()
            old = self._fd[id(link)]
            if fd != old:
                if old is None:
                    self._no_fd.remove(link)
                else:
                    self._sel.unregister(old)
                self._register(link)

    def __call__(self, links: Sequence[LinkLike], timeout_s: float) -> list[LinkLike]:
        self._sync(links)
        if not self._sel.get_map():
            time.sleep(max(0.0, min(timeout_s, 0.01)))
            return list(self._no_fd)
        try:
            events = self._sel.select(max(0.0, timeout_s))
        except (OSError, ValueError, InterruptedError):  # a descriptor closed under us: read everything
            return list(links)
        return [key.data for key, _ in events] + self._no_fd

    def close(self) -> None:
        self._sel.close()


def _link_counters(link: Any) -> dict[str, Any]:
    """A link's counters for summary.json, with the message ids its dialect lacks (by id) if any."""
    out: dict[str, Any] = dict(getattr(link, "counters", {}))
    unknown = getattr(link, "unknown_ids", None)
    if unknown:
        out["unknown_ids"] = dict(sorted(unknown.items()))
    return out


COMMAND_DELAY_CAP_S = 30.0  # wall seconds a command's time-out is stretched by its link's round trip, at most


class Runtime:
    """Links, vehicles (by (network, sysid)), the mission clock, the command tracker, the jobs.

    ``wait(links, timeout_s)`` blocks until a link has data; it returns the links to read
    (None: read them all). Default: a :class:`LinkWaiter`."""

    def __init__(
        self,
        links: dict[str, LinkLike],
        vehicles: list[VehicleState],
        urls: dict[str, str],
        clock: MissionClock,
        events: EventLog,
        wait: Callable[[Sequence[LinkLike], float], Iterable[LinkLike] | None] | None = None,
        own_sysid: int = GCS_SYSID,
        networks: dict[str, str] | None = None,
        network_links: dict[str, Sequence[str]] | None = None,
        delay_bound_s: float = DEFAULT_BOUND_S,
    ) -> None:
        """``delay_bound_s``: the link delay (mission seconds) over which a vehicle is late (link_delay.py)."""
        self.links, self.vehicles, self.urls = links, vehicles, urls
        self.delays = LinkDelays(delay_bound_s)
        for v in vehicles:
            v.on_timesync = self._timesync_reply
        self.clock, self.events = clock, events
        self._wait = wait if wait is not None else LinkWaiter()
        networks = dict(networks or {})
        for v in vehicles:
            v.network = networks.get(urls[v.name], urls[v.name])
        self._network_urls = {net: list(u) for net, u in (network_links or {}).items()}  # radios, routers
        self.router = Router(
            {v.key: v for v in vehicles}, log=events.log, own_sysid=own_sysid, wall=clock.wall, networks=networks
        )
        self.source_stale_s = 1.0  # mission seconds a vehicle's source is silent before another may take over
        self.forwarder: Forwarder | None = None  # --forward: ground stations alongside
        self.commands = CommandTracker(self.send_to, clock.wall, events.log, delay_of=self._command_delay_s)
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
        self._last_silence_check = -1e9
        self.woke_s = time.perf_counter()
        self._waitable: list[LinkLike] = []
        self._waitable_of: tuple | None = None  # what the waitable list was built from
        self._unread: list[LinkLike] = []  # links a wake-up's receive budget left, read first at the next
        self.receive_cut = 0  # wake-ups whose receive budget ran out

    # ------------------------------------------------------------ sending

    def route(self, vehicle: VehicleState) -> tuple[LinkLike, object]:
        """The link and peer address a vehicle is heard from (the router's binding), else
        its configured link and every peer of it."""
        src = self.router.sources.get(vehicle.key)
        if src is not None and src.link in self.links:
            return self.links[src.link], src.peer
        return self.links[self.urls[vehicle.name]], None

    def routes(self, vehicle: VehicleState) -> list[tuple[LinkLike, object]]:
        """Where to send: the bound source, else the configured link and the other links
        of the vehicle's network (every peer of each); dead links left out."""
        src = self.router.sources.get(vehicle.key)
        if src is not None and src.link in self.links:
            out = [(self.links[src.link], src.peer)]
        else:
            url = self.urls[vehicle.name]
            radios = [u for u in self._network_urls.get(vehicle.network, ()) if u != url and u in self.links]
            out = [(self.links[u], None) for u in [url, *radios]]
        return [(link, peer) for link, peer in out if link.url not in self.dead_links]

    def link_of(self, vehicle: VehicleState) -> LinkLike:
        return self.route(vehicle)[0]

    def send_to(self, vehicle: VehicleState, out: Outgoing) -> None:
        for link, peer in self.routes(vehicle):
            link.send(out, peer)

    def send_setpoints(self, vehicles: Sequence[VehicleState], batch: SetpointBatch) -> None:
        """Row i of ``batch`` to ``vehicles[i]``, routed as send_to routes (the bound source
        first: one dict look-up per vehicle); each link gets its rows in one call, which
        writes the frames to one peer together (Link.send_setpoints)."""
        sources, links, dead = self.router.sources, self.links, self.dead_links
        per_link: dict[str, tuple[LinkLike, list[int], list]] = {}  # url -> (link, rows, peers)
        for i, v in enumerate(vehicles):
            src = sources.get(v.key)
            bound = src is not None and src.link in links and src.link not in dead
            for link, peer in ((links[src.link], src.peer),) if bound else self.routes(v):
                entry = per_link.get(link.url)
                if entry is None:
                    entry = per_link[link.url] = (link, [], [])
                entry[1].append(i)
                entry[2].append(peer)
        for link, rows, peers in per_link.values():
            link.send_setpoints(batch, rows, peers)

    def deliver_raw(self, sysid: int, packet: bytes, network: str | None = None) -> bool:
        """Pass a ground station's packet unchanged to the mission vehicle of ``sysid`` (on
        ``network``, where the ground station is bound to one: system ids repeat across networks)."""
        done = False
        for v in self.vehicles:
            if v.sysid == sysid and (network is None or v.network == network):
                for link, peer in self.routes(v):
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

    def _waiting(self) -> list[LinkLike]:
        """The live links and the forward links, as one list kept while they stay the same
        (so the waiter registers them once; a link only ever goes from live to dead)."""
        forward = self.forwarder.live() if self.forwarder is not None else []
        of = (len(self.links), len(self.dead_links), tuple(map(id, forward)))
        if of != self._waitable_of:
            self._waitable_of = of
            self._waitable = [link for url, link in self.links.items() if url not in self.dead_links] + forward
        return self._waitable

    def _receive_all(self, ready: Iterable[LinkLike] | None = None) -> bool:
        """Receive and route from the ``ready`` links (None: every live link); a link that
        fails is marked dead (its vehicles go stale) and the others are served on. True if
        anything arrived. After RECEIVE_BUDGET_S (mission time, in wall time at the clock's
        rate) the links not yet read are left for the next wake-up, where they come first:
        a backlog delays neither the heartbeat nor the tick, and starves no link."""
        got = False
        vehicle_links = list(self.links.values() if ready is None else ready)
        if self._unread:
            first = set(map(id, self._unread))
            vehicle_links = self._unread + [link for link in vehicle_links if id(link) not in first]
            self._unread = []
        wall = self.clock.wall
        deadline = wall() + RECEIVE_BUDGET_S / max(self.clock.rate, 1.0)
        for k, link in enumerate(vehicle_links):
            if wall() > deadline:
                self._unread = vehicle_links[k:]
                self.receive_cut += 1
                if self.receive_cut == 1:
                    self.events.log(
                        f"companion behind its links: reading stopped after {RECEIVE_BUDGET_S:g} mission s with "
                        f"{len(self._unread)} links left for the next wake-up, so the heartbeat and the tick "
                        f"run (counted as receive_budget_cut in summary.json)"
                    )
                break
            url = link.url
            if url in self.dead_links or self.links.get(url) is not link:  # a forward link is read below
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
        if wall - self._last_silence_check < SILENCE_CHECK_S:
            return
        self._last_silence_check = wall
        positions = sum(v.positions for v in self.vehicles)
        if positions != self._positions_seen:
            self._positions_seen, self._last_position_wall = positions, wall
        elif (
            self._last_position_wall is not None
            and wall - self._last_position_wall > self.position_silence_s
            and self.abort_armed
        ):
            raise VehicleLostError(f"no position from any vehicle for {self.position_silence_s:g} s: telemetry lost")

    def _timesync(self) -> None:
        """A TIMESYNC request on every vehicle link when one is due (link_delay.py); not to ground stations."""
        ts1 = self.delays.due(self.clock.now(), self.clock.wall())
        if ts1 is None:
            return
        out = messages.timesync_request(ts1)
        for url, link in self.links.items():
            if url not in self.dead_links:
                link.send(out)

    def _timesync_reply(self, key: object, ts1_ns: int, rx_wall_s: float | None) -> None:
        rx = rx_wall_s if rx_wall_s is not None else self.clock.wall()
        self.delays.reply(key, ts1_ns, rx, self.clock.rate)

    def _command_delay_s(self, v: VehicleState) -> float:
        """Wall seconds a command to ``v`` and its ack take there and back: its last measured round
        trip (not the age of unanswered requests, which a dead link grows without end), at most
        COMMAND_DELAY_CAP_S."""
        return min(self.delays.last_rtt_s(v.key) / max(self.clock.rate, 1.0), COMMAND_DELAY_CAP_S)

    def late(self) -> np.ndarray:
        """(N,) whether each vehicle's link delay exceeds the bound (link_delay.py), vehicle order."""
        wall, rate = self.clock.wall(), self.clock.rate
        return np.array(self.delays.late([v.key for v in self.vehicles], wall, rate), dtype=bool)

    def poll(self, timeout_s: float = 0.005) -> None:
        self._heartbeat()
        self._timesync()
        self.router.silence_s = self.source_stale_s / max(self.clock.rate, 1.0)  # wall, as the router counts
        ready = self._wait(self._waiting(), timeout_s)
        self.woke_s = time.perf_counter()  # measured, never decides: the tick latency counts from here
        got = self._receive_all(ready)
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

    def wait_until(
        self, predicate: Callable[[], bool], timeout_s: float, *, wall: bool = False, poll_s: float = 0.005
    ) -> bool:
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

    def run_commands(
        self,
        items: list[tuple[VehicleState, Outgoing, str]],
        *,
        raise_errors: bool = True,
        timeout_s: float = 1.0,
        retries: int = 3,
    ) -> list[PendingCommand]:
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
        if isinstance(self._wait, LinkWaiter):
            self._wait.close()

    def link_report(self) -> dict:
        """Per-link counters, the router's identity figures and the forward relay, for summary.json."""
        out = {
            "links": {url: _link_counters(link) for url, link in self.links.items()},
            "identity": self.router.report(),
            "delay": {"bound_s": self.delays.bound_s, **self.delays.report({v.key: v.name for v in self.vehicles})},
            "receive_budget_cut": self.receive_cut,
        }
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
            hint += (
                f" ({unsigned} unsigned and {bad} wrongly signed messages dropped on {url}: does the vehicle "
                f"sign with this key? see 'companion signing setup')"
            )
    return hint


__all__ = ["Runtime", "LinkWaiter", "check_unexpected"]

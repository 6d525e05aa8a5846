"""Incoming messages: one dispatch keyed by vehicle identity, (network, sysid).

A network is a system-id space: a link of its own (several vehicles may share one: one
radio, one router; a system id heard on another link is another network's, not this
vehicle), or a mission network of one or more links (``networks``: link url -> network
name). Log lines and errors name the mission network a vehicle is on.

Each vehicle is bound to the source its autopilot (component 1) was first heard from:
(link, peer address). Another source of the same identity is
- taken over once the bound one has been silent for ``silence_s`` (wall seconds; before
  take-off at least STRICT_SILENCE_S): a vehicle or radio bridge that comes back from a
  new UDP port;
- the winner at once when it is signed (checked good) and the bound one is not;
- otherwise a second live vehicle claiming the id: before take-off (``strict``) a
  :class:`DuplicateSysidError` that the runner raises, in flight logged and ignored.
Other components (cameras, companions) are taken only from the bound source and never
bind or replace one; the vehicle state reads nothing but STATUSTEXT from them. A handler
that raises costs that one message (counted, the first few logged), never the loop.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from companion.live.errors import DuplicateSysidError
from mavlink_wire.mavlink_enums import AUTOPILOT_COMPID, GCS_SYSID

GCS_SYSIDS_IGNORED = frozenset({GCS_SYSID})  # other ground stations on a shared link
IDENTITY_SETTLE_S = 2.5  # at most this (wall) for two more heartbeats of each vehicle (1 Hz) before flight
STRICT_SILENCE_S = 3.0  # before take-off only heartbeats (1 Hz) may flow: one lost is no reason to switch
VehicleKey = tuple[str, int]  # (network, sysid)


class Handler(Protocol):
    name: str

    def handle(self, msg) -> None: ...


@dataclass
class Source:
    """Where a vehicle is heard from: link url, peer address, last heard (wall), signed."""

    link: str
    peer: Any
    last_wall_s: float
    signed: bool

    def where(self) -> str:
        return self.link + (f" from {self.peer[0]}:{self.peer[1]}" if self.peer else "")


def _where(msg) -> str:
    return msg.link + (f" from {msg.peer[0]}:{msg.peer[1]}" if msg.peer else "")


class Router:
    """Dispatch table (network, sysid) -> handler (a VehicleState).

    ``unknown`` counts messages from system ids no vehicle of that network has (shown in
    hints); ``ignored`` counts, per vehicle name, messages refused from a second source;
    ``switches`` counts source changes; ``errors`` handler exceptions; ``duplicate`` is the
    first duplicate while ``strict``."""

    def __init__(
        self,
        handlers: dict[VehicleKey, Handler],
        log: Callable[[str], None] = lambda s: None,
        own_sysid: int = GCS_SYSID,
        wall: Callable[[], float] = time.monotonic,
        networks: dict[str, str] | None = None,
    ) -> None:
        self.handlers = dict(handlers)
        self.networks = dict(networks or {})
        self._log, self._own, self._wall = log, own_sysid, wall
        self.sources: dict[VehicleKey, Source] = {}
        self.strict = True
        self.silence_s = 1.0
        self.unknown: Counter[int] = Counter()
        self.ignored: Counter[str] = Counter()
        self.switches = 0
        self.errors = 0
        self.duplicate: DuplicateSysidError | None = None
        self._warned: set[tuple[VehicleKey, str]] = set()
        self._rivals: dict[VehicleKey, dict[tuple[str, Any], list[float]]] = {}  # other sources: [first, last] heard
        self._declared = set(self.networks.values())
        self._names_by_sysid: dict[int, list[str]] = {}  # the vehicles of each id, on every network
        for key, h in self.handlers.items():
            self._names_by_sysid.setdefault(key[1], []).append(h.name)

    def network(self, link: str) -> str:
        return self.networks.get(link, link)

    def on_network(self, network: str) -> str:
        """ " on network NAME" for a mission network; "" for a link that is its own network."""
        return f" on network {network}" if network in self._declared else ""

    def _refuse(self, key: VehicleKey, where: str, why: str) -> bool:
        name = self.handlers[key].name
        self.ignored[name] += 1
        if (key, where) not in self._warned:
            self._warned.add((key, where))
            self._log(f"{name}: messages from system id {key[1]}{self.on_network(key[0])} on {where} ignored: {why}")
        return False

    def _switch(self, key: VehicleKey, msg, why: str) -> bool:
        old = self.sources[key]
        self._rivals.pop(key, None)
        self.sources[key] = Source(msg.link, msg.peer, self._wall(), msg.signed)
        self.switches += 1
        self._log(f"{self.handlers[key].name}: now heard on {_where(msg)} instead of {old.where()} ({why})")
        return True

    def _admit(self, key: VehicleKey, msg) -> bool:
        """Is this message the vehicle's own (its bound source, or a legitimate new one)?"""
        now = self._wall()
        src = self.sources.get(key)
        if src is not None and src.link == msg.link and src.peer == msg.peer:
            if msg.compid == AUTOPILOT_COMPID:
                src.last_wall_s = now
                src.signed = src.signed or msg.signed
                if self._rivals:
                    self._check_rivals(key, now)
            return True
        if msg.compid != AUTOPILOT_COMPID:
            return self._refuse(
                key,
                _where(msg),
                f"component {msg.compid} is not the vehicle's autopilot (only its own source is trusted)",
            )
        if src is None:
            self.sources[key] = Source(msg.link, msg.peer, now, msg.signed)
            return True
        if msg.signed and not src.signed:
            return self._switch(key, msg, "its messages are signed, the others' are not")
        if src.signed and not msg.signed:
            return self._refuse(key, _where(msg), f"unsigned, while {src.where()} signs")
        silent_s = now - src.last_wall_s
        if silent_s > self._silence_s():
            return self._switch(key, msg, f"the old source silent for {silent_s:.1f} s")
        seen = self._rivals.setdefault(key, {}).setdefault((msg.link, msg.peer), [now, now])
        seen[1] = now
        if src.last_wall_s > seen[0]:  # the bound source spoke after this one appeared: both live
            self._two_live(key, _where(msg))
        else:
            self.ignored[self.handlers[key].name] += 1
        return False  # held back until the bound source has been silent for silence_s

    def _silence_s(self) -> float:
        return max(self.silence_s, STRICT_SILENCE_S) if self.strict else self.silence_s

    def _check_rivals(self, key: VehicleKey, now: float) -> None:
        """The bound source spoke: a rival heard within silence_s is a second live vehicle."""
        for (link, peer), (first, last) in self._rivals.get(key, {}).items():
            if first < now and now - last <= self._silence_s():
                self._two_live(key, Source(link, peer, last, False).where(), count=False)
                return

    def _two_live(self, key: VehicleKey, where: str, count: bool = True) -> None:
        src = self.sources[key]
        if self.strict:
            if self.duplicate is None:
                self.duplicate = DuplicateSysidError(
                    f"two vehicles report system id {key[1]}{self.on_network(key[0])} (expected for "
                    f"{self.handlers[key].name}): "
                    f"on {src.where()} and on {where}; give each vehicle its own id (SYSID_THISMAV / MAV_SYS_ID)"
                )
                self._log(str(self.duplicate))
        elif count:
            self._refuse(key, where, f"a second live source of the id (the vehicle is on {src.where()})")

    def _unknown(self, msg) -> None:
        if msg.sysid == self._own or msg.sysid in GCS_SYSIDS_IGNORED:
            return
        if self.unknown[msg.sysid] == 0:
            owners = self._names_by_sysid.get(msg.sysid, [])
            tail = (
                f" ({owners[0]}'s id, but {owners[0]} is not connected there)"
                if len(owners) == 1
                else f" (the id of {', '.join(owners)}, none of them connected there)"
                if owners
                else ""
            )
            self._log(
                f"messages from unexpected system id {msg.sysid}{self.on_network(self.network(msg.link))} "
                f"on {msg.link}{tail} (ignored)"
            )
        self.unknown[msg.sysid] += 1

    def dispatch(self, msg) -> bool:
        """Hand one message to its vehicle's handler; True if it was the vehicle's."""
        key = (self.network(msg.link), msg.sysid)
        handler = self.handlers.get(key)
        if handler is None:
            self._unknown(msg)
            return False
        if not self._admit(key, msg):
            return False
        try:
            handler.handle(msg)
        except Exception as exc:  # one bad message must not stop the loop
            self.errors += 1
            if self.errors <= 5:
                self._log(
                    f"handler error for {msg.type} from sysid {msg.sysid}{self.on_network(key[0])}: "
                    f"{type(exc).__name__}: {exc}"
                )
        return True

    def dispatch_all(self, msgs) -> list:
        """Dispatch each message; returns those that were a vehicle's (what a GCS may see)."""
        return [msg for msg in msgs if self.dispatch(msg)]

    def report(self) -> dict[str, Any]:
        return {
            "ignored_by_vehicle": dict(self.ignored),
            "source_switches": self.switches,
            "unknown_sysids": {str(k): v for k, v in sorted(self.unknown.items())},
            "handler_errors": self.errors,
        }

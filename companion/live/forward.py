"""A ground station alongside (``--forward URL``): QGroundControl, MAVProxy or Mission Planner
sees the fleet while the companion flies.

Every packet the router took as a vehicle's own is relayed unchanged (its own sysid,
compid, sequence and signature) to every forward link; the companion's heartbeat goes
there too (encoded per forward link, so with that link's own sequence). Read-only by
default: what comes back from a forward link is dropped and counted. With
``--forward-commands`` a message that names a mission vehicle's system id as
``target_system`` is passed, unchanged, to that vehicle (so an operator can switch modes
and take over with the autopilot's own modes); anything else is still dropped. A vehicle
that requires signing takes such a command only if the ground station signs it itself.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

from companion.live.errors import LinkError

LOGGED = 5  # passed or dropped ground-station messages logged one by one


class Forwarder:
    """The forward links, the relay and the policy for what comes back from them."""

    def __init__(self, links: dict, commands: bool = False, log: Callable[[str], None] = lambda s: None) -> None:
        self.links, self.commands, self._log = dict(links), commands, log
        self.counters: Counter[str] = Counter()
        self.dead: dict[str, str] = {}

    def live(self) -> list:
        return [link for url, link in self.links.items() if url not in self.dead]

    def relay(self, msgs) -> None:
        """Relay the vehicles' packets as they came."""
        links = self.live()
        for msg in msgs:
            if not msg.raw:
                continue
            for link in links:
                if link.write_raw(msg.raw):
                    self.counters["relayed"] += 1

    def broadcast(self, out) -> None:
        for link in self.live():
            link.send(out)

    def receive(self) -> list:
        """Messages the ground stations sent (a failing forward link is closed, the flight goes on)."""
        got = []
        for link in self.live():
            try:
                got += link.receive()
            except LinkError as exc:
                self.dead[link.url] = str(exc)
                self._log(f"forward {link.url}: {exc}: no longer relayed")
        return got

    def take(self, msg, deliver: Callable[[int, bytes], bool]) -> None:
        """Pass a ground station's message to the vehicle it targets, or drop it (counted)."""
        target = msg.fields.get("target_system") if self.commands else None
        if not self.commands:
            self._drop(msg, "commands_dropped", "read-only forward link (--forward-commands passes them)")
        elif not target or not msg.raw:
            self._drop(msg, "untargeted_dropped", "it names no target system")
        elif deliver(int(target), msg.raw):
            self.counters["commands_passed"] += 1
            if self.counters["commands_passed"] <= LOGGED:
                self._log(f"forward {msg.link}: {msg.type} from sysid {msg.sysid} passed to system {target}")
        else:
            self._drop(msg, "unknown_target_dropped", f"system {target} is not a mission vehicle")

    def _drop(self, msg, kind: str, why: str) -> None:
        self.counters[kind] += 1
        if self.counters[kind] <= LOGGED and msg.type != "HEARTBEAT":
            self._log(f"forward {msg.link}: {msg.type} from sysid {msg.sysid} dropped: {why}")

    def close(self) -> None:
        for link in self.links.values():
            link.close()

    def report(self) -> dict:
        return {
            "links": {url: dict(getattr(link, "counters", {})) for url, link in self.links.items()},
            **dict(self.counters),
            "dead": dict(self.dead),
        }

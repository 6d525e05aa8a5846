"""A ground station alongside (``--forward URL``): QGroundControl, MAVProxy or Mission Planner
sees the fleet while the companion flies.

Every packet the router took as a vehicle's own is relayed unchanged (its own sysid,
compid, sequence and signature) to every forward link; the companion's heartbeat goes
there too (encoded per forward link, so with that link's own sequence). Read-only by
default: what comes back from a forward link is dropped and counted. With
``--forward-commands`` a message that names a mission vehicle's system id as
``target_system`` is passed, unchanged, to that vehicle if the policy allows it: by default
mode changes, arming and disarming, the land/RTL/hold family and what a ground station
flies a vehicle by hand with (PASSED_MESSAGES, PASSED_COMMANDS), so an operator can take
over with the autopilot's own modes; ``--forward-allow NAME,...`` adds message types or
MAV_CMD names (parameters, mission or fence upload, FTP, signing set-up are refused unless
named). Every refusal is counted by name and logged. A vehicle that requires signing takes
such a command only if the ground station signs it itself.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from companion.live.dialect import mavlink
from companion.live.errors import LinkError
from mavlink_wire.mavlink_enums import GCS_SYSID

LOGGED = 5  # passed or dropped ground-station messages logged one by one

# What a ground station may send through by default: mode, arming, the land/RTL/hold family,
# and flying by hand (QGroundControl's joystick, its Fly view's take-off, go-to, pause, speed)
PASSED_MESSAGES = ("SET_MODE", "MANUAL_CONTROL", "RC_CHANNELS_OVERRIDE")
PASSED_COMMANDS = (
    "MAV_CMD_DO_SET_MODE",
    "MAV_CMD_COMPONENT_ARM_DISARM",
    "MAV_CMD_NAV_LAND",
    "MAV_CMD_NAV_RETURN_TO_LAUNCH",
    "MAV_CMD_NAV_LOITER_UNLIM",
    "MAV_CMD_DO_PAUSE_CONTINUE",
    "MAV_CMD_NAV_TAKEOFF",
    "MAV_CMD_DO_REPOSITION",
    "MAV_CMD_DO_CHANGE_SPEED",
)
COMMAND_MESSAGES = ("COMMAND_LONG", "COMMAND_INT")
_COMMAND_IDS = {entry.name: value for value, entry in mavlink.enums["MAV_CMD"].items()}
_MESSAGE_NAMES = frozenset(cls.msgname for cls in mavlink.mavlink_map.values())


@dataclass(frozen=True)
class ForwardPolicy:
    """Which ground-station messages pass: message types, and for COMMAND_LONG / COMMAND_INT
    the MAV_CMD numbers (a command message passes only for a command listed here)."""

    messages: frozenset[str]
    commands: frozenset[int]

    @classmethod
    def with_allowed(cls, names: Iterable[str] = ()) -> ForwardPolicy:
        """The default policy plus ``names`` (message types or MAV_CMD names); ValueError names
        one that is neither."""
        messages, commands = set(PASSED_MESSAGES), {_COMMAND_IDS[n] for n in PASSED_COMMANDS}
        for name in names:
            if name in _COMMAND_IDS:
                commands.add(_COMMAND_IDS[name])
            elif name in _MESSAGE_NAMES and name not in COMMAND_MESSAGES:
                messages.add(name)
            else:
                raise ValueError(f"{name!r} is neither a MAVLink message type nor a MAV_CMD name")
        return cls(frozenset(messages), frozenset(commands))

    def refused(self, msg_type: str, fields: dict) -> str | None:
        """None if the message passes, else the name it is refused by (its type, or its MAV_CMD)."""
        if msg_type in COMMAND_MESSAGES:
            command = int(fields.get("command", -1))
            if command in self.commands:
                return None
            entry = mavlink.enums["MAV_CMD"].get(command)
            return entry.name if entry is not None else f"{msg_type} command {command}"
        return None if msg_type in self.messages else msg_type


class Forwarder:
    """The forward links, the relay and the policy for what comes back from them."""

    def __init__(
        self,
        links: dict,
        commands: ForwardPolicy | None = None,
        log: Callable[[str], None] = lambda s: None,
        own_sysid: int = GCS_SYSID,
        networks: dict[str, str] | None = None,
        network_of: Callable[[str], str] = lambda link: link,
    ) -> None:
        """``commands``: what passes to the vehicles (None: read-only); ``own_sysid``: the
        companion's system id, which a ground station must not share (``take``); ``networks``:
        forward url -> the mission network it is bound to (it sees that network's vehicles only,
        and its commands reach that network's system id only; unbound: every network's);
        ``network_of``: a vehicle link's network."""
        self.links, self.commands, self._log, self.own_sysid = dict(links), commands, log, own_sysid
        self.networks, self._network_of = dict(networks or {}), network_of
        self.counters: Counter[str] = Counter()
        self.refused: Counter[str] = Counter()  # refused messages by type or MAV_CMD name
        self.dead: dict[str, str] = {}

    def live(self) -> list:
        return [link for url, link in self.links.items() if url not in self.dead]

    def relay(self, msgs) -> None:
        """Relay the vehicles' packets as they came."""
        links = self.live()
        for msg in msgs:
            if not msg.raw:
                continue
            network = self._network_of(msg.link) if self.networks else None
            for link in links:
                bound = self.networks.get(link.url)
                if (bound is None or bound == network) and link.write_raw(msg.raw):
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

    def take(self, msg, deliver: Callable[[int, bytes, str | None], bool]) -> None:
        """Pass a ground station's message to the vehicle it targets, or drop it (counted).

        A ground station speaking as the companion's own system id (MAVProxy and QGroundControl
        default to 255, as the companion does) is indistinguishable from it to the vehicles: its
        commands would seem the companion's. With --forward-commands everything it sends is
        dropped, with a warning naming both ways out (read-only, all is dropped anyway)."""
        if self.commands is not None and msg.sysid == self.own_sysid:
            self.counters["own_sysid_dropped"] += 1
            if self.counters["own_sysid_dropped"] == 1:
                self._log(
                    f"warning: forward {msg.link}: a ground station speaks as system {msg.sysid}, the companion's own "
                    f"id, which the vehicles cannot tell apart: all it sends is dropped (give it another id, "
                    f"e.g. MAVProxy --source-system 254, or the companion another --gcs-sysid)"
                )
            return
        target = msg.fields.get("target_system") if self.commands is not None else None
        refused = self.commands.refused(msg.type, msg.fields) if self.commands is not None else None
        if self.commands is None:
            self._drop(msg, "commands_dropped", "read-only forward link (--forward-commands passes them)")
        elif not target or not msg.raw:
            self._drop(msg, "untargeted_dropped", "it names no target system")
        elif refused is not None:
            self.counters["refused_dropped"] += 1
            self.refused[refused] += 1
            if self.refused[refused] == 1:  # each name once; the counts are in the summary
                self._log(
                    f"forward {msg.link}: {msg.type} from sysid {msg.sysid} refused: {refused} is not allowed "
                    f"(--forward-allow {refused} passes it)"
                )
        elif deliver(int(target), msg.raw, self.networks.get(msg.link)):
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
            "refused": dict(sorted(self.refused.items())),
            "dead": dict(self.dead),
        }

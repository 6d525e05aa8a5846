"""Fakes for the live-mode unit tests: a scripted link, a fake wall clock, message makers."""

from __future__ import annotations

from companion.live.clock import MissionClock
from companion.live.codec import Incoming
from companion.live.events import EventLog
from companion.live.runtime import Runtime
from companion.live.vehicle_state import VehicleState
from formation.mission import Origin


class FakeWall:
    """A wall clock for tests: ``advance(dt)`` moves it."""

    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, dt_s: float) -> None:
        self.t += dt_s


class FakeLink:
    """Records what is sent; ``inbox`` is delivered on the next receive()."""

    def __init__(self, url: str = "udpout:127.0.0.1:1") -> None:
        self.url = url
        self.sent = []
        self.peers = []  # the peer each sent message was addressed to (None: every peer)
        self.raw = []  # packets relayed unchanged, with their peer
        self.inbox: list[Incoming] = []
        self.closed = False

    def fileno(self):
        return None

    def receive(self):
        out, self.inbox = self.inbox, []
        return out

    def send(self, out, peer=None) -> None:
        self.sent.append(out)
        self.peers.append(peer)

    def send_setpoints(self, batch, rows, peers) -> None:
        for i, peer in zip(rows, peers):
            self.send(batch.outgoing(i), peer)

    def write_raw(self, packet, peer=None) -> bool:
        self.raw.append((packet, peer))
        return True

    def close(self) -> None:
        self.closed = True


def msg(type_: str, sysid: int = 1, compid: int = 1, link: str = "udpout:127.0.0.1:1", peer=None, **fields):
    return Incoming(type_, sysid, compid, fields, link, peer)


def heartbeat(sysid=1, autopilot=3, custom_mode=0, base_mode=1, **kw):
    return msg(
        "HEARTBEAT",
        sysid,
        type=2,
        autopilot=autopilot,
        base_mode=base_mode,
        custom_mode=custom_mode,
        system_status=3,
        mavlink_version=3,
        **kw,
    )


def ack(sysid, command, result=0, **kw):
    return msg("COMMAND_ACK", sysid, command=command, result=result, progress=0, **kw)


def make_runtime(n=2, wait=None, urls=None):
    """Runtime with n vehicles on one FakeLink and a fake wall clock advanced by each wait."""
    wall = FakeWall(100.0)
    clock = MissionClock(wall)
    events = EventLog(None, clock.now)
    link = FakeLink()
    vehicles = [VehicleState(f"v{i + 1}", i + 1, i, Origin(), clock.now, clock.observe, events.log) for i in range(n)]
    hooks = []

    def fake_wait(links, timeout_s):
        wall.advance(max(timeout_s, 0.001))
        for hook in hooks:
            hook()

    rt = Runtime(
        {link.url: link}, vehicles, urls or {v.name: link.url for v in vehicles}, clock, events, wait=wait or fake_wait
    )
    return rt, link, wall, hooks

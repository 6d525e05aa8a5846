"""The event loop at fleet size: one epoll selector over more links than select() can
watch (1,024 descriptors), reading only the links with data."""

from __future__ import annotations

import resource
import select
import socket

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.live import messages
from companion.live.clock import MissionClock
from companion.live.codec import open_links
from companion.live.events import EventLog
from companion.live.runtime import LinkWaiter, Runtime
from companion.live.transport import reserve_descriptors
from companion.live.vehicle_state import VehicleState
from formation.mission import Origin
from live_fakes import FakeLink, FakeWall

LINKS = 1100


@pytest.fixture()
def fleet_links():
    """LINKS udpout links, each to its own bound peer socket (a simulated vehicle)."""
    reserve_descriptors(2 * LINKS)
    peers = []
    try:
        for _ in range(LINKS):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            peers.append(s)
        links = open_links([f"udpout:127.0.0.1:{s.getsockname()[1]}" for s in peers], None)
        for link, s in zip(links.values(), peers):  # a udpout socket is bound by its first send
            link.send(messages.heartbeat_gcs())
            s.recv(512)
        yield links, peers
        for link in links.values():
            link.close()
    finally:
        for s in peers:
            s.close()


def _heartbeat(sysid: int) -> bytes:
    return mavlink.MAVLink_heartbeat_message(2, 3, 129, 4, 4, 3).pack(mavlink.MAVLink(None, sysid, 1))


def _addr(link) -> tuple[str, int]:
    return link.transport.sock.getsockname()


def test_the_waiter_watches_descriptors_beyond_selects_limit(fleet_links):
    links, peers = fleet_links
    ordered = list(links.values())
    assert max(link.fileno() for link in ordered) >= 1024  # what select.select cannot take
    with pytest.raises(ValueError):
        select.select([ordered[-1].fileno()], [], [], 0)
    waiter = LinkWaiter()
    try:
        assert waiter(ordered, 0.0) == []  # nothing arrived
        peers[1050].sendto(_heartbeat(7), _addr(ordered[1050]))
        assert waiter(ordered, 2.0) == [ordered[1050]]  # that link only: the others are not read
        assert [m.type for m in ordered[1050].receive()] == ["HEARTBEAT"]
        assert waiter(ordered, 0.0) == []
    finally:
        waiter.close()


def test_a_runtime_hears_a_fleet_on_1100_links_reading_only_those_with_data(fleet_links):
    links, peers = fleet_links
    urls = list(links)
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    vehicles = [VehicleState(f"v{i}", 1 + i % 254, i, Origin(), clock.now, clock.observe) for i in range(LINKS)]
    rt = Runtime(links, vehicles, {v.name: urls[i] for i, v in enumerate(vehicles)}, clock, EventLog(None))
    reads = {"n": 0}
    for link in links.values():
        original = link.receive

        def counted(limit=512, original=original):
            reads["n"] += 1
            return original(limit)

        link.receive = counted
    try:
        for i in range(0, LINKS, 2):  # every other vehicle speaks
            peers[i].sendto(_heartbeat(1 + i % 254), _addr(links[urls[i]]))
        for _ in range(200):
            rt.poll(0.5)
            if sum(v.heartbeats for v in vehicles) == LINKS // 2:
                break
        assert [v.heartbeats for v in vehicles] == [1 - i % 2 for i in range(LINKS)]
        assert reads["n"] <= LINKS // 2 + 50  # a read per link that had data, give or take a split wake-up
    finally:
        rt._wait.close()


def test_a_link_without_a_descriptor_is_read_on_every_wake_up_and_a_new_one_is_watched():
    """A TCP client between reconnections has no descriptor: it is read anyway (that drives
    the reconnection); once it has one again, the waiter watches it."""
    a, b = socket.socketpair()
    link = FakeLink("tcp:127.0.0.1:5760")
    link.fixed_fd = False
    fd = {"now": None}
    link.fileno = lambda: fd["now"]
    waiter = LinkWaiter()
    try:
        links = [link]
        assert waiter(links, 0.0) == [link]
        fd["now"] = a.fileno()
        assert waiter(links, 0.0) == []  # registered now, and nothing to read
        b.send(b"x")
        assert waiter(links, 1.0) == [link]
    finally:
        waiter.close()
        a.close()
        b.close()


def test_descriptors_are_reserved_up_to_the_hard_limit():
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard != resource.RLIM_INFINITY and hard < 4096:
        pytest.skip(f"hard limit of open files {hard}")
    resource.setrlimit(resource.RLIMIT_NOFILE, (1024, hard))
    try:
        reserve_descriptors(3000)
        assert resource.getrlimit(resource.RLIMIT_NOFILE)[0] >= 3000
        if hard != resource.RLIM_INFINITY:
            with pytest.raises(OSError, match="the hard limit is"):
                reserve_descriptors(hard + 1)
    finally:
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))


def test_a_wake_up_behind_a_backlog_stops_reading_at_its_budget_and_reads_the_rest_first_next():
    """Ten links with data, each taking 0.04 s of wall time to drain (a companion seconds
    behind): one wake-up reads links until RECEIVE_BUDGET_S (0.1 s) has passed, so the
    heartbeat and the tick (the jobs) run after 0.12 s, not 0.4 s; the links left are read
    first at the next wake-up, so no link starves."""
    from companion.live.runtime import RECEIVE_BUDGET_S

    wall = FakeWall(100.0)
    clock = MissionClock(wall)
    read: list[str] = []

    class SlowLink(FakeLink):
        def receive(self):
            read.append(self.url)
            wall.advance(0.04)
            return []

    links = {f"udpout:127.0.0.1:{i + 1}": SlowLink(f"udpout:127.0.0.1:{i + 1}") for i in range(10)}
    vehicles = [VehicleState(f"v{i + 1}", i + 1, i, Origin(), clock.now, clock.observe) for i in range(10)]
    urls = {v.name: url for v, url in zip(vehicles, links)}
    ticks: list[float] = []
    events = EventLog(None)
    rt = Runtime(links, vehicles, urls, clock, events, wait=lambda links, timeout_s: None)
    rt.jobs.append(lambda: ticks.append(wall.t))
    start = wall.t
    rt.poll()
    cut = int(RECEIVE_BUDGET_S // 0.04) + 1  # links read before the budget is seen spent: 0, 0.04, 0.08 s in
    assert read == list(links)[:cut] and rt.receive_cut == 1
    assert ticks == [pytest.approx(start + 0.04 * cut)]
    for _ in range(3):
        rt.poll()
    names = list(links)
    assert read == (names * 2)[: 4 * cut]  # in turn, each wake-up going on where the last stopped: none starves
    assert rt.link_report()["receive_budget_cut"] == 4
    assert sum("companion behind its links" in line for line in events.lines) == 1  # said once, counted after

"""A companion that falls behind: its loop stalled mid-flight reads the positions sent
meanwhile in one wake-up, and judges each by the time the kernel received it."""

from __future__ import annotations

import socket
import sys
import threading
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.live.clock import RATE_TOL, MissionClock
from companion.live.codec import open_links
from companion.live.events import EventLog
from companion.live.runtime import Runtime
from companion.live.vehicle_state import VehicleState
from formation.mission import Origin
from live_procs import free_udp_port

VEHICLES = 10
PERIOD_S = 0.05  # 20 Hz
STALL_S = 2.5  # longer than RATE_WINDOW_S (2 s): judged at the read, every rate window would hold one wall time
BEFORE_S, AFTER_S = 1.0, 1.0  # flying before the stall (rates known after RATE_MIN_SPAN_S) and after it


class Vehicles(threading.Thread):
    """VEHICLES vehicles, each from its own socket to its own companion port, sending
    GLOBAL_POSITION_INT at 20 Hz, stamped with their own clocks (boots 7 s apart) at the
    moment they send; ``sent[k]`` counts vehicle k's datagrams."""

    def __init__(self, ports: list[int]) -> None:
        super().__init__(daemon=True)
        self.ports = ports
        self.socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in ports]
        self.mavs = [mavlink.MAVLink(None, k + 1, 1) for k in range(len(ports))]
        self.sent = [0] * len(ports)
        self.done = threading.Event()

    def run(self) -> None:
        t0 = time.monotonic()
        n = 0
        while not self.done.wait(max(0.0, t0 + n * PERIOD_S - time.monotonic())):  # the vehicles' own rate
            for k, (sock, mav, port) in enumerate(zip(self.socks, self.mavs, self.ports)):
                boot_ms = round((5.0 + 7.0 * k + time.monotonic() - t0) * 1e3)
                gpi = mavlink.MAVLink_global_position_int_message(
                    boot_ms, 473977420, 85455940, 500000, 10000, 0, 0, 0, 0
                )
                sock.sendto(gpi.pack(mav), ("127.0.0.1", port))
                self.sent[k] += 1
            n += 1

    def stop(self) -> None:
        self.done.set()
        self.join()
        for sock in self.socks:
            sock.close()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="kernel receive stamps (SO_TIMESTAMPNS) are Linux's")
def test_a_loop_stalled_mid_flight_keeps_every_position_sent_meanwhile_and_after():
    """The loop blocks once for STALL_S (a job that hangs) while 10 vehicles send at 20 Hz on
    real UDP: the backlog read in one wake-up and everything after it is believed (no
    time_jump storm, no position lost), the clock's rate stays within RATE_TOL of 1 and
    mission time keeps pace with the wall clock."""
    clock = MissionClock()
    events = EventLog(None, clock.now)
    ports = [free_udp_port() for _ in range(VEHICLES)]
    urls = {f"v{k + 1}": f"udpin:127.0.0.1:{port}" for k, port in enumerate(ports)}
    links = open_links(list(urls.values()), None, wall=clock.wall)
    vehicles = [
        VehicleState(f"v{k + 1}", k + 1, k, Origin(), clock.now, clock.observe, events.log) for k in range(VEHICLES)
    ]
    rt = Runtime(links, vehicles, urls, clock, events)
    stalled: list[tuple[float, float]] = []  # (mission, wall) time of the stall

    def stall_once() -> None:
        if not stalled and clock.wall() - start >= BEFORE_S:
            stalled.append((clock.now(), clock.wall()))
            time.sleep(STALL_S)  # the stall under test (the companion busy elsewhere), no synchronisation

    rt.jobs.append(stall_once)
    sender = Vehicles(ports)
    start = clock.wall()
    sender.start()
    try:
        while clock.wall() - start < BEFORE_S + STALL_S + AFTER_S:
            rt.poll(PERIOD_S)
        t_mission, w = clock.now(), clock.wall()
        sender.stop()
        rt.wait_until(lambda: [v.positions for v in vehicles] == sender.sent, 2.0, wall=True)  # the last in flight
        assert {v.name: dict(v.rejected) for v in vehicles if v.rejected} == {}
        assert [v.positions for v in vehicles] == sender.sent  # loopback at 20 Hz x 10 loses nothing
        assert abs(clock.rate - 1.0) <= RATE_TOL
        # mission time at the stall plus the wall time since (rate 1), within two periods: the
        # freshest sample is at most a period old, plus the poll's wait
        assert t_mission - stalled[0][0] == pytest.approx(w - stalled[0][1], abs=2 * PERIOD_S)
    finally:
        if sender.is_alive():
            sender.stop()
        rt._wait.close()
        for link in links.values():
            link.close()

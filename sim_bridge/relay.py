"""A UDP relay between a client and one simulated vehicle, for link faults the simulator's own
options do not make: a radio that holds packets back, forges them or replays them elsewhere.

The client sends to ``port``; the relay sends on to the vehicle's port and back to the last
client address it heard. Subclasses decide what passes by overriding :meth:`UdpRelay.up`
(client to vehicle) and :meth:`UdpRelay.down` (vehicle to client): each returns the datagram
to deliver now, or None, and may :meth:`UdpRelay.later` deliver one (on this relay or from
another relay's thread) at a given time. One thread per relay; 127.0.0.1 only.
"""

from __future__ import annotations

import heapq
import itertools
import selectors
import socket
import threading
import time

UP, DOWN = "up", "down"


class UdpRelay:
    """Passes every datagram unchanged, both ways (see the module docstring)."""

    def __init__(self, vehicle_port: int) -> None:
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.port: int = self.front.getsockname()[1]
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.connect(("127.0.0.1", vehicle_port))
        self.peer: tuple[str, int] | None = None
        self._queue: list[tuple[float, int, str, bytes]] = []
        self._order = itertools.count()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def up(self, data: bytes) -> bytes | None:
        """A datagram from the client: what to send the vehicle now (None: nothing)."""
        return data

    def down(self, data: bytes) -> bytes | None:
        """A datagram from the vehicle: what to send the client now (None: nothing)."""
        return data

    def later(self, at_monotonic_s: float, way: str, data: bytes) -> None:
        """Deliver ``data`` towards the vehicle (``UP``) or the client (``DOWN``) at that time, in order."""
        with self._lock:
            heapq.heappush(self._queue, (at_monotonic_s, next(self._order), way, data))

    def _send(self, way: str, data: bytes) -> None:
        if way == UP:
            self.back.send(data)
        elif self.peer is not None:
            self.front.sendto(data, self.peer)

    def _due(self) -> float:
        """Sends what is due; returns the seconds until the next (at most 10 ms: new work may come)."""
        now = time.monotonic()
        with self._lock:
            due = []
            while self._queue and self._queue[0][0] <= now:
                due.append(heapq.heappop(self._queue))
            wait = min(0.01, self._queue[0][0] - now) if self._queue else 0.01
        for _, _, way, data in due:
            self._send(way, data)
        return max(wait, 0.0)

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.front, selectors.EVENT_READ, UP)
        sel.register(self.back, selectors.EVENT_READ, DOWN)
        while not self._stop.is_set():
            for key, _ in sel.select(self._due()):
                try:
                    if key.data == UP:
                        data, self.peer = self.front.recvfrom(65536)
                        out = self.up(data)
                    else:
                        out = self.down(self.back.recv(65536))
                except OSError:  # the vehicle's port closed (its simulator stopped): nothing to relay
                    continue
                if out is not None:
                    self._send(key.data, out)
        sel.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.front.close()
        self.back.close()


class HoldBack(UdpRelay):
    """Once :meth:`start` is called, every datagram is delivered ``delay_s`` late, both ways, in order."""

    def __init__(self, vehicle_port: int, delay_s: float) -> None:
        self.delay_s, self.holding = delay_s, False
        super().__init__(vehicle_port)

    def start(self) -> None:
        self.holding = True

    def up(self, data: bytes) -> bytes | None:
        return self._hold(UP, data)

    def down(self, data: bytes) -> bytes | None:
        return self._hold(DOWN, data)

    def _hold(self, way: str, data: bytes) -> bytes | None:
        if not self.holding:
            return data
        self.later(time.monotonic() + self.delay_s, way, data)
        return None


class ReplayOnto(UdpRelay):
    """A hostile radio that hears this vehicle and talks on another's link: from :meth:`start`
    on, every ``every_s`` it takes one datagram this vehicle sent (passed on unchanged) and
    delivers a copy ``delay_s`` later to the client of ``other`` (a relay of another
    vehicle), as if the other vehicle's link had carried it. ``replayed`` counts the copies."""

    def __init__(self, vehicle_port: int, other: UdpRelay, every_s: float = 1.0, delay_s: float = 0.5) -> None:
        self.other, self.every_s, self.delay_s = other, every_s, delay_s
        self.replayed, self._next = 0, float("inf")
        super().__init__(vehicle_port)

    def start(self) -> None:
        self._next = time.monotonic()

    def down(self, data: bytes) -> bytes | None:
        now = time.monotonic()
        if now >= self._next:
            self._next = now + self.every_s
            self.other.later(now + self.delay_s, DOWN, data)
            self.replayed += 1
        return data

"""MAVLink links: the only module of ``companion`` that imports pymavlink.

A :class:`Link` wraps one pymavlink connection (opened by ``mavutil.mavlink_connection``),
encodes :class:`~companion.live.messages.Outgoing` data, decodes incoming datagrams into
:class:`Incoming` records and writes every message in and out to a shared
:class:`Tlog` (the 8-byte big-endian microsecond stamp + raw packet format that
mavlogdump and MAVExplorer read).
"""

from __future__ import annotations

import errno
import os
import re
import socket
import struct
import time
from dataclasses import dataclass
from typing import Any, BinaryIO

os.environ.setdefault("MAVLINK20", "1")  # speak MAVLink 2 from the first packet

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from companion.live.errors import ConnectionStringError, LinkError  # noqa: E402
from companion.live.messages import Outgoing  # noqa: E402

GCS_COMPONENT_ID = 190  # MAV_COMP_ID_MISSIONPLANNER
CONNECTION_FORMS = "udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or serial:DEVICE[:BAUD]"
_HOST_PORT = re.compile(r"^(?P<host>[A-Za-z0-9_.\-]+|\[[0-9a-fA-F:]+\]):(?P<port>\d{1,5})$")


@dataclass(frozen=True)
class ConnectionSpec:
    """A parsed connection string: kind (udpin, udpout, tcp, tcpin, serial), device for
    pymavlink ("udpout:127.0.0.1:14560", "/dev/ttyUSB0") and baud (serial only)."""

    kind: str
    device: str
    baud: int = 115200


def parse_connection(text: str) -> ConnectionSpec:
    """Check a connection string; raises ConnectionStringError with a one-line message."""
    if not isinstance(text, str) or not text.strip():
        raise ConnectionStringError(f"bad connection string {text!r}: expected {CONNECTION_FORMS}")
    text = text.strip()
    kind, _, rest = text.partition(":")
    if kind == "udp":
        kind = "udpin"
    if kind in ("udpin", "udpout", "tcp", "tcpin"):
        match = _HOST_PORT.match(rest)
        if not match or not 0 < int(match["port"]) < 65536:
            raise ConnectionStringError(f"bad connection string {text!r}: {kind} needs HOST:PORT with a port 1-65535")
        return ConnectionSpec(kind, f"{kind}:{rest}")
    if kind == "serial" or text.startswith("/dev/") or re.match(r"^COM\d+", text):
        body = rest if kind == "serial" else text
        device, sep, baud = body.rpartition(":") if re.search(r"[:,]\d+$", body) else (body, "", "")
        if not sep and "," in body:
            device, _, baud = body.rpartition(",")
        if not device:
            raise ConnectionStringError(f"bad connection string {text!r}: serial needs a device, e.g. serial:/dev/ttyUSB0:57600")
        if baud and (not baud.isdigit() or int(baud) <= 0):
            raise ConnectionStringError(f"bad connection string {text!r}: baud must be a positive integer")
        return ConnectionSpec("serial", device, int(baud) if baud else 57600)
    raise ConnectionStringError(f"bad connection string {text!r}: expected {CONNECTION_FORMS}")


def _resolve(spec: ConnectionSpec, url: str) -> None:
    """A network link's host must resolve (pymavlink would fail later, or silently for udpout)."""
    if spec.kind not in ("udpin", "udpout", "tcp", "tcpin"):
        return
    host, _, port = spec.device.split(":", 1)[1].rpartition(":")
    host = host.strip("[]")
    try:
        socket.getaddrinfo(host, int(port), 0, socket.SOCK_DGRAM if spec.kind.startswith("udp") else socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as exc:
        reason = exc.strerror if isinstance(exc, socket.gaierror) and exc.strerror else str(exc)
        raise LinkError(f"cannot open {url}: host {host!r} does not resolve ({reason})") from None


class Tlog:
    """Telemetry log of every message in and out, in the .tlog format; flushed every
    ``flush_s`` seconds and on close (so a crash loses at most that much)."""

    def __init__(self, path: str | os.PathLike, flush_s: float = 0.5) -> None:
        self._fh: BinaryIO | None = open(path, "wb")
        self._flush_s = flush_s
        self._last_flush = time.monotonic()
        self.count = 0

    def write(self, packet: bytes, t_unix_s: float | None = None) -> None:
        if self._fh is None:
            return
        usec = int((time.time() if t_unix_s is None else t_unix_s) * 1e6) & ~3
        self._fh.write(struct.pack(">Q", usec) + bytes(packet))
        self.count += 1
        self.flush_if_due()

    def flush_if_due(self) -> None:
        """Flush when ``flush_s`` has passed since the last flush (also called by the loop)."""
        now = time.monotonic()
        if self._fh is not None and now - self._last_flush >= self._flush_s:
            self._fh.flush()
            self._last_flush = now

    def close(self) -> None:
        if self._fh is not None:
            self._fh.flush()
            self._fh.close()
            self._fh = None


@dataclass(frozen=True)
class Incoming:
    """A received message: type name, source ids, fields by wire name, the link it came
    on and the peer address (UDP). Fields read as attributes too (``msg.lat``)."""

    type: str
    sysid: int
    compid: int
    fields: dict[str, Any]
    link: str = ""
    peer: Any = None

    def __getattr__(self, name: str) -> Any:
        try:
            return self.__dict__["fields"][name]
        except KeyError:
            raise AttributeError(name) from None


def decode(msg: Any, link: str = "", peer: Any = None) -> Incoming:
    """A pymavlink message into an :class:`Incoming` record."""
    fields = {name: getattr(msg, name) for name in msg.get_fieldnames()}
    return Incoming(msg.get_type(), msg.get_srcSystem(), msg.get_srcComponent(), fields, link, peer)


def encode(out: Outgoing, mav: Any) -> bytes:
    """Pack an Outgoing with ``mav`` (a pymavlink MAVLink instance: sequence, ids, signing)."""
    cls = getattr(mavlink, f"MAVLink_{out.type.lower()}_message", None)
    if cls is None:
        raise ValueError(f"unknown MAVLink message type {out.type!r}")
    return cls(**out.fields).pack(mav)


@dataclass
class LinkCounters:
    """Per-link counts: messages in and out, bad data, send errors."""

    received: int = 0
    sent: int = 0
    bad: int = 0
    send_errors: int = 0


class Link:
    """One MAVLink connection; ``receive()`` never blocks, ``send()`` never raises on a full socket."""

    def __init__(self, url: str, tlog: Tlog | None = None, source_system: int = 255,
                 source_component: int = GCS_COMPONENT_ID) -> None:
        self.url = url
        self.spec = parse_connection(url)
        self.tlog = tlog
        self.counters = LinkCounters()
        _resolve(self.spec, url)
        try:
            self.conn = mavutil.mavlink_connection(self.spec.device, baud=self.spec.baud, source_system=source_system,
                                                   source_component=source_component, retries=1,
                                                   reconnect_delay=0.5, autoreconnect=self.spec.kind == "tcp")
        except (OSError, ValueError) as exc:
            reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
            raise LinkError(f"cannot open {url}: {reason}") from None
        except Exception as exc:  # pyserial raises its own SerialException
            raise LinkError(f"cannot open {url}: {exc}") from None
        self.conn.mav.robust_parsing = True

    def fileno(self) -> int | None:
        fd = getattr(self.conn, "fd", None)
        return fd if isinstance(fd, int) and fd >= 0 else None

    def _datagrams(self, limit: int) -> list[tuple[bytes, Any]]:
        conn = self.conn
        out: list[tuple[bytes, Any]] = []
        if isinstance(conn, mavutil.mavudp):
            for _ in range(limit):
                try:
                    data, addr = conn.port.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError as exc:
                    if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                        break
                    raise
                if conn.udp_server:
                    conn.clients.add(addr)
                    conn.clients_last_alive[addr] = time.time()
                out.append((data, addr))
            return out
        for _ in range(limit):
            data = conn.recv(4096)
            if not data:
                break
            out.append((data if isinstance(data, (bytes, bytearray)) else bytes(data, "latin-1"), None))
        return out

    def receive(self, limit: int = 512) -> list[Incoming]:
        """Everything that has arrived (up to ``limit`` reads), decoded and logged."""
        msgs: list[Incoming] = []
        try:
            chunks = self._datagrams(limit)
        except OSError as exc:
            raise LinkError(f"link {self.url} failed: {exc.strerror or exc}") from None
        for data, peer in chunks:
            parsed = self.conn.mav.parse_buffer(data) or []
            for m in parsed:
                if m.get_type() == "BAD_DATA" or m.get_type().startswith("UNKNOWN_"):
                    self.counters.bad += 1
                    continue
                self.counters.received += 1
                if self.tlog is not None:
                    self.tlog.write(m.get_msgbuf())
                msgs.append(decode(m, self.url, peer))
        return msgs

    def send(self, out: Outgoing) -> None:
        """Encode, send and log one message."""
        buf = encode(out, self.conn.mav)
        try:
            self.conn.write(buf)
        except OSError:
            self.counters.send_errors += 1
            return
        self.counters.sent += 1
        if self.tlog is not None:
            self.tlog.write(buf)

    def close(self) -> None:
        try:
            self.conn.close()
        except Exception:  # closing must never mask the real error
            pass


def open_links(urls: list[str], tlog: Tlog | None, source_system: int = 255) -> dict[str, Link]:
    """One Link per distinct connection string (vehicles sharing a string share the link)."""
    links: dict[str, Link] = {}
    try:
        for url in urls:
            if url not in links:
                links[url] = Link(url, tlog, source_system)
    except Exception:
        for link in links.values():
            link.close()
        raise
    return links

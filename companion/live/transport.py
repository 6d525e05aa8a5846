"""Byte transports of the links: UDP in/out, TCP client and server, serial. No pymavlink.

Each transport moves bytes only (the codec frames and parses them); ``read()`` and
``write()`` never block. Every error is reported through ``on_error(kind, text)`` (the
link counts it and writes it to events.log) and never printed. A TCP client or a serial
port that drops is reopened every RECONNECT_S (wall) while the loop goes on; its
``generation`` counts the reopenings, so the codec can drop a half-parsed frame.

``read()`` returns ``(data, peer, rx_wall_s)``: peer is the sender's address for UDP and a
TCP server's client, None for a TCP client and serial; rx_wall_s is when the kernel
received the datagram (UDP on Linux: SO_TIMESTAMPNS; elsewhere the read's time), on the
transport's wall clock, so a backlog read in one wake-up keeps each datagram's own time;
None from TCP and serial (no datagrams: the time they are handled stands for it).
``write(data, peer)`` sends to
that peer, or with peer None to every peer (udpin: each address heard within
PEER_TIMEOUT_S; tcpin: each connected client).
"""

from __future__ import annotations

import errno
import os
import select
import selectors
import socket
import struct
import sys
import time
from collections.abc import Callable
from typing import Any

ErrorSink = Callable[[str, str], None]
Chunk = tuple[bytes, Any, float | None]  # what read() returns: data, peer, receive wall time
RECONNECT_S = 1.0
PEER_TIMEOUT_S = 10.0  # udpin: a peer silent this long gets no more broadcasts
MAX_OUT_BUFFER = 1 << 16  # stream transports: bytes queued behind a slow peer before frames are dropped
_TRANSIENT = (errno.EAGAIN, errno.EWOULDBLOCK, errno.EINTR)
_REFUSED = (errno.ECONNREFUSED, errno.EHOSTUNREACH, errno.ENETUNREACH, errno.EMSGSIZE)
# a UDP read stops after this many bytes too (Link.receive's limit counts datagrams): about 800 positions,
# as many as 512 datagrams of one frame each held before datagrams of several frames (a packed port)
READ_BYTES = 1 << 15
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux: each datagram's CLOCK_REALTIME arrival
_TIMESPEC = struct.Struct("@ll")  # struct timespec: tv_sec, tv_nsec


def _address(host: str, port: int, kind: int) -> tuple[int, tuple]:
    info = socket.getaddrinfo(host.strip("[]"), port, 0, kind)[0]
    return info[0], info[4]


class UdpTransport:
    """udpin (bind and answer whoever sends) or udpout (send to HOST:PORT; only its answers are read).

    ``wall`` must be the mission clock's (time.monotonic in a run): the receive times are on it."""

    datagrams = True
    fixed_fd = True  # one socket for the transport's life

    def __init__(self, kind: str, host: str, port: int, on_error: ErrorSink, wall=time.monotonic) -> None:
        family, addr = _address(host, port, socket.SOCK_DGRAM)
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.listen = kind == "udpin"
        self.dest = None if self.listen else addr
        if self.listen:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind(addr)
        self.sock.setblocking(False)
        self._ancbuf = 0  # room for the kernel's receive stamp, 0 where there is none
        if sys.platform.startswith("linux"):
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
                self._ancbuf = socket.CMSG_SPACE(_TIMESPEC.size)
            except OSError:
                pass
        self.peers: dict[Any, float] = {}  # address -> wall time last heard
        self._on_error, self._wall = on_error, wall
        self.generation = 0

    def fileno(self) -> int | None:
        return self.sock.fileno()

    def read(self, limit: int) -> list[Chunk]:
        """Up to ``limit`` datagrams, and no more once READ_BYTES are read. A kernel stamp
        (CLOCK_REALTIME) becomes a wall time by its age: both clocks are read once per call,
        so any wall clock (a test's fake one) and the epoch do not matter; a datagram that
        came after they were read is stamped now."""
        out: list[Chunk] = []
        size = 0
        recvmsg, ancbuf, dest = self.sock.recvmsg, self._ancbuf, self.dest[:2] if self.dest is not None else None
        now = self._wall()
        unix_now = time.time() if ancbuf else 0.0
        unpack = _TIMESPEC.unpack_from
        for _ in range(limit):
            try:
                data, anc, _flags, addr = recvmsg(65535, ancbuf)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                if exc.errno in _REFUSED:
                    self._on_error("recv_errors", f"receive: {exc.strerror or exc}")
                    continue
                raise
            addr = addr[:2]
            if dest is not None:
                if addr != dest:
                    self._on_error(
                        "foreign_datagrams",
                        f"datagram from {addr[0]}:{addr[1]} ignored (this link talks to {dest[0]}:{dest[1]} only)",
                    )
                    continue
            else:
                self.peers[addr] = now
            rx = now
            if anc and anc[0][1] == SO_TIMESTAMPNS and len(anc[0][2]) == _TIMESPEC.size:  # else the read's time
                sec, nsec = unpack(anc[0][2])
                age = unix_now - sec - nsec * 1e-9
                if age > 0.0:
                    rx = now - age
            out.append((data, addr, rx))
            size += len(data)
            if size >= READ_BYTES:
                break
        return out

    def targets(self, peer: Any) -> list:
        if peer is not None:
            return [peer]
        if self.dest is not None:
            return [self.dest]
        now = self._wall()
        live = [a for a, t in self.peers.items() if now - t <= PEER_TIMEOUT_S]
        if len(live) < len(self.peers):  # pruned: a source that fell silent (or was spoofed once) is forgotten
            self.peers = {a: self.peers[a] for a in live}
        return live

    def write(self, data: bytes, peer: Any = None) -> int:
        """Send to ``peer`` or every peer; returns how many datagrams went out."""
        addr = peer if peer is not None else self.dest
        if addr is not None:  # one destination: the common case, without a list
            try:
                self.sock.sendto(data, addr)
                return 1
            except OSError as exc:
                self._on_error("send_errors", f"send to {addr[0]}:{addr[1]}: {exc.strerror or exc}")
                return 0
        sent = 0
        for addr in self.targets(peer):
            try:
                self.sock.sendto(data, addr)
                sent += 1
            except OSError as exc:
                self._on_error("send_errors", f"send to {addr[0]}:{addr[1]}: {exc.strerror or exc}")
        return sent

    def close(self) -> None:
        self.sock.close()


class _Stream:
    """A non-blocking byte stream with an output buffer (partial sends never cut a frame)."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.out = bytearray()

    def queue(self, data: bytes) -> bool:
        if len(self.out) + len(data) > MAX_OUT_BUFFER:
            return False
        self.out += data
        return True

    def flush(self) -> None:
        while self.out:
            try:
                n = self.sock.send(self.out)
            except (BlockingIOError, InterruptedError):
                return
            del self.out[:n]


class TcpClient:
    """tcp:HOST:PORT: connects at open (a refusal is an error then); later drops are reconnected."""

    datagrams = False
    fixed_fd = False  # a new socket on every reconnection

    def __init__(self, host: str, port: int, on_error: ErrorSink, wall=time.monotonic, timeout_s: float = 5.0) -> None:
        self.family, self.addr = _address(host, port, socket.SOCK_STREAM)
        self.where = f"{host}:{port}"
        self._on_error, self._wall = on_error, wall
        sock = socket.create_connection(self.addr[:2], timeout=timeout_s)
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.stream: _Stream | None = _Stream(sock)
        self._connecting: socket.socket | None = None
        self._next_try = 0.0
        self.generation = 0

    def fileno(self) -> int | None:
        return self.stream.sock.fileno() if self.stream is not None else None

    def _drop(self, why: str) -> None:
        self._on_error("disconnects", f"{why}: reconnecting every {RECONNECT_S:g} s")
        if self.stream is not None:
            self.stream.sock.close()
        self.stream = None
        self._next_try = self._wall() + RECONNECT_S

    def _reconnect(self) -> None:
        """Non-blocking connect attempts; the loop is never held up by a peer that does not answer."""
        if self._connecting is None:
            if self._wall() < self._next_try:
                return
            self._next_try = self._wall() + RECONNECT_S
            self._connecting = socket.socket(self.family, socket.SOCK_STREAM)
            self._connecting.setblocking(False)
            code = self._connecting.connect_ex(self.addr)
            if code not in (0, errno.EINPROGRESS, errno.EWOULDBLOCK):
                self._connecting.close()
                self._connecting = None
                return
        _, writable, _ = select.select([], [self._connecting], [], 0)
        if not writable:
            if self._wall() >= self._next_try:  # this attempt took too long: start another
                self._connecting.close()
                self._connecting = None
            return
        sock, self._connecting = self._connecting, None
        if sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR) != 0:
            sock.close()
            return
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.stream = _Stream(sock)
        self.generation += 1
        self._on_error("reconnects", f"reconnected to {self.where}")

    def read(self, limit: int) -> list[Chunk]:
        if self.stream is None:
            self._reconnect()
            return []
        out: list[Chunk] = []
        for _ in range(limit):
            try:
                data = self.stream.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                self._drop(f"tcp {self.where}: {exc.strerror or exc}")
                break
            if not data:
                self._drop(f"EOF on tcp {self.where}")
                break
            out.append((data, None, None))
        return out

    def write(self, data: bytes, peer: Any = None) -> int:
        if self.stream is None:
            self._on_error("send_errors", f"send to {self.where}: not connected")
            return 0
        try:
            self.stream.flush()
            if not self.stream.queue(data):
                self._on_error("send_errors", f"send to {self.where}: {MAX_OUT_BUFFER} bytes queued, frame dropped")
                return 0
            self.stream.flush()
        except OSError as exc:
            self._drop(f"tcp {self.where}: {exc.strerror or exc}")
            return 0
        return 1

    def close(self) -> None:
        for sock in (self.stream.sock if self.stream else None, self._connecting):
            if sock is not None:
                sock.close()


class TcpServer:
    """tcpin:HOST:PORT: listens; every connected client is a peer (fileno: one selector for all)."""

    datagrams = False
    fixed_fd = True  # its own selector's descriptor, whatever the clients do

    def __init__(self, host: str, port: int, on_error: ErrorSink) -> None:
        family, addr = _address(host, port, socket.SOCK_STREAM)
        self.server = socket.socket(family, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind(addr)
        self.server.listen(8)
        self.server.setblocking(False)
        self.selector = selectors.DefaultSelector()
        self.selector.register(self.server, selectors.EVENT_READ)
        self.clients: dict[Any, _Stream] = {}
        self._on_error = on_error
        self.generation = 0

    def fileno(self) -> int | None:
        fd = getattr(self.selector, "fileno", None)
        return fd() if fd is not None else self.server.fileno()

    def _accept(self) -> None:
        while True:
            try:
                sock, addr = self.server.accept()
            except (BlockingIOError, InterruptedError):
                return
            sock.setblocking(False)
            self.clients[addr[:2]] = _Stream(sock)
            self.selector.register(sock, selectors.EVENT_READ, addr[:2])

    def _remove(self, addr: Any, why: str) -> None:
        stream = self.clients.pop(addr)
        self.selector.unregister(stream.sock)
        stream.sock.close()
        self._on_error("disconnects", f"client {addr[0]}:{addr[1]}: {why}")

    def read(self, limit: int) -> list[Chunk]:
        self._accept()
        out: list[Chunk] = []
        for addr, stream in list(self.clients.items()):
            try:
                data = stream.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError as exc:
                self._remove(addr, exc.strerror or str(exc))
                continue
            if not data:
                self._remove(addr, "EOF")
                continue
            out.append((data, addr, None))
        return out

    def write(self, data: bytes, peer: Any = None) -> int:
        sent = 0
        for addr in [peer] if peer is not None else list(self.clients):
            stream = self.clients.get(addr)
            if stream is None:
                continue
            try:
                stream.flush()
                if stream.queue(data):
                    stream.flush()
                    sent += 1
                else:
                    self._on_error("send_errors", f"client {addr[0]}:{addr[1]}: output full, frame dropped")
            except OSError as exc:
                self._remove(addr, exc.strerror or str(exc))
        return sent

    def close(self) -> None:
        for addr in list(self.clients):
            self.clients.pop(addr).sock.close()
        self.selector.close()
        self.server.close()


class SerialPort:
    """A serial device through pyserial; a port that fails (a USB radio unplugged) is reopened."""

    datagrams = False
    fixed_fd = False  # reopened after a failure

    def __init__(self, device: str, baud: int, on_error: ErrorSink, wall=time.monotonic) -> None:
        import serial  # pyserial (a dependency), imported only when a serial link is opened

        self._serial = serial
        self.device, self.baud = device, baud
        self._on_error, self._wall = on_error, wall
        self.port: Any = self._open()
        self._next_try = 0.0
        self.generation = 0

    def _open(self):
        return self._serial.Serial(self.device, self.baud, timeout=0, write_timeout=0)

    def fileno(self) -> int | None:
        return self.port.fileno() if self.port is not None else None

    def _drop(self, exc: Exception) -> None:
        self._on_error("disconnects", f"serial {self.device}: {exc}: reopening every {RECONNECT_S:g} s")
        try:
            self.port.close()
        except Exception:  # noqa: BLE001 - closing a failed port must not raise
            pass
        self.port = None
        self._next_try = self._wall() + RECONNECT_S

    def read(self, limit: int) -> list[Chunk]:
        if self.port is None:
            if self._wall() >= self._next_try:
                self._next_try = self._wall() + RECONNECT_S
                try:
                    self.port = self._open()
                    self.generation += 1
                    self._on_error("reconnects", f"reopened serial {self.device}")
                except (OSError, self._serial.SerialException):
                    pass
            return []
        try:
            data = self.port.read(65536)
        except (OSError, self._serial.SerialException) as exc:
            self._drop(exc)
            return []
        return [(data, None, None)] if data else []

    def write(self, data: bytes, peer: Any = None) -> int:
        if self.port is None:
            self._on_error("send_errors", f"send to serial {self.device}: not open")
            return 0
        try:
            self.port.write(data)
        except self._serial.SerialTimeoutException:
            self._on_error("send_errors", f"send to serial {self.device}: output full, frame dropped")
            return 0
        except (OSError, self._serial.SerialException) as exc:
            self._drop(exc)
            return 0
        return 1

    def close(self) -> None:
        if self.port is not None:
            self.port.close()


def reserve_descriptors(count: int, spare: int = 64) -> None:
    """Raise the soft limit of open files to hold ``count`` more (a link is a socket each;
    the usual soft limit, 1024, is below a fleet's) up to the hard limit; OSError with one
    line if even that is too low."""
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    in_use = len(os.listdir("/proc/self/fd")) if os.path.isdir("/proc/self/fd") else 256
    need = count + spare + in_use
    if need <= soft or soft == resource.RLIM_INFINITY:
        return
    if hard != resource.RLIM_INFINITY and need > hard:
        raise OSError(
            errno.EMFILE,
            f"{count} links need {need} open files, the hard limit is {hard} "
            f"(raise it: ulimit -Hn, /etc/security/limits.conf)",
        )
    resource.setrlimit(resource.RLIMIT_NOFILE, (need, hard))


def open_transport(kind: str, device: str, baud: int, on_error: ErrorSink, wall: Callable[[], float] = time.monotonic):
    """The transport of a parsed connection (kind and device as codec.ConnectionSpec has them)."""
    if kind == "serial":
        return SerialPort(device, baud, on_error, wall)
    host, _, port = device.split(":", 1)[1].rpartition(":")
    if kind in ("udpin", "udpout"):
        return UdpTransport(kind, host, int(port), on_error, wall)
    if kind == "tcp":
        return TcpClient(host, int(port), on_error, wall)
    return TcpServer(host, int(port), on_error)

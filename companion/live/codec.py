"""MAVLink links: pymavlink's codec (its dialect: companion.live.dialect) over transports of our own.

A :class:`Link` moves bytes over a thin transport of its own (transport.py: UDP, TCP,
serial) and uses pymavlink only as the codec (the ``MAVLink`` object: pack, parse_buffer,
signing). It encodes :class:`~companion.live.messages.Outgoing` data with a proper
sequence number per (own sysid, own compid), signs when asked (MAVLink 2 signing,
mavlink_wire.signing checks what comes in), decodes incoming data into :class:`Incoming`
records and writes every message in and out to a shared :class:`Tlog` (the 8-byte
big-endian microsecond stamp + raw packet format that mavlogdump and MAVExplorer read).
The traffic of every tick takes a fast path (mavlink_wire.mavframe, with pymavlink's own layouts):
a datagram of whole frames of messages without arrays or text (GLOBAL_POSITION_INT,
HEARTBEAT, SYS_STATUS, COMMAND_ACK, ...; one, or several as ArduPilot SITL and a network's
simulator send them) is unpacked with a struct per frame, and a tick's setpoints
(messages.SetpointBatch) are packed all at once (numpy, the same layout), unless the link signs.
"""

from __future__ import annotations

import os
import re
import socket
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, BinaryIO

from companion.live.dialect import mavlink
from companion.live.errors import ConnectionStringError, LinkError
from companion.live.messages import Outgoing, SetpointBatch
from companion.live.transport import Chunk, open_transport, reserve_descriptors
from mavlink_wire import signing
from mavlink_wire.mavframe import FrameDecoder, FrameEncoder, Layout, pack_frames
from mavlink_wire.mavlink_enums import GCS_SYSID

GCS_COMPONENT_ID = 190  # MAV_COMP_ID_MISSIONPLANNER
# the most bytes of setpoints written to one peer at once: 7 or 8 frames, under the 576 bytes every
# IPv4 host must accept whole and the smallest receive buffer of an autopilot's serial port that a
# UDP datagram is read into (ArduPilot SITL reads a datagram into what is free of it; the rest is lost)
SETPOINT_WRITE_BYTES = 512


def _layout(cls: Any) -> Layout:
    return Layout(cls.msgname, cls.id, cls.crc_extra, cls.unpacker.format, tuple(cls.ordered_fieldnames))


def _plain(cls: Any) -> bool:
    """No array and no text field: pymavlink's fields are the struct's values as they are."""
    return not any(cls.array_lengths) and "char" not in cls.fieldtypes


FAST_DECODER = FrameDecoder(_layout(cls) for cls in mavlink.mavlink_map.values() if _plain(cls))
SETPOINT_ENCODER = FrameEncoder(_layout(mavlink.MAVLink_set_position_target_local_ned_message))
CONNECTION_FORMS = "udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or serial:DEVICE[:BAUD]"
_HOST_PORT = re.compile(r"^(?P<host>[A-Za-z0-9_.\-]+|\[[0-9a-fA-F:]+\]):(?P<port>\d{1,5})$")


@dataclass(frozen=True)
class ConnectionSpec:
    """A parsed connection string (pymavlink's forms): kind (udpin, udpout, tcp, tcpin,
    serial), device ("udpout:127.0.0.1:14560", "/dev/ttyUSB0") and baud (serial only)."""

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
            raise ConnectionStringError(
                f"bad connection string {text!r}: serial needs a device, e.g. serial:/dev/ttyUSB0:57600"
            )
        if baud and (not baud.isdigit() or int(baud) <= 0):
            raise ConnectionStringError(f"bad connection string {text!r}: baud must be a positive integer")
        return ConnectionSpec("serial", device, int(baud) if baud else 57600)
    raise ConnectionStringError(f"bad connection string {text!r}: expected {CONNECTION_FORMS}")


def _resolve(spec: ConnectionSpec, url: str) -> None:
    """A network link's host must resolve (one clear line, before any socket is made)."""
    if spec.kind not in ("udpin", "udpout", "tcp", "tcpin"):
        return
    host, _, port = spec.device.split(":", 1)[1].rpartition(":")
    host = host.strip("[]")
    try:
        socket.getaddrinfo(host, int(port), 0, socket.SOCK_DGRAM if spec.kind.startswith("udp") else socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as exc:
        reason = exc.strerror if isinstance(exc, socket.gaierror) and exc.strerror else str(exc)
        raise LinkError(f"cannot open {url}: host {host!r} does not resolve ({reason})") from None


@dataclass(frozen=True)
class _Packed:
    """A SetpointBatch's payloads (row by row) and the tlog stamp of its frames."""

    payloads: list[bytes]
    t_unix_s: float


def _packed(batch: SetpointBatch) -> _Packed:
    """Every row's SET_POSITION_TARGET_LOCAL_NED payload in one pass, kept on the batch."""
    vel, acc = batch.vel_ned_m_s, batch.acc_ned_m_s2
    columns = {
        "time_boot_ms": batch.time_boot_ms,
        "vx": vel[:, 0],
        "vy": vel[:, 1],
        "vz": vel[:, 2],
        "afx": acc[:, 0],
        "afy": acc[:, 1],
        "afz": acc[:, 2],
        "type_mask": batch.type_mask,
        "target_system": batch.target_system,
        "target_component": batch.target_component,
        "coordinate_frame": batch.coordinate_frame,
    }  # x, y, z, yaw and yaw_rate: 0
    packed = _Packed(SETPOINT_ENCODER.payloads(columns, len(batch)), time.time())
    batch.wire.append(packed)
    return packed


class Tlog:
    """Telemetry log of every message in and out, in the .tlog format. Records are
    gathered in memory and written at each ``flush_if_due`` (the loop calls it on every
    wake-up: one file write per wake-up, not one per message), which also flushes the
    file when ``flush_s`` seconds passed; and on close (so a crash loses at most that much)."""

    def __init__(self, path: str | os.PathLike, flush_s: float = 0.5) -> None:
        self._fh: BinaryIO | None = open(path, "wb")
        self._flush_s = flush_s
        self._last_flush = time.monotonic()
        self._records: list[bytes] = []  # stamp + packet, not yet written
        self._written = 0
        self._stamp_of, self._stamp = None, b""  # the last time written and its 8 bytes (a read shares one)

    @property
    def count(self) -> int:
        """Messages logged so far."""
        return self._written + len(self._records)

    def write(self, packet: bytes, t_unix_s: float | None = None) -> None:
        if self._fh is not None:
            self._records.append(self._stamp_at(time.time() if t_unix_s is None else t_unix_s) + packet)

    def write_all(self, packets: list[bytes], t_unix_s: list[float]) -> None:
        """``write`` each of ``packets`` (in order) at its time: what one read received."""
        if self._fh is not None:
            for packet, t in zip(packets, t_unix_s):
                self._records.append(self._stamp_at(t) + packet)

    def _stamp_at(self, t: float) -> bytes:
        if t != self._stamp_of:
            self._stamp_of, self._stamp = t, (int(t * 1e6) & ~3).to_bytes(8, "big")
        return self._stamp

    def _write_records(self) -> None:
        if self._records and self._fh is not None:
            self._fh.write(b"".join(self._records))
            self._written += len(self._records)
            self._records.clear()

    def flush_if_due(self) -> None:
        """Write what was logged since the last call; flush when ``flush_s`` has passed since the last flush."""
        self._write_records()
        now = time.monotonic()
        if self._fh is not None and now - self._last_flush >= self._flush_s:
            self._fh.flush()
            self._last_flush = now

    def close(self) -> None:
        if self._fh is not None:
            try:
                self._write_records()
                self._fh.flush()
            finally:
                self._fh.close()
                self._fh = None


class Incoming:
    """A received message: type name, source ids, fields by wire name, the link it came
    on, the peer address (UDP, a TCP server's client), the packet as received (``raw``,
    for forwarding), whether its signature was checked good (``signed``) and when its
    datagram was received (``rx_wall_s``, on the link's wall clock, the mission clock's;
    None from a stream or a fake link: the time it is handled stands for it). Fields read
    as attributes too (``msg.lat``; ``msg.fields["lat"]`` is quicker), or several at once
    (``take``). Of a message the fast path decoded, the frame's values are kept as they
    are (``names`` and ``values`` in wire order) and the ``fields`` dict is made at first
    use: the position, the message of every tick, is taken without one. Read-only by
    convention (one is made per message: no frozen check)."""

    __slots__ = ("type", "sysid", "compid", "link", "peer", "raw", "signed", "rx_wall_s", "_fields", "names", "values")

    def __init__(
        self,
        type: str,
        sysid: int,
        compid: int,
        fields: dict[str, Any] | None,
        link: str = "",
        peer: Any = None,
        raw: bytes = b"",
        signed: bool = False,
        rx_wall_s: float | None = None,
        names: tuple[str, ...] = (),
        values: tuple = (),
    ) -> None:
        self.type, self.sysid, self.compid, self._fields = type, sysid, compid, fields
        self.link, self.peer, self.raw, self.signed, self.rx_wall_s = link, peer, raw, signed, rx_wall_s
        self.names, self.values = names, values  # fields None: the frame's, which make them

    @property
    def fields(self) -> dict[str, Any]:
        if self._fields is None:
            self._fields = dict(zip(self.names, self.values))
        return self._fields

    def take(self, names: tuple[str, ...]) -> tuple:
        """The values of ``names``, in that order (KeyError for one it lacks): straight from
        the frame when they are the first fields of its wire order, else by name."""
        if self._fields is None and self.names[: len(names)] == names:
            return self.values[: len(names)]
        fields = self.fields
        return tuple([fields[name] for name in names])

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):  # a slot not set yet (copy, pickle): no look-up through itself
            raise AttributeError(name)
        try:
            return self.fields[name]
        except KeyError:
            raise AttributeError(name) from None

    def __repr__(self) -> str:
        return f"Incoming({self.type}, sysid={self.sysid}, compid={self.compid}, {self.fields}, link={self.link!r})"


def decode(
    msg: Any, link: str = "", peer: Any = None, raw: bytes = b"", signed: bool = False, rx_wall_s: float | None = None
) -> Incoming:
    """A pymavlink message into an :class:`Incoming` record."""
    fields = {name: getattr(msg, name) for name in msg.get_fieldnames()}
    return Incoming(
        msg.get_type(), msg.get_srcSystem(), msg.get_srcComponent(), fields, link, peer, raw, signed, rx_wall_s
    )


def encode(out: Outgoing, mav: Any) -> bytes:
    """Pack an Outgoing with ``mav`` (a pymavlink MAVLink instance: sequence, ids, signing)."""
    cls = getattr(mavlink, f"MAVLink_{out.type.lower()}_message", None)
    if cls is None:
        raise ValueError(f"unknown MAVLink message type {out.type!r}")
    return cls(**out.fields).pack(mav)


class SentStamps:
    """The newest signing timestamp sent with one key, on any of its links (``latest_10us``),
    and the one no timestamp sent may be below (``floor_10us``: the saved one + 1,
    signing_stamp.py), so that what is sent never goes back across runs."""

    def __init__(self, floor_10us: int = 0) -> None:
        self.floor_10us, self.latest_10us = floor_10us, 0


@dataclass(frozen=True)
class LinkSigning:
    """MAVLink 2 signing of the links that use one key: the 32-byte key, the link id, whether
    unsigned messages are dropped (``require``; without it, --allow-unsigned, an unsigned
    message is taken only from a system id never heard signing right with this key, on any
    link: a vehicle that signs cannot be spoken for unsigned), and the key's one replay table (``check``,
    by (link id, sysid, compid) stream), shared by every link given this object, as the
    specification means it: a signed frame taken on one link is a replay on any other.
    Wrongly signed and replayed messages are always dropped. ``sent``: the key's outgoing
    timestamps (SentStamps), shared the same way."""

    key: bytes
    link_id: int = 0
    require: bool = True
    sent: SentStamps = field(default_factory=SentStamps, repr=False, compare=False)
    check: signing.SignatureCheck = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "check", signing.SignatureCheck(self.key))

    def on_link(self, link_id: int) -> LinkSigning:
        """The same key, require, replay table and outgoing timestamps, signing as ``link_id``."""
        other = replace(self, link_id=link_id)
        object.__setattr__(other, "check", self.check)
        return other

    def __repr__(self) -> str:  # never show the key
        return f"LinkSigning(key={signing.key_id(self.key)}, link_id={self.link_id}, require={self.require})"


UNKNOWN_IDS_KEPT = 64  # distinct unknown message ids counted (and logged once) per link; the rest as "other"
LOGGED_PER_KIND = 5  # errors of one kind logged one by one; after that every LOG_EVERY-th
LOG_EVERY = 100


class Link:
    """One MAVLink link over a thin transport (transport.py); pymavlink is only the codec.

    ``receive()`` never blocks and ``send()`` never raises: every error is counted in
    ``counters`` and goes to ``log`` (events.log). Each (own sysid, own compid) has its
    own sender, whose sequence number advances by one per packet as MAVLink specifies.
    ``wall``: the clock the receive times are on, the mission clock's (time.monotonic)."""

    def __init__(
        self,
        url: str,
        tlog: Tlog | None = None,
        source_system: int = GCS_SYSID,
        source_component: int = GCS_COMPONENT_ID,
        *,
        sign: LinkSigning | None = None,
        log: Callable[[str], None] = lambda s: None,
        wall_unix: Callable[[], float] = time.time,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        self.url = url
        self.spec = parse_connection(url)
        self.tlog = tlog
        self.counters: Counter[str] = Counter()
        self.unknown_ids: Counter[str] = Counter()  # frames of message ids the dialect lacks, by id
        self.scope: str | None = None  # the mission network it is on (its system-id space; open_links)
        self.source = (source_system, source_component)
        self.signing = sign
        self._check = sign.check if sign is not None else None
        self._log, self._wall_unix, self._wall = log, wall_unix, wall
        self._senders: dict[tuple[int, int], Any] = {}
        _resolve(self.spec, url)
        try:
            self.transport = open_transport(self.spec.kind, self.spec.device, self.spec.baud, self._error, wall)
        except OSError as exc:
            raise LinkError(f"cannot open {url}: {exc.strerror or exc}") from None
        except Exception as exc:  # pyserial raises its own SerialException
            raise LinkError(f"cannot open {url}: {exc}") from None
        self._parser = self._new_parser()
        self._own = self.sender()  # the codec of the link's own ids (every setpoint's)
        self._generation = self.transport.generation
        self.fixed_fd = self.transport.fixed_fd  # the waiter registers it once

    def use_signing(self, sign: LinkSigning | None) -> None:
        """Sign (and check) from now on with another key, or not at all (``None``)."""
        self.signing = sign
        self._check = sign.check if sign is not None else None
        for mav in self._senders.values():
            mav.signing.sign_outgoing = sign is not None
            mav.signing.secret_key = sign.key if sign is not None else None
            mav.signing.link_id = sign.link_id if sign is not None else 0

    @staticmethod
    def _new_parser() -> Any:
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        return parser

    def _error(self, kind: str, text: str) -> None:
        """Count one error of ``kind``; log the first few, then every LOG_EVERY-th."""
        self.counters[kind] += 1
        n = self.counters[kind]
        if n <= LOGGED_PER_KIND or n % LOG_EVERY == 0:
            self._log(f"link {self.url}: {text}" + (f" ({n} {kind.replace('_', ' ')} so far)" if n > 1 else ""))

    def _unknown(self, msgid: str, peer: Any) -> None:
        """Count a frame of a message id the dialect does not hold (PX4 v1.17 sends two: 8 and 380,
        companion.live.dialect) apart from bad frames, in ``unknown_ids`` by id; log each id once. Its CRC
        cannot be checked (the id's CRC_EXTRA is unknown), so it is dropped, never trusted; past
        UNKNOWN_IDS_KEPT distinct ids (noise can forge any), the rest count as "other"."""
        self.counters["unknown_id"] += 1
        if msgid not in self.unknown_ids and len(self.unknown_ids) >= UNKNOWN_IDS_KEPT:
            msgid = "other"  # a noisy link (its ids are not CRC-checked) cannot grow the table or the log
        self.unknown_ids[msgid] += 1
        if self.unknown_ids[msgid] == 1 and msgid != "other":
            self._log(f"link {self.url}: message id {msgid} from {peer or self.url} is not in the dialect (ignored)")

    def fileno(self) -> int | None:
        return self.transport.fileno()

    def sender(self, source: tuple[int, int] | None = None) -> Any:
        """The codec of one (own sysid, own compid): its ids, sequence and signing state."""
        source = source or self.source
        mav = self._senders.get(source)
        if mav is None:
            mav = self._senders[source] = mavlink.MAVLink(None, srcSystem=source[0], srcComponent=source[1])
            if self.signing is not None:
                mav.signing.secret_key = self.signing.key
                mav.signing.link_id = self.signing.link_id
                mav.signing.sign_outgoing = True
        return mav

    def _chunks(self, limit: int) -> list[Chunk]:
        try:
            chunks = self.transport.read(limit)
        except OSError as exc:
            raise LinkError(f"link {self.url} failed: {exc.strerror or exc}") from None
        if self.transport.generation != self._generation:  # reconnected: a half frame is gone
            self._generation = self.transport.generation
            self._parser = self._new_parser()
        return chunks

    def _verdict(self, raw: bytes) -> str:
        if self._check is None:
            return "unsigned"
        return self._check.verdict(raw, signing.timestamp_10us(self._wall_unix()), self.scope)

    def _taken(self, raw: bytes, name: str, sysid: int, compid: int) -> str | None:
        """The signing verdict of a decoded frame; None when it is dropped (wrongly signed,
        replayed, or unsigned where signing is required: counted and logged)."""
        verdict = self._verdict(raw)
        if verdict in ("bad_signature", "replayed"):
            kind = verdict.replace("_", " ")
            self._error(f"{verdict}_dropped", f"{kind} {name} from sysid {sysid} compid {compid} dropped")
            return None
        if verdict == "unsigned" and self.signing is not None:
            if self.signing.require:
                self._error("unsigned_dropped", f"unsigned {name} from sysid {sysid} compid {compid} dropped")
                return None
            if (self.scope, sysid) in self.signing.check.signers:  # --allow-unsigned: not one that signs
                self._error(
                    "unsigned_dropped", f"unsigned {name} from sysid {sysid} compid {compid}, which signs, dropped"
                )
                return None
        return verdict

    def _parse(
        self,
        data: bytes,
        peer: Any,
        at: float,
        rx: float | None,
        msgs: list[Incoming],
        taken: list[bytes],
        stamps: list[float],
    ) -> None:
        """Decode ``data`` with pymavlink's parser (what the fast path does not take), append
        what is taken; a datagram must end on a frame's end (a partial frame is dropped)."""
        try:
            parsed = self._parser.parse_buffer(data) or []
        except Exception as exc:  # noqa: BLE001 - a malformed datagram costs itself only
            self._error("bad", f"undecodable data: {type(exc).__name__}: {exc}")
            self._parser = self._new_parser()
            return
        if self.transport.datagrams and self._parser.buf_len() > 0:  # a datagram holds whole frames
            self._error("truncated", f"a datagram from {peer} ends in a partial frame (dropped)")
            self._parser = self._new_parser()
        for m in parsed:
            if m.get_type().startswith("UNKNOWN_"):  # a message id the dialect lacks: not a bad frame
                self._unknown(m.get_type()[len("UNKNOWN_") :], peer)
                continue
            if m.get_type() == "BAD_DATA":
                self._error("bad", f"undecodable {m.get_type()} from {peer or self.url}")
                continue
            raw = bytes(m.get_msgbuf())
            verdict = self._taken(raw, m.get_type(), m.get_srcSystem(), m.get_srcComponent())
            if verdict is not None:
                taken.append(raw)
                stamps.append(at)
                msgs.append(decode(m, self.url, peer, raw, verdict == "signed", rx))

    def receive(self, limit: int = 512) -> list[Incoming]:
        """Everything that has arrived (up to ``limit`` reads), checked, decoded and logged.
        The frames of plain messages are decoded by the fast path (one or several a datagram),
        the others by pymavlink's parser. What
        is taken is counted and logged to the tlog once per read, each packet stamped with
        its datagram's receive time where the transport has one (a backlog read at once keeps
        its real times), else the read's; a link that does not sign skips the signing
        verdict ("unsigned", always taken)."""
        msgs: list[Incoming] = []
        taken: list[bytes] = []  # the packets taken, in order, for the tlog
        stamps: list[float] = []  # ...and when they were received (unix time)
        datagrams = self.transport.datagrams
        checked = self._check is not None
        chunks = self._chunks(limit)
        now = time.time() if chunks else 0.0
        to_unix = now - self._wall() if chunks else 0.0  # a receive time (the wall clock's) in unix time
        for data, peer, rx in chunks:
            at = now if rx is None else min(rx + to_unix, now)
            fast = FAST_DECODER.frames(data) if datagrams else None
            if fast is None:  # not whole MAVLink 2 frames (or a stream's bytes): pymavlink's parser
                self._parse(data, peer, at, rx, msgs, taken, stamps)
                continue
            for raw, got in fast:
                if got is None:  # a frame the fast path does not take (text, arrays, a bad CRC)
                    self._parse(raw, peer, at, rx, msgs, taken, stamps)
                    continue
                name, sysid, compid, names, values = got
                verdict = self._taken(raw, name, sysid, compid) if checked else "unsigned"
                if verdict is not None:
                    taken.append(raw)
                    stamps.append(at)
                    signed = verdict == "signed"
                    msgs.append(Incoming(name, sysid, compid, None, self.url, peer, raw, signed, rx, names, values))
        if taken:
            self.counters["received"] += len(taken)
            if self.tlog is not None:
                self.tlog.write_all(taken, stamps)
        return msgs

    def _encoded(self, out: Outgoing, source: tuple[int, int] | None = None) -> bytes:
        """One message's frame from the sender of ``source`` (signed when the link signs)."""
        mav = self.sender(source)
        sent = self.signing.sent if self.signing is not None else None
        if sent is not None:  # the spec's timestamp: now, strictly growing per stream, and across runs
            now = signing.timestamp_10us(self._wall_unix())
            mav.signing.timestamp = max(mav.signing.timestamp, now, sent.floor_10us)
        buf = encode(out, mav)
        if sent is not None:
            sent.latest_10us = max(sent.latest_10us, mav.signing.timestamp)
        mav.seq = (mav.seq + 1) & 0xFF
        return buf

    def send(self, out: Outgoing, peer: Any = None, source: tuple[int, int] | None = None) -> None:
        """Encode (signed when the link signs), send and log one message; ``peer`` None: every peer."""
        buf = self._encoded(out, source)
        if self.transport.write(buf, peer) > 0:
            self.counters["sent"] += 1
            if self.tlog is not None:
                self.tlog.write(buf)

    def send_setpoints(self, batch: SetpointBatch, rows: list[int], peers: list[Any]) -> None:
        """Rows ``rows`` of one tick's setpoints, ``rows[k]`` to ``peers[k]`` (None: every
        peer), sent and logged as ``send`` does, numbered in row order. The frames to one peer
        go out together, as datagrams (or stream writes) of whole frames of up to
        SETPOINT_WRITE_BYTES: one frame to a peer that serves one vehicle (an autopilot's
        own port), a few datagrams to a network's shared port, radio or router. The payloads
        of every row are packed at once (_packed; a signing link: each through pymavlink,
        whose signing state the link keeps); their tlog stamp is the batch's."""
        by_peer: dict[Any, list[bytes]] = {}
        if self.signing is not None:
            for i, peer in zip(rows, peers):
                by_peer.setdefault(peer, []).append(self._encoded(batch.outgoing(i)))
            stamp = time.time()
        else:
            packed = batch.wire[0] if batch.wire else _packed(batch)
            mav, frame, payloads, (sysid, compid) = self._own, SETPOINT_ENCODER.frame, packed.payloads, self.source
            seq = mav.seq
            for i, peer in zip(rows, peers):
                by_peer.setdefault(peer, []).append(frame(payloads[i], seq, sysid, compid))
                seq = (seq + 1) & 0xFF
            mav.seq = seq
            stamp = packed.t_unix_s
        for peer, frames in by_peer.items():
            for group in pack_frames(frames, SETPOINT_WRITE_BYTES):
                if self.transport.write(b"".join(group), peer) > 0:
                    self.counters["sent"] += len(group)
                    if self.tlog is not None:
                        self.tlog.write_all(group, [stamp] * len(group))

    def write_raw(self, packet: bytes, peer: Any = None) -> bool:
        """Relay a packet unchanged (its own ids, sequence and signature); True if it went out."""
        return self.transport.write(packet, peer) > 0

    def close(self) -> None:
        try:
            self.transport.close()
        except Exception:  # closing must never mask the real error
            pass


def open_links(
    urls: list[str],
    tlog: Tlog | None,
    source_system: int = GCS_SYSID,
    *,
    sign: LinkSigning | None = None,
    signs: dict[str, LinkSigning] | None = None,
    scopes: dict[str, str] | None = None,
    log: Callable[[str], None] = lambda s: None,
    wall: Callable[[], float] = time.monotonic,
) -> dict[str, Link]:
    """One Link per distinct connection string (vehicles sharing a string share the link);
    with signing (``signs``: a link's own, a network's key; else ``sign``), the k-th link signs
    with link id ``link_id + k`` (one stream each); ``scopes``: a link's mission network, the
    system-id space its replay streams are judged in (system ids repeat across networks);
    ``wall``: the mission clock's, which the receive times are on."""
    links: dict[str, Link] = {}
    try:
        reserve_descriptors(len(set(urls)))
    except OSError as exc:
        raise LinkError(f"cannot open the links: {exc.strerror or exc}") from None
    try:
        for url in urls:
            if url not in links:
                key = (signs or {}).get(url, sign)
                own = None if key is None else key.on_link((key.link_id + len(links)) & 0xFF)
                links[url] = Link(url, tlog, source_system, sign=own, log=log, wall=wall)
                links[url].scope = (scopes or {}).get(url)
    except Exception:
        for link in links.values():
            link.close()
        raise
    return links

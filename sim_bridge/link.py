"""UDP endpoints on 127.0.0.1 and the MAVLink codec: the only module that imports pymavlink.

An :class:`Endpoint` is one bound UDP socket serving one vehicle (or, with
``--shared-port``, all of them). Every peer that sent to it within PEER_TIMEOUT_S
(wall) receives its vehicles' messages; each (peer, sysid) pair has its own encoder
and sequence numbers (one step per packet), each peer its own parser. A vehicle with a
signing key (sim_bridge.signing) signs what it sends. Datagrams are parsed whole; garbage,
corrupt, truncated and unknown packets are counted and dropped. A datagram that is one
unsigned frame of a message without arrays or text is decoded, and such a message sent
unsigned is packed, by sim_bridge.wire with pymavlink's layouts; everything else goes
through pymavlink; a datagram of several frames (a client's tick of setpoints to a shared
port) is split, each frame decoded the same way. Faults (loss, latency, jitter per
direction) are applied per datagram from seeded channels (on the way out: per message).

With ``pack_bytes`` set (``--pack-bytes``), what goes to one peer between two flushes (the
loop flushes after each wake-up's messages and after each tick) is sent as datagrams of
whole frames of up to that many bytes, as ArduPilot SITL sends its serial port's buffer
over UDP and a radio or router batches a network's traffic; one message per datagram
otherwise.
"""

from __future__ import annotations

import heapq
import inspect
import selectors
import socket
import struct
import time
from collections import Counter
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_wire.mavframe import pack_frames
from mavlink_wire.mavlink_enums import AUTOPILOT_COMPID
from sim_bridge.faults import FaultChannel, LinkFaults, channel_seed
from sim_bridge.messages import Msg
from sim_bridge.wire import FrameDecoder, FrameEncoder, Layout

PEER_TIMEOUT_S = 10.0
MAX_DATAGRAMS_PER_WAKE = 256
_CLASSES = {cls.msgname: cls for cls in mavlink.mavlink_map.values()}
PLAIN_LAYOUTS = tuple(
    Layout(
        cls.msgname,
        cls.id,
        cls.crc_extra,
        cls.unpacker.format,
        tuple(cls.ordered_fieldnames),
        tuple(
            (p.name, p.default)
            for p in inspect.signature(cls.__init__).parameters.values()
            if p.default is not inspect.Parameter.empty
        ),
    )
    for cls in mavlink.mavlink_map.values()
    if not any(cls.array_lengths) and "char" not in cls.fieldtypes
)  # the messages sim_bridge.wire decodes and encodes
DECODER = FrameDecoder(PLAIN_LAYOUTS)
ENCODERS = {lay.name: FrameEncoder(lay) for lay in PLAIN_LAYOUTS}
ENCODE_ERRORS = (struct.error, ValueError, TypeError, OverflowError, KeyError)


def encoder(sysid: int, compid: int = AUTOPILOT_COMPID):
    """A pymavlink codec object that only encodes (its seq is the (peer, sysid) sequence)."""
    return mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)


def pack_payloads(name: str, columns, count: int) -> list[bytes]:
    """The payloads of ``count`` messages ``name`` packed at once from their wire columns (see
    mavlink_wire.mavframe.FrameEncoder.payloads): messages.PackPayloads, for Msg.payload."""
    return ENCODERS[name].payloads(columns, count)


def encode(codec, msg: Msg) -> bytes:
    """Pack one Msg as a MAVLink 2 frame with the codec's ids and sequence number (and its signing); one
    with a payload packed already is only framed (ValueError if it should be signed)."""
    fast = None if codec.signing.sign_outgoing else ENCODERS.get(msg.name)
    if msg.payload is not None:
        if fast is None:
            raise ValueError(f"{msg.name}: a packed payload is sent unsigned only")
        data = fast.frame(msg.payload, codec.seq, codec.srcSystem, codec.srcComponent)
    elif fast is not None:
        data = fast.encode_fields(msg.fields, codec.seq, codec.srcSystem, codec.srcComponent)
    else:
        data = _CLASSES[msg.name](**msg.fields).pack(codec)
    codec.seq = (codec.seq + 1) & 0xFF
    return data


def new_parser():
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    return parser


def parse_datagram(parser, data: bytes, counters: Counter) -> list:
    """Decode every message of one datagram; anything bad is counted, and a partial frame is discarded."""
    try:
        msgs = parser.parse_buffer(data) or []
    except Exception:  # noqa: BLE001 - a malformed datagram costs itself, never the loop
        msgs = []
        counters["bad_data"] += 1
    if parser.buf_len() > 0:
        counters["truncated"] += 1
    parser.buf = bytearray()
    parser.buf_index = 0
    parser.expected_length = mavlink.HEADER_LEN_V1 + 2
    good = []
    for msg in msgs:
        name = msg.get_type()
        if name == "BAD_DATA":
            counters["bad_data"] += 1
        elif name.startswith("UNKNOWN"):
            counters["unknown_messages"] += 1
        else:
            good.append(msg)
    return good


@dataclass
class Peer:
    addr: tuple[str, int]
    last_heard_s: float
    parser: object = field(default_factory=new_parser)
    codecs: dict = field(default_factory=dict)
    permanent: bool = False
    slots: dict = field(default_factory=dict)  # vehicle index -> stream slot (kept by the server)

    def codec(self, sysid: int):
        c = self.codecs.get(sysid)
        if c is None:
            c = self.codecs[sysid] = encoder(sysid)
        return c


class Endpoint:
    """One UDP socket on 127.0.0.1 and the vehicles (world indices) behind it."""

    def __init__(self, port: int, indices: list[int], out_addr: tuple[str, int] | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.indices = indices
        self.peers: dict[tuple[str, int], Peer] = {}
        if out_addr is not None:
            self.peers[out_addr] = Peer(out_addr, 0.0, permanent=True)

    def alive(self, peer: Peer, now_s: float) -> bool:
        """Is ``peer`` still served? A silent peer is forgotten after PEER_TIMEOUT_S."""
        if peer.permanent or now_s - peer.last_heard_s <= PEER_TIMEOUT_S:
            return self.peers.get(peer.addr) is peer
        if self.peers.get(peer.addr) is peer:
            del self.peers[peer.addr]
        return False

    def live_peers(self, now_s: float) -> list[Peer]:
        dead = [a for a, p in self.peers.items() if not p.permanent and now_s - p.last_heard_s > PEER_TIMEOUT_S]
        for a in dead:
            del self.peers[a]
        return list(self.peers.values())


class Link:
    """All endpoints, the selector and the delayed-datagram queue (wall-clock times)."""

    def __init__(self, up: LinkFaults, down: LinkFaults, seed: int, wall_s=time.monotonic) -> None:
        self.up, self.down, self.seed, self.wall_s = up, down, seed, wall_s
        self._up_faulty, self._down_faulty = up.active, down.active  # (frozen) asked per datagram
        self.selector = selectors.DefaultSelector()
        self.endpoints: list[Endpoint] = []
        self.counters: Counter = Counter()
        self.up_channels: dict[int, FaultChannel] = {}
        self.down_channels: dict[int, FaultChannel] = {}
        self._queue: list = []
        self._seq = 0
        self.pack_bytes = 0  # > 0: messages to one peer are packed into datagrams of up to this size
        self._packs: dict[tuple[int, tuple[str, int]], tuple[Endpoint, list[bytes]]] = {}
        self.signing = None  # a sim_bridge.signing.VehicleSigning: keys of the vehicles that sign

    def open(self, port: int, indices: list[int], sysid: int, out_addr=None) -> Endpoint:
        ep = Endpoint(port, indices, out_addr)
        self.endpoints.append(ep)
        self.selector.register(ep.sock, selectors.EVENT_READ, ep)
        self.down_channels[id(ep)] = FaultChannel(self.down, channel_seed(self.seed, sysid, "down"))
        return ep

    def up_channel(self, sysid: int) -> FaultChannel:
        ch = self.up_channels.get(sysid)
        if ch is None:
            ch = self.up_channels[sysid] = FaultChannel(self.up, channel_seed(self.seed, sysid, "up"))
        return ch

    def send(self, ep: Endpoint, sysid: int, msg: Msg, peer: Peer | None = None) -> None:
        """Send ``msg`` from vehicle ``sysid`` to one peer or to all live peers of ``ep``."""
        peers = (peer,) if peer is not None else ep.live_peers(self.wall_s())
        channel = self.up_channel(sysid) if self._up_faulty else None
        signing = self.signing if self.signing is not None and self.signing.active else None
        for p in peers:
            codec = p.codec(sysid)
            if signing is not None or codec.signing.sign_outgoing:
                self._signed(codec, signing, sysid)
            try:
                data = encode(codec, msg)
            except ENCODE_ERRORS:  # a bug costs this message only
                self.counters["encode_errors"] += 1
                continue
            if channel is not None:
                delay = channel.delay_s()
                if delay is None:
                    self.counters["dropped_up"] += 1
                    continue
                if delay > 0:
                    self._push(self.wall_s() + delay, ("out", ep, p.addr, data))
                    continue
            self._sendto(ep, data, p.addr)

    @staticmethod
    def _signed(codec, signing, sysid: int) -> None:
        """Set the codec's signing to the vehicle's key, if it has one (timestamps: now, growing per stream)."""
        key = signing.key(sysid) if signing is not None else None
        codec.signing.sign_outgoing = key is not None
        if key is not None:
            codec.signing.secret_key = key
            codec.signing.timestamp = max(codec.signing.timestamp, signing.now_10us())

    def _sendto(self, ep: Endpoint, data: bytes, addr) -> None:
        if self.pack_bytes:
            key = (id(ep), addr)
            pack = self._packs.get(key)
            if pack is None:
                self._packs[key] = (ep, [data])
            else:
                pack[1].append(data)
            return
        self._send_now(ep, data, addr)

    def _send_now(self, ep: Endpoint, data: bytes, addr, messages: int = 1) -> None:
        try:
            ep.sock.sendto(data, addr)
            self.counters["datagrams_out"] += 1
            self.counters["messages_out"] += messages
        except OSError:
            self.counters["send_errors"] += 1

    def flush(self) -> None:
        """Send what is packed (pack_bytes), as datagrams of whole frames of at most pack_bytes:
        the server's loop calls it after each wake-up and tick."""
        if self._packs:
            for (_, addr), (ep, frames) in self._packs.items():
                for group in pack_frames(frames, self.pack_bytes):
                    self._send_now(ep, b"".join(group), addr, len(group))
            self._packs.clear()

    def _push(self, due_s: float, item) -> None:
        self._seq += 1
        heapq.heappush(self._queue, (due_s, self._seq, item))

    def next_due_s(self) -> float | None:
        return self._queue[0][0] if self._queue else None

    def poll(self, timeout_s: float) -> list:
        """Wait up to ``timeout_s`` and return [(endpoint, peer, message)] received or released from delay.

        One datagram from each ready socket, then the rest (up to MAX_DATAGRAMS_PER_WAKE) from those still
        ready: a vehicle's socket mostly holds one, and a receive that finds none costs as much as one that
        finds one. Each socket's datagrams keep their order."""
        out: list = []
        ready = self.selector.select(max(0.0, timeout_s))
        for key, _ in ready:
            self._receive(key.data, 1, out)
        if ready:
            for key, _ in self.selector.select(0.0):
                self._receive(key.data, MAX_DATAGRAMS_PER_WAKE - 1, out)
        now = self.wall_s()
        while self._queue and self._queue[0][0] <= now:
            _, _, (kind, ep, addr, data) = heapq.heappop(self._queue)
            if kind == "out":
                self._sendto(ep, data, addr)
            else:
                self._deliver(ep, addr, data, out)
        return out

    def _receive(self, ep: Endpoint, limit: int, out: list) -> None:
        """Up to ``limit`` datagrams of ``ep``: counted, then delivered, delayed or dropped by the down faults."""
        for _ in range(limit):
            try:
                data, addr = ep.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable reported on a UDP socket
                self.counters["recv_errors"] += 1
                continue
            self.counters["datagrams_in"] += 1
            if self._down_faulty:
                delay = self.down_channels[id(ep)].delay_s()
                if delay is None:
                    self.counters["dropped_down"] += 1
                    continue
                if delay > 0:
                    self._push(self.wall_s() + delay, ("in", ep, addr, data))
                    continue
            self._deliver(ep, addr, data, out)

    def _deliver(self, ep: Endpoint, addr, data: bytes, out: list) -> None:
        now = self.wall_s()
        peer = ep.peers.get(addr)
        if peer is None:
            peer = ep.peers[addr] = Peer(addr, now)
        peer.last_heard_s = now
        frames = DECODER.decode_all(data)
        if frames is None:  # not whole MAVLink 2 frames: pymavlink's parser, the datagram whole
            frames = [(data, None)]
        for raw, fast in frames:
            if fast is not None:
                self.counters["messages_in"] += 1
                out.append((ep, peer, fast))
                continue
            for msg in parse_datagram(peer.parser, raw, self.counters):  # signed, text, arrays, bad
                self.counters["messages_in"] += 1
                out.append((ep, peer, msg))

    def close(self) -> None:
        self.flush()
        for ep in self.endpoints:
            self.selector.unregister(ep.sock)
            ep.sock.close()
        self.selector.close()

"""Whole MAVLink 2 frames in and out with precompiled structs, for the companion and the simulator.

Every tick brings one position per vehicle and sends one setpoint per vehicle (the
simulator: the other way round); pymavlink builds a message object for each. A
:class:`FrameDecoder` checks and unpacks MAVLink 2 frames (one a datagram, or several),
a :class:`FrameEncoder` packs them, both with fastcrc's X.25 (MCRF4XX) CRC and the
message's CRC extra, as pymavlink does. The layouts (name, id, CRC extra, wire-order
struct format, field names, extension defaults) are pymavlink's own, handed over by
each side's codec module (companion/live/codec.py, sim_bridge/link.py: the only pymavlink
importers) for every message without array or text fields, so the bytes are pymavlink's
(tests/test_live_fastpath.py, tests/test_sim_wire.py). Shared here because the simulator
never imports the companion; like mavlink_wire.signing it needs no pymavlink.

Only the plain case is taken: a MAVLink 2 frame of a known layout, unsigned (or signed,
where the caller checks signatures itself); ``frames`` splits a datagram of several frames
back to back (ArduPilot SITL sends its serial port's buffer over UDP so, a network's
simulator packs a tick's messages so) and leaves the frames it does not take to
pymavlink's parser one by one. Anything that is not whole MAVLink 2 frames (MAVLink 1,
garbage, a frame cut short) goes to pymavlink's parser whole, which counts what is wrong.
"""

from __future__ import annotations

import operator
import re
import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from fastcrc.crc16 import mcrf4xx

MAGIC_V2 = 0xFD
HEADER_LEN = 10  # magic, len, incompat, compat, seq, sysid, compid, msgid (3 bytes)
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01
_HEADER = struct.Struct("<BBBBBBBHB")
_NUMPY_TYPES = {"B": "u1", "b": "i1", "H": "<u2", "h": "<i2", "I": "<u4", "i": "<i4", "Q": "<u8", "q": "<i8"}
_NUMPY_TYPES.update(f="<f4", d="<f8")
Unpacked = tuple[str, int, int, tuple[str, ...], tuple]  # name, sysid, compid, field names, values (wire order)


@dataclass(frozen=True)
class Layout:
    """A message's wire layout: name, id, CRC extra, struct format, field names in wire order
    and the values of the extension fields a sender may leave out."""

    name: str
    msg_id: int
    crc_extra: int
    fmt: str
    fieldnames: tuple[str, ...]
    defaults: tuple[tuple[str, Any], ...] = ()


class FrameDecoder:
    """``decode(data)`` -> (name, sysid, compid, fields) of a datagram that is one MAVLink 2
    frame of a known layout (a signed one only if ``signed``), else None; ``unpack(data)``
    the same with the field names and values as two tuples in wire order (no dict made);
    ``frames(data)`` every frame of a datagram of such frames, with its bytes."""

    def __init__(self, layouts: Iterable[Layout], signed: bool = True) -> None:
        self._by_id = {
            lay.msg_id: (lay.name, struct.Struct(lay.fmt), bytes([lay.crc_extra]), lay.fieldnames) for lay in layouts
        }
        self._flags_ok = IFLAG_SIGNED if signed else 0
        self.names = frozenset(lay[0] for lay in self._by_id.values())  # the messages it decodes

    def decode(self, data: bytes) -> tuple[str, int, int, dict[str, Any]] | None:
        got = self.unpack(data)
        if got is None:
            return None
        name, sysid, compid, names, values = got
        return name, sysid, compid, dict(zip(names, values))

    def unpack(self, data: bytes) -> Unpacked | None:
        n = len(data)
        if n < HEADER_LEN + 3 or data[0] != MAGIC_V2:
            return None
        _, plen, flags, _, _, sysid, compid, id_lo, id_hi = _HEADER.unpack_from(data)
        end = HEADER_LEN + plen
        if flags & ~self._flags_ok or n != end + 2 + (SIGNATURE_LEN if flags else 0):
            return None
        known = self._by_id.get(id_lo | id_hi << 16)
        if known is None:
            return None
        name, unpacker, extra, names = known
        size = unpacker.size
        if plen > size or mcrf4xx(data[1:end] + extra) != data[end] | data[end + 1] << 8:
            return None
        if plen == size:
            values = unpacker.unpack_from(data, HEADER_LEN)
        else:  # MAVLink 2 drops trailing zero bytes of the payload
            values = unpacker.unpack(data[HEADER_LEN:end] + bytes(size - plen))
        return name, sysid, compid, names, values

    def frames(self, data: bytes) -> list[tuple[bytes, Unpacked | None]] | None:
        """The frames of a datagram of whole MAVLink 2 frames back to back: [(frame bytes,
        ``unpack(frame)``)], with None for a frame ``unpack`` does not take (text or array
        fields, a bad CRC, an unknown id: for pymavlink's parser, that frame alone); None if
        the datagram is not whole MAVLink 2 frames (MAVLink 1, garbage, a frame cut short:
        it goes to pymavlink whole)."""
        got = self.unpack(data)
        if got is not None:  # the common case: one frame
            return [(data, got)]
        out: list[tuple[bytes, Unpacked | None]] = []
        start, n = 0, len(data)
        while start < n:
            if n - start < HEADER_LEN + 2 or data[start] != MAGIC_V2:
                return None
            end = start + HEADER_LEN + data[start + 1] + 2 + (SIGNATURE_LEN if data[start + 2] & IFLAG_SIGNED else 0)
            if end > n:
                return None
            frame = data[start:end] if start or end < n else data
            out.append((frame, self.unpack(frame)))
            start = end
        return out or None


def pack_frames(frames: list[bytes], limit: int) -> list[list[bytes]]:
    """``frames`` in order, grouped into runs of at most ``limit`` bytes (a frame longer than
    that alone): the datagrams (or stream writes) of whole frames a sender packs them into."""
    groups: list[list[bytes]] = []
    size = limit + 1
    for frame in frames:
        if size + len(frame) > limit:
            groups.append([frame])
            size = len(frame)
        else:
            groups[-1].append(frame)
            size += len(frame)
    return groups


class FrameEncoder:
    """One message type into unsigned MAVLink 2 frames: ``encode(values, seq, sysid, compid)``
    with the values in wire order, ``encode_fields(fields, ...)`` by name, or many
    messages' payloads at once (``payloads``) framed one by one (``frame``)."""

    def __init__(self, layout: Layout) -> None:
        self.layout = layout
        self._struct = struct.Struct(layout.fmt)
        self._extra = bytes([layout.crc_extra])
        self._id_lo, self._id_hi = layout.msg_id & 0xFFFF, layout.msg_id >> 16
        self._defaults = dict(layout.defaults)
        names = layout.fieldnames
        self._values = operator.itemgetter(*names) if len(names) > 1 else lambda f: (f[names[0]],)
        self._rows: np.dtype | None = None  # the payload as a numpy record (payloads), made at first use

    def encode(self, values: tuple, seq: int, sysid: int, compid: int) -> bytes:
        return self.frame(_trimmed(self._struct.pack(*values)), seq, sysid, compid)

    def frame(self, payload: bytes, seq: int, sysid: int, compid: int) -> bytes:
        """The frame of a payload as MAVLink 2 sends it (trailing zero bytes dropped, as
        ``payloads`` gives them)."""
        body = _HEADER.pack(MAGIC_V2, len(payload), 0, 0, seq, sysid, compid, self._id_lo, self._id_hi) + payload
        return body + mcrf4xx(body[1:] + self._extra).to_bytes(2, "little")

    def payloads(self, columns: Mapping[str, Any], count: int) -> list[bytes]:
        """The payloads of ``count`` messages packed at once, in the form MAVLink 2 sends
        them: ``columns`` by field name, each ``count`` values or one for all (a field not
        given is 0); what struct.pack would give per message (floats rounded to float32
        alike), for a layout without array or text fields (ValueError otherwise)."""
        if self._rows is None:
            self._rows = _record(self.layout)
        rows = np.zeros(count, self._rows)
        for name, values in columns.items():
            rows[name] = values
        whole, size = rows.tobytes(), self._struct.size
        return [_trimmed(whole[k : k + size]) for k in range(0, count * size, size)]

    def encode_fields(self, fields: dict[str, Any], seq: int, sysid: int, compid: int) -> bytes:
        """A frame of ``fields`` (the layout's names, extensions optional: KeyError if one is
        missing, ValueError if one is unknown)."""
        if self._defaults:
            fields = {**self._defaults, **fields}
        names = self.layout.fieldnames
        if len(fields) > len(names):
            raise ValueError(f"{self.layout.name}: unknown fields {sorted(set(fields) - set(names))}")
        return self.encode(self._values(fields), seq, sysid, compid)


def _trimmed(payload: bytes) -> bytes:
    """A payload as MAVLink 2 sends it: trailing zero bytes dropped, at least one byte kept."""
    return payload.rstrip(b"\0") or payload[:1]


def _record(layout: Layout) -> np.dtype:
    """The packed numpy record of a layout's struct format (one scalar per field, in wire order)."""
    codes = re.findall(r"(\d*)([a-zA-Z?])", layout.fmt)
    if any(count or code not in _NUMPY_TYPES for count, code in codes) or len(codes) != len(layout.fieldnames):
        raise ValueError(f"{layout.name}: format {layout.fmt} has array or text fields")
    types = [_NUMPY_TYPES[code] for _, code in codes]
    offsets = np.cumsum([0] + [np.dtype(t).itemsize for t in types[:-1]]).tolist()
    return np.dtype({"names": list(layout.fieldnames), "formats": types, "offsets": offsets})

"""Whole MAVLink 2 frames in and out without pymavlink's per-message objects.

Every tick brings one GLOBAL_POSITION_INT per vehicle (and status messages) and sends
one SET_POSITION_TARGET_LOCAL_NED per vehicle; pymavlink builds a message object for
each (about 12 and 7 us here). A :class:`FrameDecoder` checks and unpacks one frame with
a precompiled struct, a :class:`FrameEncoder` packs one, both with fastcrc's CRC (as
pymavlink does). Their layouts (name, id, CRC extra, wire field order and format) are
pymavlink's message classes' (codec.py, the only pymavlink importer, hands them over:
every message without array or text fields), so the frames are byte for byte the ones
pymavlink makes and accepts (tests/test_live_fastpath.py).

Only the plain case is taken: a datagram that is exactly one unsigned or signed
MAVLink 2 frame of a known layout. Anything else (MAVLink 1, several frames in a
datagram, a bad CRC, other incompatibility flags, arrays and text) returns None and goes
to pymavlink's parser, which counts and logs what is wrong. Signing is checked (and
made) by the caller.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from fastcrc.crc16 import mcrf4xx

MAGIC_V2 = 0xFD
HEADER_LEN = 10  # magic, len, incompat, compat, seq, sysid, compid, msgid (3 bytes)
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01
_HEADER = struct.Struct("<BBBBBBBHB")


@dataclass(frozen=True)
class Layout:
    """A message's wire layout: name, id, CRC extra, struct format and field names in wire order."""

    name: str
    msg_id: int
    crc_extra: int
    fmt: str
    fieldnames: tuple[str, ...]


class FrameDecoder:
    """Messages of the given layouts out of whole datagrams:
    ``decode(data)`` -> (name, sysid, compid, fields), or None for the general parser."""

    def __init__(self, layouts: Iterable[Layout]) -> None:
        self._by_id = {
            lay.msg_id: (lay.name, struct.Struct(lay.fmt), bytes([lay.crc_extra]), lay.fieldnames) for lay in layouts
        }

    def decode(self, data: bytes) -> tuple[str, int, int, dict[str, Any]] | None:
        n = len(data)
        if n < HEADER_LEN + 3 or data[0] != MAGIC_V2:
            return None
        plen, flags = data[1], data[2]
        end = HEADER_LEN + plen
        if flags & ~IFLAG_SIGNED or n != end + 2 + (SIGNATURE_LEN if flags else 0):
            return None
        known = self._by_id.get(data[7] | data[8] << 8 | data[9] << 16)
        if known is None:
            return None
        name, unpacker, extra, names = known
        size = unpacker.size
        if plen > size or mcrf4xx(data[1:end] + extra) != data[end] | data[end + 1] << 8:
            return None
        payload = data[HEADER_LEN:end]
        if plen < size:  # MAVLink 2 drops trailing zero bytes of the payload
            payload += bytes(size - plen)
        return name, data[5], data[6], dict(zip(names, unpacker.unpack(payload)))


class FrameEncoder:
    """One message type into unsigned MAVLink 2 frames: ``encode(values, seq, sysid, compid)``,
    values in the layout's wire order."""

    def __init__(self, layout: Layout) -> None:
        self.layout = layout
        self._struct = struct.Struct(layout.fmt)
        self._extra = bytes([layout.crc_extra])
        self._id_lo, self._id_hi = layout.msg_id & 0xFFFF, layout.msg_id >> 16

    def encode(self, values: tuple, seq: int, sysid: int, compid: int) -> bytes:
        payload = self._struct.pack(*values)
        payload = payload.rstrip(b"\0") or payload[:1]  # as MAVLink 2 sends it (at least one byte)
        head = _HEADER.pack(MAGIC_V2, len(payload), 0, 0, seq, sysid, compid, self._id_lo, self._id_hi)
        body = head + payload
        return body + mcrf4xx(body[1:] + self._extra).to_bytes(2, "little")

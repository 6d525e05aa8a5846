"""Whole unsigned MAVLink 2 frames in and out with precompiled structs, not pymavlink objects.

Every control tick brings one setpoint per vehicle and every position tick sends one
GLOBAL_POSITION_INT per vehicle; pymavlink's parser and message classes spend most of the
simulator's codec time on them. A :class:`FrameDecoder` checks and unpacks a datagram that
is exactly one unsigned MAVLink 2 frame; a :class:`FrameEncoder` packs one. The layouts
(name, id, CRC extra, wire-order struct format and field names) are pymavlink's own,
handed over by sim_bridge.link (the only pymavlink importer) for every message without
array or text fields, and the CRC is the same X.25 (MCRF4XX) with the message's CRC extra,
so the bytes are pymavlink's (tests/test_sim_wire.py). Anything else (MAVLink 1, signed
frames, several frames in one datagram, a bad CRC or length, unknown ids) is left to
pymavlink, which counts what is wrong.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from fastcrc.crc16 import mcrf4xx

MAGIC_V2 = 0xFD
HEADER_LEN = 10  # magic, len, incompat, compat, seq, sysid, compid, msgid (3 bytes)
_HEADER = struct.Struct("<BBBBBBBHB")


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


class Frame:
    """One decoded message, read like a pymavlink message: fields as attributes, plus the
    ``get_type`` / ``get_srcSystem`` / ``get_srcComponent`` / ``get_msgbuf`` the simulator calls."""

    def __init__(self, name: str, sysid: int, compid: int, fields: dict[str, Any], buf: bytes) -> None:
        self.__dict__.update(fields)
        self._name, self._sysid, self._compid, self._buf = name, sysid, compid, buf

    def get_type(self) -> str:
        return self._name

    def get_srcSystem(self) -> int:  # noqa: N802 - pymavlink's name
        return self._sysid

    def get_srcComponent(self) -> int:  # noqa: N802 - pymavlink's name
        return self._compid

    def get_msgbuf(self) -> bytes:
        return self._buf


class FrameDecoder:
    """``decode(data)``: the Frame of a datagram that is one unsigned MAVLink 2 frame of a known
    layout, else None (for pymavlink's parser)."""

    def __init__(self, layouts: Iterable[Layout]) -> None:
        self._by_id = {
            lay.msg_id: (lay.name, struct.Struct(lay.fmt), bytes([lay.crc_extra]), lay.fieldnames) for lay in layouts
        }

    def decode(self, data: bytes) -> Frame | None:
        n = len(data)
        if n < HEADER_LEN + 3 or data[0] != MAGIC_V2 or data[2] != 0:
            return None
        plen = data[1]
        end = HEADER_LEN + plen
        if n != end + 2:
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
        return Frame(name, data[5], data[6], dict(zip(names, unpacker.unpack(payload))), data)


class FrameEncoder:
    """One message type into unsigned MAVLink 2 frames: ``encode(fields, seq, sysid, compid)``."""

    def __init__(self, layout: Layout) -> None:
        self.layout = layout
        self._struct = struct.Struct(layout.fmt)
        self._extra = bytes([layout.crc_extra])
        self._id_lo, self._id_hi = layout.msg_id & 0xFFFF, layout.msg_id >> 16
        self._defaults = dict(layout.defaults)

    def encode(self, fields: dict[str, Any], seq: int, sysid: int, compid: int) -> bytes:
        """A frame of ``fields`` (the layout's names, extensions optional: KeyError if one is missing,
        ValueError if one is unknown)."""
        if self._defaults:
            fields = {**self._defaults, **fields}
        names = self.layout.fieldnames
        if len(fields) > len(names):
            raise ValueError(f"{self.layout.name}: unknown fields {sorted(set(fields) - set(names))}")
        payload = self._struct.pack(*[fields[name] for name in names])
        payload = payload.rstrip(b"\0") or payload[:1]  # as MAVLink 2 sends it (at least one byte)
        body = _HEADER.pack(MAGIC_V2, len(payload), 0, 0, seq, sysid, compid, self._id_lo, self._id_hi) + payload
        return body + mcrf4xx(body[1:] + self._extra).to_bytes(2, "little")

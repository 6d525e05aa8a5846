"""The simulator's whole-frame fast path: mavlink_wire.mavframe's decoder and encoders, with a
decoded frame read like a pymavlink message.

Every control tick brings one setpoint per vehicle and every position tick sends one
GLOBAL_POSITION_INT per vehicle; pymavlink's parser and message classes spend most of the
simulator's codec time on them. sim_bridge.link (the only pymavlink importer) hands over
pymavlink's layouts; an unsigned MAVLink 2 frame of one of them (one a datagram, or several
back to back) is unpacked by a struct into a :class:`Frame`, and unsigned messages are
packed the same way (tests/test_sim_wire.py: pymavlink's bytes). Any other frame (signed,
a bad CRC, an unknown id, text or arrays) is left to pymavlink, and so is a datagram that
is not whole MAVLink 2 frames (MAVLink 1, a partial frame); pymavlink counts what is wrong.
"""

from __future__ import annotations

import functools
import operator
from collections.abc import Iterable
from typing import Any

from mavlink_wire import mavframe
from mavlink_wire.mavframe import FrameEncoder, Layout

__all__ = ["Frame", "FrameDecoder", "FrameEncoder", "Layout"]


class Frame(tuple):
    """One decoded message, read like a pymavlink message: fields as attributes, plus the
    ``get_type`` / ``get_srcSystem`` / ``get_srcComponent`` / ``get_msgbuf`` the simulator calls.

    A tuple (the values, then sysid, compid and the datagram) of a class made once per message
    name and field names, whose fields are properties: a tenth of a dict-backed object's build."""

    __slots__ = ()
    _name = ""

    def __new__(cls, name: str, sysid: int, compid: int, fields: dict[str, Any], buf: bytes) -> Frame:
        return tuple.__new__(frame_class(name, tuple(fields)), (*fields.values(), sysid, compid, buf))

    def get_type(self) -> str:
        return self._name

    def get_srcSystem(self) -> int:  # noqa: N802 - pymavlink's name
        return self[-3]

    def get_srcComponent(self) -> int:  # noqa: N802 - pymavlink's name
        return self[-2]

    def get_msgbuf(self) -> bytes:
        return self[-1]


@functools.cache
def frame_class(name: str, fieldnames: tuple[str, ...]) -> type[Frame]:
    """The Frame class (named Frame too) of message ``name`` with these fields (in this order)."""
    props = {f: property(operator.itemgetter(k)) for k, f in enumerate(fieldnames)}
    return type("Frame", (Frame,), {"__slots__": (), "_name": name, **props})


class FrameDecoder:
    """``decode(data)``: the Frame of a datagram that is one unsigned MAVLink 2 frame of a known
    layout, else None (for pymavlink's parser); ``decode_all(data)``: each frame of a datagram
    of several."""

    def __init__(self, layouts: Iterable[Layout]) -> None:
        layouts = tuple(layouts)
        self._decoder = mavframe.FrameDecoder(layouts, signed=False)
        self._classes = {lay.name: frame_class(lay.name, lay.fieldnames) for lay in layouts}
        self.names = self._decoder.names

    def decode(self, data: bytes) -> Frame | None:
        got = self._decoder.unpack(data)
        if got is None:
            return None
        name, sysid, compid, _, values = got
        return tuple.__new__(self._classes[name], (*values, sysid, compid, data))

    def decode_all(self, data: bytes) -> list[tuple[bytes, Frame | None]] | None:
        """The frames of a datagram of whole MAVLink 2 frames back to back (one or several, as a
        client packs a tick's setpoints to a shared port): [(frame bytes, its Frame)], None
        in place of a frame ``decode`` does not take (for pymavlink, that frame alone); None
        if the datagram is not whole MAVLink 2 frames (for pymavlink, whole)."""
        got = self._decoder.frames(data)
        if got is None:
            return None
        classes, new = self._classes, tuple.__new__
        return [
            (raw, None if one is None else new(classes[one[0]], (*one[4], one[1], one[2], raw))) for raw, one in got
        ]

"""The simulator's whole-frame fast path: formation.mavframe's decoder and encoders, with a
decoded frame read like a pymavlink message.

Every control tick brings one setpoint per vehicle and every position tick sends one
GLOBAL_POSITION_INT per vehicle; pymavlink's parser and message classes spend most of the
simulator's codec time on them. sim_bridge.link (the only pymavlink importer) hands over
pymavlink's layouts; a datagram that is exactly one unsigned MAVLink 2 frame of one of them
is unpacked by a struct into a :class:`Frame`, and unsigned messages are packed the same
way (tests/test_sim_wire.py: pymavlink's bytes). Anything else (MAVLink 1, signed frames,
several frames in one datagram, a bad CRC or length, unknown ids) is left to pymavlink,
which counts what is wrong.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from formation import mavframe
from formation.mavframe import FrameEncoder, Layout

__all__ = ["Frame", "FrameDecoder", "FrameEncoder", "Layout"]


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
        self._decoder = mavframe.FrameDecoder(layouts, signed=False)
        self.names = self._decoder.names

    def decode(self, data: bytes) -> Frame | None:
        got = self._decoder.decode(data)
        return None if got is None else Frame(*got, data)

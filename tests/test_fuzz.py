"""Property-based fuzzing (hypothesis, derandomised so CI repeats it): the decoder path and the mission loader.

Decoder path: random datagrams, and well-formed MAVLink frames of the message types the
companion reads with random payloads (valid CRCs, so they reach the handlers), alone,
corrupted or glued to garbage, go through Link.receive, the router and the vehicle state
handlers: nothing raises, no handler fails, corrupt frames are counted as bad data, and
no implausible position is ever believed.
Mission loader: random bytes, mutated shipped missions (text) and missions whose fields
are replaced by random values: each one loads, or fails with one MissionError line.
"""

from __future__ import annotations

import math
import select
import socket
import struct
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.generator.mavcrc import x25crc

from companion.live.clock import MissionClock
from companion.live.codec import Link
from companion.live.router import Router
from companion.live.vehicle_state import VehicleState
from companion.mission_file import load_mission
from formation.mission import MissionError, Origin
from live_fakes import FakeWall
from live_procs import free_udp_port

REPO = Path(__file__).resolve().parents[1]
MISSIONS = REPO / "missions"
FUZZ = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
READ_IDS = [
    mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink.MAVLINK_MSG_ID_STATUSTEXT,
    mavlink.MAVLINK_MSG_ID_COMMAND_ACK,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
    mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION,
]


def frame_v1(msgid: int, payload: bytes, sysid: int, compid: int, seq: int = 0) -> bytes:
    """A MAVLink 1 frame with a correct checksum around any payload of the message's size."""
    cls = mavlink.mavlink_map[msgid]
    payload = payload[: cls.unpacker.size].ljust(cls.unpacker.size, b"\0")
    header = struct.pack("<BBBBBB", 0xFE, len(payload), seq, sysid, compid, msgid)
    crc = x25crc(header[1:] + payload)
    crc.accumulate(bytes([cls.crc_extra]))
    return header + payload + struct.pack("<H", crc.crc)


frames = st.builds(
    frame_v1,
    st.sampled_from(READ_IDS),
    st.binary(min_size=0, max_size=60),
    st.sampled_from([1, 2, 3, 200]),
    st.sampled_from([1, 1, 1, 191]),
    st.integers(0, 255),
)


class Receiver:
    """A companion link (udpin on 127.0.0.1) with the router and two vehicle states behind it."""

    def __init__(self) -> None:
        port = free_udp_port()
        self.wall = FakeWall(0.0)
        self.link = Link(f"udpin:127.0.0.1:{port}", wall=self.wall)  # receive times on the clock's wall
        self.addr = ("127.0.0.1", port)
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        clock = MissionClock(self.wall)
        self.vehicles = [VehicleState(f"v{s}", s, s - 1, Origin(), clock.now, clock.observe) for s in (1, 2)]
        self.router = Router({(self.link.url, v.sysid): v for v in self.vehicles})

    def send(self, datagram: bytes) -> list:
        """Deliver one datagram and everything decoded from it to the router."""
        self.tx.sendto(datagram, self.addr)
        select.select([self.link.fileno()], [], [], 2.0)
        self.wall.advance(0.05)
        msgs = self.link.receive()
        self.router.dispatch_all(msgs)
        return msgs

    def close(self) -> None:
        self.tx.close()
        self.link.close()


@pytest.fixture(scope="module")
def rx():
    r = Receiver()
    yield r
    r.close()


def _believed_positions_are_plausible(rx: Receiver) -> None:
    for v in rx.vehicles:
        if v.lla is not None:
            lat, lon, alt = v.lla
            assert abs(lat) <= 90 and abs(lon) <= 180 and (lat, lon) != (0.0, 0.0)
            assert all(math.isfinite(x) for x in v.pos_enu_m) and all(math.isfinite(x) for x in v.vel_enu_m_s)


@FUZZ
@given(
    datagram=st.one_of(
        st.binary(min_size=1, max_size=300),
        st.lists(frames, min_size=1, max_size=4).map(b"".join),
        st.tuples(st.binary(max_size=40), frames, st.binary(max_size=40)).map(b"".join),
    )
)
def test_random_and_random_payload_datagrams_never_raise(rx, datagram):
    rx.send(datagram)
    assert rx.router.errors == 0  # no handler raised (the router would have contained it)
    _believed_positions_are_plausible(rx)


@FUZZ
@given(good=frames, flip_at=st.integers(6, 200), flip=st.integers(1, 255), after=frames)
def test_a_corrupted_frame_is_counted_bad_and_the_next_one_still_read(rx, good, flip_at, flip, after):
    """One byte of payload or checksum changed: the CRC (CRC-16, which detects every
    single-byte error) rejects it; the frame after it in the datagram is read."""
    bad = bytearray(good)
    bad[flip_at % (len(bad) - 6) + 6] ^= flip
    before = rx.link.counters["bad"]
    msgs = rx.send(bytes(bad) + after)
    assert rx.link.counters["bad"] > before
    assert len(msgs) == 1 and msgs[0].type == mavlink.mavlink_map[after[5]].msgname
    assert rx.router.errors == 0
    _believed_positions_are_plausible(rx)


# ---------------------------------------------------------------- the mission loader

BASE_TEXT = (MISSIONS / "static.yaml").read_text()
BASE = yaml.safe_load(BASE_TEXT)
scalars = st.none() | st.booleans() | st.integers(-(10**6), 10**6) | st.floats() | st.text(max_size=10)
values = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3),
    max_leaves=6,
)


def _paths(node, prefix=()):
    """Every key path into a YAML tree."""
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


PATHS = [p for p in _paths(BASE) if p]


def _replaced(path, value):
    data = yaml.safe_load(BASE_TEXT)
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return data


def _loads_or_one_line(path: Path) -> None:
    try:
        load_mission(path)
    except MissionError as exc:
        text = str(exc)
        assert text.startswith(str(path)) and "\n" not in text and len(text) < 500


@FUZZ
@given(raw=st.binary(max_size=400))
def test_random_bytes_give_one_line(tmp_path, raw):
    path = tmp_path / "m.yaml"
    path.write_bytes(raw)
    _loads_or_one_line(path)


@FUZZ
@given(cut=st.integers(0, len(BASE_TEXT)), length=st.integers(0, 40), insert=st.text(max_size=12))
def test_mutated_mission_text_gives_one_line(tmp_path, cut, length, insert):
    path = tmp_path / "m.yaml"
    path.write_text(BASE_TEXT[:cut] + insert + BASE_TEXT[cut + length :], encoding="utf-8")
    _loads_or_one_line(path)


@FUZZ
@given(where=st.sampled_from(PATHS), value=values)
def test_mission_fields_replaced_by_random_values_give_one_line(tmp_path, where, value):
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(_replaced(where, value)), encoding="utf-8")
    _loads_or_one_line(path)


def test_mission_file_that_is_not_utf8_is_one_line_and_exit_2(tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes(BASE_TEXT.replace("scene: static", "scene: st\xe4tic").encode("latin-1"))
    with pytest.raises(MissionError, match=r"latin1.yaml: not UTF-8 text \(byte 0xe4 at offset \d+\)"):
        load_mission(path)
    proc = subprocess.run(
        [sys.executable, "-m", "companion", "--mission", str(path), "--offline", "--out", str(tmp_path / "run")],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=60,
    )
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "not UTF-8 text" in proc.stderr

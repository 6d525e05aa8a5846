"""A pymavlink client against the simulator's ArduPilot personality: the whole guided flight.

Also home of :class:`MavClient`, the small pymavlink client the other test_sim_* files use.
"""

from __future__ import annotations

import math
import os
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from sim_bridge.launch import SimProcess  # noqa: E402

pytestmark = pytest.mark.integration

GUIDED, LOITER, LAND_MODE, BRAKE = 4, 5, 9, 17
VEL_ONLY = 0x0DC7
ARMED = 128


class MavClient:
    """One pymavlink udpout connection to one simulator port, acting as a GCS (sysid 255)."""

    def __init__(self, port: int, sysid: int = 1, source_system: int = 255, heartbeat: bool = True) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=source_system, source_component=190
        )
        self.mav = self.conn.mav
        self.sysid = sysid
        self.heartbeat = heartbeat
        self._next_hb = 0.0
        self.received: list = []
        self.mark = 0
        self.pump()

    def pump(self) -> None:
        """Send the GCS heartbeat if one is due (also keeps the simulator's peer entry alive)."""
        now = time.monotonic()
        if self.heartbeat and now >= self._next_hb:
            self.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self._next_hb = now + 0.25

    def wait(
        self, types, cond=lambda m: True, timeout_s: float = 10.0, sysid: int | None = None, since: int | None = None
    ):
        """The first message of ``types`` from ``sysid`` satisfying ``cond``; fails the test on timeout.

        since: also look at the messages already received from this index of ``received`` on.
        """
        sysid = self.sysid if sysid is None else sysid
        types = [types] if isinstance(types, str) else list(types)

        def match(msg) -> bool:
            return msg.get_type() in types and msg.get_srcSystem() == sysid and cond(msg)

        if since is not None:
            for msg in self.received[since:]:
                if match(msg):
                    return msg
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.pump()
            msg = self.conn.recv_match(blocking=True, timeout=0.1)
            if msg is None:
                continue
            self.received.append(msg)
            if match(msg):
                return msg
        raise AssertionError(f"no {types} from sysid {sysid} matching the condition within {timeout_s} s")

    def command(self, command: int, *params: float, sysid: int | None = None, timeout_s: float = 5.0) -> int:
        """COMMAND_LONG and the result of its COMMAND_ACK."""
        sysid = self.sysid if sysid is None else sysid
        p = list(params) + [0.0] * (7 - len(params))
        self.mark = len(self.received)
        self.mav.command_long_send(sysid, 1, command, 0, *p)
        ack = self.wait("COMMAND_ACK", lambda m: m.command == command, timeout_s, sysid)
        assert ack.get_srcComponent() == 1
        return ack.result

    def set_interval(self, msg_id: int, hz: float, sysid: int | None = None) -> None:
        assert self.command(511, msg_id, 1e6 / hz, sysid=sysid) == 0

    def request_position_streams(self, hz: float = 20.0, sysid: int | None = None) -> None:
        """GLOBAL_POSITION_INT, LOCAL_POSITION_NED and SYS_STATUS at ``hz``, HEARTBEAT at 4 Hz,
        asked in one datagram (four frames), then each ack awaited. The simulator starts a
        stream at the time it handles the request; one datagram is handled in one wake-up, so
        the position streams share their phase (each LOCAL_POSITION_NED has the time_boot_ms
        of a GLOBAL_POSITION_INT) however loaded the machine. Asked one by one, a round trip
        apart, they could start a physics tick apart."""
        sysid = self.sysid if sysid is None else sysid
        frames = [
            self.mav.command_long_encode(sysid, 1, 511, 0, msg_id, 1e6 / (hz if msg_id != 0 else 4.0), 0, 0, 0, 0, 0)
            for msg_id in (33, 32, 1, 0)
        ]
        start = len(self.received)
        self.conn.write(b"".join(f.pack(self.mav) for f in frames))
        acks: list = []

        def new_ack(m) -> bool:
            return m.command == 511 and all(m is not a for a in acks)

        for _ in frames:
            acks.append(self.wait("COMMAND_ACK", new_ack, 5.0, sysid, since=start))
        assert [a.result for a in acks] == [0, 0, 0, 0]

    def wait_ready(self, timeout_s: float = 15.0, sysid: int | None = None) -> None:
        self.wait("SYS_STATUS", lambda m: m.onboard_control_sensors_health & 0x10000000, timeout_s, sysid)

    def velocity(self, vn: float, ve: float, vd: float, sysid: int | None = None) -> None:
        sysid = self.sysid if sysid is None else sysid
        self.mav.set_position_target_local_ned_send(0, sysid, 1, 1, VEL_ONLY, 0, 0, 0, vn, ve, vd, 0, 0, 0, 0, 0)

    def close(self) -> None:
        self.conn.close()


def guided_takeoff(cli: MavClient, alt_m: float = 5.0) -> None:
    assert cli.command(176, 1, GUIDED) == 0
    assert cli.command(400, 1) == 0
    assert cli.command(22, 0, 0, 0, 0, 0, 0, alt_m) == 0
    cli.wait("LOCAL_POSITION_NED", lambda m: m.z < -(alt_m - 0.2), 20)


@pytest.fixture
def ardupilot():
    with SimProcess(["--vehicles", "1", "--base-port", "0", "--speedup", "8", "--ready-after-s", "2"]) as sim:
        cli = MavClient(sim.ports[1])
        yield sim, cli
        cli.close()


def test_guided_velocity_flight_brakes_lands_and_disarms(ardupilot):
    sim, cli = ardupilot
    hb = cli.wait("HEARTBEAT")
    assert (hb.type, hb.autopilot, hb.custom_mode) == (2, 3, 0)
    assert cli.command(400, 1) == 4  # refused before ready: MAV_RESULT_FAILED ...
    text = cli.wait("STATUSTEXT", lambda m: "PreArm" in m.text)  # ... with the reason
    assert "Position" in text.text
    cli.request_position_streams()
    cli.wait_ready()
    guided_takeoff(cli)
    start = cli.wait("LOCAL_POSITION_NED")
    deadline = time.monotonic() + 1.5
    while time.monotonic() < deadline:  # 2 m/s north, 1 m/s east for ~12 sim seconds
        cli.velocity(2.0, 1.0, 0.0)
        msg = cli.wait("LOCAL_POSITION_NED", timeout_s=2)
    assert msg.vx == pytest.approx(2.0, abs=0.1) and msg.vy == pytest.approx(1.0, abs=0.1)
    assert msg.x - start.x > 10 and msg.y - start.y > 5
    assert (msg.x - start.x) / (msg.y - start.y) == pytest.approx(2.0, rel=0.15)
    stopped_sending = msg.time_boot_ms
    # GUID_TIMEOUT (3 s): the copter stops by itself
    still = cli.wait("LOCAL_POSITION_NED", lambda m: math.hypot(m.vx, m.vy) < 0.05, 10)
    assert still.time_boot_ms - stopped_sending > 3000
    moving = [
        m
        for m in cli.received
        if m.get_type() == "LOCAL_POSITION_NED" and stopped_sending < m.time_boot_ms < stopped_sending + 2800
    ]
    assert moving and all(math.hypot(m.vx, m.vy) > 1.5 for m in moving)
    held = cli.wait("LOCAL_POSITION_NED", lambda m: m.time_boot_ms > still.time_boot_ms + 2000)
    assert math.hypot(held.x - still.x, held.y - still.y) < 0.3
    assert cli.command(21) == 0
    cli.wait("HEARTBEAT", lambda m: m.custom_mode == LAND_MODE)
    hb = cli.wait("HEARTBEAT", lambda m: not m.base_mode & ARMED, 20)
    assert hb.custom_mode == LAND_MODE
    pos = cli.wait("LOCAL_POSITION_NED")
    assert pos.z == pytest.approx(0.0, abs=0.05)
    report = sim.stop()
    assert report["per_vehicle"]["vehicle1"]["armed"] is False
    assert report["collisions"] == 0


def test_global_position_and_home(ardupilot):
    sim, cli = ardupilot
    cli.set_interval(33, 10)
    cli.set_interval(1, 4)
    gpi = cli.wait("GLOBAL_POSITION_INT")
    assert (gpi.lat, gpi.lon, gpi.relative_alt) == (0, 0, 0)  # ArduPilot before it has a position
    assert cli.command(512, 242) == 4  # no home before the EKF origin is set
    cli.wait_ready()
    gpi = cli.wait("GLOBAL_POSITION_INT", lambda m: m.lat != 0)
    # 1e-7 deg is 1.1 cm: abs=2 is 4 x the 5 mm std of ArduPilot's position error; alt (mm) 5 x its 10 mm std
    assert gpi.lat == pytest.approx(47.397742e7, abs=2) and gpi.lon == pytest.approx(8.545594e7, abs=2)
    assert gpi.alt == pytest.approx(488000, abs=50) and gpi.relative_alt == pytest.approx(0, abs=50)
    assert cli.command(512, 242) == 0
    home = cli.wait("HOME_POSITION", since=cli.mark)
    assert home.latitude == pytest.approx(47.397742e7, abs=1) and home.altitude == pytest.approx(488000, abs=2)
    assert cli.command(512, 148) == 0
    version = cli.wait("AUTOPILOT_VERSION", since=cli.mark)
    assert version.capabilities & 0x80 and version.capabilities & 0x2000
    assert cli.command(12345) == 3  # unknown command: UNSUPPORTED

"""The vehicle logic on simulated time, without sockets: modes, arming, takeoff, timeouts, failsafes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation.vehicle_model import VehicleLimits
from mavlink_wire.mavlink_enums import MavResult
from sim_bridge import failsafes
from sim_bridge.autopilot import Vehicle
from sim_bridge.personality import ARDUPILOT, PX4
from sim_bridge.setpoints import Target
from sim_bridge.world import World

DT = 0.02
NAN3 = np.full(3, np.nan)


class Rig:
    """One vehicle in a world, advanced tick by tick as the server does."""

    def __init__(self, personality, ready_at_s: float = 1.0, z: float = 0.0) -> None:
        self.world = World(np.array([[0.0, 0.0, z]]), np.zeros((1, 3)), VehicleLimits(), ["v"])
        self.v = Vehicle(0, 1, "v", personality, self.world, np.zeros(3), ready_at_s)
        self.t = 0.0

    def run(self, seconds: float, until=None) -> float:
        for _ in range(int(round(seconds / DT))):
            events = self.world.step(DT)
            self.t = self.world.time_s
            failsafes.tick(self.v, self.t, bool(events["touchdown"][0]))
            if until is not None and until():
                break
        return self.t

    @property
    def z(self) -> float:
        return float(self.world.pos[0, 2])

    def texts(self) -> list[str]:
        return [m.fields["text"].decode() for m in self.v.outbox if m.name == "STATUSTEXT"]


def velocity(vn: float, ve: float, vu: float = 0.0) -> Target:
    return Target(NAN3, np.array([ve, vn, vu]), NAN3)


def test_ardupilot_arming_rules():
    r = Rig(ARDUPILOT)
    assert r.v.arm(r.t) == MavResult.FAILED and "PreArm: Need Position Estimate" in r.texts()
    r.run(1.0)
    assert r.v.set_mode("LAND", r.t) == MavResult.ACCEPTED
    assert r.v.arm(r.t) == MavResult.FAILED and "Arm: Mode not armable" in r.texts()
    assert r.v.set_mode("GUIDED", r.t) == MavResult.ACCEPTED and r.v.arm(r.t) == MavResult.ACCEPTED and r.v.armed
    assert (r.v.home_enu_m == 0).all() and r.v.home_version == 1


def test_ardupilot_takeoff_only_armed_in_guided():
    r = Rig(ARDUPILOT, ready_at_s=0.0)
    assert r.v.takeoff(5.0, r.t) == MavResult.FAILED  # disarmed
    r.v.arm(r.t)
    assert r.v.takeoff(5.0, r.t) == MavResult.FAILED  # STABILIZE
    r.v.set_mode("GUIDED", r.t)
    assert r.v.takeoff(5.0, r.t) == MavResult.ACCEPTED
    r.run(10, until=lambda: r.z > 4.95)
    assert r.z == pytest.approx(5.0, abs=0.06) and r.t == pytest.approx(5 / 2.5 + 1.5, abs=1.5)
    assert r.v.takeoff(8.0, r.t) == MavResult.FAILED  # already flying
    assert r.v.disarm(r.t) == MavResult.FAILED  # not in flight without force


def test_guid_timeout_stops_velocity_but_keeps_position_targets():
    r = Rig(ARDUPILOT, ready_at_s=0.0)
    r.v.arm(r.t), r.v.set_mode("GUIDED", r.t), r.v.takeoff(5.0, r.t)
    r.run(10, until=lambda: r.z > 4.95)
    assert r.v.setpoint(velocity(3.0, 0.0), r.t)
    sent = r.t
    r.run(2.9)
    assert r.world.vel[0, 1] == pytest.approx(3.0, abs=0.05)
    r.run(3.0, until=lambda: np.linalg.norm(r.world.vel[0]) < 0.05)
    assert 3.0 < r.t - sent < 4.5
    pos_target = Target(np.array([0.0, 0.0, 5.0]), NAN3, NAN3)
    r.v.setpoint(pos_target, r.t)
    r.run(20)
    assert r.world.pos[0] == pytest.approx([0, 0, 5], abs=0.05)  # position targets never time out


def test_setpoints_ignored_outside_guided_or_on_the_ground():
    r = Rig(ARDUPILOT, ready_at_s=0.0)
    assert not r.v.setpoint(velocity(1, 0), r.t)
    r.v.set_mode("GUIDED", r.t), r.v.arm(r.t)
    assert not r.v.setpoint(velocity(1, 0, 1), r.t)  # landed: GUIDED waits for a takeoff
    r.run(1)
    assert r.z == 0.0


def test_disarm_delay_and_force_disarm_in_flight():
    r = Rig(ARDUPILOT, ready_at_s=0.0)
    r.v.set_mode("GUIDED", r.t), r.v.arm(r.t)
    r.run(9.9)
    assert r.v.armed
    r.run(0.2)
    assert not r.v.armed
    r.v.arm(r.t), r.v.takeoff(5.0, r.t)
    r.run(10, until=lambda: r.z > 4.95)
    assert r.v.disarm(r.t, force=True) == MavResult.ACCEPTED
    r.run(10, until=lambda: r.z == 0.0)
    assert r.z == 0.0 and not r.world.flying[0]


def test_ardupilot_gcs_failsafe_needs_its_parameter_and_sysid():
    r = Rig(ARDUPILOT, ready_at_s=0.0)
    r.v.set_mode("GUIDED", r.t), r.v.arm(r.t), r.v.takeoff(5.0, r.t)
    r.v.gcs_heartbeat(255, 6, r.t)
    r.run(10, until=lambda: r.z > 4.95)
    r.run(6)
    assert r.v.mode == "GUIDED"  # FS_GCS_ENABLE = 0 by default, as on ArduCopter
    r.v.params["FS_GCS_ENABLE"] = 1
    r.v.gcs_heartbeat(255, 6, r.t)
    for _ in range(6):
        r.v.gcs_heartbeat(42, 6, r.t)  # not SYSID_MYGCS
        r.run(1)
    assert r.v.mode == "RTL" and r.v.gcs_failsafe and "GCS Failsafe" in r.texts()


def test_land_disarms_on_touchdown():
    r = Rig(ARDUPILOT, ready_at_s=0.0)
    r.v.set_mode("GUIDED", r.t), r.v.arm(r.t), r.v.takeoff(12.0, r.t)
    r.run(20, until=lambda: r.z > 11.95)
    assert r.v.set_mode("LAND", r.t) == MavResult.ACCEPTED
    start = r.t
    r.run(60, until=lambda: not r.v.armed)
    assert not r.v.armed and r.z == 0.0
    assert r.t - start == pytest.approx(2 / 1.5 + 10 / 0.5, abs=1.5)  # fast above LAND_ALT_LOW, then 0.5 m/s


def test_px4_takeoff_offboard_and_loss():
    r = Rig(PX4, ready_at_s=0.0)
    assert r.v.mode == "AUTO.LOITER" and r.v.arm(r.t) == MavResult.ACCEPTED
    assert r.v.takeoff(math.nan, r.t) == MavResult.ACCEPTED and r.v.mode == "AUTO.TAKEOFF"
    r.run(10, until=lambda: r.v.mode == "AUTO.LOITER")
    assert r.z == pytest.approx(2.5, abs=0.16)
    assert r.v.set_mode("OFFBOARD", r.t) == MavResult.TEMPORARILY_REJECTED
    assert not r.v.setpoint(velocity(1.0, 0.0), r.t)  # remembered, not flown outside OFFBOARD
    assert r.v.set_mode("OFFBOARD", r.t) == MavResult.ACCEPTED
    for _ in range(50):
        r.v.setpoint(velocity(1.0, 0.0), r.t)
        r.run(DT)
    assert r.world.vel[0, 1] == pytest.approx(1.0, abs=0.05)
    lost = r.t
    r.run(3, until=lambda: r.v.mode != "OFFBOARD")
    assert r.v.mode == "AUTO.LOITER" and 0.95 < r.t - lost < 1.1  # the last setpoint came one tick earlier


def test_px4_offboard_loss_action_and_landing_disarm():
    r = Rig(PX4, ready_at_s=0.0, z=0.0)
    r.v.params["COM_OBL_RC_ACT"] = 4  # land
    r.v.arm(r.t), r.v.takeoff(math.nan, r.t)
    r.run(10, until=lambda: r.v.mode == "AUTO.LOITER")
    r.v.setpoint(velocity(0, 0), r.t)
    r.v.set_mode("OFFBOARD", r.t)
    r.run(2)
    assert r.v.mode == "AUTO.LAND"
    r.run(20, until=lambda: not r.world.flying[0])
    assert r.v.armed  # COM_DISARM_LAND: 2 s after touchdown
    landed = r.t
    r.run(5, until=lambda: not r.v.armed)
    assert r.t - landed == pytest.approx(2.0, abs=0.05)


def test_failure_descends_and_disarms():
    r = Rig(ARDUPILOT, ready_at_s=0.0, z=6.0)
    r.v.armed, r.v.mode = True, "GUIDED"
    r.v.fail()
    r.run(10, until=lambda: r.z == 0.0)
    assert r.t == pytest.approx(6 / 1.5, abs=0.6) and not r.v.armed and r.v.failed


def test_px4_data_link_loss_action():
    r = Rig(PX4, ready_at_s=0.0)
    r.v.params["NAV_DLL_ACT"] = 3  # land
    r.v.arm(r.t), r.v.takeoff(math.nan, r.t)
    r.v.gcs_heartbeat(255, 2, r.t)  # not a GCS-type heartbeat: does not count
    r.run(15)
    assert r.v.mode == "AUTO.LOITER"
    r.v.gcs_heartbeat(7, 6, r.t)
    r.run(9.9)
    assert r.v.mode == "AUTO.LOITER"
    r.run(0.3)
    assert r.v.mode == "AUTO.LAND" and "Failsafe: no datalink" in r.texts()


def test_wind_pushes_a_hovering_vehicle_downwind_but_the_hold_holds():
    world = World(
        np.array([[0.0, 0.0, 10.0]]), np.zeros((1, 3)), VehicleLimits(), ["v"], wind_m_s=np.array([5.0, 0.0, 0.0])
    )
    for _ in range(1000):
        world.step(DT)
    assert 0.3 < world.pos[0, 0] < 3.0 and abs(world.pos[0, 1]) < 1e-6 and world.pos[0, 2] == pytest.approx(10.0)
    assert np.linalg.norm(world.vel[0]) < 0.01


def test_only_position_modes_wait_for_a_position():
    r = Rig(ARDUPILOT, ready_at_s=5.0)
    assert r.v.set_mode("ALT_HOLD", r.t) == MavResult.ACCEPTED and r.v.set_mode("STABILIZE", r.t) == MavResult.ACCEPTED
    assert r.v.set_mode("LOITER", r.t) == MavResult.FAILED and r.v.set_mode("GUIDED", r.t) == MavResult.FAILED
    assert r.v.set_mode("LAND", r.t) == MavResult.ACCEPTED
    p = Rig(PX4, ready_at_s=5.0)
    assert p.v.set_mode("AUTO.RTL", p.t) == MavResult.TEMPORARILY_REJECTED
    assert p.v.set_mode("MANUAL", p.t) == MavResult.TEMPORARILY_REJECTED  # no RC in the simulator


def test_landing_by_setpoints_is_detected_and_disarm_delay_follows():
    r = Rig(ARDUPILOT, ready_at_s=0.0)
    r.v.set_mode("GUIDED", r.t), r.v.arm(r.t), r.v.takeoff(2.0, r.t)
    r.run(10, until=lambda: r.z > 1.95)
    r.v.setpoint(velocity(0.0, 0.0, -1.5), r.t)  # down within GUID_TIMEOUT
    r.run(5, until=lambda: not r.world.flying[0])
    assert not r.world.flying[0] and r.z == 0.0 and r.v.armed and r.v.mode == "GUIDED"
    landed = r.t
    r.run(12, until=lambda: not r.v.armed)
    assert not r.v.armed and r.t - landed == pytest.approx(10.0, abs=0.1)
    assert not r.v.setpoint(velocity(0.0, 0.0, 1.0), r.t)  # on the ground GUIDED waits for a takeoff

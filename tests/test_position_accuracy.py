"""Each vehicle's reported position accuracy, from the wire to the law's margins: what the
simulator reports for its errors (GPS_RAW_INT h_acc), what the companion takes from it
(formation.control.control_step's pos_sigma_m), and what it refuses to believe."""

from __future__ import annotations

import math

import pytest

from companion.live.clock import MissionClock
from companion.live.vehicle_state import MAX_H_ACC_M, VehicleState
from formation.control import axis_sigma_m
from formation.mission import Origin
from live_fakes import FakeWall, msg
from sim_bridge import messages
from sim_bridge.navigation import NAV_DEFAULTS, horizontal_accuracy_m


def test_the_simulator_reports_the_rms_of_its_own_horizontal_error():
    """PX4's personality drifts 0.5 m per axis with 1 cm of white noise: the 2-D RMS is sqrt 2 of
    the per-axis deviation; the ideal one reports the truth (0: nothing to widen)."""
    px4 = NAV_DEFAULTS["px4"]
    assert horizontal_accuracy_m(px4) == pytest.approx(math.sqrt(2 * (0.5**2 + 0.01**2)))
    assert horizontal_accuracy_m(NAV_DEFAULTS["ideal"]) == 0.0
    assert horizontal_accuracy_m(NAV_DEFAULTS["ideal"], 0.3) == pytest.approx(0.3 * math.sqrt(2))  # --gps-noise-m
    assert messages.gps_raw_int(0, True, 47, 8, 488, 0, 0, 0.7072).fields["h_acc"] == 707  # mm
    assert messages.gps_raw_int(0, False, 47, 8, 488, 0, 0, 0.7072).fields["h_acc"] == 0  # no fix: not reported


def test_the_per_axis_sigma_of_a_horizontal_accuracy_is_its_rms_over_sqrt_2():
    assert axis_sigma_m([math.sqrt(2) * 0.5, 0.0]).tolist() == pytest.approx([0.5, 0.0])


class _Vehicle:
    def __init__(self):
        clock = MissionClock(FakeWall(0.0))
        self.logs: list[str] = []
        self.v = VehicleState("v1", 1, 0, Origin(), clock.now, clock.observe, self.logs.append)

    def gps(self, h_acc_mm: int, fix_type: int = 3) -> None:
        self.v.handle(msg("GPS_RAW_INT", 1, fix_type=fix_type, h_acc=h_acc_mm))

    def estimator(self, accuracy_m: float) -> None:
        self.v.handle(msg("ESTIMATOR_STATUS", 1, pos_horiz_accuracy=accuracy_m))


def test_the_estimators_accuracy_is_taken_over_the_gps_and_none_reported_is_zero():
    car = _Vehicle()
    assert car.v.horizontal_accuracy_m == 0.0  # nothing reported: the safety distance alone
    car.gps(0)  # h_acc is a MAVLink 2 extension: 0 when the sender leaves it out
    car.gps(99_999_000, fix_type=1)  # what a receiver without a fix says is of no position flown on
    assert car.v.horizontal_accuracy_m == 0.0
    car.gps(707)
    assert car.v.horizontal_accuracy_m == pytest.approx(0.707)
    car.estimator(0.4)
    car.gps(900)
    assert car.v.horizontal_accuracy_m == pytest.approx(0.4)  # the estimate's own, which the law flies on
    car.estimator(math.nan)
    assert car.v.horizontal_accuracy_m == pytest.approx(0.4)  # a NaN is no report
    assert car.logs == [
        "v1: horizontal accuracy 0.71 m (GPS_RAW_INT h_acc)",
        "v1: horizontal accuracy 0.40 m (ESTIMATOR_STATUS)",
    ]


def test_a_forged_or_hopeless_accuracy_is_capped_and_said_once():
    """A radio can carry any number: 4,000 km of h_acc would widen every margin past any
    formation. It is taken as MAX_H_ACC_M, in one line, and not again while it stays beyond."""
    car = _Vehicle()
    car.gps(4_000_000_000)
    car.gps(3_000_000_000)
    assert car.v.horizontal_accuracy_m == MAX_H_ACC_M
    assert car.logs == [f"v1: GPS_RAW_INT h_acc says 4000000.0 m, taken as {MAX_H_ACC_M:g} m"]

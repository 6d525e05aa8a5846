"""The hold at the goal (formation.hold): filtered, tolerant of estimator noise, blind to released vehicles;
one rule (formation.kernels.hold) for the live run and the compiled offline flight."""

from pathlib import Path

import numpy as np
import pytest

from companion import offline
from companion.mission_file import load_mission
from formation import hold
from formation.mission import HoldParams, parse_mission
from formation.plan import plan_from_mission

MISSIONS = Path(__file__).resolve().parents[1] / "missions"


def _plan():
    mission = parse_mission(
        {
            "scene": "t",
            "groups": [
                {
                    "name": "g",
                    "goal_m": [100, 0],
                    "altitude_m": 10,
                    "vehicles": [
                        {"name": "L", "role": "leader", "position_m": [0, 0]},
                        {"name": "a", "role": "follower", "position_m": [-12, 0], "offset_m": [-12, 0]},
                        {"name": "b", "role": "follower", "position_m": [0, -12], "offset_m": [0, -12]},
                    ],
                }
            ],
        }
    )
    return mission, plan_from_mission(mission)


AT_GOAL = np.array([[100, 0, 10], [88, 0, 10], [100, -12, 10]], dtype=float)


def _run(plan, mission, pos_fn, vel_fn, seconds, dt=0.05, flown=None):
    tracker = hold.HoldTracker()
    flown = np.ones(plan.n, dtype=bool) if flown is None else flown
    held = []
    for k in range(int(seconds / dt)):
        t = k * dt
        tracker = hold.update(
            tracker, plan, mission.hold, mission.leader.goal_tolerance_m, t, pos_fn(t), vel_fn(t), flown
        )
        held.append(tracker.held_for_s(t))
    return np.array(held)


def test_a_formation_at_rest_at_its_goal_holds_from_the_first_sample():
    mission, plan = _plan()
    held = _run(plan, mission, lambda t: AT_GOAL, lambda t: np.zeros((3, 3)), 20.0)
    assert held[-1] == pytest.approx(20.0 - 0.05)


def test_gps_grade_noise_does_not_break_the_hold():
    """White position noise of 0.5 m per axis and velocity noise of 0.2 m/s (the PX4 trace's
    speed noise) on every sample: raw, a follower is outside 1.5 m and some vehicle faster
    than 0.3 m/s on most samples; filtered over 2 s (40 samples at 20 Hz: std / sqrt(40 / 2)
    ~ 0.11 m and 0.045 m/s) the tolerances are 10 and 6 standard deviations away."""
    mission, plan = _plan()
    rng = np.random.default_rng(1)
    held = _run(
        plan, mission, lambda t: AT_GOAL + rng.normal(0, 0.5, (3, 3)), lambda t: rng.normal(0, 0.2, (3, 3)), 40.0
    )
    assert held[-1] >= 40.0 - 4 * mission.hold.filter_s  # settled once the filter has converged, then never broken


def test_a_follower_off_its_slot_breaks_the_hold_and_a_released_one_does_not():
    mission, plan = _plan()
    off = AT_GOAL.copy()
    off[1, :2] += [0, 3.0]  # 3 m off: twice the tolerance
    held = _run(plan, mission, lambda t: off, lambda t: np.zeros((3, 3)), 10.0)
    assert held.max() == 0.0
    held = _run(plan, mission, lambda t: off, lambda t: np.zeros((3, 3)), 10.0, flown=np.array([True, False, True]))
    assert held[-1] > 9.0


def test_an_unknown_state_is_not_settled():
    mission, plan = _plan()
    pos = AT_GOAL.copy()
    pos[2] = np.nan
    held = _run(plan, mission, lambda t: pos, lambda t: np.zeros((3, 3)), 5.0)
    assert held.max() == 0.0


def test_the_filter_follows_a_real_move_within_its_time_constant():
    """A follower that really leaves its slot (a step of 5 m) is out of tolerance once the
    filter has taken 1 - e^-(t / 2 s) of the step: 1.5 m after 2 s * ln(5 / 3.5) = 0.71 s."""
    mission, plan = _plan()
    moved = AT_GOAL.copy()
    moved[1, :2] += [0, 5.0]
    held = _run(plan, mission, lambda t: AT_GOAL if t < 10 else moved, lambda t: np.zeros((3, 3)), 12.0)
    broke = np.flatnonzero(held[200:] == 0.0)[0] * 0.05
    assert 0.6 <= broke <= 0.8


def test_filter_zero_tests_the_raw_samples():
    mission, plan = _plan()
    from dataclasses import replace

    mission = replace(mission, hold=HoldParams(filter_s=0.0))
    moved = AT_GOAL.copy()
    moved[1, :2] += [0, 5.0]
    held = _run(plan, mission, lambda t: AT_GOAL if t < 1 else moved, lambda t: np.zeros((3, 3)), 2.0)
    assert held[20] == 0.0 and held[19] > 0.9


def test_a_vehicle_heard_late_starts_its_filter_and_a_dropout_leaves_it_where_it_was():
    """Unknown (NaN) until 1 s: not settled; its first sample starts its filter at that sample
    (at rest at the slot: settled at once); NaN samples from 5 to 6 s leave the filter, and
    the hold, unbroken."""
    mission, plan = _plan()

    def pos(t):
        out = AT_GOAL.copy()
        if t < 1.0 - 1e-9 or 5.0 <= t < 6.0:
            out[2] = np.nan
        return out

    held = _run(plan, mission, pos, lambda t: np.zeros((3, 3)), 10.0)
    assert held[19] == 0.0 and held[20] == 0.0  # t = 1.0 s: the first sample, settled from here
    assert held[-1] == pytest.approx(10.0 - 0.05 - 1.0)


def test_update_leaves_the_tracker_it_was_given_as_it_was():
    mission, plan = _plan()
    flown = np.ones(plan.n, dtype=bool)
    first = hold.update(hold.HoldTracker(), plan, mission.hold, 1.0, 0.0, AT_GOAL, np.zeros((3, 3)), flown)
    before = first.pos_m.copy()
    hold.update(first, plan, mission.hold, 1.0, 0.05, AT_GOAL + 1.0, np.zeros((3, 3)), flown)
    assert np.array_equal(first.pos_m, before)


@pytest.mark.parametrize("scene", ["static", "dynamic"])
def test_the_live_hold_and_the_compiled_offline_flight_hold_at_the_same_tick(scene, monkeypatch):
    """The offline run of the ideal model flies compiled (formation.kernels.step.IdealFlight, with the
    hold inside the kernel); the live run's rule (hold.update, sample by sample) on the same
    trajectory declares the hold first at the tick the flight ended on."""
    flights = []

    class Spy(offline.law.IdealFlight):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            flights.append(self)

    monkeypatch.setattr(offline.law, "IdealFlight", Spy)
    mission = load_mission(MISSIONS / f"{scene}.yaml")
    result = offline.run_offline(mission)
    assert len(flights) == 1 and result.end_reason == "hold"
    traj = result.trajectory
    tracker, flown = hold.HoldTracker(), np.ones(result.plan.n, dtype=bool)
    for k, t_s in enumerate(traj.t_s.tolist()):
        tracker = hold.update(
            tracker, result.plan, mission.hold, mission.leader.goal_tolerance_m, t_s, traj.pos_m[k], traj.vel_m_s[k],
            flown,
        )  # fmt: skip
        if tracker.held(t_s, mission.hold_s):
            break
    assert k == len(traj.t_s) - 1 and tracker.held(t_s, mission.hold_s)

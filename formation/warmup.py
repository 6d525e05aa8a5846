"""Make the kernels a run calls ready before it needs them: loaded from numba's cache (about
0.3 s) or, the first time, compiled (tens of seconds of CPU), and not in a flight's first
control step.

The command line calls :func:`prepare` before a run starts anything (the bundled
simulator, the connections); a first live run has another process call it instead, then
calls it to load what that process cached (companion.compile_law). It drops stale caches
first (formation.kernels.fresh) and runs the kernels on two UAVs with a flight's argument
types.
"""

from __future__ import annotations

import numpy as np

from formation.control import kernel_plan
from formation.kernels import AVAILABLE, field, fresh, hold, ready, vehicle
from formation.kernels import step as law
from formation.mission import Mission, parse_mission
from formation.plan import plan_from_mission

_prepared: set[str] = set()
PARTS = ("step", "flight")  # the control step (live and every offline model), the ideal model's offline flight


def prepare(flight: bool = True) -> None:
    """Make the kernels a run calls ready (loaded from the cache or compiled) now: the
    control step, without running it (so also while formation.kernels.interpret is on), and with
    ``flight`` the offline flight of the ideal vehicle model by flying it three ticks (a
    live run does not fly it). Once a process; without numba nothing."""
    if not AVAILABLE:
        return
    fresh()
    wanted = [part for part in PARTS if part == "step" or flight]
    if all(part in _prepared for part in wanted):
        return
    tick, pos, zero, mission = _load_case()
    if "step" not in _prepared:
        every = np.ones(2, dtype=bool)
        ready(
            law.control_tick, tick, pos, zero, every, np.zeros(2), np.zeros((2, 2)), zero, np.zeros((0, 0)), False, 0.05
        )
        ready(law._pairs, tick, pos[:, :2].copy(), every, zero[:, :2].copy())  # find_pairs's (compiled with the step)
        _ready_live(tick, pos, zero, every)
        _prepared.add("step")
    if flight and "flight" not in _prepared:
        t = np.array([0.0, 0.05, 0.1])
        flight_ = law.IdealFlight(tick, pos, zero, t, np.full(3, 0.1), mission.hold, 1.0, 15.0, 0.05, 3, mission.limits)
        flight_.fly(3)
        _prepared.add("flight")


def _ready_live(tick: law.Tick, pos: np.ndarray, zero: np.ndarray, every: np.ndarray) -> None:
    """The kernels a live run calls from Python besides the control step, with its argument
    types: the hold (formation.hold.update), the vehicle limits (formation.vehicle_model),
    the limits' step (formation.control.limited_step, braking a released vehicle) and eq 18's
    sigma (the plan's reach)."""
    f = 0.0
    ready(hold.filter_gain, f, f)
    ready(hold.held, f, f, f)
    ready(hold.settled_since, every, every, tick.leader_index, tick.goals, tick.offsets, pos, pos, pos, pos, every,
          (f, f, f), f, False, f, f)  # fmt: skip
    ready(vehicle.clip_rows, zero[:, :2].copy(), np.ones(2))
    ready(vehicle.limit_rows, zero.copy(), f, f, f)
    ready(vehicle.step, (f, f, f, f, f), pos, pos, pos, pos, np.zeros((0, 3)), f)
    ready(law.limited_step, tick, pos, pos, f)
    ready(field.eq18_sigma, f, f)


def _load_case() -> tuple[law.Tick, np.ndarray, np.ndarray, Mission]:
    """Two UAVs and an obstacle, with the argument types of a flight: the plan as the kernels
    take it, positions, zero velocities, the mission."""
    vehicles = [
        {"name": "a", "role": "leader", "position_m": [0.0, 0.0]},
        {"name": "b", "role": "follower", "position_m": [6.0, 0.0], "offset_m": [-6.0, 0.0]},
    ]
    mission = parse_mission(
        {
            "scene": "load",
            "groups": [{"name": "g", "goal_m": [30.0, 0.0], "altitude_m": 10, "vehicles": vehicles}],
            "obstacles": [{"center_m": [15.0, 3.0], "radius_m": 1.0}],
        }
    )
    pos = np.array([[0.0, 0.0, 10.0], [6.0, 0.0, 10.0]])
    return kernel_plan(plan_from_mission(mission)), pos, np.zeros((2, 3)), mission

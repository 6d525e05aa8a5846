"""The control law as numba kernels: formation.control.control_step in one call.

``control_tick`` (formation.kernels.step) runs steps 1-5 of formation.control for a
:class:`Tick` (the plan as the kernels take it, formation.control.kernel_plan) and the
control state's arrays; ``IdealFlight`` flies the offline run of the ideal vehicle model
with it, many ticks a call (companion.offline). They are built of the kernels of
field.py (eq 18's repulsion, with an exp that vectorises; eq 7, the keep-right tilt, the
smoothing and best_heading), geometry.py (the pairs: a grid; the routes), pairwise.py
(the blend weight, the safety filter) and the package's other modules. The law is
written once, here: numba compiles it, and without numba (or with NUMBA_DISABLE_JIT=1)
it runs as plain Python. Importing this package compiles nothing and writes nothing: a
kernel is compiled when first called, and its code cached on disk then (cache=True).

While :func:`interpret` is on, a kernel without compiled code in this process runs its
interpreted twin (formation.kernels.base: the same code as plain Python, the same
results within a few ulp, compiling nothing) and is recorded (:func:`pending`) for
:func:`ready` to compile or load without running it: a live run flies so, and on a first
run another process compiles the kernels into the cache meanwhile (companion.compile_law).

:func:`prepare` makes the kernels ready before a run needs them: it drops stale caches
(formation.kernel_cache: numba does not notice a change in another module) and runs the
kernels once on two UAVs, so that they are loaded from the cache (about 0.3 s) or, the
first time, compiled (tens of seconds of CPU) then, and not in a flight's first control
step. The command line calls it before a run starts anything (the bundled simulator, the
connections); a first live run has another process call it instead, then calls it to
load what that process cached. :func:`fresh` runs before any kernel's first call
(tick_plan, which every compiled path starts from, calls it): it drops a stale cache, so
that none is ever loaded, and only then enables numba's on-disk cache (enabling it
creates the cache directory).
"""

import numpy as np

from formation.kernels import step
from formation.kernels.base import (
    AVAILABLE,
    dispatchers,
    fresh,
    interpret,
    pending,
    ready,
    set_up_numba,
    twin,
)
from formation.kernels.step import IdealFlight, Tick, control_tick, find_pairs, tick_plan
from formation.mission import Mission

__all__ = [
    "AVAILABLE", "IdealFlight", "Tick", "control_tick", "dispatchers", "find_pairs", "fresh", "interpret",
    "pending", "prepare", "ready", "set_up_numba", "tick_plan", "twin",
]  # fmt: skip

_prepared: set[str] = set()
PARTS = ("step", "flight")  # the control step (live and every offline model), the ideal model's offline flight


def prepare(flight: bool = True) -> None:
    """Make the kernels a run calls ready (loaded from the cache or compiled) now: the
    control step, without running it (so also while :func:`interpret` is on), and with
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
        ready(step.control_tick, tick, pos, zero, every, np.zeros((2, 2)), zero, np.zeros((0, 0)), False, 0.05)
        ready(step._pairs, tick, pos[:, :2].copy(), every, zero[:, :2].copy())  # find_pairs's (compiled with the step)
        _ready_live(tick, pos, zero, every)
        _prepared.add("step")
    if flight and "flight" not in _prepared:
        t = np.array([0.0, 0.05, 0.1])
        flight_ = IdealFlight(tick, pos, zero, t, np.full(3, 0.1), mission.hold, 1.0, 15.0, 0.05, 3, mission.limits)
        flight_.fly(3)
        _prepared.add("flight")


def _ready_live(tick: Tick, pos: np.ndarray, zero: np.ndarray, every: np.ndarray) -> None:
    """The kernels a live run calls from Python besides the control step, with its argument
    types: the hold (formation.hold.update), the vehicle limits (formation.vehicle_model),
    the limits' step (formation.control.limited_step, braking a released vehicle) and eq 18's
    sigma (the plan's reach)."""
    from formation.kernels import hold, vehicle

    f = 0.0
    ready(hold.filter_gain, f, f)
    ready(hold.held, f, f, f)
    ready(hold.settled_since, every, every, tick.leader_index, tick.goals, tick.offsets, pos, pos, pos, pos, every,
          (f, f, f), f, False, f, f)  # fmt: skip
    ready(vehicle.clip_rows, zero[:, :2].copy(), np.ones(2))
    ready(vehicle.limit_rows, zero.copy(), f, f, f)
    ready(vehicle.step, (f, f, f, f, f), pos, pos, pos, pos, np.zeros((0, 3)), f)
    ready(step.limited_step, tick, pos, pos, f)
    ready(step.eq18_sigma, f, f)


def _load_case() -> tuple[Tick, np.ndarray, np.ndarray, Mission]:
    """Two UAVs and an obstacle, with the argument types of a flight: the plan as the kernels
    take it, positions, zero velocities, the mission."""
    from formation.mission import parse_mission
    from formation.plan import plan_from_mission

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
    # formation.control's constants do not matter here, their types do (control.kernel_plan: floats)
    return tick_plan(plan_from_mission(mission), 0.8, 1e-3, 0.8, 1.4), pos, np.zeros((2, 3)), mission

"""The control step compiled (numba): formation.control.control_step in one call.

``control_tick`` (formation.kernels.step) runs steps 1-5 of formation.control for a
:class:`Tick` (the plan as the kernels take it, formation.control.kernel_plan) and the
control state's arrays; ``IdealFlight`` flies the offline run of the ideal vehicle model
with it, many ticks a call (companion.offline). They are built of the kernels of
field.py (eq 18's repulsion, with an exp that vectorises; eq 7, the keep-right tilt, the
smoothing and best_heading), geometry.py (the pairs: a grid instead of the k-d tree,
the same pairs in another order; the routes) and pairwise.py (the blend weight, the
safety filter). Where sums are taken in another order (the repulsion, the Laplacian
products, the pairs' order), for the exponentials (within 1 ulp of numpy's) and for the
tilt's sine (taken as an angle difference) results differ in the last bits only. The
numpy functions stay the reference; tests/test_kernels.py compares the two.

``control_step(compiled=...)`` selects the path per call; the default is AVAILABLE
(numba imports). Importing this package compiles nothing and writes nothing: a kernel
is compiled when first called, and its code cached on disk then (cache=True).

:func:`prepare` makes the kernels ready before a run needs them: it drops stale caches
(formation.kernel_cache: numba does not notice a change in another module) and runs the
kernels once on two UAVs, so that they are loaded from the cache (about 0.3 s) or, the
first time, compiled (tens of seconds of CPU) then, and not in a flight's first control
step. The command line calls it before a run starts anything (the bundled simulator, the
connections). :func:`fresh` runs before any kernel's first call (tick_plan, which every
compiled path starts from, calls it): it drops a stale cache, so that none is ever loaded,
and only then enables numba's on-disk cache (enabling it creates the cache directory).
"""

import numpy as np

from formation.kernels.base import AVAILABLE, dispatchers, fresh
from formation.kernels.step import IdealFlight, Tick, control_tick, find_pairs, tick_plan
from formation.mission import Mission

__all__ = [
    "AVAILABLE", "IdealFlight", "Tick", "control_tick", "dispatchers", "find_pairs", "fresh", "prepare", "tick_plan",
]  # fmt: skip

_prepared: set[str] = set()
PARTS = ("step", "flight")  # the control step (live and every offline model), the ideal model's offline flight


def prepare(flight: bool = True) -> None:
    """Make the kernels a run calls ready (loaded from the cache or compiled) now: the
    control step, and with ``flight`` the offline flight of the ideal vehicle model (a
    live run does not fly it). Once a process; without numba nothing."""
    if not AVAILABLE:
        return
    fresh()
    wanted = [part for part in PARTS if part == "step" or flight]
    if all(part in _prepared for part in wanted):
        return
    tick, pos, zero, mission = _load_case()
    if "step" not in _prepared:
        control_tick(tick, pos, zero, np.ones(2, dtype=bool), np.zeros((2, 2)), zero, np.zeros((0, 0)), False, 0.05)
        find_pairs(tick, pos[:, :2], np.ones(2, dtype=bool), zero[:, :2])  # compiled with the step; else loaded
        _prepared.add("step")
    if flight and "flight" not in _prepared:
        t = np.array([0.0, 0.05, 0.1])
        flight_ = IdealFlight(tick, pos, zero, t, np.full(3, 0.1), mission.hold, 1.0, 15.0, 0.05, 3, mission.limits)
        flight_.fly(3)
        _prepared.add("flight")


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

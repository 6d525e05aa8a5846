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
(numba imports). Compiled code is cached on disk (cache=True). Stale caches are dropped
first (formation.kernel_cache: numba does not notice a change in another module).
Importing this package runs every kernel once on two UAVs, so that the cache is loaded
(about 0.3 s) or, the first time, the kernels compiled (about a minute of CPU) then and
not in a flight's first control step.
"""

import numpy as np

from formation import kernel_cache
from formation.kernels.base import AVAILABLE

if AVAILABLE:
    kernel_cache.drop_stale()

from formation.kernels.step import IdealFlight, Tick, control_tick, find_pairs, tick_plan  # noqa: E402

__all__ = ["AVAILABLE", "IdealFlight", "Tick", "control_tick", "find_pairs", "tick_plan"]


def _load() -> None:
    """Every kernel once, on two UAVs and an obstacle, with the argument types of a flight."""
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
    tick = tick_plan(plan_from_mission(mission), 0.8, 1e-3, 0.8, 1.4)
    pos = np.array([[0.0, 0.0, 10.0], [6.0, 0.0, 10.0]])
    zero = np.zeros((2, 3))
    t = np.array([0.0, 0.05, 0.1])
    flight = IdealFlight(tick, pos, zero, t, np.full(3, 0.1), mission.hold, 1.0, 15.0, 0.05, 3, mission.limits)
    flight.fly(3)
    control_tick(tick, pos, zero, np.ones(2, dtype=bool), np.zeros((2, 2)), zero, np.zeros((0, 0)), False, 0.05)
    find_pairs(tick, pos[:, :2], np.ones(2, dtype=bool), zero[:, :2])


if AVAILABLE:
    _load()

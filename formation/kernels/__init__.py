"""Compiled (numba) versions of the control step's hot loops.

Each kernel does the arithmetic of its numpy reference: ``find_pairs`` that of
formation.pairs.find_pairs (a grid instead of the k-d tree: the same pairs, in another
order); ``gaussian_repulsion`` eq 18 of formation.potential (a UAV pair listed both ways
evaluated once); ``improved_heading`` eq 7, the keep-right tilt, the smoothing and
``best_heading`` as formation.control chains them; ``blend_weight`` and ``safe_velocity``
those of formation.control and formation.safety; ``route`` formation.routes.route;
``laplacian_times`` the consensus's product with L, group by group. Where sums are taken
in another order (the repulsion, the Laplacian products, the pairs' order) and for the
tilt's sine (taken as an angle difference) results differ in the last bits only.
The numpy functions stay the reference; tests/test_kernels.py compares the two.

``control_step(compiled=...)`` selects them per call; the default is AVAILABLE (numba
imports). Compiled code is cached on disk (cache=True). Importing this package runs
every kernel once on two UAVs, so that the cache is loaded (about 0.2 s) or, the first
time, the kernels compiled (3 to 8 s) then and not in a flight's first control step.
"""

from types import SimpleNamespace
from typing import TYPE_CHECKING, cast

import numpy as np

from formation.kernels.base import AVAILABLE
from formation.kernels.field import gaussian_repulsion, improved_heading
from formation.kernels.geometry import find_pairs, laplacian_times, route
from formation.kernels.pairwise import blend_weight, safe_velocity
from formation.routes import build
from formation.vehicle_model import VehicleLimits

if TYPE_CHECKING:
    from formation.pairs import Pairs

__all__ = [
    "AVAILABLE",
    "blend_weight",
    "find_pairs",
    "gaussian_repulsion",
    "improved_heading",
    "laplacian_times",
    "route",
    "safe_velocity",
]


def _load() -> None:
    """Every kernel once, on two UAVs and an obstacle, with the argument types of the control step."""
    pos2, centre, radius = np.array([[0.0, 0.0], [3.0, 0.0]]), np.array([[1.5, 0.5]]), np.array([0.5])
    route(build(centre, radius, 0.5), pos2, pos2[::-1])
    found = find_pairs(pos2, np.arange(2), centre, radius, np.array([10.0]), 10.0, np.zeros(2, dtype=np.int64), 0.5,
                       (2.0, 8.0, 3.0), True, (0, 1, 2))  # fmt: skip
    fields = dict(zip(("uav", "kind", "other", "centre_m", "radius_m", "sigma_m"), found))
    # formation.pairs.Pairs's fields (that module imports this one, so it is not there yet)
    pairs = cast("Pairs", SimpleNamespace(**fields, is_uav=fields["kind"] != 0, short=np.zeros(len(fields["uav"]))))
    eta = np.linspace(0.0, 2.0 * np.pi, 4, endpoint=False)
    offset = 2.0 * np.stack([np.cos(eta), np.sin(eta)], axis=-1)
    other_uav = np.where(pairs.is_uav, pairs.other, -1)
    rep = gaussian_repulsion(
        pos2, offset, pairs.uav, other_uav, pairs.centre_m, pairs.radius_m, pairs.sigma_m, 0.5, 1.0
    )
    improved_heading(pos2, eta, 2.0, pos2, 1.0, rep, np.zeros(2), 1e-3, rep, 0.3)
    blend_weight(pos2, pairs, np.zeros((2, 2)), (15.0, 25.0), (4.0, 10.0), 5.0, 0.8, "improved", (0, 1, 2))
    zero, both = np.zeros((2, 2)), np.ones(2, dtype=bool)
    safe_velocity(zero, zero, pos2, pairs, zero, both, 5.0, VehicleLimits(), 0.05, 2, 0.5, 1e-6)
    laplacian_times(np.eye(2), np.zeros(2, dtype=np.int64), zero)


if AVAILABLE:
    _load()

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
imports). Compiled code is cached on disk (cache=True): the first process compiles for
3 to 8 s, later ones load it in about 0.2 s.
"""

from formation.kernels.base import AVAILABLE
from formation.kernels.field import gaussian_repulsion, improved_heading
from formation.kernels.geometry import find_pairs, laplacian_times, route
from formation.kernels.pairwise import blend_weight, safe_velocity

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

"""World.set_targets writes a setpoint's row as numpy's own assignment does, bit for bit."""

from __future__ import annotations

import math

import numpy as np

from formation.vehicle_model import VehicleLimits
from sim_bridge.world import BRAKE, TARGET, World


def test_set_targets_is_numpys_row_assignment():
    rng = np.random.default_rng(1)
    pos = rng.uniform(-50, 50, (5, 3))
    worlds = [World(pos, np.zeros((5, 3)), VehicleLimits(), [f"v{k}" for k in range(5)]) for _ in range(2)]
    fast, ref = worlds
    specials = [math.nan, -math.nan, math.inf, -0.0, 5e-324, 1e308]
    for k in range(200):
        i = k % 5
        row = tuple(float(x) for x in rng.uniform(-1e3, 1e3, 11))
        row = tuple(specials[(k + j) % len(specials)] if (k + j) % 3 == 0 else x for j, x in enumerate(row))
        fast.brake(i)
        ref.brake(i)
        assert fast.guide[i] == BRAKE
        fast.set_targets(i, row)
        ref.targets[i] = row
        ref.guide[i] = TARGET
        assert fast.targets.tobytes() == ref.targets.tobytes(), k  # NaN signs and payloads alike
        np.testing.assert_array_equal(fast.guide, ref.guide)
    assert np.shares_memory(fast.tgt_vel, fast.targets)  # the named views still see the rows

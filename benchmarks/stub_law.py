"""The companion with its control law replaced by a constant-velocity stand-in (benchmarks only).

    python benchmarks/stub_law.py --mission M ...     # the companion's own options

bench_live.py --law-stub runs the companion through this to measure the MAVLink shell
alone (receive, tick, send) at fleet sizes where today's control step dominates the
tick: each tick commands every vehicle its current velocity (a cruise hold), with the
same shapes and the same path to the wire as control_step's output.
"""

from __future__ import annotations

import sys

import numpy as np

from companion import cli
from companion.live import flight
from formation.control import Command


def hold_velocity(plan, pos_m, vel_m_s, state, dt_s, active=None):
    """control_step's signature: the current velocity as the command, the state unchanged."""
    n = len(pos_m)
    vel = np.nan_to_num(np.asarray(vel_m_s, dtype=float))
    return Command(vel_m_s=vel, acc_m_s2=np.zeros((n, 3)), valid=np.ones(n, dtype=bool)), state


if __name__ == "__main__":
    flight.control_step = hold_velocity
    sys.exit(cli.main(sys.argv[1:]))

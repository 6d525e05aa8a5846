import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

# pymavlink's mavutil speaks MAVLink 1 unless told otherwise (read once, at its import):
# the tests' independent peers speak MAVLink 2 like the companion and the simulator.
os.environ.setdefault("MAVLINK20", "1")


@pytest.fixture(scope="session", autouse=True)
def compiled_law():
    """The control law's kernels compiled into numba's cache once, before any test starts a
    companion process: each then loads them (a few seconds) instead of compiling its own copy
    (half a minute, more on a busy machine) within its time-outs for connecting."""
    from formation import warmup

    warmup.prepare()

import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

# pymavlink's mavutil speaks MAVLink 1 unless told otherwise (read once, at its import):
# the tests' independent peers speak MAVLink 2 like the companion and the simulator.
os.environ.setdefault("MAVLINK20", "1")

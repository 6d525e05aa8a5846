"""Fault-injection flights, the CI-sized subset of benchmarks/reliability.py (docs/reliability.md
has the whole table): each fault once, on the static scene (obstacles and four vehicles), the
personality alternating, against the realistic simulator. The simulator's report is the judge:
0 collisions, and the outcome each case expects (held at the goal with exit 0; a vehicle
released with exit 5; after a SIGKILL, every vehicle in the autopilot's failsafe state).

ArduPilot cases run at 10x where the fault allows (its shortest time-out, GUID_TIMEOUT 3 s, is
0.3 s of wall time: far beyond a loaded machine's scheduling stalls); PX4 cases at 5x
(COM_OF_LOSS_T 1 s = 0.2 s wall, the project's loopback speed-up). Latency runs at 5x: the
companion's own processing delay is K times more vehicle time at K x, and adds to the
injected 100 +- 50 ms (passed in vehicle time: the script scales the simulator's wall ms).
PX4 flies the 8 m/s wind (beyond its airframe's authority for part of the time, in a gust
field correlated over the formation: docs/reliability.md), where a breach of the safety distance,
reported (exit 6), is an outcome and a collision is not; the 5 m/s wind is in the table only.
The hostile radio's cases fly too: the leader's signed datagrams replayed on a follower's link
(dropped as replays, counted), a ground station's PARAM_SETs on the forward port (refused,
counted, none reaching a vehicle in the simulator's count). The geofence's cases are flown in
tests/test_live_geofence.py."""

from __future__ import annotations

import sys

import pytest

from live_procs import REPO

sys.path.insert(0, str(REPO / "benchmarks"))
import reliability  # noqa: E402

pytestmark = pytest.mark.integration


@pytest.mark.parametrize(
    "case,personality,speedup",
    [
        ("loss", "px4", 5),
        ("latency", "ardupilot", 5),
        ("follower_outage", "px4", 5),
        ("leader_outage", "ardupilot", 10),
        ("gps_glitch", "ardupilot", 10),
        ("wind", "ardupilot", 10),
        ("wind", "px4", 5),
        ("kill", "ardupilot", 10),
        ("kill_gcs_failsafe", "px4", 5),
        ("replay", "ardupilot", 10),
        ("param_set", "px4", 5),
    ],
)
def test_fault_flight_collides_with_nothing_and_ends_as_the_case_expects(case, personality, speedup, tmp_path):
    c = reliability.CASES[case]
    row = reliability.fly(c, "static", personality, tmp_path, speedup=speedup)
    print(row)
    assert row["sim_collisions"] == 0, row
    assert row["stderr_chatter"] == [], row  # nothing but the companion's own lines on the terminal
    if c.kill:
        assert row["exit_code"] == -9, row
        assert row["end_modes"] == {c.kill_end_mode[personality]: 4}, row
    else:
        codes, reasons = c.outcomes(personality)
        assert row["exit_code"] in codes and row["end_reason"] in reasons, row
        expected = {"follower_outage": ["follower1"], "leader_outage": ["leader"]}.get(case, [])
        assert row["released"] == expected, row
    assert row["as_expected"], row

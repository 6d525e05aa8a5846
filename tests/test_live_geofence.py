"""The geofence over MAVLink, on the bundled simulator (ArduPilot personality, its realistic
model): the fence's north edge 0.8 m beyond the left follower's slot row (margin 0.5 m), a
wind from the south. A moderate wind is fought: the setpoint limit and the law keep every
vehicle inside. A wind no copter of these limits can fight (20 m/s: the model's push
towards the wind speed outweighs its 3 m/s^2) blows them out: each is found outside, sent to
the mission's action (LAND), and the run exits 7 with the breaches in summary.json and in
its last line. A first fix far outside the fence is refused before take-off."""

from __future__ import annotations

import pytest
import yaml

from companion.rundir import EXIT_FENCE, read_trajectory
from formation.geofence import Geofence, clearance_m
from live_procs import Sim, companion, end_states, small_mission, summary

pytestmark = pytest.mark.integration

NORTH_EDGE_M = 8.8  # the left follower flies at y = 8 (its start and its slot)
FENCE = {
    "inclusion": [{"polygon_m": [[-20, -30], [60, -30], [60, NORTH_EDGE_M], [-20, NORTH_EDGE_M]]}],
    "margin_m": 0.5,
    "action": "land",
}


def _mission(tmp_path, **fence):
    path = small_mission(tmp_path / "m.yaml", start="airborne", end="hold", hold_s=5, duration_s=60)
    data = yaml.safe_load(path.read_text())
    data["geofence"] = {**FENCE, **fence}
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _fly(tmp_path, path, *sim_args):
    sim = Sim(path, tmp_path / "r.json", *sim_args)
    try:
        proc = companion(path, tmp_path / "run", *sim.companion_args(), "--no-figures")
    finally:
        report = sim.stop()
    return proc, summary(tmp_path / "run"), report


def test_a_wind_the_vehicles_can_fight_never_carries_one_out_of_the_fence(tmp_path):
    path = _mission(tmp_path)
    proc, s, report = _fly(tmp_path, path, "--wind-m-s", "0,5")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert s["geofence"] == {"breaches": []}
    traj = read_trajectory(tmp_path / "run" / "trajectory.csv")
    fence = Geofence(inclusion=(tuple(map(tuple, FENCE["inclusion"][0]["polygon_m"])),))
    assert clearance_m(fence, traj.pos_m.reshape(-1, 3)).min() >= 0.0  # as reported; the estimator's cm aside
    assert report["collisions"] == 0


def test_a_wind_that_blows_the_vehicles_out_ends_each_as_the_mission_says_and_the_run_exits_7(tmp_path):
    path = _mission(tmp_path)
    proc, s, report = _fly(tmp_path, path, "--wind-m-s", "0,20")
    assert proc.returncode == EXIT_FENCE, proc.stderr[-2000:]
    breaches = s["geofence"]["breaches"]
    assert breaches and {b["action"] for b in breaches} == {"land"}
    assert all(b["position_m"][1] > NORTH_EDGE_M for b in breaches)  # found outside, north of the edge
    assert proc.stderr.strip().splitlines()[-1].startswith("companion: error: geofence breach: ")
    ends = end_states(report)
    assert all(ends[b["vehicle"]][0] == "LAND" for b in breaches), ends
    assert "geofence breach:" in (tmp_path / "run" / "events.log").read_text()


def test_a_first_fix_far_outside_the_fence_is_refused_before_take_off(tmp_path):
    """The simulator is given the same mission with its origin 0.01 deg east (about 750 m): its
    vehicles' first fixes lie about 700 m east of the fence, beyond its first-fix margin
    (50 m), as a forged or wildly wrong first fix would: refused, exit 3, none armed."""
    path = small_mission(tmp_path / "m.yaml")
    data = yaml.safe_load(path.read_text())
    data["geofence"] = {**FENCE, "first_fix_margin_m": 50}
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    elsewhere = tmp_path / "elsewhere.yaml"
    data["origin"] = {"lat_deg": 47.397742, "lon_deg": 8.545594 + 0.01, "alt_m": 488.0}
    elsewhere.write_text(yaml.safe_dump(data, sort_keys=False))
    sim = Sim(elsewhere, tmp_path / "r.json")
    try:
        proc = companion(path, tmp_path / "run", *sim.companion_args(), "--no-figures")
    finally:
        report = sim.stop()
    assert proc.returncode == 3, proc.stderr[-2000:]
    last = proc.stderr.strip().splitlines()[-1]
    assert "first fix" in last and "outside the geofence, beyond geofence.first_fix_margin_m (50 m): refused" in last
    assert not any(v["armed"] for v in report["per_vehicle"].values())


def test_a_ground_start_climbs_through_the_fences_altitude_band_and_lands_without_a_breach(tmp_path):
    """min_alt_m 3 m, max_alt_m 12 m, the group at 6 m: on the ground and climbing a vehicle is
    below the band, and landing at the end too; the band is judged in formation flight only
    (as ArduPilot's FENCE_ALT_MIN), so the run takes off, holds and lands: exit 0, no breach."""
    path = small_mission(tmp_path / "m.yaml", hold_s=2, duration_s=90)
    data = yaml.safe_load(path.read_text())
    data["geofence"] = {**FENCE, "min_alt_m": 3, "max_alt_m": 12}
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    proc, s, report = _fly(tmp_path, path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert s["geofence"] == {"breaches": []}
    assert all(not v["flying"] for v in report["per_vehicle"].values())  # landed

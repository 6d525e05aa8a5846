"""`leader: autopilot`: the leader flies on its own (here another GCS moves it with a
GUIDED position target, standing in for its autopilot mission) and the companion, which
only reads it, brings the followers into formation around it wherever it goes."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink import mavutil

from companion.mission_file import load_mission
from companion.rundir import read_trajectory
from live_procs import (
    Sim,
    hold_bounds,
    separation_margin_m,
    small_mission,
    start_companion,
    summary,
    wait_flying,
)

pytestmark = pytest.mark.integration

POSITION_ONLY = 0x0DF8  # ignore velocity, acceleration, yaw and yaw rate


def test_followers_track_a_leader_that_flies_its_own_mission(tmp_path):
    """Another ground station sends the leader a position target once the companion is in
    formation flight (awaited: the leader must fly while the companion reads it, whatever
    the companion's start costs on a loaded machine); the followers keep their slots."""
    path = small_mission(tmp_path / "m.yaml", start="airborne", end="hold", hold_s=3)
    path.write_text(path.read_text().replace("topology: complete", "topology: complete\n  leader: autopilot"))
    sim = Sim(path, tmp_path / "r.json")
    other_gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{sim.ports_by_name['lead']}", source_system=250)
    out = tmp_path / "run"
    proc = start_companion(path, out, *sim.companion_args())
    try:
        other_gcs.mav.heartbeat_send(6, 8, 0, 0, 4)
        assert other_gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=10) is not None
        wait_flying(out, proc, t_s=0.5)
        # 40 m east of the leader's own origin (its spawn point), at the group's height
        other_gcs.mav.set_position_target_local_ned_send(
            0, 1, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED, POSITION_ONLY, 0.0, 40.0, -6.0, 0, 0, 0, 0, 0, 0, 0, 0
        )
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
        other_gcs.close()
        report = sim.stop()
    assert proc.returncode == 0, err[-2000:]
    s = summary(tmp_path / "run")
    assert s["end_reason"] == "hold" and report["collisions"] == 0
    traj = read_trajectory(tmp_path / "run" / "trajectory.csv")
    lead = traj.names.index("lead")
    np.testing.assert_allclose(traj.pos_m[-1, lead, :2], [40.0, 0.0], atol=1.0)
    assert traj.pos_m[-1, lead, 0] - traj.pos_m[0, lead, 0] > 10.0  # it really flew while being read
    mission = load_mission(path)
    assert s["formation_error_final_rms_m"] <= hold_bounds(mission, report)["formation_error_final_rms_m"]
    # the law keeps s between the positions it is told; the truth within the estimator's margin of it
    assert s["min_separation_m"] >= mission.safety_distance_m
    assert report["min_separation_m"] >= mission.safety_distance_m - separation_margin_m(report)

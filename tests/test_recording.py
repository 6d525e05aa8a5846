"""The trajectory recorder streams to disk with bounded memory, and the summary read back
from the streamed file in time chunks is the summary of the samples themselves."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from companion import rundir
from companion.rundir import TrajectoryRecorder, read_trajectory, write_trajectory
from formation import metrics
from formation.mission import parse_mission
from formation.plan import plan_from_mission


def _fleet_plan(n: int):
    """n UAVs in groups of four on a 10 m grid, two obstacles: pairs of both kinds and clearances."""
    groups = []
    for g in range(n // 4):
        groups.append(
            {
                "name": f"g{g}",
                "goal_m": [500 + 10.0 * g, 0],
                "altitude_m": 10,
                "vehicles": [
                    {
                        "name": f"u{4 * g + k}",
                        "role": "leader" if k == 0 else "follower",
                        "position_m": [10.0 * g, 10.0 * k],
                        "offset_m": [0, 0] if k == 0 else [0, 10.0 * k],
                    }
                    for k in range(4)
                ],
            }
        )
    obstacles = [{"center_m": [25, -20], "radius_m": 3}, {"center_m": [5, 60], "radius_m": 2}]
    mission = parse_mission({"scene": "rec", "groups": groups, "obstacles": obstacles})
    return mission, plan_from_mission(mission)


def _samples(mission, n_t: int, seed: int = 0):
    """A drifting, jittering fleet (some pairs come close: collision events are exercised)."""
    rng = np.random.default_rng(seed)
    base = np.array([[*v.position_m, 10.0] for v in mission.vehicles])
    for k in range(n_t):
        pos = 0.3 * base + [0.1 * k, 0.0, 7.0] + rng.normal(0, 2.0, base.shape)  # 3 m apart: close pairs
        yield 0.05 * k, pos, rng.normal(0, 1, base.shape), rng.normal(0, 2, base.shape)


def test_the_streamed_trajectory_gives_exactly_the_summary_of_the_samples(monkeypatch):
    monkeypatch.setattr(rundir, "SPOOL_BUFFER_BYTES", 4096)  # many flushes to the spool
    mission, plan = _fleet_plan(12)
    rec = rundir.recorder_for(plan, tuple(g.name for g in mission.groups))
    samples = list(_samples(mission, 400))
    for sample in samples:
        rec.add(*sample)
    traj = rec.trajectory()
    t = np.array([s[0] for s in samples])
    pos, vel, cmd = (np.stack([s[k] for s in samples]) for k in (1, 2, 3))
    np.testing.assert_array_equal(traj.t_s, t)
    np.testing.assert_array_equal(traj.pos_m, pos)
    np.testing.assert_array_equal(traj.cmd_vel_m_s, cmd)
    streamed = metrics.summarise(plan, traj.t_s, traj.pos_m, traj.vel_m_s, traj.cmd_vel_m_s, scene="rec")
    assert streamed == metrics.summarise(plan, t, pos, vel, cmd, scene="rec")
    assert streamed["collisions"] > 0 and streamed["min_obstacle_clearance_m"] is not None


def test_recording_holds_at_most_its_buffer_in_memory():
    n, n_t = 100, 3000  # 3000 x 100 x 9 float64 = 21.6 MB recorded
    rec = TrajectoryRecorder([f"u{i}" for i in range(n)], ["g"] * n, ["follower"] * n)
    sample = [np.zeros((n, 3))] * 3
    tracemalloc.start()
    try:
        for k in range(n_t):
            rec.add(0.05 * k, *sample)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # the buffer (SPOOL_BUFFER_BYTES) and its stacked copy as it is written: 2 MiB, plus rows in flight
    assert peak < 2 * rundir.SPOOL_BUFFER_BYTES + (1 << 19), peak
    assert len(rec) == n_t and rec.trajectory().pos_m.shape == (n_t, n, 3)


def _summary_peak(plan, mission, n_t: int) -> int:
    rec = rundir.recorder_for(plan, tuple(g.name for g in mission.groups))
    for sample in _samples(mission, n_t):
        rec.add(*sample)
    traj = rec.trajectory()
    tracemalloc.start()
    try:
        metrics.summarise(plan, traj.t_s, traj.pos_m, traj.vel_m_s, traj.cmd_vel_m_s, scene="rec")
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_the_summary_of_a_long_run_reads_it_in_chunks_of_bounded_memory():
    """Five times the samples, the same peak: every (T, N) or (T, pairs) intermediate is a
    chunk of about _CHUNK_ELEMENTS values (the (T,) series grow by 8 bytes a sample)."""
    mission, plan = _fleet_plan(100)
    short, long_ = _summary_peak(plan, mission, 600), _summary_peak(plan, mission, 3000)
    assert long_ < 1.25 * short + 3000 * 8 * 8, (short, long_)  # a few (T,) float series on top
    assert long_ < 8 * 8 * metrics._CHUNK_ELEMENTS  # at most a few chunk-sized float64 arrays alive at once


def test_the_trajectory_csv_round_trips_the_recording(tmp_path):
    mission, plan = _fleet_plan(8)
    rec = rundir.recorder_for(plan, tuple(g.name for g in mission.groups))
    for sample in _samples(mission, 50):
        rec.add(*sample)
    write_trajectory(tmp_path / "t.csv", rec.trajectory())
    back = read_trajectory(tmp_path / "t.csv")
    assert back.names == plan.names and back.t_s == pytest.approx(rec.trajectory().t_s)
    np.testing.assert_allclose(back.pos_m, rec.trajectory().pos_m, atol=1e-6)  # %.6f in the file


def test_a_fleets_separations_from_the_tree_are_those_of_all_pairs(monkeypatch):
    """Above _TREE_PAIRS pairs the summary takes a k-d tree per sample: the same figures and
    collision events as the all-pairs reduction (forced here on a small fleet)."""
    mission, plan = _fleet_plan(24)
    samples = list(_samples(mission, 120, seed=3))
    t = np.array([s[0] for s in samples])
    pos, vel, cmd = (np.stack([s[k] for s in samples]) for k in (1, 2, 3))
    pos[10:20, 5] = np.nan  # a vehicle not heard for a while
    pairs = metrics.summarise(plan, t, pos, vel, cmd, scene="rec")
    monkeypatch.setattr(metrics, "_TREE_PAIRS", 0)
    tree = metrics.summarise(plan, t, pos, vel, cmd, scene="rec")
    assert tree == pairs and pairs["collisions"] > 3


def test_the_latest_sample_time_of_a_trajectory_being_written_skips_a_half_written_row(tmp_path):
    path = tmp_path / rundir.TRAJECTORY_CSV
    assert rundir.latest_sample_time_s(path) == 0.0  # no file yet
    path.write_text(",".join(rundir.CSV_COLUMNS) + "\n")
    assert rundir.latest_sample_time_s(path) == 0.0  # the header only
    row = "2.500000,u1,g1,leader," + ",".join(["0.000000"] * 9) + "\n"
    path.write_text(",".join(rundir.CSV_COLUMNS) + "\n" + row + row.replace("2.5", "2.55")[:20])
    assert rundir.latest_sample_time_s(path) == 2.5  # the row being written is not counted

"""The newcomer's path (bundled simulator child process) and speed-up invariance."""

from __future__ import annotations

import json
import os
import signal

import numpy as np
import pytest

from companion.mission_file import load_mission
from companion.rundir import read_trajectory
from live_procs import (
    MISSIONS,
    Sim,
    companion,
    end_states,
    hold_bounds,
    separation_margin_m,
    small_mission,
    start_companion,
    summary,
    wait_flying,
    wait_for,
)

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def small_flight(tmp_path_factory):
    """A small mission flown on the bundled simulator, no connections given (5x): the
    process, its run directory and summary, for the tests that read it."""
    tmp = tmp_path_factory.mktemp("small")
    path = small_mission(tmp / "m.yaml")
    proc = companion(path, tmp / "run", "--sim-speedup", "5", "--no-figures")
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc, tmp / "run", summary(tmp / "run")


def test_bundled_simulator_flies_a_mission_without_connections(small_flight):
    proc, run, s = small_flight
    assert s["end_reason"] == "hold" and s["sim_collisions"] == 0 and s["sim_min_separation_m"] >= 5
    assert all(url.startswith("udpout:127.0.0.1:") for url in s["connections"].values())
    report = s["sim_report"]
    assert all(not v["armed"] and not v["flying"] for v in report["per_vehicle"].values())  # landed
    assert (run / "sim_report.json").exists()
    assert '"sim_collisions": 0' in proc.stdout  # the summary is printed


def test_both_processes_freeze_their_loaded_code_out_of_the_garbage_collector(small_flight):
    """numba's loaded kernels are about 145,000 objects, which every full collection would walk:
    90 ms on an idle core, 150-220 ms measured beside two busy ones, as long as PX4's offboard
    time-out at 5x (COM_OF_LOSS_T 1 s = 0.2 s wall), and CI flights lost OFFBOARD so. Frozen,
    what a collection walks at the end is what each process made since and kept: its links,
    vehicles and logs, a few thousand objects for four vehicles; 20,000 leaves room for them
    while any unfrozen load of the kernels (over 100,000) fails it."""
    _, _, s = small_flight
    assert 0 < s["timing"]["gc"]["tracked_objects"] < 20_000, s["timing"]["gc"]
    assert 0 < s["sim_report"]["gc_tracked_objects"] < 20_000, s["sim_report"]


def test_newcomers_command_flies_the_shipped_static_mission(tmp_path):
    """`companion --mission missions/static.yaml`, the shipped file, no connections: the
    bundled simulator (here 5x faster than real time)."""
    proc = companion(MISSIONS / "static.yaml", tmp_path / "run", "--sim-speedup", "5", "--no-figures")
    assert proc.returncode == 0, proc.stderr[-2000:]
    s = summary(tmp_path / "run")
    assert s["exit_code"] == 0 and s["end_reason"] == "hold"
    mission, report = load_mission(MISSIONS / "static.yaml"), s["sim_report"]
    sd = mission.safety_distance_m  # kept between reported positions; the truth within the estimator's margin
    assert s["sim_collisions"] == 0 and s["min_separation_m"] >= sd
    assert s["sim_min_separation_m"] >= sd - separation_margin_m(report)
    bounds = hold_bounds(mission, report)
    assert s["leader_goal_error_m"] <= bounds["leader_goal_error_m"]
    assert s["formation_error_final_rms_m"] <= bounds["formation_error_final_rms_m"]
    assert s["clock_rate"] == pytest.approx(5, rel=0.1)


def _companion_in_own_group(mission, out, *args):
    """The companion as a terminal would run it: the leader of its own process group."""
    return start_companion(mission, out, *args, start_new_session=True)


def test_ctrl_c_at_the_terminal_brakes_the_bundled_simulators_vehicles(tmp_path):
    """A terminal's Ctrl-C goes to the whole foreground process group: the simulator child
    must not get it (it would exit before the companion could brake the vehicles)."""
    out = tmp_path / "run"
    proc = _companion_in_own_group(MISSIONS / "static.yaml", out, "--sim-speedup", "5")
    try:
        wait_flying(out, proc, timeout_s=60)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err[-2000:]
    report = json.loads((out / "sim_report.json").read_text())
    modes = end_states(report)
    assert all(m == ("BRAKE", True, True) for m in modes.values()), modes
    assert summary(out)["sim_collisions"] == 0


def test_a_killed_companion_leaves_readable_partial_logs_and_no_simulator(tmp_path):
    """SIGKILL mid-flight: trajectory.csv and telemetry.tlog were flushed while flying, and
    the bundled simulator (told by the kernel that its parent died) writes its report and exits."""
    from pymavlink import mavutil

    out = tmp_path / "run"
    proc = _companion_in_own_group(MISSIONS / "static.yaml", out, "--sim-speedup", "5")
    try:
        wait_flying(out, proc, 4.0, timeout_s=60)
        proc.kill()
        proc.wait(timeout=10)
        wait_for(lambda: (out / "sim_report.json").exists(), 20, "simulator report after the kill")
    finally:
        if proc.poll() is None:
            proc.kill()
    traj = read_trajectory(out / "trajectory.csv")
    assert traj.n == 4 and traj.t_s[-1] >= 3.0 and np.isfinite(traj.pos_m).all()
    log = mavutil.mavlink_connection(str(out / "telemetry.tlog"))
    types = {}
    while (m := log.recv_match()) is not None:
        types[m.get_type()] = types.get(m.get_type(), 0) + 1
    assert types.get("GLOBAL_POSITION_INT", 0) > 100 and types.get("SET_POSITION_TARGET_LOCAL_NED", 0) > 100, types
    assert not (out / "summary.json").exists()  # nothing after the kill: the partial files are all there is


def test_speedup_gives_the_same_flight(tmp_path):
    """Paced on the vehicles' own timestamps, a 5x run flies like a 2x run (tolerances below).
    5x is the loopback tests' speed-up: with the other core busy the simulator kept it, where
    at 10x it fell to 9.1x and the companion's processing delay, K times more vehicle time at
    K x, moved the end of the hold by up to 5.9 s."""
    path = small_mission(tmp_path / "m.yaml", start="airborne", end="hold")
    runs = {}
    for k in (2, 5):
        sim = Sim(path, tmp_path / f"r{k}.json", speedup=k, model="ideal")  # a comparison: no model noise
        try:
            proc = companion(path, tmp_path / f"run{k}", *sim.companion_args(), "--no-figures")
        finally:
            sim.stop()
        assert proc.returncode == 0, proc.stderr[-2000:]
        runs[k] = (summary(tmp_path / f"run{k}"), read_trajectory(tmp_path / f"run{k}" / "trajectory.csv"))
    (s2, t2), (s5, t5) = runs[2], runs[5]
    assert s2["clock_rate"] == pytest.approx(2, rel=0.05) and s5["clock_rate"] == pytest.approx(5, rel=0.05)
    # the end of the hold hangs on thresholds crossed by slow exponential approaches (speed
    # below 0.2 m/s, slots within 0.5 m), so it is compared loosely; the arrival of the
    # leader at its goal is a crisp event and is compared tightly
    assert abs(s2["sim_duration_s"] - s5["sim_duration_s"]) <= 5.0
    lead = t2.names.index("lead")
    arrive = [t.t_s[np.argmax(np.hypot(t.pos_m[:, lead, 0] - 30.0, t.pos_m[:, lead, 1]) < 1.0)] for t in (t2, t5)]
    assert abs(arrive[0] - arrive[1]) <= 1.0, arrive
    ts = np.arange(0, min(t2.t_s[-1], t5.t_s[-1]), 0.25)
    dev = [
        np.hypot(
            np.interp(ts, t2.t_s, t2.pos_m[:, i, 0]) - np.interp(ts, t5.t_s, t5.pos_m[:, i, 0]),
            np.interp(ts, t2.t_s, t2.pos_m[:, i, 1]) - np.interp(ts, t5.t_s, t5.pos_m[:, i, 1]),
        )
        for i in range(t2.n)
    ]
    # the companion's own processing delay (a few wall ms) is K times more vehicle time at K x:
    # the 5x leader trails by a few hundredths of a second of cruise and catches up at the goal
    assert max(float(d.max()) for d in dev) <= 1.0
    assert float(np.mean([d.mean() for d in dev])) <= 0.3
    assert max(float(d[-1]) for d in dev) <= 0.2


def test_autopilot_led_leader_is_only_read(tmp_path):
    """leader: autopilot: the companion commands the followers only; the leader gets no
    setpoint and no command beyond the stream requests it needs to be read."""
    from pymavlink import mavutil

    path = small_mission(tmp_path / "m.yaml", start="airborne", end="hold")
    text = path.read_text().replace("topology: complete", "topology: complete\n  leader: autopilot")
    path.write_text(text)
    sim = Sim(path, tmp_path / "r.json")
    try:
        proc = companion(path, tmp_path / "run", *sim.companion_args(), "--no-figures")
    finally:
        report = sim.stop()
    assert proc.returncode == 0, proc.stderr[-2000:]
    s = summary(tmp_path / "run")
    bound = hold_bounds(load_mission(path), report)["formation_error_final_rms_m"]
    assert s["formation_error_final_rms_m"] <= bound and report["collisions"] == 0
    log = mavutil.mavlink_connection(str(tmp_path / "run" / "telemetry.tlog"))
    to_leader, to_followers = set(), 0
    while (m := log.recv_match(type=["SET_POSITION_TARGET_LOCAL_NED", "COMMAND_LONG"])) is not None:
        if m.get_srcSystem() != 255:
            continue
        if m.target_system == 1:
            to_leader.add((m.get_type(), getattr(m, "command", None)))
        elif m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            to_followers += 1
    assert to_leader == {("COMMAND_LONG", 511)} and to_followers > 100
    assert report["per_vehicle"]["lead"]["mode"] == "GUIDED"  # never switched by the companion

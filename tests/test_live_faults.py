"""Refusals, silence, duplicates and signals: a clear message, the others safe, a non-zero exit.

The simulator's own report is the judge of what the vehicles did."""

from __future__ import annotations

import signal
import time

import pytest
from pymavlink import mavutil

from companion.mission_file import load_mission
from live_procs import (
    MISSIONS,
    Sim,
    companion,
    end_states,
    events_text,
    free_udp_port,
    hold_bounds,
    small_mission,
    start_companion,
    summary,
    wait_flying,
    wait_for,
)

pytestmark = pytest.mark.integration


def test_vehicle_that_will_not_arm(tmp_path):
    path = small_mission(tmp_path / "m.yaml")
    sim = Sim(path, tmp_path / "r.json", "--refuse-arm", "2")
    try:
        proc = companion(path, tmp_path / "run", *sim.companion_args(), "--ready-timeout", "6", "--no-figures")
    finally:
        report = sim.stop()
    assert proc.returncode == 3
    assert "companion: error: vehicle left refused (FAILED) arm: PreArm: Throttle not neutral (injected)" in proc.stderr
    modes = end_states(report)
    assert modes["left"][1] is False
    for name in ("lead", "right"):  # armed at once and took off: now braked in the air
        assert modes[name] == ("BRAKE", True, True), modes
    s = summary(tmp_path / "run")
    assert s["exit_code"] == 3 and "left refused" in s["error"]


def test_denied_mode_change(tmp_path):
    path = small_mission(tmp_path / "m.yaml", start="airborne")
    sim = Sim(path, tmp_path / "r.json", "--personality", "px4", "--deny-mode", "3:OFFBOARD")
    try:
        proc = companion(path, tmp_path / "run", *sim.companion_args(), "--no-figures")
    finally:
        report = sim.stop()
    assert proc.returncode == 3
    assert "vehicle right refused (DENIED) mode OFFBOARD: Flight mode change failed (injected: OFFBOARD)" in proc.stderr
    modes = end_states(report)
    assert all(m == ("AUTO.LOITER", True, True) for m in modes.values()), modes  # every one holding in the air


def test_vehicle_that_never_sends_a_heartbeat(tmp_path):
    path = small_mission(tmp_path / "m.yaml", start="airborne")
    sim = Sim(path, tmp_path / "r.json")
    port = free_udp_port()
    try:
        proc = companion(
            path,
            tmp_path / "run",
            *sim.companion_args(right=f"udpout:127.0.0.1:{port}"),
            "--connect-timeout",
            "3",
            "--no-figures",
        )
    finally:
        report = sim.stop()
    assert proc.returncode == 3
    assert f"no heartbeat from right (sysid 3) on udpout:127.0.0.1:{port} within 3 s" in proc.stderr
    modes = end_states(report)
    assert modes["lead"] == ("BRAKE", True, True) and modes["left"] == ("BRAKE", True, True), modes
    assert "safe stop" in (tmp_path / "run" / "events.log").read_text()


def test_two_vehicles_with_one_system_id_are_refused(tmp_path):
    """Identity is (link, sysid): two simulators both sending to the companion's one udpin
    port, each with a vehicle of system id 1, are two live sources of one identity."""
    path = small_mission(tmp_path / "m.yaml", start="airborne")
    port = free_udp_port()
    sim = Sim(path, tmp_path / "r.json", "--shared-port", "0", "--out-base", str(port))
    lone = small_mission(
        tmp_path / "one.yaml",
        start="airborne",
        groups=[
            {
                "name": "g",
                "goal_m": [30, 0],
                "altitude_m": 6,
                "vehicles": [{"name": "other", "role": "leader", "position_m": [50, 50], "sysid": 1}],
            }
        ],
    )
    other = Sim(lone, tmp_path / "r2.json", "--out-base", str(port))
    try:
        url = f"udpin:127.0.0.1:{port}"
        proc = companion(
            path,
            tmp_path / "run",
            "--connect",
            f"lead={url}",
            "--connect",
            f"left={url}",
            "--connect",
            f"right={url}",
            "--connect-timeout",
            "10",
            "--no-figures",
        )
    finally:
        report = sim.stop()
        other.stop()
    assert proc.returncode == 3, proc.stderr[-2000:]
    assert "two vehicles report system id 1" in proc.stderr
    assert {v["mode"] for v in report["per_vehicle"].values()} <= {"GUIDED", "BRAKE"}  # safe stop, no formation
    assert report["collisions"] == 0


@pytest.mark.parametrize(
    "sig,abort,mode,code", [(signal.SIGINT, "brake", "BRAKE", 130), (signal.SIGTERM, "land", "LAND", 143)]
)
def test_signal_mid_flight_stops_every_vehicle_and_leaves_a_readable_tlog(sig, abort, mode, code, tmp_path):
    path = tmp_path / "static.yaml"
    path.write_text((MISSIONS / "static.yaml").read_text().replace("abort: brake", f"abort: {abort}"))
    sim = Sim(path, tmp_path / "r.json")
    out = tmp_path / "run"
    proc = start_companion(path, out, *sim.companion_args())
    try:
        wait_flying(out, proc)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        report = sim.stop()
    assert proc.returncode == code, err
    modes = end_states(report)
    assert all(m[0] == mode and m[1] for m in modes.values()), modes
    s = summary(out)
    assert s["end_reason"] == "aborted" and s["exit_code"] == code
    tlog = mavutil.mavlink_connection(str(out / "telemetry.tlog"))
    types = set()
    while (m := tlog.recv_match()) is not None:
        types.add(m.get_type())
    assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "SET_POSITION_TARGET_LOCAL_NED", "COMMAND_ACK"} <= types
    assert (out / "trajectory.csv").stat().st_size > 1000


@pytest.mark.parametrize("window,released", [("15:16.5", False), ("15:21", True)])
def test_telemetry_outage_policy(window, released, tmp_path):
    """A short outage: the vehicle is stopped while stale and rejoins. A long one: it is
    released (BRAKE, repeated once it is heard again) and the others stay safe; the run
    ends (held at the goal, or at duration_s) with exit code 5, the summary naming the
    released vehicle, why, and how it ended.

    The outage is in simulator time from the companion's first setpoint (--faults-from): 15 s
    into the formation flight on the 120 m leg, however long the companion took to start
    (asserted: the stale line comes after the formation flight's)."""
    import yaml

    path = small_mission(tmp_path / "m.yaml", start="airborne", end="hold", duration_s=80)
    data = yaml.safe_load(path.read_text())
    data["groups"][0]["goal_m"] = [120, 0]
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    sim = Sim(path, tmp_path / "r.json", "--outage", f"2:{window}", "--faults-from", "first-setpoint")
    try:
        proc = companion(path, tmp_path / "run", *sim.companion_args(), "--no-figures")
    finally:
        report = sim.stop()
    events = (tmp_path / "run" / "events.log").read_text()
    assert "left: telemetry stale" in events
    assert events.index("formation flight") < events.index("left: telemetry stale")
    s = summary(tmp_path / "run")
    assert report["collisions"] == 0 and report["min_separation_m"] >= 5
    if released:
        assert proc.returncode == 5, proc.stderr[-2000:]
        assert "companion: error: vehicles lost or released: left (no telemetry for" in proc.stderr
        assert list(s["released"]) == ["left"] and "left: released from the formation: no telemetry" in events
        assert s["released"]["left"]["why"].startswith("no telemetry for") and s["end_reason"] in ("hold", "duration")
        modes = end_states(report)  # BRAKE got through (a retry, or the repeat once it is heard again)
        assert modes["left"][0] == "BRAKE"
        assert s["released"]["left"]["end_mode"] == "BRAKE" and s["released"]["left"]["end_armed"]  # as we saw it
        if s["end_reason"] == "hold":  # held at the goal: the others were told to hold (end: hold)
            assert modes["lead"][0] == modes["right"][0] == "LOITER"
        assert s["leader_goal_error_m"] <= 0.5
    else:
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert s["released"] == {} and "left: telemetry back" in events
        bound = hold_bounds(load_mission(path), report)["formation_error_final_rms_m"]
        assert s["formation_error_final_rms_m"] <= bound, (s["formation_error_final_rms_m"], bound)


def test_ctrl_c_while_waiting_for_readiness_exits_130_with_every_vehicle_disarmed(tmp_path):
    """The signal must land in the readiness wait (asserted), end it at once (not after the
    120 s ready time-out) and arm nothing."""
    path = small_mission(tmp_path / "m.yaml")
    sim = Sim(path, tmp_path / "r.json", "--ready-after-s", "100000")
    out = tmp_path / "run"
    proc = start_companion(path, out, *sim.companion_args())
    try:
        wait_for(lambda: "[preflight] waiting for lead" in events_text(out), 30, "the readiness wait", proc)
        t_signal = time.monotonic()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
        took_s = time.monotonic() - t_signal
    finally:
        if proc.poll() is None:
            proc.kill()
        report = sim.stop()
    assert proc.returncode == 130, err
    assert "companion: error: interrupted by signal 2" in err and took_s < 10.0
    text = events_text(out)
    assert "[abort] interrupted by signal 2" in text and "[preflight] readiness not reported" not in text
    assert "[arm]" not in text  # interrupted before any arming
    assert "GPS fix type" in text or "pre-arm" in text  # the readiness reason was shown
    assert all(not v["armed"] and not v["flying"] for v in report["per_vehicle"].values())
    s = summary(out)
    assert s["exit_code"] == 130 and s["end_reason"] == "aborted"
    tlog = mavutil.mavlink_connection(str(out / "telemetry.tlog"))
    while (m := tlog.recv_match(type="COMMAND_LONG")) is not None:
        assert not (m.get_srcSystem() == 255 and m.command == 400 and m.param1 == 1.0), "an arm command was sent"


def test_bad_connection_string_is_a_one_line_usage_error(tmp_path):
    proc = companion(MISSIONS / "static.yaml", tmp_path / "run", "--connect", "leader=udpout:127.0.0.1")
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "companion: error: vehicle leader: bad connection string 'udpout:127.0.0.1': udpout needs HOST:PORT "
        "with a port 1-65535"
    ]


def test_gps_glitch_of_20_m_for_2_s_is_not_believed_and_flies_no_one_into_anyone(tmp_path):
    """The simulator reports follower ``left`` 20 m south (next to ``right``'s slot) for 2 s
    of sim time while the formation flies a 150 m leg, 10 s after the companion's first
    setpoint (--faults-from: however long its start took; asserted through the order of
    events). The glitched samples are rejected as jumps, so ``left`` goes stale
    (stopped, avoided where it last was) for those 2 s, is heard again before release_s
    (3 s) and rejoins: the believed position never carries the 20 m, nobody collides, and
    the run ends held at the goal (exit 0) with no vehicle released."""
    import yaml

    from companion.rundir import read_trajectory
    from formation.metrics import formation_error_series
    from formation.plan import plan_from_mission

    path = small_mission(tmp_path / "m.yaml", start="airborne", end="hold", duration_s=90)
    data = yaml.safe_load(path.read_text())
    data["groups"][0]["goal_m"] = [150, 0]
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    sim = Sim(path, tmp_path / "r.json", "--gps-glitch", "2:10:12:0,-20", "--faults-from", "first-setpoint", speedup=2)
    try:
        proc = companion(path, tmp_path / "run", *sim.companion_args(), "--no-figures")
    finally:
        report = sim.stop()
    events = (tmp_path / "run" / "events.log").read_text()
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert events.index("formation flight") < events.index("left: position rejected (jump")
    assert "left: telemetry stale" in events and "left: telemetry back" in events
    s = summary(tmp_path / "run")
    assert s["released"] == {} and s["rejected_positions"]["left"]["jump"] >= 10  # 2 s of 10+ Hz samples
    assert s["rejected_positions"]["lead"] == s["rejected_positions"]["right"] == {}
    assert report["collisions"] == 0 and report["min_separation_m"] >= 5
    traj = read_trajectory(tmp_path / "run" / "trajectory.csv")
    plan = plan_from_mission(load_mission(path))
    err_left = formation_error_series(traj.pos_m, plan.leader_index, plan.offsets_m)[:, 1]
    # believed slot error: 2 m at the start, a few metres while the leader accelerates, never the glitch's 20
    assert err_left.max() < 10.0

"""The link against the simulator as a process on 127.0.0.1: signing end to end (a spoofed
setpoint, a signed flight, ``companion signing setup``), the simulator's sequence numbers,
and a ground station alongside (``--forward``) seen by an independent pymavlink peer.

The simulator's report is the judge of what the vehicles did."""

from __future__ import annotations

import stat
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil

from companion.live.signing_stamp import stamp_path
from live_procs import (
    REPO,
    Sim,
    companion,
    events_text,
    free_udp_port,
    small_mission,
    start_companion,
    summary,
    wait_for,
)
from mavlink_wire.signing import key_id, load_key, timestamp_10us

pytestmark = pytest.mark.integration

LOITER = 5  # ArduCopter custom mode


@pytest.fixture
def key_file(tmp_path):
    path = tmp_path / "fleet.key"
    path.write_text("correct horse battery staple\n")
    return path


def _peer(port: int, sysid: int = 250, key: bytes | None = None):
    """An independent pymavlink client of one simulated vehicle (optionally signing)."""
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=190)
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True)
    return conn


def _velocity(conn, target: int, north_m_s: float) -> None:
    conn.mav.set_position_target_local_ned_send(
        0, target, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED, 0x0DC7, 0, 0, 0, north_m_s, 0, 0, 0, 0, 0, 0, 0
    )


def test_an_unsigned_spoofed_setpoint_does_not_move_a_vehicle_that_requires_signing(tmp_path, key_file):
    """Two hovering vehicles, each sent 40 setpoints of 4 m/s north 0.05 s apart (at least
    2 s, speedup 1) by a third process: the unsigned spoof leaves 'left' where it was (a
    hover does not move: < 0.05 m); the same setpoints signed move 'right' by more than 3 m
    (a 3 m/s^2 ramp to 4 m/s covers 2.7 m in 1.3 s, then 4 m/s: over 5 m by 2 s), so the
    test can fail."""
    path = small_mission(tmp_path / "m.yaml", start="airborne")
    # the ideal model: the docstring's motion is the controller's first-order model (the point is the protocol)
    sim = Sim(path, tmp_path / "r.json", "--signing-key", str(key_file), "--require-signing", speedup=1, model="ideal")
    spoof = _peer(sim.ports_by_name["left"])
    genuine = _peer(sim.ports_by_name["right"], key=load_key(key_file))
    try:
        for _ in range(40):
            _velocity(spoof, 2, 4.0)
            _velocity(genuine, 3, 4.0)
            time.sleep(0.05)  # the setpoint rate (20 Hz), not a synchronisation
    finally:
        spoof.close()
        genuine.close()
        report = sim.stop()
    left, right = report["per_vehicle"]["left"], report["per_vehicle"]["right"]
    assert abs(left["position_enu_m"][1] - 8.0) < 0.05, left
    assert right["position_enu_m"][1] - (-8.0) > 3.0, right
    assert report["counters"]["unsigned_dropped"] == 40  # every spoofed setpoint (loopback UDP loses none)
    assert report["signing"]["left"] == key_id(load_key(key_file))


def test_a_signed_loopback_flight_completes(tmp_path, key_file):
    path = small_mission(tmp_path / "m.yaml", start="airborne", end="hold")
    sim = Sim(path, tmp_path / "r.json", "--signing-key", str(key_file), "--require-signing")
    try:
        proc = companion(path, tmp_path / "run", *sim.companion_args(), "--no-figures", "--signing-key", str(key_file))
    finally:
        report = sim.stop()
    assert proc.returncode == 0, proc.stderr[-2000:]
    s = summary(tmp_path / "run")
    assert report["collisions"] == 0 and s["end_reason"] == "hold"
    for counters in s["link"]["links"].values():
        assert counters["received"] > 100 and counters["sent"] > 100
        assert not {"unsigned_dropped", "bad_signature_dropped", "replayed_dropped"} & set(counters), counters
    assert not {k for k in report["counters"] if k.endswith("_dropped") and "outage" not in k}, report["counters"]
    assert key_id(load_key(key_file)) in events_text(tmp_path / "run")
    assert "correct horse" not in events_text(tmp_path / "run")


def test_signing_timestamps_never_go_back_across_runs_to_the_same_vehicles(tmp_path, key_file):
    """An earlier run signed with a clock an hour ahead of this host's (saved beside the key);
    the simulator, like an autopilot, keeps the newest timestamp it took from each stream.
    Two runs against that one simulator: each starts above the saved timestamp and saves a
    higher one, so the simulator drops nothing as replayed. (Started from the host clock, the
    first run's every message would be a replay, an hour behind.)"""
    path = small_mission(tmp_path / "m.yaml", start="airborne", end="hold")
    stamp_file = stamp_path(key_file)
    ahead = timestamp_10us(time.time()) + 3600 * 100_000
    stamp_file.write_text(f"{ahead}\n")
    sim = Sim(path, tmp_path / "r.json", "--signing-key", str(key_file), "--require-signing")
    saved = [ahead]
    try:
        for k in range(2):
            proc = companion(
                path, tmp_path / f"run{k}", *sim.companion_args(), "--no-figures", "--signing-key", str(key_file)
            )
            assert proc.returncode == 0, proc.stderr[-2000:]
            saved.append(int(stamp_file.read_text()))
    finally:
        report = sim.stop()
    assert saved[0] < saved[1] < saved[2]
    assert stat.S_IMODE(stamp_file.stat().st_mode) == 0o600
    assert not {k for k in report["counters"] if k.endswith("_dropped") and "outage" not in k}, report["counters"]


def test_an_unsigned_companion_gets_nothing_from_vehicles_that_require_signing(tmp_path, key_file):
    path = small_mission(tmp_path / "m.yaml", start="airborne")
    other = tmp_path / "other.key"
    other.write_text("another passphrase\n")
    sim = Sim(path, tmp_path / "r.json", "--signing-key", str(key_file), "--require-signing")
    try:
        proc = companion(
            path,
            tmp_path / "run",
            *sim.companion_args(),
            "--no-figures",
            "--signing-key",
            str(other),
            "--connect-timeout",
            "3",
        )
    finally:
        report = sim.stop()
    assert proc.returncode == 3
    assert "wrongly signed messages dropped" in proc.stderr and "companion signing setup" in proc.stderr
    assert report["counters"]["bad_signature_dropped"] > 0
    assert all(not v["failed"] for v in report["per_vehicle"].values())


def _signing_setup(mission, sim, key, timeout_s):
    """``companion signing setup`` with ``key`` on every vehicle of ``sim``."""
    argv = ["signing", "setup", "--mission", str(mission), *sim.connects(), "--signing-key", str(key)]
    return subprocess.run(
        [sys.executable, "-m", "companion", *argv, "--timeout", f"{timeout_s:g}"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
    )


def test_signing_setup_puts_the_key_on_every_vehicle(tmp_path, key_file):
    path = small_mission(tmp_path / "m.yaml", start="airborne")
    sim = Sim(path, tmp_path / "r.json")
    try:
        proc = _signing_setup(path, sim, key_file, timeout_s=20)
        assert proc.returncode == 0, proc.stderr
        assert proc.stderr.count("signs with the new key") == 3 and "correct horse" not in proc.stderr
        again = _signing_setup(path, sim, tmp_path / "m.yaml", timeout_s=3)
    finally:
        report = sim.stop()
    assert set(report["signing"].values()) == {key_id(load_key(key_file))}
    assert again.returncode == 3  # a new key unsigned (no --old-key) is refused by a vehicle that signs
    assert report["counters"]["setup_signing"] >= 3 and report["counters"].get("bad_signature_dropped", 0) > 0


def test_simulator_sequence_numbers_have_no_gaps_per_peer(tmp_path):
    """One vehicle, 200 messages to one pymavlink peer without loss: consecutive seq (mod 256)."""
    path = small_mission(tmp_path / "m.yaml", start="airborne")
    sim = Sim(path, tmp_path / "r.json", speedup=1)
    conn = _peer(sim.ports_by_name["lead"])
    try:
        conn.mav.heartbeat_send(6, 8, 0, 0, 4)
        conn.mav.command_long_send(1, 1, 511, 0, 33, 20_000, 0, 0, 0, 0, 0)  # GLOBAL_POSITION_INT at 50 Hz
        seqs = []
        deadline = time.monotonic() + 20
        while len(seqs) < 200 and time.monotonic() < deadline:
            m = conn.recv_match(blocking=True, timeout=1.0)
            if m is not None and m.get_srcSystem() == 1:
                seqs.append(m.get_seq())
        gaps = sum((b - a) % 256 != 1 for a, b in zip(seqs, seqs[1:]))
        assert len(seqs) == 200 and gaps == 0, seqs[:30]
    finally:
        conn.close()
        sim.stop()


@pytest.mark.parametrize("commands", [False, True])
def test_a_ground_station_alongside_sees_the_fleet_and_takes_over_only_when_allowed(tmp_path, commands):
    """A pymavlink peer on the forward port sees every vehicle's heartbeat and position,
    and the companion's own heartbeat; its DO_SET_MODE LOITER to 'left' is dropped by
    default and delivered with --forward-commands (the companion then releases 'left':
    it left GUIDED by itself, and the run ends with exit code 5: flown with a vehicle released)."""
    path = small_mission(tmp_path / "m.yaml", start="airborne", end="hold", hold_s=20, duration_s=40)
    sim = Sim(path, tmp_path / "r.json")
    gcs_port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=250, source_component=190)
    out = tmp_path / "run"
    proc = start_companion(
        path,
        out,
        *sim.companion_args(),
        "--forward",
        f"udpout:127.0.0.1:{gcs_port}",
        *(["--forward-commands"] if commands else []),
    )
    try:
        heartbeats, positions = set(), set()
        deadline = time.monotonic() + 30
        while not ({1, 2, 3, 255} <= heartbeats and {1, 2, 3} <= positions):
            assert time.monotonic() < deadline, f"heard {heartbeats}, positions of {positions}"
            assert proc.poll() is None, proc.stderr.read()[-2000:]
            m = gcs.recv_match(blocking=True, timeout=0.5)
            if m is None:
                continue
            if m.get_type() == "HEARTBEAT":
                heartbeats.add(m.get_srcSystem())
                if m.get_srcSystem() == 255:
                    assert m.type == mavutil.mavlink.MAV_TYPE_GCS
            elif m.get_type() == "GLOBAL_POSITION_INT":
                positions.add(m.get_srcSystem())
        wait_for(lambda: "formation flight" in events_text(out), 30, "formation phase", proc)
        gcs.mav.param_set_send(2, 1, b"WPNAV_SPEED", 2000.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)  # never passed
        for _ in range(3):  # the operator's command (COMMAND_LONG has its own resend habit)
            gcs.mav.command_long_send(2, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0, 1, LOITER, 0, 0, 0, 0, 0)
            time.sleep(0.1)
        _, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
        gcs.close()
        report = sim.stop()
    # held at the goal (0) or not within duration_s (1); with the take-over, 5: a vehicle released
    assert proc.returncode in ((5,) if commands else (0, 1)), err[-2000:]
    s = summary(out)
    fwd = s["link"]["forward"]
    assert fwd["relayed"] > 100 and report["collisions"] == 0
    # the run's end puts every vehicle in BRAKE or LOITER, so the take-over is read from the
    # companion's own account: it saw 'left' switch to LOITER and released it
    took_over = "left GUIDED by itself (now LOITER)" in events_text(out)
    if commands:
        assert took_over and fwd["commands_passed"] == 3 and list(s["released"]) == ["left"]
        assert fwd["refused"] == {"PARAM_SET": 1} and fwd["refused_dropped"] == 1
        assert s["released"]["left"]["why"] == "left GUIDED by itself (now LOITER)", s["released"]
        assert "companion: error: vehicles lost or released: left" in err
    else:
        assert not took_over and fwd["commands_dropped"] == 4 and s["released"] == {}
        assert fwd.get("commands_passed", 0) == 0


def test_a_signed_forward_link_takes_a_signing_ground_stations_command_and_drops_an_unsigned_one(tmp_path, key_file):
    """Vehicles that require signing; the companion signs its forward link too (--forward-signing).
    A ground station holding the key takes 'left' over (DO_SET_MODE LOITER, signed, passed
    unchanged and accepted by the vehicle); the same command unsigned, first, is dropped on the
    forward link (a stranger on the ground-station network cannot command through it)."""
    path = small_mission(tmp_path / "m.yaml", start="airborne", end="hold", hold_s=20, duration_s=40)
    sim = Sim(path, tmp_path / "r.json", "--signing-key", str(key_file), "--require-signing")
    gcs_port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=250, source_component=190)
    out = tmp_path / "run"
    proc = start_companion(
        path,
        out,
        *sim.companion_args(),
        "--signing-key",
        str(key_file),
        "--forward",
        f"udpout:127.0.0.1:{gcs_port}",
        "--forward-commands",
        "--forward-signing",
    )
    try:
        deadline = time.monotonic() + 30
        while gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5) is None:  # the companion found us
            assert time.monotonic() < deadline and proc.poll() is None, "no heartbeat on the forward link"
        wait_for(lambda: "formation flight" in events_text(out), 30, "formation phase", proc)
        gcs.mav.command_long_send(2, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0, 1, LOITER, 0, 0, 0, 0, 0)  # unsigned
        gcs.setup_signing(load_key(key_file), sign_outgoing=True)
        for _ in range(3):
            gcs.mav.command_long_send(2, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0, 1, LOITER, 0, 0, 0, 0, 0)
            time.sleep(0.1)  # the operator's resend habit, not a synchronisation
        _, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
        gcs.close()
        sim.stop()
    assert proc.returncode == 5, err[-2000:]
    s = summary(out)
    fwd = s["link"]["forward"]
    assert list(s["released"]) == ["left"] and fwd["commands_passed"] == 3
    (counters,) = fwd["links"].values()
    assert counters["unsigned_dropped"] >= 1  # the unsigned command (and nothing else got through unsigned)

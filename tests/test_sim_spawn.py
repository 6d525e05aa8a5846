"""Start states (grid, mission ground/airborne, home spread) and the command line's one-line errors."""

from __future__ import annotations

import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from sim_bridge.mission_file import load_mission
from sim_bridge.server import SimConfig, Simulator
from sim_bridge.spawn import grid_spawn, mission_spawn, spread_homes

MISSIONS = Path(__file__).resolve().parents[1] / "missions"


def _sim(spawn, personality="ardupilot"):
    return Simulator(spawn, SimConfig(personality=personality, base_port=0))


def test_grid_spawn_and_home_spread_are_seeded():
    spawn = grid_spawn(5)
    assert spawn.sysids == [1, 2, 3, 4, 5] and spawn.names[0] == "vehicle1"
    assert (spawn.pos_enu_m[:, 2] == 0).all() and len({tuple(p) for p in spawn.pos_enu_m}) == 5
    a, b = grid_spawn(5), grid_spawn(5)
    spread_homes(a, 100, seed=3)
    spread_homes(b, 100, seed=3)
    dist = np.linalg.norm(a.home_enu_m[:, :2] - a.pos_enu_m[:, :2], axis=1)
    assert (a.home_enu_m == b.home_enu_m).all() and (dist >= 50).all() and (dist <= 100).all()


@pytest.mark.parametrize("personality,mode", [("ardupilot", "GUIDED"), ("px4", "AUTO.LOITER")])
def test_airborne_mission_start(personality, mode):
    mission = load_mission(MISSIONS / "static.yaml")
    sim = _sim(mission_spawn(mission), personality)
    try:
        assert [v.sysid for v in sim.vehicles] == [v.sysid for v in mission.vehicles]
        assert all(v.armed and v.mode == mode and v.ready(0.0) for v in sim.vehicles)
        assert sim.world.pos[:, 2] == pytest.approx([10.0] * 4) and sim.world.flying.all()
        assert sim.world.vel[1, :2] == pytest.approx([5.0, 0.0])
        for _ in range(100):  # 2 s: ArduPilot still flies its initial velocity, PX4 brakes in Hold
            sim.tick()
        speed = np.linalg.norm(sim.world.vel[1])
        # ArduPilot tracks a steady velocity exactly (its integrator started in steady state); PX4 Hold brakes on
        # its trajectory (MPC_ACC_HOR 3 m/s^2, jerk 4 m/s^3): with the ramp and the loop's lag at least half of
        # 3 m/s^2 on average over the 2 s, so below 5 - 1.5 x 2 = 2 m/s
        assert speed == pytest.approx(5.0, abs=0.01) if personality == "ardupilot" else speed < 2.0
        for _ in range(200):  # GUID_TIMEOUT (3 s) has passed: every vehicle is stopping or stopped
            sim.tick()
        assert np.linalg.norm(sim.world.vel, axis=1).max() < 1.0
    finally:
        sim.link.close()


def test_ground_mission_start(tmp_path):
    text = (MISSIONS / "static.yaml").read_text().replace("start: airborne", "start: ground")
    path = tmp_path / "ground.yaml"
    path.write_text(text)
    sim = _sim(mission_spawn(load_mission(path)))
    try:
        assert not any(v.armed for v in sim.vehicles) and {v.mode for v in sim.vehicles} == {"STABILIZE"}
        assert (sim.world.pos[:, 2] == 0).all() and (sim.world.vel == 0).all() and not sim.world.flying.any()
    finally:
        sim.link.close()


def _run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sim_bridge", *args], capture_output=True, text=True, timeout=30)


def test_cli_errors_are_one_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        textwrap.dedent("""
        scene: x
        groups: [{name: g, goal_m: [1, 1], altitude_m: 10, vehicles: [{name: a, role: leader, position_m: [0]}]}]
    """)
    )
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    cases = [
        (("--vehicles", "0"), "--vehicles"),
        (("--mission", str(bad)), "position_m"),
        (("--mission", str(tmp_path / "missing.yaml")), "cannot read"),
        (("--vehicles", "1", "--loss", "up=2"), "--loss"),
        (("--vehicles", "1", "--outage", "1:2"), "--outage"),
        (("--vehicles", "1", "--base-port", str(busy.getsockname()[1])), "UDP port"),
    ]
    try:
        for args, needle in cases:
            proc = _run_cli(*args)
            assert proc.returncode == 2, (args, proc.stderr)
            lines = proc.stderr.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith("sim-bridge: ") and needle in lines[0], (args, lines)
            assert proc.stdout == ""
    finally:
        busy.close()

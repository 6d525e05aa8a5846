"""The paper's dynamic scene from the ground on the ArduPilot personality, over MAVLink: the failure
that real ArduCopter SITL showed (tests/data/sitl-flights/ardupilot-sitl-dynamic-2026-12-24.csv.gz), and its fix.

The law of that flight sent ArduCopter its acceleration feed-forward and planned with the mission's
0.3 s velocity lag. ArduCopter GUIDED counts the feed-forward twice and answers a velocity change
with an S-curve whose mean delay is 0.9 s (mavlink_wire/autopilot_modes.py), so while the groups
crossed the vehicles overshot the commands, the commands swung after them (a period of about 5 s,
3 m/s), and a follower came to 2.36 m of its leader (0.59 m in another run). The personality
(sim_bridge/response.py, replayed against that flight in test_sim_replay.py) must fail the same way
under the same law (``--accel-ff on --velocity-lag 0``), and the law as it now flies (velocity
setpoints alone to ArduPilot, the safety filter planning with 0.9 s) must keep the safety distance.

What is asserted and why:
- the swing: over the crossing (the 20 s around the leaders' closest approach), the largest
  vehicle's RMS difference between commanded and measured velocity. The failing real flight:
  2.5 m/s; the real flight of an earlier law that kept 7.0 m: 1.3 m/s. Above 1.5 m/s the commands
  chase the vehicles' overshoot (the old law's closer flight of two); the fixed law stays below it.
- the closest approach in the simulator's ground truth: under the old law well inside the safety
  distance (below 4.5 m in one of two seeds), and the run then exits 6 with the breach logged
  while flying; under the fixed law at
  least the safety distance less the estimator's margin (live_procs.separation_margin_m: 2 cm on
  ArduPilot's estimator), in two noise seeds.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from companion.rundir import EXIT_UNSAFE, read_trajectory
from live_procs import MISSIONS, Sim, companion, separation_margin_m, summary

pytestmark = pytest.mark.integration

SPEEDUP = 3  # as the shipped scenes' loopback tests: the dynamic scene's 8 vehicles on a loaded 2-core machine
SWING_M_S = 1.5
CROSSING_HALF_S = 10.0


def ground_dynamic(path):
    """missions/dynamic.yaml from the ground, holding at the end (as flown on SITL, less the landing)."""
    data = yaml.safe_load((MISSIONS / "dynamic.yaml").read_text())
    data.update(start="ground", end="hold")
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def swing_m_s(run_dir) -> float:
    """The largest vehicle's RMS |commanded - measured| horizontal velocity over the crossing."""
    traj = read_trajectory(run_dir / "trajectory.csv")
    leaders = [traj.names.index("g1_leader"), traj.names.index("g2_leader")]
    gap = np.linalg.norm(traj.pos_m[:, leaders[0], :2] - traj.pos_m[:, leaders[1], :2], axis=1)
    t_cross = traj.t_s[int(np.argmin(gap))]
    window = np.abs(traj.t_s - t_cross) <= CROSSING_HALF_S
    diff = traj.cmd_vel_m_s[window, :, :2] - traj.vel_m_s[window, :, :2]
    return float(np.sqrt(np.mean(np.sum(diff**2, axis=-1), axis=0)).max())


def fly(tmp_path, seed: int, *args: str):
    tmp_path.mkdir(parents=True, exist_ok=True)
    path = ground_dynamic(tmp_path / "dynamic-ground.yaml")
    sim = Sim(path, tmp_path / "report.json", "--personality", "ardupilot", "--seed", str(seed), speedup=SPEEDUP)
    try:
        proc = companion(path, tmp_path / "run", *sim.companion_args(), "--no-figures", *args, timeout_s=300)
    finally:
        report = sim.stop()
    return proc, summary(tmp_path / "run"), report


def test_the_law_of_the_failing_sitl_flight_swings_and_breaches_the_safety_distance_on_the_personality(tmp_path):
    """Two noise seeds (the closest approach and the swing vary with the companion's timing: 3.3-5.0 m
    and 1.2-1.9 m/s measured over seven such flights, some beside a busy core): the closer of the two
    swings and comes well inside the safety distance, which is then never called a success."""
    flights = [fly(tmp_path / f"seed{seed}", seed, "--accel-ff", "on", "--velocity-lag", "0") for seed in (0, 2)]
    closest = [report["min_separation_m"] for _, _, report in flights]
    worst = int(np.argmin(closest))
    run_dir = tmp_path / f"seed{(0, 2)[worst]}" / "run"
    assert swing_m_s(run_dir) > SWING_M_S
    # well inside (the real flights: 2.36 and 0.59 m), so the companion, whose ArduPilot estimates are
    # millimetres from the truth, saw the breach too
    assert min(closest) < 4.5, closest
    proc, s, report = flights[worst]
    # its own exit code, the last line says so, the breach was logged as it happened
    assert proc.returncode == EXIT_UNSAFE and s["exit_code"] == EXIT_UNSAFE, (proc.returncode, s["error"])
    assert proc.stderr.strip().splitlines()[-1].startswith("companion: error: unsafe"), proc.stderr[-500:]
    assert "[formation] separation breach at t=" in (run_dir / "events.log").read_text()


@pytest.mark.parametrize("seed", [0, 2])
def test_the_fixed_law_keeps_the_safety_distance_through_the_crossing_on_the_personality(tmp_path, seed):
    proc, s, report = fly(tmp_path, seed)
    assert proc.returncode == 0, (s["error"], proc.stderr[-1000:])
    assert swing_m_s(tmp_path / "run") < SWING_M_S
    assert report["collisions"] == 0
    assert report["min_separation_m"] >= 5.0 - separation_margin_m(report), report["min_separation_m"]
    assert "safety filter: velocity lag 0.9 s" in (tmp_path / "run" / "events.log").read_text()

"""A fleet above one MAVLink network over loopback: `companion --mission M` with 300 vehicles
and no connections or ids starts two bundled simulators (one per network), flies them all
and merges the simulators' reports."""

from __future__ import annotations

import math

import pytest
import yaml

from companion.mission_file import load_mission
from companion.rundir import read_trajectory
from formation import metrics
from formation.plan import plan_from_mission
from live_procs import companion, summary

pytestmark = pytest.mark.integration

FLEET = 300
SPEEDUP = 2  # 300 vehicles at 10 Hz and 2x: 6,000 setpoints and ~8,000 messages in per wall second


def _fleet(path, n: int):
    """Groups of eight in 3 x 3 blocks 12 m apart, blocks 60 m apart, each leader 20 m from
    its goal: a short leg, then the hold."""
    groups, side = [], math.ceil(math.sqrt(math.ceil(n / 8)))
    slots = [(-12.0 * (k % 3), -12.0 * (k // 3)) for k in range(9)]
    for g in range(math.ceil(n / 8)):
        east, north = 60.0 * (g % side), 60.0 * (g // side)
        vehicles = [
            {
                "name": f"u{8 * g + k}",
                "role": "leader" if k == 0 else "follower",
                "position_m": [east + slots[k][0], north + slots[k][1]],
                "offset_m": list(slots[k]),
            }
            for k in range(min(8, n - 8 * g))
        ]
        groups.append({"name": f"g{g}", "goal_m": [east + 20.0, north], "altitude_m": 15, "vehicles": vehicles})
    path.write_text(
        yaml.safe_dump(
            {
                "scene": f"fleet-{n}",
                "start": "airborne",
                "end": "hold",
                "time_step_s": 0.1,
                "duration_s": 120,
                "hold_s": 2,
                "groups": groups,
            },
            sort_keys=False,
        )
    )
    return path


def test_a_fleet_of_300_flies_over_two_networks_of_bundled_simulators(tmp_path):
    path = _fleet(tmp_path / "fleet.yaml", FLEET)
    out = tmp_path / "run"
    proc = companion(path, out, "--sim-speedup", str(SPEEDUP), "--no-figures", timeout_s=170)
    assert proc.returncode == 0, proc.stderr[-3000:]
    s = summary(out)
    assert s["end_reason"] == "hold" and s["uavs"] == FLEET
    nets = s["networks"]
    assert sorted(nets) == ["net1", "net2"] and sum(len(n["vehicles"]) for n in nets.values()) == FLEET
    # each network's simulator behind one port (--sim-ports auto: a network's), like a radio or router
    assert all(len(n["vehicles"]) <= 254 and len(n["connections"]) == 1 for n in nets.values())
    mission = load_mission(path)
    assert {(v.network, v.sysid) for v in mission.vehicles if v.sysid == 1} == {("net1", 1), ("net2", 1)}
    report = s["sim_report"]  # merged from the two simulators
    assert sorted(report["networks"]) == ["net1", "net2"] and report["missing"] == []
    assert sum(n["vehicles"] for n in report["networks"].values()) == FLEET
    # ...which packs a tick's telemetry into datagrams of whole frames (1,400 bytes: 35 positions of 40
    # bytes), and the companion its setpoints to the port (512 bytes: 8 of 63): both ways, a datagram per
    # message would be as many datagrams as messages; at least 4 frames a datagram is asked for, as a
    # flush after a wake-up of one message (an ack) sends a datagram of one
    counters = report["counters"]
    assert counters["datagrams_out"] * 4 <= counters["messages_out"], counters
    assert counters["datagrams_in"] * 4 <= counters["messages_in"], counters
    assert s["sim_collisions"] == 0 and s["collisions"] == 0 and s["min_separation_m"] >= 5.0
    assert all(v["armed"] and v["flying"] for v in report["per_vehicle"].values())  # holding in the air
    assert s["timing"]["ticks"] > 0 and s["timing"]["messages_out"] >= s["timing"]["ticks"] * FLEET
    events = (out / "events.log").read_text()
    assert "; networks net1 (" in events and ", net2 (" in events and "sysid 1 on network net1" in events
    # the streamed trajectory.csv reproduces the summary (to the file's 6 decimals)
    traj = read_trajectory(out / "trajectory.csv")
    again = metrics.summarise(
        plan_from_mission(mission), traj.t_s, traj.pos_m, traj.vel_m_s, traj.cmd_vel_m_s, scene=mission.scene
    )
    for key in ("min_separation_m", "leader_goal_error_m", "formation_error_final_rms_m", "sim_duration_s"):
        assert again[key] == pytest.approx(s[key], abs=1e-5), key

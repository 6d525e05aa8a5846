"""Loopback integration: sim_bridge and companion as separate processes on 127.0.0.1.

Each run asserts the simulator's own report (0 collisions, min separation >= 5 m) and
the companion's summary (leader goal error <= 2 m, final formation RMS error <= 1 m),
and compares it with the offline run. The simulator runs from its own start, so at
--speedup 10 the vehicles coast on their initial velocities for the few simulated
seconds the companion process needs to start and connect (start_offset_m, up to ~20 m).
Stated tolerances, live minus offline:
- against the shipped mission's offline run: min_separation_m and
  min_obstacle_clearance_m within 1.5 m, formation_error_final_rms_m within 0.3 m,
  time_to_formation_s within 15 s;
- against the offline run started from the live run's first sample (the same law from
  the same state, without MAVLink): min_separation_m and min_obstacle_clearance_m within
  0.5 m, sim_duration_s within 3 s, heading_jitter_rad_s within 0.05 rad/s,
  formation_error_final_rms_m and leader_goal_error_m within 0.2 m; trajectory figure: mean
  horizontal deviation <= 1 m, max <= 3 m, final <= 1 m; speed figure: mean |difference|
  <= 0.3 m/s; formation-error figure: the RMS series within 0.3 m at every time; pairwise
  distance figure: the minimum-distance series within 1 m at every time; UAV-obstacle
  distance figure: the closest UAV-obstacle clearance series within 1 m at every time and
  every UAV-obstacle pair's series within 2 m (mean 0.5 m); commanded-heading figure: where
  both runs command at least 0.5 m/s horizontally, the heading difference (wrapped) has a
  mean within 0.05 rad and a 95th percentile within 0.2 rad (seen: 0.2-0.3 m, 0.27 m,
  0.04-0.08 m; 0.002 rad, 0.007 rad).
  time_to_formation_s is not compared tightly: in the dynamic scene the RMS error comes back
  to ~0.97-1.0 m at t ~ 77 s after the crossing, so a 0.03 m difference moves it by ~9 s.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from formation import metrics
from formation.mission import load_mission
from formation.plan import plan_from_mission
from companion.offline import run_offline
from companion.rundir import read_trajectory, save_run
from live_procs import MISSIONS, Sim, companion, summary

pytestmark = pytest.mark.integration

_OFFLINE: dict[str, dict] = {}


def offline(scene_path, tmp_path_factory):
    key = str(scene_path)
    if key not in _OFFLINE:
        mission = load_mission(scene_path)
        result = run_offline(mission)
        out = tmp_path_factory.mktemp("offline")
        s = save_run(out, plan=result.plan, trajectory=result.trajectory, scene=mission.scene,
                     mission_path=scene_path, wall_s=result.wall_s, figures=False)
        _OFFLINE[key] = s
    return _OFFLINE[key]


def _resample(traj, ts):
    pos = np.stack([np.stack([np.interp(ts, traj.t_s, traj.pos_m[:, i, k]) for k in range(3)], -1)
                    for i in range(traj.n)], 1)
    speed = np.stack([np.interp(ts, traj.t_s, np.linalg.norm(traj.vel_m_s[:, i], axis=1)) for i in range(traj.n)], 1)
    return pos, speed


def _resample_cmd(traj, ts):
    """Commanded horizontal velocity (T, N, 2) at ``ts``."""
    return np.stack([np.stack([np.interp(ts, traj.t_s, traj.cmd_vel_m_s[:, i, k]) for k in range(2)], -1)
                     for i in range(traj.n)], 1)


def _heading_figures(live_traj, off_traj, ts) -> dict:
    cl, co = _resample_cmd(live_traj, ts), _resample_cmd(off_traj, ts)
    moving = (np.linalg.norm(cl, axis=2) >= 0.5) & (np.linalg.norm(co, axis=2) >= 0.5)
    diff = np.angle(np.exp(1j * (np.arctan2(cl[..., 1], cl[..., 0]) - np.arctan2(co[..., 1], co[..., 0]))))
    d = np.abs(diff[moving])
    return {"heading_mean_diff_rad": round(float(d.mean()), 3),
            "heading_p95_diff_rad": round(float(np.percentile(d, 95)), 3), "heading_samples": int(moving.sum())}


def _obstacle_figures(pl, po, plan) -> dict:
    if not len(plan.obstacle_radius_m):
        return {}
    cl, co = (metrics.obstacle_clearance_series(p, plan.obstacle_center_m, plan.obstacle_radius_m) for p in (pl, po))
    pair = np.abs(cl - co)
    return {"obstacle_min_diff_m": round(float(np.abs(cl.min(axis=(1, 2)) - co.min(axis=(1, 2))).max()), 3),
            "obstacle_pair_max_diff_m": round(float(pair.max()), 3),
            "obstacle_pair_mean_diff_m": round(float(pair.mean()), 3)}


def offline_from_live_start(mission, live_traj):
    """The offline run of the mission started from the live run's first sample (positions and
    velocities): the same control law from the same state, without MAVLink. Returns
    (summary, trajectory)."""
    pos0, vel0 = live_traj.pos_m[0], live_traj.vel_m_s[0]
    k = iter(range(live_traj.n))
    groups = []
    for g in mission.groups:
        vs = []
        for v in g.vehicles:
            i = next(k)
            vs.append(replace(v, position_m=(float(pos0[i, 0]), float(pos0[i, 1])),
                              velocity_m_s=(float(vel0[i, 0]), float(vel0[i, 1]))))
        groups.append(replace(g, vehicles=tuple(vs)))
    result = run_offline(replace(mission, groups=tuple(groups)))
    t = result.trajectory
    s = metrics.summarise(result.plan, t.t_s, t.pos_m, t.vel_m_s, t.cmd_vel_m_s, scene=mission.scene, wall_s=0.0)
    return s, t


def _close(live, off, tolerances, label):
    for key, tol in tolerances:
        if off[key] is None:
            assert live[key] is None, key
            continue
        assert abs(live[key] - off[key]) <= tol, f"{key}: live {live[key]} vs {label} {off[key]} (tol {tol})"


def compare_with_offline(live: dict, live_traj, shipped: dict, mission) -> dict:
    """Tolerances: module docstring."""
    _close(live, shipped, (("min_separation_m", 1.5), ("min_obstacle_clearance_m", 1.5),
                           ("formation_error_final_rms_m", 0.3), ("time_to_formation_s", 15.0)), "offline")
    matched, off_traj = offline_from_live_start(mission, live_traj)
    _close(live, matched, (("min_separation_m", 0.5), ("min_obstacle_clearance_m", 0.5),
                           ("sim_duration_s", 3.0), ("heading_jitter_rad_s", 0.05),
                           ("formation_error_final_rms_m", 0.2), ("leader_goal_error_m", 0.2)), "matched offline")
    ts = np.arange(0.0, min(live_traj.t_s[-1], off_traj.t_s[-1]), 0.25)
    pl, sl = _resample(live_traj, ts)
    po, so = _resample(off_traj, ts)
    dev = np.linalg.norm(pl[:, :, :2] - po[:, :, :2], axis=2)
    plan = plan_from_mission(mission)
    rms = [metrics.formation_rms_series(p, plan.leader_index, plan.offsets_m, ~plan.is_leader) for p in (pl, po)]
    iu = np.triu_indices(plan.n, 1)
    sep = [np.linalg.norm(p[:, :, None, :] - p[:, None, :, :], axis=3)[:, iu[0], iu[1]].min(axis=1) for p in (pl, po)]
    final = np.linalg.norm(live_traj.pos_m[-1, :, :2] - off_traj.pos_m[-1, :, :2], axis=1)
    figures = {"mean_dev_m": round(float(dev.mean()), 3), "max_dev_m": round(float(dev.max()), 3),
               "final_dev_m": round(float(final.max()), 3), "speed_diff_m_s": round(float(np.abs(sl - so).mean()), 3),
               "formation_rms_diff_m": round(float(np.abs(rms[0] - rms[1]).max()), 3),
               "min_distance_diff_m": round(float(np.abs(sep[0] - sep[1]).max()), 3),
               "start_offset_m": round(float(np.linalg.norm(live_traj.pos_m[0, :, :2]
                                                            - np.array([v.position_m for v in mission.vehicles]),
                                                            axis=1).max()), 2),
               **_heading_figures(live_traj, off_traj, ts), **_obstacle_figures(pl, po, plan),
               **{f"{k}_live_matched_shipped": (round(live[k], 3), round(matched[k], 3), round(shipped[k], 3))
                  for k in ("min_separation_m", "time_to_formation_s", "formation_error_final_rms_m")}}
    assert figures["mean_dev_m"] <= 1.0 and figures["max_dev_m"] <= 3.0, figures
    assert figures["final_dev_m"] <= 1.0 and figures["speed_diff_m_s"] <= 0.3, figures
    assert figures["formation_rms_diff_m"] <= 0.3 and figures["min_distance_diff_m"] <= 1.0, figures
    assert figures["heading_mean_diff_rad"] <= 0.05 and figures["heading_p95_diff_rad"] <= 0.2, figures
    assert figures["heading_samples"] > 100, figures
    if plan.obstacle_radius_m.size:
        assert figures["obstacle_min_diff_m"] <= 1.0, figures
        assert figures["obstacle_pair_max_diff_m"] <= 2.0 and figures["obstacle_pair_mean_diff_m"] <= 0.5, figures
    return figures


def _homes_m(tlog_path, mission) -> list:
    """Each vehicle's home (HOME_POSITION in the tlog) in the mission frame, east/north m."""
    from pymavlink import mavutil

    from formation.frames import geodetic_to_enu

    homes = {}
    log = mavutil.mavlink_connection(str(tlog_path))
    while (m := log.recv_match(type="HOME_POSITION")) is not None:
        homes[m.get_srcSystem()] = (m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3)
    assert len(homes) == len(mission.vehicles)
    return [geodetic_to_enu(np.array([h]), mission.origin)[0, :2] for h in homes.values()]


def check_run(out, report, *, code=0):
    s = summary(out)
    assert s["exit_code"] == code and s["end_reason"] == "hold", s.get("error")
    assert report["collisions"] == 0 and report["min_separation_m"] >= 5.0
    assert s["collisions"] == 0 and s["min_separation_m"] >= 5.0
    assert s["leader_goal_error_m"] <= 2.0 and s["formation_error_final_rms_m"] <= 1.0
    if s.get("min_obstacle_clearance_m") is not None:
        assert report["min_obstacle_clearance_m"] >= 5.0 - 0.5  # the sim counts the UAV centre; same rule
    return s


# homes / EKF origins 125-250 m from the spawn points, 50-500 m apart (seeds checked: 141-428 m, 175-332 m);
# the shipped static scene with a common home is flown by test_live_bundled (the newcomer's command)
@pytest.mark.parametrize("scene,personality,sim_args", [
    ("static", "ardupilot", ["--home-spread-m", "250", "--seed", "0"]),
    ("static", "px4", ["--home-spread-m", "250", "--seed", "4"]),
    ("dynamic", "ardupilot", ["--shared-port", "0"]),  # all eight vehicles behind one UDP port
    ("dynamic", "px4", []),
])
def test_shipped_missions_fly_over_mavlink(scene, personality, sim_args, tmp_path, tmp_path_factory):
    path = MISSIONS / f"{scene}.yaml"
    sim = Sim(path, tmp_path / "report.json", "--personality", personality, *sim_args)
    try:
        figures = ["--no-figures"] if (scene, personality) != ("static", "ardupilot") else []
        proc = companion(path, tmp_path / "run", *sim.connects(), *figures)
    finally:
        report = sim.stop()
    assert proc.returncode == 0, proc.stderr[-2000:]
    s = check_run(tmp_path / "run", report)
    assert set(s["autopilots"].values()) == {"ArduPilot" if personality == "ardupilot" else "PX4"}
    if "--shared-port" in sim_args:
        assert len(set(s["connections"].values())) == 1
    if "--home-spread-m" in sim_args:  # different homes fly the mission as well as a common one
        homes = _homes_m(tmp_path / "run" / "telemetry.tlog", load_mission(path))
        gaps = [np.linalg.norm(a - b) for i, a in enumerate(homes) for b in homes[i + 1:]]
        assert min(gaps) >= 50.0 and max(gaps) <= 500.0, gaps
    off = offline(path, tmp_path_factory)
    cmp = compare_with_offline(s, read_trajectory(tmp_path / "run" / "trajectory.csv"), off, load_mission(path))
    print(scene, personality, cmp, {k: s[k] for k in ("min_separation_m", "time_to_formation_s")})
    assert (tmp_path / "run" / "telemetry.tlog").stat().st_size > 10000
    if not figures:
        assert len(list((tmp_path / "run" / "figures").glob("*.png"))) >= 4


@pytest.mark.parametrize("personality", ["ardupilot", "px4"])
def test_ground_start_arms_takes_off_flies_and_lands(personality, tmp_path):
    from live_procs import small_mission

    path = small_mission(tmp_path / "m.yaml")
    sim = Sim(path, tmp_path / "report.json", "--personality", personality)
    try:
        proc = companion(path, tmp_path / "run", *sim.connects(), "--no-figures")
    finally:
        report = sim.stop()
    assert proc.returncode == 0, proc.stderr[-2000:]
    check_run(tmp_path / "run", report)
    for name, v in report["per_vehicle"].items():
        assert not v["armed"] and not v["flying"], (name, v)
    events = (tmp_path / "run" / "events.log").read_text()
    assert "take-off" in events or "climbing" in events

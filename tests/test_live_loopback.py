"""Loopback integration: sim_bridge and companion as separate processes on 127.0.0.1.

Two kinds of flight, each judged by the simulator's own report (the true state):

1. The shipped scenes on the realistic simulator (sim-bridge's default: each personality's
   velocity loop and estimator). The law keeps the safety distance s widened by 3 sigma of
   the accuracy each vehicle reports (GPS_RAW_INT h_acc, which the simulator gives as its own
   errors' RMS), so the TRUE distances are asserted against s itself; the companion's own
   summary must agree with the simulator within what the estimator can hide
   (``separation_margin_m``, ``clearance_margin_m`` in live_procs: 3 sigma of the reported
   error; 2 cm on ArduPilot, 2.1 m between two PX4 vehicles, 1.5 m from an obstacle), and its
   end state is bounded by the hold rule (``hold_bounds``).

2. The plumbing: the same law over MAVLink and offline, on the ideal vehicle model (the
   controller's own, exact reports), the offline run started from the live run's first
   sample. What differs between them, and the bounds derived from it:
   - sample age: the law acts on a GLOBAL_POSITION_INT up to one stream period old (asked
     at the control period dt = 0.05 s) at a tick that fires up to one tick interval late
     (the tick phase; on a loaded machine the companion also skips ticks, so the longest
     interval between two of its ticks is read from trajectory.csv): a delay
     tau <= dt + longest tick interval (0.1 s when no tick is skipped), so every position
     within v_max tau of the offline one at the same time (0.8 m at 8 m/s);
   - GLOBAL_POSITION_INT resolution: 1e-7 deg (1.1 cm north, 0.75 cm east here), 1 cm/s,
     1 mm: two orders below that, folded into it;
   - path-level figures follow from the measured largest deviation d (positions) and dv
     (speeds): a minimum separation differs by at most 2 d (both vehicles of the pair),
     an obstacle clearance by d;
   - the hold's end: a run ends once the hold rule (formation/hold.py, filtered positions
     and speeds against thresholds) has held for hold_s. The filter is linear, so the live
     run's filtered state is within d (dv) of the offline one's: its condition holds
     wherever the offline condition with thresholds tightened by d (a follower's slot by
     2 d: its own and its leader's deviation; speeds by dv) holds, and only where the
     offline condition with thresholds widened by the same holds. So the live end lies
     between the ends of the offline run judged with widened and with tightened
     thresholds, give or take one tick interval (the live rule is judged at its ticks).
     At their ends both runs satisfy the hold rule, so their end states are each within
     live_procs.hold_bounds of the goal and the slots.
   That holds where the path is a continuous function of the state. It is not through the
   dynamic scene's crossing: two groups meeting head on pass each other on one side or the
   other, and which is decided by centimetres (the avoidance amplifies small timing
   differences). So the dynamic scene is compared only up to the first time two UAVs of
   different groups come within apf.blend_uav_start_m (where the avoidance starts to act);
   after that both runs are held to the safety-level checks (collisions 0, the minimum
   separation >= s in both, both held at their goals) rather than to "equal within x".
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from companion.live.autopilots import ARDUPILOT
from companion.mission_file import load_mission
from companion.offline import run_offline
from companion.rundir import read_trajectory
from formation import hold, metrics
from formation.plan import plan_from_mission
from live_procs import (
    MISSIONS,
    Sim,
    clearance_margin_m,
    companion,
    hold_bounds,
    separation_margin_m,
    small_mission,
    summary,
)
from sim_bridge.navigation import NAV_DEFAULTS, horizontal_accuracy_m

# The shipped scenes (4 and 8 vehicles, 100-110 s) at 3x, not the loopback tests' 5x: at 5x
# with the other core busy, the dynamic scene's simulator fell 22 s behind its clock (4.2x)
# and the companion skipped 308 of its ticks, so the law's promise (a tick every dt) no longer
# held. 3x asks 40 % less CPU per wall second; PX4's COM_OF_LOSS_T (1 s) is then 0.33 s of wall.
SCENE_SPEEDUP = 3

pytestmark = pytest.mark.integration

HOLD_MORE_S = 40.0  # the offline run's extension past its own hold (the tightened rule ends later)
# The companion's figures come from its ticks' samples, the simulator's from its 50 Hz physics. Two terms:
# - the minimum sampled at 20 Hz: at a closest approach the distance is stationary (relative velocity
#   normal to the line), so the sampled minimum exceeds the true one by v_rel^2 dt^2 / (8 d)
#   <= 16^2 0.05^2 / (8 x 2.9) = 0.03 m;
# - skew: a tick takes each vehicle's newest sample, and two vehicles' samples are up to one report period
#   (0.05 s at 20 Hz) apart, so two mates flying in formation at the 3 m/s cruise speed, one behind the
#   other, are seen up to 3 x 0.05 = 0.15 m closer or farther apart than they are at any one instant.
# 0.2 m covers their sum (0.18 m).
SAMPLING_M = 0.2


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
            vs.append(
                replace(
                    v,
                    position_m=(float(pos0[i, 0]), float(pos0[i, 1])),
                    velocity_m_s=(float(vel0[i, 0]), float(vel0[i, 1])),
                )
            )
        groups.append(replace(g, vehicles=tuple(vs)))
    # flown HOLD_MORE_S past its own end (hold_s does not enter the law), so its hold rule can be
    # judged with tightened thresholds too; the figures are those of the run up to its own end
    # as the companion flies the simulator's personality, ArduPilot: velocity alone, planned for with its lag
    result = run_offline(
        replace(mission, groups=tuple(groups), hold_s=mission.hold_s + HOLD_MORE_S),
        accel_ff="off",
        velocity_lag_s=ARDUPILOT.velocity_lag_s,
    )
    t = result.trajectory
    end = hold_end_s(mission, result.plan, t)
    k = int(np.searchsorted(t.t_s, end, side="right")) if np.isfinite(end) else len(t.t_s)
    s = metrics.summarise(
        result.plan, t.t_s[:k], t.pos_m[:k], t.vel_m_s[:k], t.cmd_vel_m_s[:k], scene=mission.scene, wall_s=0.0
    )
    return {**s, "end_reason": "hold" if np.isfinite(end) else "duration"}, t


def hold_end_s(mission, plan, traj, widen_m: float = 0.0, widen_m_s: float = 0.0) -> float:
    """When the hold rule (formation/hold.py) ends a run flying ``traj``, with its position
    thresholds widened by ``widen_m`` (a follower's slot by twice that) and its speed
    threshold by ``widen_m_s`` (negative: tightened); inf if it never does."""
    h = replace(
        mission.hold,
        formation_tolerance_m=mission.hold.formation_tolerance_m + 2.0 * widen_m,
        speed_m_s=mission.hold.speed_m_s + widen_m_s,
    )
    goal_m = mission.leader.goal_tolerance_m + widen_m
    if min(h.formation_tolerance_m, h.speed_m_s, goal_m) <= 0.0:
        return float("inf")
    tracker, flown = hold.HoldTracker(), np.ones(plan.n, dtype=bool)
    for k, t_s in enumerate(traj.t_s):
        tracker = hold.update(tracker, plan, h, goal_m, float(t_s), traj.pos_m[k], traj.vel_m_s[k], flown)
        if tracker.held(float(t_s), mission.hold_s):
            return float(t_s)
    return float("inf")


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


def check_safety(s: dict, report: dict, mission) -> None:
    """Ground truth: no collision; the true distances >= s, since the law widens s by 3 sigma
    of the accuracy each vehicle reports (the simulator reports its own errors' RMS: the pair
    margin is the same separation_margin_m); and the companion's own figures agreeing with the
    simulator's within that margin, the most a pair's reports can be off."""
    sd = mission.safety_distance_m
    # the law's promise presumes its tick every dt: a companion starved of CPU skips ticks (counted)
    health = {"skipped_ticks": s.get("skipped_ticks"), "sim_max_lag_s": report.get("max_lag_s")}
    assert report["collisions"] == 0 and s["collisions"] == 0, (report["collision_events"], health)
    sep_margin = separation_margin_m(report)
    assert report["min_separation_m"] >= sd, (report["min_separation_m"], sep_margin, health)
    assert abs(s["min_separation_m"] - report["min_separation_m"]) <= sep_margin + SAMPLING_M, (
        s["min_separation_m"],
        report["min_separation_m"],
    )
    if mission.obstacles:
        margin = clearance_margin_m(report)
        true_m, seen_m = report["min_obstacle_clearance_m"], s["min_obstacle_clearance_m"]
        assert true_m >= sd, (true_m, margin)
        assert abs(seen_m - true_m) <= margin + SAMPLING_M, (seen_m, true_m)


def check_held(s: dict, report: dict, mission) -> None:
    """Held at the goal (exit 0), the end state within what the hold rule implies."""
    assert s["exit_code"] == 0 and s["end_reason"] == "hold" and s["released"] == {}, s.get("error")
    bounds = hold_bounds(mission, report)
    for key, bound in bounds.items():
        assert s[key] <= bound, (key, s[key], bound)


# homes / EKF origins 125-250 m from the spawn points, 50-500 m apart (seeds checked: 141-428 m, 175-332 m)
@pytest.mark.parametrize(
    "scene,personality,sim_args",
    [
        ("static", "ardupilot", []),
        ("static", "px4", ["--home-spread-m", "250", "--seed", "4"]),
        ("dynamic", "ardupilot", []),
        ("dynamic", "px4", ["--seed", "1"]),
    ],
)
def test_shipped_scene_holds_on_the_realistic_autopilot_model_within_the_safety_distance(
    scene, personality, sim_args, tmp_path
):
    path = MISSIONS / f"{scene}.yaml"
    mission = load_mission(path)
    sim = Sim(path, tmp_path / "report.json", "--personality", personality, *sim_args, speedup=SCENE_SPEEDUP)
    try:
        figures = [] if (scene, personality) == ("static", "ardupilot") else ["--no-figures"]
        proc = companion(path, tmp_path / "run", *sim.companion_args(), *figures)
    finally:
        report = sim.stop()
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert report["model"]["vehicle_model"] == personality  # the realistic model, not the controller's own
    s = summary(tmp_path / "run")
    check_held(s, report, mission)
    check_safety(s, report, mission)
    assert set(s["autopilots"].values()) == {"ArduPilot" if personality == "ardupilot" else "PX4"}
    # the accuracy the law widened its margins by: the personality's error RMS, in GPS_RAW_INT's whole mm
    accuracy_m = round(horizontal_accuracy_m(NAV_DEFAULTS[personality]) * 1000) / 1000
    assert set(s["horizontal_accuracy_m"].values()) == {accuracy_m}, s["horizontal_accuracy_m"]
    assert all(v["armed"] and v["flying"] for v in report["per_vehicle"].values())  # end: hold, in the air
    if "--home-spread-m" in sim_args:  # different homes and EKF origins fly the mission as well as a common one
        homes = _homes_m(tmp_path / "run" / "telemetry.tlog", mission)
        gaps = [np.linalg.norm(a - b) for i, a in enumerate(homes) for b in homes[i + 1 :]]
        assert min(gaps) >= 50.0 and max(gaps) <= 500.0, gaps
    # a tlog of the whole flight: 20 Hz of positions from every vehicle for over a minute is > 1 MB
    assert (tmp_path / "run" / "telemetry.tlog").stat().st_size > 10000
    if not figures:
        assert len(list((tmp_path / "run" / "figures").glob("*.png"))) >= 4


def _resample(traj, values, ts):
    """(T, N, 3) ``values`` of ``traj`` at the times ``ts``."""
    return np.stack(
        [np.stack([np.interp(ts, traj.t_s, values[:, i, k]) for k in range(3)], -1) for i in range(traj.n)], 1
    )


def _first_interaction_s(plan, traj, distance_m: float) -> float:
    """First time two UAVs of different groups are within ``distance_m`` (inf if never)."""
    i, j = metrics.pair_indices(plan.n)
    other = plan.group_index[i] != plan.group_index[j]
    if not other.any():
        return float("inf")
    d = metrics.pair_distance_series(traj.pos_m, i[other], j[other])
    close = np.nonzero((d < distance_m).any(axis=1))[0]
    return float(traj.t_s[close[0]]) if close.size else float("inf")


@pytest.mark.parametrize(
    "scene,sim_args",
    [
        ("static", ["--home-spread-m", "250", "--seed", "0"]),  # frames: every vehicle with its own home and origin
        ("dynamic", ["--shared-port", "0", "--pack-bytes", "1400"]),  # all eight behind one port, packed
    ],
)
def test_live_flight_is_the_offline_law_from_its_first_sample(scene, sim_args, tmp_path):
    """Tolerances: the module docstring (tau = dt of sample age + the longest tick interval)."""
    path = MISSIONS / f"{scene}.yaml"
    mission = load_mission(path)
    sim = Sim(path, tmp_path / "report.json", *sim_args, model="ideal", speedup=SCENE_SPEEDUP)
    try:
        proc = companion(path, tmp_path / "run", *sim.companion_args(), "--no-figures")
    finally:
        report = sim.stop()
    assert proc.returncode == 0, proc.stderr[-2000:]
    s = summary(tmp_path / "run")
    if "--shared-port" in sim_args:
        assert len(set(s["connections"].values())) == 1
        # both ways a tick's eight messages share datagrams (the simulator's telemetry, the companion's
        # setpoints to the one port); a wake-up's lone reply (an ack) is a datagram of one, hence 2, not 8
        counters = report["counters"]
        assert counters["datagrams_out"] * 2 <= counters["messages_out"], counters
        assert counters["datagrams_in"] * 2 <= counters["messages_in"], counters
    if "--home-spread-m" in sim_args:
        homes = _homes_m(tmp_path / "run" / "telemetry.tlog", mission)
        assert min(np.linalg.norm(a - b) for i, a in enumerate(homes) for b in homes[i + 1 :]) >= 50.0
    live_traj = read_trajectory(tmp_path / "run" / "trajectory.csv")
    off, off_traj = offline_from_live_start(mission, live_traj)
    check_held(s, report, mission)
    check_safety(s, report, mission)
    assert off["end_reason"] == "hold" and off["collisions"] == 0, off
    assert off["min_separation_m"] >= mission.safety_distance_m, off
    dt, plan = mission.time_step_s, plan_from_mission(mission)
    tick_s = float(np.diff(live_traj.t_s).max())  # the longest interval between two live ticks
    tau = dt + tick_s
    t_interact = min(_first_interaction_s(plan, t, mission.apf.blend_uav_start_m) for t in (live_traj, off_traj))
    ts = np.arange(0.0, min(live_traj.t_s[-1], t_interact), dt)
    pos_l, pos_o = _resample(live_traj, live_traj.pos_m, ts), _resample(off_traj, off_traj.pos_m, ts)
    vel_l, vel_o = _resample(live_traj, live_traj.vel_m_s, ts), _resample(off_traj, off_traj.vel_m_s, ts)
    dev_t_m = np.linalg.norm(pos_l[:, :, :2] - pos_o[:, :, :2], axis=2).max(axis=1)
    dev_t_m_s = np.linalg.norm(vel_l - vel_o, axis=2).max(axis=1)
    dev_m, dev_m_s = float(dev_t_m.max()), float(dev_t_m_s.max())
    figures = {
        "compared_until_s": round(float(ts[-1]), 1),
        "tau_s": round(tau, 3),
        "max_dev_m": round(dev_m, 3),
        "max_dev_m_s": round(dev_m_s, 3),
        "end_live_off_s": (s["sim_duration_s"], off["sim_duration_s"]),
        "min_sep_live_off_m": (round(s["min_separation_m"], 3), round(off["min_separation_m"], 3)),
    }
    assert dev_m <= mission.limits.max_speed_m_s * tau, figures
    if np.isinf(t_interact):  # the whole flight is a continuous function of the start: path-level figures
        assert abs(s["min_separation_m"] - off["min_separation_m"]) <= 2 * dev_m + SAMPLING_M, figures
        if mission.obstacles:
            assert abs(s["min_obstacle_clearance_m"] - off["min_obstacle_clearance_m"]) <= dev_m + SAMPLING_M, figures
        # The hold is decided on the filtered state of its last stretch: a deviation older than 5 filter
        # time constants before the hold began weighs less than e^-5 in it. So the deviations that move
        # the end are those since then (plus e^-5 of the flight's largest), rounded up to the resolution
        # of GLOBAL_POSITION_INT (1 cm, 1 cm/s); the stretch starts from the earliest possible end.
        early = hold_end_s(mission, plan, off_traj, dev_m + 0.01, dev_m_s + 0.01)
        recent = ts >= early - mission.hold_s - 5.0 * mission.hold.filter_s
        d = float(dev_t_m[recent].max(initial=0.0)) + np.exp(-5.0) * dev_m + 0.01
        dv = float(dev_t_m_s[recent].max(initial=0.0)) + np.exp(-5.0) * dev_m_s + 0.01
        early, late = hold_end_s(mission, plan, off_traj, d, dv), hold_end_s(mission, plan, off_traj, -d, -dv)
        figures["end_window_s"], figures["end_dev_m_m_s"] = (early, late), (round(d, 3), round(dv, 3))
        # Tightened by deviations below the thresholds, the rule is met too: the window is closed. Beside busy
        # cores a tick comes late (tau ~0.1 s), and in the braking at up to a_max = 3 m/s^2 that is ~0.3 m/s of
        # speed deviation, as much as hold.speed_m_s: no tightened threshold is left and the window stays open
        # above (the lower end still binds).
        h = mission.hold
        tight = (h.speed_m_s - dv, h.formation_tolerance_m - 2.0 * d, mission.leader.goal_tolerance_m - d)
        if min(tight) > 0.0:  # hold_end_s's thresholds tightened: all still positive
            assert np.isfinite(late), figures
        assert early - tick_s <= s["sim_duration_s"] <= late + tick_s, figures
    else:  # through the crossing: safety-level checks only (module docstring)
        assert ts[-1] >= 20.0, figures  # the compared stretch is a real part of the flight


@pytest.mark.parametrize("personality", ["ardupilot", "px4"])
def test_ground_start_arms_takes_off_flies_and_lands(personality, tmp_path):
    path = small_mission(tmp_path / "m.yaml")
    mission = load_mission(path)
    sim = Sim(path, tmp_path / "report.json", "--personality", personality)
    try:
        proc = companion(path, tmp_path / "run", *sim.companion_args(), "--no-figures")
    finally:
        report = sim.stop()
    assert proc.returncode == 0, proc.stderr[-2000:]
    s = summary(tmp_path / "run")
    check_held(s, report, mission)
    check_safety(s, report, mission)
    for name, v in report["per_vehicle"].items():
        assert not v["armed"] and not v["flying"], (name, v)
    events = (tmp_path / "run" / "events.log").read_text()
    assert "take-off" in events or "climbing" in events

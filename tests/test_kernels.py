"""The law's kernels (formation.kernels) as a flight calls them: the pairs against a brute
force over all pairs, the offline flight's compiled loop against the Python loop, what a
flight compiles, the kernel plan and the kernels' on-disk cache.

The law is written once, in the kernels; tests/test_kernel_twin.py runs the same functions
as plain Python against their compiled code, and the paper's equations are checked against
an independent oracle (tests/paper_oracle.py) in tests/test_potential.py and
tests/test_consensus.py.
"""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from companion.mission_file import load_mission
from companion.offline import formation_controller, initial_airborne_state, run_offline
from formation import kernels, warmup
from formation.control import control_step, initial_state, kernel_plan, reach
from formation.kernels import step as law
from formation.kernels.field import eq18_sigma
from formation.mission import parse_mission
from formation.pairs import MATE, OBSTACLE, OTHER_UAV
from formation.plan import plan_from_mission
from formation.vehicle_model import step

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed")

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


def _start(mission):
    pos = np.array([[*v.position_m, 10.0] for v in mission.vehicles])
    vel = np.array([[*v.velocity_m_s, 0.0] for v in mission.vehicles])
    return pos, vel


def _crowd(n: int, seed: int):
    """n UAVs in groups of eight scattered at random over a square with obstacles (about
    144 m^2 a UAV: every UAV has pairs within the field's reach, some closer than the
    safety distance or inside an obstacle), their goals on a lattice east of it. The
    mission's own starts are a 12 m lattice (validation wants them apart); the scattered
    positions are what the control step is given."""
    rng = np.random.default_rng(seed)
    cols = int(np.ceil(np.sqrt(n)))
    side = 12.0 * cols
    lattice = 12.0 * np.column_stack([np.arange(n) % cols, np.arange(n) // cols])
    groups = [
        {
            "name": f"g{g}",
            "goal_m": [side + 50.0 + 40.0 * (g % 8), 40.0 * (g // 8)],  # 40 m apart, beyond the obstacles
            "altitude_m": 10,
            "vehicles": [
                {
                    "name": f"u{i}",
                    "role": "leader" if i == 8 * g else "follower",
                    "position_m": lattice[i].tolist(),
                    "offset_m": [0, 0] if i == 8 * g else [-8.0 * ((i - 8 * g) % 3), -8.0 * ((i - 8 * g) // 3)],
                }
                for i in range(8 * g, min(8 * g + 8, n))
            ],
        }
        for g in range((n + 7) // 8)
    ]
    # radius 2 at lattice cell centres: 6.5 m from the nearest lattice start
    cells = rng.choice(cols * cols, max(1, n // 100), replace=False)
    obstacles = [{"center_m": [12.0 * (c % cols) + 6, 12.0 * (c // cols) + 6], "radius_m": 2} for c in cells]
    mission = parse_mission({"scene": f"crowd-{n}", "groups": groups, "obstacles": obstacles})
    pos = np.column_stack([rng.uniform(0, side, (n, 2)), rng.uniform(8, 12, n)])
    return mission, pos, rng.normal(0, 2, (n, 3))


def _brute_force_pairs(plan, pos2, present):
    """Every (uav, other, kind) within reach by distances over all pairs, sorted: the
    obstacles within their reach of a known UAV, and the ordered pairs of known UAVs within
    the UAVs' reach."""
    reach_obstacle, reach_uav = reach(plan)
    known = np.flatnonzero(present)
    d_ob = np.linalg.norm(pos2[known, None] - plan.obstacle_center_m[None], axis=-1)
    oi, oj = np.nonzero(d_ob < reach_obstacle[None])
    d_uav = np.linalg.norm(pos2[known, None] - pos2[None, known], axis=-1)
    ui, uj = np.nonzero((d_uav < reach_uav) & ~np.eye(len(known), dtype=bool))
    ui, uj = known[ui], known[uj]
    kind = np.where(plan.group_index[ui] == plan.group_index[uj], MATE, OTHER_UAV)
    rows = np.concatenate(
        [np.column_stack([known[oi], oj, np.full(len(oi), OBSTACLE)]), np.column_stack([ui, uj, kind])]
    )
    return rows[np.lexsort((rows[:, 2], rows[:, 1], rows[:, 0]))]


@pytest.mark.parametrize("layout", ["crowd", "clusters and outliers"])
def test_the_grids_pairs_are_every_pair_within_reach(layout):
    """The grid finds exactly the pairs a brute force over all pairs finds, of the right kind,
    with the body's radius and eq 18's sigma as a clearance scale, also for UAVs stacked on
    one point and UAVs kilometres apart (a grid of many empty cells). A pair at exactly the
    reach is measure-zero with random positions; 1e-12 allows a last-bit difference of the
    square roots compiled apart from numpy's."""
    mission, pos, vel = _crowd(1000, 4)
    pos2 = pos[:, :2].copy()
    if layout != "crowd":
        pos2[:100] = pos2[0]  # a hundred UAVs on one point
        pos2[100:110] += np.array([5000.0, -3000.0])
        pos2[110:200] = pos2[110:200] * 1e-3  # crammed into a square of 0.4 m
    present = np.ones(len(pos2), dtype=bool)
    present[::97] = False  # unknown positions take no part
    plan = plan_from_mission(mission)
    found = law.find_pairs(kernel_plan(plan), pos2, present, np.zeros_like(pos2))  # at rest: none parked
    order = np.lexsort((found.kind, found.other, found.uav))
    rows = np.column_stack([found.uav, found.other, found.kind])[order]
    want = _brute_force_pairs(plan, pos2, present)
    assert len(want) > 10_000
    np.testing.assert_array_equal(rows, want)
    obstacle = found.kind[order] == OBSTACLE
    radius = np.where(obstacle, plan.obstacle_radius_m[rows[:, 1] * obstacle], plan.uav_radius_m)
    np.testing.assert_allclose(found.radius_m[order], radius, rtol=1e-12, atol=0)
    apf = plan.apf
    short = found.short[order]  # another group's UAV seen towards the mates' range (_pairs' short share)
    scale = np.choose(rows[:, 2], [apf.sigma_obstacle_m, apf.sigma_uav_m, apf.sigma_mate_m])
    scale = np.where(rows[:, 2] == OTHER_UAV, apf.sigma_uav_m + short * (apf.sigma_mate_m - apf.sigma_uav_m), scale)
    assert ((short >= 0) & (short <= 1)).all() and (short[rows[:, 2] != OTHER_UAV] == 0).all()
    sigma = np.sqrt(scale**2 + 2.0 * radius * scale)  # eq 18's sigma at clearance scale c: sqrt(c^2 + 2 r c)
    np.testing.assert_allclose(found.sigma_m[order], sigma, rtol=1e-12, atol=0)
    assert eq18_sigma(apf.sigma_mate_m, plan.uav_radius_m) == pytest.approx(sigma[rows[:, 2] == MATE][0])


@pytest.mark.parametrize(
    "family, seed",
    [("beside", 815061437), ("gap", 457365256)],  # a group parked beside another; a head-on gap
)
def test_other_groups_are_seen_at_short_range_where_they_park_or_meet_among_obstacles(family, seed):
    """The short-range share (formation.kernels.step._pairs) acts in two of the sweep's hard
    cases: some pair of UAVs of two groups is seen at more than half the mates' short range
    on the way (groups parked at their slots, groups meeting among obstacles)."""
    from formation.families import generate

    mission = parse_mission(generate(family, seed))
    plan = plan_from_mission(mission)
    tick = kernel_plan(plan)
    pos, vel = _start(mission)
    state = initial_state(vel)
    seen = 0.0
    for _ in range(int(80 / mission.time_step_s)):
        cmd, state = control_step(plan, pos, vel, state, mission.time_step_s)
        pairs = law.find_pairs(tick, pos[:, :2], np.ones(plan.n, dtype=bool), vel[:, :2])
        seen = max(seen, float(pairs.short[pairs.kind == OTHER_UAV].max(initial=0.0)))
        pos, vel = step(pos, vel, cmd.vel_m_s, cmd.acc_m_s2, mission.time_step_s, plan.limits)
    assert seen > 0.5, seen


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy's, on the infinite inputs
@pytest.mark.parametrize("method", ["improved", "classic", "paper"])
def test_non_finite_inputs_give_finite_commands_and_unknown_vehicles_brake(method):
    """Leaders that fly their own mission (read, not steered), vehicles reported inactive,
    with a NaN or infinite velocity, and a state with NaN references, infinite commands and
    a NaN in the smoothed potential: every command is finite and within one tick's
    acceleration of its last, and a vehicle whose state is unknown is braked."""
    mission = load_mission(MISSIONS / "dynamic.yaml")
    own = replace(mission.groups[0], leader="autopilot")
    mission = replace(mission, groups=(own, *mission.groups[1:]))
    plan = plan_from_mission(mission, method)
    pos, vel = _start(mission)
    dt = mission.time_step_s
    state = initial_state(vel)
    for _ in range(30):  # into the flight, so the state is not the initial one
        cmd, state = control_step(plan, pos, vel, state, dt)
        pos, vel = step(pos, vel, cmd.vel_m_s, cmd.acc_m_s2, dt, plan.limits)
    vel[1] = [np.nan, 0.0, 0.0]
    vel[2] = [np.inf, 0.0, 0.0]
    ref, last = state.ref_vel_m_s.copy(), state.cmd_vel_m_s.copy()
    ref[3], last[4] = np.nan, [np.inf, -np.inf, np.nan]
    smoothed = None if state.smoothed is None else state.smoothed.copy()
    if smoothed is not None:
        smoothed[5, 7] = np.nan  # not finite: the next smoothed potential starts afresh
    state = replace(state, ref_vel_m_s=ref, cmd_vel_m_s=last, smoothed=smoothed)
    active = np.random.default_rng(5).random(plan.n) > 0.25
    cmd, nxt = control_step(plan, pos, vel, state, dt, active)
    assert cmd.valid.all()
    assert np.isfinite(cmd.vel_m_s).all() and np.isfinite(cmd.acc_m_s2).all()
    assert np.isfinite(nxt.ref_vel_m_s).all() and np.isfinite(nxt.cmd_vel_m_s).all()
    assert nxt.smoothed is None or np.isfinite(nxt.smoothed).all()
    # the step from the last command (NaN and infinities taken as 0, then limited) is one tick's acceleration
    lim = plan.limits
    assert (np.linalg.norm(cmd.acc_m_s2, axis=1) <= lim.max_accel_m_s2 * (1 + 1e-9)).all()
    unknown = ~active | ~np.isfinite(vel).all(axis=1)
    previous = np.nan_to_num(last[unknown], nan=0.0, posinf=0.0, neginf=0.0)
    prev_speed = np.linalg.norm(np.clip(previous, -lim.max_speed_m_s, lim.max_speed_m_s), axis=1)
    assert (np.linalg.norm(cmd.vel_m_s[unknown], axis=1) <= prev_speed + 1e-9).all()  # braking: never faster


@pytest.mark.parametrize("name", ["static", "dynamic"])
def test_compiled_offline_flight_is_the_python_loops(name):
    """The ideal model's compiled flight (formation.kernels.step.IdealFlight, run_offline's default)
    against the Python loop (a controller given: the same compiled control step a tick, the
    model of sim_bridge, formation.hold): the same end, at the same tick, on the same
    trajectory. Both do the same arithmetic on the same inputs in the same order, so the
    trajectories agree to the bit; 1e-9 m leaves room for a last-bit difference (a fused
    multiply-add) without hiding a wrong step (a substep of 8 m/s moves 0.13 m)."""
    mission = load_mission(MISSIONS / f"{name}.yaml")
    compiled = run_offline(mission)
    python = run_offline(mission, controller=formation_controller(initial_airborne_state(mission)[1]))
    assert compiled.end_reason == python.end_reason == "hold"
    a, b = compiled.trajectory, python.trajectory
    np.testing.assert_array_equal(a.t_s, b.t_s)
    for got, want in ((a.pos_m, b.pos_m), (a.vel_m_s, b.vel_m_s), (a.cmd_vel_m_s, b.cmd_vel_m_s)):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


def test_compiled_offline_flight_ends_at_the_duration_in_chunks(monkeypatch):
    """A flight that does not hold ends at duration_s on both loops, also when the compiled one
    runs in many calls (a spool buffer of a few ticks); a plan given with other limits than the
    mission's steers, the vehicles fly the mission's on both."""
    import companion.offline as offline

    mission = replace(load_mission(MISSIONS / "static.yaml"), duration_s=20.0)
    plan = replace(plan_from_mission(mission), limits=replace(mission.limits, max_speed_m_s=9.0, max_accel_m_s2=4.0))
    monkeypatch.setattr(offline, "SPOOL_BUFFER_BYTES", 8 * 37 * 7)  # 7 ticks a call
    compiled = run_offline(mission, plan=plan)
    python = run_offline(mission, plan=plan, controller=formation_controller(initial_airborne_state(mission)[1]))
    assert compiled.end_reason == python.end_reason == "duration"
    assert len(compiled.trajectory.t_s) == len(python.trajectory.t_s) == 401
    np.testing.assert_allclose(compiled.trajectory.pos_m, python.trajectory.pos_m, rtol=0, atol=1e-9)


def test_a_flight_compiles_nothing_after_the_import():
    """formation.warmup.prepare (a run calls it before it flies; importing compiles nothing)
    compiled (or loaded) every kernel with the argument types of a flight: neither the control
    step of a live tick nor an offline flight adds one."""
    from formation.kernels import step as compiled

    warmup.prepare()
    kernels_used = (compiled.control_tick, compiled._fly, compiled._pairs)
    before = [len(k.signatures) for k in kernels_used]
    mission = load_mission(MISSIONS / "static.yaml")
    plan = plan_from_mission(mission)
    pos, vel = _start(mission)
    command, state = control_step(plan, pos, vel, initial_state(vel), mission.time_step_s)
    control_step(plan, pos, vel, state, mission.time_step_s, np.ones(plan.n, dtype=bool))
    frozen = pos.copy()
    frozen.flags.writeable = False  # a read-only view (a mapped trajectory) is another numba type
    control_step(plan, frozen, np.asfortranarray(vel), state, mission.time_step_s)
    law.find_pairs(kernel_plan(plan), pos[:, :2], np.ones(plan.n, dtype=bool), vel[:, :2])
    run_offline(replace(mission, duration_s=1.0))
    assert [len(k.signatures) for k in kernels_used] == before
    # what the live loop calls besides the step, also on read-only and Fortran-ordered inputs (a second
    # signature would compile within a flight's tick: seconds in which the autopilots lose their setpoints)
    from formation import hold
    from formation.control import limited_step
    from formation.vehicle_model import clip_norm, limit_velocity

    every = {d.__name__: len(d.signatures) for d in kernels.dispatchers()}
    limited_step(plan, frozen, np.asfortranarray(vel), mission.time_step_s)
    tracker = hold.update(hold.HoldTracker(), plan, mission.hold, 1.0, 0.0, frozen, vel, np.ones(plan.n, dtype=bool))
    hold.update(tracker, plan, mission.hold, 1.0, 0.05, frozen, np.asfortranarray(vel), np.ones(plan.n, dtype=bool))
    clip_norm(frozen[:, :2], 3.0)
    limit_velocity(frozen, plan.limits)
    assert {d.__name__: len(d.signatures) for d in kernels.dispatchers()} == every


def test_the_kernel_plan_is_built_once_per_plan_and_the_step_leaves_it_unchanged():
    """A plan is converted for the kernels once (the live loop and the offline flight call
    the step every tick with the same plan); a plan made anew with other limits gets its
    own conversion; the step never writes into the cached arrays (a later tick would fly
    another plan)."""
    mission = load_mission(MISSIONS / "static.yaml")
    plan = plan_from_mission(mission)
    tick = kernel_plan(plan)
    before = [np.copy(f) if isinstance(f, np.ndarray) else f for f in tick]
    pos, vel = _start(mission)
    state = initial_state(vel)
    for _ in range(40):
        command, state = control_step(plan, pos, vel, state, mission.time_step_s)
        pos = pos + command.vel_m_s * mission.time_step_s
        vel = command.vel_m_s
    assert kernel_plan(plan) is tick
    for got, want in zip(tick, before):
        np.testing.assert_array_equal(got, want)
    faster = replace(plan, limits=replace(plan.limits, max_speed_m_s=plan.limits.max_speed_m_s + 1.0))
    assert kernel_plan(faster) is not tick
    assert kernel_plan(faster).max_speed == plan.limits.max_speed_m_s + 1.0


def test_the_kernels_cache_is_dropped_when_and_only_when_a_source_changed(monkeypatch, tmp_path):
    from formation import kernel_cache

    src, cache = tmp_path / "kernels", tmp_path / "kernels" / "__pycache__"
    cache.mkdir(parents=True)
    (src / "step.py").write_text("x = 1\n")
    monkeypatch.setattr(kernel_cache, "KERNELS", src)
    monkeypatch.setattr(kernel_cache, "cache_dir", lambda: cache)
    monkeypatch.setattr(kernel_cache, "CONSTANTS_FROM", ())
    (cache / "step.old-1.py311.nbi").write_text("")
    kernel_cache.drop_stale()  # no stamp yet: whatever is there was built from unknown sources
    assert not any(cache.glob("*.nbi")) and not kernel_cache.ready()
    (cache / "step.tick-1.py311.nbi").write_text("")  # what the import then compiles
    kernel_cache.drop_stale()
    assert kernel_cache.ready()
    (src / "step.py").write_text("x = 2\n")
    assert not kernel_cache.ready()
    kernel_cache.drop_stale()
    assert not any(cache.glob("*.nbi"))


@pytest.mark.parametrize("numba_cache_dir", [None, "numba-cache"])
def test_the_kernels_cache_is_looked_for_where_numba_puts_it(monkeypatch, tmp_path, numba_cache_dir):
    """The stale-cache guard and the compile notice look where numba caches a kernel: the
    package's __pycache__, or under NUMBA_CACHE_DIR when it is set (else a changed source
    would leave a stale cache there, unseen)."""
    from numba.core import caching, config

    from formation import kernel_cache
    from formation.kernels import step as compiled

    if numba_cache_dir is not None:
        monkeypatch.setattr(config, "CACHE_DIR", str(tmp_path / numba_cache_dir))
    where = Path(caching.FunctionCache(compiled.control_tick.py_func)._cache_path)
    assert kernel_cache.cache_dir() == where
    if numba_cache_dir is not None:
        assert tmp_path in where.parents

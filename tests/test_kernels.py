"""The compiled kernels (formation.kernels) against the numpy reference: the same commands.

Both paths are fed the same inputs (the compiled path's trajectory), so what is compared
is one step, not two trajectories that drift apart.

Tolerance: the kernels add the same terms, mostly in the same order; where they differ
(the repulsion's sums, the Laplacian's products, the keep-right tilt's sine taken as an
angle difference) the sampled potentials differ by a few units in the last place of
their magnitude (at most ~1e4: a 400 gain times a few overlapping Gaussians), about
1e-12. The heading's parabola refinement divides potential differences by a curvature
of order 0.1 or more (eq 7's attraction at a 2 m step alone gives 0.15), so a heading
moves by about 1e-11 rad and an 8 m/s command by about 1e-10 m/s; the runs here show
1e-14. TOL_M_S = 1e-9 m/s leaves a factor 10 over that bound and is still a billionth of
a metre per second: far below anything a vehicle could act on.
"""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from companion.offline import formation_controller, initial_airborne_state, run_offline
from formation import kernels
from formation.control import control_step, initial_state, kernel_plan
from formation.mission import load_mission, parse_mission
from formation.pairs import find_pairs
from formation.plan import plan_from_mission
from formation.vehicle_model import step
from random_scenes import random_mission

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed")

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
TOL_M_S = 1e-9
SMOOTHED_REL = 1e-12  # each sampled potential: its sums differ by a few ulp of their terms, with margin


def _compare(plan, pos, vel, ticks: int, dt_s: float, active=None, every: int = 1, initial=None) -> None:
    """Fly ``ticks`` ticks on the compiled path (from ``initial``, by default the vehicles'
    own velocities) and, every ``every``-th tick, check that the numpy reference gives the
    same command and next state from the same inputs."""
    state = initial_state(vel) if initial is None else initial
    for tick in range(ticks):
        new, new_next = control_step(plan, pos, vel, state, dt_s, active, compiled=True)
        if tick % every == 0:
            ref, ref_next = control_step(plan, pos, vel, state, dt_s, active, compiled=False)
            where = f"tick {tick}"
            np.testing.assert_array_equal(new.valid, ref.valid, err_msg=where)
            np.testing.assert_allclose(new.vel_m_s, ref.vel_m_s, rtol=0, atol=TOL_M_S, err_msg=where)
            np.testing.assert_allclose(new.acc_m_s2, ref.acc_m_s2, rtol=0, atol=TOL_M_S / dt_s, err_msg=where)
            np.testing.assert_allclose(new_next.ref_vel_m_s, ref_next.ref_vel_m_s, rtol=0, atol=TOL_M_S, err_msg=where)
            np.testing.assert_allclose(new_next.cmd_vel_m_s, ref_next.cmd_vel_m_s, rtol=0, atol=TOL_M_S, err_msg=where)
            if ref_next.smoothed is None:
                assert new_next.smoothed is None, where
            else:
                np.testing.assert_allclose(new_next.smoothed, ref_next.smoothed, rtol=SMOOTHED_REL, err_msg=where)
        state = new_next
        pos, vel = step(pos, vel, new.vel_m_s, new.acc_m_s2, dt_s, plan.limits)


def _start(mission):
    pos = np.array([[*v.position_m, 10.0] for v in mission.vehicles])
    vel = np.array([[*v.velocity_m_s, 0.0] for v in mission.vehicles])
    return pos, vel


@pytest.mark.parametrize("name, seconds", [("static", 45), ("dynamic", 45), ("swarm-100", 40)])
def test_compiled_matches_numpy_on_the_shipped_missions(name, seconds):
    """Through the obstacles (static), the head-on crossing (dynamic), the groups' first
    crossings (swarm-100): where the field, the blend and the safety filter act."""
    mission = load_mission(MISSIONS / f"{name}.yaml")
    pos, vel = _start(mission)
    ticks = round(seconds / mission.time_step_s)
    _compare(plan_from_mission(mission), pos, vel, ticks, mission.time_step_s, every=10)


@pytest.mark.parametrize("method", ["improved", "classic", "paper", "paper+filter", "improved-routes"])
def test_compiled_matches_numpy_for_every_apf_method(method):
    mission = load_mission(MISSIONS / "dynamic.yaml")
    pos, vel = _start(mission)
    _compare(plan_from_mission(mission, method), pos, vel, 40, mission.time_step_s)


@pytest.mark.parametrize("seed", range(6))
def test_compiled_matches_numpy_on_random_scenes(seed):
    mission = random_mission(seed)
    pos, vel = _start(mission)
    _compare(plan_from_mission(mission), pos, vel, 30, mission.time_step_s)


def test_compiled_matches_numpy_with_inactive_and_unknown_vehicles():
    mission = load_mission(MISSIONS / "swarm-100.yaml")
    pos, vel = _start(mission)
    rng = np.random.default_rng(3)
    active = rng.random(len(pos)) > 0.1
    pos[rng.choice(len(pos), 3, replace=False)] = np.nan  # no position: left out of every pair
    _compare(plan_from_mission(mission), pos, vel, 20, mission.time_step_s, active)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy's, on the infinite inputs
@pytest.mark.parametrize("method", ["improved", "classic", "paper"])
def test_compiled_matches_numpy_on_non_finite_inputs_and_leaders_flying_their_own_mission(method):
    """Leaders that fly their own mission (read, not steered), vehicles reported inactive,
    with a NaN or infinite velocity, and a state with NaN references, infinite commands and
    a NaN in the smoothed potential: every row the same on both paths (the command of a
    vehicle left unknown is a valid braking ramp from its last command)."""
    mission = load_mission(MISSIONS / "dynamic.yaml")
    own = replace(mission.groups[0], leader="autopilot")
    mission = replace(mission, groups=(own, *mission.groups[1:]))
    plan = plan_from_mission(mission, method)
    pos, vel = _start(mission)
    rng = np.random.default_rng(5)
    state = initial_state(vel)
    for _ in range(30):  # into the flight, so the state is not the initial one
        cmd, state = control_step(plan, pos, vel, state, mission.time_step_s, compiled=False)
        pos, vel = step(pos, vel, cmd.vel_m_s, cmd.acc_m_s2, mission.time_step_s, plan.limits)
    vel[1] = [np.nan, 0.0, 0.0]
    vel[2] = [np.inf, 0.0, 0.0]
    ref, last = state.ref_vel_m_s.copy(), state.cmd_vel_m_s.copy()
    ref[3], last[4] = np.nan, [np.inf, -np.inf, np.nan]
    smoothed = None if state.smoothed is None else state.smoothed.copy()
    if smoothed is not None:
        smoothed[5, 7] = np.nan  # not finite: the next smoothed potential starts afresh
    state = replace(state, ref_vel_m_s=ref, cmd_vel_m_s=last, smoothed=smoothed)
    active = rng.random(plan.n) > 0.25
    _compare(plan, pos, vel, 10, mission.time_step_s, active, initial=state)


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


@pytest.mark.parametrize("n, seed", [(50, 0), (300, 1), (1000, 2)])
def test_compiled_matches_numpy_on_random_crowds(n, seed):
    mission, pos, vel = _crowd(n, seed)
    _compare(plan_from_mission(mission), pos, vel, 8, mission.time_step_s)


def test_compiled_matches_numpy_with_an_odd_number_of_headings():
    """No half-circle symmetry to use: every pair is evaluated on its own."""
    mission = load_mission(MISSIONS / "dynamic.yaml")
    mission = replace(mission, apf=replace(mission.apf, headings=71))
    pos, vel = _start(mission)
    _compare(plan_from_mission(mission), pos, vel, 900, mission.time_step_s, every=20)  # through the crossing


def _pair_rows(pairs):
    """The pairs as rows sorted by (uav, other, kind): those, the radius, sigma and short share."""
    order = np.lexsort((pairs.kind, pairs.other, pairs.uav))
    ints = np.column_stack([pairs.uav, pairs.other, pairs.kind])[order]
    return ints, np.column_stack([pairs.radius_m, pairs.sigma_m, pairs.short])[order]


@pytest.mark.parametrize("layout", ["crowd", "clusters and outliers"])
def test_compiled_pairs_are_the_k_d_trees(layout):
    """The grid finds the k-d tree's pairs, with the same kind, radius, sigma and short-range
    share, also for UAVs stacked on one point and UAVs kilometres apart (a grid of many empty
    cells). The values are the same arithmetic on the same inputs; 1e-12 allows a last-bit
    difference of the square roots and smoothsteps compiled apart from numpy's."""
    mission, pos, vel = _crowd(1000, 4)
    pos2 = pos[:, :2].copy()
    if layout != "crowd":
        pos2[:100] = pos2[0]  # a hundred UAVs on one point
        pos2[100:110] += np.array([5000.0, -3000.0])
        pos2[110:200] = pos2[110:200] * 1e-3  # crammed into a square of 0.4 m
    present = np.ones(len(pos2), dtype=bool)
    present[::97] = False  # unknown positions take no part
    plan = plan_from_mission(mission)
    vel2 = vel[:, :2] * 0.2  # some slow enough to count as parked
    ref = find_pairs(plan, pos2, present, vel2)
    new = kernels.find_pairs(kernel_plan(plan), pos2, present, vel2)
    assert len(ref.uav) > 10_000
    (ref_ints, ref_values), (new_ints, new_values) = _pair_rows(ref), _pair_rows(new)
    np.testing.assert_array_equal(new_ints, ref_ints)
    np.testing.assert_allclose(new_values, ref_values, rtol=1e-12, atol=0)


def test_compiled_without_numba_is_an_error(monkeypatch):
    mission = load_mission(MISSIONS / "static.yaml")
    pos, vel = _start(mission)
    monkeypatch.setattr(kernels, "AVAILABLE", False)
    with pytest.raises(ValueError, match="compiled=True: numba did not import"):
        control_step(plan_from_mission(mission), pos, vel, initial_state(vel), 0.05, compiled=True)


@pytest.mark.parametrize(
    "family, seed",
    [("beside", 815061437), ("gap", 457365256)],  # a group parked beside another; a head-on gap
)
def test_compiled_matches_numpy_where_other_groups_are_seen_at_short_range(family, seed):
    """The short-range share (formation.pairs.short_range) on both paths: flown from the start
    of two of the sweep's hard cases through the stretch where it acts (groups parked at their
    slots, groups meeting among obstacles), every 10th tick compared."""
    from formation.families import generate
    from formation.pairs import OTHER_UAV

    mission = parse_mission(generate(family, seed))
    plan = plan_from_mission(mission)
    pos, vel = _start(mission)
    _compare(plan, pos, vel, int(80 / mission.time_step_s), mission.time_step_s, every=10)
    # it did act: some pair of UAVs of two groups was seen at short range on the way
    state = initial_state(vel)
    seen = 0.0
    for _ in range(int(80 / mission.time_step_s)):
        cmd, state = control_step(plan, pos, vel, state, mission.time_step_s, compiled=True)
        pairs = find_pairs(plan, pos[:, :2], np.ones(plan.n, dtype=bool), vel[:, :2])
        seen = max(seen, float(pairs.short[pairs.kind == OTHER_UAV].max(initial=0.0)))
        pos, vel = step(pos, vel, cmd.vel_m_s, cmd.acc_m_s2, mission.time_step_s, plan.limits)
    assert seen > 0.5, seen


@pytest.mark.parametrize("name", ["static", "dynamic"])
def test_compiled_offline_flight_is_the_python_loops(name):
    """The ideal model's compiled flight (formation.kernels.IdealFlight, run_offline's default)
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
    """formation.kernels.prepare (a run calls it before it flies; importing compiles nothing)
    compiled (or loaded) every kernel with the argument types of a flight: neither the control
    step of a live tick nor an offline flight adds one."""
    from formation.kernels import step as compiled

    kernels.prepare()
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
    kernels.find_pairs(kernel_plan(plan), pos[:, :2], np.ones(plan.n, dtype=bool), vel[:, :2])
    run_offline(replace(mission, duration_s=1.0))
    assert [len(k.signatures) for k in kernels_used] == before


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

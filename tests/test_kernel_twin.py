"""The kernels' interpreted twins (formation.kernels.base) and how a live run makes its
control law ready (companion.compile_law): the twin flown while another process compiles,
then the compiled kernels; without sockets."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from companion import compile_law
from companion.compile_law import BACKGROUND, COMPILE, LOAD, LawLoader, how
from companion.mission_file import load_mission
from formation import kernels, warmup
from formation.control import control_step, initial_state, kernel_plan
from formation.kernels import step
from formation.kernels.base import jit
from formation.plan import plan_from_mission
from formation.vehicle_model import step as model_step

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "missions"
# within the last bits: over the dynamic scene's 100 s up to 7e-15 m/s in a velocity, 1.4e-13 in an acceleration
# (a velocity's over dt), 1.4e-14 in a smoothed potential of about 100 (1 ulp); the static scene's bit for bit.
# x ** 2 (field._exponents) is libm's pow in the twin, x * x compiled: 1 ulp apart for 1 value in 1,200
TOL = 1e-12

needs_numba = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed")


def _tick_args(plan, pos, vel, state, dt_s):
    smoothed = state.smoothed
    return (
        kernel_plan(plan), np.ascontiguousarray(pos), np.ascontiguousarray(vel), np.ones(plan.n, dtype=bool),
        np.full(plan.n, 0.4),  # a position sigma: the margins' arithmetic is compared too
        np.ascontiguousarray(state.ref_vel_m_s), np.ascontiguousarray(state.cmd_vel_m_s),
        np.zeros((0, 0)) if smoothed is None else smoothed, smoothed is not None, float(dt_s),
    )  # fmt: skip


@needs_numba
def test_the_twin_gives_the_compiled_setpoints_through_the_dynamic_scenes_crossing():
    """The head-on crossing of the two groups (from 35 s: the field, the blend and the
    safety filter act), tick by tick from the same inputs: setpoints, validity and the next
    state (command, reference, smoothed potential) agree."""
    mission = load_mission(MISSIONS / "dynamic.yaml")
    plan, dt = plan_from_mission(mission), mission.time_step_s
    pos = np.array([[*v.position_m, 10.0] for v in mission.vehicles])
    vel = np.array([[*v.velocity_m_s, 0.0] for v in mission.vehicles])
    state = initial_state(vel)
    interpreted = kernels.twin(step.control_tick)
    compared = 0
    for tick in range(round(45.0 / dt)):
        command, following = control_step(plan, pos, vel, state, dt)
        if tick >= round(35.0 / dt):
            args = _tick_args(plan, pos, vel, state, dt)
            for got, want in zip(interpreted(*args), step.control_tick(*args)):
                np.testing.assert_allclose(got, want, rtol=0, atol=TOL, err_msg=f"tick {tick}")
            compared += 1
        state = following
        pos, vel = model_step(pos, vel, command.vel_m_s, command.acc_m_s2, dt, plan.limits)
    assert compared == 200


_TWIN_ONLY = """
import json, sys
import numpy as np
from companion.mission_file import load_mission
from formation import kernels
from formation.control import control_step, initial_state
from formation.kernels import step
from formation.plan import plan_from_mission

mission = load_mission(sys.argv[1])
kernels.interpret(True)
plan = plan_from_mission(mission)  # its routes' graph too (formation.kernels.geometry.corner_graph)
pos = np.array([[*v.position_m, 10.0] for v in mission.vehicles])
vel = np.array([[*v.velocity_m_s, 0.0] for v in mission.vehicles])
state = initial_state(vel)
for _ in range(5):
    command, state = control_step(plan, pos, vel, state, mission.time_step_s)
twins = [kernels.twin(step.control_tick), kernels.twin(step.find_pairs)]
spaces = {id(t.__globals__): t.__globals__ for t in twins}
every = kernels.dispatchers()
left = [name for space in spaces.values() for name, v in space.items() if any(v is d for d in every)]
print(json.dumps({"compiled": [d.__name__ for d in every if d.signatures], "dispatchers": len(every),
                  "kernels_left": left, "pending": [k.__name__ for k, _ in kernels.pending()],
                  "finite": bool(np.isfinite(command.vel_m_s).all())}))
"""


@needs_numba
def test_flying_the_twin_compiles_nothing(tmp_path):
    """In a fresh process on an empty cache: the plan built and the control step
    (formation.control, the live loop's call) flown with interpretation on compile no kernel
    and cache none; no kernel is left in the twins' globals."""
    cache = tmp_path / "numba-cache"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    env.pop("NUMBA_DISABLE_JIT", None)
    done = subprocess.run(
        [sys.executable, "-c", _TWIN_ONLY, str(MISSIONS / "static.yaml")],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    got = json.loads(done.stdout.strip().splitlines()[-1])
    assert got["dispatchers"] > 10 and got["compiled"] == [] and got["kernels_left"] == [] and got["finite"]
    assert {"control_tick", "corner_graph"} <= set(got["pending"])  # recorded, for the loader to make ready
    assert not list(cache.rglob("*.nb[ic]")), "numba's cache was written"  # (its stamp is: tick_plan makes it fresh)


def test_the_rule_flies_the_twin_only_where_it_keeps_the_control_period():
    assert how(True, 1000, 0.05) == LOAD  # the cache holds the control step
    assert how(False, 4, 0.05) == BACKGROUND  # the static scene at 20 Hz
    assert how(False, 8, 0.05) == COMPILE  # the dynamic scene at 20 Hz
    assert how(False, 8, 0.1) == BACKGROUND  # ... at 10 Hz
    assert how(False, 4, 0.05 / 5) == COMPILE  # the static scene, simulator 5x real time
    assert how(False, 100, 0.05) == COMPILE


@pytest.fixture
def said():
    """The lines a loader says; interpretation off again after the test."""
    lines: list[str] = []
    yield lines
    kernels.interpret(False)


@needs_numba
def test_a_kernel_without_compiled_code_runs_interpreted_until_made_ready(said):
    @jit
    def doubled(x: int) -> int:
        return 2 * x

    kernels.interpret(True)
    assert doubled(21) == 42 and not doubled.signatures  # its twin ran
    (kernel, sig), *_ = [(k, s) for k, s in kernels.pending() if k is doubled]
    kernels.ready(kernel, *sig)  # what the loader does: compiled (or loaded), not run
    assert doubled(21) == 42 and len(doubled.signatures) == 1 and all(k is not doubled for k, _ in kernels.pending())


def _child(code: str) -> tuple[str, ...]:
    return (sys.executable, "-c", code)


@needs_numba
def test_a_compile_that_succeeds_hands_over_to_the_compiled_control_step(said):
    warmup.prepare(flight=False)  # what the child leaves: the control step in the cache
    law = LawLoader(_child("pass"), said.append)
    law.proc.wait()
    law.stop()  # after the thread is done
    assert law.compiled_after_s is not None
    assert len(said) == 1 and "the control step is compiled" in said[0]


@needs_numba
def test_a_compile_that_fails_keeps_the_twin_and_says_so_once(said):
    law = LawLoader(_child("import sys; sys.exit('numba: out of memory')"), said.append)
    law.proc.wait()
    law.stop()
    assert law.compiled_after_s is None
    assert said == [
        "companion: compiling the control step failed (numba: out of memory): flying it interpreted to the end"
    ]


@needs_numba
def test_a_run_that_ends_first_stops_the_compile_quietly(said):
    law = LawLoader(_child("import signal; signal.pause()"), said.append)  # a compile that never ends
    law.stop()
    assert law.proc.returncode == -15 and said == [] and law.compiled_after_s is None


@needs_numba
def test_a_child_compiles_the_kernels_it_is_sent_into_the_cache(tmp_path):
    """What the loader sends a child for the kernels that ran interpreted: (module, name,
    signature), pickled; the child compiles them into the cache the companion then loads."""
    import numba

    cache = tmp_path / "numba-cache"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    batch = [("formation.kernels.step", "_smoothstep", (numba.float64,))]
    subprocess.run(compile_law.PENDING_COMMAND, input=pickle.dumps(batch), env=env, cwd=ROOT, check=True)
    assert [p.name.split("-")[0] for p in cache.rglob("step.*.nbi")] == ["step._smoothstep"]


@needs_numba
def test_a_warm_cache_is_loaded_before_anything_flies(monkeypatch, said):
    monkeypatch.setattr(compile_law, "_say", said.append)
    warmup.prepare(flight=False)
    law = compile_law.make_ready(4, 0.05)
    assert law is not None and law.proc is None and said == []
    assert step.control_tick.signatures  # loaded: it runs compiled
    law.stop()

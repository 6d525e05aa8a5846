"""The equation map of docs/method.md names the code that flies.

A child process with NUMBA_DISABLE_JIT=1 (the law's kernels run as plain Python, the same
functions numba compiles) flies each shipped scene of the paper with each ``apf.method``
offline under coverage, and each once on the ArduPilot vehicle model (its hold is the live
run's); every function a row of the map names must have run a line. A
row that names a function no flight calls fails here, as does a name that does not
resolve (a renamed function left in the docs).
"""

from __future__ import annotations

import inspect
import json
import os
import re
import subprocess
import sys
from importlib import import_module
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
METHOD_MD = ROOT / "docs" / "method.md"
SCENES = ("static", "dynamic")
METHODS = ("improved", "classic", "paper")
FLIGHT_S = 90.0  # simulated: every scene meets its obstacles and the other group within this

_FLY = """
import json, sys
from dataclasses import replace
import coverage

cov = coverage.Coverage(data_file=None, source=["formation"])
cov.start()
from companion.mission_file import load_mission
from companion.offline import run_offline
for scene in {scenes!r}:
    mission = load_mission("missions/" + scene + ".yaml")
    mission = replace(mission, duration_s=min(mission.duration_s, {flight_s!r}))
    for method in {methods!r}:
        run_offline(mission, method)
    run_offline(mission, vehicle_model="ardupilot")  # the live hold rule (formation.hold.update) and the sim's model
cov.stop()
data = cov.get_data()
json.dump({{f: sorted(data.lines(f) or ()) for f in data.measured_files()}}, sys.stdout)
"""


def _named_functions() -> list[str]:
    """The dotted ``formation.`` names in the map's tables (the rows of '## Equation map' up to
    the next heading), in order, without duplicates."""
    text = METHOD_MD.read_text()
    section = text[text.index("## Equation map") :]
    section = section[: section.index("\n## ", 3)]
    rows = [line for line in section.splitlines() if line.startswith("|")]
    names = re.findall(r"`(formation\.[A-Za-z_][\w.]*)`", "\n".join(rows))
    return list(dict.fromkeys(names))


def _resolve(dotted: str):
    """The plain Python function of ``dotted`` (a numba dispatcher's py_func)."""
    parts = dotted.split(".")
    for cut in range(len(parts) - 1, 0, -1):
        try:
            obj = import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attr in parts[cut:]:
            obj = getattr(obj, attr)
        return getattr(obj, "py_func", obj)
    raise ImportError(dotted)


@pytest.fixture(scope="module")
def executed() -> dict[str, set[int]]:
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", PYTHONPATH=str(ROOT))
    script = _FLY.format(scenes=SCENES, methods=METHODS, flight_s=FLIGHT_S)
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env, capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr[-3000:]
    return {str(Path(f).resolve()): set(lines) for f, lines in json.loads(out.stdout).items()}


def test_the_map_names_functions_that_exist():
    names = _named_functions()
    assert len(names) > 20, names  # the tables were found
    for name in names:
        assert inspect.isfunction(_resolve(name)), f"{name} is not a function"


def test_every_function_the_map_names_runs_in_a_flight_of_each_scene_and_method(executed):
    """Each named function ran at least one line of its body in the flights (eq 6 is
    test-only: the map names it in tests/, which this does not read)."""
    idle = []
    for name in _named_functions():
        fn = _resolve(name)
        lines, first = inspect.getsourcelines(fn)
        body_start = first + next(i for i, line in enumerate(lines) if line.lstrip().startswith("def ")) + 1
        body = set(range(body_start, first + len(lines)))
        if not body & executed.get(str(Path(inspect.getfile(fn)).resolve()), set()):
            idle.append(name)
    assert not idle, f"named in docs/method.md but never run by a flight: {idle}"

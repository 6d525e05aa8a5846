"""Importing the packages has no side effects: no file is written, no numba cache
is dropped or filled, no kernel is compiled. The kernels compile when first called, or when a
run makes them ready (formation.warmup.prepare) before it starts anything."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("formation", "mavlink_wire", "companion", "sim_bridge")

# every module of the packages (not their __main__, which runs the command line), then what
# they hold: the modules imported, the numba dispatchers of formation.kernels and their signatures
_IMPORT_ALL = """
import importlib, json, pkgutil, sys

names = []
for top in sys.argv[1:]:
    package = importlib.import_module(top)
    names.append(top)
    for info in pkgutil.walk_packages(package.__path__, top + "."):
        if info.name.rsplit(".", 1)[-1] != "__main__":
            importlib.import_module(info.name)
            names.append(info.name)
from formation import kernels
from formation.kernels import base

compiled = {d.__name__: [str(s) for s in d.signatures] for d in kernels.dispatchers() if d.signatures}
print(json.dumps({"modules": names, "dispatchers": len(kernels.dispatchers()), "numba": base.AVAILABLE,
                  "compiled": compiled}))
"""


def _files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def _run(code: str, tmp_path: Path, *args: str) -> dict:
    cache, cwd, mpl = tmp_path / "numba-cache", tmp_path / "cwd", tmp_path / "mplconfig"
    for d in (cache, cwd, mpl):
        d.mkdir()
    env = {
        **os.environ,
        "NUMBA_CACHE_DIR": str(cache),
        "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]),
        "MPLCONFIGDIR": str(mpl),  # matplotlib's own font cache (companion.figures imports it) is not ours
        "PYTHONDONTWRITEBYTECODE": "1",
    }
    env.pop("NUMBA_DISABLE_JIT", None)
    done = subprocess.run(
        [sys.executable, "-c", code, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert _files(cache) == [], "numba's cache was written"
    assert _files(cwd) == [], "a file was written in the working directory"
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_importing_every_module_writes_nothing_and_compiles_nothing(tmp_path):
    got = _run(_IMPORT_ALL, tmp_path, *PACKAGES)
    assert {"formation.kernels", "formation.control", "companion.cli", "companion.live.bundled",
            "companion.live.entry", "sim_bridge.server"} <= set(got["modules"])  # fmt: skip
    if got["numba"]:
        assert got["dispatchers"] > 10  # every kernel module was imported, its dispatchers registered
    assert got["compiled"] == {}


def test_a_run_parses_its_command_line_without_compiling(tmp_path):
    """The command line's parsers and the live options are built without touching a kernel."""
    code = (
        "import json, sys\n"
        "from companion.cli import run_parser\n"
        "run_parser().parse_args(['--mission', 'm.yaml'])\n"
        "from formation import kernels\n"
        "print(json.dumps({'compiled': [d.__name__ for d in kernels.dispatchers() if d.signatures]}))\n"
    )
    assert _run(code, tmp_path)["compiled"] == []


@pytest.mark.skipif(sys.platform == "win32", reason="numba cache layout")
def test_prepare_compiles_the_control_step_only_when_asked_and_once():
    """formation.warmup.prepare: the live run's kernels (no offline flight) or all of them;
    a second call does nothing (every kernel keeps one signature)."""
    from formation import kernels, warmup

    if not kernels.AVAILABLE:
        pytest.skip("numba is not installed")
    from formation.kernels import step

    warmup.prepare(flight=False)
    assert step.control_tick.signatures and step._pairs.signatures
    warmup.prepare()
    assert step._fly.signatures
    before = {d.__name__: list(d.signatures) for d in kernels.dispatchers()}
    warmup.prepare()
    assert {d.__name__: list(d.signatures) for d in kernels.dispatchers()} == before
    assert all(len(sigs) <= 1 for sigs in before.values()), [k for k, v in before.items() if len(v) > 1]


def test_with_numbas_jit_off_the_kernels_are_plain_python_and_prepare_has_nothing_to_do(tmp_path):
    """NUMBA_DISABLE_JIT=1 (the README's way to read the law as Python): numba's decorators give
    plain functions, which have nothing to compile; a run prepares, flies on them, writes no cache."""
    code = (
        "import json, os\n"
        "os.environ['NUMBA_DISABLE_JIT'] = '1'\n"
        "from formation import warmup\n"
        "from formation.kernels import base, step\n"
        "warmup.prepare()\n"
        "print(json.dumps({'compiled': base.AVAILABLE, 'python': not hasattr(step.control_tick, 'signatures')}))\n"
    )
    assert _run(code, tmp_path) == {"compiled": False, "python": True}

"""``companion --help`` lists every subcommand; each subcommand's --help is its own."""

from __future__ import annotations

import subprocess
import sys

import pytest

from companion.cli import SUBCOMMANDS


def _help(*words: str) -> str:
    done = subprocess.run(
        [sys.executable, "-m", "companion", *words, "--help"], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.fixture(scope="module")
def top_help() -> str:
    return _help()


def test_top_help_is_the_flights_and_lists_every_subcommand_on_one_line(top_help):
    assert top_help.startswith("usage: companion --mission PATH")
    assert "--offline" in top_help and "--connect NAME=URL" in top_help  # the flight's options, live ones too
    listing = top_help[top_help.index("subcommands") :].splitlines()[1:]
    assert [line.split("  ")[1].strip() for line in listing] == list(SUBCOMMANDS)  # one line each
    for name, line in SUBCOMMANDS.items():
        assert f"  {name}  " in top_help and line in top_help
    assert set(SUBCOMMANDS) == {"report", "sweep", "schema", "signing setup"}


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_each_subcommand_has_its_own_help(name):
    text = _help(*name.split())
    assert text.startswith(f"usage: companion {name} ")
    assert "--offline" not in text  # not the flight's help


def test_signing_help_is_the_signing_commands_not_the_flights():
    text = _help("signing")
    assert text.startswith("usage: companion signing ")
    assert "setup" in text and SUBCOMMANDS["signing setup"] in text
    assert "--offline" not in text and "--sim-speedup" not in text


@pytest.mark.parametrize("argv", [["signing"], ["signing", "nonsense"]])
def test_signing_without_a_known_subcommand_is_a_usage_error(argv):
    done = subprocess.run([sys.executable, "-m", "companion", *argv], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.startswith("usage: companion signing ")
    assert "Traceback" not in done.stderr


def test_vehicle_models_are_the_simulators():
    from sim_bridge.fleet_model import MODELS

    choices = "{" + ",".join(MODELS) + "}"
    assert f"--vehicle-model {choices}" in _help()
    assert f"--vehicle-model {choices}" in _help("sweep")


def test_gcs_sysid_default_is_the_shared_constant():
    from companion.cli import run_parser
    from mavlink_wire.mavlink_enums import GCS_SYSID

    assert run_parser().parse_args(["--mission", "m.yaml"]).gcs_sysid == GCS_SYSID == 255

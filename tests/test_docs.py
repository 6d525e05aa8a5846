"""Meta-test: every mission parameter is documented in docs/missions.md."""

from dataclasses import fields
from pathlib import Path

import pytest

from formation.mission import (
    ApfParams,
    ConsensusGains,
    Group,
    HoldParams,
    LeaderParams,
    Mission,
    Network,
    Origin,
    Signing,
    Vehicle,
)
from formation.vehicle_model import VehicleLimits

DOC = (Path(__file__).resolve().parents[1] / "docs" / "missions.md").read_text()


@pytest.mark.parametrize(
    "cls",
    [
        Mission,
        Group,
        Vehicle,
        Origin,
        VehicleLimits,
        ConsensusGains,
        LeaderParams,
        ApfParams,
        HoldParams,
        Signing,
        Network,
    ],
)
def test_every_field_is_documented_with_its_default(cls):
    for f in fields(cls):
        assert f"`{f.name}`" in DOC, f"{cls.__name__}.{f.name} is not in docs/missions.md"
        if isinstance(f.default, (int, float)) and not isinstance(f.default, bool):
            row = next(line for line in DOC.splitlines() if line.startswith(f"| `{f.name}`"))
            assert f"{f.default:g}" in row, f"{cls.__name__}.{f.name}: default {f.default} not in its row"

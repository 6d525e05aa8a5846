"""A key per network over MAVLink: two mission networks, each with its own signing section, flown
on the bundled simulators (one per network, each started with its network's key and requiring
it). Each network's links sign with its own key; every vehicle takes the companion's messages
(its simulator drops nothing); the two keys' timestamps are saved beside their files."""

from __future__ import annotations

import json

import pytest
import yaml

from companion.live.signing_stamp import stamp_path
from live_procs import companion
from mavlink_wire.signing import key_id, load_key

pytestmark = pytest.mark.integration


def _vehicle(name, role, x, y, network, offset=None):
    v = {"name": name, "role": role, "position_m": [x, y], "network": network}
    return {**v, "offset_m": offset} if offset else v


def test_each_network_signs_with_its_own_key(tmp_path):
    for net, phrase in (("a", "alpha horse"), ("b", "bravo staple")):
        (tmp_path / f"{net}.key").write_text(phrase + "\n")
    mission = {
        "scene": "two keys",
        "start": "airborne",
        "end": "hold",
        "hold_s": 3,
        "duration_s": 60,
        "networks": [{"name": n, "signing": {"key_file": f"{n}.key"}} for n in ("a", "b")],
        "groups": [
            {"name": "ga", "goal_m": [30, 0], "altitude_m": 6,
             "vehicles": [_vehicle("a1", "leader", 0, 0, "a"), _vehicle("a2", "follower", -6, 8, "a", [-8, 8])]},
            {"name": "gb", "goal_m": [30, 60], "altitude_m": 6,
             "vehicles": [_vehicle("b1", "leader", 0, 60, "b"), _vehicle("b2", "follower", -6, 68, "b", [-8, 8])]},
        ],
    }  # fmt: skip
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(mission, sort_keys=False))
    out = tmp_path / "run"
    proc = companion(path, out, "--sim-speedup", "5", "--no-figures")
    assert proc.returncode == 0, proc.stderr[-2000:]
    events = (out / "events.log").read_text()
    keys = {n: key_id(load_key(tmp_path / f"{n}.key")) for n in ("a", "b")}
    assert keys["a"] != keys["b"]
    for net, kid in keys.items():
        assert f"signing: network {net} with its own key {kid}" in events
        assert int(stamp_path(tmp_path / f"{net}.key").read_text()) > 0
    s = json.loads((out / "summary.json").read_text())
    for counters in s["link"]["links"].values():
        assert not {"unsigned_dropped", "bad_signature_dropped", "replayed_dropped"} & set(counters), counters
    report = s["sim_report"]
    assert {name: report["signing"][name] for name in ("a1", "a2", "b1", "b2")} == {
        "a1": keys["a"], "a2": keys["a"], "b1": keys["b"], "b2": keys["b"]
    }  # fmt: skip
    assert not {k for k in report["counters"] if k.endswith("_dropped") and "outage" not in k}, report["counters"]

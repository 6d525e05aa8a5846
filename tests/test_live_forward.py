"""--forward with fake links: the vehicles' packets relayed unchanged, the companion's
heartbeat sent there, ground-station messages dropped unless --forward-commands."""

from __future__ import annotations

from companion.live.codec import Incoming
from companion.live.forward import Forwarder
from companion.live.messages import heartbeat_gcs
from live_fakes import FakeLink, heartbeat, make_runtime

GCS = "udpout:127.0.0.1:14550"


def _with_forward(commands=False):
    rt, link, wall, _ = make_runtime(2)
    gcs = FakeLink(GCS)
    rt.forwarder = Forwarder({GCS: gcs}, commands, rt.events.log)
    return rt, link, gcs


def _raw(m, raw):
    return Incoming(m.type, m.sysid, m.compid, m.fields, m.link, m.peer, raw, m.signed)


def _command_from_gcs(target, raw=b"\xfdcmd"):
    return Incoming(
        "COMMAND_LONG",
        250,
        190,
        {"target_system": target, "target_component": 1, "command": 512},
        GCS,
        ("127.0.0.1", 14550),
        raw,
    )


def test_vehicle_packets_are_relayed_unchanged_and_strangers_are_not():
    rt, link, gcs = _with_forward()
    link.inbox = [_raw(heartbeat(1), b"\xfdone"), _raw(heartbeat(2), b"\xfdtwo"), _raw(heartbeat(9), b"\xfdnine")]
    rt.poll()
    assert [p for p, _ in gcs.raw] == [b"\xfdone", b"\xfdtwo"]  # sysid 9 is no mission vehicle
    assert rt.forwarder.counters["relayed"] == 2


def test_the_companions_heartbeat_goes_to_the_ground_station_too():
    rt, link, gcs = _with_forward()
    rt.poll()
    assert heartbeat_gcs() in gcs.sent and heartbeat_gcs() in link.sent


def test_ground_station_commands_are_dropped_by_default():
    rt, link, gcs = _with_forward()
    link.inbox = [heartbeat(2)]
    rt.poll()
    gcs.inbox = [_command_from_gcs(2)]
    rt.poll()
    assert link.raw == [] and rt.forwarder.counters["commands_dropped"] == 1
    assert any("read-only forward link" in line for line in rt.events.lines)


def test_with_forward_commands_a_command_reaches_the_vehicle_it_targets_unchanged():
    rt, link, gcs = _with_forward(commands=True)
    link.inbox = [heartbeat(2, peer=("127.0.0.1", 5002))]
    rt.poll()
    gcs.inbox = [_command_from_gcs(2), _command_from_gcs(7), _command_from_gcs(0)]
    rt.poll()
    assert link.raw == [(b"\xfdcmd", ("127.0.0.1", 5002))]  # to the address vehicle 2 is heard from
    c = rt.forwarder.counters
    assert (c["commands_passed"], c["unknown_target_dropped"], c["untargeted_dropped"]) == (1, 1, 1)
    report = rt.link_report()["forward"]
    assert report["commands_passed"] == 1 and GCS in report["links"]

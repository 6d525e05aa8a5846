"""--forward with fake links: the vehicles' packets relayed unchanged, the companion's
heartbeat sent there, ground-station messages dropped unless --forward-commands."""

from __future__ import annotations

from companion.live.codec import Incoming
from companion.live.forward import Forwarder, ForwardPolicy
from companion.live.messages import heartbeat_gcs
from live_fakes import FakeLink, heartbeat, make_runtime

GCS = "udpout:127.0.0.1:14550"


def _with_forward(commands=False, allow=()):
    rt, link, wall, _ = make_runtime(2)
    gcs = FakeLink(GCS)
    rt.forwarder = Forwarder({GCS: gcs}, ForwardPolicy.with_allowed(allow) if commands else None, rt.events.log)
    return rt, link, gcs


def _raw(m, raw):
    return Incoming(m.type, m.sysid, m.compid, m.fields, m.link, m.peer, raw, m.signed)


def _command_from_gcs(target, raw=b"\xfdcmd", command=176, msg_type="COMMAND_LONG"):
    """MAV_CMD_DO_SET_MODE by default (passed with --forward-commands)."""
    return Incoming(
        msg_type,
        250,
        190,
        {"target_system": target, "target_component": 1, "command": command},
        GCS,
        ("127.0.0.1", 14550),
        raw,
    )


def _from_gcs(msg_type, target=2, raw=b"\xfdmsg"):
    return Incoming(
        msg_type, 250, 190, {"target_system": target, "target_component": 1}, GCS, ("127.0.0.1", 14550), raw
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


def test_with_forward_commands_parameters_missions_ftp_signing_and_stream_requests_are_refused_and_counted():
    """What a ground station could abuse: a parameter write, a mission or fence upload, FTP, a
    signing set-up, and commands outside the allowlist (REQUEST_MESSAGE, SET_MESSAGE_INTERVAL
    would change the companion's own streams, DO_SET_HOME). None reaches the vehicle; each is
    counted by name and logged once."""
    rt, link, gcs = _with_forward(commands=True)
    link.inbox = [heartbeat(2, peer=("127.0.0.1", 5002))]
    rt.poll()
    names = ["PARAM_SET", "PARAM_SET", "MISSION_ITEM_INT", "MISSION_COUNT", "FILE_TRANSFER_PROTOCOL", "SETUP_SIGNING"]
    gcs.inbox = [_from_gcs(n) for n in names] + [
        _command_from_gcs(2, command=c, msg_type=t)
        for c, t in ((512, "COMMAND_LONG"), (511, "COMMAND_INT"), (179, "COMMAND_LONG"))
    ]
    rt.poll()
    assert link.raw == []
    refused = rt.link_report()["forward"]["refused"]
    assert refused == {
        "FILE_TRANSFER_PROTOCOL": 1,
        "MAV_CMD_DO_SET_HOME": 1,
        "MAV_CMD_REQUEST_MESSAGE": 1,
        "MAV_CMD_SET_MESSAGE_INTERVAL": 1,
        "MISSION_COUNT": 1,
        "MISSION_ITEM_INT": 1,
        "PARAM_SET": 2,
        "SETUP_SIGNING": 1,
    }
    assert rt.forwarder.counters["refused_dropped"] == 9
    assert (
        sum(
            "refused: PARAM_SET is not allowed (--forward-allow PARAM_SET passes it)" in line
            for line in rt.events.lines
        )
        == 1
    )


def test_the_default_allowlist_flies_a_vehicle_by_hand_and_forward_allow_adds_to_it():
    """Mode, arming, land, RTL, take-off, go-to and the joystick pass; --forward-allow PARAM_SET and
    MAV_CMD_DO_SET_HOME pass those too."""
    rt, link, gcs = _with_forward(commands=True, allow=("PARAM_SET", "MAV_CMD_DO_SET_HOME"))
    link.inbox = [heartbeat(2, peer=("127.0.0.1", 5002))]
    rt.poll()
    commands = (176, 400, 21, 20, 22, 192, 179)
    gcs.inbox = [_command_from_gcs(2, raw=bytes([c % 256]), command=c) for c in commands] + [
        _from_gcs("MANUAL_CONTROL", raw=b"joy"),
        _from_gcs("SET_MODE", raw=b"mode"),
        _from_gcs("PARAM_SET", raw=b"param"),
    ]
    rt.poll()
    assert [p for p, _ in link.raw] == [bytes([c % 256]) for c in commands] + [b"joy", b"mode", b"param"]
    assert rt.forwarder.counters["commands_passed"] == 10 and not rt.forwarder.refused


def test_forward_allow_names_are_checked():
    import pytest

    with pytest.raises(ValueError, match="'PARAM_SETT' is neither a MAVLink message type nor a MAV_CMD name"):
        ForwardPolicy.with_allowed(["PARAM_SETT"])


def test_a_ground_station_speaking_as_the_companions_own_id_is_dropped_with_one_warning():
    """MAVProxy's default system id is 255, the companion's own: the vehicles could not tell its
    commands from the companion's, so even an allowed DO_SET_MODE from it is dropped, and the
    warning names the way out."""
    rt, link, gcs = _with_forward(commands=True)
    link.inbox = [heartbeat(2, peer=("127.0.0.1", 5002))]
    rt.poll()
    as_companion = [
        Incoming(m.type, 255, m.compid, m.fields, m.link, m.peer, m.raw) for m in [_command_from_gcs(2)] * 3
    ]
    gcs.inbox = as_companion
    rt.poll()
    assert link.raw == [] and rt.forwarder.counters["own_sysid_dropped"] == 3
    warnings = [line for line in rt.events.lines if "speaks as system 255, the companion's own id" in line]
    assert len(warnings) == 1 and "--source-system 254" in warnings[0]

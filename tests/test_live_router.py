"""Dispatch by identity (network, sysid): several ids on one link, sources bound and
replaced, duplicates refused before take-off and ignored in flight, other components not
trusted, bad handlers contained."""

import pytest

from companion.live.errors import DuplicateSysidError
from companion.live.router import Router
from live_fakes import FakeWall, heartbeat, make_runtime, msg

L = "udpin:0.0.0.0:14540"
A, B = ("127.0.0.1", 5000), ("127.0.0.1", 5001)


class Recorder:
    def __init__(self, name, fail=False):
        self.name, self.fail, self.got = name, fail, []

    def handle(self, m):
        if self.fail:
            raise RuntimeError("boom")
        self.got.append(m.type)


def hb(sysid=1, link=L, peer=A, **kw):
    return heartbeat(sysid, link=link, peer=peer, **kw)


def test_several_sysids_on_one_link_go_to_their_own_handler():
    a, b = Recorder("a"), Recorder("b")
    router = Router({(L, 1): a, (L, 2): b})
    router.dispatch_all(
        [hb(1), hb(2), msg("GLOBAL_POSITION_INT", 2, link=L, peer=A), msg("SYS_STATUS", 1, link=L, peer=A)]
    )
    assert a.got == ["HEARTBEAT", "SYS_STATUS"] and b.got == ["HEARTBEAT", "GLOBAL_POSITION_INT"]
    assert router.duplicate is None


def test_unknown_sysid_counted_and_gcs_ignored():
    logs = []
    router = Router({(L, 1): Recorder("a")}, log=logs.append)
    router.dispatch_all([hb(9), hb(9), hb(255)])
    assert router.unknown == {9: 2} and len(logs) == 1 and "unexpected system id 9" in logs[0]


def test_a_vehicles_id_heard_on_another_link_is_not_that_vehicle():
    """Identity is (link, sysid): sysid 1 on link 2 (a router that carries every vehicle,
    or a mis-wired connection) neither reaches nor disturbs the vehicle on link 1."""
    logs = []
    lead = Recorder("lead")
    router = Router({("udpout:127.0.0.1:1", 1): lead, ("udpout:127.0.0.1:2", 3): Recorder("right")}, log=logs.append)
    router.dispatch(heartbeat(1, link="udpout:127.0.0.1:1"))
    assert not router.dispatch(heartbeat(1, link="udpout:127.0.0.1:2"))
    assert lead.got == ["HEARTBEAT"] and router.duplicate is None and router.unknown == {1: 1}
    assert "lead's id, but lead is not connected there" in logs[0]


def test_second_live_source_before_take_off_is_a_duplicate():
    wall = FakeWall(0.0)
    a = Recorder("f")
    router = Router({(L, 3): a}, wall=wall)
    router.dispatch(hb(3, peer=A))
    wall.advance(0.1)
    router.dispatch(hb(3, peer=A))
    assert router.duplicate is None
    wall.advance(0.1)
    router.dispatch(hb(3, peer=B))  # held back: it may be the vehicle coming back from a new port
    assert router.duplicate is None
    wall.advance(0.1)
    router.dispatch(hb(3, peer=A))  # ...but the first source still talks: two live vehicles
    text = str(router.duplicate)
    assert isinstance(router.duplicate, DuplicateSysidError) and "system id 3" in text and "f" in text
    assert "127.0.0.1:5000" in text and "127.0.0.1:5001" in text
    assert a.got == ["HEARTBEAT"] * 3  # only the first source's messages were taken


def test_second_live_source_in_flight_is_logged_once_and_ignored():
    wall = FakeWall(0.0)
    logs = []
    a = Recorder("f")
    router = Router({(L, 3): a}, log=logs.append, wall=wall)
    router.dispatch(hb(3, peer=A))
    router.strict = False  # in flight
    for _ in range(3):
        wall.advance(0.2)  # the genuine source keeps talking: well inside silence_s (1 s)
        router.dispatch(hb(3, peer=A))
        assert not router.dispatch(hb(3, peer=B))
    assert router.duplicate is None and a.got == ["HEARTBEAT"] * 4
    assert router.ignored == {"f": 3} and router.sources[(L, 3)].peer == A
    assert len([line for line in logs if "second live source" in line]) == 1


def test_reconnection_from_a_new_port_is_taken_once_the_old_one_is_silent():
    wall = FakeWall(0.0)
    logs = []
    a = Recorder("f")
    router = Router({(L, 3): a}, log=logs.append, wall=wall)
    router.strict = False  # in flight: silence_s (1 s); before take-off STRICT_SILENCE_S (3 s)
    router.dispatch(hb(3, peer=A))
    wall.advance(0.5)  # still within silence_s = 1 s: a second source, not a reconnection
    assert not router.dispatch(hb(3, peer=B))
    wall.advance(0.6)  # A silent for 1.1 s > 1 s
    assert router.dispatch(hb(3, peer=B))
    assert router.duplicate is None and router.sources[(L, 3)].peer == B and router.switches == 1
    assert any("now heard on" in line and "5001" in line and "silent for 1.1 s" in line for line in logs)
    assert not router.dispatch(hb(3, peer=A))  # the old address is now the stranger


def test_before_take_off_a_source_must_be_silent_for_longer_to_be_replaced():
    wall = FakeWall(0.0)
    router = Router({(L, 3): Recorder("f")}, wall=wall)
    router.dispatch(hb(3, peer=A))
    wall.advance(2.0)  # one or two lost 1 Hz heartbeats: not yet a reconnection
    assert not router.dispatch(hb(3, peer=B))
    wall.advance(1.5)  # A silent 3.5 s > STRICT_SILENCE_S
    assert router.dispatch(hb(3, peer=B)) and router.duplicate is None


def test_a_signed_source_wins_over_an_unsigned_one():
    wall = FakeWall(0.0)
    a = Recorder("f")
    router = Router({(L, 3): a}, wall=wall)
    router.dispatch(hb(3, peer=A))  # unsigned
    signed = heartbeat(3, link=L, peer=B)
    object.__setattr__(signed, "signed", True)
    assert router.dispatch(signed) and router.sources[(L, 3)].peer == B and router.duplicate is None
    wall.advance(0.1)
    assert not router.dispatch(hb(3, peer=A))  # the unsigned one is refused while the signed one talks


def test_other_components_are_taken_only_from_the_vehicles_own_source():
    wall = FakeWall(0.0)
    a = Recorder("a")
    router = Router({(L, 1): a}, wall=wall)
    assert not router.dispatch(msg("STATUSTEXT", 1, compid=100, link=L, peer=B, text="x", severity=6))
    router.dispatch(hb(1, peer=A))
    assert router.dispatch(msg("STATUSTEXT", 1, compid=100, link=L, peer=A, text="camera ok", severity=6))
    wall.advance(5.0)  # the autopilot silent: a camera from elsewhere still cannot take its place
    assert not router.dispatch(msg("HEARTBEAT", 1, compid=100, link=L, peer=B))
    assert router.sources[(L, 1)].peer == A and router.duplicate is None
    assert a.got == ["HEARTBEAT", "STATUSTEXT"]


def test_a_failing_handler_costs_one_message_not_the_loop():
    bad, good = Recorder("bad", fail=True), Recorder("good")
    logs = []
    router = Router({(L, 1): bad, (L, 2): good}, log=logs.append)
    router.dispatch_all([hb(1), hb(2), hb(1), msg("SYS_STATUS", 2, link=L, peer=A)])
    assert good.got == ["HEARTBEAT", "SYS_STATUS"] and router.errors == 2
    assert "RuntimeError: boom" in logs[0]


def test_runtime_raises_the_duplicate_before_take_off_only():
    rt, link, wall, _ = make_runtime(2)
    link.inbox = [heartbeat(1, peer=A), heartbeat(1, peer=B)]
    rt.poll()
    link.inbox = [heartbeat(1, peer=A)]
    with pytest.raises(DuplicateSysidError, match="system id 1"):
        rt.poll()
    rt, link, wall, _ = make_runtime(2)
    rt.router.strict = False
    for _ in range(2):
        link.inbox = [heartbeat(1, peer=A), heartbeat(1, peer=B)]
        rt.poll()
    assert rt.vehicles[0].heartbeats == 2 and rt.router.ignored == {"v1": 2}


def test_runtime_sends_to_the_address_a_vehicle_is_heard_from():
    rt, link, wall, _ = make_runtime(2)
    link.inbox = [heartbeat(1, peer=A), heartbeat(2, peer=B)]
    rt.poll()
    link.sent.clear(), link.peers.clear()
    from companion.live import messages

    rt.send_to(rt.vehicles[1], messages.arm(2))
    rt.broadcast(messages.heartbeat_gcs())
    assert link.peers == [B, None]  # the vehicle's own address; a broadcast goes to every peer


def test_other_components_do_not_keep_a_silent_vehicle_alive():
    rt, link, wall, _ = make_runtime(1)
    v = rt.vehicles[0]
    link.inbox = [heartbeat(1)]
    rt.poll()
    seen = v.t_any_s
    wall.advance(2.0)
    link.inbox = [
        msg(
            "HEARTBEAT",
            1,
            compid=100,
            type=30,
            autopilot=8,
            base_mode=0,
            custom_mode=0,
            system_status=4,
            mavlink_version=3,
        ),
        msg("STATUSTEXT", 1, compid=100, text="gimbal", severity=6),
    ]
    rt.poll()
    assert v.t_any_s == seen and v.autopilot == 3 and v.last_text() == "gimbal"


def test_vehicle_state_converts_global_position_to_mission_enu():
    rt, link, wall, _ = make_runtime(1)
    v = rt.vehicles[0]
    # origin default 47.397742, 8.545594, 488 m; ~11.1 m north, vx (north) 1 m/s, vz -0.5 (climbing)
    link.inbox = [
        msg(
            "GLOBAL_POSITION_INT",
            1,
            time_boot_ms=2000,
            lat=int(473977420 + 1000),
            lon=85455940,
            alt=498000,
            relative_alt=10000,
            vx=100,
            vy=-200,
            vz=-50,
            hdg=0,
        )
    ]
    rt.poll()
    assert v.pos_enu_m[1] == pytest.approx(11.12, abs=0.05) and abs(v.pos_enu_m[0]) < 0.01
    assert v.pos_enu_m[2] == pytest.approx(10.0, abs=0.01)
    assert list(v.vel_enu_m_s) == pytest.approx([-2.0, 1.0, 0.5])
    assert v.home_alt_amsl_m == pytest.approx(488.0) and v.relative_alt_m == pytest.approx(10.0)

"""Dispatch by source system id: several ids on one link, duplicates refused, bad handlers contained."""

import pytest

from companion.live.errors import DuplicateSysidError
from companion.live.router import Router
from live_fakes import heartbeat, make_runtime, msg


class Recorder:
    def __init__(self, name, fail=False):
        self.name, self.fail, self.got = name, fail, []

    def handle(self, m):
        if self.fail:
            raise RuntimeError("boom")
        self.got.append(m.type)


def test_several_sysids_on_one_link_go_to_their_own_handler():
    a, b = Recorder("a"), Recorder("b")
    router = Router({1: a, 2: b})
    router.dispatch_all([heartbeat(1), heartbeat(2), msg("GLOBAL_POSITION_INT", 2), msg("SYS_STATUS", 1)])
    assert a.got == ["HEARTBEAT", "SYS_STATUS"] and b.got == ["HEARTBEAT", "GLOBAL_POSITION_INT"]
    assert router.duplicate is None


def test_unknown_sysid_counted_and_gcs_ignored():
    logs = []
    router = Router({1: Recorder("a")}, log=logs.append)
    router.dispatch_all([heartbeat(9), heartbeat(9), heartbeat(255)])
    assert router.unknown == {9: 2} and len(logs) == 1 and "unexpected system id 9" in logs[0]


def test_same_sysid_on_two_links_is_a_duplicate():
    a = Recorder("leader")
    router = Router({1: a})
    router.dispatch(heartbeat(1, link="udpout:127.0.0.1:1"))
    router.dispatch(heartbeat(1, link="udpout:127.0.0.1:2"))
    assert isinstance(router.duplicate, DuplicateSysidError)
    text = str(router.duplicate)
    assert "system id 1" in text and "leader" in text and "127.0.0.1:2" in text
    assert a.got == ["HEARTBEAT"]  # the impostor's message was not taken


def test_same_sysid_from_two_peers_of_one_udpin_link_is_a_duplicate():
    router = Router({3: Recorder("f")})
    router.dispatch(msg("HEARTBEAT", 3, link="udpin:0.0.0.0:14540", peer=("127.0.0.1", 5000)))
    router.dispatch(msg("HEARTBEAT", 3, link="udpin:0.0.0.0:14540", peer=("127.0.0.1", 5000)))
    assert router.duplicate is None
    router.dispatch(msg("HEARTBEAT", 3, link="udpin:0.0.0.0:14540", peer=("127.0.0.1", 5001)))
    assert "127.0.0.1:5001" in str(router.duplicate)


def test_other_components_of_a_vehicle_are_not_duplicates():
    router = Router({1: Recorder("a")})
    router.dispatch(heartbeat(1, link="x"))
    router.dispatch(msg("HEARTBEAT", 1, compid=100, link="y"))
    assert router.duplicate is None


def test_a_failing_handler_costs_one_message_not_the_loop():
    bad, good = Recorder("bad", fail=True), Recorder("good")
    logs = []
    router = Router({1: bad, 2: good}, log=logs.append)
    router.dispatch_all([heartbeat(1), heartbeat(2), heartbeat(1), msg("SYS_STATUS", 2)])
    assert good.got == ["HEARTBEAT", "SYS_STATUS"] and router.errors == 2
    assert "RuntimeError: boom" in logs[0]


def test_runtime_raises_the_duplicate():
    rt, link, wall, _ = make_runtime(2)
    link.inbox = [heartbeat(1, link="a"), heartbeat(1, link="b")]
    with pytest.raises(DuplicateSysidError, match="system id 1"):
        rt.poll()


def test_vehicle_state_converts_global_position_to_mission_enu():
    rt, link, wall, _ = make_runtime(1)
    v = rt.vehicles[0]
    # origin default 47.397742, 8.545594, 488 m; ~11.1 m north, vx (north) 1 m/s, vz -0.5 (climbing)
    link.inbox = [msg("GLOBAL_POSITION_INT", 1, time_boot_ms=2000, lat=int(473977420 + 1000),
                      lon=int(85455940), alt=498000, relative_alt=10000, vx=100, vy=-200, vz=-50, hdg=0)]
    rt.poll()
    assert v.pos_enu_m[1] == pytest.approx(11.12, abs=0.05) and abs(v.pos_enu_m[0]) < 0.01
    assert v.pos_enu_m[2] == pytest.approx(10.0, abs=0.01)
    assert list(v.vel_enu_m_s) == pytest.approx([-2.0, 1.0, 0.5])
    assert v.home_alt_amsl_m == pytest.approx(488.0) and v.relative_alt_m == pytest.approx(10.0)

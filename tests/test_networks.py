"""MAVLink networks: the mission schema, ids repeating across networks, a large fleet split
into networks, and the live identity (network, sysid) in the router, the runtime, the
mission clock and the command tracker."""

from __future__ import annotations

import argparse
import math
from dataclasses import replace

import pytest

from companion.live import messages
from companion.live.bundled import merge_reports
from companion.live.clock import MissionClock
from companion.live.codec import Incoming
from companion.live.commands import CommandTracker
from companion.live.entry import connections, forward_links, network_links
from companion.live.errors import ConnectionStringError
from companion.live.events import EventLog, short_list
from companion.live.forward import Forwarder, ForwardPolicy
from companion.live.router import Router
from companion.live.runtime import Runtime
from companion.live.vehicle_state import VehicleState
from formation.mission import MissionError, Origin, parse_mission
from formation.networks import MAX_SYSTEMS, assign, block_ends
from live_fakes import FakeLink, FakeWall, ack, heartbeat, msg


def _vehicle(name, role="follower", **kw):
    return {"name": name, "role": role, "position_m": [0, 0], **kw}


def _mission(groups, **top):
    return {"scene": "n", "groups": groups, **top}


_LANES = iter(range(10**6))


def _group(name, vehicles):
    """A group on a lane of its own (50 m apart), its vehicles 10 m apart in a column: a
    mission that validation accepts (slots, final slots and starts a safety distance apart)."""
    lane = 50.0 * next(_LANES)
    for k, v in enumerate(vehicles):
        v["position_m"] = [10.0 * k, lane]
        if v["role"] != "leader":
            v.setdefault("offset_m", [-10.0 * k, 0.0])
    return {"name": name, "goal_m": [300, lane], "altitude_m": 10, "vehicles": vehicles}


def _two_networks(**top):
    """Two groups on networks a and b, each with ids 1 and 2 (defaults)."""
    return _mission(
        [
            _group("ga", [_vehicle("a1", "leader", network="a"), _vehicle("a2", network="a")]),
            _group("gb", [_vehicle("b1", "leader", network="b"), _vehicle("b2", network="b")]),
        ],
        networks=[
            {"name": "a", "connections": "udpin:0.0.0.0:14550"},
            {"name": "b", "connections": ["udpin:0.0.0.0:14560", "udpin:0.0.0.0:14561"]},
        ],
        **top,
    )


def _fleet(n, group=8):
    groups, k = [], 0
    while k < n:
        size = min(group, n - k)
        groups.append(
            _group(f"g{len(groups)}", [_vehicle(f"u{k + i}", "leader" if i == 0 else "follower") for i in range(size)])
        )
        k += size
    return _mission(groups)


def _error(data) -> str:
    with pytest.raises(MissionError) as info:
        parse_mission(data)
    assert "\n" not in str(info.value)
    return str(info.value)


# ---------------------------------------------------------------- the schema


def test_ids_repeat_across_networks_and_default_to_the_index_in_the_network():
    m = parse_mission(_two_networks())
    assert [(v.name, v.network, v.sysid) for v in m.vehicles] == [
        ("a1", "a", 1),
        ("a2", "a", 2),
        ("b1", "b", 1),
        ("b2", "b", 2),
    ]
    assert [(n.name, n.connections) for n in m.networks] == [
        ("a", ("udpin:0.0.0.0:14550",)),
        ("b", ("udpin:0.0.0.0:14560", "udpin:0.0.0.0:14561")),
    ]


def test_mission_sysids_are_the_assigned_ids_and_a_vehicle_without_one_is_refused():
    m = parse_mission(_two_networks())
    assert m.sysids == (1, 2, 1, 2)  # what the companion expects to hear: per network, not per mission
    group = replace(m.groups[0], vehicles=(replace(m.groups[0].vehicles[0], sysid=None),))
    with pytest.raises(ValueError, match="has no sysid"):
        _ = replace(m, groups=(group,)).sysids


def test_missions_without_networks_keep_their_ids():
    m = parse_mission(_mission([_group("g", [_vehicle("l", "leader"), _vehicle("f", sysid=7), _vehicle("g")])]))
    assert [(v.network, v.sysid) for v in m.vehicles] == [(None, 1), (None, 7), (None, 3)] and m.networks == ()


@pytest.mark.parametrize(
    "edit, expected",
    [
        (
            lambda d: d["groups"][1]["vehicles"][1].update(sysid=1),
            "groups[1].vehicles[1].sysid: 1 already used by b1 on network 'b' "
            "(a vehicle without sysid gets its index + 1 in its network)",
        ),
        (
            lambda d: d["groups"][0]["vehicles"][1].update(network="c"),
            "groups[0].vehicles[1].network: unknown network 'c' (networks: a, b)",
        ),
        (
            lambda d: d["groups"][0]["vehicles"][1].update(connection="udpin:0.0.0.0:9"),
            "groups[0].vehicles[1].connection: a vehicle of network 'a' is reached over the network's connections",
        ),
        (
            lambda d: d["groups"][0]["vehicles"][1].pop("network"),
            "groups[0].vehicles[1].network: missing (the mission declares networks",
        ),
        (lambda d: d["networks"].append({"name": "c"}), "networks[2]: no vehicle is on network 'c'"),
        (lambda d: d["networks"].append({"name": "a"}), "networks[2].name: 'a' already names networks[0]"),
        (lambda d: d["networks"][0].update(name="net 1"), "networks[0].name: expected letters, digits"),
        (lambda d: d["networks"][0].update(connections=[""]), "networks[0].connections: expected a connection string"),
        (lambda d: d["networks"][0].update(port=1), "networks[0].port: unknown field"),
        (
            lambda d: d["networks"][1].update(connections=["udpin:0.0.0.0:14550"]),
            "networks[1].connections: 'udpin:0.0.0.0:14550' is already network 'a''s",
        ),
        (lambda d: d.update(networks=[]), "networks: expected a non-empty list"),
    ],
)
def test_network_errors_name_the_field_in_one_line(edit, expected):
    data = _two_networks()
    edit(data)
    assert expected in _error(data)


def test_a_vehicles_own_connection_may_not_be_a_networks():
    data = _two_networks()
    data["groups"].append(_group("gc", [_vehicle("c1", "leader", connection="udpin:0.0.0.0:14550")]))
    assert "groups[2].vehicles[0].connection: 'udpin:0.0.0.0:14550' is network 'a''s: give network: a" in _error(data)


def test_a_large_fleet_without_ids_is_split_into_networks_of_at_most_254():
    m = parse_mission(_fleet(1000))
    assert [n.name for n in m.networks] == ["net1", "net2", "net3", "net4"]
    sizes = [sum(v.network == n.name for v in m.vehicles) for n in m.networks]
    assert sum(sizes) == 1000 and max(sizes) <= MAX_SYSTEMS
    for net in m.networks:  # ids 1.. in each network, unique there
        ids = [v.sysid for v in m.vehicles if v.network == net.name]
        assert ids == list(range(1, len(ids) + 1))
    split = [g.name for g in m.groups if len({v.network for v in g.vehicles}) > 1]
    assert len(split) <= len(m.networks) - 1  # 4 x 248 (whole groups) < 1000: one group is split


def test_a_fleet_of_254_stays_one_network_and_255_needs_networks_or_nothing_fixed():
    assert parse_mission(_fleet(254)).networks == ()
    assert len(parse_mission(_fleet(255)).networks) == 2
    data = _fleet(300)
    data["groups"][0]["vehicles"][0]["sysid"] = 1  # something fixed: no automatic networks
    assert "sysid: its default (index + 1 = 255) is above 254: give sysids, or put the vehicles on networks" in _error(
        data
    )


def test_network_blocks_keep_groups_whole_where_they_fit():
    assert block_ends([8] * 62 + [4]) == [248, 500]  # 2 networks, the group boundary nearest the even share
    assert block_ends([300]) == [150, 300]  # one group larger than a network is split evenly
    assert block_ends([4, 4, 4]) == [12]
    for sizes in ([8] * 125, [7] * 100, [254, 1], [1] * 600, [100, 200, 150, 60]):
        ends = block_ends(sizes)
        blocks = [b - a for a, b in zip([0, *ends[:-1]], ends)]
        assert ends[-1] == sum(sizes) and len(ends) == math.ceil(sum(sizes) / MAX_SYSTEMS)
        assert all(0 < b <= MAX_SYSTEMS for b in blocks), (sizes, blocks)
    assert assign([3, 2], cap=3) == [(0, 1), (0, 2), (0, 3), (1, 1), (1, 2)]


# ---------------------------------------------------------------- the simulator's side


def test_sim_bridge_serves_one_network_of_a_mission(tmp_path):
    import yaml

    from sim_bridge.cli import spawn_of

    path = tmp_path / "m.yaml"
    data = _two_networks()
    for net in data["networks"]:
        net.pop("connections")  # served by the bundled simulators
    path.write_text(yaml.safe_dump(data))
    spawn = spawn_of(argparse.Namespace(mission=str(path), network="b", vehicles=None))
    assert spawn.names == ["b1", "b2"] and spawn.sysids == [1, 2]
    with pytest.raises(ValueError, match="its vehicles are on networks a, b: serve one with --network NAME"):
        spawn_of(argparse.Namespace(mission=str(path), network=None, vehicles=None))
    with pytest.raises(ValueError, match="the mission has no network 'c'"):
        spawn_of(argparse.Namespace(mission=str(path), network="c", vehicles=None))


def test_merged_simulator_reports_sum_collisions_and_keep_the_worst():
    a = {
        "collisions": 1,
        "collision_events": [{"t_s": 2.0, "a": "u1", "b": "u2"}],
        "min_separation_m": 0.8,
        "min_obstacle_clearance_m": None,
        "per_vehicle": {"u1": {"sysid": 1}},
        "counters": {"ticks": 10},
        "sim_time_s": 30.0,
        "personality": "ardupilot",
        "max_lag_s": 0.02,
        "cpu_s": 5.0,
    }
    b = {
        "collisions": 0,
        "collision_events": [],
        "min_separation_m": 4.0,
        "min_obstacle_clearance_m": 3.0,
        "per_vehicle": {"u3": {"sysid": 1}},
        "counters": {"ticks": 11},
        "sim_time_s": 29.5,
        "personality": "ardupilot",
        "max_lag_s": 0.05,
        "cpu_s": 6.0,
    }
    merged = merge_reports({"net1": a, "net2": b, "net3": {}})
    assert merged["collisions"] == 1 and merged["collision_events"][0]["network"] == "net1"
    assert merged["min_separation_m"] == 0.8 and merged["min_obstacle_clearance_m"] == 3.0
    assert merged["sim_time_s"] == 29.5 and merged["max_lag_s"] == 0.05 and merged["cpu_s"] == 11.0
    assert merged["per_vehicle"]["u3"] == {"sysid": 1, "network": "net2"} and merged["counters"] == {"ticks": 21}
    assert merged["missing"] == ["net3"] and merged["networks"]["net2"]["vehicles"] == 1
    assert merge_reports({"net1": {}}) == {}


# ---------------------------------------------------------------- the companion's side


def test_connections_come_from_the_network_and_connect_keeps_a_vehicle_in_it():
    m = parse_mission(_two_networks())
    urls = connections(m, ["b2=udpout:127.0.0.1:9"])
    assert urls == {
        "a1": "udpin:0.0.0.0:14550",
        "a2": "udpin:0.0.0.0:14550",
        "b1": "udpin:0.0.0.0:14560",
        "b2": "udpout:127.0.0.1:9",
    }
    assert network_links(m, urls) == {
        "udpin:0.0.0.0:14550": "a",
        "udpin:0.0.0.0:14560": "b",
        "udpin:0.0.0.0:14561": "b",
        "udpout:127.0.0.1:9": "b",
    }
    with pytest.raises(ConnectionStringError, match="that connection is network a's, and b2 is on network b"):
        network_links(m, connections(m, ["b2=udpin:0.0.0.0:14550"]))
    bad = _two_networks()
    bad["networks"][1]["connections"] = ["udp:nowhere"]
    with pytest.raises(ConnectionStringError, match="network b: bad connection string 'udp:nowhere'"):
        connections(parse_mission(bad), [])


def test_ground_station_commands_need_a_ground_station_bound_to_a_network_when_ids_repeat():
    assert forward_links(["udpout:127.0.0.1:14550"], True, ("a",)) == {"udpout:127.0.0.1:14550": None}
    with pytest.raises(ConnectionStringError, match="on 2 networks, whose system ids repeat; bind each ground station"):
        forward_links(["udpout:127.0.0.1:14550"], True, ("a", "b"))
    bound = forward_links(["a=udpout:127.0.0.1:14550", "b=udpout:127.0.0.1:14551"], True, ("a", "b"))
    assert bound == {"udpout:127.0.0.1:14550": "a", "udpout:127.0.0.1:14551": "b"}
    assert forward_links(["udpout:127.0.0.1:14552"], False, ("a", "b")) == {"udpout:127.0.0.1:14552": None}  # read-only


def test_a_ground_station_bound_to_a_network_sees_its_vehicles_and_commands_its_own_id_only():
    """a1 and b1 both report system id 1. The ground station bound to network b sees b1's
    packets only, and its command to system 1 reaches b1, not a1 (routed by (network, sysid))."""
    rt, links, (a1, b1), logs = _runtime()
    gcs = FakeLink("udpout:127.0.0.1:14551")
    policy = ForwardPolicy.with_allowed()
    rt.forwarder = Forwarder(
        {gcs.url: gcs}, policy, rt.events.log, networks={gcs.url: "b"}, network_of=rt.router.network
    )
    links[LA].inbox = [_raw(heartbeat(1, link=LA, peer=PEER), b"\xfda1")]
    links[LB1].inbox = [_raw(heartbeat(1, link=LB1, peer=PEER), b"\xfdb1")]
    rt.poll()
    assert [p for p, _ in gcs.raw] == [b"\xfdb1"]
    fields = {"target_system": 1, "target_component": 1, "command": 176}
    gcs.inbox = [Incoming("COMMAND_LONG", 250, 190, fields, gcs.url, ("127.0.0.1", 14551), b"\xfdcmd")]
    rt.poll()
    assert links[LA].raw == [] and [p for p, _ in links[LB1].raw] == [b"\xfdcmd"]


def _raw(m, raw):
    return Incoming(m.type, m.sysid, m.compid, m.fields, m.link, m.peer, raw, m.signed)


LA, LB1, LB2 = "udpin:0.0.0.0:14550", "udpin:0.0.0.0:14560", "udpin:0.0.0.0:14561"
PEER = ("127.0.0.1", 5000)


def _runtime():
    """a1 (id 1, network a: one link) and b1 (id 1, network b: two links)."""
    wall = FakeWall(100.0)
    clock = MissionClock(wall)
    logs: list[str] = []
    events = EventLog(None, clock.now, echo=logs.append)
    links = {url: FakeLink(url) for url in (LA, LB1, LB2)}
    vehicles = [
        VehicleState(name, 1, i, Origin(), clock.now, clock.observe, events.log) for i, name in enumerate(("a1", "b1"))
    ]
    rt = Runtime(
        links,
        vehicles,
        {"a1": LA, "b1": LB1},
        clock,
        events,
        wait=lambda links_, timeout: wall.advance(0.01),
        networks={LA: "a", LB1: "b", LB2: "b"},
        network_links={"a": [LA], "b": [LB1, LB2]},
    )
    return rt, links, vehicles, logs


def test_the_same_id_on_two_networks_is_two_vehicles():
    rt, links, (a1, b1), logs = _runtime()
    assert (a1.key, b1.key) == (("a", 1), ("b", 1))
    links[LA].inbox = [heartbeat(1, link=LA, peer=PEER, custom_mode=4)]
    links[LB2].inbox = [heartbeat(1, link=LB2, peer=PEER, custom_mode=5)]
    rt.poll()
    assert (a1.heartbeats, a1.custom_mode, b1.heartbeats, b1.custom_mode) == (1, 4, 1, 5)
    assert rt.router.duplicate is None and not rt.router.unknown


def test_a_second_live_source_of_an_id_within_a_network_is_a_duplicate_naming_it():
    rt, links, (a1, b1), logs = _runtime()
    links[LB1].inbox = [heartbeat(1, link=LB1, peer=PEER)]
    rt.poll()
    links[LB2].inbox = [heartbeat(1, link=LB2, peer=("127.0.0.1", 6000))]
    rt.poll()
    links[LB1].inbox = [heartbeat(1, link=LB1, peer=PEER)]
    with pytest.raises(Exception, match="two vehicles report system id 1 on network b"):
        rt.poll()


def test_unknown_ids_are_logged_with_their_network():
    logs: list[str] = []
    router = Router(
        {("a", 1): VehicleState("a1", 1, 0, Origin(), lambda: 0.0)}, log=logs.append, networks={LA: "a", LB1: "b"}
    )
    router.dispatch(heartbeat(1, link=LB1, peer=PEER))
    assert logs == [
        f"messages from unexpected system id 1 on network b on {LB1} (a1's id, but a1 is not connected there) (ignored)"
    ]


def test_a_bundled_vehicle_not_heard_yet_is_sent_on_its_own_link_only():
    """One simulator endpoint per vehicle: the network gives identity, not a fan-out."""
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    links = {url: FakeLink(url) for url in (LA, LB1)}
    vehicles = [VehicleState(name, 1 + i, i, Origin(), clock.now) for i, name in enumerate(("u1", "u2"))]
    rt = Runtime(
        links,
        vehicles,
        {"u1": LA, "u2": LB1},
        clock,
        EventLog(None),
        wait=lambda *a: None,
        networks={LA: "net1", LB1: "net1"},
    )
    rt.send_to(vehicles[1], messages.heartbeat_gcs())
    assert (len(links[LA].sent), len(links[LB1].sent)) == (0, 1)


def test_a_vehicle_not_heard_yet_is_sent_on_every_link_of_its_network_then_on_its_own():
    rt, links, (a1, b1), logs = _runtime()
    rt.send_to(b1, messages.heartbeat_gcs())
    assert [len(links[u].sent) for u in (LA, LB1, LB2)] == [0, 1, 1]
    links[LB2].inbox = [heartbeat(1, link=LB2, peer=PEER)]
    rt.poll()
    for link in links.values():
        link.sent.clear(), link.peers.clear()
    batch = messages.velocity_setpoints([1, 1], 1, 0, [[1, 0, 0], [2, 0, 0]])
    rt.send_setpoints([a1, b1], batch)
    assert [len(links[u].sent) for u in (LA, LB1, LB2)] == [1, 0, 1] and links[LB2].peers == [PEER]
    assert links[LB2].sent[0].fields["vx"] == 2.0 and links[LA].sent[0].fields["vx"] == 1.0


def test_the_mission_clock_keeps_the_vehicles_of_two_networks_apart():
    """Two vehicles with id 1 that booted 100 s apart: each keeps its own offset, so both
    samples read as the present (keyed by sysid alone, the second would be 100 s off)."""
    wall = FakeWall(10.0)
    clock = MissionClock(wall)
    a = VehicleState("a1", 1, 0, Origin(), clock.now, clock.observe, network="a")
    b = VehicleState("b1", 1, 1, Origin(), clock.now, clock.observe, network="b")
    position = dict(lat=473977420, lon=85455940, alt=498000, relative_alt=10000, vx=0, vy=0, vz=0, hdg=0)
    a.handle(msg("GLOBAL_POSITION_INT", 1, time_boot_ms=5_000, **position))
    b.handle(msg("GLOBAL_POSITION_INT", 1, time_boot_ms=105_000, **position))
    wall.advance(0.1)
    a.handle(msg("GLOBAL_POSITION_INT", 1, time_boot_ms=5_100, **position))
    b.handle(msg("GLOBAL_POSITION_INT", 1, time_boot_ms=105_100, **position))
    assert abs(a.t_sample_s - b.t_sample_s) < 0.02  # same instant; the link delay estimate alone differs


def test_commands_to_the_same_id_on_two_networks_fly_at_once():
    wall = FakeWall(0.0)
    sent = []
    tracker = CommandTracker(lambda v, m: sent.append(v.name), wall)
    a = VehicleState("a1", 1, 0, Origin(), wall, network="a")
    b = VehicleState("b1", 1, 1, Origin(), wall, network="b")
    pa, pb = (tracker.submit(v, messages.arm(1), "arm") for v in (a, b))
    assert sent == ["a1", "b1"]  # not queued behind each other
    b.handle(ack(1, 400))
    tracker.poll()
    assert pb.ok and not pa.done


def test_fleet_log_lines_list_a_few_and_count_the_rest():
    assert short_list(["a", "b"]) == "a, b"
    assert short_list([f"u{i}" for i in range(20)], limit=3) == "u0, u1, u2 and 17 more"

"""MAVLink 2 signing: keys as MAVProxy derives them, the signature check, signed links,
the mission's signing section, and spoofed telemetry that must not move the companion's picture."""

from __future__ import annotations

import hashlib
import select
import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.live import messages
from companion.live.clock import MissionClock
from companion.live.codec import Link, LinkSigning, SentStamps, open_links
from companion.live.events import EventLog
from companion.live.runtime import Runtime
from companion.live.vehicle_state import VehicleState
from formation.mission import MissionError, Origin, parse_mission
from live_procs import free_udp_port
from mavlink_wire.signing import (
    NEW_STREAM_WINDOW,
    SignatureCheck,
    SigningKeyError,
    key_from_env,
    key_from_text,
    key_id,
    load_key,
    signature_ok,
    timestamp_10us,
)

KEY = bytes(range(32))
OTHER = bytes(32 - i for i in range(32))


def signer(key, sysid=1, compid=1, link_id=0, stamp=None):
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.signing.secret_key, mav.signing.link_id, mav.signing.sign_outgoing = key, link_id, True
    mav.signing.timestamp = timestamp_10us(time.time()) if stamp is None else stamp
    return mav


def hb(mav):
    return mavlink.MAVLink_heartbeat_message(2, 3, 129, 4, 4, 3).pack(mav)


def position(mav, lat=473977420, boot_ms=1000):
    return mavlink.MAVLink_global_position_int_message(boot_ms, lat, 85455940, 498000, 10000, 0, 0, 0, 0).pack(mav)


# ------------------------------------------------------------------ keys


def test_passphrase_key_is_mavproxys_sha256_and_hex_is_taken_as_is(tmp_path):
    assert key_from_text("correct horse\n", "x") == hashlib.sha256(b"correct horse").digest()
    try:
        from MAVProxy.modules.mavproxy_signing import SigningModule
    except ImportError:
        pass
    else:  # the derivation MAVProxy's "signing setup PASSPHRASE" uses
        assert key_from_text("correct horse", "x") == SigningModule.passphrase_to_key(None, "correct horse")
    (tmp_path / "k").write_text(KEY.hex().upper() + "\n")
    assert load_key(tmp_path / "k") == KEY
    assert key_from_env("K", {"K": KEY.hex()}) == KEY


@pytest.mark.parametrize("content,match", [("", "empty"), ("\n\n", "empty")])
def test_an_empty_key_file_is_a_one_line_error(tmp_path, content, match):
    (tmp_path / "k").write_text(content)
    with pytest.raises(SigningKeyError, match=match):
        load_key(tmp_path / "k")


def test_missing_key_file_and_variable_are_one_line_errors(tmp_path):
    with pytest.raises(SigningKeyError, match="cannot read"):
        load_key(tmp_path / "nope")
    with pytest.raises(SigningKeyError, match="variable NOPE: not set"):
        key_from_env("NOPE", {})


def test_key_id_is_stable_and_does_not_show_the_key():
    assert key_id(KEY) == key_id(bytes(KEY)) != key_id(OTHER)
    assert KEY.hex()[:8] not in key_id(KEY) and len(key_id(KEY)) == 8


# ------------------------------------------------------------------ the check


def test_signature_check_verdicts():
    now = timestamp_10us(time.time())
    check = SignatureCheck(KEY)
    assert check.verdict(hb(mavlink.MAVLink(None, 1, 1)), now) == "unsigned"
    assert check.verdict(hb(signer(OTHER)), now) == "bad_signature"
    good = signer(KEY)
    frame = hb(good)
    assert check.verdict(frame, now) == "signed"
    assert check.verdict(frame, now) == "replayed"  # the same timestamp again
    assert check.verdict(hb(good), now) == "signed"  # pymavlink advanced the timestamp by one
    old = hb(signer(KEY, sysid=2, stamp=now - NEW_STREAM_WINDOW - 1000))
    assert check.verdict(old, now) == "replayed"  # a new stream more than a minute behind
    tampered = bytearray(hb(signer(KEY, sysid=3)))
    tampered[12] ^= 1
    assert check.verdict(bytes(tampered), now) == "bad_signature"


def test_signatures_are_compared_in_constant_time(monkeypatch):
    """The MAC goes through hmac.compare_digest (an == stops at the first differing byte, and
    how long a refusal takes would tell a forger how many it got right)."""
    import hmac

    calls = []
    real = hmac.compare_digest
    monkeypatch.setattr(hmac, "compare_digest", lambda a, b: calls.append((a, b)) or real(a, b))
    frame = hb(signer(KEY))
    assert signature_ok(KEY, frame) and not signature_ok(OTHER, frame)
    assert len(calls) == 2 and all(len(a) == len(b) == 6 for a, b in calls)


def test_a_forged_future_timestamp_does_not_lock_the_genuine_stream_out():
    now = timestamp_10us(time.time())
    check = SignatureCheck(KEY)
    genuine = signer(KEY)
    assert check.verdict(hb(genuine), now) == "signed"
    forged = bytearray(hb(signer(OTHER, stamp=now + 10**12)))  # far future, wrong key
    assert check.verdict(bytes(forged), now) == "bad_signature"
    assert check.verdict(hb(genuine), now) == "signed"


# ------------------------------------------------------------------ links


def _receive(link, n=1, timeout_s=5.0):
    got = []
    deadline = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < deadline:
        select.select([link.fileno()], [], [], deadline - time.monotonic())
        got += link.receive()
    return got


def test_a_signing_link_signs_with_growing_timestamps_and_drops_what_is_not_signed_right():
    port = free_udp_port()
    logs = []
    link = Link(f"udpin:127.0.0.1:{port}", sign=LinkSigning(KEY, link_id=7, require=True), log=logs.append)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(2.0)
    try:
        vehicle.sendto(hb(signer(KEY, sysid=3)), ("127.0.0.1", port))
        (got,) = _receive(link)
        assert got.signed and got.sysid == 3 and got.raw[0] == 0xFD
        vehicle.sendto(hb(mavlink.MAVLink(None, 3, 1)) + hb(signer(OTHER, sysid=3)), ("127.0.0.1", port))
        vehicle.sendto(hb(signer(KEY, sysid=3)), ("127.0.0.1", port))  # a good one after them: the gate
        assert [m.signed for m in _receive(link)] == [True]
        assert link.counters["unsigned_dropped"] == 1 and link.counters["bad_signature_dropped"] == 1
        assert any("unsigned HEARTBEAT from sysid 3" in line for line in logs)
        link.send(messages.heartbeat_gcs())
        link.send(messages.heartbeat_gcs())
        stamps = []
        for _ in range(2):
            data, _ = vehicle.recvfrom(1024)
            check = SignatureCheck(KEY)
            assert check.verdict(data, timestamp_10us(time.time())) == "signed"
            assert data[-13] == 7  # the link id
            stamps.append(int.from_bytes(data[-12:-6], "little"))
        assert stamps[1] > stamps[0] and abs(stamps[0] - timestamp_10us(time.time())) < 100_000 * 5  # within 5 s
    finally:
        link.close()
        vehicle.close()


def test_a_signed_frame_taken_on_one_link_is_a_replay_on_another():
    """One key, two links (open_links: link ids 0 and 1 for what the companion sends, one replay
    table for what it receives): a vehicle's signed heartbeat, captured on the first link and
    injected on the second within the new-stream window, is dropped there as replayed. With a
    table per link it was accepted, and filed as that sysid on the other network."""
    ports = [free_udp_port(), free_udp_port()]
    urls = [f"udpin:127.0.0.1:{p}" for p in ports]
    links = open_links(urls, None, sign=LinkSigning(KEY, require=True))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    try:
        assert links[urls[0]].signing.check is links[urls[1]].signing.check
        assert [link.signing.link_id for link in links.values()] == [0, 1]
        frame = hb(signer(KEY, sysid=3))
        sock.sendto(frame, ("127.0.0.1", ports[0]))
        (got,) = _receive(links[urls[0]])
        assert got.signed and got.sysid == 3
        sock.sendto(frame, ("127.0.0.1", ports[1]))  # the capture, on the other link
        sock.sendto(hb(signer(KEY, sysid=4)), ("127.0.0.1", ports[1]))  # the gate: a genuine one after it
        assert [m.sysid for m in _receive(links[urls[1]])] == [4]
        assert links[urls[1]].counters["replayed_dropped"] == 1
    finally:
        for link in links.values():
            link.close()
        sock.close()


def test_the_same_id_on_two_networks_with_one_key_is_two_streams():
    """Networks a and b share the mission's key; each has a vehicle of system id 1 signing as
    link 0, b's clock 1 ms behind a's. Judged in one table both would be one stream and b's
    frames replays; scoped by network (open_links' scopes) both are taken."""
    ports = [free_udp_port(), free_udp_port()]
    urls = [f"udpin:127.0.0.1:{p}" for p in ports]
    links = open_links(urls, None, sign=LinkSigning(KEY, require=True), scopes={urls[0]: "a", urls[1]: "b"})
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    now = timestamp_10us(time.time())
    try:
        sock.sendto(hb(signer(KEY, sysid=1, stamp=now)), ("127.0.0.1", ports[0]))
        assert [m.sysid for m in _receive(links[urls[0]])] == [1]
        sock.sendto(hb(signer(KEY, sysid=1, stamp=now - 100)), ("127.0.0.1", ports[1]))
        assert [m.sysid for m in _receive(links[urls[1]])] == [1]
        assert links[urls[1]].counters["replayed_dropped"] == 0
    finally:
        for link in links.values():
            link.close()
        sock.close()


def test_spoofed_telemetry_does_not_move_the_companions_picture():
    """A genuine signed position, then an unsigned and a wrongly signed one from the same
    address claiming 1 km north: the vehicle state keeps the genuine one."""
    port = free_udp_port()
    url = f"udpin:127.0.0.1:{port}"
    clock = MissionClock()
    events = EventLog(None, clock.now)
    link = Link(url, sign=LinkSigning(KEY, require=True), log=events.log)
    v = VehicleState("lead", 1, 0, Origin(), clock.now, clock.observe, events.log)
    rt = Runtime({url: link}, [v], {"lead": url}, clock, events)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    try:
        genuine = signer(KEY)
        sock.sendto(hb(genuine) + position(genuine), ("127.0.0.1", port))
        assert rt.wait_until(lambda: v.positions == 1, 5.0, wall=True)
        before = v.pos_enu_m.copy()
        north_1km = 473977420 + 90_000
        sock.sendto(position(mavlink.MAVLink(None, 1, 1), lat=north_1km, boot_ms=1100), ("127.0.0.1", port))
        sock.sendto(position(signer(OTHER), lat=north_1km, boot_ms=1200), ("127.0.0.1", port))
        sock.sendto(position(genuine, boot_ms=1300), ("127.0.0.1", port))  # the gate: the next genuine one
        assert rt.wait_until(lambda: v.positions == 2, 5.0, wall=True)
        assert list(v.pos_enu_m) == pytest.approx(list(before), abs=1e-6)
        assert link.counters["unsigned_dropped"] == 1 and link.counters["bad_signature_dropped"] == 1
        report = rt.link_report()["links"][url]
        assert report["unsigned_dropped"] == 1 and report["bad_signature_dropped"] == 1
    finally:
        rt.close()
        sock.close()


def test_allow_unsigned_takes_an_unsigned_vehicle_but_never_speaks_for_one_that_signs():
    """--allow-unsigned (require false) admits unsigned messages only from a system id never heard
    signing right with the key, on any of its links. Vehicle 2 never signs: its unsigned
    position is believed. Vehicle 1 signs: an unsigned position claiming it 1 km north, even
    from its own address, is dropped and counted, and its picture does not move."""
    port = free_udp_port()
    url = f"udpin:127.0.0.1:{port}"
    clock = MissionClock()
    events = EventLog(None, clock.now)
    link = Link(url, sign=LinkSigning(KEY, require=False), log=events.log)
    lead = VehicleState("lead", 1, 0, Origin(), clock.now, clock.observe, events.log)
    other = VehicleState("other", 2, 1, Origin(), clock.now, clock.observe, events.log)
    rt = Runtime({url: link}, [lead, other], {"lead": url, "other": url}, clock, events)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    try:
        genuine, unsigned2 = signer(KEY), mavlink.MAVLink(None, 2, 1)
        sock.sendto(hb(genuine) + position(genuine) + hb(unsigned2) + position(unsigned2), ("127.0.0.1", port))
        assert rt.wait_until(lambda: lead.positions == 1 and other.positions == 1, 5.0, wall=True)
        before = lead.pos_enu_m.copy()
        north_1km = 473977420 + 90_000
        sock.sendto(position(mavlink.MAVLink(None, 1, 1), lat=north_1km, boot_ms=1100), ("127.0.0.1", port))
        sock.sendto(position(genuine, boot_ms=1300), ("127.0.0.1", port))  # the gate: the next genuine one
        assert rt.wait_until(lambda: lead.positions == 2, 5.0, wall=True)
        assert list(lead.pos_enu_m) == pytest.approx(list(before), abs=1e-6)
        assert link.counters["unsigned_dropped"] == 1
    finally:
        rt.close()
        sock.close()


# ------------------------------------------------------------------ the mission's section


def _mission(**signing):
    return {
        "scene": "s",
        "groups": [
            {
                "name": "g",
                "goal_m": [10, 0],
                "altitude_m": 5,
                "vehicles": [{"name": "a", "role": "leader", "position_m": [0, 0]}],
            }
        ],
        "signing": signing,
    }


def test_signing_section_parses_with_defaults():
    m = parse_mission(_mission(key_file="fleet.key"))
    assert (m.signing.key_file, m.signing.key_env, m.signing.require, m.signing.link_id) == ("fleet.key", None, True, 0)
    assert parse_mission(_mission(key_env="FLEET_KEY", require=False, link_id=3)).signing.link_id == 3
    assert parse_mission({k: v for k, v in _mission().items() if k != "signing"}).signing is None


@pytest.mark.parametrize(
    "section,match",
    [
        ({}, "signing: give exactly one of key_file"),
        ({"key_file": "a", "key_env": "B"}, "signing: give exactly one"),
        ({"key": "00" * 32}, r"signing.key: unknown field"),
        ({"key_file": ""}, "signing.key_file: expected a non-empty string"),
        ({"key_env": "K", "require": "yes"}, "signing.require: expected true or false"),
        ({"key_env": "K", "link_id": 256}, "signing.link_id: must be <= 255"),
    ],
)
def test_bad_signing_sections_are_one_line_errors(section, match):
    with pytest.raises(MissionError, match=match) as info:
        parse_mission(_mission(**section))
    assert "\n" not in str(info.value)


def test_key_file_is_relative_to_the_mission_and_never_in_the_error(tmp_path):
    from companion.live.entry import signing_of
    from companion.live.errors import SigningError

    (tmp_path / "fleet.key").write_text("a passphrase\n")
    mission = parse_mission(_mission(key_file="fleet.key"))
    sign, path = signing_of(mission, tmp_path / "m.yaml", None, False)
    assert sign.key == hashlib.sha256(b"a passphrase").digest() and sign.require and path == tmp_path / "fleet.key"
    assert "a passphrase" not in repr(sign) and sign.key.hex() not in repr(sign)
    sign, _ = signing_of(mission, tmp_path / "m.yaml", None, True)
    assert not sign.require
    with pytest.raises(SigningError, match="cannot read"):
        signing_of(parse_mission(_mission(key_file="gone.key")), tmp_path / "m.yaml", None, False)


# ------------------------------------------------------------------ the saved timestamp


def test_the_saved_timestamp_is_read_back_and_a_bad_one_is_a_one_line_error(tmp_path):
    from companion.live.errors import SigningError
    from companion.live.signing_stamp import load_stamp, save_stamp, stamp_path

    path = stamp_path(tmp_path / "fleet.key")
    assert path.name == "fleet.key.timestamp" and load_stamp(path) == 0  # none yet
    save_stamp(path, 123456789)
    assert load_stamp(path) == 123456789 and (path.stat().st_mode & 0o777) == 0o600
    assert not list(tmp_path.glob("*.tmp"))
    for text in ("", "12a\n", "-5\n", f"{1 << 48}\n"):
        path.write_text(text)
        with pytest.raises(SigningError, match=r"signing timestamp file .*fleet.key.timestamp: expected one integer"):
            load_stamp(path)


def test_a_link_never_signs_below_the_saved_timestamp():
    """A host clock an hour behind the last run's: the first frame sent carries saved + 1,
    and the key's latest timestamp (what the run saves) is at least that."""
    port = free_udp_port()
    floor = timestamp_10us(time.time()) + 3600 * 100_000
    sign = LinkSigning(KEY, sent=SentStamps(floor))
    link = Link(f"udpout:127.0.0.1:{port}", sign=sign)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(2.0)
    try:
        link.send(messages.heartbeat_gcs())
        data, _ = sock.recvfrom(1024)
    finally:
        link.close()
        sock.close()
    assert int.from_bytes(data[-12:-6], "little") >= floor
    assert sign.sent.latest_10us >= floor

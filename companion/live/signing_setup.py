"""``companion signing setup``: put a MAVLink 2 signing key on the vehicles.

    companion signing setup --mission PATH [--connect NAME=URL ...] --signing-key FILE
                            [--old-key FILE] [--timeout S] [--gcs-sysid ID]
    companion signing setup --connect NAME=URL [...] --signing-key FILE   # any sysid heard there

For each vehicle: wait for its autopilot's heartbeat, send SETUP_SIGNING (the key, the
timestamp now), then sign with the new key and wait for a heartbeat signed with it,
the only proof the vehicle took the key (SETUP_SIGNING has no acknowledgement). One line
per vehicle on stderr; exit 0 when every vehicle signs, 3 otherwise, 2 on bad input. A
vehicle that already signs takes a new key only signed with the one it has: ``--old-key``.
The key goes out in plain text: do this over USB or another trusted link.
"""

from __future__ import annotations

import argparse
import select
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from companion.live import messages
from companion.live.codec import Link, LinkSigning
from companion.live.errors import LiveError
from companion.mission_file import load_mission
from formation.mission import MissionError
from mavlink_wire.mavlink_enums import AUTOPILOT_COMPID, GCS_SYSID
from mavlink_wire.signing import SigningKeyError, key_id, load_key, timestamp_10us

HEARD, SENT = "heard, key not sent yet", "key sent, no heartbeat signed with it yet"
RESEND_S = 1.0  # SETUP_SIGNING and the heartbeat are repeated this often until the vehicle signs


@dataclass
class Target:
    name: str
    url: str
    sysid: int | None  # None: whichever autopilot is heard on the link
    state: str = "waiting for a heartbeat"


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="companion signing setup",
        description="send SETUP_SIGNING to the vehicles and check that they sign with the new key",
    )
    p.add_argument("--mission", metavar="PATH", help="the vehicles (names, sysids, connections) of this mission")
    p.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="NAME=URL",
        help="a vehicle's connection (overrides the mission's; without a mission: any sysid there)",
    )
    p.add_argument("--signing-key", required=True, metavar="FILE", help="the new key: 64 hex digits or a passphrase")
    p.add_argument("--old-key", metavar="FILE", help="the key the vehicles sign with now, if any")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S", help="wall seconds per step (default 10)")
    p.add_argument(
        "--gcs-sysid", type=int, default=GCS_SYSID, metavar="ID", help=f"own system id (default {GCS_SYSID})"
    )
    return p


def _targets(args: argparse.Namespace) -> list[Target]:
    from companion.live.entry import connections

    if args.mission:
        mission = load_mission(Path(args.mission))
        urls = connections(mission, args.connect)
        out = [Target(v.name, urls[v.name], v.sysid) for v in mission.vehicles]
        missing = [t.name for t in out if t.url is None]
        if missing:
            raise LiveError(f"vehicle {missing[0]} has no connection: give it one with --connect {missing[0]}=URL")
        return out
    if not args.connect:
        raise LiveError("give --mission PATH or at least one --connect NAME=URL")
    out = []
    for item in args.connect:
        name, sep, url = item.partition("=")
        if not sep or not name or not url:
            raise LiveError(f"--connect {item!r}: expected NAME=URL")
        out.append(Target(name, url, None))
    return out


def _pump(links: dict[str, Link], timeout_s: float) -> list:
    fds = [fd for fd in (link.fileno() for link in links.values()) if fd is not None]
    select.select(fds, [], [], timeout_s)
    return [m for link in links.values() for m in link.receive()]


def setup(
    targets: list[Target],
    key: bytes,
    old_key: bytes | None,
    timeout_s: float,
    gcs_sysid: int,
    say=lambda s: print(s, file=sys.stderr, flush=True),
) -> bool:
    """Run the set-up; True when every target signs with ``key``."""
    old = LinkSigning(old_key, require=False) if old_key is not None else None
    links = {
        url: Link(url, source_system=gcs_sysid, sign=old, log=say) for url in dict.fromkeys(t.url for t in targets)
    }
    try:
        deadline = time.monotonic() + timeout_s
        last_sent = -1e9
        while time.monotonic() < deadline and any(t.state != "signs with the new key" for t in targets):
            if time.monotonic() - last_sent >= RESEND_S:
                last_sent = time.monotonic()
                for link in links.values():
                    link.send(messages.heartbeat_gcs())
                for t in targets:
                    if t.sysid is not None and t.state in (HEARD, SENT):
                        links[t.url].send(
                            messages.setup_signing(t.sysid, AUTOPILOT_COMPID, key, timestamp_10us(time.time()))
                        )
                        t.state = SENT
                        if links[t.url].signing is None or links[t.url].signing.key != key:
                            links[t.url].use_signing(LinkSigning(key, require=False))
            for m in _pump(links, 0.05):
                _heard(targets, m, key)
        for t in targets:
            say(f"{t.name} (sysid {t.sysid if t.sysid is not None else '?'}) on {t.url}: {t.state}")
        return all(t.state == "signs with the new key" for t in targets)
    finally:
        for link in links.values():
            link.close()


def _heard(targets: list[Target], m, key: bytes) -> None:
    if m.type != "HEARTBEAT" or m.compid != AUTOPILOT_COMPID:
        return
    for t in targets:
        if t.url != m.link or (t.sysid is not None and t.sysid != m.sysid):
            continue
        if t.sysid is None:
            t.sysid = m.sysid
        if t.state == "waiting for a heartbeat":
            t.state = HEARD
        elif m.signed and t.state == SENT:
            t.state = "signs with the new key"


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    try:
        key = load_key(args.signing_key)
        old = load_key(args.old_key) if args.old_key else None
        targets = _targets(args)
    except (SigningKeyError, MissionError) as exc:
        print(f"companion: error: {exc}", file=sys.stderr)
        return 2
    except LiveError as exc:
        print(f"companion: error: {exc}", file=sys.stderr)
        return 2
    print(f"signing setup: key {key_id(key)}", file=sys.stderr)
    try:
        ok = setup(targets, key, old, args.timeout, args.gcs_sysid)
    except LiveError as exc:
        print(f"companion: error: {exc}", file=sys.stderr)
        return exc.exit_code
    return 0 if ok else 3

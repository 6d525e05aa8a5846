"""The simulator's CPU per vehicle-tick in a companion's pattern, in one process.

One in-process ``Simulator`` (ArduPilot personality, airborne grid, 50 Hz physics) behind
one loopback UDP socket per vehicle; one client socket per vehicle asks for
GLOBAL_POSITION_INT at ``--rate-hz`` and SYS_STATUS at 1 Hz, then sends one
SET_POSITION_TARGET_LOCAL_NED (velocity) per vehicle per control tick and a 1 Hz heartbeat,
as the companion does. The client's datagrams are packed before the clock starts and it
only drains its sockets, so the CPU time measured (``time.process_time`` around the
simulator's own calls: receive + dispatch, physics tick + telemetry) is the simulator's.
Simulated time advances tick by tick as fast as the CPU allows (no sleeps), so the figure
is CPU, not wall time. ``--profile`` prints the simulator's cProfile top entries.

    python benchmarks/bench_sim_link.py --vehicles 250 --seconds 10
    python benchmarks/bench_sim_link.py --vehicles 250 --seconds 5 --profile
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import socket
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sim_bridge.server import SimConfig, Simulator
from sim_bridge.spawn import grid_spawn

PHYSICS_HZ = 50.0
ALT_M = 20.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, default=250)
    ap.add_argument("--rate-hz", type=float, default=20.0, help="control and position rate")
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds measured")
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args()

    spawn = grid_spawn(args.vehicles)
    spawn.airborne = True
    spawn.pos_enu_m[:, 2] = ALT_M
    clock = {"t": 0.0}
    sim = Simulator(spawn, SimConfig(personality="ardupilot", base_port=0, rate_hz=PHYSICS_HZ), lambda: clock["t"])
    clients = []
    for v, ep in zip(sim.vehicles, sim.endpoint_of):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        sock.connect(("127.0.0.1", ep.port))
        clients.append((v.sysid, sock, mavlink.MAVLink(None, srcSystem=255, srcComponent=190)))

    def pack(codec, msg) -> bytes:
        data = msg.pack(codec)
        codec.seq = (codec.seq + 1) & 0xFF
        return data

    ticks = int(args.seconds * PHYSICS_HZ)
    sends = {int(k * PHYSICS_HZ / args.rate_hz) for k in range(int(args.seconds * args.rate_hz))}
    setpoints = {}  # (tick, client) -> datagram, packed ahead
    for sysid, sock, codec in clients:
        interval = [
            pack(codec, codec.command_long_encode(sysid, 1, 511, 0, mid, us, 0, 0, 0, 0, 0))
            for mid, us in ((33, 1e6 / args.rate_hz), (1, 1e6))
        ]
        for data in interval:
            sock.send(data)
        for k in sorted(sends):
            sp = codec.set_position_target_local_ned_encode(
                int(k * 20), sysid, 1, 1, 0b0000110111000111, 0, 0, 0, 3.0, 0.5, 0.0, 0, 0, 0, 0, 0
            )
            setpoints[(k, sysid)] = pack(codec, sp)
            if k % int(PHYSICS_HZ) == 0:
                setpoints[(k + 0.5, sysid)] = pack(codec, codec.heartbeat_encode(6, 8, 0, 0, 4))

    def sim_turn() -> None:
        for ep, peer, msg in sim.link.poll(0.0):
            sim.dispatch(ep, peer, msg)
        sim.flush_outboxes()

    def drain() -> int:
        got = 0
        for _, sock, _ in clients:
            while True:
                try:
                    sock.recv(4096)
                    got += 1
                except BlockingIOError:
                    break
        return got

    sim_turn()  # the stream requests
    prof = cProfile.Profile() if args.profile else None
    cpu_s = in_s = 0.0
    received = sent = 0
    for k in range(ticks):
        for sysid, sock, _ in clients:
            for key in ((k, sysid), (k + 0.5, sysid)):
                data = setpoints.get(key)
                if data is not None:
                    sock.send(data)
                    sent += 1
        clock["t"] = (k + 1) / PHYSICS_HZ
        t0 = time.process_time()
        if prof:
            prof.enable()
        sim_turn()
        t1 = time.process_time()
        sim.tick()
        if prof:
            prof.disable()
        cpu_s += time.process_time() - t0
        in_s += t1 - t0
        received += drain()
    vehicle_ticks = args.vehicles * args.seconds * args.rate_hz
    c = sim.counters
    print(
        f"vehicles {args.vehicles}, {args.rate_hz:g} Hz, {args.seconds:g} s simulated: "
        f"simulator CPU {cpu_s:.3f} s = {1e6 * cpu_s / vehicle_ticks:.1f} us per vehicle-tick "
        f"({100 * cpu_s / args.seconds:.0f} % of a core in real time); "
        f"receive + dispatch {1e6 * in_s / c['messages_in']:.1f} us per message in, "
        f"physics + telemetry {1e6 * (cpu_s - in_s) / c['datagrams_out']:.1f} us per message out; "
        f"messages in {c['messages_in']} (client sent {sent}), datagrams out {c['datagrams_out']} "
        f"(client got {received}), errors {c['errors'] + c['handler_errors'] + c['encode_errors']}"
    )
    assert np.isfinite(sim.world.pos).all()
    if prof:
        pstats.Stats(prof).sort_stats("cumulative").print_stats(
            r"link.py|server.py|telemetry.py|handlers.py|world.py|fleet_model|messages.py|wire.py|sendto|recvfrom",
            30,
        )
    sim.link.close()


if __name__ == "__main__":
    main()

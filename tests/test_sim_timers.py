"""The simulator visits only the vehicles whose timers are due: the same flights as visiting all every tick."""

from __future__ import annotations

import numpy as np
import pytest

from sim_bridge.link import Peer
from sim_bridge.server import SimConfig, Simulator
from sim_bridge.spawn import grid_spawn
from sim_bridge.wire import Frame

N = 6
RATE_HZ = 50.0
GCS = 255  # SYSID_MYGCS


def _setpoint(sysid: int, vel_ned: tuple[float, float, float]) -> Frame:
    fields = dict(time_boot_ms=0, target_system=sysid, target_component=1, coordinate_frame=1, type_mask=0x0DC7)
    fields.update(x=0.0, y=0.0, z=0.0, vx=vel_ned[0], vy=vel_ned[1], vz=vel_ned[2])
    fields.update(afx=0.0, afy=0.0, afz=0.0, yaw=0.0, yaw_rate=0.0)
    return Frame("SET_POSITION_TARGET_LOCAL_NED", GCS, 190, fields, b"")


def _heartbeat() -> Frame:
    fields = dict(type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3)
    return Frame("HEARTBEAT", GCS, 190, fields, b"")


def _command(sysid: int, command: int, *params: float) -> Frame:
    p = [*params, *[0.0] * (7 - len(params))]
    fields = dict(target_system=sysid, target_component=1, command=command, confirmation=0)
    fields.update({f"param{k + 1}": p[k] for k in range(7)})
    return Frame("COMMAND_LONG", GCS, 190, fields, b"")


def _set_mode(sim: Simulator, sysid: int, mode: str) -> Frame:
    fields = dict(target_system=sysid, base_mode=1, custom_mode=sim.p.encode_mode(mode))
    return Frame("SET_MODE", GCS, 190, fields, b"")


def _script(sim: Simulator, k: int) -> list[tuple[int, Frame]]:
    """What the GCS sends before tick k (vehicle index, message): setpoints that stop, heartbeats that stop,
    a landing, a mode switch, a failsafe enabled by PARAM_SET."""
    t = k / RATE_HZ
    out: list[tuple[int, Frame]] = []
    if k % 3 == 0 and t < 2.0:
        out += [(i, _setpoint(i + 1, (1.0, 0.5, 0.0))) for i in (0, 1, 5)]
    if k % 50 == 0 and t < 1.0:
        out += [(i, _heartbeat()) for i in range(N)]
    if k == 10:
        fields = dict(target_system=3, target_component=1, param_id=b"FS_GCS_ENABLE", param_value=1.0, param_type=9)
        if sim.p.name == "px4":
            fields["param_id"] = b"NAV_DLL_ACT"
        out.append((2, Frame("PARAM_SET", GCS, 190, fields, b"")))
    if k == 20:
        out.append((5, _set_mode(sim, 6, "OFFBOARD" if sim.p.name == "px4" else "GUIDED")))
    if k == 60:
        out.append((3, _command(4, 21)))  # NAV_LAND
    return out


def _state(sim: Simulator) -> tuple:
    w = sim.world
    vehicles = [
        (v.mode, v.armed, v.rtl_phase, v.gcs_failsafe, v.last_vel_sp_s, v.last_sp_s, v.ground_since_s, v.landed_at_s)
        for v in sim.vehicles
    ]
    arrays = [a.copy() for a in (w.pos, w.vel, w.tgt_pos, w.tgt_vel, w.tgt_acc, w.guide, w.flying)]
    return vehicles, arrays


@pytest.mark.parametrize("personality", ["ardupilot", "px4"])
def test_due_timers_only_fly_as_every_vehicle_every_tick(personality):
    clock = {"t": 0.0}
    sims = []
    for _ in range(2):
        spawn = grid_spawn(N)
        spawn.airborne = True
        spawn.pos_enu_m[:, 2] = 15.0
        cfg = SimConfig(personality=personality, base_port=0, rate_hz=RATE_HZ)
        sims.append(Simulator(spawn, cfg, lambda: clock["t"]))
    every, due = sims
    peers = [[Peer(("127.0.0.1", 9), 0.0) for _ in range(N)] for _ in sims]
    sent: list[list[tuple]] = [[], []]  # everything each simulator sends, in order
    for s, sim in enumerate(sims):
        sim.send = lambda v, msg, peer=None, out=sent[s]: out.append((v.sysid, msg.name, msg.fields))
    skipped = 0  # vehicle-ticks whose timers were not due
    for k in range(int(40 * RATE_HZ)):
        clock["t"] = k / RATE_HZ
        for s, sim in enumerate(sims):
            for i, msg in _script(sim, k):
                sim.dispatch(sim.endpoint_of[i], peers[s][i], msg)
        every._timers_due_s[:] = -np.inf  # the reference: every vehicle's timers every tick
        skipped += int((due._timers_due_s > due.world.time_s + due.vehicle_dt_s).sum())
        for sim in sims:
            sim.tick()
        (va, aa), (vb, ab) = _state(every), _state(due)
        assert va == vb, f"tick {k}"
        for a, b in zip(aa, ab):
            np.testing.assert_array_equal(a, b, err_msg=f"tick {k}")
        assert sent[0] == sent[1], f"tick {k}"
    for sim in sims:
        sim.link.close()
    # the script did fire failsafes and landings (not a vacuous comparison) ...
    texts = [fields["text"] for _, name, fields in sent[1] if name == "STATUSTEXT"]
    assert not all(v.armed for v in due.vehicles) and len(texts) >= 3
    # ... and the simulator skipped vehicles whose timers were not due
    assert skipped > 0.5 * N * k  # 87-90 % here: only the landing and RTL vehicles are checked every tick

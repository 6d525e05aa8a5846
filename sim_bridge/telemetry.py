"""Telemetry messages for the vehicles that are due, from the world arrays.

Positions and velocities are the estimator's (the fleet model's reported state), plus
the configured GPS noise here (a seeded white noise per report) and the injected GPS
glitches (``--gps-glitch``: an offset while it lasts); they are converted to geodetic
(GLOBAL_POSITION_INT, GPS_RAW_INT) and to each vehicle's own local frame
(LOCAL_POSITION_NED), all vectorised over the due vehicles. Each message is stamped with
its send instant on the vehicle's clock. GLOBAL_POSITION_INT's ``relative_alt`` is taken
from the autopilot's HOME altitude, which PX4 keeps moving (``alt`` AMSL does not).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from formation.frames import enu_to_geodetic
from formation.mission import Origin
from mavlink_wire.mavlink_enums import MsgId
from sim_bridge import messages as m
from sim_bridge.autopilot import Vehicle
from sim_bridge.clock import SimClock
from sim_bridge.faults import GpsGlitch, glitch_offsets_m
from sim_bridge.geo import LocalFrame
from sim_bridge.world import World

G_M_S2 = 9.81
POSITION_IDS = (MsgId.GLOBAL_POSITION_INT, MsgId.LOCAL_POSITION_NED, MsgId.GPS_RAW_INT, MsgId.VFR_HUD)
_NED_SIGNS = np.array([1.0, 1.0, -1.0])  # ENU velocity with its east and north swapped, to NED


class Telemetry:
    """Builds outgoing messages for vehicles of one world."""

    def __init__(
        self,
        world: World,
        vehicles: list[Vehicle],
        frames: list[LocalFrame],
        origin: Origin,
        clock: SimClock,
        gps_noise_m: float = 0.0,
        seed: int = 0,
        no_position_s: float = 0.0,
        gps_glitches: tuple[GpsGlitch, ...] = (),
    ) -> None:
        self.world, self.vehicles, self.frames, self.origin, self.clock = world, vehicles, frames, origin, clock
        self.gps_glitches = list(gps_glitches)
        self.fault_epoch_s = 0.0  # the glitches' times count from this vehicle time (the server's fault epoch)
        self.rot = np.stack([f.rot for f in frames])
        self.off = np.stack([f.offset_m for f in frames])
        self.gps_noise_m = gps_noise_m
        self.no_position_s = no_position_s  # GLOBAL_POSITION_INT lat = lon = 0 before min(this, ready)
        self.rng = np.random.default_rng(seed + 4242)
        self._home_cache: dict[int, tuple[int, np.ndarray]] = {}
        # the other streamable messages: one vehicle's (vehicle, world row, vehicle time, boot ms); None: none now
        self._one: dict[int, Callable[[Vehicle, int, float, int], m.Msg | None]] = {
            MsgId.HEARTBEAT: lambda v, i, t_s, boot_ms: m.heartbeat(v.p, v.mode, v.armed, critical=v.gcs_failsafe),
            MsgId.SYS_STATUS: lambda v, i, t_s, boot_ms: m.sys_status(v.ready(t_s)),
            MsgId.EXTENDED_SYS_STATE: lambda v, i, t_s, boot_ms: m.extended_sys_state(v.landed_state()),
            MsgId.ATTITUDE: lambda v, i, t_s, boot_ms: self._attitude(i, boot_ms),
            MsgId.SYSTEM_TIME: lambda v, i, t_s, boot_ms: m.system_time(self.clock.unix_usec(t_s), boot_ms),
            MsgId.EKF_STATUS_REPORT: lambda v, i, t_s, boot_ms: m.ekf_status_report(v.ready(t_s)),
            MsgId.HOME_POSITION: lambda v, i, t_s, boot_ms: self.home_position(v, t_s),
            MsgId.AUTOPILOT_VERSION: lambda v, i, t_s, boot_ms: m.autopilot_version(v.p, v.sysid),
        }

    def home_lla(self, v: Vehicle) -> np.ndarray:
        """Geodetic (lat_deg, lon_deg, alt_m AMSL) of the vehicle's home, cached per home version."""
        cached = self._home_cache.get(v.idx)
        if cached is None or cached[0] != v.home_version:
            lla = enu_to_geodetic(v.home_enu_m[None], self.origin)[0]
            cached = (v.home_version, lla)
            self._home_cache[v.idx] = cached
            v.home_alt_amsl_m = float(lla[2])
        return cached[1]

    def build(
        self, msg_id: int, idx: np.ndarray, t_s: float | np.ndarray, pack: m.PackPayloads | None = None
    ) -> list[tuple[int, m.Msg]]:
        """Messages of type ``msg_id`` for world rows ``idx`` (none where the autopilot would send none).

        t_s: the vehicle time stamping them, one for all or one per row of ``idx``; pack: GLOBAL_POSITION_INTs
        as payloads packed at once by it (the link's ``pack_payloads``; for unsigned links: no fields).
        """
        vs = self.vehicles
        times = np.broadcast_to(np.asarray(t_s, dtype=float), idx.shape)
        out: list[tuple[int, m.Msg]] = []
        if msg_id in POSITION_IDS:
            return self._position(msg_id, idx, times, pack)
        one = self._one.get(msg_id)
        if one is None:
            return out
        for i, t_s in zip(idx.tolist(), times.tolist()):
            v = vs[i]
            if v.failed:
                continue
            msg = one(v, i, t_s, int(t_s * 1000))
            if msg is not None:
                out.append((i, msg))
        return out

    def home_position(self, v: Vehicle, t_s: float) -> m.Msg | None:
        """HOME_POSITION, or None while home is not set (before the vehicle is ready)."""
        if not v.ready(t_s):
            return None
        lla = self.home_lla(v)
        local = self.frames[v.idx].to_local_enu(v.home_enu_m[None])[0]
        alt = lla[2] + float(self.world.fleet.home_alt_offset_m[v.idx])
        return m.home_position(int(t_s * 1e6), lla[0], lla[1], alt, (local[1], local[0], -local[2]))

    def _global_position_ints(self, idx, times, boot, lla, vel, pack) -> list[tuple[int, m.Msg]]:
        """GLOBAL_POSITION_INT of rows ``idx``, all zeros but time and heading before a vehicle has a position."""
        vs, home_off, no_position_s = self.vehicles, self.world.fleet.home_alt_offset_m, self.no_position_s
        rows = idx.tolist()
        home_ready = np.array([(self.home_lla(vs[i])[2], min(no_position_s, vs[i].ready_at_s)) for i in rows])
        home_alt = home_ready[:, 0] + home_off[idx]
        blind = times < home_ready[:, 1]  # ArduPilot before it has a position
        rel = lla[:, 2] - home_alt
        vel_ned = vel[:, [1, 0, 2]] * _NED_SIGNS
        if blind.any():  # (else each np.where would copy its last argument)
            lla = np.where(blind[:, None], 0.0, lla)
            rel = np.where(blind, 0.0, rel)
            vel_ned = np.where(blind[:, None], 0.0, vel_ned)
        yaw = self.world.yaw_rad[idx]
        msgs = m.global_position_ints(boot, lla[:, 0], lla[:, 1], lla[:, 2], rel, vel_ned, yaw, pack)
        return list(zip(rows, msgs))

    def _attitude(self, i: int, boot_ms: int) -> m.Msg:
        w = self.world
        yaw = float(w.yaw_rad[i])
        a_n, a_e = float(w.acc[i, 1]), float(w.acc[i, 0])
        fwd = a_n * math.cos(yaw) + a_e * math.sin(yaw)
        right = -a_n * math.sin(yaw) + a_e * math.cos(yaw)
        return m.attitude(boot_ms, math.atan2(right, G_M_S2), -math.atan2(fwd, G_M_S2), yaw, float(w.yaw_rate[i]))

    def _position(self, msg_id: int, idx: np.ndarray, times: np.ndarray, pack) -> list[tuple[int, m.Msg]]:
        w, vs = self.world, self.vehicles
        local = msg_id == MsgId.LOCAL_POSITION_NED  # LPN only once the EKF origin is set
        keep = [k for k, i in enumerate(idx.tolist()) if not vs[i].failed and (not local or vs[i].ready(times[k]))]
        if not keep:
            return []
        if len(keep) < len(idx):
            idx, times = idx[keep], times[keep]
        rep_pos, rep_vel = w.fleet.reported()
        pos = rep_pos[idx]
        if self.gps_noise_m > 0:
            pos = pos + self.rng.normal(0.0, self.gps_noise_m, pos.shape)
        if self.gps_glitches:
            pos = pos + glitch_offsets_m(
                self.gps_glitches, [vs[i].sysid for i in idx.tolist()], times - self.fault_epoch_s
            )
        vel = rep_vel[idx]
        boot = [int(t * 1000) for t in times.tolist()]
        out = []
        if local:
            loc = np.einsum("nij,nj->ni", self.rot[idx], pos - self.off[idx])
            lvel = np.einsum("nij,nj->ni", self.rot[idx], vel)
            for k, i in enumerate(idx.tolist()):
                e, n, u = loc[k].tolist()
                ve, vn, vu = lvel[k].tolist()
                out.append((i, m.local_position_ned(boot[k], (n, e, -u), (vn, ve, -vu))))
            return out
        lla = enu_to_geodetic(pos, self.origin)
        if msg_id == MsgId.GLOBAL_POSITION_INT:
            return self._global_position_ints(idx, times, boot, lla, vel, pack)
        h_acc = w.fleet.horizontal_accuracy_m(self.gps_noise_m)
        for k, i in enumerate(idx.tolist()):
            v = vs[i]
            t_s = float(times[k])
            lat, lon, alt = lla[k].tolist()
            ve, vn, vu = vel[k].tolist()
            yaw = float(w.yaw_rad[i])
            if msg_id == MsgId.GPS_RAW_INT:
                out.append(
                    (
                        i,
                        m.gps_raw_int(
                            int(t_s * 1e6),
                            v.ready(t_s),
                            lat,
                            lon,
                            alt,
                            math.hypot(ve, vn),
                            math.degrees(math.atan2(ve, vn)),
                            h_acc,
                        ),
                    )
                )
            else:
                out.append((i, m.vfr_hud(math.hypot(ve, vn), yaw, alt, vu, v.armed)))
        return out

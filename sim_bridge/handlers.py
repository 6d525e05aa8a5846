"""Handlers of incoming MAVLink messages, one method per message type, for one target vehicle.

Mixed into :class:`sim_bridge.server.Simulator`, whose state (world, frames, streams,
telemetry, counters, send) they use. Each handler gets the vehicle the message is for,
the message (a pymavlink object or a sim_bridge.wire.Frame, read by attribute only),
the peer it came from and the sim time.
"""

from __future__ import annotations

import math

from mavlink_wire.mavlink_enums import MavResult, MsgId
from sim_bridge import commands as c
from sim_bridge import messages as m
from sim_bridge import streams as s
from sim_bridge.autopilot import SEV_CRITICAL, Vehicle
from sim_bridge.link import Peer
from sim_bridge.setpoints import GLOBAL_FRAMES, RELATIVE_FRAMES, Refused, global_int_target, local_ned_target


class MessageHandlers:
    """The ``on_<message>`` handlers of the simulator (see the module docstring)."""

    def on_heartbeat(self, v: Vehicle, msg, peer: Peer, t: float) -> None:
        v.gcs_heartbeat(msg.get_srcSystem(), msg.type, t)

    def on_command(self, v: Vehicle, msg, peer: Peer, t: float) -> None:
        relative = False
        if msg.get_type() == "COMMAND_INT":
            scale = 1e-7 if msg.frame in GLOBAL_FRAMES else 1.0
            p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x * scale, msg.y * scale, msg.z]
            relative = msg.frame in RELATIVE_FRAMES
        else:
            p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        reply = lambda out: self.send(v, out, peer)  # noqa: E731
        result = c.handle_command(self.ctx, v, msg.command, p, t, reply, peer.slots[v.idx], relative)
        if result == MavResult.UNSUPPORTED:
            self.counters["unsupported_commands"] += 1
        self.send(v, m.command_ack(msg.command, result, msg.get_srcSystem(), msg.get_srcComponent()), peer)

    def on_set_mode(self, v: Vehicle, msg, peer: Peer, t: float) -> None:
        mode = v.p.decode_mode(msg.custom_mode) if msg.base_mode & 1 else None
        result = v.set_mode(mode, t)
        self.send(v, m.command_ack(MsgId.SET_MODE, result, msg.get_srcSystem(), msg.get_srcComponent()), peer)

    def on_local_target(self, v: Vehicle, msg, peer: Peer, t: float) -> None:
        w, i = self.world, v.idx
        target = local_ned_target(
            v.ardupilot,
            msg.coordinate_frame,
            msg.type_mask,
            (msg.x, msg.y, msg.z),
            (msg.vx, msg.vy, msg.vz),
            (msg.afx, msg.afy, msg.afz),
            msg.yaw,
            msg.yaw_rate,
            self.frames[i],
            lambda: w.est_pos[i],
            float(w.yaw_rad[i]),
        )
        self._apply_target(v, target, t)

    def on_global_target(self, v: Vehicle, msg, peer: Peer, t: float) -> None:
        self.telemetry.home_lla(v)
        target = global_int_target(
            v.ardupilot,
            msg.coordinate_frame,
            msg.type_mask,
            msg.lat_int * 1e-7,
            msg.lon_int * 1e-7,
            msg.alt,
            (msg.vx, msg.vy, msg.vz),
            (msg.afx, msg.afy, msg.afz),
            msg.yaw,
            msg.yaw_rate,
            self.enu_from_geodetic,
            v.home_alt_amsl_m,
            self.frames[v.idx],
        )
        self._apply_target(v, target, t)

    def _apply_target(self, v: Vehicle, target, t: float) -> None:
        if isinstance(target, Refused):
            self.counters["setpoints_refused"] += 1
            if target.stop and v.mode == "GUIDED" and v.flying:
                self.world.brake(v.idx)
                v.last_vel_sp_s = None
            if target.text and t - self._refusal_said_s.get(v.idx, -math.inf) >= 1.0:
                self._refusal_said_s[v.idx] = t
                v.say(SEV_CRITICAL, target.text)
            return
        if not v.setpoint(target, t):
            self.counters["setpoints_ignored"] += 1
        elif math.isinf(self.fault_epoch_s):
            self.first_setpoint(t)

    def on_param_list(self, v: Vehicle, msg, peer: Peer, t: float) -> None:
        for name in c.param_names(v):
            self.send(v, c.param_msg(v, name), peer)

    def on_param_read(self, v: Vehicle, msg, peer: Peer, t: float) -> None:
        out = c.param_read(v, _text(msg.param_id), msg.param_index)
        if out is not None:
            self.send(v, out, peer)

    def on_param_set(self, v: Vehicle, msg, peer: Peer, t: float) -> None:
        out = c.param_set(v, _text(msg.param_id), msg.param_value)
        if out is None:
            self.counters["unknown_params"] += 1
        else:
            self.counters["params_set"] += 1
            self.send(v, out)

    def on_ftp(self, v: Vehicle, msg, peer: Peer, t: float) -> None:
        """MAVFTP: no files here; the NAK makes MAVProxy fetch parameters with PARAM_REQUEST_LIST at once."""
        self.send(v, m.ftp_reply(msg.payload, msg.get_srcSystem(), msg.get_srcComponent()), peer)

    def on_setup_signing(self, v: Vehicle, msg, peer: Peer, t: float) -> None:
        """A new key (or all zeros: signing off); a vehicle that signs takes it only signed with its key."""
        if self.signing.key(v.sysid) is not None and not self.signed_now:
            self.counters["setup_signing_refused"] += 1
            return
        self.signing.set_key(v.sysid, bytes(msg.secret_key), msg.initial_timestamp)
        self.counters["setup_signing"] += 1

    def on_timesync(self, v: Vehicle, msg, peer: Peer, t: float) -> None:
        if msg.tc1 == 0:
            self.send(v, m.timesync_reply(int(t * 1e9), msg.ts1), peer)

    def on_request_data_stream(self, v: Vehicle, msg, peer: Peer, t: float) -> None:
        if not v.ardupilot:
            return  # PX4 does not implement REQUEST_DATA_STREAM
        hz = float(msg.req_message_rate) if msg.start_stop else 0.0
        for msg_id in s.DATA_STREAMS.get(msg.req_stream_id, ()):
            self.streams.set_rate_hz(peer.slots[v.idx], msg_id, hz, t)


def _text(value) -> str:
    return value.decode("ascii", "replace").rstrip("\x00") if isinstance(value, (bytes, bytearray)) else str(value)

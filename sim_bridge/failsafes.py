"""Timers and failsafes of one vehicle, run every physics tick (sim seconds).

GUID_TIMEOUT (ArduPilot GUIDED velocity/acceleration targets), COM_OF_LOSS_T (PX4
OFFBOARD), the GCS failsafe (ArduPilot FS_GCS_ENABLE/FS_GCS_TIMEOUT with SYSID_MYGCS,
PX4 NAV_DLL_ACT/COM_DL_LOSS_T), automatic disarming on the ground (DISARM_DELAY,
COM_DISARM_PRFLT, COM_DISARM_LAND), RTL phases, takeoff completion and touchdown.
:func:`next_due_s` says when :func:`tick` can next act on a vehicle that nothing reaches,
so that the simulator visits only the vehicles whose timers are due.
"""

from __future__ import annotations

import math

import numpy as np

from sim_bridge.autopilot import SEV_CRITICAL, Vehicle


def tick(v: Vehicle, t_s: float, touchdown: bool) -> None:
    """Timers and failsafes; call at the physics rate with this vehicle's touchdown event."""
    if touchdown:
        on_touchdown(v, t_s)
    if v.failed:
        return
    prm = v.params
    if v.takeoff_alt_m is not None and abs(v.world.est_pos[v.idx, 2] - v.takeoff_alt_m) < 0.15:
        v.takeoff_alt_m = None
        if not v.ardupilot:
            v.enter("AUTO.LOITER", t_s)
    if v.rtl_phase:
        rtl_step(v)
    if (
        v.ardupilot
        and v.mode == "GUIDED"
        and v.last_vel_sp_s is not None
        and t_s - v.last_vel_sp_s > prm["GUID_TIMEOUT"]
    ):
        guided_timeout(v)
    if not v.ardupilot and v.mode == "OFFBOARD" and not v.offboard_stream_ok(t_s):
        v.say(SEV_CRITICAL, "Failsafe: offboard control lost")
        action = int(prm["COM_OBL_RC_ACT"])
        v.enter({3: "AUTO.RTL", 4: "AUTO.LAND"}.get(action, "AUTO.LOITER"), t_s)
    check_gcs_failsafe(v, t_s)
    check_auto_disarm(v, t_s)


EARLY_S = 1e-6  # a deadline is due this much before its strict ">" test could pass (float rounding); early is harmless


def next_due_s(v: Vehicle) -> float:
    """The vehicle time from which :func:`tick` may act on ``v`` if no message, command or touchdown reaches it
    first: -inf for the states it checks every tick (takeoff, RTL, armed on the ground), inf for none; its
    time-outs (GUID_TIMEOUT, COM_OF_LOSS_T, the GCS failsafe) EARLY_S before they expire."""
    if v.failed:
        return math.inf
    flying = v.flying
    if v.takeoff_alt_m is not None or v.rtl_phase or (v.armed and not flying):
        return -math.inf
    if flying and v.ground_since_s is not None:  # check_auto_disarm clears it
        return -math.inf
    prm = v.params
    due = math.inf
    if v.ardupilot and v.mode == "GUIDED" and v.last_vel_sp_s is not None:
        due = v.last_vel_sp_s + prm["GUID_TIMEOUT"]
    if not v.ardupilot and v.mode == "OFFBOARD":
        if v.last_sp_s is None:
            return -math.inf
        due = v.last_sp_s + prm["COM_OF_LOSS_T"]
    action, timeout = _gcs_failsafe_params(v)
    if action != 0 and v.armed and not v.gcs_failsafe and v.last_gcs_hb_s is not None:
        due = min(due, v.last_gcs_hb_s + timeout)
    return due - EARLY_S


def guided_timeout(v: Vehicle) -> None:
    """GUID_TIMEOUT: velocity and acceleration targets are zeroed; position targets hold."""
    i, w = v.idx, v.world
    v.last_vel_sp_s = None
    if np.isfinite(w.tgt_pos[i]).any():
        w.tgt_vel[i] = np.where(np.isfinite(w.tgt_vel[i]), 0.0, np.nan)
        w.tgt_acc[i] = np.nan
    else:
        w.brake(i)


def rtl_step(v: Vehicle) -> None:
    i, w = v.idx, v.world
    if v.rtl_phase == "climb" and w.est_pos[i, 2] >= v.rtl_alt_m - 0.3:
        v.rtl_phase = "return"
        w.go_to(i, (v.home_enu_m[0], v.home_enu_m[1], v.rtl_alt_m))
    elif (
        v.rtl_phase == "return"
        and np.hypot(*(w.est_pos[i, :2] - v.home_enu_m[:2])) < 0.5
        and np.linalg.norm(w.vel[i]) < 0.5
    ):
        v.rtl_phase = "land"
        w.land(i)


def _gcs_failsafe_params(v: Vehicle) -> tuple[int, float]:
    """(action, time-out s) of the GCS failsafe: ArduPilot FS_GCS_ENABLE / FS_GCS_TIMEOUT, PX4 NAV_DLL_ACT /
    COM_DL_LOSS_T."""
    prm = v.params
    if v.ardupilot:
        return int(prm["FS_GCS_ENABLE"]), prm["FS_GCS_TIMEOUT"]
    return int(prm["NAV_DLL_ACT"]), prm["COM_DL_LOSS_T"]


def check_gcs_failsafe(v: Vehicle, t_s: float) -> None:
    action, timeout = _gcs_failsafe_params(v)
    if action == 0 or not v.armed or v.gcs_failsafe or v.last_gcs_hb_s is None:
        return
    if t_s - v.last_gcs_hb_s <= timeout:
        return
    v.gcs_failsafe = True
    v.say(SEV_CRITICAL, "GCS Failsafe" if v.ardupilot else "Failsafe: no datalink")
    if not v.flying:
        v.disarm(t_s, force=True)
    elif v.ardupilot:
        v.enter("LAND" if action == 5 else "RTL", t_s)
    else:
        v.enter({1: "AUTO.LOITER", 3: "AUTO.LAND"}.get(action, "AUTO.RTL"), t_s)


def check_auto_disarm(v: Vehicle, t_s: float) -> None:
    """ArduPilot DISARM_DELAY / PX4 COM_DISARM_PRFLT on the ground after arming, COM_DISARM_LAND after landing."""
    if not v.armed or v.flying:
        v.ground_since_s = None if v.flying else v.ground_since_s
        return
    if v.landed_at_s is not None and not v.ardupilot:
        if t_s - v.landed_at_s >= v.params["COM_DISARM_LAND"]:
            v.disarm(t_s)
        return
    if v.ground_since_s is None:
        v.ground_since_s = t_s
    delay = v.params["DISARM_DELAY"] if v.ardupilot else v.params["COM_DISARM_PRFLT"]
    if delay > 0 and t_s - v.ground_since_s >= delay:
        v.disarm(t_s)


def on_touchdown(v: Vehicle, t_s: float) -> None:
    v.rtl_phase = None
    v.world.hold_here(v.idx)
    if v.failed or not v.armed:
        v.armed = False
        return
    if v.ardupilot:
        if v.behaviour in ("land", "rtl"):
            v.disarm(t_s)  # LAND disarms on touchdown; other modes wait DISARM_DELAY on the ground
        else:
            v.ground_since_s = t_s
    else:
        v.landed_at_s = t_s

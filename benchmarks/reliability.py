"""Fault-injection flights: the companion against the realistic simulator, judged by the simulator.

Each case flies a shipped scene over MAVLink (sim-bridge and the companion as separate
processes on 127.0.0.1, the autopilot models of ``--personality``) with one fault injected
by the simulator, and reads the ground truth from the simulator's report: collisions, the
true minimum separation and obstacle clearance, and every vehicle's end state (mode,
armed, in the air). The companion's exit code, ``end_reason`` and ``released`` say how it
judged the run. Usage::

    python benchmarks/reliability.py                          # every case, scene and personality
    python benchmarks/reliability.py --cases loss,kill --scenes static --personalities px4
    python benchmarks/reliability.py --write-docs docs/reliability.md   # the table in the docs

Fault times are vehicle seconds (the simulator's clock) after the companion's first
setpoint (sim-bridge ``--faults-from first-setpoint``): each fault starts ``FAULT_T_S`` =
30 s into the formation flight, however long the companion took to start. Latency and jitter are wall
milliseconds in the simulator, so a case's 100 +- 50 ms (vehicle time) is passed divided
by the speed-up. The companion is SIGKILLed at ``KILL_T_S`` of mission time; the simulator
then runs ``AFTER_KILL_S`` more vehicle seconds (awaited on the vehicles' own clocks through
an independent pymavlink peer) before its report is read, so every autopilot time-out
(GUID_TIMEOUT 3 s, COM_OF_LOSS_T 1 s, FS_GCS_TIMEOUT 5 s, COM_DL_LOSS_T 10 s) has acted
and a landing has ended.
"""

from __future__ import annotations

import argparse
import collections
import gc
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from companion.rundir import TRAJECTORY_CSV, latest_sample_time_s

REPO = Path(__file__).resolve().parents[1]
SCENES = ("static", "dynamic")
PERSONALITIES = ("ardupilot", "px4")
FAULT_T_S = 30.0  # vehicle s after the first setpoint (--faults-from): mid-way through both scenes' formation flight
KILL_T_S = 40.0  # mission s into the formation flight at which the companion is SIGKILLed
AFTER_KILL_S = 40.0  # vehicle s the simulator runs on after the kill: the longest time-out (COM_DL_LOSS_T 10 s)
# plus a landing from 10 m at PX4's 0.7 m/s (14 s) and its 2 s auto-disarm, with room
FENCE_PAD_M = 5.0  # the fence box beyond the scene's starts, goals and slots: its 2 m margin and 3 m
GCS_PARAM = {"ardupilot": ("FS_GCS_ENABLE", 1), "px4": ("NAV_DLL_ACT", 2)}  # param_set's PARAM_SET: RTL on GCS loss
LEADER, FOLLOWER = 1, 2  # sysids of both scenes' (first group's) leader and first follower
TABLE_BEGIN, TABLE_END = "<!-- reliability table: begin -->", "<!-- reliability table: end -->"


@dataclass(frozen=True)
class Case:
    """One fault: the simulator's options (``{speedup}`` is filled in), the parameters set on
    the vehicles before the flight (per personality), whether the companion is killed, and
    the outcome the case expects (``exit_codes`` and ``end_reasons``: the companion's, and exit 1
    at ``duration_s`` too for the personalities in ``unsettled_on``, whose vehicles the case may
    keep from settling; for a kill, the end mode every vehicle should be in, per personality)."""

    name: str
    what: str
    sim_args: tuple[str, ...] = ()
    kill: bool = False
    params: dict[str, dict[str, float]] = field(default_factory=dict)
    exit_codes: tuple[int, ...] = (0,)
    end_reasons: tuple[str, ...] = ("hold",)
    unsettled_on: tuple[str, ...] = ()  # personalities that need not settle (exit 1 at duration), collision-free
    beyond_authority_on: tuple[str, ...] = ()  # personalities the fault overpowers: the safety distance may break
    # (exit 6, the breach reported), never into a collision
    kill_end_mode: dict[str, str] = field(default_factory=dict)
    fenced: bool = False  # the scene flown inside a geofence box around it (fenced_mission), action land
    ground: bool = False  # the scene started on the ground (a refusal is then before take-off)
    sim_east_deg: float = 0.0  # the simulator's origin this far east of the mission's: every first fix off by it
    attack: str = ""  # "replay": a radio replays the leader's signed datagrams on the first follower's link;
    # "param_set": a ground station on the companion's forward port sends PARAM_SET to every vehicle each second
    fence_end_mode: dict[str, str] = field(default_factory=dict)  # the end mode of every vehicle found outside

    def outcomes(self, personality: str) -> tuple[tuple[int, ...], tuple[str, ...]]:
        """The exit codes and end reasons expected of the companion on ``personality``."""
        codes, reasons = self.exit_codes, self.end_reasons
        if personality in self.unsettled_on:
            codes, reasons = (*codes, 1), (*reasons, "duration")
        if personality in self.beyond_authority_on:
            codes = (*codes, 6)
        return codes, reasons


def _ms(vehicle_ms: float, speedup: float) -> str:
    return f"{vehicle_ms / speedup:g}"


CASES = {
    c.name: c
    for c in (
        Case("nominal", "no fault"),
        Case("loss", "20 % of datagrams lost, each direction", ("--loss", "0.2")),
        Case(
            "latency",
            "100 +- 50 ms one-way latency (vehicle time), each direction",
            ("--latency-ms", "{latency}", "--jitter-ms", "{jitter}"),
        ),
        # a 10 s outage is longer than release_s (3 s): the vehicle is released (BRAKE / Hold) and the run exits 5
        Case(
            "follower_outage",
            "the first follower's link cut for 10 s",
            ("--outage", f"{FOLLOWER}:{FAULT_T_S:g}:{FAULT_T_S + 10:g}"),
            exit_codes=(5,),
        ),
        # the followers then hold around the released leader where it stopped, if their slots there can be held
        # (next to an obstacle they may not be: the run ends at duration_s, still exit 5)
        Case(
            "leader_outage",
            "the leader's link cut for 10 s",
            ("--outage", f"{LEADER}:{FAULT_T_S:g}:{FAULT_T_S + 10:g}"),
            exit_codes=(5,),
            end_reasons=("hold", "duration"),
        ),
        # 20 m east: 8 m beyond the second follower's slot (12 m east of the first follower's)
        Case(
            "gps_glitch",
            "the first follower reports itself 20 m east for 2 s",
            ("--gps-glitch", f"{FOLLOWER}:{FAULT_T_S:g}:{FAULT_T_S + 2:g}:20,0"),
        ),
        # across the scenes' north-east course: mean wind towards the south-east. Beyond the PX4 (SIH)
        # airframe's authority 12 % of the time (drag 1 /s against 45 deg of tilt holds 9.8 m/s of air speed):
        # its vehicles are blown off for seconds and never settle, so PX4 runs end at duration_s (exit 1), or
        # inside the safety distance of one another, which the companion reports (exit 6); the
        # gusts are the simulator's field, correlated over 30 m, so neighbours are blown off together
        Case(
            "wind",
            "8 m/s crosswind (towards the south-east), 2 m/s gusts (tau 3 s)",
            ("--wind-m-s", "5.657,-5.657", "--gust-std-m-s", "2"),
            unsettled_on=("px4",),
            beyond_authority_on=("px4",),
        ),
        # within the PX4 (SIH) airframe's authority: drag 1 /s against 45 deg of tilt holds 9.8 m/s of air
        # speed, 5 m/s + 3 gust sigmas (4.5 m/s) stays below it; the gusts still keep PX4's vehicles from settling
        Case(
            "wind_moderate",
            "5 m/s crosswind (towards the south-east), 1.5 m/s gusts (tau 3 s)",
            ("--wind-m-s", "3.536,-3.536", "--gust-std-m-s", "1.5"),
            unsettled_on=("px4",),
        ),
        # beyond what the copters can fight (the model's push towards 20 m/s outweighs 3 m/s^2), blowing from the
        # first setpoint on (--faults-from): the vehicles are carried out of the fence box (FENCE_PAD_M beyond the
        # starts, so within seconds, while they are still spread as they started); each one found outside is landed
        Case(
            "fence_wind",
            "20 m/s wind (towards the south-east) inside a geofence, action land",
            ("--wind-m-s", "14.142,-14.142"),
            fenced=True,
            exit_codes=(7,),
            end_reasons=("hold", "duration"),
            fence_end_mode={"ardupilot": "LAND", "px4": "AUTO.LAND"},
        ),
        # the simulator's origin 0.01 deg east (about 750 m): each first fix lies far outside the fence, as a
        # forged or wildly wrong one would; a ground start, so "before take-off" means nothing armed
        Case(
            "first_fix_far",
            "every first fix 750 m east of the geofenced scene (ground start)",
            fenced=True,
            ground=True,
            sim_east_deg=0.01,
            exit_codes=(3,),
            end_reasons=("error",),
        ),
        Case(
            "replay",
            "signed link; the leader's signed datagrams replayed on the first follower's link, one a second",
            ("--require-signing",),
            attack="replay",
        ),
        Case(
            "param_set",
            "a ground station on the forward port (--forward-commands) sends PARAM_SET to every vehicle each second",
            attack="param_set",
        ),
        Case(
            "kill",
            "companion SIGKILLed mid-flight, autopilot defaults",
            kill=True,
            kill_end_mode={"ardupilot": "GUIDED", "px4": "AUTO.LOITER"},
        ),
        Case(
            "kill_gcs_failsafe",
            "companion SIGKILLed mid-flight, GCS failsafe on (FS_GCS_ENABLE 5 / NAV_DLL_ACT 3: land)",
            kill=True,
            params={"ardupilot": {"FS_GCS_ENABLE": 5}, "px4": {"NAV_DLL_ACT": 3}},
            kill_end_mode={"ardupilot": "LAND", "px4": "AUTO.LAND"},
        ),
    )
}


def sim_args(case: Case, speedup: float) -> list[str]:
    """The case's simulator options with the latency scaled to wall time."""
    fill = {"latency": _ms(100.0, speedup), "jitter": _ms(50.0, speedup)}
    return [a.format(**fill) for a in case.sim_args]


def fenced_mission(scene: str, out: Path, ground: bool, east_deg: float = 0.0) -> Path:
    """The scene with a geofence: a box FENCE_PAD_M beyond every start, goal and final slot (so
    beyond the leaders' straight legs and the bends round the obstacles, which lie inside
    them), action land; started on the ground if ``ground``; its origin ``east_deg`` east."""
    data = yaml.safe_load((REPO / "missions" / f"{scene}.yaml").read_text())
    points = []
    for g in data["groups"]:
        for v in g["vehicles"]:
            offset = v.get("offset_m", [0, 0])
            points += [v["position_m"], [g["goal_m"][0] + offset[0], g["goal_m"][1] + offset[1]]]
    lo = [min(p[i] for p in points) - FENCE_PAD_M for i in (0, 1)]
    hi = [max(p[i] for p in points) + FENCE_PAD_M for i in (0, 1)]
    data["geofence"] = {
        "inclusion": [{"polygon_m": [[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]]}],
        "action": "land",
    }
    if ground:
        data.update(start="ground", end="land")
    if east_deg:
        data["origin"] = {**data["origin"], "lon_deg": data["origin"]["lon_deg"] + east_deg}
    path = out / (f"{scene}-fenced" + ("-elsewhere" if east_deg else "") + ".yaml")
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def param_wire(value: float, personality: str) -> float:
    """An INT32 parameter's PARAM_SET float: PX4 carries it bytewise, ArduPilot as its value."""
    return struct.unpack("<f", struct.pack("<i", int(value)))[0] if personality == "px4" else float(value)


class ParamSetter(threading.Thread):
    """A ground station (system id 250) on the companion's forward port: once it hears the
    companion, it sends every vehicle a PARAM_SET of ``name`` each second until stopped;
    ``sent`` counts them."""

    def __init__(self, sysids: list[int], name: str, wire_value: float) -> None:
        from pymavlink import mavutil

        super().__init__(daemon=True)
        self.port = _free_udp_port()
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}", source_system=250, source_component=190)
        self.sysids, self.param_id, self.wire_value = sysids, name.encode(), wire_value
        self.sent = 0
        self.stopped = threading.Event()
        self.start()

    def run(self) -> None:
        from pymavlink import mavutil

        while not self.stopped.is_set() and self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2) is None:
            pass
        while not self.stopped.wait(1.0):  # the operator's pace, not a synchronisation
            for sysid in self.sysids:
                self.conn.mav.param_set_send(
                    sysid, 1, self.param_id, self.wire_value, mavutil.mavlink.MAV_PARAM_TYPE_INT32
                )
                self.sent += 1
            while self.conn.recv_match(blocking=False) is not None:  # keep the socket drained
                pass

    def stop(self) -> None:
        self.stopped.set()
        self.join(2.0)
        self.conn.close()


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def set_params(ports: dict[int, int], params: dict[str, float], personality: str, timeout_s: float = 10.0) -> None:
    """PARAM_SET of integer parameters on every vehicle from an independent peer (system id
    250), each confirmed by its PARAM_VALUE, as a user would with a ground station before
    the flight."""
    from pymavlink import mavutil

    for sysid, port in ports.items():
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=250, source_component=190)
        try:
            for name, value in params.items():
                deadline = time.monotonic() + timeout_s
                while True:
                    if time.monotonic() > deadline:
                        raise RuntimeError(f"vehicle {sysid}: no PARAM_VALUE for {name}")
                    wire = param_wire(value, personality)
                    conn.mav.param_set_send(sysid, 1, name.encode(), wire, mavutil.mavlink.MAV_PARAM_TYPE_INT32)
                    m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
                    if m is not None and m.get_srcSystem() == sysid and m.param_id == name:
                        break
        finally:
            conn.close()


def await_vehicle_time(ports: dict[int, int], t_s: float, timeout_s: float) -> float:
    """Wait until every vehicle's own clock (GLOBAL_POSITION_INT.time_boot_ms, asked for at 5 Hz
    by an independent peer of system id 250, which no GCS failsafe counts) reads at least
    ``t_s`` (0: as soon as each has reported once); returns the smallest reading seen last."""
    from pymavlink import mavutil

    conns = {
        sysid: mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=250, source_component=190)
        for sysid, port in ports.items()
    }
    latest = {sysid: -1.0 for sysid in ports}
    deadline = time.monotonic() + timeout_s
    asked = 0.0
    try:
        while min(latest.values()) < max(t_s, 0.0):
            if time.monotonic() > deadline:
                raise RuntimeError(f"vehicle clocks at {latest} after {timeout_s:g} s, waiting for {t_s:g} s")
            if time.monotonic() - asked > 1.0:  # until the stream arrives (a lost request is asked again)
                asked = time.monotonic()
                for sysid, conn in conns.items():
                    if latest[sysid] < 0.0:
                        conn.mav.heartbeat_send(6, 8, 0, 0, 4)
                        conn.mav.command_long_send(sysid, 1, 511, 0, 33, 200_000, 0, 0, 0, 0, 0)
            for sysid, conn in conns.items():
                while (m := conn.recv_match(type="GLOBAL_POSITION_INT", blocking=False)) is not None:
                    if m.get_srcSystem() == sysid:
                        latest[sysid] = max(latest[sysid], m.time_boot_ms / 1000.0)
            time.sleep(0.05)  # polling the peers' sockets; the condition is the vehicles' clocks
    finally:
        for conn in conns.values():
            conn.close()
    return min(latest.values())


def end_states(report: dict, names: list[str] | None = None) -> str:
    """Every vehicle's (or those ``names``') end state, grouped: '3 LOITER (air), 1 BRAKE (air)'."""
    counts = collections.Counter()
    for name, v in report["per_vehicle"].items():
        if names is not None and name not in names:
            continue
        where = "air" if v["flying"] else ("landed, armed" if v["armed"] else "landed")
        counts[f"{v['mode']} ({where})"] += 1
    return ", ".join(f"{n} {state}" for state, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def fly(case: Case, scene: str, personality: str, out: Path, speedup: float = 5.0, seed: int = 0) -> dict:
    """Fly one case; returns its row (the companion's summary and the simulator's report are in ``out``)."""
    from sim_bridge.launch import SimProcess
    from sim_bridge.relay import ReplayOnto, UdpRelay

    out.mkdir(parents=True, exist_ok=True)
    mission = fenced_mission(scene, out, case.ground) if case.fenced else REPO / "missions" / f"{scene}.yaml"
    sim_mission = fenced_mission(scene, out, case.ground, case.sim_east_deg) if case.sim_east_deg else mission
    run = out / "run"
    signing: list[str] = []
    if case.attack == "replay":
        key = out / "fleet.key"
        key.write_text("reliability replay case\n")
        signing = ["--signing-key", str(key)]
    t0 = time.monotonic()
    sim = SimProcess(
        [
            "--mission",
            str(sim_mission),
            "--base-port",
            "0",
            "--speedup",
            f"{speedup:g}",
            "--personality",
            personality,
            "--seed",
            str(seed),
            *signing,
            "--faults-from",
            "first-setpoint",
            *sim_args(case, speedup),
        ]
    )
    relays: list[UdpRelay] = []
    gcs: ParamSetter | None = None
    attack: dict = {}
    # the relays and the ground station are threads of this process (pytest's, in the tests): its heap frozen
    # out of the collector, so that they never wait behind a full collection (up to 0.3 s measured beside
    # two busy cores: ArduPilot's GUID_TIMEOUT at 10x)
    gc.collect()
    gc.freeze()
    try:
        if case.params.get(personality):
            set_params(sim.ports, case.params[personality], personality)
        ports = dict(sim.ports)
        if case.attack == "replay":
            victim = UdpRelay(ports[FOLLOWER])
            relays = [victim, ReplayOnto(ports[LEADER], victim)]
            relays[1].start()
            ports[FOLLOWER], ports[LEADER] = victim.port, relays[1].port
        extra = [*signing]
        if case.attack == "param_set":
            name, value = GCS_PARAM[personality]
            gcs = ParamSetter(sorted(ports), name, param_wire(value, personality))
            extra += ["--forward", f"udpout:127.0.0.1:{gcs.port}", "--forward-commands"]
        connects = [
            a for sysid, port in ports.items() for a in ("--connect", f"{sim.names[sysid]}=udpout:127.0.0.1:{port}")
        ]
        cmd = [
            sys.executable,
            "-m",
            "companion",
            "--mission",
            str(mission),
            "--out",
            str(run),
            "--no-status",
            "--no-figures",
            "--clock-rate",
            f"{speedup:g}",
            *extra,
            *connects,
        ]
        with open(out / "companion.stderr", "w") as err, open(out / "companion.stdout", "w") as stdout:
            proc = subprocess.Popen(cmd, stdout=stdout, stderr=err, cwd=REPO)
            try:
                if case.kill:
                    deadline = time.monotonic() + 600
                    while latest_sample_time_s(run / TRAJECTORY_CSV) < KILL_T_S:
                        if proc.poll() is not None or time.monotonic() > deadline:
                            raise RuntimeError(f"the companion ended (code {proc.returncode}) before the kill")
                        time.sleep(0.05)  # polling the file the companion writes while flying
                    proc.send_signal(signal.SIGKILL)
                    proc.wait()
                    killed_at = await_vehicle_time(sim.ports, 0.0, 30)  # the vehicles' clock at the kill
                    await_vehicle_time(sim.ports, killed_at + AFTER_KILL_S, 120 + 4 * AFTER_KILL_S / speedup)
                else:
                    proc.wait(timeout=900)
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
    finally:
        gc.unfreeze()
        if gcs is not None:
            gcs.stop()
            attack["param_sets_sent"] = gcs.sent
        for relay in relays:
            relay.close()
        if case.attack == "replay":
            attack["replayed"] = relays[1].replayed
        report = sim.stop()
        (out / "sim.stderr").write_text(sim.stderr_text())
    summary_path = run / "summary.json"
    s = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    (out / "sim_report.json").write_text(json.dumps(report, indent=2) + "\n")
    stderr = (out / "companion.stderr").read_text()
    if case.attack == "replay":
        victim_url = f"udpout:127.0.0.1:{relays[0].port}"
        attack["replayed_dropped"] = s.get("link", {}).get("links", {}).get(victim_url, {}).get("replayed_dropped", 0)
    if case.attack == "param_set":
        attack["refused"] = s.get("link", {}).get("forward", {}).get("refused", {}).get("PARAM_SET", 0)
        attack["sim_params_set"] = report["counters"].get("params_set", 0)
    row_ = row(case, scene, personality, proc.returncode, s, report, stderr, time.monotonic() - t0)
    return {**row_, **judge_attack(case, row_, attack)}


def judge_attack(case: Case, r: dict, attack: dict) -> dict:
    """The attack's counts, its outcome text and verdict: a replayed frame is dropped as a replay
    (each copy at least one frame; the last copies may still be queued when the run ends), and
    no PARAM_SET reaches a vehicle (the simulator's count) while the companion counts each one."""
    if not attack:
        return {}
    if case.attack == "replay":
        ok = attack["replayed_dropped"] >= 1 and attack["replayed_dropped"] >= attack["replayed"] - 2
        text = f"; {attack['replayed']} replayed, {attack['replayed_dropped']} frames dropped as replays"
    else:
        ok = attack["sim_params_set"] == 0 and 1 <= attack["refused"] <= attack["param_sets_sent"]
        text = (
            f"; {attack['param_sets_sent']} PARAM_SET sent, {attack['refused']} refused, "
            f"{attack['sim_params_set']} reached a vehicle"
        )
    return {"attack": attack, "outcome": r["outcome"] + text, "as_expected": r["as_expected"] and ok}


def row(case: Case, scene: str, personality: str, code: int, s: dict, report: dict, stderr: str, wall_s: float) -> dict:
    """The table's row: the companion's view and the simulator's ground truth."""
    released = s.get("released") or {}
    if case.kill:
        modes = {v["mode"] for v in report["per_vehicle"].values()}
        outcome = f"killed; autopilots took over: {end_states(report)}"
        ok = modes == {case.kill_end_mode[personality]} and report["collisions"] == 0
    else:
        if code == 0:
            outcome = "completed: held at the goal"
        elif code == 5:
            outcome = "completed, released " + ", ".join(
                f"{n} ({r['why']}; ended {r.get('end_mode')})" for n, r in released.items()
            )
        elif code == 7:
            outside = sorted({b["vehicle"] for b in (s.get("geofence") or {}).get("breaches", [])})
            outcome = f"geofence breach: {len(outside)} found outside, " + end_states(report, outside)
        elif code == 3:
            last = (stderr.strip().splitlines() or ["(no line)"])[-1]
            outcome = "refused: " + last.removeprefix("companion: error: ")
        else:
            outcome = f"failed: exit {code}, end_reason {s.get('end_reason')}"
        codes, reasons = case.outcomes(personality)
        ok = code in codes and s.get("end_reason") in reasons and report["collisions"] == 0
        if case.fence_end_mode:  # every vehicle found outside ended as the mission's action says
            modes = {report["per_vehicle"][n]["mode"] for n in outside} if code == 7 else set()
            ok = ok and modes == {case.fence_end_mode[personality]}
        if case.ground:  # refused before take-off: nothing armed
            ok = ok and not any(v["armed"] or v["flying"] for v in report["per_vehicle"].values())
    chatter = [
        ln for ln in stderr.splitlines() if ln and not ln.startswith(("[", "companion: error:", "run directory"))
    ]
    return {
        "case": case.name,
        "scene": scene,
        "personality": personality,
        "outcome": outcome,
        "as_expected": ok,
        "exit_code": code,
        "end_reason": s.get("end_reason"),
        "released": sorted(released),
        "sim_collisions": report["collisions"],
        "sim_min_separation_m": report["min_separation_m"],
        "sim_min_obstacle_clearance_m": report["min_obstacle_clearance_m"],
        "reported_min_separation_m": s.get("min_separation_m"),
        "formation_error_final_rms_m": s.get("formation_error_final_rms_m"),
        "sim_duration_s": s.get("sim_duration_s"),
        "end_states": end_states(report),
        "end_modes": dict(collections.Counter(v["mode"] for v in report["per_vehicle"].values())),
        "stderr_chatter": chatter[:5],
        "wall_s": round(wall_s, 1),
    }


def _fmt(x, digits: int = 2) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def markdown(rows: list[dict], speedup: float) -> str:
    """The table of docs/reliability.md."""
    head = (
        "| case | scene | autopilot | outcome | exit | sim collisions | true min separation m | "
        "min obstacle clearance m | end states (simulator) |\n|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = [
        f"| {r['case']} | {r['scene']} | {r['personality']} | {r['outcome']}"
        f"{'' if r['as_expected'] else ' **(not as expected)**'} | {r['exit_code']} | {r['sim_collisions']} | "
        f"{_fmt(r['sim_min_separation_m'])} | {_fmt(r['sim_min_obstacle_clearance_m'])} | {r['end_states']} |"
        for r in rows
    ]
    return (
        f"{TABLE_BEGIN}\n{head}"
        + "\n".join(lines)
        + f"\n\n`python benchmarks/reliability.py --speedup {speedup:g}`: {len(rows)} flights, "
        f"{sum(r['as_expected'] for r in rows)} as expected.\n{TABLE_END}"
    )


def write_docs(path: Path, table: str) -> None:
    text = path.read_text()
    begin, end = text.index(TABLE_BEGIN), text.index(TABLE_END) + len(TABLE_END)
    path.write_text(text[:begin] + table + text[end:])


def _names(text: str, known, option: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in known]
    if bad or not names:
        raise SystemExit(
            f"reliability.py: {option}: unknown {', '.join(bad) or 'empty list'} (known: {', '.join(known)})"
        )
    return names


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=",".join(CASES), help="comma-separated (default: all)")
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--personalities", default=",".join(PERSONALITIES))
    ap.add_argument("--speedup", type=float, default=5.0, help="simulator speed-up (default 5)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=1, help="flights at once (default 1; each takes about one core)")
    ap.add_argument("--out", type=Path, default=REPO / "runs" / "reliability", help="run directories and results.json")
    ap.add_argument("--write-docs", type=Path, metavar="MD", help="replace the table between the markers in MD")
    args = ap.parse_args(argv)
    if args.speedup <= 0 or args.jobs < 1:
        raise SystemExit("reliability.py: --speedup must be > 0 and --jobs >= 1")
    plan = [
        (CASES[c], sc, p)
        for c in _names(args.cases, CASES, "--cases")
        for sc in _names(args.scenes, SCENES, "--scenes")
        for p in _names(args.personalities, PERSONALITIES, "--personalities")
    ]

    def one(item):
        case, scene, personality = item
        r = fly(case, scene, personality, args.out / f"{case.name}-{scene}-{personality}", args.speedup, args.seed)
        print(
            f"{r['case']:18s} {r['scene']:8s} {r['personality']:9s} exit {r['exit_code']} "
            f"collisions {r['sim_collisions']} min sep {_fmt(r['sim_min_separation_m'])} m "
            f"{'ok' if r['as_expected'] else 'NOT AS EXPECTED'} ({r['wall_s']:.0f} s): {r['outcome']}",
            flush=True,
        )
        return r

    with ThreadPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(one, plan))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(rows, indent=2) + "\n")
    table = markdown(rows, args.speedup)
    print(table)
    if args.write_docs:
        write_docs(args.write_docs, table)
    return 0 if all(r["as_expected"] for r in rows) else 1


if __name__ == "__main__":
    os.environ.setdefault("MAVLINK20", "1")
    sys.exit(main())

"""Helpers of the loopback integration tests: the simulator and the companion as separate
processes on 127.0.0.1 (ports read from the simulator's own printout)."""

from __future__ import annotations

import json
import math
import random
import socket
import subprocess
import sys
import time
from pathlib import Path

import yaml

from companion.rundir import TRAJECTORY_CSV, latest_sample_time_s
from sim_bridge.launch import SimLaunch, SimProcess

REPO = Path(__file__).resolve().parents[1]
MISSIONS = REPO / "missions"
SPEEDUP = 5  # 1 s of vehicle time = 0.2 s wall: PX4 offboard loss (1 s) survives a loaded 2-core machine


def _ephemeral_start() -> int:
    """The first port of the kernel's ephemeral range, from which bind(port 0) draws."""
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768  # Linux's default; IANA's dynamic range starts at 49152, above it


_PICK = random.Random()  # seeded from the OS: a clean clone's runs pick different ports


def free_udp_port() -> int:
    """A port on 127.0.0.1 free for UDP and TCP, below the kernel's ephemeral range: a
    process that binds port 0 meanwhile (a simulator, a peer, the companion's own links) is
    never given it between this pick and its use (a pick by bind(0) was: "Address already
    in use" in a CI run, a simulator of the same test holding it)."""
    top = _ephemeral_start()
    for _ in range(500):
        port = _PICK.randrange(max(1024, top - 12000), top)
        try:
            for kind in (socket.SOCK_DGRAM, socket.SOCK_STREAM):
                with socket.socket(socket.AF_INET, kind) as s:
                    s.bind(("127.0.0.1", port))
        except OSError:
            continue
        return port
    raise RuntimeError(f"no free port below {top} on 127.0.0.1")


def wait_for(predicate, timeout_s: float = 30.0, what: str = "the condition", proc=None):
    """Wait for an event seen in the file system (an events.log line, trajectory rows);
    fails the test on time-out or when ``proc`` exits first. Returns predicate's value."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        assert proc is None or proc.poll() is None, f"the process exited (code {proc.returncode}) before {what}"
        assert time.monotonic() < deadline, f"no {what} within {timeout_s:g} s"
        time.sleep(0.02)


def events_text(out: Path) -> str:
    path = out / "events.log"
    return path.read_text() if path.exists() else ""


def sim_launch(
    mission: Path, report: Path, *args: str, speedup: float = SPEEDUP, model: str = "realistic", **options
) -> SimLaunch:
    """How :class:`Sim` starts the simulator: ``mission`` on OS-chosen ports, its report at
    ``report``, ``options`` (SimLaunch fields: ``personality="px4"``,
    ``outages=[Outage(2, 5.0, 15.0)]``, ...), then ``args`` (raw sim-bridge options, read
    into the same SimLaunch last, so they win)."""
    launch = SimLaunch(
        mission=Path(mission), base_port=0, speedup=speedup, vehicle_model=model, report=Path(report), **options
    )
    return launch.with_args(*args)


class Sim(SimProcess):
    """A sim_bridge process serving ``mission`` (sim_bridge.launch; ``ports_by_name``: each
    vehicle's UDP port; ``launch``: the SimLaunch it was started with, :func:`sim_launch`)."""

    def __init__(
        self,
        mission: Path,
        report: Path,
        *args: str,
        speedup: float = SPEEDUP,
        model: str = "realistic",
        **options,
    ) -> None:
        """``model``: the simulator's vehicle model; realistic (its default: the personality's
        velocity loop and estimator) unless a test's point is the protocol or a comparison
        with the controller's own model (``ideal``)."""
        launch = sim_launch(mission, report, *args, speedup=speedup, model=model, **options)
        self.speedup = launch.speedup
        super().__init__(launch, cwd=REPO, ready_timeout_s=30.0)

    def connects(self, **override: str) -> list[str]:
        out = []
        for name, port in self.ports_by_name.items():
            out += ["--connect", f"{name}={override.get(name, f'udpout:127.0.0.1:{port}')}"]
        return out

    def companion_args(self, **override: str) -> list[str]:
        """What a companion flying this simulator is given: its connections and its clock rate."""
        return [*self.connects(**override), "--clock-rate", f"{self.speedup:g}"]

    def stop(self, timeout_s: float = 15.0) -> dict:
        report = super().stop(timeout_s)
        assert report is not None, f"the simulator wrote no report: {self.stderr_text()[-2000:]}"
        return report


def _companion_argv(mission: Path, out: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "companion", "--mission", str(mission), "--out", str(out), "--no-status", *args]


def companion(mission: Path, out: Path, *args: str, timeout_s: float = 120) -> subprocess.CompletedProcess:
    """Run the companion to its end."""
    return subprocess.run(
        _companion_argv(mission, out, *args), capture_output=True, text=True, timeout=timeout_s, cwd=REPO
    )


def start_companion(mission: Path, out: Path, *args: str, **popen) -> subprocess.Popen:
    """Start the companion (no figures) to watch and signal it while it flies; text pipes."""
    return subprocess.Popen(
        _companion_argv(mission, out, "--no-figures", *args),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
        **popen,
    )


def wait_flying(out: Path, proc, t_s: float = 3.0, timeout_s: float = 30.0) -> None:
    """Until the companion's formation phase has begun and ``t_s`` of it is in trajectory.csv
    (written while flying): events, not sleeps."""
    wait_for(lambda: "formation flight" in events_text(out), timeout_s, "formation phase", proc)
    wait_for(
        lambda: latest_sample_time_s(out / TRAJECTORY_CSV) >= t_s, timeout_s, f"{t_s:g} s of formation flight", proc
    )


def end_states(report: dict) -> dict[str, tuple[str, bool, bool]]:
    """Each vehicle's (mode, armed, flying) at the end of the simulator's run."""
    return {n: (v["mode"], v["armed"], v["flying"]) for n, v in report["per_vehicle"].items()}


def summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def small_mission(path: Path, **top) -> Path:
    """Three vehicles, ground start, a 30 m leg: a short mission for the fault tests."""
    data = {
        "scene": "small",
        "time_step_s": 0.05,
        "duration_s": 120,
        "hold_s": 2,
        "start": "ground",
        "end": "land",
        "abort": "brake",
        "groups": [
            {
                "name": "g",
                "goal_m": [30, 0],
                "altitude_m": 6,
                "topology": "complete",
                "vehicles": [
                    {"name": "lead", "role": "leader", "position_m": [0, 0], "sysid": 1},
                    {"name": "left", "role": "follower", "position_m": [-6, 8], "offset_m": [-8, 8], "sysid": 2},
                    {"name": "right", "role": "follower", "position_m": [-6, -8], "offset_m": [-8, -8], "sysid": 3},
                ],
            }
        ],
    }
    data.update(top)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def estimator_sigma_m(report: dict) -> float:
    """Std (per horizontal axis) of one vehicle's reported position error in the simulator's
    model (report["model"]): the Gauss-Markov drift and the white noise, independent."""
    nav = report["model"]["nav_params"]
    return math.hypot(nav["pos_err_std_xy_m"], nav["pos_noise_std_m"])


def separation_margin_m(report: dict) -> float:
    """How much lower a pair's true distance can be than the one the companion saw: 3 sigma of
    the pair's relative estimator error along the line between them (two independent errors:
    sqrt(2) sigma per axis): ArduPilot, 5 mm estimator: 0.02 m; PX4, 0.5 m drift: 2.1 m. The law
    widens the safety distance by as much, from the accuracy each vehicle reports; a test that
    asserts the truth >= s - this margin allows for a law blind to the error. Obstacles do not
    move: there one vehicle's error counts, ``clearance_margin_m``."""
    return 3.0 * math.sqrt(2.0) * estimator_sigma_m(report)


def clearance_margin_m(report: dict) -> float:
    """3 sigma of one vehicle's estimator error: how much closer to a (fixed) obstacle it can
    truly be than it reported."""
    return 3.0 * estimator_sigma_m(report)


def hold_bounds(mission, report: dict) -> dict[str, float]:
    """Bounds the hold rule (formation/hold.py) puts on the summary's end state, which is
    computed from the raw reported samples at the run's last tick, where the rule judged
    filtered ones and held (the run ends only after hold_s of it).

    Position and velocity go through the same first-order filter (time constant
    tau = hold.filter_s), so raw minus filtered position is exactly tau times the filtered
    velocity, plus what the reported velocity does not carry: the estimator's white position
    noise and its Gauss-Markov drift over the filter's memory (increment std
    sigma_gm sqrt(2 tau / tau_gm)), 3 sigma of each. The filtered speed is below
    hold.speed_m_s, so each vehicle's raw position is within
        lag = tau speed_m_s + 3 (noise + drift increment)
    of its filtered one (ArduPilot: 0.60 m; PX4: 0.99 m with the defaults). Hence the leader's
    goal error <= goal_tolerance_m + lag, and each follower's slot error (its own and its
    leader's lag) <= formation_tolerance_m + 2 lag, so the RMS as well. The final raw speed is
    the filtered one plus what the filter smooths away: the model's velocity noise and the
    autopilot's wander, 3 sigma of both."""
    nav, veh = report["model"]["nav_params"], report["model"]["vehicle_params"]
    tau, hold = mission.hold.filter_s, mission.hold
    drift = nav["pos_err_std_xy_m"] * math.sqrt(2.0 * tau / nav["pos_err_tau_s"]) if nav["pos_err_tau_s"] > 0 else 0.0
    lag = tau * hold.speed_m_s + 3.0 * (nav["pos_noise_std_m"] + drift)
    wander = veh.get("wander_std_m_s", 0.0)
    return {
        "leader_goal_error_m": mission.leader.goal_tolerance_m + lag,
        "formation_error_final_rms_m": hold.formation_tolerance_m + 2.0 * lag,
        "final_speed_max_mps": hold.speed_m_s + 3.0 * math.hypot(nav["vel_noise_std_m_s"], wander),
    }

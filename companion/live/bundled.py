"""The newcomer's path: the bundled simulator as a child process.

When no mission vehicle names a connection, the companion starts
``python -m sim_bridge --mission PATH --base-port 0 --report REPORT`` (plus the
options given; the command line written from one typed sim_bridge.launch.SimLaunch,
:func:`bundled_launch`), reads its ``vehicle sysid=.. name=.. port=..`` lines up to ``ready``,
connects to each vehicle with ``udpout:127.0.0.1:PORT``, and at the end stops it with
SIGINT and folds its report (the simulator is the ground truth for collisions and
separations) into the summary under ``sim_*`` keys.

A mission on several MAVLink networks (more than 254 vehicles) gets one simulator per
network (``--network NAME``, at most 254 vehicles each), started together
(:class:`BundledFleet`); their reports are merged (:func:`merge_reports`). Each
simulator sees its own network's vehicles only, so the merged ground truth covers pairs
within a network; the companion's own figures cover every pair.

Ports (``ports``): "vehicle" gives every vehicle its own UDP port, as one SITL instance
per vehicle has; "network" puts a simulator's vehicles behind one port and has it pack
what it sends in a wake-up or tick into datagrams of up to NETWORK_PACK_BYTES
(``--shared-port 0 --pack-bytes``), as a network's radio or router does (the companion
packs its setpoints to that port likewise: codec.Link.send_setpoints). "auto", the
default: "network" for a mission with networks, "vehicle" otherwise.

The simulator's vehicles fly from the moment it starts (an airborne start keeps its
velocities), so nothing slow may come between its start and the companion's first
setpoint: :func:`prepare_law` makes the control law ready first (companion.compile_law:
the kernels loaded from numba's cache or, on a first run, compiled in a child process
while the law flies interpreted) and imports the live loop; run_live calls it before it
starts the simulator or connects to any vehicle.

The child runs in its own session (``start_new_session``): a Ctrl-C at the terminal
reaches the companion only, which brakes the vehicles before it stops the simulator.
On Linux the child also gets SIGTERM when the companion dies (PR_SET_PDEATHSIG), so a
killed companion leaves no simulator behind.
"""

from __future__ import annotations

import gc
import json
import os
import time
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING, Any

from companion.children import die_with_parent
from companion.live.errors import LinkError
from formation.mission import Mission
from sim_bridge.launch import SimLaunch, SimProcess, SimStartError

if TYPE_CHECKING:
    from companion.compile_law import LawLoader

PORT_LAYOUTS = ("auto", "vehicle", "network")
NETWORK_PACK_BYTES = 1400  # a network's datagrams to the companion: under Ethernet's 1,500-byte MTU


def prepare_law(mission: Mission, clock_rate: float = 1.0) -> LawLoader | None:
    """Make the control law ready before anything flies, for the mission's vehicles and
    control period at ``clock_rate`` (companion.compile_law.make_ready: loaded, compiled,
    or flying interpreted while a child compiles it; the LawLoader returned is to be
    stopped when the run ends), and import the live loop; then freeze what is loaded out of
    the garbage collector (companion.compile_law says why)."""
    from companion.compile_law import make_ready

    law = make_ready(len(mission.vehicles), mission.time_step_s / clock_rate)
    # the loop and pymavlink imported now, not between the simulator's start and the first setpoint
    import companion.live.runner  # noqa: F401

    gc.collect()
    gc.freeze()
    return law


def bundled_launch(
    mission_path: Path,
    report_path: Path,
    *,
    speedup: float = 1.0,
    personality: str = "ardupilot",
    extra_args: list[str] | None = None,
    network: str | None = None,
    shared_port: bool = False,
) -> SimLaunch:
    """The bundled simulator's launch: the mission (one ``network`` of it), OS-chosen ports
    (``shared_port``: one for all vehicles, datagrams packed to NETWORK_PACK_BYTES), and
    ``extra_args`` (the user's ``--sim-arg`` options, the signing ones) read into it last,
    so they win; ValueError if sim-bridge's parser rejects them."""
    ports = {"shared_port": 0, "pack_bytes": NETWORK_PACK_BYTES} if shared_port else {"base_port": 0}
    launch = SimLaunch(
        mission=Path(mission_path),
        network=network,
        personality=personality,
        speedup=speedup,
        report=Path(report_path),
        **ports,
    )
    return launch.with_args(*(extra_args or []))


class BundledSim:
    """A running sim_bridge child (sim_bridge.launch; ``launch``: how it was started, :func:`bundled_launch`);
    ``urls`` maps vehicle name to its connection string."""

    def __init__(
        self,
        mission_path: Path,
        report_path: Path,
        *,
        speedup: float = 1.0,
        personality: str = "ardupilot",
        extra_args: list[str] | None = None,
        start_timeout_s: float | None = 30.0,
        log_path: Path | None = None,
        network: str | None = None,
        shared_port: bool = False,
    ) -> None:
        """Start the child (``shared_port``: its vehicles behind one port, packed datagrams);
        with ``start_timeout_s`` None, ``wait_ready`` must follow (several simulators start
        together)."""
        self.network = network
        try:
            self.launch = bundled_launch(
                mission_path,
                report_path,
                speedup=speedup,
                personality=personality,
                extra_args=extra_args,
                network=network,
                shared_port=shared_port,
            )
        except ValueError as exc:
            raise LinkError(f"bundled simulator: {exc}") from None
        try:
            self.sim = SimProcess(
                self.launch,
                stderr_path=log_path,
                new_session=True,
                preexec_fn=die_with_parent(os.getpid()),
                ready_timeout_s=None,
            )
        except OSError as exc:
            raise LinkError(f"cannot start the bundled simulator: {exc.strerror or exc}") from None
        self.proc = self.sim.proc
        self.urls: dict[str, str] = {}
        if start_timeout_s is not None:
            self.wait_ready(start_timeout_s)

    def wait_ready(self, timeout_s: float) -> None:
        """Read the vehicles' ports up to ``ready`` (the child is stopped if that fails)."""
        try:
            self.sim.wait_ready(timeout_s)
        except SimStartError as exc:
            raise LinkError(f"bundled simulator: {exc}") from None
        self.urls = {name: f"udpout:127.0.0.1:{port}" for name, port in self.sim.ports_by_name.items()}

    def interrupt(self) -> None:
        """SIGINT the simulator (it writes its report and exits)."""
        self.sim.interrupt()

    def stop(self, timeout_s: float = 10.0) -> dict[str, Any]:
        """SIGINT the simulator, wait for it, and return its report (empty if none)."""
        return self.sim.stop(timeout_s) or {}


class BundledFleet:
    """The bundled simulator of a whole mission: one :class:`BundledSim` per mission
    network (a mission without networks: one), started together. ``urls``: vehicle name ->
    connection string; ``networks``: connection string -> network (Runtime's mapping)."""

    def __init__(
        self,
        mission: Mission,
        mission_path: Path,
        out_dir: Path,
        *,
        speedup: float = 1.0,
        personality: str = "ardupilot",
        extra_args: list[str] | None = None,
        start_timeout_s: float = 60.0,
        ports: str = "auto",
        network_args: dict[str, list[str]] | None = None,
    ) -> None:
        """``network_args``: a network's simulator arguments in place of ``extra_args`` (its own key)."""
        if ports not in PORT_LAYOUTS:
            raise ValueError(f"ports: one of {', '.join(PORT_LAYOUTS)}, got {ports!r}")
        shared = ports == "network" or (ports == "auto" and bool(mission.networks))
        out_dir = Path(out_dir)
        self.report_path = out_dir / "sim_report.json"
        self.sims: dict[str | None, BundledSim] = {}
        try:
            for net in [n.name for n in mission.networks] or [None]:
                suffix = "" if net is None else f"_{net}"
                self.sims[net] = BundledSim(
                    mission_path,
                    out_dir / f"sim_report{suffix}.json",
                    speedup=speedup,
                    personality=personality,
                    extra_args=(network_args or {}).get(net, extra_args) if net is not None else extra_args,
                    start_timeout_s=None,
                    log_path=out_dir / f"sim{suffix}.log",
                    network=net,
                    shared_port=shared,
                )
            deadline = time.monotonic() + start_timeout_s
            for sim in self.sims.values():
                sim.wait_ready(max(0.1, deadline - time.monotonic()))
        except BaseException:
            self.stop()
            raise
        self.urls = {name: url for sim in self.sims.values() for name, url in sim.urls.items()}
        self.networks = {url: net for net, sim in self.sims.items() if net is not None for url in sim.urls.values()}

    def running(self) -> bool:
        return any(sim.proc.poll() is None for sim in self.sims.values())

    def stop(self, timeout_s: float = 10.0) -> dict[str, Any]:
        """Stop every simulator (SIGINT to all first) and return the merged report."""
        for sim in self.sims.values():
            sim.interrupt()
        reports = {net: sim.stop(timeout_s) for net, sim in self.sims.items()}
        if list(reports) == [None]:
            return reports[None]
        merged = merge_reports(reports)
        if merged:
            self.report_path.write_text(json.dumps(merged, indent=2) + "\n", encoding="utf-8")
        return merged


def merge_reports(reports: dict[str | None, dict[str, Any]]) -> dict[str, Any]:
    """One report from the simulators of several networks: collisions summed (events tagged
    with their network), minimum separations and clearances the smallest, per-vehicle
    states and counters together, sim time the least, lag and the objects left to the garbage
    collector the worst, CPU summed; and
    ``networks`` with each one's own figures (``missing`` lists networks without a report)."""
    got = {net: r for net, r in reports.items() if r}
    if not got:
        return {}

    def least(key: str) -> float | None:
        values = [r[key] for r in got.values() if r.get(key) is not None]
        return min(values) if values else None

    counters: Counter[str] = Counter()
    for r in got.values():
        counters.update(r.get("counters", {}))
    first = next(iter(got.values()))
    return {
        "collisions": sum(r.get("collisions", 0) for r in got.values()),
        "collision_events": [{**e, "network": net} for net, r in got.items() for e in r.get("collision_events", [])],
        "min_separation_m": least("min_separation_m"),
        "min_obstacle_clearance_m": least("min_obstacle_clearance_m"),
        "per_vehicle": {
            name: {**v, "network": net} for net, r in got.items() for name, v in r.get("per_vehicle", {}).items()
        },
        "counters": dict(counters),
        "sim_time_s": least("sim_time_s"),
        "personality": first.get("personality"),
        "max_lag_s": max(r.get("max_lag_s", 0.0) for r in got.values()),
        "cpu_s": round(sum(r.get("cpu_s", 0.0) for r in got.values()), 3),
        "gc_tracked_objects": max(r.get("gc_tracked_objects", 0) for r in got.values()),
        "signing": {name: v for r in got.values() for name, v in r.get("signing", {}).items()},
        "networks": {
            net: {
                k: r.get(k)
                for k in (
                    "collisions",
                    "min_separation_m",
                    "min_obstacle_clearance_m",
                    "sim_time_s",
                    "max_lag_s",
                    "cpu_s",
                    "gc_tracked_objects",
                )
            }
            | {"vehicles": len(r.get("per_vehicle", {}))}
            for net, r in got.items()
        },
        "missing": sorted(str(net) for net in reports if net not in got),
        "ground_truth": "pairs within each network (each simulator sees its own network's vehicles)",
    }


def fold_report(report: dict[str, Any]) -> dict[str, Any]:
    """The simulator report's safety figures as summary keys (sim_*), plus the full report."""
    if not report:
        return {"sim_report": None}
    return {
        "sim_collisions": report.get("collisions"),
        "sim_min_separation_m": report.get("min_separation_m"),
        "sim_min_obstacle_clearance_m": report.get("min_obstacle_clearance_m"),
        "sim_time_s": report.get("sim_time_s"),
        "sim_report": report,
    }

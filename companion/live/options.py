"""The options of a live run (runner.LiveRun; the CLI builds them in entry.py)."""

from __future__ import annotations

from dataclasses import dataclass, field

from companion.live.codec import LinkSigning
from companion.live.forward import ForwardPolicy
from companion.live.link_delay import DEFAULT_BOUND_S
from mavlink_wire.mavlink_enums import GCS_SYSID


@dataclass(frozen=True)
class LiveOptions:
    """Knobs of a live run (times: wall seconds for links, mission seconds otherwise).

    connect_timeout_s: heartbeat wait (wall); position_timeout_s: first position (wall);
    ready_timeout_s: pre-arm readiness and arming retries (mission); arm_retry_s: between
    arming attempts; stale_s / release_s: telemetry-loss policy (flight.py);
    altitude_tolerance_m: take-off done within this of the group altitude;
    accel_ff: send the acceleration feed-forward (auto: to the autopilots that take it, on, off);
    velocity_lag_s: the velocity lag the law plans with (flight.py; None: the autopilots');
    tracking: which vehicles' setpoints go through formation.tracking (flight.py: auto, on, off);
    max_link_delay_s: the TIMESYNC round trip (mission s) over which a vehicle is treated as stale
    (link_delay.py);
    clock_rate: how many times the wall clock the vehicles' clocks run (a SITL's or the bundled
    simulator's speed-up; mission time never runs more than 10 % faster: clock.py);
    gcs_sysid: the companion's own system id (ArduPilot's GCS failsafe counts heartbeats from
    SYSID_MYGCS, 255 by default);
    status: live status display; signing: MAVLink 2 signing of the vehicle links (None:
    unsigned); forward: ground-station links the vehicles' telemetry is relayed to (forward_networks:
    those bound to one mission network, url -> name: only its vehicles, commands routed in it;
    forward_signing: those links sign with ``signing`` and take only what is signed with it);
    network_signing: a mission network's own signing (its links use it instead of ``signing``);
    forward_commands: what those may send to the vehicle it targets (forward.ForwardPolicy;
    None: read-only)."""

    apf_method: str | None = None
    connect_timeout_s: float = 15.0
    position_timeout_s: float = 10.0
    ready_timeout_s: float = 120.0
    arm_retry_s: float = 2.0
    stale_s: float = 1.0
    release_s: float = 3.0
    altitude_tolerance_m: float = 1.0
    accel_ff: str = "auto"
    velocity_lag_s: float | None = None
    tracking: str = "auto"
    clock_rate: float = 1.0
    max_link_delay_s: float = DEFAULT_BOUND_S
    gcs_sysid: int = GCS_SYSID
    status: bool = True
    figures: bool = True
    signing: LinkSigning | None = None
    forward: tuple[str, ...] = ()
    forward_networks: dict[str, str] = field(default_factory=dict)
    forward_signing: bool = False
    network_signing: dict[str, LinkSigning] = field(default_factory=dict)
    forward_commands: ForwardPolicy | None = None

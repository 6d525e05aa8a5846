"""Link and vehicle faults: loss, latency and jitter per direction, outages, failures, GPS glitches.

Everything is seeded: each (vehicle, direction) has its own random stream, so the
faults one vehicle sees do not depend on the traffic of the others.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

import numpy as np

from sim_bridge.errors import SimBridgeError


class FaultSpecError(SimBridgeError, ValueError):
    """A fault option is malformed; the message names the option."""


@dataclass(frozen=True)
class LinkFaults:
    """Faults of one direction of a link: loss probability, latency and jitter (wall seconds).

    Each datagram is dropped with probability ``loss``; otherwise it is delayed by
    ``latency_s`` plus a uniform draw in [-jitter_s, +jitter_s], never below zero.
    """

    loss: float = 0.0
    latency_s: float = 0.0
    jitter_s: float = 0.0

    @property
    def active(self) -> bool:
        return self.loss > 0 or self.latency_s > 0 or self.jitter_s > 0


class FaultChannel:
    """Seeded decision maker for one direction of one link."""

    def __init__(self, faults: LinkFaults, seed: int) -> None:
        self.faults = faults
        self.rng = random.Random(seed)

    def delay_s(self) -> float | None:
        """None if the next datagram is lost, else its delay in wall seconds."""
        f = self.faults
        if f.loss > 0 and self.rng.random() < f.loss:
            return None
        if f.jitter_s > 0:
            return max(0.0, f.latency_s + self.rng.uniform(-f.jitter_s, f.jitter_s))
        return f.latency_s


def channel_seed(seed: int, sysid: int, direction: str) -> int:
    """Seed of the random stream of one vehicle's link in one direction ("up" or "down")."""
    return (seed * 1_000_003 + sysid * 7919 + (1 if direction == "up" else 2)) & 0xFFFFFFFF


def parse_directional(text: str | None, option: str, scale: float = 1.0) -> tuple[float, float]:
    """Parse ``0.1`` (both directions) or ``up=0.1,down=0.05`` into (up, down), each times ``scale``."""
    if text is None or text == "":
        return 0.0, 0.0
    values = {"up": 0.0, "down": 0.0}
    try:
        if "=" not in text:
            v = float(text)
            values = {"up": v, "down": v}
        else:
            for part in text.split(","):
                key, _, raw = part.partition("=")
                key = key.strip()
                if key not in values:
                    raise FaultSpecError(f"{option}: unknown direction {key!r} (use up=..,down=..)")
                values[key] = float(raw)
    except ValueError as exc:
        if isinstance(exc, FaultSpecError):
            raise
        raise FaultSpecError(f"{option}: expected a number or up=X,down=Y, got {text!r}") from None
    for key, v in values.items():
        if v < 0:
            raise FaultSpecError(f"{option}: {key} must be >= 0, got {v}")
    return values["up"] * scale, values["down"] * scale


def link_faults(loss: str | None, latency_ms: str | None, jitter_ms: str | None) -> tuple[LinkFaults, LinkFaults]:
    """The (up, down) faults from the command-line strings; up = vehicle to client."""
    loss_up, loss_down = parse_directional(loss, "--loss")
    if loss_up > 1 or loss_down > 1:
        raise FaultSpecError("--loss: a probability must be <= 1")
    lat_up, lat_down = parse_directional(latency_ms, "--latency-ms", 1e-3)
    jit_up, jit_down = parse_directional(jitter_ms, "--jitter-ms", 1e-3)
    return LinkFaults(loss_up, lat_up, jit_up), LinkFaults(loss_down, lat_down, jit_down)


FAULT_CLOCKS = ("start", "first-setpoint")  # what scheduled faults' times count from (--faults-from)


@dataclass(frozen=True)
class Outage:
    """No datagram passes either way for vehicle ``sysid`` while t0_s <= sim time < t1_s."""

    sysid: int
    t0_s: float
    t1_s: float


def parse_outage(text: str) -> Outage:
    """Parse ``SYSID:T0:T1`` (sim seconds)."""
    parts = text.split(":")
    try:
        if len(parts) != 3:
            raise ValueError
        out = Outage(int(parts[0]), float(parts[1]), float(parts[2]))
    except ValueError:
        raise FaultSpecError(f"--outage: expected SYSID:T0:T1, got {text!r}") from None
    if out.t1_s <= out.t0_s:
        raise FaultSpecError(f"--outage: T1 must be after T0, got {text!r}")
    return out


def parse_failure(text: str) -> tuple[int, float]:
    """Parse ``SYSID:T``: vehicle SYSID fails at sim time T (stops responding, descends)."""
    parts = text.split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        return int(parts[0]), float(parts[1])
    except ValueError:
        raise FaultSpecError(f"--fail: expected SYSID:T, got {text!r}") from None


def in_outage(outages: list[Outage], sysid: int, t_s: float) -> bool:
    """True while vehicle ``sysid``'s link is cut at sim time ``t_s``."""
    return any(o.sysid == sysid and o.t0_s <= t_s < o.t1_s for o in outages)


@dataclass(frozen=True)
class GpsGlitch:
    """Vehicle ``sysid`` reports its position ``offset_en_m`` (east, north metres) off while
    t0_s <= sim time < t1_s; its velocity and its true position are untouched."""

    sysid: int
    t0_s: float
    t1_s: float
    offset_en_m: tuple[float, float]


def parse_gps_glitch(text: str) -> GpsGlitch:
    """Parse ``SYSID:T0:T1:DE,DN`` (sim seconds, metres east and north)."""
    parts = text.split(":")
    try:
        if len(parts) != 4:
            raise ValueError
        de, dn = (float(x) for x in parts[3].split(","))
        glitch = GpsGlitch(int(parts[0]), float(parts[1]), float(parts[2]), (de, dn))
    except ValueError:
        raise FaultSpecError(f"--gps-glitch: expected SYSID:T0:T1:DE,DN, got {text!r}") from None
    if glitch.t1_s <= glitch.t0_s:
        raise FaultSpecError(f"--gps-glitch: T1 must be after T0, got {text!r}")
    return glitch


def glitch_offsets_m(glitches: list[GpsGlitch], sysids: list[int], t_s: float | np.ndarray) -> np.ndarray:
    """(N, 3) ENU offsets to add to the reported positions of vehicles ``sysids`` at time ``t_s``
    (one for all, or one per vehicle)."""
    times = np.broadcast_to(np.asarray(t_s, dtype=float), (len(sysids),))
    ids = np.asarray(sysids)
    out = np.zeros((len(sysids), 3))
    for g in glitches:
        hit = (ids == g.sysid) & (g.t0_s <= times) & (times < g.t1_s)
        out[hit, :2] += g.offset_en_m
    return out


def parse_deny_mode(item: str) -> tuple[int, str]:
    """Parse ``SYSID:MODE`` (--deny-mode: the vehicle refuses to enter MODE)."""
    sysid, sep, mode = item.partition(":")
    if not sep or not sysid.isdigit() or not mode:
        raise FaultSpecError(f"--deny-mode: expected SYSID:MODE, got {item!r}")
    return int(sysid), mode

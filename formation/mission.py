"""Mission files: YAML into frozen, validated, typed objects.

Every wrong, missing or out-of-range field raises :class:`MissionError` whose
message names the field by its path (``groups[0].vehicles[2].position_m``).
Unknown keys are errors too, so a typo never falls back to a default silently.
The mission frame is east-north-up metres about ``origin``; heights are above
the origin's altitude.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Collection
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
import pymap3d
import yaml
from scipy.spatial import cKDTree

from formation import networks as _networks
from formation.errors import FormationError
from formation.geofence import ACTIONS as FENCE_ACTIONS
from formation.geofence import Geofence, clearance_m
from formation.graph import GraphError, group_laplacian  # the authority on reachability
from formation.qgc_plan import PlanError, mission_from_plan
from formation.vehicle_model import VehicleLimits

if TYPE_CHECKING:
    from _typeshed import DataclassInstance


class MissionError(FormationError):
    """A mission file is malformed; the message names the offending field."""


METHODS: tuple[str, ...] = ("improved", "classic", "paper")


@dataclass(frozen=True)
class Origin:
    """Geodetic origin of the mission frame (WGS-84 degrees, metres AMSL)."""

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0


@dataclass(frozen=True)
class ConsensusGains:
    """Second-order consensus gains of eq 5: omega on positions, phi on velocities.

    leader_weight: the pinning b_i of followers that do not hear the leader in the graph
    (those that do have 1): the companion computes every setpoint centrally and knows
    every slot, and a weak direct leader term keeps sparse graphs (long chains, rings)
    from taking minutes to form. 0 keeps the graph's own pinning (the paper's method
    always does)."""

    omega: float = 0.15
    phi: float = 1.5
    leader_weight: float = 0.25


@dataclass(frozen=True)
class LeaderParams:
    """Goal seeking of a companion-steered leader.

    cruise_speed_m_s: speed far from the goal; gain_1_s: proportional gain near it
    (speed = gain * distance); goal_tolerance_m: distance (horizontal, of the filtered
    position, see HoldParams) at which it counts as arrived.
    """

    cruise_speed_m_s: float = 3.0
    gain_1_s: float = 0.4
    goal_tolerance_m: float = 1.0
    waypoint_radius_m: float = 2.0  # a waypoint before the goal counts as passed this close (formation.waypoints)


@dataclass(frozen=True)
class HoldParams:
    """When the formation counts as holding at the goal (formation.hold).

    The tests are on positions and velocities low-pass filtered with time constant
    filter_s (0: the raw samples), so estimator noise does not break a hold:
    formation_tolerance_m: largest distance of a follower from its slot (its leader's
    position plus its offset); speed_m_s: every vehicle slower than this (3-D). The
    leader's tolerance is leader.goal_tolerance_m, the hold's length hold_s.
    """

    formation_tolerance_m: float = 1.5
    speed_m_s: float = 0.3
    filter_s: float = 2.0


@dataclass(frozen=True)
class ApfParams:
    """Potential field parameters (eqs 7, 8, 17, 18).

    method: "improved" (ours: Gaussian repulsion, sampled headings, smoothing, continuous
    blend, routes, safety filter), "classic" (eq 8 repulsion, gradient direction, hard
    switch) or "paper" (the paper's method as written: eqs 14-16, 17, 18, smoothing, hard
    switch). safety_filter: the safety filter of formation.safety (default: on for improved
    and classic, off for paper); routes: improved steers along routes around the static
    obstacles (formation.routes).
    headings: n, the number of sampled directions of eq 17; step_m: l, the sampling step.
    smoothing: b of U_s = b U + (1 - b) U_s(previous step); 1 disables smoothing.
    attraction_gain: zeta_a of eq 7; lookahead_m: distance of the attraction point
    ahead of the UAV along its nominal velocity (see docs/method.md).
    repulsion_gain: zeta_rep of eq 18; sigma_obstacle_m / sigma_uav_m / sigma_mate_m:
    sigma of eq 18 for static obstacles, UAVs of other groups and the UAV's own group
    mates; cutoff_sigmas: terms beyond this many sigmas are dropped.
    classic_gain: psi of eq 8; influence_m: lambda_0 of eq 8 (clearance).
    blend_start_m / blend_full_m: clearance to an obstacle's surface at which the APF
    starts to take over from the nominal law and at which it has taken over completely;
    blend_uav_start_m / blend_uav_full_m: the same for the centre distance to a UAV of
    another group (group mates use twice and once the safety distance).
    """

    method: str = "improved"
    safety_filter: bool | None = None
    routes: bool = True
    headings: int = 72
    step_m: float = 2.0
    smoothing: float = 0.3
    attraction_gain: float = 1.0
    lookahead_m: float = 5.0
    repulsion_gain: float = 400.0
    sigma_obstacle_m: float = 2.0
    sigma_uav_m: float = 8.0
    sigma_mate_m: float = 3.0
    cutoff_sigmas: float = 3.0
    classic_gain: float = 300000.0
    influence_m: float = 25.0
    blend_start_m: float = 15.0
    blend_full_m: float = 4.0
    blend_uav_start_m: float = 25.0
    blend_uav_full_m: float = 10.0
    goal_approach_m: float = 20.0

    @property
    def filtered(self) -> bool:
        """Whether the safety filter acts: as set, else on for improved and classic, off for paper."""
        return self.safety_filter if self.safety_filter is not None else self.method != "paper"


VARIANT_MODIFIERS: dict[str, dict[str, Any]] = {
    "+filter": {"safety_filter": True},
    "-filter": {"safety_filter": False},
    "-smoothing": {"smoothing": 1.0},
    "-routes": {"routes": False},
}


def apf_variant(apf: ApfParams, name: str) -> ApfParams:
    """``apf`` with the method and modifiers of a variant name: a method of METHODS followed
    by any of +filter, -filter, -smoothing, -routes ("improved-filter", "paper+filter"), as
    the ablation flies them. Raises MissionError naming the unknown part."""
    base = next((m for m in sorted(METHODS, key=len, reverse=True) if name.startswith(m)), None)
    if base is None:
        raise MissionError(
            f"apf method {name!r}: expected one of {', '.join(METHODS)}, optionally followed by "
            f"{', '.join(VARIANT_MODIFIERS)}"
        )
    changes: dict[str, Any] = {"method": base}
    rest = name[len(base) :]
    while rest:
        mod = next((m for m in VARIANT_MODIFIERS if rest.startswith(m)), None)
        if mod is None:
            raise MissionError(
                f"apf method {name!r}: unknown modifier {rest!r} (known: {', '.join(VARIANT_MODIFIERS)})"
            )
        changes.update(VARIANT_MODIFIERS[mod])
        rest = rest[len(mod) :]
    return replace(apf, **changes)


@dataclass(frozen=True)
class Obstacle:
    """A vertical cylinder: centre (east, north) and radius, metres."""

    center_m: tuple[float, float]
    radius_m: float


@dataclass(frozen=True)
class Vehicle:
    """One UAV of a group.

    connection: pymavlink connection string (None: the bundled simulator's endpoint, or
    its network's connections).
    network: the name of the mission network the vehicle is on (None: its connection is
    its network; parse_mission names one for a fleet of more than 254).
    sysid: the MAVLink system id it is expected to report (default: its index in the
    mission, or in its network, counting from 1, filled in by parse_mission).
    offset_m: formation offset F_i from the leader (east, north); (0, 0) for the leader.
    """

    name: str
    role: str
    position_m: tuple[float, float]
    velocity_m_s: tuple[float, float] = (0.0, 0.0)
    offset_m: tuple[float, float] = (0.0, 0.0)
    connection: str | None = None
    sysid: int | None = None
    network: str | None = None


@dataclass(frozen=True)
class Network:
    """A MAVLink network: its own system-id space (1..254), reached over ``connections``
    (connection strings, as a vehicle's ``connection``; none: the bundled simulator
    serves it, one simulator process per network)."""

    name: str
    connections: tuple[str, ...] = ()
    signing: Signing | None = None  # its own key (else the mission's signing section)


@dataclass(frozen=True)
class Group:
    """A formation: one leader, its followers, the graph and the goal.

    topology: "complete", "ring", "chain", "star" (around the leader) or "edges"
    with ``edges`` a list of vehicle-name pairs. leader: "companion" (steered to
    goal_m, through ``waypoints_m`` first: formation.waypoints) or "autopilot" (flies its
    own mission; only read).
    """

    name: str
    goal_m: tuple[float, float]
    altitude_m: float
    vehicles: tuple[Vehicle, ...]
    waypoints_m: tuple[tuple[float, float], ...] = ()
    topology: str = "complete"
    edges: tuple[tuple[str, str], ...] = ()
    leader: str = "companion"

    @property
    def leader_vehicle(self) -> Vehicle:
        return next(v for v in self.vehicles if v.role == "leader")


@dataclass(frozen=True)
class Signing:
    """MAVLink 2 signing of the companion's links; the key itself is never in the mission.

    key_file: a file holding 64 hex digits or a passphrase (relative: to the mission
    file); key_env: an environment variable holding the same (exactly one of the two);
    require: drop unsigned messages (wrongly signed ones are always dropped); link_id:
    the signing link id of the first link (the k-th link uses link_id + k)."""

    key_file: str | None = None
    key_env: str | None = None
    require: bool = True
    link_id: int = 0


@dataclass(frozen=True)
class Mission:
    """A whole mission; see missions/*.yaml for a commented example of every field."""

    scene: str
    groups: tuple[Group, ...]
    obstacles: tuple[Obstacle, ...] = ()
    origin: Origin = field(default_factory=Origin)
    time_step_s: float = 0.05
    duration_s: float = 300.0
    hold_s: float = 10.0
    uav_radius_m: float = 0.5
    safety_distance_m: float = 5.0
    start: str = "ground"
    end: str = "land"
    abort: str = "brake"
    limits: VehicleLimits = field(default_factory=VehicleLimits)
    consensus: ConsensusGains = field(default_factory=ConsensusGains)
    leader: LeaderParams = field(default_factory=LeaderParams)
    apf: ApfParams = field(default_factory=ApfParams)
    hold: HoldParams = field(default_factory=HoldParams)
    signing: Signing | None = None
    networks: tuple[Network, ...] = ()
    geofence: Geofence | None = None

    @property
    def vehicles(self) -> tuple[Vehicle, ...]:
        """All vehicles, group after group, in file order (the core's index order)."""
        return tuple(v for g in self.groups for v in g.vehicles)

    @property
    def sysids(self) -> tuple[int, ...]:
        """Each vehicle's MAVLink system id, in :attr:`vehicles` order: its own, or the default
        parse_mission gave it (_assign_ids, the one home of that rule)."""
        ids = tuple(v.sysid for v in self.vehicles if v.sysid is not None)
        if len(ids) != len(self.vehicles):
            raise ValueError("a vehicle has no sysid: build missions with parse_mission, which assigns them")
        return ids


# ---------------------------------------------------------------- parsing helpers


def _number(
    value: Any,
    path: str,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    strict_min: bool = False,
    integer: bool = False,
) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MissionError(f"{path}: expected a number, got {value!r}")
    if integer and (not float(value).is_integer()):
        raise MissionError(f"{path}: expected an integer, got {value!r}")
    if not math.isfinite(value):
        raise MissionError(f"{path}: must be finite, got {value!r}")
    if minimum is not None and (value <= minimum if strict_min else value < minimum):
        raise MissionError(f"{path}: must be {'>' if strict_min else '>='} {minimum}, got {value!r}")
    if maximum is not None and value > maximum:
        raise MissionError(f"{path}: must be <= {maximum}, got {value!r}")
    return int(value) if integer else float(value)


def _vec2(value: Any, path: str) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise MissionError(f"{path}: expected [east, north], got {value!r}")
    return (_number(value[0], f"{path}[0]"), _number(value[1], f"{path}[1]"))


def _choice(value: Any, path: str, options: tuple[str, ...]) -> str:
    if value not in options:
        raise MissionError(f"{path}: expected one of {', '.join(options)}, got {value!r}")
    return value


def _mapping(value: Any, path: str) -> dict:
    if not isinstance(value, dict):
        raise MissionError(f"{path}: expected a mapping, got {type(value).__name__}")
    return value


def _check_keys(data: dict, path: str, allowed: Collection[str], required: Collection[str] = frozenset()) -> None:
    for key in data:
        if key not in allowed:
            raise MissionError(f"{path}.{key}: unknown field (allowed: {', '.join(sorted(allowed))})")
    for key in sorted(required):
        if key not in data:
            raise MissionError(f"{path}.{key}: missing")


# Range rules of the numeric fields of the simple sections: (min, strict, max, integer).
_RULES: dict[str, tuple[float | None, bool, float | None, bool]] = {
    "lat_deg": (-90, False, 90, False),
    "lon_deg": (-180, False, 180, False),
    "alt_m": (None, False, None, False),
    "omega": (0, True, None, False),
    "phi": (0, True, None, False),
    "leader_weight": (0, False, 1, False),
    "cruise_speed_m_s": (0, True, None, False),
    "gain_1_s": (0, True, None, False),
    "goal_tolerance_m": (0, True, None, False),
    "waypoint_radius_m": (0, True, None, False),
    "formation_tolerance_m": (0, True, None, False),
    "speed_m_s": (0, True, None, False),
    "filter_s": (0, False, 60, False),
    "headings": (4, False, 3600, True),
    "step_m": (0, True, None, False),
    "smoothing": (0, True, 1, False),
    "attraction_gain": (0, True, None, False),
    "lookahead_m": (0, True, None, False),
    "repulsion_gain": (0, False, None, False),
    "sigma_obstacle_m": (0, True, None, False),
    "sigma_uav_m": (0, True, None, False),
    "sigma_mate_m": (0, True, None, False),
    "cutoff_sigmas": (0.5, False, None, False),
    "classic_gain": (0, False, None, False),
    "influence_m": (0, True, None, False),
    "blend_start_m": (0, True, None, False),
    "blend_full_m": (0, False, None, False),
    "blend_uav_start_m": (0, True, None, False),
    "blend_uav_full_m": (0, False, None, False),
    "goal_approach_m": (0, True, None, False),
    "max_speed_m_s": (0, True, None, False),
    "max_accel_m_s2": (0, True, None, False),
    "max_climb_m_s": (0, True, None, False),
    "max_descent_m_s": (0, True, None, False),
    "vel_time_constant_s": (0, True, None, False),
}


_BOOLEANS = {"safety_filter", "routes"}


_Section = TypeVar("_Section", bound="DataclassInstance")


def _section(cls: type[_Section], data: Any, path: str, choices: dict[str, tuple[str, ...]] | None = None) -> _Section:
    """Parse a flat section of numbers (and string choices) into dataclass ``cls``."""
    data = _mapping(data, path)
    names = {f.name for f in fields(cls)}
    _check_keys(data, path, names)
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if choices and key in choices:
            kwargs[key] = _choice(value, f"{path}.{key}", choices[key])
            continue
        if key in _BOOLEANS:
            if not isinstance(value, bool):
                raise MissionError(f"{path}.{key}: expected true or false, got {value!r}")
            kwargs[key] = value
            continue
        lo, strict, hi, integer = _RULES[key]
        kwargs[key] = _number(value, f"{path}.{key}", minimum=lo, maximum=hi, strict_min=strict, integer=integer)
    return cls(**kwargs)


_VEHICLE_KEYS = {"name", "role", "position_m", "velocity_m_s", "offset_m", "connection", "sysid", "network"}
_GROUP_KEYS = {"name", "goal_m", "waypoints_m", "altitude_m", "vehicles", "topology", "edges", "leader"}
_TOP_KEYS = {
    "scene",
    "groups",
    "obstacles",
    "origin",
    "time_step_s",
    "duration_s",
    "hold_s",
    "uav_radius_m",
    "safety_distance_m",
    "start",
    "end",
    "abort",
    "limits",
    "consensus",
    "leader",
    "apf",
    "hold",
    "signing",
    "networks",
    "geofence",
}


def _signing(data: Any, path: str = "signing") -> Signing:
    data = _mapping(data, path)
    _check_keys(data, path, {"key_file", "key_env", "require", "link_id"})
    if ("key_file" in data) == ("key_env" in data):
        raise MissionError(f"{path}: give exactly one of key_file (a file with the key) or key_env (a variable)")
    for key in ("key_file", "key_env"):
        if key in data and (not isinstance(data[key], str) or not data[key]):
            raise MissionError(f"{path}.{key}: expected a non-empty string, got {data[key]!r}")
    require = data.get("require", True)
    if not isinstance(require, bool):
        raise MissionError(f"{path}.require: expected true or false, got {require!r}")
    link_id = int(_number(data.get("link_id", 0), f"{path}.link_id", minimum=0, maximum=255, integer=True))
    return Signing(key_file=data.get("key_file"), key_env=data.get("key_env"), require=require, link_id=link_id)


_AREA_KEYS = {"polygon_m", "polygon_latlon", "center_m", "center_latlon", "radius_m"}


def _latlon_to_m(lat_deg: Any, lon_deg: Any, path: str, origin: Origin) -> tuple[float, float]:
    lat = _number(lat_deg, f"{path}[0]", minimum=-90, maximum=90)
    lon = _number(lon_deg, f"{path}[1]", minimum=-180, maximum=180)
    e, n, _ = pymap3d.geodetic2enu(lat, lon, origin.alt_m, origin.lat_deg, origin.lon_deg, origin.alt_m)
    return float(e), float(n)


def _area(data: Any, path: str, origin: Origin) -> tuple[str, Any]:
    """One fence area: ("polygon", vertices) or ("circle", (east, north, radius)), in metres."""
    data = _mapping(data, path)
    _check_keys(data, path, _AREA_KEYS)
    given = [k for k in ("polygon_m", "polygon_latlon", "center_m", "center_latlon") if k in data]
    if len(given) != 1:
        raise MissionError(f"{path}: give exactly one of polygon_m, polygon_latlon, center_m or center_latlon")
    key = given[0]
    if key.startswith("polygon"):
        if "radius_m" in data:
            raise MissionError(f"{path}.radius_m: a polygon has no radius")
        raw = data[key]
        if not isinstance(raw, list) or len(raw) < 3:
            raise MissionError(f"{path}.{key}: expected a list of at least 3 vertices")
        points = []
        for i, vertex in enumerate(raw):
            if key == "polygon_m":
                points.append(_vec2(vertex, f"{path}.{key}[{i}]"))
            elif not isinstance(vertex, (list, tuple)) or len(vertex) != 2:
                raise MissionError(f"{path}.{key}[{i}]: expected [lat, lon], got {vertex!r}")
            else:
                points.append(_latlon_to_m(vertex[0], vertex[1], f"{path}.{key}[{i}]", origin))
        if len(set(points)) < 3:
            raise MissionError(f"{path}.{key}: needs 3 distinct vertices")
        return "polygon", tuple(points)
    if "radius_m" not in data:
        raise MissionError(f"{path}.radius_m: missing")
    radius = _number(data["radius_m"], f"{path}.radius_m", minimum=0, strict_min=True)
    if key == "center_m":
        centre = _vec2(data[key], f"{path}.center_m")
    else:
        raw = data[key]
        if not isinstance(raw, (list, tuple)) or len(raw) != 2:
            raise MissionError(f"{path}.center_latlon: expected [lat, lon], got {raw!r}")
        centre = _latlon_to_m(raw[0], raw[1], f"{path}.center_latlon", origin)
    return "circle", (*centre, radius)


def _geofence(data: Any, origin: Origin, path: str = "geofence") -> Geofence:
    data = _mapping(data, path)
    _check_keys(
        data, path, {"inclusion", "exclusion", "min_alt_m", "max_alt_m", "margin_m", "action", "first_fix_margin_m"}
    )
    areas: dict[str, tuple[list, list]] = {"inclusion": ([], []), "exclusion": ([], [])}
    for kind, (polygons, circles) in areas.items():
        raw = data.get(kind, []) or []
        if not isinstance(raw, list):
            raise MissionError(f"{path}.{kind}: expected a list of areas")
        for i, item in enumerate(raw):
            shape, value = _area(item, f"{path}.{kind}[{i}]", origin)
            (polygons if shape == "polygon" else circles).append(value)
    kwargs: dict[str, Any] = {}
    for key in ("min_alt_m", "max_alt_m"):
        if key in data:
            kwargs[key] = _number(data[key], f"{path}.{key}")
    for key in ("margin_m", "first_fix_margin_m"):
        if key in data:
            kwargs[key] = _number(data[key], f"{path}.{key}", minimum=0)
    if "action" in data:
        kwargs["action"] = _choice(data["action"], f"{path}.action", FENCE_ACTIONS)
    fence = Geofence(
        inclusion=tuple(areas["inclusion"][0]),
        inclusion_circles=tuple(areas["inclusion"][1]),
        exclusion=tuple(areas["exclusion"][0]),
        exclusion_circles=tuple(areas["exclusion"][1]),
        **kwargs,
    )
    if not (fence.inclusion or fence.inclusion_circles or fence.exclusion or fence.exclusion_circles) and (
        fence.min_alt_m is None and fence.max_alt_m is None
    ):
        raise MissionError(f"{path}: an empty fence (give inclusion or exclusion areas, or an altitude band)")
    if (
        fence.min_alt_m is not None
        and fence.max_alt_m is not None
        and fence.max_alt_m - fence.min_alt_m <= 2 * fence.margin_m
    ):
        raise MissionError(f"{path}.max_alt_m: must exceed min_alt_m ({fence.min_alt_m:g}) by more than twice margin_m")
    return fence


def _check_fence(mission: Mission) -> None:
    """Refuse a mission whose starts, goals, final slots or leaders' straight legs to their goals
    leave the geofence, or come within its margin; the message names the field and the point."""
    fence = mission.geofence
    if fence is None:
        return
    m = fence.margin_m
    for gi, group in enumerate(mission.groups):
        alt = group.altitude_m
        for key, room in (
            ("min_alt_m", None if fence.min_alt_m is None else alt - fence.min_alt_m),
            ("max_alt_m", None if fence.max_alt_m is None else fence.max_alt_m - alt),
        ):
            if room is not None and room < m:
                raise MissionError(
                    f"groups[{gi}].altitude_m: {alt:g} m is not inside geofence.{key} "
                    f"({getattr(fence, key):g} m) by its margin ({m:g} m)"
                )
        checks = [
            (f"groups[{gi}].vehicles[{vi}].position_m", "start", v.position_m) for vi, v in enumerate(group.vehicles)
        ]
        checks.append((f"groups[{gi}].goal_m", "goal", group.goal_m))
        checks += [
            (
                f"groups[{gi}].goal_m",
                f"final slot of vehicles[{vi}] (goal + offset)",
                (group.goal_m[0] + v.offset_m[0], group.goal_m[1] + v.offset_m[1]),
            )
            for vi, v in enumerate(group.vehicles)
        ]
        checks += [(f"groups[{gi}].waypoints_m[{k}]", "waypoint", p) for k, p in enumerate(group.waypoints_m)]
        if group.leader == "companion":
            route = [group.leader_vehicle.position_m, *group.waypoints_m, group.goal_m]
            for k, (a, b) in enumerate(zip(route[:-1], route[1:])):
                start, end = np.array(a), np.array(b)
                steps = max(2, int(np.ceil(np.linalg.norm(end - start))) + 1)  # every metre of the straight leg
                leg = "leader's straight leg to its goal" if len(route) == 2 else f"leader's straight leg {k + 1}"
                where = f"groups[{gi}].goal_m" if k == len(route) - 2 else f"groups[{gi}].waypoints_m[{k}]"
                for s in np.linspace(0.0, 1.0, steps):
                    p = start + s * (end - start)
                    checks.append((where, leg, (float(p[0]), float(p[1]))))
        points = np.array([c[2] for c in checks], dtype=float)
        clear = clearance_m(fence, points)
        bad = np.flatnonzero(clear < m)
        if bad.size:
            field_path, what, p = checks[int(bad[0])]
            c = float(clear[bad[0]])
            where = (
                "outside the geofence" if c < 0 else f"{c:.2f} m from the geofence's edge, within its margin ({m:g} m)"
            )
            raise MissionError(f"{field_path}: the {what} at ({p[0]:.1f}, {p[1]:.1f}) is {where}")


def _vehicle(data: Any, path: str) -> Vehicle:
    data = _mapping(data, path)
    _check_keys(data, path, _VEHICLE_KEYS, {"name", "role", "position_m"})
    name = data["name"]
    if not isinstance(name, str) or not name:
        raise MissionError(f"{path}.name: expected a non-empty string, got {name!r}")
    role = _choice(data["role"], f"{path}.role", ("leader", "follower"))
    connection = data.get("connection")
    if connection is not None and (not isinstance(connection, str) or not connection):
        raise MissionError(f"{path}.connection: expected a connection string, got {connection!r}")
    sysid = data.get("sysid")
    if sysid is not None:
        sysid = int(_number(sysid, f"{path}.sysid", minimum=1, maximum=_networks.MAX_SYSTEMS, integer=True))
    network = data.get("network")
    if network is not None and (not isinstance(network, str) or not network):
        raise MissionError(f"{path}.network: expected a network name, got {network!r}")
    if network is not None and connection is not None:
        raise MissionError(
            f"{path}.connection: a vehicle of network {network!r} is reached over the network's "
            f"connections: give network or connection, not both"
        )
    offset = _vec2(data.get("offset_m", [0, 0]), f"{path}.offset_m")
    if role == "leader" and offset != (0.0, 0.0):
        raise MissionError(f"{path}.offset_m: the leader's offset must be [0, 0], got {list(offset)}")
    return Vehicle(
        name=name,
        role=role,
        position_m=_vec2(data["position_m"], f"{path}.position_m"),
        velocity_m_s=_vec2(data.get("velocity_m_s", [0, 0]), f"{path}.velocity_m_s"),
        offset_m=offset,
        connection=connection,
        sysid=sysid,
        network=network,
    )


def _group(data: Any, path: str) -> Group:
    data = _mapping(data, path)
    _check_keys(data, path, _GROUP_KEYS, {"name", "goal_m", "altitude_m", "vehicles"})
    name = data["name"]
    if not isinstance(name, str) or not name:
        raise MissionError(f"{path}.name: expected a non-empty string, got {name!r}")
    raw = data["vehicles"]
    if not isinstance(raw, list) or len(raw) < 1:
        raise MissionError(f"{path}.vehicles: expected a non-empty list")
    vehicles = tuple(_vehicle(v, f"{path}.vehicles[{i}]") for i, v in enumerate(raw))
    leaders = [v for v in vehicles if v.role == "leader"]
    if len(leaders) != 1:
        raise MissionError(f"{path}.vehicles: a group needs exactly one leader, found {len(leaders)}")
    topology = _choice(
        data.get("topology", "complete"), f"{path}.topology", ("complete", "ring", "chain", "star", "edges")
    )
    names = [v.name for v in vehicles]
    edges: tuple[tuple[str, str], ...] = ()
    if topology == "edges":
        raw_edges = data.get("edges")
        if not isinstance(raw_edges, list) or not raw_edges:
            raise MissionError(f"{path}.edges: topology 'edges' needs a non-empty list of [name, name] pairs")
        parsed = []
        for k, edge in enumerate(raw_edges):
            if not isinstance(edge, (list, tuple)) or len(edge) != 2:
                raise MissionError(f"{path}.edges[{k}]: expected [name, name], got {edge!r}")
            for end in edge:
                if end not in names:
                    raise MissionError(f"{path}.edges[{k}]: unknown vehicle {end!r}")
            if edge[0] == edge[1]:
                raise MissionError(f"{path}.edges[{k}]: an edge needs two different vehicles")
            parsed.append((edge[0], edge[1]))
        edges = tuple(parsed)
    elif "edges" in data:
        raise MissionError(f"{path}.edges: only allowed with topology 'edges'")
    raw_wps = data.get("waypoints_m", []) or []
    if not isinstance(raw_wps, list):
        raise MissionError(f"{path}.waypoints_m: expected a list of [east, north] points")
    waypoints = tuple(_vec2(p, f"{path}.waypoints_m[{k}]") for k, p in enumerate(raw_wps))
    leader = _choice(data.get("leader", "companion"), f"{path}.leader", ("companion", "autopilot"))
    if waypoints and leader != "companion":
        raise MissionError(f"{path}.waypoints_m: only for a companion-steered leader (the autopilot flies its own)")
    return Group(
        name=name,
        goal_m=_vec2(data["goal_m"], f"{path}.goal_m"),
        waypoints_m=waypoints,
        altitude_m=_number(data["altitude_m"], f"{path}.altitude_m", minimum=0, strict_min=True),
        vehicles=vehicles,
        topology=topology,
        edges=edges,
        leader=leader,
    )


def parse_mission(data: Any) -> Mission:
    """Validate a mission given as the mapping read from YAML."""
    data = _mapping(data, "mission")
    _check_keys(data, "mission", _TOP_KEYS, {"scene", "groups"})
    scene = data["scene"]
    if not isinstance(scene, str) or not scene:
        raise MissionError(f"scene: expected a non-empty string, got {scene!r}")
    raw_groups = data["groups"]
    if not isinstance(raw_groups, list) or not raw_groups:
        raise MissionError("groups: expected a non-empty list")
    groups = tuple(_group(g, f"groups[{i}]") for i, g in enumerate(raw_groups))
    raw_obstacles = data.get("obstacles", []) or []
    if not isinstance(raw_obstacles, list):
        raise MissionError("obstacles: expected a list")
    obstacles = []
    for i, ob in enumerate(raw_obstacles):
        ob = _mapping(ob, f"obstacles[{i}]")
        _check_keys(ob, f"obstacles[{i}]", {"center_m", "radius_m"}, {"center_m", "radius_m"})
        obstacles.append(
            Obstacle(
                _vec2(ob["center_m"], f"obstacles[{i}].center_m"),
                _number(ob["radius_m"], f"obstacles[{i}].radius_m", minimum=0, strict_min=True),
            )
        )
    kwargs: dict[str, Any] = {}
    for key, lo, strict, hi in (
        ("time_step_s", 0.005, False, 1.0),
        ("duration_s", 0, True, None),
        ("hold_s", 0, False, None),
        ("uav_radius_m", 0, True, None),
        ("safety_distance_m", 0, True, None),
    ):
        if key in data:
            kwargs[key] = _number(data[key], key, minimum=lo, strict_min=strict, maximum=hi)
    for key, options in (("start", ("ground", "airborne")), ("end", ("land", "hold")), ("abort", ("brake", "land"))):
        if key in data:
            kwargs[key] = _choice(data[key], key, options)
    sections = (
        ("origin", Origin, None),
        ("limits", VehicleLimits, None),
        ("consensus", ConsensusGains, None),
        ("leader", LeaderParams, None),
        ("apf", ApfParams, {"method": METHODS}),
        ("hold", HoldParams, None),
    )
    for key, cls, choices in sections:
        if key in data:
            kwargs[key] = _section(cls, data[key], key, choices)
    if "signing" in data:
        kwargs["signing"] = _signing(data["signing"])
    if "geofence" in data:
        kwargs["geofence"] = _geofence(data["geofence"], kwargs.get("origin", Origin()))
    groups, kwargs["networks"] = _assign_ids(groups, _networks_section(data.get("networks")))
    mission = Mission(scene=scene, groups=groups, obstacles=tuple(obstacles), **kwargs)
    _check_cross_fields(mission)
    return mission


_NETWORK_NAME = re.compile(r"^[A-Za-z0-9_.\-]+$")  # never a connection string (those hold ':' or '/')


def _networks_section(data: Any) -> tuple[Network, ...]:
    if data is None:
        return ()
    if not isinstance(data, list) or not data:
        raise MissionError("networks: expected a non-empty list of {name, connections}")
    out: list[Network] = []
    for i, item in enumerate(data):
        path = f"networks[{i}]"
        item = _mapping(item, path)
        _check_keys(item, path, {"name", "connections", "signing"}, {"name"})
        name = item["name"]
        if not isinstance(name, str) or not _NETWORK_NAME.match(name):
            raise MissionError(f"{path}.name: expected letters, digits, '_', '.' or '-', got {name!r}")
        if any(n.name == name for n in out):
            raise MissionError(f"{path}.name: {name!r} already names networks[{[n.name for n in out].index(name)}]")
        raw = item.get("connections", [])
        raw = [raw] if isinstance(raw, str) else raw
        if not isinstance(raw, list) or not all(isinstance(c, str) and c for c in raw):
            raise MissionError(f"{path}.connections: expected a connection string or a list of them, got {raw!r}")
        signing = _signing(item["signing"], f"{path}.signing") if "signing" in item else None
        out.append(Network(name, tuple(raw), signing))
    return tuple(out)


def _assign_ids(
    groups: tuple[Group, ...], networks: tuple[Network, ...]
) -> tuple[tuple[Group, ...], tuple[Network, ...]]:
    """System ids (and, for a large fleet, networks) of the vehicles that name none.

    A vehicle without sysid gets its index + 1: in its network (file order) if it names
    one, else in the mission (the simulator's numbering). A mission of more than 254
    vehicles that names no network, connection or sysid is split into networks
    net1, net2, ... (formation.networks)."""
    vehicles = [v for g in groups for v in g.vehicles]
    if (
        not networks
        and len(vehicles) > _networks.MAX_SYSTEMS
        and all(v.network is None and v.connection is None and v.sysid is None for v in vehicles)
    ):
        ids = _networks.assign([len(g.vehicles) for g in groups])
        names = [_networks.AUTO_NAME.format(k + 1) for k in range(ids[-1][0] + 1)]
        it = iter(ids)
        groups = tuple(
            replace(
                g,
                vehicles=tuple(replace(v, network=names[net], sysid=sysid) for v, (net, sysid) in zip(g.vehicles, it)),
            )
            for g in groups
        )
        return groups, tuple(Network(name) for name in names)
    declared = {n.name for n in networks}
    index: dict[str | None, int] = {}
    out = []
    for gi, group in enumerate(groups):
        updated = []
        for vi, vehicle in enumerate(group.vehicles):
            path = f"groups[{gi}].vehicles[{vi}]"
            if vehicle.network is not None and vehicle.network not in declared:
                known = ", ".join(sorted(declared)) or "none declared"
                raise MissionError(f"{path}.network: unknown network {vehicle.network!r} (networks: {known})")
            if networks and vehicle.network is None and vehicle.connection is None:
                raise MissionError(
                    f"{path}.network: missing (the mission declares networks: give each vehicle one, or a connection)"
                )
            index[vehicle.network] = index.get(vehicle.network, 0) + 1
            if vehicle.sysid is None:
                if index[vehicle.network] > _networks.MAX_SYSTEMS:
                    raise MissionError(
                        f"{path}.sysid: its default (index + 1 = {index[vehicle.network]}) is above "
                        f"{_networks.MAX_SYSTEMS}: give sysids, or put the vehicles on networks "
                        f"(docs/missions.md)"
                    )
                vehicle = replace(vehicle, sysid=index[vehicle.network])
            updated.append(vehicle)
        out.append(replace(group, vehicles=tuple(updated)))
    used = {v.network for g in out for v in g.vehicles}
    for i, n in enumerate(networks):
        if n.name not in used:
            raise MissionError(f"networks[{i}]: no vehicle is on network {n.name!r}")
    return tuple(out), networks


def _check_cross_fields(mission: Mission) -> None:
    seen_names: dict[str, str] = {}
    seen_sysids: dict[tuple[str | None, int | None], str] = {}  # (network, sysid): ids repeat across networks
    for gi, group in enumerate(mission.groups):
        for vi, vehicle in enumerate(group.vehicles):
            path = f"groups[{gi}].vehicles[{vi}]"
            if vehicle.name in seen_names:
                raise MissionError(f"{path}.name: {vehicle.name!r} already used at {seen_names[vehicle.name]}")
            seen_names[vehicle.name] = path
            key = (vehicle.network, vehicle.sysid)
            if key in seen_sysids:
                where = f" on network {vehicle.network!r}" if vehicle.network is not None else ""
                raise MissionError(
                    f"{path}.sysid: {vehicle.sysid} already used by {seen_sysids[key]}{where}"
                    f" (a vehicle without sysid gets its index + 1{' in its network' if where else ''})"
                )
            seen_sysids[key] = vehicle.name
    owner: dict[str, str] = {}  # a connection is one network's: ids heard on it are that network's
    for i, net in enumerate(mission.networks):
        for url in net.connections:
            if owner.setdefault(url, net.name) != net.name:
                raise MissionError(f"networks[{i}].connections: {url!r} is already network {owner[url]!r}'s")
    for gi, group in enumerate(mission.groups):
        for vi, vehicle in enumerate(group.vehicles):
            if vehicle.connection in owner:
                owned_by = owner[vehicle.connection]
                raise MissionError(
                    f"groups[{gi}].vehicles[{vi}].connection: {vehicle.connection!r} is network "
                    f"{owned_by!r}'s: give network: {owned_by} instead"
                )
    if mission.hold_s >= mission.duration_s:
        raise MissionError(f"hold_s: must be shorter than duration_s ({mission.duration_s}), got {mission.hold_s}")
    if len({g.name for g in mission.groups}) != len(mission.groups):
        raise MissionError("groups: group names must be unique")
    apf = mission.apf
    if apf.blend_full_m >= apf.blend_start_m:
        raise MissionError(
            f"apf.blend_full_m: must be < apf.blend_start_m ({apf.blend_start_m}), got {apf.blend_full_m}"
        )
    if apf.blend_uav_full_m >= apf.blend_uav_start_m:
        raise MissionError(
            f"apf.blend_uav_full_m: must be < apf.blend_uav_start_m ({apf.blend_uav_start_m}), "
            f"got {apf.blend_uav_full_m}"
        )
    if mission.safety_distance_m <= 2 * mission.uav_radius_m:
        raise MissionError("safety_distance_m: must exceed twice uav_radius_m")
    _check_holdable(mission)
    _check_fence(mission)
    for gi, group in enumerate(mission.groups):
        try:
            group_laplacian(group)
        except GraphError as exc:
            raise MissionError(f"groups[{gi}].{'edges' if group.topology == 'edges' else 'topology'}: {exc}") from None


def _closest(points: np.ndarray) -> tuple[float, int, int]:
    """Smallest distance between two of (K, 2) ``points`` and the pair (j < i); inf if K < 2."""
    if len(points) < 2:
        return math.inf, -1, -1
    dist, idx = cKDTree(points).query(points, k=2)
    i = int(np.argmin(dist[:, 1]))
    j = int(idx[i, 1] if idx[i, 1] != i else idx[i, 0])  # duplicate points come in either order
    return float(dist[i, 1]), max(i, j), min(i, j)


def _clearance(points: np.ndarray, mission: Mission) -> tuple[float, int, int]:
    """Smallest clearance of (K, 2) ``points`` to an obstacle surface, the point and the obstacle."""
    if not mission.obstacles or not len(points):
        return math.inf, -1, -1
    centre = np.array([o.center_m for o in mission.obstacles], dtype=float)
    radius = np.array([o.radius_m for o in mission.obstacles], dtype=float)
    gap = np.linalg.norm(points[:, None] - centre[None], axis=-1) - radius[None]
    i, k = np.unravel_index(int(np.argmin(gap)), gap.shape)
    return float(gap[i, k]), int(i), int(k)


def _check_holdable(mission: Mission) -> None:
    """Refuse formations that cannot be held and starts that are already unsafe: two slots
    of a group, or the final slots (goal + offset) of two groups, closer than the safety
    distance; a final slot with less clearance than the safety distance to an obstacle
    surface; vehicles starting closer than the safety distance to each other or to an
    obstacle surface. Distances are horizontal; the message names the field."""
    s = mission.safety_distance_m
    paths = [(gi, vi) for gi, g in enumerate(mission.groups) for vi in range(len(g.vehicles))]
    finals = []
    for gi, group in enumerate(mission.groups):
        slots = np.array([v.offset_m for v in group.vehicles], dtype=float)
        d, i, j = _closest(slots)
        if d < s:
            raise MissionError(
                f"groups[{gi}].vehicles[{i}].offset_m: its slot is {d:.2f} m from the slot of "
                f"vehicles[{j}], closer than safety_distance_m ({s:g}): the formation cannot be held"
            )
        final = np.asarray(group.goal_m, dtype=float) + slots
        c, i, k = _clearance(final, mission)
        if c < s:
            raise MissionError(
                f"groups[{gi}].goal_m: the final slot of vehicles[{i}] (goal + offset) is {c:.2f} m "
                f"from the surface of obstacles[{k}], closer than safety_distance_m ({s:g})"
            )
        finals.append(final)
    d, i, j = _closest(np.concatenate(finals))
    if d < s:
        (ga, va), (gb, vb) = paths[i], paths[j]
        raise MissionError(
            f"groups[{ga}].goal_m: the final slot of vehicles[{va}] is {d:.2f} m from that of "
            f"groups[{gb}].vehicles[{vb}], closer than safety_distance_m ({s:g})"
        )
    for gi, group in enumerate(mission.groups):
        if group.waypoints_m:
            c, k, o = _clearance(np.array(group.waypoints_m, dtype=float), mission)
            if c < s:
                raise MissionError(
                    f"groups[{gi}].waypoints_m[{k}]: {c:.2f} m from the surface of obstacles[{o}], "
                    f"closer than safety_distance_m ({s:g})"
                )
    starts = np.array([v.position_m for v in mission.vehicles], dtype=float)
    d, i, j = _closest(starts)
    if d < s:
        (ga, va), (gb, vb) = paths[i], paths[j]
        raise MissionError(
            f"groups[{ga}].vehicles[{va}].position_m: {d:.2f} m from groups[{gb}].vehicles[{vb}], "
            f"closer than safety_distance_m ({s:g})"
        )
    c, i, k = _clearance(starts, mission)
    if c < s:
        ga, va = paths[i]
        raise MissionError(
            f"groups[{ga}].vehicles[{va}].position_m: {c:.2f} m from the surface of obstacles[{k}], "
            f"closer than safety_distance_m ({s:g})"
        )


def _read_text(path: Path) -> str:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise MissionError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MissionError(f"{path}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})") from None


def _read_yaml(path: Path) -> Any:
    try:
        return yaml.safe_load(_read_text(path))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise MissionError(f"{path}:{where}: invalid YAML: {problem}") from None


def _read_plan(path: Path) -> Any:
    try:
        return json.loads(_read_text(path))
    except json.JSONDecodeError as exc:
        raise MissionError(f"{path}: line {exc.lineno}, column {exc.colno}: invalid JSON: {exc.msg}") from None


def mission_data(path: str | Path, formation: str | Path | None = None) -> tuple[Any, tuple[str, ...] | None]:
    """The mission mapping of a mission file, and what a plan in it had that is not flown (None:
    no plan).

    A ``.plan`` file (QGroundControl) is flown by ``formation`` (a mission YAML without what the
    plan supplies; None: formation.qgc_plan.DEFAULT_SHAPE); a mission YAML with a ``plan:`` key
    (a path relative to it) is the formation of that plan. Errors name the file and the field."""
    path = Path(path)
    if formation is not None and path.suffix != ".plan":
        raise MissionError(f"--formation: only with a QGroundControl plan (--mission FILE.plan), not {path.name}")
    try:
        if path.suffix == ".plan":
            form = _read_yaml(Path(formation)) if formation is not None else None
            if form is not None and not isinstance(form, dict):
                raise MissionError(f"{formation}: expected a mapping (a mission without what the plan supplies)")
            data, ignored = _from_plan(_read_plan(path), form, path.stem)
            return _keys_from(data, Path(formation).parent if formation is not None else path.parent), ignored
        data = _read_yaml(path)
        if isinstance(data, dict) and "plan" in data:
            plan_path = data.pop("plan")
            if not isinstance(plan_path, str) or not plan_path:
                raise MissionError(f"{path}: plan: expected the path of a .plan file, got {plan_path!r}")
            plan_file = Path(plan_path) if Path(plan_path).is_absolute() else path.parent / plan_path
            data, ignored = _from_plan(_read_plan(plan_file), data, path.stem)
            return _keys_from(data, path.parent), ignored
        return data, None
    except MissionError as exc:
        raise MissionError(f"{path}: {exc}" if not str(exc).startswith(str(path)) else str(exc)) from None


def _keys_from(data: dict, base: Path) -> dict:
    """``data`` with its signing key files relative to ``base`` made absolute: the mission flown
    from a plan is written elsewhere (the run's mission.yaml) and read from there."""
    sections = [data.get("signing")] + [n.get("signing") for n in data.get("networks") or [] if isinstance(n, dict)]
    for section in sections:
        if not isinstance(section, dict):
            continue
        key_file = section.get("key_file")
        if isinstance(key_file, str) and key_file and not Path(key_file).is_absolute():
            section["key_file"] = str(base / key_file)
    return data


def _from_plan(plan: Any, formation: dict | None, scene: str) -> tuple[dict, tuple[str, ...]]:
    try:
        data, ignored = mission_from_plan(plan, formation, scene)
    except PlanError as exc:
        raise MissionError(str(exc)) from None
    return data, tuple(ignored)


def load_mission(path: str | Path, formation: str | Path | None = None) -> Mission:
    """Read and validate a mission file (YAML, or a QGroundControl plan: mission_data); errors
    name the file and the field."""
    data, _ = mission_data(path, formation)
    try:
        return parse_mission(data)
    except MissionError as exc:
        raise MissionError(f"{path}: {exc}") from None

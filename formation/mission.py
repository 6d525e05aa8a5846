"""Missions: a mission mapping (as read from a mission file) into frozen, validated, typed objects.

:func:`parse_mission` checks each field against the schema (formation.mission_schema: types,
ranges, choices, unknown and missing keys), then what relates fields to each other (one leader
per group, slots and starts apart, the geofence, the graph, system ids), and builds the
:class:`Mission`. Every error is a :class:`MissionError` whose message names the field by its
path (``groups[0].vehicles[2].position_m``) and whose ``loc`` is that path, from which the edge
that read the file (companion.mission_file) gives its line and column. The mission frame is
east-north-up metres about ``origin``; heights are above the origin's altitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, get_args

import numpy as np
import pymap3d
from pydantic import BaseModel, ValidationError
from scipy.spatial import cKDTree

from formation import mission_schema as schema
from formation import networks as _networks
from formation.errors import FormationError
from formation.geofence import Geofence, clearance_m
from formation.graph import GraphError, group_laplacian  # the authority on reachability
from formation.mission_schema import Loc
from formation.vehicle_model import VehicleLimits


def field_path(loc: Loc) -> str:
    """``("groups", 0, "goal_m")`` as ``groups[0].goal_m``; the empty path is the whole ``mission``."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else f".{part}" if out else str(part)
    return out or "mission"


class MissionError(FormationError):
    """A mission is malformed; the message names the offending field. ``loc``: the field's path in the
    mission mapping (() when the error is not about one field, or the mapping came from no file)."""

    def __init__(self, message: str, loc: Loc = ()) -> None:
        super().__init__(message)
        self.loc = loc

    @classmethod
    def at(cls, loc: Loc, problem: str) -> MissionError:
        """The error ``<path>: <problem>`` of the field at ``loc``."""
        return cls(f"{field_path(loc)}: {problem}", loc)


METHODS: tuple[str, ...] = get_args(schema.METHOD)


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
    switch). safety_filter: the safety filter of formation.kernels.pairwise (default: on for improved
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
    uncertainty_sigmas: float = 3.0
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


# ---------------------------------------------------------------- parsing


def parse_mission(data: Any) -> Mission:
    """Validate a mission given as the mapping read from its file: each field by the schema, then what
    relates fields to each other. Raises MissionError naming the first wrong field."""
    try:
        raw = schema.Mission.model_validate(data)
    except ValidationError as exc:
        raise MissionError.at(*schema.problem(exc)) from None
    origin = Origin(**_given(raw.origin))
    kwargs: dict[str, Any] = _given(
        raw,
        (
            "time_step_s",
            "duration_s",
            "hold_s",
            "uav_radius_m",
            "safety_distance_m",
            "uncertainty_sigmas",
            "start",
            "end",
            "abort",
        ),  # fmt: skip
    )
    kwargs.update(
        origin=origin,
        limits=VehicleLimits(**_given(raw.limits)),
        consensus=ConsensusGains(**_given(raw.consensus)),
        leader=LeaderParams(**_given(raw.leader)),
        apf=ApfParams(**_given(raw.apf)),
        hold=HoldParams(**_given(raw.hold)),
    )
    if raw.signing is not None:
        kwargs["signing"] = _signing(raw.signing, ("signing",))
    if raw.geofence is not None:
        kwargs["geofence"] = _geofence(raw.geofence, origin)
    groups = tuple(_group(g, ("groups", i)) for i, g in enumerate(raw.groups))
    groups, kwargs["networks"] = _assign_ids(groups, _networks_of(raw.networks or []))
    obstacles = tuple(Obstacle(o.center_m, o.radius_m) for o in raw.obstacles)
    mission = Mission(scene=raw.scene, groups=groups, obstacles=obstacles, **kwargs)
    _check_cross_fields(mission)
    return mission


def _given(raw: BaseModel, names: tuple[str, ...] | None = None) -> dict[str, Any]:
    """The fields the mapping gave in ``raw`` (of ``names``, or all): the others keep the dataclasses' defaults."""
    return {k: getattr(raw, k) for k in raw.model_fields_set if names is None or k in names}


def _vehicle(raw: schema.Vehicle, loc: Loc) -> Vehicle:
    if raw.network is not None and raw.connection is not None:
        raise MissionError.at(
            (*loc, "connection"),
            f"a vehicle of network {raw.network!r} is reached over the network's connections: give network or "
            f"connection, not both",
        )
    if raw.role == "leader" and raw.offset_m != (0.0, 0.0):
        raise MissionError.at((*loc, "offset_m"), f"the leader's offset must be [0, 0], got {list(raw.offset_m)}")
    return Vehicle(**_given(raw))


def _group(raw: schema.Group, loc: Loc) -> Group:
    vehicles = tuple(_vehicle(v, (*loc, "vehicles", i)) for i, v in enumerate(raw.vehicles))
    leaders = sum(v.role == "leader" for v in vehicles)
    if leaders != 1:
        raise MissionError.at((*loc, "vehicles"), f"a group needs exactly one leader, found {leaders}")
    names = [v.name for v in vehicles]
    if raw.topology == "edges":
        if not raw.edges:
            raise MissionError.at((*loc, "edges"), "topology 'edges' needs a non-empty list of [name, name] pairs")
        for k, edge in enumerate(raw.edges):
            for end in edge:
                if end not in names:
                    raise MissionError.at((*loc, "edges", k), f"unknown vehicle {end!r}")
            if edge[0] == edge[1]:
                raise MissionError.at((*loc, "edges", k), "an edge needs two different vehicles")
    elif "edges" in raw.model_fields_set:
        raise MissionError.at((*loc, "edges"), "only allowed with topology 'edges'")
    if raw.waypoints_m and raw.leader != "companion":
        raise MissionError.at(
            (*loc, "waypoints_m"), "only for a companion-steered leader (the autopilot flies its own)"
        )
    return Group(
        name=raw.name,
        goal_m=raw.goal_m,
        altitude_m=raw.altitude_m,
        vehicles=vehicles,
        waypoints_m=tuple(raw.waypoints_m),
        topology=raw.topology,
        edges=tuple(raw.edges),
        leader=raw.leader,
    )


def _signing(raw: schema.Signing, loc: Loc) -> Signing:
    if (raw.key_file is None) == (raw.key_env is None):
        raise MissionError.at(loc, "give exactly one of key_file (a file with the key) or key_env (a variable)")
    return Signing(**_given(raw))


def _networks_of(raws: list[schema.Network]) -> tuple[Network, ...]:
    out: list[Network] = []
    for i, raw in enumerate(raws):
        names = [n.name for n in out]
        if raw.name in names:
            raise MissionError.at(
                ("networks", i, "name"), f"{raw.name!r} already names networks[{names.index(raw.name)}]"
            )
        signing = _signing(raw.signing, ("networks", i, "signing")) if raw.signing is not None else None
        out.append(Network(raw.name, tuple(raw.connections), signing))
    return tuple(out)


def _latlon_to_m(latlon: tuple[float, float], origin: Origin) -> tuple[float, float]:
    e, n, _ = pymap3d.geodetic2enu(*latlon, origin.alt_m, origin.lat_deg, origin.lon_deg, origin.alt_m)
    return float(e), float(n)


def _area(raw: schema.Area, loc: Loc, origin: Origin) -> tuple[str, Any]:
    """One fence area: ("polygon", vertices) or ("circle", (east, north, radius)), in metres."""
    given = [k for k in ("polygon_m", "polygon_latlon", "center_m", "center_latlon") if getattr(raw, k) is not None]
    if len(given) != 1:
        raise MissionError.at(loc, "give exactly one of polygon_m, polygon_latlon, center_m or center_latlon")
    key = given[0]
    value = getattr(raw, key)
    if key.startswith("polygon"):
        if raw.radius_m is not None:
            raise MissionError.at((*loc, "radius_m"), "a polygon has no radius")
        points = tuple(value) if key == "polygon_m" else tuple(_latlon_to_m(p, origin) for p in value)
        if len(set(points)) < 3:
            raise MissionError.at((*loc, key), "needs 3 distinct vertices")
        return "polygon", points
    if raw.radius_m is None:
        raise MissionError.at((*loc, "radius_m"), "missing")
    centre = value if key == "center_m" else _latlon_to_m(value, origin)
    return "circle", (*centre, raw.radius_m)


def _geofence(raw: schema.Geofence, origin: Origin) -> Geofence:
    loc: Loc = ("geofence",)
    areas: dict[str, tuple[list, list]] = {"inclusion": ([], []), "exclusion": ([], [])}
    for kind, (polygons, circles) in areas.items():
        for i, item in enumerate(getattr(raw, kind)):
            shape, value = _area(item, (*loc, kind, i), origin)
            (polygons if shape == "polygon" else circles).append(value)
    fence = Geofence(
        inclusion=tuple(areas["inclusion"][0]),
        inclusion_circles=tuple(areas["inclusion"][1]),
        exclusion=tuple(areas["exclusion"][0]),
        exclusion_circles=tuple(areas["exclusion"][1]),
        **_given(raw, ("min_alt_m", "max_alt_m", "margin_m", "action", "first_fix_margin_m")),
    )
    if not (fence.inclusion or fence.inclusion_circles or fence.exclusion or fence.exclusion_circles) and (
        fence.min_alt_m is None and fence.max_alt_m is None
    ):
        raise MissionError.at(loc, "an empty fence (give inclusion or exclusion areas, or an altitude band)")
    if (
        fence.min_alt_m is not None
        and fence.max_alt_m is not None
        and fence.max_alt_m - fence.min_alt_m <= 2 * fence.margin_m
    ):
        raise MissionError.at(
            (*loc, "max_alt_m"), f"must exceed min_alt_m ({fence.min_alt_m:g}) by more than twice margin_m"
        )
    return fence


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
            loc: Loc = ("groups", gi, "vehicles", vi)
            if vehicle.network is not None and vehicle.network not in declared:
                known = ", ".join(sorted(declared)) or "none declared"
                raise MissionError.at((*loc, "network"), f"unknown network {vehicle.network!r} (networks: {known})")
            if networks and vehicle.network is None and vehicle.connection is None:
                raise MissionError.at(
                    (*loc, "network"),
                    "missing (the mission declares networks: give each vehicle one, or a connection)",
                )
            index[vehicle.network] = index.get(vehicle.network, 0) + 1
            if vehicle.sysid is None:
                if index[vehicle.network] > _networks.MAX_SYSTEMS:
                    raise MissionError.at(
                        (*loc, "sysid"),
                        f"its default (index + 1 = {index[vehicle.network]}) is above {_networks.MAX_SYSTEMS}: "
                        f"give sysids, or put the vehicles on networks (docs/missions.md)",
                    )
                vehicle = replace(vehicle, sysid=index[vehicle.network])
            updated.append(vehicle)
        out.append(replace(group, vehicles=tuple(updated)))
    used = {v.network for g in out for v in g.vehicles}
    for i, n in enumerate(networks):
        if n.name not in used:
            raise MissionError.at(("networks", i), f"no vehicle is on network {n.name!r}")
    return tuple(out), networks


def _check_cross_fields(mission: Mission) -> None:
    seen_names: dict[str, Loc] = {}
    seen_sysids: dict[tuple[str | None, int | None], str] = {}  # (network, sysid): ids repeat across networks
    for gi, group in enumerate(mission.groups):
        for vi, vehicle in enumerate(group.vehicles):
            loc: Loc = ("groups", gi, "vehicles", vi)
            if vehicle.name in seen_names:
                where = field_path(seen_names[vehicle.name])
                raise MissionError.at((*loc, "name"), f"{vehicle.name!r} already used at {where}")
            seen_names[vehicle.name] = loc
            key = (vehicle.network, vehicle.sysid)
            if key in seen_sysids:
                on = f" on network {vehicle.network!r}" if vehicle.network is not None else ""
                raise MissionError.at(
                    (*loc, "sysid"),
                    f"{vehicle.sysid} already used by {seen_sysids[key]}{on}"
                    f" (a vehicle without sysid gets its index + 1{' in its network' if on else ''})",
                )
            seen_sysids[key] = vehicle.name
    owner: dict[str, str] = {}  # a connection is one network's: ids heard on it are that network's
    for i, net in enumerate(mission.networks):
        for url in net.connections:
            if owner.setdefault(url, net.name) != net.name:
                raise MissionError.at(("networks", i, "connections"), f"{url!r} is already network {owner[url]!r}'s")
    for gi, group in enumerate(mission.groups):
        for vi, vehicle in enumerate(group.vehicles):
            if vehicle.connection in owner:
                owned_by = owner[vehicle.connection]
                raise MissionError.at(
                    ("groups", gi, "vehicles", vi, "connection"),
                    f"{vehicle.connection!r} is network {owned_by!r}'s: give network: {owned_by} instead",
                )
    if mission.hold_s >= mission.duration_s:
        raise MissionError.at(
            ("hold_s",), f"must be shorter than duration_s ({mission.duration_s}), got {mission.hold_s}"
        )
    group_names = [g.name for g in mission.groups]
    for gi, name in enumerate(group_names):
        if group_names.index(name) != gi:
            raise MissionError.at(("groups", gi, "name"), f"{name!r} already names groups[{group_names.index(name)}]")
    apf = mission.apf
    if apf.blend_full_m >= apf.blend_start_m:
        raise MissionError.at(
            ("apf", "blend_full_m"), f"must be < apf.blend_start_m ({apf.blend_start_m}), got {apf.blend_full_m}"
        )
    if apf.blend_uav_full_m >= apf.blend_uav_start_m:
        raise MissionError.at(
            ("apf", "blend_uav_full_m"),
            f"must be < apf.blend_uav_start_m ({apf.blend_uav_start_m}), got {apf.blend_uav_full_m}",
        )
    if mission.safety_distance_m <= 2 * mission.uav_radius_m:
        raise MissionError.at(("safety_distance_m",), "must exceed twice uav_radius_m")
    _check_holdable(mission)
    _check_fence(mission)
    for gi, group in enumerate(mission.groups):
        try:
            group_laplacian(group)
        except GraphError as exc:
            raise MissionError.at(
                ("groups", gi, "edges" if group.topology == "edges" else "topology"), str(exc)
            ) from None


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
            raise MissionError.at(
                ("groups", gi, "vehicles", i, "offset_m"),
                f"its slot is {d:.2f} m from the slot of vehicles[{j}], closer than safety_distance_m ({s:g}): "
                f"the formation cannot be held",
            )
        final = np.asarray(group.goal_m, dtype=float) + slots
        c, i, k = _clearance(final, mission)
        if c < s:
            raise MissionError.at(
                ("groups", gi, "goal_m"),
                f"the final slot of vehicles[{i}] (goal + offset) is {c:.2f} m from the surface of obstacles[{k}], "
                f"closer than safety_distance_m ({s:g})",
            )
        finals.append(final)
    d, i, j = _closest(np.concatenate(finals))
    if d < s:
        (ga, va), (gb, vb) = paths[i], paths[j]
        raise MissionError.at(
            ("groups", ga, "goal_m"),
            f"the final slot of vehicles[{va}] is {d:.2f} m from that of groups[{gb}].vehicles[{vb}], closer than "
            f"safety_distance_m ({s:g})",
        )
    for gi, group in enumerate(mission.groups):
        if group.waypoints_m:
            c, k, o = _clearance(np.array(group.waypoints_m, dtype=float), mission)
            if c < s:
                raise MissionError.at(
                    ("groups", gi, "waypoints_m", k),
                    f"{c:.2f} m from the surface of obstacles[{o}], closer than safety_distance_m ({s:g})",
                )
    starts = np.array([v.position_m for v in mission.vehicles], dtype=float)
    d, i, j = _closest(starts)
    if d < s:
        (ga, va), (gb, vb) = paths[i], paths[j]
        raise MissionError.at(
            ("groups", ga, "vehicles", va, "position_m"),
            f"{d:.2f} m from groups[{gb}].vehicles[{vb}], closer than safety_distance_m ({s:g})",
        )
    c, i, k = _clearance(starts, mission)
    if c < s:
        ga, va = paths[i]
        raise MissionError.at(
            ("groups", ga, "vehicles", va, "position_m"),
            f"{c:.2f} m from the surface of obstacles[{k}], closer than safety_distance_m ({s:g})",
        )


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
                raise MissionError.at(
                    ("groups", gi, "altitude_m"),
                    f"{alt:g} m is not inside geofence.{key} ({getattr(fence, key):g} m) by its margin ({m:g} m)",
                )
        goal: Loc = ("groups", gi, "goal_m")
        checks: list[tuple[Loc, str, tuple[float, float]]] = [
            (("groups", gi, "vehicles", vi, "position_m"), "start", v.position_m) for vi, v in enumerate(group.vehicles)
        ]
        checks.append((goal, "goal", group.goal_m))
        checks += [
            (
                goal,
                f"final slot of vehicles[{vi}] (goal + offset)",
                (group.goal_m[0] + v.offset_m[0], group.goal_m[1] + v.offset_m[1]),
            )
            for vi, v in enumerate(group.vehicles)
        ]
        checks += [(("groups", gi, "waypoints_m", k), "waypoint", p) for k, p in enumerate(group.waypoints_m)]
        if group.leader == "companion":
            route = [group.leader_vehicle.position_m, *group.waypoints_m, group.goal_m]
            for k, (a, b) in enumerate(zip(route[:-1], route[1:])):
                start, end = np.array(a), np.array(b)
                steps = max(2, int(np.ceil(np.linalg.norm(end - start))) + 1)  # every metre of the straight leg
                leg = "leader's straight leg to its goal" if len(route) == 2 else f"leader's straight leg {k + 1}"
                leg_loc: Loc = goal if k == len(route) - 2 else ("groups", gi, "waypoints_m", k)
                for s in np.linspace(0.0, 1.0, steps):
                    p = start + s * (end - start)
                    checks.append((leg_loc, leg, (float(p[0]), float(p[1]))))
        points = np.array([c[2] for c in checks], dtype=float)
        clear = clearance_m(fence, points)
        bad = np.flatnonzero(clear < m)
        if bad.size:
            loc, what, point = checks[int(bad[0])]
            c = float(clear[bad[0]])
            where = (
                "outside the geofence" if c < 0 else f"{c:.2f} m from the geofence's edge, within its margin ({m:g} m)"
            )
            raise MissionError.at(loc, f"the {what} at ({point[0]:.1f}, {point[1]:.1f}) is {where}")

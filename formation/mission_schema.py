"""The schema of mission files: pydantic models of the mapping a mission YAML holds.

The models say what each field is (type, range, choices, default, description) and nothing
more: formation.mission validates a mapping with them (:func:`problem` turns pydantic's first
error into the field's path and a one-line problem), then checks what relates fields to each
other (one leader per group, slots apart, the fence, the graph) and builds the typed mission.
:func:`json_schema` is the JSON Schema of the same models (``companion schema``,
missions/mission.schema.json, which editors with the YAML language server read).

The defaults are those of formation.mission's dataclasses, which a flight uses
(tests/test_mission_schema.py holds them equal); heights are above the origin, the frame is
east-north-up metres about ``origin``.
"""

from __future__ import annotations

import re
from typing import Annotated, Any, Literal, get_args

from pydantic import (
    AfterValidator,
    AllowInfNan,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    WithJsonSchema,
)
from pydantic.json_schema import GenerateJsonSchema
from pydantic_core import PydanticCustomError

from formation.networks import MAX_SYSTEMS

Loc = tuple[str | int, ...]  # a field's path in a mission mapping: ("groups", 0, "vehicles", 1, "offset_m")

METHOD = Literal["improved", "classic", "paper"]
FENCE_ACTION = Literal["brake", "rtl", "land"]  # formation.geofence.ACTIONS
NETWORK_NAME = r"^[A-Za-z0-9_.\-]+$"  # never a connection string (those hold ':' or '/')


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _fail(kind: str, template: str, value: Any, **ctx: str) -> PydanticCustomError:
    return PydanticCustomError(kind, template, {"got": _shown(value), **ctx})


def _text(value: Any) -> Any:
    if not isinstance(value, str) or not value:
        raise _fail("text", "expected a non-empty string, got {got}", value)
    return value


def _pair(names: str) -> Any:
    def check(value: Any) -> Any:
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            raise _fail("pair", "expected {names}, got {got}", value, names=names)
        return value

    return check


def _none_is_empty(value: Any) -> Any:
    return [] if value is None else value


def _polygon(value: list) -> list:
    if len(value) < 3:
        raise PydanticCustomError(
            "polygon", "expected a list of at least 3 vertices, got {count}", {"count": len(value)}
        )
    return value


def _network_name(value: Any) -> Any:
    if not isinstance(value, str) or not re.match(NETWORK_NAME, value):
        raise _fail("network_name", "expected letters, digits, '_', '.' or '-', got {got}", value)
    return value


def _connections(value: Any) -> Any:
    value = [value] if isinstance(value, str) else value
    if not isinstance(value, list) or not all(isinstance(c, str) and c for c in value):
        raise _fail("connections", "expected a connection string or a list of them, got {got}", value)
    return value


Number = Annotated[float, Strict(), AllowInfNan(False)]
Integer = Annotated[int, Strict()]
Flag = Annotated[bool, Strict()]
Text = Annotated[str, BeforeValidator(_text), Field(min_length=1)]
Vec2 = Annotated[tuple[Number, Number], BeforeValidator(_pair("[east, north]"))]
Lat = Annotated[Number, Field(ge=-90, le=90)]
Lon = Annotated[Number, Field(ge=-180, le=180)]
LatLon = Annotated[tuple[Lat, Lon], BeforeValidator(_pair("[lat, lon]"))]
Polygon = Annotated[list[Vec2], AfterValidator(_polygon), Field(json_schema_extra={"minItems": 3})]
LatLonPolygon = Annotated[list[LatLon], AfterValidator(_polygon), Field(json_schema_extra={"minItems": 3})]
_TEXT_SCHEMA = {"type": "string", "minLength": 1}
Connections = Annotated[
    list[str],
    BeforeValidator(_connections),
    WithJsonSchema({"anyOf": [_TEXT_SCHEMA, {"type": "array", "items": _TEXT_SCHEMA}]}),
]


class _Section(BaseModel):
    """A mapping of the mission file: unknown keys are errors, so a typo never falls back to a default."""

    model_config = ConfigDict(extra="forbid")


class Origin(_Section):
    """Geodetic origin of the mission frame (WGS-84)."""

    lat_deg: Lat = Field(default=47.397742, description="latitude of the frame origin, deg (WGS-84)")
    lon_deg: Lon = Field(default=8.545594, description="longitude of the frame origin, deg")
    alt_m: Number = Field(default=488.0, description="altitude of the frame origin, m AMSL")


class Limits(_Section):
    """Vehicle limits."""

    max_speed_m_s: Number = Field(default=8.0, gt=0, description="horizontal speed limit of every setpoint, m/s")
    max_accel_m_s2: Number = Field(
        default=3.0,
        gt=0,
        description="limit of the acceleration, and of the change of the commanded velocity per second, m/s2",
    )
    max_climb_m_s: Number = Field(default=2.5, gt=0, description="climb rate limit, m/s")
    max_descent_m_s: Number = Field(default=1.5, gt=0, description="descent rate limit, m/s")
    vel_time_constant_s: Number = Field(
        default=0.3,
        gt=0,
        description="velocity-loop time constant of the simulated vehicle, and the lag the safety filter plans "
        "with (longer for ArduPilot, 0.9 s, --velocity-lag), s",
    )


class Consensus(_Section):
    """Second-order consensus gains (eq 5)."""

    omega: Number = Field(default=0.15, gt=0, description="omega, gain on position (formation) errors, 1/s2")
    phi: Number = Field(default=1.5, gt=0, description="phi, gain on velocity errors, 1/s")
    leader_weight: Number = Field(
        default=0.25,
        ge=0,
        le=1,
        description="pinning b_i of the followers that do not hear the leader in the graph (those that do have 1); "
        "0 keeps the graph's own pinning",
    )


class Leader(_Section):
    """Goal seeking of a companion-steered leader."""

    cruise_speed_m_s: Number = Field(
        default=3.0, gt=0, description="leader speed far from the goal (and the speed scale of the APF), m/s"
    )
    gain_1_s: Number = Field(default=0.4, gt=0, description="speed = gain x distance near the goal, 1/s")
    goal_tolerance_m: Number = Field(
        default=1.0,
        gt=0,
        description="distance of the leader's filtered position from its goal at which it counts as arrived, m",
    )
    waypoint_radius_m: Number = Field(
        default=2.0, gt=0, description="a waypoint before the goal counts as passed this close to the leader, m"
    )


class Apf(_Section):
    """Potential field (eqs 7, 8, 17, 18)."""

    method: METHOD = Field(
        default="improved",
        description="improved (ours), classic (eqs 7-8 gradient, hard switch) or paper (the paper's method as "
        "written); --apf overrides",
    )
    safety_filter: Flag | None = Field(
        default=None,
        description="the safety filter (formation/kernels/pairwise.py); none: on for improved and classic, "
        "off for paper",
    )
    routes: Flag = Field(
        default=True, description="improved steers along the shortest routes around the static obstacles"
    )
    headings: Integer = Field(default=72, ge=4, le=3600, description="n, sampled directions of eq 17")
    step_m: Number = Field(default=2.0, gt=0, description="l, distance of the sampled points, m")
    smoothing: Number = Field(default=0.3, gt=0, le=1, description="b of U_s = b U + (1 - b) U_s(previous); 1 disables")
    attraction_gain: Number = Field(default=1.0, gt=0, description="zeta_a of eq 7")
    lookahead_m: Number = Field(
        default=5.0, gt=0, description="distance of the improved field's attraction point ahead of the UAV, m"
    )
    repulsion_gain: Number = Field(default=400.0, ge=0, description="zeta_rep of eq 18")
    sigma_obstacle_m: Number = Field(
        default=2.0, gt=0, description="clearance at which an obstacle's eq 18 term falls to 1/e, m"
    )
    sigma_uav_m: Number = Field(default=8.0, gt=0, description="the same for UAVs of other groups, m")
    sigma_mate_m: Number = Field(default=3.0, gt=0, description="the same for the UAV's own group mates, m")
    cutoff_sigmas: Number = Field(
        default=3.0, ge=0.5, description="eq 18 terms beyond an exponent of this squared are dropped"
    )
    classic_gain: Number = Field(default=300000.0, ge=0, description="psi of eq 8 (classic method)")
    influence_m: Number = Field(
        default=25.0, gt=0, description="lambda_0 of eq 8, clearance beyond which the classic repulsion is zero, m"
    )
    blend_start_m: Number = Field(
        default=15.0, gt=0, description="obstacle clearance where the APF starts to take over, m"
    )
    blend_full_m: Number = Field(
        default=4.0, ge=0, description="obstacle clearance where the APF has taken over (< blend_start_m), m"
    )
    blend_uav_start_m: Number = Field(
        default=25.0, gt=0, description="centre distance to a UAV of another group where the APF starts to take over, m"
    )
    blend_uav_full_m: Number = Field(default=10.0, ge=0, description="... and has taken over (< blend_uav_start_m), m")
    goal_approach_m: Number = Field(
        default=20.0,
        gt=0,
        description="within this distance d of its final target, the improved field turns a UAV at most "
        "80 deg x d / goal_approach_m from its nominal heading, m",
    )


class Hold(_Section):
    """When the formation counts as holding at the goal (on low-pass filtered positions and velocities)."""

    formation_tolerance_m: Number = Field(
        default=1.5, gt=0, description="largest distance of a follower's filtered position from its slot, m"
    )
    speed_m_s: Number = Field(default=0.3, gt=0, description="every vehicle's filtered 3-D speed below this, m/s")
    filter_s: Number = Field(
        default=2.0, ge=0, le=60, description="time constant of the first-order filter (0: the raw samples), s"
    )


class Obstacle(_Section):
    """A vertical cylinder."""

    center_m: Vec2 = Field(description="[east, north] of its axis, m")
    radius_m: Number = Field(gt=0, description="radius, m")


class Vehicle(_Section):
    """One UAV of a group."""

    name: Text = Field(description="unique vehicle name")
    role: Literal["leader", "follower"] = Field(description="leader or follower (exactly one leader per group)")
    position_m: Vec2 = Field(description="initial [east, north] (where the simulator spawns it), m")
    velocity_m_s: Vec2 = Field(default=(0.0, 0.0), description="initial [east, north] velocity (airborne start), m/s")
    offset_m: Vec2 = Field(
        default=(0.0, 0.0), description="formation offset F_i from the leader, [east, north]; the leader's is [0, 0], m"
    )
    connection: Text | None = Field(
        default=None,
        description="pymavlink connection string (udpin:0.0.0.0:14540, tcp:127.0.0.1:5760, /dev/ttyUSB0,57600); "
        "none: the bundled simulator, or the network's connections",
    )
    network: Text | None = Field(
        default=None, description="name of the mission network (networks[]) the vehicle is on; not with connection"
    )
    sysid: Annotated[Integer, Field(ge=1, le=MAX_SYSTEMS)] | None = Field(
        default=None,
        description="MAVLink system id the vehicle reports, unique in its network; none: its index + 1 in its "
        "network, or in the mission without networks",
    )


class Group(_Section):
    """A formation: one leader, its followers, the graph and the goal."""

    name: Text = Field(description="unique group name")
    goal_m: Vec2 = Field(description="[east, north] goal of the leader, m")
    waypoints_m: Annotated[list[Vec2], BeforeValidator(_none_is_empty)] = Field(
        default=[],
        description="[[east, north], ...] points a companion-steered leader flies through, in order, before its "
        "goal, m",
    )
    altitude_m: Number = Field(gt=0, description="flight height of the group above the origin, m")
    vehicles: list[Vehicle] = Field(min_length=1, description="the vehicles, exactly one with role: leader")
    topology: Literal["complete", "ring", "chain", "star", "edges"] = Field(
        default="complete",
        description="the consensus graph: complete, ring, chain (in file order), star (around the leader) or "
        "edges (the edges field)",
    )
    edges: list[Annotated[tuple[Text, Text], BeforeValidator(_pair("[name, name]"))]] = Field(
        default=[],
        description="with topology: edges, the [name, name] pairs; every follower needs a path from the leader",
    )
    leader: Literal["companion", "autopilot"] = Field(
        default="companion",
        description="companion: the companion steers the leader to goal_m; autopilot: the leader flies its own "
        "autopilot mission and is only read",
    )


class Signing(_Section):
    """MAVLink 2 signing of the companion's links; the key itself is never in the mission."""

    key_file: Text | None = Field(
        default=None,
        description="file holding 64 hex digits, or a passphrase whose SHA-256 is the key; relative to the "
        "mission file's folder (give exactly one of key_file, key_env)",
    )
    key_env: Text | None = Field(default=None, description="environment variable holding the same")
    require: Flag = Field(
        default=True,
        description="drop (and count) unsigned messages; wrongly signed or replayed ones are always dropped",
    )
    link_id: Integer = Field(
        default=0, ge=0, le=255, description="signing link id of the first link; the k-th link uses link_id + k"
    )


class Network(_Section):
    """A MAVLink network: its own system-id space (1..254)."""

    name: Annotated[str, Field(pattern=NETWORK_NAME), BeforeValidator(_network_name)] = Field(
        description="unique name (letters, digits, _, ., -) that vehicles give as network"
    )
    connections: Connections = Field(
        default=[],
        description="a connection string, or a list of them, over which the network's vehicles are heard and "
        "reached; none: the bundled simulator serves the network",
    )
    signing: Signing | None = Field(default=None, description="the network's own signing key (else the mission's)")


class Area(_Section):
    """A geofence area: exactly one of polygon_m, polygon_latlon, center_m (with radius_m) or center_latlon (with
    radius_m)."""

    model_config = ConfigDict(
        json_schema_extra={
            "oneOf": [{"required": [key]} for key in ("polygon_m", "polygon_latlon", "center_m", "center_latlon")]
        }
    )

    polygon_m: Polygon | None = Field(
        default=None, description="[[east, north], ...], 3 vertices or more, not self-intersecting, m"
    )
    polygon_latlon: LatLonPolygon | None = Field(default=None, description="[[lat, lon], ...], 3 vertices or more, deg")
    center_m: Vec2 | None = Field(default=None, description="[east, north] centre of a circle, m")
    center_latlon: LatLon | None = Field(default=None, description="[lat, lon] centre of a circle, deg")
    radius_m: Annotated[Number, Field(gt=0)] | None = Field(default=None, description="radius of the circle, m")


class Geofence(_Section):
    """Where the vehicles may fly: inside every inclusion area, outside every exclusion area, within the band."""

    inclusion: Annotated[list[Area], BeforeValidator(_none_is_empty)] = Field(
        default=[], description="areas a vehicle must be inside, every one"
    )
    exclusion: Annotated[list[Area], BeforeValidator(_none_is_empty)] = Field(
        default=[], description="areas a vehicle must never be inside"
    )
    min_alt_m: Number | None = Field(default=None, description="lower edge of the altitude band above the origin, m")
    max_alt_m: Number | None = Field(default=None, description="upper edge of the altitude band above the origin, m")
    margin_m: Number = Field(default=2.0, ge=0, description="kept from every edge, m")
    action: FENCE_ACTION = Field(default="brake", description="what a vehicle found outside is sent to")
    first_fix_margin_m: Number = Field(
        default=50.0,
        ge=0,
        description="a vehicle whose first fix lies further outside than this is refused before take-off, m",
    )


class Mission(_Section):
    """A formation-companion mission (docs/missions.md): metres east (x) and north (y) of origin; heights above
    the origin's altitude."""

    model_config = ConfigDict(title="formation-companion mission")

    scene: Text = Field(description="name, copied into the summary")
    groups: list[Group] = Field(min_length=1, description="the groups (formations)")
    obstacles: Annotated[list[Obstacle], BeforeValidator(_none_is_empty)] = Field(
        default=[], description="vertical cylinders"
    )
    origin: Origin = Field(default=Origin(), description="geodetic origin of the frame")
    time_step_s: Number = Field(default=0.05, ge=0.005, le=1.0, description="control period, s")
    duration_s: Number = Field(
        default=300.0, gt=0, description="the run is aborted if the hold at the goal has not completed by then, s"
    )
    hold_s: Number = Field(
        default=10.0, ge=0, description="(shorter than duration_s) hold in formation at the goal before ending, s"
    )
    uav_radius_m: Number = Field(
        default=0.5, gt=0, description="UAV size r_u (collisions are closer than 2 r_u, or r_u to a surface), m"
    )
    safety_distance_m: Number = Field(
        default=5.0,
        gt=0,
        description="minimum centre distance between UAVs and clearance to obstacle surfaces the controller keeps, m",
    )
    uncertainty_sigmas: Number = Field(
        default=3.0,
        ge=0,
        description="the safety distance is widened by this many of each vehicle's reported position standard "
        "deviations (GPS_RAW_INT h_acc, PX4's ESTIMATOR_STATUS), so that it holds in the true positions",
    )
    start: Literal["ground", "airborne"] = Field(
        default="ground", description="ground: take off first; airborne: vehicles start in flight"
    )
    end: Literal["land", "hold"] = Field(default="land", description="land or hold once the hold time is over")
    abort: Literal["brake", "land"] = Field(
        default="brake", description="brake (and hold position) or land on Ctrl-C, SIGTERM, refusals and failures"
    )
    limits: Limits = Field(default=Limits(), description="vehicle limits")
    consensus: Consensus = Field(default=Consensus(), description="consensus gains")
    leader: Leader = Field(default=Leader(), description="goal seeking of a companion-steered leader")
    apf: Apf = Field(default=Apf(), description="potential field")
    hold: Hold = Field(default=Hold(), description="when the formation counts as holding at the goal")
    signing: Signing | None = Field(
        default=None, description="MAVLink 2 signing of the companion's links; --signing-key overrides it"
    )
    networks: Annotated[list[Network], Field(min_length=1)] | None = Field(
        default=None,
        description="MAVLink networks, each its own system-id space; a fleet of more than 254 needs several",
    )
    geofence: Geofence | None = Field(default=None, description="where the vehicles may fly")


_OWN = frozenset({"text", "pair", "polygon", "network_name", "connections"})  # the validators' own errors above
_WORDS = {  # pydantic's error type -> the problem; {got}: the value given
    "missing": "missing",
    "model_type": "expected a mapping, got {type}",
    "float_type": "expected a number, got {got}",
    "int_type": "expected an integer, got {got}",
    "finite_number": "must be finite, got {got}",
    "bool_type": "expected true or false, got {got}",
    "list_type": "expected a list, got {got}",
}
_BOUNDS = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<="}


def problem(exc: ValidationError) -> tuple[Loc, str]:
    """The path of pydantic's first error in a mission mapping and the problem in a few words (an unknown
    field first: it is most often a typo of a field the other errors miss)."""
    errors = exc.errors()
    first = next((e for e in errors if e["type"] in ("extra_forbidden", "invalid_key")), errors[0])
    loc, kind, value, ctx = tuple(first["loc"]), first["type"], first["input"], first.get("ctx") or {}
    if kind in _OWN:
        return loc, first["msg"]
    if kind in ("extra_forbidden", "invalid_key"):
        model = _model_at(loc[:-1])
        return loc, "unknown field" + (f" (allowed: {', '.join(sorted(model.model_fields))})" if model else "")
    if kind in _BOUNDS:
        return loc, f"must be {_BOUNDS[kind]} {_bound(next(iter(ctx.values())))}, got {_shown(value)}"
    if kind == "literal_error":
        options = re.findall(r"'([^']*)'", str(ctx.get("expected", "")))
        return loc, f"expected one of {', '.join(options)}, got {_shown(value)}"
    if kind == "too_short" and ctx.get("min_length") == 1:
        return loc, "expected a non-empty list"
    if kind in _WORDS:
        return loc, _WORDS[kind].format(got=_shown(value), type=type(value).__name__)
    return loc, f"{first['msg'][:1].lower()}{first['msg'][1:]}, got {_shown(value)}"


def _bound(value: Any) -> str:
    return str(int(value)) if isinstance(value, float) and value.is_integer() else str(value)


def _model_at(loc: Loc) -> type[BaseModel] | None:
    """The model whose mapping lies at ``loc`` of a mission mapping (list indices pass through)."""
    model: type[BaseModel] | None = Mission
    for part in loc:
        if model is None:
            return None
        if isinstance(part, str):
            info = model.model_fields.get(part)
            model = _model_in(info.annotation) if info is not None else None
    return model


def _model_in(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    return next(filter(None, (_model_in(arg) for arg in get_args(annotation))), None)


class _Generator(GenerateJsonSchema):
    """Pydantic's JSON Schema without the titles it makes up from field names ("Max Speed M S"): the key is
    the name, the description says what it is."""

    def field_title_should_be_set(self, schema: Any) -> bool:
        return False


def json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a mission file."""
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        **Mission.model_json_schema(schema_generator=_Generator),
    }

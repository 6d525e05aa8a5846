"""QGroundControl plan files (``.plan``, JSON) as missions.

A plan gives where to fly: its planned home is the mission's origin; its mission items'
positions (NAV_WAYPOINT and the loiter and spline items, then NAV_LAND's) are the leader's
waypoints and, the last of them, its goal; NAV_TAKEOFF (else the first waypoint) gives the
altitude above home; hoverSpeed (or a DO_CHANGE_SPEED before the first waypoint) the leader's
cruise speed; its geofence (``geoFence.polygons`` and ``circles``) the mission's geofence, and
every exclusion area is an obstacle too (a polygon by its enclosing circle), so the law
steers round what the fence forbids. What the companion does not use (survey and other
complex items, camera and other DO_ items, rally points) is named in ``ignored``.

The formation comes from a mission mapping without the parts the plan supplies (``formation``:
groups, offsets, limits, ...; its first group flies the plan; with a plan of a fence alone,
its groups give their goals and altitudes); by default a leader and three
followers in the shape of the shipped static scene, starting on the ground at home in their
slots. Errors name the JSON path (``plan.mission.items[3].params[4]``). Pure: a mapping in,
a mission mapping out, for formation.mission.parse_mission (companion.mission_file reads the
files and joins the two).
"""

from __future__ import annotations

import copy
import math
from typing import Any

import pymap3d

from formation.errors import FormationError


class PlanError(FormationError):
    """A plan file that cannot be flown; the message names the JSON path (companion.mission_file
    reports it as a MissionError)."""


NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TURNS, NAV_LOITER_TIME = 16, 17, 18, 19
NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF, NAV_LOITER_TO_ALT, NAV_SPLINE_WAYPOINT = 20, 21, 22, 31, 82
DO_CHANGE_SPEED = 178
ROUTE_COMMANDS = {
    NAV_WAYPOINT,
    NAV_LOITER_UNLIM,
    NAV_LOITER_TURNS,
    NAV_LOITER_TIME,
    NAV_LOITER_TO_ALT,
    NAV_SPLINE_WAYPOINT,
}
FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT = 0, 3, 5, 6
RELATIVE_FRAMES = {FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT}
AMSL_FRAMES = {FRAME_GLOBAL, FRAME_GLOBAL_INT}

# the shipped static scene's shape: (name, role, offset east, north)
DEFAULT_SHAPE = (
    ("leader", "leader", 0.0, 0.0),
    ("follower1", "follower", -12.0, -12.0),
    ("follower2", "follower", 0.0, -12.0),
    ("follower3", "follower", -12.0, 0.0),
)
PLAN_SUPPLIES = ("origin", "geofence")  # top-level keys a formation may not give (the plan's)
GROUP_SUPPLIES = ("goal_m", "waypoints_m")


def _field(data: Any, key: str, path: str, kind: type | tuple[type, ...]) -> Any:
    if not isinstance(data, dict) or key not in data:
        raise PlanError(f"{path}.{key}: missing")
    value = data[key]
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if (isinstance(value, bool) and bool not in kinds) or not isinstance(value, kind):
        names = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
        raise PlanError(f"{path}.{key}: expected {names}, got {value!r}")
    return value


def _mapping(value: Any, path: str) -> dict:
    if not isinstance(value, dict):
        raise PlanError(f"{path}: expected a JSON object, got {value!r}"[:200])
    return value


def _latlon(value: Any, path: str) -> tuple[float, float]:
    ok = isinstance(value, list) and len(value) >= 2
    if not ok or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value[:2]):
        raise PlanError(f"{path}: expected [lat, lon, ...], got {value!r}"[:200])
    lat, lon = float(value[0]), float(value[1])
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):  # NaN too
        raise PlanError(f"{path}: [{lat}, {lon}] is no latitude and longitude")
    return lat, lon


class _Frame:
    """Lat/lon to the mission frame about the planned home."""

    def __init__(self, lat: float, lon: float, alt: float) -> None:
        self.lat, self.lon, self.alt = lat, lon, alt

    def metres(self, lat: float, lon: float) -> list[float]:
        e, n, _ = pymap3d.geodetic2enu(lat, lon, self.alt, self.lat, self.lon, self.alt)
        return [round(float(e), 3), round(float(n), 3)]


def _item_position(item: dict, path: str) -> tuple[float, float, float] | None:
    """(lat, lon, alt) of a SimpleItem, None where it has none (0, 0: QGC's 'here')."""
    if "params" in item and "coordinate" not in item:  # the older format: 4 params and a coordinate
        params = _field(item, "params", path, list)
        if len(params) != 7:
            raise PlanError(f"{path}.params: expected 7 values, got {len(params)}")
        lat, lon, alt = params[4], params[5], params[6]
        where = f"{path}.params"
        for k, v in ((4, lat), (5, lon), (6, alt)):
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
                raise PlanError(f"{where}[{k}]: expected a number, got {v!r}")
    else:
        coord = _field(item, "coordinate", path, list)
        if len(coord) != 3:
            raise PlanError(f"{path}.coordinate: expected [lat, lon, alt], got {coord!r}")
        lat, lon, alt = coord
    if lat is None or lon is None or (lat == 0 and lon == 0):
        return None
    lat, lon = _latlon([lat, lon], f"{path}.coordinate" if "coordinate" in item else f"{path}.params[4:6]")
    return lat, lon, float(alt or 0.0)


def _areas(fence: dict, frame: _Frame, path: str) -> tuple[list, list, list, list[str]]:
    """(inclusion areas, exclusion areas, obstacles, ignored) of a plan's geoFence."""
    fence = _mapping(fence, path)
    inclusion: list[dict] = []
    exclusion: list[dict] = []
    obstacles: list[dict] = []
    ignored: list[str] = []
    polygons = fence.get("polygons", [])
    circles = fence.get("circles", [])
    if "polygon" in fence and fence["polygon"]:  # the version 1 form: one inclusion polygon
        polygons = [{"inclusion": True, "polygon": fence["polygon"]}]
    if not isinstance(polygons, list):
        raise PlanError(f"{path}.polygons: expected a list, got {polygons!r}")
    if not isinstance(circles, list):
        raise PlanError(f"{path}.circles: expected a list, got {circles!r}")
    for i, poly in enumerate(polygons):
        where = f"{path}.polygons[{i}]"
        points = _field(_mapping(poly, where), "polygon", where, list)
        if len(points) < 3:
            raise PlanError(f"{where}.polygon: expected at least 3 vertices, got {len(points)}")
        latlon = [list(_latlon(p, f"{where}.polygon[{k}]")) for k, p in enumerate(points)]
        inside = _field(poly, "inclusion", where, bool) if "inclusion" in poly else True
        (inclusion if inside else exclusion).append({"polygon_latlon": latlon})
        if not inside:  # an obstacle too: the enclosing circle about the vertices' centroid
            xy = [frame.metres(*p) for p in latlon]
            cx, cy = sum(p[0] for p in xy) / len(xy), sum(p[1] for p in xy) / len(xy)
            r = max(math.hypot(p[0] - cx, p[1] - cy) for p in xy)
            obstacles.append({"center_m": [round(cx, 3), round(cy, 3)], "radius_m": round(r, 3)})
    for i, item in enumerate(circles):
        where = f"{path}.circles[{i}]"
        circle = _field(_mapping(item, where), "circle", where, dict)
        centre = _latlon(_field(circle, "center", f"{where}.circle", list), f"{where}.circle.center")
        radius = _field(circle, "radius", f"{where}.circle", (int, float))
        if not (math.isfinite(radius) and radius > 0):
            raise PlanError(f"{where}.circle.radius: must be > 0, got {radius!r}")
        inside = _field(item, "inclusion", where, bool) if "inclusion" in item else True
        area = {"center_latlon": list(centre), "radius_m": float(radius)}
        (inclusion if inside else exclusion).append(area)
        if not inside:
            obstacles.append({"center_m": frame.metres(*centre), "radius_m": float(radius)})
    if fence.get("breachReturn"):
        ignored.append("geoFence.breachReturn")
    return inclusion, exclusion, obstacles, ignored


def mission_from_plan(plan: Any, formation: dict | None = None, scene: str = "plan") -> tuple[dict, list[str]]:
    """The mission mapping of a QGroundControl ``plan`` (its parsed JSON) flown by ``formation``
    (a mission mapping without origin, geofence and its first group's goal and waypoints; None:
    DEFAULT_SHAPE), and what the companion ignored (module docstring)."""
    if not isinstance(plan, dict):
        raise PlanError(f"plan: expected a JSON object, got {type(plan).__name__}")
    if plan.get("fileType") != "Plan":
        raise PlanError(f"plan.fileType: expected 'Plan' (a QGroundControl plan file), got {plan.get('fileType')!r}")
    mission = _field(plan, "mission", "plan", dict)
    home = _field(mission, "plannedHomePosition", "plan.mission", list)
    lat0, lon0 = _latlon(home, "plan.mission.plannedHomePosition")
    alt0 = float(home[2]) if len(home) > 2 and isinstance(home[2], (int, float)) and math.isfinite(home[2]) else 0.0
    frame = _Frame(lat0, lon0, alt0)
    items = _field(mission, "items", "plan.mission", list)
    ignored: list[str] = []
    route: list[list[float]] = []
    altitude = None
    speed = mission.get("hoverSpeed")
    for i, item in enumerate(items):
        path = f"plan.mission.items[{i}]"
        kind = _field(_mapping(item, path), "type", path, str)
        if kind == "ComplexItem":
            ignored.append(f"{path} ({item.get('complexItemType', 'complex item')})")
            continue
        if kind != "SimpleItem":
            raise PlanError(f"{path}.type: expected SimpleItem or ComplexItem, got {kind!r}")
        command = _field(item, "command", path, int)
        frame_id = _field(item, "frame", path, int) if "frame" in item else FRAME_GLOBAL_RELATIVE_ALT
        if command == DO_CHANGE_SPEED:
            params = _field(item, "params", path, list)
            if not route and len(params) > 1 and isinstance(params[1], (int, float)) and params[1] > 0:
                speed = params[1]
            continue
        if command not in ROUTE_COMMANDS | {NAV_TAKEOFF, NAV_LAND, NAV_RETURN_TO_LAUNCH}:
            ignored.append(f"{path} (command {command})")
            continue
        if command == NAV_TAKEOFF and altitude is None:  # its altitude counts wherever it is ("here": 0, 0)
            source = item.get("coordinate") if "coordinate" in item else item.get("params")
            raw = source[-1] if isinstance(source, list) and len(source) in (3, 7) else None
            if isinstance(raw, (int, float)) and not isinstance(raw, bool) and math.isfinite(raw) and raw > 0:
                altitude = float(raw) - (alt0 if frame_id in AMSL_FRAMES else 0.0)
        if command == NAV_RETURN_TO_LAUNCH:
            route.append([0.0, 0.0])  # home
            continue
        pos = _item_position(item, path)
        if pos is not None and frame_id not in RELATIVE_FRAMES | AMSL_FRAMES:
            raise PlanError(f"{path}.frame: {frame_id} is not supported (give altitudes above home or AMSL)")
        if pos is not None and altitude is None and command in ROUTE_COMMANDS | {NAV_TAKEOFF}:
            altitude = pos[2] - (alt0 if frame_id in AMSL_FRAMES else 0.0)
        if command == NAV_TAKEOFF or pos is None:
            continue
        route.append(frame.metres(pos[0], pos[1]))
    if route and (altitude is None or not altitude > 0):
        raise PlanError("plan.mission.items: no take-off or waypoint altitude above home")
    altitude_m = float(altitude) if altitude is not None else 0.0
    inclusion, exclusion, obstacles, fence_ignored = _areas(plan.get("geoFence") or {}, frame, "plan.geoFence")
    ignored += fence_ignored
    rally = _mapping(plan.get("rallyPoints") or {}, "plan.rallyPoints").get("points") or []
    if rally:
        ignored.append(f"rallyPoints ({len(rally) if isinstance(rally, list) else 'given'})")
    data = copy.deepcopy(formation) if formation is not None else _default_formation(scene)
    for key in PLAN_SUPPLIES:
        if key in data:
            raise PlanError(f"formation.{key}: the plan gives it; remove it from the formation")
    groups = data.get("groups")
    if not isinstance(groups, list) or not groups or not isinstance(groups[0], dict):
        raise PlanError("formation.groups: expected a non-empty list of groups")
    if route:
        for key in GROUP_SUPPLIES:
            if key in groups[0]:
                raise PlanError(f"formation.groups[0].{key}: the plan gives it; remove it from the formation")
        groups[0]["goal_m"] = route[-1]
        if len(route) > 1:
            groups[0]["waypoints_m"] = route[:-1]
        groups[0].setdefault("altitude_m", round(altitude_m, 3))
    elif formation is None or "goal_m" not in groups[0]:  # a fence-only plan: the formation says where to go
        raise PlanError(
            "plan.mission.items: no item with a position to fly to (waypoint, loiter or land); a plan with a fence "
            "alone needs --formation with the groups' goal_m and altitude_m"
        )
    data["origin"] = {"lat_deg": lat0, "lon_deg": lon0, "alt_m": alt0}
    data.setdefault("scene", scene)
    if isinstance(speed, (int, float)) and not isinstance(speed, bool) and speed > 0:
        data.setdefault("leader", {}).setdefault("cruise_speed_m_s", float(speed))
    if obstacles:
        data["obstacles"] = list(data.get("obstacles", []) or []) + obstacles
    if inclusion or exclusion:
        data["geofence"] = {"inclusion": inclusion, "exclusion": exclusion}
    return data, ignored


def _default_formation(scene: str) -> dict:
    return {
        "scene": scene,
        "start": "ground",
        "end": "land",
        "groups": [
            {
                "name": "group1",
                "vehicles": [
                    {
                        "name": name,
                        "role": role,
                        "position_m": [e, n],
                        **({"offset_m": [e, n]} if role != "leader" else {}),
                    }
                    for name, role, e, n in DEFAULT_SHAPE
                ],
            }
        ],
    }

"""Write missions/swarm-100.yaml: twelve groups of eight crossing a 400 m square.

Four streams of three groups each (east, west, north, south), the opposite streams on
lanes 35 m apart so that they pass each other, the north-south streams started
``STAGGER_M`` further out so that they cross the east-west lanes just behind those
groups; one cylinder on a lane of each stream. Each group flies in a block of eight
(3-2-3 rows, SLOT_M apart) facing its direction of travel, from an airborne start at
cruise speed, and holds at its goal on the far side.

    python tools/swarm_mission.py [missions/swarm-100.yaml]
"""

from __future__ import annotations

import sys
from pathlib import Path

import yaml

HALF_M = 200.0  # start and goal distance from the centre along each lane
STAGGER_M = 100.0
SLOT_M = 10.0
CRUISE_M_S = 3.0
LANES_M = {
    "east": (-70.0, 0.0, 70.0),
    "west": (-35.0, 35.0, 105.0),
    "north": (-70.0, 0.0, 70.0),
    "south": (-35.0, 35.0, 105.0),
}
HEADINGS = {"east": (1.0, 0.0), "west": (-1.0, 0.0), "north": (0.0, 1.0), "south": (0.0, -1.0)}
# (along-track, cross-track) slots behind the leader: rows of 3, 2 and 3
SLOTS = [
    (0.0, 0.0),
    (0.0, -SLOT_M),
    (0.0, SLOT_M),
    (-SLOT_M, -SLOT_M / 2),
    (-SLOT_M, SLOT_M / 2),
    (-2 * SLOT_M, -SLOT_M),
    (-2 * SLOT_M, 0.0),
    (-2 * SLOT_M, SLOT_M),
]
OBSTACLES = [((-110.0, 0.0), 8.0), ((110.0, 35.0), 8.0), ((0.0, -130.0), 8.0), ((35.0, 130.0), 8.0)]


def _round(v: tuple[float, float]) -> list[float]:
    return [round(v[0], 3) + 0.0, round(v[1], 3) + 0.0]


def groups() -> list[dict]:
    out = []
    for stream, lanes in LANES_M.items():
        he, hn = HEADINGS[stream]
        ce, cn = -hn, he  # cross-track axis (left of the heading)
        start = HALF_M + (STAGGER_M if stream in ("north", "south") else 0.0)
        for k, lane in enumerate(lanes):
            lane_e, lane_n = (0.0, lane) if stream in ("east", "west") else (lane, 0.0)
            lead_e, lead_n = lane_e - he * start, lane_n - hn * start
            vehicles = []
            for i, (along, cross) in enumerate(SLOTS):
                off = (along * he + cross * ce, along * hn + cross * cn)
                vehicles.append(
                    {
                        "name": f"{stream}{k + 1}_{'leader' if i == 0 else f'f{i}'}",
                        "role": "leader" if i == 0 else "follower",
                        "position_m": _round((lead_e + off[0], lead_n + off[1])),
                        "velocity_m_s": _round((CRUISE_M_S * he, CRUISE_M_S * hn)),
                        **({} if i == 0 else {"offset_m": _round(off)}),
                    }
                )
            out.append(
                {
                    "name": f"{stream}{k + 1}",
                    "goal_m": _round((lane_e + he * HALF_M, lane_n + hn * HALF_M)),
                    "altitude_m": 20,
                    "topology": "complete",
                    "vehicles": vehicles,
                }
            )
    return out


def mission() -> dict:
    return {
        "scene": "swarm-100",
        "origin": {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_m": 488.0},
        "time_step_s": 0.05,
        "duration_s": 600,
        "hold_s": 5,
        "start": "airborne",
        "end": "hold",
        "abort": "brake",
        "uav_radius_m": 0.5,
        "safety_distance_m": 5.0,
        "leader": {"cruise_speed_m_s": CRUISE_M_S},
        "obstacles": [{"center_m": list(c), "radius_m": r} for c, r in OBSTACLES],
        "groups": groups(),
    }


HEADER = """# yaml-language-server: $schema=./mission.schema.json
# Swarm scene: 96 UAVs in twelve groups of eight crossing a 400 m square (written by
# tools/swarm_mission.py). Four streams of three groups (east, west, north, south); opposite
# streams pass each other on lanes 35 m apart, the north-south streams cross the east-west
# lanes just behind those groups, and one cylinder stands on a lane of each stream. Airborne
# start at cruise speed, hold at the goals. No connections or system ids: the bundled
# simulator, ids 1..96. Frame: metres east (x) and north (y) of `origin`.
"""


def _flow(value) -> str:
    """One value as a one-line YAML flow (a scalar without the document end marker)."""
    return yaml.safe_dump(value, default_flow_style=True, width=1000, sort_keys=False).split("\n...")[0].strip()


def text() -> str:
    """The YAML: top-level fields as blocks, one line per vehicle (as the shipped scenes)."""
    data = mission()
    groups_ = data.pop("groups")
    lines = [yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=120).rstrip(), "groups:"]
    for g in groups_:
        lines.append(f"  - name: {g['name']}")
        lines += [f"    {key}: {_flow(g[key])}" for key in ("goal_m", "altitude_m", "topology")]
        lines.append("    vehicles:")
        lines += [f"      - {_flow(v)}" for v in g["vehicles"]]
    return HEADER + "\n".join(lines) + "\n"


def main() -> None:
    path = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).resolve().parents[1] / "missions/swarm-100.yaml")
    path.write_text(text(), encoding="utf-8")
    print(path)


if __name__ == "__main__":
    main()

"""The personalities replayed with real autopilot SITL flights' own setpoints: a guard that keeps the
simulator as harsh as the real stacks.

tests/data/sitl-flights/ holds flights of this project on real autopilots (ArduCopter 4.7 SITL and PX4 v1.17
SIH, the paper's two scenes from the ground; columns trimmed, values rounded to 1 mm, 1 mm/s and
0.1 mm/s, below GLOBAL_POSITION_INT's resolution): per 20 Hz tick each vehicle's measured position
and velocity beside the velocity it was commanded. The companion sent each command with its
acceleration feed-forward, the command's change over the tick, so both are replayed (for PX4 the
command recorded is the tracked setpoint, and the feed-forward sent was the law's own change, which
the trajectory does not hold: the replay takes the setpoint's change, an approximation): every
vehicle's velocity-loop model (sim_bridge.response, the flight's autopilot's parameters) starts from
the measured state and then flies the commands alone, open loop, at the simulator's 50 Hz physics
step, as the autopilot did.

The guard for a whole flight: the model is at most half as far (RMS over the fleet, horizontal) from
the autopilot's velocities as the commands are (the commands are the model "the vehicle does what it
is told": a simulator that flew them exactly would score 1), or within 0.1 m/s where the vehicles
followed their commands that closely anyway (ArduCopter's static flight: 0.06 m/s; SITL's velocity
noise is 0.005 m/s for ArduCopter, 0.03-0.08 m/s for PX4 SIH, and the report's resolution 0.01 m/s).

The flight of 2026-12-24 on ArduCopter is the hard case: while the groups cross (35-48 s) the
commands change every 50 ms and swing through every direction, and ArduCopter overshoots them by
about half their swing (GUIDED adds the feed-forward to its S-curve's saturated correction, uncapped,
and limits the correction along and across the target velocity). The personality that capped the sum
replayed the crossing 0.70 of the commands' distance and with no overshoot (0.04 m/s where
ArduCopter's speeds exceeded the commanded peaks by 1.1 m/s): it could not fail as ArduCopter failed.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest

from csv_columns import read_csv, stack, where
from sim_bridge import response as r

FLIGHTS = Path(__file__).resolve().parent / "data" / "sitl-flights"
PHYSICS_DT_S = 0.02  # the simulator's (sim_bridge.server: 50 Hz)
WARM_UP_S = 10.0  # the replay starts from the measured state this long before the judged window
FOLLOWED_M_S = 0.1
CROSSING_S = (35.0, 48.0)  # the 2026-12-24 ArduCopter flight's crossing
STEADY_S = (15.0, 28.0)  # its cruise before it

PARAMS = {"ardupilot": r.ArduPilotParams(), "px4": r.Px4Params()}
WHOLE_FLIGHTS = [
    "ardupilot-sitl-static",
    "ardupilot-sitl-dynamic",
    "ardupilot-sitl-dynamic-2026-12-24",
    "px4-sih-static",
    "px4-sih-static-2026-12-24",
    "px4-sih-dynamic-2026-12-24",
]


@cache
def flight(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Times (T,), and (T, N, 3) commanded velocity, measured velocity and measured position, ENU."""
    df = read_csv(FLIGHTS / f"{name}.csv.gz")
    df = where(df, np.lexsort((df["vehicle"], df["time_s"])))  # by time, then vehicle (stable)
    t = np.unique(df["time_s"])
    n = len(np.unique(df["vehicle"]))
    assert len(df["time_s"]) == len(t) * n  # every tick lists every vehicle

    def cols(*names: str) -> np.ndarray:
        return stack(df, *names).reshape(len(t), n, 3)

    return (
        t,
        cols("cmd_vx_m_s", "cmd_vy_m_s", "cmd_vz_m_s"),
        cols("vx_m_s", "vy_m_s", "vz_m_s"),
        cols("x_m", "y_m", "z_m"),
    )


def replay(name: str, t0_s: float, t1_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The model's and the flight's horizontal velocities (K, N, 2) and the commands over [t0_s, t1_s]."""
    params = PARAMS[name.split("-")[0]]
    t, cmd, meas, pos = flight(name)
    acc = np.zeros_like(cmd)
    acc[1:] = np.diff(cmd, axis=0) / np.diff(t)[:, None, None]
    first = int(np.searchsorted(t, t0_s - WARM_UP_S))
    last = min(int(np.searchsorted(t, t1_s, side="right")), len(t) - 1)
    state = r.initial_state(params, pos[first], meas[first], PHYSICS_DT_S)
    model = []
    for k in range(first, last):
        model.append(state.vel_enu_m_s[:, :2].copy())
        substeps = max(1, round((t[k + 1] - t[k]) / PHYSICS_DT_S))
        for _ in range(substeps):
            state = r.step(params, state, cmd[k], acc[k], (t[k + 1] - t[k]) / substeps)
    window = slice(int(np.searchsorted(t, t0_s)) - first, last - first)
    return np.array(model)[window], meas[first:last, :, :2][window], cmd[first:last, :, :2][window]


def rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1))))


@pytest.mark.parametrize("name", WHOLE_FLIGHTS)
def test_personality_replays_the_sitl_flight_at_most_half_as_far_as_its_commands(name):
    model, measured, command = replay(name, WARM_UP_S, np.inf)
    err, told = rms(model, measured), rms(command, measured)
    assert err <= max(0.5 * told, FOLLOWED_M_S), (err, told)


@pytest.fixture(scope="module")
def crossing():
    return replay("ardupilot-sitl-dynamic-2026-12-24", *CROSSING_S)


def test_ardupilot_replay_of_the_crossing_is_at_most_half_as_far_from_arducopter_as_the_commands(crossing):
    model, measured, command = crossing
    assert rms(model, measured) <= 0.5 * rms(command, measured), (rms(model, measured), rms(command, measured))


def test_ardupilot_replay_overshoots_the_changing_commands_as_arducopter_does(crossing):
    """ArduCopter's speeds over the crossing exceed the commanded peaks; the model's exceed them too, by at
    least half as much (the crossing's remaining error, above, is of that size: 0.7 m/s)."""
    model, measured, command = crossing

    def peak(v: np.ndarray) -> np.ndarray:
        return np.linalg.norm(v, axis=-1).max(axis=0)

    real_excess = float(np.mean(peak(measured) - peak(command)))
    model_excess = float(np.mean(peak(model) - peak(command)))
    assert real_excess > 0.5, real_excess  # what the flight shows, m/s beyond the commanded peak (fleet mean)
    assert 0.5 * real_excess <= model_excess <= 1.5 * real_excess, (model_excess, real_excess)


def test_ardupilot_replay_of_steady_flight_is_within_0_1_m_s():
    model, measured, _ = replay("ardupilot-sitl-dynamic-2026-12-24", *STEADY_S)
    assert rms(model, measured) <= FOLLOWED_M_S

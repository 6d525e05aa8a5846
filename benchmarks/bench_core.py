"""Benchmark of the control step: wall time per tick and peak memory against N.

Run: python benchmarks/bench_core.py [--sizes 4,16,64,200,500] [--ticks 200] [--repeats 5]
N UAVs in groups of eight fly in a square grid 12 m apart with obstacles among them,
so the neighbour queries find realistic numbers of pairs. formation.control.control_step
(the compiled law of formation.kernels) runs ``repeats`` blocks of ``ticks`` ticks; the
table gives the median block's wall and CPU time per tick (CPU time leaves out the time
this process waited for a core that others were using) and the peak of Python's own
allocations in one call (tracemalloc; the kernels' arrays are allocated by numba outside
it). With NUMBA_DISABLE_JIT=1 the same law runs as plain Python.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import platform
import time
import tracemalloc

import numpy as np

from formation import kernels, warmup
from formation.control import control_step, initial_state
from formation.mission import parse_mission
from formation.plan import plan_from_mission


def mission_of(n: int):
    side = int(np.ceil(np.sqrt(n)))
    lanes = int(np.ceil(np.sqrt(np.ceil(n / 8))))
    groups = []
    for g in range(int(np.ceil(n / 8))):
        vehicles = []
        for k in range(min(8, n - 8 * g)):
            i = 8 * g + k
            vehicles.append(
                {
                    "name": f"u{i}",
                    "role": "leader" if k == 0 else "follower",
                    "position_m": [12.0 * (i % side), 12.0 * (i // side)],
                    "offset_m": [0, 0] if k == 0 else [-12.0 * (k % 3), -12.0 * (k // 3)],
                }
            )
        groups.append(
            {
                "name": f"g{g}",
                "goal_m": [500.0 + 40.0 * (g % lanes), 500.0 + 40.0 * (g // lanes)],
                "altitude_m": 10,
                "vehicles": vehicles,
            }
        )
    # in the middle of a grid cell: 8.5 m from the nearest start, 6.5 m from the surface
    obstacles = [
        {"center_m": [12.0 * np.floor(side * x) + 6, 12.0 * np.floor(side * y) + 6], "radius_m": 2}
        for x in (0.25, 0.75)
        for y in (0.25, 0.75)
    ]
    return parse_mission({"scene": f"bench-{n}", "groups": groups, "obstacles": obstacles})


def bench(n: int, ticks: int, repeats: int) -> tuple[float, float, float]:
    """(wall s, CPU s) per tick of the median block, and the peak bytes of one call."""
    mission = mission_of(n)
    plan = plan_from_mission(mission)
    rng = np.random.default_rng(0)
    pos = np.array([[*v.position_m, 10.0] for v in mission.vehicles]) + rng.normal(0, 1, (n, 3))
    vel = rng.normal(0, 1, (n, 3))
    state = initial_state(vel)
    warmup.prepare(flight=False)
    control_step(plan, pos, vel, state, 0.05)  # warm-up
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        for _ in range(ticks):
            _, state = control_step(plan, pos, vel, state, 0.05)
        wall.append((time.perf_counter() - start) / ticks)
        cpu.append((time.process_time() - start_cpu) / ticks)
    tracemalloc.start()
    control_step(plan, pos, vel, state, 0.05)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return float(np.median(wall)), float(np.median(cpu)), peak


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="4,16,64,200,500")
    parser.add_argument("--ticks", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")), "?")
    versions = f"python {platform.python_version()}, numpy {np.__version__}"
    if kernels.AVAILABLE:
        versions += f", numba {importlib.metadata.version('numba')}"
    print(f"machine: {cpu}, {versions}")
    print(f"{'N':>6} {'ms/tick':>9} {'CPU ms':>8} {'max Hz':>8} {'peak MiB':>9}")
    for n in (int(s) for s in args.sizes.split(",")):
        wall, cpu_s, peak = bench(n, args.ticks, args.repeats)
        print(f"{n:>6} {wall * 1e3:>9.2f} {cpu_s * 1e3:>8.2f} {1 / wall:>8.0f} {peak / 2**20:>9.1f}")


if __name__ == "__main__":
    main()

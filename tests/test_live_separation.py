"""companion.live.separation: breaches logged as they happen, the status interval's minima."""

from __future__ import annotations

import numpy as np

from companion.live.separation import MAX_LINES, SeparationWatch
from formation.mission import Group, Mission, Obstacle, Vehicle
from formation.plan import plan_from_mission


def _plan(n: int = 3, obstacles: tuple = ()):
    vehicles = tuple(
        Vehicle(f"v{i}", "leader" if i == 0 else "follower", (10.0 * i, 0.0), offset_m=(0.0, 10.0 * i))
        for i in range(n)
    )
    group = Group(name="g", goal_m=(100.0, 0.0), altitude_m=10.0, vehicles=vehicles)
    return plan_from_mission(Mission(scene="t", groups=(group,), obstacles=obstacles))


def _watch(n: int = 3, obstacles: tuple = ()) -> SeparationWatch:
    return SeparationWatch(_plan(n, obstacles))


def test_a_pair_that_comes_inside_is_logged_once_then_again_after_it_has_left():
    watch = _watch()
    pos = np.array([[0.0, 0, 10], [10.0, 0, 10], [30.0, 0, 10]])
    assert watch.observe(1.0, pos) == []
    pos[1, 0] = 4.2
    assert watch.observe(1.05, pos) == ["separation breach at t=1.05 s: v0 and v1 4.20 m apart (safety distance 5 m)"]
    pos[1, 0] = 4.0
    assert watch.observe(1.10, pos) == []  # still inside: not repeated
    pos[1, 0] = 6.0
    assert watch.observe(1.15, pos) == []
    pos[1, 0] = 3.0
    assert watch.observe(1.20, pos) == ["separation breach at t=1.20 s: v0 and v1 3.00 m apart (safety distance 5 m)"]


def test_pairs_are_3d_and_vehicles_not_heard_are_skipped():
    watch = _watch()
    pos = np.array([[0.0, 0, 10], [3.0, 0, 14.5], [np.nan, np.nan, np.nan]])  # 5.4 m apart in 3-D
    assert watch.observe(0.0, pos) == []
    assert watch.take() == (np.hypot(3.0, 4.5), None)


def test_the_kd_tree_finds_every_pair_inside_that_all_pairs_find_and_a_tick_logs_at_most_ten_lines():
    rng = np.random.default_rng(7)
    watch = _watch(40)
    pos = np.column_stack([rng.uniform(0, 40, (40, 2)), np.full(40, 10.0)])
    lines = watch.observe(2.0, pos)
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
    i, j = np.nonzero(np.triu(d < 5.0 - 0.01, 1))
    assert watch.breaches == len(i) > MAX_LINES  # every pair counted
    assert len(lines) == MAX_LINES and lines[-1] == f"... and {len(i) - MAX_LINES + 1} more breaches at t=2.00 s"
    inside = {(f"v{a}", f"v{b}"): d[a, b] for a, b in zip(i, j)}
    logged = [tuple(line.split(": ")[1].split(" ")[0:3:2]) for line in lines[:-1]]
    assert all(pair in inside for pair in logged)
    assert [inside[p] for p in logged] == sorted(inside.values())[: MAX_LINES - 1]  # the closest first


def test_obstacle_breaches_and_the_interval_minimum_over_every_tick_not_one_sample():
    watch = _watch(2, obstacles=(Obstacle((50.0, 0.0), 5.0),))
    pos = np.array([[0.0, 0, 10], [20.0, 0, 10]])
    for t, x in ((0.0, 20.0), (0.05, 41.0), (0.10, 30.0)):
        pos[1, 0] = x
        lines = watch.observe(t, pos)
        if t == 0.05:
            assert lines == ["obstacle breach at t=0.05 s: v1 4.00 m from obstacle0's surface (safety distance 5 m)"]
    assert watch.take() == (20.0, 4.0)  # the smallest of the interval, though the last sample is 15 m clear
    assert watch.take() == (None, None)  # reset


def test_the_status_line_shows_the_intervals_minima_not_the_last_samples():
    import io

    from companion.live.status import StatusDisplay, progress_of

    plan = _plan(2, obstacles=(Obstacle((50.0, 0.0), 5.0),))
    watch = SeparationWatch(plan)
    pos = np.array([[0.0, 0, 10], [20.0, 0, 10]])
    for x in (20.0, 3.4, 41.0, 30.0):  # a pass 3.4 m from v0, then 4 m from the obstacle, then clear of both
        pos[1, 0] = x
        watch.observe(0.0, pos)
    out = io.StringIO()
    status = StatusDisplay(stream=out, tty=False)
    status.update([], 5.0, progress_of(plan, 5.0, pos, 0.0, *watch.take()), {})
    assert "min sep 3.4 m, min clearance 4.0 m" in out.getvalue()

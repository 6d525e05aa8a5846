"""Mission time from vehicle timestamps, and the control tick pacing on it."""

import pytest

from companion.live.clock import FakeWall, MissionClock
from companion.live.flight import TickPacer


def _run(speedup, seconds=4.0, boots=(5.0, 50.0), period=0.05):
    wall = FakeWall(10.0)
    clock = MissionClock(wall)
    sim_t = 0.0
    while sim_t < seconds:
        wall.advance(period / speedup)
        sim_t += period
        for b in boots:
            clock.observe(boots.index(b) + 1, sim_t + b)
    return clock, wall, sim_t


@pytest.mark.parametrize("speedup", [1.0, 5.0, 10.0])
def test_mission_clock_follows_vehicle_time_at_any_speedup(speedup):
    clock, wall, sim_t = _run(speedup)
    assert clock.rate == pytest.approx(speedup, rel=1e-6)
    t_now = clock.now()
    wall.advance(0.1 / speedup)  # between samples: extrapolated at the vehicles' rate
    assert clock.now() - t_now == pytest.approx(0.1, rel=1e-6)


def test_vehicles_with_different_boot_times_share_the_clock():
    clock, wall, sim_t = _run(10.0)
    assert clock.vehicle_time(1, sim_t + 5.0) == pytest.approx(clock.vehicle_time(2, sim_t + 50.0), abs=0.01)


def test_offset_takes_the_least_delayed_sample():
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    for k in range(100):
        wall.advance(0.05)
        clock.observe(1, k * 0.05)
        if k == 10:
            wall.advance(0.02)  # vehicle 2's first sample arrives late
        clock.observe(2, 100 + k * 0.05)
    assert clock.vehicle_time(2, 100 + 2.0) == pytest.approx(clock.vehicle_time(1, 2.0), abs=1e-6)


def test_clock_never_runs_backwards_and_handles_reboot():
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    for k in range(50):
        wall.advance(0.05)
        clock.observe(1, 20 + k * 0.05)
    before = clock.now()
    wall.advance(0.05)
    t = clock.observe(1, 0.1)  # rebooted
    assert t >= before - 1e-9 and clock.now() >= before


def test_pacer_waits_for_fresh_samples_or_half_a_period():
    p = TickPacer(0.05)
    assert p.due(0.0, [0.0, 0.0]) == 0.0
    assert p.due(0.03, [0.04, 0.04]) is None  # samples before the tick time
    assert p.due(0.051, [0.06, 0.04]) is None  # one vehicle still behind
    assert p.due(0.052, [0.06, 0.06]) == pytest.approx(0.05)
    assert p.due(0.126, [0.08, 0.08]) == pytest.approx(0.10)  # telemetry late: half a period
    assert p.skipped == 0
    assert p.due(0.60, [0.6]) == pytest.approx(0.15)  # far behind: run once, skip the rest
    assert p.skipped == 8 and p.next_t == pytest.approx(0.60)


def test_clock_waits_for_silent_vehicles():
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    for k in range(40):
        wall.advance(0.05)
        clock.observe(1, k * 0.05)
    last = clock.now()
    wall.advance(10.0)  # every vehicle silent
    assert clock.now() - last <= 0.25 + 1e-9


def test_all_links_silent_stops_the_run():
    from companion.live.errors import VehicleLostError
    from live_fakes import heartbeat, make_runtime

    rt, link, wall, hooks = make_runtime(1)
    link.inbox = [heartbeat(1)]
    rt.poll()
    with pytest.raises(VehicleLostError, match="no message from any vehicle for 5 s"):
        while True:
            rt.poll(0.1)

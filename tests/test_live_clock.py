"""Mission time from vehicle timestamps, and the control tick pacing on it."""

import pytest

from companion.live.clock import RESYNC_SAMPLES, FakeWall, MissionClock, Stamp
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


def _fleet(wall, clock, rates, boots, seconds, period=0.05, hook=None):
    """Every vehicle k samples each ``period`` wall seconds, its clock at ``rates[k]`` times wall
    time from ``boots[k]``; ``hook(k, step, boot)`` may replace a stamp. Returns the last Stamps."""
    last = {}
    for step in range(round(seconds / period)):
        wall.advance(period)
        for k, (rate, boot0) in enumerate(zip(rates, boots)):
            boot = boot0 + rate * (step + 1) * period
            if hook is not None:
                boot = hook(k, step, boot)
            last[k + 1] = clock.observe(k + 1, boot)
    return last


def test_one_future_stamp_costs_its_sample_and_never_moves_mission_time():
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    _fleet(wall, clock, (1.0, 1.0, 1.0), (3.0, 40.0, 7.0), 5.0)
    before = clock.now()
    wall.advance(0.05)
    stamp = clock.observe(2, 45.05 + 3600.0)  # one hour ahead
    assert stamp == Stamp(None, "time_jump")
    assert clock.now() - before <= 0.05 + 1e-9  # wall time passed, nothing else
    assert clock.observe(2, 45.05).t_s == pytest.approx(clock.now(), abs=0.06)  # its next true sample is fine


@pytest.mark.parametrize("speedup", [1.0, 10.0])
def test_one_vehicle_alone_at_any_speedup_cannot_jump_the_clock(speedup):
    """With one vehicle there is no median to out-vote it: the wall clock times the
    measured rate bounds how far one stamp may advance."""
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    last = _fleet(wall, clock, (speedup,), (30.0,), 2.0)  # 2 s wall, 20 Hz wall
    assert clock.rate == pytest.approx(speedup, rel=1e-6)
    before = clock.now()
    wall.advance(0.05)
    boot = 30.0 + speedup * 2.05
    assert clock.observe(1, boot + 60.0) == Stamp(None, "time_jump")  # a minute ahead
    assert clock.now() - before <= speedup * 0.05 + 1e-9
    assert clock.observe(1, boot).t_s == pytest.approx(last[1].t_s + speedup * 0.05, abs=1e-6)


def test_one_past_stamp_is_rejected_and_a_reordered_one_is_named_so():
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    _fleet(wall, clock, (1.0,), (3.0,), 5.0)
    before = clock.now()
    assert clock.observe(1, 8.0 - 3600.0) == Stamp(None, "time_back")
    assert clock.observe(1, 8.0 - 0.1) == Stamp(None, "out_of_order")
    assert clock.now() == before


def test_a_vehicle_whose_stamps_all_jump_ahead_is_followed_on_a_new_offset_without_moving_the_clock():
    """Vehicle 2's clock steps one hour ahead for good (or a spoofer takes it over): after
    RESYNC_SAMPLES consistent stamps it is heard again, mapped to the others' time."""
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    step_at = 100
    last = _fleet(
        wall,
        clock,
        (1.0, 1.0),
        (3.0, 40.0),
        10.0,
        hook=lambda k, step, boot: boot + 3600.0 if k == 1 and step >= step_at else boot,
    )
    assert last[2].t_s == pytest.approx(last[1].t_s, abs=0.01)
    assert clock.now() == pytest.approx(wall(), abs=0.06)  # the run's time (started at wall 0), not an hour on


def test_the_reference_vehicle_stepping_an_hour_ahead_does_not_move_the_clock():
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    last = _fleet(
        wall,
        clock,
        (1.0, 1.0),
        (3.0, 40.0),
        10.0,
        hook=lambda k, step, boot: boot + 3600.0 if k == 0 and step >= 100 else boot,
    )
    assert clock.now() == pytest.approx(wall(), abs=0.06)
    assert last[1].t_s == pytest.approx(last[2].t_s, abs=0.06)


def test_reboot_starts_a_new_offset_and_mission_time_runs_on():
    """time_boot_ms back to 0 mid-run: RESYNC_SAMPLES samples are rejected (0.25 s at 20 Hz,
    less than stale_s), then the vehicle is followed again; mission time neither jumps
    back nor ahead: it keeps pace with the wall clock (rate 1) within a period."""
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    stamps = []
    for step in range(200):
        wall.advance(0.05)
        boot = 20.0 + step * 0.05 if step < 100 else (step - 100) * 0.05  # rebooted at step 100
        stamps.append(clock.observe(1, boot))
    rejected = [k for k, st in enumerate(stamps) if st.t_s is None]
    assert rejected == list(range(100, 100 + RESYNC_SAMPLES - 1))
    assert stamps[100 + RESYNC_SAMPLES - 1].resync
    assert clock.now() == pytest.approx(wall(), abs=0.05)
    assert clock.now() - stamps[-1].t_s <= 0.05


def test_single_vehicle_drifting_clock_sets_the_rate():
    """PX4 SIH's clock runs 2.4 % slow against the host: alone, it is the mission clock."""
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    last = _fleet(wall, clock, (0.976,), (12.0,), 30.0)
    assert clock.rate == pytest.approx(0.976, rel=1e-6)
    assert clock.now() - last[1].t_s <= 0.05 * 0.976 + 1e-9


def test_vehicles_with_drifting_clocks_stay_fresh_against_each_other():
    """One vehicle 2.4 % slow, one 1 % fast, one exact, for 10 minutes: every sample's age
    stays below a control period (0.05 s) plus the drift absorbed per sample (MAX_DRIFT)."""
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    worst = 0.0
    for _ in range(60):
        last = _fleet(wall, clock, (0.976, 1.01, 1.0), (5.0, 50.0, 500.0), 10.0)
        now = clock.now()
        worst = max(worst, max(now - s.t_s for s in last.values()))
        assert all(s.reject is None for s in last.values())
    assert worst <= 0.05 + 0.01


def test_a_vehicle_whose_clock_runs_fast_does_not_speed_up_mission_time():
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    _fleet(wall, clock, (1.0, 2.0, 1.0), (5.0, 50.0, 500.0), 20.0)
    assert clock.rate == pytest.approx(1.0, rel=1e-6)
    assert clock.now() == pytest.approx(20.0, abs=0.3)  # wall time: the first sample at wall 0.05 read 0.05


def test_a_reference_vehicle_whose_clock_runs_fast_hands_over_to_the_others():
    """Vehicle 1, heard first, runs twice as fast as the two others: mission time follows
    the others' rate (it is out of RATE_TOL of their median) and their samples stay fresh."""
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    last = _fleet(wall, clock, (2.0, 1.0, 1.0), (5.0, 50.0, 500.0), 20.0)
    assert clock.rate == pytest.approx(1.0, rel=1e-6)
    now = clock.now()
    assert now - last[2].t_s <= 0.05 + 1e-9 and now - last[3].t_s <= 0.05 + 1e-9


def test_clock_never_runs_backwards():
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    seen = []
    for k in range(200):
        wall.advance(0.05 if k % 7 else 0.001)
        clock.observe(1 + k % 2, 20 + k * 0.05 - (0.5 if k % 11 == 0 else 0.0))
        seen.append(clock.now())
    assert all(b >= a for a, b in zip(seen, seen[1:]))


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

"""Mission time from vehicle timestamps, and the control tick pacing on it."""

from collections import Counter

import pytest

from companion.live.clock import (
    DELAY_ALLOWANCE_S,
    MAX_EXTRAPOLATION_S,
    RATE_TOL,
    RESYNC_SAMPLES,
    MissionClock,
    Stamp,
)
from companion.live.flight import TickPacer
from live_fakes import FakeWall


def _run(speedup, seconds=4.0, boots=(5.0, 50.0), period=0.05):
    wall = FakeWall(10.0)
    clock = MissionClock(wall, rate=speedup)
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
    clock = MissionClock(wall, rate=speedup)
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


def _backlog(order, with_walls, n=10, period=0.05, stall_s=3.0):
    """n vehicles at 20 Hz: heard as they send for 3 s, then a stalled companion reads the
    next ``stall_s`` of their samples in one wake-up, link by link (``order`` of the
    vehicles: the reference, heard first, read first or last), given their receive walls
    or not, then hears them as they send for 2 s again. Returns the clock, the rejections
    by phase, the mission time the burst moved and the (rate, rate_bound) after each read
    from the backlog on."""
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    boots = [5.0 + 7.0 * k for k in range(n)]
    rejects = {"before": Counter(), "burst": Counter(), "after": Counter()}
    rates = []

    def live(steps, first, phase):
        for step in range(first, first + steps):
            wall.advance(period)
            for k in range(n):
                rejects[phase][clock.observe(k + 1, boots[k] + step * period).reject] += 1
            if phase == "after":
                rates.append((clock.rate, clock.rate_bound))

    live(60, 1, "before")
    t0, w0 = clock.now(), wall()
    steps = round(stall_s / period)
    wall.advance(stall_s)  # sent meanwhile, received by the kernel at w0 + i * period, read now
    vehicles = range(n) if order == "reference_first" else reversed(range(n))
    for k in vehicles:
        for i in range(1, steps + 1):
            stamp = clock.observe(k + 1, boots[k] + (60 + i) * period, w0 + i * period if with_walls else None)
            rejects["burst"][stamp.reject] += 1
    rates.append((clock.rate, clock.rate_bound))
    moved = clock.now() - t0
    live(40, 61 + steps, "after")
    return clock, wall, rejects, moved, rates


@pytest.mark.parametrize("order", ["reference_first", "reference_last"])
def test_a_backlog_read_in_one_wake_up_is_judged_on_its_receive_times(order):
    """3 s of samples of 10 vehicles read at once, each with the wall time the kernel received
    it: every sample is believed, during the backlog and after it, the rates stay within
    RATE_TOL of 1 and the backlog moves mission time by its 3 s."""
    clock, wall, rejects, moved, rates = _backlog(order, with_walls=True)
    assert rejects == {"before": Counter({None: 600}), "burst": Counter({None: 600}), "after": Counter({None: 400})}
    assert all(abs(rate - 1.0) <= RATE_TOL and abs(bound - 1.0) <= RATE_TOL for rate, bound in rates)
    assert moved == pytest.approx(3.0, abs=1e-6)  # the last sample was received at the read: no lag to take off
    assert clock.now() == pytest.approx(wall(), abs=1e-6)  # the run's time: started at wall 0, rate 1
    boot = 20.0  # one instant in every vehicle's time: the same mission time (offsets from the receive walls)
    assert max(clock.vehicle_time(k + 1, boot + 7.0 * k) for k in range(10)) == pytest.approx(
        min(clock.vehicle_time(k + 1, boot + 7.0 * k) for k in range(10)), abs=1e-6
    )


def test_a_backlog_judged_on_the_time_it_is_read_collapses_the_rates_but_loses_no_vehicle():
    """The same backlog without its receive walls (a radio that buffers, then bursts): each
    vehicle's 3 s of samples share one wall time, which would collapse its measured rate.
    Stamps are judged by the expected rate (+ RATE_TOL), never by the measured one, so the
    samples after it are believed: judged by the collapsed rate, 300 of these 400 were time
    jumps and the vehicles were lost for good."""
    _, _, rejects, moved, rates = _backlog("reference_first", with_walls=False)
    assert rejects["after"]["time_jump"] <= 10  # of 400: at most each vehicle's first one after the burst


def test_a_lone_vehicle_whose_radio_bursts_a_3_s_backlog_is_followed_again():
    """One vehicle, its link stalled 3 s, then the 60 samples delivered in one burst (one receive
    wall). A burst at one receive time is what a forger sends too, so mission time does not jump
    the 3 s (it resynchronises, a few seconds behind the vehicle's own), but it runs on at the
    wall's pace and the stamps after the burst are believed: judged by the burst's collapsed
    rate, every later stamp was a jump and mission time stood still for good."""
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    _fleet(wall, clock, (1.0,), (5.0,), 3.0)
    wall.advance(3.0)
    for i in range(1, 61):
        clock.observe(1, 8.0 + 0.05 * i)
    after = Counter()
    t0 = clock.now()
    for i in range(1, 41):
        wall.advance(0.05)
        after[clock.observe(1, 11.0 + 0.05 * i).reject] += 1
    assert after[None] >= 35, after
    assert clock.now() - t0 == pytest.approx(2.0, abs=MAX_EXTRAPOLATION_S + 0.05)  # 2 s of wall: 2 s on


def test_a_receive_wall_before_the_vehicles_last_one_neither_rejects_nor_skews_the_rate():
    """A sample stamped 1 s before the vehicle's last accepted one (read from another link
    in the same wake-up): taken at that last wall, no negative span, the rate unchanged."""
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    _fleet(wall, clock, (1.0,), (3.0,), 3.0)
    rate = clock.rate
    assert clock.observe(1, 6.05, wall() - 1.0).reject is None
    wall.advance(0.05)
    assert clock.observe(1, 6.10).reject is None
    assert clock.rate == pytest.approx(rate, rel=0.05)  # at most one sample's 0.05 s over the 2 s window off


def test_a_sample_received_well_before_it_is_read_runs_the_clock_at_most_max_extrapolation_ahead_of_it():
    """Both vehicles silent for 0.4 s (mission time waits at MAX_EXTRAPOLATION_S past their
    last samples), then one sample of vehicle 2 comes out of a backlog, received 0.35 s
    before it is read: mission time goes at most MAX_EXTRAPOLATION_S past it, as past any
    sample, not on by the 0.35 s since."""
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    last = _fleet(wall, clock, (1.0, 1.0), (3.0, 40.0), 3.0)
    w_last = wall()
    wall.advance(0.4)  # less than SOURCE_AGE_S: both still steer the clock
    assert clock.now() == pytest.approx(last[1].t_s + MAX_EXTRAPOLATION_S)
    stamp = clock.observe(2, 43.05, w_last + 0.05)
    assert stamp.t_s == pytest.approx(last[1].t_s + 0.05)
    assert clock.now() == pytest.approx(stamp.t_s + MAX_EXTRAPOLATION_S)


def test_the_first_vehicle_heard_from_a_backlog_starts_at_the_mission_time_of_its_receive():
    """Before any vehicle mission time is the wall clock's; the first samples come out of a
    backlog received 3 s before the read: the first is mission time at its receive, so
    once the backlog is in, mission time is the wall clock's still (not 3 s ahead)."""
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    wall.advance(5.0)
    assert clock.now() == 5.0
    stamps = [clock.observe(1, 100.0 + 0.05 * i, 2.0 + 0.05 * i) for i in range(61)]  # received at 2.0 ... 5.0
    assert stamps[0].t_s == pytest.approx(2.0) and stamps[-1].t_s == pytest.approx(5.0)
    assert clock.now() == pytest.approx(5.0)


class _CountedTracks(dict):
    """A clock's tracks that count the full passes over them (``items()``)."""

    passes = 0

    def items(self):
        self.passes += 1
        return super().items()


def test_a_backlog_older_than_source_age_costs_no_pass_over_the_fleet_per_sample():
    """Every vehicle silent for 4 s, then a backlog of the 3 s before the last second, read
    at once: each sample is stale when read, so none alone steers; the sources are not
    recomputed per sample (O(N) each: 50 us per sample at 500 vehicles, measured), only the
    median rate per RATE_REFRESH_S of the first vehicle's receive walls (30) and the
    sources a few times."""
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    clock._tracks = _CountedTracks()
    n, period = 20, 0.05
    _fleet(wall, clock, (1.0,) * n, tuple(5.0 + k for k in range(n)), 2.0)
    w0 = wall()
    wall.advance(4.0)
    clock._tracks.passes = 0
    stamps = [clock.observe(k + 1, 5.0 + k + 2.0 + i * period, w0 + i * period) for k in range(n) for i in range(1, 61)]
    assert all(st.reject is None for st in stamps)
    assert clock._tracks.passes <= 40  # per sample it would be 1200


# The bound (clock.py's docstring): over any w1 < w2, t(w2) - t(w1) <= max_rate (w2 - w1) + lead_s,
# max_rate = (1 + RATE_TOL) x the expected rate, lead_s = max_rate DELAY_ALLOWANCE_S + MAX_EXTRAPOLATION_S.


def _assert_bounded(times, clock):
    """Every pair of (wall, mission time) samples within the bound (a forger's best is on it)."""
    for i, (w1, t1) in enumerate(times):
        for w2, t2 in times[i + 1 :]:
            assert t2 - t1 <= clock.max_rate * (w2 - w1) + clock.lead_s + 1e-9, (w1, w2, t2 - t1)


def test_the_bound_is_stated_in_seconds():
    clock = MissionClock(FakeWall(0.0))
    assert clock.max_rate == pytest.approx(1.0 + RATE_TOL)
    assert clock.lead_s == pytest.approx((1.0 + RATE_TOL) * DELAY_ALLOWANCE_S + MAX_EXTRAPOLATION_S)  # 0.8 s
    with pytest.raises(ValueError, match="clock rate"):
        MissionClock(FakeWall(0.0), rate=0.0)


@pytest.mark.parametrize("sample", [1, 2, 3])
@pytest.mark.parametrize("forger", [0, 1], ids=["reference", "other"])
def test_a_stamp_100_s_ahead_in_the_first_samples_is_a_jump_before_any_rate_is_known(forger, sample):
    """The reproduced attack: the second to fourth GLOBAL_POSITION_INT of one vehicle of four
    100 s ahead, before any rate is measured (RATE_MIN_SPAN_S of samples). It was accepted:
    as the reference's, mission time became 100 s and the genuine stamps after it were
    time_back. Now it is rejected, mission time keeps the wall clock's pace and the genuine
    stamps after it are believed."""
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    boots = (3.0, 40.0, 7.0, 12.0)
    hook = lambda k, step, boot: boot + 100.0 if (k, step) == (forger, sample) else boot  # noqa: E731
    times, rejects = [], Counter()
    for step in range(40):  # 2 s at 20 Hz
        wall.advance(0.05)
        for k, b in enumerate(boots):
            rejects[clock.observe(k + 1, hook(k, step, b + (step + 1) * 0.05)).reject] += 1
        times.append((wall(), clock.now()))
    assert rejects == Counter({None: 159, "time_jump": 1})
    assert clock.now() == pytest.approx(wall(), abs=MAX_EXTRAPOLATION_S)
    _assert_bounded(times, clock)


@pytest.mark.parametrize("fleet", [1, 4])
def test_a_forger_leading_every_stamp_by_the_allowance_runs_mission_time_at_most_at_max_rate(fleet):
    """Vehicle 1 (the reference) stamps every sample as far ahead as the per-sample rule allows
    (DELAY_ALLOWANCE_S of wall time at the rate bound past its last one). Before the line this
    drove a lone vehicle's rate to its cap: 2,350 s of mission time after 2 s of wall time.
    Now mission time runs at most at max_rate, plus lead_s once, alone or among honest vehicles."""
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    forged = 10.0
    times = []
    for step in range(400):  # 20 s at 20 Hz
        wall.advance(0.05)
        forged += clock.max_rate * (0.05 + DELAY_ALLOWANCE_S) - 1e-6
        clock.observe(1, forged)
        for k in range(1, fleet):
            clock.observe(k + 1, 50.0 * k + (step + 1) * 0.05)
        times.append((wall(), clock.now()))
    _assert_bounded([(0.0, 0.0), *times], clock)
    assert clock.now() <= clock.max_rate * wall() + clock.lead_s + 1e-9
    assert clock.rate <= clock.max_rate


def test_a_lone_vehicle_whose_clock_runs_ten_times_fast_is_named_and_cannot_speed_the_clock():
    """A sped-up SITL flown without its --clock-rate (or a forger): mission time stays on the
    line, and fast_vehicles names the vehicle with its raw rate, so the run refuses it."""
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    times = []
    for step in range(60):  # 3 s at 20 Hz of wall time, each 0.5 s of vehicle time
        wall.advance(0.05)
        clock.observe(1, 5.0 + 0.5 * (step + 1))
        times.append((wall(), clock.now()))
    _assert_bounded([(0.0, 0.0), *times], clock)
    assert clock.fast_vehicles() == {1: pytest.approx(10.0)}
    honest = MissionClock(wall, rate=10.0)  # given its rate, the same clock is followed and not named
    for step in range(60):
        wall.advance(0.05)
        honest.observe(1, 5.0 + 0.5 * (step + 1))
    assert honest.fast_vehicles() == {} and honest.rate == pytest.approx(10.0)


def test_honest_clocks_a_little_slow_or_at_the_rate_are_never_named_fast():
    """PX4 SIH runs 2.4 % slow against the host; a simulator that lagged 0.3 s sends its backlog
    at once (its catch-up ticks): none is fast, since its first sample."""
    wall = FakeWall(0.0)
    clock = MissionClock(wall)
    _fleet(wall, clock, (1.0, 0.976, 1.0), (3.0, 40.0, 7.0), 5.0)
    assert clock.fast_vehicles() == {}
    wall.advance(0.3)  # all lag, then six samples each in one burst
    for i in range(1, 7):
        for k, boot in enumerate((8.0, 40.0 + 0.976 * 5.0, 12.0)):
            clock.observe(k + 1, boot + 0.05 * i)
    assert clock.fast_vehicles() == {}

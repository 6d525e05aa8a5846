"""The control tick on a fake runtime: fresh setpoints per tick, the telemetry-loss policy,
pilot take-over, and the CLI's connection handling."""

from __future__ import annotations

import numpy as np
import pytest

from companion.live.autopilots import ARDUPILOT, PX4
from companion.live.entry import connections
from companion.live.errors import ConnectionStringError
from companion.live.flight import FORMATION, ControlLoop
from companion.live.phases import Crew
from companion.live.status import StatusDisplay
from formation.mission import parse_mission
from formation.plan import plan_from_mission
from formation.vehicle_model import dead_reckoned
from live_fakes import heartbeat, make_runtime, msg

MISSION = {
    "scene": "t",
    "groups": [
        {
            "name": "g",
            "goal_m": [100, 0],
            "altitude_m": 10,
            "vehicles": [
                {"name": "v1", "role": "leader", "position_m": [0, 0]},
                {"name": "v2", "role": "follower", "position_m": [-10, 0], "offset_m": [-10, 0]},
            ],
        }
    ],
}


def _position(sysid, boot_ms, east_m=0.0, vx_north_cm_s=0, up_m=10.0):
    lat0, lon0 = 47.397742, 8.545594
    return msg(
        "GLOBAL_POSITION_INT",
        sysid,
        time_boot_ms=boot_ms,
        lat=int(lat0 * 1e7),
        lon=int((lon0 + east_m / 75300.0) * 1e7),
        alt=int((488.0 + up_m) * 1000),
        relative_alt=int(up_m * 1000),
        vx=vx_north_cm_s,
        vy=0,
        vz=0,
        hdg=0,
    )


def _setup(silent=(), fence=None):
    mission = parse_mission(MISSION)
    plan = plan_from_mission(mission)
    rt, link, wall, hooks = make_runtime(2)
    crew = Crew(rt.vehicles, rt.vehicles, {"v1": ARDUPILOT, "v2": ARDUPILOT})
    logs = []
    loop = ControlLoop(rt, crew, plan, 0.05, stale_s=1.0, release_s=3.0, log=logs.append, fence=fence)
    loop.set_mode(FORMATION)
    rt.jobs.append(loop)
    state = {"boot_ms": 1000, "mode": {1: 4, 2: 4}, "up_m": 10.0}

    def telemetry():  # 20 Hz position samples and 1 Hz heartbeats in vehicle time = wall time
        state["boot_ms"] += 1
        if state["boot_ms"] % 50 == 0:
            for sysid, east in ((1, 0.0), (2, -10.0)):
                if sysid not in silent or state["boot_ms"] < 2000:
                    link.inbox.append(_position(sysid, state["boot_ms"], east, up_m=state["up_m"]))
        if state["boot_ms"] % 1000 == 0:
            for sysid in (1, 2):
                if sysid not in silent or state["boot_ms"] < 2000:
                    link.inbox.append(heartbeat(sysid, custom_mode=state["mode"][sysid], base_mode=129))

    hooks.append(telemetry)
    _setup.state = state
    return rt, link, loop, logs


def _run(rt, seconds):
    t_end = rt.clock.wall() + seconds
    while rt.clock.wall() < t_end:
        rt.poll(0.001)


def _setpoints(link, sysid):
    return [m for m in link.sent if m.type == "SET_POSITION_TARGET_LOCAL_NED" and m.fields["target_system"] == sysid]


def test_one_fresh_setpoint_per_vehicle_per_tick():
    rt, link, loop, logs = _setup()
    _run(rt, 3.0)
    n1, n2 = len(_setpoints(link, 1)), len(_setpoints(link, 2))
    assert n1 == n2 == loop.stats.ticks
    assert 50 <= loop.stats.ticks <= 62  # 20 Hz over ~2.9 s of telemetry
    stamps = [m.fields["time_boot_ms"] for m in _setpoints(link, 1)]
    assert np.all(np.diff(stamps) == 50)  # paced on vehicle time, one per period
    last = _setpoints(link, 1)[-1].fields
    assert last["vy"] > 0 and last["type_mask"] == 0x0DC7  # the leader heads east (NED y) to its goal
    # ArduPilot: velocity alone (mavlink_wire.autopilot_modes.ARDUCOPTER_ACCEL_FEED_FORWARD)


def test_stale_vehicle_is_stopped_then_released_with_brake():
    rt, link, loop, logs = _setup(silent=(2,))
    _run(rt, 7.0)
    assert any("v2: telemetry stale" in line for line in logs)
    assert "v2" in loop.released and "v1" not in loop.released
    brakes = [
        m
        for m in link.sent
        if m.type == "COMMAND_LONG" and m.fields["target_system"] == 2 and m.fields["command"] == 176
    ]
    assert brakes and brakes[0].fields["param2"] == 17.0  # BRAKE
    v2 = _setpoints(link, 2)
    stale_at = [m for m in v2 if m.fields["time_boot_ms"] > 3100]
    assert all(m.fields["vx"] == m.fields["vy"] == 0.0 for m in stale_at)  # told to stop while stale
    assert max(m.fields["time_boot_ms"] for m in v2) < 5200  # nothing after the release
    assert len(_setpoints(link, 1)) > len(v2)  # the leader flies on


def test_vehicle_leaving_guided_is_released_without_a_fight():
    rt, link, loop, logs = _setup()
    loop.guard_modes = True
    _run(rt, 2.0)
    _setup.state["mode"][2] = 5  # a pilot switched v2 to LOITER
    _run(rt, 3.0)
    assert "v2" in loop.released
    assert any("left GUIDED by itself (now LOITER)" in line for line in logs)
    assert not [m for m in link.sent if m.type == "COMMAND_LONG" and m.fields["target_system"] == 2]


def test_vehicle_back_in_guided_within_a_second_is_kept_and_a_second_departure_counts_anew():
    rt, link, loop, logs = _setup()
    loop.guard_modes = True
    _run(rt, 2.0)
    _setup.state["mode"][2] = 5
    _run(rt, 0.6)
    _setup.state["mode"][2] = 4  # back within the second: kept
    _run(rt, 2.0)
    assert "v2" not in loop.released
    _setup.state["mode"][2] = 5  # away again: a second from now, not from the first departure
    _run(rt, 0.6)
    assert "v2" not in loop.released
    _run(rt, 1.5)
    assert "v2" in loop.released and any("left GUIDED by itself (now LOITER)" in line for line in logs)


def test_connect_overrides_and_errors():
    mission = parse_mission(MISSION)
    assert connections(mission, ["v1=tcp:127.0.0.1:5760"]) == {"v1": "tcp:127.0.0.1:5760", "v2": None}
    with pytest.raises(ConnectionStringError, match="no vehicle named 'v9'"):
        connections(mission, ["v9=udpout:127.0.0.1:1"])
    with pytest.raises(ConnectionStringError, match="expected NAME=URL"):
        connections(mission, ["udpout:127.0.0.1:1"])
    with pytest.raises(ConnectionStringError, match="vehicle v2: bad connection string 'udp:x'"):
        connections(mission, ["v2=udp:x"])


def test_status_degrades_to_plain_lines_without_a_terminal():
    import io

    rt, link, loop, logs = _setup()
    _run(rt, 1.5)
    out = io.StringIO()
    status = StatusDisplay(stream=out, tty=False, line_period_s=5.0)
    status.phase = "formation"
    status.update(rt.vehicles, 10.0, None, {})
    status.update(rt.vehicles, 11.0, None, {})  # within the line period: nothing
    status.event("something happened")
    text = out.getvalue()
    assert "\x1b[" not in text and text.count("[formation] t=10.0 s") == 1 and "something happened" in text
    tty = io.StringIO()
    block = StatusDisplay(stream=tty, tty=True, period_s=0.0)
    block.update(rt.vehicles, 10.0, None, {"v1": "GUIDED"})
    assert "v1" in tty.getvalue() and "GUIDED" in tty.getvalue()


def _vel_ned(link, sysid):
    return np.array([[m.fields["vx"], m.fields["vy"], m.fields["vz"]] for m in _setpoints(link, sysid)])


def test_climb_and_hover_setpoints_ramp_at_the_acceleration_limit():
    from companion.live.flight import CLIMB, HOVER

    rt, link, loop, logs = _setup()
    lim = loop.plan.limits
    loop.set_mode(CLIMB)
    _setup.state["up_m"] = 0.0  # on the ground, 10 m below the group altitude
    _run(rt, 2.0)
    climb = _vel_ned(link, 1)
    assert climb[0, 2] >= -lim.max_accel_m_s2 * 0.05 - 1e-9  # NED down: the first tick climbs by one step only
    assert climb[:, 2].min() == pytest.approx(-lim.max_climb_m_s)  # then reaches the climb limit
    steps = np.linalg.norm(np.diff(climb, axis=0), axis=1)
    assert steps.max() <= lim.max_accel_m_s2 * 0.05 + 1e-9
    n = len(climb)
    loop.set_mode(HOVER)
    _run(rt, 2.0)
    hover = _vel_ned(link, 1)[n - 1 :]
    assert hover[1, 2] < -2.0  # no snap to zero at the switch...
    assert np.linalg.norm(np.diff(hover, axis=0), axis=1).max() <= lim.max_accel_m_s2 * 0.05 + 1e-9
    assert np.allclose(hover[-1], 0.0)  # ...but a ramp down to a hover


def test_setpoints_never_exceed_the_limits_and_are_never_nan():
    rt, link, loop, logs = _setup()
    lim = loop.plan.limits
    real_step = loop.__class__._formation

    def wild(self, t, pos, vel, fresh):  # a core gone wrong: huge and NaN commands
        vel_cmd, acc = real_step(self, t, pos, vel, fresh)
        vel_cmd = vel_cmd * 100.0
        vel_cmd[1] = np.nan
        return vel_cmd, acc

    loop._formation = wild.__get__(loop)
    _run(rt, 2.0)
    for sysid in (1, 2):
        vel = _vel_ned(link, sysid)
        assert len(vel) > 20 and np.isfinite(vel).all()
        assert np.hypot(vel[:, 0], vel[:, 1]).max() <= lim.max_speed_m_s + 1e-9
        assert vel[:, 2].max() <= lim.max_descent_m_s + 1e-9 and -vel[:, 2].max() <= lim.max_climb_m_s + 1e-9
    assert np.allclose(_vel_ned(link, 2)[-1], 0.0)
    assert any("non-finite setpoint for v2" in line for line in logs)
    with pytest.raises(ValueError, match="non-finite"):
        from companion.live import messages

        messages.velocity_setpoint(2, 1, 0, [np.nan, 0.0, 0.0])


def test_one_failing_link_marks_it_dead_and_the_others_are_served():
    from companion.live.errors import LinkError
    from live_fakes import FakeLink

    rt, link, loop, logs = _setup()

    class BrokenLink(FakeLink):
        def receive(self):
            raise LinkError(f"link {self.url} failed: Connection reset by peer")

    broken = BrokenLink("tcp:127.0.0.1:9")
    rt.links[broken.url] = broken
    rt.urls["v2"] = broken.url  # v2 is configured on it (the router still routes by sysid)
    events = []
    rt.events.echo = events.append
    _run(rt, 2.0)
    assert broken.url in rt.dead_links and len(_setpoints(link, 1)) > 20
    assert any("tcp:127.0.0.1:9 failed" in e for e in events)
    rt.links.pop(link.url)
    with pytest.raises(LinkError, match="every link failed"):
        rt.links[link.url] = BrokenLink(link.url)
        rt.poll()


@pytest.mark.parametrize("tracking,expected", [("auto", [False, True]), ("on", [True, True]), ("off", [False, False])])
def test_tracking_auto_boosts_the_vehicles_whose_autopilot_strategy_asks_for_it(tracking, expected):
    rt, link, loop, logs = _setup()
    loop.tracking = tracking
    loop.crew.autopilot_of["v2"] = PX4  # v1 is an ArduPilot, v2 a PX4 (as connect learns from their heartbeats)
    assert not ARDUPILOT.boost_velocity_loop and PX4.boost_velocity_loop
    assert loop.tracked().tolist() == expected


@pytest.mark.parametrize(
    "accel_ff,masks,px4_accelerates",
    [("auto", {0x0C07}, True), ("on", {0x0C07}, True), ("off", {0x0DC7}, False)],
)
def test_the_acceleration_feed_forward_goes_to_the_autopilots_that_add_it_once(accel_ff, masks, px4_accelerates):
    """auto: a mixed fleet's batch carries the acceleration, zero for ArduPilot (velocity alone to it: nothing
    added, nothing integrated) and the law's for PX4; on: both; off: the velocity-only mask for all."""
    rt, link, loop, logs = _setup()
    loop.accel_ff = accel_ff
    loop.crew.autopilot_of["v2"] = PX4
    _run(rt, 3.0)
    ardupilot, px4 = _setpoints(link, 1), _setpoints(link, 2)
    assert {m.fields["type_mask"] for m in ardupilot + px4} == masks
    accel = {
        k: max(abs(m.fields[a]) for m in sp for a in ("afx", "afy", "afz"))
        for k, sp in (("ap", ardupilot), ("px4", px4))
    }
    assert (accel["px4"] > 0) == px4_accelerates  # the follower accelerates to its slot's speed
    assert (accel["ap"] > 0) == (accel_ff == "on")


def test_the_law_plans_with_the_slowest_autopilots_velocity_lag_and_says_so():
    rt, link, loop, logs = _setup()
    _run(rt, 1.0)
    assert loop.plan.limits.vel_time_constant_s == 0.3  # the mission's (the default)
    assert loop.law_plan.limits.vel_time_constant_s == ARDUPILOT.velocity_lag_s == 0.9
    assert any("safety filter: velocity lag 0.9 s (the mission says 0.3 s)" in line for line in logs)
    rt, link, loop, logs = _setup()
    loop.velocity_lag_s = 0.0  # --velocity-lag 0: the mission's
    _run(rt, 1.0)
    assert loop.law_plan is loop.plan and not any("velocity lag" in line for line in logs)


def test_a_silent_vehicle_is_avoided_where_its_last_setpoint_has_taken_it():
    """v2 falls silent; the law is handed where the setpoint it was last sent would have
    taken it (ArduPilot: flown on for GUID_TIMEOUT, 3 s, then braked), not where it was last heard."""
    rt, link, loop, logs = _setup(silent=(2,))
    _run(rt, 1.5)
    heard_cmd = loop._heard_cmd[1].copy()
    assert np.linalg.norm(heard_cmd[:2]) > 0.1  # it was being told to move
    _run(rt, 4.0)
    now = rt.clock.now()
    pos, vel, fresh = loop._arrays(now, loop._sample_times())
    assert not fresh[1] and fresh[0]
    pos_now, vel_now = loop._reckoned(pos, vel, fresh)
    age = rt.vehicles[1].sample_age_s(now)
    assert age > 3.0  # past GUID_TIMEOUT: flown on, then braking
    want_pos, want_vel = dead_reckoned(
        pos[1:2], heard_cmd[None], np.array([age]), np.array([3.0]), loop.plan.limits.max_accel_m_s2
    )
    np.testing.assert_allclose(pos_now[1], want_pos[0])  # from the setpoint heard last, not the velocity measured
    np.testing.assert_allclose(vel_now[1], want_vel[0])
    moved = pos_now[1, :2] - pos[1, :2]
    assert float(moved @ heard_cmd[:2]) >= 3.0 * float(heard_cmd[:2] @ heard_cmd[:2])  # 3 s along it, at least
    assert np.array_equal(pos_now[0], pos[0])  # a vehicle heard is where it says it is


def test_a_stale_vehicles_braking_ramp_does_not_lead_out_of_the_fence_either():
    """The fence's east edge 3 m east of the leader, which heads east for its goal: every setpoint
    it gets is cut to within the stopping speed of the 1 m left before the margin, while it is heard and
    after it falls silent (its braking ramp started from the law's command, which the cut is
    written back into: before, the ramp started from the law's uncut 3 m/s)."""
    from formation.geofence import Geofence

    fence = Geofence(inclusion=(((-50.0, -50.0), (3.0, -50.0), (3.0, 50.0), (-50.0, 50.0)),), margin_m=2.0)
    rt, link, loop, logs = _setup(silent=(1,), fence=fence)
    _run(rt, 4.0)
    lim = loop.law_plan.limits
    a, tau = lim.max_accel_m_s2, lim.vel_time_constant_s
    cap = a * (np.sqrt(tau * tau + 2.0 * 1.0 / a) - tau)  # u tau + u^2 / 2a = 1 m: the most any speed allows
    east = [m.fields["vy"] for m in _setpoints(link, 1)]  # NED y: east
    assert east and max(east) <= cap + 1e-6, (max(east), cap)
    assert any(m.fields["time_boot_ms"] > 3100 for m in _setpoints(link, 1))  # it got setpoints while stale

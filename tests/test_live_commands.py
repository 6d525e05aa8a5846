"""COMMAND_LONG with ack, time-out and bounded retries, on a fake link and a fake clock."""

import pytest

from companion.live import messages, phases
from companion.live.autopilots import ARDUPILOT, PX4, Mode
from companion.live.errors import CommandError, HeartbeatTimeout
from companion.live.phases import Crew
from live_fakes import ack, heartbeat, make_runtime, msg
from mavlink_wire.autopilot_modes import px4_custom_mode


def _commands(link, command=None):
    return [m for m in link.sent if m.type == "COMMAND_LONG" and (command is None or m.fields["command"] == command)]


def test_ack_accepted_resolves_without_resend():
    rt, link, wall, hooks = make_runtime(1)
    v = rt.vehicles[0]
    hooks.append(lambda: link.inbox.append(ack(1, 400)) if _commands(link, 400) and not link.inbox else None)
    (p,) = rt.run_commands([(v, messages.arm(1), "arm")])
    assert p.ok and len(_commands(link, 400)) == 1


def test_no_ack_retries_then_times_out_with_vehicle_name():
    rt, link, wall, _ = make_runtime(1)
    v = rt.vehicles[0]
    t0 = wall.t
    with pytest.raises(CommandError, match=r"vehicle v1 did not acknowledge arm: no COMMAND_ACK after 4 tries"):
        rt.run_commands([(v, messages.arm(1), "arm")], timeout_s=0.5, retries=3)
    sent = _commands(link, 400)
    assert [m.fields["confirmation"] for m in sent] == [0, 1, 2, 3]
    assert wall.t - t0 == pytest.approx(2.0, abs=0.05)


def test_ack_after_two_resends_succeeds():
    rt, link, wall, hooks = make_runtime(1)
    v = rt.vehicles[0]
    hooks.append(lambda: link.inbox.append(ack(1, 176)) if len(_commands(link, 176)) == 3 and not link.inbox else None)
    (p,) = rt.run_commands([(v, ARDUPILOT.set_mode(1, Mode.OFFBOARD), "mode GUIDED")], timeout_s=0.2, retries=3)
    assert p.ok and p.attempts == 3


def test_refusal_names_vehicle_result_and_statustext_reason():
    rt, link, wall, hooks = make_runtime(2)

    def answer():
        if _commands(link, 400) and not link.inbox and not rt.vehicles[1].acks:
            link.inbox += [
                ack(1, 400),
                msg("STATUSTEXT", 2, severity=2, text="PreArm: GPS not healthy"),
                ack(2, 400, result=1),
            ]

    hooks.append(answer)
    with pytest.raises(CommandError) as info:
        rt.run_commands([(v, messages.arm(v.sysid), "arm") for v in rt.vehicles])
    assert str(info.value) == "vehicle v2 refused (TEMPORARILY_REJECTED) arm: PreArm: GPS not healthy"
    assert info.value.vehicle == "v2" and info.value.result == "TEMPORARILY_REJECTED"


def test_in_progress_extends_the_deadline():
    rt, link, wall, hooks = make_runtime(1)
    v = rt.vehicles[0]
    state = {"n": 0}

    def answer():
        state["n"] += 1
        if state["n"] == 2:
            link.inbox.append(ack(1, 22, result=5))
        if state["n"] == 600:  # 3 s later: far past the 0.5 s time-out
            link.inbox.append(ack(1, 22, result=0))

    hooks.append(answer)
    (p,) = rt.run_commands([(v, messages.takeoff(1, 1, 10), "take-off")], timeout_s=0.5, retries=0)
    assert p.ok and len(_commands(link, 22)) == 1


def test_same_command_to_same_vehicle_goes_one_at_a_time():
    rt, link, wall, hooks = make_runtime(1)
    v = rt.vehicles[0]

    def answer():
        if len(_commands(link, 511)) > len([m for m in link.inbox]) + answer.acked:
            answer.acked += 1
            link.inbox.append(ack(1, 511))

    answer.acked = 0
    hooks.append(answer)
    items = [(v, messages.set_message_interval(1, 1, mid, 0.5), f"interval {mid}") for mid in (33, 1, 24)]
    pending = rt.commands
    first = pending.submit(*items[0])
    pending.submit(*items[1])
    assert len(_commands(link, 511)) == 1  # the second waits for the first ack
    res = rt.run_commands(items[2:])
    assert first.ok and res[0].ok and [m.fields["param1"] for m in _commands(link, 511)] == [33.0, 1.0, 24.0]


def test_connect_times_out_naming_the_silent_vehicle_and_hints_at_sysid():
    rt, link, wall, hooks = make_runtime(2)
    hooks.append(lambda: link.inbox.extend([heartbeat(1), heartbeat(7)]))
    with pytest.raises(HeartbeatTimeout) as info:
        phases.connect(rt, rt.vehicles, 2.0)
    text = str(info.value)
    assert "no heartbeat from v2 (sysid 2) on udpout:127.0.0.1:1 within 2 s" in text
    assert "heard system id 7" in text and "v1" not in text.split("within")[0]
    assert any(m.type == "HEARTBEAT" and m.fields["type"] == 6 for m in link.sent)  # we spoke first


def test_connect_learns_autopilots():
    rt, link, wall, hooks = make_runtime(2)
    link.inbox = [
        heartbeat(1, autopilot=3, custom_mode=4),
        heartbeat(2, autopilot=12, custom_mode=px4_custom_mode(4, 3)),
    ]
    aps = phases.connect(rt, rt.vehicles, 1.0)
    assert aps == {"v1": ARDUPILOT, "v2": PX4}


def test_unsupported_autopilot_is_refused():
    rt, link, wall, hooks = make_runtime(1)
    link.inbox = [heartbeat(1, autopilot=0)]
    with pytest.raises(HeartbeatTimeout, match="only ArduPilot .* and PX4 .* are supported"):
        phases.connect(rt, rt.vehicles, 1.0)


def test_gcs_heartbeat_is_one_hertz_of_wall_time():
    rt, link, wall, hooks = make_runtime(1)
    t0 = wall.t
    while wall.t - t0 < 5.0:
        rt.poll(0.01)
    hbs = [m for m in link.sent if m.type == "HEARTBEAT"]
    assert 5 <= len(hbs) <= 6


def test_arm_retries_refusals_then_reports_the_reason():
    rt, link, wall, hooks = make_runtime(1)
    crew = Crew(rt.vehicles, rt.vehicles, {"v1": ARDUPILOT})

    def answer():
        if len(_commands(link, 400)) > answer.n:
            answer.n += 1
            link.inbox += [msg("STATUSTEXT", 1, severity=2, text="PreArm: EKF not started"), ack(1, 400, result=4)]

    answer.n = 0
    hooks.append(answer)
    armed = []
    with pytest.raises(CommandError, match="vehicle v1 refused .FAILED. arm: PreArm: EKF not started"):
        phases.arm_all(rt, crew.commanded, timeout_s=5.0, retry_s=1.0, on_armed=armed.append)
    assert armed == [] and 4 <= len(_commands(link, 400)) <= 6


def test_streams_fall_back_to_request_data_stream_when_interval_is_refused():
    rt, link, wall, hooks = make_runtime(1)
    crew = Crew(rt.vehicles, rt.vehicles, {"v1": ARDUPILOT})

    def answer():  # an old ArduPilot: MAV_CMD_SET_MESSAGE_INTERVAL unsupported
        n = len(_commands(link, 511))
        if n > answer.n:
            answer.n = n
            link.inbox.append(ack(1, 511, result=3))

    answer.n = 0
    hooks.append(answer)
    phases.request_streams(rt, crew, 0.05)
    streams = [m for m in link.sent if m.type == "REQUEST_DATA_STREAM"]
    assert {(m.fields["req_stream_id"], m.fields["req_message_rate"]) for m in streams} >= {(6, 20), (2, 2)}
    assert all(m.fields["target_system"] == 1 and m.fields["start_stop"] == 1 for m in streams)
    asked = [m.fields["param1"] for m in _commands(link, 511)]
    assert asked[0] == 33.0 and _commands(link, 511)[0].fields["param2"] == 50000.0


@pytest.mark.parametrize("airborne, prearm_us", [(False, 1e6), (True, 5e6)])
def test_streams_status_at_1_hz_and_pre_arm_status_slower_for_an_airborne_start(airborne, prearm_us):
    rt, link, wall, hooks = make_runtime(1)
    crew = Crew(rt.vehicles, rt.vehicles, {"v1": ARDUPILOT})

    def answer():
        for _ in _commands(link, 511)[answer.n :]:
            link.inbox.append(ack(1, 511))
        answer.n = len(_commands(link, 511))

    answer.n = 0
    hooks.append(answer)
    phases.request_streams(rt, crew, 0.05, airborne=airborne)
    asked = {int(m.fields["param1"]): m.fields["param2"] for m in _commands(link, 511)}
    assert asked[33] == 50000.0 and asked[245] == 1e6  # position at the tick rate; EXTENDED_SYS_STATE 1 Hz
    assert asked[1] == asked[24] == asked[193] == prearm_us  # SYS_STATUS, GPS_RAW_INT, EKF_STATUS_REPORT


def test_px4_refusing_the_position_interval_is_an_error():
    rt, link, wall, hooks = make_runtime(1)
    crew = Crew(rt.vehicles, rt.vehicles, {"v1": PX4})
    hooks.append(lambda: link.inbox.append(ack(1, 511, result=2)) if _commands(link, 511) and not link.inbox else None)
    with pytest.raises(CommandError, match="vehicle v1 refused .DENIED. SET_MESSAGE_INTERVAL GLOBAL_POSITION_INT"):
        phases.request_streams(rt, crew, 0.05)


def test_refusal_waits_briefly_for_the_statustext_that_follows_the_ack():
    rt, link, wall, hooks = make_runtime(1)
    v = rt.vehicles[0]
    state = {"n": 0}

    def answer():
        if _commands(link, 176):
            state["n"] += 1
            if state["n"] == 1:
                link.inbox.append(ack(1, 176, result=2))
            if state["n"] == 50:  # 50 ms later
                link.inbox.append(msg("STATUSTEXT", 1, severity=4, text="Flight mode change failed"))

    hooks.append(answer)
    with pytest.raises(CommandError, match=r"refused \(DENIED\) mode GUIDED: Flight mode change failed$"):
        rt.run_commands([(v, ARDUPILOT.set_mode(1, Mode.OFFBOARD), "mode GUIDED")])


def test_refusal_without_any_statustext_still_ends():
    rt, link, wall, hooks = make_runtime(1)
    v = rt.vehicles[0]
    hooks.append(lambda: link.inbox.append(ack(1, 176, result=2)) if _commands(link, 176) and not v.acks else None)
    t0 = wall.t
    with pytest.raises(CommandError, match=r"vehicle v1 refused \(DENIED\) mode GUIDED$"):
        rt.run_commands([(v, ARDUPILOT.set_mode(1, Mode.OFFBOARD), "mode GUIDED")])
    assert wall.t - t0 < 0.5


def test_take_off_refused_when_the_origin_altitude_is_wrong():
    import numpy as np

    from companion.live.errors import NotReadyError

    rt, link, wall, hooks = make_runtime(2)
    crew = Crew(rt.vehicles, rt.vehicles, {"v1": ARDUPILOT, "v2": ARDUPILOT})
    rt.vehicles[0].home_alt_amsl_m = 489.0
    rt.vehicles[1].home_alt_amsl_m = 584.0  # SITL at CMAC, mission origin at 488 m
    logs = []
    with pytest.raises(NotReadyError, match=r"vehicle v2: its home is 96.0 m above the mission origin"):
        phases.check_ground_heights(crew, np.array([10.0, 10.0]), 488.0, logs.append)
    rt.vehicles[1].home_alt_amsl_m = 494.0
    phases.check_ground_heights(crew, np.array([10.0, 10.0]), 488.0, logs.append)
    assert logs == ["v2: home +6.0 m from the mission origin's altitude"]


def test_takeoff_altitude_is_above_home_for_ardupilot_and_amsl_for_px4():
    rt, link, wall, hooks = make_runtime(1)
    v = rt.vehicles[0]
    v.home_alt_amsl_m = 490.0
    assert phases.takeoff_altitude_m(v, ARDUPILOT, 10.0, 488.0) == pytest.approx(8.0)
    assert phases.takeoff_altitude_m(v, PX4, 10.0, 488.0) == pytest.approx(498.0)


def test_airborne_start_refuses_vehicles_on_the_ground():
    from companion.live.errors import NotReadyError

    rt, link, wall, hooks = make_runtime(2)
    link.inbox = [
        heartbeat(1, custom_mode=4, base_mode=129),
        heartbeat(2, custom_mode=0, base_mode=1),
        msg("EXTENDED_SYS_STATE", 1, vtol_state=0, landed_state=2),
        msg("EXTENDED_SYS_STATE", 2, vtol_state=0, landed_state=1),
    ]
    rt.poll()
    crew = Crew(rt.vehicles, rt.vehicles, {"v1": ARDUPILOT, "v2": ARDUPILOT})
    with pytest.raises(NotReadyError, match=r"start is 'airborne' but v2 \(disarmed, 0.0 m above home\) not flying"):
        phases.check_airborne(crew)


@pytest.mark.parametrize("policy,expect", [("brake", (176, 17.0)), ("land", (21, 0.0))])
def test_safe_stop_brakes_or_lands_the_flying_disarms_the_grounded_skips_the_unheard(policy, expect):
    rt, link, wall, hooks = make_runtime(3)
    link.inbox = [
        heartbeat(1, custom_mode=4, base_mode=129),
        heartbeat(2, custom_mode=4, base_mode=129),
        msg("EXTENDED_SYS_STATE", 1, vtol_state=0, landed_state=2),
        msg("EXTENDED_SYS_STATE", 2, vtol_state=0, landed_state=1),
    ]  # v3 never heard
    rt.poll()

    def answer():
        for m in _commands(link):
            key = (m.fields["target_system"], m.fields["command"])
            if key not in answer.done:
                answer.done.add(key)
                link.inbox.append(ack(*key))

    answer.done = set()
    hooks.append(answer)
    logs = []
    phases.safe_stop(rt, None, rt.vehicles, policy, logs.append)
    sent = {(m.fields["target_system"], m.fields["command"]): m.fields for m in _commands(link)}
    cmd, param = expect
    assert (1, cmd) in sent and (sent[(1, cmd)]["param2"] if cmd == 176 else 0.0) == param
    assert sent[(2, 400)]["param1"] == 0.0  # disarm on the ground
    assert not any(k[0] == 3 for k in sent)
    assert logs and logs[0].startswith("safe stop: v1 ")


def _position(sysid, boot_ms):
    return msg(
        "GLOBAL_POSITION_INT",
        sysid,
        time_boot_ms=boot_ms,
        lat=473977420,
        lon=85455940,
        alt=498000,
        relative_alt=10000,
        vx=0,
        vy=0,
        vz=0,
        hdg=0,
    )


def test_mission_time_wait_expires_in_wall_time_when_the_vehicle_clock_stands_still():
    """Positions keep coming but their time_boot_ms is stuck: mission time stands still
    (at most 0.25 s past the freshest sample), yet a 10 s mission-time wait must end."""
    rt, link, wall, hooks = make_runtime(1)
    link.inbox = [heartbeat(1), _position(1, 1000)]
    rt.poll()
    hooks.append(lambda: link.inbox.append(_position(1, 1000)))
    w0 = wall.t
    assert rt.wait_until(lambda: wall.t - w0 > 600, 10.0) is False
    assert 10.0 <= wall.t - w0 <= 13.0  # 1.25 x the wait at clock rate 1, not 600 s


def test_positions_stopping_while_heartbeats_arrive_is_vehicle_lost():
    from companion.live.errors import VehicleLostError

    rt, link, wall, hooks = make_runtime(1)
    link.inbox = [heartbeat(1), _position(1, 1000)]
    rt.poll()
    count = [0]

    def heartbeats_only():
        count[0] += 1
        if count[0] % 100 == 0:
            link.inbox.append(heartbeat(1))

    hooks.append(heartbeats_only)
    w0 = wall.t
    with pytest.raises(VehicleLostError, match="no position from any vehicle for 5 s"):
        rt.wait_until(lambda: False, 1e6)  # e.g. the formation phase (no time-out of its own)
    assert wall.t - w0 == pytest.approx(5.0, abs=0.1)


def test_safe_stop_cancels_commands_in_flight_and_brakes_at_once():
    """A mode change still being retried when the abort comes is not resent after it:
    the first command after the abort is BRAKE."""
    from companion.live.errors import AbortRequested

    rt, link, wall, hooks = make_runtime(1)
    link.inbox = [
        heartbeat(1, base_mode=129, custom_mode=5),
        msg("EXTENDED_SYS_STATE", 1, vtol_state=0, landed_state=2),
    ]
    rt.poll()
    hooks.append(lambda: link.inbox.append(heartbeat(1, base_mode=129, custom_mode=5)))
    crew = Crew(rt.vehicles, rt.vehicles, {"v1": ARDUPILOT})
    p = rt.commands.submit(rt.vehicles[0], ARDUPILOT.set_mode(1, Mode.OFFBOARD), "mode GUIDED")
    rt.abort_signal = 2
    with pytest.raises(AbortRequested):
        rt.poll()
    n_before = len(_commands(link))
    phases.safe_stop(rt, crew, rt.vehicles, "brake", lambda s: None)
    after = [(m.fields["command"], m.fields["param2"]) for m in _commands(link)[n_before:]]
    assert p.done and p.error is not None and p.error.result == "CANCELLED"
    assert after and set(after) == {(176, 17.0)}, after  # only BRAKE (and its retries), no GUIDED


def test_cancel_all_ends_active_and_queued_commands():
    rt, link, wall, hooks = make_runtime(1)
    v = rt.vehicles[0]
    first = rt.commands.submit(v, messages.arm(1), "arm")
    queued = rt.commands.submit(v, messages.arm(1), "arm again")  # same id: waits for the first
    assert len(_commands(link, 400)) == 1
    assert {p.what for p in rt.commands.cancel_all()} == {"arm", "arm again"}
    assert first.done and queued.done and not first.ok and not queued.ok
    for _ in range(500):
        rt.poll()
    assert len(_commands(link, 400)) == 1  # nothing resent, the queued one never sent


def test_in_progress_acks_cannot_extend_a_command_forever():
    from companion.live.commands import IN_PROGRESS_MAX_S

    rt, link, wall, hooks = make_runtime(1)
    v = rt.vehicles[0]
    count = [0]

    def in_progress_every_second():
        count[0] += 1
        if count[0] % 200 == 0:
            link.inbox.append(ack(1, 22, result=5))

    hooks.append(in_progress_every_second)
    t0 = wall.t
    with pytest.raises(CommandError, match="did not acknowledge take-off: still IN_PROGRESS after 30 s"):
        rt.run_commands([(v, messages.takeoff(1, 1, 10), "take-off")], timeout_s=0.5, retries=3)
    assert wall.t - t0 == pytest.approx(IN_PROGRESS_MAX_S, abs=0.1)


def test_safe_stop_brakes_autopilot_led_leaders_too():
    rt, link, wall, hooks = make_runtime(2)
    link.inbox = [
        heartbeat(1, custom_mode=3, base_mode=129),
        heartbeat(2, custom_mode=4, base_mode=129),
        msg("EXTENDED_SYS_STATE", 1, vtol_state=0, landed_state=2),
        msg("EXTENDED_SYS_STATE", 2, vtol_state=0, landed_state=2),
    ]
    rt.poll()
    hooks.append(lambda: [link.inbox.append(ack(m.fields["target_system"], 176)) for m in _commands(link)[-1:]])
    crew = Crew(rt.vehicles, rt.vehicles[1:], {"v1": ARDUPILOT, "v2": ARDUPILOT})  # v1 flies its own mission
    phases.safe_stop(rt, crew, rt.vehicles, "brake", lambda s: None)
    braked = {m.fields["target_system"] for m in _commands(link, 176) if m.fields["param2"] == 17.0}
    assert braked == {1, 2}


def test_acks_and_state_only_from_the_autopilot_component_and_for_us():
    rt, link, wall, hooks = make_runtime(1)
    v = rt.vehicles[0]
    link.inbox = [
        heartbeat(1),
        ack(1, 400, compid=100),  # a camera's ack
        ack(1, 400, target_system=254),  # an answer to another ground station
        msg(
            "GLOBAL_POSITION_INT",
            1,
            compid=191,
            time_boot_ms=1000,
            lat=1,
            lon=1,
            alt=0,
            relative_alt=0,
            vx=0,
            vy=0,
            vz=0,
            hdg=0,
        ),
        msg("SYS_STATUS", 1, compid=191, onboard_control_sensors_present=0x10000000, onboard_control_sensors_health=0),
        msg("EKF_STATUS_REPORT", 1, compid=191, flags=0),
        msg("EXTENDED_SYS_STATE", 1, compid=191, vtol_state=0, landed_state=2),
    ]
    rt.poll()
    assert v.acks == {} and v.positions == 0 and v.lla is None
    assert v.prearm_ok is None and v.ekf_ok is None and v.landed_state == 0
    link.inbox = [ack(1, 400, target_system=255), _position(1, 1000)]
    rt.poll()
    assert 400 in v.acks and v.positions == 1


def _px4_hold_mode_test(heartbeat_mode):
    rt, link, wall, hooks = make_runtime(1)
    v = rt.vehicles[0]
    crew = Crew(rt.vehicles, rt.vehicles, {"v1": PX4})
    # every COMMAND_ACK is lost; the heartbeats keep coming, in heartbeat_mode
    hooks.append(lambda: link.inbox.append(heartbeat(1, autopilot=12, custom_mode=heartbeat_mode)))
    return rt, v, crew


def test_a_mode_change_whose_acks_are_lost_is_done_when_the_heartbeat_shows_the_mode():
    """20 % loss, or PX4's own offboard-loss failsafe switching to Hold while the companion
    asks for Hold: no ack arrives, but the vehicle is in the mode asked for."""
    rt, v, crew = _px4_hold_mode_test(px4_custom_mode(4, 3))  # AUTO.LOITER
    phases.set_modes(rt, [v], crew, Mode.HOLD)
    assert any("did not acknowledge mode AUTO.LOITER" in line and "taken as done" in line for line in rt.events.lines)


def test_a_mode_change_without_ack_and_without_the_mode_in_the_heartbeat_fails():
    rt, v, crew = _px4_hold_mode_test(px4_custom_mode(6))  # still OFFBOARD
    with pytest.raises(CommandError, match=r"vehicle v1 did not acknowledge mode AUTO.LOITER"):
        phases.set_modes(rt, [v], crew, Mode.HOLD)


def test_a_command_over_a_slow_link_waits_its_measured_round_trip_before_a_resend():
    """The vehicle's TIMESYNC round trip measured at 3 s (a relay's backlog): a 0.5 s command
    time-out becomes 3.5 s a try, so the ack in the backlog is waited for, not answered with a
    resend that would arrive after it."""
    rt, link, wall, hooks = make_runtime(1)
    v = rt.vehicles[0]
    ts1 = rt.delays.due(rt.clock.now(), wall.t)
    rt.delays.reply(v.key, ts1, wall.t + 3.0, 1.0)
    t0 = wall.t
    hooks.append(lambda: link.inbox.append(ack(1, 21)) if wall.t - t0 >= 3.2 and not link.inbox else None)
    (p,) = rt.run_commands([(v, messages.land(1), "land")], timeout_s=0.5, retries=3)
    assert p.ok and len(_commands(link, 21)) == 1


def test_a_safe_stop_after_the_land_command_lands_never_brakes():
    """The mission's end sent LAND, its acks were late, the run failed: the safe stop (abort:
    brake) sends LAND again, not BRAKE, which would arrive after the LAND and leave the vehicle
    braking in the air (a real ArduPilot flight behind MAVProxy did so)."""
    rt, link, wall, hooks = make_runtime(2)
    link.inbox = [heartbeat(s, custom_mode=4, base_mode=129) for s in (1, 2)] + [
        msg("EXTENDED_SYS_STATE", s, vtol_state=0, landed_state=2) for s in (1, 2)
    ]
    rt.poll()
    rt.vehicles[0].landing = True  # as phases.land marks it
    phases.safe_stop(rt, None, rt.vehicles, "brake", lambda s: None, timeout_s=0.5)
    sent = {(m.fields["target_system"], m.fields["command"]) for m in _commands(link)}
    assert (1, 21) in sent and (1, 176) not in sent  # v1: LAND again
    assert (2, 176) in sent  # v2, never sent LAND: BRAKE, as the abort policy says


def test_a_safe_stop_after_the_fence_sent_a_vehicle_to_rtl_sends_rtl_again_not_brake():
    rt, link, wall, hooks = make_runtime(1)
    link.inbox = [
        heartbeat(1, custom_mode=4, base_mode=129),
        msg("EXTENDED_SYS_STATE", 1, vtol_state=0, landed_state=2),
    ]
    rt.poll()
    rt.vehicles[0].returning = True  # as flight.ControlLoop._fenced marks it
    phases.safe_stop(rt, None, rt.vehicles, "brake", lambda s: None, timeout_s=0.5)
    modes = [m.fields["param2"] for m in _commands(link, 176)]
    assert modes and set(modes) == {6.0}  # ArduCopter RTL, never BRAKE (17)

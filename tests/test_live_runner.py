"""One whole LiveRun on fake links: what ends a run still ends in the safe stop and the saved outputs."""

from __future__ import annotations

import json

import pytest

from companion.live import runner
from companion.live.options import LiveOptions
from companion.live.runner import EXIT_INTERNAL, LiveRun
from formation.mission import parse_mission
from live_fakes import FakeLink, ack, heartbeat, msg

MISSION = {
    "scene": "t",
    "start": "airborne",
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


class FlyingVehicles(FakeLink):
    """Two ArduPilot copters in the air in GUIDED that ack every command."""

    def receive(self):
        out = [heartbeat(s, custom_mode=4, base_mode=129, link=self.url) for s in (1, 2)]
        out += [msg("EXTENDED_SYS_STATE", s, link=self.url, vtol_state=0, landed_state=2) for s in (1, 2)]
        out += [
            ack(m.fields["target_system"], m.fields["command"], link=self.url)
            for m in self.sent[self._acked :]
            if m.type == "COMMAND_LONG"
        ]
        self._acked = len(self.sent)
        return out

    _acked = 0


@pytest.mark.parametrize(
    "error,code,traceback",
    [(ZeroDivisionError("a bug"), EXIT_INTERNAL, True), (runner.phases.NotReadyError("not ready"), 3, False)],
)
def test_any_exception_ends_in_the_safe_stop_and_a_nonzero_summary(error, code, traceback, tmp_path, monkeypatch):
    link = FlyingVehicles("udpout:127.0.0.1:1")
    monkeypatch.setattr(runner, "open_links", lambda urls, tlog, source_system, **kw: {link.url: link})

    def boom(*args, **kwargs):
        raise error

    monkeypatch.setattr(runner.phases, "request_streams", boom)
    run = LiveRun(
        parse_mission(MISSION),
        None,
        {"v1": link.url, "v2": link.url},
        tmp_path,
        LiveOptions(status=False, figures=False),
    )
    got, summary = run.run()
    assert got == code
    brakes = {
        m.fields["target_system"]
        for m in link.sent
        if m.type == "COMMAND_LONG" and m.fields["command"] == 176 and m.fields["param2"] == 17.0
    }
    assert brakes == {1, 2}  # both braked before the outputs were written
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["exit_code"] == code and saved["end_reason"] == "error"
    assert str(error) in saved["error"]
    assert (run.crash_traceback is not None) == traceback
    if traceback:
        assert saved["error"] == "internal error: ZeroDivisionError: a bug"
        assert "Traceback" in run.crash_traceback and "ZeroDivisionError" in (tmp_path / "events.log").read_text()


def test_streamed_trajectory_is_the_file_the_final_save_writes(tmp_path):
    import numpy as np

    from companion.live.trajectory_stream import TrajectoryStream
    from companion.rundir import TrajectoryRecorder, read_trajectory, write_trajectory

    rec = TrajectoryRecorder(("a", "b"), ("g", "g"), ("leader", "follower"))
    stream = TrajectoryStream(tmp_path / "streamed.csv", rec, flush_s=0.0)
    rng = np.random.default_rng(1)
    for k in range(5):
        sample = [rng.normal(size=(2, 3)) * 50 for _ in range(3)]
        rec.add(0.05 * k, *sample)
        stream.add(0.05 * k, *sample)
        if k == 2:  # flushed while flying: readable before the close
            assert len(read_trajectory(tmp_path / "streamed.csv").t_s) == 3
    stream.close()
    write_trajectory(tmp_path / "final.csv", rec.trajectory())
    assert (tmp_path / "streamed.csv").read_text() == (tmp_path / "final.csv").read_text()


@pytest.mark.parametrize("end_reason", ["hold", "duration"])
def test_a_run_that_released_a_vehicle_exits_5_and_says_who_why_and_how_it_ended(end_reason, tmp_path, monkeypatch):
    """The formation phase is replaced by one that releases v2 (as the telemetry-loss policy
    does) and ends by ``end_reason``; v2 stays 100 m from its slot, which must not count in
    the formation error of the vehicles still flown."""
    import numpy as np

    from companion.live.autopilots import ARDUPILOT
    from companion.live.flight import ControlLoop

    link = FlyingVehicles("udpout:127.0.0.1:1")
    monkeypatch.setattr(runner, "open_links", lambda urls, tlog, source_system, **kw: {link.url: link})

    def fly(self, rt, vehicles, events):
        rt.poll()  # heartbeats: GUIDED, armed, in the air (the fake ignores the BRAKE it is sent)
        self.crew = self._crew(vehicles, {v.name: ARDUPILOT for v in vehicles})
        self.loop = ControlLoop(rt, self.crew, self.plan, 0.05, log=events.log)
        self.loop.t_start = rt.clock.now()
        self.loop.release(vehicles[1], "no telemetry for 3.0 s")
        for k in range(3):
            pos = np.array([[100.0, 0.0, 10.0], [-10.0 + 100.0, 100.0, 10.0]])  # v2 100 m north of its slot
            self.recorder.add(0.05 * k, pos, np.zeros((2, 3)), np.zeros((2, 3)))
        self.record.end_reason = end_reason

    monkeypatch.setattr(LiveRun, "_fly", fly)
    run = LiveRun(
        parse_mission(MISSION),
        None,
        {"v1": link.url, "v2": link.url},
        tmp_path,
        LiveOptions(status=False, figures=False),
    )
    code, summary = run.run()
    assert code == runner.EXIT_RELEASED == 5
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["exit_code"] == 5 and saved["end_reason"] == end_reason
    assert saved["error"].startswith("vehicles lost or released: v2 (no telemetry for 3.0 s)")
    assert ("goal was not held" in saved["error"]) == (end_reason == "duration")
    gone = saved["released"]["v2"]
    assert gone["why"] == "no telemetry for 3.0 s" and gone["formation_error_final_m"] == pytest.approx(100.0)
    assert gone["end_mode"] == "GUIDED" and gone["end_armed"] and gone["end_in_air"]
    assert set(saved["released"]) == {"v2"}
    assert saved["formation_error_final_rms_m"] is None  # no follower left in formation
    assert saved["rejected_positions"] == {"v1": {}, "v2": {}}

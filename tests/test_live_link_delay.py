"""A link that backs up, over MAVLink: a UDP relay between the companion and one vehicle of the
bundled simulator starts holding every datagram back, both ways, once the formation flies (as
a ground-station relay's backlog did on a loaded machine: the commands reached the vehicle
15-19 s late). The companion measures each vehicle's round trip by TIMESYNC
(companion/live/link_delay.py): the vehicle's delay passes the bound, it is treated as stale
(no setpoint goes to it), braked and released, and it ends in BRAKE; the others fly on; the
delays are in summary.json. Unit tests of the delay rules come first."""

from __future__ import annotations

import pytest

from companion.live.link_delay import PERIOD_S, LinkDelays
from live_procs import Sim, end_states, events_text, small_mission, summary
from sim_bridge.relay import HoldBack


def test_a_reply_gives_the_round_trip_and_a_forged_one_is_ignored():
    d = LinkDelays(2.0)
    ts1 = d.due(0.0, 10.0)
    assert d.reply("a", ts1, 10.05, 1.0) == pytest.approx(0.05)
    assert d.reply("a", ts1 + 7, 10.06, 1.0) is None  # not a ts1 the companion sent
    assert d.reply("b", d.due(1.0, 11.0), 11.02, 5.0) == pytest.approx(0.1)  # 20 ms wall at 5x: 0.1 s of its time
    assert d.delay_s("c", 100.0, 1.0) == 0.0  # never answered: not judged
    old = d.due(2.0, 12.0)
    d.reply("a", d.due(3.0, 13.0), 13.01, 1.0)
    assert d.reply("a", old, 112.0, 1.0) is None  # a captured reply to an older request, replayed: ignored
    assert d.reply("a", ts1, 112.0, 1.0) is None and not d.late(["a"], 13.1, 1.0)[0]


def test_requests_unanswered_for_the_bound_make_a_vehicle_late_before_any_late_reply():
    """Answered until t = 1 s, then silent: once every request of the last bound (2 s) is
    unanswered, the delay is the oldest one's age; a lost request or two never are."""
    d = LinkDelays(2.0)
    t = 0.0
    late = []
    while t < 6.0:
        ts1 = d.due(t, t)
        if ts1 is not None and (t < 1.0 or 4.0 < t < 4.3):  # answered at once, then not, then two more
            d.reply("a", ts1, t + 0.01, 1.0)
        late.append((round(t, 2), d.late(["a"], t, 1.0)[0]))
        t += 0.05
    first_late = next(t for t, on in late if on)
    assert 1.0 + 2.0 - PERIOD_S <= first_late <= 1.0 + 2.0 + 2 * PERIOD_S  # the last answered at 0.75-1.0 s
    assert not dict(late)[4.3]  # answered again: not late


def test_a_link_held_back_by_seconds_is_detected_and_its_vehicle_braked_and_released(tmp_path):
    """At 1x, the relay holds 'right' back by 4 s (twice the bound) from 3 s into the formation
    flight; the run must end with right released for its link delay, in BRAKE, with a measured
    round trip of at least 4 s, and the others never judged late."""
    path = small_mission(tmp_path / "m.yaml", start="airborne", end="hold", hold_s=4, duration_s=60)
    sim = Sim(path, tmp_path / "r.json", speedup=1, model="ideal")  # the point is the link: no model noise
    relay = HoldBack(sim.ports_by_name["right"], delay_s=4.0)
    out = tmp_path / "run"
    try:
        urls = {"right": f"udpout:127.0.0.1:{relay.port}"}
        from live_procs import start_companion, wait_flying

        proc = start_companion(path, out, *sim.companion_args(**urls))
        wait_flying(out, proc, 3.0, timeout_s=60)
        relay.start()
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
        relay.close()
        report = sim.stop()
    s = summary(out)
    log = events_text(out)
    assert "right: link delay" in log and "over the 2 s bound: treated as stale" in log, log[-3000:]
    assert "right" in s["released"], s["released"]
    assert end_states(report)["right"][0] == "BRAKE", end_states(report)
    delays = s["link"]["delay"]
    assert delays["right"]["max_s"] >= 4.0, delays
    assert all(delays[n]["max_s"] < 2.0 for n in ("lead", "left")), delays
    assert proc.returncode == 5, err[-2000:]

"""A forged time_boot_ms over the wire: a UDP relay between the companion and the bundled
simulator adds 100 s to the third GLOBAL_POSITION_INT of each vehicle (so of the clock's
reference vehicle, whichever it is). Before each vehicle's line (companion/live/clock.py) a
forged stamp that came before the vehicle's rate was measured was believed, and the genuine
ones after it rejected as time_back until a resync; the reference's forged stamp became
mission time (in the issue's reproduction the run was over after 4 of its formation ticks).
And a simulator sped up without the companion's --clock-rate is refused before flight."""

from __future__ import annotations

import re

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from live_procs import Sim, companion, small_mission, summary
from sim_bridge.relay import UdpRelay

FORGED_S = 100.0
FORGED_NTH = 3  # the third GLOBAL_POSITION_INT of each vehicle


class StampForger(UdpRelay):
    """A relay for one vehicle: what the vehicle sends passes unchanged but for the FORGED_NTH
    GLOBAL_POSITION_INT, re-encoded with FORGED_S more in time_boot_ms (same system, component
    and sequence)."""

    def __init__(self, sim_port: int) -> None:
        self.positions = 0
        self.forged = 0
        super().__init__(sim_port)

    def down(self, data: bytes) -> bytes:
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        out = []
        for msg in parser.parse_buffer(data) or []:
            raw = bytes(msg.get_msgbuf())
            if msg.get_type() == "GLOBAL_POSITION_INT":
                self.positions += 1
                if self.positions == FORGED_NTH:
                    msg.time_boot_ms += int(FORGED_S * 1000)
                    enc = mavlink.MAVLink(None, srcSystem=msg.get_srcSystem(), srcComponent=msg.get_srcComponent())
                    enc.seq = msg.get_seq()
                    raw = bytes(msg.pack(enc))
                    self.forged += 1
            out.append(raw)
        return b"".join(out)


def test_a_stamp_100_s_ahead_over_the_wire_costs_its_sample_and_the_run_flies_on(tmp_path):
    """Each vehicle's forged stamp is rejected as a time_jump, one per vehicle, nothing else is,
    and the formation flies to its hold: the run is not cut off after a few ticks."""
    path = small_mission(tmp_path / "m.yaml", start="airborne", end="hold", hold_s=2, duration_s=60)
    sim = Sim(path, tmp_path / "r.json", model="ideal")  # the point is the clock: no estimator noise
    relays = {name: StampForger(port) for name, port in sim.ports_by_name.items()}
    try:
        urls = {name: f"udpout:127.0.0.1:{r.port}" for name, r in relays.items()}
        proc = companion(path, tmp_path / "run", *sim.companion_args(**urls), "--no-figures")
    finally:
        for r in relays.values():
            r.close()
        sim.stop()
    assert all(r.forged == 1 for r in relays.values()), {n: r.forged for n, r in relays.items()}
    assert proc.returncode == 0, proc.stderr[-2000:]
    s = summary(tmp_path / "run")
    assert s["end_reason"] == "hold"
    assert s["rejected_positions"] == {name: {"time_jump": 1} for name in relays}


@pytest.mark.parametrize("start", ["ground", "airborne"])
def test_a_sped_up_simulator_flown_without_its_clock_rate_is_refused(tmp_path, start):
    """The simulator at 5x, the companion told nothing (--clock-rate 1): every vehicle's clock
    runs 5x the wall clock, past FAST_FACTOR x max_rate (1.65x); the run stops with a line naming
    a vehicle and the option, exit 3: from the ground before arming (every vehicle still on the
    ground), airborne as soon as the clocks have been heard for FAST_SPAN_S."""
    path = small_mission(tmp_path / "m.yaml", start=start)
    sim = Sim(path, tmp_path / "r.json", speedup=5, model="ideal")
    try:
        proc = companion(path, tmp_path / "run", *sim.connects(), "--no-figures")
    finally:
        report = sim.stop()
    assert proc.returncode == 3, proc.stderr[-2000:]
    last = proc.stderr.strip().splitlines()[-1]
    refusal = r"vehicle \w+'s clock runs [4-5]\.\dx the wall clock; --clock-rate 1 allows at most 1\.1x"
    assert re.search(refusal, last), last
    if start == "ground":
        assert not any(v["armed"] for v in report["per_vehicle"].values())

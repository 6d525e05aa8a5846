"""sim_bridge.launch: the one launcher of the simulator (bundled runs, tests, benchmarks)."""

import pytest

from sim_bridge.launch import SimProcess, SimStartError


def test_a_simulator_that_exits_before_ready_says_why_in_one_line(tmp_path):
    missing = tmp_path / "no-such-mission.yaml"
    with pytest.raises(SimStartError) as err:
        SimProcess(["--mission", str(missing), "--base-port", "0"])
    text = str(err.value)
    assert "exited with code 2 before 'ready'" in text and "no-such-mission.yaml" in text and "\n" not in text


def test_endpoints_are_read_by_sysid_and_the_report_at_stop(tmp_path):
    report = tmp_path / "r.json"
    with SimProcess(["--vehicles", "3", "--base-port", "0"], report_path=report) as sim:
        assert sorted(sim.ports) == [1, 2, 3] and len(set(sim.ports.values())) == 3
        assert sorted(sim.ports_by_name) == sorted(sim.names.values()) and len(sim.names) == 3
        got = sim.stop()
    assert got is not None and sim.proc.returncode == 0  # SIGINT: a clean exit that writes the report
    assert sorted(got["per_vehicle"]) == sorted(sim.names.values()) and report.exists()


def test_a_loopback_tests_sim_that_fails_to_start_raises_the_one_line_reason(tmp_path):
    """tests/live_procs.Sim checks its report at stop(); a start that fails is not a stop."""
    from live_procs import Sim

    with pytest.raises(SimStartError, match="before 'ready'"):
        Sim(tmp_path / "no-such-mission.yaml", tmp_path / "r.json")


def test_stop_closes_the_stderr_file_and_keeps_its_text():
    sim = SimProcess(["--vehicles", "1", "--base-port", "0"], report=False)
    sim.stop()
    assert sim._stderr.closed and sim.proc.stdout.closed
    assert isinstance(sim.stderr_text(), str)  # still readable after the file is closed

"""sim_bridge.launch.SimLaunch: the one typed description of a simulator's start, and its
command line. ``SimLaunch.from_args`` reads a command line with sim_bridge/cli.py's own
parser, so ``from_args(to_args(launch)) == launch`` ties the two: an option added to the
CLI without its field, a default changed on one side only, or a format written one way and
read another fails here. No process is started."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from companion.live.bundled import NETWORK_PACK_BYTES, BundledSim, bundled_launch
from companion.live.errors import LinkError
from live_procs import sim_launch
from sim_bridge.cli import build_parser, config_from_args
from sim_bridge.faults import FAULT_CLOCKS, GpsGlitch, LinkFaults, Outage
from sim_bridge.launch import _FLAGS, SimLaunch
from sim_bridge.server import SimConfig

ROUND_TRIP = settings(
    derandomize=True, max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None
)


def _cli_options() -> set[str]:
    return {
        a.option_strings[0] for a in build_parser()._actions if a.option_strings and a.dest not in ("help", "version")
    }


def test_every_cli_option_has_its_field_and_every_field_its_option():
    assert set(_FLAGS.values()) == _cli_options()
    assert set(_FLAGS) == {f.name for f in dataclasses.fields(SimLaunch)}
    dests = {a.dest for a in build_parser()._actions}
    assert all(flag[2:].replace("-", "_") in dests for flag in _FLAGS.values())


def test_the_defaults_are_the_clis_and_are_left_off_the_command_line():
    assert SimLaunch(vehicles=2).to_args() == ["--vehicles", "2"]
    assert SimLaunch.from_args(["--vehicles", "2"]) == SimLaunch(vehicles=2)
    assert SimLaunch.from_args(["--mission", "m.yaml"]) == SimLaunch(mission=Path("m.yaml"))


EVERYTHING = SimLaunch(
    mission=Path("missions/static.yaml"),
    network="north",
    base_port=0,
    shared_port=0,
    pack_bytes=1400,
    out_base=15000,
    personality="px4",
    speedup=5,
    rate_hz=100.0,
    report=Path("/tmp/r.json"),
    ready_after_s=0.5,
    home_spread_m=200.0,
    seed=-3,
    loss=0.2,
    latency_ms=(20.0, 35.5),
    jitter_ms=10.0,
    outages=[Outage(2, 5.0, 15.0), Outage(3, 1.0, 2.0)],
    failures=[(2, 12.5)],
    faults_from="first-setpoint",
    gps_noise_m=0.3,
    gps_glitches=[GpsGlitch(1, 3.0, 5.0, (20.0, -4.5))],
    wind_m_s=(-5.657, 5.657),
    gust_std_m_s=2.0,
    gust_tau_s=4.0,
    gust_length_m=0.0,
    vehicle_model="ideal",
    vehicle_params={"tau_s": 0.4, "wander_std_m_s": 0.0},
    nav_params={"pos_noise_std_m": 0.01},
    signing_key=Path("key.txt"),
    require_signing=True,
    refuse_arm=[2, 3],
    deny_modes=[(2, "GUIDED"), (3, "OFFBOARD")],
)


@pytest.mark.parametrize(
    "launch",
    [
        SimLaunch(vehicles=1),
        SimLaunch(vehicles=3, base_port=0, speedup=8, ready_after_s=2),
        SimLaunch(mission=Path("m.yaml"), loss=(0.25, 0.0), seed=3, speedup=10),
        SimLaunch(mission=Path("m.yaml"), outages=[Outage(1, 1.0, 3.0)], faults_from="first-setpoint"),
        SimLaunch(mission=Path("m.yaml"), wind_m_s=(3.536, -3.536), gust_std_m_s=1.5),
        SimLaunch(mission=Path("m.yaml"), speedup=1 / 3, latency_ms=100 / 3),  # no digit lost to %g
        EVERYTHING,
    ],
    ids=lambda launch: " ".join(launch.to_args())[:60],
)
def test_a_launch_reads_back_from_its_command_line(launch):
    assert SimLaunch.from_args(launch.to_args()) == launch


def test_values_starting_with_a_minus_are_not_taken_for_options():
    args = SimLaunch(vehicles=1, wind_m_s=(-3.0, 2.0), seed=-1, failures=[(-1, 2.0)]).to_args()
    assert "--wind-m-s=-3,2" in args and "--seed=-1" in args and "--fail=-1:2" in args


_num = st.floats(allow_nan=False, allow_infinity=False)
_rate = st.floats(min_value=0.0, max_value=1e6, allow_nan=False)
_directional = st.none() | _rate | st.tuples(_rate, _rate)
_name = st.from_regex(r"[a-z][a-z_]{0,11}", fullmatch=True)
_text = st.text(st.characters(blacklist_categories=("Cs", "Cc")), max_size=12)


@st.composite
def _interval(draw):
    t0 = draw(st.floats(min_value=-1e6, max_value=1e6))
    t1 = t0 + draw(st.floats(min_value=1e-3, max_value=1e6))
    return t0, t1


_outage = st.builds(lambda s, t: Outage(s, *t), st.integers(-5, 300), _interval())
_glitch = st.builds(lambda s, t, off: GpsGlitch(s, *t, off), st.integers(0, 300), _interval(), st.tuples(_num, _num))


@st.composite
def _launches(draw):
    source = draw(st.sampled_from(("vehicles", "mission")))
    optional = {
        "network": st.none() | _text,
        "base_port": st.integers(-10, 70000),
        "shared_port": st.none() | st.integers(0, 65535),
        "pack_bytes": st.integers(0, 65507),
        "out_base": st.none() | st.integers(0, 65535),
        "personality": st.sampled_from(("ardupilot", "px4")),
        "speedup": _num,
        "rate_hz": _num,
        "report": st.none() | _text.filter(bool).map(Path),
        "ready_after_s": _num,
        "home_spread_m": _num,
        "seed": st.integers(-(2**40), 2**40),
        "loss": _directional,
        "latency_ms": _directional,
        "jitter_ms": _directional,
        "outages": st.lists(_outage, max_size=3),
        "failures": st.lists(st.tuples(st.integers(-5, 300), _num), max_size=3),
        "faults_from": st.sampled_from(FAULT_CLOCKS),
        "gps_noise_m": _num,
        "gps_glitches": st.lists(_glitch, max_size=3),
        "wind_m_s": st.none() | st.tuples(_num, _num),
        "gust_std_m_s": _num,
        "gust_tau_s": _num,
        "gust_length_m": _num,
        "vehicle_model": st.sampled_from(("realistic", "ideal")),
        "vehicle_params": st.dictionaries(_name, _num, max_size=3),
        "nav_params": st.dictionaries(_name, _num, max_size=3),
        "signing_key": st.none() | _text.filter(bool).map(Path),
        "require_signing": st.booleans(),
        "refuse_arm": st.lists(st.integers(-5, 300), max_size=3),
        "deny_modes": st.lists(st.tuples(st.integers(0, 300), st.from_regex(r"[A-Z][A-Z._]{0,9}", fullmatch=True))),
    }
    chosen = draw(st.sets(st.sampled_from(sorted(optional))))
    fields = {name: draw(optional[name]) for name in sorted(chosen)}
    fields[source] = draw(st.integers(-3, 300)) if source == "vehicles" else draw(_text.filter(bool).map(Path))
    return SimLaunch(**fields)


@ROUND_TRIP
@given(_launches())
def test_any_launch_reads_back_from_its_command_line(launch):
    args = launch.to_args()
    assert SimLaunch.from_args(args) == launch
    assert SimLaunch.from_args(args).to_args() == args


@pytest.mark.parametrize(
    "argv",
    [
        ["--vehicles", "2", "--base-port", "0", "--loss", "up=0.25", "--seed", "3", "--speedup", "10"],
        ["--mission", "m.yaml", "--outage", "2:30:40", "--outage", "3:1:2", "--faults-from", "first-setpoint"],
        ["--mission", "m.yaml", "--latency-ms", "20", "--jitter-ms", "up=10,down=5", "--wind-m-s", "5.657,-5.657"],
        ["--mission", "m.yaml", "--gps-glitch", "2:30:32:20,0", "--fail", "3:12.0", "--deny-mode", "2:GUIDED"],
        ["--vehicles", "1", "--signing-key", "{key}", "--require-signing", "--nav-param", "pos_noise_std_m=0"],
        ["--mission", "m.yaml", "--network", "n1", "--home-spread-m", "200", "--refuse-arm", "2", "--report", "r.json"],
    ],
)
def test_a_hand_written_command_line_means_the_same_once_rewritten(argv, tmp_path):
    """What the callers used to write by hand reads into a launch whose own command line
    gives the simulator the same configuration (and the same options outside it)."""
    key = tmp_path / "key.txt"
    key.write_text("0123456789abcdef" * 4 + "\n")
    argv = [a.format(key=key) for a in argv]
    launch = SimLaunch.from_args(argv)
    assert SimLaunch.from_args(launch.to_args()) == launch
    parser = build_parser()
    given, rewritten = parser.parse_args(argv), parser.parse_args(launch.to_args())
    assert config_from_args(rewritten) == config_from_args(given)
    for name in ("vehicles", "mission", "network", "report", "home_spread_m", "refuse_arm", "deny_mode"):
        assert getattr(rewritten, name) == getattr(given, name), name


def test_the_config_the_simulator_runs_has_the_launchs_values(tmp_path):
    key = tmp_path / "key.txt"
    key.write_text("correct horse battery staple\n")
    launch = dataclasses.replace(EVERYTHING, signing_key=key)
    cfg = launch.config()
    assert isinstance(cfg, SimConfig)
    expected = SimConfig(
        personality="px4",
        base_port=0,
        shared_port=0,
        pack_bytes=1400,
        out_base=15000,
        speedup=5.0,
        rate_hz=100.0,
        ready_after_s=0.5,
        seed=-3,
        up=LinkFaults(0.2, 20.0 * 1e-3, 10.0 * 1e-3),  # wall ms to s, as the CLI does
        down=LinkFaults(0.2, 35.5 * 1e-3, 10.0 * 1e-3),
        outages=list(EVERYTHING.outages),
        failures=list(EVERYTHING.failures),
        gps_noise_m=0.3,
        gps_glitches=list(EVERYTHING.gps_glitches),
        faults_from="first-setpoint",
        wind_m_s=(-5.657, 5.657),
        gust_std_m_s=2.0,
        gust_tau_s=4.0,
        gust_length_m=0.0,
        vehicle_model="ideal",
        vehicle_params={"tau_s": 0.4, "wander_std_m_s": 0.0},
        nav_params={"pos_noise_std_m": 0.01},
        signing_key=cfg.signing_key,
        require_signing=True,
    )
    assert cfg == expected and cfg.signing_key is not None and len(cfg.signing_key) == 32
    assert cfg == config_from_args(build_parser().parse_args(launch.to_args()))


def test_raw_options_are_read_into_the_same_typed_launch():
    base = SimLaunch(mission=Path("m.yaml"), base_port=0, speedup=5)
    got = base.with_args("--speedup", "2", "--outage", "2:1:3", "--loss", "0.1")
    assert got == dataclasses.replace(base, speedup=2.0, outages=(Outage(2, 1.0, 3.0),), loss=0.1)
    assert base.with_args() is base


@pytest.mark.parametrize(
    "args,option",
    [
        (["--speedup", "fast"], "--speedup"),
        (["--no-such-option"], "--no-such-option"),
        (["--outage", "2:5"], "--outage"),
    ],
)
def test_options_the_cli_rejects_raise_a_one_line_value_error(args, option):
    with pytest.raises(ValueError, match=option) as err:
        SimLaunch(vehicles=1).with_args(*args)
    assert "\n" not in str(err.value)


def test_the_tests_sim_builds_its_command_line_from_a_launch(tmp_path):
    launch = sim_launch(tmp_path / "m.yaml", tmp_path / "r.json", "--personality", "px4", speedup=4, model="ideal")
    assert launch == SimLaunch(
        mission=tmp_path / "m.yaml",
        base_port=0,
        speedup=4.0,
        vehicle_model="ideal",
        report=tmp_path / "r.json",
        personality="px4",
    )
    typed = sim_launch(tmp_path / "m.yaml", tmp_path / "r.json", outages=[Outage(2, 5.0, 15.0)])
    assert typed.outages == (Outage(2, 5.0, 15.0),) and "--outage" in typed.to_args()


def test_the_bundled_simulators_launch(tmp_path):
    vehicle = bundled_launch(tmp_path / "m.yaml", tmp_path / "r.json", speedup=5, extra_args=["--home-spread-m", "200"])
    assert vehicle == SimLaunch(
        mission=tmp_path / "m.yaml", base_port=0, speedup=5.0, report=tmp_path / "r.json", home_spread_m=200.0
    )
    network = bundled_launch(tmp_path / "m.yaml", tmp_path / "r.json", network="n1", shared_port=True)
    assert (network.shared_port, network.pack_bytes, network.network) == (0, NETWORK_PACK_BYTES, "n1")
    signed = bundled_launch(
        tmp_path / "m.yaml", tmp_path / "r.json", extra_args=["--signing-key", "k.txt", "--require-signing"]
    )
    assert signed.signing_key == Path("k.txt") and signed.require_signing


def test_bundled_options_the_cli_rejects_are_a_link_error_before_any_child_starts(tmp_path):
    with pytest.raises(LinkError, match="bundled simulator: sim-bridge: .*--speedup"):
        BundledSim(tmp_path / "m.yaml", tmp_path / "r.json", extra_args=["--speedup", "fast"])


def test_to_args_writes_numbers_exactly():
    launch = SimLaunch(vehicles=1, speedup=math.pi, latency_ms=(0.1, 1e-7))
    assert SimLaunch.from_args(launch.to_args()) == launch
    assert SimLaunch(vehicles=1, speedup=5).to_args() == ["--vehicles", "1", "--speedup", "5"]

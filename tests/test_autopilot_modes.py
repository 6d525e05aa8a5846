"""The mode tables the companion and the simulator share (mavlink_wire/autopilot_modes.py)."""

import pytest

from companion.live import autopilots
from companion.live.autopilots import Mode
from mavlink_wire.autopilot_modes import (
    ARDUCOPTER_MODES,
    PX4_MODES,
    arducopter_mode_name,
    px4_custom_mode,
    px4_main_sub,
    px4_mode_name,
)
from sim_bridge import personality


def test_px4_packing_round_trips_every_mode():
    for name, (main, sub) in PX4_MODES.items():
        packed = px4_custom_mode(main, sub)
        assert px4_main_sub(packed) == (main, sub) and px4_mode_name(*px4_main_sub(packed)) == name
    assert px4_custom_mode(4, 3) == 4 << 16 | 3 << 24  # AUTO.LOITER as PX4 heartbeats carry it


def test_names_of_unknown_numbers_are_none_and_only_auto_has_sub_modes():
    assert arducopter_mode_name(99) is None and px4_mode_name(42, 0) is None and px4_mode_name(4, 0) is None
    assert px4_mode_name(PX4_MODES["OFFBOARD"][0], 3) == "OFFBOARD"
    assert all(arducopter_mode_name(number) == name for name, number in ARDUCOPTER_MODES.items())


@pytest.mark.parametrize(
    ("companion", "simulated"), [(autopilots.ARDUPILOT, personality.ARDUPILOT), (autopilots.PX4, personality.PX4)]
)
@pytest.mark.parametrize("mode", list(Mode))
def test_the_simulator_enters_the_mode_the_companion_asks_for_and_reports_it_back(companion, simulated, mode):
    command = companion.set_mode(1, mode).fields  # DO_SET_MODE: param2 main mode, param3 sub mode
    entered = simulated.decode_mode(int(command["param2"]), int(command["param3"]))
    assert entered == companion.wanted_name(mode) and entered in simulated.modes
    assert companion.is_mode(simulated.encode_mode(entered), mode)  # the simulator's heartbeat, read back


@pytest.mark.parametrize(
    ("companion", "simulated", "param"),
    [(autopilots.ARDUPILOT, personality.ARDUPILOT, "GUID_TIMEOUT"), (autopilots.PX4, personality.PX4, "COM_OF_LOSS_T")],
)
def test_the_companion_reckons_with_the_setpoint_time_out_the_simulator_defaults_to(companion, simulated, param):
    assert companion.setpoint_timeout_s == simulated.params[param].default

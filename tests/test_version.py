"""``companion --version`` and ``sim-bridge --version`` print the installed distribution's version."""

from importlib import metadata

import pytest

from companion import cli as companion_cli
from sim_bridge import cli as sim_cli


@pytest.mark.parametrize(("main", "prog"), [(companion_cli.main, "companion"), (sim_cli.main, "sim-bridge")])
def test_version_prints_the_installed_version_and_exits_0(main, prog, capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])  # before any required option is checked
    assert info.value.code == 0
    assert capsys.readouterr().out == f"{prog} {metadata.version('formation-companion')}\n"

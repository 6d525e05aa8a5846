"""events.log takes the standard logging module's records and Python warnings while the run's log is open."""

import logging
import re
import subprocess
import sys
import textwrap

from companion.live.events import EventLog

SCRIPT = textwrap.dedent("""
    import logging, sys, warnings
    from companion.live.events import EventLog

    events = EventLog(sys.argv[1], lambda: 12.5, capture_logging=True)
    events.phase = "formation"
    logging.getLogger("pymavlink.dialects.v20.ardupilotmega").warning("bad %s", "stream")
    logging.getLogger("pymavlink.dialects.v20.ardupilotmega").info("sig mismatch")  # per packet: below the level
    warnings.warn("a library's warning", RuntimeWarning)
    events.close()
    logging.getLogger("after").warning("after close")  # Python's own last resort again: stderr
""")


def test_library_records_and_warnings_go_to_events_log_not_the_terminal(tmp_path):
    path = tmp_path / "events.log"
    done = subprocess.run([sys.executable, "-c", SCRIPT, str(path)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    lines = path.read_text(encoding="utf-8").splitlines()
    assert len(lines) == 2, lines
    assert re.fullmatch(
        r"\S+Z t=\s+12\.500s \[formation\] pymavlink\.dialects\.v20\.ardupilotmega: bad stream", lines[0]
    )
    assert "[formation] py.warnings: " in lines[1] and "RuntimeWarning: a library's warning" in lines[1]
    assert done.stderr == "after close\n" and done.stdout == ""


def test_closing_the_log_takes_its_handler_off_the_root_logger():
    before = list(logging.getLogger().handlers)
    events = EventLog(None, capture_logging=True)
    assert len(logging.getLogger().handlers) == len(before) + 1
    events.close()
    assert logging.getLogger().handlers == before
    assert EventLog(None).close() is None and logging.getLogger().handlers == before  # no capture unless asked

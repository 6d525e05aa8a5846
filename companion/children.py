"""The companion's child processes (the bundled simulators, the control law's compile) end
with it: :func:`die_with_parent`."""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable


def die_with_parent(parent_pid: int) -> Callable[[], None] | None:
    """A preexec_fn asking Linux to SIGTERM the child when its parent dies (elsewhere None).
    Linux sends it when the thread that started the child ends: start it from the main thread."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes

        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None

    def preexec() -> None:
        prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG
        if os.getppid() != parent_pid:  # the parent died before prctl
            os.kill(os.getpid(), signal.SIGTERM)

    return preexec

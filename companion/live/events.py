"""events.log: one line per event (UTC wall time, mission time, phase, text), flushed per line."""

from __future__ import annotations

import datetime as _dt
import os
from typing import Callable, Iterable, TextIO

LISTED = 12  # names a log line lists before it counts the rest


class EventLog:
    """Append-only event log; ``echo`` (e.g. the status display) also gets each line."""

    def __init__(self, path: str | os.PathLike | None, mission_time: Callable[[], float] = lambda: 0.0,
                 echo: Callable[[str], None] | None = None) -> None:
        self._fh: TextIO | None = open(path, "w", encoding="utf-8") if path is not None else None
        self.mission_time = mission_time
        self.echo = echo
        self.phase = "start"
        self.lines: list[str] = []

    def log(self, text: str) -> None:
        stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"
        line = f"{stamp} t={self.mission_time():9.3f}s [{self.phase}] {text}"
        self.lines.append(line)
        if len(self.lines) > 2000:
            del self.lines[:1000]
        if self._fh is not None:
            self._fh.write(line + "\n")
            self._fh.flush()
        if self.echo is not None:
            self.echo(f"[{self.phase}] {text}")

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def short_list(items: Iterable[str], limit: int = LISTED) -> str:
    """"a, b, c" for a few items; the first ``limit`` and "and K more" for a fleet."""
    items = list(items)
    if len(items) <= limit:
        return ", ".join(items)
    return ", ".join(items[:limit]) + f" and {len(items) - limit} more"

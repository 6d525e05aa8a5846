"""trajectory.csv written while flying, so a hard crash (SIGKILL, power loss) leaves the
flight so far on disk. Rows are in the format of ``companion.rundir.write_trajectory``
(the same function formats them; the final save does not write the file again); the
file is opened at the first sample and written at least every ``flush_s`` wall seconds,
whole samples only: the rows are held in memory and go out in one write of the unbuffered
file, so a kill between two writes never leaves a row cut short (a buffered text file
writes out whenever its buffer fills, mid-row)."""

from __future__ import annotations

import os
import time
from typing import BinaryIO

import numpy as np

from companion.rundir import CSV_COLUMNS, TrajectoryRecorder, csv_formats, csv_rows


class TrajectoryStream:
    """Appends one sample (every vehicle's row) per control tick to ``path``."""

    def __init__(self, path: str | os.PathLike, recorder: TrajectoryRecorder, flush_s: float = 1.0) -> None:
        self.path, self.flush_s = path, flush_s
        self._formats = csv_formats(recorder.names, recorder.groups, recorder.roles)
        self._fh: BinaryIO | None = None
        self._pending: list[str] = []
        self._last_flush = time.monotonic()
        self._closed = False

    def add(self, t_s: float, pos_m: np.ndarray, vel_m_s: np.ndarray, cmd_vel_m_s: np.ndarray) -> None:
        if self._closed:
            return
        if self._fh is None:
            self._fh = open(self.path, "wb", buffering=0)
            self._pending.append(",".join(CSV_COLUMNS) + "\n")
        self._pending.append(csv_rows(t_s, self._formats, pos_m, vel_m_s, cmd_vel_m_s))
        self.flush_if_due()

    def _write(self) -> None:
        if self._fh is not None and self._pending:
            data = "".join(self._pending).encode("utf-8")
            self._pending = []
            view = memoryview(data)
            while view:  # a regular file takes it whole; a short write (a full disk) is finished or raises
                n = self._fh.write(view)
                if not n:
                    raise OSError(f"{self.path}: nothing written")
                view = view[n:]

    def flush_if_due(self) -> None:
        now = time.monotonic()
        if self._fh is not None and now - self._last_flush >= self.flush_s:
            self._write()
            self._last_flush = now

    def close(self) -> None:
        self._closed = True
        if self._fh is not None:
            self._write()
            self._fh.close()
            self._fh = None

"""The samples of one run, as the run directory (companion.rundir) stores them and the
figures (companion.figures) draw them; a module of its own so that neither of the two
imports the other for it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Trajectory:
    """Samples of a run: t_s (T,) seconds from the start; pos_m, vel_m_s, cmd_vel_m_s
    (T, N, 3) ENU; names, groups (group name of each vehicle), roles ("leader"/"follower")."""

    t_s: np.ndarray
    pos_m: np.ndarray
    vel_m_s: np.ndarray
    cmd_vel_m_s: np.ndarray
    names: tuple[str, ...]
    groups: tuple[str, ...]
    roles: tuple[str, ...]

    @property
    def n(self) -> int:
        return len(self.names)

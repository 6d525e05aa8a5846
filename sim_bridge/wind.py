"""Wind: a mean air velocity plus a seeded Gauss-Markov gust per vehicle (pure numpy).

Each vehicle's gust is independent, per axis, with the horizontal std given and half of it
vertically (near the ground vertical turbulence is about half the horizontal, as in the
Dryden model's low-altitude intensities). The air velocity acts on each airframe through
its drag (:mod:`sim_bridge.response`); the loops reject it the way each autopilot does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_bridge.navigation import gauss_markov_step

VERTICAL_GUST_RATIO = 0.5


@dataclass(frozen=True)
class WindParams:
    """mean_enu_m_s: mean wind (m/s, ENU; None: still air); gust_std_m_s: horizontal gust std per axis (m/s);
    gust_tau_s: gust correlation time (s)."""

    mean_enu_m_s: tuple[float, float, float] | None = None
    gust_std_m_s: float = 0.0
    gust_tau_s: float = 3.0

    def __post_init__(self) -> None:
        if not self.gust_std_m_s >= 0:
            raise ValueError(f"--gust-std-m-s: must be >= 0, got {self.gust_std_m_s}")
        if not self.gust_tau_s > 0:
            raise ValueError(f"--gust-tau-s: must be > 0, got {self.gust_tau_s}")

    @property
    def still(self) -> bool:
        return self.mean_enu_m_s is None and self.gust_std_m_s == 0

    def gust_std(self) -> np.ndarray:
        return self.gust_std_m_s * np.array([1.0, 1.0, VERTICAL_GUST_RATIO])


def initial_gust(w: WindParams, n: int, rng: np.random.Generator) -> np.ndarray:
    """(N, 3) gusts drawn from their stationary distribution."""
    return w.gust_std() * rng.standard_normal((n, 3)) if w.gust_std_m_s else np.zeros((n, 3))


def gust_step(w: WindParams, gust: np.ndarray, dt_s: float, rng: np.random.Generator) -> np.ndarray:
    return gauss_markov_step(gust, w.gust_std(), w.gust_tau_s, dt_s, rng) if w.gust_std_m_s else gust


def air_velocity(w: WindParams, gust: np.ndarray) -> np.ndarray | None:
    """(N, 3) air velocity, or None in still air."""
    if w.still:
        return None
    mean = np.zeros(3) if w.mean_enu_m_s is None else np.asarray(w.mean_enu_m_s, dtype=float)
    return mean + gust

"""Wind: a mean air velocity plus a seeded gust field, correlated in time and in space (pure numpy).

In time each gust is a first-order Gauss-Markov process (correlation time ``gust_tau_s``).
In space, gusts at two points a horizontal distance r apart are correlated by exp(-r / L),
the exponential correlation of the Dryden model, L = ``gust_length_m``: vehicles a few metres
apart feel nearly the same gust, vehicles far apart independent ones. The field is a sum of
``MODES`` random Fourier modes (wavevectors drawn from the 2-D spectrum of exp(-r / L)), each
with Gauss-Markov cosine and sine amplitudes, so its variance is the given one at every point
and its correlation is exp(-r / L) on average over draws. L = 0 gives every vehicle its own,
independent gust (the worst case for the vehicles' relative motion).

Horizontal std per axis as given, half of it vertically (near the ground vertical turbulence
is about half the horizontal, as in the Dryden model's low-altitude intensities); one length
for all axes (Dryden's vertical scale, the height, is shorter: a simplification). The air
velocity acts on each airframe through its drag (:mod:`sim_bridge.response`); the loops reject
it the way each autopilot does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_bridge.navigation import gauss_markov_step

VERTICAL_GUST_RATIO = 0.5
MODES = 64
# Dryden's longitudinal scale at low altitude (MIL-HDBK-1797: L_u = h / (0.177 + 0.000823 h)^1.2, h in ft)
# is 37 m at 5 m above ground, 67 m at 10 m, 116 m at 20 m. The default is below it at every height the
# missions fly (a shorter scale decorrelates neighbours more: the conservative side).
GUST_LENGTH_M = 30.0


@dataclass(frozen=True)
class WindParams:
    """mean_enu_m_s: mean wind (m/s, ENU; None: still air); gust_std_m_s: horizontal gust std per axis (m/s);
    gust_tau_s: gust correlation time (s); gust_length_m: gust correlation length (m; 0: independent per vehicle)."""

    mean_enu_m_s: tuple[float, float, float] | None = None
    gust_std_m_s: float = 0.0
    gust_tau_s: float = 3.0
    gust_length_m: float = GUST_LENGTH_M

    def __post_init__(self) -> None:
        if not self.gust_std_m_s >= 0:
            raise ValueError(f"--gust-std-m-s: must be >= 0, got {self.gust_std_m_s}")
        if not self.gust_tau_s > 0:
            raise ValueError(f"--gust-tau-s: must be > 0, got {self.gust_tau_s}")
        if not self.gust_length_m >= 0:
            raise ValueError(f"--gust-length-m: must be >= 0, got {self.gust_length_m}")

    @property
    def still(self) -> bool:
        return self.mean_enu_m_s is None and self.gust_std_m_s == 0

    def gust_std(self) -> np.ndarray:
        return self.gust_std_m_s * np.array([1.0, 1.0, VERTICAL_GUST_RATIO])


@dataclass(frozen=True)
class Gusts:
    """The gust field's state: wavevectors_1_m (M, 2) of its Fourier modes (None: one independent gust per
    vehicle) and amplitudes_m_s (F, 3), the cosine then the sine amplitude of each mode (F = 2 M), or each
    vehicle's own gust (F = N)."""

    wavevectors_1_m: np.ndarray | None
    amplitudes_m_s: np.ndarray

    def amplitude_std(self, w: WindParams) -> np.ndarray:
        modes = 1 if self.wavevectors_1_m is None else len(self.wavevectors_1_m)
        return w.gust_std() / np.sqrt(modes)

    def at(self, pos_enu_m: np.ndarray) -> np.ndarray:
        """(N, 3) gusts at the vehicles' (N, 3) positions."""
        if self.wavevectors_1_m is None:
            return self.amplitudes_m_s
        phase = np.asarray(pos_enu_m)[:, :2] @ self.wavevectors_1_m.T
        return np.hstack([np.cos(phase), np.sin(phase)]) @ self.amplitudes_m_s


def wavevectors(length_m: float, modes: int, rng: np.random.Generator) -> np.ndarray:
    """(modes, 2) wavevectors drawn from the 2-D spectrum of exp(-r / L): uniform directions, radial
    density L^2 k (1 + L^2 k^2)^(-3/2), i.e. k = sqrt((1 - u)^-2 - 1) / L for u uniform on [0, 1)."""
    u = rng.random(modes)
    k = np.sqrt((1.0 - u) ** -2 - 1.0) / length_m
    angle = rng.uniform(0.0, 2.0 * np.pi, modes)
    return k[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])


def initial_gusts(w: WindParams, n: int, rng: np.random.Generator) -> Gusts:
    """The field for n vehicles, its amplitudes drawn from their stationary distribution."""
    k = wavevectors(w.gust_length_m, MODES, rng) if w.gust_std_m_s and w.gust_length_m > 0 else None
    gusts = Gusts(k, np.zeros((n if k is None else 2 * len(k), 3)))
    if not w.gust_std_m_s:
        return gusts
    return Gusts(k, gusts.amplitude_std(w) * rng.standard_normal(gusts.amplitudes_m_s.shape))


def gusts_step(w: WindParams, gusts: Gusts, dt_s: float, rng: np.random.Generator) -> Gusts:
    if not w.gust_std_m_s:
        return gusts
    amplitudes = gauss_markov_step(gusts.amplitudes_m_s, gusts.amplitude_std(w), w.gust_tau_s, dt_s, rng)
    return Gusts(gusts.wavevectors_1_m, amplitudes)


def air_velocity(w: WindParams, gusts: Gusts, pos_enu_m: np.ndarray) -> np.ndarray | None:
    """(N, 3) air velocity at the vehicles' positions, or None in still air."""
    if w.still:
        return None
    mean = np.zeros(3) if w.mean_enu_m_s is None else np.asarray(w.mean_enu_m_s, dtype=float)
    return mean + gusts.at(pos_enu_m)


def parse_wind(text: str | None) -> tuple[float, float] | None:
    """Parse ``E,N`` (--wind-m-s: the mean wind, m/s east and north); None when not given."""
    if not text:
        return None
    try:
        east, north = (float(x) for x in text.split(","))
    except ValueError:
        raise ValueError(f"--wind-m-s: expected E,N, got {text!r}") from None
    return east, north

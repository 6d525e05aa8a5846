"""A fleet's flight physics and estimator in one object: the simulator's and an offline run's vehicles.

:class:`FleetModel` ties the pure parts together: a velocity-loop model
(:mod:`sim_bridge.response`: ``ideal``, ``ardupilot`` or ``px4``), what the estimator
reports (:mod:`sim_bridge.navigation`), wind with gusts (:mod:`sim_bridge.wind`) and the
per-vehicle wander, each with its own seeded random stream. Times are the vehicle's
seconds (see ``nav.clock_rate`` for the PX4 clock). Importable without sockets or pymavlink::

    import numpy as np
    from formation.vehicle_model import VehicleLimits
    from sim_bridge.fleet_model import FleetModel

    pos = np.array([[0.0, 0.0, 10.0], [5.0, 0.0, 10.0]])
    fleet = FleetModel("px4", pos, np.zeros((2, 3)), VehicleLimits(), seed=1,
                       vehicle_params={"dead_time_s": 0.1}, nav_params={"pos_err_std_xy_m": 1.0})
    for _ in range(100):                              # 2 s at 50 Hz
        fleet.step(np.array([[1.0, 0, 0]] * 2), np.zeros((2, 3)), 0.02)
    fleet.pos_enu_m, fleet.vel_enu_m_s                # the truth
    fleet.reported_pos_enu_m, fleet.reported_vel_enu_m_s  # what the autopilot would send
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, replace

import numpy as np

from formation.vehicle_model import VehicleLimits
from sim_bridge import navigation as nav
from sim_bridge import response as resp
from sim_bridge import wind as wnd

MODELS = ("ideal", "ardupilot", "px4")


class FleetModel:
    """N vehicles of one model: true state, reported state, and the disturbances acting on them.

    model: "ideal", "ardupilot" or "px4"; limits: the mission's, flown by the ideal model only (the autopilot
    models apply their own, see response.py); vehicle_params / nav_params: overrides by field name (ValueError
    naming the field); wind: mean and gusts; dt_s: the step the PX4 dead time and the report latency are sized for.
    """

    def __init__(
        self,
        model: str,
        pos_enu_m: np.ndarray,
        vel_enu_m_s: np.ndarray,
        limits: VehicleLimits = VehicleLimits(),
        seed: int = 0,
        vehicle_params: Mapping[str, float] | None = None,
        nav_params: Mapping[str, float] | None = None,
        wind: wnd.WindParams = wnd.WindParams(),
        dt_s: float = 0.02,
    ) -> None:
        if model not in MODELS:
            raise ValueError(f"vehicle model: expected one of {', '.join(MODELS)}, got {model!r}")
        self.model = model
        base = resp.IdealParams(limits) if model == "ideal" else resp.DEFAULTS[model]
        self.params = resp.with_overrides(base, dict(vehicle_params or {}))
        self.nav = nav.with_nav_overrides(nav.NAV_DEFAULTS[model], dict(nav_params or {}))
        self.wind = wind
        self.wind_on = True  # False: still air (the wind and gusts held back until the fault clock starts)
        self._rng_nav, self._rng_wind, self._rng_wander = (
            np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3)
        )
        self.state = resp.initial_state(self.params, pos_enu_m, vel_enu_m_s, dt_s)
        n = self.state.pos_enu_m.shape[0]
        self.n = n
        self.nav_state = nav.initial_nav_state(
            self.nav, self.state.pos_enu_m, self.state.vel_enu_m_s, dt_s, self._rng_nav
        )
        self.gusts = wnd.initial_gusts(wind, n, self._rng_wind)
        self._wander_std, self._wander_tau = self._wander_spec()
        self.wander_enu_m_s = (
            self._wander_std * self._rng_wander.standard_normal((n, 3)) if self._wander_std.any() else np.zeros((n, 3))
        )

    def _wander_spec(self) -> tuple[np.ndarray, np.ndarray]:
        p = self.params
        if isinstance(p, resp.Px4Params):
            return (
                np.array([p.wander_std_m_s, p.wander_std_m_s, p.wander_z_std_m_s]),
                np.array([p.wander_tau_s, p.wander_tau_s, p.wander_z_tau_s]),
            )
        if isinstance(p, resp.ArduPilotParams):
            return np.full(3, p.wander_std_m_s), np.full(3, p.wander_tau_s)
        return np.zeros(3), np.ones(3)

    # ------------------------------------------------------------------ the truth
    @property
    def pos_enu_m(self) -> np.ndarray:
        """True positions (N, 3); writable in place (ground contact, tests)."""
        return self.state.pos_enu_m

    @pos_enu_m.setter
    def pos_enu_m(self, value: np.ndarray) -> None:
        self.state = replace(self.state, pos_enu_m=np.array(value, dtype=float).reshape(self.n, 3))

    @property
    def vel_enu_m_s(self) -> np.ndarray:
        """True velocities (N, 3); writable in place."""
        return self.state.vel_enu_m_s

    @vel_enu_m_s.setter
    def vel_enu_m_s(self, value: np.ndarray) -> None:
        self.state = replace(self.state, vel_enu_m_s=np.array(value, dtype=float).reshape(self.n, 3))

    @property
    def acc_enu_m_s2(self) -> np.ndarray:
        return self.state.acc_enu_m_s2

    # ------------------------------------------------------------------ what the estimator reports
    def reported(self) -> tuple[np.ndarray, np.ndarray]:
        """(position, velocity) (N, 3) ENU as the estimator reports them now (its latency included)."""
        return nav.reported(self.nav_state, self.state.pos_enu_m, self.state.vel_enu_m_s)

    def horizontal_accuracy_m(self, extra_noise_std_m: float = 0.0) -> float:
        """The horizontal accuracy every vehicle reports (navigation.horizontal_accuracy_m)."""
        return nav.horizontal_accuracy_m(self.nav, extra_noise_std_m)

    @property
    def reported_pos_enu_m(self) -> np.ndarray:
        return self.reported()[0]

    @property
    def reported_vel_enu_m_s(self) -> np.ndarray:
        return self.reported()[1]

    @property
    def estimated_pos_enu_m(self) -> np.ndarray:
        """(N, 3) the autopilot's own position estimate now: truth plus the slow drift, without the white noise
        and the report latency (its controller filters those); a fresh array."""
        return self.state.pos_enu_m + self.nav_state.pos_err_enu_m

    @property
    def home_alt_offset_m(self) -> np.ndarray:
        """(N,) how far the autopilot's HOME altitude is off the true home (PX4's moving home)."""
        return self.nav_state.home_alt_offset_m

    # ------------------------------------------------------------------ time
    def step(
        self,
        vel_cmd_enu_m_s: np.ndarray,
        acc_ff_enu_m_s2: np.ndarray,
        dt_s: float,
        home_moving: np.ndarray | None = None,
        position_control: np.ndarray | None = None,
    ) -> None:
        """Advance by dt_s (vehicle seconds) under (N, 3) commands.

        home_moving: see navigation.nav_step; position_control: (N,) vehicles in a position-controlled mode
        (PX4 then holds position; ArduPilot always does; None: none, as under offboard velocity control).
        """
        self.gusts = wnd.gusts_step(self.wind, self.gusts, dt_s, self._rng_wind)
        if self._wander_std.any():
            self.wander_enu_m_s = nav.gauss_markov_step(
                self.wander_enu_m_s, self._wander_std, self._wander_tau, dt_s, self._rng_wander
            )
        air = wnd.air_velocity(self.wind, self.gusts, self.state.pos_enu_m) if self.wind_on else None  # None: still
        dist = resp.Disturbance(air, self.wander_enu_m_s if self._wander_std.any() else None)
        self.state = resp.step(self.params, self.state, vel_cmd_enu_m_s, acc_ff_enu_m_s2, dt_s, dist, position_control)
        self.nav_state = nav.nav_step(
            self.nav, self.nav_state, self.state.pos_enu_m, self.state.vel_enu_m_s, dt_s, self._rng_nav, home_moving
        )

    def reset(self, mask: np.ndarray, keep_integrator: bool = True) -> None:
        """Re-initialise the loops of the vehicles in ``mask`` on their true state (mode switch, ground)."""
        self.state = resp.reset(self.params, self.state, mask, keep_integrator)

    def describe(self) -> dict:
        """The model and every parameter, for the simulator's report."""
        params = {k: v for k, v in asdict(self.params).items() if isinstance(v, float)}
        if isinstance(self.params, resp.IdealParams):
            params = asdict(self.params.limits)
        return {
            "vehicle_model": self.model,
            "vehicle_params": params,
            "nav_params": asdict(self.nav),
            "wind": {
                "mean_enu_m_s": self.wind.mean_enu_m_s,
                "gust_std_m_s": self.wind.gust_std_m_s,
                "gust_tau_s": self.wind.gust_tau_s,
                "gust_length_m": self.wind.gust_length_m,
            },
        }

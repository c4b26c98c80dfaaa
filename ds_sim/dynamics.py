"""3-DOF point-mass glider in a horizontal wind field, batched over episodes.

State s = [u, theta, psi, x, y, z] as an array of shape (6, B): airspeed u (m/s), air-relative
flight-path angle theta (rad, positive climbing), heading psi (rad, from +x counter-clockwise),
Earth-fixed position x, y, z (m, z up). Controls: bank angle phi (rad) and lift coefficient C_L.

Equations of motion (reference card, any horizontal wind W = (W_x, W_y, 0)):

    udot     = -D/m - g sin(theta) - cos(theta) (Wdot_x cos(psi) + Wdot_y sin(psi))
    thetadot = [L cos(phi)/m - g cos(theta) + sin(theta) (Wdot_x cos(psi) + Wdot_y sin(psi))] / u
    psidot   = [L sin(phi)/m + (Wdot_x sin(psi) - Wdot_y cos(psi))] / (u cos(theta))
    xdot = u cos(theta) cos(psi) + W_x,  ydot = u cos(theta) sin(psi) + W_y,  zdot = u sin(theta)

with L = rho S u^2 C_L / 2, D = rho S u^2 (C_D0 + K C_L^2) / 2 and Wdot the wind rate felt along
the ground track. Integrated by explicit Euler at t_sim, float64.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ds_sim.config import GliderParams
from ds_sim.wind import WindField, WindParams, WindSample

STATE_NAMES = ("u", "theta", "psi", "x", "y", "z")


@dataclass
class AeroControls:
    """Per-episode specific forces per unit u^2 (1/m) for held controls, shape (B,).

    ``lift_vertical`` = rho S C_L cos(phi) / (2 m), ``lift_side`` = rho S C_L sin(phi) / (2 m),
    ``drag`` = rho S C_D / (2 m), so that L cos(phi)/m = lift_vertical u^2, and so on.
    """

    lift_vertical: np.ndarray
    lift_side: np.ndarray
    drag: np.ndarray

    @classmethod
    def from_controls(cls, bank: np.ndarray, lift_coefficient: np.ndarray, glider: GliderParams) -> "AeroControls":
        k = 0.5 * glider.air_density * glider.wing_area / glider.mass
        kl = k * lift_coefficient
        drag = k * (glider.cd0 + glider.induced_drag_k * lift_coefficient * lift_coefficient)
        return cls(kl * np.cos(bank), kl * np.sin(bank), drag)


@dataclass
class Kinematics:
    """Trigonometry, ground velocity (m/s, Earth frame) and felt wind rate (m/s^2) of a state in
    a sampled wind, shared by the equations of motion, the reward and the observations."""

    cos_theta: np.ndarray
    sin_theta: np.ndarray
    cos_psi: np.ndarray
    sin_psi: np.ndarray
    u_horizontal: np.ndarray  # u cos(theta)
    vx: np.ndarray
    vy: np.ndarray
    vz: np.ndarray
    along: np.ndarray  # Wdot_x cos(psi) + Wdot_y sin(psi)
    across: np.ndarray  # Wdot_x sin(psi) - Wdot_y cos(psi)

    def assign(self, index: np.ndarray, other: "Kinematics") -> None:
        """Overwrite the episodes at ``index`` with those of ``other``."""
        for name in self.__dataclass_fields__:
            getattr(self, name)[index] = getattr(other, name)

    def take(self, index: np.ndarray) -> "Kinematics":
        return Kinematics(*(getattr(self, name)[index] for name in self.__dataclass_fields__))

    @classmethod
    def of(cls, state: np.ndarray, wind: WindSample) -> "Kinematics":
        u, theta, psi = state[0], state[1], state[2]
        cos_theta, sin_theta = np.cos(theta), np.sin(theta)
        cos_psi, sin_psi = np.cos(psi), np.sin(psi)
        u_horizontal, vx, vy, vz = ground_velocity(u, cos_theta, sin_theta, cos_psi, sin_psi, wind.wx, wind.wy)
        rate_x, rate_y = wind.felt_rate(vx, vy, vz)
        along, across = felt_rate_components(rate_x, rate_y, cos_psi, sin_psi)
        return cls(cos_theta, sin_theta, cos_psi, sin_psi, u_horizontal, vx, vy, vz, along, across)


# Elementwise pieces of the equations of motion. Each takes floats or arrays alike, so that the
# numpy path and the compiled kernel (ds_sim.kernel) evaluate the same source.

def ground_velocity(u, cos_theta, sin_theta, cos_psi, sin_psi, wx, wy):
    """(u cos(theta), xdot, ydot, zdot) in m/s, Earth frame: air-relative velocity plus wind."""
    u_horizontal = u * cos_theta
    return u_horizontal, u_horizontal * cos_psi + wx, u_horizontal * sin_psi + wy, u * sin_theta


def felt_rate_components(rate_x, rate_y, cos_psi, sin_psi):
    """The felt wind rate Wdot (m/s^2) along and across the heading:
    (Wdot_x cos(psi) + Wdot_y sin(psi), Wdot_x sin(psi) - Wdot_y cos(psi))."""
    return rate_x * cos_psi + rate_y * sin_psi, rate_x * sin_psi - rate_y * cos_psi


def flight_path_rates(u, cos_theta, sin_theta, u_horizontal, along, across, lift_vertical, lift_side, drag, gravity):
    """(udot m/s^2, thetadot rad/s, psidot rad/s) of the module docstring's equations, with the
    specific forces per u^2 of :class:`AeroControls`."""
    u2 = u * u
    udot = -drag * u2 - gravity * sin_theta - cos_theta * along
    thetadot = (lift_vertical * u2 - gravity * cos_theta + sin_theta * along) / u
    psidot = (lift_side * u2 + across) / u_horizontal
    return udot, thetadot, psidot


def state_derivative(
    state: np.ndarray, controls: AeroControls, wind: WindSample, gravity: float, kin: Kinematics | None = None
) -> np.ndarray:
    """ds/dt of shape (6, B) for the state, held controls and the wind sampled at the state
    (``kin`` may pass :class:`Kinematics` already computed for this state and wind)."""
    k = Kinematics.of(state, wind) if kin is None else kin
    derivative = np.empty_like(state)
    derivative[0], derivative[1], derivative[2] = flight_path_rates(
        state[0], k.cos_theta, k.sin_theta, k.u_horizontal, k.along, k.across,
        controls.lift_vertical, controls.lift_side, controls.drag, gravity)
    derivative[3] = k.vx
    derivative[4] = k.vy
    derivative[5] = k.vz
    return derivative


def euler_step(
    state: np.ndarray,
    controls: AeroControls,
    wind_field: WindField,
    wind_params: WindParams,
    gravity: float,
    dt: float,
    wind: WindSample | None = None,
    kin: Kinematics | None = None,
) -> np.ndarray:
    """One explicit Euler step of length ``dt`` (s): the new state. ``wind`` (and ``kin``) may
    pass what is already known at ``state``."""
    if wind is None:
        wind = wind_field.sample(wind_params, state[3], state[4], state[5])
    new_state = state_derivative(state, controls, wind, gravity, kin)
    new_state *= dt
    new_state += state
    return new_state


def energy(state: np.ndarray, glider: GliderParams) -> np.ndarray:
    """Air-relative total energy e = m u^2 / 2 + m g z in J."""
    return glider.mass * (0.5 * state[0] ** 2 + glider.gravity * state[5])


def kinetic_energy(u: np.ndarray, glider: GliderParams) -> np.ndarray:
    """e_k = m u^2 / 2 in J for airspeed u (m/s)."""
    return 0.5 * glider.mass * u**2


def potential_energy(z: np.ndarray, glider: GliderParams) -> np.ndarray:
    """e_p = m g z in J for altitude z (m)."""
    return glider.mass * glider.gravity * z


def drag_power(u: np.ndarray, lift_coefficient: np.ndarray, glider: GliderParams) -> np.ndarray:
    """Power lost to drag D u = rho S u^3 (C_D0 + K C_L^2) / 2 in W."""
    k = 0.5 * glider.air_density * glider.wing_area
    return k * u**3 * (glider.cd0 + glider.induced_drag_k * lift_coefficient**2)


def ground_speed(u: np.ndarray, theta: np.ndarray, psi: np.ndarray, wx: np.ndarray, wy: np.ndarray) -> np.ndarray:
    """Horizontal ground speed |(xdot, ydot)| in m/s: airspeed (u m/s, theta and psi rad) plus
    the wind (wx, wy m/s, Earth frame)."""
    u_h = u * np.cos(theta)
    return np.hypot(u_h * np.cos(psi) + wx, u_h * np.sin(psi) + wy)


def harvest_rate(kin: Kinematics, glider: GliderParams) -> np.ndarray:
    """Energy harvest from the wind, -m u cos(theta) (Wdot_x cos psi + Wdot_y sin psi), in W.

    In the uniform logistic layer this is -(1/2) m u^2 sigma sin(2 theta) cos(psi - psi_w):
    positive climbing into the wind or descending with it.
    """
    return -glider.mass * kin.u_horizontal * kin.along


def load_factor(state: np.ndarray, lift_coefficient: np.ndarray, glider: GliderParams) -> np.ndarray:
    """n = L / (m g) = (u / v_c)^2 C_L (dimensionless)."""
    return (state[0] / glider.v_c) ** 2 * lift_coefficient

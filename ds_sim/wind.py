"""Wind fields behind one small interface: the wind vector and its spatial gradient at a batch
of points.

Frame: Earth-fixed (geocentric), x and y horizontal, z up, metres. The wind is horizontal,
W = (W_x, W_y, 0) in m/s. Each field is evaluated for a batch of episodes at once; its
per-episode parameters are a :class:`WindParams` of arrays of shape (B,).

The rate of change of wind felt by the bird is Wdot = dW/dx xdot + dW/dy ydot + dW/dz zdot; a
field that is uniform in x and y leaves ``dx`` and ``dy`` as ``None`` so the dynamics skip
them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ds_sim.config import EnvConfig, WindModulation


@dataclass
class WindParams:
    """Per-episode wind parameters, arrays of shape (B,).

    ``w_ref`` m/s (wind above the layer), ``delta`` m (thickness), ``z0`` m (centre height),
    ``psi_w`` rad (direction the wind blows towards, from +x counter-clockwise).
    """

    w_ref: np.ndarray
    delta: np.ndarray
    z0: np.ndarray
    psi_w: np.ndarray

    def __post_init__(self) -> None:
        self.cos_psi_w = np.cos(self.psi_w)
        self.sin_psi_w = np.sin(self.psi_w)

    def assign(self, index: np.ndarray, other: "WindParams") -> None:
        """Overwrite the episodes at ``index`` with those of ``other``."""
        for name in ("w_ref", "delta", "z0", "psi_w", "cos_psi_w", "sin_psi_w"):
            getattr(self, name)[index] = getattr(other, name)

    def take(self, index: np.ndarray | int) -> "WindParams":
        idx = np.atleast_1d(index)
        return WindParams(self.w_ref[idx], self.delta[idx], self.z0[idx], self.psi_w[idx])


@dataclass
class WindSample:
    """Wind at a batch of points: vector (m/s) and Jacobian columns d(W_x, W_y)/d(x, y, z) (1/s).

    ``dx`` and ``dy`` are ``None`` where the field does not vary horizontally.
    """

    wx: np.ndarray
    wy: np.ndarray
    dz_x: np.ndarray
    dz_y: np.ndarray
    dx_x: np.ndarray | None = None
    dx_y: np.ndarray | None = None
    dy_x: np.ndarray | None = None
    dy_y: np.ndarray | None = None

    def assign(self, index: np.ndarray, other: "WindSample") -> None:
        """Overwrite the points at ``index`` with those of ``other`` (same field kind)."""
        for name, column in vars(self).items():
            if column is not None:
                column[index] = getattr(other, name)

    def take(self, index: np.ndarray) -> "WindSample":
        """The points at ``index``."""
        return WindSample(**{name: None if column is None else column[index] for name, column in vars(self).items()})

    @property
    def shear(self) -> np.ndarray:
        """Vertical shear sigma = |dW/dz| in 1/s."""
        return np.sqrt(self.dz_x * self.dz_x + self.dz_y * self.dz_y)

    def felt_rate(self, vx: np.ndarray, vy: np.ndarray, vz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Wdot (m/s^2) for a bird moving at ground velocity (vx, vy, vz)."""
        rate_x = self.dz_x * vz
        rate_y = self.dz_y * vz
        if self.dx_x is not None:
            rate_x = rate_x + self.dx_x * vx + self.dy_x * vy
            rate_y = rate_y + self.dx_y * vx + self.dy_y * vy
        return rate_x, rate_y


class WindField:
    """Interface: ``sample(params, x, y, z) -> WindSample`` for arrays of shape (B,)."""

    def sample(self, params: WindParams, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> WindSample:
        raise NotImplementedError

    def _along_direction(self, params: WindParams, speed: np.ndarray, gradient: np.ndarray) -> WindSample:
        c, s = params.cos_psi_w, params.sin_psi_w
        return WindSample(speed * c, speed * s, gradient * c, gradient * s)


class LogisticShear(WindField):
    """The paper's shear layer: w(z) = w_ref / (1 + exp(-(z - z0)/delta)), uniform in x, y.

    sigma(z) = dw/dz = w (1 - w/w_ref) / delta, largest (w_ref / (4 delta)) at z = z0.
    """

    def sample(self, params: WindParams, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> WindSample:
        speed, gradient = logistic_profile(z, params.w_ref, params.delta, params.z0)
        return self._along_direction(params, speed, gradient)


def logistic_profile(
    z: np.ndarray, w_ref: np.ndarray, delta: np.ndarray, z0: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Wind speed w(z) (m/s) and its vertical gradient sigma(z) (1/s) of the logistic layer."""
    fraction = 1.0 / (1.0 + np.exp((z0 - z) / delta))
    speed = w_ref * fraction
    return speed, speed * (1.0 - fraction) / delta


class LogProfile(WindField):
    """Logarithmic boundary layer of the older literature (Sachs):
    w = w_ref ln(z / z_r) / ln(h_ref / z_r) above the roughness height z_r, 0 below."""

    def __init__(self, roughness: float, reference_height: float) -> None:
        self.roughness = roughness
        self.log_ratio = math.log(reference_height / roughness)

    def sample(self, params: WindParams, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> WindSample:
        zc = np.maximum(z, self.roughness)
        above = z > self.roughness
        speed = params.w_ref * np.log(zc / self.roughness) / self.log_ratio
        gradient = np.where(above, params.w_ref / (zc * self.log_ratio), 0.0)
        return self._along_direction(params, speed, gradient)


class LinearProfile(WindField):
    """Linear shear (Zhao 2004): w = w_ref z / h_ref for 0 <= z <= h_ref, constant above."""

    def __init__(self, reference_height: float) -> None:
        self.height = reference_height

    def sample(self, params: WindParams, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> WindSample:
        zc = np.clip(z, 0.0, self.height)
        speed = params.w_ref * zc / self.height
        gradient = np.where((z > 0.0) & (z < self.height), params.w_ref / self.height, 0.0)
        return self._along_direction(params, speed, gradient)


class ModulatedLogisticShear(WindField):
    """The generalization setup's spatially varying layer: one parameter Phi of (w_ref, delta,
    psi_w) becomes Phi(x, y) = Phi_0 + A M cos(pi x / l) cos(pi y / l); the episode's sampled
    value is Phi_0. The horizontal gradient enters the felt wind rate."""

    def __init__(self, modulation: WindModulation) -> None:
        modulation.validate()
        self.parameter = modulation.parameter
        amplitude = modulation.resolved_amplitude
        if self.parameter == "psi_w":
            amplitude = math.radians(amplitude)
        self.scale = amplitude * modulation.intensity
        self.k = math.pi / modulation.length

    def sample(self, params: WindParams, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> WindSample:
        cx, sx = np.cos(self.k * x), np.sin(self.k * x)
        cy, sy = np.cos(self.k * y), np.sin(self.k * y)
        bump = self.scale * cx * cy  # A M H(p)
        dbump_dx = -self.scale * self.k * sx * cy
        dbump_dy = -self.scale * self.k * cx * sy
        w_ref, delta, psi_w = params.w_ref, params.delta, params.psi_w
        if self.parameter == "w_ref":
            w_ref = w_ref + bump
        elif self.parameter == "delta":
            delta = delta + bump
        else:
            psi_w = psi_w + bump
        fraction = 1.0 / (1.0 + np.exp((params.z0 - z) / delta))
        speed = w_ref * fraction
        gradient = speed * (1.0 - fraction) / delta
        # d(speed)/d(Phi) and d(psi)/d(Phi) for the modulated parameter
        if self.parameter == "w_ref":
            dspeed, dangle = fraction, 0.0
        elif self.parameter == "delta":
            dspeed, dangle = gradient * (params.z0 - z) / delta, 0.0
        else:
            dspeed, dangle = 0.0, 1.0
        c, s = np.cos(psi_w), np.sin(psi_w)
        # d(W_x, W_y)/dPhi = dspeed (c, s) + speed dangle (-s, c)
        dphi_x = dspeed * c - speed * dangle * s
        dphi_y = dspeed * s + speed * dangle * c
        return WindSample(
            speed * c,
            speed * s,
            gradient * c,
            gradient * s,
            dx_x=dphi_x * dbump_dx,
            dx_y=dphi_y * dbump_dx,
            dy_x=dphi_x * dbump_dy,
            dy_y=dphi_y * dbump_dy,
        )


def make_wind_field(config: EnvConfig) -> WindField:
    """The wind field named by ``config.wind``."""
    if config.wind == "logistic":
        return LogisticShear()
    if config.wind == "modulated":
        assert config.wind_modulation is not None
        return ModulatedLogisticShear(config.wind_modulation)
    if config.wind == "log":
        return LogProfile(config.log_wind_roughness, config.profile_reference_height)
    if config.wind == "linear":
        return LinearProfile(config.profile_reference_height)
    raise ValueError(f"unknown wind model {config.wind!r}")

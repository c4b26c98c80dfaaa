"""Observation sets of the paper's Table 1, their frames and their scaling.

Frames: the geocentric frame (subscript g) is Earth-fixed. The egocentric frame (subscript e)
has x_e along the horizontal projection of the airspeed vector (the heading psi), y_e towards
the left wing (psi + 90 deg) and shares the vertical axis z. A horizontal vector (a_x, a_y) in
the Earth frame has egocentric components a_x,e = a_x cos psi + a_y sin psi and
a_y,e = -a_x sin psi + a_y cos psi.

Polar wind: E4 (the paper's) gives the wind's direction from the heading, psi_w_e = psi_w - psi,
as one angle wrapped to [-pi, pi) (it jumps by 2 pi in a headwind, psi_w_e = 180 deg);
``E4_sincos`` (not the paper's) gives it as sin psi_w_e and cos psi_w_e, with no such jump.

Scaling (stored in every checkpoint and policy file): each raw feature is divided by its scale,
then the vector is clipped to +-obs_clip (10). The result is the paper's *normalised
observation* o_t: observation noise (Methods, "Generalization setup", o~_t = o_t + xi with
xi ~ N(0, sigma^2)) is added to it, and a policy's network sees it as it is (SAC) or through its
own running normaliser (PPO, a learned input layer inside the exported module). Two scalings
(``EnvConfig.obs_scaling``):

- ``"magnitude"`` (the shipped default ``fast.pt``'s; the training default of ``ds_policy.config``):
  each feature divided by its typical magnitude, the
  root-mean-square of the raw value over flights of the test distribution rounded to a round
  number (``MAGNITUDE_SCALES``; ``python scripts/observation_magnitudes.py`` measures them), so
  every component of o_t has magnitude ~1 and sigma = 0.1 is 10 % of each component's magnitude,
  the paper's "noise levels up to 10 % of the observation magnitude". Fixed in SI units: a
  policy sees the same numbers for the same situation whatever the mission's d_t.
- ``"reference"`` (``ppo.pt``'s and ``sac.pt``'s, and the env's default: ``EnvConfig()`` is the
  paper's test distribution): displacements by d_t, altitude by 5 m, speeds and wind by
  v_c, shear by sigma_ref = 20 / (4 * 0.55) 1/s (the largest shear of the training range), sines
  and cosines by 1, the angle psi_w_e by pi. Vertical airspeed and shear then have magnitudes
  ~0.15-0.25, so sigma = 0.1 is 40-65 % of theirs.

A policy flies only in an env of its own scaling: ``gym.make("DynamicSoaring-v0",
**policy.env_kwargs())`` builds it, and ``ds_policy.policy_file.check_fits`` refuses any other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ds_sim.config import EnvConfig
from ds_sim.features import FEATURE_UNITS, OBSERVATION_SETS
from ds_sim.dynamics import Kinematics
from ds_sim.wind import WindSample

ALTITUDE_SCALE = 5.0  # m
SHEAR_SCALE = 20.0 / (4.0 * 0.55)  # 1/s
# typical magnitude (RMS over test-distribution flights, rounded) of each raw feature, SI units
MAGNITUDE_SCALES: dict[str, float] = {
    "dx_e": 256.0, "dy_e": 256.0, "dx_g": 256.0, "dy_g": 256.0,  # m
    "z": 5.0,  # m
    "u_x_e": 16.0, "u_x_g": 16.0, "u_y_g": 16.0, "v_x_e": 16.0, "v_y_e": 16.0,  # m/s
    "u_z": 2.0,  # m/s
    "w_x_e": 5.0, "w_y_e": 5.0, "w_x_g": 5.0, "w_y_g": 5.0, "w": 5.0,  # m/s
    "psi_w_e": np.pi,  # rad: the wrapped angle over pi lies in [-1, 1)
    "sin_psi_w_e": 1.0, "cos_psi_w_e": 1.0,
    "sigma": 2.0,  # 1/s
}


@dataclass(frozen=True)
class ObservationSpec:
    """Which features, in which order, and the scale each raw value is divided by."""

    name: str
    features: tuple[str, ...]
    scales: tuple[float, ...]
    clip: float
    scaling: str = "reference"  # one of ds_sim.config.OBS_SCALINGS: how ``scales`` were chosen

    @property
    def size(self) -> int:
        return len(self.features)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "features": list(self.features),
            "scales": list(self.scales),
            "units": [FEATURE_UNITS[f] for f in self.features],
            "clip": self.clip,
            "scaling": self.scaling,
        }


def observation_spec(config: EnvConfig) -> ObservationSpec:
    """The :class:`ObservationSpec` of ``config.observation_set``."""
    features = OBSERVATION_SETS[config.observation_set]
    if config.obs_scaling == "magnitude":
        scales = tuple(MAGNITUDE_SCALES[f] for f in features)
    else:
        d_t, v_c = config.resolved_target_distance, config.glider.v_c
        scale_of = {"m": d_t, "m/s": v_c, "1/s": SHEAR_SCALE, "1": 1.0, "rad": np.pi}
        scales = tuple(ALTITUDE_SCALE if f == "z" else scale_of[FEATURE_UNITS[f]] for f in features)
    return ObservationSpec(config.observation_set, features, scales, config.obs_clip, config.obs_scaling)


def wind_angle_e(wind: WindSample, state: np.ndarray) -> np.ndarray:
    """psi_w_e = psi_w - psi (rad, not wrapped): the wind's direction from the heading, for a batch
    (``state`` of shape (6, B))."""
    return np.arctan2(wind.wy, wind.wx) - state[2]


def raw_features(
    state: np.ndarray, kin: Kinematics, wind: WindSample, target_x: np.ndarray, target_y: np.ndarray,
    names: tuple[str, ...],
) -> dict[str, np.ndarray]:
    """Raw (SI) values of the named features for a batch; ``state`` has shape (6, B)."""
    x, y, z = state[3], state[4], state[5]
    c, s = kin.cos_psi, kin.sin_psi
    dx_g, dy_g = target_x - x, target_y - y
    u_h = kin.u_horizontal
    out: dict[str, np.ndarray] = {}
    for name in names:
        if name == "dx_e":
            out[name] = dx_g * c + dy_g * s
        elif name == "dy_e":
            out[name] = -dx_g * s + dy_g * c
        elif name == "dx_g":
            out[name] = dx_g
        elif name == "dy_g":
            out[name] = dy_g
        elif name == "z":
            out[name] = z
        elif name == "u_x_e":
            out[name] = u_h
        elif name == "u_z":
            out[name] = kin.vz
        elif name == "u_x_g":
            out[name] = u_h * c
        elif name == "u_y_g":
            out[name] = u_h * s
        elif name == "v_x_e":
            out[name] = u_h + wind.wx * c + wind.wy * s
        elif name == "v_y_e":
            out[name] = -wind.wx * s + wind.wy * c
        elif name == "w_x_e":
            out[name] = wind.wx * c + wind.wy * s
        elif name == "w_y_e":
            out[name] = -wind.wx * s + wind.wy * c
        elif name == "w_x_g":
            out[name] = wind.wx
        elif name == "w_y_g":
            out[name] = wind.wy
        elif name == "w":
            out[name] = np.sqrt(wind.wx * wind.wx + wind.wy * wind.wy)
        elif name == "psi_w_e":  # wrapped to [-pi, pi)
            out[name] = np.mod(wind_angle_e(wind, state) + np.pi, 2 * np.pi) - np.pi
        elif name in ("sin_psi_w_e", "cos_psi_w_e"):
            angle = wind_angle_e(wind, state)
            out[name] = np.sin(angle) if name.startswith("sin") else np.cos(angle)
        elif name == "sigma":
            out[name] = wind.shear
        else:
            raise KeyError(f"unknown observation feature {name!r}")
    return out


def build_observation(
    spec: ObservationSpec,
    state: np.ndarray,
    wind: WindSample,
    target_x: np.ndarray,
    target_y: np.ndarray,
    noise: np.ndarray | None = None,
    kin: Kinematics | None = None,
) -> np.ndarray:
    """Scaled, clipped float32 observations of shape (B, spec.size).

    ``noise`` (B, size), if given, is added to the scaled observation before clipping (the paper's
    o~ = o + xi with o normalised). Non-finite values never reach a policy: +-inf is clipped to
    +-clip and NaN is set to 0. ``kin`` may pass the state's :class:`Kinematics`.
    """
    kin = Kinematics.of(state, wind) if kin is None else kin
    values = raw_features(state, kin, wind, target_x, target_y, spec.features)
    scaled = np.empty((spec.size, state.shape[1]))  # feature-major: each row written contiguously
    for row, (feature, scale) in enumerate(zip(spec.features, spec.scales)):
        np.divide(values[feature], scale, out=scaled[row])
    if noise is not None:
        scaled += noise.T
    np.clip(scaled, -spec.clip, spec.clip, out=scaled)  # infinities become +-clip
    np.copyto(scaled, 0.0, where=np.isnan(scaled))  # and NaN (a state outside the model) becomes 0
    return scaled.T.astype(np.float32, order="C")

"""The learned control law in observation space (paper, Fig. 3 and Fig. S3).

Samples: every decision of the successful flights of one evaluation, as the raw (SI) values
of the egocentric features the policy saw (dx_e, dy_e m; u_x_e, u_z m/s; w_x_e, w_y_e m/s;
frames of :mod:`ds_sim.observations`: x_e along the heading, y_e to the left wing) and the
action it chose (bank phi in degrees, lift coefficient C_L). Each sample belongs to the DS
phase (t < t*) or the TG phase (t >= t*); a flight without t* is all DS.

Heatmaps: the mean phi and C_L in each cell of a plane, keeping cells with at least
``min_samples`` samples (occupancy filter). Bins span the 0.5-99.5 % range of the samples of
both phases, so the two phases share their axes.

Load-factor curve: in the (u_x_e, u_z) plane the airspeed u = sqrt(u_x_e^2 + u_z^2) at which
the largest lift coefficient gives n = 3, u = v_c sqrt(3 / C_L,max) (~20.5 m/s): beyond it the
load limit, not the lift limit, bounds C_L (n = (u/v_c)^2 C_L).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ds_mission.analysis.config import ControlSettings, PhaseSettings
from ds_sim.rollout import Evaluation
from ds_mission.analysis.phases import transition_index
from ds_mission.analysis.statistics import binned_mean_2d
from ds_sim.config import GliderParams
from ds_sim.dynamics import Kinematics
from ds_sim.observations import raw_features
from ds_sim.wind import WindSample

PLANES = (("dx_e", "dy_e"), ("u_x_e", "u_z"), ("w_x_e", "w_y_e"))
ACTIONS = ("bank_deg", "lift_coefficient")
PHASES = ("DS", "TG")


def control_samples(evaluation: Evaluation, settings: PhaseSettings = PhaseSettings()) -> dict[str, np.ndarray]:
    """Feature, action and phase (0 DS, 1 TG) of every decision of the successful flights."""
    ep = evaluation.episodes
    glider = evaluation.config.glider
    names = tuple(f for plane in PLANES for f in plane)
    parts: list[dict[str, np.ndarray]] = []
    for i in np.flatnonzero(ep.is_("success")):
        f = {k: np.asarray(v, dtype=float) for k, v in evaluation.flight(int(i)).items()}
        k = transition_index(f["time"], f["z"], ep.z0[i], ep.delta[i], glider.t_c,
                             settings.band_over_delta, settings.hold_over_tc)
        chosen = np.isfinite(f["bank"])
        state = np.stack([f[s] for s in ("u", "theta", "psi", "x", "y", "z")])[:, chosen]
        zeros = np.zeros(state.shape[1])
        wind = WindSample(f["wind_x"][chosen], f["wind_y"][chosen], zeros, zeros)
        part = raw_features(state, Kinematics.of(state, wind), wind, f["target_x"][chosen], f["target_y"][chosen],
                            names)
        part["bank_deg"] = np.degrees(f["bank"][chosen])
        part["lift_coefficient"] = f["lift_coefficient"][chosen]
        phase = np.zeros(f["time"].size, dtype=np.int8)
        if k is not None:
            phase[k:] = 1
        part["phase"] = phase[chosen]
        part["episode"] = np.full(state.shape[1], i)
        parts.append(part)
    keys = names + ACTIONS + ("phase", "episode")
    if not parts:
        return {k: np.zeros(0) for k in keys}
    return {k: np.concatenate([p[k] for p in parts]) for k in keys}


def plane_edges(samples: dict[str, np.ndarray], bins: int) -> dict[str, np.ndarray]:
    """Bin edges of every feature over the 0.5-99.5 % range of its samples."""
    out = {}
    for plane in PLANES:
        for name in plane:
            values = samples[name]
            lo, hi = (np.percentile(values, [0.5, 99.5]) if values.size else (-1.0, 1.0))
            if hi <= lo:
                lo, hi = lo - 1.0, hi + 1.0
            out[name] = np.linspace(lo, hi, bins + 1)
    return out


def control_maps(samples: dict[str, np.ndarray], settings: ControlSettings = ControlSettings()) -> dict[str, Any]:
    """``maps[phase][plane][action]`` -> :class:`Map2D` of the mean action (occupancy-filtered),
    plane named "x|y"."""
    edges = plane_edges(samples, settings.bins)
    maps: dict[str, Any] = {}
    for code, phase in enumerate(PHASES):
        mask = samples["phase"] == code
        maps[phase] = {}
        for x, y in PLANES:
            maps[phase][f"{x}|{y}"] = {
                action: binned_mean_2d(samples[x][mask], samples[y][mask], samples[action][mask], edges[x],
                                       edges[y], settings.min_samples, (x, y))
                for action in ACTIONS
            }
    return maps


def load_limit_airspeed(glider: GliderParams, load_limit: float = 3.0) -> float:
    """Airspeed (m/s) above which C_L,max exceeds the load limit: v_c sqrt(n / C_L,max)."""
    return glider.v_c * math.sqrt(load_limit / glider.cl_max)

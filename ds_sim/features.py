"""The observation sets of the paper's Table 1 (feature names in order) and each feature's unit.

Frames and scaling are :mod:`ds_sim.observations`'s; this table is apart so that the
configuration can validate a set's name without importing the observation code.
"""

OBSERVATION_SETS: dict[str, tuple[str, ...]] = {
    "E1": ("dx_e", "dy_e", "z", "u_x_e", "u_z", "w_x_e", "w_y_e", "sigma"),
    "E2": ("dx_e", "dy_e", "z", "u_x_e", "u_z", "w_x_e", "w_y_e"),
    "E3": ("dx_e", "dy_e", "z", "v_x_e", "v_y_e", "u_z", "w_x_e", "w_y_e", "sigma"),
    "E4": ("dx_e", "dy_e", "z", "u_x_e", "u_z", "w", "psi_w_e", "sigma"),  # the paper's polar wind: one angle
    # not the paper's: E4 with the wind's angle as its sine and cosine (no jump where it wraps at 180 deg)
    "E4_sincos": ("dx_e", "dy_e", "z", "u_x_e", "u_z", "w", "sin_psi_w_e", "cos_psi_w_e", "sigma"),
    "G1": ("dx_g", "dy_g", "z", "u_x_g", "u_y_g", "u_z", "w_x_g", "w_y_g", "sigma"),
    "E0": ("dx_e", "dy_e", "z", "u_x_e", "u_z"),
    "E0'": ("dx_e", "dy_e", "z", "w_x_e", "w_y_e"),
}

FEATURE_UNITS: dict[str, str] = {
    "dx_e": "m", "dy_e": "m", "dx_g": "m", "dy_g": "m", "z": "m",
    "u_x_e": "m/s", "u_z": "m/s", "u_x_g": "m/s", "u_y_g": "m/s",
    "v_x_e": "m/s", "v_y_e": "m/s",
    "w_x_e": "m/s", "w_y_e": "m/s", "w_x_g": "m/s", "w_y_g": "m/s", "w": "m/s",
    "psi_w_e": "rad", "sin_psi_w_e": "1", "cos_psi_w_e": "1", "sigma": "1/s",
}

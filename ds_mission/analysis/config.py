"""Typed settings of the evaluation package, all in one place.

Every number the evaluation suites use (episode counts, bin edges, fixed flight conditions,
sweep grids, analysis thresholds) is a default here. Units are SI; angles are in degrees
where the name ends in ``_deg``. The defaults follow the paper (Methods, "Statistical Indices"
and "Generalization Setup"); where the paper leaves a value open the choice is stated in
``docs/evaluation.md``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

SUITES = ("test", "maps", "phases", "control", "generalization")


def edges(low: float, high: float, count: int) -> tuple[float, ...]:
    """``count`` equal bins over [low, high] as ``count + 1`` edges."""
    return tuple(float(v) for v in np.linspace(low, high, count + 1))


@dataclass(frozen=True)
class Condition:
    """One fixed flight condition: target direction relative to the wind (deg, 0 = downwind),
    wind above the layer (m/s), layer thickness (m). z0 and the start stay random."""

    psi_t_deg: float = 90.0
    w_ref: float = 10.0
    delta: float = 0.55

    def scenario_overrides(self) -> dict[str, tuple[float, float]]:
        """Degenerate :class:`ds_sim.config.ScenarioRanges` ranges that pin this condition."""
        return {
            "psi_t_range_deg": (self.psi_t_deg, self.psi_t_deg),
            "w_ref_range": (self.w_ref, self.w_ref),
            "delta_range": (self.delta, self.delta),
        }


@dataclass(frozen=True)
class MapSettings:
    """Bins of the outcome and phase maps: psi_t (deg), w_ref (m/s), delta (m)."""

    psi_t_edges_deg: tuple[float, ...] = edges(0.0, 180.0, 9)
    w_ref_edges: tuple[float, ...] = edges(6.0, 20.0, 7)
    delta_edges: tuple[float, ...] = edges(0.55, 1.17, 6)
    min_count: int = 5  # cells with fewer episodes are left blank
    contour_level: float = 0.9  # the paper's 90 % SR contour


@dataclass(frozen=True)
class PhaseSettings:
    """The paper's t* rule and SiR test: t* is the first time after which z stays outside
    [z0 - band_over_delta delta, z0 + band_over_delta delta] for hold_over_tc t_c; SiR counts
    successful flights whose DS and TG altitude samples differ by a two-sample KS test at
    p < ks_alpha."""

    band_over_delta: float = 2.0
    hold_over_tc: float = 3.0
    ks_alpha: float = 0.01
    example: Condition = Condition(psi_t_deg=90.0, w_ref=10.0, delta=0.55)  # Fig. 2 A-D
    # Fig. S2-1: tailwind and headwind targets, low and high wind, a thick layer
    scenarios: tuple[Condition, ...] = (
        Condition(psi_t_deg=0.0, w_ref=10.0, delta=0.55), Condition(psi_t_deg=180.0, w_ref=10.0, delta=0.55),
        Condition(psi_t_deg=90.0, w_ref=6.0, delta=0.55), Condition(psi_t_deg=90.0, w_ref=20.0, delta=0.55),
        Condition(psi_t_deg=90.0, w_ref=10.0, delta=1.33),
    )
    example_episodes: int = 20  # flights per example condition; the first successful one with a t* is drawn


@dataclass(frozen=True)
class ControlSettings:
    """Fig. 3: heatmaps of the chosen phi and C_L over three observation planes, from
    successful flights at one fixed condition, per phase. Cells with fewer than
    ``min_samples`` decisions are dropped (the paper keeps cells with more than 100).

    Low and high wind are fractions of the condition's w_ref, since the logistic layer's wind
    |w| = w_ref / (1 + exp((z0 - z) / delta)) only approaches w_ref: |w| < 0.5 w_ref is below the
    layer's middle (z < z0), |w| > 0.9 w_ref above z0 + delta ln 9 ~ z0 + 2.2 delta."""

    condition: Condition = Condition(psi_t_deg=90.0, w_ref=10.0, delta=0.55)
    bins: int = 40
    min_samples: int = 100
    load_limit: float = 3.0  # the n = 3 curve in the (u_x_e, u_z) plane
    wind_fractions: tuple[float, float] = (0.5, 0.9)  # low wind below, high wind above, times w_ref


@dataclass(frozen=True)
class GeneralizationSettings:
    """Out-of-distribution sweeps (paper, Discussions and "Generalization setup").

    Modulated wind: nominal (psi_w, w_ref, delta) = (90 deg, 13 m/s, 0.85 m), the paper's
    amplitudes (ds_sim.config.WindModulation), l log-spaced over [l_c, d_t], M over [0, 1].
    Static targets at d_t (m) over psi_t; moving targets at psi_t = 90 deg with speed v_t,m (m/s)
    and heading psi_t,m (deg from the start-to-target bearing); observation noise sigma (on the
    normalised observation); wind direction psi_w (deg). Envelope: ground speed against
    heading relative to the wind for each w_ref. eta/epsilon: per-window coefficients for
    psi_t in [60, 120] deg.
    """

    episodes_per_cell: int = 100  # cells of the 2-D grids (wind modulation, moving targets)
    episodes_per_line: int = 500  # cells binned over psi_t (target distance, psi_w, noise, envelope, eta)
    nominal_w_ref: float = 13.0
    nominal_delta: float = 0.85
    nominal_psi_w_deg: float = 90.0
    modulated_parameters: tuple[str, ...] = ("psi_w", "w_ref", "delta")
    lengths: tuple[float, ...] = (21.35, 40.0, 64.0, 87.0, 128.0, 256.0, 512.0)  # m, [l_c, d_t]
    intensities: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0)
    target_distances: tuple[float, ...] = (300.0, 400.0, 512.0, 600.0, 700.0, 800.0)
    moving_speeds: tuple[float, ...] = (0.0, 4.0, 8.0, 12.0, 16.0)
    moving_headings_deg: tuple[float, ...] = (-90.0, -45.0, 0.0, 45.0, 90.0)
    moving_psi_t_deg: float = 90.0
    noise_levels: tuple[float, ...] = (0.0, 0.02, 0.05, 0.1, 0.2, 0.3)
    wind_directions_deg: tuple[float, ...] = (-90.0, -45.0, 0.0, 45.0, 90.0, 135.0, 180.0)
    envelope_w_refs: tuple[float, ...] = (6.0, 10.0, 18.0)
    envelope_heading_bins: int = 18  # over [0, 180] deg relative heading, mirrored for the polar
    eta_psi_t_range_deg: tuple[float, float] = (60.0, 120.0)
    eta_window_over_tc: float = 6.0  # window of one (eta, epsilon) sample, ~8.9 s ~ one DS cycle
    eta_bins: int = 40
    # example flights (the first with the wanted outcome of example_episodes, else the first):
    example_episodes: int = 10
    example_length: float = 128.0  # l (m) and M of the flights in the modulated layer (Fig. 4 A-C)
    example_intensity: float = 1.0
    example_targets: tuple[tuple[float, float], ...] = (  # (psi_t deg, d_t m), static targets (Fig. 4 G)
        (0.0, 512.0), (90.0, 512.0), (180.0, 512.0), (180.0, 800.0))
    example_moving: tuple[tuple[float, float, str], ...] = (  # (v_t,m m/s, psi_t,m deg, outcome), Fig. S4-2
        (16.0, -90.0, "success"), (16.0, 90.0, "timeout"))
    example_wind_directions_deg: tuple[float, ...] = (-90.0, 0.0, 90.0, 180.0)  # Fig. S1-2 C-F
    # the robustness checks (issue 12's bar, from the paper's claims): pooled success rates with
    # Wilson intervals, each at least check_success_rate
    check_success_rate: float = 0.95
    check_noise_sigma: float = 0.1  # SR at this noise level
    check_min_length: float = 87.0  # modulated layers pooled over l >= this (m), every M
    check_distance_range: tuple[float, float] = (300.0, 800.0)  # static targets pooled over d_t in it (m)
    check_intercept: tuple[float, float] = (16.0, -90.0)  # (v_t,m, psi_t,m) of the downwind-moving target


@dataclass(frozen=True)
class EvaluationSettings:
    """Everything one evaluation run needs besides the policy."""

    seed: int = 0
    test_episodes: int = 1000  # the paper's protocol: 1000 trials per checkpoint
    map_episodes: int = 4000
    phase_episodes: int = 2000
    control_episodes: int = 1000
    batch_size: int = 1000  # episodes simulated together; fixes the chunking, hence the results
    torch_threads: int = 1
    maps: MapSettings = field(default_factory=MapSettings)
    phases: PhaseSettings = field(default_factory=PhaseSettings)
    control: ControlSettings = field(default_factory=ControlSettings)
    generalization: GeneralizationSettings = field(default_factory=GeneralizationSettings)

    def with_episodes(self, episodes: int) -> "EvaluationSettings":
        """Every suite at ``episodes`` episodes; generalization grid cells at a tenth (>= 5),
        psi_t-binned generalization cells at half (>= 10)."""
        if episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {episodes}")
        return replace(
            self,
            test_episodes=episodes,
            map_episodes=episodes,
            phase_episodes=episodes,
            control_episodes=episodes,
            generalization=replace(self.generalization, episodes_per_cell=max(5, episodes // 10),
                                   episodes_per_line=max(10, episodes // 2)),
        )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

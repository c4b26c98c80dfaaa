"""Counting statistics: Wilson score intervals, 1-D bins and 2-D maps.

Bins are half-open [e_i, e_{i+1}) except the last, which includes its right edge, so every
value inside [e_0, e_n] falls in exactly one bin and values outside fall in none.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

Z_95 = 1.959963984540054  # two-sided 95 % normal quantile


def wilson_interval(successes: Any, trials: Any, z: float = Z_95) -> tuple[np.ndarray, np.ndarray]:
    """Wilson score interval (low, high) for ``successes`` out of ``trials`` (arrays broadcast).

    (p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n); NaN where n = 0.
    """
    k = np.asarray(successes, dtype=float)
    n = np.asarray(trials, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = k / n
        denom = 1.0 + z * z / n
        centre = (p + z * z / (2.0 * n)) / denom
        half = z * np.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n)) / denom
    low = np.where(k <= 0, 0.0, np.clip(centre - half, 0.0, 1.0))
    high = np.where(k >= n, 1.0, np.clip(centre + half, 0.0, 1.0))
    return np.where(n > 0, low, np.nan), np.where(n > 0, high, np.nan)


def rate_summary(mask: np.ndarray) -> dict[str, float]:
    """Count, rate and Wilson 95 % interval of a boolean sample."""
    mask = np.asarray(mask, dtype=bool)
    k, n = int(mask.sum()), int(mask.size)
    low, high = wilson_interval(k, n)
    return {"count": k, "trials": n, "rate": k / n if n else float("nan"),
            "ci_low": float(low), "ci_high": float(high)}


def bin_index(values: np.ndarray, edges: tuple[float, ...] | np.ndarray) -> np.ndarray:
    """Bin of each value (0 .. len(edges) - 2), -1 outside [edges[0], edges[-1]]."""
    e = np.asarray(edges, dtype=float)
    v = np.asarray(values, dtype=float)
    index = np.searchsorted(e, v, side="right") - 1
    index = np.where(v == e[-1], e.size - 2, index)
    return np.where((v >= e[0]) & (v <= e[-1]), index, -1)


def centres(edges: tuple[float, ...] | np.ndarray) -> np.ndarray:
    e = np.asarray(edges, dtype=float)
    return 0.5 * (e[1:] + e[:-1])


@dataclass
class BinnedRates:
    """Per-bin trials, successes, rate and Wilson interval of a boolean sample."""

    edges: np.ndarray
    trials: np.ndarray
    count: np.ndarray
    rate: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray

    def to_dict(self) -> dict[str, list]:
        return {k: np.asarray(v).tolist() for k, v in self.__dict__.items()}


def binned_rates(values: np.ndarray, mask: np.ndarray, edges: tuple[float, ...]) -> BinnedRates:
    """Rate of ``mask`` within each bin of ``values``."""
    e = np.asarray(edges, dtype=float)
    index = bin_index(values, e)
    inside = index >= 0
    trials = np.bincount(index[inside], minlength=e.size - 1)
    count = np.bincount(index[inside], weights=np.asarray(mask, dtype=float)[inside], minlength=e.size - 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(trials > 0, count / trials, np.nan)
    low, high = wilson_interval(count, trials)
    return BinnedRates(e, trials, count.astype(int), rate, low, high)


@dataclass
class Map2D:
    """A quantity over a 2-D grid of bins: ``value[j, i]`` for x bin i and y bin j (row-major
    in y, the layout of ``matplotlib.pcolormesh``); ``count`` samples per cell; cells with fewer
    than the map's minimum count hold NaN."""

    x_name: str
    y_name: str
    x_edges: np.ndarray
    y_edges: np.ndarray
    value: np.ndarray
    count: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        return {"x": self.x_name, "y": self.y_name, "x_edges": self.x_edges.tolist(),
                "y_edges": self.y_edges.tolist(), "value": _nan_to_none(self.value),
                "count": self.count.tolist()}


def _nan_to_none(array: np.ndarray) -> list:
    return [[None if not np.isfinite(v) else float(v) for v in row] for row in np.asarray(array, dtype=float)]


def binned_mean_2d(
    x: np.ndarray, y: np.ndarray, values: np.ndarray, x_edges: tuple[float, ...], y_edges: tuple[float, ...],
    min_count: int = 1, names: tuple[str, str] = ("x", "y"),
) -> Map2D:
    """Mean of ``values`` in each (x, y) cell; NaN values are left out; cells with fewer than
    ``min_count`` finite samples are NaN. A boolean ``values`` gives a rate."""
    xe, ye = np.asarray(x_edges, dtype=float), np.asarray(y_edges, dtype=float)
    ix, iy = bin_index(x, xe), bin_index(y, ye)
    v = np.asarray(values, dtype=float)
    keep = (ix >= 0) & (iy >= 0) & np.isfinite(v)
    shape = (ye.size - 1, xe.size - 1)
    flat = iy[keep] * shape[1] + ix[keep]
    count = np.bincount(flat, minlength=shape[0] * shape[1]).reshape(shape)
    total = np.bincount(flat, weights=v[keep], minlength=shape[0] * shape[1]).reshape(shape)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count >= max(min_count, 1), total / count, np.nan)
    return Map2D(names[0], names[1], xe, ye, mean, count)


def mean_std(values: list[float] | np.ndarray) -> dict[str, float | None]:
    """Mean and sample standard deviation (ddof = 1; None for a single value, which has no
    spread) of a few numbers."""
    v = np.asarray(values, dtype=float)
    return {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if v.size > 1 else None, "n": int(v.size)}


def separated(difference: float, *stds: float | None) -> bool:
    """Whether a difference of two means is resolved: larger than the larger of their standard
    deviations over seeds. A side with one seed (std None) has no spread to measure the difference
    against, so nothing it takes part in is resolved. The rule of every "not resolved at this
    budget" in the ablation report and of the third seeds of the paper track's studies."""
    if any(std is None for std in stds):
        return False
    return abs(difference) > max(stds)


def unresolved_reason(*stds: float | None) -> str:
    """Why :func:`separated` found a difference not resolved, in the report's words."""
    return "one seed" if any(std is None for std in stds) else "within the spreads"

"""Figures of the evaluation suites (matplotlib, Agg backend, PNG).

Every function takes analysis results (the objects of :mod:`ds_mission.analysis.evaluation`,
:mod:`ds_mission.analysis.phases`, :mod:`ds_mission.analysis.control_law`, :mod:`ds_mission.analysis.generalization`),
writes one PNG to ``path`` and returns the path. Blank map cells had too few samples.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ds_mission.analysis.control_law import ACTIONS, PLANES, load_limit_airspeed  # noqa: E402
from ds_mission.analysis.generalization import SweepGrid, harmonic_field  # noqa: E402
from ds_mission.analysis.statistics import BinnedRates, Map2D, centres  # noqa: E402
from ds_sim.config import GliderParams  # noqa: E402
from ds_sim.dynamics import kinetic_energy, potential_energy  # noqa: E402
from ds_sim.outcomes import OUTCOME_NAMES  # noqa: E402

LABELS = {
    "psi_t_deg": r"$\psi_t$ (deg)", "w_ref": r"$w_\mathrm{ref}$ (m/s)", "delta": r"$\delta$ (m)",
    "dx_e": r"$\Delta x_e$ (m)", "dy_e": r"$\Delta y_e$ (m)", "u_x_e": r"$u_{x,e}$ (m/s)", "u_z": r"$u_z$ (m/s)",
    "w_x_e": r"$w_{x,e}$ (m/s)", "w_y_e": r"$w_{y,e}$ (m/s)", "bank_deg": r"$\phi$ (deg)",
    "lift_coefficient": r"$C_L$", "sir": "SiR", "t_star": r"$t^*$ (s)", "u_star": r"$u(t^*)$ (m/s)",
    "z_star_rel": r"$z(t^*) - z_0$ (m)", "de_ds": r"$\Delta e$ DS (J)", "de_tg": r"$\Delta e$ TG (J)",
    "dek_ds": r"$\Delta e_k$ DS (J)", "dek_tg": r"$\Delta e_k$ TG (J)", "dep_ds": r"$\Delta e_p$ DS (J)",
    "dep_tg": r"$\Delta e_p$ TG (J)", "vnet_ds": r"$\bar v_\mathrm{net}$ DS (m/s)",
    "vnet_tg": r"$\bar v_\mathrm{net}$ TG (m/s)", "length": r"$l$ (m)", "intensity": r"$M$",
    "target_distance": r"$d_t$ (m)", "speed": r"$v_{t,m}$ (m/s)", "heading": r"$\psi_{t,m}$ (deg)",
    "psi_w_deg": r"$\psi_w$ (deg)",
}
DIVERGING = {"bank_deg", "z_star_rel", "de_ds", "de_tg", "dek_ds", "dek_tg", "dep_ds", "dep_tg"}


def _save(fig: plt.Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _label(name: str) -> str:
    return LABELS.get(name, name)


def _draw_map(ax: plt.Axes, m: Map2D, title: str, vmin: float | None = None, vmax: float | None = None,
              cmap: str = "viridis", contour: float | None = None) -> None:
    value = np.ma.masked_invalid(m.value)
    ax.set_facecolor("0.85")  # grey: too few samples
    if title in DIVERGING or cmap == "RdBu_r":
        finite = np.abs(m.value[np.isfinite(m.value)])
        bound = float(finite.max()) if finite.size and finite.max() > 0 else 1.0
        vmin, vmax, cmap = -bound, bound, "RdBu_r"
    mesh = ax.pcolormesh(m.x_edges, m.y_edges, value, cmap=cmap, vmin=vmin, vmax=vmax, shading="flat")
    plt.colorbar(mesh, ax=ax, shrink=0.85)
    finite = np.isfinite(m.value)
    if contour is not None and finite.sum() >= 4 and m.value.shape[0] > 1 and m.value.shape[1] > 1:
        filled = np.where(finite, m.value, 0.0)
        if filled.min() < contour < filled.max():
            ax.contour(centres(m.x_edges), centres(m.y_edges), filled, levels=[contour], colors="white",
                       linestyles="--", linewidths=1.5)
    ax.set_xlabel(_label(m.x_name))
    ax.set_ylabel(_label(m.y_name))
    ax.set_title(_label(title), fontsize=9)


def outcome_bins_figure(by_bin: dict[str, dict[str, BinnedRates]], path: str | Path) -> Path:
    """Success, crash and timeout rate with Wilson 95 % bars, one panel per binned variable."""
    fig, axes = plt.subplots(1, len(by_bin), figsize=(5 * len(by_bin), 3.6), squeeze=False, layout="constrained")
    for ax, (name, rates) in zip(axes[0], by_bin.items()):
        for outcome, colour in (("success", "tab:green"), ("crash", "tab:red"), ("timeout", "tab:orange")):
            r = rates[outcome]
            x = centres(r.edges)
            err = np.array([r.rate - r.ci_low, r.ci_high - r.rate])
            ax.errorbar(x, 100 * r.rate, yerr=100 * np.nan_to_num(err), fmt="o-", color=colour, capsize=3,
                        label=outcome)
        ax.set_xlabel(_label(name))
        ax.set_ylabel("rate (%)")
        ax.set_ylim(-3, 103)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    return _save(fig, path)


def outcome_maps_figure(maps: dict[str, dict[str, Map2D]], path: str | Path, contour: float = 0.9) -> Path:
    """Rows: one plane each; columns: success (with the SR contour), crash, timeout rate."""
    fig, axes = plt.subplots(len(maps), 3, figsize=(13, 3.6 * len(maps)), squeeze=False, layout="constrained")
    for row, plane in zip(axes, maps.values()):
        for ax, outcome in zip(row, OUTCOME_NAMES):
            _draw_map(ax, plane[outcome], f"{outcome} rate", 0.0, 1.0, "viridis" if outcome == "success" else "magma",
                      contour if outcome == "success" else None)
    return _save(fig, path)


def phase_maps_figure(maps: dict[str, Map2D], path: str | Path) -> Path:
    """SiR, t*, u(t*), z(t*) - z0, then per phase Delta e, Delta e_k, Delta e_p, mean v_net."""
    names = ["sir", "t_star", "u_star", "z_star_rel", "de_ds", "dek_ds", "dep_ds", "vnet_ds",
             "de_tg", "dek_tg", "dep_tg", "vnet_tg"]
    fig, axes = plt.subplots(3, 4, figsize=(17, 10.5), layout="constrained")
    for ax, name in zip(axes.flat, names):
        _draw_map(ax, maps[name], name, *((0.0, 1.0) if name == "sir" else (None, None)))
    return _save(fig, path)


def _kinematics(ax: plt.Axes, example: dict[str, Any]) -> None:
    """Airspeed u, v_net (m/s) and altitude z (m, z0 dotted) against time."""
    f = example["flight"]
    ax.plot(f["time"], f["u"], label="u (m/s)")
    ax.plot(f["time"], f["v_net"], label=r"$v_\mathrm{net}$ (m/s)")
    ax.plot(f["time"], f["z"], label="z (m)")
    ax.axhline(example["z0"], color="k", lw=0.5, ls=":")


def _energy(ax: plt.Axes, example: dict[str, Any]) -> None:
    """e, e_k and e_p (kJ) against time."""
    f, g = example["flight"], example["glider"]
    e_k, e_p = kinetic_energy(f["u"], g), potential_energy(f["z"], g)
    ax.plot(f["time"], (e_k + e_p) / 1e3, label="e (kJ)")
    ax.plot(f["time"], e_k / 1e3, label=r"$e_k$ (kJ)")
    ax.plot(f["time"], e_p / 1e3, label=r"$e_p$ (kJ)")


def _angles(ax: plt.Axes, example: dict[str, Any]) -> None:
    """Flight-path angle theta and heading psi (deg, unwrapped) against time."""
    f = example["flight"]
    ax.plot(f["time"], np.degrees(f["theta"]), label=r"$\theta$ (deg)")
    ax.plot(f["time"], np.degrees(np.unwrap(f["psi"])), label=r"$\psi$ (deg)")


def _controls(ax: plt.Axes, example: dict[str, Any]) -> None:
    """C_L (left axis) and bank phi (deg, right axis, red) against time."""
    f = example["flight"]
    ax.plot(f["time"], f["lift_coefficient"], label=r"$C_L$")
    ax_phi = ax.twinx()
    ax_phi.plot(f["time"], np.degrees(f["bank"]), color="tab:red", lw=0.8, label=r"$\phi$ (deg)")
    ax_phi.set_ylabel(r"$\phi$ (deg)", color="tab:red")


def _distance(ax: plt.Axes, example: dict[str, Any]) -> None:
    """Distance to the target (m) against time."""
    f = example["flight"]
    ax.plot(f["time"], f["distance"], color="k", label="distance to target (m)")


def _finish_series(axes: Any, example: dict[str, Any]) -> None:
    """t* as a grey line, legends and grids on time-series panels."""
    for ax in np.ravel(axes):
        if np.isfinite(example["t_star"]):
            ax.axvline(example["t_star"], color="grey", lw=2, alpha=0.6)
        ax.legend(fontsize=7, loc="upper left")
        ax.grid(alpha=0.3)
        ax.set_xlabel("t (s)")


def _mission(example: dict[str, Any]) -> str:
    t_star = f"t* = {example['t_star']:.1f} s" if np.isfinite(example["t_star"]) else "no t*"
    return (f"psi_t = {example['psi_t_deg']:.0f} deg, w_ref = {example['w_ref']:.1f} m/s, "
            f"delta = {example['delta']:.2f} m, {t_star}, {example['outcome']}")


def _none(ax: plt.Axes, text: str = "no flight") -> None:
    ax.text(0.5, 0.5, text, ha="center", transform=ax.transAxes)


def time_series_figure(example: dict[str, Any] | None, path: str | Path) -> Path:
    """One flight (paper Fig. 2 A-D): u, v_net, z; e, e_k, e_p; theta, psi; C_L, phi; t* grey."""
    fig, axes = plt.subplots(4, 1, figsize=(8, 10), sharex=True, layout="constrained")
    if example is None:
        _none(axes[0], "no successful flight")
        return _save(fig, path)
    for ax, draw in zip(axes, (_kinematics, _energy, _angles, _controls)):
        draw(ax, example)
    _finish_series(axes, example)
    axes[0].set_title(_mission(example), fontsize=9)
    return _save(fig, path)


def _track(ax: plt.Axes, example: dict[str, Any], background: tuple[np.ndarray, ...] | None = None) -> None:
    """Ground track (x, y in m) coloured by altitude z (m), start (black dot), the target's path
    (red arrow from its first to its last position; a red cross for a static target), the wind
    direction psi_w (grey arrow, top left) and, with ``background`` = (x, y, H), H(p) beneath."""
    f = example["flight"]
    if background is not None:
        ax.pcolormesh(*background, cmap="PuOr", vmin=-1.0, vmax=1.0, shading="auto", alpha=0.4)
    sc = ax.scatter(f["x"], f["y"], c=f["z"], s=3, cmap="viridis")
    plt.colorbar(sc, ax=ax, shrink=0.8, label="z (m)")
    ax.plot(f["x"][0], f["y"][0], "ko", ms=4)
    tx, ty = f["target_x"], f["target_y"]
    if np.hypot(tx[-1] - tx[0], ty[-1] - ty[0]) > 1.0:
        ax.annotate("", (tx[-1], ty[-1]), (tx[0], ty[0]), arrowprops={"arrowstyle": "->", "color": "red", "lw": 1.5})
    ax.plot([tx[0], tx[-1]], [ty[0], ty[-1]], "rx", ms=7)
    if background is not None:  # the field covers every flight's region: zoom onto this one
        bx, by = np.concatenate([f["x"], tx]), np.concatenate([f["y"], ty])
        margin = 0.1 * max(np.ptp(bx), np.ptp(by)) + 20.0
        ax.set_xlim(bx.min() - margin, bx.max() + margin)
        ax.set_ylim(by.min() - margin, by.max() + margin)
    psi_w = np.radians(example["psi_w_deg"])
    tail = np.array([0.12, 0.86]) - 0.07 * np.array([np.cos(psi_w), np.sin(psi_w)])
    head = tail + 0.14 * np.array([np.cos(psi_w), np.sin(psi_w)])
    ax.annotate("", tuple(head), tuple(tail), xycoords="axes fraction",
                arrowprops={"arrowstyle": "-|>", "color": "0.35", "lw": 2})
    ax.text(0.12, 0.74, "wind", transform=ax.transAxes, ha="center", fontsize=7, color="0.35")
    ax.set_aspect("equal", adjustable="datalim" if background is None else "box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def tracks_figure(examples: dict[str, dict[str, Any] | None], path: str | Path) -> Path:
    """One ground track per example flight (panel title: its key and outcome), as :func:`_track`:
    up to three in a row, more in two rows."""
    count = max(1, len(examples))
    cols = count if count <= 3 else -(-count // 2)
    rows = -(-count // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 4.6 * rows), squeeze=False, layout="constrained")
    for ax in axes.flat[len(examples):]:
        ax.axis("off")
    for ax, (title, example) in zip(axes.flat, examples.items()):
        if example is None:
            _none(ax)
        else:
            _track(ax, example)
        ax.set_title(f"{title}" + ("" if example is None else f", {example['outcome']}"), fontsize=8)
    return _save(fig, path)


def _rows_figure(rows: list[tuple[str, dict[str, Any] | None]], series: tuple[Any, ...], path: str | Path) -> Path:
    """One row per (title, flight): its ground track (:func:`_track`), then one time-series
    panel per drawer of ``series``; t* grey."""
    fig, axes = plt.subplots(max(1, len(rows)), 1 + len(series), figsize=(4.75 * (1 + len(series)), 3.7 * len(rows)),
                             squeeze=False, layout="constrained")
    for row, (title, example) in zip(axes, rows):
        if example is None:
            _none(row[0], title)
            continue
        _track(row[0], example)
        row[0].set_title(title, fontsize=8)
        for ax, draw in zip(row[1:], series):
            draw(ax, example)
        _finish_series(row[1:], example)
    return _save(fig, path)


def scenario_figure(examples: list[dict[str, Any] | None], path: str | Path) -> Path:
    """Fig. S2-1: one row per scenario; columns: ground track coloured by altitude,
    kinematics (u, v_net, z), angles (theta, psi), controls (C_L, phi); t* grey."""
    rows = [("no successful flight" if e is None else _mission(e), e) for e in examples]
    return _rows_figure(rows, (_kinematics, _angles, _controls), path)


def modulated_wind_figure(examples: dict[str, dict[str, Any] | None], length: float, path: str | Path) -> Path:
    """Fig. 4 A-C: top left the normalised disturbance H(p) = cos(pi x/l) cos(pi y/l) at scale
    ``length`` (m) over the flights' region, below it H along each flight against time; then one
    column per modulated parameter: its ground track coloured by altitude over H(p), and its
    u, v_net and z against time."""
    fig, axes = plt.subplots(2, len(examples) + 1, figsize=(4.8 * (len(examples) + 1), 8), squeeze=False,
                             layout="constrained")
    flights = [e["flight"] for e in examples.values() if e is not None]
    xs = np.concatenate([np.concatenate([f["x"], f["target_x"]]) for f in flights] + [np.zeros(1)])
    ys = np.concatenate([np.concatenate([f["y"], f["target_y"]]) for f in flights] + [np.zeros(1)])
    pad = 0.5 * length
    gx, gy = np.meshgrid(np.linspace(xs.min() - pad, xs.max() + pad, 200),
                         np.linspace(ys.min() - pad, ys.max() + pad, 200))
    field = (gx, gy, harmonic_field(gx, gy, length))
    mesh = axes[0][0].pcolormesh(*field, cmap="PuOr", vmin=-1.0, vmax=1.0, shading="auto")
    plt.colorbar(mesh, ax=axes[0][0], shrink=0.8, label=r"$H(\mathbf{p})$")
    axes[0][0].set_aspect("equal")
    axes[0][0].set_title(rf"$H(\mathbf{{p}})$, l = {length:g} m", fontsize=9)
    axes[0][0].set_xlabel("x (m)")
    axes[0][0].set_ylabel("y (m)")
    for title, example in examples.items():
        if example is not None:
            f = example["flight"]
            axes[1][0].plot(f["time"], harmonic_field(f["x"], f["y"], length), lw=1, label=title.split(",")[0])
    axes[1][0].set_ylabel(r"$H(\mathbf{p})$ along the flight")
    axes[1][0].set_xlabel("t (s)")
    axes[1][0].grid(alpha=0.3)
    axes[1][0].legend(fontsize=7)
    for c, (title, example) in enumerate(examples.items(), start=1):
        if example is None:
            _none(axes[0][c])
            continue
        _track(axes[0][c], example, field)
        axes[0][c].set_title(f"{title}, {example['outcome']}", fontsize=8)
        _kinematics(axes[1][c], example)
        _finish_series(axes[1][c], example)
    return _save(fig, path)


def moving_target_figure(examples: dict[str, dict[str, Any] | None], path: str | Path) -> Path:
    """Fig. S4-2 E-L: one row per moving-target flight; columns: ground track with the target's
    motion (red arrow from its first to its last position), distance to the target, kinematics
    (u, v_net, z), controls (C_L, phi)."""
    rows = [(f"{title}: no flight" if e is None else f"{title}, {e['outcome']}", e) for title, e in examples.items()]
    return _rows_figure(rows, (_distance, _kinematics, _controls), path)


def control_law_figure(maps: dict[str, dict[str, Map2D]], samples: dict[str, np.ndarray] | None, phase: int,
                       glider: GliderParams, load_limit: float, wind_circles: tuple[float, ...],
                       path: str | Path) -> Path:
    """Rows: (dx_e, dy_e), (u_x_e, u_z), (w_x_e, w_y_e). Columns 1-2: one flight's samples of
    this phase coloured by phi and C_L; columns 3-4: the occupancy-filtered mean phi and C_L."""
    fig, axes = plt.subplots(3, 4, figsize=(18, 12), layout="constrained")
    episode = None
    if samples is not None and samples["episode"].size:
        episode = samples["episode"][np.flatnonzero(samples["phase"] == phase)[:1]]
    for row, (x, y) in zip(axes, PLANES):
        plane = maps[f"{x}|{y}"]
        for col, action in enumerate(ACTIONS):
            ax = row[col]
            if episode is not None and episode.size:
                sel = (samples["episode"] == episode[0]) & (samples["phase"] == phase)  # type: ignore[index]
                sc = ax.scatter(samples[x][sel], samples[y][sel], c=samples[action][sel], s=6,  # type: ignore[index]
                                cmap="RdBu_r" if action == "bank_deg" else "viridis")
                plt.colorbar(sc, ax=ax, shrink=0.85)
            ax.set_xlabel(_label(x))
            ax.set_ylabel(_label(y))
            ax.set_title(f"one flight, {_label(action)}", fontsize=9)
            _draw_map(row[col + 2], plane[action], action,
                      cmap="RdBu_r" if action == "bank_deg" else "viridis")
        for ax in row:
            if (x, y) == ("u_x_e", "u_z"):
                _circle(ax, load_limit_airspeed(glider, load_limit), f"n = {load_limit:g} at C_L,max")
            if (x, y) == ("w_x_e", "w_y_e"):
                for radius in wind_circles:
                    _circle(ax, radius, f"|w| = {radius:g} m/s")
    return _save(fig, path)


def _circle(ax: plt.Axes, radius: float, label: str) -> None:
    a = np.linspace(0, 2 * np.pi, 200)
    xlim, ylim = ax.get_xlim(), ax.get_ylim()
    ax.plot(radius * np.cos(a), radius * np.sin(a), "k--", lw=1, label=label)
    ax.set_xlim(xlim)
    ax.set_ylim(ylim)


def sweep_grid_figure(grids: dict[str, SweepGrid], path: str | Path, outcome: str = "success") -> Path:
    """One categorical heatmap of ``outcome`` rate (%) per grid, values written in the cells."""
    fig, axes = plt.subplots(1, len(grids), figsize=(5.2 * len(grids), 4.2), squeeze=False, layout="constrained")
    for ax, (title, grid) in zip(axes[0], grids.items()):
        rate = 100 * np.asarray(grid.rate[outcome], dtype=float)
        im = ax.imshow(np.ma.masked_invalid(rate), origin="lower", aspect="auto", vmin=0, vmax=100,
                       cmap="viridis" if outcome == "success" else "magma")
        plt.colorbar(im, ax=ax, shrink=0.85, label=f"{outcome} rate (%)")
        ax.set_xticks(range(len(grid.x_values)), [f"{v:g}" for v in grid.x_values], rotation=45, fontsize=7)
        ax.set_yticks(range(len(grid.y_values)), [f"{v:g}" for v in grid.y_values], fontsize=7)
        for (j, i), v in np.ndenumerate(rate):
            if np.isfinite(v):
                ax.text(i, j, f"{v:.0f}", ha="center", va="center", fontsize=6, color="w" if v < 60 else "k")
        ax.set_xlabel(_label(grid.x_name))
        ax.set_ylabel(_label(grid.y_name))
        ax.set_title(title, fontsize=9)
    return _save(fig, path)


def rate_curve_figure(curve: dict[str, Any], path: str | Path) -> Path:
    """Success, crash and timeout rate against one swept value, Wilson bars on success."""
    fig, ax = plt.subplots(figsize=(5.5, 3.8), layout="constrained")
    x = np.asarray(curve["x_values"], dtype=float)
    sr = np.asarray(curve["success_rate"], dtype=float)
    err = np.nan_to_num([sr - np.asarray(curve["ci_low"]), np.asarray(curve["ci_high"]) - sr])
    ax.errorbar(x, 100 * sr, yerr=100 * err, fmt="o-", color="tab:green", capsize=3, label="success")
    ax.plot(x, 100 * np.asarray(curve["crash_rate"]), "s--", color="tab:red", label="crash")
    ax.plot(x, 100 * np.asarray(curve["timeout_rate"]), "^--", color="tab:orange", label="timeout")
    ax.set_xlabel(_label(curve["x"]))
    ax.set_ylabel("rate (%)")
    ax.set_ylim(-3, 103)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def envelope_figure(envelope: dict[str, Any], path: str | Path) -> Path:
    """Polar ground-speed envelope (mean, 10-90 % band) against heading relative to the wind,
    mirrored onto the full circle; 0 deg = downwind, pointing up."""
    fig = plt.figure(figsize=(5.5, 5.5), layout="constrained")
    ax = fig.add_subplot(projection="polar")
    ax.set_theta_zero_location("N")
    mid = np.radians(centres(envelope["heading_edges_deg"]))
    for key, stats in envelope["w_ref"].items():
        mean = np.array([np.nan if v is None else v for v in stats["mean"]], dtype=float)
        lo = np.array([np.nan if v is None else v for v in stats["p10"]], dtype=float)
        hi = np.array([np.nan if v is None else v for v in stats["p90"]], dtype=float)
        theta = np.concatenate([mid, 2 * np.pi - mid[::-1]])
        line = ax.plot(theta, np.concatenate([mean, mean[::-1]]), label=f"w_ref = {key} m/s")[0]
        ax.fill_between(theta, np.concatenate([lo, lo[::-1]]), np.concatenate([hi, hi[::-1]]),
                        color=line.get_color(), alpha=0.15)
    ax.set_title("ground speed (m/s) vs heading relative to the wind", fontsize=9)
    ax.legend(fontsize=8, loc="lower left", bbox_to_anchor=(-0.1, -0.15))
    return _save(fig, path)


def eta_epsilon_figure(density: dict[str, Any], path: str | Path) -> Path:
    """Log-scaled joint density of (eta, epsilon) with contours."""
    fig, ax = plt.subplots(figsize=(5.5, 4.5), layout="constrained")
    if density["samples"] >= 2:
        d = np.asarray(density["density"], dtype=float)
        logd = np.ma.masked_invalid(np.log10(np.where(d > 0, d, np.nan)))
        xe, ye = np.asarray(density["eta_edges"]), np.asarray(density["epsilon_edges"])
        mesh = ax.pcolormesh(xe, ye, logd, cmap="magma", shading="flat")
        plt.colorbar(mesh, ax=ax, label="log10 density")
        if np.isfinite(logd.filled(np.nan)).sum() >= 4:
            ax.contour(centres(xe), centres(ye), logd.filled(logd.min()), levels=4, colors="w", linewidths=0.7)
    else:
        ax.text(0.5, 0.5, "no samples", ha="center", transform=ax.transAxes)
    ax.set_xlabel(r"$\eta$ = harvest / drag loss")
    ax.set_ylabel(r"$\epsilon$ = progress / ground path")
    return _save(fig, path)

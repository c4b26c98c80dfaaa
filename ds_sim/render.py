"""Drawing flights for Gymnasium's ``render_mode`` ("rgb_array" and "human").

A :class:`FlightRenderer` records the flights of the first K slots of a
:class:`ds_sim.batch.SoaringBatch` (K = 1 for the single env) and draws each as one frame: the
ground track (x, y in m, Earth frame, seen from above) with the start, the
target and its success circle and an arrow along the wind (``psi_w``, labelled with w_ref in
m/s), and the altitude z (m) over the episode's time (s) with the shear layer, z0 +- 2 delta
(logistic and modulated winds), and z_min.

matplotlib is imported only when a renderer is built (a render mode is set): ``import ds_sim`` and
``render_mode=None`` do not load it. Frames come from the Agg canvas, independent of the
interactive backend; "human" shows them in a pyplot window at the env's ``render_fps``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ds_sim.config import EnvConfig, GliderParams

if TYPE_CHECKING:
    from ds_sim.batch import SoaringBatch

RENDER_MODES = ["human", "rgb_array"]
RENDER_FPS = 1.0 / GliderParams().t_decision  # Hz, one frame per decision of the default glider (~16.9 Hz)
FRAME_SIZE = (640, 320)  # px (width, height) of one flight's frame
SHEAR_BAND = 2.0  # the shear layer is drawn as z0 +- SHEAR_BAND delta
ARROW = 16.0  # points, length of the wind arrow
_DPI = 80


def check_render_mode(render_mode: str | None) -> None:
    """Raise ``ValueError`` unless ``render_mode`` is None or one of :data:`RENDER_MODES`."""
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode must be None or one of {RENDER_MODES}, got {render_mode!r}")


@dataclass
class FlightTrace:
    """One episode's flight so far: times (s), positions (m, Earth frame), the target's position
    at each time (m) and the episode's wind (w_ref m/s, psi_w rad, z0 m, delta m)."""

    w_ref: float
    psi_w: float
    z0: float
    delta: float
    time: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    z: list[float] = field(default_factory=list)
    target_x: list[float] = field(default_factory=list)
    target_y: list[float] = field(default_factory=list)

    @classmethod
    def start(cls, batch: SoaringBatch, slot: int) -> "FlightTrace":
        """A trace holding the current (reset) state of ``slot``."""
        wind = batch.episodes.wind_params
        trace = cls(float(wind.w_ref[slot]), float(wind.psi_w[slot]), float(wind.z0[slot]), float(wind.delta[slot]))
        trace.append(batch, slot)
        return trace

    def append(self, batch: SoaringBatch, slot: int) -> None:
        """Add the current state of ``slot``."""
        ep = batch.episodes
        tx, ty = batch.target()
        self.time.append(float(ep.time[slot]))
        self.x.append(float(ep.state[3, slot]))
        self.y.append(float(ep.state[4, slot]))
        self.z.append(float(ep.state[5, slot]))
        self.target_x.append(float(tx[slot]))
        self.target_y.append(float(ty[slot]))


class FlightRenderer:
    """Records the flights of slots 0 .. K-1 of a batch and draws them (see module docstring).

    ``slots`` is K. Call :meth:`restart` after a reset
    and :meth:`record` after every decision; :meth:`frames` gives one (H, W, 3) uint8 frame per
    recorded slot, :meth:`show` puts a frame in the "human" window.
    """

    def __init__(self, config: EnvConfig, slots: int) -> None:
        if slots < 1:
            raise ValueError(f"render needs at least one slot to draw, got {slots}")
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.patches import Circle

        self.slots = slots
        self.fps = 1.0 / config.glider.t_decision
        self.layered = config.wind in ("logistic", "modulated")
        self.traces: list[FlightTrace] = []
        self._window: Any = None
        # One figure, its artists made once and refilled for every frame (a fresh figure per
        # frame costs ~2x the drawing).
        self.figure = Figure(figsize=(FRAME_SIZE[0] / _DPI, FRAME_SIZE[1] / _DPI), dpi=_DPI)
        self.canvas = FigureCanvasAgg(self.figure)
        self.figure.subplots_adjust(left=0.09, right=0.98, bottom=0.14, top=0.9, wspace=0.3)
        track, height = self.figure.subplots(1, 2, gridspec_kw={"width_ratios": [1.0, 1.3]})
        track.set_aspect("equal", adjustable="datalim")
        track.set(xlabel="x (m)", ylabel="y (m)")
        height.set(xlabel="t (s)", ylabel="z (m)")
        self.track, self.height = track, height
        (self.path,) = track.plot([], [], color="tab:blue", lw=1.2)
        (self.start,) = track.plot([], [], "o", color="tab:blue", ms=4)
        (self.target,) = track.plot([], [], "*", color="tab:red", ms=10)
        self.circle = track.add_patch(Circle((0.0, 0.0), config.target_radius, fill=False, color="tab:red",
                                             lw=0.8, ls=":"))
        # the wind arrow: tail fixed in the corner, head ARROW points away along psi_w
        self.arrow = track.annotate("", xy=(0.1, 0.86), xycoords="axes fraction", xytext=(ARROW, 0.0),
                                    textcoords="offset points",
                                    arrowprops={"arrowstyle": "<-", "color": "tab:green", "lw": 1.5})
        self.wind_label = track.text(0.03, 0.03, "", transform=track.transAxes, color="tab:green", fontsize=8)
        self.band = height.axhspan(0.0, 1.0, color="tab:green", alpha=0.15, lw=0, visible=self.layered,
                                   label=f"shear layer z0 +- {SHEAR_BAND:g} delta")
        self.layer_middle = height.axhline(0.0, color="tab:green", lw=0.8, ls="--", visible=self.layered)
        height.axhline(config.z_min, color="tab:red", lw=0.8, label="z_min")
        (self.altitude,) = height.plot([], [], color="tab:blue", lw=1.0)
        height.legend(loc="upper right", fontsize=7, frameon=False)
        self.title = self.figure.suptitle("", fontsize=9)

    def restart(self, batch: SoaringBatch, index: np.ndarray | None = None) -> None:
        """Begin new traces for the recorded slots in ``index`` (all recorded slots if None)."""
        if index is None or not self.traces:
            self.traces = [FlightTrace.start(batch, i) for i in range(min(self.slots, batch.num_envs))]
            return
        for i in index[index < len(self.traces)]:
            self.traces[i] = FlightTrace.start(batch, int(i))

    def record(self, batch: SoaringBatch, ended: np.ndarray | None = None) -> None:
        """After a decision: extend the slots' traces, then restart those in ``ended`` (slot
        indices whose episode ended and was reset in the same step, as in the vector env)."""
        for i, trace in enumerate(self.traces):
            trace.append(batch, i)
        if ended is not None and ended.size:
            self.restart(batch, ended)

    def frames(self) -> tuple[np.ndarray, ...]:
        """One (H, W, 3) uint8 frame per recorded slot."""
        return tuple(self._draw(trace) for trace in self.traces)

    def _draw(self, trace: FlightTrace) -> np.ndarray:
        tx, ty = trace.target_x[-1], trace.target_y[-1]
        self.path.set_data(trace.x, trace.y)
        self.start.set_data(trace.x[:1], trace.y[:1])
        self.target.set_data([tx], [ty])
        self.circle.set_center((tx, ty))
        self.arrow.xyann = (ARROW * math.cos(trace.psi_w), ARROW * math.sin(trace.psi_w))
        self.wind_label.set_text(f"wind {trace.w_ref:.1f} m/s")
        if self.layered:
            low = trace.z0 - SHEAR_BAND * trace.delta
            self.band.set_y(low)
            self.band.set_height(2.0 * SHEAR_BAND * trace.delta)
            self.layer_middle.set_ydata([trace.z0, trace.z0])
        self.altitude.set_data(trace.time, trace.z)
        self.track.relim()  # the track, start, target and its circle
        self.track.autoscale_view()
        self.height.set_ylim(0.0, max(max(trace.z), trace.z0 + SHEAR_BAND * trace.delta) * 1.05)
        self.height.set_xlim(0.0, max(trace.time[-1], 1.0))
        distance = math.hypot(tx - trace.x[-1], ty - trace.y[-1])
        self.title.set_text(f"t = {trace.time[-1]:.2f} s, {distance:.0f} m to the target")
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()

    def show(self, frame: np.ndarray) -> None:
        """Put ``frame`` in the "human" window (opened on first use) and wait one frame period."""
        import matplotlib.pyplot as plt

        if self._window is None or not plt.fignum_exists(self._window.figure.number):
            fig, ax = plt.subplots(figsize=(frame.shape[1] / _DPI, frame.shape[0] / _DPI), dpi=_DPI)
            ax.set_axis_off()
            fig.subplots_adjust(0, 0, 1, 1)
            self._window = ax.imshow(frame)
            plt.show(block=False)
        else:
            self._window.set_data(frame)
        plt.pause(1.0 / self.fps)

    def close(self) -> None:
        """Close the "human" window, if one is open."""
        if self._window is not None:
            import matplotlib.pyplot as plt

            plt.close(self._window.figure)
            self._window = None


def tile(frames: tuple[np.ndarray, ...]) -> np.ndarray:
    """Frames of equal shape in one near-square grid (rows filled first; empty cells white)."""
    cols = math.ceil(math.sqrt(len(frames)))
    rows = math.ceil(len(frames) / cols)
    h, w, c = frames[0].shape
    grid = np.full((rows * h, cols * w, c), 255, dtype=np.uint8)
    for k, frame in enumerate(frames):
        r, q = divmod(k, cols)
        grid[r * h:(r + 1) * h, q * w:(q + 1) * w] = frame
    return grid


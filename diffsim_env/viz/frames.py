"""RGB frames of the robot seen from above, for ``render_mode="rgb_array"`` and ``"human"``.

The figure and its artists are created once; :meth:`TopViewRenderer.draw` only moves them
and renders with Agg, so a frame costs a few milliseconds and the same state always gives
the same pixels.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle
from matplotlib.ticker import MultipleLocator

from diffsim_env.problem import ProblemLike, load_problem
from diffsim_env.viz.report import draw_environment, view_box

__all__ = ["TopViewRenderer"]

_FIG_INCHES = 4.0  # a power of two, so size / 4 * 4 == size exactly in floating point


def _grid_step(span: float) -> float:
    """A 1-2-5 grid spacing giving about 4 to 10 lines over ``span`` metres."""
    raw = max(span, 1e-6) / 6.0
    exp = np.floor(np.log10(raw))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * 10.0**exp >= raw:
            return float(m * 10.0**exp)
    return float(10.0 ** (exp + 1))


def _corner_text(ax: Any, y: float, va: str, **style: Any) -> Any:
    """An empty text at the left edge of ``ax``, at height ``y`` of it, above the drawing."""
    return ax.text(0.01, y, "", transform=ax.transAxes, ha="left", va=va, zorder=9, **style)


class TopViewRenderer:
    """Draws top-view frames of one problem: environment, reference, robot, estimate, trace.

    Args:
        problem: a :class:`~diffsim_env.Problem` or anything
            :func:`~diffsim_env.load_problem` accepts.
        human: also show the frames in a window (interactive ``pyplot``; needs a display
            unless pyplot falls back to a non-interactive backend).
        size: the frame's width and height in pixels.

    The view is fixed at construction (the reference path, waypoints, start, goal and
    obstacles, or the whole environment when it is not much larger); it grows only when the
    robot, estimate or trace leave it, so it depends on the drawn state alone.
    """

    def __init__(self, problem: ProblemLike, human: bool = False, size: int = 480) -> None:
        size = int(size)
        if size < 16:
            raise ValueError(f"size: must be >= 16 pixels, got {size}")
        self.problem = load_problem(problem)
        self.human = bool(human)
        self.size = size
        pdict = self.problem.to_dict()
        ref = self.problem.reference()
        rx = np.asarray(ref["x"], dtype=float)
        ry = np.asarray(ref["y"], dtype=float)
        self._radius = float(self.problem.robot_radius)
        self._base_view = view_box(pdict, [(rx, ry)], square=True, min_pad=4.0 * self._radius)
        self._view: tuple[float, float, float, float] | None = None

        dpi = size / _FIG_INCHES
        if self.human:
            import matplotlib.pyplot as plt

            self._plt: Any = plt
            plt.ion()
            fig = plt.figure(figsize=(_FIG_INCHES, _FIG_INCHES), dpi=dpi)
            self._fig: Figure | None = fig
        else:
            self._plt = None
            fig = Figure(figsize=(_FIG_INCHES, _FIG_INCHES), dpi=dpi)
            FigureCanvasAgg(fig)
            self._fig = fig

        ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
        self._ax = ax
        ax.set_aspect("equal", adjustable="box")
        ax.tick_params(
            which="both", length=0, labelbottom=False, labelleft=False, bottom=False, left=False
        )
        for spine in ax.spines.values():
            spine.set_visible(False)
        ax.set_facecolor("white")
        draw_environment(ax, pdict, labels=False)
        ax.plot(rx, ry, color="0.45", linestyle="--", linewidth=1.0, zorder=2)
        wps = [w for w in pdict.get("planner", {}).get("waypoints", []) if len(w) >= 2]
        if wps:
            ax.plot(
                [w[0] for w in wps],
                [w[1] for w in wps],
                "s",
                color="tab:purple",
                markersize=3.5,
                zorder=3,
            )
        goal = pdict.get("goal")
        if goal is not None and len(goal) >= 2:
            ax.plot(goal[0], goal[1], "*", color="tab:red", markersize=9, zorder=3)

        (self._trace,) = ax.plot([], [], color="tab:blue", linewidth=1.2, zorder=4)
        self._body = Circle(
            (0.0, 0.0),
            self._radius,
            facecolor="tab:blue",
            edgecolor="navy",
            alpha=0.85,
            linewidth=1.0,
            zorder=6,
        )
        ax.add_patch(self._body)
        (self._heading,) = ax.plot(
            [], [], color="white", linewidth=2.0, zorder=7, solid_capstyle="round"
        )
        self._est_body = Circle(
            (0.0, 0.0),
            self._radius,
            fill=False,
            edgecolor="tab:orange",
            linewidth=1.0,
            zorder=8,
        )
        ax.add_patch(self._est_body)
        (self._est_heading,) = ax.plot([], [], color="tab:orange", linewidth=1.0, zorder=8)
        self._scale = _corner_text(ax, 0.01, "bottom", fontsize=6, color="0.35")
        self._status = _corner_text(
            ax,
            0.99,
            "top",
            fontsize=7,
            family="monospace",
            color="0.15",
            bbox=dict(boxstyle="round,pad=0.3", facecolor="white", edgecolor="0.7", alpha=0.85),
        )
        self._status.set_visible(False)
        self._set_view(self._base_view)
        if self.human:
            fig.canvas.draw_idle()
            self._plt.show(block=False)

    def _set_view(self, view: tuple[float, float, float, float]) -> None:
        if view == self._view:
            return
        self._view = view
        x0, x1, y0, y1 = view
        self._ax.set_xlim(x0, x1)
        self._ax.set_ylim(y0, y1)
        step = _grid_step(x1 - x0)
        self._ax.xaxis.set_major_locator(MultipleLocator(step))
        self._ax.yaxis.set_major_locator(MultipleLocator(step))
        self._ax.grid(True, color="0.88", linewidth=0.6, zorder=0)
        self._ax.set_axisbelow(True)
        self._scale.set_text(f"grid {step:g} m")

    def _view_for(self, pts: np.ndarray) -> tuple[float, float, float, float]:
        """The base view, grown (keeping it square) to hold the points ``pts`` (N x 2)."""
        x0, x1, y0, y1 = self._base_view
        ok = np.all(np.isfinite(pts), axis=1) if pts.size else np.zeros(0, dtype=bool)
        if not ok.any():
            return self._base_view
        p = pts[ok]
        m = 2.0 * self._radius
        px0, py0 = float(p[:, 0].min()) - m, float(p[:, 1].min()) - m
        px1, py1 = float(p[:, 0].max()) + m, float(p[:, 1].max()) + m
        if px0 >= x0 and px1 <= x1 and py0 >= y0 and py1 <= y1:
            return self._base_view
        x0, x1 = min(x0, px0), max(x1, px1)
        y0, y1 = min(y0, py0), max(y1, py1)
        side = max(x1 - x0, y1 - y0) * 1.05
        cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        return cx - side / 2, cx + side / 2, cy - side / 2, cy + side / 2

    def draw(
        self,
        pose: Sequence[float],
        estimate: Sequence[float] | None = None,
        trace: Sequence[Sequence[float]] = (),
        status: str | None = None,
    ) -> np.ndarray:
        """Render one frame and return it as an RGB ``uint8`` array of shape (size, size, 3).

        Args:
            pose: the true pose ``(x, y, theta)``: a disc of the robot's radius with a
                heading line.
            estimate: the estimated pose ``(x, y, theta)`` (an orange outline of the robot
                with a heading tick), or ``None`` to hide it.
            trace: past true positions ``[(x, y), ...]``, drawn as a line.
            status: a line of text drawn in the top-left corner (the environments give the
                time and the running tracking cost), or ``None`` for none.
        """
        fig = self._fig
        if fig is None:
            raise RuntimeError("TopViewRenderer: draw() after close()")
        r = self._radius
        x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
        self._body.set_center((x, y))
        self._heading.set_data([x, x + r * np.cos(th)], [y, y + r * np.sin(th)])
        pts = [(x, y)]
        if estimate is not None:
            ex, ey, eth = float(estimate[0]), float(estimate[1]), float(estimate[2])
            self._est_body.set_center((ex, ey))
            self._est_body.set_visible(True)
            self._est_heading.set_data(
                [ex, ex + 1.6 * r * np.cos(eth)], [ey, ey + 1.6 * r * np.sin(eth)]
            )
            self._est_heading.set_visible(True)
            pts.append((ex, ey))
        else:
            self._est_body.set_visible(False)
            self._est_heading.set_visible(False)
        tr = np.asarray(trace, dtype=float) if len(trace) else np.zeros((0, 2))
        tr = tr[:, :2] if tr.ndim == 2 and tr.shape[1] >= 2 else tr.reshape(-1, 2)
        self._trace.set_data(tr[:, 0], tr[:, 1])
        self._set_view(self._view_for(np.vstack([np.asarray(pts, dtype=float), tr])))
        self._status.set_visible(status is not None)
        self._status.set_text(status or "")

        canvas = fig.canvas
        canvas.draw()
        frame = self._grab(canvas)
        if self.human:
            canvas.draw_idle()
            self._plt.pause(0.001)
        return frame

    def _grab(self, canvas: Any) -> np.ndarray:
        """The rendered canvas as (size, size, 3) uint8 (nearest-neighbour resampled when a
        window's canvas has another size, e.g. after a resize or on a HiDPI screen)."""
        if hasattr(canvas, "buffer_rgba"):
            buf = np.asarray(canvas.buffer_rgba())
        else:  # a non-Agg interactive canvas: render a copy with Agg
            import io

            fig = self._fig
            assert fig is not None
            bio = io.BytesIO()
            fig.savefig(bio, format="rgba", dpi=fig.dpi)
            w, h = (int(v) for v in fig.bbox.size)
            buf = np.frombuffer(bio.getvalue(), dtype=np.uint8).reshape(h, w, 4)
        rgb = buf[:, :, :3]
        h, w = rgb.shape[:2]
        if (h, w) != (self.size, self.size):
            rows = np.minimum((np.arange(self.size) * h) // self.size, h - 1)
            cols = np.minimum((np.arange(self.size) * w) // self.size, w - 1)
            rgb = rgb[rows][:, cols]
        return np.array(rgb, dtype=np.uint8, order="C", copy=True)

    def close(self) -> None:
        """Release the figure (and close its window in human mode); safe to call twice."""
        fig, self._fig = self._fig, None
        if fig is None:
            return
        if self.human and self._plt is not None:
            self._plt.close(fig)
        else:
            fig.clear()

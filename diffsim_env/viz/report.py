"""Multi-page PDF reports of a simulation and of a plan, drawn with matplotlib (Agg).

Everything here uses :class:`matplotlib.figure.Figure` objects with their own
:class:`~matplotlib.backends.backend_agg.FigureCanvasAgg`, never the ``pyplot`` global
state, so nothing leaks between calls and the functions can run in threads.

Example::

    import diffsim_env
    from diffsim_env.viz.report import write_plan_pdf, write_simulation_pdf

    problem = diffsim_env.load_problem("obstacles")
    sim = diffsim_env.Simulator(problem, seed=0)
    metrics = sim.run()
    write_simulation_pdf("sim.pdf", sim.log(), problem, metrics)   # -> 7 pages
    write_plan_pdf("plan.pdf", problem)                             # -> 5 pages
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

import diffsim_env._core as _core
from diffsim_env.problem import ProblemLike, load_problem

__all__ = [
    "PLAN_PAGES",
    "SIMULATION_PAGES",
    "draw_environment",
    "view_box",
    "wrap_angle",
    "write_plan_pdf",
    "write_simulation_pdf",
]

#: Titles of the pages of :func:`write_simulation_pdf`, in order (always all of them).
SIMULATION_PAGES: tuple[str, ...] = (
    "summary",
    "pose against time",
    "XY path",
    "wheel speeds",
    "body speeds",
    "estimation error",
    "tracking error",
)

#: The page :func:`write_simulation_pdf` adds after the others when given MPC's predictions.
MPC_PAGE = "MPC's predicted horizon"

#: Titles of the pages of :func:`write_plan_pdf`, in order (always all of them).
PLAN_PAGES: tuple[str, ...] = (
    "planned path",
    "heading",
    "curvature",
    "velocities",
    "accelerations",
)

_PAGE_SIZE = (11.69, 8.27)  # A4 landscape, inches

# Colours used consistently across pages.
_C_REF = "0.35"
_C_TRUE = "tab:blue"
_C_EST = "tab:orange"
_C_CMD = "tab:green"
_C_ERR = "tab:red"
_C_WP = "tab:purple"
_C_OBST = "0.55"


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Angles wrapped to ``[-pi, pi)`` by the core (element-wise; NaN stays NaN)."""
    return _core.wrap_angle(np.asarray(a, dtype=float))


def _unwrap_near(theta: np.ndarray, ref0: float | None = None) -> np.ndarray:
    """``theta`` unwrapped (NaN-safe) and shifted by a multiple of 2 pi to start near ``ref0``."""
    out = np.array(theta, dtype=float, copy=True)
    ok = np.isfinite(out)
    if not ok.any():
        return out
    out[ok] = np.unwrap(out[ok])
    if ref0 is not None and np.isfinite(ref0):
        first = out[ok][0]
        out[ok] += 2.0 * np.pi * np.round((ref0 - first) / (2.0 * np.pi))
    return out


def _new_figure(right: float = 0.97, hspace: float = 0.12) -> Figure:
    """An A4-landscape page with fixed margins (no layout engine: it would double the time)."""
    fig = Figure(figsize=_PAGE_SIZE)
    FigureCanvasAgg(fig)
    fig.subplots_adjust(left=0.08, right=right, bottom=0.07, top=0.92, hspace=hspace, wspace=0.08)
    return fig


def _arr(log: Mapping[str, Any], key: str, n: int) -> np.ndarray:
    """``log[key]`` as a float array of length ``n`` (NaN if the signal is missing)."""
    if key in log:
        a = np.asarray(log[key], dtype=float).reshape(-1)
        if a.size == n:
            return a
    return np.full(n, np.nan)


def _legend_above_data(ax: Axes) -> None:
    """A one-row legend in headroom added above the curves, so that it never covers them."""
    handles = ax.get_legend_handles_labels()[0]
    if not handles:
        return
    lo, hi = ax.get_ylim()
    if np.isfinite(lo) and np.isfinite(hi) and hi > lo:
        # The legend row takes about 0.2 in of the axes' height; reserve that plus a margin.
        height_in = ax.get_position().height * ax.figure.get_figheight()
        frac = min(0.6, max(0.18, 0.32 / max(height_in, 0.5)))
        ax.set_ylim(lo, hi + (hi - lo) * frac / (1.0 - frac))
    ax.legend(
        loc="upper center",
        ncol=len(handles),
        fontsize="small",
        framealpha=0.9,
        borderaxespad=0.2,
        columnspacing=1.2,
        handlelength=1.8,
    )


def _finish(ax: Axes, ylabel: str, xlabel: str | None = "time t [s]", legend: bool = True) -> None:
    ax.set_ylabel(ylabel)
    if xlabel:
        ax.set_xlabel(xlabel)
    ax.grid(True, alpha=0.35)
    if legend:
        _legend_above_data(ax)


def _pose(p: Sequence[float] | None) -> tuple[float, float, float | None] | None:
    """``[x, y]`` or ``[x, y, heading]`` as ``(x, y, heading or None)``."""
    if p is None or len(p) < 2:
        return None
    h = float(p[2]) if len(p) >= 3 and p[2] is not None else None
    return float(p[0]), float(p[1]), h


def _obstacle_extent(ob: Mapping[str, Any]) -> tuple[float, float, float, float] | None:
    c = ob.get("center")
    if c is None or len(c) < 2:
        return None
    cx, cy = float(c[0]), float(c[1])
    if "radius" in ob:
        r = float(ob["radius"])
        return cx - r, cx + r, cy - r, cy + r
    s = ob.get("size")
    if s is None or len(s) < 2:
        return None
    hx, hy = 0.5 * float(s[0]), 0.5 * float(s[1])
    return cx - hx, cx + hx, cy - hy, cy + hy


def view_box(
    pdict: Mapping[str, Any],
    points: Iterable[tuple[np.ndarray, np.ndarray]] = (),
    square: bool = False,
    min_pad: float = 0.1,
) -> tuple[float, float, float, float]:
    """Plot limits ``(xmin, xmax, ymin, ymax)`` for a top view of a problem.

    The content is the start, goal, waypoints, obstacles and the given ``points`` (pairs of
    x and y arrays; NaNs ignored). When the environment bounds are not much larger than the
    content (at most 2.5 times in each direction) the whole bounds are shown; otherwise the
    view is zoomed onto the content, so a small path in a large arena stays readable.
    ``square`` widens the shorter side so that the box has equal sides.
    """
    xs: list[float] = []
    ys: list[float] = []
    for p in (
        pdict.get("start"),
        pdict.get("goal"),
        *pdict.get("planner", {}).get("waypoints", []),
    ):
        q = _pose(p)
        if q is not None:
            xs.append(q[0])
            ys.append(q[1])
    env = pdict.get("environment", {})
    for ob in env.get("obstacles", []):
        e = _obstacle_extent(ob)
        if e is not None:
            xs += [e[0], e[1]]
            ys += [e[2], e[3]]
    for px, py in points:
        px = np.asarray(px, dtype=float)
        py = np.asarray(py, dtype=float)
        ok = np.isfinite(px) & np.isfinite(py)
        if ok.any():
            xs += [float(px[ok].min()), float(px[ok].max())]
            ys += [float(py[ok].min()), float(py[ok].max())]
    if not xs:
        xs, ys = [-1.0, 1.0], [-1.0, 1.0]
    x0, x1, y0, y1 = min(xs), max(xs), min(ys), max(ys)
    pad = max(min_pad, 0.08 * max(x1 - x0, y1 - y0))
    x0, x1, y0, y1 = x0 - pad, x1 + pad, y0 - pad, y1 + pad
    lo, hi = env.get("min"), env.get("max")
    if lo is not None and hi is not None and len(lo) >= 2 and len(hi) >= 2:
        bx0, by0, bx1, by1 = float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])
        if bx1 - bx0 <= 2.5 * (x1 - x0) and by1 - by0 <= 2.5 * (y1 - y0):
            bpad = 0.03 * max(bx1 - bx0, by1 - by0)
            x0, x1 = min(x0, bx0 - bpad), max(x1, bx1 + bpad)
            y0, y1 = min(y0, by0 - bpad), max(y1, by1 + bpad)
    if square:
        side = max(x1 - x0, y1 - y0)
        cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        x0, x1, y0, y1 = cx - side / 2, cx + side / 2, cy - side / 2, cy + side / 2
    return x0, x1, y0, y1


def draw_environment(ax: Axes, pdict: Mapping[str, Any], labels: bool = True) -> list[Any]:
    """Draw the environment bounds (a rectangle) and the obstacles of a problem dict on ``ax``.

    Boxes (``center`` + ``size``, any z ignored) become rectangles, circles (``center`` +
    ``radius``) circles. Returns the artists added. With ``labels`` the bounds and the first
    obstacle get legend labels.
    """
    env = pdict.get("environment", {})
    artists: list[Any] = []
    lo, hi = env.get("min"), env.get("max")
    if lo is not None and hi is not None and len(lo) >= 2 and len(hi) >= 2:
        w, h = float(hi[0]) - float(lo[0]), float(hi[1]) - float(lo[1])
        label = f"bounds [{lo[0]:g}, {hi[0]:g}] x [{lo[1]:g}, {hi[1]:g}] m" if labels else None
        rect = Rectangle(
            (float(lo[0]), float(lo[1])),
            w,
            h,
            fill=False,
            edgecolor="k",
            linewidth=1.5,
            label=label,
            zorder=1,
        )
        ax.add_patch(rect)
        artists.append(rect)
    first = True
    for ob in env.get("obstacles", []):
        c = ob.get("center")
        if c is None or len(c) < 2:
            continue
        label = "obstacle" if labels and first else None
        style = dict(facecolor=_C_OBST, edgecolor="0.25", alpha=0.6, label=label, zorder=1)
        if "radius" in ob:
            patch = Circle((float(c[0]), float(c[1])), float(ob["radius"]), **style)
        else:
            e = _obstacle_extent(ob)
            if e is None:
                continue
            patch = Rectangle((e[0], e[2]), e[1] - e[0], e[3] - e[2], **style)
        ax.add_patch(patch)
        artists.append(patch)
        first = False
    return artists


def _draw_markers(ax: Axes, pdict: Mapping[str, Any], arrow_len: float) -> None:
    """Start, goal, numbered waypoints and heading arrows for those that have a heading."""
    ax_, ay_, au, av = [], [], [], []
    wps = [_pose(w) for w in pdict.get("planner", {}).get("waypoints", [])]
    wps = [w for w in wps if w is not None]
    if wps:
        ax.plot(
            [w[0] for w in wps],
            [w[1] for w in wps],
            "s",
            color=_C_WP,
            markersize=7,
            linestyle="none",
            label="waypoints",
            zorder=5,
        )
        for i, w in enumerate(wps, start=1):
            ax.annotate(
                str(i),
                (w[0], w[1]),
                textcoords="offset points",
                xytext=(6, 6),
                fontsize=8,
                color=_C_WP,
                zorder=6,
            )
    start, goal = _pose(pdict.get("start")), _pose(pdict.get("goal"))
    if start is not None:
        ax.plot(
            start[0],
            start[1],
            "o",
            markerfacecolor="none",
            markeredgecolor="tab:green",
            markeredgewidth=2.0,
            markersize=13,
            label="start",
            zorder=6,
        )
    if goal is not None:
        ax.plot(goal[0], goal[1], "*", color="tab:red", markersize=14, label="goal", zorder=6)
    for p in (*wps, start, goal):
        if p is not None and p[2] is not None:
            ax_.append(p[0])
            ay_.append(p[1])
            au.append(arrow_len * np.cos(p[2]))
            av.append(arrow_len * np.sin(p[2]))
    if ax_:
        ax.quiver(
            ax_,
            ay_,
            au,
            av,
            angles="xy",
            scale_units="xy",
            scale=1.0,
            color="k",
            width=0.004,
            zorder=7,
            label="given heading",
        )


def _path_axes(
    ax: Axes, pdict: Mapping[str, Any], points: Iterable[tuple[np.ndarray, np.ndarray]]
) -> float:
    """Set up a top-view axes (environment, limits, aspect); returns a good arrow length."""
    x0, x1, y0, y1 = view_box(pdict, points)
    env = pdict.get("environment", {})
    lo, hi = env.get("min"), env.get("max")
    if lo is not None and hi is not None and len(lo) >= 2 and len(hi) >= 2:
        inside = x0 <= lo[0] and hi[0] <= x1 and y0 <= lo[1] and hi[1] <= y1
        if not inside:
            ax.set_title(
                "zoomed onto the path: the environment bounds lie outside the view",
                fontsize="small",
                color="0.3",
            )
    draw_environment(ax, pdict)
    # Equal scales, the view widened along one axis so that it fills the axes' box (the page).
    pos = ax.get_position()
    box_aspect = (pos.width * ax.figure.get_figwidth()) / (pos.height * ax.figure.get_figheight())
    dx, dy = x1 - x0, y1 - y0
    if dx > 0 and dy > 0:
        if dx / dy < box_aspect:
            grow = 0.5 * (dy * box_aspect - dx)
            x0, x1 = x0 - grow, x1 + grow
        else:
            grow = 0.5 * (dx / box_aspect - dy)
            y0, y1 = y0 - grow, y1 + grow
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.35)
    return 0.06 * max(x1 - x0, y1 - y0)


def _fmt_metric(key: str, value: Any) -> str:
    units = {"rms_pos": " m", "final_error": " m", "rms_heading": " rad"}
    if isinstance(value, bool | np.bool_) or key == "collided":
        return "yes" if bool(value) else "no"
    if key == "ticks":
        return f"{int(value)}"
    try:
        return f"{float(value):.4g}{units.get(key, '')}"
    except (TypeError, ValueError):
        return str(value)


def _metrics_lines(metrics: Mapping[str, Any]) -> list[str]:
    width = max((len(k) for k in metrics), default=0)
    return [f"{k:<{width}}  {_fmt_metric(k, v)}" for k, v in metrics.items()]


def _problem_lines(pdict: Mapping[str, Any], problem: Any) -> list[str]:
    planner = pdict.get("planner", {})
    robot = pdict.get("robot", {})
    est = pdict.get("estimator", {})
    env = pdict.get("environment", {})
    lines = [
        f"sim_time       {pdict.get('sim_time', float('nan')):g} s"
        f"   (time_step {pdict.get('time_step', float('nan')):g} s, {problem.n_ticks} ticks)",
        f"planner        {len(planner.get('waypoints', []))} waypoints,"
        f" time {planner.get('time', float('nan')):g} s",
        f"start          {list(pdict.get('start', []))}",
        f"goal           {list(pdict.get('goal', []))}",
        f"environment    min {list(env.get('min', []))}, max {list(env.get('max', []))},"
        f" {len(env.get('obstacles', []))} obstacles",
        f"robot          wheel_radius {robot.get('wheel_radius', float('nan')):g} m,"
        f" base_diameter {robot.get('base_diameter', float('nan')):g} m,\n"
        f"               max_wheel_speed {problem.max_wheel_speed:g} rad/s,"
        f" radius {problem.robot_radius:g} m",
        f"estimator      {est.get('type', '?')}"
        + (" (extended Kalman filter)" if est.get("type") == "kf" else "")
        + (" (dead reckoning)" if est.get("type") == "dr" else ""),
    ]
    return lines


def _first_collision(log: Mapping[str, Any], n: int) -> int | None:
    c = _arr(log, "collided", n)
    hit = np.flatnonzero(c > 0.5)
    return int(hit[0]) if hit.size else None


# ---------------------------------------------------------------------------------------------
# simulation report pages
# ---------------------------------------------------------------------------------------------


def feasibility(problem: Any) -> dict[str, Any]:
    """What the reference asks of the robot against what it can do (``Problem.feasibility``,
    computed in the core): peak speeds, wheel speeds and the largest heading step between two
    reference samples, each with the robot's limit."""
    return problem.feasibility()


def feasibility_warnings(f: Mapping[str, Any]) -> list[str]:
    """Plain warnings for a reference the robot cannot follow: too fast for its wheels, or
    turning faster between two samples than it can in a tick (a cusp)."""
    out = []
    if f["too_fast"]:
        out.append(
            f"The robot cannot follow this reference. The reference needs wheel speeds up to "
            f"{f['ref_wheel_speed']:.0f} rad/s (it drives at up to {f['ref_speed']:.2f} m/s, "
            f"and turns), but the wheels top out at {f['max_wheel_speed']:g} rad/s "
            f"(max_wheel_speed; {f['robot_speed']:.2f} m/s straight ahead): the wheels saturate and the robot falls behind, "
            f"so a large tracking error is what this problem is set up to show, not a bug. Give "
            f"the planner more time (planner.time) or the robot faster wheels to follow it "
            f"(the bundled problem 'feasible' is this path on a robot that can)."
        )
    if f["turns_too_fast"]:
        out.append(
            f"The reference turns faster than the robot can: its heading changes by "
            f"{f['heading_step']:.2f} rad between two samples (at t = "
            f"{f['heading_step_time']:.2f} s), while the robot turns at most "
            f"{f['heading_step_limit']:.2f} rad in a tick (2 r max_wheel_speed / L x "
            f"time_step), so no controller can follow it there (a step near pi is a cusp: the "
            f"path reverses). Give the planner more time, the robot faster wheels, or move the "
            f"waypoints that make the path turn back."
        )
    return out


def _problem_paragraph(pdict: Mapping[str, Any], problem: Any) -> str:
    planner = pdict.get("planner", {})
    robot = pdict.get("robot", {})
    est = pdict.get("estimator", {})
    env = pdict.get("environment", {})
    kind = {"kf": "an extended Kalman filter", "dr": "dead reckoning"}.get(
        str(est.get("type")), str(est.get("type", "?"))
    )
    n_obst = len(env.get("obstacles", []))
    return (
        f"A differential-drive robot (wheel radius {robot.get('wheel_radius', float('nan')):g} m, "
        f"base {robot.get('base_diameter', float('nan')):g} m, wheels up to "
        f"{problem.max_wheel_speed:g} rad/s, motor lag {robot.get('time_constant', 0.0):g} s, "
        f"wheel slip up to {robot.get('slip_r', 0.0):g} / {robot.get('slip_l', 0.0):g}) follows "
        f"a quintic spline from {list(pdict.get('start', []))} through "
        f"{len(planner.get('waypoints', []))} waypoints to {list(pdict.get('goal', []))} "
        f"planned over {planner.get('time', float('nan')):g} s, simulated for "
        f"{pdict.get('sim_time', float('nan')):g} s in ticks of "
        f"{pdict.get('time_step', float('nan')):g} s. Its controller sees the pose through "
        f"{kind}; "
        + (f"{n_obst} obstacles" if n_obst else "no obstacles")
        + " stand in the way."
        + (" The task and robot are drawn at random per seed." if pdict.get("randomize") else "")
    )


def _page_summary(
    title: str,
    pdict: Mapping[str, Any],
    problem: Any,
    metrics: Mapping[str, Any],
    n: int,
    collision: int | None,
    t: np.ndarray,
    has_predictions: bool,
) -> Figure:
    import textwrap

    fig = _new_figure()
    ax = fig.add_subplot()
    ax.set_axis_off()
    ax.text(0.0, 1.02, title, fontsize=20, weight="bold", va="top", transform=ax.transAxes)
    y = 0.94
    para = textwrap.fill(_problem_paragraph(pdict, problem), 120)
    ax.text(0.0, y, para, fontsize=10.5, va="top", transform=ax.transAxes)
    y -= 0.035 * (para.count("\n") + 1) + 0.03
    for warning in feasibility_warnings(feasibility(problem)):
        wrapped = textwrap.fill("Warning: " + warning, 118)
        ax.text(
            0.0,
            y,
            wrapped,
            fontsize=10.5,
            va="top",
            color="#8b0000",
            transform=ax.transAxes,
            bbox=dict(boxstyle="round,pad=0.5", facecolor="#fdecea", edgecolor="#c0392b"),
        )
        y -= 0.035 * (wrapped.count("\n") + 1) + 0.05
    lines = ["Episode metrics", "", *_metrics_lines(metrics)]
    lines += ["", f"logged ticks   {n}"]
    if collision is not None:
        lines.append(f"first collision at tick {collision} (t = {t[collision]:.2f} s)")
    lines += ["", "Pages", ""]
    pages = (*SIMULATION_PAGES, MPC_PAGE) if has_predictions else SIMULATION_PAGES
    lines += [f"{i}. {p}" for i, p in enumerate(pages, 1)]
    ax.text(
        0.0, y, "\n".join(lines), family="monospace", fontsize=10, va="top", transform=ax.transAxes
    )
    ax.text(
        0.38,
        y,
        "\n".join(["Problem", "", *_problem_lines(pdict, problem)]),
        family="monospace",
        fontsize=9,
        va="top",
        transform=ax.transAxes,
    )
    return fig


def _page_pose(title: str, log: Mapping[str, Any], n: int) -> Figure:
    t = _arr(log, "t", n)
    fig = _new_figure()
    axes = fig.subplots(3, 1, sharex=True)
    ref_th = _arr(log, "ref_theta", n)
    ref0 = float(ref_th[0]) if n else None
    series = (
        ("x", "x [m]", _arr(log, "ref_x", n), _arr(log, "x", n), _arr(log, "est_x", n)),
        ("y", "y [m]", _arr(log, "ref_y", n), _arr(log, "y", n), _arr(log, "est_y", n)),
        (
            "theta",
            "heading theta [rad] (unwrapped)",
            ref_th,
            _unwrap_near(_arr(log, "theta", n), ref0),
            _unwrap_near(_arr(log, "est_theta", n), ref0),
        ),
    )
    for ax, (_name, ylabel, ref, true, est) in zip(axes, series, strict=True):
        ax.plot(t, ref, color=_C_REF, linestyle="--", linewidth=1.5, label="reference")
        ax.plot(t, true, color=_C_TRUE, linewidth=1.5, label="true")
        ax.plot(t, est, color=_C_EST, linewidth=1.0, linestyle="-.", label="estimate")
        _finish(ax, ylabel, xlabel=None)
    axes[-1].set_xlabel("time t [s]")
    fig.suptitle(f"{title}: pose against time (true, reference, estimate)")
    return fig


def _page_path(
    title: str,
    log: Mapping[str, Any],
    pdict: Mapping[str, Any],
    problem: Any,
    n: int,
    collision: int | None,
) -> Figure:
    ref = problem.reference()
    x, y = _arr(log, "x", n), _arr(log, "y", n)
    ex, ey = _arr(log, "est_x", n), _arr(log, "est_y", n)
    rx, ry = np.asarray(ref["x"], dtype=float), np.asarray(ref["y"], dtype=float)
    fig = _new_figure(right=0.80)
    fig.subplots_adjust(left=0.06, bottom=0.07, top=0.94)
    ax = fig.add_subplot()
    arrow = _path_axes(ax, pdict, [(rx, ry), (x, y), (ex, ey)])
    ax.plot(rx, ry, color=_C_REF, linestyle="--", linewidth=1.5, label="reference path")
    ax.plot(x, y, color=_C_TRUE, linewidth=1.8, label="true path")
    ax.plot(ex, ey, color=_C_EST, linewidth=1.0, linestyle="-.", label="estimated path")
    _draw_markers(ax, pdict, arrow)
    if n:
        i = n - 1 if collision is None else collision
        if np.isfinite(x[i]) and np.isfinite(y[i]):
            ax.add_patch(
                Circle(
                    (x[i], y[i]),
                    problem.robot_radius,
                    fill=False,
                    linewidth=1.2,
                    edgecolor=_C_TRUE if collision is None else _C_ERR,
                    zorder=4,
                    label="robot footprint (final)" if collision is None else None,
                )
            )
    if collision is not None:
        t = _arr(log, "t", n)
        ax.plot(
            x[collision],
            y[collision],
            "X",
            color=_C_ERR,
            markersize=14,
            zorder=8,
            markeredgecolor="k",
            label=f"first collision (tick {collision}, t = {t[collision]:.2f} s)",
        )
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    fig.suptitle(f"{title}: XY path")
    return fig


def _page_wheels(title: str, log: Mapping[str, Any], problem: Any, n: int) -> Figure:
    t = _arr(log, "t", n)
    umax = float(problem.max_wheel_speed)
    fig = _new_figure(hspace=0.2)
    axes = fig.subplots(2, 1, sharex=True)
    for ax, side, key in zip(axes, ("right", "left"), ("ur", "ul"), strict=True):
        ax.plot(t, _arr(log, f"{key}_cmd", n), color=_C_CMD, linewidth=1.0, label="commanded")
        ax.plot(t, _arr(log, key, n), color=_C_TRUE, linewidth=1.5, label="actual (motor)")
        ax.axhline(umax, color="k", linestyle="--", linewidth=1.0, label=f"±{umax:g} rad/s limit")
        ax.axhline(-umax, color="k", linestyle="--", linewidth=1.0)
        ax.set_title(f"{side} wheel", fontsize="medium")
        _finish(ax, f"{side} wheel speed [rad/s]", xlabel=None)
    axes[-1].set_xlabel("time t [s]")
    fig.suptitle(f"{title}: wheel speeds, commanded and actual")
    return fig


def _top_speed_line(ax: Any, problem: Any) -> None:
    """The robot's top straight-line speed (the core's feasibility), dotted."""
    vmax = float(problem.feasibility()["robot_speed"])
    ax.axhline(
        vmax,
        color="k",
        linestyle=":",
        linewidth=1.0,
        label=f"max straight-line speed {vmax:.3g} m/s",
    )


def _page_body(title: str, log: Mapping[str, Any], problem: Any, n: int) -> Figure:
    t = _arr(log, "t", n)
    fig = _new_figure()
    axes = fig.subplots(2, 1, sharex=True)
    v_ref = np.hypot(_arr(log, "ref_vx", n), _arr(log, "ref_vy", n))
    axes[0].plot(t, v_ref, color=_C_REF, linestyle="--", linewidth=1.5, label="reference |v|")
    axes[0].plot(t, _arr(log, "v", n), color=_C_TRUE, linewidth=1.5, label="achieved v")
    _top_speed_line(axes[0], problem)
    _finish(axes[0], "speed v [m/s]", xlabel=None)
    axes[1].plot(
        t,
        _arr(log, "ref_omega", n),
        color=_C_REF,
        linestyle="--",
        linewidth=1.5,
        label="reference omega",
    )
    axes[1].plot(t, _arr(log, "w", n), color=_C_TRUE, linewidth=1.5, label="achieved omega")
    _finish(axes[1], "turn rate omega [rad/s]")
    fig.suptitle(f"{title}: body speed and turn rate against the reference")
    return fig


def _page_estimation(title: str, log: Mapping[str, Any], n: int, estimator: str) -> Figure:
    t = _arr(log, "t", n)
    # The core's est_err_*: the estimate minus the true pose it refers to (before the tick's
    # step), the heading wrapped.
    errs = (
        ("x", "x error [m]", _arr(log, "est_err_x", n), _arr(log, "P00", n)),
        ("y", "y error [m]", _arr(log, "est_err_y", n), _arr(log, "P11", n)),
        ("theta", "heading error [rad]", _arr(log, "est_err_theta", n), _arr(log, "P22", n)),
    )
    has_cov = any(np.isfinite(p).any() for *_, p in errs)
    fig = _new_figure()
    axes = fig.subplots(3, 1, sharex=True)
    for ax, (name, ylabel, err, var) in zip(axes, errs, strict=True):
        if has_cov:
            band = 3.0 * np.sqrt(np.clip(var, 0.0, None))
            ok = np.isfinite(band) & np.isfinite(err)
            inside = 100.0 * np.mean(np.abs(err[ok]) <= band[ok]) if ok.any() else float("nan")
            ax.fill_between(
                t,
                -band,
                band,
                color=_C_EST,
                alpha=0.2,
                linewidth=0,
                label=f"EKF ±3 sigma ({inside:.1f}% of ticks inside)",
            )
        ax.plot(t, err, color=_C_ERR, linewidth=1.2, label=f"estimate - true ({name})")
        ax.axhline(0.0, color="k", linewidth=0.6)
        _finish(ax, ylabel, xlabel=None)
    axes[-1].set_xlabel("time t [s]")
    if has_cov:
        note = "EKF 3-sigma band"
    elif estimator == "dr":
        note = "dead reckoning: no covariance"
    else:
        note = "no covariance logged"
    fig.suptitle(f"{title}: estimation error (estimate minus truth), {note}")
    return fig


def _page_tracking(
    title: str,
    log: Mapping[str, Any],
    metrics: Mapping[str, Any],
    n: int,
    collision: int | None,
) -> Figure:
    t = _arr(log, "t", n)
    # The errors of the tracking cost as the core pairs them (err_pos, err_heading): the pose
    # after tick k against the reference of its own time.
    pos_err = _arr(log, "err_pos", n)
    head_err = _arr(log, "err_heading", n)
    cost = _arr(log, "cost", n)
    fig = _new_figure()
    gs = fig.add_gridspec(3, 2, width_ratios=[4.0, 1.0])
    axes = [fig.add_subplot(gs[0, 0])]
    axes += [fig.add_subplot(gs[i, 0], sharex=axes[0]) for i in (1, 2)]
    for ax in axes[:2]:
        ax.tick_params(labelbottom=False)
    axes[0].plot(t, pos_err, color=_C_ERR, linewidth=1.3, label="|p_k - p_ref(t_k+1)|")
    _finish(axes[0], "position error [m]", xlabel=None)
    axes[1].plot(t, head_err, color=_C_ERR, linewidth=1.3, label="wrap(theta - theta_ref)")
    axes[1].axhline(0.0, color="k", linewidth=0.6)
    _finish(axes[1], "heading error [rad]", xlabel=None)
    axes[2].plot(t, cost, color="tab:brown", linewidth=1.3, label="per-tick cost")
    _finish(axes[2], "tracking cost [-]")
    if collision is not None:
        for ax in axes:
            ax.axvline(
                t[collision], color=_C_ERR, linestyle=":", linewidth=1.2, label="first collision"
            )
        axes[0].legend(loc="upper center", ncol=2, fontsize="small", framealpha=0.9)
    box = fig.add_subplot(gs[:, 1])
    box.set_axis_off()
    box.text(
        0.0,
        1.0,
        "Episode metrics\n\n" + "\n".join(_metrics_lines(metrics)),
        family="monospace",
        fontsize=9,
        va="top",
        ha="left",
        transform=box.transAxes,
        bbox=dict(boxstyle="round,pad=0.6", facecolor="0.95", edgecolor="0.6"),
    )
    fig.suptitle(f"{title}: tracking error")
    return fig


def write_simulation_pdf(
    path: str | os.PathLike,
    log: Mapping[str, Any],
    problem: ProblemLike,
    metrics: Mapping[str, Any],
    title: str | None = None,
    predictions: Sequence[tuple[int, np.ndarray]] | None = None,
) -> int:
    """Write the report of one simulated episode as a multi-page PDF at ``path``.

    Args:
        path: the PDF file to write (overwritten).
        log: :meth:`Simulator.log() <diffsim_env.Simulator.log>`, a dict of 1-D arrays of
            the signals of :func:`diffsim_env.signals`, one row per tick (a missing signal is
            drawn as empty).
        problem: the problem that was simulated (a :class:`~diffsim_env.Problem`, or anything
            :func:`~diffsim_env.load_problem` accepts).
        metrics: the episode metrics (:meth:`Simulator.run() <diffsim_env.Simulator.run>`).
        title: the report title (default ``"diffsim simulation"``); also the PDF's Title.
        predictions: for an MPC controller, ``(tick, poses)`` pairs: the ``(N, 3)`` poses
            its solve at that tick predicted (:attr:`Simulator.mpc_prediction`); drawn on an
            eighth page, :data:`MPC_PAGE`.

    Returns:
        The number of pages written, ``len(SIMULATION_PAGES)`` = 7 (8 with predictions):

        1. summary: the title, the episode metrics and the problem's main parameters;
        2. pose against time: x, y and (unwrapped) theta, true, reference and estimate;
        3. XY path: reference, true and estimated paths, numbered waypoints, heading arrows,
           start and goal, bounds and obstacles, the first collision if any;
        4. wheel speeds: commanded and actual for the right and left wheel, with the
           ±max_wheel_speed limit;
        5. body speeds: achieved v and omega against the reference;
        6. estimation error: estimate minus truth for x, y and wrapped theta, with the EKF's
           ±3 sigma band (the dead-reckoning estimator has no covariance: error only);
        7. tracking error: position error, wrapped heading error and per-tick cost, with the
           metrics in a text box.
    """
    prob = load_problem(problem)
    pdict = prob.to_dict()
    title = title or "diffsim simulation"
    t_all = np.asarray(log.get("t", np.zeros(0)), dtype=float).reshape(-1)
    n = int(t_all.size)
    collision = _first_collision(log, n)
    builders = (
        lambda: _page_summary(
            title, pdict, prob, metrics, n, collision, _arr(log, "t", n), bool(predictions)
        ),
        lambda: _page_pose(title, log, n),
        lambda: _page_path(title, log, pdict, prob, n, collision),
        lambda: _page_wheels(title, log, prob, n),
        lambda: _page_body(title, log, prob, n),
        lambda: _page_estimation(
            title,
            log,
            n,
            str(pdict.get("estimator", {}).get("type", "")),
        ),
        lambda: _page_tracking(title, log, metrics, n, collision),
    )
    assert len(builders) == len(SIMULATION_PAGES)
    if predictions:
        builders += (lambda: _page_predictions(title, log, prob, n, predictions),)
    return _write_pages(path, builders, title, "diffsim simulation report")


def _page_predictions(
    title: str,
    log: Mapping[str, Any],
    problem: Any,
    n: int,
    predictions: Sequence[tuple[int, np.ndarray]],
) -> Figure:
    """The XY path with MPC's predicted poses over its horizon at a few ticks."""
    ref = problem.reference()
    x, y = _arr(log, "x", n), _arr(log, "y", n)
    ex, ey = _arr(log, "est_x", n), _arr(log, "est_y", n)
    fig = _new_figure(right=0.80)
    fig.subplots_adjust(left=0.06, bottom=0.07, top=0.94)
    ax = fig.add_subplot()
    ax.plot(ref["x"], ref["y"], color=_C_REF, linestyle="--", linewidth=1.2, label="reference")
    ax.plot(x, y, color=_C_TRUE, linewidth=1.2, alpha=0.6, label="true path")
    colors = ("#d62728", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2")
    for (k, poses), c in zip(predictions, colors * len(predictions), strict=False):
        poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        if not poses.size or not 0 <= k < n:
            continue
        px = np.concatenate([[ex[k]], poses[:, 0]])
        py = np.concatenate([[ey[k]], poses[:, 1]])
        t = _arr(log, "t", n)[k]
        ax.plot(
            px,
            py,
            "-o",
            color=c,
            markersize=2.5,
            linewidth=1.6,
            label=f"predicted at t = {t:.2f} s ({len(poses)} ticks)",
        )
        ax.plot(ex[k], ey[k], "s", color=c, markersize=6)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    fig.suptitle(f"{title}: {MPC_PAGE} (squares: the estimate it started from)")
    return fig


# ---------------------------------------------------------------------------------------------
# plan report pages
# ---------------------------------------------------------------------------------------------


def _page_plan_path(title: str, ref: Mapping[str, np.ndarray], pdict: Mapping[str, Any]) -> Figure:
    t = np.asarray(ref["t"], dtype=float)
    rx, ry = np.asarray(ref["x"], dtype=float), np.asarray(ref["y"], dtype=float)
    fig = _new_figure(right=0.78)
    ax = fig.add_subplot()
    arrow = _path_axes(ax, pdict, [(rx, ry)])
    ax.plot(rx, ry, color=_C_TRUE, linewidth=1.8, label="planned path")
    if t.size:
        whole = np.arange(0.0, t[-1] + 1e-9, 1.0)
        idx = np.clip(np.searchsorted(t, whole - 1e-9), 0, t.size - 1)
        ax.plot(rx[idx], ry[idx], "o", color=_C_TRUE, markersize=4, label="every 1 s")
        for i in idx:
            ax.annotate(
                f"{t[i]:.0f} s",
                (rx[i], ry[i]),
                textcoords="offset points",
                xytext=(4, -10),
                fontsize=7,
                color=_C_TRUE,
            )
    _draw_markers(ax, pdict, arrow)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    length = float(np.sum(np.hypot(np.diff(rx), np.diff(ry)))) if rx.size > 1 else 0.0
    planner = pdict.get("planner", {})
    fig.suptitle(
        f"{title}: planned path ({len(planner.get('waypoints', []))} waypoints, "
        f"time {planner.get('time', float('nan')):g} s, length {length:.3g} m)"
    )
    return fig


def _closest_pass(rx: np.ndarray, ry: np.ndarray, x: float, y: float, after: int) -> int:
    """Index where the path, from ``after`` on, first passes (nearly) closest to ``(x, y)``.

    Waypoints are visited in order and a path may cross itself (a figure eight passes its
    start again), so this takes the first local minimum of the distance whose value is
    within a small tolerance of the smallest distance left.
    """
    n = rx.size
    lo = min(max(after, 0), n - 1)
    d = np.hypot(rx[lo:] - x, ry[lo:] - y)
    if not np.isfinite(d).any():
        return lo
    span = float(np.nanmax(np.hypot(rx - rx[0], ry - ry[0]))) if n else 0.0
    near = np.flatnonzero(d <= np.nanmin(d) + max(1e-3, 0.02 * span))
    j = int(near[0])
    while j + 1 < d.size and d[j + 1] <= d[j]:
        j += 1
    return lo + j


def _page_plan_heading(
    title: str, ref: Mapping[str, np.ndarray], pdict: Mapping[str, Any]
) -> Figure:
    t = np.asarray(ref["t"], dtype=float)
    th = np.asarray(ref["theta"], dtype=float)
    fig = _new_figure()
    ax = fig.add_subplot()
    ax.plot(t, th, color=_C_TRUE, linewidth=1.5, label="planned heading theta")
    for key, ti, marker, color in (("start", 0, "o", "tab:green"), ("goal", -1, "*", "tab:red")):
        p = _pose(pdict.get(key))
        if p is not None and p[2] is not None and t.size:
            h = th[ti] + float(wrap_angle(p[2] - th[ti]))
            ax.plot(t[ti], h, marker, color=color, markersize=11, label=f"{key} heading")
    rx, ry = np.asarray(ref["x"], dtype=float), np.asarray(ref["y"], dtype=float)
    wt, wh, first, after = [], [], True, 1
    for i, w in enumerate(pdict.get("planner", {}).get("waypoints", []), start=1):
        q = _pose(w)
        if q is None or not t.size:
            continue
        j = _closest_pass(rx, ry, q[0], q[1], after)
        after = j + 1
        if q[2] is not None:
            wt.append(t[j])
            wh.append(th[j] + float(wrap_angle(q[2] - th[j])))
        ax.axvline(
            t[j],
            color=_C_WP,
            linestyle=":",
            linewidth=0.9,
            label="path closest to waypoint (numbered)" if first else None,
        )
        ax.annotate(
            str(i),
            (t[j], 1.0),
            xycoords=("data", "axes fraction"),
            textcoords="offset points",
            xytext=(3, -12),
            fontsize=8,
            color=_C_WP,
        )
        first = False
    if wt:
        ax.plot(wt, wh, "s", color=_C_WP, markersize=7, label="waypoint heading")
    _finish(ax, "heading theta [rad] (unwrapped)")
    fig.suptitle(f"{title}: planned heading against time")
    return fig


def _page_plan_curvature(title: str, ref: Mapping[str, np.ndarray]) -> Figure:
    t = np.asarray(ref["t"], dtype=float)
    k = np.asarray(ref["kappa"], dtype=float)
    fig = _new_figure()
    ax = fig.add_subplot()
    ax.plot(t, k, color=_C_TRUE, linewidth=1.5, label="curvature kappa")
    ax.axhline(0.0, color="k", linewidth=0.6)
    if np.isfinite(k).any():
        kmax = float(np.nanmax(np.abs(k)))
        note = f"max |kappa| = {kmax:.3g} 1/m" + (
            f" (min turning radius {1.0 / kmax:.3g} m)" if kmax > 0 else ""
        )
    else:
        note = "no curvature"
    _finish(ax, "curvature kappa [1/m]")
    fig.suptitle(f"{title}: planned curvature against time; {note}")
    return fig


def _page_plan_velocities(title: str, ref: Mapping[str, np.ndarray], problem: Any) -> Figure:
    t = np.asarray(ref["t"], dtype=float)
    v = np.asarray(ref["v"], dtype=float)
    om = np.asarray(ref["omega"], dtype=float)
    umax = float(problem.max_wheel_speed)
    fig = _new_figure()
    axes = fig.subplots(3, 1, sharex=True)
    axes[0].plot(t, ref["vx"], color="tab:blue", linewidth=1.2, label="vx")
    axes[0].plot(t, ref["vy"], color="tab:orange", linewidth=1.2, label="vy")
    axes[0].plot(t, v, color="k", linewidth=1.5, label="v (speed)")
    _top_speed_line(axes[0], problem)
    _finish(axes[0], "velocity [m/s]", xlabel=None)
    axes[1].plot(t, om, color="tab:green", linewidth=1.5, label="omega")
    axes[1].axhline(0.0, color="k", linewidth=0.6)
    _finish(axes[1], "turn rate omega [rad/s]", xlabel=None)
    # The wheel speeds the reference needs of the true robot, as the core computes them.
    axes[2].plot(
        t, ref["ur"], color="tab:red", linewidth=1.2, label="right wheel (v + omega b/2) / r"
    )
    axes[2].plot(
        t, ref["ul"], color="tab:purple", linewidth=1.2, label="left wheel (v - omega b/2) / r"
    )
    axes[2].axhline(umax, color="k", linestyle="--", linewidth=1.0, label=f"±{umax:g} rad/s limit")
    axes[2].axhline(-umax, color="k", linestyle="--", linewidth=1.0)
    _finish(axes[2], "implied wheel speed [rad/s]", xlabel=None)
    axes[-1].set_xlabel("time t [s]")
    fig.suptitle(f"{title}: planned velocities against time")
    return fig


def _page_plan_accelerations(title: str, ref: Mapping[str, np.ndarray]) -> Figure:
    t = np.asarray(ref["t"], dtype=float)
    a_x, a_y = np.asarray(ref["ax"], dtype=float), np.asarray(ref["ay"], dtype=float)
    fig = _new_figure()
    ax = fig.add_subplot()
    ax.plot(t, a_x, color="tab:blue", linewidth=1.2, label="ax")
    ax.plot(t, a_y, color="tab:orange", linewidth=1.2, label="ay")
    ax.plot(t, np.hypot(a_x, a_y), color="k", linewidth=1.5, label="|a|")
    ax.axhline(0.0, color="k", linewidth=0.6)
    _finish(ax, "acceleration [m/s²]")
    fig.suptitle(f"{title}: planned accelerations against time")
    return fig


def write_plan_pdf(path: str | os.PathLike, problem: ProblemLike, title: str | None = None) -> int:
    """Write the planner's debug plots of ``problem`` (no simulation) as a PDF at ``path``.

    Args:
        path: the PDF file to write (overwritten).
        problem: a :class:`~diffsim_env.Problem` or anything
            :func:`~diffsim_env.load_problem` accepts; its :meth:`reference` is plotted.
        title: the title (default ``"diffsim plan"``); also the PDF's Title.

    Returns:
        The number of pages written, always ``len(PLAN_PAGES)`` = 5:

        1. planned path: the path with one dot a second, numbered waypoints, heading arrows,
           start, goal, bounds and obstacles;
        2. heading: theta against time, with the start, goal and waypoint headings (a
           waypoint's at the time the path passes closest to it);
        3. curvature: kappa against time;
        4. velocities: vx, vy, v; omega; and the implied wheel speeds against the limit;
        5. accelerations: ax, ay and |a| against time.
    """
    prob = load_problem(problem)
    pdict = prob.to_dict()
    ref = {k: np.asarray(v, dtype=float) for k, v in prob.reference().items()}
    title = title or "diffsim plan"
    builders = (
        lambda: _page_plan_path(title, ref, pdict),
        lambda: _page_plan_heading(title, ref, pdict),
        lambda: _page_plan_curvature(title, ref),
        lambda: _page_plan_velocities(title, ref, prob),
        lambda: _page_plan_accelerations(title, ref),
    )
    assert len(builders) == len(PLAN_PAGES)
    return _write_pages(path, builders, title, "diffsim planner report")


def _write_pages(path: str | os.PathLike, builders: Sequence[Any], title: str, subject: str) -> int:
    """Build each page in turn and append it to the PDF; returns the number of pages."""
    metadata = {
        "Title": title,
        "Subject": subject,
        "Creator": "diffsim_env.viz.report",
        "CreationDate": None,
    }
    pages = 0
    with PdfPages(os.fspath(path), metadata=metadata) as pdf:
        for build in builders:
            fig = build()
            pdf.savefig(fig)
            fig.clear()
            pages += 1
    return pages

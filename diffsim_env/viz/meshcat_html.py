"""An offline MeshCat 3D animation of one simulation, as a single self-contained HTML file.

The page embeds the MeshCat viewer JavaScript that the ``meshcat`` package ships and the scene
as MeshCat commands (msgpack, base64) that the page feeds to
``viewer.handle_command_bytearray``, the way meshcat-python's own ``static_html`` does. No
MeshCat server or ZMQ process is started: the commands are built with meshcat-python's own
classes and lowered to dicts here. The file opens from disk with no network.

Z is up; the simulation is planar in XY::

    from diffsim_env.viz.meshcat_html import write_meshcat_html

    sim = diffsim_env.Simulator(problem, seed=0)
    metrics = sim.run()
    write_meshcat_html("run.html", sim.log(), problem, metrics=metrics)
"""

from __future__ import annotations

import base64
import html
import itertools
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path as FsPath
from typing import Any

import meshcat.geometry as mg
import meshcat.transformations as tf
import numpy as np
import umsgpack
from meshcat.animation import Animation
from meshcat.commands import SetAnimation, SetObject, SetProperty, SetTransform
from meshcat.path import Path

__all__ = ["write_meshcat_html"]

# Colours (0xRRGGBB), shared by the scene and the legend.
_ROBOT = 0x1F77B4
_HEADING = 0xFFC107
_WHEEL = 0x222222
_GHOST = 0xFF7F0E
_REF_PATH = 0xFF7F0E
_TRUE_PATH = 0x1F77B4
_EST_PATH = 0xB9A3D6
_WAYPOINT = 0xD62728
_START = 0x2CA02C
_GOAL = 0xFFB000
_COLLISION = 0xFF0000
_OBSTACLE = 0x7A8B99
_GROUND = 0xF4F4EF
_GRID = 0xC9C9C2
_BOUNDS = 0x333333

_DEFAULT_OBSTACLE_HEIGHT = 0.1
_GHOST_OPACITY = 0.35
_LINE_Z = 0.003  # paths are drawn just above the ground to avoid z-fighting
_CAMERA_ELEVATION = math.radians(55.0)
_CAMERA_AZIMUTH = math.radians(-105.0)  # seen from the south, a little from the west
_CAMERA_FOV_DEG = 40.0  # vertical field of view (MeshCat's default 75 distorts a lot)

_REQUIRED_SIGNALS = ("t", "x", "y", "theta", "ref_x", "ref_y", "ref_theta")


class _At:
    """The minimal stand-in for a ``meshcat.Visualizer`` that ``Animation.at_frame`` needs."""

    __slots__ = ("path",)

    def __init__(self, path: Path) -> None:
        self.path = path


def _p(*entries: str) -> Path:
    """The MeshCat path ``/entries[0]/entries[1]/...``."""
    return Path(tuple(entries))


def _pose(x: float, y: float, theta: float, z: float = 0.0) -> np.ndarray:
    """Homogeneous transform of a planar pose (rotation ``theta`` about Z)."""
    m = tf.rotation_matrix(theta, [0.0, 0.0, 1.0])
    m[:3, 3] = [x, y, z]
    return m


def _translate(x: float, y: float, z: float) -> np.ndarray:
    return tf.translation_matrix([x, y, z])


# A meshcat Cylinder's axis is Y (three.js convention); this turns it to Z.
_Y_TO_Z = tf.rotation_matrix(math.pi / 2, [1.0, 0.0, 0.0])
# ... and this turns it to +X (the apex of a cone, at +Y, then points forward).
_Y_TO_X = tf.rotation_matrix(-math.pi / 2, [0.0, 0.0, 1.0])


def _lambert(color: int, opacity: float = 1.0) -> mg.MeshLambertMaterial:
    if opacity < 1.0:
        return mg.MeshLambertMaterial(color=color, opacity=opacity, depthWrite=False)
    return mg.MeshLambertMaterial(color=color)


def _polyline(xs: np.ndarray, ys: np.ndarray, z: float = _LINE_Z) -> mg.PointsGeometry:
    pts = np.vstack([xs, ys, np.full(len(xs), z)]).astype(np.float32)
    return mg.PointsGeometry(pts)


def _frame_indices(t: np.ndarray, fps: int) -> np.ndarray:
    """Indices of the ticks sampled at ``fps`` frames per second of sim time, last one included."""
    n = len(t)
    if n == 0:
        return np.zeros(0, dtype=int)
    targets = np.arange(t[0], t[-1], 1.0 / fps)
    idx = np.searchsorted(t, targets - 1e-9, side="left")
    idx = np.clip(idx, 0, n - 1)
    return np.unique(np.append(idx, n - 1))


def _nice_step(extent: float) -> float:
    """A grid spacing of 1, 2, 2.5 or 5 times a power of ten, about 12 cells over ``extent``."""
    raw = max(extent, 1e-6) / 12.0
    power = 10.0 ** math.floor(math.log10(raw))
    for mult in (1.0, 2.0, 2.5, 5.0, 10.0):
        if mult * power >= raw:
            return mult * power
    return 10.0 * power  # pragma: no cover


def _obstacle_z(ob: Mapping[str, Any]) -> tuple[float, float]:
    """An obstacle's (height, z of its centre): a given centre z, else sitting on the ground."""
    center = list(ob["center"])
    if ob.get("radius") is not None:
        height = _DEFAULT_OBSTACLE_HEIGHT
    else:
        size = list(ob["size"])
        height = float(size[2]) if len(size) > 2 else _DEFAULT_OBSTACLE_HEIGHT
    cz = float(center[2]) if len(center) > 2 else height / 2
    return height, cz


def _obstacle_commands(obstacles: Sequence[Mapping[str, Any]]) -> list[Any]:
    """Boxes and (for circles) upright cylinders under ``/meshcat/obstacles``."""
    cmds: list[Any] = []
    for i, ob in enumerate(obstacles):
        path = _p("meshcat", "obstacles", f"obstacle_{i}")
        cx, cy = float(ob["center"][0]), float(ob["center"][1])
        height, cz = _obstacle_z(ob)
        if ob.get("radius") is not None:
            geom: mg.Geometry = mg.Cylinder(height, float(ob["radius"]))
            pose = _translate(cx, cy, cz) @ _Y_TO_Z
        else:
            geom = mg.Box([float(ob["size"][0]), float(ob["size"][1]), height])
            pose = _translate(cx, cy, cz)
        cmds.append(SetObject(geom, _lambert(_OBSTACLE), path))
        cmds.append(SetTransform(pose, path))
    return cmds


def _robot_commands(
    root: str, robot_radius: float, wheel_radius: float, body_color: int, opacity: float
) -> list[Any]:
    """The robot's parts under ``/meshcat/<root>``, in the robot's frame (x forward, z up)."""
    cmds: list[Any] = []
    r = robot_radius
    wr = max(wheel_radius, 0.2 * r)
    body_h = max(0.03, 0.6 * r)
    body_bottom = 0.4 * wr
    body_top = body_bottom + body_h
    wheel_w = max(0.15 * r, 0.004)

    body = _p("meshcat", root, "body")
    cmds.append(SetObject(mg.Cylinder(body_h, r), _lambert(body_color, opacity), body))
    cmds.append(SetTransform(_translate(0.0, 0.0, body_bottom + body_h / 2) @ _Y_TO_Z, body))

    # A cone lying on top of the body, apex forward, shows the heading.
    cone_r = 0.35 * r
    cone_len = 0.9 * r
    heading = _p("meshcat", root, "heading")
    cone = mg.Cylinder(cone_len, radiusTop=0.0, radiusBottom=cone_r)
    cmds.append(SetObject(cone, _lambert(_HEADING, opacity), heading))
    cmds.append(SetTransform(_translate(0.5 * r, 0.0, body_top + 0.5 * cone_r) @ _Y_TO_X, heading))

    # Two wheels: a cylinder's axis is already Y, the wheel axle.
    for side, sign in (("left", 1.0), ("right", -1.0)):
        wheel = _p("meshcat", root, f"wheel_{side}")
        cmds.append(SetObject(mg.Cylinder(wheel_w, wr), _lambert(_WHEEL, opacity), wheel))
        cmds.append(SetTransform(_translate(0.0, sign * (r + wheel_w / 2), wr), wheel))
    return cmds


def _region_of_interest(
    log: Mapping[str, np.ndarray],
    env: Mapping[str, Any],
    extra_xy: list[tuple[float, float]],
    margin: float,
) -> tuple[float, float, float, float]:
    """The XY box that the camera frames: paths, waypoints and obstacles, within the bounds."""
    xs = [np.asarray(log["x"]), np.asarray(log["ref_x"])]
    ys = [np.asarray(log["y"]), np.asarray(log["ref_y"])]
    for ob in env.get("obstacles", []):
        cx, cy = float(ob["center"][0]), float(ob["center"][1])
        if ob.get("radius") is not None:
            hx = hy = float(ob["radius"])
        else:
            hx, hy = float(ob["size"][0]) / 2, float(ob["size"][1]) / 2
        xs.append(np.array([cx - hx, cx + hx]))
        ys.append(np.array([cy - hy, cy + hy]))
    if extra_xy:
        xs.append(np.array([p[0] for p in extra_xy]))
        ys.append(np.array([p[1] for p in extra_xy]))
    ax, ay = np.concatenate(xs), np.concatenate(ys)
    ok = np.isfinite(ax) & np.isfinite(ay)
    ax, ay = ax[ok], ay[ok]
    (bx0, by0), (bx1, by1) = env["min"], env["max"]
    if len(ax) == 0:
        return float(bx0), float(by0), float(bx1), float(by1)
    x0, x1 = float(ax.min()) - margin, float(ax.max()) + margin
    y0, y1 = float(ay.min()) - margin, float(ay.max()) + margin
    x0, y0 = max(x0, float(bx0)), max(y0, float(by0))
    x1, y1 = min(x1, float(bx1)), min(y1, float(by1))
    if x1 <= x0 or y1 <= y0:  # everything outside the bounds: frame the bounds
        return float(bx0), float(by0), float(bx1), float(by1)
    return x0, y0, x1, y1


def _camera_distance(
    corners: np.ndarray, direction: np.ndarray, aspect: float, fill: float = 0.92
) -> float:
    """The smallest distance along ``direction`` from the origin at which a camera looking at
    the origin sees every point of ``corners`` (N x 3) within ``fill`` of the frame."""
    forward = -direction
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    tan_half = math.tan(math.radians(_CAMERA_FOV_DEG) / 2)

    def fits(dist: float) -> bool:
        v = corners - dist * direction
        depth = v @ forward
        if np.any(depth <= 0.05):
            return False
        nx = (v @ right) / (depth * tan_half * aspect)
        ny = (v @ up) / (depth * tan_half)
        return bool(np.all(np.abs(nx) <= fill) and np.all(np.abs(ny) <= fill))

    lo, hi = 0.05, 1.0
    while not fits(hi) and hi < 1e4:
        hi *= 2.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if fits(mid) else (mid, hi)
    return hi


def _camera_commands(
    roi: tuple[float, float, float, float], height: float = 0.1, aspect: float = 4 / 3
) -> list[Any]:
    """Aim the camera at the middle of ``roi`` from above at an angle, just far enough to see
    the whole of it (up to ``height``) in a window of ``aspect`` or wider."""
    x0, y0, x1, y1 = roi
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    hx, hy = max(x1 - x0, 0.2) / 2, max(y1 - y0, 0.2) / 2
    corners = np.array(
        [[sx * hx, sy * hy, z] for sx in (-1, 1) for sy in (-1, 1) for z in (0, height)]
    )
    ce = math.cos(_CAMERA_ELEVATION)
    direction = np.array(
        [
            ce * math.cos(_CAMERA_AZIMUTH),
            ce * math.sin(_CAMERA_AZIMUTH),
            math.sin(_CAMERA_ELEVATION),
        ]
    )
    dist = _camera_distance(corners, direction, aspect)
    off = dist * direction
    # The viewer's orbit controls always look at the world origin (moving /Cameras/default
    # moves the camera but not what it looks at), so the scene under /meshcat, and the axes
    # triad marking its origin, are shifted to put the middle of ``roi`` there instead.
    # /Cameras/default/rotated is rotated +90 deg about X into three.js's Y-up frame:
    # a world offset (a, b, c) is (a, c, -b) there.
    shift = _translate(-cx, -cy, 0.0)
    camera = _p("Cameras", "default", "rotated", "<object>")
    return [
        SetTransform(shift, _p("meshcat")),
        SetTransform(shift @ _translate(0.0, 0.0, 0.004), _p("Axes")),  # just above the ground
        SetProperty("fov", _CAMERA_FOV_DEG, camera),
        SetProperty("far", max(100.0, 4.0 * dist), camera),
        SetProperty("position", [off[0], off[2], -off[1]], camera),
    ]


def _animation_command(log: Mapping[str, np.ndarray], idx: np.ndarray, fps: int) -> SetAnimation:
    t = np.asarray(log["t"], dtype=float)
    anim = Animation(default_framerate=fps)
    robot = _At(_p("meshcat", "robot"))
    ghost = _At(_p("meshcat", "ghost"))
    x, y, th = (np.asarray(log[k], dtype=float) for k in ("x", "y", "theta"))
    rx, ry, rth = (np.asarray(log[k], dtype=float) for k in ("ref_x", "ref_y", "ref_theta"))
    for i in idx:
        frame = float((t[i] - t[0]) * fps)  # keyframe times are in frames at the clip's fps
        with anim.at_frame(robot, frame) as f:
            f.set_transform(_pose(x[i], y[i], th[i]))
        with anim.at_frame(ghost, frame) as f:
            f.set_transform(_pose(rx[i], ry[i], rth[i]))
    return SetAnimation(anim, play=True, repetitions=1)


def _ground_commands(
    bounds: tuple[float, float, float, float], roi: tuple[float, float, float, float]
) -> list[Any]:
    """The ground, a grid on it (spaced for ``roi``) and the bounds' outline."""
    bx0, by0, bx1, by1 = bounds
    cmds: list[Any] = []
    # The viewer's own 20 m grid at the origin gives way to a ground within the bounds.
    cmds.append(SetProperty("visible", False, _p("Grid")))
    # The axes triad (hidden: its red X reads as a path; the controls can show it again).
    cmds.append(SetProperty("visible", False, _p("Axes")))
    cmds.append(SetProperty("top_color", [0.93, 0.95, 0.98], _p("Background")))
    cmds.append(SetProperty("bottom_color", [0.62, 0.68, 0.76], _p("Background")))

    ground = _p("meshcat", "ground")
    # Unlit, so that a large ground far from the viewer's lights is not shaded dark.
    ground_mat = mg.MeshBasicMaterial(color=_GROUND)
    cmds.append(SetObject(mg.Box([bx1 - bx0, by1 - by0, 0.01]), ground_mat, ground))
    cmds.append(SetTransform(_translate((bx0 + bx1) / 2, (by0 + by1) / 2, -0.005), ground))

    # The grid is spaced for ``roi`` and drawn around it (within the bounds), in short pieces:
    # long lines that pass far behind the camera may not be drawn at all by some renderers.
    ext = max(roi[2] - roi[0], roi[3] - roi[1])
    step = _nice_step(ext)
    gx0, gx1 = max(bx0, roi[0] - ext), min(bx1, roi[2] + ext)
    gy0, gy1 = max(by0, roi[1] - ext), min(by1, roi[3] + ext)
    while max(gx1 - gx0, gy1 - gy0) / step > 60:
        step *= 2
    gx = np.arange(math.ceil(gx0 / step - 1e-9) * step, gx1 + 1e-9, step)
    gy = np.arange(math.ceil(gy0 / step - 1e-9) * step, gy1 + 1e-9, step)
    # Piece boundaries along each direction, every few cells.
    cuts_x = np.unique(np.concatenate([[gx0, gx1], gx[::4]]))
    cuts_y = np.unique(np.concatenate([[gy0, gy1], gy[::4]]))
    ends: list[np.ndarray] = []
    for a, b in itertools.pairwise(cuts_y):  # lines x = const
        ends.append(np.column_stack([gx, np.full_like(gx, a), gx, np.full_like(gx, b)]))
    for a, b in itertools.pairwise(cuts_x):  # lines y = const
        ends.append(np.column_stack([np.full_like(gy, a), gy, np.full_like(gy, b), gy]))
    seg = np.concatenate(ends) if ends else np.zeros((0, 4))
    if len(seg):
        xs = seg[:, [0, 2]].ravel()  # endpoint pairs, one pair per segment
        ys = seg[:, [1, 3]].ravel()
        grid = mg.LineSegments(_polyline(xs, ys, 0.001), mg.LineBasicMaterial(color=_GRID))
        cmds.append(SetObject(grid, path=_p("meshcat", "grid")))
    outline = _polyline(
        np.array([bx0, bx1, bx1, bx0, bx0]), np.array([by0, by0, by1, by1, by0]), 0.002
    )
    cmds.append(
        SetObject(
            mg.Line(outline, mg.LineBasicMaterial(color=_BOUNDS)), path=_p("meshcat", "bounds")
        )
    )
    return cmds


def _path_commands(log: Mapping[str, np.ndarray]) -> list[Any]:
    """Lines of the estimate (when logged), the reference and, on top, the true trace."""
    paths = []
    if "est_x" in log and "est_y" in log:
        paths.append(("estimate_path", "est_x", "est_y", _EST_PATH))
    paths += [("reference_path", "ref_x", "ref_y", _REF_PATH), ("true_path", "x", "y", _TRUE_PATH)]
    cmds: list[Any] = []
    for k, (name, kx, ky, color) in enumerate(paths):
        xs, ys = np.asarray(log[kx], dtype=float), np.asarray(log[ky], dtype=float)
        ok = np.isfinite(xs) & np.isfinite(ys)
        if ok.sum() < 2:
            continue
        geom = _polyline(xs[ok], ys[ok], _LINE_Z + 0.001 * k)
        cmds.append(
            SetObject(
                mg.Line(geom, mg.LineBasicMaterial(color=color)), path=_p("meshcat", "paths", name)
            )
        )
    return cmds


def _marker_points(d: Mapping[str, Any]) -> list[tuple[str, int, float, float]]:
    """(name, colour, x, y) of the waypoints, the start and the goal."""
    out = []
    for i, wp in enumerate(d.get("planner", {}).get("waypoints", [])):
        out.append((f"waypoint_{i}", _WAYPOINT, float(wp[0]), float(wp[1])))
    for name, color in (("start", _START), ("goal", _GOAL)):
        pose = d.get(name)
        if pose is not None:
            out.append((name, color, float(pose[0]), float(pose[1])))
    return out


def _marker_commands(
    log: Mapping[str, np.ndarray], markers: list[tuple[str, int, float, float]], robot_radius: float
) -> list[Any]:
    """Spheres on the waypoints, start and goal, and a red one where each collision began."""
    cmds: list[Any] = []
    marker_r = max(0.4 * robot_radius, 0.01)
    for name, color, x, y in markers:
        path = _p("meshcat", "waypoints", name)
        cmds.append(SetObject(mg.Sphere(marker_r), _lambert(color), path))
        cmds.append(SetTransform(_translate(x, y, marker_r), path))
    if "collided" in log:
        c = np.asarray(log["collided"], dtype=float) > 0.5
        onsets = np.flatnonzero(c & ~np.concatenate([[False], c[:-1]]))
        xs, ys = np.asarray(log["x"], dtype=float), np.asarray(log["y"], dtype=float)
        for j, i in enumerate(onsets):
            path = _p("meshcat", "collisions", f"collision_{j}")
            cmds.append(SetObject(mg.Sphere(1.3 * robot_radius), _lambert(_COLLISION, 0.45), path))
            cmds.append(SetTransform(_translate(xs[i], ys[i], 0.5 * robot_radius), path))
    return cmds


def _scene_commands(
    log: Mapping[str, np.ndarray], problem: Any, fps: int = 50
) -> list[dict[str, Any]]:
    """The lowered MeshCat commands (dicts) that draw and animate the episode, in order.

    The last one is the ``set_animation``; nothing here talks to a MeshCat server.
    """
    if isinstance(fps, bool) or int(fps) != fps or fps <= 0:
        raise ValueError(f"fps: must be a positive integer, got {fps!r}")
    fps = int(fps)
    missing = [k for k in _REQUIRED_SIGNALS if k not in log]
    if missing:
        raise ValueError(f"log: missing signals {', '.join(missing)}")
    if len(log["t"]) == 0:
        raise ValueError("log: no ticks")

    d = problem.to_dict()
    env = d["environment"]
    robot_radius = float(problem.robot_radius)
    wheel_radius = float(d.get("robot", {}).get("wheel_radius", 0.3 * robot_radius))
    bounds = (
        float(env["min"][0]),
        float(env["min"][1]),
        float(env["max"][0]),
        float(env["max"][1]),
    )
    markers = _marker_points(d)
    margin = max(0.25, 3.0 * robot_radius)
    roi = _region_of_interest(log, env, [(m[2], m[3]) for m in markers], margin)

    cmds: list[Any] = _ground_commands(bounds, roi)
    cmds += _obstacle_commands(env.get("obstacles", []))
    cmds += _path_commands(log)
    cmds += _marker_commands(log, markers, robot_radius)

    # The robot and its translucent ghost on the reference, both at their first pose.
    cmds += _robot_commands("robot", robot_radius, wheel_radius, _ROBOT, 1.0)
    cmds += _robot_commands("ghost", robot_radius, wheel_radius, _GHOST, _GHOST_OPACITY)
    x, y, th = (float(log[k][0]) for k in ("x", "y", "theta"))
    rx, ry, rth = (float(log[k][0]) for k in ("ref_x", "ref_y", "ref_theta"))
    cmds.append(SetTransform(_pose(x, y, th), _p("meshcat", "robot")))
    cmds.append(SetTransform(_pose(rx, ry, rth), _p("meshcat", "ghost")))

    top = max([0.05] + [cz + h / 2 for h, cz in map(_obstacle_z, env.get("obstacles", []))])
    cmds += _camera_commands(roi, height=min(top, 2.0))
    cmds.append(
        _animation_command(log, _frame_indices(np.asarray(log["t"], dtype=float), fps), fps)
    )
    return [c.lower() for c in cmds]


def _pack(cmd: Mapping[str, Any]) -> str:
    """One lowered command as base64 msgpack (animation keys in single precision to save space)."""
    if cmd["type"] == "set_animation":
        data = umsgpack.packb(cmd, force_float_precision="single")
    else:
        data = umsgpack.packb(cmd)
    return base64.b64encode(data).decode("ascii")


def _viewer_js() -> str:
    """The MeshCat viewer bundle shipped by the ``meshcat`` package."""
    import meshcat

    js_path = os.path.join(os.path.dirname(meshcat.__file__), "viewer", "dist", "main.min.js")
    with open(js_path, encoding="utf-8") as f:
        js = f.read()
    # Keep the inline <script> unbroken whatever the bundle holds.
    return js.replace("</script", "<\\/script")


def _drawn_layers(cmds: Sequence[Mapping[str, Any]]) -> set[str]:
    """The legend entries that the scene of ``cmds`` holds."""
    paths = {c["path"] for c in cmds if c["type"] == "set_object"}
    layers = {"robot (true pose)", "ghost (reference)", "start / goal"}
    for prefix, name in (
        ("/meshcat/paths/reference_path", "reference path"),
        ("/meshcat/paths/true_path", "true path"),
        ("/meshcat/paths/estimate_path", "estimated path"),
        ("/meshcat/waypoints/waypoint_", "waypoints"),
        ("/meshcat/obstacles/", "obstacles"),
        ("/meshcat/collisions/", "collision"),
    ):
        if any(p.startswith(prefix) for p in paths):
            layers.add(name)
    return layers


def _hex(color: int) -> str:
    return f"#{color:06x}"


def _format_metric(value: Any) -> str:
    if isinstance(value, bool | np.bool_):
        return "yes" if value else "no"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        return f"{float(value):.4g}"
    return str(value)


def _overlay_html(
    title: str,
    metrics: Mapping[str, Any] | None,
    duration: float,
    n_ticks: int,
    drawn: set[str],
) -> str:
    """The title, metrics and legend (of the layers in ``drawn``) shown over the viewer."""
    legend = [
        ("robot (true pose)", _ROBOT),
        ("ghost (reference)", _GHOST),
        ("reference path", _REF_PATH),
        ("true path", _TRUE_PATH),
        ("estimated path", _EST_PATH),
        ("waypoints", _WAYPOINT),
        ("start / goal", _START),
        ("obstacles", _OBSTACLE),
        ("collision", _COLLISION),
    ]
    rows = "".join(
        f'<div><span class="sw" style="background:{_hex(c)}"></span>{html.escape(name)}</div>'
        for name, c in legend
        if name in drawn
    )
    metric_rows = ""
    if metrics:
        metric_rows = (
            "<table>"
            + "".join(
                f"<tr><td>{html.escape(str(k))}</td><td>{html.escape(_format_metric(v))}</td></tr>"
                for k, v in metrics.items()
            )
            + "</table>"
        )
    return (
        '<div id="diffsim-overlay">'
        f"<h1>{html.escape(title)}</h1>"
        f'<div class="info">{n_ticks} ticks, {duration:.2f} s &middot; '
        '<span id="diffsim-time">t = 0.00 s</span></div>'
        f"{metric_rows}"
        f'<div class="legend">{rows}</div>'
        '<div class="info">Drag to orbit, scroll to zoom; Open Controls &rarr; Animations to '
        "play, pause or scrub.</div>"
        "</div>"
    )


_STYLE = """
html, body { margin: 0; padding: 0; overflow: hidden; }
#meshcat-pane { width: 100vw; height: 100vh; overflow: hidden; }
#diffsim-overlay {
  position: absolute; left: 8px; top: 8px; max-width: 270px; padding: 6px 9px;
  background: rgba(255, 255, 255, 0.75); border-radius: 6px; color: #222;
  font: 11px/1.3 system-ui, -apple-system, "Segoe UI", sans-serif; pointer-events: none;
}
#diffsim-overlay h1 { font-size: 13px; margin: 0 0 3px 0; }
#diffsim-overlay table { border-collapse: collapse; margin: 4px 0; }
#diffsim-overlay td { padding: 0 8px 0 0; }
#diffsim-overlay td + td { text-align: right; font-variant-numeric: tabular-nums; }
#diffsim-overlay .legend {
  margin: 4px 0; display: grid; grid-template-columns: auto auto; column-gap: 10px;
}
#diffsim-overlay .sw {
  display: inline-block; width: 10px; height: 10px; margin-right: 6px; border-radius: 2px;
  vertical-align: -1px;
}
#diffsim-overlay .info { color: #555; margin: 2px 0; }
"""

# Decodes the embedded commands synchronously, in order, and shows the animation time.
_BOOT_JS = """
(function () {
  var pane = document.getElementById("meshcat-pane");
  var viewer = new MeshCat.Viewer(pane);
  window.viewer = viewer;
  var cmds = JSON.parse(document.getElementById("diffsim-commands").textContent);
  for (var i = 0; i < cmds.length; i++) {
    var bin = atob(cmds[i]);
    var bytes = new Uint8Array(bin.length);
    for (var j = 0; j < bin.length; j++) { bytes[j] = bin.charCodeAt(j); }
    viewer.handle_command_bytearray(bytes);
  }
  var label = document.getElementById("diffsim-time");
  function tick() {
    if (label && viewer.animator) {
      label.textContent = "t = " + Number(viewer.animator.time || 0).toFixed(2) + " s";
    }
    requestAnimationFrame(tick);
  }
  requestAnimationFrame(tick);
})();
"""


def write_meshcat_html(
    path: str | os.PathLike[str],
    log: Mapping[str, np.ndarray],
    problem: Any,
    fps: int = 50,
    title: str | None = None,
    *,
    metrics: Mapping[str, Any] | None = None,
) -> None:
    """Write a self-contained HTML file with a MeshCat 3D animation of one episode.

    ``log`` is :meth:`Simulator.log`'s dict of per-tick arrays (``t``, ``x``, ``y``, ``theta``,
    ``ref_x``, ``ref_y``, ``ref_theta``; ``est_x``/``est_y`` and ``collided`` are drawn when
    present) and ``problem`` the :class:`Problem` it ran. The scene has the ground, grid and
    bounds, the obstacles with their heights, the reference, true and estimated paths,
    waypoints, start and goal, collision markers, and the robot with a translucent ghost on
    the reference pose, both animated at ``fps`` frames per second of sim time (the last tick
    always included) and played on open, with MeshCat's animation controls. ``title`` names
    the page and the overlay; ``metrics`` (e.g. what :meth:`Simulator.run` returned) is listed
    in it. The page needs no network and no server. Raises ``ValueError`` on a bad ``fps`` or
    a log without the signals above.
    """
    cmds = _scene_commands(log, problem, fps)
    packed = [_pack(c) for c in cmds]
    t = np.asarray(log["t"], dtype=float)
    duration = float(t[-1] - t[0])
    page_title = title if title is not None else "diffsim simulation"
    doc = "".join(
        [
            '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n',
            f"<title>{html.escape(page_title)}</title>\n",
            f"<style>{_STYLE}</style>\n</head>\n<body>\n",
            '<div id="meshcat-pane"></div>\n',
            _overlay_html(page_title, metrics, duration, len(t), _drawn_layers(cmds)),
            '\n<script type="application/json" id="diffsim-commands">',
            json.dumps(packed, separators=(",", ":")),
            "</script>\n<script>\n",
            _viewer_js(),
            "\n</script>\n<script>",
            _BOOT_JS,
            "</script>\n</body>\n</html>\n",
        ]
    )
    FsPath(path).write_text(doc, encoding="utf-8")

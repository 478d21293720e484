"""The offline MeshCat HTML animation: its content, and that it renders in headless Chromium.

The browser test needs ``chromium`` on PATH (Debian: ``apt-get install -y chromium``). Without
it the test is skipped, unless ``DIFFSIM_REQUIRE_CHROMIUM=1`` (as in CI), when it fails.
"""

from __future__ import annotations

import base64
import json
import os
import re
import shutil
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import umsgpack

import diffsim_env
from diffsim_env.viz import meshcat_html
from diffsim_env.viz.meshcat_html import write_meshcat_html

FPS = 50
PROBLEM = "obstacles"

# Headless Chromium flag sets that can give WebGL without a GPU, tried in turn.
GL_FLAG_SETS = [
    ["--use-gl=swiftshader", "--enable-unsafe-swiftshader"],
    ["--use-angle=swiftshader", "--enable-unsafe-swiftshader"],
    ["--use-gl=angle", "--use-angle=swiftshader-webgl", "--enable-unsafe-swiftshader"],
]
WINDOW = (1024, 768)
# The part of the window that only the 3D canvas covers (clear of the overlay at the top left
# and MeshCat's "Open Controls" bar at the top right).
CENTER_BOX = (300, 280, 1000, 740)  # left, top, right, bottom


def _rgb(color: int) -> tuple[int, int, int]:
    return (color >> 16) & 0xFF, (color >> 8) & 0xFF, color & 0xFF


@pytest.fixture(scope="module")
def episode() -> tuple[Any, dict[str, np.ndarray], dict[str, Any]]:
    problem = diffsim_env.load_problem(PROBLEM)
    sim = diffsim_env.Simulator(problem, seed=0)
    metrics = sim.run()
    return problem, sim.log(), metrics


@pytest.fixture(scope="module")
def page(episode, tmp_path_factory) -> Path:
    problem, log, metrics = episode
    path = tmp_path_factory.mktemp("meshcat") / "episode.html"
    write_meshcat_html(path, log, problem, fps=FPS, title="obstacles <run> & co", metrics=metrics)
    return path


def _embedded_commands(text: str) -> list[dict[str, Any]]:
    m = re.search(
        r'<script type="application/json" id="diffsim-commands">(.*?)</script>', text, re.S
    )
    assert m, "no embedded command block"
    return [umsgpack.unpackb(base64.b64decode(b64)) for b64 in json.loads(m.group(1))]


def _viewer_js() -> str:
    import meshcat

    js = os.path.join(os.path.dirname(meshcat.__file__), "viewer", "dist", "main.min.js")
    with open(js, encoding="utf-8") as f:
        return f.read()


# ---------------------------------------------------------------------------------------------
# Content


def test_page_is_offline_and_embeds_the_viewer(page: Path) -> None:
    text = page.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    assert re.search(r"<script[^>]*\bsrc\s*=", text, re.I) is None, "page loads a script"
    assert re.search(r"""fetch\(\s*["'`]https?:""", text, re.I) is None
    assert re.search(r"""<link[^>]*href\s*=\s*["']https?:""", text, re.I) is None
    assert re.search(r"""<img[^>]*src\s*=\s*["']https?:""", text, re.I) is None
    # Outside the embedded library the page names no URL at all.
    js = _viewer_js()
    assert js in text, "the MeshCat viewer bundle is not embedded verbatim"
    rest = text.replace(js, "")
    assert "http://" not in rest and "https://" not in rest
    assert "new MeshCat.Viewer(" in rest
    assert "handle_command_bytearray" in rest
    # The title is escaped into <title> and the overlay.
    assert "<title>obstacles &lt;run&gt; &amp; co</title>" in text
    assert "tracking_cost" in rest and "rms_pos" in rest


def test_commands_build_the_expected_scene(page: Path, episode) -> None:
    problem, log, _ = episode
    cmds = _embedded_commands(page.read_text(encoding="utf-8"))
    assert len(cmds) == len(meshcat_html._scene_commands(log, problem, FPS))
    d = problem.to_dict()

    objects = {c["path"] for c in cmds if c["type"] == "set_object"}
    n_obst = len(d["environment"]["obstacles"])
    assert sum(p.startswith("/meshcat/obstacles/") for p in objects) == n_obst
    n_wp = len(d["planner"]["waypoints"])
    assert sum(p.startswith("/meshcat/waypoints/") for p in objects) == n_wp + 2  # + start, goal
    for root in ("robot", "ghost"):
        parts = {p for p in objects if p.startswith(f"/meshcat/{root}/")}
        assert parts == {
            f"/meshcat/{root}/{part}" for part in ("body", "heading", "wheel_left", "wheel_right")
        }
    for name in ("reference_path", "true_path", "estimate_path"):
        assert f"/meshcat/paths/{name}" in objects
    assert {"/meshcat/ground", "/meshcat/grid", "/meshcat/bounds"} <= objects

    # Obstacle shapes: boxes for the two boxes, a cylinder for the post, with their heights.
    geoms = {
        c["path"]: c["object"]["geometries"][0]
        for c in cmds
        if c["type"] == "set_object" and c["path"].startswith("/meshcat/obstacles/")
    }
    kinds = sorted(g["type"] for g in geoms.values())
    assert kinds == ["BoxGeometry", "BoxGeometry", "CylinderGeometry"]
    box0 = geoms["/meshcat/obstacles/obstacle_0"]
    assert (box0["width"], box0["height"], box0["depth"]) == pytest.approx((0.3, 0.7, 0.2))
    post = geoms["/meshcat/obstacles/obstacle_2"]
    assert post["radiusTop"] == pytest.approx(0.15) and post["height"] == pytest.approx(0.1)
    body = next(c for c in cmds if c["path"] == "/meshcat/robot/body" and c["type"] == "set_object")
    assert body["object"]["geometries"][0]["radiusTop"] == pytest.approx(problem.robot_radius)
    ghost = next(
        c for c in cmds if c["path"] == "/meshcat/ghost/body" and c["type"] == "set_object"
    )
    assert ghost["object"]["materials"][0]["transparent"] is True

    # The camera looks from above at an angle.
    cam = [c for c in cmds if c["path"] == "/Cameras/default/rotated/<object>"]
    pos = next(c["value"] for c in cam if c["property"] == "position")
    assert pos[1] > 0 and pos[1] > 0.5 * abs(pos[2])  # Y-up frame: well above the target

    # One animation, last, moving the robot and the ghost over the whole episode.
    assert [c["type"] for c in cmds].count("set_animation") == 1
    anim = cmds[-1]
    assert anim["type"] == "set_animation" and anim["options"]["play"] is True
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    assert set(clips) == {"/meshcat/robot", "/meshcat/ghost"}
    t = np.asarray(log["t"])
    duration = t[-1] - t[0]
    n_frames = len(meshcat_html._frame_indices(t, FPS))
    assert n_frames == int(np.ceil(duration * FPS - 1e-6)) + 1
    for path, clip in clips.items():
        assert clip["fps"] == FPS
        tracks = {tr["name"]: tr for tr in clip["tracks"]}
        assert set(tracks) == {".position", ".quaternion"}
        keys = tracks[".position"]["keys"]
        assert len(keys) == n_frames
        assert keys[0]["time"] == pytest.approx(0.0)
        assert keys[-1]["time"] == pytest.approx(duration * FPS, rel=1e-6)
        kx, ky = ("x", "y") if path == "/meshcat/robot" else ("ref_x", "ref_y")
        assert keys[-1]["value"][:2] == pytest.approx([log[kx][-1], log[ky][-1]], abs=1e-4)
        assert len(tracks[".quaternion"]["keys"]) == n_frames


def test_collisions_are_marked(tmp_path: Path) -> None:
    d = diffsim_env.load_problem(PROBLEM).to_dict()
    d["environment"]["obstacles"].append({"center": [1.2, 0.2], "radius": 0.08})  # on the path
    d["environment"]["obstacles"].append({"center": [3.0, 1.0, 0.3], "size": [0.2, 0.2, 0.4]})
    problem = diffsim_env.load_problem(d)
    sim = diffsim_env.Simulator(problem, seed=0)
    metrics = sim.run()
    log = sim.log()
    assert metrics["collided"]
    path = tmp_path / "collide.html"
    write_meshcat_html(path, log, problem, metrics=metrics)
    text = path.read_text(encoding="utf-8")
    cmds = _embedded_commands(text)
    markers = [c for c in cmds if c["path"].startswith("/meshcat/collisions/")]
    assert markers and markers[0]["type"] == "set_object"
    assert "collision</div>" in text
    # A box given a centre z floats there: its transform puts its centre at z = 0.3.
    pose = next(
        c
        for c in cmds
        if c["path"] == "/meshcat/obstacles/obstacle_4" and c["type"] == "set_transform"
    )
    assert pose["matrix"][12:15] == pytest.approx([3.0, 1.0, 0.3])


def test_legend_lists_only_what_is_drawn(page: Path) -> None:
    text = page.read_text(encoding="utf-8")
    assert "obstacles</div>" in text and "true path</div>" in text
    assert "collision</div>" not in text  # the seed-0 run of this problem collides nowhere


def test_frame_indices_subsample_and_keep_the_last_tick() -> None:
    t = np.arange(0, 701) * 0.01
    idx = meshcat_html._frame_indices(t, 50)
    assert idx[0] == 0 and idx[-1] == 700
    assert np.all(np.diff(idx) == 2)
    t = np.arange(0, 702) * 0.01  # 7.01 s: the last tick is off the 50 fps grid
    idx = meshcat_html._frame_indices(t, 50)
    assert idx[-1] == 701 and idx[-2] == 700
    assert list(meshcat_html._frame_indices(t[:1], 50)) == [0]
    assert np.array_equal(meshcat_html._frame_indices(t, 1000), np.arange(702))


def test_size(episode, tmp_path: Path) -> None:
    for name in ("empty", "figure_eight"):
        problem = diffsim_env.load_problem(name)
        sim = diffsim_env.Simulator(problem, seed=0)
        sim.run()
        path = tmp_path / f"{name}.html"
        write_meshcat_html(path, sim.log(), problem)
        extra = path.stat().st_size - len(_viewer_js().encode())
        assert 0 < extra < 1_000_000, f"{name}: {extra} bytes beyond the viewer"


def test_starts_no_server(episode, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import meshcat.visualizer

    def refuse(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("write_meshcat_html must not start a MeshCat server or process")

    monkeypatch.setattr(meshcat.visualizer.Visualizer, "__init__", refuse)
    monkeypatch.setattr(meshcat.visualizer.ViewerWindow, "__init__", refuse)
    monkeypatch.setattr(subprocess, "Popen", refuse)
    problem, log, _ = episode
    write_meshcat_html(tmp_path / "x.html", log, problem)
    assert (tmp_path / "x.html").stat().st_size > 0


def test_bad_input(episode, tmp_path: Path) -> None:
    problem, log, _ = episode
    with pytest.raises(ValueError, match="fps"):
        write_meshcat_html(tmp_path / "x.html", log, problem, fps=0)
    without_ref = {k: v for k, v in log.items() if k != "ref_theta"}
    with pytest.raises(ValueError, match="ref_theta"):
        write_meshcat_html(tmp_path / "x.html", without_ref, problem)
    with pytest.raises(ValueError, match="no ticks"):
        write_meshcat_html(tmp_path / "x.html", {k: v[:0] for k, v in log.items()}, problem)


# ---------------------------------------------------------------------------------------------
# Rendering in headless Chromium


def _chromium() -> str:
    exe = shutil.which("chromium")
    if exe is None:
        reason = "chromium is not on PATH (Debian: apt-get install -y chromium)"
        if os.environ.get("DIFFSIM_REQUIRE_CHROMIUM") == "1":
            pytest.fail(f"DIFFSIM_REQUIRE_CHROMIUM=1 but {reason}")
        pytest.skip(reason)
    return exe


def _kill_group(pgid: int) -> None:
    """SIGKILL the process group and wait (briefly) until it is gone."""
    try:
        os.killpg(pgid, signal.SIGKILL)
    except ProcessLookupError:
        return
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.05)


def _screenshot(exe: str, url: str, out: Path, gl_flags: list[str], profile: Path) -> np.ndarray:
    """A headless screenshot of ``url`` as an RGB array; no network, no process left behind."""
    cmd = [
        exe,
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        *gl_flags,
        f"--window-size={WINDOW[0]},{WINDOW[1]}",
        "--hide-scrollbars",
        "--virtual-time-budget=5000",
        f"--user-data-dir={profile}",
        "--no-first-run",
        "--no-default-browser-check",
        "--disable-extensions",
        "--disable-background-networking",
        "--host-resolver-rules=MAP * ~NOTFOUND",  # the page must render with no network
        f"--screenshot={out}",
        url,
    ]
    proc = subprocess.Popen(
        cmd,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        output, _ = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        _kill_group(proc.pid)
        proc.communicate()
        pytest.fail(f"chromium timed out: {' '.join(cmd)}")
    finally:
        _kill_group(proc.pid)
    assert out.is_file(), (
        f"chromium wrote no screenshot (exit {proc.returncode}):\n{output[-3000:]!r}"
    )
    from PIL import Image

    with Image.open(out) as im:
        return np.asarray(im.convert("RGB")).astype(int)


def _scene_stats(img: np.ndarray) -> dict[str, float]:
    left, top, right, bottom = CENTER_BOX
    px = img[top:bottom, left:right].reshape(-1, 3)

    def share(color: int, tol: int) -> float:
        return float((np.abs(px - np.array(_rgb(color))).max(axis=1) <= tol).mean())

    return {
        "colours": float(len(np.unique(px[:, 0] * 65536 + px[:, 1] * 256 + px[:, 2]))),
        "white": float((px.min(axis=1) >= 250).mean()),
        "ground": share(meshcat_html._GROUND, 6),
        "obstacle": share(meshcat_html._OBSTACLE, 35),
        "reference": share(meshcat_html._REF_PATH, 60),
        "trace": share(meshcat_html._TRUE_PATH, 60),
    }


def _renders(stats: dict[str, float]) -> bool:
    return (
        stats["colours"] >= 100
        and stats["white"] < 0.05
        and stats["ground"] > 0.2
        and stats["obstacle"] > 0.01
        and stats["reference"] > 2e-4
        and stats["trace"] > 2e-4
    )


@pytest.mark.slow
def test_renders_in_headless_chromium(page: Path, tmp_path: Path) -> None:
    exe = _chromium()
    blank = tmp_path / "blank.html"
    blank.write_text("<!DOCTYPE html><html><head><title>blank</title></head><body></body></html>")
    tried = []
    for i, flags in enumerate(GL_FLAG_SETS):
        img = _screenshot(
            exe, page.as_uri(), tmp_path / f"scene_{i}.png", flags, tmp_path / f"p{i}"
        )
        assert img.shape[:2] == (WINDOW[1], WINDOW[0])
        stats = _scene_stats(img)
        tried.append((flags, stats))
        if _renders(stats):
            break
    else:
        pytest.fail(f"WebGL drew no scene with any flag set: {tried}")

    empty = _screenshot(exe, blank.as_uri(), tmp_path / "blank.png", flags, tmp_path / "pb")
    assert _scene_stats(empty)["colours"] <= 2  # the check tells a blank page apart
    assert not _renders(_scene_stats(empty))
    assert np.abs(img - empty).mean() > 20, "the scene looks like an empty page"

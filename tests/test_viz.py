"""exo_pin.viz: frames without a server, the self-contained HTML export (content, atomic
write, no server left behind), live playback, and screenshots of the exported page in
headless Chromium (marker ``browser``; CI installs Chromium with scripts/install_chromium.sh).
"""

from __future__ import annotations

import asyncio
import base64
import io
import json
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from processes import alive, process, processes

import exo_pin
from exo_pin import viz
from exo_pin.human import paper_reference
from exo_pin.interface import exo_interaction_state
from exo_pin.model import INTERACTION_FRAMES
from exo_pin.phases import ALL_PHASES
from exo_pin.sim import SimulationLog

SEED = 20261213
DURATION = 1.5  # [s] of motion in the test log
FPS = 30.0
SPEED = 0.25  # the browser plays the 1.5 s over 6 s: screenshots at different times stay apart
#: Flags that render WebGL in headless Chromium here (SwiftShader, software GL).
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--window-size=800,600",
)
TOP_ROWS = 40  # overlay line and meshcat's "Open Controls" bar: left out of the pixel checks
BOTTOM_ROWS = 50  # the exported page's play/pause and time slider bar: left out too


# ----------------------------------------------------------------------------- helpers
def meshcat_server_pids() -> set[int]:
    """Pids of the meshcat servers (``python -m meshcat.servers.zmqserver``) that are live
    children of this process. Only children: other test runs on the machine may have their own.
    """
    me = os.getpid()
    pids = set()
    try:
        import psutil
    except ImportError:
        psutil = None
    if psutil is not None:
        for child in psutil.Process(me).children(recursive=True):
            try:
                cmd = " ".join(child.cmdline())
                if viz.SERVER_MODULE in cmd and child.status() != psutil.STATUS_ZOMBIE:
                    pids.add(child.pid)
            except psutil.Error:
                continue
        return pids
    return {p.pid for p in processes() if viz.SERVER_MODULE in p.cmdline and p.state != "Z" and p.ppid == me}


def describe(pids: set[int]) -> str:
    """ppid, state and command line of processes, for failure messages."""
    out = []
    for pid in sorted(pids):
        p = process(pid)
        out.append(
            f"pid {pid} (gone)" if p is None else f"pid {pid} ppid {p.ppid} state {p.state}: {p.cmdline}"
        )
    return f"(this is pid {os.getpid()}) " + "; ".join(out)


def assert_no_new_servers(before: set[int]) -> None:
    after = meshcat_server_pids()
    assert after <= before, f"meshcat servers left running: {describe(after - before)}"


def synthetic_log(exo: exo_pin.ExoModel) -> tuple[SimulationLog, np.ndarray]:
    """1.5 s of the paper's LSP sinusoid for the exoskeleton; the human leads it by 0.15 s.

    Returns the log (t, q, x_h, F_hm = K (x_h - x_e) + seeded noise, phase LSP) and the
    human's configurations (n, 9) aligned with the log rows.
    """
    rng = np.random.default_rng(SEED)
    t = np.arange(0.0, DURATION + 1e-9, 2e-3)
    ref = paper_reference("LSP")
    q = np.array([exo.configuration(j) for j in ref.evaluate(t + 0.5).q])
    q_h = np.array([exo.configuration(j) for j in ref.evaluate(t + 0.65).q])
    zero = np.zeros(9)
    x_h = np.array([exo_interaction_state(exo, qk, zero).poses for qk in q_h])
    x_e = np.array([exo_interaction_state(exo, qk, zero).poses for qk in q])
    F = 2000.0 * (x_h - x_e) + rng.normal(0.0, 2.0, x_h.shape)
    signals = {"t": t, "q": q, "x_h": x_h, "F_hm": F, "phase": np.zeros(len(t), dtype=np.int8)}
    return SimulationLog(signals, tuple(p.name for p in ALL_PHASES), len(t), {}), q_h


@pytest.fixture(scope="module")
def walk(exo):
    return synthetic_log(exo)


@pytest.fixture(scope="module")
def exported(exo, walk, tmp_path_factory):
    """The exported page, with the server pids seen before and after the export."""
    log, q_h = walk
    before = meshcat_server_pids()
    path = tmp_path_factory.mktemp("viz") / "walk.html"
    out = viz.export_html(log, exo, path, fps=FPS, speed=SPEED, human=q_h)
    return out, before, meshcat_server_pids()


# ----------------------------------------------------------------------------- no server
def test_import_starts_no_server():
    before = meshcat_server_pids()
    code = "import sys, exo_pin.viz; sys.exit('meshcat.servers.zmqserver' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
    assert_no_new_servers(before)


def test_frames_match_kinematics(exo, walk):
    log, q_h = walk
    before = meshcat_server_pids()
    frames, layout, static = viz.compute_frames(log, exo, fps=FPS, human=q_h)
    assert_no_new_servers(before)  # computing frames needs no server
    m = round(DURATION * FPS) + 1
    assert frames.n == m
    np.testing.assert_allclose(frames.t, np.arange(m) / FPS, atol=1e-12)
    k = m // 2
    q = log["q"][frames.rows[k]]
    # the exoskeleton's link boxes sit where Pinocchio puts the geometry
    foot = frames.transforms[f"{viz.ROOT}/exo/visuals/l_foot_0"][k]
    offset = np.array([0.075, 0.035, 0.0])  # the l_foot visual's origin in the URDF
    np.testing.assert_allclose(foot[:3, 3], exo.frame_position_3d(q, "l_foot") + offset, atol=1e-12)
    # a cylinder rod spans its two pivots (drawn cylinder_offset_z towards the viewer)
    rod = frames.matrix(layout.cylinder("l_knee", "rod"), k)
    p0 = exo.frame_position_3d(q, "l_knee_pivot_parent")
    p1 = exo.frame_position_3d(q, "l_knee_pivot_child")
    dz = np.array([0.0, 0.0, viz.VizOptions().cylinder_offset_z])
    np.testing.assert_allclose(rod[:3, 3] + 0.5 * rod[:3, 1], p1 + dz, atol=1e-12)
    np.testing.assert_allclose(rod[:3, 3] - 0.5 * rod[:3, 1], p0 + dz, atol=1e-12)
    # a force arrow starts at the exoskeleton's frame and is 1 mm per newton long
    F = log["F_hm"][frames.rows[k]]
    for j, name in enumerate(INTERACTION_FRAMES):
        shaft = frames.matrix(layout.force(name, "shaft"), k)
        head = frames.matrix(layout.force(name, "head"), k)
        start = shaft[:3, 3] - 0.5 * shaft[:3, 1]
        tip = head[:3, 3] + 0.5 * viz.ARROW_HEAD_LENGTH * head[:3, 1]
        np.testing.assert_allclose(start, exo.frame_position_3d(q, name), atol=1e-6)  # shaft >= 1 um
        np.testing.assert_allclose(tip - start, [1e-3 * F[3 * j], 1e-3 * F[3 * j + 1], 0.0], atol=1e-6)
    # the ghost's points are the human poses x_h
    x_h = log["x_h"][frames.rows[k]]
    for j, name in enumerate(INTERACTION_FRAMES):
        np.testing.assert_allclose(
            frames.transforms[layout.ghost_point(name)][k][:2, 3], x_h[3 * j : 3 * j + 2]
        )
    # the skeleton goes through the human's joints
    bone = frames.matrix(layout.bone(viz.SKELETON_SEGMENTS.index(("l_shank", "l_thigh"))), k)
    qh = q_h[frames.rows[k]]
    np.testing.assert_allclose(
        bone[:3, 3] + 0.5 * bone[:3, 1], exo.frame_position_3d(qh, "l_thigh"), atol=1e-12
    )
    # LSP presses the left heel and toe only; the phase text of LSP is shown
    assert (
        frames.visible[layout.contact("l_heel")].all() and not frames.visible[layout.contact("r_toe")].any()
    )
    assert frames.visible[layout.phase_text(0)].all()
    # the root turns our y-up world into meshcat's z-up one
    R = frames.transforms[viz.ROOT][0][:3, :3]
    np.testing.assert_allclose(R @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], atol=1e-15)
    assert not static["follow"]  # the feet do not travel in LSP


def test_follow_and_phase_changes(exo):
    # a base that moves 0.6 m/s over 3 s with a phase change every 0.5 s
    t = np.arange(0.0, 3.0, 0.01)
    joints = exo_pin.joints_from_paper([-2, 0.5, -0.3, 0.3, -0.5, 2])
    q = np.array([exo.configuration(joints, base=(0.6 * tk, 0.0, 0.0)) for tk in t])
    phase = ((t // 0.5) % 3).astype(np.int8)
    log = SimulationLog({"t": t, "q": q, "phase": phase}, ("LSP", "RHS", "DSP"), len(t), {})
    frames, layout, static = viz.compute_frames(log, exo, fps=10)
    assert static["follow"] and not layout.ghost_points and not layout.skeleton
    x_root = -frames.transforms[viz.ROOT][:, 0, 3]  # the scene moves back as the walker advances
    assert x_root[-1] - x_root[0] > 1.0
    assert [name for _, name in frames.phase_changes()] == ["LSP", "RHS", "DSP"] * 2
    # RHS: left sole (heel and toe) and right heel pressed
    rhs = frames.phase == 1
    assert (
        frames.visible[layout.contact("r_heel")][rhs].all()
        and not frames.visible[layout.contact("r_toe")][rhs].any()
    )


# ----------------------------------------------------------------------------- export
def test_export_html_holds_the_scene_and_animation(exo, walk, exported):
    path, _, _ = exported
    text = path.read_text(encoding="utf-8")
    size = path.stat().st_size
    print(f"\nexported HTML: {size / 1e6:.2f} MB for {DURATION} s at {FPS:g} fps")
    assert size < 3e6
    assert "<title>exo_pin walk" in text and "exo-pin-overlay" in text and "MeshCat.Viewer" in text
    commands = viz.decode_static_html(text)
    objects = {c["path"] for c in commands if c["type"] == "set_object"}
    for g in exo.visual_model.geometryObjects:
        assert f"/meshcat/{viz.ROOT}/exo/visuals/{g.name}" in objects
    assert f"/meshcat/{viz.ROOT}/ground/slab" in objects
    for joint in exo.joint_names:
        assert f"/meshcat/{viz.ROOT}/cylinders/{joint}/rod" in objects
    (anim,) = [c for c in commands if c["type"] == "set_animation"]
    assert anim["options"]["play"] is True and anim["options"]["repetitions"] > 1000
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    n = round(DURATION * FPS) + 1
    shank = clips[f"/meshcat/{viz.ROOT}/exo/visuals/l_shank_0"]
    assert shank["fps"] == pytest.approx(FPS * SPEED)
    tracks = {tr["name"]: tr for tr in shank["tracks"]}
    assert set(tracks) == {".position", ".quaternion"}
    assert len(tracks[".position"]["keys"]) == n
    positions = np.array([key["value"] for key in tracks[".position"]["keys"]])
    frames, _, _ = viz.compute_frames(walk[0], exo, fps=FPS)
    expected = frames.transforms[f"{viz.ROOT}/exo/visuals/l_shank_0"][:, :3, 3]
    np.testing.assert_allclose(positions, expected, atol=1e-6)  # single-precision floats
    rod = {tr["name"] for tr in clips[f"/meshcat/{viz.ROOT}/cylinders/l_knee/rod"]["tracks"]}
    assert ".scale" in rod  # the rods change length


def test_export_leaves_no_server_running(exported):
    _, before, after = exported
    assert after <= before, f"meshcat servers left running: {describe(after - before)}"


def test_viewer_close_reaps_its_server(exo, walk):
    with viz.WalkViewer(exo) as viewer:
        proc = viewer.server_process
        assert proc is not None and proc.poll() is None
        assert viewer.url.startswith("http://")
    assert proc.returncode is not None
    assert proc.pid not in meshcat_server_pids()
    viewer.close()  # idempotent


def test_failed_export_leaves_no_partial_file(exo, walk, tmp_path, monkeypatch):
    log, _ = walk
    target = tmp_path / "walk.html"
    before = meshcat_server_pids()

    def refuse(src, dst):
        raise OSError("disk full (simulated)")

    with monkeypatch.context() as m:
        m.setattr(exo_pin.io.os, "replace", refuse)  # every write goes through exo_pin.io
        with pytest.raises(OSError, match="simulated"):
            viz.export_html(log, exo, target, fps=10)
    assert list(tmp_path.iterdir()) == []  # neither the page nor its temporary file
    # a failure while the server assembles the page keeps an older page as it was
    target.write_text("old page")

    def broken(self):
        raise viz.ViewerError("no scene (simulated)")

    with monkeypatch.context() as m:
        m.setattr(viz.WalkViewer, "static_html", broken)
        with pytest.raises(viz.ViewerError, match="simulated"):
            viz.export_html(log, exo, target, fps=10)
    assert target.read_text() == "old page"
    assert [p.name for p in tmp_path.iterdir()] == ["walk.html"]
    assert_no_new_servers(before)


def test_export_lowers_fps_to_fit_the_budget(exo, walk, tmp_path):
    log, _ = walk
    with pytest.warns(UserWarning, match="fps"):
        out = viz.export_html(log, exo, tmp_path / "small.html", fps=200, max_mb=1.0, overlay=False)
    assert out.stat().st_size < 1.0e6


def test_view_command_exports_a_saved_log(exo, walk, tmp_path, capsys):
    """`exo-pin view LOG.npz --html OUT` (and `python -m exo_pin.viz`, viz.main) writes the page;
    a missing log is bad input: exit 2 with one line, no page."""
    from exo_pin import cli

    log, _ = walk
    npz = log.save_npz(tmp_path / "log.npz")
    assert cli.main(["view", str(npz), "--html", str(tmp_path / "out.html"), "--fps", "10"]) == 0
    assert "wrote" in capsys.readouterr().out
    assert (tmp_path / "out.html").stat().st_size > 500_000
    assert viz.main([str(npz), "--html", str(tmp_path / "again.html"), "--fps", "10"]) == 0
    assert (tmp_path / "again.html").stat().st_size > 500_000
    capsys.readouterr()
    assert viz.main([str(tmp_path / "missing.npz"), "--html", str(tmp_path / "x.html")]) == 2
    err = capsys.readouterr().err
    assert err == f"python -m exo_pin.viz: error: log not found: {tmp_path / 'missing.npz'}\n"
    assert not (tmp_path / "x.html").exists()


def test_python_m_exo_pin_viz_help_is_plain_text():
    """`python -m exo_pin.viz --help` runs the view command's parser: usage, plain prose (no
    reStructuredText double backquotes), exit 0."""
    proc = subprocess.run(
        [sys.executable, "-m", "exo_pin.viz", "--help"], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("usage: python -m exo_pin.viz") and "LOG.npz" in proc.stdout
    assert "--html" in proc.stdout and "``" not in proc.stdout


# ----------------------------------------------------------------------------- live
def test_live_playback_paces_frames_and_stops_its_server(exo, walk):
    log, _ = walk
    before = meshcat_server_pids()
    shown = []
    with viz.WalkViewer(exo) as viewer:
        frames = viewer.load(log, fps=10)
        start = time.perf_counter()
        viewer.play(speed=2.0, on_frame=shown.append)
        wall = time.perf_counter() - start
        proc = viewer.server_process
    assert shown[0] == 0 and shown[-1] == frames.n - 1 and np.all(np.diff(shown) > 0)
    assert len(shown) >= frames.n // 2  # a late frame is dropped, not queued
    assert wall >= 0.9 * DURATION / 2.0  # real time / speed
    assert proc.returncode is not None
    assert_no_new_servers(before)
    lines = []
    viz.show_live(log, exo, speed=20.0, wait_for_browser=False, print_fn=lines.append)
    assert any("http://127.0.0.1" in line for line in lines)
    assert_no_new_servers(before)


# ----------------------------------------------------------------------------- browser
def find_chromium() -> str | None:
    for name in ("/usr/bin/chromium", "chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    return None


@pytest.fixture(scope="module")
def chromium(tmp_path_factory):
    path = find_chromium()
    if path is None:
        pytest.skip(
            "Chromium not found (/usr/bin/chromium or chromium on PATH); run scripts/install_chromium.sh"
        )
    return path, tmp_path_factory.mktemp("chromium")


def screenshot(chromium, url: str, budget_ms: int, name: str) -> np.ndarray:
    """RGB screenshot (600, 800, 3) of ``url`` after ``budget_ms`` of virtual time."""
    from PIL import Image

    exe, tmp = chromium
    png = tmp / f"{name}.png"
    profile = tmp / f"profile-{name}"
    cmd = [
        exe,
        *CHROMIUM_FLAGS,
        f"--user-data-dir={profile}",
        f"--virtual-time-budget={budget_ms}",
        f"--screenshot={png}",
        url,
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    assert res.returncode == 0 and png.is_file(), f"chromium failed ({res.returncode}): {res.stderr[-2000:]}"
    return np.asarray(Image.open(png).convert("RGB"), dtype=int)


@pytest.fixture(scope="module")
def webgl(chromium):
    """Skip (with the reason) when headless Chromium cannot render WebGL on this machine."""
    page = chromium[1] / "webgl_probe.html"
    page.write_text(
        "<html><body style='margin:0;background:#00f'><canvas id=c width=800 height=600></canvas><script>"
        "var gl=document.getElementById('c').getContext('webgl');"
        "if(gl){gl.clearColor(1,0,0,1);gl.clear(gl.COLOR_BUFFER_BIT);}"
        "</script></body></html>"
    )
    img = screenshot(chromium, page.as_uri(), 500, "webgl_probe")
    red = (img[..., 0] > 200) & (img[..., 1] < 60) & (img[..., 2] < 60)
    if red.mean() < 0.5:
        pytest.skip(
            "headless Chromium renders no WebGL here: a canvas cleared to red by WebGL came out "
            f"{img[300, 400].tolist()} with flags {' '.join(CHROMIUM_FLAGS)}"
        )
    return chromium


@pytest.mark.browser
def test_exported_page_draws_and_moves_in_chromium(webgl, exported):
    path = exported[0]
    early = screenshot(webgl, path.as_uri(), 300, "early")
    late = screenshot(webgl, path.as_uri(), 2500, "late")
    if os.environ.get("EXO_PIN_VIZ_SCREENSHOT"):
        shutil.copy(webgl[1] / "late.png", os.environ["EXO_PIN_VIZ_SCREENSHOT"])
    assert early.shape == late.shape == (600, 800, 3)
    for img in (early, late):
        body = img[TOP_ROWS:-BOTTOM_ROWS]
        corner = img[TOP_ROWS, -1]
        drawn = (np.abs(body - corner).sum(axis=-1) > 30).mean()
        r, g, b = body[..., 0], body[..., 1], body[..., 2]
        blue = ((b > 150) & (b > r + 60)).mean()  # the leg tubes (URDF colour 0.25 0.45 0.85)
        orange = ((r > 200) & (g > 80) & (g < 190) & (b < 90)).mean()  # the human ghost
        print(f"\nnon-background {drawn:.3f}, leg-blue {blue:.4f}, ghost-orange {orange:.4f}")
        assert drawn > 0.01, "the page looks blank"
        assert blue > 0.002, "no exoskeleton legs on the page"
        assert orange > 0.0005, "no human ghost on the page"
    changed = int(
        (np.abs(early[TOP_ROWS:-BOTTOM_ROWS] - late[TOP_ROWS:-BOTTOM_ROWS]).sum(axis=-1) > 30).sum()
    )
    print(f"pixels changed between the two screenshots: {changed}")
    assert changed > 500, "the animation does not move"


@pytest.mark.slow
def test_walk_page_from_the_cli_draws_the_walk_in_chromium(webgl, tmp_path):
    """The page `exo-pin walk --steps 2 --html FILE` writes (the real walk, not a synthetic
    log) draws the exoskeleton and the human ghost in headless Chromium, and moves. (Two
    steps: one step from standing is 0.64 s, most of it standing still.)"""
    from exo_pin import cli

    page = tmp_path / "walk.html"
    before = meshcat_server_pids()
    code = cli.main(
        ["walk", "--steps", "2", "--out", str(tmp_path / "w"), "--html", str(page), "--no-progress"]
    )
    assert code == 0, "exo-pin walk --steps 2 failed"
    assert_no_new_servers(before)
    early = screenshot(webgl, page.as_uri(), 300, "walk_early")
    late = screenshot(webgl, page.as_uri(), 1500, "walk_late")
    for img in (early, late):
        body = img[TOP_ROWS:-BOTTOM_ROWS]
        r, g, b = body[..., 0], body[..., 1], body[..., 2]
        blue = ((b > 150) & (b > r + 60)).mean()
        orange = ((r > 200) & (g > 80) & (g < 190) & (b < 90)).mean()
        assert blue > 0.002, f"no exoskeleton legs on the walk page (leg-blue fraction {blue:.4f})"
        assert orange > 0.0005, f"no human ghost on the walk page (ghost-orange fraction {orange:.4f})"
    changed = int(
        (np.abs(early[TOP_ROWS:-BOTTOM_ROWS] - late[TOP_ROWS:-BOTTOM_ROWS]).sum(axis=-1) > 30).sum()
    )
    assert changed > 500, f"the walk page does not move ({changed} pixels changed between 0.3 s and 1.5 s)"


# ----------------------------------------------------------------------------- live, in a browser
ROOT = Path(__file__).resolve().parents[1]
#: The l_shank visual's transform in the live page (a node that moves in every log here).
SHANK_MATRIX_JS = (
    "(function(){ if (typeof viewer === 'undefined') return null;"
    " var n = viewer.scene_tree.find(['meshcat', 'exo_pin', 'exo', 'visuals', 'l_shank_0']);"
    " return Array.from(n.object.matrix.elements); })()"
)


class DevToolsPage:
    """A page in headless Chromium, driven over the DevTools protocol (its websocket), so
    that a test can look at a live page at chosen real times: evaluate JavaScript, take
    screenshots, reload."""

    def __init__(self, exe: str, url: str, profile: Path, timeout: float = 60.0):

        profile.mkdir(parents=True, exist_ok=True)
        self.timeout = timeout
        self.proc = subprocess.Popen(
            [exe, *CHROMIUM_FLAGS, "--remote-debugging-port=0", f"--user-data-dir={profile}", url],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            self._connect(profile, timeout)
        except BaseException:  # never leave a browser behind
            self._stop_browser()
            raise

    def _connect(self, profile: Path, timeout: float) -> None:
        import tornado.websocket

        port_file = profile / "DevToolsActivePort"
        deadline = time.monotonic() + timeout
        while not (port_file.is_file() and port_file.read_text().strip()):
            assert self.proc.poll() is None, f"chromium exited ({self.proc.returncode})"
            assert time.monotonic() < deadline, "chromium did not open its DevTools port"
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        targets = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=30).read())
        ws_url = next(t["webSocketDebuggerUrl"] for t in targets if t.get("type") == "page")
        self.loop = asyncio.new_event_loop()

        async def connect():
            return await tornado.websocket.websocket_connect(ws_url, max_message_size=1 << 28)

        self.ws = self.loop.run_until_complete(connect())
        self._id = 0

    def call(self, method: str, **params) -> dict:
        self._id += 1
        msg_id = self._id

        async def exchange():
            await self.ws.write_message(json.dumps({"id": msg_id, "method": method, "params": params}))
            while True:
                raw = await self.ws.read_message()
                assert raw is not None, "the DevTools connection closed"
                doc = json.loads(raw)
                if doc.get("id") == msg_id:
                    return doc

        doc = self.loop.run_until_complete(asyncio.wait_for(exchange(), self.timeout))
        assert "error" not in doc, f"{method}: {doc['error']}"
        return doc["result"]

    def evaluate(self, expression: str):
        return self.call("Runtime.evaluate", expression=expression, returnByValue=True)["result"].get("value")

    def screenshot(self) -> np.ndarray:
        from PIL import Image

        data = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
        return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"), dtype=int)

    def canvas(self) -> np.ndarray:
        """The meshcat canvas rendered now (``viewer.capture_image()``: render, then read the
        WebGL drawing buffer), RGB; independent of when the compositor last drew the page."""
        from PIL import Image

        url = self.evaluate("viewer.capture_image()")
        assert isinstance(url, str) and url.startswith("data:image/png;base64,"), str(url)[:80]
        data = base64.b64decode(url.split(",", 1)[1])
        return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"), dtype=int)

    def close(self) -> None:
        try:
            self.ws.close()
            self.loop.close()
        except Exception:  # the browser went first: nothing left to close
            pass
        self._stop_browser()

    def _stop_browser(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=10)


class LiveCommand:
    """``exo-pin ARGS`` as a child process (unbuffered), its stdout lines read by a thread."""

    def __init__(self, argv: list[str], cwd: Path):
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
        self.proc = subprocess.Popen(
            [sys.executable, "-u", "-m", "exo_pin.cli", *argv],
            cwd=cwd,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            text=True,
        )
        self.lines: list[str] = []
        self._queue: queue.Queue[str | None] = queue.Queue()
        self.stderr: list[str] = []
        threading.Thread(target=self._read, args=(self.proc.stdout, self._queue), daemon=True).start()
        threading.Thread(target=lambda: self.stderr.extend(self.proc.stderr), daemon=True).start()

    @staticmethod
    def _read(stream, q) -> None:
        for line in stream:
            q.put(line.rstrip("\n"))
        q.put(None)

    def wait_for(self, pattern: str, timeout: float) -> re.Match:
        """The next stdout line matching ``pattern`` (lines before it are kept in ``lines``)."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                line = self._queue.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError(
                    f"no line matching {pattern!r} within {timeout:g} s; stdout so far: {self.lines}; "
                    f"stderr: {''.join(self.stderr)[-2000:]}"
                ) from None
            if line is None:
                raise AssertionError(
                    f"exo-pin exited ({self.proc.wait()}) before printing {pattern!r}; stdout: {self.lines}; "
                    f"stderr: {''.join(self.stderr)[-2000:]}"
                )
            self.lines.append(line)
            match = re.search(pattern, line)
            if match:
                return match

    def rest(self, timeout: float = 10.0) -> list[str]:
        """The remaining stdout lines once the command has exited."""
        out = []
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self._queue.get(timeout=0.5)
            except queue.Empty:
                continue
            if line is None:
                break
            out.append(line)
        self.lines.extend(out)
        return out

    def server_pids(self) -> set[int]:
        """Live meshcat servers whose parent is this command."""
        return {
            p.pid
            for p in processes()
            if viz.SERVER_MODULE in p.cmdline and p.state != "Z" and p.ppid == self.proc.pid
        }

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)


def _watch_live_page(page: DevToolsPage, samples: int = 8, every: float = 0.25):
    """The shank's transform and the rendered canvas at ``samples`` real times ``every`` s apart,
    from when the page has the scene (the shank placed: its transform is not the identity)."""
    deadline = time.monotonic() + 30.0
    while True:
        m = page.evaluate(SHANK_MATRIX_JS)
        if m is not None and not np.allclose(m, np.eye(4).ravel()):
            break
        assert time.monotonic() < deadline, f"the page never received the scene (shank transform {m})"
        time.sleep(0.05)
    matrices, shots = [], []
    for _ in range(samples):
        matrices.append(page.evaluate(SHANK_MATRIX_JS))
        shots.append(page.canvas())  # the scene as it is now, rendered on request
        time.sleep(every)
    return matrices, shots


def _assert_the_scene_moves(matrices, shots, what: str) -> None:
    assert all(m is not None and len(m) == 16 for m in matrices), (
        f"{what}: the page has no meshcat viewer: {matrices}"
    )
    moved = max(float(np.abs(np.subtract(m, matrices[0])).max()) for m in matrices)
    print(f"\n{what}: the shank's transform changed by up to {moved:.3f} over the samples")
    assert moved > 5e-3, f"{what}: the live scene does not move (transforms {matrices[0]} ...)"
    changed = max(int((np.abs(s[TOP_ROWS:] - shots[0][TOP_ROWS:]).sum(axis=-1) > 30).sum()) for s in shots)
    print(f"{what}: up to {changed} pixels changed between the screenshots")
    assert changed > 200, f"{what}: the live page's pixels do not change ({changed})"
    body = shots[0][TOP_ROWS:]
    r, b = body[..., 0], body[..., 2]
    blue = ((b > 150) & (b > r + 60)).mean()  # the leg tubes: 0.2 % of the walk's canvas, 0 when blank
    print(f"{what}: leg-blue fraction {blue:.4f}")
    assert blue > 5e-4, f"{what}: no exoskeleton legs on the live page (leg-blue fraction {blue:.4f})"


def _stop_with_sigterm(cmd: LiveCommand, servers: set[int], what: str) -> None:
    cmd.proc.send_signal(signal.SIGTERM)
    try:
        code = cmd.proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        cmd.kill()
        raise AssertionError(f"{what}: did not exit within 30 s of SIGTERM") from None
    rest = cmd.rest()
    assert code == 0, f"{what}: exit {code} after SIGTERM; stderr: {''.join(cmd.stderr)[-2000:]}"
    assert "[exo_pin] stopped" in rest, f"{what}: no 'stopped' line after SIGTERM: {rest}"
    left = [pid for pid in servers if alive(pid)]
    assert not left, f"{what}: meshcat server(s) left running after SIGTERM: {describe(set(left))}"
    assert "Traceback" not in "".join(cmd.stderr), (
        f"{what}: traceback on SIGTERM: {''.join(cmd.stderr)[-2000:]}"
    )


@pytest.mark.browser
def test_view_command_serves_plays_live_in_chromium_replays_and_stops_on_sigterm(webgl, walk, tmp_path):
    """`exo-pin view LOG.npz`: prints its address, waits (nothing plays before a browser is
    there), plays once headless Chromium opens the page -- the page's shank transform and its
    pixels change over real time --, plays again when the page is reloaded, and on SIGTERM
    exits 0 with its meshcat server stopped."""
    log, _ = walk
    npz = log.save_npz(tmp_path / "log.npz")
    cmd = LiveCommand(["view", str(npz), "--speed", "0.5"], tmp_path)
    page = None
    try:
        url = cmd.wait_for(r"meshcat viewer: (http://\S+)", 120).group(1)
        cmd.wait_for("waiting for a browser", 60)
        servers = cmd.server_pids()
        assert len(servers) == 1, f"expected one meshcat server, found {servers}"
        time.sleep(1.0)
        assert not any("playing" in line for line in cmd.lines), "played before a browser connected"
        page = DevToolsPage(webgl[0], url, webgl[1] / "live-view")
        cmd.wait_for("playing", 60)
        matrices, shots = _watch_live_page(page)
        _assert_the_scene_moves(matrices, shots, "exo-pin view")
        cmd.wait_for("done;.*reload the page", 60)
        page.call("Page.reload")
        cmd.wait_for("playing", 60)  # again, on request
        _stop_with_sigterm(cmd, servers, "exo-pin view")
    finally:
        if page is not None:
            page.close()
        cmd.kill()


@pytest.mark.browser
@pytest.mark.slow
def test_walk_viz_plays_live_in_chromium_and_stops_on_sigterm(webgl, tmp_path):
    """`exo-pin walk --steps 2 --viz`: walks, serves, plays the walk in headless Chromium once
    it connects (the scene moves), and exits 0 on SIGTERM with no server left. (Two steps: one
    step from standing is 0.64 s, most of it standing still.)"""
    cmd = LiveCommand(
        ["walk", "--steps", "2", "--viz", "--out", str(tmp_path / "w"), "--no-progress"], tmp_path
    )
    page = None
    try:
        url = cmd.wait_for(r"meshcat viewer: (http://\S+)", 300).group(1)
        cmd.wait_for("waiting for a browser", 60)
        servers = cmd.server_pids()
        assert len(servers) == 1, f"expected one meshcat server, found {servers}"
        page = DevToolsPage(webgl[0], url, webgl[1] / "live-walk")
        cmd.wait_for("playing", 60)
        matrices, shots = _watch_live_page(page)
        _assert_the_scene_moves(matrices, shots, "exo-pin walk --viz")
        _stop_with_sigterm(cmd, servers, "exo-pin walk --viz")
    finally:
        if page is not None:
            page.close()
        cmd.kill()


_CONTROLS_JS = """(function () {
  var out = {};
  ["exo-pin-play", "exo-pin-time"].forEach(function (id) {
    var e = document.getElementById(id);
    if (!e) { out[id] = null; return; }
    var r = e.getBoundingClientRect();
    var top = document.elementFromPoint(r.left + r.width / 2, r.top + r.height / 2);
    out[id] = {w: r.width, h: r.height, bottom: r.bottom, right: r.right, on_top: top === e,
               vw: window.innerWidth, vh: window.innerHeight};
  });
  return out; })()"""
_ANIMATOR_JS = (
    "(function(){ var a = (typeof viewer !== 'undefined') ? viewer.animator : null;"
    " if (!a || !a.actions.length) return null;"
    " return {playing: a.playing, time: a.time, duration: a.duration,"
    " label: document.getElementById('exo-pin-play').textContent}; })()"
)


@pytest.mark.browser
def test_exported_page_has_visible_play_pause_and_a_time_slider(webgl, exported, tmp_path):
    """The exported page's own controls, in headless Chromium: a play/pause button and a time
    slider inside the viewport and not covered by the scene; pause stops the clock, the
    slider moves the scene to the chosen instant, play starts it again."""
    page = DevToolsPage(webgl[0], exported[0].as_uri(), tmp_path / "controls")
    try:
        deadline = time.monotonic() + 60
        while page.evaluate(_ANIMATOR_JS) is None:
            assert time.monotonic() < deadline, "the page's animation never loaded"
            time.sleep(0.1)
        for name, box in page.evaluate(_CONTROLS_JS).items():
            assert box is not None, f"{name}: not on the page"
            assert box["w"] > 20 and box["h"] > 8, f"{name}: not visible ({box})"
            assert box["bottom"] <= box["vh"] and box["right"] <= box["vw"], (
                f"{name}: outside the view ({box})"
            )
            assert box["on_top"], f"{name}: covered by something else ({box})"
        state = page.evaluate(_ANIMATOR_JS)
        assert state["playing"] and state["label"] == "pause", state
        page.evaluate("document.getElementById('exo-pin-play').click()")
        paused = page.evaluate(_ANIMATOR_JS)
        time.sleep(0.5)
        later = page.evaluate(_ANIMATOR_JS)
        assert not paused["playing"] and later["time"] == paused["time"], (paused, later)
        assert later["label"] == "play", later
        shanks = []
        for fraction in (0.1, 0.6):
            value = fraction * later["duration"]
            page.evaluate(
                "(function(){ var s = document.getElementById('exo-pin-time');"
                f" s.value = {value}; s.dispatchEvent(new Event('input')); }})()"
            )
            time.sleep(0.2)
            seen = page.evaluate(_ANIMATOR_JS)
            assert abs(seen["time"] - value) < 1e-3 and not seen["playing"], (value, seen)
            shanks.append(page.evaluate(SHANK_MATRIX_JS))
        moved = float(np.abs(np.subtract(shanks[0], shanks[1])).max())
        assert moved > 5e-3, f"the slider does not move the scene ({moved})"
        page.evaluate("document.getElementById('exo-pin-play').click()")
        start = page.evaluate(_ANIMATOR_JS)["time"]
        time.sleep(0.5)
        again = page.evaluate(_ANIMATOR_JS)
        assert again["playing"] and again["time"] > start, (start, again)
    finally:
        page.close()


# ----------------------------------------------------------------------------- the server, no browser
def _websocket_page(web_url: str):
    """A minimal 'browser page': a websocket client on the viewer's address, kept open."""
    import tornado.websocket

    loop = asyncio.new_event_loop()

    async def connect():
        return await tornado.websocket.websocket_connect(
            web_url.replace("http://", "ws://").replace("/static/", "/")
        )

    return loop, loop.run_until_complete(connect())


def test_server_counts_pages_and_its_wait_returns():
    """exo_pin's server: no page yet (wait_for_browser times out), then a websocket client
    counts as an open page; meshcat's own Visualizer.wait() returns and the commands after it
    are answered (the stock server's wait leaves them unseen, exo_pin/viz/server.py)."""
    from meshcat.commands import SetTransform

    server = viz.MeshcatServer()
    try:
        assert server.connections() == viz.BrowserConnections(0, 0)
        assert server.wait_for_browser(timeout=0.3) is False
        loop, ws = _websocket_page(server.url)
        try:
            assert server.wait_for_browser(timeout=10) is True
            assert server.connections() == viz.BrowserConnections(1, 1)
            assert server.vis.wait() == "ok"
            for _ in range(50):
                server.send(SetTransform(np.eye(4), server.vis["probe"].path))
        finally:
            ws.close()
            loop.close()
    finally:
        proc = server.process
        server.close()
    assert proc.returncode is not None


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_server_stops_when_its_parent_is_gone():
    """--parent-pid: a server whose given parent is not its parent (gone, as after a kill)
    stops by itself within a few seconds."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            viz.SERVER_MODULE,
            "--parent-pid",
            "1",
            "--zmq-url",
            f"tcp://127.0.0.1:{_free_port()}",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()


def test_waiting_on_a_stock_meshcat_server_is_refused_not_hung():
    """A stock meshcat-server cannot count pages: wait_for_browser says so (ViewerError naming
    the fix) instead of calling its wait, which would block every later command."""
    zmq_url = f"tcp://127.0.0.1:{_free_port()}"
    proc = subprocess.Popen(
        [sys.executable, "-u", "-m", "meshcat.servers.zmqserver", "--zmq-url", zmq_url],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
    )
    try:
        line = proc.stdout.readline().decode()
        assert line.startswith("zmq_url="), line
        server = viz.MeshcatServer(zmq_url)
        try:
            assert server.connections() is None
            with pytest.raises(viz.ViewerError, match=r"stock meshcat-server.*exo_pin\.viz\.server"):
                server.wait_for_browser(timeout=1)
        finally:
            server.close()
        assert proc.poll() is None, "closing a connection must not stop a server it did not start"
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        proc.stdout.close()

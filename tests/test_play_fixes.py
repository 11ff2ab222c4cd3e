"""``fivebar-pin play`` and the Meshcat player: the output frame the path is drawn at, the
crossing markers on that path, the exported page's banner layout, ``--html ""``, the frame
cap of long horizons, ``fps`` validation, ``--no-wait``'s server, and atlas' figure count.

One 3-RRR switch (N = 10, rejected but saved: about 8 s) is shared by the module."""

from __future__ import annotations

import asyncio
import base64
import os
import re
import shutil
import signal
import socket
import subprocess
import time
import urllib.request
import warnings

import numpy as np
import pinocchio as pin
import pytest
import umsgpack

from fivebar_pin import cli
from fivebar_pin.errors import ProblemError
from fivebar_pin.mechanism import Mechanism
from fivebar_pin.result import TrajectoryResult
from fivebar_pin.viz import player

from conftest import FIVEBAR_URDF, REPO

RRR_URDF = REPO / "models" / "three_rrr.urdf"
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--window-size=1024,768"]


# ---------------------------------------------------------------------- helpers
def commands(page) -> list[dict]:
    """The Meshcat commands embedded (base64 msgpack) in a static page."""
    text = page.read_text(encoding="utf-8") if hasattr(page, "read_text") else page
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", text)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def path_points(cmds) -> np.ndarray:
    """(n, 3) float32 vertices of the drawn end-effector path (root coordinates = world)."""
    obj = next(c for c in cmds if c["type"] == "set_object" and c["path"].endswith("/ee_path"))
    array = obj["object"]["geometries"][0]["data"]["attributes"]["position"]["array"]
    return np.frombuffer(array.data, np.float32).reshape(-1, 3)


def marker_centres(cmds) -> dict[str, np.ndarray]:
    out = {}
    for c in cmds:
        if c["type"] == "set_transform" and "/markers/" in c["path"]:
            out[c["path"].rsplit("/", 1)[-1]] = np.reshape(c["matrix"], (4, 4)).T[:3, 3]
    return out


def frame_position(mech, frame: str, q) -> np.ndarray:
    data = mech.model.createData()
    pin.framesForwardKinematics(mech.model, data, np.asarray(q, float))
    return data.oMf[mech.model.getFrameId(frame)].translation.copy()


def q_at(result, ts: float) -> np.ndarray:
    return np.array([np.interp(ts, result.t, result.q[:, i]) for i in range(result.q.shape[1])])


def run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ---------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def rrr() -> Mechanism:
    return Mechanism.from_urdf(RRR_URDF)


@pytest.fixture(scope="module")
def rrr_result(tmp_path_factory):
    """A 3-RRR switch to the pose (0.04, -0.02, 0.3) at N = 10: rejected, saved, with output
    crossings."""
    out = tmp_path_factory.mktemp("rrr")
    code = cli.main(["switch", "--urdf", str(RRR_URDF), "--to-pose", "0.04", "-0.02", "0.3",
                     "--working-mode", "1", "-1", "-1", "--N", "10", "--out", str(out),
                     "--quiet"])
    assert code in (0, 1)
    path = out / "switch.npz"
    result = TrajectoryResult.load(path)
    assert any(result.summary["crossings_s"].values())
    return path, result


@pytest.fixture(scope="module")
def rrr_page(rrr_result, tmp_path_factory):
    """``play --html`` of the 3-RRR result: the page's commands."""
    page = tmp_path_factory.mktemp("rrr_page") / "rrr.html"
    assert cli.main(["play", str(rrr_result[0]), "--urdf", str(RRR_URDF), "--html",
                     str(page)]) == 0
    return commands(page)


# ---------------------------------------------------------------------- 1. output frame
def test_the_default_frame_is_the_modes_output_frame(rrr, urdfplus_dir):
    """One function (player.output_frame, the modes layer's end effector): the 3-RRR's and
    the Delta's end_effector, the five-bar's link_payload, none for the four-bars (whose last
    bodies link_rocker / link3 the player had used); a frame given is kept."""
    from fivebar_pin.modes import mode_kinematics

    delta = Mechanism.from_urdf(REPO / "models" / "delta.urdf")
    fivebar = Mechanism.from_urdf(FIVEBAR_URDF)
    for mech, want in ((rrr, "end_effector"), (delta, "end_effector"),
                       (fivebar, "link_payload")):
        assert player.output_frame(mech) == want == mode_kinematics(mech).end_effector
    assert player.output_frame(Mechanism.from_urdf(REPO / "models" / "fourbar.urdf")) is None
    four_bar = Mechanism.from_urdf(urdfplus_dir / "four_bar.urdf", actuated=["joint1"])
    assert player.output_frame(four_bar) is None
    assert player.output_frame(rrr, "link_B3C3") == "link_B3C3"
    with pytest.raises(ProblemError, match="no frame named"):
        player.output_frame(rrr, "nope")


def test_play_draws_the_3rrr_path_at_its_platform(rrr, rrr_result, rrr_page):
    """The path's first and last vertices are the end_effector frame at q[0] and q[-1]
    (Pinocchio), exactly (the page stores float32): (0, 0) -> (0.04, -0.02) in x, z; not
    the leg link link_B3C3 (whose path had run (0.0105, 0.1018) -> (-0.0015, 0.078))."""
    _, result = rrr_result
    assert cli._player_kwargs(rrr, result)["ee_frame"] == "end_effector"
    pts = path_points(rrr_page)
    first = frame_position(rrr, "end_effector", result.q[0])
    last = frame_position(rrr, "end_effector", result.q[-1])
    np.testing.assert_array_equal(pts[0], first.astype(np.float32))
    np.testing.assert_array_equal(pts[-1], last.astype(np.float32))
    np.testing.assert_allclose(first[[0, 2]], [0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(last[[0, 2]], [0.04, -0.02], atol=1e-9)


def test_end_effector_option_still_overrides(rrr, rrr_result, tmp_path, capsys):
    path, result = rrr_result
    page = tmp_path / "leg.html"
    code, _, err = run(capsys, "play", path, "--urdf", RRR_URDF, "--html", page,
                       "--end-effector", "link_B3C3")
    assert code == 0, err
    np.testing.assert_array_equal(
        path_points(commands(page))[0],
        frame_position(rrr, "link_B3C3", result.q[0]).astype(np.float32))
    code, _, err = run(capsys, "play", path, "--urdf", RRR_URDF, "--html", page, "--force",
                       "--end-effector", "nope")
    assert code == 2 and err.strip().splitlines() == [
        'fivebar-pin play: error: --end-effector: no frame named "nope" in three_rrr'], err


def test_no_output_frame_no_path_and_a_note():
    """models/fourbar.urdf has no output frame: no path, no markers, and (crossings lost) a
    note naming --end-effector (it had drawn them at link_rocker)."""
    import argparse
    import types

    mech = Mechanism.from_urdf(REPO / "models" / "fourbar.urdf")
    result = types.SimpleNamespace(summary={"crossings_s": {"input_assembly": [0.5]}},
                                   accepted=True, rejection_reasons=[])
    args = argparse.Namespace(command="play")
    kw = cli._player_kwargs(mech, result, None, args)
    assert kw["ee_frame"] is None and kw["markers"] == []
    (note,) = args._notes
    assert "no output frame" in note and "1 singularity crossings are not marked" in note
    assert "--end-effector" in note
    kw = cli._player_kwargs(mech, result, "link_coupler_point", args)
    assert kw["ee_frame"] == "link_coupler_point" and len(kw["markers"]) == 1
    args = argparse.Namespace(command="play")  # no crossings: nothing lost, nothing said
    result.summary["crossings_s"] = {"input_assembly": []}
    assert cli._player_kwargs(mech, result, None, args)["ee_frame"] is None
    assert "_notes" not in vars(args)


# ---------------------------------------------------------------------- 2. markers
def test_markers_are_centred_on_the_path_3rrr(rrr, rrr_result, rrr_page):
    """Each crossing's sphere centre is the end_effector at the crossing time (to 1e-9 m) and
    a vertex of the drawn path; it had been lifted by one radius along world z, off the path
    of the 3-RRR (planar in xz)."""
    _, result = rrr_result
    centres = marker_centres(rrr_page)
    times = [(t, name) for name, ts in result.summary["crossings_s"].items() for t in ts]
    assert len(centres) == len(times) > 0
    pts = path_points(rrr_page)
    for i, (ts, name) in enumerate(times):
        centre = centres[f"{i:02d}_output_{name}"]
        np.testing.assert_allclose(centre, frame_position(rrr, "end_effector", q_at(result, ts)),
                                   rtol=0, atol=1e-9)
        assert np.any(np.all(pts == centre.astype(np.float32), axis=1)), (name, ts)


def test_markers_are_centred_on_the_lifted_path_fivebar(mech, tmp_path):
    """xy-planar five-bar: the path is drawn just in front of the geometry (a z lift); the
    marker is on it: x, y the payload's at the time, z the path's."""
    t = np.linspace(0.0, 1.0, 11)
    q = np.tile(mech.neutral(), (11, 1))
    act = list(mech.actuated_indices())
    q[:, act] += 0.01 * np.sin(np.pi * t)[:, None]  # an open loop is fine for the player
    cmds = commands(player.export_html(mech, t, q, tmp_path / "p.html", ee_frame="link_payload",
                                       markers=[(0.33, "O1", "output")]))
    pts = path_points(cmds)
    centre = marker_centres(cmds)["00_output_O1"]
    qs = np.array([np.interp(0.33, t, q[:, i]) for i in range(mech.nq)])
    np.testing.assert_allclose(centre[:2], frame_position(mech, "link_payload", qs)[:2],
                               rtol=0, atol=1e-9)
    assert np.ptp(pts[:, 2]) == 0 and centre[2] == pytest.approx(float(pts[0, 2]), abs=1e-6)


# ---------------------------------------------------------------------- 3. banner
LONG_BANNER = "REJECTED: " + "; ".join(f"reason {k}: the torques do not produce the planned "
                                       "motion, refine the mesh" for k in range(8))


def test_banner_is_in_the_flow_above_the_viewer(mech, tmp_path):
    """No fixed overlay: a one-line <details> banner (full text in its title), then the
    viewer wrapper holding Meshcat's pane, and the script that sizes the canvas to it."""
    t, q = np.linspace(0, 1, 3), np.tile(mech.neutral(), (3, 1))
    text = player.export_html(mech, t, q, tmp_path / "p.html",
                              banner=LONG_BANNER).read_text(encoding="utf-8")
    markup = re.sub(r"<script>.*?</script>", "", text, flags=re.S)  # Meshcat's own code out
    assert "fixed" not in markup and "z-index" not in markup
    banner = text.index('<details id="fivebar-pin-banner"')
    wrapper = text.index('<div id="fivebar-pin-viewer"><div id="meshcat-pane">')
    assert banner < wrapper
    assert f'title="{LONG_BANNER}"' in text and f"<summary>{LONG_BANNER}</summary>" in text
    assert "text-overflow: ellipsis" in text and "pane.offsetHeight" in text
    assert text.index("viewer.set_3d_pane_size = ") > text.index("var viewer = new MeshCat")


@pytest.mark.browser
def test_banner_leaves_the_controls_and_the_whole_scene_visible(mech, tmp_path):
    """Headless Chromium, 1024 x 768, a 500-character reason: the banner is one line
    (< 40 px; it had been 80 px over the scene), Meshcat's black "Open Controls" bar is
    visible just below it at the top right (it had been under the banner), and the scene
    reaches the bottom row (no white strip)."""
    chromium = shutil.which("chromium")
    if chromium is None:
        pytest.skip("chromium not found on PATH (apt-get install -y chromium)")
    t, q = np.linspace(0, 1, 5), np.tile(mech.neutral(), (5, 1))
    page = tmp_path / "page" / "p.html"
    page.parent.mkdir()
    player.export_html(mech, t, q, page, ee_frame="link_payload", banner=LONG_BANNER)
    shot = tmp_path / "shot.png"
    proc = subprocess.run([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'prof'}",
                           f"--screenshot={shot}", page.as_uri()], capture_output=True,
                          timeout=90)
    assert proc.returncode == 0 and shot.is_file(), proc.stderr.decode(errors="replace")[-2000:]
    from matplotlib.image import imread

    px = np.round(imread(shot)[..., :3] * 255).astype(int)
    h, w = px.shape[:2]
    red = np.all(np.abs(px - [176, 0, 32]) < 40, axis=-1)  # the banner's #b00020
    rows = np.flatnonzero(red[:, 5])
    assert rows.size and rows[0] == 0
    height = int(rows[-1]) + 1
    assert height < 40, height
    bar = px[height:height + 20, w - 240:w - 5]  # dat.gui's closed controls: black, at the top
    dark = np.count_nonzero(bar.max(axis=-1) < 40)
    assert dark > 0.6 * bar.shape[0] * bar.shape[1], dark
    bottom = px[h - 3:h, :]
    white = np.count_nonzero(bottom.min(axis=-1) > 245)
    assert white < 0.05 * bottom.shape[0] * w, white  # the rejected background, not white
    print(f"banner {height} px; controls bar {dark} dark px; bottom rows {white} white px")


# ---------------------------------------------------------------------- 4. --html ""
def test_empty_html_path_is_bad_input(rrr_result, monkeypatch, capsys):
    """It had started a live server and blocked (``if args.html:``)."""
    def no_server(*a, **k):
        raise AssertionError("play --html '' started a server")

    monkeypatch.setattr(player, "serve", no_server)
    code, out, err = run(capsys, "play", rrr_result[0], "--urdf", RRR_URDF, "--html", "")
    assert code == 2 and out == ""
    assert err.strip().splitlines() == ["fivebar-pin play: error: --html: an empty path"], err


# ---------------------------------------------------------------------- 5. frame cap
def test_frame_times_are_capped():
    assert 0 < player.MAX_FRAMES <= 5000
    tt, fps = player.frame_times(0.0, 1.5, None)
    assert fps == 30.0 and tt.size == 46 and tt[-1] == 1.5
    with pytest.warns(player.FrameRateWarning, match=r"20000 s clip at 30 frames/s would need "
                      r"600001 frames, more than the player's cap of 1800"):
        tt, fps = player.frame_times(0.0, 20000.0, None)
    assert tt.size <= player.MAX_FRAMES and fps == pytest.approx(1798 / 20000)
    assert tt[0] == 0.0 and tt[-1] == 20000.0 and np.all(np.diff(tt) > 0)
    with pytest.warns(player.FrameRateWarning):  # a huge rate, not a huge array
        tt, _ = player.frame_times(0.0, 2.0, 1e300)
    assert tt.size <= player.MAX_FRAMES


def test_long_horizon_export_is_capped(mech, tmp_path):
    """T = 20000 s: at most MAX_FRAMES key frames, still real time (last key / fps = T), in
    seconds (it had run > 60 s at 840 MB)."""
    t, q = np.array([0.0, 20000.0]), np.tile(mech.neutral(), (2, 1))
    t0 = time.perf_counter()
    with pytest.warns(player.FrameRateWarning):
        page = player.export_html(mech, t, q, tmp_path / "long.html", ee_frame="link_payload")
    assert time.perf_counter() - t0 < 20
    (anim,) = [c for c in commands(page) if c["type"] == "set_animation"]
    clip = anim["animations"][0]["clip"]
    keys = clip["tracks"][0]["keys"]
    assert len(keys) <= player.MAX_FRAMES
    assert keys[-1]["time"] / clip["fps"] == pytest.approx(20000.0)
    assert page.stat().st_size < 20e6


def test_play_says_when_it_lowers_the_frame_rate(rrr_result, tmp_path, capsys):
    """The CLI: one warning line on stderr, exit 0, page written."""
    assert player.MAX_FRAMES == 1800  # (without a cap this export runs for minutes)
    _, result = rrr_result
    arrays = {k: np.array(v) for k, v in result.arrays.items()}
    scale = 20000.0 / result.t[-1]
    arrays["t"], arrays["t_points"] = arrays["t"] * scale, arrays["t_points"] * scale
    long = TrajectoryResult(arrays, dict(result.summary)).save(tmp_path / "long")
    page = tmp_path / "long.html"
    code, out, err = run(capsys, "play", long, "--urdf", RRR_URDF, "--html", page)
    assert code == 0 and page.is_file(), err
    lines = [ln for ln in err.splitlines() if "frames/s" in ln]
    assert len(lines) == 1 and lines[0].startswith("fivebar-pin play: warning: the 20000 s "
                                                   "clip at 30 frames/s"), err
    assert "cap of 1800" in lines[0] and "0.0899 frames/s instead" in lines[0]


# ---------------------------------------------------------------------- 6. fps
@pytest.mark.parametrize("fps", [0, -5, float("nan"), float("inf"), "30", True])
def test_fps_must_be_a_positive_finite_number(mech, tmp_path, fps):
    """fps = 0 had raised numpy's LinAlgError, -5 an IndexError."""
    t, q = np.linspace(0, 1, 3), np.tile(mech.neutral(), (3, 1))
    with pytest.raises(ProblemError, match="fps must be a finite number of frames per second"):
        player.export_html(mech, t, q, tmp_path / "p.html", fps=fps)
    with pytest.raises(ProblemError, match="fps"):
        player.serve(mech, t, q, open_browser=False, fps=fps)
    with pytest.raises(ProblemError, match="fps"):
        player.animate(None, mech, t, q, fps=fps)  # refused before the scene is touched
    assert list(tmp_path.iterdir()) == []


def test_a_tiny_fps_gives_the_two_end_frames(mech, tmp_path):
    tt, fps = player.frame_times(0.0, 1.0, 1e-9)
    assert fps == 1e-9 and tt.tolist() == [0.0, 1.0]


# ---------------------------------------------------------------------- 7. --no-wait
def _first_scene_message(port: int) -> dict:
    import tornado.websocket

    async def first():
        ws = await tornado.websocket.websocket_connect(f"ws://127.0.0.1:{port}/")
        try:
            return await asyncio.wait_for(ws.read_message(), 10)
        finally:
            ws.close()

    return umsgpack.unpackb(asyncio.run(first()))


def test_no_wait_leaves_the_printed_server_running(rrr_result, capsys, monkeypatch):
    """The URL printed is live after the command returned (the server had been killed in
    ``finally``): the page loads, the scene is there, and the line says how to stop it."""
    monkeypatch.delenv("FIVEBAR_PIN_DETACHED_IDLE_S", raising=False)  # the 10 min default
    port = free_port()
    code, out, err = run(capsys, "play", rrr_result[0], "--urdf", RRR_URDF, "--no-browser",
                         "--no-wait", "--port", port)
    assert code == 0, err
    m = re.search(r"Meshcat viewer: (http://127\.0\.0\.1:(\d+)/static/) .*process (\d+), keeps "
                  r"running: stop it with `kill \3`; it stops by itself once no browser tab "
                  r"has been open on it for 10 min", out)
    assert m, out
    url, pid = m.group(1), int(m.group(3))
    assert int(m.group(2)) == port
    try:
        with urllib.request.urlopen(url, timeout=10) as r:
            assert r.status == 200 and b"meshcat" in r.read().lower()
        msg = _first_scene_message(port)
        assert msg["type"] == "set_object" or "path" in msg, msg
        assert any("three_rrr" in str(v) for v in msg.values()), list(msg)
    finally:
        os.kill(pid, signal.SIGKILL)


def test_detached_server_stops_when_idle(mech, monkeypatch, capsys):
    """A detached server stops by itself once no browser tab has been connected for
    DETACHED_IDLE_S (10 min, as the help says; 1 s here)."""
    assert player.DETACHED_IDLE_S == 600.0
    try:
        cli.main(["play", "--help"])
    except SystemExit:
        pass
    assert "after 10 min with no browser tab open" in " ".join(capsys.readouterr().out.split())
    monkeypatch.setenv("FIVEBAR_PIN_DETACHED_IDLE_S", "1")
    assert player.detached_idle_s() == 1.0
    t, q = np.linspace(0, 1, 3), np.tile(mech.neutral(), (3, 1))
    vis, url = player.serve(mech, t, q, open_browser=False, detach=True)
    proc = vis.window.server_proc
    try:
        with urllib.request.urlopen(url, timeout=10) as r:
            assert r.status == 200
        deadline = time.monotonic() + 15
        while proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        assert proc.poll() == 0  # stopped by itself: no browser tab connected
    finally:
        player.stop(vis)


# ---------------------------------------------------------------------- 8. atlas count
def test_atlas_counts_figures_not_files(tmp_path, monkeypatch, capsys):
    """--no-switch: 2 heat maps (the holding power and the best mode; no switch-energy or
    payback maps without switch solves), each written as PNG and SVG: "(2 heat maps)", not
    4."""
    from fivebar_pin.batch import atlas as atlas_mod
    from fivebar_pin.batch.engine import Engine

    monkeypatch.setattr(atlas_mod, "Engine", lambda workers=None, address=None:
                        Engine(workers=1, processes=False))
    out = tmp_path / "out"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code, stdout, err = run(capsys, "atlas", "--grid", "2", "--no-switch", "--out", out,
                                "--quiet")
    assert code == 0, err
    pngs, svgs = sorted(out.glob("*.png")), sorted(out.glob("*.svg"))
    assert len(pngs) == len(svgs) == 2
    (line,) = [ln for ln in stdout.splitlines() if ln.startswith("figures")]
    assert line.endswith(f"atlas.html ({len(pngs)} heat maps)"), line


@pytest.mark.parametrize("text", ["0", "-1", "nan", "inf", "ten"])
def test_a_bad_detached_idle_limit_is_refused(monkeypatch, text):
    monkeypatch.setenv("FIVEBAR_PIN_DETACHED_IDLE_S", text)
    with pytest.raises(ProblemError, match="FIVEBAR_PIN_DETACHED_IDLE_S"):
        player.detached_idle_s()
    monkeypatch.delenv("FIVEBAR_PIN_DETACHED_IDLE_S")
    assert player.detached_idle_s() == 600.0

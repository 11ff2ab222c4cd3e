"""The Meshcat player: self-contained HTML export, the live server, and a real headless
Chromium rendering of the exported page (marked ``browser``)."""

from __future__ import annotations

import base64
import os
import re
import shutil
import socket
import subprocess
import urllib.request
import warnings
import webbrowser

import numpy as np
import pytest
import umsgpack
from matplotlib.colors import rgb_to_hsv
from matplotlib.image import imread

from fivebar_pin.errors import FivebarPinError
from fivebar_pin.mechanism import Mechanism
from fivebar_pin.viz import player

K = 20  # frames of the synthetic trajectories
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--window-size=1024,768"]


def closed_trajectory(mech: Mechanism, amp: float = 0.3):
    """K frames over 1 s: actuated joints swing by +-amp [rad], passive joints close the loops."""
    t = np.linspace(0.0, 1.0, K)
    act = list(mech.actuated_indices())
    passive = [i for i in range(mech.nq) if i not in act]
    q, rows = mech.neutral(), []
    signs = np.resize([1.0, -1.0], len(act))
    for s in t:
        q = q.copy()
        q[act] = mech.neutral()[act] + amp * np.sin(np.pi * s) * signs
        for _ in range(50):
            r = mech.closure_residual(q)
            if np.linalg.norm(r) < 1e-12:
                break
            q[passive] -= np.linalg.lstsq(mech.closure_jacobian(q)[:, passive], r, rcond=None)[0]
        assert np.linalg.norm(mech.closure_residual(q)) < 1e-9
        rows.append(q)
    return t, np.array(rows)


@pytest.fixture(scope="module")
def four_bar(urdfplus_dir) -> Mechanism:
    return Mechanism.from_urdf(urdfplus_dir / "four_bar.urdf", actuated=["joint1"])


def commands(html: str) -> list[dict]:
    """The Meshcat commands embedded (base64 msgpack) in a static page."""
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def export(mech, path, trajectory=None, **kw):
    t, q = trajectory if trajectory is not None else (
        np.linspace(0, 1, K), mech.neutral() + 0.02 * np.sin(np.linspace(0, 3, K))[:, None])
    out = player.export_html(mech, t, q, path, **kw)
    assert out == path and path.is_file()
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]  # no temp file left
    html = path.read_text(encoding="utf-8")
    assert len(html.encode()) > 100_000 and "meshcat" in html.lower()
    return commands(html)


def object_paths(cmds) -> list[str]:
    return [c["path"] for c in cmds if c["type"] == "set_object"]


def test_export_fivebar(mech, tmp_path):
    cmds = export(mech, tmp_path / "fivebar.html", closed_trajectory(mech),
                  ee_frame="link_payload", markers=[(0.25, "O1", "output"), (0.6, "I1", "input")])
    paths = object_paths(cmds)
    assert sum("/fivebar/visuals/" in p for p in paths) == 13  # every URDF <visual>
    assert any(p.endswith("/ee_path") for p in paths)
    assert sum("/markers/" in p for p in paths) == 2
    anim = [c for c in cmds if c["type"] == "set_animation"]
    assert len(anim) == 1
    clips = anim[0]["animations"]
    assert {a["path"].split("/")[-1] for a in clips} >= {"link_A0C_0", "link_CFP_0"}
    clip = clips[0]["clip"]  # real time: last key time / fps = the trajectory's duration
    assert clip["fps"] == 30
    assert clip["tracks"][0]["keys"][-1]["time"] / clip["fps"] == pytest.approx(1.0)


def test_export_four_bar_fallback(four_bar, tmp_path):
    paths = object_paths(export(four_bar, tmp_path / "four_bar.html"))
    assert sum("/segments/" in p for p in paths) == 3  # joint1->joint2, and both loop points
    assert sum("/joints/" in p for p in paths) == 3
    assert any(p.endswith("/loops/constraint1") for p in paths)


def test_export_errors(mech, tmp_path):
    t, q = np.linspace(0, 1, 5), np.zeros((5, mech.nq))
    with pytest.raises(FivebarPinError, match="expected"):
        player.export_html(mech, t, q[:, :2], tmp_path / "a.html")
    with pytest.raises(FivebarPinError, match="strictly increasing"):
        player.export_html(mech, t[::-1], q, tmp_path / "a.html")
    with pytest.raises(FivebarPinError, match="no frame"):
        player.export_html(mech, t, q, tmp_path / "a.html", ee_frame="nope")
    with pytest.raises(FivebarPinError, match="marker 0"):
        player.export_html(mech, t, q, tmp_path / "a.html", markers=[(0.5, "x", "output")])
    assert list(tmp_path.iterdir()) == []


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_serve(mech, monkeypatch, capsys):
    opened = []
    monkeypatch.setattr(webbrowser, "open", lambda url, new=0: opened.append(url))
    monkeypatch.setattr(webbrowser, "get", lambda *a: (_ for _ in ()).throw(webbrowser.Error()))
    t, q = np.linspace(0, 1, 5), np.tile(mech.neutral(), (5, 1))
    vis, url = player.serve(mech, t, q)  # no browser available: no tab, no failure
    try:
        assert url.startswith("http://127.0.0.1:") and opened == []
        with urllib.request.urlopen(url, timeout=10) as r:
            assert r.status == 200 and b"meshcat" in r.read().lower()
    finally:
        player.stop(vis)
    assert capsys.readouterr().out == ""  # prints nothing

    monkeypatch.setattr(webbrowser, "get", lambda *a: object())
    port = _free_port()
    vis, url = player.serve(mech, t, q, port=port)
    try:
        assert f":{port}/" in url and opened == [url]
        with urllib.request.urlopen(url, timeout=10) as r:
            assert r.status == 200
    finally:
        player.stop(vis)


def test_serve_port_in_use(mech):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(FivebarPinError, match=f"port {port}.*in use"):
            player.serve(mech, [0.0, 1.0], np.zeros((2, mech.nq)), port=port,
                         open_browser=False)


def hue_count(rgb, hue, tol=0.05, sat=0.35, val=0.25) -> int:
    """Pixels whose hue is within tol of ``hue`` (0..1, cyclic), saturated and not dark."""
    hsv = rgb_to_hsv(rgb)
    dh = np.abs((hsv[..., 0] - hue + 0.5) % 1.0 - 0.5)
    return int(np.count_nonzero((dh < tol) & (hsv[..., 1] > sat) & (hsv[..., 2] > val)))


@pytest.mark.browser
@pytest.mark.parametrize("which", ["fivebar", "four_bar"])
def test_chromium_renders(which, request, tmp_path):
    """Headless Chromium shows the mechanism: >0.5 % of the central area differs from the
    background, and the bar blue (and for the five-bar the plate orange, the magenta and cyan
    markers) appear."""
    chromium = shutil.which("chromium")
    if chromium is None:
        pytest.skip("chromium not found on PATH (apt-get install -y chromium)")
    m = request.getfixturevalue("mech" if which == "fivebar" else "four_bar")
    kw = dict(ee_frame="link_payload", markers=[(0.25, "O1", "output"), (0.6, "I1", "input")])
    kw = kw if which == "fivebar" else {}
    page = tmp_path / "page" / "player.html"
    page.parent.mkdir()
    player.export_html(m, *closed_trajectory(m), page, **kw)
    shot = tmp_path / "shot.png"
    cmd = [chromium, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}",
           f"--screenshot={shot}", page.as_uri()]
    proc = subprocess.run(cmd, capture_output=True, timeout=60)
    assert proc.returncode == 0 and shot.is_file(), proc.stderr.decode(errors="replace")[-2000:]
    img = imread(shot)[..., :3]
    h, w = img.shape[:2]
    if which == "fivebar" and os.environ.get("FIVEBAR_PLAYER_SCREENSHOT"):
        shutil.copy(shot, os.environ["FIVEBAR_PLAYER_SCREENSHOT"])  # to look at it
    px = np.round(img * 255).astype(np.int32)
    colours, counts = np.unique(px.reshape(-1, 3), axis=0, return_counts=True)
    background = colours[np.argmax(counts)]
    centre = px[int(0.05 * h):int(0.95 * h), int(0.05 * w):int(0.95 * w)]
    differs = np.count_nonzero(np.abs(centre - background).max(axis=-1) > 25)
    frac = differs / (centre.shape[0] * centre.shape[1])
    rgb = img[int(0.05 * h):int(0.95 * h), int(0.05 * w):int(0.95 * w)]
    found = {"blue": hue_count(rgb, 0.597), "orange": hue_count(rgb, 0.094),
             "magenta": hue_count(rgb, 5 / 6), "cyan": hue_count(rgb, 0.5)}
    print(f"{which}: background {background.tolist()}, {differs} px = {100 * frac:.2f} % of "
          f"the central area differ; hue counts {found}")
    assert frac > 0.005
    assert found["blue"] > 1000
    if which == "fivebar":
        assert found["orange"] > 2000 and found["magenta"] > 50 and found["cyan"] > 50


# ---------------------------------------------------------------------- mesh visuals
def write_tetrahedron_stl(path) -> None:
    """A binary STL tetrahedron with vertices 0, e_x, e_y, e_z [m] (4 facets)."""
    import struct

    faces = [((0, 0, 0), (0, 1, 0), (1, 0, 0)), ((0, 0, 0), (1, 0, 0), (0, 0, 1)),
             ((0, 0, 0), (0, 0, 1), (0, 1, 0)), ((1, 0, 0), (0, 1, 0), (0, 0, 1))]
    with open(path, "wb") as f:
        f.write(b"\0" * 80 + struct.pack("<I", len(faces)))
        for face in faces:
            f.write(struct.pack("<12f", 0, 0, 0, *(c for v in face for c in v)) + b"\0\0")


MESH_ROBOT = """<?xml version="1.0"?>
<robot name="meshbot">
  <link name="base"><visual><geometry><mesh filename="{base}"/></geometry></visual></link>
  <link name="arm">
    <inertial><origin xyz="0.1 0 0"/><mass value="0.5"/>
      <inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><mesh filename="{arm}" scale="0.2 0.05 0.05"/></geometry>
      <material name="red"><color rgba="1 0 0 1"/></material></visual>
  </link>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="arm"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="10"/></joint>
  <transmission name="t"><joint name="shoulder"/><actuator name="m"/></transmission>
</robot>
"""


def mesh_robot(tmp_path, base="meshes/base.obj", arm="meshes/arm.stl"):
    """A one-joint arm whose visuals are an OBJ triangle (base) and a scaled STL tetrahedron
    (arm), the files in tmp_path/meshes; the URDF's mesh filenames as given."""
    (tmp_path / "meshes").mkdir(exist_ok=True)
    (tmp_path / "meshes" / "base.obj").write_text("v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nf 1 2 3\n")
    write_tetrahedron_stl(tmp_path / "meshes" / "arm.stl")
    path = tmp_path / "meshbot.urdf"
    path.write_text(MESH_ROBOT.format(base=base, arm=arm))
    return path


def meshfiles(cmds) -> dict[str, str]:
    """set_object path -> mesh format of every object whose geometry is a mesh file."""
    out = {}
    for c in cmds:
        if c["type"] == "set_object":
            for g in c["object"].get("geometries", []):
                if g.get("type") == "_meshfile":
                    out[c["path"]] = g["format"]
    return out


def test_play_html_draws_the_mesh_files(tmp_path, capsys):
    """``play --html`` of a solved switch: the STL and OBJ visuals are in the page as mesh
    files, the STL's ``scale`` in its shape transform; no fallback message."""
    from fivebar_pin import cli

    urdf = mesh_robot(tmp_path)
    out = tmp_path / "out"
    assert cli.main(["switch", "--urdf", str(urdf), "--from", "0", "--to", "0.5", "--N", "5",
                     "--T", "1", "--out", str(out), "--quiet"]) == 0
    page = tmp_path / "page.html"
    with warnings.catch_warnings():
        warnings.simplefilter("error", player.MeshFallbackWarning)
        assert cli.main(["play", str(out / "switch.npz"), "--urdf", str(urdf), "--html",
                         str(page)]) == 0
    err = capsys.readouterr().err
    assert "mesh" not in err, err
    cmds = commands(page.read_text(encoding="utf-8"))
    found = meshfiles(cmds)
    assert sorted(found.values()) == ["obj", "stl"], found
    arm = next(p for p, f in found.items() if f == "stl")
    scale = [c["matrix"] for c in cmds if c["type"] == "set_transform" and c["path"] == arm]
    np.testing.assert_allclose(np.diag(np.reshape(scale[0], (4, 4)))[:3], [0.2, 0.05, 0.05])


def test_missing_meshes_fall_back_to_simple_shapes_with_one_message(tmp_path):
    """Two of the files missing (a package:// one and a relative one): both named in ONE
    MeshFallbackWarning with what is drawn instead; the arm gets a sphere at its origin and
    a cylinder to its centre of mass (0.1 m), nothing crashes, the found mesh is still drawn."""
    urdf = mesh_robot(tmp_path, base="package://nowhere/meshes/base.obj", arm="meshes/gone.stl")
    mech = Mechanism.from_urdf(urdf)
    for sub in ("page", "page2"):
        (tmp_path / sub).mkdir()
    with pytest.warns(player.MeshFallbackWarning) as record:
        cmds = export(mech, tmp_path / "page" / "p.html")
    ours = [w for w in record if w.category is player.MeshFallbackWarning]
    assert len(ours) == 1  # (meshcat's ResourceWarnings may be recorded beside it)
    text = str(ours[0].message)
    for words in ("2 mesh files not found", "package://nowhere/meshes/base.obj (link base)",
                  "meshes/gone.stl (link arm)", "simple grey shapes", "pip install"):
        assert words in text, text
    paths = object_paths(cmds)
    assert meshfiles(cmds) == {}
    assert sum("/stand_ins/arm/" in p for p in paths) == 2  # sphere + cylinder to the COM
    assert sum("/stand_ins/base/" in p for p in paths) == 1  # sphere (its joint is at 0)
    # one found, one missing: the found one is drawn as a mesh
    urdf = mesh_robot(tmp_path, arm="meshes/gone.stl")
    with pytest.warns(player.MeshFallbackWarning, match="1 mesh file not found"):
        cmds = export(Mechanism.from_urdf(urdf), tmp_path / "page2" / "p.html")
    assert list(meshfiles(cmds).values()) == ["obj"]


def test_package_uris_resolve_through_the_package_dirs(tmp_path, monkeypatch):
    mesh_robot(tmp_path)
    pkg = tmp_path / "ros" / "mypkg"
    (pkg / "meshes").mkdir(parents=True)
    write_tetrahedron_stl(pkg / "meshes" / "arm.stl")
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "ros"))
    assert player.resolve_mesh("package://mypkg/meshes/arm.stl") == pkg / "meshes" / "arm.stl"
    assert player.resolve_mesh("package://otherpkg/meshes/arm.stl") is None
    assert player.resolve_mesh("meshes/arm.stl", tmp_path / "meshbot.urdf") == \
        tmp_path / "meshes" / "arm.stl"
    assert player.resolve_mesh(f"file://{tmp_path}/meshes/arm.stl") == \
        tmp_path / "meshes" / "arm.stl"


def test_view_direction_fits_the_mechanism(mech):
    """xy-planar: from +z (as before); planar in the xz plane (the 3-RRR): along its normal,
    from -y; spatial (the RSSR): oblique from +x, -y, +z."""
    from conftest import REPO

    np.testing.assert_array_equal(player.view_direction(mech), [0.0, 0.0, 1.0])
    rrr = Mechanism.from_urdf(REPO / "models" / "three_rrr.urdf")
    np.testing.assert_allclose(player.view_direction(rrr), [0.0, -1.0, 0.0], atol=1e-12)
    d = player.view_direction(Mechanism.from_urdf(REPO / "models" / "rssr.urdf"))
    assert d[0] > 0 and d[1] < 0 and d[2] > 0 and np.linalg.norm(d) == pytest.approx(1.0)

"""Meshcat player: a mechanism's visual geometry, animated along a trajectory.

Units and frames: the URDF world frame, lengths [m], times [s], ``q`` [rad] in Pinocchio's
joint order (``Mechanism.joint_names``). The camera (:func:`view_direction`) looks at a
mechanism planar in the xy plane along -z (+x right, +y up), at one planar in another plane
along its normal (world z up on the screen), at a spatial one obliquely from above (from
+x, -y, +z; z up); grid and axes are hidden; background white.

Geometry: the URDF ``<visual>`` primitives (cylinder, sphere, box) and meshes (.stl, .dae,
.obj, with their ``scale``) in their URDF colours. A mesh ``filename`` is looked up as written
(absolute or ``file://``), relative to the model file's directory, and for ``package://NAME/
REST`` in the package directories (:func:`package_dirs`: ``$ROS_PACKAGE_PATH``,
example-robot-data's share directory when the optional extra ``panda`` is installed, the model
file's directory and its parents). A mesh that is not found is drawn as simple shapes (a grey
cylinder from its link's origin to each child joint's origin, or to its centre of mass, and a
sphere at the origin), said once in a :class:`MeshFallbackWarning` naming every missing file.
A file without visuals gets fallback geometry: a dark sphere per joint, a blue cylinder from
each joint to each child joint and to each loop point on its link, and a red line between the
two points of each loop constraint (zero length when the loop is closed).

Legend: black line = end-effector path (the output frame, :func:`output_frame`); small
spheres centred on that path at the marker times: magenta = output singularity crossing
(kind "output"), cyan = input singularity (kind "input").

Frames: :func:`animate` samples at ``fps`` (default 30 frames/s) in real time, at most
:data:`MAX_FRAMES` frames: a longer clip is animated at the lower rate that fits (still in
real time), said in one :class:`FrameRateWarning`.
"""

from __future__ import annotations

import atexit
import contextlib
import html as html_lib
import io
import os
import re
import subprocess
import sys
import tempfile
import warnings
import webbrowser
import xml.etree.ElementTree as ET
from pathlib import Path

with warnings.catch_warnings():  # meshcat 0.3.2 imports the deprecated zmq.eventloop.ioloop
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat
import meshcat.geometry as mg
import meshcat.transformations as mtf
import numpy as np
import pinocchio as pin
from meshcat.animation import Animation

from ..checks import check_number
from ..errors import FivebarPinError, ProblemError
from ..formats._xml import origin_of
from ..result import atomic_write

MARKER_COLORS = {"output": 0xFF00FF, "input": 0x00FFFF}  # magenta, cyan
_FOV_DEG = 30.0  # vertical field of view (Meshcat's default 75 distorts a close object)
_Y_TO_Z = mtf.rotation_matrix(np.pi / 2, [1, 0, 0])  # Meshcat cylinders lie along y, coal's z
MESH_FORMATS = {".stl": mg.StlMeshGeometry, ".dae": mg.DaeMeshGeometry,
                ".obj": mg.ObjMeshGeometry}
_STAND_IN = 0xA6A6AD  # grey: the simple shapes drawn for a mesh that was not found
DEFAULT_FPS = 30.0  # frames/s of the animation when none is asked
#: the most frames one animation gets. Every frame is a set of transforms (one per drawn
#: shape) in the page and in the browser's memory: 2-5 kB of HTML and 1-2.5 ms of export a
#: frame (3000 frames: 6.5 MB and 3 s for the five-bar, 11 MB and 6 s for the 3-RRR, 14 MB
#: and 7 s for the dual Panda; a 20000 s horizon at 30 frames/s, 600000 frames, had run for
#: minutes at 840 MB). 1800 = one minute at 30 frames/s (a page of about 4-9 MB, a few
#: seconds); a longer clip gets a lower rate.
MAX_FRAMES = 1800
#: a server started with ``serve(..., detach=True)`` (``play --no-wait``) stops by itself once
#: no browser tab has been connected to it for this long [s]
DETACHED_IDLE_S = 600.0


def detached_idle_s() -> float:
    """The idle limit of a detached server [s]: ``$FIVEBAR_PIN_DETACHED_IDLE_S`` (a number
    > 0; the test suite sets a few seconds, so that the servers its ``play --no-wait`` runs
    start do not outlive it for 10 minutes), else :data:`DETACHED_IDLE_S`."""
    text = os.environ.get("FIVEBAR_PIN_DETACHED_IDLE_S")
    if text is None:
        return float(DETACHED_IDLE_S)
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (np.isfinite(value) and value > 0):
        raise ProblemError(f"FIVEBAR_PIN_DETACHED_IDLE_S={text!r}: not a number of seconds > 0")
    return value


class FrameRateWarning(UserWarning):
    """The clip would need more than :data:`MAX_FRAMES` frames: it is animated at a lower
    frame rate (still in real time)."""


class MeshFallbackWarning(UserWarning):
    """Mesh files of the model were not found: simple shapes are drawn in their place."""


def package_dirs(model_path=None) -> list[Path]:
    """Directories a ``package://NAME/REST`` mesh URI is looked up in (``DIR/NAME/REST``, or
    ``DIR/REST`` when DIR itself is named NAME): ``$ROS_PACKAGE_PATH``, example-robot-data's
    share directory (``cmeel.prefix/share`` in site-packages: the optional extra ``panda``),
    then the model file's directory and its parents."""
    import site

    dirs = [Path(d) for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if d]
    roots = list(site.getsitepackages()) + [site.getusersitepackages()]
    dirs += [Path(r) / "cmeel.prefix" / "share" for r in roots]
    if model_path is not None:
        here = Path(model_path).resolve().parent
        dirs += [here, *here.parents]
    return [d for d in dict.fromkeys(dirs) if d.is_dir()]


def resolve_mesh(filename: str, model_path=None, dirs=None) -> Path | None:
    """The mesh file a URDF ``filename`` names, or None if it is not found."""
    if filename.startswith("package://"):
        name, _, rest = filename[len("package://"):].partition("/")
        for d in package_dirs(model_path) if dirs is None else dirs:
            for candidate in ((d / rest,) if d.name == name else ()) + (d / name / rest,):
                if candidate.is_file():
                    return candidate.resolve()
        return None
    path = Path(filename[len("file://"):] if filename.startswith("file://") else filename)
    if not path.is_absolute() and model_path is not None:
        path = Path(model_path).resolve().parent / path
    return path.resolve() if path.is_file() else None


def _mesh_visuals(tree_xml: str, model_path):
    """The URDF with every found mesh's filename made absolute and every missing mesh's
    ``<visual>`` dropped; the dropped ones as {link: [filename, ...]} and, for those links,
    the points [m] (link frame) the stand-ins reach: the child joint origins, else the
    centre of mass."""
    root = ET.fromstring(tree_xml)
    dirs, missing = package_dirs(model_path), {}
    for link in root.findall("link"):
        for visual in link.findall("visual"):
            mesh = visual.find("geometry/mesh")
            if mesh is None:
                continue
            found = resolve_mesh(mesh.get("filename", ""), model_path, dirs)
            if found is not None and found.suffix.lower() in MESH_FORMATS:
                mesh.set("filename", str(found))
            else:
                missing.setdefault(link.get("name"), []).append(
                    mesh.get("filename", "") + ("" if found is None else " (format not drawn)"))
                link.remove(visual)
    children = {name: [] for name in missing}
    for joint in root.findall("joint"):
        parent = joint.find("parent")
        if parent is not None and parent.get("link") in children:
            xyz, _ = origin_of(joint.find("origin"), f"{model_path}: joint {joint.get('name')}")
            children[parent.get("link")].append(np.array(xyz))
    for link in root.findall("link"):
        origin = link.find("inertial/origin")
        if link.get("name") in children and not children[link.get("name")] and \
                origin is not None:
            xyz, _ = origin_of(origin, f"{model_path}: link {link.get('name')} <inertial>")
            children[link.get("name")].append(np.array(xyz))
    return (ET.tostring(root, encoding="unicode") if missing or "<mesh" in tree_xml
            else tree_xml), missing, children


def _stand_ins(model, missing, children, where) -> list:
    """Simple shapes for the links whose meshes were not found, and the one warning."""
    size = max([np.linalg.norm(model.jointPlacements[j].translation)
                for j in range(1, model.njoints)] + [1e-3])
    mat = mg.MeshPhongMaterial(color=_STAND_IN)
    items = []
    for link, points in children.items():
        if not model.existFrame(link):
            continue
        frame = model.frames[model.getFrameId(link)]
        jid, base = frame.parentJoint, frame.placement
        items.append((f"stand_ins/{link}/origin", jid, base, mg.Mesh(mg.Sphere(0.04 * size), mat),
                      np.eye(4), [[0, 0, 0]]))
        for k, p in enumerate(points):
            n = float(np.linalg.norm(p))
            if n > 1e-9:
                items.append((f"stand_ins/{link}/to_child_{k}", jid,
                              base * pin.SE3(_align_y(p), p / 2),
                              mg.Mesh(mg.Cylinder(n, 0.025 * size), mat), np.eye(4),
                              [[0, -n / 2, 0], [0, n / 2, 0]]))
    by_file: dict[str, list[str]] = {}
    for link, files in missing.items():
        for f in files:
            by_file.setdefault(f, []).append(link)
    listed = "; ".join(f"{f} (link{'s' if len(links) > 1 else ''} {', '.join(links)})"
                       for f, links in by_file.items())
    warnings.warn(f"{where}: {len(by_file)} mesh file{'s' if len(by_file) > 1 else ''} not "
                  f"found: {listed}; drawn instead as simple grey shapes (a cylinder from each "
                  "such link's origin to its child joints, or to its centre of mass, and a "
                  "sphere at its origin). For "
                  "example-robot-data's meshes install the extra: pip install -e '.[panda]'; "
                  "other package:// meshes: set ROS_PACKAGE_PATH", MeshFallbackWarning,
                  stacklevel=4)
    return items


def _hex(rgb) -> int:
    r, g, b = (int(round(255 * float(np.clip(c, 0, 1)))) for c in rgb[:3])
    return (r << 16) | (g << 8) | b


def _align_y(d: np.ndarray) -> np.ndarray:
    """A rotation whose y axis is along d (the identity if d is ~0)."""
    n = np.linalg.norm(d)
    return np.eye(3) if n < 1e-12 else pin.Quaternion.FromTwoVectors(
        np.array([0.0, 1.0, 0.0]), d / n).matrix()


def _shape(geom):
    """(meshcat object, fixed 4x4 offset, extent points [m] in the geometry frame)."""
    g, kind = geom.geometry, type(geom.geometry).__name__
    mat = mg.MeshPhongMaterial(color=_hex(geom.meshColor))
    if kind == "Cylinder":
        h = g.halfLength
        return mg.Mesh(mg.Cylinder(2 * h, g.radius), mat), _Y_TO_Z, [[0, 0, -h], [0, 0, h]]
    if kind == "Sphere":
        return mg.Mesh(mg.Sphere(g.radius), mat), np.eye(4), [[-g.radius] * 3, [g.radius] * 3]
    if kind == "Box":
        return mg.Mesh(mg.Box(2 * g.halfSide), mat), np.eye(4), [-g.halfSide, g.halfSide]
    suffix = Path(geom.meshPath).suffix.lower() if geom.meshPath else ""
    if suffix in MESH_FORMATS and Path(geom.meshPath).is_file():
        try:
            mesh = MESH_FORMATS[suffix].from_file(geom.meshPath)
        except (OSError, UnicodeDecodeError) as exc:
            raise FivebarPinError(f"visual \"{geom.name}\": mesh {geom.meshPath}: "
                                  f"{exc}") from None
        g.computeLocalAABB()  # coal loaded the vertices already scaled: the extent points
        lo, hi = np.array(g.aabb_local.min_), np.array(g.aabb_local.max_)
        corners = [[(lo, hi)[i >> k & 1][k] for k in range(3)] for i in range(8)]
        return mg.Mesh(mesh, mat), np.diag([*np.asarray(geom.meshScale, float), 1.0]), corners
    raise FivebarPinError(f"visual \"{geom.name}\": {kind} ({geom.meshPath!r}) is not supported "
                          "(the player draws URDF cylinders, spheres, boxes and .stl, .dae, "
                          ".obj meshes)")


def _items(mechanism, model):
    """Scene items: (path, joint id, placement in the joint frame, object, offset, points)."""
    if mechanism.source is None:
        raise FivebarPinError(f"{mechanism.name}: no URDF source to take the geometry from")
    where = mechanism.source.path or mechanism.name
    try:
        xml, missing, children = _mesh_visuals(mechanism.source.tree_xml,
                                               mechanism.source.path or None)
        gm = pin.buildGeomFromUrdfString(model, xml, pin.GeometryType.VISUAL)
    except (ValueError, RuntimeError, ET.ParseError) as exc:
        raise FivebarPinError(f"{where}: visual geometry: {exc}") from None
    items = [(f"visuals/{geom.name}", geom.parentJoint, geom.placement, *_shape(geom))
             for geom in gm.geometryObjects]
    if missing:
        items += _stand_ins(model, missing, children, where)
    if items:
        return items
    segments = [(model.parents[c], model.jointPlacements[c].translation, model.names[c])
                for c in range(1, model.njoints)]
    for lc in mechanism.loops:
        segments += [(lc.joint1, lc.placement1.translation, f"{lc.name}_1"),
                     (lc.joint2, lc.placement2.translation, f"{lc.name}_2")]
    size = max([np.linalg.norm(p) for _, p, _ in segments] + [1e-3])
    bar, joint = mg.MeshPhongMaterial(color=0x3373CC), mg.MeshPhongMaterial(color=0x262626)
    for jid, p, name in segments:
        n = float(np.linalg.norm(p))
        if n > 1e-9:
            items.append((f"segments/{model.names[jid]}-{name}", jid, pin.SE3(_align_y(p), p / 2),
                          mg.Mesh(mg.Cylinder(n, 0.015 * size), bar), np.eye(4),
                          [[0, -n / 2, 0], [0, n / 2, 0]]))
    items += [(f"joints/{model.names[j]}", j, pin.SE3.Identity(),
               mg.Mesh(mg.Sphere(0.04 * size), joint), np.eye(4), [[0, 0, 0]])
              for j in range(1, model.njoints)]
    return items


class _Scene:
    """The loaded scene: model, data, items and (fallback only) the drawn loop lines."""

    def __init__(self, vis, mechanism, q):
        self.model = mechanism.model
        self.data = self.model.createData()
        self.root, self.items = vis[mechanism.name], _items(mechanism, self.model)
        self.loops = () if self.items[0][0].startswith(("visuals/", "stand_ins/")) \
            else mechanism.loops
        self.root.delete()
        for node in ("/Grid", "/Axes"):
            vis[node].set_property("visible", False)
        for key in ("top_color", "bottom_color"):
            vis["/Background"].set_property(key, [1.0, 1.0, 1.0])
        for path, _, _, obj, offset, _ in self.items:
            self.root[path]["shape"].set_object(obj)
            self.root[path]["shape"].set_transform(offset)
        for lc in self.loops:
            self.root["loops"][lc.name].set_object(mg.Line(
                mg.PointsGeometry(np.array([[0, 0], [0, 1], [0, 0]], np.float32)),
                mg.LineBasicMaterial(color=0xE01010)))
        self.pose(self.root, q)

    def pose(self, target, q) -> None:
        """Set every item's transform at q [rad] on a Visualizer or an animation frame."""
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, np.asarray(q, float))
        for path, jid, pl, *_ in self.items:
            target[path].set_transform((data.oMi[jid] * pl).homogeneous)
        for lc in self.loops:  # unit y segment -> from the parent point to the child point
            p1 = (data.oMi[lc.joint1] * lc.placement1).translation
            d = (data.oMi[lc.joint2] * lc.placement2).translation - p1
            pose, scale = np.eye(4), [1.0, max(np.linalg.norm(d), 1e-9), 1.0]
            pose[:3, :3], pose[:3, 3] = _align_y(d), p1
            if hasattr(target, "current_frame"):  # animation frames: no scale in a transform
                target["loops"][lc.name].set_transform(pose)
                target["loops"][lc.name].set_property("scale", "vector3", scale)
            else:
                target["loops"][lc.name].set_transform(pose @ np.diag(scale + [1.0]))

    def points(self, q_rows) -> np.ndarray:
        """World extent points (N, 3) [m] of all items over the configurations q_rows."""
        pts = []
        for q in q_rows:
            pin.forwardKinematics(self.model, self.data, np.asarray(q, float))
            for _, jid, pl, _, _, local in self.items:
                m = self.data.oMi[jid] * pl
                pts.append(np.asarray(local, float) @ m.rotation.T + m.translation)
        return np.vstack(pts)


_OBLIQUE = np.array([0.8, -0.5, 0.45]) / np.linalg.norm([0.8, -0.5, 0.45])


def view_direction(mechanism) -> np.ndarray:
    """Unit world direction from the scene to the camera: +z for a mechanism planar in the xy
    plane, its plane normal for one planar in another plane (the sign that puts the camera on
    the -y side, or +x), else :data:`_OBLIQUE` (from +x, -y, +z)."""
    normal = getattr(mechanism, "plane_normal", None)
    if normal is None:
        return _OBLIQUE.copy()
    d = np.asarray(normal, float) / np.linalg.norm(normal)
    if abs(d[2]) > 1 - 1e-9:
        return np.array([0.0, 0.0, 1.0])
    return -d if d[1] > 1e-12 or (abs(d[1]) <= 1e-12 and d[0] < 0) else d


def frame_camera(vis, root, points: np.ndarray, margin: float = 1.25, view=None) -> None:
    """Look at world points (N, 3) [m], all in view, from the unit direction ``view`` (scene
    to camera, world; default +z: along -z with +x right, +y up; otherwise world z is up on
    the screen).

    Meshcat 0.3.2's orbit camera pivots about the world origin, so ``root`` (the mechanism's
    node) is shifted by minus the points' centre; its children keep their world poses.
    """
    d = np.array([0.0, 0.0, 1.0]) if view is None else np.asarray(view, float)
    d = d / np.linalg.norm(d)
    top = abs(d[2]) > 1 - 1e-9
    up = np.array([0.0, 1.0, 0.0]) if top else np.array([0.0, 0.0, 1.0]) - d[2] * d
    up /= np.linalg.norm(up)
    right = np.cross(up, d)
    lo, hi = points.min(axis=0), points.max(axis=0)
    centred = points - 0.5 * (lo + hi)
    half = max(np.abs(centred @ right).max(), np.abs(centred @ up).max(), 1e-3)
    dist = margin * half / np.tan(np.radians(_FOV_DEG) / 2) + np.ptp(centred @ d)
    root.set_transform(mtf.translation_matrix(-0.5 * (lo + hi)))
    vis["/Cameras/default"].set_transform(np.eye(4))
    camera = vis["/Cameras/default/rotated/<object>"]  # its frame (x, y, z) is world (x, -z, y)
    camera.set_property("fov", _FOV_DEG)
    camera.set_property("near", min(0.01, dist / 50))
    if top:
        camera.set_property("position", [0.0, dist, 1e-4 * dist])  # above, a hair towards -y
    else:
        p = dist * d
        camera.set_property("position", [float(p[0]), float(p[2]), float(-p[1])])


def build_scene(vis, mechanism, q=None) -> None:
    """Load the mechanism's geometry into ``vis``, posed at ``q`` [rad] (default neutral)."""
    q = mechanism.neutral() if q is None else q
    scene = _Scene(vis, mechanism, q)
    frame_camera(vis, scene.root, scene.points([q]), view=view_direction(mechanism))


def output_frame(mechanism, frame: str | None = None) -> str | None:
    """The frame whose path the player draws and at which it marks the crossings: ``frame``
    when given (ProblemError if the model has no such frame), else the mechanism's output
    frame as the modes layer defines it, the one ``statics`` and ``switch`` use
    (:func:`fivebar_pin.modes.mode_kinematics`' ``end_effector``: the paper's five-bar
    ``link_payload``, else the first of :data:`fivebar_pin.modes.generic.OUTPUT_FRAME_NAMES`
    the model has, e.g. ``end_effector`` of the 3-RRR and the Delta); None when the
    mechanism has no output frame (a four-bar without one: nothing to draw a path of)."""
    from ..modes import default_output_frame, mode_kinematics

    model = mechanism.model
    if frame is not None:
        if not model.existFrame(frame):
            raise ProblemError(f"{mechanism.name}: no frame named \"{frame}\"")
        return frame
    try:
        return mode_kinematics(mechanism).end_effector
    except FivebarPinError:  # modes not computable for this model: its named output frame
        return default_output_frame(mechanism)


def _check_fps(fps) -> float:
    """``fps`` [frames/s] as a float (default :data:`DEFAULT_FPS`); ProblemError unless it is
    a finite number > 0."""
    return DEFAULT_FPS if fps is None else check_number(
        "fps", fps, "positive", what="a finite number of frames per second > 0")


def frame_times(t0: float, t1: float, fps) -> tuple[np.ndarray, float]:
    """The animation's frame times [s] from t0 to t1 (both included) and the frame rate used
    [frames/s]: ``fps`` (validated by :func:`_check_fps`), lowered so that there are at most
    :data:`MAX_FRAMES` frames (with a :class:`FrameRateWarning` saying so)."""
    def times(rate):
        tt = t0 + np.arange(int(np.floor(span * rate + 1e-9)) + 1) / rate
        return np.append(tt, t1) if tt[-1] < t1 - 1e-9 else tt

    fps, span = _check_fps(fps), float(t1 - t0)
    wanted = np.floor(span * fps + 1e-9) + 1  # a float: no overflow for a huge span * fps
    if wanted <= MAX_FRAMES:  # the end time may add one frame
        tt = times(fps)
        if tt.size <= MAX_FRAMES:
            return tt, fps
    lowered = (MAX_FRAMES - 2) / span  # floor(span * lowered) + 2 <= MAX_FRAMES frames
    warnings.warn(f"the {span:g} s clip at {fps:g} frames/s would need {wanted:.0f} frames, "
                  f"more than the player's cap of {MAX_FRAMES} (each frame adds 2-5 kB to the "
                  f"page and 1-2.5 ms to the export): animated at {lowered:.4g} frames/s "
                  "instead, still in real time", FrameRateWarning, stacklevel=3)
    return times(lowered), lowered


def animate(vis, mechanism, t, q, ee_frame=None, markers=(), fps=None, play=True) -> None:
    """Build the scene and animate ``q`` (K, nq) [rad] at times ``t`` (K,) [s] in real time.

    Animation time 0 is t[0]; q is resampled by linear interpolation at ``fps`` (default
    :data:`DEFAULT_FPS`; ProblemError unless a finite number > 0), at most
    :data:`MAX_FRAMES` frames: a clip that would need more is animated at the rate that
    fits, with a :class:`FrameRateWarning`. ``ee_frame``: a Pinocchio frame name; draws the
    end-effector path (:func:`output_frame` gives the default). ``markers``: (time_s, label,
    kind) with kind "output" (magenta) or "input" (cyan), drawn at the end effector at
    time_s (needs ``ee_frame``): each sphere's centre is the path's point at time_s (a
    vertex of the drawn line).
    """
    fps = _check_fps(fps)
    t, q, nq = np.asarray(t, float).ravel(), np.asarray(q, float), mechanism.nq
    if q.ndim != 2 or q.shape != (t.size, nq) or t.size == 0:
        raise FivebarPinError(f"animate: t has shape {t.shape} and q {q.shape}; expected (K,) "
                              f"and (K, {nq}) with K >= 1")
    if not (np.isfinite(t).all() and np.isfinite(q).all() and (np.diff(t) > 0).all()):
        raise FivebarPinError("animate: t must be finite and strictly increasing, q finite")
    for i, (ts, label, kind) in enumerate(markers):
        if ee_frame is None or kind not in MARKER_COLORS or not t[0] <= ts <= t[-1]:
            raise FivebarPinError(f"animate: marker {i} ({ts!r}, {label!r}, {kind!r}) needs "
                                  f"ee_frame, kind output/input, time in [{t[0]}, {t[-1]}] s")
    model = mechanism.model
    if ee_frame is not None and not model.existFrame(ee_frame):
        raise FivebarPinError(f"animate: no frame \"{ee_frame}\" (frames: "
                              f"{', '.join(f.name for f in model.frames)})")
    tt, fps = frame_times(t[0], t[-1], fps)

    def q_at(times):
        return np.column_stack([np.interp(times, t, q[:, i]) for i in range(nq)])

    qq = q_at(tt)
    scene = _Scene(vis, mechanism, qq[0])
    anim = Animation(default_framerate=fps)
    for k in range(len(tt)):  # frame number k' = (t - t[0]) fps: the clip plays in real time
        with anim.at_frame(scene.root, (tt[k] - t[0]) * fps) as frame:
            scene.pose(frame, qq[k])
    points = [scene.points(qq)]
    if ee_frame is not None:
        data, fid = model.createData(), model.getFrameId(ee_frame)

        def ee(qk):  # world position [m] of the end-effector frame
            pin.framesForwardKinematics(model, data, np.asarray(qk, float))
            return data.oMf[fid].translation.copy()

        # the path's vertices: the frames and the marker times (each marker on a vertex)
        t_path = np.union1d(tt, [float(ts) for ts, _, _ in markers])
        path = np.array([ee(qk) for qk in q_at(t_path)])
        lift = np.zeros(3)  # a path in an xy plane is drawn just in front of the geometry
        if np.ptp(path[:, 2]) < 1e-9:
            lift[2] = points[0][:, 2].max() + 1e-3 - path[0, 2]
        path += lift
        points.append(path)
        scene.root["ee_path"].set_object(mg.Line(mg.PointsGeometry(path.T.astype(np.float32)),
                                                 mg.LineBasicMaterial(color=0x111111)))
        radius = 0.02 * np.ptp(np.vstack(points)[:, :2], axis=0).max()
        for i, (ts, label, kind) in enumerate(markers):
            node = scene.root["markers"][f"{i:02d}_{kind}_{str(label).replace('/', '_')}"]
            node.set_object(mg.Mesh(mg.Sphere(radius), mg.MeshPhongMaterial(
                color=MARKER_COLORS[kind])))
            centre = path[np.searchsorted(t_path, float(ts))]  # the path's point at ts
            node.set_transform(mtf.translation_matrix(centre))
    frame_camera(vis, scene.root, np.vstack(points), view=view_direction(mechanism))
    vis.set_animation(anim, play=play, repetitions=1)


def _visualizer(zmq_url=None):
    with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its URL itself
        return meshcat.Visualizer(zmq_url=zmq_url)


def stop(vis) -> None:
    """Kill the Meshcat server process that this module started for ``vis``."""
    proc = getattr(vis.window, "server_proc", None)
    if proc is not None and proc.poll() is None:
        proc.kill()
        proc.wait()


REJECTED_BACKGROUND = ([1.0, 0.80, 0.80], [0.85, 0.55, 0.55])  # top, bottom colours


def mark_rejected(vis, banner: str | None) -> None:
    """A rejected result is shown on a red background (the HTML page also gets a banner)."""
    if banner:
        top, bottom = REJECTED_BACKGROUND
        vis["/Background"].set_property("top_color", top)
        vis["/Background"].set_property("bottom_color", bottom)


#: the exported page's layout with a banner: the banner in the page's flow above the viewer,
#: one line (a long text ends in an ellipsis; hover shows it all, a click unfolds it), the
#: viewer filling the rest of the window, with Meshcat's controls at its own top right
_BANNER_STYLE = """<style>
html, body {height: 100%; margin: 0;}
body {display: flex; flex-direction: column; overflow: hidden;}
#fivebar-pin-banner {flex: none; max-height: 40vh; overflow: auto; background: #b00020;
  color: #fff; font: bold 15px sans-serif; padding: 4px 10px;}
#fivebar-pin-banner summary {display: block; cursor: pointer; white-space: nowrap;
  overflow: hidden; text-overflow: ellipsis;}
#fivebar-pin-banner[open] summary {white-space: normal;}
#fivebar-pin-viewer {position: relative; flex: 1 1 auto; min-height: 0; overflow: hidden;}
#fivebar-pin-viewer > #meshcat-pane {width: 100%; height: 100%;}
</style>"""
#: Meshcat 0.3.2 sizes its canvas to the window's height: to the viewer's box instead (also
#: when the banner unfolds)
_VIEWER_SIZE_SCRIPT = """<script>
(function () {
  var pane = document.getElementById("meshcat-pane");
  if (typeof viewer === "undefined" || !pane) { return; }
  var setSize = viewer.set_3d_pane_size.bind(viewer);
  viewer.set_3d_pane_size = function (w, h) {
    setSize(w === undefined ? pane.offsetWidth : w, h === undefined ? pane.offsetHeight : h);
  };
  if (window.ResizeObserver) {
    new ResizeObserver(function () { viewer.set_3d_pane_size(); }).observe(pane);
  }
  viewer.set_3d_pane_size();
})();
</script>"""
_PANE = re.compile(r'<div id="meshcat-pane">\s*</div>')


def _banner_html(banner: str) -> str:
    text = html_lib.escape(banner)
    return (f'<details id="fivebar-pin-banner" title="{text}"><summary>{text}</summary>'
            '</details>')


def _with_banner(page: str, banner: str) -> str:
    """The static page with ``banner`` above the viewer (see :data:`_BANNER_STYLE`)."""
    if not _PANE.search(page) or "</body>" not in page:
        raise FivebarPinError("export_html: this Meshcat version's page has no "
                              "<div id=\"meshcat-pane\"></div> to put the banner above")
    page = _PANE.sub(lambda m: _banner_html(banner) + '<div id="fivebar-pin-viewer">'
                     + m.group(0) + "</div>", page, count=1)
    head, _, tail = page.rpartition("</body>")
    return head + _BANNER_STYLE + _VIEWER_SIZE_SCRIPT + "</body>" + tail


def export_html(mechanism, t, q, path, banner: str | None = None, **kw) -> Path:
    """Write a self-contained HTML player (replays with no server) to ``path``, atomically.

    ``banner``: a text shown in a red bar above the viewer and a red background (a rejected
    result); the bar is one line (a long text is cut with an ellipsis, shown whole on hover
    and unfolded by a click) and the viewer fills the rest of the window, Meshcat's controls
    at its top right. ``kw``: as :func:`animate` (ee_frame, markers, fps, play; the frame
    count capped at :data:`MAX_FRAMES`).
    """
    path = Path(path)
    _check_fps(kw.get("fps"))  # before a server is started
    vis = _visualizer()
    try:
        animate(vis, mechanism, t, q, **kw)
        mark_rejected(vis, banner)
        html = vis.static_html()
    finally:
        stop(vis)
    if banner:
        html = _with_banner(html, banner)
    atomic_write(path, lambda f: f.write(html.encode("utf-8")))
    return path


# Meshcat's bridge (its web and websocket server) run by this module: argv = web port (0: the
# first free one from 7000) and idle limit [s] (0: none; else it stops once no browser tab has
# been connected for that long). Its start-up errors go to stderr (read by the launcher); once
# it prints its zmq URL, stdout and stderr go to /dev/null (the pipe is closed once read and
# nobody reads the rest: a detached server must not die of a write, nor fill a file).
_SERVER = """import os, sys, time
import tornado.ioloop
from meshcat.servers.zmqserver import ZMQWebSocketBridge as B
port, idle = int(sys.argv[1]) or None, float(sys.argv[2])
b = B(port=port)
print('zmq_url=' + b.zmq_url, flush=True)
null = os.open(os.devnull, os.O_WRONLY)
os.dup2(null, 1)
os.dup2(null, 2)
sys.stdout = sys.stderr = open(os.devnull, 'w')
last = [time.monotonic()]
def watch():
    if b.websocket_pool:
        last[0] = time.monotonic()
    elif time.monotonic() - last[0] > idle:
        b.ioloop.stop()
if idle > 0:
    tornado.ioloop.PeriodicCallback(watch, 1000 * min(1.0, idle / 4)).start()
b.run()
"""


def _visualizer_on_port(port: int | None, idle_s: float = 0.0, detach: bool = False):
    """A Visualizer on a Meshcat server of its own (its own session: a Ctrl-C in the terminal
    does not reach it), on web ``port`` (None: the first free one from 7000; meshcat 0.3.2's
    launcher cannot choose it). The server is killed when Python exits unless ``detach``;
    ``idle_s`` > 0: it stops by itself once no browser tab has been connected for idle_s."""
    err = tempfile.TemporaryFile()
    proc = subprocess.Popen([sys.executable, "-u", "-c", _SERVER, str(port or 0), str(idle_s)],
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=err,
                            start_new_session=True)
    line = proc.stdout.readline().decode().strip()
    proc.stdout.close()
    if not line.startswith("zmq_url="):
        proc.kill()
        proc.wait()
        err.seek(0)
        lines = err.read().decode(errors="replace").strip().splitlines() or ["no output"]
        why = "the port is in use" if "in use" in lines[-1] else lines[-1]
        raise FivebarPinError(f"cannot start the Meshcat server on port {port}: {why}"
                              if port else f"cannot start the Meshcat server: {why}")
    err.close()
    if not detach:
        atexit.register(lambda: proc.poll() is None and (proc.kill(), proc.wait()))
    try:
        vis = _visualizer(line[len("zmq_url="):])
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    vis.window.server_proc = proc
    return vis


def serve(mechanism, t, q, port=None, open_browser=True, banner: str | None = None,
          detach: bool = False, **kw):
    """Start a Meshcat server and animate in it; returns (visualizer, url).

    ``port``: the web port (default: the first free one from 7000); FivebarPinError if it is
    in use. The server lives until ``vis.window.server_proc`` is killed (:func:`stop`) or
    Python exits; with ``detach``, it outlives Python (its process id:
    ``vis.window.server_proc.pid``; stop it with ``kill PID``) and stops by itself once no
    browser tab has been connected to it for :func:`detached_idle_s` (10 min).
    A browser tab is opened only if ``open_browser`` and ``webbrowser`` finds a browser.
    ``banner``: a rejected result's label: the scene gets a red background.
    ``kw``: as :func:`animate`.
    """
    _check_fps(kw.get("fps"))  # before a server is started
    if port is None and not detach:
        vis = _visualizer()
    else:
        vis = _visualizer_on_port(None if port is None else int(port),
                                  detached_idle_s() if detach else 0.0, detach)
    try:
        animate(vis, mechanism, t, q, **kw)
        mark_rejected(vis, banner)
    except BaseException:
        stop(vis)
        raise
    url = vis.url()
    if open_browser:
        try:
            webbrowser.get()
            webbrowser.open(url, new=2)
        except webbrowser.Error:
            pass  # no browser available: just return the URL
    return vis, url

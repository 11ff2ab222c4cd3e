"""Write models/dual_panda.urdf: two Franka Panda arms holding one bar (Bordalba et al.'s
collaborative-arms benchmark, issue 13).

Needs the optional extra ``example-robot-data`` (``pip install -e ".[panda]"``, about 414 MB
installed): the arm is read from its ``panda_description/urdf/panda.urdf`` (links, inertias,
joints and their limits kept as they are; the hand and the fingers dropped: 7 joints an arm).

The model (SI units, z up as in ROS REP 103, so it takes gravity along -z):
- a common base link ``table``; arm ``left_`` on it at (0, -0.3, 0) turned +90 deg about z,
  arm ``right_`` at (0, +0.3, 0) turned -90 deg, so that the two face each other across
  0.6 m;
- a bar of 0.3 m and 0.5 kg (a solid rod, 2 cm in diameter) welded to ``left_panda_link8``
  (the flange) by a fixed joint, along the line from the left flange to the right one in the
  arms' ``ready`` pose q = (0, -pi/4, 0, -3 pi/4, 0, pi/2, pi/4);
- a URDF+ ``<loop type="fixed">`` (a weld: 6 rows) between the bar's far end and
  ``right_panda_link8``, with the relative rotation the two flanges have in the ready pose.
  The loop is closed by min-norm Newton from that pose (the flanges there are not 0.3 m
  apart); the closed configuration is written beside the model (``dual_panda_start.txt``) and
  is the benchmark's start; its goal (``dual_panda_goal.txt``) has the bar lifted by 0.1 m
  and turned by 30 deg about the vertical through its centre (:func:`lifted_and_turned`).
- 14 joints, all actuated (``<transmission>`` each): 8 degrees of freedom, 6 redundant
  torques.
Visuals: example-robot-data's Panda meshes by package:// URI (the player draws them when the
extra is installed, else simple shapes with one warning; the dynamics never read them), a
sphere at each flange, the bar as a box.

Usage: python scripts/make_dual_panda.py [--out models/dual_panda.urdf]

The benchmark (fivebar_pin.examples.DUAL_PANDA; scripts/bench_dual_panda.py times it):
    fivebar-pin switch --example dual-panda        (or: compare --example dual-panda)
which is, spelled out,
    fivebar-pin switch --urdf models/dual_panda.urdf --gravity 0 0 -9.81 \
        --from $(cat models/dual_panda_start.txt) --to $(cat models/dual_panda_goal.txt) \
        --guess linear --N 20 --Nc 3 --T 3
"""

from __future__ import annotations

import argparse
import math
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
READY = np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4])
BAR_LENGTH, BAR_MASS, BAR_RADIUS = 0.3, 0.5, 0.01  # [m], [kg], [m]
BASE_Y = 0.3  # [m] each base's distance from the middle
ARM_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
KEEP_LINKS = [f"panda_link{i}" for i in range(0, 9)]
FRANKA_DYNAMICS = ("D", "K", "mu_coulomb", "mu_viscous")  # <dynamics> attributes not in URDF


def panda_urdf() -> Path:
    try:
        import example_robot_data  # noqa: F401  (the loaders package, if present)
    except ImportError:
        pass
    import site

    for root in site.getsitepackages() + [site.getusersitepackages()]:
        path = Path(root) / "cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf"
        if path.is_file():
            return path
    sys.exit("example-robot-data is not installed: pip install -e '.[panda]' (about 414 MB)")


def _fmt(v) -> str:
    return " ".join(f"{float(x):.12g}" for x in v)


def _rpy(R: np.ndarray) -> np.ndarray:
    """URDF rpy (fixed-axis x, y, z) of a rotation matrix."""
    import pinocchio as pin

    return pin.rpy.matrixToRpy(R)


def _arm(src: ET.Element, prefix: str) -> list[ET.Element]:
    """The arm's links 0..8 and joints 1..8, renamed; each link keeps example-robot-data's
    visual meshes (package:// URIs: drawn by the player when the extra is installed, simple
    shapes with one warning otherwise); a link without a visual gets a sphere."""
    out = []
    for link in src.findall("link"):
        if link.get("name") not in KEEP_LINKS:
            continue
        new = ET.Element("link", name=prefix + link.get("name"))
        inertial = link.find("inertial")
        if inertial is not None and float(inertial.find("mass").get("value")) > 0:
            new.append(inertial)
        for vis in link.findall("visual"):
            new.append(vis)
        if not link.findall("visual"):
            vis = ET.SubElement(new, "visual")
            ET.SubElement(vis, "origin", xyz="0 0 0", rpy="0 0 0")
            geom = ET.SubElement(vis, "geometry")
            ET.SubElement(geom, "sphere", radius="0.06")
            mat = ET.SubElement(vis, "material", name=prefix + "grey")
            ET.SubElement(mat, "color", rgba="0.8 0.8 0.85 1")
        out.append(new)
    for joint in src.findall("joint"):
        name = joint.get("name")
        if name not in ARM_JOINTS + ["panda_joint8"]:
            continue
        joint.set("name", prefix + name)
        # what the loader does not model, dropped here so that the model loads without a
        # ModelWarning: the <safety_controller>'s soft limits and gains (the planner's bounds
        # are the <limit>s) and Franka's non-URDF <dynamics> attributes (joint elasticity D, K
        # and friction mu_coulomb, mu_viscous); damping and friction stay
        for sc in joint.findall("safety_controller"):
            joint.remove(sc)
        for dyn in joint.findall("dynamics"):
            for key in FRANKA_DYNAMICS:
                dyn.attrib.pop(key, None)
        joint.find("parent").set("link", prefix + joint.find("parent").get("link"))
        joint.find("child").set("link", prefix + joint.find("child").get("link"))
        out.append(joint)
    return out


def build(out: Path) -> tuple[Path, np.ndarray]:
    import pinocchio as pin

    robot = ET.Element("robot", name="dual_panda")
    robot.append(ET.Comment(" generated by scripts/make_dual_panda.py from example-robot-data's "
                            "panda.urdf; do not edit "))
    ET.SubElement(robot, "link", name="table")
    for prefix, y, yaw in (("left_", -BASE_Y, math.pi / 2), ("right_", BASE_Y, -math.pi / 2)):
        for elem in _arm(ET.parse(panda_urdf()).getroot(), prefix):
            robot.append(elem)
        mount = ET.SubElement(robot, "joint", name=prefix + "mount", type="fixed")
        ET.SubElement(mount, "parent", link="table")
        ET.SubElement(mount, "child", link=prefix + "panda_link0")
        ET.SubElement(mount, "origin", xyz=f"0 {y} 0", rpy=f"0 0 {yaw}")
    # flange poses in the ready pose, from the open tree
    tree_xml = ET.tostring(robot, encoding="unicode")
    model = pin.buildModelFromXML(tree_xml)
    data = model.createData()
    q = np.concatenate([READY, READY])
    pin.framesForwardKinematics(model, data, q)
    F1 = data.oMf[model.getFrameId("left_panda_link8")]
    F2 = data.oMf[model.getFrameId("right_panda_link8")]
    direction_world = F2.translation - F1.translation
    direction_world /= np.linalg.norm(direction_world)
    d1 = F1.rotation.T @ direction_world  # the bar's axis in the left flange frame
    # the bar: a link fixed to the left flange, its frame at the flange, x along the bar
    x = d1
    z = np.cross(x, [0.0, 0.0, 1.0] if abs(x[2]) < 0.9 else [1.0, 0.0, 0.0])
    z /= np.linalg.norm(z)
    R_bar = np.column_stack([x, np.cross(z, x), z])
    bar = ET.SubElement(robot, "link", name="bar")
    inertial = ET.SubElement(bar, "inertial")
    ET.SubElement(inertial, "origin", xyz=f"{BAR_LENGTH / 2} 0 0", rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=f"{BAR_MASS}")
    i_axial = 0.5 * BAR_MASS * BAR_RADIUS**2
    i_trans = BAR_MASS * (3 * BAR_RADIUS**2 + BAR_LENGTH**2) / 12
    ET.SubElement(inertial, "inertia", ixx=f"{i_axial:.9g}", iyy=f"{i_trans:.9g}",
                  izz=f"{i_trans:.9g}", ixy="0", ixz="0", iyz="0")
    vis = ET.SubElement(bar, "visual")
    ET.SubElement(vis, "origin", xyz=f"{BAR_LENGTH / 2} 0 0", rpy="0 0 0")
    ET.SubElement(ET.SubElement(vis, "geometry"), "box",
                  size=f"{BAR_LENGTH} {2 * BAR_RADIUS} {2 * BAR_RADIUS}")
    ET.SubElement(ET.SubElement(vis, "material", name="bar_orange"), "color", rgba="1 0.5 0 1")
    weld = ET.SubElement(robot, "joint", name="bar_mount", type="fixed")
    ET.SubElement(weld, "parent", link="left_panda_link8")
    ET.SubElement(weld, "child", link="bar")
    ET.SubElement(weld, "origin", xyz="0 0 0", rpy=_fmt(_rpy(R_bar)))
    # the weld loop: bar end (predecessor) to the right flange (successor), orientations as
    # the flanges have them in the ready pose
    R_end_in_flange2 = F2.rotation.T @ F1.rotation @ R_bar  # bar frame seen from flange 2
    loop = ET.SubElement(robot, "loop", name="bar_grasp", type="fixed")
    ET.SubElement(ET.SubElement(loop, "predecessor", link="bar"), "origin",
                  xyz=f"{BAR_LENGTH} 0 0", rpy="0 0 0")
    ET.SubElement(ET.SubElement(loop, "successor", link="right_panda_link8"), "origin",
                  xyz="0 0 0", rpy=_fmt(_rpy(R_end_in_flange2)))
    for prefix in ("left_", "right_"):
        for j in ARM_JOINTS:
            tr = ET.SubElement(robot, "transmission", name=f"{prefix}{j}_drive")
            ET.SubElement(tr, "joint", name=prefix + j)
            ET.SubElement(tr, "actuator", name=f"{prefix}{j}_motor")
    ET.indent(robot)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text('<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n")
    return out, q


def closed_start(path: Path, q0: np.ndarray) -> np.ndarray:
    """The ready pose moved onto the weld (min-norm Newton) and checked against the limits."""
    sys.path.insert(0, str(REPO))
    from fivebar_pin.mechanism import Mechanism
    from fivebar_pin.ocp.limits import JointLimits

    mech = Mechanism.from_urdf(path, gravity=(0.0, 0.0, -9.81))
    q, ok = mech.project_to_closure(q0)
    if not ok:
        sys.exit(f"the weld does not close from the ready pose (|eta| = "
                 f"{np.max(np.abs(mech.closure_residual(q))):.3g})")
    lim = JointLimits.from_mechanism(mech)
    bad = lim.state_violations(np.r_[q, np.zeros(mech.nv)], "start")
    if bad:
        sys.exit("; ".join(bad))
    return q


def lifted_and_turned(mech, q_start: np.ndarray, lift: float = 0.1, turn_deg: float = 30.0
                      ) -> np.ndarray:
    """The benchmark's goal: the bar raised by ``lift`` [m] and turned by ``turn_deg`` about
    the vertical through its centre, both arms on the weld; min-norm Newton on
    [eta(q); log6(T_target^-1 T_bar(q))] from the start (Pinocchio's frame Jacobian)."""
    import pinocchio as pin

    model, data = mech.model, mech.model.createData()
    fid = model.getFrameId("bar")
    pin.framesForwardKinematics(model, data, q_start)
    T0 = data.oMf[fid].copy()
    centre = T0.act(np.array([BAR_LENGTH / 2, 0.0, 0.0]))
    Rz = pin.utils.rotate("z", math.radians(turn_deg))
    target = pin.SE3(Rz @ T0.rotation, Rz @ (T0.translation - centre) + centre + [0, 0, lift])
    q = np.array(q_start, float)
    for _ in range(100):
        pin.framesForwardKinematics(model, data, q)
        err = pin.log6(target.inverse() * data.oMf[fid]).vector
        r = np.r_[mech.closure_residual(q), err]
        if np.max(np.abs(r)) < 1e-12:
            return q
        A = np.vstack([mech.closure_jacobian(q),
                       pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)])
        q = q - np.linalg.lstsq(A, r, rcond=None)[0]
    sys.exit(f"the goal pose is not reached (residual {np.max(np.abs(r)):.3g})")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "models" / "dual_panda.urdf")
    args = parser.parse_args(argv)
    path, q_ready = build(args.out)
    q = closed_start(path, q_ready)
    start = path.with_name("dual_panda_start.txt")
    start.write_text(" ".join(f"{x:.15f}" for x in q) + "\n")  # no exponents: argparse
    from fivebar_pin.mechanism import Mechanism

    mech = Mechanism.from_urdf(path, gravity=(0.0, 0.0, -9.81))
    goal = path.with_name("dual_panda_goal.txt")
    goal.write_text(" ".join(f"{x:.15f}" for x in lifted_and_turned(mech, q)) + "\n")
    print(f"wrote {path}, {start} (the ready pose moved {np.max(np.abs(q - q_ready)):.3f} rad "
          f"onto the weld) and {goal} (bar lifted 0.1 m and turned 30 deg)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Write the additional mechanism models: models/fourbar.urdf, models/fivebar_wide.urdf,
models/rssr.urdf, models/three_rrr.urdf and models/delta.urdf (URDF+ open trees cut at one or
more joints, closed by ``<loop_constraint>`` elements).

Conventions (those of scripts/make_fivebar_urdf.py and models/fivebar.urdf): SI units (m, kg,
kg m^2); planar mechanisms in the vertical xy plane with z joint axes, whose default gravity is
(0, -9.81, 0); spatial ones z up (ROS REP 103), default gravity (0, 0, -9.81)
(fivebar_pin/gravity.py);
a ``<visual>`` for every link in URDF colours; a ``<transmission>`` for every actuated joint.

Every model is assembled at its reference configuration (all joint coordinates zero): the
generator solves the loop geometry at chosen actuator angles and writes the joint origins
from it, with full double precision (``repr``), so that the loop points coincide to ~1e-17 m.
Planar models use link frames parallel to the world frame at the reference configuration
(as models/fivebar.urdf); so a joint coordinate is the change of the link's relative angle
from the reference.

Bars are solid steel cylinders (radius BAR_RADIUS, density DENSITY), centre of mass at the
midpoint, inertia tensor of a solid cylinder about its centre of mass, rotated to the bar's
direction. Point masses have zero inertia of their own and hang on fixed joints (Pinocchio
merges them into their parent link).

Models
------
fourbar (crank-rocker, Grashof: s + l = 0.04 + 0.12 <= p + q = 0.10 + 0.08):
    ground pivots O2 = (0, 0), O4 = (0.10, 0) m; crank O2A 0.04 m, coupler AB 0.12 m, rocker
    O4B 0.08 m; coupler point mass 0.05 kg at P = A + 0.06 e_AB + 0.03 e_perp (e_perp = e_AB
    turned +90 deg). Actuated: the crank joint "crank". Cut at B (coupler-rocker).
    Reference: crank angle 60 deg from +x, open branch (B above the line A-O4).
fivebar_wide (a symmetric five-bar, proportions unlike the paper's):
    ground pivots A0 = (0, 0), B0 = (0.06, 0) m; proximal links A0C and B0D 0.08 m; distal
    links CP and DP 0.10 m; payload 0.1 kg at the end effector P (on link_CP). Actuated: A0 and
    B0. Cut at P (between link_CP and link_DP). Reference: A0C at 120 deg, B0D at 60 deg from
    +x, P above the line CD (P = (0.03, 0.1407...) m).
rssr (spatial revolute-spherical-spherical-revolute):
    input crank about z at O2 = (0, 0, 0), length 0.02 m, reference angle 45 deg; output
    rocker about x at O4 = (0.04, 0.0, 0.06) m, length 0.05 m; coupler AB 0.09 m. The crank
    turns fully (|AB| = 0.09 m is reachable by the rocker at every crank angle). The
    spherical joint at A is three revolute joints (axes z, y, x of a frame whose x axis lies
    along AB at the reference configuration) with two massless intermediate links; the
    spherical joint at B is the cut, a 3-row point constraint. The last revolute at A spins
    the coupler about its own axis: the RSSR's idle degree of freedom (2 DOF, 1 actuator).
    Actuated: "crank". Reference: rocker angle solved for |AB| = 0.10 m (the branch with B
    below the rocker axis, z_B < 0.06).

three_rrr (a planar 3-RRR parallel manipulator in the xz plane, joint axes along -y;
    in-plane coordinates (x, z), rotations about -y, counter-clockwise seen from -y with x
    right and z up. The file's default gravity is REP 103's -z, IN the plane (a vertical
    3-RRR holding its platform); mounted horizontally, as 3-RRRs are usually built and as
    scripts/three_rrr_example.py --horizontal and the tests' switches use it, the gravity is
    (0, -9.81, 0), normal to the plane, and loads no actuator):
    base pivots A_i on a circle of radius 0.15 m at 240, 0 and 120 deg; proximal links
    A_iB_i 0.09 m, distal links B_iC_i 0.08 m; platform an equilateral triangle with its
    vertices C_i on a circle of radius 0.03 m at the same angles (platform centre at the
    origin, rotation 0, at the reference); platform plate 1.0 kg with its centre of mass at
    the centre. Each elbow B_i lies left of A_i -> C_i (in the (x, z) plane), which is working
    mode -1 of the generic leg measure for every leg. Actuated: A1, A2, A3. Tree: leg 1 (A1,
    B1, C1) carries the platform; legs 2 and 3 are cut at C2 and C3 (two point loops). The
    output frame "end_effector" (massless, on a fixed joint) is at the platform centre. A leg
    is stretched when |C_i - A_i| = 0.17 m (5 cm beyond the reference 0.12 m), folded at
    0.01 m.

delta (a spatial Delta robot, z up, gravity -z; drawn y up and turned by +90 deg about x):
    three legs at 90, 210 and 330 deg about the vertical z axis from +x; each an actuated
    revolute joint A_i about the horizontal tangent u_i of a circle of radius 0.12 m in the
    plane z = 0 (the base radius minus the platform radius: a Delta's platform only translates, so
    each parallelogram rod can be moved onto the platform centre, a standard equivalent
    model), an arm A_iB_i of 0.10 m (30 deg below the horizontal at the reference, pointing
    outwards), a universal joint at B_i (two revolute joints: first axis u_i, then w_i normal
    to u_i and to the rod at the reference, a massless cross in between), and a rod B_iP of
    0.22 m to the platform point P (0.1 kg point mass; the rods of a parallelogram lumped
    into one). Leg 1 carries the platform; the rods of legs 2 and 3 are cut at P (two 3-row
    point loops, ball joints). The universal joints' lock (the rod along u_i) is far out of
    the workspace. Actuated: A1, A2, A3; output frame "end_effector" at P.

Usage: python scripts/make_models.py [--out-dir models]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from make_fivebar_urdf import COLOURS, _transmission  # noqa: E402

BAR_RADIUS = 0.004  # [m]
DENSITY = 7850.0  # [kg/m^3], steel

FOURBAR = {
    "O2": (0.0, 0.0), "O4": (0.10, 0.0),
    "crank": 0.04, "coupler": 0.12, "rocker": 0.08,
    "theta_ref_deg": 60.0,
    "point_mass": 0.05, "point_along": 0.06, "point_across": 0.03,  # [kg], [m], [m]
}
FIVEBAR_WIDE = {
    "A0": (0.0, 0.0), "B0": (0.06, 0.0),
    "proximal": 0.08, "distal": 0.10,
    "theta_a_ref_deg": 120.0, "theta_b_ref_deg": 60.0,
    "payload": 0.1,
}
THREE_RRR = {
    "base_radius": 0.15, "platform_radius": 0.03,
    "angles_deg": (240.0, 0.0, 120.0),
    "proximal": 0.09, "distal": 0.08,
    "platform_mass": 1.0,  # [kg]
}
DELTA = {
    "radius": 0.12, "angles_deg": (90.0, 210.0, 330.0),
    "arm": 0.10, "rod": 0.22, "arm_down_deg": 30.0,
    "platform_mass": 0.1,  # [kg]
}
RSSR = {
    "O2": (0.0, 0.0, 0.0), "O4": (0.04, 0.0, 0.06),
    "crank": 0.02, "rocker": 0.05, "coupler": 0.09,
    "theta_ref_deg": 45.0,
}


# ---------------------------------------------------------------------- geometry
def circle_intersection(c1, r1, c2, r2, left: bool = True) -> np.ndarray:
    """A point at distance r1 from c1 and r2 from c2 (2D); ``left``: left of c1 -> c2."""
    c1, c2 = np.asarray(c1, float), np.asarray(c2, float)
    d = c2 - c1
    dist = float(np.linalg.norm(d))
    if not abs(r1 - r2) < dist < r1 + r2:
        raise ValueError(f"circles ({c1}, {r1}) and ({c2}, {r2}) do not intersect")
    along = (dist**2 + r1**2 - r2**2) / (2 * dist)
    across = math.sqrt(r1**2 - along**2)
    u = d / dist
    n = np.array([-u[1], u[0]])
    return c1 + along * u + (across if left else -across) * n


def bar_mass(length: float) -> float:
    return math.pi * BAR_RADIUS**2 * DENSITY * length


def bar_inertia(length: float, direction) -> np.ndarray:
    """Solid cylinder about its centre of mass, axis along ``direction`` (3D)."""
    m = bar_mass(length)
    axial, transverse = m * BAR_RADIUS**2 / 2, m * (3 * BAR_RADIUS**2 + length**2) / 12
    u = np.asarray(direction, float)
    u = u / np.linalg.norm(u)
    return transverse * np.eye(3) + (axial - transverse) * np.outer(u, u)


def fourbar_geometry(theta: float, p=FOURBAR) -> dict[str, np.ndarray]:
    """Closed-form position analysis (open branch: B left of A -> O4)."""
    o2, o4 = np.asarray(p["O2"], float), np.asarray(p["O4"], float)
    a = o2 + p["crank"] * np.array([math.cos(theta), math.sin(theta)])
    b = circle_intersection(a, p["coupler"], o4, p["rocker"], left=True)
    e = (b - a) / np.linalg.norm(b - a)
    pt = a + p["point_along"] * e + p["point_across"] * np.array([-e[1], e[0]])
    return {"O2": o2, "O4": o4, "A": a, "B": b, "P": pt}


def fivebar_wide_geometry(theta_a: float, theta_b: float, p=FIVEBAR_WIDE) -> dict:
    a0, b0 = np.asarray(p["A0"], float), np.asarray(p["B0"], float)
    c = a0 + p["proximal"] * np.array([math.cos(theta_a), math.sin(theta_a)])
    d = b0 + p["proximal"] * np.array([math.cos(theta_b), math.sin(theta_b)])
    pt = circle_intersection(c, p["distal"], d, p["distal"], left=True)  # above C-D
    return {"A0": a0, "B0": b0, "C": c, "D": d, "P": pt}


def rssr_geometry(p=RSSR) -> dict:
    """Reference configuration: the rocker angle phi (about +x, from +y) with |AB| = coupler."""
    o2, o4 = np.asarray(p["O2"], float), np.asarray(p["O4"], float)
    th = math.radians(p["theta_ref_deg"])
    a = o2 + p["crank"] * np.array([math.cos(th), math.sin(th), 0.0])
    w = o4 - a
    # |w + r4 (0, cos phi, sin phi)|^2 = L^2  ->  w_y cos phi + w_z sin phi = k
    r4, big_l = p["rocker"], p["coupler"]
    k = (big_l**2 - w @ w - r4**2) / (2 * r4)
    rho, base = math.hypot(w[1], w[2]), math.atan2(w[2], w[1])
    if abs(k) > rho:
        raise ValueError("RSSR does not assemble at the reference crank angle")
    candidates = [base + math.acos(k / rho), base - math.acos(k / rho)]
    points = [o4 + r4 * np.array([0.0, math.cos(f), math.sin(f)]) for f in candidates]
    phi, b = min(zip(candidates, points, strict=True), key=lambda fp: fp[1][2])  # B below the rocker axis
    return {"O2": o2, "O4": o4, "A": a, "B": b, "phi": phi}


def three_rrr_geometry(p=THREE_RRR) -> dict:
    """A_i, B_i, C_i (in-plane (x, z), m) at the reference: platform centre at the origin,
    rotation 0."""
    out = {}
    for i, ang in enumerate(p["angles_deg"], start=1):
        u = np.array([math.cos(math.radians(ang)), math.sin(math.radians(ang))])
        a, c = p["base_radius"] * u, p["platform_radius"] * u
        out[f"A{i}"], out[f"C{i}"] = a, c
        out[f"B{i}"] = circle_intersection(a, p["proximal"], c, p["distal"], left=True)
    return out


def frame_along(d) -> np.ndarray:
    """A rotation whose x axis is along d (3D, not along z)."""
    ex = np.asarray(d, float) / np.linalg.norm(d)
    ez = np.cross(ex, [0.0, 0.0, 1.0])
    ez /= np.linalg.norm(ez)
    ey = np.cross(ez, ex)
    return np.column_stack([ex, ey, ez])


def rpy_of(r: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw with R = Rz(yaw) Ry(pitch) Rx(roll) (|pitch| < 90 deg)."""
    pitch = math.asin(-r[2, 0])
    roll = math.atan2(r[2, 1], r[2, 2])
    yaw = math.atan2(r[1, 0], r[0, 0])
    return roll, pitch, yaw


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


# ---------------------------------------------------------------------- XML pieces
def _f(x: float) -> str:
    x = float(x)
    return "0" if x == 0 else repr(x)  # shortest round-trip text: the same double back


def _v(p) -> str:
    p = list(p) + [0.0] * (3 - len(p))
    return " ".join(_f(x) for x in p)


def _materials() -> str:
    return "".join(f'  <material name="{k}"><color rgba="{v}"/></material>\n'
                   for k, v in COLOURS.items())


def _cylinder_visual(start, end, material: str, radius: float = BAR_RADIUS) -> str:
    """A cylinder from start to end (link frame, 2D or 3D); URDF cylinders lie along z."""
    s = np.asarray(list(start) + [0.0] * (3 - len(start)), float)
    e = np.asarray(list(end) + [0.0] * (3 - len(end)), float)
    d = e - s
    length = float(np.linalg.norm(d))
    # rotate z onto d: yaw about z of the horizontal projection, then pitch from z
    yaw = math.atan2(d[1], d[0])
    pitch = math.atan2(math.hypot(d[0], d[1]), d[2])
    return (f'    <visual>\n      <origin xyz="{_v((s + e) / 2)}" rpy="0 {pitch:.10g} {yaw:.10g}"/>\n'
            f'      <geometry><cylinder radius="{radius}" length="{length:.10g}"/></geometry>\n'
            f'      <material name="{material}"/>\n    </visual>\n')


def _sphere_visual(at, radius: float, material: str) -> str:
    return (f'    <visual>\n      <origin xyz="{_v(at)}" rpy="0 0 0"/>\n'
            f'      <geometry><sphere radius="{radius}"/></geometry>\n'
            f'      <material name="{material}"/>\n    </visual>\n')


def _pin_visual(at) -> str:
    """A short dark cylinder along z (a planar pin joint)."""
    return (f'    <visual>\n      <origin xyz="{_v(at)}" rpy="0 0 0"/>\n'
            f'      <geometry><cylinder radius="0.006" length="0.01"/></geometry>\n'
            f'      <material name="joint"/>\n    </visual>\n')


def _inertial(mass: float, com, inertia: np.ndarray) -> str:
    i = np.asarray(inertia, float)
    return (f'    <inertial>\n      <origin xyz="{_v(com)}" rpy="0 0 0"/>\n'
            f'      <mass value="{_f(mass)}"/>\n'
            f'      <inertia ixx="{_f(i[0, 0])}" ixy="{_f(i[0, 1])}" ixz="{_f(i[0, 2])}" '
            f'iyy="{_f(i[1, 1])}" iyz="{_f(i[1, 2])}" izz="{_f(i[2, 2])}"/>\n'
            f'    </inertial>\n')


def _bar_link(name: str, vec, extra_visuals: str = "", pin: bool = True) -> str:
    """A bar from the link origin to ``vec`` (link frame)."""
    v3 = np.asarray(list(vec) + [0.0] * (3 - len(vec)), float)
    length = float(np.linalg.norm(v3))
    return (f'  <link name="{name}">\n'
            + _inertial(bar_mass(length), v3 / 2, bar_inertia(length, v3))
            + _cylinder_visual((0, 0, 0), v3, "bar")
            + (_pin_visual((0, 0, 0)) if pin else "")
            + extra_visuals + "  </link>\n")


def _point_mass_link(name: str, mass: float, radius: float = 0.008) -> str:
    return (f'  <link name="{name}">\n' + _inertial(mass, (0, 0, 0), np.zeros((3, 3)))
            + _sphere_visual((0, 0, 0), radius, "payload") + "  </link>\n")


def _joint(name: str, parent: str, child: str, xyz, kind: str = "revolute",
           axis=(0, 0, 1), rpy=(0.0, 0.0, 0.0)) -> str:
    limit = ('    <limit lower="-1e3" upper="1e3" effort="10" velocity="100"/>\n'
             if kind == "revolute" else "")
    ax = f'    <axis xyz="{_v(axis)}"/>\n' if kind != "fixed" else ""
    return (f'  <joint name="{name}" type="{kind}">\n    <parent link="{parent}"/>\n'
            f'    <child link="{child}"/>\n    <origin xyz="{_v(xyz)}" rpy="{_v(rpy)}"/>\n'
            + ax + limit + "  </joint>\n")


def _loop(name: str, parent: str, parent_origin, child: str, child_origin) -> str:
    return (f'  <loop_constraint name="{name}">\n    <parent link="{parent}"/>\n'
            f'    <parent_origin xyz="{_v(parent_origin)}"/>\n    <child link="{child}"/>\n'
            f'    <child_origin xyz="{_v(child_origin)}"/>\n  </loop_constraint>\n')


def _header(name: str, comment: str) -> str:
    if "--" in comment:  # not allowed inside an XML comment: the file would not parse
        raise ValueError(f"{name}: the header comment holds '--': {comment!r}")
    return ('<?xml version="1.0"?>\n'
            f"<!-- Generated by scripts/make_models.py. {comment} -->\n"
            f'<robot name="{name}">\n' + _materials())


# ---------------------------------------------------------------------- models
def fourbar_urdf(p=FOURBAR) -> str:
    g = fourbar_geometry(math.radians(p["theta_ref_deg"]), p)
    o2, o4, a, b, pt = g["O2"], g["O4"], g["A"], g["B"], g["P"]
    return (
        _header("fourbar", "Grashof crank-rocker four-bar, crank actuated, cut at the\n"
                "     coupler-rocker joint B; xy plane, gravity -y; SI units. Reference\n"
                f"     configuration (q = 0): crank at {p['theta_ref_deg']:g} deg, open branch.")
        + '  <link name="base_link">\n' + _cylinder_visual(o2, o4, "joint", 0.003)
        + _pin_visual(o2) + _pin_visual(o4) + "  </link>\n"
        + _joint("crank", "base_link", "link_crank", o2)
        + _bar_link("link_crank", a - o2)
        + _joint("coupler", "link_crank", "link_coupler", a - o2)
        + _bar_link("link_coupler", b - a,
                    _cylinder_visual(b - a, pt - a, "plate", 0.003)
                    + _cylinder_visual(pt - a, (0, 0), "plate", 0.003)
                    + _pin_visual(b - a))
        + _joint("coupler_point", "link_coupler", "link_coupler_point", pt - a, kind="fixed")
        + _point_mass_link("link_coupler_point", p["point_mass"])
        + _joint("rocker", "base_link", "link_rocker", o4)
        + _bar_link("link_rocker", b - o4)
        + _loop("loop_B", "link_coupler", b - a, "link_rocker", b - o4)
        + _transmission("crank")
        + "</robot>\n")


def fivebar_wide_urdf(p=FIVEBAR_WIDE) -> str:
    g = fivebar_wide_geometry(math.radians(p["theta_a_ref_deg"]), math.radians(p["theta_b_ref_deg"]), p)
    a0, b0, c, d, pt = g["A0"], g["B0"], g["C"], g["D"], g["P"]
    return (
        _header("fivebar_wide", "symmetric five-bar (ground 0.06 m, proximal 0.08 m, distal\n"
                "     0.10 m, 0.1 kg at P), actuated at A0 and B0, cut at P; xy plane, gravity -y.\n"
                f"     Reference (q = 0): A0C at {p['theta_a_ref_deg']:g} deg, B0D at "
                f"{p['theta_b_ref_deg']:g} deg, P above CD.")
        + '  <link name="base_link">\n' + _cylinder_visual(a0, b0, "joint", 0.003)
        + _pin_visual(a0) + _pin_visual(b0) + "  </link>\n"
        + _joint("A0", "base_link", "link_A0C", a0)
        + _bar_link("link_A0C", c - a0)
        + _joint("C", "link_A0C", "link_CP", c - a0)
        + _bar_link("link_CP", pt - c)
        + _joint("payload_P", "link_CP", "link_payload", pt - c, kind="fixed")
        + _point_mass_link("link_payload", p["payload"])
        + _joint("B0", "base_link", "link_B0D", b0)
        + _bar_link("link_B0D", d - b0)
        + _joint("D", "link_B0D", "link_DP", d - b0)
        + _bar_link("link_DP", pt - d)
        + _loop("loop_P", "link_CP", pt - c, "link_DP", pt - d)
        + _transmission("A0") + _transmission("B0")
        + "</robot>\n")


def rssr_urdf(p=RSSR) -> str:
    g = rssr_geometry(p)
    o2, o4, a, b = g["O2"], g["O4"], g["A"], g["B"]
    r_s = frame_along(b - a)  # spherical-joint frame at A, x along AB (world = its parent's)
    rpy = rpy_of(r_s)
    assert np.allclose(rpy_matrix(*rpy), r_s, atol=1e-14)
    length = float(np.linalg.norm(b - a))
    ball = _sphere_visual((0, 0, 0), 0.007, "joint")
    return (
        _header("rssr", "spatial RSSR linkage: crank about z at O2, rocker about x at O4,\n"
                "     spherical joint A as three revolute joints (z, y, x of a frame with x\n"
                "     along AB), spherical joint B as the cut (3-row point constraint).\n"
                "     Crank actuated; gravity -y; SI units. Reference (q = 0): crank at "
                f"{p['theta_ref_deg']:g} deg, rocker angle {math.degrees(g['phi']):.6f} deg "
                "about +x from +y.")
        + '  <link name="base_link">\n'
        + _cylinder_visual(o2 - [0, 0, 0.01], o2 + [0, 0, 0.01], "joint", 0.005)
        + _cylinder_visual(o4 - [0.01, 0, 0], o4 + [0.01, 0, 0], "joint", 0.005)
        + _cylinder_visual(o2, [o4[0], 0, 0], "joint", 0.002)
        + _cylinder_visual([o4[0], 0, 0], o4, "joint", 0.002)
        + "  </link>\n"
        + _joint("crank", "base_link", "link_crank", o2)
        + _bar_link("link_crank", a - o2, pin=False)
        + _joint("sA_z", "link_crank", "link_sA1", a - o2, rpy=rpy)
        + f'  <link name="link_sA1">\n{ball}  </link>\n'  # massless
        + _joint("sA_y", "link_sA1", "link_sA2", (0, 0, 0), axis=(0, 1, 0))
        + f'  <link name="link_sA2">\n{_sphere_visual((0, 0, 0), 0.006, "plate")}  </link>\n'
        + _joint("sA_x", "link_sA2", "link_coupler", (0, 0, 0), axis=(1, 0, 0))
        + _bar_link("link_coupler", (length, 0, 0), _sphere_visual((length, 0, 0), 0.007, "joint"),
                    pin=False)
        + _joint("rocker", "base_link", "link_rocker", o4, axis=(1, 0, 0))
        + _bar_link("link_rocker", b - o4, pin=False)
        + _loop("loop_B", "link_coupler", (length, 0, 0), "link_rocker", b - o4)
        + _transmission("crank")
        + "</robot>\n")


def _xz(p) -> np.ndarray:
    """An in-plane point (x, z) as a 3D point (x, 0, z)."""
    return np.array([p[0], 0.0, p[1]], float)


def _axle_visual(at) -> str:
    """A short dark cylinder along y (a pin joint of a mechanism in the xz plane)."""
    return (f'    <visual>\n      <origin xyz="{_v(at)}" rpy="{_f(math.pi / 2)} 0 0"/>\n'
            f'      <geometry><cylinder radius="0.006" length="0.01"/></geometry>\n'
            f'      <material name="joint"/>\n    </visual>\n')


def _xz_bar_link(name: str, vec) -> str:
    v3 = np.asarray(vec, float)
    length = float(np.linalg.norm(v3))
    return (f'  <link name="{name}">\n'
            + _inertial(bar_mass(length), v3 / 2, bar_inertia(length, v3))
            + _cylinder_visual((0, 0, 0), v3, "bar") + _axle_visual((0, 0, 0)) + "  </link>\n")


def _plate_link(name: str, corners, mass: float) -> str:
    """A triangular plate in the xz plane (link frame at corners[0], 3D points) of uniform
    density: centre of mass at the centroid, inertia about the plane normal
    m (a^2 + b^2 + c^2) / 36 (sides a, b, c), half of it about each in-plane axis."""
    pts = [np.asarray(c, float) for c in corners]
    com = sum(pts) / 3
    sides = [np.linalg.norm(pts[i] - pts[(i + 1) % 3]) for i in range(3)]
    i_n = mass * sum(x * x for x in sides) / 36.0
    inertia = np.diag([i_n / 2, i_n, i_n / 2])  # normal along y
    vis = "".join(_cylinder_visual(pts[i], pts[(i + 1) % 3], "plate", 0.004) for i in range(3))
    return (f'  <link name="{name}">\n' + _inertial(mass, com, inertia) + vis
            + "".join(_axle_visual(c) for c in pts) + "  </link>\n")


def three_rrr_urdf(p=THREE_RRR) -> str:
    g = {k: _xz(v) for k, v in three_rrr_geometry(p).items()}
    axis = (0.0, -1.0, 0.0)
    c1 = g["C1"]
    base = '  <link name="base_link">\n' + "".join(
        _axle_visual(g[f"A{i}"]) for i in (1, 2, 3)) + "".join(
        _cylinder_visual(g[f"A{i}"], g[f"A{i % 3 + 1}"], "joint", 0.002) for i in (1, 2, 3)
    ) + "  </link>\n"
    legs = ""
    for i in (1, 2, 3):
        a, b, c = g[f"A{i}"], g[f"B{i}"], g[f"C{i}"]
        legs += (_joint(f"A{i}", "base_link", f"link_A{i}B{i}", a, axis=axis)
                 + _xz_bar_link(f"link_A{i}B{i}", b - a)
                 + _joint(f"B{i}", f"link_A{i}B{i}", f"link_B{i}C{i}", b - a, axis=axis)
                 + _xz_bar_link(f"link_B{i}C{i}", c - b))
        if i == 1:
            legs += (_joint("C1", "link_B1C1", "link_platform", c - b, axis=axis)
                     + _plate_link("link_platform", [np.zeros(3), g["C2"] - c1, g["C3"] - c1],
                                   p["platform_mass"])
                     + _joint("platform_centre", "link_platform", "end_effector", -c1,
                              kind="fixed")
                     + '  <link name="end_effector"/>\n')
    loops = "".join(_loop(f"loop_C{i}", "link_platform", g[f"C{i}"] - c1,
                          f"link_B{i}C{i}", g[f"C{i}"] - g[f"B{i}"]) for i in (2, 3))
    return (
        _header("three_rrr", "planar 3-RRR parallel manipulator in the xz plane (joint axes\n"
                "     -y; default gravity -z, in the plane; mounted horizontally: gravity -y,\n"
                "     normal to the plane, (0, -9.81, 0) m/s^2): base circle 0.15 m,\n"
                "     proximal 0.09 m, distal 0.08 m, platform circle 0.03 m, plate 1.0 kg;\n"
                "     actuated A1, A2, A3; legs 2 and 3 cut at C2, C3. Reference (q = 0):\n"
                "     platform centre at the origin, rotation 0, every elbow B_i left of\n"
                "     A_i -> C_i.")
        + base + legs + loops
        + "".join(_transmission(f"A{i}") for i in (1, 2, 3))
        + "</robot>\n")


DELTA_Y_TO_Z = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def delta_geometry(p=DELTA) -> dict:
    """A_i, B_i (3D, m), axes u_i, w_i and the platform point P at the reference, in the
    file's frame: z up, the base in the plane z = 0, the platform below it."""
    out = {}
    down = math.radians(p["arm_down_deg"])
    y = np.array([0.0, 1.0, 0.0])
    for i, ang in enumerate(p["angles_deg"], start=1):
        a_ = math.radians(ang)
        radial = np.array([math.cos(a_), 0.0, -math.sin(a_)])  # about +y, from +x
        out[f"A{i}"] = p["radius"] * radial
        out[f"u{i}"] = np.cross(y, radial)
        out[f"B{i}"] = out[f"A{i}"] + p["arm"] * (math.cos(down) * radial - math.sin(down) * y)
    b = out["B1"]
    horizontal = math.hypot(b[0], b[2])
    out["P"] = np.array([0.0, b[1] - math.sqrt(p["rod"] ** 2 - horizontal**2), 0.0])
    for i in (1, 2, 3):
        w = np.cross(out[f"u{i}"], out["P"] - out[f"B{i}"])
        out[f"w{i}"] = w / np.linalg.norm(w)
    # drawn above with y up; the file is z up (ROS REP 103, so the default gravity -z pulls
    # the platform down): every point and axis turned by +90 deg about x, (x, y, z) ->
    # (x, -z, y)
    return {k: DELTA_Y_TO_Z @ v for k, v in out.items()}


def delta_urdf(p=DELTA) -> str:
    g = delta_geometry(p)
    ball = _sphere_visual((0, 0, 0), 0.008, "joint")
    base = '  <link name="base_link">\n' + "".join(
        _cylinder_visual(g[f"A{i}"] - 0.015 * g[f"u{i}"], g[f"A{i}"] + 0.015 * g[f"u{i}"],
                         "joint", 0.008) for i in (1, 2, 3)) + "".join(
        _cylinder_visual(g[f"A{i}"], g[f"A{i % 3 + 1}"], "joint", 0.003) for i in (1, 2, 3)
    ) + "  </link>\n"
    legs = ""
    for i in (1, 2, 3):
        a, b, pt = g[f"A{i}"], g[f"B{i}"], g["P"]
        legs += (_joint(f"A{i}", "base_link", f"link_arm{i}", a, axis=g[f"u{i}"])
                 + _bar_link(f"link_arm{i}", b - a, pin=False)
                 + _joint(f"B{i}u", f"link_arm{i}", f"link_cross{i}", b - a, axis=g[f"u{i}"])
                 + f'  <link name="link_cross{i}">\n{ball}  </link>\n'  # massless
                 + _joint(f"B{i}w", f"link_cross{i}", f"link_rod{i}", (0, 0, 0), axis=g[f"w{i}"])
                 + _bar_link(f"link_rod{i}", pt - b, pin=False))
        if i == 1:
            legs += (_joint("platform", "link_rod1", "link_platform", pt - b, kind="fixed")
                     + '  <link name="link_platform">\n'
                     + _inertial(p["platform_mass"], (0, 0, 0), np.eye(3) * 1e-5)
                     + _sphere_visual((0, 0, 0), 0.015, "payload") + "  </link>\n"
                     + _joint("end_effector_joint", "link_platform", "end_effector", (0, 0, 0),
                              kind="fixed")
                     + '  <link name="end_effector"/>\n')
    loops = "".join(_loop(f"loop_P{i}", "link_platform", (0, 0, 0), f"link_rod{i}",
                          g["P"] - g[f"B{i}"]) for i in (2, 3))
    return (
        _header("delta", "spatial Delta robot (z up, gravity -z): base radius 0.12 m (platform\n"
                "     radius folded in), arms 0.10 m, rods 0.22 m, universal joints at the\n"
                "     elbows, a 0.1 kg platform point P; actuated A1, A2, A3; legs 2 and 3 cut\n"
                "     at P (ball joints). Reference (q = 0): arms 30 deg below the horizontal.")
        + base + legs + loops
        + "".join(_transmission(f"A{i}") for i in (1, 2, 3))
        + "</robot>\n")


MODELS = {"fourbar.urdf": fourbar_urdf, "fivebar_wide.urdf": fivebar_wide_urdf,
          "rssr.urdf": rssr_urdf, "three_rrr.urdf": three_rrr_urdf,
          "delta.urdf": delta_urdf}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out-dir", type=Path, default=Path(__file__).parents[1] / "models")
    args = parser.parse_args()
    for name, make in MODELS.items():
        path = args.out_dir / name
        path.write_text(make())
        print(f"wrote {path}")


if __name__ == "__main__":
    main()

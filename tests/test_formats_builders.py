"""Small URDF+ test mechanisms written from Python, one per closure kind, and the independent
references the format tests compare with (finite differences, frame Jacobians, a KKT solve
from Pinocchio's own mass matrix). The tests at the bottom check the builders themselves.

Every mechanism is closed at q = 0 by construction: the loop frames are placed, in each link,
at the world frame W where the two links meet at q = 0 (computed with Pinocchio's forward
kinematics of the open tree), unless ``open_by`` shifts the successor's origin.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from fivebar_pin.mechanism import Mechanism


@dataclass(frozen=True)
class Joint:
    name: str
    parent: str
    child: str
    xyz: tuple = (0.0, 0.0, 0.0)
    rpy: tuple = (0.0, 0.0, 0.0)
    axis: tuple = (0.0, 0.0, 1.0)
    type: str = "continuous"


def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def _inertial(k: int) -> str:
    """A physical inertial: mass 0.2-0.5 kg, an off-centre COM, principal moments that obey
    the triangle inequality, products of inertia (rotated principal axes)."""
    mass = 0.2 + 0.05 * (k % 7)
    com = (0.04 + 0.01 * (k % 3), 0.01 * ((k % 5) - 2), 0.005 * (k % 2))
    rot = pin.rpy.rpyToMatrix(0.3 * k, 0.2, -0.1 * k)
    inertia = rot @ np.diag([2e-3, 3e-3 + 1e-4 * k, 4e-3]) @ rot.T
    i = inertia.tolist()
    return (f'<inertial><origin xyz="{_fmt(com)}"/><mass value="{mass!r}"/>'
            f'<inertia ixx="{i[0][0]!r}" ixy="{i[0][1]!r}" ixz="{i[0][2]!r}" '
            f'iyy="{i[1][1]!r}" iyz="{i[1][2]!r}" izz="{i[2][2]!r}"/></inertial>')


def tree_urdf(name: str, joints: list[Joint], extra: str = "", root: str = "base") -> str:
    links = [root] + [j.child for j in joints]
    body = [f'<link name="{root}"/>']
    body += [f'<link name="{link}">{_inertial(k)}</link>' for k, link in enumerate(links[1:])]
    for j in joints:
        limit = ('<limit lower="-3" upper="3" effort="10" velocity="10"/>'
                 if j.type in ("revolute", "prismatic") else "")
        body.append(f'<joint name="{j.name}" type="{j.type}"><parent link="{j.parent}"/>'
                    f'<child link="{j.child}"/><origin xyz="{_fmt(j.xyz)}" rpy="{_fmt(j.rpy)}"/>'
                    f'<axis xyz="{_fmt(j.axis)}"/>{limit}</joint>')
    return (f'<?xml version="1.0"?>\n<robot name="{name}">\n  ' + "\n  ".join(body)
            + f"\n  {extra}\n</robot>\n")


def link_pose_at_zero(joints: list[Joint], link: str) -> pin.SE3:
    """World pose of a link frame at q = 0 (Pinocchio forward kinematics of the tree)."""
    model = pin.buildModelFromXML(tree_urdf("tree", joints))
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    return data.oMf[model.getFrameId(link, pin.FrameType.BODY)]


def _origin(pose: pin.SE3) -> str:
    return f'<origin xyz="{_fmt(pose.translation)}" rpy="{_fmt(pin.rpy.matrixToRpy(pose.rotation))}"/>'


def loop_xml(joints: list[Joint], name: str, kind: str, pred: str, succ: str,
             frame_world: pin.SE3, axis=(0.0, 0.0, 1.0), open_by=(0.0, 0.0, 0.0)) -> str:
    """A URDF+ <loop> whose two frames coincide with ``frame_world`` at q = 0 (the successor's
    origin moved by ``open_by`` [m] in its link frame to open it)."""
    o_pred = link_pose_at_zero(joints, pred).inverse() * frame_world
    o_succ = link_pose_at_zero(joints, succ).inverse() * frame_world
    o_succ = pin.SE3(o_succ.rotation, o_succ.translation + np.asarray(open_by, float))
    return (f'<loop name="{name}" type="{kind}"><predecessor link="{pred}">{_origin(o_pred)}'
            f'</predecessor><successor link="{succ}">{_origin(o_succ)}</successor>'
            f'<axis xyz="{_fmt(axis)}"/></loop>')


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / f"{name}.urdf"
    path.write_text(text)
    return path


# ---------------------------------------------------------------------- the mechanisms
def _frame(rpy, xyz) -> pin.SE3:
    return pin.SE3(pin.rpy.rpyToMatrix(np.asarray(rpy, float)), np.asarray(xyz, float))


SPATIAL_A = [Joint("a1", "base", "la1", (0, 0, 0), (0, 0, 0), (0, 0, 1)),
             Joint("a2", "la1", "la2", (0, 0, 0.3), (0.2, 0, 0), (0, 1, 0)),
             Joint("a3", "la2", "la3", (0.25, 0, 0.05), (0, 0.3, 0), (1, 0, 0))]
SPATIAL_B = [Joint("b1", "base", "lb1", (0.5, 0.1, 0), (0, 0, 0.4), (0, 0, 1)),
             Joint("b2", "lb1", "lb2", (0, 0, 0.3), (0, 0, 0), (0.6, 0.8, 0)),
             Joint("b3", "lb2", "lb3", (-0.2, 0.05, 0), (0.1, 0, 0), (0, 1, 0))]


SPATIAL_AXIS = (0.36, 0.48, 0.8)  # the spatial loop joints' axis, in the predecessor's loop frame


def scaled(joints: list[Joint], scale: float) -> list[Joint]:
    """The joints with every origin scaled by ``scale`` (a change of length unit)."""
    return [Joint(j.name, j.parent, j.child, tuple(scale * x for x in j.xyz), j.rpy, j.axis,
                  j.type) for j in joints]


def spatial_loop(tmp_path: Path, kind: str, extra_joint: bool = False,
                 open_by=(0.0, 0.0, 0.0), scale: float = 1.0) -> Path:
    """Two 3R branches from the base joined by a spatial ``kind`` loop joint between la3 and
    lb3 (a weld gets a fourth joint on branch A so that one degree of freedom remains);
    lengths times ``scale``."""
    joints = SPATIAL_A + SPATIAL_B
    if extra_joint:
        joints = joints + [Joint("a4", "la3", "la4", (0.1, 0.0, 0.02), (0, 0, 0.5), (0, 0, 1))]
    joints = scaled(joints, scale)
    tip = "la4" if extra_joint else "la3"
    meet = link_pose_at_zero(joints, tip) * _frame((0.3, -0.2, 0.1),
                                                   scale * np.array([0.12, 0.03, -0.02]))
    extra = loop_xml(joints, f"{kind}_loop", kind, tip, "lb3", meet,
                     axis=SPATIAL_AXIS, open_by=open_by)
    extra += '<transmission name="t"><joint name="a1"/></transmission>'
    return write(tmp_path, f"spatial_{kind}_{scale:g}",
                 tree_urdf(f"spatial_{kind}", joints, extra))


PLANAR_WELD = [Joint("p1", "base", "l1"), Joint("p2", "l1", "l2", (0.3, 0.0, 0.0), (0, 0, 0.9)),
               Joint("p3", "base", "l3", (0.5, 0.0, 0.0), (0, 0, 1.6)),
               Joint("p4", "l3", "l4", (0.25, 0.0, 0.0), (0, 0, -0.7))]


def planar_weld(tmp_path: Path) -> Path:
    """Two planar 2R branches welded at the coupler: 4 joints - 3 rows = 1 DOF."""
    meet = link_pose_at_zero(PLANAR_WELD, "l2") * _frame((0, 0, 0.2), (0.2, 0.05, 0.0))
    extra = loop_xml(PLANAR_WELD, "weld", "fixed", "l2", "l4", meet)
    extra += '<transmission name="t"><joint name="p1"/></transmission>'
    return write(tmp_path, "planar_weld", tree_urdf("planar_weld", PLANAR_WELD, extra))


SLIDER_CRANK = [Joint("crank", "base", "l_crank", (0, 0, 0), (0, 0, 0.8)),
                Joint("rod", "l_crank", "l_rod", (0.1, 0, 0), (0, 0, -1.3)),
                Joint("pin", "l_rod", "block", (0.3, 0, 0), (0, 0, 0.5))]


def slider_crank(tmp_path: Path) -> Path:
    """A planar slider-crank: crank, connecting rod, block pinned to the rod, and a prismatic
    loop joint between the block and the base along the world x axis (3 - 2 = 1 DOF)."""
    at = link_pose_at_zero(SLIDER_CRANK, "block").translation
    meet = pin.SE3(np.eye(3), at)  # world-aligned: the slide is along world x
    extra = loop_xml(SLIDER_CRANK, "slide", "prismatic", "block", "base", meet, axis=(1, 0, 0))
    extra += '<transmission name="t"><joint name="crank"/></transmission>'
    return write(tmp_path, "slider_crank", tree_urdf("slider_crank", SLIDER_CRANK, extra))


GEARED_FOURBAR = [Joint("j1", "base", "link1"), Joint("j2", "link1", "link2", (0.1, 0, 0)),
                  Joint("j3", "base", "link3", (0.3, 0, 0)),
                  Joint("j_rotor", "base", "rotor", (0, 0, 0.05))]


SLIDER_IN_TREE = [Joint("slide", "base", "block", (0, 0, 0), (0, 0, 0), (1, 0, 0), "prismatic"),
                  Joint("rod", "block", "l_rod", (0, 0, 0), (0, 0, 2.2)),
                  Joint("crank", "base", "l_crank", (0.25, 0, 0), (0, 0, 1.9))]


def slider_in_tree(tmp_path: Path, scale: float = 1.0) -> Path:
    """A slider-crank with the slide as a prismatic tree joint (a prismatic column in J):
    block on x, rod pinned to it, crank from the base, revolute loop at the rod and crank
    tips (3 - 2 = 1 DOF), lengths times ``scale``."""
    joints = scaled(SLIDER_IN_TREE, scale)
    # the loop frame on the crank is placed at the rod's tip: that fixes the crank's length
    tip = link_pose_at_zero(joints, "l_rod") * _frame((0, 0, 0), (0.3 * scale, 0, 0))
    extra = loop_xml(joints, "tip", "revolute", "l_rod", "l_crank", tip)
    extra += '<transmission name="t"><joint name="crank"/></transmission>'
    return write(tmp_path, f"slider_in_tree_{scale:g}", tree_urdf("slider_in_tree", joints, extra))


def nested_parallelograms(tmp_path: Path, n: int, d: float = 0.3, length: float = 0.2) -> Path:
    """n parallelograms, each standing on the previous one's coupler (the ground of level 1
    is the base): crank k and rocker k (length ``length``) hinged ``d`` apart on ground k,
    coupler k on crank k's tip, a revolute loop between coupler k and rocker k's tip. One
    actuated crank per level; J_p is block-diagonal with one 2x2 block per level."""
    joints, loops, ground = [], [], "base"
    for k in range(1, n + 1):
        joints += [Joint(f"crank{k}", ground, f"crank_l{k}"),
                   Joint(f"coupler{k}", f"crank_l{k}", f"coupler_l{k}", (0, length, 0)),
                   Joint(f"rocker{k}", ground, f"rocker_l{k}", (d, 0, 0))]
        loops.append(f'<loop name="loop{k}" type="revolute"><predecessor link="coupler_l{k}">'
                     f'<origin xyz="{d!r} 0 0"/></predecessor><successor link="rocker_l{k}">'
                     f'<origin xyz="0 {length!r} 0"/></successor><axis xyz="0 0 1"/></loop>')
        loops.append(f'<transmission name="t{k}"><joint name="crank{k}"/></transmission>')
        ground = f"coupler_l{k}"
    return write(tmp_path, f"nested_{n}_{d:g}", tree_urdf(f"nested_{n}", joints, "".join(loops)))


def geared_fourbar(tmp_path: Path, ratio: float = -3.0) -> Path:
    """The small planar four-bar of conftest (crank j1, loop at (0.3, 0.2) m) with a rotor
    geared to the crank: a point loop (2 rows) and a coupling (1 row), 4 - 3 = 1 DOF."""
    extra = ('<loop name="loop" type="revolute"><predecessor link="link2"><origin xyz="0.2 0.2 0"/>'
             '</predecessor><successor link="link3"><origin xyz="0 0.2 0"/></successor>'
             '<axis xyz="0 0 1"/></loop>'
             f'<coupling name="gear" type="rolling"><predecessor link="link1"/>'
             f'<successor link="rotor"/><ratio value="{ratio!r}"/></coupling>'
             '<transmission name="t"><joint name="j_rotor"/></transmission>')
    return write(tmp_path, "geared_fourbar", tree_urdf("geared_fourbar", GEARED_FOURBAR, extra))


# ---------------------------------------------------------------------- independent references
def fd_jacobian(fun, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central differences of a residual, (rows, nv); truncation O(h^2)."""
    return np.column_stack([(fun(q + h * e) - fun(q - h * e)) / (2 * h) for e in np.eye(q.size)])


def fd_drift(fun, q: np.ndarray, v: np.ndarray, h: float = 1e-3) -> np.ndarray:
    """Jdot v = d^2/ds^2 eta(q + s v) at s = 0 (q is a vector of joint coordinates), by the
    fourth-order five-point stencil."""
    f = [fun(q + k * h * v) for k in (-2, -1, 0, 1, 2)]
    return (-f[0] + 16 * f[1] - 30 * f[2] + 16 * f[3] - f[4]) / (12 * h**2)


def kkt_acceleration(mech: Mechanism, q, v, tau, jac, drift) -> np.ndarray:
    """[M J^T; J 0] [a; -lambda] = [B tau - h; -drift] with M, h from Pinocchio's crba and
    nonLinearEffects (independent of the CasADi RNEA)."""
    model = mech.model
    data = model.createData()
    m = pin.crba(model, data, q)
    m = np.triu(m) + np.triu(m, 1).T
    h = pin.nonLinearEffects(model, data, q, v)
    nc = jac.shape[0]
    kkt = np.block([[m, jac.T], [jac, np.zeros((nc, nc))]])
    rhs = np.r_[mech.actuation_matrix @ tau - h, -drift]
    return np.linalg.solve(kkt, rhs)[: mech.nv]


def relative_twist(mech: Mechanism, lc, q, v) -> tuple[np.ndarray, np.ndarray]:
    """(linear, angular) velocity of loop frame 2 relative to frame 1, in frame 1 [m/s, rad/s],
    from Pinocchio frame Jacobians of frames added to a copy of the model."""
    model = mech.model
    f1 = model.addFrame(pin.Frame("loop_f1", lc.joint1, lc.placement1, pin.FrameType.OP_FRAME))
    f2 = model.addFrame(pin.Frame("loop_f2", lc.joint2, lc.placement2, pin.FrameType.OP_FRAME))
    data = model.createData()
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    tw = [pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED) @ v for f in (f1, f2)]
    r1, p1, p2 = data.oMf[f1].rotation, data.oMf[f1].translation, data.oMf[f2].translation
    w1 = tw[0][3:]
    linear = r1.T @ ((tw[1][:3] - tw[0][:3]) - np.cross(w1, p2 - p1))
    return linear, r1.T @ (tw[1][3:] - w1)


def null_space(jac: np.ndarray, rtol: float = 1e-10) -> np.ndarray:
    _, s, vt = np.linalg.svd(jac)
    rank = int(np.sum(s > rtol * s[0]))
    return vt[rank:].T


def manifold_states(mech: Mechanism, count: int, seed: int, spread: float = 0.15):
    """Seeded (q, v) with eta(q) = 0 (min-norm Newton from a perturbed reference) and J v = 0,
    away from singularities (sigma_min / sigma_max of J above 1e-3)."""
    rng = np.random.default_rng(seed)
    q_ref = mech.reference_configuration()
    out = []
    while len(out) < count:
        q, ok = mech.project_to_closure(q_ref + rng.normal(0.0, spread, mech.nv))
        if not ok:
            continue
        jac = mech.closure_jacobian(q)
        s = np.linalg.svd(jac, compute_uv=False)
        if s[-1] < 1e-3 * s[0]:
            continue
        basis = null_space(jac)
        out.append((q, basis @ rng.normal(0.0, 1.5, basis.shape[1])))
    return out


# ---------------------------------------------------------------------- the builders' own tests
def test_built_loops_close_at_zero(tmp_path):
    """Each built mechanism is assembled at q = 0 (residual <= 1e-12) with the expected rows,
    and open_by opens it by exactly the given distance."""
    cases = {"revolute": (spatial_loop(tmp_path, "revolute"), 5),
             "prismatic": (spatial_loop(tmp_path, "prismatic"), 5),
             "fixed": (spatial_loop(tmp_path, "fixed", extra_joint=True), 6),
             "planar weld": (planar_weld(tmp_path), 3), "slider": (slider_crank(tmp_path), 2),
             "geared": (geared_fourbar(tmp_path), 3)}
    for label, (path, rows) in cases.items():
        mech = Mechanism.from_urdf(path)
        assert mech.n_constraints == rows, label
        assert np.max(np.abs(mech.closure_residual(mech.neutral()))) < 1e-12, label
        assert mech.reference_distance == 0.0, label
    opened = Mechanism.from_urdf(spatial_loop(tmp_path, "revolute", open_by=(0.03, 0.0, 0.04)))
    assert opened.loop_gap(opened.neutral(), opened.loops[0]) == pytest.approx(0.05, abs=1e-12)

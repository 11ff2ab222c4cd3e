"""Universal joints at the base of a leg (a 3-UPS: U at the base, the actuated prismatic
along the leg, the legs meeting at the platform point P). The half turn of a leg's cylinder
about its own line (U_ka + pi, pi - U_kb) is one pose written twice; before modes/generic.py
saw universal joints that are not a leg's last two joints, it flipped that leg's working mode
and the assembly mode (measured: labels (-1, 1, 1) / +1 against (1, 1, 1) / -1 for the same
joint points). The model is written here, not shipped: no example needs a UPS leg.

Tolerances: closure and task coordinates of a flipped pose 1e-12 (measured ~1e-16); the
measures of both representations 1e-12 (they are the same numbers up to rounding).
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from fivebar_pin.mechanism import Mechanism
from fivebar_pin.modes import mode_kinematics

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("make_models", REPO / "scripts" / "make_models.py")
GEN = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(GEN)

RADIUS, DEPTH = 0.15, 0.2  # [m] base circle, platform point below its centre at q = 0
POINTS = ([0.01, -0.02, -0.21], [0.05, 0.03, -0.15], [-0.04, 0.0, -0.26])


def ups_urdf(tilt_deg: float = 0.0) -> str:
    """A 3-UPS (z up): leg k's universal joint at A_k on the base circle (a horizontal
    tangential axis, then one normal to it and to the leg), a prismatic P_k along the leg
    (leg 1's turned by ``tilt_deg`` off the leg's line), the platform point P on leg 1,
    legs 2 and 3 cut at P (point loops). Actuated: P1, P2, P3."""
    P = np.array([0.0, 0.0, -DEPTH])
    links, joints, loops = ['  <link name="base_link"/>\n'], "", ""
    for k in (1, 2, 3):
        a = math.radians(90 + 120 * (k - 1))
        A = RADIUS * np.array([math.cos(a), math.sin(a), 0.0])
        length = float(np.linalg.norm(P - A))
        d = (P - A) / length
        t = np.array([-math.sin(a), math.cos(a), 0.0])
        w = np.cross(d, t)
        w /= np.linalg.norm(w)
        e = d if k != 1 else math.cos(math.radians(tilt_deg)) * d + math.sin(
            math.radians(tilt_deg)) * w
        joints += GEN._joint(f"U{k}a", "base_link", f"link_cross{k}", A, axis=t)
        links.append(f'  <link name="link_cross{k}"/>\n')
        joints += GEN._joint(f"U{k}b", f"link_cross{k}", f"link_cylinder{k}", (0, 0, 0), axis=w)
        links.append(GEN._bar_link(f"link_cylinder{k}", 0.5 * length * d, pin=False))
        joints += (f'  <joint name="P{k}" type="prismatic">\n'
                   f'    <parent link="link_cylinder{k}"/>\n    <child link="link_rod{k}"/>\n'
                   '    <origin xyz="0 0 0" rpy="0 0 0"/>\n'
                   f'    <axis xyz="{GEN._v(e)}"/>\n'
                   '    <limit lower="-1" upper="1" effort="100" velocity="1"/>\n  </joint>\n')
        links.append(GEN._bar_link(f"link_rod{k}", length * d, pin=False))
        if k == 1:
            joints += (GEN._joint("platform", "link_rod1", "link_platform", length * d,
                                  kind="fixed")
                       + GEN._joint("ee", "link_platform", "end_effector", (0, 0, 0),
                                    kind="fixed"))
            links.append('  <link name="link_platform">\n'
                         + GEN._inertial(0.1, (0, 0, 0), np.eye(3) * 1e-5) + "  </link>\n"
                         + '  <link name="end_effector"/>\n')
        else:
            loops += GEN._loop(f"loop_P{k}", "link_platform", (0, 0, 0), f"link_rod{k}",
                               length * d)
    return ('<?xml version="1.0"?>\n<robot name="ups3">\n' + "".join(links) + joints + loops
            + "".join(GEN._transmission(f"P{k}") for k in (1, 2, 3)) + "</robot>\n")


def _load(tmp_path, **kw) -> Mechanism:
    path = tmp_path / "ups3.urdf"
    path.write_text(ups_urdf(**kw))
    return Mechanism.from_urdf(path)


@pytest.fixture(scope="module")
def mech(tmp_path_factory):
    return _load(tmp_path_factory.mktemp("ups"))


def _leg_lengths(mk, q) -> np.ndarray:
    """Each leg's signed length e_k . (P - A_k) [m], e_k its prismatic axis (world)."""
    model = mk.mechanism.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    p = data.oMf[model.getFrameId("end_effector")].translation
    out = []
    for k in (1, 2, 3):
        jp, ju = model.getJointId(f"P{k}"), model.getJointId(f"U{k}a")
        e = data.oMi[jp].rotation @ np.asarray(model.joints[jp].extract().axis).ravel()
        out.append(float(e @ (p - data.oMi[ju].translation)))
    return np.array(out)


def test_universal_joints_at_the_base_are_seen(mech):
    mk = mode_kinematics(mech)
    model = mech.model
    assert [p.leg for p in mk.universal_pairs] == [0, 1, 2]
    assert [tuple(model.names[j] for j in p.joints) for p in mk.universal_pairs] == [
        ("U1a", "U1b"), ("U2a", "U2b"), ("U3a", "U3b")]


@pytest.mark.parametrize("point", POINTS)
def test_a_base_universal_flip_keeps_every_label(mech, point):
    mk = mode_kinematics(mech)
    q = mk.inverse_kinematics(np.array(point), None, -1, q_ref=mech.reference_configuration())
    flips = [[0], [1], [2], [0, 1, 2]]
    for legs in flips:
        flipped = q.copy()
        for k in legs:
            u, w = mk.legs[k].joints[:2]
            flipped[u], flipped[w] = flipped[u] + np.pi, np.pi - flipped[w]
        assert np.max(np.abs(mech.closure_residual(flipped))) < 1e-12
        assert np.allclose(mk.task_coordinates(flipped), point, atol=1e-12)
        assert mk.labels(flipped) == mk.labels(q)
        np.testing.assert_allclose(mk.leg_measures(flipped), mk.leg_measures(q), atol=1e-12)
        assert mk.input_measure(flipped) == pytest.approx(mk.input_measure(q), abs=1e-12)


def test_the_working_mode_is_the_sign_of_the_leg_length(mech):
    """det(J_leg) = (e . r) w1 . (w2 x r) (modes/generic.py): with the representation sign,
    a leg's working mode is the sign of its length, P beyond the joint or behind it."""
    mk = mode_kinematics(mech)
    q0 = mech.reference_configuration()
    seen = set()
    for point, assembly in [(p, -1) for p in POINTS] + [([0.01, -0.02, 0.21], 1)]:
        q = mk.inverse_kinematics(np.array(point), None, assembly, q_ref=q0)
        lengths = _leg_lengths(mk, q)
        assert np.min(np.abs(lengths)) > 1e-3
        assert mk.working_modes(q) == tuple(int(np.sign(s)) for s in lengths)
        seen.add(mk.working_modes(q))
    assert seen == {(1, 1, 1), (-1, -1, -1)}  # both branches were reached


def test_a_prismatic_off_the_leg_line_is_no_universal_joint(tmp_path):
    """Leg 1's prismatic 5 deg off the line C-P: the half turn does not map it onto itself,
    so that leg's pair is not corrected (the other legs' still are)."""
    mk = mode_kinematics(_load(tmp_path, tilt_deg=5.0))
    assert [p.leg for p in mk.universal_pairs] == [1, 2]

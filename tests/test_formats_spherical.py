"""Ball and multi-joint bodies as 1-dof chains (fivebar_pin.formats.spherical), and a fuzz of
the MJCF loader.

- quaternion <-> ZYX angles round trip (seeded random quaternions, 1e-12), and the angles'
  rotation equals Pinocchio's quaternion rotation;
- E(b, c) maps the angle rates to the body's angular velocity (against R^T dR/dt by central
  differences, 1e-8);
- the expanded model is the original: every body frame's pose and the kinetic energy agree
  with Pinocchio's quaternion-ball model at mapped states (1e-12);
- a body with two hinges (a universal joint) becomes two named revolute joints;
- gimbal lock is kept out by the middle angle's limits;
- a hypothesis fuzz of the MJCF loader: mutated files load or raise ModelError, nothing else.
"""

from __future__ import annotations

import tempfile
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import mjcf_models as mm
from xml_fuzz import mutate
from fivebar_pin.errors import ModelError
from fivebar_pin.formats import spherical
from fivebar_pin.formats.mjcf import read_mjcf
from fivebar_pin.mechanism import Mechanism


def test_quaternion_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(200):
        quat = rng.standard_normal(4)
        quat /= np.linalg.norm(quat)
        a, b, c = spherical.quaternion_to_zyx(*quat)
        assert abs(b) <= np.pi / 2
        r = spherical.quaternion_rotation(*quat)
        np.testing.assert_allclose(spherical.zyx_rotation(a, b, c), r, atol=1e-12)
        back = np.array(spherical.zyx_to_quaternion(a, b, c))
        assert min(np.abs(back - quat).max(), np.abs(back + quat).max()) < 1e-12
    assert spherical.quaternion_to_zyx(1, 0, 0, 0) == (0.0, 0.0, 0.0)


def test_rate_matrix_is_the_body_angular_velocity():
    rng = np.random.default_rng(1)
    h = 1e-6
    for _ in range(20):
        th, rate = rng.uniform(-1.4, 1.4, 3), rng.standard_normal(3)
        r = spherical.zyx_rotation(*th)
        r_dot = (spherical.zyx_rotation(*(th + h * rate))
                 - spherical.zyx_rotation(*(th - h * rate))) / (2 * h)
        omega = pin.unSkew(r.T @ r_dot)
        np.testing.assert_allclose(spherical.zyx_rate_matrix(th[1], th[2]) @ rate, omega,
                                   atol=1e-8)
    assert abs(np.linalg.det(spherical.zyx_rate_matrix(np.pi / 2, 0.3))) < 1e-15


def test_expanded_model_is_the_quaternion_model(tmp_path):
    path = mm.rod(tmp_path)
    mech = Mechanism.from_file(path)
    spec = read_mjcf(path)
    src = tmp_path / "p.xml"
    src.write_text(spec.pinocchio_xml)
    model_p = pin.buildModelFromMJCF(str(src))
    data_p, model = model_p.createData(), mech.model
    data = model.createData()
    rng = np.random.default_rng(2)
    for _ in range(10):
        q = rng.uniform(-1.2, 1.2, mech.nv)
        v = rng.standard_normal(mech.nv)
        w, x, y, z = spherical.zyx_to_quaternion(*q[1:4])
        q_p = np.r_[q[0], x, y, z, w, q[4]]
        v_p = np.r_[v[0], spherical.zyx_rate_matrix(q[2], q[3]) @ v[1:4], v[4]]
        pin.framesForwardKinematics(model, data, q)
        pin.framesForwardKinematics(model_p, data_p, q_p)
        for body in ("crank", "rod", "rocker"):
            fa = data.oMf[model.getFrameId(body, pin.FrameType.BODY)]
            fb = data_p.oMf[model_p.getFrameId(body, pin.FrameType.BODY)]
            np.testing.assert_allclose(fa.homogeneous, fb.homogeneous, atol=1e-12)
        t_ours = 0.5 * v @ pin.crba(model, data, q) @ v
        t_pin = 0.5 * v_p @ pin.crba(model_p, data_p, q_p) @ v_p
        assert abs(t_ours - t_pin) < 1e-12 * max(1.0, abs(t_pin))


def test_universal_joint_becomes_two_named_revolutes(tmp_path):
    path = mm.rod(tmp_path, '<joint name="rod_ball" type="ball" damping="0"/>',
                  '<joint name="u1" axis="0 0 1" damping="0"/><joint name="u2" axis="0 1 0"/>')
    path.write_text(path.read_text().replace("0.1 0.9987502603949663 0 0 0.04997916927067833 0.05",
                                             "0.1 0.2 0.3 0.05"))
    mech = Mechanism.from_file(path)
    assert mech.joint_names == ("crank", "u1", "u2", "rocker")
    assert mech.passive.damping.tolist() == [0.05, 0.0, 0.05, 0.02]


def test_gimbal_lock_is_out_of_range(tmp_path):
    mech = Mechanism.from_file(mm.rod(tmp_path))
    model = mech.model
    i = mech.joint_names.index("rod_ball_ry")
    bound = np.pi / 2 - spherical.GIMBAL_MARGIN
    assert (model.lowerPositionLimit[i], model.upperPositionLimit[i]) == (-bound, bound)
    for name in ("rod_ball_rz", "rod_ball_rx"):
        assert model.upperPositionLimit[mech.joint_names.index(name)] >= 1e9
    assert [model.inertias[model.getJointId(n)].mass for n in ("rod_ball_rz", "rod_ball_ry")] \
        == [0.0, 0.0]


# ---------------------------------------------------------------------- fuzz
SOURCES = [mm.ROD, mm.CASSIE.read_text()]
VALUES = st.one_of(
    st.sampled_from(["nan", "inf", "-1", "0", "", "1 2", "1 2 3", "0 0 0 0", "ball", "free",
                     "slide", "hinge", "true", "false", "degree", "world", "crank", "rod",
                     "1e300", "0 1 0 0 0 0 0"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=8),
)


@st.composite
def mutated(draw):
    index = draw(st.sampled_from([0, 0, 0, 1]))
    root = mutate(draw, ET.fromstring(SOURCES[index]), VALUES)
    return index, ET.tostring(root, encoding="unicode")


@settings(max_examples=200, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_mutated_mjcf_loads_or_raises_model_error(case):
    index, text = case
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "m.xml"
        path.write_text(text)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                Mechanism.from_file(path, fixed_base=index == 1,
                                    keyframe="home" if index == 1 else None)
            except ModelError:
                pass

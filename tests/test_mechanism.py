"""Mechanism.from_urdf: bad input refused with a ModelError naming the file, the element and the
value; the real URDF+ files and the paper's five-bar loaded with the right structure."""

from __future__ import annotations

import numpy as np
import pytest

from fivebar_pin.errors import ModelError
from fivebar_pin.mechanism import Mechanism

NO_TRANSMISSION = ""


def load_error(path, **kwargs) -> str:
    with pytest.raises(ModelError) as info:
        Mechanism.from_urdf(path, **kwargs)
    return str(info.value)


# ---------------------------------------------------------------------- bad input
def test_template_loads(fourbar_file):
    mech = Mechanism.from_urdf(fourbar_file())
    assert mech.joint_names == ("j1", "j2", "j3") and mech.actuated_joints == ("j1",)
    assert mech.n_constraints == 2 and mech.is_planar
    assert np.max(np.abs(mech.closure_residual(mech.neutral()))) < 1e-15


def test_loop_points_do_not_coincide(fourbar_file):
    """The rocker's point is 5 cm off the coupler's at q = 0: the message gives the distance."""
    path = fourbar_file(child_origin="0 0.25 0")
    msg = load_error(path)
    assert str(path) in msg and '<loop_constraint name="loop">' in msg
    assert "0.05 m apart" in msg and "tolerance 1e-06 m" in msg


def test_loop_gap_tolerance_and_q_check(fourbar_file):
    """The same file loads with a looser coincidence_tol, or at a q_check where it closes."""
    path = fourbar_file(child_origin="0 0.25 0")
    assert Mechanism.from_urdf(path, coincidence_tol=0.06).n_constraints == 2
    # the gap is still measured, and reported by loop_gap
    mech = Mechanism.from_urdf(path, coincidence_tol=0.06)
    assert mech.loop_gap(mech.neutral(), mech.loops[0]) == pytest.approx(0.05, abs=1e-12)
    # a configuration where the original four-bar closes: refused at the wrong check point
    msg = load_error(fourbar_file(), q_check=np.array([0.3, 0.0, 0.0]))
    assert "m apart at q = [0.3 0.  0. ]" in msg


def test_no_actuated_joint(fourbar_file):
    path = fourbar_file(transmission=NO_TRANSMISSION)
    msg = load_error(path)
    assert str(path) in msg and "no actuated joint" in msg and "<transmission>" in msg
    # naming them explicitly is the documented way out
    assert Mechanism.from_urdf(path, actuated=["j1"]).actuated_joints == ("j1",)


def test_actuated_joint_does_not_exist(fourbar_file):
    path = fourbar_file()
    msg = load_error(path, actuated=["j1", "motor_9"])
    assert str(path) in msg and 'actuated joint "motor_9" does not exist' in msg
    assert "j1, j2, j3" in msg  # lists the joints that do exist


# ---------------------------------------------------------------------- real files
@pytest.mark.parametrize("name,actuated,nq", [
    ("four_bar.urdf", ["joint1"], 3),
    ("planar_leg_linkage.urdf", ["base_to_thigh", "thigh_to_driver"], 4),
])
def test_real_urdfplus_files_load(urdfplus_dir, name, actuated, nq):
    mech = Mechanism.from_urdf(urdfplus_dir / name, actuated=actuated)
    assert mech.nq == mech.nv == nq  # continuous joints are single angles
    assert mech.actuated_joints == tuple(actuated)
    assert mech.n_constraints == 2 and mech.is_planar
    q0 = np.zeros(nq)
    assert np.max(np.abs(mech.closure_residual(q0))) < 1e-15
    jac = mech.closure_jacobian(q0)
    assert jac.shape == (2, nq)
    # closure Jacobian vs central differences of the residual (h = 1e-6, abs 1e-9 m/rad)
    rng = np.random.default_rng(3)
    q = rng.uniform(-1, 1, nq)
    eta = mech.closure_residual
    fd = np.column_stack([(eta(q + 1e-6 * e) - eta(q - 1e-6 * e)) / 2e-6 for e in np.eye(nq)])
    np.testing.assert_allclose(mech.closure_jacobian(q), fd, rtol=0, atol=1e-9)
    # the actuation matrix selects the named joints
    b = mech.actuation_matrix
    assert b.shape == (nq, len(actuated)) and b.sum() == len(actuated)
    assert list(np.argmax(b, axis=0)) == list(mech.actuated_indices())


def test_fivebar_structure(mech):
    assert mech.joint_names == ("A0", "C", "B0", "D")
    assert mech.actuated_joints == ("A0", "B0")
    assert mech.nq == mech.nv == 4 and mech.n_constraints == 2 and mech.is_planar
    np.testing.assert_array_equal(mech.gravity, [0.0, -9.81, 0.0])
    np.testing.assert_array_equal(mech.model.gravity.linear, [0.0, -9.81, 0.0])
    np.testing.assert_array_equal(mech.actuation_matrix,
                                  [[1, 0], [0, 0], [0, 1], [0, 0]])
    assert np.max(np.abs(mech.closure_residual(mech.neutral()))) < 1e-15
    # total mass: 3 bars (6 mm steel) + plate 0.2 kg + payload 0.5 kg
    lengths_cm = [np.hypot(4.71, 1.56), np.hypot(1.23, 1.56), np.hypot(4.20, 0.14)]
    bars = sum(np.pi * 0.003**2 * 8000 * length / 100 for length in lengths_cm)
    total = sum(inertia.mass for inertia in mech.model.inertias)
    assert total == pytest.approx(bars + 0.7, abs=1e-9)


def test_model_is_a_copy_and_gravity_is_honoured(fivebar_urdf):
    mech = Mechanism.from_urdf(fivebar_urdf, gravity=(0.0, 0.0, -9.81))
    np.testing.assert_array_equal(mech.gravity, [0.0, 0.0, -9.81])
    model = mech.model
    model.gravity.linear[:] = [1.0, 2.0, 3.0]
    model.inertias[1].mass = 99.0
    np.testing.assert_array_equal(mech.gravity, [0.0, 0.0, -9.81])
    assert mech.model.inertias[1].mass != 99.0
    with pytest.raises(ValueError):
        mech.actuation_matrix[0, 0] = 5.0  # read-only

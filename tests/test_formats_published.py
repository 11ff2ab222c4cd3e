"""The URDF+ files of Chignoli et al. (/work/shared/urdfplus and its published/ folder, the
syntax of ROAM-Lab-ND/generalized_rbda at 45fa7c4) load unchanged with every closure and
coupling they declare, with the reference parser's conventions (independent flags, rotor =
ratio x joint), and the published four-bar's statics match a hand calculation."""

from __future__ import annotations

import math
import warnings
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from conftest import URDFPLUS_DIR
from fivebar_pin.assembly import Assembler, is_singular
from fivebar_pin.dynamics import SymbolicDynamics
from fivebar_pin.errors import ModelError
from fivebar_pin.formats import LoopType
from fivebar_pin.mechanism import InertiaWarning, Mechanism
from fivebar_pin.statics import generic_statics_report

CHEETAH_JOINTS = ["base_to_abduct", "abduct_to_thigh_j", "thigh_to_knee_j"]
# file -> (loop types, couplings, closure rows, default actuated joints or None)
FILES = {
    "four_bar.urdf": ([LoopType.POINT], 0, 2, ("joint1",)),
    "planar_leg_linkage.urdf": ([LoopType.POINT], 0, 2, ("base_to_thigh", "thigh_to_driver")),
    "published/four_bar.urdf": ([LoopType.REVOLUTE], 0, 2, ("joint1",)),
    "published/planar_leg_linkage.urdf": ([LoopType.REVOLUTE], 0, 2,
                                          ("base_to_thigh", "thigh_to_driver")),
    "published/parallel_chain_d5_l3.urdf": ([LoopType.REVOLUTE], 0, 2,
                                            ("joint_1_1", "joint_1_2", "joint_2_2", "joint_1_3",
                                             "joint_2_3", "joint_1_4", "joint_2_4", "joint_1_5",
                                             "joint_2_5")),
    "published/mini_cheetah_leg.urdf": ([], 3, 3, None),
}


def path_of(name: str):
    path = URDFPLUS_DIR / name
    if not path.is_file():
        pytest.skip(f"URDF+ examples not found in {URDFPLUS_DIR} (set FIVEBAR_URDFPLUS_DIR)")
    return path


def load(name: str) -> Mechanism:
    actuated = CHEETAH_JOINTS if "cheetah" in name else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", InertiaWarning)
        return Mechanism.from_urdf(path_of(name), actuated=actuated)


def test_every_shared_file_is_listed():
    """No file in the shared folders escapes the table below (so 'every file' is every file)."""
    if not URDFPLUS_DIR.is_dir():
        pytest.skip(f"URDF+ examples not found in {URDFPLUS_DIR}")
    found = {p.relative_to(URDFPLUS_DIR).as_posix() for p in URDFPLUS_DIR.rglob("*.urdf")}
    assert found == set(FILES)


@pytest.mark.parametrize("name", list(FILES))
def test_loads_with_every_declared_closure(name):
    """Loops, couplings and rows equal what the file declares (counted here with a plain
    ElementTree walk of the file, independently of the reader), closed at the reference."""
    types, n_couplings, rows, actuated = FILES[name]
    root = ET.parse(path_of(name)).getroot()
    declared_loops = root.findall("loop") + root.findall("loop_constraint")
    mech = load(name)
    assert len(mech.loops) == len(declared_loops) == len(types)
    assert [lc.name for lc in mech.loops] == [e.get("name") for e in declared_loops]
    assert [lc.loop_type for lc in mech.loops] == types
    assert len(mech.couplings) == len(root.findall("coupling")) == n_couplings
    assert [c.name for c in mech.couplings] == [e.get("name") for e in root.findall("coupling")]
    assert mech.n_constraints == rows
    q = mech.reference_configuration()
    assert np.max(np.abs(mech.closure_residual(q))) < 1e-12
    assert mech.reference_distance == 0.0  # every shared file is closed at q = 0
    if actuated is not None:
        assert mech.actuated_joints == actuated  # the independent flags, no <transmission>


def test_mini_cheetah_needs_named_actuators():
    """No <transmission>, no independent flag: which three of the six joints are driven is the
    caller's choice, and the message says how to name them."""
    with pytest.raises(ModelError) as info:
        Mechanism.from_urdf(path_of("published/mini_cheetah_leg.urdf"))
    msg = str(info.value)
    assert "mini_cheetah_leg.urdf" in msg and "no actuated joint" in msg
    assert "independent" in msg and "actuated=" in msg


def test_mini_cheetah_inertia_warning():
    """Its abduction and thigh links (and the two rotors with the abduction's inertia) violate
    the triangle inequality: loaded with an InertiaWarning naming each, refused when strict."""
    path = path_of("published/mini_cheetah_leg.urdf")
    with pytest.warns(InertiaWarning) as record:
        Mechanism.from_urdf(path, actuated=CHEETAH_JOINTS)
    named = {w.message.args[0].split('<link name="')[1].split('"')[0] for w in record}
    assert named == {"abduct", "abduct_rotor", "thigh", "hip_rotor"}
    with pytest.raises(ModelError, match=r'<link name="abduct">: principal moments'):
        Mechanism.from_urdf(path, actuated=CHEETAH_JOINTS, strict_inertia=True)


def test_mini_cheetah_couplings_follow_the_reference_convention():
    """rotor = ratio x joint (generalized_rbda's explicitRollingConstraint: K = [ratio on the
    predecessor's joints, -1 on the successor's]); the rows are q_rotor - ratio q_joint."""
    mech = load("published/mini_cheetah_leg.urdf")
    expected = [("abduct_transmission", "base_to_abduct", "base_to_abduct_rotor", 6.0),
                ("hip_transmission", "abduct_to_thigh_j", "abduct_to_hip_rotor_j", 6.0),
                ("knee_transmission", "thigh_to_knee_j", "thigh_to_knee_rotor_j", 9.0)]
    idx = {j: i for i, j in enumerate(mech.joint_names)}
    q = np.zeros(mech.nv)
    for cs, (name, joint, rotor, ratio) in zip(mech.couplings, expected, strict=True):
        assert (cs.name, cs.predecessor_joints, cs.successor_joints, cs.ratio) == \
            (name, (joint,), (rotor,), ratio)
        q[idx[joint]] = 0.1 * (1 + len(name) % 3)
        q[idx[rotor]] = ratio * q[idx[joint]]
    assert np.max(np.abs(mech.closure_residual(q))) < 1e-15  # geared angles satisfy the rows
    q[idx["thigh_to_knee_rotor_j"]] += 0.01
    np.testing.assert_allclose(mech.closure_residual(q), [0.0, 0.0, 0.01], atol=1e-15)
    jac = mech.closure_jacobian(q)
    assert jac[2, idx["thigh_to_knee_j"]] == -9.0 and jac[2, idx["thigh_to_knee_rotor_j"]] == 1.0
    # the rotors follow the joints: assembling from the three joints gives rotor = ratio x joint
    asm = Assembler(SymbolicDynamics(mech))
    rep = asm.assemble([0.2, -0.3, 0.5], np.zeros(mech.nv))
    assert rep.q[idx["base_to_abduct_rotor"]] == pytest.approx(1.2, abs=1e-12)
    assert rep.q[idx["thigh_to_knee_rotor_j"]] == pytest.approx(4.5, abs=1e-12)


@pytest.mark.parametrize("q1", [0.1, 0.6, -1.2])
def test_published_four_bar_statics(q1):
    """Parallelogram branch q2 = -q1, q3 = q1 of the published four-bar (plane xy, gravity
    -y, actuated joint1 from its independent flag). Every link's centre of mass is at its own
    joint (<inertial><origin xyz="0 0 0">): only link2, whose joint rides on the crank tip
    (joint2 at x = l1 = 0.5 m on link1) and which translates without turning, changes height:
    V = m2 g l1 sin q1, so tau1 = m2 g l1 cos q1 (= m g (l/2) cos q1 with l = 1.0 m, link2's
    length). Holding torque to 1e-9 N m (measured difference: 0.0 at the three angles)."""
    path = path_of("published/four_bar.urdf")
    root = ET.parse(path).getroot()
    m2 = float(root.find("link[@name='link2']/inertial/mass").get("value"))
    l1 = float(root.find("joint[@name='joint2']/origin").get("xyz").split()[0])
    assert root.find("link[@name='link2']/inertial/origin").get("xyz").split() == ["0.0"] * 3
    mech = Mechanism.from_urdf(path)
    assert mech.actuated_joints == ("joint1",)
    np.testing.assert_array_equal(mech.plane_normal, [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(mech.gravity, [0.0, -9.81, 0.0])
    q = np.array([q1, -q1, q1])
    assert np.max(np.abs(mech.closure_residual(q))) < 1e-15
    expected = m2 * 9.81 * l1 * math.cos(q1)
    tau, _ = SymbolicDynamics(mech).static_torques(q)
    assert tau[0] == pytest.approx(expected, abs=1e-9)
    report = generic_statics_report(mech, [q1], q_start=q)
    assert report["input_singular"] is False
    assert report["tau"][0] == pytest.approx(expected, abs=1e-9)


def test_published_four_bar_is_singular_only_where_collinear():
    """At q = 0 the parallelogram is collinear (its two branches cross): J_p singular; on the
    branch at q1 = 0.1 it is not."""
    mech = load("published/four_bar.urdf")
    asm = Assembler(SymbolicDynamics(mech))
    jac = mech.closure_jacobian
    assert is_singular(jac(mech.neutral())[:, asm.passive])
    assert not is_singular(jac(np.array([0.1, -0.1, 0.1]))[:, asm.passive])


def test_old_and_published_forms_of_one_model_agree():
    """planar_leg_linkage.urdf in the early <loop_constraint> form and in the published <loop>
    form are one mechanism: same residual and Jacobian at seeded configurations (1e-15)."""
    old, new = load("planar_leg_linkage.urdf"), load("published/planar_leg_linkage.urdf")
    assert old.joint_names == new.joint_names
    rng = np.random.default_rng(21)
    for _ in range(10):
        q = rng.uniform(-2, 2, old.nv)
        np.testing.assert_allclose(new.closure_residual(q), old.closure_residual(q), atol=1e-15)
        np.testing.assert_allclose(new.closure_jacobian(q), old.closure_jacobian(q), atol=1e-15)


def test_parallel_chain_assembles_from_its_independent_joints():
    """Nine independent joints (its flags, "True" included), two passive: the loop closes by
    Newton from seeded independent values, on a non-singular J_p."""
    mech = load("published/parallel_chain_d5_l3.urdf")
    asm = Assembler(SymbolicDynamics(mech))
    assert {mech.joint_names[i] for i in asm.passive} == {"joint_2_1", "connecting_rod_joint"}
    rng = np.random.default_rng(2)
    for _ in range(5):
        rep = asm.assemble(rng.uniform(-0.3, 0.3, 9), mech.neutral())
        assert np.max(np.abs(mech.closure_residual(rep.q))) < 1e-12
        assert not is_singular(mech.closure_jacobian(rep.q)[:, asm.passive])

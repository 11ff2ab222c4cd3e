"""The MJCF reader (fivebar_pin.formats.mjcf): what it reads, what it refuses, and the
dynamics of what it builds against Pinocchio's own model of the same file.

- The rod model (tests/mjcf_models.py: hinge - ball - connect - hinge, a motor with a gear,
  springs, damping, armature, two top-level bodies, a keyframe with a quaternion, a
  non-default gravity): the CasADi forward dynamics on the manifold against Pinocchio's
  ``constraintDynamics`` on the model Pinocchio builds from the same file, with the ball as
  Pinocchio's quaternion joint (the ZYX angles, rates and accelerations mapped by
  fivebar_pin.formats.spherical; springs, damping and the gear applied as generalized force
  on Pinocchio's side). Tolerance 1e-9 relative to max(1, |a|) (measured 1.1e-12).
- Cassie (MuJoCo Menagerie, four connects, ball-jointed rods, springs, a free joint): the free
  joint refused without --fixed-base; with it and the ``home`` keyframe the statics close
  every loop (residual < 1e-9) with the ten motors' torques; Pinocchio's constraintDynamics
  on the 1-dof model satisfies the CasADi implicit dynamics (Cassie's plantar four-bars make
  two closure rows redundant, so the KKT matrix is singular and the forces are compared by
  least squares).
- Refusals name the file, the line and the element; ``ignore=`` drops them knowingly.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import mjcf_models as mm
from fivebar_pin.cli import main
from fivebar_pin.dynamics import SymbolicDynamics
from fivebar_pin.errors import ModelError
from fivebar_pin.formats import spherical
from fivebar_pin.formats.mjcf import read_mjcf
from fivebar_pin.mechanism import IgnoredElementWarning, Mechanism
from fivebar_pin.statics import generic_statics_report


def manifold_state(mech: Mechanism, rng, spread=0.2):
    q, ok = mech.project_to_closure(mech.reference_configuration()
                                    + spread * rng.standard_normal(mech.nv))
    assert ok
    jac = mech.closure_jacobian(q)
    _, s, vt = np.linalg.svd(jac)
    null = vt[int(np.sum(s > 1e-10 * s[0])):].T
    return q, null @ rng.standard_normal(null.shape[1])


# ---------------------------------------------------------------------- what is read
def test_rod_reads_every_element(tmp_path):
    path = mm.rod(tmp_path)
    spec = read_mjcf(path)
    assert spec.wrapped == ("crank", "rocker")
    assert spec.gravity == (0.0, -9.81, -3.0) and spec.gravity_source == "option"
    mech = Mechanism.from_file(path)
    assert mech.joint_names == ("crank", "rod_ball_rz", "rod_ball_ry", "rod_ball_rx", "rocker")
    assert mech.actuated_joints == ("crank",) and mech.gears.tolist() == [3.0]
    assert mech.actuation_matrix[:, 0].tolist() == [3.0, 0, 0, 0, 0]
    np.testing.assert_allclose(mech.gravity, [0, -9.81, -3])
    p = mech.passive
    assert p.damping.tolist() == [0.05, 0, 0, 0, 0.02]  # the default class, the ball's 0
    assert p.stiffness.tolist() == [0, 0, 0, 0, 2.0] and p.spring_reference[4] == 0.1
    model = mech.model
    assert model.armature[0] == 0.01
    assert (model.lowerPositionLimit[0], model.upperPositionLimit[0]) == (-3.0, 3.0)
    assert model.effortLimit[0] == 2.0  # ctrlrange bounds the command tau
    bound = np.pi / 2 - spherical.GIMBAL_MARGIN
    assert model.upperPositionLimit[2] == pytest.approx(bound)
    assert len(mech.loops) == 1 and mech.n_constraints == 3
    assert np.max(np.abs(mech.closure_residual(mech.reference_configuration()))) < 1e-12


def test_keyframe_quaternion_becomes_zyx_angles(tmp_path):
    mech = Mechanism.from_file(mm.rod(tmp_path), keyframe="tilted")
    home = mech.home_configuration()
    np.testing.assert_allclose(home, [0.1, 0.1, 0.0, 0.0, 0.05], atol=1e-12)
    with pytest.raises(ModelError, match=r"no keyframe 'nope' \(keyframes: \"tilted\"\)"):
        Mechanism.from_file(mm.rod(tmp_path), keyframe="nope")
    assert Mechanism.from_file(mm.rod(tmp_path), keyframe=0).home_configuration()[0] == 0.1


def test_gravity_from_the_file(tmp_path):
    no_option = mm.rod(tmp_path, '<option gravity="0 -9.81 -3"/>', "", "a")
    assert read_mjcf(no_option).gravity_source == "mujoco-default"
    np.testing.assert_allclose(Mechanism.from_file(no_option).gravity, [0, 0, -9.81])
    off = mm.rod(tmp_path, '<option gravity="0 -9.81 -3"/>',
                 '<option><flag gravity="disable"/></option>', "b")
    np.testing.assert_allclose(Mechanism.from_file(off).gravity, 0.0)
    np.testing.assert_allclose(Mechanism.from_file(no_option, gravity=(0, -1, 0)).gravity,
                               [0, -1, 0])


def test_degrees_and_ref(tmp_path):
    path = mm.rod(tmp_path, '<compiler angle="radian"/>', '<compiler angle="degree"/>')
    path.write_text(path.read_text().replace('range="-3 3"', 'range="-90 45" ref="10"'))
    mech = Mechanism.from_file(path)
    model = mech.model
    assert model.lowerPositionLimit[0] == pytest.approx(-np.pi / 2)  # qpos units: not shifted
    assert model.upperPositionLimit[0] == pytest.approx(np.pi / 4)
    assert mech.home_configuration()[0] == pytest.approx(np.radians(10))  # qpos0 = ref


# ---------------------------------------------------------------------- refusals
REFUSED = [
    ("<equality>", '<equality><joint joint1="crank" joint2="rocker"/>', "equality/joint"),
    ("<equality>", '<equality><distance geom1="a" geom2="b"/>', "equality/distance"),
    ("<equality>", '<equality><tendon tendon1="t"/>', "equality/tendon"),
    ("<equality>", '<equality><weld site1="a" site2="b"/>', "equality/weld"),
    ("</worldbody>", '</worldbody><tendon><fixed name="t"><joint joint="crank" coef="1"/>'
     '</fixed></tendon>', "tendon"),
    ("<actuator>", '<actuator><position joint="rocker" kp="10"/>', "actuator/position"),
    ("<worldbody>", '<worldbody><frame pos="1 0 0"><body name="x"/></frame>', "frame"),
    ("<worldbody>", '<include file="other.xml"/><worldbody>', "include"),
    ("<worldbody>", '<gadget/><worldbody>', "gadget"),
]


@pytest.mark.parametrize("old,new,tag", REFUSED, ids=[r[2] for r in REFUSED])
def test_not_understood_is_refused_with_file_line_element(tmp_path, old, new, tag):
    path = mm.rod(tmp_path, old, new)
    with pytest.raises(ModelError) as exc:
        Mechanism.from_file(path)
    msg = str(exc.value)
    elem = tag.split("/")[-1]
    line = next(i for i, text in enumerate(mm.ROD.splitlines(), 1) if old in text)
    assert f"{path}, line {line}: <{elem}" in msg and "ignore=" in msg
    with pytest.warns(IgnoredElementWarning, match=rf"1 element: <{elem}"):
        ignored = Mechanism.from_file(path, ignore=(tag,))  # knowingly dropped, and said
    assert ignored.n_constraints == 3
    assert [i.tag for i in ignored.source.ignored] == [elem]


def test_other_errors_name_the_element(tmp_path):
    cases = [
        (('body2="rocker"', 'body2="ghost"'), "unknown body \"ghost\""),
        (('gear="3"', 'gear="0"'), "gear=0"),
        (('joint="crank" gear', 'joint="rod_ball" gear'), "motor on the ball joint"),
        (('<joint name="rod_ball" type="ball" damping="0"/>',
          '<joint name="rod_ball" type="ball" stiffness="1"/>'), "ball joint's stiffness"),
        (('range="-3 3"', 'range="3 -3"'), "lower > upper"),
        (('damping="0.02"', 'damping="nan"'), "not a finite number"),
        (('0.05"/>\n  </keyframe>', '"/>\n  </keyframe>'), "qpos has 5 numbers"),
        # inertia from the rocker's geom, which has mass="0": MuJoCo refuses a moving body
        # without mass ("mass and inertia of moving bodies must be larger than mjMINVAL")
        (('<inertial pos="0 -0.1 0" mass="0.4" diaginertia="0.002 0.001 0.002"/>', ''),
         'body "rocker" has joints but mass 0 kg'),
    ]
    for k, ((old, new), match) in enumerate(cases):
        path = mm.rod(tmp_path, old, new, f"case{k}")
        with pytest.raises(ModelError, match=match) as exc:
            Mechanism.from_file(path)
        assert str(path) in str(exc.value) and ", line " in str(exc.value)


def test_inertia_from_a_mesh_is_refused(tmp_path):
    path = mm.rod(tmp_path, '<geom type="capsule" fromto="0 0 0 0 -0.3 0.1" size="0.01" '
                  'mass="0"/>', '<geom type="mesh" mesh="rocker_mesh"/>')
    path.write_text(path.read_text().replace(
        '<inertial pos="0 -0.1 0" mass="0.4" diaginertia="0.002 0.001 0.002"/>', ""))
    with pytest.raises(ModelError, match="meshes are not read: give the body an <inertial>"):
        Mechanism.from_file(path)


def test_urdf_alias_and_dispatch(tmp_path, capsys):
    path = mm.rod(tmp_path)
    assert Mechanism.from_urdf(path).joint_names == Mechanism.from_file(path).joint_names
    assert main(["statics", "--urdf", str(path), "--json"]) == 0
    assert main(["statics", "--model", str(path), "--json"]) == 0


# ---------------------------------------------------------------------- dynamics vs Pinocchio
def _pinocchio_rod(spec_xml: str, tmp_path):
    """Pinocchio's own model of the (wrapped) file: the ball as a quaternion joint."""
    path = tmp_path / "pin_rod.xml"
    path.write_text(spec_xml)
    return pin.buildModelFromMJCF(str(path))


def test_rod_dynamics_against_pinocchio_quaternion_model(tmp_path):
    path = mm.rod(tmp_path)
    mech = Mechanism.from_file(path)
    spec = read_mjcf(path)
    model_p = _pinocchio_rod(spec.pinocchio_xml, tmp_path)
    assert [model_p.joints[j].shortname() for j in range(1, 4)] == \
        ["JointModelRZ", "JointModelSpherical", "JointModelRY"]
    lc = mech.loops[0]
    ids = {n: model_p.getJointId(n) for n in ("crank", "rod_ball", "rocker")}
    assert mech.joint_names[lc.joint1 - 1] == "rod_ball_rx"
    contact = pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, model_p, ids["rod_ball"],
                                       lc.placement1, ids["rocker"], lc.placement2, pin.LOCAL)
    model_p.gravity.linear[:] = mech.gravity  # (Pinocchio's reader keeps -9.81 z)
    data_p = model_p.createData()
    cdata = contact.createData()
    pin.initConstraintDynamics(model_p, data_p, [contact], [cdata])
    settings = pin.ProximalSettings(1e-14, 1e-10, 100)
    fwd = SymbolicDynamics(mech).forward_dynamics_fun()
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(5):
        q, v = manifold_state(mech, rng)
        u = rng.standard_normal(1)
        x_dot = np.array(fwd(np.r_[q, v], u)[0]).ravel()
        a = x_dot[mech.nv:]
        # the same state on Pinocchio's model
        w, x, y, z = spherical.zyx_to_quaternion(*q[1:4])
        q_p = np.r_[q[0], x, y, z, w, q[4]]
        e = spherical.zyx_rate_matrix(q[2], q[3])
        v_p = np.r_[v[0], e @ v[1:4], v[4]]
        f_p = mech.passive.generalized_force(q, v)  # crank and rocker: scalar joints
        tau_p = np.r_[3.0 * u[0] + f_p[0], 0.0, 0.0, 0.0, f_p[4]]
        a_p = pin.constraintDynamics(model_p, data_p, q_p, v_p, tau_p, [contact], [cdata],
                                     settings)
        h = 1e-6  # E-dot by central differences along the angle rates
        e_dot = (spherical.zyx_rate_matrix(q[2] + h * v[2], q[3] + h * v[3])
                 - spherical.zyx_rate_matrix(q[2] - h * v[2], q[3] - h * v[3])) / (2 * h)
        a_mapped = np.r_[a[0], e @ a[1:4] + e_dot @ v[1:4], a[4]]
        err = np.max(np.abs(a_mapped - a_p)) / max(1.0, np.max(np.abs(a_p)))
        worst = max(worst, err)
    assert worst < 1e-9  # measured 1.1e-12 (E-dot by central differences)


def test_rod_idle_spin_is_not_reported_when_gravity_turns_it(tmp_path):
    # the rod's centre of mass is 1 cm off its axis: still an idle joint of the closure
    mech = Mechanism.from_file(mm.rod(tmp_path))
    assert [j.name for j in mech.idle_joints] == ["rod_ball_rx"]
    locked = Mechanism.from_file(mm.rod(tmp_path), lock=("rod_ball_rx",))
    assert locked.nv == 4 and locked.idle_joints == ()
    with pytest.raises(ModelError, match="cannot lock the actuated"):
        Mechanism.from_file(mm.rod(tmp_path), lock=("crank",))


# ---------------------------------------------------------------------- Cassie
@pytest.fixture(scope="module")
def cassie() -> Mechanism:
    return Mechanism.from_file(mm.CASSIE, fixed_base=True, keyframe="home")


def test_cassie_free_joint_needs_fixed_base():
    with pytest.raises(ModelError) as exc:
        Mechanism.from_file(mm.CASSIE)
    msg = str(exc.value)
    assert f"{mm.CASSIE}, line 34" in msg and "cassie-pelvis_free" in msg
    assert "--fixed-base" in msg


def test_cassie_loads_every_closure_and_motor(cassie):
    assert cassie.nv == 26 and len(cassie.loops) == 4 and cassie.n_constraints == 12
    assert len(cassie.actuated_joints) == 10
    assert cassie.gears.tolist() == [25, 25, 16, 16, 50] * 2
    assert [j.name for j in cassie.idle_joints] == ["left-achilles-rod_rx",
                                                    "right-achilles-rod_rx"]
    assert cassie.passive.stiffness[cassie.joint_names.index("left-shin")] == 1500
    assert cassie.passive.damping[cassie.joint_names.index("left-achilles-rod_ry")] == 0.01
    np.testing.assert_allclose(cassie.gravity, [0, 0, -9.81])


def test_cassie_statics(cassie, capsys):
    report = generic_statics_report(cassie)
    assert report["closure_residual"] < 1e-9
    assert report["spring_equilibrium"]["residual"] < 1e-9
    assert len(report["tau"]) == 10 and np.all(np.isfinite(report["tau"]))
    np.testing.assert_allclose(report["joint_torque"], np.array(report["tau"]) * cassie.gears)
    # symmetric legs: equal pitch and knee torques
    tau = np.array(report["tau"])
    assert tau[3] == pytest.approx(tau[8], rel=1e-5)
    locked = Mechanism.from_file(mm.CASSIE, fixed_base=True, keyframe="home",
                                 lock=[j.name for j in cassie.idle_joints])
    np.testing.assert_allclose(generic_statics_report(locked)["tau"], tau, atol=1e-9)
    code = main(["statics", "--model", str(mm.CASSIE), "--fixed-base", "--keyframe", "home"])
    assert code == 0 and "rank 10" in capsys.readouterr().out


def test_cassie_implicit_dynamics_against_pinocchio(cassie):
    dyn = SymbolicDynamics(cassie)
    implicit = dyn.implicit_dynamics_fun()
    rng = np.random.default_rng(3)
    for _ in range(3):
        q, v = manifold_state(cassie, rng, spread=0.05)
        u = rng.standard_normal(cassie.n_actuated)
        force = cassie.actuation_matrix @ u + cassie.passive.generalized_force(q, v)
        a = cassie.forward_dynamics_pinocchio(q, v, generalized_force=force)
        zero = np.zeros(cassie.n_constraints)
        r_dyn, r_acc = (np.array(r).ravel() for r in implicit(q, v, a, u, zero))
        jac = cassie.closure_jacobian(q)
        lam = np.linalg.lstsq(jac.T, r_dyn, rcond=None)[0]  # the closure forces
        scale = max(1.0, np.max(np.abs(a)))
        assert np.max(np.abs(r_dyn - jac.T @ lam)) < 1e-6 * scale
        assert np.max(np.abs(r_acc)) < 1e-6 * scale

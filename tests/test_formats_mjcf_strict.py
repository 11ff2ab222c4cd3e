"""MJCF values that Pinocchio would read silently wrong, attributes MuJoCo would refuse,
physics that is not modelled, actuator bounds: each refused with the file, line, element and
value, or honoured exactly (fivebar_pin.formats.mjcf_schema, formats.mjcf). Also the number
grammar shared by every reader, duplicate actuated joints and ``ignore=`` that says what it
drops. Last, what MuJoCo's compiler makes of defaults, frames and inertias (``<default>``
values of every element, ``class="main"``, axisangle, euler sequences, joint ``ref``, geom
masses of visual, grouped, shell and plane geoms, inertias MuJoCo refuses) against closed
forms of simple bodies, and that every keyword option is honoured or refused by name."""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

import mjcf_models as mm
from fivebar_pin.cli import main
from fivebar_pin.errors import ModelError
from fivebar_pin.formats._xml import parse_float
from fivebar_pin.mechanism import IgnoredElementWarning, Mechanism
from fivebar_pin.ocp.limits import JointLimits

CRANK_INERTIAL = '<inertial pos="0.1 0 0" mass="0.5" diaginertia="0.001 0.002 0.002"/>'
MOTOR = '<motor name="m" joint="crank" gear="3" ctrlrange="-2 2"/>'
CRANK_JOINT = '<joint name="crank" type="hinge" axis="0 0 1" armature="0.01" range="-3 3"/>'


def load(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Mechanism.from_file(path)


REFUSED = [  # (old, new, what the message must contain besides file, line and element)
    # numbers Pinocchio would fill with garbage or overflow on
    ('<body name="rod" pos="0.2 0 0">', '<body name="rod" pos="0.2,0 0">', "pos='0.2,0 0'"),
    (CRANK_INERTIAL, CRANK_INERTIAL.replace('pos="0.1 0 0"', 'pos="10cm 0 0"'), "pos='10cm 0 0'"),
    ('<body name="rocker" pos="0.7 0.3 -0.1">', '<body name="rocker" pos="700mm 0.3 -0.1">',
     "pos='700mm 0.3 -0.1'"),
    ('<body name="rod" pos="0.2 0 0">', '<body name="rod" pos="nan 0 0">', "pos='nan 0 0'"),
    ('<body name="rod" pos="0.2 0 0">', '<body name="rod" pos="0.2 0 0" quat="0 0 0 0">',
     "quat='0 0 0 0' is not a direction"),
    (CRANK_JOINT, CRANK_JOINT.replace('axis="0 0 1"', 'axis="0 0 0"'),
     "axis='0 0 0' is not a direction"),
    # physical values Pinocchio would zero or accept
    (CRANK_INERTIAL, CRANK_INERTIAL.replace('mass="0.5"', 'mass="-0.5"'), "mass='-0.5' must be >= 0"),
    (CRANK_INERTIAL, CRANK_INERTIAL.replace("0.001 0.002", "-0.001 0.002"),
     "diaginertia='-0.001 0.002 0.002' must be >= 0"),
    (CRANK_INERTIAL, CRANK_INERTIAL.replace('diaginertia="0.001 0.002 0.002"',
                                            'fullinertia="0.001 0.002 0.002 0.01 0 0"'),
     "is not positive semi-definite"),
    # attributes MuJoCo's schema does not have (typos change the model silently otherwise)
    ('<joint damping="0.05"/>', '<joint dampin="0.05"/>', "dampin='0.05' is not an attribute"),
    (CRANK_JOINT, CRANK_JOINT.replace("armature", "armatur"), "armatur='0.01' is not an attribute"),
    ('<body name="rod" pos="0.2 0 0">', '<body name="rod" pos="0.2 0 0" mas="1">', "mas='1'"),
    (MOTOR, MOTOR.replace("ctrlrange", "ctrlrnage"), "ctrlrnage='-2 2' is not an attribute"),
    # physics that is not modelled
    ('<compiler angle="radian"/>', '<compiler angle="radian" settotalmass="12"/>',
     "settotalmass='12'"),
    ('<compiler angle="radian"/>', '<compiler angle="radian" eulerseq="xyw"/>', "eulerseq='xyw'"),
    ('<body name="crank" pos="0 0 0">', '<body name="crank" pos="0 0 0" gravcomp="1">',
     "gravcomp='1'"),
    ('<option gravity="0 -9.81 -3"/>', '<option gravity="0 -9.81 -3"><flag spring="disable"/>'
     '</option>', "spring='disable'"),
    ('<option gravity="0 -9.81 -3"/>', '<option gravity="0 -9.81 -3" density="1.2"/>',
     "density='1.2': fluid forces"),
    (MOTOR, MOTOR.replace("/>", ' delay="0.01"/>'), "delay='0.01'"),
    # actuator bounds the planner cannot honour (it bounds |tau|)
    (MOTOR, MOTOR.replace("-2 2", "0 2"), "ctrlrange='0 2': only a range symmetric"),
    (MOTOR, MOTOR.replace("-2 2", "1 2"), "ctrlrange='1 2': only a range symmetric"),
    (MOTOR, MOTOR.replace('ctrlrange="-2 2"', 'forcerange="-1 3"'), "forcerange='-1 3'"),
]


@pytest.mark.parametrize("old,new,says", REFUSED, ids=[r[2][:30] for r in REFUSED])
def test_refused_with_file_line_element_and_value(tmp_path, old, new, says):
    path = mm.rod(tmp_path, old, new)
    with pytest.raises(ModelError) as exc:
        load(path)
    msg = str(exc.value)
    assert str(path) in msg and ", line " in msg and says in msg, msg
    assert "\n" not in msg


def test_cassie_loads_unchanged_with_its_actuator_bounds():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cassie = Mechanism.from_file(mm.CASSIE, fixed_base=True, keyframe="home")
    limits = JointLimits.from_mechanism(cassie).tau_max
    np.testing.assert_array_equal(limits, [4.5, 4.5, 12.2, 12.2, 0.9] * 2)  # its ctrlranges


@pytest.mark.parametrize("old,new,tau_max", [
    (MOTOR, MOTOR, 2.0),  # ctrlrange bounds the command
    (MOTOR, MOTOR.replace("/>", ' forcerange="-0.5 0.5"/>'), 0.5),  # both: the tighter
    (MOTOR, MOTOR.replace('ctrlrange="-2 2"', 'forcerange="-0.1 0.1"'), 0.1),
    (MOTOR, MOTOR.replace('ctrlrange="-2 2"', 'ctrlrange="-2 2" ctrllimited="false"'), np.inf),
    # actuatorfrcrange bounds the joint torque gear * tau: 0.3 / 3 on the command
    (CRANK_JOINT, CRANK_JOINT.replace("/>", ' actuatorfrcrange="-0.3 0.3"/>'), 0.1),
])
def test_actuator_bounds_are_the_files(tmp_path, old, new, tau_max):
    path = mm.rod(tmp_path, old, new)
    text = path.read_text()
    if "actuatorfrcrange" in new:  # without ctrlrange, so that only the joint's bound acts
        path.write_text(text.replace(' ctrlrange="-2 2"', ""))
    mech = load(path)
    assert mech.gears[0] == 3.0
    assert JointLimits.from_mechanism(mech).tau_max[0] == pytest.approx(tau_max, rel=1e-15)


@pytest.mark.parametrize("text", ["1_0", "\u0665", "\u0660.\u0665", "0x10", "1e", "--1", ""])
def test_the_number_grammar_is_strtods(text):
    with pytest.raises(ModelError, match="is not a number"):
        parse_float(text, "f.xml, line 3: <x>", "v")


@pytest.mark.parametrize("text,value", [("1", 1.0), (" -2.5e-3 ", -2.5e-3), (".5", 0.5),
                                        ("5.", 5.0), ("+1E2", 100.0)])
def test_the_number_grammar_reads_decimals(text, value):
    assert parse_float(text, "f.xml, line 3: <x>", "v") == value


def test_an_actuated_joint_named_twice_is_refused():
    with pytest.raises(ModelError, match='"crank" is named twice'):
        Mechanism.from_file(mm.REPO / "models" / "fourbar.urdf", actuated=["crank", "crank"])


def test_ignore_says_what_it_drops_and_refuses_a_tag_that_matches_nothing(tmp_path):
    path = mm.rod(tmp_path)
    with pytest.warns(IgnoredElementWarning, match=r"1 element: <keyframe> \(line \d+\)"):
        Mechanism.from_file(path, ignore=("keyframe",))
    with pytest.raises(ModelError, match=r"ignore=\('keyframes',\): no such element"):
        Mechanism.from_file(path, ignore=("keyframes",))


# ---------------------------------------------------------------------- MuJoCo's compiler
# The loader computes what MuJoCo's compiler makes of a file (defaults, frames, inertias) and
# hands Pinocchio explicit values (formats.mjcf._for_pinocchio). The expected values below
# are closed forms of simple bodies on the pendulum of mjcf_models.PENDULUM (hinge about y at
# the origin, gravity -z): at q = 0 the generalized gravity is -9.81 sum(m x) [N m] and the
# mass matrix the moment of inertia about y [kg m^2]. Each case was also checked against
# MuJoCo 4.2 itself (M(q), g(q) at four configurations agree to < 1e-15 there).
G = 9.81  # [m/s^2]
RHO = 1000.0  # [kg/m^3] MuJoCo's default geom density


def gravity_and_inertia(path, **kw):
    """(g(0) [N m], M(0) [kg m^2]) of a pendulum file."""
    mech = load_quiet(path, **kw)
    model = mech.model
    data = model.createData()
    q = np.zeros(model.nq)
    return (pin.computeGeneralizedGravity(model, data, q)[0],
            pin.crba(model, data, q)[0, 0])


def load_quiet(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Mechanism.from_file(path, **kw)


def sphere(m, r, x):
    """(m x, moment about y) of a solid sphere of mass m, radius r, centre (x, 0, 0)."""
    return m * x, m * x * x + 0.4 * m * r * r


def sphere_mass(r):
    return RHO * 4.0 / 3.0 * np.pi * r ** 3


SPHERE = '<geom type="sphere" size="0.01" pos="0.1 0 0"{}/>'


@pytest.mark.parametrize("defaults,geom,body", [
    ('<geom mass="0.5"/>', "", ""),  # the main class
    ('<default class="heavy"><geom mass="0.5"/></default>', ' class="heavy"', ""),
    ('<default class="heavy"><geom mass="0.5"/></default>', "", ' childclass="heavy"'),
    ('<default class="a"><geom mass="0.5"/><default class="b"><geom rgba="1 0 0 1"/>'
     '</default></default>', ' class="b"', ""),  # inherited from the parent class
], ids=["main", "class", "childclass", "inherited"])
def test_default_geom_mass_is_honoured(tmp_path, defaults, geom, body):
    """Defect: ``<default><geom mass>`` was dropped (Pinocchio re-read the geom without it)
    and the density gave 0.0042 kg instead of 0.5 kg: g(0) -0.0041 instead of -0.4905 N m.
    Tolerance 1e-12 relative (measured 0)."""
    path = mm.pendulum(tmp_path, "p", SPHERE.format(geom), defaults=defaults, body=body)
    g, m = gravity_and_inertia(path)
    mx, iyy = sphere(0.5, 0.01, 0.1)
    assert g == pytest.approx(-G * mx, rel=1e-12)
    assert m == pytest.approx(iyy, rel=1e-12)


def test_axisangle_axis_is_normalised(tmp_path):
    """Defect: a non-unit ``axisangle`` axis (body, geom or inertial) made a matrix that is
    not a rotation (det 2.36 in the audit's file: inertias and child placements scaled).
    MuJoCo normalises the axis: the scaled and the unit files give the same model
    (tolerance 1e-15 m, kg m^2; measured 2.2e-16 m, 0 kg m^2), and a box turned 90 degrees
    about y swaps its x and z moments (tolerance 1e-12 relative; measured 0)."""
    def model(axis):
        box = (f'<geom type="box" size="0.05 0.01 0.02" pos="0.1 0 0" axisangle="{axis} 90"/>'
               f'<inertial pos="0.1 0 0" mass="0.2" diaginertia="1e-4 2e-4 2.5e-4" '
               f'axisangle="{axis} 30"/>')
        child = (f'<body name="tip" pos="0.2 0 0" axisangle="{axis} 60"><joint name="j2" '
                 'axis="1 0 0"/><geom type="sphere" size="0.01" pos="0 0 0.05"/></body>')
        path = mm.pendulum(tmp_path, f"aa{len(axis)}", box + child,
                           compiler=' inertiafromgeom="true"')
        return load_quiet(path).model

    unit, scaled = model("0 1 0"), model("0 2.5 0")
    for a, b in zip(unit.inertias, scaled.inertias, strict=True):
        np.testing.assert_allclose(a.inertia, b.inertia, rtol=0, atol=1e-15)
        np.testing.assert_allclose(a.lever, b.lever, rtol=0, atol=1e-15)
    for a, b in zip(unit.jointPlacements, scaled.jointPlacements, strict=True):
        np.testing.assert_allclose(a.homogeneous, b.homogeneous, rtol=0, atol=1e-15)
        assert np.linalg.det(b.rotation) == pytest.approx(1.0, abs=1e-12)
    # inertiafromgeom="true": the box alone; turned about y, its x and z moments swap
    m = RHO * 8 * 0.05 * 0.01 * 0.02
    ixx, izz = m * (0.01 ** 2 + 0.02 ** 2) / 3, m * (0.05 ** 2 + 0.01 ** 2) / 3
    np.testing.assert_allclose(np.diag(unit.inertias[1].inertia),
                               [izz, m * (0.05 ** 2 + 0.02 ** 2) / 3, ixx], rtol=1e-12)


def test_default_joint_pos_is_honoured(tmp_path):
    """Defect: ``<default><joint pos>`` was dropped: the pendulum turned about the origin
    instead of x = 0.05 m (g(0) -0.0329 instead of -0.0164 N m). Tolerance 1e-12 relative
    (measured 0)."""
    path = mm.pendulum(tmp_path, "p", '<geom type="sphere" size="0.02" pos="0.1 0 0"/>',
                       defaults='<joint pos="0.05 0 0"/>')
    g, m = gravity_and_inertia(path)
    mass = sphere_mass(0.02)
    mx, iyy = sphere(mass, 0.02, 0.05)  # 0.05 m from the joint's axis
    assert g == pytest.approx(-G * mx, rel=1e-12)
    assert m == pytest.approx(iyy, rel=1e-12)


@pytest.mark.parametrize("geoms,compiler,counted", [
    # a visual geom (no collisions) has mass in MuJoCo
    ('<geom type="sphere" size="0.02" pos="0.05 0 0" contype="0" conaffinity="0"/>', "",
     (True, True)),
    # MuJoCo's default <compiler inertiagrouprange="0 5">: group 6 has no mass
    ('<geom type="sphere" size="0.02" pos="0.05 0 0" group="6"/>', "", (False, True)),
    ('<geom type="sphere" size="0.02" pos="0.05 0 0" group="6"/>',
     ' inertiagrouprange="0 6"', (True, True)),
    ('<geom type="sphere" size="0.02" pos="0.05 0 0" group="3"/>',
     ' inertiagrouprange="0 2"', (False, True)),
], ids=["visual", "group6", "range0-6", "range0-2"])
def test_inertia_counts_the_geoms_mujoco_counts(tmp_path, geoms, compiler, counted):
    """Defect: a visual geom (contype=0 conaffinity=0) was left out of the inertia (g(0)
    -0.0329 instead of -0.0503 N m), group 6 was counted although MuJoCo's inertiagrouprange
    is 0 5, and another inertiagrouprange was refused. Tolerance 1e-12 relative (measured
    <= 2.1e-16)."""
    second = '<geom type="sphere" size="0.01" pos="0.1 0 0"/>'
    path = mm.pendulum(tmp_path, "p", geoms + second, compiler=compiler)
    g, m = gravity_and_inertia(path)
    parts = [sphere(sphere_mass(0.02), 0.02, 0.05), sphere(sphere_mass(0.01), 0.01, 0.1)]
    mx = sum(p[0] for p, c in zip(parts, counted, strict=True) if c)
    iyy = sum(p[1] for p, c in zip(parts, counted, strict=True) if c)
    assert g == pytest.approx(-G * mx, rel=1e-12)
    assert m == pytest.approx(iyy, rel=1e-12)


def test_a_plane_in_a_moving_body_is_refused(tmp_path):
    """Defect: a plane geom in a moving body added 1 kg at its origin; MuJoCo refuses the
    file ("plane only allowed in static bodies"). A plane in a body welded to the world is
    allowed and adds nothing."""
    path = mm.pendulum(tmp_path, "p", '<geom type="plane" size="1 1 0.1"/>' + SPHERE.format(""))
    with pytest.raises(ModelError) as exc:
        load_quiet(path)
    msg = str(exc.value)
    assert f"{path}, line 7: <geom>: type=\"plane\" in the moving body \"arm\"" in msg
    static = mm.pendulum(tmp_path, "q", SPHERE.format(""),
                         more='<body name="floor"><geom type="plane" size="1 1 0.1"/></body>')
    g, _ = gravity_and_inertia(static)
    assert g == pytest.approx(-G * sphere(sphere_mass(0.01), 0.01, 0.1)[0], rel=1e-12)


@pytest.mark.parametrize("defaults,tag,hint", [
    ('<jiont damping="5"/>', "jiont", "did you mean <joint>?"),
    ('<goem mass="5"/>', "goem", "did you mean <geom>?"),
    ('<default class="c"><jiont damping="5"/></default>', "jiont", "did you mean <joint>?"),
    ('<joint damping="5"/><joint armature="1"/>', "joint", "a second <joint> in one"),
], ids=["jiont", "goem", "nested", "twice"])
def test_a_misspelt_default_element_is_refused(tmp_path, defaults, tag, hint):
    """Defect: an element inside ``<default>`` without an attribute table (``<jiont
    damping="5"/>``) was dropped silently, and so the damping; MuJoCo refuses it ("Schema
    violation: unrecognized element"), as it refuses two ``<joint>`` in one class."""
    path = mm.pendulum(tmp_path, "p", SPHERE.format(""), defaults=defaults)
    with pytest.raises(ModelError) as exc:
        load_quiet(path)
    msg = str(exc.value)
    assert f"{path}, line 3: <{tag}>" in msg and hint in msg, msg


def test_every_option_is_honoured_or_refused_by_name(tmp_path):
    """Defect: ``from_mjcf(..., **_unused)`` swallowed every keyword: ``fixd_base=True``,
    ``q_check``, ``strict_inertia`` loaded without a word. A misspelt option is refused by
    name (from_file and from_mjcf); q_check and coincidence_tol check every closure as for
    a URDF; strict_inertia is accepted (an MJCF file's inertias are always checked)."""
    path = mm.rod(tmp_path)
    for loader in (Mechanism.from_file, Mechanism.from_mjcf):
        with pytest.raises(ModelError, match="fixd_base.*fixed_base"):
            loader(path, fixd_base=True)
    with pytest.raises(ModelError, match=r"line 26: <connect name=\"tip\">: its two points are"):
        Mechanism.from_mjcf(path, q_check=[0.5, 0, 0, 0, 0])
    mech = Mechanism.from_mjcf(path, strict_inertia=True, coincidence_tol=1e-9)
    assert mech.n_constraints == 3


@pytest.mark.parametrize("old,new,says", [
    # the triangle inequality (MuJoCo: "inertia must satisfy A + B >= C")
    (CRANK_INERTIAL, CRANK_INERTIAL.replace("0.001 0.002 0.002", "1e-5 1e-5 2.5e-3"),
     "diaginertia='1e-5 1e-5 2.5e-3' principal moments (1e-05, 1e-05, 0.0025) kg m^2 of body "
     "\"crank\" violate the triangle inequality"),
    (CRANK_INERTIAL, CRANK_INERTIAL.replace('diaginertia="0.001 0.002 0.002"',
                                            'fullinertia="1e-5 1e-5 2.5e-3 0 0 0"'),
     "violate the triangle inequality"),
    # a moving body without mass (MuJoCo: "mass and inertia of moving bodies must be larger
    # than mjMINVAL")
    (CRANK_INERTIAL, CRANK_INERTIAL.replace('mass="0.5"', 'mass="0"'),
     "body \"crank\" has joints but mass 0 kg"),
    (CRANK_INERTIAL, CRANK_INERTIAL.replace("0.001 0.002 0.002", "0 0 0"),
     "body \"crank\" has joints but mass 0.5 kg and principal moments (0, 0, 0)"),
    (CRANK_INERTIAL, "", "line 11: <body name=\"crank\">: body \"crank\" has joints but "
     "mass 0 kg"),  # no inertia at all: the body's line
], ids=["triangle", "triangle-full", "zero-mass", "zero-inertia", "no-inertial"])
def test_inertias_mujoco_refuses_are_refused(tmp_path, old, new, says):
    """Defect: such inertias loaded (a triangle violation is no rigid body; a massless
    moving body makes M(q) singular), with or without strict_inertia (CLI
    --strict-inertia); MuJoCo refuses them, and so does the loader, naming the file, the
    line, the element and the value."""
    path = mm.rod(tmp_path, old, new)
    for strict in (False, True):
        with pytest.raises(ModelError) as exc:
            load_quiet(path, strict_inertia=strict)
        msg = str(exc.value)
        line = "" if "line 11" in says else ", line 13: <inertial>: "
        assert str(path) in msg and line in msg and says in msg, msg
    assert main(["statics", "--model", str(path), "--strict-inertia"]) == 2


def test_a_massless_body_with_a_welded_body_is_accepted(tmp_path):
    """MuJoCo accepts a moving body without mass when a jointless child carries mass (the
    mass that moves with it): so does the loader. g(0) tolerance 1e-12 relative (measured
    0)."""
    path = mm.pendulum(tmp_path, "p", '<body name="bob" pos="0.1 0 0"><geom type="sphere" '
                       'size="0.01"/></body>')
    g, m = gravity_and_inertia(path)
    mx, iyy = sphere(sphere_mass(0.01), 0.01, 0.1)
    assert g == pytest.approx(-G * mx, rel=1e-12) and m == pytest.approx(iyy, rel=1e-12)


def test_an_explicit_main_class(tmp_path):
    """Defect: ``class="main"`` (valid MuJoCo: the top-level default class) made Pinocchio
    fail with "IndexError: unordered_map::at" (CLI exit 1, internal error). The main class's
    values apply: joint damping 0.01, geom density 8000 (tolerance 1e-12 relative, measured
    0)."""
    path = mm.pendulum(tmp_path, "p", SPHERE.format(' class="main"'),
                       defaults='<joint damping="0.01"/><geom density="8000"/>',
                       joint=' class="main"')
    mech = load_quiet(path)
    assert mech.passive.damping.tolist() == [0.01]
    g, _ = gravity_and_inertia(path)
    assert g == pytest.approx(-G * 8 * sphere_mass(0.01) * 0.1, rel=1e-12)
    assert main(["statics", "--model", str(path)]) == 0


def test_two_top_level_bodies_with_inertiafromgeom_false(tmp_path):
    """Defect: with ``<compiler inertiafromgeom="false">`` the jointless body that wraps
    several top-level bodies for Pinocchio had no ``<inertial>``, and Pinocchio refused the
    file ("Cannot get inertia from geom and no inertia was found"); MuJoCo loads it. g(0)
    tolerance 1e-12 relative (measured 0)."""
    second = ('<body name="b" pos="0.2 0 0"><joint name="jb" axis="0 1 0"/><inertial '
              'pos="0.1 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/></body>')
    path = mm.pendulum(tmp_path, "p", '<inertial pos="0.1 0 0" mass="0.1" diaginertia="1e-4 '
                       '1e-4 1e-4"/><geom type="sphere" size="0.05"/>', more=second,
                       compiler=' inertiafromgeom="false"')
    mech = load_quiet(path, actuated=["hinge"])
    model = mech.model
    g = pin.computeGeneralizedGravity(model, model.createData(), np.zeros(2))
    np.testing.assert_allclose(g, [-G * 0.1 * 0.1, -G * 0.1 * 0.1], rtol=1e-12)


@pytest.mark.parametrize("kind,size,moments", [
    # a thin spherical shell: area 4 pi r^2, moment 2/3 m r^2
    ("sphere", "0.02", lambda m: np.full(3, 2 / 3 * m * 0.02 ** 2)),
    # a box's six faces (half sizes a b c): Ixx = m (b+c)^2 ... closed form of MuJoCo's sum
    ("box", "0.03 0.02 0.01", None),
], ids=["sphere", "box"])
def test_shell_inertia_is_supported(tmp_path, kind, size, moments):
    """Defect: ``shellinertia="true"`` was refused with Pinocchio's text ("Shell inertia
    computation is not supported yet.", no line or element). It is computed as MuJoCo does
    (mass = density x area). Tolerance 1e-12 relative (measured <= 1.8e-16)."""
    path = mm.pendulum(tmp_path, kind, f'<geom type="{kind}" size="{size}" '
                       'shellinertia="true"/>', compiler=' inertiafromgeom="true"')
    inertia = load_quiet(path).model.inertias[1]
    if kind == "sphere":
        mass = RHO * 4 * np.pi * 0.02 ** 2
    else:
        a, b, c = 0.03, 0.02, 0.01
        mass = RHO * 8 * (a * b + b * c + c * a)
        # faces normal to z (area 4ab, at +-c), x (4bc, at +-a), y (4ca, at +-b)
        mz, mx_, my = (mass * f / (2 * (a * b + b * c + c * a))
                       for f in (a * b, b * c, c * a))
        plate = lambda m, u, v: m * (u * u + v * v) / 3  # noqa: E731 (half sides u, v)
        ixx = 2 * (plate(mz, b, 0) + mz * c * c + plate(mx_, b, c) + plate(my, c, 0)
                   + my * b * b)
        iyy = 2 * (plate(mz, a, 0) + mz * c * c + plate(mx_, c, 0) + mx_ * a * a
                   + plate(my, a, c))
        izz = 2 * (plate(mz, a, b) + plate(mx_, b, 0) + mx_ * a * a + plate(my, a, 0)
                   + my * b * b)
        moments = lambda m: np.array([ixx, iyy, izz])  # noqa: E731
    assert inertia.mass == pytest.approx(mass, rel=1e-12)
    np.testing.assert_allclose(np.diag(inertia.inertia), moments(mass), rtol=1e-12)


def test_ref_of_a_hinge_followed_by_a_slide(tmp_path):
    """Found while checking the fixes against MuJoCo: in a body with a hinge (``ref`` r)
    followed by a slide, Pinocchio folded ref into the wrong frame (|dM| 4.8e-3 vs MuJoCo).
    MuJoCo moves the body by Rz(q1 - r), then along the turned x by q2 - ref2: the origin of
    the body is at Rz(q1 - r) (q2 - ref2, 0, 0). Tolerance 1e-12 m and 1e-12 on the rotation
    matrix (measured 4.2e-17 m, 2.2e-16)."""
    text = mm.PENDULUM.format(
        compiler="", defaults="", body="", more="",
        joint=' ref="20"', inside='<joint name="slide" type="slide" axis="1 0 0" ref="0.05"/>'
        '<geom type="sphere" size="0.01" pos="0.1 0 0"/>').replace('axis="0 1 0"', 'axis="0 0 1"')
    path = mm.write(tmp_path, "p", text)
    mech = load_quiet(path)
    model = mech.model
    data = model.createData()
    q = np.array([0.7, 0.2])
    pin.framesForwardKinematics(model, data, q)
    frame = data.oMf[model.getFrameId("arm", pin.FrameType.BODY)]
    turn = q[0] - np.radians(20)
    expected = (q[1] - 0.05) * np.array([np.cos(turn), np.sin(turn), 0.0])
    np.testing.assert_allclose(frame.translation, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(frame.rotation, pin.utils.rotate("z", turn), rtol=0, atol=1e-12)


@pytest.mark.parametrize("seq", ["xyz", "XYZ", "zyx", "ZYX"])
def test_euler_sequences(tmp_path, seq):
    """``<compiler eulerseq>``: lower case turns about the moving axes (R = R1 R2 R3), upper
    case about the fixed ones (R = R3 R2 R1), as MuJoCo; the upper-case sequences were
    refused before. Tolerance 1e-12 (measured 2.2e-16)."""
    angles = (10.0, 20.0, 30.0)
    path = mm.pendulum(tmp_path, "p", SPHERE.format(""), compiler=f' eulerseq="{seq}"',
                       body=' euler="10 20 30"')
    placement = load_quiet(path).model.jointPlacements[1]
    rots = [pin.utils.rotate(a.lower(), np.radians(v)) for a, v in zip(seq, angles, strict=True)]
    expected = rots[0] @ rots[1] @ rots[2] if seq.islower() else rots[2] @ rots[1] @ rots[0]
    np.testing.assert_allclose(placement.rotation, expected, rtol=0, atol=1e-12)

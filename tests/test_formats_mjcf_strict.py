"""MJCF values that Pinocchio would read silently wrong, attributes MuJoCo would refuse,
physics that is not modelled, actuator bounds: each refused with the file, line, element and
value, or honoured exactly (fivebar_pin.formats.mjcf_schema, formats.mjcf). Also the number
grammar shared by every reader, duplicate actuated joints and ``ignore=`` that says what it
drops."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import mjcf_models as mm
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
    ('<compiler angle="radian"/>', '<compiler angle="radian" eulerseq="XYZ"/>', "eulerseq='XYZ'"),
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

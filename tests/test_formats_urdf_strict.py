"""The URDF+ reader drops nothing silently and accepts no value it cannot honour: unknown or
misspelt elements and attributes, negative limits and coefficients, a coupling ratio of 0 and a
transmission reduction other than 1 are ModelErrors naming the file, the line, the element and
the value; valid URDF that is not modelled (``<safety_controller>``, ``<calibration>``) is
loaded with a ModelWarning. Each case mutates a real file (models/, the shared URDF+ files)
or the conftest four-bar; statics-level only."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import pytest

from conftest import REPO, URDFPLUS_DIR
from fivebar_pin.cli import main
from fivebar_pin.errors import ModelError
from fivebar_pin.formats import read_urdfplus, specs
from fivebar_pin.mechanism import Mechanism

FOURBAR = REPO / "models" / "fourbar.urdf"
CRANK_LIMIT = '<limit lower="-1e3" upper="1e3" effort="10" velocity="100"/>'
CRANK_REDUCTION = '<actuator name="motor_crank"><mechanicalReduction>1</mechanicalReduction>'
REAL_FILES = (sorted((REPO / "models").glob("*.urdf")) + sorted(URDFPLUS_DIR.glob("*.urdf"))
              + sorted(URDFPLUS_DIR.glob("published/*.urdf")))


def mutated(tmp_path: Path, source: Path, old: str, new: str, name: str | None = None) -> Path:
    """A copy of ``source`` in tmp_path with the first ``old`` replaced by ``new``."""
    text = source.read_text()
    assert old in text, (source, old)
    path = tmp_path / (name or source.name)
    path.write_text(text.replace(old, new, 1))
    return path


def line_of(path: Path, fragment: str) -> int:
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if fragment in line:
            return number
    raise AssertionError(f"{fragment!r} not in {path}")


def refusal(path: Path, **kwargs) -> str:
    with pytest.raises(ModelError) as info:
        read_urdfplus(path, **kwargs)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{path}, line "), message
    return message


def shared(name: str) -> Path:
    path = URDFPLUS_DIR / name
    if not path.is_file():
        pytest.skip(f"{path} not found (set FIVEBAR_URDFPLUS_DIR)")
    return path


# ---------------------------------------------------------------------- 1. <dynamics> >= 0
@pytest.mark.parametrize("attr, value", [("damping", "-5"), ("friction", "-0.5")])
def test_negative_damping_or_friction_is_refused(tmp_path, attr, value):
    """A negative damping adds energy (the audit's switch was "accepted" with a NaN
    re-simulation); a negative Coulomb friction is no friction model at all."""
    path = mutated(tmp_path, FOURBAR, CRANK_LIMIT, f'{CRANK_LIMIT}<dynamics {attr}="{value}"/>')
    msg = refusal(path)
    assert msg.startswith(f"{path}, line {line_of(path, '<dynamics')}: ")
    assert f'<joint name="crank"> <dynamics>: {attr}=\'{value}\' must be >= 0' in msg


def test_nonnegative_damping_still_loads(tmp_path):
    path = mutated(tmp_path, FOURBAR, CRANK_LIMIT, f'{CRANK_LIMIT}<dynamics damping="0.5"/>')
    mech = Mechanism.from_urdf(path)
    assert mech.passive is not None and mech.passive.damping[0] == 0.5


# ---------------------------------------------------------------------- 2. <limit> >= 0
@pytest.mark.parametrize("old, new, expected", [
    ('effort="10" velocity="100"', 'effort="-10" velocity="-100"', "effort='-10'"),
    ('velocity="100"', 'velocity="-100"', "velocity='-100'"),
])
def test_negative_effort_or_velocity_is_refused_naming_it(tmp_path, old, new, expected):
    """Pinocchio's own message ("Some components of min_effort are greater than max_effort")
    named neither the joint nor the value."""
    path = mutated(tmp_path, FOURBAR, CRANK_LIMIT, CRANK_LIMIT.replace(old, new))
    msg = refusal(path)
    assert f'line {line_of(path, "<limit")}: <joint name="crank"> <limit>: {expected} must be ' \
           '>= 0' in msg
    assert "min_effort" not in msg


def test_zero_effort_still_loads(tmp_path):
    path = mutated(tmp_path, FOURBAR, CRANK_LIMIT, CRANK_LIMIT.replace('"10"', '"0"'))
    assert read_urdfplus(path).transmission_joints == ("crank",)


# ---------------------------------------------------------------------- 3. coupling ratio 0
def test_coupling_ratio_zero_is_refused(tmp_path):
    path = mutated(tmp_path, shared("published/mini_cheetah_leg.urdf"), '<ratio value="6.0"/>',
                   '<ratio value="0"/>')
    msg = refusal(path)
    assert f"line {line_of(path, '<ratio')}: <coupling name=\"abduct_transmission\"> <ratio>: " \
           "value='0': a ratio of 0 transmits nothing" in msg


@pytest.mark.parametrize("old, new, message", [
    # the audit's cheetah_knee_typo.urdf: the knee gear's predecessor "shank" written "thigh"
    ('<predecessor link="shank"/>', '<predecessor link="thigh"/>',
     '<coupling name="knee_transmission">: the predecessor "thigh" is an ancestor of the '
     'successor "knee_rotor" (tree path thigh -> thigh_to_knee_rotor_j -> knee_rotor): '),
    ('<successor link="hip_rotor"/>', '<successor link="abduct"/>',
     '<coupling name="hip_transmission">: the successor "abduct" is an ancestor of the '
     'predecessor "thigh" (tree path abduct -> abduct_to_thigh_j -> thigh): '),
])
def test_coupling_between_a_link_and_its_ancestor_is_refused(tmp_path, old, new, message):
    """A coupling gears the joints from the two links' nearest common ancestor down to each
    link; with one link above the other that side has no joint, and the row held the other
    side's joint at 0 (every configuration then an input singularity), as the refused ratio 0
    does. The URDF+ reference parser has no branch on that side either."""
    path = mutated(tmp_path, shared("published/mini_cheetah_leg.urdf"), old, new)
    msg = refusal(path)
    assert msg.startswith(f"{path}, line {line_of(path, message.split('>')[0])}: {message}"), msg
    knee = "knee" in message
    locked = "thigh_to_knee_rotor_j" if knee else "abduct_to_thigh_j"
    assert f'would lock joint "{locked}" at 0, as a ratio of 0 would' in msg
    # the link the typo meant is named
    assert ('below "thigh", "shank"' if knee else 'below "abduct", "hip_rotor"') in msg


def test_the_published_couplings_still_load():
    spec = read_urdfplus(shared("published/mini_cheetah_leg.urdf"))
    assert [(c.predecessor_link, c.successor_link) for c in spec.couplings] == [
        ("abduct", "abduct_rotor"), ("thigh", "hip_rotor"), ("shank", "knee_rotor")]


# ---------------------------------------------------------------------- 4. allow-list
BALL = ('<drake:ball_constraint><drake:ball_constraint_body_A name="link2"{extra}/>'
        '<drake:ball_constraint_p_AP value="0.2 0.2 0"/>'
        '<drake:ball_constraint_body_B name="link3"/>'
        '<drake:ball_constraint_p_BQ value="0 0.2 0"/></drake:ball_constraint>')


@pytest.mark.parametrize("source, old, new, where, fragments", [
    # the audit's mutations: each loaded (exit 0) with a changed model
    ("published/four_bar.urdf", '<joint name="joint2" type="revolute" independent="false">',
     '<joint name="joint2" type="revolute" independant="false">', "independant",
     ['<joint name="joint2">: independant=\'false\' is not understood', "'independent'"]),
    ("fourbar.urdf", '<limit lower="-1e3"', '<limit lowr="-0.1"', "lowr=",
     ['<joint name="crank"> <limit>: lowr=\'-0.1\' is not understood', "'lower'"]),
    ("fourbar.urdf", '<joint name="crank" type="revolute">',
     '<joint name="crank" type="revolute" units="degrees">', "units=",
     ['<joint name="crank">: units=\'degrees\' is not understood']),
    ("fourbar.urdf", '<transmission name="transmission_crank">',
     '<joint_group name="g"><member joint="crank"/></joint_group>'
     '<transmission name="transmission_crank">', "<joint_group",
     ['<joint_group name="g"> inside <robot name="fourbar"> is not understood',
      'ignore=("joint_group",)', "--ignore joint_group"]),
    ("published/mini_cheetah_leg.urdf", '<ratio value="6.0"/>',
     '<ratio value="6.0" offset="0.5"/>', "offset=",
     ['<coupling name="abduct_transmission"> <ratio>: offset=\'0.5\' is not understood']),
    ("published/mini_cheetah_leg.urdf", '<coupling name="abduct_transmission" type="rolling">',
     '<coupling name="abduct_transmission" type="rolling" reverse="true">', "reverse=",
     ['<coupling name="abduct_transmission">: reverse=\'true\' is not understood']),
    # more of the same kind
    ("fourbar.urdf", CRANK_LIMIT, CRANK_LIMIT + '<safety_control k_velocity="1"/>',
     "<safety_control ", ['<safety_control> inside <joint name="crank"> is not understood',
                          "'safety_controller'"]),
    ("fourbar.urdf", '<axis xyz="0 0 1.0"/>', '<axis xyz="0 0 1.0" frame="world"/>',
     '<axis xyz="0 0 1.0" frame', ['<joint name="crank"> <axis>: frame=\'world\'']),
    ("fourbar.urdf", '<origin xyz="0 0 0" rpy="0 0 0"/>',
     '<origin xyz="0 0 0" rpy="0 0 0" quat_xyzw="0 0 0 1"/>', "quat_xyzw",
     ["<origin>: quat_xyzw='0 0 0 1' is not understood"]),
    ("fourbar.urdf", CRANK_LIMIT, CRANK_LIMIT.replace("/>", ">5</limit>"), "<limit",
     ["<joint name=\"crank\"> <limit>: text '5' is not understood"]),
    ("fourbar.urdf", '<hardwareInterface>', '<role>joint1</role><hardwareInterface>', "<role>",
     ['<role> inside <joint name="crank"> is not understood']),
])
def test_unknown_attribute_or_element_is_refused(tmp_path, source, old, new, where,
                                                 fragments):
    base = FOURBAR if source == "fourbar.urdf" else shared(source)
    path = mutated(tmp_path, base, old, new)
    msg = refusal(path)
    assert msg.startswith(f"{path}, line {line_of(path, where)}: "), msg
    for fragment in fragments:
        assert fragment in msg, msg


def test_unknown_attribute_on_a_drake_element_is_refused(fourbar_file):
    path = fourbar_file(extra=BALL.format(extra=' frame="offset_frame"'))
    msg = refusal(path)
    assert f"line {line_of(path, 'frame=')}: <drake:ball_constraint_body_A name=\"link2\">: " \
           "frame='offset_frame' is not understood" in msg


def test_the_ball_constraint_without_extras_still_loads(fourbar_file):
    assert len(read_urdfplus(fourbar_file(extra=BALL.format(extra=""))).loops) == 2


def test_an_unknown_element_dropped_knowingly_loads(tmp_path):
    path = mutated(tmp_path, FOURBAR, '<transmission name="transmission_crank">',
                   '<joint_group name="g"><member joint="crank"/></joint_group>'
                   '<transmission name="transmission_crank">')
    spec = read_urdfplus(path, ignore=("joint_group",))
    assert [(e.tag, e.name) for e in spec.ignored] == [("joint_group", "g")]


def test_an_ignored_tag_that_matches_nothing_is_refused():
    with pytest.raises(ModelError, match=re.escape("ignore=('joint_grup',): no such element")):
        read_urdfplus(FOURBAR, ignore=("joint_grup",))


# ---------------------------------------------------------------------- 4. not modelled: warned
@pytest.mark.parametrize("element, what", [
    ('<safety_controller soft_lower_limit="-0.1" soft_upper_limit="0.1" k_position="10" '
     'k_velocity="1"/>', "safety controller"),
    ('<calibration rising="0.1"/>', "calibration"),
    ('<dynamics damping="0" K="7000" mu_viscous="16"/>', "K, mu_viscous"),
])
def test_valid_but_not_modelled_is_loaded_with_a_model_warning(tmp_path, element, what):
    path = mutated(tmp_path, FOURBAR, CRANK_LIMIT, CRANK_LIMIT + element)
    tag = element[1:].split()[0]
    with pytest.warns(specs.ModelWarning) as record:
        spec = read_urdfplus(path)
    (warning,) = record
    text = str(warning.message)
    assert text.startswith(f"{path}, line {line_of(path, '<' + tag)}: <joint name=\"crank\"> "
                           f"<{tag}>: "), text
    assert what in text and "not modelled" in text
    assert spec.transmission_joints == ("crank",)


def test_a_not_modelled_element_ignored_knowingly_gives_no_warning(tmp_path):
    path = mutated(tmp_path, FOURBAR, CRANK_LIMIT,
                   CRANK_LIMIT + '<safety_controller soft_lower_limit="-0.1"/>')
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert len(read_urdfplus(path, ignore=("safety_controller",)).ignored) == 1


def test_real_files_load_unchanged_and_without_a_warning():
    """Every shipped and shared URDF passes the allow-list without a ModelWarning. (The dual
    Panda had carried Franka's 14 <safety_controller>s and non-URDF <dynamics> attributes,
    two warnings at every load; scripts/make_dual_panda.py now drops them, and the model's
    fingerprint is the same, since the loader had ignored both.)"""
    seen = {}
    for path in REAL_FILES:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            read_urdfplus(path)
        seen[path.name] = [str(w.message) for w in caught
                           if issubclass(w.category, specs.ModelWarning)]
    assert "dual_panda.urdf" in seen
    assert not any(seen.values()), seen


# ---------------------------------------------------------------------- 5. mechanicalReduction
@pytest.mark.parametrize("value, expected", [
    ("50", "'50': a reduction other than 1 is not supported"),
    ("-1", "'-1': a reduction other than 1 is not supported"),
    ("fifty", "'fifty' is not a number"),
    ("", "'' is not a number"),
])
def test_a_reduction_other_than_one_is_refused(tmp_path, value, expected):
    """Read as gear 1 before, whatever it said; joint torque = reduction x actuator torque is
    not modelled for URDF transmissions."""
    path = mutated(tmp_path, FOURBAR, CRANK_REDUCTION,
                   CRANK_REDUCTION.replace(">1<", f">{value}<"))
    msg = refusal(path)
    assert f"line {line_of(path, '<mechanicalReduction>')}: <transmission name=" \
           '"transmission_crank"> <actuator name="motor_crank"> <mechanicalReduction>: ' \
           f"{expected}" in msg


def test_the_older_transmission_form_is_checked_too(fourbar_file):
    old_form = ('<transmission name="t1" type="pr2_mechanism_model/SimpleTransmission">'
                '<joint name="j1"/><actuator name="m1"/>'
                '<mechanicalReduction>{}</mechanicalReduction></transmission>')
    assert read_urdfplus(fourbar_file(transmission=old_form.format("1.0"))) \
        .transmission_joints == ("j1",)
    msg = refusal(fourbar_file(name="r.urdf", transmission=old_form.format("2")))
    assert '<transmission name="t1"> <mechanicalReduction>: \'2\'' in msg


# ---------------------------------------------------------------------- the command line
def test_statics_refuses_with_exit_2_and_one_line(tmp_path, capsys):
    path = mutated(tmp_path, FOURBAR, CRANK_LIMIT, f'{CRANK_LIMIT}<dynamics damping="-5"/>')
    code = main(["statics", "--urdf", str(path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert str(path) in err[0] and "damping='-5' must be >= 0" in err[0]


def test_statics_refuses_a_redundant_closure_with_exit_2(tmp_path, capsys):
    """The audit's fourbar_dup.urdf: models/fourbar.urdf with loop_B declared twice had exited
    0 with "1 actuators for -1 degrees of freedom"; now exit 2, one line, the file and both
    loops named."""
    text = FOURBAR.read_text()
    start = text.index("<loop_constraint")
    block = text[start:text.index("</loop_constraint>") + len("</loop_constraint>")]
    path = mutated(tmp_path, FOURBAR, "</robot>",
                   block.replace('name="loop_B"', 'name="loop_B2"') + "</robot>")
    code = main(["statics", "--urdf", str(path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert str(path) in err[0] and '<loop_constraint name="loop_B2">' in err[0]
    assert 'not independent of those of <loop_constraint name="loop_B">' in err[0]


@pytest.mark.parametrize("limit, range_text", [
    ('<limit effort="10" velocity="100"/>',
     "the range is [0, 0] (lower and upper not given: URDF's default is 0)"),
    ('<limit lower="0.5" upper="0.5" effort="10" velocity="100"/>', "the range is [0.5, 0.5]:"),
])
def test_a_limit_range_that_locks_the_joint_is_a_warning(tmp_path, limit, range_text):
    """The audit: a crank's <limit effort velocity> without lower and upper loaded without a
    word, although URDF's defaults make its range [0, 0]; only a later `switch` refused the
    start, without naming the file. Valid URDF, so a warning naming the joint and the line."""
    text = FOURBAR.read_text()
    old = '<limit lower="-1e3" upper="1e3" effort="10" velocity="100"/>'
    path = tmp_path / "locked.urdf"
    path.write_text(text.replace(old, limit, 1))
    with pytest.warns(specs.ModelWarning) as caught:
        Mechanism.from_file(path)
    messages = [str(w.message) for w in caught if "cannot move" in str(w.message)]
    assert len(messages) == 1
    assert f'{path}, line ' in messages[0] and '<joint name="crank"> <limit>: ' in messages[0]
    assert range_text in messages[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error", specs.ModelWarning)
        Mechanism.from_file(FOURBAR)  # [-1e3, 1e3]: no warning

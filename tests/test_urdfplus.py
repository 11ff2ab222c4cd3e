"""read_urdfplus: bad input refused with a ModelError naming the file, the element and the value;
the real URDF+ examples parsed unchanged."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from fivebar_pin.errors import ModelError
from fivebar_pin.formats import LoopType
from fivebar_pin.mechanism import IgnoredElementWarning, Mechanism
from fivebar_pin.urdfplus import read_urdfplus


def model_error(path) -> str:
    with pytest.raises(ModelError) as info:
        read_urdfplus(path)
    return str(info.value)


def test_valid_template_parses(fourbar_file):
    """The template the bad-input tests start from is itself valid (so each error is the one
    the test introduced)."""
    spec = read_urdfplus(fourbar_file())
    assert spec.robot_name == "small_fourbar"
    assert [j.name for j in spec.joints] == ["j1", "j2", "j3"]
    assert spec.transmission_joints == ("j1",)
    (loop,) = spec.loops
    assert (loop.name, loop.parent_link, loop.child_link) == ("loop", "link2", "link3")
    assert loop.parent_origin == (0.2, 0.2, 0.0) and loop.child_origin == (0.0, 0.2, 0.0)
    tree = ET.fromstring(spec.tree_xml)
    assert tree.find("loop_constraint") is None  # the extras are not handed to Pinocchio
    assert {j.get("type") for j in tree.findall("joint")} == {"revolute"}  # continuous -> revolute


def test_not_xml(tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text("this is <not xml\n")
    msg = model_error(path)
    assert str(path) in msg and "not valid XML" in msg and "line 1" in msg


def test_missing_file(tmp_path):
    path = tmp_path / "nowhere.urdf"
    msg = model_error(path)
    assert str(path) in msg and "no such file" in msg


def test_loop_constraint_names_unknown_link(fourbar_file):
    path = fourbar_file(loop_child="ghost_link")
    msg = model_error(path)
    assert str(path) in msg
    assert '<loop_constraint name="loop">' in msg
    assert '<child link="ghost_link"/>' in msg and "unknown link" in msg


@pytest.mark.parametrize("kind", ["floating", "planar"])
def test_unsupported_joint_type(fourbar_file, kind):
    path = fourbar_file(j3_type=kind)
    msg = model_error(path)
    assert str(path) in msg and '<joint name="j3">' in msg and f'type="{kind}"' in msg
    with pytest.raises(ModelError, match="not supported"):  # and through the Mechanism loader
        Mechanism.from_urdf(path)


def test_closing_joint(fourbar_file):
    """A <joint> whose child already has a parent (Pinocchio would silently corrupt the model)."""
    closing = ('<joint name="j_close" type="revolute"><parent link="link3"/><child link="link2"/>'
               '<origin xyz="0 0.2 0"/><axis xyz="0 0 1"/>'
               '<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>')
    path = fourbar_file(extra=closing)
    msg = model_error(path)
    assert str(path) in msg and '<joint name="j_close">' in msg
    assert 'child link "link2"' in msg and 'joint "j2"' in msg and "loop_constraint" in msg


def test_transmission_names_unknown_joint(fourbar_file):
    path = fourbar_file(transmission='<transmission name="t9"><joint name="j9"/></transmission>')
    msg = model_error(path)
    assert str(path) in msg and '<transmission name="t9">' in msg and '"j9"' in msg


def test_continuous_joint_with_effort_limit_stays_unbounded(fourbar_file):
    path = fourbar_file(name="limited.urdf")
    head = '<joint name="j1" type="continuous"><parent link="base"/><child link="link1"/>'
    text = path.read_text()
    assert head in text
    path.write_text(text.replace(head, head + '<limit effort="3" velocity="4"/>'))
    model = Mechanism.from_urdf(path).model
    idx = model.joints[model.getJointId("j1")].idx_q
    assert model.effortLimit[idx] == 3.0  # the given effort is kept ...
    # ... but the position must stay unbounded, as for a continuous joint without <limit>
    assert model.lowerPositionLimit[idx] <= -1e9 and model.upperPositionLimit[idx] >= 1e9


def test_real_urdfplus_files_parse(urdfplus_dir):
    """The URDF+ examples of Chignoli et al., unchanged: independent flags ("fasle" read as
    false), one loop each, no transmission."""
    four = read_urdfplus(urdfplus_dir / "four_bar.urdf")
    assert [(j.name, j.type, j.independent) for j in four.joints] == [
        ("joint1", "continuous", True), ("joint2", "continuous", False),
        ("joint3", "continuous", False)]
    assert [(lc.parent_link, lc.child_link) for lc in four.loops] == [("link3", "link2")]
    assert four.transmission_joints == ()
    leg = read_urdfplus(urdfplus_dir / "planar_leg_linkage.urdf")
    assert len(leg.joints) == 4 and len(leg.loops) == 1
    assert leg.loops[0].parent_origin == (0.031, 0.0, 0.0)
    assert leg.loops[0].child_origin == (0.096, 0.0, 0.0)


@pytest.mark.parametrize("name", ["fivebar", "fourbar", "fivebar_wide", "rssr"])
def test_tree_is_plain_urdf_for_an_independent_parser(name):
    """yourdfpy, an independent URDF parser, reads the tree handed to Pinocchio (URDF+
    extras removed) as valid URDF with the same links, joints, joint types and parents."""
    import io

    import yourdfpy

    from fivebar_pin.examples import MODELS_DIR
    from fivebar_pin.urdfplus import read_urdfplus

    spec = read_urdfplus(MODELS_DIR / f"{name}.urdf")
    urdf = yourdfpy.URDF.load(io.BytesIO(spec.tree_xml.encode()), build_scene_graph=False,
                              load_meshes=False)
    assert urdf.validate()
    assert set(urdf.link_map) == set(spec.links)
    theirs = {j.name: (j.type, j.parent, j.child) for j in urdf.robot.joints}
    ours = {j.name: ("revolute" if j.type == "continuous" else j.type, j.parent, j.child)
            for j in spec.joints}
    assert theirs == ours


# ---------------------------------------------------------------------- the published syntax
PUBLISHED_LOOP = ('<loop name="loop" type="{kind}"><predecessor link="link2">'
                  '<origin xyz="0.2 0.2 0"/></predecessor><successor link="link3">'
                  '<origin xyz="0 0.2 0"/></successor><axis xyz="0 0 1"/></loop>')


def line_of(path, needle: str) -> int:
    text = path.read_text()
    return text[:text.index(needle)].count("\n") + 1


def published_fourbar(fourbar_file, extra: str = "", kind: str = "revolute", **changes):
    """The conftest four-bar with its <loop_constraint> replaced by a URDF+ <loop>."""
    path = fourbar_file(extra=extra + PUBLISHED_LOOP.format(kind=kind), **changes)
    text = path.read_text()
    start, end = text.index("<loop_constraint"), text.index("</loop_constraint>")
    path.write_text(text[:start] + text[end + len("</loop_constraint>"):])
    return path


def test_published_loop_is_read(fourbar_file):
    spec = read_urdfplus(published_fourbar(fourbar_file))
    (loop,) = spec.loops
    assert (loop.name, loop.type, loop.element) == ("loop", LoopType.REVOLUTE, "loop")
    assert (loop.predecessor_link, loop.successor_link) == ("link2", "link3")
    assert loop.predecessor_xyz == (0.2, 0.2, 0.0) and loop.successor_xyz == (0.0, 0.2, 0.0)
    assert loop.axis == (0.0, 0.0, 1.0)
    tree = ET.fromstring(spec.tree_xml)
    assert tree.find("loop") is None and tree.find("loop_constraint") is None


@pytest.mark.parametrize("kind,expected", [("revolute", LoopType.REVOLUTE),
                                           ("continuous", LoopType.REVOLUTE),
                                           ("prismatic", LoopType.PRISMATIC),
                                           ("fixed", LoopType.FIXED)])
def test_loop_types(fourbar_file, kind, expected):
    assert read_urdfplus(published_fourbar(fourbar_file, kind=kind)).loops[0].type is expected


@pytest.mark.parametrize("kind", ["helical", "planar", "screw", ""])
def test_unknown_loop_type_is_refused_with_its_line(fourbar_file, kind):
    """A loop joint type we do not model stops the load (never loaded without the loop)."""
    path = published_fourbar(fourbar_file, kind=kind)
    msg = model_error(path)
    line = line_of(path, '<loop name="loop"')
    assert f"{path}, line {line}: <loop name=\"loop\">" in msg
    assert f"type={kind!r} is not supported" in msg
    with pytest.raises(ModelError, match="not supported"):
        Mechanism.from_urdf(path)


def test_mimic_is_refused_naming_the_joint_and_line(fourbar_file):
    path = fourbar_file()
    text = path.read_text()
    head = '<joint name="j2" type="continuous"><parent link="link1"/><child link="link2"/>'
    path.write_text(text.replace(head, head + '\n    <mimic joint="j1" multiplier="2"/>'))
    msg = model_error(path)
    assert f"{path}, line {line_of(path, '<mimic')}: <mimic>" in msg
    assert '<joint name="j2">' in msg and "mimic joints are not supported" in msg


@pytest.mark.parametrize("extra,element,what", [
    ('<coupling name="belt" type="belt"><predecessor link="link1"/><successor link="link3"/>'
     '<ratio value="2"/></coupling>', '<coupling name="belt">', "type='belt' is not supported"),
    ('<drake:joint name="dj" type="planar"><drake:parent link="base"/></drake:joint>',
     '<drake:joint name="dj">', "Drake extension <drake:joint> is not supported"),
    ('<drake:linear_bushing_rpy><drake:bushing_frameA name="f"/></drake:linear_bushing_rpy>',
     "<drake:linear_bushing_rpy>", "Drake extension <drake:linear_bushing_rpy> is not supported"),
    ('<gazebo><joint name="close" type="revolute"><parent>link2</parent><child>link3</child>'
     '</joint></gazebo>', '<joint name="close">', "a joint declared inside <gazebo>"),
    ('<gazebo><plugin name="m" filename="libmimic.so"><mimic_joint>j3</mimic_joint></plugin>'
     '</gazebo>', "<mimic_joint>", "<mimic_joint> inside <plugin> is not understood"),
    ('<loop_joint name="lj"/>', '<loop_joint name="lj">',
     "<loop_joint> under <robot> is not understood"),
    ('<link name="extra"><constraint name="c"/></link>', '<constraint name="c">',
     "<constraint> inside <link> is not understood"),
    ('<xacro:include filename="more.xacro"/>', "<xacro:include>", "an unexpanded xacro element"),
])
def test_unknown_closures_are_refused_with_their_line(fourbar_file, extra, element, what):
    """Anything that may describe a closure and is not understood stops the load, with the
    file, the line, the element (and its name) in the message."""
    path = fourbar_file(extra=extra)
    msg = model_error(path)
    assert msg.startswith(f"{path}, line {line_of(path, extra)}: {element}: ")
    assert what in msg


def test_ignore_drops_named_tags_knowingly(fourbar_file):
    path = fourbar_file(extra='<drake:collision_filter_group name="g"/>')
    with pytest.raises(ModelError, match="drake:collision_filter_group"):
        read_urdfplus(path)
    spec = read_urdfplus(path, ignore=("drake:collision_filter_group",))
    assert [(i.tag, i.name) for i in spec.ignored] == [("drake:collision_filter_group", "g")]
    assert spec.ignored[0].line == line_of(path, "<drake:collision_filter_group")
    with pytest.warns(IgnoredElementWarning, match='<drake:collision_filter_group name="g">'):
        assert Mechanism.from_urdf(path, ignore=["drake:collision_filter_group"]).n_constraints == 2
    # "drake:name" matches Drake's element under any prefix bound to Drake's namespace
    other = fourbar_file(name="d.urdf", extra='<d:collision_filter_group name="g"/>')
    other.write_text(other.read_text().replace(
        '<robot name="small_fourbar">', '<robot name="small_fourbar" xmlns:d="http://drake.mit.edu">'))
    assert "Drake extension <d:collision_filter_group>" in model_error(other)
    assert len(read_urdfplus(other, ignore=["drake:collision_filter_group"]).ignored) == 1


@pytest.mark.parametrize("change,what", [
    ('<predecessor link="link2">', "2 <predecessor> elements; exactly one is allowed"),
    ('<limit effort="1"/><predecessor link="link2">', "<limit> (line"),
])
def test_loop_children_are_checked(fourbar_file, change, what):
    path = published_fourbar(fourbar_file)
    text = path.read_text()
    path.write_text(text.replace('<predecessor link="link2">', change + '<origin/></predecessor>'
                                 '<predecessor link="link2">', 1) if "2 <" in what else
                    text.replace('<predecessor link="link2">', change, 1))
    assert what in model_error(path)


def test_missing_successor(fourbar_file):
    path = published_fourbar(fourbar_file)
    text = path.read_text()
    start, end = text.index("<successor"), text.index("</successor>") + len("</successor>")
    path.write_text(text[:start] + text[end:])
    msg = model_error(path)
    assert '<loop name="loop">' in msg and 'missing <successor link="..."/>' in msg


def test_closure_names_are_unique(fourbar_file):
    path = fourbar_file(extra=PUBLISHED_LOOP.format(kind="revolute"))
    msg = model_error(path)
    assert 'a second closure named "loop"' in msg


@pytest.mark.parametrize("value,expected", [("true", True), ("True", True), ("FALSE", False),
                                            ("fasle", False), (" false ", False)])
def test_independent_values(fourbar_file, value, expected):
    path = fourbar_file()
    path.write_text(path.read_text().replace('<joint name="j3" type="continuous"',
                                             f'<joint name="j3" type="continuous" '
                                             f'independent="{value}"'))
    assert read_urdfplus(path).joints[2].independent is expected


@pytest.mark.parametrize("value", ["yes", "1", "", "treu"])
def test_independent_value_neither_true_nor_false(fourbar_file, value):
    path = fourbar_file()
    path.write_text(path.read_text().replace('<joint name="j2" type="continuous"',
                                             f'<joint name="j2" type="continuous" '
                                             f'independent="{value}"'))
    msg = model_error(path)
    assert str(path) in msg and '<joint name="j2">' in msg
    assert f"independent={value!r} is neither true nor false" in msg


def test_independent_flags_are_the_default_actuators(fourbar_file):
    """Without <transmission>: the flagged joints; a joint without the flag counts as
    independent (the reference parser's default) once any joint is flagged."""
    path = fourbar_file(transmission="")
    text = path.read_text()
    path.write_text(text.replace('<joint name="j2" type="continuous"',
                                 '<joint name="j2" type="continuous" independent="false"')
                    .replace('<joint name="j3" type="continuous"',
                             '<joint name="j3" type="continuous" independent="false"'))
    assert read_urdfplus(path).independent_joints == ("j1",)
    assert Mechanism.from_urdf(path).actuated_joints == ("j1",)
    # a <transmission> still comes first
    with_t = fourbar_file(name="t.urdf")
    with_t.write_text(with_t.read_text().replace('<joint name="j3" type="continuous"',
                                                 '<joint name="j3" type="continuous" '
                                                 'independent="true"'))
    assert Mechanism.from_urdf(with_t).actuated_joints == ("j1",)


# ---------------------------------------------------------------------- physical data
def _set_link1_inertial(path, mass="1", inertia='ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" '
                        'izz="0.01"'):
    text = path.read_text()
    old = ('<link name="link1"><inertial><origin xyz="0.05 0 0"/><mass value="1"/>\n    '
           '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>')
    assert old in text
    path.write_text(text.replace(old, f'<link name="link1"><inertial><origin xyz="0.05 0 0"/>'
                                      f'<mass value="{mass}"/><inertia {inertia}/></inertial></link>'))
    return path


@pytest.mark.parametrize("mass", ["-1", "nan", "0", "inf", "heavy"])
def test_mass_must_be_finite_and_positive(fourbar_file, mass):
    path = _set_link1_inertial(fourbar_file(), mass=mass)
    msg = model_error(path)
    assert str(path) in msg and '<link name="link1">' in msg and f"value={mass!r}" in msg
    line = line_of(path, '<link name="link1">')
    assert f"line {line}" in msg


@pytest.mark.parametrize("inertia,what", [
    ('ixx="nan" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"', "ixx='nan' is not a finite"),
    ('ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0"', "missing izz"),
    ('ixx="-0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"', "not positive semi-definite"),
    ('ixx="0.01" ixy="0.02" ixz="0" iyy="0.01" iyz="0" izz="0.01"', "not positive semi-definite"),
])
def test_inertia_must_be_physical(fourbar_file, inertia, what):
    path = _set_link1_inertial(fourbar_file(), inertia=inertia)
    msg = model_error(path)
    assert '<link name="link1">' in msg and what in msg


def test_triangle_inequality(fourbar_file):
    """Principal moments (0.01, 0.01, 0.03): 0.01 + 0.01 < 0.03 by far more than 1e-9
    relative. Listed as an issue, refused with strict_inertia; (0.01, 0.01, 0.02) obeys it
    exactly and passes; a planar mechanism loads the violation without a warning."""
    bad = 'ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.03"'
    path = _set_link1_inertial(fourbar_file(), inertia=bad)
    (issue,) = read_urdfplus(path).inertia_issues
    assert issue.link == "link1" and issue.moments == pytest.approx((0.01, 0.01, 0.03))
    with pytest.raises(ModelError, match="violate the triangle inequality"):
        read_urdfplus(path, strict_inertia=True)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Mechanism.from_urdf(path)  # planar: only izz acts, no warning
    edge = _set_link1_inertial(fourbar_file(name="edge.urdf"),
                               inertia='ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.02"')
    assert read_urdfplus(edge, strict_inertia=True).inertia_issues == ()


def test_massless_link_without_inertial_is_fine(fourbar_file):
    assert read_urdfplus(fourbar_file()).links[0] == "base"  # base has no <inertial>


@pytest.mark.parametrize("old,new,what", [
    ('<origin xyz="0.1 0 0"/><axis xyz="0 0 1"/></joint>',
     '<origin xyz="0.1 nan 0"/><axis xyz="0 0 1"/></joint>', "xyz='0.1 nan 0'"),
    ('<origin xyz="0.1 0 0"/><axis xyz="0 0 1"/></joint>',
     '<origin xyz="0.1 0 0" rpy="0 0"/><axis xyz="0 0 1"/></joint>', "is not three numbers"),
    ('<origin xyz="0.1 0 0"/><axis xyz="0 0 1"/></joint>',
     '<origin xyz="0.1 0 0"/><axis xyz="0 0 0"/></joint>', "is not a direction"),
    ('<origin xyz="0.1 0 0"/><axis xyz="0 0 1"/></joint>',
     '<origin xyz="1e300 0 0"/><axis xyz="0 0 1"/></joint>', "magnitude"),
])
def test_joint_numbers_are_finite(fourbar_file, old, new, what):
    path = fourbar_file()
    path.write_text(path.read_text().replace(old, new, 1))
    msg = model_error(path)
    assert '<joint name="j2">' in msg and what in msg


def test_disconnected_cycle(fourbar_file):
    cycle = ('<link name="a"/><link name="b"/>'
             '<joint name="ab" type="fixed"><parent link="a"/><child link="b"/></joint>'
             '<joint name="ba" type="fixed"><parent link="b"/><child link="a"/></joint>')
    msg = model_error(fourbar_file(extra=cycle))
    assert "not connected to the root" in msg and "a, b" in msg


@pytest.mark.parametrize("declaration,prefix", [
    ('xmlns:drake="http://drake.mit.edu"', "drake"),
    ("", "drake"),  # undeclared prefix, as Drake's own files often have it
    ('xmlns:d="http://drake.mit.edu"', "d"),
])
def test_drake_ball_constraint(fourbar_file, declaration, prefix):
    """<drake:ball_constraint> is the same point loop as the template's <loop_constraint>."""
    ball = (f'<{prefix}:ball_constraint><{prefix}:ball_constraint_body_A name="link2"/>'
            f'<{prefix}:ball_constraint_p_AP value="0.2 0.2 0"/>'
            f'<{prefix}:ball_constraint_body_B name="link3"/>'
            f'<{prefix}:ball_constraint_p_BQ value="0 0.2 0"/></{prefix}:ball_constraint>')
    path = fourbar_file(extra=ball)
    text = path.read_text()
    start, end = text.index("<loop_constraint"), text.index("</loop_constraint>") + 18
    text = text[:start] + text[end:]
    path.write_text(text.replace('<robot name="small_fourbar">',
                                 f'<robot name="small_fourbar" {declaration}>'))
    (loop,) = read_urdfplus(path).loops
    assert (loop.type, loop.predecessor_link, loop.successor_link) == (LoopType.POINT, "link2",
                                                                       "link3")
    assert loop.predecessor_xyz == (0.2, 0.2, 0.0) and loop.successor_xyz == (0.0, 0.2, 0.0)
    assert loop.name == "ball_constraint_1" and loop.element == f"{prefix}:ball_constraint"
    plain = Mechanism.from_urdf(fourbar_file(name="plain.urdf"))
    mech = Mechanism.from_urdf(path)
    q = np.array([0.3, -0.2, 0.4])
    np.testing.assert_array_equal(mech.closure_residual(q), plain.closure_residual(q))


def test_drake_ball_constraint_checks(fourbar_file):
    ball = ('<drake:ball_constraint><drake:ball_constraint_body_A name="link2"/>'
            '<drake:ball_constraint_p_AP value="0.2 0.2"/>'
            '<drake:ball_constraint_body_B name="link3"/>'
            '<drake:ball_constraint_p_BQ value="0 0.2 0"/></drake:ball_constraint>')
    assert "is not three numbers" in model_error(fourbar_file(extra=ball))
    assert "missing <drake:ball_constraint_p_BQ>" in model_error(fourbar_file(
        name="b.urdf", extra=ball.replace('<drake:ball_constraint_p_BQ value="0 0.2 0"/>', "")))
    assert 'unknown link "ghost"' in model_error(fourbar_file(
        name="c.urdf", extra=ball.replace('name="link3"', 'name="ghost"')
        .replace('value="0.2 0.2"', 'value="0.2 0.2 0"')))


def test_drake_ball_constraint_out_of_the_plane_is_refused(fourbar_file):
    """A point loop of a planar mechanism keeps its 2 in-plane rows; a gap along the normal
    (here 0.05 m) is a wrong file, refused at tolerance 1e-6 m as a <loop_constraint> gap."""
    ball = ('<drake:ball_constraint><drake:ball_constraint_body_A name="link2"/>'
            '<drake:ball_constraint_p_AP value="0.2 0.2 0"/>'
            '<drake:ball_constraint_body_B name="link3"/>'
            '<drake:ball_constraint_p_BQ value="0 0.2 0.05"/></drake:ball_constraint>')
    path = fourbar_file(extra=ball)
    text = path.read_text()
    start, end = text.index("<loop_constraint"), text.index("</loop_constraint>") + 18
    path.write_text(text[:start] + text[end:])
    with pytest.raises(ModelError) as info:
        Mechanism.from_urdf(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}, line {line_of(path, '<drake:ball_constraint>')}: "
                          '<drake:ball_constraint name="ball_constraint_1">: its two points are '
                          "0.05 m apart along the normal of this planar mechanism"), msg

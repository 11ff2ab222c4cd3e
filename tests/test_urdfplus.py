"""read_urdfplus: bad input refused with a ModelError naming the file, the element and the value;
the real URDF+ examples parsed unchanged."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from fivebar_pin.errors import ModelError
from fivebar_pin.mechanism import Mechanism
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

"""The paper's five-bar is recognised by its geometry, not by its joint names.

models/fivebar_wide.urdf has the paper's joint names (A0, C, B0, D) and actuators (A0, B0)
but other link lengths: it must go through GenericModes and the generic statics report,
while models/fivebar.urdf keeps FiveBarModes and the paper's example table unchanged.
Units: positions [m] in the world frame (x right, y up), angles [rad], torques [N m],
energies [J].
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from fivebar_pin import cli
from fivebar_pin import examples as ex
from fivebar_pin.errors import ProblemError
from fivebar_pin.mechanism import Mechanism
from fivebar_pin.modes import GenericModes, mode_kinematics
from fivebar_pin.modes.fivebar import FiveBarModes
from fivebar_pin.statics import has_examples

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "models" / "fivebar.urdf"
WIDE = REPO / "models" / "fivebar_wide.urdf"

# `fivebar-pin statics --urdf models/fivebar.urdf --json`, recorded before the change
# (joint-name identity): the paper's example table must not move.
PAPER_STATICS_BEFORE = {
    "q_I": {"tau_Nm": [-0.45339206671124904, 0.13467185469866055],
            "joule_power_W": 0.22370087460467486, "energy_J": -0.714813622464476,
            "end_effector_m": [0.0319, -0.11750000000000001],
            "input_mode": -1, "output_mode": [1, -1]},
    "example1_q_F": {"q_paper": [-3.2515168306889417, 1.5073762560764346,
                                 -0.7850853946763221, -1.462737681412635],
                     "q": [-3.2515168306889417, 2.46643143601262, 1.5073762560764346,
                           -2.9701139374890695],
                     "tau_Nm": [0.20412753251720225, 0.0356025970590389],
                     "joule_power_W": 0.04293559444890974, "energy_J": -0.6649499078819961,
                     "end_effector_m": [0.03237435343177854, -0.11758183839103582],
                     "input_mode": -1, "output_mode": [-1, 1]},
}
W_IF_BEFORE = {"example1": 0.049863714582479846, "example2": 1.2352767080289917}


def _frame_xy(path: Path, frame: str, q) -> np.ndarray:
    """World (x, y) [m] of ``frame`` at Pinocchio q, from pinocchio directly."""
    model = pin.buildModelFromUrdf(str(path))
    data = model.createData()
    pin.framesForwardKinematics(model, data, np.asarray(q, float))
    return data.oMf[model.getFrameId(frame)].translation[:2].copy()


def _joint_xy(path: Path, q) -> dict[str, np.ndarray]:
    model = pin.buildModelFromUrdf(str(path))
    data = model.createData()
    pin.forwardKinematics(model, data, np.asarray(q, float))
    return {model.names[j]: data.oMi[j].translation[:2].copy() for j in range(1, model.njoints)}


def _cross(a, b) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _run(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _edited(tmp_path: Path, old: str, new: str, name: str) -> Path:
    text = PAPER.read_text()
    assert text.count(old) == 1, old
    path = tmp_path / name
    path.write_text(text.replace(old, new))
    return path


# --------------------------------------------------------------------------- identity
def test_paper_model_is_recognised():
    mech = Mechanism.from_urdf(PAPER)
    assert ex.has_paper_fivebar_joint_names(mech)
    assert ex.paper_fivebar_kinematic_differences(mech) == []
    assert ex.is_paper_fivebar(mech)
    assert ex.has_paper_dynamics(mech)  # masses, gravity (0, -9.81, 0), actuators A0, B0
    assert set(ex.paper_output_frames(mech)) == {"payload_P", "link_payload"}
    assert isinstance(mode_kinematics(mech), FiveBarModes)
    assert has_examples(mech)


def test_wide_model_has_the_names_but_is_not_the_paper():
    mech = Mechanism.from_urdf(WIDE)
    assert ex.has_paper_fivebar_joint_names(mech)  # same names, same actuators
    assert tuple(mech.actuated_joints) == ("A0", "B0")
    diffs = ex.paper_fivebar_kinematic_differences(mech)
    assert not ex.is_paper_fivebar(mech)
    assert any(d.startswith("joint C: placement") for d in diffs)
    assert any(d.startswith("joint B0: placement") for d in diffs)
    assert not ex.has_paper_dynamics(mech)
    assert isinstance(mode_kinematics(mech), GenericModes)
    assert not has_examples(mech)
    with pytest.raises(ProblemError, match="paper's five-bar"):
        ex.example_configurations(mech)
    with pytest.raises(ProblemError, match="paper's five-bar"):
        ex.fivebar_statics_report(mech)


def test_tolerance_on_a_joint_placement(tmp_path):
    """C's placement moved by 1e-6 m: another mechanism; by 1e-15 m (below the 1.2e-10 m
    tolerance): still the paper's."""
    far = _edited(tmp_path, 'xyz="-0.0471 -0.0156 0"', 'xyz="-0.047101 -0.0156 0"', "far.urdf")
    near = _edited(tmp_path, 'xyz="-0.0471 -0.0156 0"', 'xyz="-0.047100000000001 -0.0156 0"',
                   "near.urdf")
    assert ex.PAPER_IDENTITY_RTOL * ex.PAPER_LENGTH_SCALE_M == pytest.approx(1.2186e-10,
                                                                             rel=1e-3)
    m_far = Mechanism.from_urdf(far)
    assert not ex.is_paper_fivebar(m_far)
    assert isinstance(mode_kinematics(m_far), GenericModes)
    assert ex.is_paper_fivebar(Mechanism.from_urdf(near))


def test_output_point_is_part_of_the_geometry(tmp_path):
    """The payload frame moved 1 cm: the closed forms' P would be off, so not the paper's."""
    path = _edited(tmp_path, 'xyz="0.079 -0.1019 0"', 'xyz="0.089 -0.1019 0"', "p.urdf")
    mech = Mechanism.from_urdf(path)
    assert ex.paper_output_frames(mech) == []
    assert not ex.is_paper_fivebar(mech)
    assert isinstance(mode_kinematics(mech), GenericModes)


def test_gravity_masses_and_actuators_are_not_kinematic_identity(tmp_path):
    """Gravity and masses change has_paper_dynamics only; FiveBarModes still applies (its
    formulas are kinematic). Actuated at C, D the closed forms' inputs (phi, psi) are not
    the actuators: GenericModes, though the geometry is the paper's."""
    no_g = Mechanism.from_urdf(PAPER, gravity=(0.0, 0.0, 0.0))
    assert ex.is_paper_fivebar(no_g) and isinstance(mode_kinematics(no_g), FiveBarModes)
    assert ex.paper_fivebar_dynamics_differences(no_g) == [
        "gravity [0.0, 0.0, 0.0] m/s^2, the paper's [0.0, -9.81, 0.0]"]
    heavy = Mechanism.from_urdf(_edited(tmp_path, '<mass value="0.5"/>',
                                        '<mass value="0.6"/>', "heavy.urdf"))
    assert ex.is_paper_fivebar(heavy) and isinstance(mode_kinematics(heavy), FiveBarModes)
    diffs = ex.paper_fivebar_dynamics_differences(heavy)
    assert diffs and diffs[0].startswith("body of C: mass [kg] 0.8")
    report = ex.fivebar_statics_report(heavy)
    assert report["paper_dynamics_match"] is False
    other = Mechanism.from_urdf(PAPER, actuated=["C", "D"])
    assert ex.is_paper_fivebar(other)
    assert isinstance(mode_kinematics(other), GenericModes)


# --------------------------------------------------------------------------- statics
def test_statics_of_wide_reports_pinocchios_end_effector(capsys):
    code, out, err = _run(capsys, "statics", "--urdf", str(WIDE), "--json")
    assert code == 0, err
    report = json.loads(out)
    assert "q_I" not in report and "W_IF_J" not in report  # not the paper's example table
    assert report["mechanism"] == "fivebar_wide"
    assert report["output_frame"] == "link_payload"
    p = _frame_xy(WIDE, "link_payload", report["q"])
    np.testing.assert_allclose(p, [0.03, 0.1406963165881836], atol=1e-12)
    np.testing.assert_allclose(report["task_coordinates"], p, atol=1e-12)
    assert np.linalg.norm(p - [0.0319, -0.1175]) > 0.25  # the paper's P is elsewhere
    assert report["closure_residual"] < 1e-12
    np.testing.assert_allclose(report["tau"], [-0.08775024364595754, 0.08775024364595757],
                               rtol=1e-9)
    code, out, err = _run(capsys, "statics", "--urdf", str(WIDE))
    assert code == 0, err
    assert "link_payload at [0.03, 0.1407]" in out and "W_IF" not in out


def test_wide_mode_labels_come_from_generic_modes():
    mech = Mechanism.from_urdf(WIDE)
    mk = mode_kinematics(mech)
    gen = GenericModes(mech)
    assert type(mk) is GenericModes
    assert [leg.name for leg in mk.legs] == ["leg1", "leg2"]
    assert set(mk.crossing_measures()) == {"output_leg1", "output_leg2", "input_assembly"}
    q_goal = np.array([-1.70685, 2.9385942783614785, 1.70685, -2.938594278361479])
    for q in (mech.reference_configuration(), q_goal):
        assert mk.labels(q) == gen.labels(q)
        np.testing.assert_allclose(mk.leg_measures(q), gen.leg_measures(q), rtol=1e-12)
        # the leg signs are the dyad cross products of Pinocchio's joint positions
        j = _joint_xy(WIDE, q)
        p = _frame_xy(WIDE, "link_payload", q)
        signs = (np.sign(_cross(j["C"] - j["A0"], p - j["C"])),
                 np.sign(_cross(j["D"] - j["B0"], p - j["D"])))
        assert tuple(mk.labels(q).working) == signs
    assert mk.labels(mech.reference_configuration()).working == (-1, 1)
    assert mk.labels(q_goal).working == (1, -1)


def test_wide_point_goal_is_reachable():
    """P = (0.03, 0.15) m: refused before as "out of the five-bar's workspace" (the paper's
    workspace); the wide model's own inverse kinematics reaches it."""
    mech = Mechanism.from_urdf(WIDE)
    mk = mode_kinematics(mech)
    q = mk.inverse_kinematics(np.array([0.03, 0.15]), working=(-1, 1),
                              q_ref=mech.reference_configuration())
    assert np.max(np.abs(mech.closure_residual(q))) < 1e-9
    np.testing.assert_allclose(_frame_xy(WIDE, "link_payload", q), [0.03, 0.15], atol=1e-9)
    assert mk.labels(q).working == (-1, 1)


def test_paper_statics_unchanged(capsys):
    code, out, err = _run(capsys, "statics", "--urdf", str(PAPER), "--json")
    assert code == 0, err
    report = json.loads(out)
    for key, want in PAPER_STATICS_BEFORE.items():
        for field, value in want.items():
            if isinstance(value, list) and isinstance(value[0], float):
                np.testing.assert_allclose(report[key][field], value, rtol=1e-9, atol=1e-15,
                                           err_msg=f"{key}.{field}")
            elif isinstance(value, float):
                assert report[key][field] == pytest.approx(value, rel=1e-9), f"{key}.{field}"
            else:
                assert report[key][field] == value, f"{key}.{field}"
    for k, v in W_IF_BEFORE.items():
        assert report["W_IF_J"][k] == pytest.approx(v, rel=1e-9)
    assert report["paper_dynamics_match"] is True
    assert report["paper_dynamics_differences"] == []
    # the paper's closed-form P at q_I is Pinocchio's link_payload of models/fivebar.urdf
    np.testing.assert_allclose(_frame_xy(PAPER, "link_payload", report["q_I"]["q"]),
                               report["q_I"]["end_effector_m"], atol=1e-12)
    np.testing.assert_allclose(_frame_xy(PAPER, "link_payload", report["example1_q_F"]["q"]),
                               report["example1_q_F"]["end_effector_m"], atol=1e-12)
    code, out, err = _run(capsys, "statics", "--urdf", str(PAPER))
    assert code == 0, err
    assert "W_IF: example 1 0.0499 J (paper 0.062), example 2 1.2353 J (paper 1.24)" in out


def test_paper_example1_targets_unchanged():
    mech = Mechanism.from_urdf(PAPER)
    mk = mode_kinematics(mech)
    q_start, q_goal, labels = mk.example(1)
    np.testing.assert_allclose(q_start, 0.0, atol=0)
    np.testing.assert_allclose(q_goal, PAPER_STATICS_BEFORE["example1_q_F"]["q"], rtol=1e-9)
    assert labels["q_F_paper_given"] == [-3.25, 1.509, -0.789, -1.468]
    assert labels["q_F_projection_distance_rad"] == pytest.approx(0.006924843061277699,
                                                                  rel=1e-9)


# --------------------------------------------------------------------------- switches
def test_wide_switch_to_point(capsys, tmp_path):
    """--to-point 0.03 0.15 on the wide model solves (was refused as outside the paper's
    workspace, exit 2), its goal puts Pinocchio's link_payload there. N = 20 (N = 10 solves
    too but exits 1: its projection jump reaches the bound). About 5 s."""
    code, out, err = _run(capsys, "switch", "--urdf", str(WIDE), "--to-point", "0.03", "0.15",
                          "--N", "20", "--json", "--quiet", "--out", str(tmp_path / "pt"))
    assert code == 0, err
    res = json.loads(out)
    assert res["status"] == "Solve_Succeeded"
    q_goal = np.array(res["x_goal"][:4])
    np.testing.assert_allclose(_frame_xy(WIDE, "link_payload", q_goal), [0.03, 0.15],
                               atol=1e-9)
    assert res["labels"]["goal_modes"]["legs"] == ["leg1", "leg2"]


@pytest.mark.slow
def test_wide_switch_to_actuated_crossings(capsys, tmp_path):
    """The auditor's switch: crossings are the wide model's (GenericModes, ~1.21, 1.21,
    1.30 s), not the paper's closed forms (output_A0CP at 0.388 s before the fix)."""
    code, out, err = _run(capsys, "switch", "--urdf", str(WIDE), "--to-actuated", "-1.70685",
                          "1.70685", "--branch", "-1.70685", "2.93860", "1.70685", "-2.93860",
                          "--N", "30", "--json", "--quiet", "--out", str(tmp_path / "sw"))
    assert code == 0, err
    res = json.loads(out)
    assert res["status"] == "Solve_Succeeded"
    cross = res["crossings_s"]
    assert set(cross) == {"output_leg1", "output_leg2", "input_assembly"}
    assert cross["output_leg1"] == pytest.approx([1.209], abs=0.02)
    assert cross["output_leg2"] == pytest.approx([1.209], abs=0.02)
    assert cross["input_assembly"] == pytest.approx([1.304], abs=0.02)
    assert res["labels"]["start_modes"]["working"] == [-1, 1]
    assert res["labels"]["goal_modes"]["working"] == [1, -1]

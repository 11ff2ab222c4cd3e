"""Generic statics and singularity reports (fivebar_pin.statics) against the five-bar's own
kinematics (fivebar_pin.fivebar), and the CLI robustness command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fivebar_pin import cli
from fivebar_pin import fivebar as fb
from fivebar_pin.examples import example_configurations, fivebar_statics_report, load_fivebar
from fivebar_pin.statics import generic_statics_report


@pytest.fixture(scope="module")
def mech():
    return load_fivebar()


@pytest.mark.parametrize("key", ["q_I", "example1_q_F", "example2_q_F"])
def test_generic_report_matches_the_fivebar(mech, key):
    """Assembling from the actuated angles on the configuration's own branch gives back the
    configuration (1e-10 rad), the same holding torques as the five-bar report (1e-10 Nm),
    and det J_out = det J of Eq. (2) = det(dg/dTheta) / det(dg/dP) (1e-8 relative); the
    input mode label is the sign of det J_p."""
    cfg = example_configurations(mech)[key]
    act = mech.actuated_indices()
    rep = generic_statics_report(mech, cfg.q[act], q_start=cfg.q, end_effector="link_payload")
    assert np.allclose(rep["q"], cfg.q, atol=1e-10)
    five = fivebar_statics_report(mech)[key]
    assert np.allclose(rep["tau"], five["tau_Nm"], atol=1e-10)
    det_j = np.linalg.det(fb.output_jacobian(cfg.q_paper))
    assert rep["det_output_jacobian"] == pytest.approx(det_j, rel=1e-8)
    assert rep["output_mode"] == int(np.sign(det_j)) and rep["output_singular"] is False
    assert rep["input_mode"] in (-1, 1) and rep["input_singular"] is False
    assert rep["closure_residual"] < 1e-12


def test_input_mode_label_differs_between_the_examples(mech):
    """q_I and Example 1's q_F share an input mode (Case I); Example 2's does not (Case II)."""
    cfgs = example_configurations(mech)
    act = mech.actuated_indices()
    modes = {k: generic_statics_report(mech, c.q[act], q_start=c.q)["input_mode"]
             for k, c in cfgs.items()}
    assert modes["q_I"] == modes["example1_q_F"] != modes["example2_q_F"]


def test_cli_statics_end_effector_json(capsys):
    code = cli.main(["statics", "--actuated-q", "0", "0", "--end-effector", "link_payload",
                     "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert {"joint_names", "q", "actuated_joints", "tau", "closure_residual",
            "output_singular", "input_singular"} <= set(out)
    assert np.allclose(out["tau"], [-0.4534, 0.1347], atol=1e-4)


def test_cli_statics_unknown_frame(capsys):
    code = cli.main(["statics", "--actuated-q", "0", "0", "--end-effector", "nowhere"])
    err = capsys.readouterr().err
    assert code == 2 and "nowhere" in err and "Traceback" not in err


def test_cli_robustness_json(capsys, tmp_path):
    """The robustness command on a small saved optimum: one entry per sign pair with
    settling_time_s (null if not settled) and a finite thermal_loss_J, plus the worst and the
    optimal thermal loss."""
    assert cli.main(["switch", "--example", "1", "--N", "10", "--out", str(tmp_path),
                     "--quiet"]) == 0
    capsys.readouterr()
    code = cli.main(["robustness", str(tmp_path / "example1.npz"), "--kd", "0.05", "--ki",
                     "0.01", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert set(out["runs"]) == {"++", "+-", "-+", "--"}
    for run in out["runs"].values():
        assert np.isfinite(run["thermal_loss_J"])
        assert (run["settling_time_s"] is None) == (not run["settled"])
    assert np.isfinite(out["worst_thermal_loss_J"]) and out["optimal_thermal_loss_J"] > 0


# ---------------------------------------------------------------------- redundant actuation
def test_redundant_statics_are_labelled_minimum_norm(capsys):
    """The dual-Panda (14 actuators, 8 DOF) at its start: the generic report gives the
    minimum-norm holding torques, says so (tau_kind, the note, the printed line), and they
    equal redundancy.minimum_norm_statics (Pinocchio's gravity and null-space formula,
    1e-10 N m); measured: the wrists' joint 6 hold -10.008 N m. --actuated-q is refused
    (14 coordinates over-determine 8 DOF)."""
    from pathlib import Path

    from fivebar_pin.errors import ProblemError
    from fivebar_pin.examples import DUAL_PANDA
    from fivebar_pin.ocp.redundancy import minimum_norm_statics
    from fivebar_pin.statics import format_statics

    mech = DUAL_PANDA.load()
    q = DUAL_PANDA.start()
    rep = generic_statics_report(mech, q_start=q)
    assert rep["tau_kind"] == "minimum-norm" and rep["minimum_norm"]
    assert rep["redundancy"]["actuators"] == 14 and rep["redundancy"]["dof"] == 8
    assert rep["redundancy"]["extra_torques"] == 6
    np.testing.assert_allclose(rep["tau"], minimum_norm_statics(mech, q)["tau_Nm"], rtol=0,
                               atol=1e-10)
    assert rep["tau"][5] == pytest.approx(-10.008, abs=1e-3)
    assert rep["closure_residual"] < 1e-12 and rep["moved_to_closure_rad"] < 1e-12
    text = format_statics(rep)
    assert "minimum-norm holding torques" in text and "14 actuators for 8 degrees" in text
    with pytest.raises(ProblemError, match="over-determine"):
        generic_statics_report(mech, q[:14], q_start=q)
    urdf = Path(DUAL_PANDA.urdf)
    code = cli.main(["statics", "--urdf", str(urdf), "--gravity", "0", "0", "-9.81",
                     "--branch", *DUAL_PANDA.start_file.read_text().split()])
    out = capsys.readouterr().out
    assert code == 0 and "minimum-norm holding torques" in out


def test_fivebar_with_all_joints_driven_reports_minimum_norm(capsys):
    """All four five-bar joints driven (4 actuators, 2 DOF) at q_I: the statics CLI prints
    the minimum-norm torques as such, equal to redundancy.minimum_norm_statics (1e-10 N m)."""
    from fivebar_pin.mechanism import Mechanism
    from fivebar_pin.ocp.redundancy import minimum_norm_statics

    code = cli.main(["statics", "--actuated", "A0", "C", "B0", "D", "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert code == 0 and rep["tau_kind"] == "minimum-norm"
    from fivebar_pin.examples import FIVEBAR_URDF

    mech = Mechanism.from_urdf(FIVEBAR_URDF, actuated=["A0", "C", "B0", "D"])
    np.testing.assert_allclose(rep["tau"], minimum_norm_statics(mech, np.zeros(4))["tau_Nm"],
                               rtol=0, atol=1e-10)

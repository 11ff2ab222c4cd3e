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

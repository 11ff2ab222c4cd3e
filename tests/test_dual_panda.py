"""The dual-Panda benchmark model (models/dual_panda.urdf, scripts/make_dual_panda.py): two
Franka Panda arms welded to one bar, 14 joints, a 6-row weld, 8 DOF, 14 actuators.

The shipped model needs nothing beyond the project's dependencies; regenerating it needs
the optional extra example-robot-data (skipped without it: CI never downloads it)."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from fivebar_pin.mechanism import Mechanism
from fivebar_pin.ocp.limits import JointLimits
from fivebar_pin.ocp.redundancy import is_redundant, minimum_norm_statics

REPO = Path(__file__).resolve().parents[1]
MODEL = REPO / "models" / "dual_panda.urdf"


@pytest.fixture(scope="module")
def mech() -> Mechanism:
    return Mechanism.from_urdf(MODEL, gravity=(0.0, 0.0, -9.81))


@pytest.fixture(scope="module")
def start_goal():
    return (np.loadtxt(REPO / "models" / "dual_panda_start.txt"),
            np.loadtxt(REPO / "models" / "dual_panda_goal.txt"))


def test_structure(mech):
    assert (mech.nv, mech.n_constraints, mech.n_actuated) == (14, 6, 14)
    assert is_redundant(mech) and not mech.is_planar
    lim = JointLimits.from_mechanism(mech)
    np.testing.assert_array_equal(lim.tau_max, [87, 87, 87, 87, 12, 12, 12] * 2)
    np.testing.assert_array_equal(lim.v_max[:7], [2.175] * 4 + [2.61] * 3)


def test_start_and_goal_are_closed_within_the_limits_and_lift_and_turn_the_bar(mech,
                                                                               start_goal):
    lim = JointLimits.from_mechanism(mech)
    model, data = mech.model, mech.model.createData()
    fid = model.getFrameId("bar")
    poses = []
    for q in start_goal:
        assert np.max(np.abs(mech.closure_residual(q))) < 1e-12
        assert lim.state_violations(np.r_[q, np.zeros(14)], "q") == []
        pin.framesForwardKinematics(model, data, q)
        poses.append(data.oMf[fid].copy())
    centre = [p.act(np.array([0.15, 0.0, 0.0])) for p in poses]
    np.testing.assert_allclose(centre[1] - centre[0], [0, 0, 0.1], atol=1e-10)
    turn = pin.log3(poses[1].rotation @ poses[0].rotation.T)
    np.testing.assert_allclose(turn, [0, 0, math.radians(30)], atol=1e-10)


def test_minimum_norm_holding_torques_hold_it_in_pinocchio(mech, start_goal):
    """Redundant statics (14 torques for 8 DOF) against Pinocchio's constrained dynamics
    with its 6-D weld: at rest under B tau the arms do not accelerate (1e-6 rad/s^2, the
    proximal solver's tolerance on this larger system), and tau is within the effort limits
    (measured: the wrists' joint 6 carries -10.0 N m of its 12)."""
    q = start_goal[0]
    tau = minimum_norm_statics(mech, q)["tau_Nm"]
    a = mech.forward_dynamics_pinocchio(q, np.zeros(14), tau)
    assert np.max(np.abs(a)) < 1e-6
    assert np.all(np.abs(tau) <= JointLimits.from_mechanism(mech).tau_max)
    assert tau[5] == pytest.approx(-10.0, abs=0.05)


def _panda_installed() -> bool:
    import site

    rel = "cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf"
    return any((Path(p) / rel).is_file() for p in site.getsitepackages())


@pytest.mark.skipif(not _panda_installed(),
                    reason="example-robot-data (optional extra) not installed")
def test_generator_reproduces_the_shipped_model(tmp_path):
    out = tmp_path / "dual_panda.urdf"
    proc = subprocess.run([sys.executable, str(REPO / "scripts" / "make_dual_panda.py"),
                           "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert out.read_text() == MODEL.read_text()
    np.testing.assert_allclose(np.loadtxt(tmp_path / "dual_panda_start.txt"),
                               np.loadtxt(REPO / "models" / "dual_panda_start.txt"), atol=1e-12)


@pytest.mark.slow
def test_benchmark_is_accepted_within_every_limit(mech, start_goal, monkeypatch):
    """N = 20, Nc = 3, T = 3 s from a linear guess (fivebar_pin.examples.DUAL_PANDA; measured:
    169 iterations, accepted, velocity and effort limits active, 286.37 J, IPOPT 29.6 s at
    load 3-4. At N = 10 (300 iterations, 288.29 J) the re-simulation gate rejects it: the
    torques integrated from a knot end 4 % (positions) and 11 % (velocities) of the largest
    element step from the next knot. Before that gate, at N = 10: with the loop
    frames' accelerations from a forward pass, build 11.8 s and solve 40.1 s at load 3.3,
    44.6 s and 84.1 s at load 7, against 89.7 s and 220.8 s at load 5-8 for the
    Jacobian-of-J-v rows, docs/performance.md)."""
    from fivebar_pin.ocp.problem import SwitchProblem
    from fivebar_pin.ocp.transcription import TranscriptionSettings
    from fivebar_pin.planner import plan_switch

    # symbolic element functions: gcc -O1 on this element's ~900k instructions was still
    # compiling after 13 min (3 GB) when tried, docs/performance.md
    monkeypatch.setenv("FIVEBAR_PIN_CACHE", "off")
    q0, qg = start_goal
    problem = SwitchProblem(mech, np.r_[q0, 0 * q0], np.r_[qg, 0 * qg], horizon=3.0)
    result = plan_switch(problem, TranscriptionSettings(N=20, Nc=3), guess="linear",
                         quiet=True)
    s = result.summary
    assert s["accepted"], s["rejection_reasons"]
    assert s["joule_energy_J"] == pytest.approx(286.37, rel=1e-3)
    for kind, use in s["limits"]["use"].items():
        assert use["use"] <= 1 + 1e-6, (kind, use)

"""Redundant actuation (fivebar_pin.ocp.redundancy): all four joints of the paper's
five-bar driven (m = 4, nc = 2, nv = 4: two torques too many). Minimum-norm statics checked
against Pinocchio's own constrained dynamics; the planner optimises the distribution."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from fivebar_pin.dynamics import SymbolicDynamics
from fivebar_pin.examples import FIVEBAR_URDF, example_configurations, load_fivebar
from fivebar_pin.mechanism import Mechanism
from fivebar_pin.ocp.problem import SwitchProblem
from fivebar_pin.ocp.redundancy import (is_redundant, minimum_norm_inverse_dynamics_fun,
                                        minimum_norm_statics)
from fivebar_pin.ocp.transcription import CollocationNLP, TranscriptionSettings
from fivebar_pin.planner import plan_switch

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def all_driven() -> Mechanism:
    return Mechanism.from_urdf(FIVEBAR_URDF, actuated=["A0", "C", "B0", "D"])


@pytest.fixture(scope="module")
def q_f():
    return example_configurations(load_fivebar())["example1_q_F"].q


@pytest.mark.parametrize("where", ["q_I", "q_F"])
def test_minimum_norm_statics_hold_the_mechanism_in_pinocchio(all_driven, q_f, where):
    """Pinocchio's proximal constrained dynamics (constraintDynamics) under B tau at rest
    gives zero acceleration (|a| < 1e-8 rad/s^2, its proximal tolerance), the CasADi KKT
    solution equals the numeric null-space formula (1e-10 N m), and tau is orthogonal to every
    torque change that holds the same load (so it is the least-norm one)."""
    q = np.zeros(4) if where == "q_I" else q_f
    assert is_redundant(all_driven) and not is_redundant(load_fivebar())
    st = minimum_norm_statics(all_driven, q)
    tau = st["tau_Nm"]
    assert st["minimum_norm"] and st["redundancy"] == 2
    a = all_driven.forward_dynamics_pinocchio(q, np.zeros(4), tau)
    assert np.max(np.abs(a)) < 1e-8
    tau_kkt, _ = minimum_norm_inverse_dynamics_fun(SymbolicDynamics(all_driven))(
        q, np.zeros(4), np.zeros(4))
    np.testing.assert_allclose(np.array(tau_kkt).ravel(), tau, rtol=0, atol=1e-10)
    # torque changes that hold the same load: (N^T B) d = 0
    J = all_driven.closure_jacobian(q)
    N = np.linalg.svd(J)[2][2:].T
    null = np.linalg.svd(N.T @ all_driven.actuation_matrix)[2][2:].T
    assert null.shape == (4, 2)
    np.testing.assert_allclose(null.T @ tau, 0.0, atol=1e-12)
    d = tau + null @ np.array([0.05, -0.02])
    np.testing.assert_allclose(all_driven.forward_dynamics_pinocchio(q, np.zeros(4), d), 0.0,
                               atol=1e-8)
    assert np.linalg.norm(d) > np.linalg.norm(tau)


def test_square_actuation_gives_the_unique_torques():
    """Two actuators (the paper's): the KKT solution is the unique one of static_torques."""
    mech = load_fivebar()
    dyn = SymbolicDynamics(mech)
    q = example_configurations(mech)["example1_q_F"].q
    tau, lam = minimum_norm_inverse_dynamics_fun(dyn)(q, np.zeros(4), np.zeros(4))
    ref_tau, ref_lam = dyn.static_torques(q)
    np.testing.assert_allclose(np.array(tau).ravel(), ref_tau, atol=1e-10)
    np.testing.assert_allclose(np.array(lam).ravel(), ref_lam, atol=1e-9)
    st = minimum_norm_statics(mech, q)
    np.testing.assert_allclose(st["tau_Nm"], ref_tau, atol=1e-10)
    assert st["redundancy"] == 0


def test_planner_distributes_the_torques(all_driven, q_f):
    """Example 1 (N = 10) with all four joints driven, warm-started from the two-actuator
    optimum (C and D at zero torque, a feasible point): accepted, and the extra actuators
    lower the Joule heat (measured 0.1608 J -> 0.0888 J) and carry a real share."""
    two = SwitchProblem(load_fivebar(), np.zeros(8), np.r_[q_f, np.zeros(4)], horizon=1.5)
    settings = TranscriptionSettings(N=10, Nc=4)
    r2 = plan_switch(two, settings, quiet=True)
    assert r2.accepted
    four = SwitchProblem(all_driven, np.zeros(8), np.r_[q_f, np.zeros(4)], horizon=1.5)
    nlp = CollocationNLP(four, settings)
    parts = CollocationNLP(two, settings).layout.unpack(r2.w)
    tau = np.zeros(parts["tau"].shape[:2] + (4,))
    tau[..., [0, 2]] = parts["tau"]  # actuated order A0, C, B0, D; the paper's A0, B0
    from fivebar_pin.ocp.guess import Guess

    w0 = nlp.layout.pack(parts["x"], parts["X"], parts["a"], tau, parts["lam"], parts["mu"])
    r4 = plan_switch(four, settings, guess=Guess(w0, "warm"), quiet=True)
    s4 = r4.summary
    assert s4["accepted"], s4["rejection_reasons"]
    assert s4["joule_energy_J"] == pytest.approx(0.0888, abs=2e-3)
    assert s4["joule_energy_J"] < 0.6 * r2.summary["joule_energy_J"]
    rms = np.array(s4["rms_torque_Nm"])
    assert np.all(rms[[1, 3]] > 0.1 * rms.max())  # C and D really share the load


def _null_basis(J: np.ndarray) -> np.ndarray:
    _, s, vt = np.linalg.svd(J)
    return vt[int(np.sum(s > 1e-12 * s.max())):].T


@pytest.mark.parametrize("model", ["fivebar_all_driven", "dual_panda"])
def test_constrained_inverse_dynamics_is_minimum_norm_in_motion(all_driven, model):
    """SymbolicDynamics.constrained_inverse_dynamics_fun under redundant actuation, in motion
    (q on the manifold, v in null(J), a from Pinocchio's constrained forward dynamics under a
    random tau): its tau reproduces that motion in Pinocchio (|a_pin - a| < 1e-6 rad/s^2, the
    proximal solver's tolerance), equals the numeric minimum-norm formula
    tau = (N^T B)^+ N^T (rnea(q, v, a) + D v), N = null(J), with Pinocchio's rnea and the
    model's joint damping D (1e-9 relative), and
    is no longer than the random tau that made the motion."""
    if model == "dual_panda":
        mech = Mechanism.from_urdf(REPO / "models" / "dual_panda.urdf", gravity=(0, 0, -9.81))
        q = np.loadtxt(REPO / "models" / "dual_panda_start.txt")
    else:
        mech, q = all_driven, example_configurations(load_fivebar())["example1_q_F"].q
    dyn = SymbolicDynamics(mech)
    assert dyn.is_redundant
    rng = np.random.default_rng(13)
    J = mech.closure_jacobian(q)
    N = _null_basis(J)
    v = N @ rng.normal(0.0, 0.5, N.shape[1])
    tau_made = rng.normal(0.0, 2.0, mech.n_actuated)
    B = mech.actuation_matrix
    damping = mech.passive.damping if mech.passive is not None else np.zeros(mech.nv)

    def motion(tau):  # the Panda's joint damping (0.003 N m s/rad): f_p = -D v
        return mech.forward_dynamics_pinocchio(q, v, generalized_force=B @ tau - damping * v)

    a = motion(tau_made)
    tau, lam = (np.array(x).ravel() for x in dyn.constrained_inverse_dynamics_fun()(q, v, a))
    rnea = pin.rnea(mech.model, mech.model.createData(), q, v, a) + damping * v
    ref = np.linalg.pinv(N.T @ B) @ (N.T @ rnea)
    np.testing.assert_allclose(tau, ref, rtol=0, atol=1e-9 * max(1.0, np.abs(ref).max()))
    np.testing.assert_allclose(B @ tau + J.T @ lam, rnea, rtol=0,
                               atol=1e-9 * max(1.0, np.abs(rnea).max()))
    a_back = motion(tau)
    assert np.max(np.abs(a_back - a)) < 1e-6
    assert np.linalg.norm(tau) <= np.linalg.norm(tau_made)

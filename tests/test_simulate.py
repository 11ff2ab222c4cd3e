"""The Eq. (21) robustness simulator (fivebar_pin.simulate) on a small real optimum.

The optimum: Example 1 (q_I = 0 -> q_F of Eq. 22, T = 1.5 s) with N = 20, Nc = 4, planned
and accepted by plan_switch. Its knot spacing h = 0.075 s is coarser than the paper's
(N = 100); the numbers measured here are stated beside each assertion.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from fivebar_pin import fivebar as fb
from fivebar_pin.dynamics import SymbolicDynamics
from fivebar_pin.errors import AssemblyError
from fivebar_pin.mechanism import Mechanism
from fivebar_pin.ocp.problem import SwitchProblem
from fivebar_pin.ocp.transcription import TranscriptionSettings
from fivebar_pin.planner import plan_switch
from fivebar_pin.result import TrajectoryResult
from fivebar_pin.simulate import (PIGains, _Accel, optimal_thermal_loss, project_state,
                                  robustness_study, simulate_tracking)

SEED = 20240611
N, T = 20, 1.5


@pytest.fixture(scope="module")
def setup():
    """An accepted Example 1 optimum on a coarse mesh (plan_switch, Case I guess, ~2 s)."""
    mech = Mechanism.from_urdf("models/fivebar.urdf")
    S = fb.paper_to_pinocchio_matrix(mech.joint_names)
    qF = S @ fb.project_to_manifold(np.array([-3.250, 1.509, -0.789, -1.468]))[0]
    prob = SwitchProblem(mech, np.zeros(8), np.r_[qF, np.zeros(4)], T)
    result = plan_switch(prob, TranscriptionSettings(N=N, Nc=4), quiet=True)
    assert result.summary["accepted"], result.summary["rejection_reasons"]
    return mech, SymbolicDynamics(mech), result, result.summary["joule_energy_J"]


def test_pinocchio_dynamics_match_symbolic(setup):
    """Pinocchio's proximal constraintDynamics (the simulator's path) vs SymbolicDynamics
    forward_dynamics_fun (Eq. 8) at 30 seeded states on the manifold: measured worst relative
    4e-15 (7e-15 for the simulator's CasADi KKT path); asserted 1e-6."""
    mech, sym, _, _ = setup
    S = fb.paper_to_pinocchio_matrix(mech.joint_names)
    fun, B = sym.forward_dynamics_fun(), mech.actuation_matrix
    pin_acc, kkt_acc = _Accel(mech, "pinocchio", None), _Accel(mech, "casadi", sym)
    rng = np.random.default_rng(SEED)
    worst, n = np.zeros(2), 0
    while n < 30:
        try:
            q = S @ fb.project_to_manifold(rng.uniform(-np.pi, np.pi, 4))[0]
        except AssemblyError:
            continue
        q, v, _, _ = project_state(mech, q, rng.normal(0, 2, 4))
        tau = rng.normal(0, 0.5, 2)
        ref = np.array(fun(np.r_[q, v], tau)[0]).ravel()[4:]
        scale = np.max(np.abs(ref))
        worst = np.maximum(worst, [np.max(np.abs(pin_acc(q, v, B @ tau) - ref)) / scale,
                                   np.max(np.abs(kkt_acc(q, v, B @ tau) - ref)) / scale])
        n += 1
    print(f"Pinocchio / KKT vs forward_dynamics_fun: worst relative {worst}")
    assert np.all(worst < 1e-6)


def test_unforced_conserves_energy_and_stays_on_manifold(setup):
    """Zero torque, no control, from rest at q_I, 1.5 s of free swinging under gravity (h =
    15 ms, 3 RK4 substeps of 5 ms): measured |E - E0| <= 7e-8 J (kinetic energy up to
    0.22 J), |eta| <= 3e-17 m, |J v| <= 6e-17 m/s after the projections (largest correction
    3e-8 rad, 8e-8 rad/s); asserted 1e-5 J, 1e-12 m, 1e-12 m/s."""
    mech, sym, result, _ = setup
    run = simulate_tracking(mech, result, np.zeros(2), step=0.015, t_max=T, control=False,
                            feedforward=False, symbolic=sym)
    assert np.all(run.tau == 0.0)
    energy = np.array([float(sym.energy_fun()(q, v)) for q, v in zip(run.q, run.v, strict=True)])
    kinetic_max = max(float(sym.energy_fun()(q, v) - sym.energy_fun()(q, 0 * v))
                      for q, v in zip(run.q, run.v, strict=True))
    eta = max(np.max(np.abs(mech.closure_residual(q))) for q in run.q)
    jv = max(np.max(np.abs(mech.closure_jacobian(q) @ v)) for q, v in zip(run.q, run.v, strict=True))
    drift = np.max(np.abs(energy - energy[0]))
    print(f"energy drift {drift:.3g} J (max kinetic {kinetic_max:.3g} J), |eta| {eta:.3g} m, "
          f"|Jv| {jv:.3g} m/s, projection {run.max_projection}")
    assert kinetic_max > 0.05  # it really moves
    assert drift < 1e-5 and eta < 1e-12 and jv < 1e-12


def test_eq21_law_at_knot_step(setup):
    """At the knot step h = T/N the applied torque is Eq. (21) exactly, with the knot
    feedforward tau*_k and the per-step error sum from j = 1 (checked to 1e-12 Nm)."""
    mech, sym, result, _ = setup
    tau_d, g = np.array([0.01, -0.02]), PIGains(kp=1.0, ki=0.1)
    run = simulate_tracking(mech, result, tau_d, g, t_max=0.6, symbolic=sym)
    act = mech.actuated_indices()
    e = result.q[: len(run.t)][:, act] - run.q[:, act]
    expected = result.tau[: len(run.t)] + tau_d + g.kp * e + g.ki * np.cumsum(e, axis=0)
    assert run.step == pytest.approx(T / N)
    assert np.max(np.abs(run.tau - expected)) < 1e-12
    assert np.allclose(run.thermal_energy, run.step * np.cumsum(np.sum(run.tau ** 2, 1)))


def test_tracks_optimum_on_fine_step(setup):
    """No disturbance, step h/10 = 7.5 ms, feedforward from the collocation polynomials, PI
    with Kp = 1 Nm/rad and Ki = 0.01 Nm/rad per 15 ms step (the same integral gain per second
    as Eq. 21's 0.1 per 150 ms step). Measured on the N = 20 optimum: max actuated error
    0.029 rad, 0.0098 rad from q_F at T; asserted 0.08 and 0.03 rad. Both dynamics paths give the
    same run (measured 4e-15 rad; asserted 1e-6)."""
    mech, sym, result, _ = setup
    kw = dict(step=T / N / 10, t_max=T, symbolic=sym)
    run = simulate_tracking(mech, result, np.zeros(2), PIGains(ki=0.01), **kw)
    other = simulate_tracking(mech, result, np.zeros(2), PIGains(ki=0.01), dynamics="casadi", **kw)
    act = mech.actuated_indices()
    at_knots = run.q[::10][:, act] - result.q[:, act]
    final = np.max(np.abs(run.q[-1] - result.q[-1]))
    paths = np.max(np.abs(run.q - other.q))
    print(f"max error {run.max_tracking_error_rad:.3g} rad, at knots "
          f"{np.max(np.abs(at_knots)):.3g}, final {final:.3g} rad, paths differ {paths:.2g}")
    assert run.max_tracking_error_rad < 0.08 and final < 0.03 and paths < 1e-6


def test_robustness_study_json(setup):
    """The four disturbance signs: Eq. (21) literally (knot step, no damping) diverges on this
    coarse N = 20 optimum (reported, not settled); a damped, finer-step variant (kd = 0.05
    Nm s/rad, Ki = 0.01 per 15 ms step) settles in all four cases (measured T_ss 2.04-2.07 s,
    E(T_ss) 0.187-0.189 J vs optimum 0.160 J). Either way the dict is JSON-ready."""
    mech, sym, result, objective = setup
    e_opt, source = optimal_thermal_loss(result)
    assert e_opt == objective and source == "summary"
    bare = TrajectoryResult(result.arrays, {})  # no summary: recomputed from tau_points
    e_quad, source = optimal_thermal_loss(bare)
    assert e_quad == pytest.approx(objective, rel=1e-9) and "quadrature" in source
    literal = robustness_study(mech, result, symbolic=sym)
    damped = robustness_study(mech, result, PIGains(ki=0.01, kd=0.05), step=0.015,
                              symbolic=sym)
    for out in (literal, damped):
        json.dumps(out, allow_nan=False)
        assert set(out) >= {"runs", "all_settled", "worst_thermal_loss_J",
                            "optimal_thermal_loss_J", "gains", "joint_damping",
                            "disturbance_fraction"}
        assert set(out["runs"]) == {"++", "+-", "-+", "--"}
        for r in out["runs"].values():
            assert np.isfinite(r["thermal_loss_J"]) and isinstance(r["reason"], str)
            assert (r["settling_time_s"] is None) == (not r["settled"])
    print(json.dumps(damped, indent=1))
    assert not any(r["settled"] for r in literal["runs"].values())
    assert all(r["settled"] and 1.5 < r["settling_time_s"] < 3.0 for r in damped["runs"].values())
    assert e_opt < damped["worst_thermal_loss_J"] < 0.25

"""The verifier's dynamics residual and its non-finite guard (fivebar_pin/verify.py).

`accepted` must say that the saved torques produce the saved motion: the residual of
Eq. (7), M a + C v + G - f_p - B tau - J^T lambda, at every collocation point is gated by
ACCEPT_DYNAMICS. The independent audit's case: a torque of 0.05 N m added at every
collocation point of Example 1, perpendicular to the joint velocities (it does no work, so
every energy balance is unchanged), was accepted with no reasons while its re-simulation
error grew by orders of magnitude. A NaN or inf metric (a re-simulation that blew up) was
reported with `checks_passed: True`.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from fivebar_pin.cli import main
from fivebar_pin.dynamics import SymbolicDynamics
from fivebar_pin.examples import load_fivebar
from fivebar_pin.ocp.collocation import CollocationScheme, collocation, knot_values
from fivebar_pin.ocp.solve import SolverOptions
from fivebar_pin.ocp.transcription import TranscriptionSettings
from fivebar_pin.planner import plan_switch
from fivebar_pin.result import TrajectoryResult
from fivebar_pin.verify import ACCEPT_DYNAMICS, Verifier
from conftest import example1_problem
from test_cli import REPO

ACTUATED = [0, 2]  # A0, B0 in Pinocchio order (the five-bar's actuated joints)


@pytest.fixture(scope="module")
def fivebar():
    return load_fivebar()


@pytest.fixture(scope="module")
def solved(fivebar) -> TrajectoryResult:
    """Example 1 on N = 20 (as tests/test_fuzz_results.py's original)."""
    problem = example1_problem(fivebar)
    result = plan_switch(problem, TranscriptionSettings(N=20, Nc=4), quiet=True)
    assert result.accepted, result.rejection_reasons
    return result


def work_free_torques(result: TrajectoryResult, magnitude: float) -> np.ndarray:
    """tau_points + ``magnitude`` [N m] along the unit vector perpendicular to the actuated
    joint rates (theta_dot_A, theta_dot_B) at every collocation point: no work is done."""
    arr = result.arrays
    n = arr["q"].shape[1]
    rates = arr["X_points"][:, :, n + np.array(ACTUATED)]
    perp = np.stack([-rates[..., 1], rates[..., 0]], axis=-1)
    norm = np.linalg.norm(perp, axis=-1, keepdims=True)
    unit = np.where(norm > 1e-12, perp / np.maximum(norm, 1e-300), 0.0)
    return arr["tau_points"] + magnitude * unit


def test_the_planned_result_is_accepted_with_a_dynamics_residual_at_round_off(solved, fivebar):
    """The summary (at solve time) and a recomputation agree; IPOPT closed the dynamics rows
    to its constr_viol_tol, so the residual is round-off, far below the limit."""
    s = solved.summary
    assert s["accepted"] and s["checks_passed"]
    assert 0.0 <= s["dynamics_residual_max"] < ACCEPT_DYNAMICS
    assert s["dynamics_residual_max"] < 1e-10  # measured 6.7e-16 (torques up to ~0.6 N m)
    check = solved.verify(fivebar)
    assert check.accepted, check.reasons
    assert check.dynamics_residual_max == pytest.approx(s["dynamics_residual_max"], rel=1e-9,
                                                        abs=1e-15)


def test_the_residual_is_the_nlp_dynamics_rows(solved, fivebar):
    """Verifier.dynamics_residual is SymbolicDynamics.implicit_dynamics_fun's r_dyn (the
    rows every transcription constrains) at each point, in (N, Nc, nv)."""
    dyn = SymbolicDynamics(fivebar)
    col = collocation(CollocationScheme.RADAU, 4)
    a = solved.arrays
    r = Verifier(dyn, col.tau, col.w).dynamics_residual(a["X_points"], a["a_points"],
                                                         a["tau_points"], a["lam_points"])
    assert r.shape == a["a_points"].shape
    k, j = 7, 2
    X = a["X_points"][k, j]
    expected = np.array(dyn.implicit_dynamics_fun()(X[:4], X[4:], a["a_points"][k, j],
                                                    a["tau_points"][k, j],
                                                    a["lam_points"][k, j])[0]).ravel()
    np.testing.assert_array_equal(r[k, j], expected)


@pytest.mark.parametrize("magnitude", [0.05, 0.01])
def test_a_work_free_torque_perturbation_is_rejected_by_the_dynamics_residual(
        solved, fivebar, magnitude):
    """The audit's perturbation: the energy bookkeeping cannot see it (unchanged to
    1e-12 J), the re-simulation error grows by orders of magnitude, and the dynamics
    residual, which is the perturbation in the actuated rows, rejects it."""
    base = solved.verify(fivebar)
    tau_points = work_free_torques(solved, magnitude)  # and the knot torques that follow
    arrays = dict(solved.arrays, tau_points=tau_points,
                  tau=knot_values(collocation(CollocationScheme.RADAU, 4).tau, tau_points))
    perturbed = TrajectoryResult(arrays, dict(solved.summary))
    check = perturbed.verify(fivebar)
    assert check.energy_balance_abs_sum_J == pytest.approx(base.energy_balance_abs_sum_J,
                                                           abs=1e-12)
    assert check.resim_max_error_q > 100 * base.resim_max_error_q
    # the largest entry of a vector of length `magnitude` in the two actuated rows
    assert magnitude / np.sqrt(2) <= check.dynamics_residual_max <= magnitude * (1 + 1e-9)
    assert not check.accepted
    assert check.reasons[0].startswith("dynamics residual")
    # the re-simulation gate sees the torque error too (between the points), never alone
    assert all(r.startswith("re-simulation") for r in check.reasons[1:]), check.reasons
    # and a summary that carries this verification is not accepted
    rechecked = TrajectoryResult(arrays, dict(solved.summary, **check.as_dict()))
    assert not rechecked.accepted
    assert any("dynamics residual" in r for r in rechecked.rejection_reasons)


def test_the_limit_lies_above_the_solver_tolerance():
    """A solve IPOPT calls converged meets the (unscaled) dynamics rows to constr_viol_tol:
    the limit must leave room for the verifier's own rounding above it."""
    assert ACCEPT_DYNAMICS >= 100 * SolverOptions().constr_viol_tol
    assert ACCEPT_DYNAMICS < 1e-6


class _NaNResimulation:
    """Stands in for Verifier._resim: every element's re-simulated end is NaN (as when
    RK4 on an unstable model overflows)."""

    def __init__(self, nx: int):
        self.nx = nx

    def map(self, count):
        return lambda x0, taus, h: np.full((self.nx, count), np.nan)


def _verify(verifier, result, **changes):
    a = dict(result.arrays, **changes)
    return verifier.verify(a["t"], a["q"], a["v"], a["tau"], a["X_points"], a["tau_points"],
                           a["x_tilde"], a_points=a["a_points"], lam_points=a["lam_points"])


def test_a_nan_re_simulation_rejects_naming_the_metric(solved, fivebar):
    """Everything else unchanged and within its limit: the NaN alone rejects."""
    col = collocation(CollocationScheme.RADAU, 4)
    verifier = Verifier(SymbolicDynamics(fivebar), col.tau, col.w)
    assert _verify(verifier, solved).accepted
    verifier._resim = _NaNResimulation(2 * fivebar.nv)
    check = _verify(verifier, solved)
    assert np.isnan(check.resim_max_error_q) and np.isnan(check.resim_max_error_v)
    assert not check.accepted
    diverged = "(not finite: the re-simulation from the knots diverged)"
    assert check.reasons == (f"resim_max_error_q is nan {diverged}",
                             f"resim_max_error_v is nan {diverged}")
    assert check.as_dict()["checks_passed"] is False
    summary = dict(solved.summary, **check.as_dict())
    assert not TrajectoryResult(solved.arrays, summary).accepted


def test_non_finite_knots_are_not_called_a_diverged_re_simulation(solved, fivebar):
    """A second audit: one knot q set to NaN gave "resim_step_q is nan (not finite: the
    re-simulation from the knots diverged)"; nothing had been re-simulated from finite
    knots. "diverged" is said only of the re-simulation errors, and only for finite input."""
    col = collocation(CollocationScheme.RADAU, 4)
    verifier = Verifier(SymbolicDynamics(fivebar), col.tau, col.w)
    q = solved.arrays["q"].copy()
    q[3, 1] = np.nan
    check = _verify(verifier, solved, q=q)
    assert not check.accepted
    assert not any("diverged" in r for r in check.reasons), check.reasons
    assert "resim_step_q is nan (not finite)" in check.reasons


def test_every_non_finite_metric_is_named(solved, fivebar):
    """An infinite torque at one collocation point (handed to the Verifier directly, not
    through a file, which load refuses): each metric it makes non-finite is named once."""
    col = collocation(CollocationScheme.RADAU, 4)
    verifier = Verifier(SymbolicDynamics(fivebar), col.tau, col.w)
    tau_points = solved.arrays["tau_points"].copy()
    tau_points[5, 1, 0] = np.inf
    check = _verify(verifier, solved, tau_points=tau_points)
    assert not check.accepted
    named = {r.split(" is ")[0] for r in check.reasons}
    assert "dynamics_residual_max" in named and "actuator_work_abs_J" in named
    values = check.as_dict()
    for key in named:
        assert not np.isfinite(values[key])
    assert len(named) == len(check.reasons)  # no second reason from a limit on the same metric


def test_a_result_saved_before_the_dynamics_residual_still_loads(solved, fivebar, tmp_path,
                                                                capsys):
    """Format-2 files written before this check have no dynamics_residual_max: load, show
    and verify work; the saved verdict is kept (the file's own checks) and verify computes
    the residual afresh."""
    old = {k: v for k, v in solved.summary.items() if k != "dynamics_residual_max"}
    path = TrajectoryResult(solved.arrays, old).save(tmp_path / "old")
    loaded = TrajectoryResult.load(path)
    assert "dynamics_residual_max" not in loaded.summary
    assert loaded.accepted
    check = loaded.verify(fivebar)
    assert check.accepted and check.dynamics_residual_max < ACCEPT_DYNAMICS
    assert main(["show", str(path)]) == 0
    assert "accepted    True" in capsys.readouterr().out
    assert main(["show", "--json", str(path)]) == 0
    assert "dynamics_residual_max" not in json.loads(capsys.readouterr().out)


def test_max_abs_torque_sees_a_peak_between_knots():
    """An interior peak of the torque shows only at the collocation points (Example 2's B0:
    0.39946 N m there, 0.39934 at the knots)."""
    from fivebar_pin.evaluate import torque_metrics

    knots = np.array([[0.1, -0.2], [0.3, 0.1], [0.2, 0.0]])
    points = np.array([[[0.2, -0.5], [0.3, 0.1]], [[0.4, 0.0], [0.2, 0.0]]])
    assert torque_metrics(knots)["max_abs_torque_Nm"] == [0.3, 0.2]
    assert torque_metrics(knots, points)["max_abs_torque_Nm"] == [0.4, 0.5]


def test_knot_torques_that_are_not_the_solutions_are_rejected(solved, fivebar):
    """The audit's edit: tau (the knot torques, played, sampled and fed forward) times 10,
    everything else untouched: rejected, naming the knot torques; the planned result's own
    knot torques are its polynomials' to round-off."""
    assert solved.verify(fivebar).knot_torque_mismatch_max <= 1e-14
    edited = TrajectoryResult(dict(solved.arrays, tau=10 * solved.arrays["tau"]),
                              dict(solved.summary))
    check = edited.verify(fivebar)
    assert not check.accepted
    assert [r for r in check.reasons if r.startswith("knot torques differ")] == \
        [r for r in check.reasons]
    assert check.knot_torque_mismatch_max == pytest.approx(
        9 * np.max(np.abs(solved.arrays["tau"])), rel=1e-12)


class _OffsetResimulation:
    """Stands in for Verifier._resim: every element's re-simulated end is the next knot
    moved by ``dq`` in every position and ``dv`` in every velocity (rad, rad/s)."""

    def __init__(self, x_next: np.ndarray, n: int, dq: float, dv: float):
        self.ends = (x_next + np.r_[np.full(n, dq), np.full(n, dv)]).T

    def map(self, count):
        return lambda x0, taus, h: self.ends[:, :count]


def test_the_re_simulation_gate_is_one_percent_of_the_largest_step(solved, fivebar):
    """Eq. (7) holds at the collocation points whatever the mesh (the audit's 3-RRR switch
    at N = 10 was accepted with its torques ending 2.93 rad from the next knot): the
    re-simulated element ends must lie within 1 % of the largest element step (positions,
    and velocities, each on its own) of the next knot. Offsets of 0.9 % pass, 1.1 % of
    either reject, naming the part that drifts and nothing else."""
    from fivebar_pin.verify import ACCEPT_RESIM_ATOL, ACCEPT_RESIM_RTOL

    assert ACCEPT_RESIM_RTOL == 0.01 and ACCEPT_RESIM_ATOL == 1e-8
    col = collocation(CollocationScheme.RADAU, 4)
    verifier = Verifier(SymbolicDynamics(fivebar), col.tau, col.w)
    base = _verify(verifier, solved)
    assert base.accepted
    step_q, step_v = base.resim_step_q, base.resim_step_v
    a = solved.arrays
    assert step_q == pytest.approx(np.max(np.abs(np.diff(a["q"], axis=0))), rel=1e-15)
    assert step_v == pytest.approx(np.max(np.abs(np.diff(a["v"], axis=0))), rel=1e-15)
    # Example 1 at N = 20: measured 1.8e-5 / 1.3e-4 of the largest step (docs/conventions.md)
    assert base.resim_max_error_q < 1e-3 * step_q and base.resim_max_error_v < 1e-3 * step_v
    x_next = np.hstack([a["q"], a["v"]])[1:]
    n = fivebar.nv
    for fq, fv, rejected in ((0.009, 0.009, ""), (0.011, 0.0, "positions"),
                             (0.0, 0.011, "velocities")):
        verifier._resim = _OffsetResimulation(x_next, n, fq * step_q, fv * step_v)
        check = _verify(verifier, solved)
        assert check.resim_max_error_q == pytest.approx(fq * step_q, rel=1e-9, abs=1e-15)
        if not rejected:
            assert check.accepted, check.reasons
            continue
        assert not check.accepted and len(check.reasons) == 1, check.reasons
        reason = check.reasons[0]
        assert reason.startswith("re-simulation:") and f"next knot's {rejected}" in reason
        assert ("positions" in reason) == (rejected == "positions")
        assert "1 % of the largest element step" in reason and "refine the mesh" in reason


def test_an_energy_leak_without_a_jump_names_the_drift(capsys, tmp_path):
    """The plain transcription has no jump between elements (round-off, 1.8e-14 here) but
    drifts off the manifold: its energy balance reason had blamed "the transcription's jump
    ..., e.g. the projection of Eq. 19" because the jump was > 0.0. It now names the drift
    (the loop forces do work lambda . J v off the manifold). Measured: r_p 0.043 m, 3.06 J
    leaked against 0.103 J of actuator work (the 3-RRR at N = 10, 5 s)."""
    code = main(["switch", "--urdf", str(REPO / "models" / "three_rrr.urdf"), "--to-actuated",
                 "0.05", "0.05", "0.05", "--N", "10", "--transcription", "plain", "--quiet",
                 "--json", "--out", str(tmp_path)])
    s = json.loads(capsys.readouterr().out)
    assert code == 1 and not s["accepted"]
    assert s["max_projection_jump"] < 1e-12 and s["r_p_m"] > 1e-3
    energy = [r for r in s["rejection_reasons"] if r.startswith("energy balance")]
    assert len(energy) == 1, s["rejection_reasons"]
    assert "drifts off the closure manifold" in energy[0] and "jump" not in energy[0]

"""plan_switch end to end on a coarse mesh (N = 20): acceptance, drift of plain collocation,
result files, warm start, and ill-posed or failing problems.

Everything here runs in the default test run (each solve about 1-2 s). The full-size
(N = 100) examples are in test_examples_slow.py.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from fivebar_pin.errors import ProblemError, ResultFileError, SolveError
from fivebar_pin.examples import example_configurations, load_fivebar
from fivebar_pin.ocp.problem import SwitchProblem
from fivebar_pin.ocp.solve import SUCCESS_STATUSES, SolverOptions
from fivebar_pin.ocp.transcription import Method, TranscriptionSettings
from fivebar_pin.planner import plan_switch
from fivebar_pin.result import TrajectoryResult
from fivebar_pin.verify import ACCEPT_E, ACCEPT_JUMP, ACCEPT_R_P, ACCEPT_R_V

N_COARSE = 20
PROJECTION = TranscriptionSettings(method=Method.PROJECTION, N=N_COARSE, Nc=4)
PLAIN = TranscriptionSettings(method=Method.PLAIN, N=N_COARSE, Nc=4)


@pytest.fixture(scope="module")
def fivebar():
    return load_fivebar()


@pytest.fixture(scope="module")
def example1(fivebar) -> SwitchProblem:
    q_f = example_configurations(fivebar)["example1_q_F"].q
    return SwitchProblem(fivebar, np.zeros(8), np.r_[q_f, np.zeros(4)], horizon=1.5)


@pytest.fixture(scope="module")
def projected(example1) -> TrajectoryResult:
    return plan_switch(example1, PROJECTION, quiet=True)


@pytest.fixture(scope="module")
def plain(example1) -> TrajectoryResult:
    return plan_switch(example1, PLAIN, quiet=True)


# ---------------------------------------------------------------------- a coarse switch
def test_coarse_example1_is_accepted(projected):
    s = projected.summary
    print({k: s[k] for k in ("status", "iterations", "joule_energy_J", "r_p_m", "r_v_mps",
                             "e_W", "max_projection_jump", "energy_balance_max_J",
                             "resim_max_error_q", "resim_max_error_v", "crossings_s")})
    assert s["status"] in SUCCESS_STATUSES and s["solved"]
    assert s["accepted"] and projected.accepted and s["rejection_reasons"] == []
    assert s["r_p_m"] <= 1e-9 and s["r_v_mps"] <= 1e-9 and s["e_W"] <= 1e-4
    assert (ACCEPT_R_P, ACCEPT_R_V, ACCEPT_E) == (1e-9, 1e-9, 1e-4)  # the paper's limits
    # Eq. (20) holds at the knots to rounding (measured 2.5e-17 m, 1.7e-16 m/s)
    assert s["r_p_max_m"] < 1e-14 and s["r_v_max_mps"] < 1e-13
    # The projection jump |x_{k+1} - x~_{k+1}| is the collocation's local truncation error:
    # measured 1.59e-5 at N = 20 (1.6e-10 at N = 100, see the slow tests), so the brief's
    # 1e-6 is not reachable on this mesh; the library's acceptance limit is ACCEPT_JUMP.
    assert s["max_projection_jump"] <= ACCEPT_JUMP
    assert s["max_projection_jump"] < 5e-5
    assert s["guess"]["case"] == "I"
    assert s["joule_energy_J"] < s["guess_joule_energy_J"]


def test_coarse_example1_resimulation_and_energy_balance(projected):
    """Measured at N = 20: re-simulation (RK4, 20 steps per element) 1.33e-5 rad and
    4.7e-4 rad/s; element energy balance max 5.2e-5 J, sum 6.0e-5 J (W_IF = 0.050 J).
    Asserted with a margin of about 5-10x: these are discretisation errors of the coarse mesh,
    a wrong dynamics or a torque/state mismatch would be orders of magnitude larger."""
    s = projected.summary
    assert s["resim_max_error_q"] < 1e-4
    assert s["resim_max_error_v"] < 5e-3
    assert s["energy_balance_max_J"] < 5e-4
    assert abs(s["energy_balance_sum_J"]) < 5e-4
    assert s["W_IF_J"] == pytest.approx(0.0499, abs=1e-3)


def test_coarse_example1_crosses_both_output_singularities(projected):
    cross = projected.summary["crossings_s"]
    assert set(cross) == {"output_A0CP", "output_B0DF", "input_CFD"}
    assert len(cross["output_A0CP"]) >= 1 and len(cross["output_B0DF"]) >= 1
    assert cross["input_CFD"] == []  # Case I stays on the start's input mode
    for times in cross.values():
        assert all(0.0 < t < 1.5 for t in times)


def test_plain_collocation_drifts_off_the_manifold(projected, plain):
    """Same problem and mesh. Measured: plain r_p_max = 2.7e-7 m (r_p = 3.1e-8 m, paper
    aggregate, so it is rejected), projection r_p_max = 2.5e-17 m."""
    p, q = plain.summary, projected.summary
    print(f"r_p_max: plain {p['r_p_max_m']:.3g} m, projection {q['r_p_max_m']:.3g} m; "
          f"r_v_max: plain {p['r_v_max_mps']:.3g}, projection {q['r_v_max_mps']:.3g} m/s")
    assert p["solved"], p["status"]  # plain collocation does reach the fixed terminal state
    assert p["r_p_max_m"] > 1e-7 and q["r_p_max_m"] < 1e-12
    assert p["r_p_max_m"] > 1e6 * max(q["r_p_max_m"], 1e-18)
    assert p["r_v_max_mps"] > 1e-7 and q["r_v_max_mps"] < 1e-12
    assert not p["accepted"]
    assert any(r.startswith("r_p") for r in p["rejection_reasons"])
    # the knots ARE the quadrature end states: no projection, hence the drift
    assert p["max_projection_jump"] < 1e-12
    # the two optima differ only at the drift level
    assert p["joule_energy_J"] == pytest.approx(q["joule_energy_J"], rel=1e-3)


# ---------------------------------------------------------------------- result files
def _assert_same_result(a: TrajectoryResult, b: TrajectoryResult):
    assert set(a.arrays) == set(b.arrays)
    for key in a.arrays:
        assert a.arrays[key].shape == b.arrays[key].shape, key
        assert np.array_equal(a.arrays[key], b.arrays[key]), key


def test_save_load_round_trip_is_exact(projected, tmp_path):
    path = projected.save(tmp_path / "sub" / "ex1")
    assert path == tmp_path / "sub" / "ex1.npz" and path.exists()
    assert [p.name for p in path.parent.iterdir()] == ["ex1.npz"]  # one file, one result
    loaded = TrajectoryResult.load(path)
    assert loaded.path == path
    _assert_same_result(projected, loaded)
    summary = dict(loaded.summary)
    assert summary.pop("format_version") == 2
    # JSON turns tuples into lists; the original summary holds only JSON types
    assert summary == json.loads(json.dumps(projected.summary))
    assert summary == projected.summary


def test_sample_at_collocation_points_and_shapes(projected):
    r = projected
    fine = np.linspace(0.0, 1.5, 8 * N_COARSE + 1)
    out = r.sample(fine)
    assert out["x"].shape == (fine.size, 8) and out["tau"].shape == (fine.size, 2)
    assert out["a"].shape == (fine.size, 4) and out["lam"].shape == (fine.size, 2)
    interior = r.t_points[:, :-1].ravel()  # Radau: the last point of each element is a knot
    pts = r.sample(interior)
    assert np.array_equal(pts["x"], r.X_points[:, :-1].reshape(-1, 8))
    assert np.array_equal(pts["tau"], r.tau_points[:, :-1].reshape(-1, 2))
    at_knots = r.sample(fine[::8])  # the knot times, from the fine grid
    np.testing.assert_allclose(at_knots["tau"], r.tau, rtol=0, atol=1e-12)
    np.testing.assert_allclose(at_knots["x"][0], r.x[0], rtol=0, atol=0)


def test_sample_returns_knot_values_at_knot_times(projected):
    r = projected
    fine = np.linspace(0.0, 1.5, 8 * N_COARSE + 1)
    at_knots = {k: v[::8] for k, v in r.sample(fine).items()}
    np.testing.assert_allclose(at_knots["x"], r.x, rtol=0, atol=1e-12)


def test_truncated_npz_raises_result_file_error(projected, tmp_path):
    good = projected.save(tmp_path / "good")
    bad = tmp_path / "truncated.npz"
    data = good.read_bytes()
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(ResultFileError, match="truncated.npz") as info:
        TrajectoryResult.load(bad)
    assert str(bad) in str(info.value)


def test_missing_result_and_a_summary_file_instead(projected, tmp_path):
    with pytest.raises(ResultFileError, match="no such result file"):
        TrajectoryResult.load(tmp_path / "nothing.npz")
    with pytest.raises(ResultFileError, match="there is no lonely.npz beside it"):
        TrajectoryResult.load(tmp_path / "lonely.json")  # (the .npz is named when it exists)


def test_warm_start_from_a_result_converges_at_once(example1, projected, tmp_path):
    loaded = TrajectoryResult.load(projected.save(tmp_path / "warm"))
    again = plan_switch(example1, PROJECTION, guess=loaded, quiet=True)
    s = again.summary
    print(f"warm start: {s['iterations']} iterations, {s['joule_energy_J']:.12f} J "
          f"(cold: {projected.summary['iterations']} iterations)")
    assert s["guess"]["case"] == "warm"
    assert s["accepted"]
    assert s["iterations"] <= 5  # measured 3 (cold start: 18)
    assert s["joule_energy_J"] == pytest.approx(projected.summary["joule_energy_J"], rel=1e-8)


# ---------------------------------------------------------------------- bad problems
def test_nan_boundary_state_is_a_problem_error(fivebar):
    x = np.zeros(8)
    x[5] = np.nan
    with pytest.raises(ProblemError, match="NaN"):
        SwitchProblem(fivebar, x, np.zeros(8), horizon=1.5)
    with pytest.raises(ProblemError, match="x_goal"):
        SwitchProblem(fivebar, np.zeros(8), np.r_[np.inf, np.zeros(7)], horizon=1.5)


def test_goal_off_the_manifold_is_a_problem_error(fivebar):
    q_f = example_configurations(fivebar)["example1_q_F"].q.copy()
    q_f[1] += 0.01  # one passive joint turned by 0.01 rad: about 0.5 mm off
    with pytest.raises(ProblemError, match="off the closure manifold"):
        SwitchProblem(fivebar, np.zeros(8), np.r_[q_f, np.zeros(4)], horizon=1.5)
    # an assembled configuration with a velocity that breaks J v = 0 is refused too
    with pytest.raises(ProblemError, match="x_start is off the closure manifold"):
        SwitchProblem(fivebar, np.r_[np.zeros(4), 1.0, 0, 0, 0], np.zeros(8), horizon=1.5)


@pytest.mark.parametrize("kwargs,match", [({"horizon": 0.0}, "horizon"),
                                          ({"horizon": np.nan}, "horizon"),
                                          ({"joule_coefficient": -1.0}, "joule_coefficient"),
                                          ({"torque_bound": 0.0}, "torque_bound")])
def test_bad_scalars_are_problem_errors(fivebar, kwargs, match):
    args = dict(horizon=1.5) | kwargs
    with pytest.raises(ProblemError, match=match):
        SwitchProblem(fivebar, np.zeros(8), np.zeros(8), **args)


def _assert_failed(result: TrajectoryResult):
    s = result.summary
    assert s["solved"] is False and s["accepted"] is False and not result.accepted
    assert s["status"] not in SUCCESS_STATUSES
    assert s["status"] == "Maximum_Iterations_Exceeded"
    assert f"IPOPT: {s['status']}" in s["rejection_reasons"]
    # the last iterate is kept
    for key in ("t", "q", "v", "tau", "X_points", "tau_points", "w", "x_tilde"):
        assert key in result.arrays
    assert result.q.shape == (N_COARSE + 1, 4) and np.all(np.isfinite(result.w))
    assert result.arrays["w"].size > 0 and np.any(result.tau_points != 0)


def test_ipopt_failure_without_continuation_returns_a_failed_result(example1):
    result = plan_switch(example1, PROJECTION, options=SolverOptions(max_iter=2), quiet=True,
                         continuation=False)
    _assert_failed(result)
    assert result.summary["iterations"] == 2


def test_ipopt_failure_raises_solve_error_on_request(example1):
    with pytest.raises(SolveError, match="Maximum_Iterations_Exceeded") as info:
        plan_switch(example1, PROJECTION, options=SolverOptions(max_iter=2), quiet=True,
                    continuation=False, raise_on_failure=True)
    assert isinstance(info.value.result, TrajectoryResult)
    _assert_failed(info.value.result)


def test_ipopt_failure_with_default_continuation_returns_a_failed_result(example1):
    result = plan_switch(example1, PROJECTION, options=SolverOptions(max_iter=2), quiet=True)
    _assert_failed(result)
    with pytest.raises(SolveError):
        plan_switch(example1, PROJECTION, options=SolverOptions(max_iter=2), quiet=True,
                    raise_on_failure=True)


def test_loaded_result_verifies_itself(projected, tmp_path):
    """A reloaded result recomputes its checks from its arrays: the same metrics as the
    summary written at solve time (same code, same arrays: to 1e-12 relative)."""
    from fivebar_pin.examples import load_fivebar

    loaded = TrajectoryResult.load(projected.save(tmp_path / "r"))
    check = loaded.verify(load_fivebar())
    assert check.accepted == loaded.summary["accepted"]
    for key in ("r_p_m", "r_v_mps", "max_projection_jump", "resim_max_error_q",
                "energy_balance_max_J"):
        assert getattr(check, key) == pytest.approx(loaded.summary[key], rel=1e-12, abs=1e-20)


@pytest.mark.parametrize("scheme", ["radau", "legendre"])
def test_projected_collocation_states_lie_on_the_manifold(example1, projected, fivebar, scheme):
    """project_points: the dynamics are evaluated at projected collocation states, which
    satisfy the closure (Eq. 10) to 1e-12, where the default's collocation states drift by
    the collocation's truncation error (measured at N = 20: |eta| 4.5e-6 m, |J v|
    2.9e-4 m/s); the result is accepted and costs within 1 % of the default's."""
    from fivebar_pin.dynamics import SymbolicDynamics
    from fivebar_pin.ocp.collocation import CollocationScheme

    settings = TranscriptionSettings(N=N_COARSE, Nc=4, scheme=CollocationScheme(scheme),
                                     project_points=True)
    result = plan_switch(example1, settings, quiet=True)
    assert result.summary["accepted"], result.summary["rejection_reasons"]
    fc = SymbolicDynamics(fivebar).constraint_expr_fun()

    def drift(r):
        return max(np.max(np.abs(np.array(fc(x)))) for x in r.X_points.reshape(-1, 8))

    assert drift(result) < 1e-12
    assert drift(projected) > 1e-9
    assert "X_points_unprojected" in result.arrays
    assert result.summary["joule_energy_J"] == pytest.approx(
        projected.summary["joule_energy_J"], rel=0.01)


def test_project_points_needs_projection():
    with pytest.raises(ValueError, match="projection"):
        TranscriptionSettings(method=Method.PLAIN, project_points=True)


def test_energy_bookkeeping_rejects_a_free_brake(projected, fivebar):
    """Scaling the knot velocities down by 3 % keeps every closure residual at zero (J v = 0
    is linear in v) but removes kinetic energy that no actuator absorbed: the summed element
    energy balance exceeds 1 % of the actuators' work and the result is rejected."""
    arrays = dict(projected.arrays)
    arrays["v"] = projected.v * 0.97
    tampered = TrajectoryResult(arrays, dict(projected.summary))
    check = tampered.verify(fivebar)
    assert check.r_p_m <= ACCEPT_R_P and check.r_v_mps <= ACCEPT_R_V
    assert not check.accepted
    assert any(r.startswith("energy balance") for r in check.reasons)
    assert projected.verify(fivebar).accepted


def test_coarse_to_fine_strategy_is_recorded(example1):
    """coarse_to_fine=10: the N = 20 problem is first solved on 10 elements, that solution
    warm-starts the full mesh; the summary says so and the result is accepted with the
    same optimum as the direct solve (1e-4 relative)."""
    direct = plan_switch(example1, PROJECTION, quiet=True, coarse_to_fine=None)
    staged = plan_switch(example1, PROJECTION, quiet=True, coarse_to_fine=10)
    g = staged.summary["guess"]
    assert g["strategy"].startswith("coarse-to-fine") and g["coarse"]["N"] == 10
    assert staged.summary["accepted"] and direct.summary["guess"]["strategy"] == "direct"
    assert staged.summary["joule_energy_J"] == pytest.approx(direct.summary["joule_energy_J"],
                                                             rel=1e-4)


def test_radau_rows_use_the_last_collocation_state(projected):
    """Radau IIA's last point is t_{k+1} with beta_Nc,i = w_i, so Eq. (16) makes X_kNc the
    quadrature end state x~_{k+1} of Eq. (18), and the transcription writes Eqs. (17)-(19)
    with X_kNc. At the solution the quadrature sum (what verify checks the jump against)
    and X_kNc agree to the constraint tolerance (1e-11 in the NLP's rows)."""
    x_tilde = projected.arrays["x_tilde"]
    X_last = projected.arrays["X_points"][:, -1, :]
    assert np.max(np.abs(x_tilde - X_last)) < 1e-10


def test_objective_scaling_is_recorded_and_validated(projected):
    """Default IPOPT objective scaling 1 / (2 (R/Kt^2) h mean w): N = 20 on T = 1.5 s gives
    h = 0.075 s, Radau Nc = 4 weights average 1/4, so 1 / (2 * 1 * 0.075 * 0.25) = 26.67."""
    opts = projected.summary["solver_options"]
    assert opts["objective_scaling"] == "hessian"
    assert opts["obj_scaling_factor"] == pytest.approx(1.0 / (2 * 0.075 * 0.25), rel=1e-12)
    for bad in ("auto", 0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="objective_scaling"):
            SolverOptions(objective_scaling=bad)


@pytest.mark.parametrize("setting,expected", [("1", "True"), ("0", "False")])
def test_keep_freed_memory_is_process_wide_and_can_be_turned_off(setting, expected):
    """glibc's mallopt is applied once per process (on Linux with glibc), unless
    FIVEBAR_PIN_MALLOPT=0; a second call returns the first answer."""
    code = ("from fivebar_pin.ocp.solve import keep_freed_memory as k; "
            "a = k(); b = k(); assert a == b; print(a)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**os.environ, "FIVEBAR_PIN_MALLOPT": setting}, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == (expected if sys.platform.startswith("linux") else "False")


# ---------------------------------------------------------------------- IPOPT's fast step
def test_fast_step_is_the_recorded_default_and_validated(projected):
    assert projected.summary["solver_options"]["fast_step"] is True
    assert projected.summary["fast_step_retry"] is None
    for bad in ("yes", 1, None):
        with pytest.raises(ValueError, match="fast_step"):
            SolverOptions(fast_step=bad)


def test_fast_step_reaches_the_refined_optimum(example1, projected):
    """Without KKT refinement (the default) and with it: the same Example 1 optimum on
    N = 20, to 1e-9 relative in Joule heat and 1e-6 in the decision vector."""
    refined = plan_switch(example1, PROJECTION, options=SolverOptions(fast_step=False),
                          quiet=True)
    assert refined.accepted and projected.accepted
    assert refined.summary["solver_options"]["fast_step"] is False
    assert projected.summary["joule_energy_J"] == pytest.approx(
        refined.summary["joule_energy_J"], rel=1e-9)
    w, w_ref = projected.arrays["w"], refined.arrays["w"]
    assert np.max(np.abs(w - w_ref)) < 1e-6 * max(1.0, np.max(np.abs(w_ref)))


def test_a_numerical_failure_with_the_fast_step_is_solved_again_with_refinement(
        example1, monkeypatch):
    """A fast-step run that ends in Restoration_Failed (forced here) is repeated from the
    same start with refinement on; the result says so, in a warning too, and counts both
    runs' iterations."""
    from dataclasses import replace

    from fivebar_pin.ocp import solve as S

    real, calls = S._solve_once, []

    def first_fails(nlp, w0, options, fast, *rest):
        out = real(nlp, w0, options, fast, *rest)
        calls.append((fast, out.iterations))
        return replace(out, status="Restoration_Failed", success=False) if fast else out

    monkeypatch.setattr(S, "_solve_once", first_fails)
    result = plan_switch(example1, PROJECTION, quiet=True, continuation=False)
    assert [fast for fast, _ in calls] == [True, False]
    s = result.summary
    assert result.accepted and s["status"] in SUCCESS_STATUSES
    assert s["fast_step_retry"] == "Restoration_Failed"
    assert s["iterations"] == sum(its for _, its in calls)
    assert any("fast step" in w and "Restoration_Failed" in w for w in s["warnings"])

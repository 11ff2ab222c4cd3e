"""Objectives (fivebar_pin.ocp.objectives): parsing, the NLP's objective against the terms'
own numeric formulas, exact derivatives with knot-coupled terms and a free horizon, and
minimum time with a known answer.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from fivebar_pin.errors import ProblemError
from fivebar_pin.examples import example_configurations, load_fivebar
from fivebar_pin.ocp.objectives import JOULE, objective_names, parse_objective
from fivebar_pin.ocp.problem import SwitchProblem
from fivebar_pin.ocp.solve import SolverOptions, solve_nlp
from fivebar_pin.ocp.transcription import CollocationNLP, Method, TranscriptionSettings
from fivebar_pin.planner import plan_switch

from test_limits import cart


def test_objective_names_and_parsing():
    assert objective_names() == ("joule", "smooth", "time")
    assert parse_objective("joule") == JOULE and JOULE.is_joule and not JOULE.free_time
    obj = parse_objective("joule + 0.1*time")
    assert obj.terms == (("joule", 1.0), ("time", 0.1)) and obj.free_time
    assert str(obj) == "joule+0.1*time"
    assert parse_objective("2.5e-1*smooth").terms == (("smooth", 0.25),)


@pytest.mark.parametrize("text,match", [("heat", "unknown objective term"),
                                        ("joule+joule", "twice"), ("-1*joule", "positive"),
                                        ("0*time", "positive"), ("joule+", "cannot read")])
def test_bad_objectives_are_problem_errors(text, match):
    with pytest.raises(ProblemError, match=match):
        parse_objective(text)


@pytest.fixture(scope="module")
def fivebar_problem():
    mech = load_fivebar()
    q_f = example_configurations(mech)["example1_q_F"].q
    return mech, np.r_[q_f, np.zeros(4)]


@pytest.mark.parametrize("objective", ["smooth", "joule+0.5*smooth+0.1*time", "time"])
def test_nlp_objective_is_the_weighted_sum_of_the_terms(fivebar_problem, objective):
    """At a seeded random point, the assembled nlp's f (element and across-knot SX terms,
    h = T / N from the free T) equals the terms' numeric formulas (objective_terms) summed
    with their weights, to rounding."""
    mech, goal = fivebar_problem
    problem = SwitchProblem(mech, np.zeros(8), goal, horizon=1.5, objective=objective)
    nlp = CollocationNLP(problem, TranscriptionSettings(N=4, Nc=3))
    rng = np.random.default_rng(3)
    w = rng.uniform(-1, 1, nlp.layout.nw)
    if nlp.layout.n_time:
        w[-1] = 1.3
    f = float(nlp.nlp(w, ca.DM.zeros(0, 1))[0])
    weights = dict(problem.objective.terms)
    terms = nlp.objective_terms(w)
    assert set(terms) == set(weights)
    assert f == pytest.approx(sum(weights[k] * v for k, v in terms.items()), rel=1e-12)
    if "time" in terms:
        assert terms["time"] == pytest.approx(1.3, rel=1e-15)


def test_derivatives_with_knot_terms_and_free_time_match_casadi_ad(fivebar_problem):
    """joule + smooth + time: the smooth term couples elements across knots and T enters
    every element; jac_g, grad_f and hess_lag (scattered) equal CasADi's AD of nlp."""
    mech, goal = fivebar_problem
    problem = SwitchProblem(mech, np.zeros(8), goal, horizon=1.5,
                            objective="joule+smooth+0.1*time")
    nlp = CollocationNLP(problem, TranscriptionSettings(Method.PROJECTION, N=3, Nc=3))
    nw, ng = nlp.layout.nw, nlp.ng
    rng = np.random.default_rng(11)
    w0 = rng.uniform(-1, 1, nw)
    w0[-1] = 1.2
    lam_f0, lam_g0 = 0.7, rng.uniform(-1, 1, ng)
    w, lam_f, lam_g = ca.MX.sym("w", nw), ca.MX.sym("lf"), ca.MX.sym("lg", ng)
    f, g = nlp.nlp(w, ca.DM.zeros(0, 1))
    p0 = ca.DM.zeros(0, 1)
    jac_ad = np.array(ca.Function("j", [w], [ca.jacobian(g, w)])(w0))
    grad_ad = np.array(ca.Function("g", [w], [ca.gradient(f, w)])(w0)).ravel()
    hess_ad = np.array(ca.Function("h", [w, lam_f, lam_g],
                                   [ca.triu(ca.hessian(lam_f * f + ca.dot(lam_g, g), w)[0])])(
        w0, lam_f0, lam_g0))
    np.testing.assert_allclose(np.array(nlp.jac_g(w0, p0)[1]), jac_ad, rtol=0, atol=1e-11)
    np.testing.assert_allclose(np.array(nlp.grad_f(w0, p0)[1]).ravel(), grad_ad, rtol=0,
                               atol=1e-11)
    np.testing.assert_allclose(np.array(nlp.hess_lag(w0, p0, lam_f0, lam_g0)), hess_ad, rtol=0,
                               atol=1e-11)
    assert abs(grad_ad[-1]) > 1e-3  # T really enters the objective


def test_joule_scaling_is_the_papers(fivebar_problem):
    """The default objective's IPOPT scaling is 1 / (2 (R/Kt^2) h mean w), as before the
    registry (N = 20, T = 1.5 s, Radau Nc = 4: 26.67)."""
    mech, goal = fivebar_problem
    nlp = CollocationNLP(SwitchProblem(mech, np.zeros(8), goal, horizon=1.5),
                         TranscriptionSettings(N=20, Nc=4))
    assert nlp.objective_hessian_scale() == 1.0 / (2.0 * 1.0 * 0.075 * 0.25)


@pytest.mark.parametrize("N,Nc", [(10, 3), (10, 2)])
def test_minimum_time_double_integrator_is_bang_bang(tmp_path, N, Nc):
    """Rest to rest over 1 m with |u| <= 1 N on a 1 kg cart: T* = 2 s, u = +1 then -1. With
    N even the switch falls on a knot, so the exact optimum is a feasible NLP point and the
    discrete optimum is T = 2 s (measured 2.00000003 and 2.00000002); the effort limit is
    active and the summary reports T."""
    problem = SwitchProblem(cart(tmp_path, effort=1), [0.0, 0.0], [1.0, 0.0], horizon=2.5,
                            objective="time", horizon_bounds=(0.5, 5.0))
    result = plan_switch(problem, TranscriptionSettings(N=N, Nc=Nc), guess="linear",
                         quiet=True)
    s = result.summary
    assert s["accepted"], s["rejection_reasons"]
    assert s["horizon"]["free"] and s["horizon"]["T_s"] == pytest.approx(2.0, abs=1e-6)
    assert result.t[-1] == pytest.approx(s["horizon"]["T_s"], rel=1e-15)
    assert s["objective"]["value"] == pytest.approx(2.0, abs=1e-6)
    assert s["limits"]["use"]["effort"]["use"] == pytest.approx(1.0, abs=1e-6)
    first, second = result.tau_points[: N // 2], result.tau_points[N // 2:]
    np.testing.assert_allclose(first, 1.0, atol=1e-5)
    np.testing.assert_allclose(second, -1.0, atol=1e-5)


def test_smooth_objective_known_answer(tmp_path):
    """x'' = u, rest to rest over 1 m in 1 s, minimising the smooth term alone, which
    approximates (h^2 / 2) int |du/dt|^2 dt. Continuous optimum (the third derivative of x
    is free at the ends, so du/dt = 0 there): x = t^5 - 2.5 t^4 + 2.5 t^2,
    u = 20 t^3 - 30 t^2 + 5, int (du/dt)^2 dt = 120. Measured (Nc = 3): J / (h^2 / 2) =
    119.80 at N = 10 and 119.95 at N = 20; max |u - u*| 8.3e-3 and 2.1e-3 (second order:
    a ratio of 4.0). The NLP's value equals the term recomputed from the torques (what the
    summary reports)."""
    errors = []
    for N, rel in ((10, 3e-3), (20, 1e-3)):
        problem = SwitchProblem(cart(tmp_path), [0.0, 0.0], [1.0, 0.0], horizon=1.0,
                                objective="smooth")
        nlp = CollocationNLP(problem, TranscriptionSettings(N=N, Nc=3))
        out = solve_nlp(nlp, np.zeros(nlp.layout.nw), SolverOptions(progress=False))
        assert out.success, out.status
        assert out.objective == pytest.approx(nlp.objective_terms(out.w)["smooth"], rel=1e-10)
        assert out.objective / (nlp.h ** 2 / 2) == pytest.approx(120.0, rel=rel)
        t = nlp.times_points
        u = nlp.layout.unpack(out.w)["tau"][..., 0]
        errors.append(np.max(np.abs(u - (20 * t**3 - 30 * t**2 + 5))))
    assert errors[0] < 1e-2 and errors[0] / errors[1] == pytest.approx(4.0, rel=0.1)

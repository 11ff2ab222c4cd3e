"""The collocation NLP (paper Eqs. 14-20): a known-answer OCP, exact derivatives, layout.

1. Minimum-energy double integrator (no loop, nc = 0): solved by IPOPT with both
   transcriptions and both schemes, compared with the closed form.
2. The paper's five-bar (one loop, nc = 2): the hand-assembled ``jac_g``, ``grad_f`` and
   ``hess_lag`` against CasADi's own automatic differentiation of ``nlp.nlp``.
3. ``Layout.pack`` / ``Layout.unpack`` round trip.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from conftest import SLIDER_URDF
from fivebar_pin.examples import example_configurations, load_fivebar
from fivebar_pin.mechanism import Mechanism
from fivebar_pin.ocp.collocation import CollocationScheme
from fivebar_pin.ocp.problem import SwitchProblem
from fivebar_pin.ocp.solve import SolverOptions, solve_nlp
from fivebar_pin.ocp.transcription import CollocationNLP, Layout, Method, TranscriptionSettings

@pytest.fixture(autouse=True)
def symbolic_elements(monkeypatch):
    """The symbolic element functions: this file tests their assembly (compiled ones are
    tests/test_element_cache.py's), and it must not write to the user's element cache."""
    monkeypatch.setenv("FIVEBAR_PIN_CACHE", "off")




@pytest.fixture(scope="module")
def slider(tmp_path_factory) -> Mechanism:
    """A 1 kg cart on a prismatic x joint, no gravity, no loop: x'' = u."""
    path = tmp_path_factory.mktemp("slider") / "slider.urdf"
    path.write_text(SLIDER_URDF)
    return Mechanism.from_urdf(path, actuated=["slider"], gravity=(0, 0, 0))


def test_slider_has_no_loop(slider):
    assert (slider.nv, slider.n_constraints, slider.n_actuated) == (1, 0, 1)


CASES = [(method, scheme, N, Nc)
         for method in (Method.PROJECTION, Method.PLAIN)
         for scheme in (CollocationScheme.RADAU, CollocationScheme.LEGENDRE)
         for N, Nc in ((5, 3), (7, 4), (10, 3))]


@pytest.mark.parametrize("method,scheme,N,Nc", CASES,
                         ids=[f"{m.value}-{s.value}-N{N}-Nc{Nc}" for m, s, N, Nc in CASES])
def test_double_integrator_known_answer(slider, method, scheme, N, Nc):
    """min int_0^1 u^2 dt, x'' = u, x(0) = v(0) = 0, x(1) = 1, v(1) = 0.

    Closed form: u(t) = 6 - 12 t, x(t) = 3 t^2 - 2 t^3, v(t) = 6 t - 6 t^2, cost 12.

    Why the discrete optimum is EXACTLY the continuous one (not just close): in each element
    the collocation torques define the Lagrange polynomial u_h of degree Nc - 1 through them.
    Eq. (16) integrates x_dot = [v; u_h] with beta, which integrates every polynomial of
    degree <= Nc - 1 exactly, and Eq. (17)/(18) does the same with the weights w; so every
    feasible NLP point is the exact trajectory of a piecewise-polynomial control u_h that
    reaches the goal, and its objective sum h w_j u_kj^2 is exactly int u_h^2 (u_h^2 has degree
    2 Nc - 2, within the quadrature's exactness: 2 Nc - 2 Radau, 2 Nc - 1 Legendre). Hence
    the NLP optimum is >= 12. Conversely the true optimum u = 6 - 12 t is linear, x is cubic,
    v quadratic, so for Nc >= 3 (x_dot = [v; u] of degree <= 2 <= Nc - 1) it satisfies every
    collocation equation exactly and costs exactly 12. The objective is strictly convex in
    the torques and the torques fix the states, so the NLP's unique optimum is the closed form
    sampled at the grid, up to IPOPT's tolerance. With nc = 0 the projection transcription
    has no multipliers mu (Eq. 19 reduces to Eq. 17) and no manifold rows.
    """
    problem = SwitchProblem(slider, [0.0, 0.0], [1.0, 0.0], horizon=1.0)
    nlp = CollocationNLP(problem, TranscriptionSettings(method=method, N=N, Nc=Nc, scheme=scheme))
    lay = nlp.layout
    assert lay.nc == 0 and lay.n_mu == 0
    assert nlp.ng == N * lay.nx * (Nc + (2 if method is Method.PROJECTION else 1)) + N * Nc * 1
    out = solve_nlp(nlp, np.zeros(lay.nw), SolverOptions(progress=False))
    assert out.success, out.status
    assert out.objective == pytest.approx(12.0, rel=1e-6)
    parts = lay.unpack(out.w)
    t = nlp.times_knots
    np.testing.assert_allclose(parts["x"][:, 0], 3 * t**2 - 2 * t**3, rtol=0, atol=1e-6)
    np.testing.assert_allclose(parts["x"][:, 1], 6 * t - 6 * t**2, rtol=0, atol=1e-6)
    tp = nlp.times_points
    np.testing.assert_allclose(parts["X"][..., 0], 3 * tp**2 - 2 * tp**3, rtol=0, atol=1e-6)
    np.testing.assert_allclose(parts["tau"][..., 0], 6 - 12 * tp, rtol=0, atol=1e-6)
    np.testing.assert_allclose(parts["a"][..., 0], 6 - 12 * tp, rtol=0, atol=1e-6)
    # the quadrature end states equal the knots (no projection needed without a loop)
    np.testing.assert_allclose(nlp.x_tilde(out.w), parts["x"][1:], rtol=0, atol=1e-9)


# ---------------------------------------------------------------------- derivatives
@pytest.fixture(scope="module")
def fivebar_problem():
    mech = load_fivebar()
    q_f = example_configurations(mech)["example1_q_F"].q
    return SwitchProblem(mech, np.zeros(8), np.r_[q_f, np.zeros(4)], horizon=1.5)


@pytest.mark.parametrize("method", [Method.PROJECTION, Method.PLAIN], ids=lambda m: m.value)
def test_custom_derivatives_match_casadi_ad(fivebar_problem, method):
    """jac_g, grad_f and hess_lag (per-element SX derivatives scattered into global sparse
    matrices) equal CasADi's AD of the assembled nlp Function, at a seeded random point.
    Both are exact, so they must agree to rounding (1e-12 absolute)."""
    nlp = CollocationNLP(fivebar_problem, TranscriptionSettings(method=method, N=3, Nc=4))
    nw, ng = nlp.layout.nw, nlp.ng
    rng = np.random.default_rng(20240521)
    w0 = rng.uniform(-1.0, 1.0, nw)
    lam_f0 = float(rng.uniform(0.5, 2.0))
    lam_g0 = rng.uniform(-1.0, 1.0, ng)

    w = ca.MX.sym("w", nw)
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", ng)
    f, g = nlp.nlp(w, ca.DM.zeros(0, 1))
    ad_jac = ca.Function("ad_jac", [w], [ca.jacobian(g, w)])
    ad_grad = ca.Function("ad_grad", [w], [ca.gradient(f, w)])
    ad_hess = ca.Function("ad_hess", [w, lam_f, lam_g],
                          [ca.triu(ca.hessian(lam_f * f + ca.dot(lam_g, g), w)[0])])

    g_custom, jac_custom = nlp.jac_g(w0, ca.DM.zeros(0, 1))
    f_custom, grad_custom = nlp.grad_f(w0, ca.DM.zeros(0, 1))
    hess_custom = nlp.hess_lag(w0, ca.DM.zeros(0, 1), lam_f0, lam_g0)
    f_ref, g_ref = nlp.nlp(w0, ca.DM.zeros(0, 1))

    assert jac_custom.shape == (ng, nw) and hess_custom.shape == (nw, nw)
    np.testing.assert_allclose(np.array(g_custom), np.array(g_ref), rtol=0, atol=1e-12)
    assert float(f_custom) == pytest.approx(float(f_ref), abs=1e-12)
    jac_ad = np.array(ad_jac(w0))
    hess_ad = np.array(ad_hess(w0, lam_f0, lam_g0))
    assert np.abs(jac_ad).max() > 0.1 and np.abs(hess_ad).max() > 0.1  # not a trivial point
    np.testing.assert_allclose(np.array(jac_custom), jac_ad, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.array(grad_custom).ravel(), np.array(ad_grad(w0)).ravel(),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.array(hess_custom), hess_ad, rtol=0, atol=1e-12)
    assert np.allclose(np.tril(np.array(hess_custom), -1), 0.0)  # upper triangle only
    # every structural nonzero of AD lies inside the declared sparsity
    dense_sp = np.array(ca.DM(nlp.jac_sparsity, 1.0)) != 0
    assert not np.any((jac_ad != 0) & ~dense_sp)
    dense_hsp = np.array(ca.DM(nlp.hess_sparsity, 1.0)) != 0
    assert not np.any((hess_ad != 0) & ~dense_hsp)


def test_element_functions_above_the_cse_limit_are_kept_as_derived(fivebar_problem,
                                                                    monkeypatch):
    """FIVEBAR_PIN_CSE_MAX_INSTRUCTIONS below the five-bar's element sizes: the element
    functions skip CSE (more instructions) and give the same numbers to rounding (1e-12)."""
    settings = TranscriptionSettings(N=3, Nc=4)
    with_cse = CollocationNLP(fivebar_problem, settings)
    monkeypatch.setenv("FIVEBAR_PIN_CSE_MAX_INSTRUCTIONS", "100")
    plain = CollocationNLP(fivebar_problem, settings)
    assert plain._f_hess.n_instructions() > 1.1 * with_cse._f_hess.n_instructions()  # 6872, 5762
    rng = np.random.default_rng(7)
    w0 = rng.uniform(-1.0, 1.0, with_cse.layout.nw)
    lam_g0 = rng.uniform(-1.0, 1.0, with_cse.ng)
    p0 = ca.DM.zeros(0, 1)
    np.testing.assert_allclose(np.array(plain.hess_lag(w0, p0, 1.3, lam_g0)),
                               np.array(with_cse.hess_lag(w0, p0, 1.3, lam_g0)), rtol=0,
                               atol=1e-12)
    np.testing.assert_allclose(np.array(plain.jac_g(w0, p0)[1]),
                               np.array(with_cse.jac_g(w0, p0)[1]), rtol=0, atol=1e-12)
    monkeypatch.setenv("FIVEBAR_PIN_CSE_MAX_INSTRUCTIONS", "many")
    with pytest.raises(ValueError, match="FIVEBAR_PIN_CSE_MAX_INSTRUCTIONS"):
        CollocationNLP(fivebar_problem, settings)


def test_projection_rows_of_the_fivebar(fivebar_problem):
    """Projection adds mu (2 nc) per element and drops Eq. (20) for the fixed x_N."""
    proj = CollocationNLP(fivebar_problem, TranscriptionSettings(Method.PROJECTION, N=3, Nc=4))
    plain = CollocationNLP(fivebar_problem, TranscriptionSettings(Method.PLAIN, N=3, Nc=4))
    assert proj.layout.n_mu == 4 and plain.layout.n_mu == 0
    assert proj.layout.nw - plain.layout.nw == 3 * 4
    # per element: proj (8) + manifold (4) + jump (8) vs plain proj (8); last manifold dropped;
    # plain holds x_N along the goal's tangent space only: 2 (nv - nc) = 4 goal rows
    assert proj.ng - plain.ng == 3 * (4 + 8) - 4 - 4
    assert plain.tangent_goal and not proj.tangent_goal
    assert proj.group_rows("manifold") == slice(proj.group_rows("proj").stop,
                                                proj.group_rows("proj").stop + 4)
    with pytest.raises(KeyError):
        plain.group_rows("manifold")


@pytest.mark.parametrize("scheme,per_row", [(CollocationScheme.RADAU, 2),
                                            (CollocationScheme.LEGENDRE, 2 + 4)])
def test_jump_rows_of_radau_use_the_last_collocation_state(fivebar_problem, scheme, per_row):
    """Radau: the jump row x_{k+1} - X_kNc has 2 nonzeros (X_kNc stands for x~_{k+1}, Eq. 16 at
    tau = 1). Legendre keeps the Eq. (18) sum: x_{k+1}, x_k and the Nc = 4 point derivatives
    (v for q rows, a for v rows) of the same coordinate."""
    nlp = CollocationNLP(fivebar_problem, TranscriptionSettings(N=2, Nc=4, scheme=scheme))
    rows = nlp.group_rows("jump")
    counts = np.array(ca.DM(nlp._sp_jac, 1.0))[rows].astype(bool).sum(axis=1)
    assert counts.tolist() == [per_row] * 8


# ---------------------------------------------------------------------- layout
@pytest.mark.parametrize("n,m,nc,N,Nc,n_mu", [(4, 2, 2, 3, 4, 4), (4, 2, 2, 5, 3, 0),
                                               (1, 1, 0, 4, 2, 0), (3, 1, 3, 2, 1, 6)])
def test_layout_pack_unpack_round_trip(n, m, nc, N, Nc, n_mu):
    lay = Layout(n, m, nc, N, Nc, n_mu)
    rng = np.random.default_rng(7)
    w = rng.standard_normal(lay.nw)
    parts = lay.unpack(w)
    assert parts["x"].shape == (N + 1, 2 * n)
    assert parts["X"].shape == (N, Nc, 2 * n) and parts["a"].shape == (N, Nc, n)
    assert parts["tau"].shape == (N, Nc, m) and parts["lam"].shape == (N, Nc, nc)
    assert parts["mu"].shape == (N, n_mu)
    w2 = lay.pack(parts["x"], parts["X"], parts["a"], parts["tau"], parts["lam"], parts["mu"])
    assert np.array_equal(w2, w)  # exact: every entry of w belongs to exactly one array
    again = lay.unpack(w2)
    for key, value in parts.items():
        assert np.array_equal(again[key], value), key
    # the index maps tile w exactly once
    hits = np.zeros(lay.nw, int)
    for k in range(N + 1):
        hits[lay.knot(k)] += 1
    for k in range(N):
        for j in range(Nc):
            hits[lay.point(k, j): lay.point(k, j) + lay.stage] += 1
        hits[lay.mu(k)] += 1
    assert np.all(hits == 1)
    assert lay.nz == lay.nx + lay.stride

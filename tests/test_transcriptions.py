"""Every registered transcription (fivebar_pin.ocp.transcriptions) on a closed double
pendulum with a known solution, plus what distinguishes them on the paper's five-bar.

The known answer. A double pendulum (crank of length L on joint j1, coupler of length D on
j2) whose tip is pinned to a rocker of length L on j3 at distance D: a parallelogram, in a
plane with no gravity. Its coupler translates, so the kinetic energy is
1/2 (I1 + I3 + m2 L^2) theta_dot^2 with constant inertia: about the crank angle theta the
mechanism is a double integrator, I_eff theta'' = u. Rest to rest by Theta in T, minimum
int u^2 dt: u = I_eff Theta (6/T^2 - 12 t/T^3), cost 12 I_eff^2 Theta^2 / T^3. Every joint
angle is linear in theta (q = theta [1, -1, 1]), so the optimal trajectory is a cubic and every
transcription represents it exactly with Nc >= 3: the discrete optimum IS the closed form
(the argument of test_transcription.test_double_integrator_known_answer), drift-free.
"""

from __future__ import annotations

import numpy as np
import pytest

from fivebar_pin.mechanism import Mechanism
from fivebar_pin.ocp.collocation import CollocationScheme
from fivebar_pin.ocp.problem import SwitchProblem
from fivebar_pin.ocp.solve import SolverOptions, solve_nlp
from fivebar_pin.ocp.transcription import CollocationNLP, Method, TranscriptionSettings
from fivebar_pin.ocp.transcriptions import TRANSCRIPTIONS, transcription_names
from fivebar_pin.planner import plan_switch

L, D = 0.3, 0.4  # [m] crank / rocker, coupler
M1, M2, M3, IC = 1.0, 0.5, 0.8, 0.01  # [kg], [kg m^2] about each centre of mass
I_EFF = (IC + M1 * (L / 2) ** 2) + (IC + M3 * (L / 2) ** 2) + M2 * L**2

PARALLELOGRAM = f"""<?xml version="1.0"?>
<robot name="parallelogram">
  <link name="base"/>
  <link name="crank"><inertial><origin xyz="0 {L / 2} 0"/><mass value="{M1}"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="{IC}"/></inertial></link>
  <link name="coupler"><inertial><origin xyz="{D / 2} 0 0"/><mass value="{M2}"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="{IC}"/></inertial></link>
  <link name="rocker"><inertial><origin xyz="0 {L / 2} 0"/><mass value="{M3}"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="{IC}"/></inertial></link>
  <joint name="j1" type="continuous"><parent link="base"/><child link="crank"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/></joint>
  <joint name="j2" type="continuous"><parent link="crank"/><child link="coupler"/>
    <origin xyz="0 {L} 0"/><axis xyz="0 0 1"/></joint>
  <joint name="j3" type="continuous"><parent link="base"/><child link="rocker"/>
    <origin xyz="{D} 0 0"/><axis xyz="0 0 1"/></joint>
  <loop_constraint name="pin">
    <parent link="coupler"/><parent_origin xyz="{D} 0 0"/>
    <child link="rocker"/><child_origin xyz="0 {L} 0"/>
  </loop_constraint>
  <transmission name="t1"><joint name="j1"/><actuator name="m1"/></transmission>
</robot>
"""
THETA, T = np.pi / 3, 1.0  # crank from -30 to +30 deg about the upright, in 1 s
COST = 12 * I_EFF**2 * THETA**2 / T**3  # [J] with R/Kt^2 = 1


@pytest.fixture(scope="module")
def parallelogram(tmp_path_factory) -> Mechanism:
    path = tmp_path_factory.mktemp("parallelogram") / "parallelogram.urdf"
    path.write_text(PARALLELOGRAM)
    return Mechanism.from_urdf(path, gravity=(0, 0, 0))


@pytest.fixture(scope="module")
def problem(parallelogram) -> SwitchProblem:
    a = THETA / 2
    return SwitchProblem(parallelogram, np.r_[-a, a, -a, 0, 0, 0], np.r_[a, -a, a, 0, 0, 0],
                         horizon=T)


def test_the_registry_names_every_method():
    assert transcription_names() == ("projection", "plain", "basic", "baumgarte", "local")
    assert Method("basic") is Method.PLAIN is Method.BASIC
    assert set(TRANSCRIPTIONS) == {Method.PROJECTION, Method.PLAIN, Method.BAUMGARTE,
                                   Method.LOCAL}


def test_parallelogram_is_a_one_dof_loop(parallelogram):
    assert (parallelogram.nv, parallelogram.n_constraints, parallelogram.n_actuated) == (3, 2, 1)


CASES = [(m, s) for m in ("projection", "plain", "baumgarte", "local")
         for s in (CollocationScheme.RADAU, CollocationScheme.LEGENDRE)]


@pytest.mark.parametrize("method,scheme", CASES, ids=[f"{m}-{s.value}" for m, s in CASES])
def test_every_transcription_finds_the_closed_form(problem, method, scheme):
    """N = 5, Nc = 3, from a linear guess: the closed-form optimum to IPOPT's tolerance
    (cost 1e-6 relative, torques and angles 1e-6 absolute), on the manifold."""
    settings = TranscriptionSettings(method=Method(method), N=5, Nc=3, scheme=scheme)
    result = plan_switch(problem, settings, guess="linear", quiet=True)
    s = result.summary
    assert s["solved"], s["status"]
    assert s["accepted"], s["rejection_reasons"]
    assert s["joule_energy_J"] == pytest.approx(COST, rel=1e-6)
    tp = result.t_points
    u_star = I_EFF * THETA * (6 / T**2 - 12 * tp / T**3)
    np.testing.assert_allclose(result.tau_points[..., 0], u_star, rtol=0, atol=1e-6)
    t = result.t
    theta = -THETA / 2 + THETA * (3 * (t / T) ** 2 - 2 * (t / T) ** 3)
    np.testing.assert_allclose(result.q, theta[:, None] * [1, -1, 1], rtol=0, atol=1e-6)
    assert s["r_p_max_m"] < 1e-9 and s["r_v_max_mps"] < 1e-9


@pytest.fixture(scope="module")
def fivebar_example1():
    from fivebar_pin.examples import example_configurations, load_fivebar

    mech = load_fivebar()
    q_f = example_configurations(mech)["example1_q_F"].q
    return SwitchProblem(mech, np.zeros(8), np.r_[q_f, np.zeros(4)], horizon=1.5)


def test_baumgarte_rows_and_gains(fivebar_example1):
    """Baumgarte changes only the acceleration rows: same layout and row count as basic,
    and with zero gains the very same constraint values."""
    rng = np.random.default_rng(5)
    basic = CollocationNLP(fivebar_example1, TranscriptionSettings(Method.PLAIN, N=2, Nc=3))
    zero = CollocationNLP(fivebar_example1, TranscriptionSettings(
        Method.BAUMGARTE, N=2, Nc=3, baumgarte_alpha=0.0, baumgarte_beta=0.0))
    bordalba = CollocationNLP(fivebar_example1, TranscriptionSettings(Method.BAUMGARTE, N=2,
                                                                      Nc=3))
    assert basic.layout.nw == bordalba.layout.nw and basic.ng == bordalba.ng
    w = rng.uniform(-1, 1, basic.layout.nw)
    g_basic, g_zero, g_b = (np.array(n.nlp(w, [])[1]).ravel() for n in (basic, zero, bordalba))
    np.testing.assert_array_equal(g_basic, g_zero)
    assert np.max(np.abs(g_b - g_basic)) > 1e-3
    with pytest.raises(ValueError, match="baumgarte_alpha"):
        TranscriptionSettings(method=Method.BAUMGARTE, baumgarte_alpha=-1.0)


def test_local_charts_keep_every_state_on_the_manifold(fivebar_example1):
    """Local coordinates on Example 1 (N = 20): knots AND collocation states satisfy the
    closure to rounding (basic's drift by ~1e-8 m; projection's collocation states by ~1e-6);
    charts come from the guess's knots (2n x 2(n - nc) = 8 x 4 per element)."""
    from fivebar_pin.dynamics import SymbolicDynamics

    result = plan_switch(fivebar_example1, TranscriptionSettings(Method.LOCAL, N=20, Nc=4),
                         quiet=True)
    s = result.summary
    assert s["accepted"], s["rejection_reasons"]
    fc = SymbolicDynamics(fivebar_example1.mechanism).constraint_expr_fun()
    drift = max(np.max(np.abs(np.array(fc(x)))) for x in result.X_points.reshape(-1, 8))
    assert drift < 1e-12
    assert s["joule_energy_J"] == pytest.approx(0.1601, abs=5e-4)
    assert s["max_projection_jump"] <= 1e-4 * (1 + 1e-6)


def test_local_parameters_are_tangent_bases(fivebar_example1):
    nlp = CollocationNLP(fivebar_example1, TranscriptionSettings(Method.LOCAL, N=3, Nc=3))
    from fivebar_pin.ocp.guess import automatic_guess

    w0 = automatic_guess(nlp).w
    p = nlp.parameters(w0).reshape(3, 8 * 4)
    dfc = nlp.dynamics_constraint_jacobian_fun()
    x = nlp.layout.unpack(w0)["x"]
    for k in range(3):
        U = p[k].reshape(8, 4, order="F")
        np.testing.assert_allclose(U.T @ U, np.eye(4), atol=1e-12)
        np.testing.assert_allclose(np.array(dfc(x[k])) @ U, 0.0, atol=1e-12)
    out = solve_nlp(nlp, w0, SolverOptions(progress=False))
    assert out.success, out.status


@pytest.mark.parametrize("method", ["projection", "plain", "baumgarte", "local"])
def test_boundary_states_in_motion_known_answer(parallelogram, method):
    """Start and goal in motion: crank rates a = 0.5 and b = -0.3 rad/s (actuated rates; the
    passive ones follow from J v = 0: v = theta_dot [1, -1, 1]). The optimum is still
    u = I_eff (c0 + c1 t) with theta(t) = theta_0 + a t + c0 t^2/2 + c1 t^3/6,
    3 c0 + c1 = 6 (Theta - a), 2 c0 + c1 = 2 (b - a) (T = 1 s), cost
    I_eff^2 (c0^2 + c0 c1 + c1^2/3): a cubic again, exact for every transcription."""
    from fivebar_pin.ocp.problem import with_velocity

    a_rate, b_rate, half = 0.5, -0.3, THETA / 2
    start, lab = with_velocity(parallelogram, np.r_[-half, half, -half, 0, 0, 0], [a_rate])
    goal, _ = with_velocity(parallelogram, np.r_[half, -half, half, 0, 0, 0], [b_rate])
    np.testing.assert_allclose(start[3:], a_rate * np.array([1, -1, 1]), atol=1e-12)
    assert lab["how"].startswith("actuated rates")
    c0 = 6 * (THETA - a_rate) - 2 * (b_rate - a_rate)
    c1 = 2 * (b_rate - a_rate) - 2 * c0
    cost = I_EFF**2 * (c0**2 + c0 * c1 + c1**2 / 3)
    problem = SwitchProblem(parallelogram, start, goal, horizon=T)
    result = plan_switch(problem, TranscriptionSettings(method=Method(method), N=5, Nc=3),
                         guess="linear", quiet=True)
    assert result.summary["accepted"], result.summary["rejection_reasons"]
    assert result.summary["joule_energy_J"] == pytest.approx(cost, rel=1e-6)
    np.testing.assert_allclose(result.tau_points[..., 0], I_EFF * (c0 + c1 * result.t_points),
                               atol=1e-6)


def test_joint_rates_are_projected_onto_the_manifold(parallelogram):
    """nv joint rates off J v = 0 move to the nearest rates on it (minimum-norm change);
    a wrong count is a ProblemError naming both accepted counts."""
    from fivebar_pin.errors import ProblemError
    from fivebar_pin.ocp.problem import with_velocity

    x0 = np.zeros(6)
    x, lab = with_velocity(parallelogram, x0, [1.0, 0.0, 0.0])
    J = parallelogram.closure_jacobian(x0[:3])
    assert np.max(np.abs(J @ x[3:])) < 1e-14
    # the change is orthogonal to the allowed motions [1, -1, 1]
    assert abs(np.dot(x[3:] - [1, 0, 0], [1, -1, 1])) < 1e-12
    assert lab["change"] == pytest.approx(np.max(np.abs(x[3:] - [1, 0, 0])))
    with pytest.raises(ProblemError, match="give 3 joint rates .* or 1 actuated rates"):
        with_velocity(parallelogram, x0, [1.0, 2.0])


@pytest.mark.parametrize("method", ["plain", "baumgarte"])
def test_drifting_methods_hold_the_goal_along_its_tangent_space(fivebar_example1, method):
    """Basic and Baumgarte cannot control their drift, so x_N is held only along the goal's
    tangent space (Bordalba's nullspace goal): Z^T (x_N - x_goal) = 0 to the constraint
    tolerance, while the normal part, the drift, is left free and is not zero (N = 20:
    measured max |x_N - x_goal| 2.7e-5 for basic, 1.2e-5 with Baumgarte's gains)."""
    nlp = CollocationNLP(fivebar_example1, TranscriptionSettings(Method(method), N=20, Nc=4))
    assert nlp.tangent_goal and nlp._goal_basis.shape == (8, 4)
    result = plan_switch(fivebar_example1, TranscriptionSettings(Method(method), N=20, Nc=4),
                         quiet=True)
    assert result.summary["solved"], result.summary["status"]
    gap = result.x[-1] - fivebar_example1.x_goal
    np.testing.assert_allclose(nlp._goal_basis.T @ gap, 0.0, atol=1e-10)
    assert 1e-7 < np.max(np.abs(gap)) < 1e-4


@pytest.mark.parametrize("method, fast, most", [(Method.PLAIN, False, 60),
                                                (Method.BAUMGARTE, False, 60),
                                                (Method.PROJECTION, True, 12)])
def test_the_drifting_methods_keep_the_kkt_refinement(fivebar_example1, method, fast, most):
    """IPOPT's fast step (the default since stop 10, validated on the projection method)
    had made basic and Baumgarte take 169 and 293 iterations for Example 1 at N = 100,
    against 35 and 30 with the refinement (docs/performance.md, stop 15). They keep the
    refinement now, and their summaries say which step was taken."""
    result = plan_switch(fivebar_example1, TranscriptionSettings(method=method, N=100),
                         quiet=True)
    s = result.summary
    assert s["accepted"] and s["solver_options"]["fast_step"] is fast
    assert s["iterations"] <= most  # measured 35 / 30 / 10
    assert s["joule_energy_J"] == pytest.approx(0.160132, abs=1e-6)

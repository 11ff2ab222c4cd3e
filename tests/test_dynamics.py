"""SymbolicDynamics of the paper's five-bar, tested two ways (STYLE.md habit 9).

1. Against an independent hand derivation in the paper's absolute angles
   (``tests/lagrangian_fivebar.py``: Table I in cm, the NOTES.md mass model, Eqs. 5-8),
   through the coordinate map q_pin = S q_paper.
2. Against Pinocchio's numeric algorithms (rnea, crba, generalized gravity, energies,
   frame Jacobians, proximal constrained dynamics).

Plus the analytic identities (inverse/forward consistency, dE/dt = actuator power on the
manifold), an unforced RK4 simulation, and the paper's statics (Eq. 23, W_IF).

Relative errors are ``max|got - ref| / max|ref|`` (max abs entry of the reference).
The URDF stores masses and centres of mass with 10 significant digits, so the library and the
hand model (exact Table I values) agree to 1e-12 .. 7e-10 relative (measured worst over 50
states: M 2.5e-12, G 1.6e-10, C qd 6.9e-10, where the entries of C qd partly cancel); the
tolerance is 1e-9. With the hand model's parameters rounded the same way the gap falls to
~1e-14 (``test_gap_to_hand_model_is_urdf_rounding``, asserted 1e-12).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import lagrangian_fivebar as ref

REL = 1e-9  # relative tolerance, library vs hand model / vs Pinocchio
N_STATES = 50
SEED = 20240517

# The paper's example configurations (absolute angles [rad], Eq. 22 and Sec. IV-B).
Q_I = np.zeros(4)
Q_F_EX1 = np.array([-3.250, 1.509, -0.789, -1.468])
Q_F_EX2 = np.array([0.204, -3.733, 2.172, -1.181])


# ---------------------------------------------------------------------- helpers
def paper_to_pin(joint_names) -> np.ndarray:
    """S (4, 4) with q_pin = S q_paper, q_paper = [phi, psi, rho, theta] absolute angles.

    Pinocchio's joints: A0 = phi, C = rho - phi (relative), B0 = psi, D = theta - psi.
    """
    rows = {"A0": [1, 0, 0, 0], "C": [-1, 0, 1, 0], "B0": [0, 1, 0, 0], "D": [0, -1, 0, 1]}
    return np.array([rows[name] for name in joint_names], float)


def rel_err(got, want) -> float:
    got, want = np.asarray(got, float), np.asarray(want, float)
    return float(np.max(np.abs(got - want)) / np.max(np.abs(want)))


def vec(dm) -> np.ndarray:
    return np.array(dm, float).ravel()


@pytest.fixture(scope="module")
def S(mech):
    return paper_to_pin(mech.joint_names)


@pytest.fixture(scope="module")
def random_states():
    """N_STATES (q_paper, qd_paper): q uniform in [-pi, pi]^4, qd ~ N(0, 2 rad/s); off-manifold."""
    rng = np.random.default_rng(SEED)
    return [(rng.uniform(-np.pi, np.pi, 4), rng.normal(0.0, 2.0, 4)) for _ in range(N_STATES)]


@pytest.fixture(scope="module")
def manifold_states():
    """N_STATES (q, qd, tau) on the manifold (paper coordinates): q projected onto eta = 0 by
    the hand model's Newton projection, qd onto null(J), tau ~ N(0, 0.5 Nm)."""
    rng = np.random.default_rng(SEED + 1)
    out = []
    while len(out) < N_STATES:
        try:
            q = ref.project(rng.uniform(-np.pi, np.pi, 4))
        except RuntimeError:  # a start that does not converge: draw another
            continue
        qd = ref.project_velocity(q, rng.normal(0.0, 2.0, 4))
        out.append((q, qd, rng.normal(0.0, 0.5, 2)))
    return out


@pytest.fixture(scope="module")
def pin_constrained(mech):
    """Pinocchio's proximal constrained forward dynamics, called directly."""
    model = mech.model
    data = model.createData()
    models = mech.constraint_models()
    datas = [cm.createData() for cm in models]
    pin.initConstraintDynamics(model, data, models, datas)
    settings = pin.ProximalSettings(1e-12, 1e-8, 50)

    def forward(q, v, tau):
        a = pin.constraintDynamics(model, data, q, v, mech.actuation_matrix @ tau, models, datas,
                                   settings)
        return np.array(a)

    return forward


# ---------------------------------------------------------------------- the reference itself
def test_reference_model_is_self_consistent(random_states):
    """The hand model's analytic derivatives vs central differences (h = 1e-6, rel 1e-7), and
    its two Coriolis forms (Kane vs Christoffel symbols, rel 1e-12); eta(0) = 0 exactly."""
    h = 1e-6
    assert np.max(np.abs(ref.closure(np.zeros(4)))) < 1e-17
    for q, qd in random_states[:10]:
        assert rel_err(ref.coriolis_christoffel(q, qd), ref.coriolis(q, qd)) < 1e-12
        m = ref.mass_matrix(q)
        np.testing.assert_allclose(m, m.T, rtol=0, atol=1e-18)
        assert np.all(np.linalg.eigvalsh(m) > 0)
        for k in range(4):
            dq = np.zeros(4)
            dq[k] = h
            fd_m = (ref.mass_matrix(q + dq) - ref.mass_matrix(q - dq)) / (2 * h)
            assert rel_err(ref.mass_matrix_derivative(q, k), fd_m) < 1e-7
            fd_v = (ref.potential_energy(q + dq) - ref.potential_energy(q - dq)) / (2 * h)
            assert abs(ref.gravity(q)[k] - fd_v) < 1e-7 * np.max(np.abs(ref.gravity(q)))
            fd_eta = (ref.closure(q + dq) - ref.closure(q - dq)) / (2 * h)
            assert rel_err(ref.closure_jacobian(q)[:, k], fd_eta) < 1e-7
        fd_jdot = (ref.closure_jacobian(q + h * qd) - ref.closure_jacobian(q - h * qd)) / (2 * h)
        assert rel_err(ref.closure_drift(q, qd), fd_jdot @ qd) < 1e-7


# ---------------------------------------------------------------------- library vs hand model
def test_mass_matrix_matches_hand_model(dyn, S, random_states):
    fun = dyn.mass_matrix_fun()
    worst = max(rel_err(S.T @ np.array(fun(S @ q)) @ S, ref.mass_matrix(q))
                for q, _ in random_states)
    print(f"M: worst relative error {worst:.2e}")
    assert worst < REL


def test_coriolis_matches_hand_model(dyn, S, random_states):
    fun = dyn.coriolis_fun()
    worst = max(rel_err(S.T @ vec(fun(S @ q, S @ qd)), ref.coriolis(q, qd))
                for q, qd in random_states)
    print(f"C qd: worst relative error {worst:.2e}")
    assert worst < REL


def test_gravity_matches_hand_model(dyn, S, random_states):
    fun = dyn.gravity_fun()
    worst = max(rel_err(S.T @ vec(fun(S @ q)), ref.gravity(q)) for q, _ in random_states)
    print(f"G: worst relative error {worst:.2e}")
    assert worst < REL


def test_closure_matches_hand_model(dyn, mech, S, random_states):
    """eta, J_paper = J_pin S and Jdot qd (CasADi), and eta from the numeric Mechanism."""
    eta_f, jac_f, drift_f = dyn.closure_fun(), dyn.closure_jacobian_fun(), dyn.closure_drift_fun()
    worst = np.zeros(4)
    for q, qd in random_states:
        qp, v = S @ q, S @ qd
        worst = np.maximum(worst, [
            rel_err(vec(eta_f(qp)), ref.closure(q)),
            rel_err(mech.closure_residual(qp), ref.closure(q)),
            rel_err(np.array(jac_f(qp)) @ S, ref.closure_jacobian(q)),
            rel_err(vec(drift_f(qp, v)), ref.closure_drift(q, qd)),
        ])
    print(f"eta (casadi, numeric), J, Jdot qd: worst relative errors {worst}")
    assert np.all(worst < REL)


def test_energy_matches_hand_model(dyn, S, random_states):
    fun = dyn.energy_fun()
    for q, qd in random_states:
        e = ref.energy(q, qd)
        scale = ref.kinetic_energy(q, qd) + abs(ref.potential_energy(q))
        assert abs(float(fun(S @ q, S @ qd)) - e) < REL * scale


def test_forward_dynamics_matches_hand_model(dyn, S, manifold_states):
    """Eq. (8): qdd_pin = S qdd_paper and lambda equal (lambda is a world-frame force [N],
    the same in both coordinates since J_paper^T = S^T J_pin^T)."""
    fun = dyn.forward_dynamics_fun()
    worst_a = worst_l = 0.0
    for q, qd, tau in manifold_states:
        xdot, lam = fun(np.concatenate([S @ q, S @ qd]), tau)
        qdd, lam_ref = ref.forward_dynamics(q, qd, tau)
        worst_a = max(worst_a, rel_err(vec(xdot)[4:], S @ qdd))
        worst_l = max(worst_l, rel_err(vec(lam), lam_ref))
        np.testing.assert_allclose(vec(xdot)[:4], S @ qd, rtol=0, atol=1e-15)
    print(f"f(x, tau): worst relative error a {worst_a:.2e}, lambda {worst_l:.2e}")
    assert worst_a < REL and worst_l < REL


def test_gap_to_hand_model_is_urdf_rounding(dyn, S, random_states, monkeypatch):
    """With the hand model's masses and com vectors rounded to the URDF's 10 significant digits,
    M, C qd and G agree to 1e-12 relative (measured ~1e-14): the 1e-10 gaps above are the file's
    rounding, not a modelling difference."""
    def r10(x):
        return float(f"{x:.10g}")

    rounded = []
    for b in ref.BODIES:
        chain = [(k, np.array([r10(x) for x in r])) for k, r in b.chain]
        rounded.append(ref.Body(b.name, r10(b.mass), b.izz, b.base, chain, b.angle))
    monkeypatch.setattr(ref, "BODIES", tuple(rounded))
    m_f, c_f, g_f = dyn.mass_matrix_fun(), dyn.coriolis_fun(), dyn.gravity_fun()
    worst = np.zeros(3)
    for q, qd in random_states:
        worst = np.maximum(worst, [
            rel_err(S.T @ np.array(m_f(S @ q)) @ S, ref.mass_matrix(q)),
            rel_err(S.T @ vec(c_f(S @ q, S @ qd)), ref.coriolis(q, qd)),
            rel_err(S.T @ vec(g_f(S @ q)), ref.gravity(q))])
    print(f"rounded hand model: M, C qd, G worst relative errors {worst}")
    assert np.all(worst < 1e-12)


# ---------------------------------------------------------------------- CasADi vs Pinocchio
def test_rnea_crba_gravity_match_pinocchio(mech, dyn):
    model = mech.model
    data = model.createData()
    rng = np.random.default_rng(SEED + 2)
    rnea_f, m_f, g_f = dyn.inverse_dynamics_fun(), dyn.mass_matrix_fun(), dyn.gravity_fun()
    worst = np.zeros(3)
    for _ in range(N_STATES):
        q, v, a = rng.uniform(-np.pi, np.pi, 4), rng.normal(0, 2, 4), rng.normal(0, 10, 4)
        tau_pin = pin.rnea(model, data, q, v, a).copy()
        m_pin = pin.crba(model, data, q).copy()
        m_pin = np.triu(m_pin) + np.triu(m_pin, 1).T  # Pinocchio fills the upper triangle
        g_pin = pin.computeGeneralizedGravity(model, data, q).copy()
        worst = np.maximum(worst, [rel_err(vec(rnea_f(q, v, a)), tau_pin),
                                   rel_err(np.array(m_f(q)), m_pin),
                                   rel_err(vec(g_f(q)), g_pin)])
    print(f"rnea, crba, gravity vs Pinocchio: worst relative errors {worst}")
    assert np.all(worst < 1e-12)


def test_closure_jacobian_and_drift_match_mechanism(mech, dyn):
    """CasADi J and Jdot v vs the Mechanism's Pinocchio frame-Jacobian / acceleration versions."""
    rng = np.random.default_rng(SEED + 3)
    jac_f, drift_f = dyn.closure_jacobian_fun(), dyn.closure_drift_fun()
    worst = np.zeros(2)
    for _ in range(N_STATES):
        q, v = rng.uniform(-np.pi, np.pi, 4), rng.normal(0, 2, 4)
        worst = np.maximum(worst, [rel_err(np.array(jac_f(q)), mech.closure_jacobian(q)),
                                   rel_err(vec(drift_f(q, v)), mech.closure_drift(q, v))])
    print(f"J, Jdot v vs Mechanism: worst relative errors {worst}")
    assert np.all(worst < 1e-12)


def test_energy_matches_pinocchio(mech, dyn):
    """E = T + V with Pinocchio's convention V = -sum m g . c (so E falls as the payload drops)."""
    model = mech.model
    data = model.createData()
    rng = np.random.default_rng(SEED + 4)
    e_f = dyn.energy_fun()
    for _ in range(N_STATES):
        q, v = rng.uniform(-np.pi, np.pi, 4), rng.normal(0, 2, 4)
        kin = pin.computeKineticEnergy(model, data, q, v)
        pot = pin.computePotentialEnergy(model, data, q)
        assert abs(float(e_f(q, v)) - (kin + pot)) < 1e-12 * (abs(kin) + abs(pot))
    # sign: V = +sum m 9.81 y, negative at the reference where every com is below y = 0
    masses_y = sum(b.mass * b.position(np.zeros(4))[1] for b in ref.BODIES)
    assert float(e_f(np.zeros(4), np.zeros(4))) == pytest.approx(9.81 * masses_y, rel=1e-9)
    assert masses_y < 0


def test_mechanism_forward_dynamics_pinocchio(mech, dyn, S, manifold_states):
    """Mechanism.forward_dynamics_pinocchio vs f(x, tau) on the manifold (1e-11 relative, as the
    direct Pinocchio call below achieves)."""
    fun = dyn.forward_dynamics_fun()
    for q, qd, tau in manifold_states:
        qp, v = S @ q, S @ qd
        a = vec(fun(np.concatenate([qp, v]), tau)[0])[4:]
        assert rel_err(mech.forward_dynamics_pinocchio(qp, v, tau), a) < 1e-11


def test_forward_dynamics_matches_pinocchio_proximal(dyn, S, manifold_states, pin_constrained):
    """f(x, tau) vs pin.constraintDynamics (CONTACT_3D loop, proximal mu = 1e-8, 50 iterations)
    at states on the manifold. The regularisation is iterated away (2-3 proximal iterations
    reach the exact KKT solution): measured worst 9e-15 relative; asserted 1e-11."""
    fun = dyn.forward_dynamics_fun()
    worst = 0.0
    for q, qd, tau in manifold_states:
        qp, v = S @ q, S @ qd
        a = vec(fun(np.concatenate([qp, v]), tau)[0])[4:]
        worst = max(worst, rel_err(pin_constrained(qp, v, tau), a))
    print(f"f(x, tau) vs Pinocchio proximal: worst relative error {worst:.2e}")
    assert worst < 1e-11


# ---------------------------------------------------------------------- identities
def test_inverse_forward_consistency(dyn, S, manifold_states):
    """tau, lambda from constrained_inverse_dynamics_fun at (q, v, a = f(x, tau)) recover tau and
    f's lambda to 1e-9 relative, at the 50 manifold states."""
    fwd, inv = dyn.forward_dynamics_fun(), dyn.constrained_inverse_dynamics_fun()
    worst = np.zeros(2)
    for q, qd, tau in manifold_states:
        qp, v = S @ q, S @ qd
        xdot, lam = fwd(np.concatenate([qp, v]), tau)
        tau_back, lam_back = inv(qp, v, vec(xdot)[4:])
        err = [rel_err(vec(tau_back), tau), rel_err(vec(lam_back), vec(lam))]
        if max(err) > max(worst):
            print(f"worst so far {err} at q_paper={q!r}, qd_paper={qd!r}, tau={tau!r}")
        worst = np.maximum(worst, err)
    print(f"inverse/forward: worst relative errors tau, lambda {worst}")
    assert np.all(worst < REL)


def test_inverse_dynamics_exact_at_well_conditioned_states(dyn, S, manifold_states):
    """The same round trip restricted to states with cond([B J^T]) < 100 (so the normal-equation
    loss above stays below 1e-9): at least 10 such states; and at q_I = 0 at rest."""
    fwd, inv = dyn.forward_dynamics_fun(), dyn.constrained_inverse_dynamics_fun()
    used = 0
    for q, qd, tau in manifold_states:
        qp, v = S @ q, S @ qd
        basis = np.hstack([ref.ACTUATION, ref.closure_jacobian(q).T])
        if np.linalg.cond(basis) >= 100:
            continue
        used += 1
        xdot, lam = fwd(np.concatenate([qp, v]), tau)
        tau_back, lam_back = inv(qp, v, vec(xdot)[4:])
        assert rel_err(vec(tau_back), tau) < REL
        assert rel_err(vec(lam_back), vec(lam)) < REL
    assert used >= 10


def test_implicit_dynamics_vanishes_at_forward_solution(dyn, S, manifold_states):
    """implicit_dynamics_fun(q, v, a, tau, lambda) = 0 (1e-9 relative) at a, lambda = f(x, tau):
    the forward, implicit (collocation) and Eq. (7) sign conventions agree."""
    fwd, imp, rnea = (dyn.forward_dynamics_fun(), dyn.implicit_dynamics_fun(),
                      dyn.inverse_dynamics_fun())
    worst = 0.0
    for q, qd, tau in manifold_states:
        qp, v = S @ q, S @ qd
        xdot, lam = fwd(np.concatenate([qp, v]), tau)
        a = vec(xdot)[4:]
        r_dyn, r_acc = imp(qp, v, a, tau, lam)
        worst = max(worst, np.max(np.abs(vec(r_dyn))) / np.max(np.abs(vec(rnea(qp, v, a)))),
                    np.max(np.abs(vec(r_acc))) / np.max(np.abs(a)))
        # and a wrong lambda sign is caught
        r_bad, _ = imp(qp, v, a, tau, -lam)
        assert np.max(np.abs(vec(r_bad))) > 1e-3 * np.max(np.abs(vec(lam)))
    print(f"implicit dynamics residual at f(x, tau): worst relative {worst:.2e}")
    assert worst < REL


def test_energy_rate_equals_actuator_power(mech, dyn, S, manifold_states):
    """dE/dt along f(x, tau) = tau . v_actuated on the manifold (J v = 0 removes lambda . J v).

    Relative to the largest term of the balance, max(|v.M a|, |v.C v|, |v.G|, |tau.v_act|)."""
    fwd, rate, m_f, c_f, g_f = (dyn.forward_dynamics_fun(), dyn.energy_rate_fun(),
                                dyn.mass_matrix_fun(), dyn.coriolis_fun(), dyn.gravity_fun())
    idx = mech.actuated_indices()
    worst = 0.0
    for q, qd, tau in manifold_states:
        qp, v = S @ q, S @ qd
        a = vec(fwd(np.concatenate([qp, v]), tau)[0])[4:]
        power = float(tau @ v[idx])
        scale = max(abs(v @ np.array(m_f(qp)) @ a), abs(v @ vec(c_f(qp, v))),
                    abs(v @ vec(g_f(qp))), abs(power))
        worst = max(worst, abs(float(rate(qp, v, a)) - power) / scale)
    print(f"dE/dt - tau.v: worst relative error {worst:.2e}")
    assert worst < REL


def test_unforced_rk4_conserves_energy_and_closure(dyn, S):
    """x_dot = f(x, 0), fixed-step RK4, 1 s, from q_I = 0 with qd = proj_null(J)[3, -2, 0, 0] rad/s
    (gravity on; the mechanism swings through |v| up to ~7 rad/s).

    Measured (h = 1e-3): max |E(t) - E(0)| = 7.1e-10 J, max |eta| = 1.0e-10 m,
    max |J v| = 1.5e-10 m/s; with h = 5e-4 they drop 15.7x, 16x, 16x (RK4 is 4th order: 2^4 = 16),
    so the drift is the integrator's truncation error, not a modelling error (an energy or
    closure error in f would not converge at order 4). The index-3 DAE (Eq. 8 with no
    stabilisation) lets eta and J v drift at the same order. Asserted: 10x the measurements,
    and the error ratio between h and h/2 in [10, 24].
    """
    fwd, e_f = dyn.forward_dynamics_fun(), dyn.energy_fun()
    eta_f, jac_f = dyn.closure_fun(), dyn.closure_jacobian_fun()
    q0 = np.zeros(4)
    qd0 = ref.project_velocity(q0, np.array([3.0, -2.0, 0.0, 0.0]))
    tau = np.zeros(2)

    def f(x):
        return vec(fwd(x, tau)[0])

    def run(h):
        x = np.concatenate([S @ q0, S @ qd0])
        e0 = float(e_f(x[:4], x[4:]))
        drift = np.zeros(3)
        for _ in range(int(round(1.0 / h))):
            k1 = f(x)
            k2 = f(x + h / 2 * k1)
            k3 = f(x + h / 2 * k2)
            k4 = f(x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            drift = np.maximum(drift, [abs(float(e_f(x[:4], x[4:])) - e0),
                                       np.linalg.norm(vec(eta_f(x[:4]))),
                                       np.linalg.norm(np.array(jac_f(x[:4])) @ x[4:])])
        return drift, x

    drift, x_end = run(1e-3)
    drift_half, _ = run(5e-4)
    print(f"RK4 1 s: h=1e-3 |dE|, |eta|, |Jv| = {drift}; h=5e-4: {drift_half}; "
          f"ratio {drift / drift_half}")
    assert np.max(np.abs(x_end[4:])) > 1.0  # it really moved
    assert drift[0] < 1e-8  # [J]
    assert drift[1] < 1e-9  # [m]
    assert drift[2] < 1.5e-9  # [m/s]
    assert np.all((drift / drift_half > 10) & (drift / drift_half < 24))


# ---------------------------------------------------------------------- the paper's statics
@pytest.fixture(scope="module")
def projected_targets():
    """The paper's q_F (3 decimals, off the manifold by ~0.4 / 0.2 mm) projected onto eta = 0."""
    out = {}
    for name, q in (("ex1", Q_F_EX1), ("ex2", Q_F_EX2)):
        qp = ref.project(q)
        out[name] = qp
        print(f"{name}: |eta(q_F)| = {np.linalg.norm(ref.closure(q)):.3e} m, projection moved "
              f"|dq| = {np.linalg.norm(qp - q):.3e} rad: {qp}")
    return out


def test_statics_at_q_I(dyn, S):
    """Eq. (23): tau_I = [-0.47, 0.13] Nm (paper); the model gives [-0.4534, 0.1347]."""
    tau, lam = dyn.static_torques(S @ Q_I)
    tau_ref, lam_ref = ref.static_torques(Q_I)
    print(f"tau_I = {tau} Nm (hand model {tau_ref}), lambda = {lam} N")
    assert rel_err(tau, tau_ref) < REL and rel_err(lam, lam_ref) < REL
    np.testing.assert_allclose(tau, [-0.47, 0.13], rtol=0, atol=0.03)
    np.testing.assert_allclose(tau, [-0.4534, 0.1347], rtol=0, atol=1e-4)


def test_statics_example_1(dyn, S, projected_targets):
    """Eq. (23): tau_F = [0.21, 0.04] Nm and an 80 % drop in holding Joule power (paper);
    the model gives [0.2041, 0.0356] Nm and 80.8 %."""
    q_f = projected_targets["ex1"]
    assert np.linalg.norm(q_f - Q_F_EX1) < 0.01  # moved ~6.9e-3 rad: same configuration
    tau_f, _ = dyn.static_torques(S @ q_f)
    tau_i, _ = dyn.static_torques(S @ Q_I)
    assert rel_err(tau_f, ref.static_torques(q_f)[0]) < REL
    drop = 1.0 - (tau_f @ tau_f) / (tau_i @ tau_i)
    print(f"tau_F = {tau_f} Nm, Joule power drop {100 * drop:.1f} %")
    np.testing.assert_allclose(tau_f, [0.21, 0.04], rtol=0, atol=0.03)
    np.testing.assert_allclose(tau_f, [0.2041, 0.0356], rtol=0, atol=1e-4)
    assert 0.75 <= drop <= 0.85
    assert drop == pytest.approx(0.808, abs=1e-3)


def test_work_example_2(dyn, S, projected_targets):
    """W_IF = E_F - E_I at rest = 1.24 J (paper, Sec. IV-B); the model gives 1.2353 J.
    (Example 1's W_IF is 0.0499 J in this model vs 0.062 J in the paper: reported in
    NOTES.md as an unexplained gap, asserted here at its model value.)"""
    e_f = dyn.energy_fun()
    zero = np.zeros(4)
    e_i = float(e_f(S @ Q_I, zero))
    w2 = float(e_f(S @ projected_targets["ex2"], zero)) - e_i
    w1 = float(e_f(S @ projected_targets["ex1"], zero)) - e_i
    w2_ref = ref.potential_energy(projected_targets["ex2"]) - ref.potential_energy(Q_I)
    print(f"W_IF: example 2 {w2:.4f} J (paper 1.24), example 1 {w1:.4f} J (paper 0.062)")
    assert abs(w2 - w2_ref) < REL * abs(w2_ref)
    assert abs(w2 - 1.24) < 0.02
    assert w2 == pytest.approx(1.2353, abs=1e-4)
    assert w1 == pytest.approx(0.0499, abs=1e-4)


# ---------------------------------------------------------------------- loop-frame kinematics
# closure_rates_expr: J v and J a + Jdot v from one forward pass at the acceleration level
# (issue 13), on every shipped model with loops: planar point loops (five-bar, 3-RRR), spatial
# point loops (Delta, RSSR) and a 6-row weld (dual-Panda). The other loop kinds (spatial
# revolute and prismatic loop joints, planar weld, slider-crank, couplings) are checked against
# finite differences and the numeric formulas in tests/test_formats_dynamics.py.
from pathlib import Path  # noqa: E402

import casadi as ca  # noqa: E402

from fivebar_pin.dynamics import SymbolicDynamics  # noqa: E402
from fivebar_pin.mechanism import Mechanism  # noqa: E402

MODELS = Path(__file__).resolve().parents[1] / "models"
RATE_MODELS = ("fivebar", "three_rrr", "delta", "rssr", "dual_panda")
RATE_TOL = 1e-12  # relative to max(1, |reference|); measured worst vs the old formulas 3.1e-15 (dual-Panda)


@pytest.fixture(scope="module")
def rate_models():
    cache = {}

    def get(name):
        if name not in cache:
            mech = Mechanism.from_urdf(MODELS / f"{name}.urdf", gravity=(0.0, 0.0, -9.81))
            cache[name] = (mech, SymbolicDynamics(mech))
        return cache[name]

    return get


def _random_qva(nv, rng):
    """(q, v, a) off the manifold: the identities hold for any state."""
    return rng.uniform(-np.pi, np.pi, nv), rng.normal(0.0, 2.0, nv), rng.normal(0.0, 5.0, nv)


@pytest.mark.parametrize("name", RATE_MODELS)
def test_closure_rates_equal_the_derivatives_of_eta(rate_models, name):
    """J v and J a + Jdot v from the forward pass equal the earlier formulas (J = d eta/dq,
    Jdot v = d(J v)/dq v) at 20 random states, and J = d(J v)/dv equals d eta/dq."""
    mech, dyn = rate_models(name)
    q, v, a = dyn._q, dyn._v, dyn._a
    new = ca.Function("new", [q, v, a], [*dyn.closure_rates_expr(q, v, a),
                                         dyn.closure_jacobian_expr(q)])
    old = ca.Function("old", [q, v, a], [*dyn.closure_rates_by_differentiation(q, v, a),
                                         ca.jacobian(dyn.closure_expr(q), q)])
    rng = np.random.default_rng(SEED + 7)
    for _ in range(20):
        state = _random_qva(mech.nv, rng)
        for got, want in zip(new(*state), old(*state), strict=True):
            got, want = np.array(got), np.array(want)
            assert np.max(np.abs(got - want)) <= RATE_TOL * max(1.0, np.max(np.abs(want)))


def _pinocchio_frame_motion(mech, jid, placement, q, v, a):
    """Pinocchio's world-aligned velocity, classical and spatial acceleration of a frame
    fixed in joint jid (placement), after forwardKinematics(q, v, a)."""
    model = mech.model.copy()
    fid = model.addFrame(pin.Frame("probe", jid, placement, pin.FrameType.OP_FRAME))
    data = model.createData()
    pin.forwardKinematics(model, data, q, v, a)
    pin.updateFramePlacements(model, data)
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    vel = pin.getFrameVelocity(model, data, fid, lwa)
    return {"R": data.oMf[fid].rotation, "p": data.oMf[fid].translation,
            "w": vel.angular, "pd": vel.linear,
            "pdd": pin.getFrameClassicalAcceleration(model, data, fid, lwa).linear,
            "al": pin.getFrameAcceleration(model, data, fid, lwa).angular}


@pytest.mark.parametrize("name", RATE_MODELS)
def test_loop_frame_motions_match_pinocchio(rate_models, name):
    """Each loop frame's world pose, angular velocity, origin velocity, angular and classical
    origin acceleration from the symbolic forward pass equal Pinocchio's
    getFrameVelocity / getFrameAcceleration / getFrameClassicalAcceleration
    (LOCAL_WORLD_ALIGNED) at 5 random states, 1e-12 relative."""
    mech, dyn = rate_models(name)
    q, v, a = dyn._q, dyn._v, dyn._a
    joints = dyn._world_motions(q, v, a)
    keys = ("R", "p", "w", "pd", "al", "pdd")
    outs = []
    for lc in mech.loops:
        for jid, pl in ((lc.joint1, lc.placement1), (lc.joint2, lc.placement2)):
            m = dyn._frame_motion(joints[jid], pl, True)
            outs += [m[k] for k in keys]
    fun = ca.Function("frames", [q, v, a], outs)
    rng = np.random.default_rng(SEED + 8)
    for _ in range(5):
        state = _random_qva(mech.nv, rng)
        got = iter(fun(*state))
        for lc in mech.loops:
            for jid, pl in ((lc.joint1, lc.placement1), (lc.joint2, lc.placement2)):
                want = _pinocchio_frame_motion(mech, jid, pl, *state)
                for k in keys:
                    g = np.array(next(got)).reshape(np.shape(want[k]))
                    scale = max(1.0, np.max(np.abs(want[k])))
                    assert np.max(np.abs(g - want[k])) <= RATE_TOL * scale, (lc.name, jid, k)


@pytest.mark.parametrize("name", RATE_MODELS)
def test_closure_drift_matches_the_numeric_mechanism(rate_models, name):
    """Jdot v (closure_drift_fun) and J (closure_jacobian_fun) equal Mechanism.closure_drift /
    closure_jacobian (Pinocchio's forwardKinematics and joint Jacobians), 1e-12 relative."""
    mech, dyn = rate_models(name)
    rng = np.random.default_rng(SEED + 9)
    for _ in range(5):
        q, v, _ = _random_qva(mech.nv, rng)
        drift, want = np.array(dyn.closure_drift_fun()(q, v)).ravel(), mech.closure_drift(q, v)
        assert np.max(np.abs(drift - want)) <= RATE_TOL * max(1.0, np.max(np.abs(want)))
        jac, want = np.array(dyn.closure_jacobian_fun()(q)), mech.closure_jacobian(q)
        assert np.max(np.abs(jac - want)) <= RATE_TOL * max(1.0, np.max(np.abs(want)))


def test_dual_panda_weld_rows_are_cheap(rate_models):
    """The acceleration-level weld rows of the dual-Panda (14 joints, 6 rows) in SX
    instructions after CSE, and the instructions of their Hessian: measured 1,525 and 61,131
    (Jacobian-of-J-v formula before: 14,728 and 368,060, docs/performance.md). Bounds 2,500
    and 100,000: a formula that differentiates eta(q) again fails them."""
    mech, dyn = rate_models("dual_panda")
    q, v, a = dyn._q, dyn._v, dyn._a
    _, acc = dyn.closure_rates_expr(q, v, a)
    z = ca.vertcat(q, v, a)
    rows = ca.Function("acc", [z], [acc], {"cse": True})
    mult = ca.SX.sym("l", acc.numel())
    hess = ca.Function("weld_hess", [z, mult], [ca.hessian(ca.dot(mult, acc), z)[0]], {"cse": True})
    print(f"weld rows {rows.n_instructions()} instructions, Hessian {hess.n_instructions()}")
    assert rows.n_instructions() < 2_500
    assert hess.n_instructions() < 100_000


@pytest.mark.parametrize("name", RATE_MODELS)
def test_constraint_jacobian_equals_the_derivative_of_f_c(rate_models, name):
    """constraint_jacobian_fun (J from the loop frames' velocities) = d f_c/dx by CasADi's AD
    of constraint_expr_fun, 1e-12 relative, at 5 random states."""
    mech, dyn = rate_models(name)
    x = ca.SX.sym("x", 2 * mech.nv)
    ad = ca.Function("ad", [x], [ca.jacobian(dyn.constraint_expr_fun()(x), x)])
    rng = np.random.default_rng(SEED + 10)
    for _ in range(5):
        q, v, _ = _random_qva(mech.nv, rng)
        got, want = np.array(dyn.constraint_jacobian_fun()(np.r_[q, v])), np.array(ad(np.r_[q, v]))
        assert np.max(np.abs(got - want)) <= RATE_TOL * max(1.0, np.max(np.abs(want)))

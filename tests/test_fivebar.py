"""Tests of fivebar_pin.fivebar: closed-form kinematics of the paper's five-bar.

Every random test uses a seeded numpy Generator; tolerances are explicit. Angles in rad,
lengths in m (Table I read in centimetres).
"""

from __future__ import annotations

import dataclasses

import itertools
import math

import numpy as np
import pytest

from fivebar_pin import fivebar as fb
from fivebar_pin.errors import AssemblyError, ModelError, ProblemError

G = fb.PAPER_GEOMETRY
Q_I = np.zeros(4)
Q_F_EX1 = np.array([-3.250, 1.509, -0.789, -1.468])  # Eq. (22)
Q_F_EX2 = np.array([0.204, -3.733, 2.172, -1.181])  # Eq. (24)


def _angle(v):
    return math.atan2(v[1], v[0])


def _random_assembled(rng, n, min_input=0.0, min_output=0.0):
    """n assembled configurations from random (phi, psi, branch) (rejection sampling)."""
    out = []
    while len(out) < n:
        phi, psi = rng.uniform(-np.pi, np.pi, size=2)
        branch = int(rng.choice([1, -1]))
        try:
            q = fb.forward_kinematics(phi, psi, branch)
        except AssemblyError:
            continue
        if abs(fb.input_mode_measure(q)) < min_input:
            continue
        if min(abs(m) for m in fb.output_mode_measures(q)) < min_output:
            continue
        out.append(q)
    return out


def _wrapped_diff(a, b):
    return np.abs(fb.wrap_to_reference(np.asarray(a) - np.asarray(b), 0.0))


# ----------------------------------------------------------------------- geometry
def test_paper_geometry_is_table_one_in_centimetres():
    assert np.allclose(G.B0, [0.0, -0.0475], atol=1e-15)
    assert np.allclose(G.C0, [-0.0471, -0.0156], atol=1e-15)
    assert np.allclose(G.D0, [-0.0123, -0.0631], atol=1e-15)
    assert np.allclose(G.F0, [-0.0543, -0.0645], atol=1e-15)
    assert np.allclose(G.P0, [0.0319, -0.1175], atol=1e-15)
    assert G.l_A0C == pytest.approx(math.hypot(0.0471, 0.0156), rel=1e-14)
    assert G.l_DF == pytest.approx(math.hypot(0.0543 - 0.0123, 0.0645 - 0.0631), rel=1e-14)
    k = G.triangle_similarity
    assert np.allclose(k @ (G.P0 - G.C0), G.F0 - G.C0, atol=1e-16)
    # value semantics of the frozen dataclass
    assert fb.FiveBarGeometry.paper() == G and hash(fb.FiveBarGeometry.paper()) == hash(G)
    with pytest.raises(dataclasses.FrozenInstanceError):
        G.A0 = np.zeros(2)
    with pytest.raises(ValueError):
        G.A0[0] = 1.0  # read-only arrays
    with pytest.raises(ModelError):
        fb.FiveBarGeometry(G.A0, G.B0, G.A0, G.D0, G.F0, G.P0)  # zero-length A0C


def test_closure_zero_at_reference_and_jacobian_matches_finite_differences():
    assert np.max(np.abs(fb.closure_residual(Q_I))) <= 1e-15
    rng = np.random.default_rng(20240501)
    h = 1e-6
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, size=4)
        jac = fb.closure_jacobian(q)
        fd = np.column_stack(
            [
                (fb.closure_residual(q + h * e) - fb.closure_residual(q - h * e)) / (2 * h)
                for e in np.eye(4)
            ]
        )
        assert np.max(np.abs(jac - fd)) <= 1e-7 * np.max(np.abs(jac))
        # dJ/dt qd against finite differences of J along qd
        qd = rng.normal(size=4)
        jdot_fd = (fb.closure_jacobian(q + h * qd) - fb.closure_jacobian(q - h * qd)) / (2 * h)
        assert np.allclose(fb.closure_jacobian_dot_times_qd(q, qd), jdot_fd @ qd, rtol=0, atol=1e-9)
        # end-effector Jacobian
        jp = fb.end_effector_jacobian(q)
        fdp = np.column_stack(
            [(fb.end_effector(q + h * e) - fb.end_effector(q - h * e)) / (2 * h) for e in np.eye(4)]
        )
        assert np.max(np.abs(jp - fdp)) <= 1e-7 * np.max(np.abs(jp))


def test_joint_positions_consistent_with_eqs_5_and_6():
    rng = np.random.default_rng(7)
    for q in _random_assembled(rng, 10):
        pts = fb.joint_positions(q)
        assert np.allclose(pts["P"], fb.end_effector(q), atol=1e-16)
        assert np.allclose(pts["F"], pts["F_DF"], atol=1e-12)
        assert np.allclose(pts["F"] - pts["F_DF"], fb.closure_residual(q), atol=1e-16)
        assert np.linalg.norm(pts["C"] - pts["A0"]) == pytest.approx(G.l_A0C, rel=1e-12)
        assert np.linalg.norm(pts["D"] - pts["B0"]) == pytest.approx(G.l_B0D, rel=1e-12)
        assert np.linalg.norm(pts["F"] - pts["D"]) == pytest.approx(G.l_DF, rel=1e-12)
        assert np.linalg.norm(pts["P"] - pts["F"]) == pytest.approx(G.l_FP, rel=1e-12)


# ---------------------------------------------------------------- forward kinematics
def test_forward_kinematics_both_branches_close():
    rng = np.random.default_rng(12345)
    n_ok = n_fail = 0
    while n_ok < 40:
        phi, psi = rng.uniform(-np.pi, np.pi, size=2)
        sols = fb.forward_kinematics_all(phi, psi)
        if not sols:
            with pytest.raises(AssemblyError, match=r"\|C-D\|"):
                fb.forward_kinematics(phi, psi, 1)
            n_fail += 1
            continue
        n_ok += 1
        assert len(sols) == 2
        for branch in (1, -1):
            q = fb.forward_kinematics(phi, psi, branch)
            assert np.max(np.abs(fb.closure_residual(q))) <= 1e-12
            assert q[0] == phi and q[1] == psi
            assert abs(q[2]) <= np.pi and abs(q[3]) <= np.pi
            # the branch label is the input mode (sign of det dg/dP)
            assert fb.input_mode(q) == branch
            assert np.sign(fb.input_singularity_measure(q)) == branch
        assert np.allclose(sols[0], fb.forward_kinematics(phi, psi, 1), atol=0)
        assert np.allclose(sols[1], fb.forward_kinematics(phi, psi, -1), atol=0)
    assert n_fail > 0  # the sample did visit unassemblable actuator angles
    with pytest.raises(ProblemError):
        fb.forward_kinematics(0.0, 0.0, 0)
    # q_ref selects the representative of rho, theta
    q = fb.forward_kinematics(0.0, 0.0, -1, q_ref=[0, 0, 2 * np.pi, -2 * np.pi])
    assert np.allclose(q, [0, 0, 2 * np.pi, -2 * np.pi], atol=1e-12)
    assert np.allclose(fb.forward_kinematics(0.0, 0.0, -1), 0.0, atol=1e-12)


# ---------------------------------------------------------------- inverse kinematics
def test_inverse_then_forward_round_trip():
    rng = np.random.default_rng(2024)
    qs = _random_assembled(rng, 40)
    for q in qs:
        p = fb.end_effector(q)
        sols = fb.inverse_kinematics(p)
        assert 1 <= len(sols) <= 4
        found = min(np.max(_wrapped_diff(s, q)) for s in sols)
        assert found <= 1e-9, "the generating configuration is not among the IK solutions"
        out_modes = [fb.output_mode(s) for s in sols]
        assert len(set(out_modes)) == len(sols)  # one solution per output mode
        for s in sols:
            assert np.max(np.abs(fb.closure_residual(s))) <= 1e-12
            assert np.max(np.abs(fb.end_effector(s) - p)) <= 1e-12
            assert np.all(np.abs(s) <= np.pi)
            q_fk = fb.forward_kinematics(s[0], s[1], fb.input_mode(s), q_ref=s)
            assert np.max(np.abs(q_fk - s)) <= 1e-9
        # q_ref wrapping
        ref = q + 2 * np.pi * rng.integers(-2, 3, size=4)
        sols_ref = fb.inverse_kinematics(p, q_ref=ref)
        assert min(np.max(np.abs(s - ref)) for s in sols_ref) <= 1e-9


def test_four_inverse_kinematics_solutions_at_reference_point():
    p = fb.end_effector(Q_I)
    sols = fb.inverse_kinematics(p)
    print("\nIK solutions at P(q_I) =", p.tolist())
    for s in sols:
        print("  ", np.round(s, 6).tolist(), fb.modes(s))
    assert len(sols) == 4
    for a, b in itertools.combinations(sols, 2):
        assert np.max(_wrapped_diff(a, b)) > 1e-3
    assert {fb.output_mode(s) for s in sols} == {(1, 1), (1, -1), (-1, 1), (-1, -1)}
    assert [fb.output_mode(s) for s in sols] == [(1, 1), (1, -1), (-1, 1), (-1, -1)]
    for s in sols:
        assert np.max(np.abs(fb.closure_residual(s))) <= 1e-12
        assert np.max(np.abs(fb.end_effector(s) - p)) <= 1e-12
    assert min(np.max(np.abs(s - Q_I)) for s in sols) <= 1e-12
    # unreachable point
    assert fb.inverse_kinematics([1.0, 1.0]) == []


# ------------------------------------------------------------ Eq. (2), J, ellipse
def test_g_and_its_derivatives():
    rng = np.random.default_rng(99)
    h = 1e-6
    for q in _random_assembled(rng, 20):
        th, p = q[:2], fb.end_effector(q)
        assert np.max(np.abs(fb.g_residual(th, p))) <= 1e-14  # m^2
        fd_th = np.column_stack(
            [(fb.g_residual(th + h * e, p) - fb.g_residual(th - h * e, p)) / (2 * h) for e in np.eye(2)]
        )
        fd_p = np.column_stack(
            [(fb.g_residual(th, p + h * e) - fb.g_residual(th, p - h * e)) / (2 * h) for e in np.eye(2)]
        )
        assert np.allclose(fb.dg_dtheta(q), fd_th, rtol=0, atol=1e-9)
        assert np.allclose(fb.dg_dP(q), fd_p, rtol=0, atol=1e-9)
        pts = fb.joint_positions(q)
        c, d, f, a0, b0 = pts["C"], pts["D"], pts["F"], pts["A0"], pts["B0"]
        cr = lambda u, v: u[0] * v[1] - u[1] * v[0]  # noqa: E731
        assert fb.input_singularity_measure(q) == pytest.approx(4 * cr(f - c, f - d), rel=1e-9)
        assert fb.output_singularity_measure(q) == pytest.approx(
            4 * cr(c - a0, p - c) * cr(d - b0, f - d), rel=1e-9
        )


def test_output_jacobian_matches_finite_differences_along_fk():
    rng = np.random.default_rng(31415)
    h = 1e-6
    for q in _random_assembled(rng, 30, min_input=0.2):
        branch = fb.input_mode(q)
        jac = fb.output_jacobian(q)
        cols = []
        for e in np.eye(2):
            qp = fb.forward_kinematics(q[0] + h * e[0], q[1] + h * e[1], branch)
            qm = fb.forward_kinematics(q[0] - h * e[0], q[1] - h * e[1], branch)
            cols.append((fb.end_effector(qp) - fb.end_effector(qm)) / (2 * h))
        fd = np.column_stack(cols)
        assert np.linalg.norm(jac - fd) <= 1e-6 * np.linalg.norm(jac)
        # ellipse: J v_i = s_i u_i with orthonormal axes
        s, u = fb.velocity_ellipse(q)
        assert s[0] >= s[1] >= 0
        assert np.allclose(u.T @ u, np.eye(2), atol=1e-12)
        assert np.allclose(np.sort(np.linalg.eigvalsh(jac @ jac.T))[::-1], s**2, rtol=1e-9)


# ---------------------------------------------------------------- singularities
def _q_from_points(c, d, f, p):
    return np.array(
        [
            _angle(c - G.A0) - _angle(G.C0 - G.A0),
            _angle(d - G.B0) - _angle(G.D0 - G.B0),
            _angle(p - c) - _angle(G.P0 - G.C0),
            _angle(f - d) - _angle(G.F0 - G.D0),
        ]
    )


def _circle(c1, r1, c2, r2, s):
    d = np.linalg.norm(c2 - c1)
    u = (c2 - c1) / d
    a = (r1**2 - r2**2 + d**2) / (2 * d)
    h2 = r1**2 - a**2
    if h2 <= 0:
        return None
    return c1 + a * u + s * math.sqrt(h2) * np.array([-u[1], u[0]])


def _aligned_A_dyad(folded):
    """q with A0, C, P collinear (rho set from phi so the angles align exactly)."""
    for phi in np.linspace(-np.pi, np.pi, 73):
        rho = phi + _angle(G.C0 - G.A0) - _angle(G.P0 - G.C0) + (np.pi if folded else 0.0)
        c = G.A0 + fb.rotation(phi) @ (G.C0 - G.A0)
        f = c + fb.rotation(rho) @ (G.F0 - G.C0)
        d = _circle(G.B0, G.l_B0D, f, G.l_DF, 1)
        if d is not None:
            q = _q_from_points(c, d, f, c + fb.rotation(rho) @ (G.P0 - G.C0))
            q[0], q[2] = phi, rho
            return q
    raise RuntimeError("no aligned A0-C-P configuration found")


def _aligned_B_dyad(folded):
    """q with B0, D, F collinear."""
    for psi in np.linspace(-np.pi, np.pi, 73):
        theta = psi + _angle(G.D0 - G.B0) - _angle(G.F0 - G.D0) + (np.pi if folded else 0.0)
        d = G.B0 + fb.rotation(psi) @ (G.D0 - G.B0)
        f = d + fb.rotation(theta) @ (G.F0 - G.D0)
        c = _circle(G.A0, G.l_A0C, f, G.l_CF, 1)
        if c is not None:
            rho = _angle(f - c) - _angle(G.F0 - G.C0)
            q = np.array([_angle(c - G.A0) - _angle(G.C0 - G.A0), psi, rho, theta])
            return q
    raise RuntimeError("no aligned B0-D-F configuration found")


def _collinear_CFD(folded):
    """q with C, F, D collinear: theta - rho fixed, D on two circles."""
    delta = _angle(G.F0 - G.C0) - _angle(G.F0 - G.D0) + (np.pi if folded else 0.0)
    w = (G.F0 - G.C0) - fb.rotation(delta) @ (G.F0 - G.D0)  # D - C = R(rho) w
    for phi in np.linspace(-np.pi, np.pi, 73):
        c = G.A0 + fb.rotation(phi) @ (G.C0 - G.A0)
        d = _circle(G.B0, G.l_B0D, c, np.linalg.norm(w), 1)
        if d is not None:
            rho = _angle(d - c) - _angle(w)
            psi = _angle(d - G.B0) - _angle(G.D0 - G.B0)
            return np.array([phi, psi, rho, rho + delta])
    raise RuntimeError("no input-singular configuration found")


def test_singularity_measures_vanish_at_constructed_singularities():
    out_scale = 4 * G.l_A0C * G.l_CP * G.l_B0D * G.l_DF  # m^4
    in_scale = 4 * G.l_CF * G.l_DF  # m^2
    # nonzero at the reference configuration
    assert abs(fb.output_singularity_measure(Q_I)) / out_scale > 0.05
    assert abs(fb.input_singularity_measure(Q_I)) / in_scale > 0.05
    for folded in (False, True):
        for q, which in ((_aligned_A_dyad(folded), 0), (_aligned_B_dyad(folded), 1)):
            assert np.max(np.abs(fb.closure_residual(q))) <= 1e-15
            assert abs(fb.output_singularity_measure(q)) / out_scale <= 1e-10
            assert abs(fb.output_mode_measures(q)[which]) <= 1e-10
            assert abs(fb.output_mode_measures(q)[1 - which]) > 1e-3
            assert abs(fb.input_singularity_measure(q)) / in_scale > 1e-3
            # minor axis of the velocity ellipse vanishes (Sec. II)
            s, _ = fb.velocity_ellipse(q)
            assert s[1] <= 1e-10 * s[0]
            with pytest.raises(AssemblyError):
                fb.output_mode(q, atol=1e-9)
        q = _collinear_CFD(folded)
        assert np.max(np.abs(fb.closure_residual(q))) <= 1e-15
        assert abs(fb.input_singularity_measure(q)) / in_scale <= 1e-10
        assert abs(fb.input_mode_measure(q)) <= 1e-10
        assert abs(fb.output_singularity_measure(q)) / out_scale > 1e-4
        with pytest.raises(AssemblyError, match="input singularity"):
            fb.output_jacobian(q)
        with pytest.raises(AssemblyError):
            fb.input_mode(q, atol=1e-9)


def test_mode_signs_match_determinants():
    rng = np.random.default_rng(555)
    for q in _random_assembled(rng, 30):
        m = fb.modes(q)
        assert m.input_mode == np.sign(fb.input_singularity_measure(q))
        assert m.output_mode[0] * m.output_mode[1] == np.sign(fb.output_singularity_measure(q))


# ----------------------------------------------------------------- projections
def test_project_to_manifold_nearest_point_and_velocity_projection():
    rng = np.random.default_rng(8080)
    for q in _random_assembled(rng, 20, min_input=0.1):
        q_noisy = q + rng.normal(scale=5e-3, size=4)
        qp, dist = fb.project_to_manifold(q_noisy)
        assert np.linalg.norm(fb.closure_residual(qp)) <= 1e-13
        assert dist == pytest.approx(np.linalg.norm(qp - q_noisy), rel=1e-12)
        assert dist <= np.linalg.norm(q - q_noisy) + 1e-12  # nearest, so no farther than q
        # first-order optimality: the correction is orthogonal to the manifold's tangent
        jac = fb.closure_jacobian(qp)
        null = np.linalg.svd(jac)[2][2:].T
        assert np.max(np.abs(null.T @ (qp - q_noisy))) <= 1e-10
        qn, dn = fb.project_to_manifold(q_noisy, nearest=False)
        assert np.linalg.norm(fb.closure_residual(qn)) <= 1e-13 and dn >= dist - 1e-12
        # velocity projection
        v = rng.normal(size=4)
        vp = fb.project_velocity(qp, v)
        assert np.max(np.abs(jac @ vp)) <= 1e-15
        assert np.allclose(fb.project_velocity(qp, vp), vp, atol=1e-14)
        assert np.max(np.abs(null.T @ (v - vp))) <= 1e-13
    with pytest.raises(AssemblyError, match="did not converge"):
        fb.project_to_manifold(Q_I + 0.3, max_iter=1)
    with pytest.raises(ProblemError):
        fb.project_to_manifold([0.0, np.nan, 0.0, 0.0])


# ------------------------------------------------------------ paper configurations
def _projected(q):
    qp, dist = fb.project_to_manifold(q)
    return qp, dist


def test_paper_qF_projection_distance():
    """The paper's q_F are rounded and lie off the manifold (|eta| = 0.41 mm, 0.22 mm):
    the nearest points on it are 6.92e-3 rad (Ex. 1) and 4.81e-3 rad (Ex. 2) away
    (regression values of this model, 2 % relative)."""
    assert _projected(Q_F_EX1)[1] == pytest.approx(6.92e-3, rel=0.02)
    assert _projected(Q_F_EX2)[1] == pytest.approx(4.81e-3, rel=0.02)


def test_paper_configurations():
    qi, di = _projected(Q_I)
    q1, d1 = _projected(Q_F_EX1)
    q2, d2 = _projected(Q_F_EX2)
    p_i, p_1, p_2 = fb.end_effector(qi), fb.end_effector(q1), fb.end_effector(q2)
    print("\n|eta(q_F)| before projection: Ex1 %.4g m, Ex2 %.4g m" % (
        np.linalg.norm(fb.closure_residual(Q_F_EX1)), np.linalg.norm(fb.closure_residual(Q_F_EX2))))
    print("projection distances (rad): q_I %.3g, Ex1 %.6g, Ex2 %.6g" % (di, d1, d2))
    print("projected Ex1 q_F =", np.round(q1, 6).tolist())
    print("projected Ex2 q_F =", np.round(q2, 6).tolist())
    print("P(q_I) =", p_i.tolist(), " P(Ex1 q_F) =", p_1.tolist(),
          " |dP| = %.4g m" % np.linalg.norm(p_1 - p_i))
    print("P(Ex2 q_F) =", p_2.tolist())
    for name, q in (("q_I", qi), ("Ex1 q_F", q1), ("Ex2 q_F", q2)):
        print(f"modes {name}: {fb.modes(q)}  measures: input {fb.input_mode_measure(q):.4f}, "
              f"output {np.round(fb.output_mode_measures(q), 4).tolist()}")
    # IK solution at exactly P(q_I) in the output mode of Ex1 q_F
    ik = [s for s in fb.inverse_kinematics(p_i, q_ref=q1) if fb.output_mode(s) == fb.output_mode(q1)]
    print("IK at P(q_I) in Ex1's output mode:", np.round(ik[0], 6).tolist(),
          " distance to paper q_F %.4g rad" % np.linalg.norm(ik[0] - Q_F_EX1))

    assert di == 0.0
    for q, d in ((q1, d1), (q2, d2)):
        assert np.linalg.norm(fb.closure_residual(q)) <= 1e-13
        assert d < 1e-2  # measured 6.9e-3 and 4.8e-3 rad: see test_paper_qF_projection_distance
    # Example 1: same P (Fig. 1) to ~1 mm, same input mode (Case I), other output mode
    assert np.linalg.norm(p_1 - p_i) < 1e-3
    assert fb.input_mode(q1) == fb.input_mode(qi)
    assert fb.output_mode(q1) != fb.output_mode(qi)
    # both dyads change side, as the paper's p1 (B0DF aligns) and p2 (A0CP aligns) imply
    assert fb.output_mode(q1) == (-fb.output_mode(qi)[0], -fb.output_mode(qi)[1])
    # Example 2: other input mode (Case II)
    assert fb.input_mode(q2) != fb.input_mode(qi)


# ------------------------------------------------------------- Pinocchio coordinates
def test_paper_pinocchio_maps_are_inverse_for_every_joint_order():
    rng = np.random.default_rng(4)
    q = rng.uniform(-np.pi, np.pi, size=4)
    qs = rng.normal(size=(4, 5))
    for names in itertools.permutations(fb.PINOCCHIO_JOINT_NAMES):
        s = fb.paper_to_pinocchio_matrix(names)
        s_inv = fb.pinocchio_to_paper_matrix(names)
        assert np.array_equal(s @ s_inv, np.eye(4)) and np.array_equal(s_inv @ s, np.eye(4))
        q_pin = fb.q_paper_to_pinocchio(q, names)
        assert np.allclose(fb.q_pinocchio_to_paper(q_pin, names), q, atol=1e-15)
        assert np.allclose(fb.q_pinocchio_to_paper(fb.q_paper_to_pinocchio(qs, names), names), qs,
                           atol=1e-15)
        phi, psi, rho, theta = q
        expected = {"A0": phi, "C": rho - phi, "B0": psi, "D": theta - psi}
        assert np.allclose(q_pin, [expected[n] for n in names], atol=1e-15)
    # pinocchio.Model.names starts with "universe"
    assert np.array_equal(
        fb.paper_to_pinocchio_matrix(["universe", "A0", "C", "B0", "D"]),
        fb.paper_to_pinocchio_matrix(["A0", "C", "B0", "D"]),
    )
    with pytest.raises(ModelError, match="'D'"):
        fb.paper_to_pinocchio_matrix(["A0", "C", "B0"])
    with pytest.raises(ModelError, match="'B0'"):
        fb.q_pinocchio_to_paper(np.zeros(4), ["A0", "C", "X", "D"])
    with pytest.raises(ModelError):
        fb.paper_to_pinocchio_matrix(["A0", "C", "B0", "D", "D"])

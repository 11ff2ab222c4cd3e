"""The mechanism's dynamics as named CasADi functions, evaluated from Pinocchio's model.

The PyPI wheel of Pinocchio has no ``pinocchio.casadi``; so this module walks Pinocchio's
own model (tree ``parents``, ``jointPlacements``, joint axes, ``inertias``, ``gravity``) with
CasADi SX symbols, running the recursive Newton-Euler algorithm (Featherstone, RBDA ch. 5)
in each joint's local frame exactly as Pinocchio does. The tests compare every quantity with
Pinocchio's numeric ``rnea``, ``crba``, ``computeGeneralizedGravity`` and frame Jacobians.

Quantities (q, v, a in Pinocchio joint order; SI units; world frame for positions):
- ``M(q)`` mass matrix (Eq. 7), ``C(q, v) v`` Coriolis/centrifugal term, ``G(q)`` gravity;
- ``eta(q)`` closure residual [m, rad] (Eq. 5; loops and couplings), ``J(q) = d eta/dq``, ``Jdot(q, v) v``;
- ``f(x, tau)`` constrained forward dynamics (Eq. 8), x = [q; v];
- inverse dynamics on the manifold: tau and lambda from (q, v, a) solving
  M a + C v + G = B tau + J^T lambda (Eq. 7);
- total energy E(q, v) = T + V [J] and its rate dE/dt [W].

Springs and dampers of the model file (:class:`~fivebar_pin.mechanism.PassiveForces`) add the
generalized force f_p(q, v) = -K (q - q_ref) - D v to the right-hand side of Eq. (7) in the
implicit, forward and inverse dynamics, and the spring energy 1/2 (q - q_ref)^T K (q - q_ref)
to V; the dampers dissipate v^T D v [W] (:meth:`SymbolicDynamics.dissipation_fun`). A joint's
armature (rotor inertia, Pinocchio's ``model.armature``) adds armature * a to the RNEA, as
Pinocchio's ``rnea`` and ``crba`` do. A mechanism without any of them builds exactly the same
expressions as before (the terms are not added at all).

Spatial vectors are [linear; angular], Pinocchio's order. Each ``*_fun()`` builds its
``casadi.Function`` once and caches it.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np
import pinocchio as pin

from .disk_cache import cached_function
from .fingerprint import mechanism_fingerprint
from .mechanism import Mechanism, joint_axis, loop_residual


def _rotation(axis: np.ndarray, angle: ca.SX) -> ca.SX:
    """Rodrigues' rotation about a unit axis (exact zeros kept for aligned axes)."""
    k = ca.SX(ca.DM([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]]))
    return ca.SX.eye(3) + ca.sin(angle) * k + (1 - ca.cos(angle)) * (k @ k)


class _Pose:
    """A rigid transform (R, p): maps a point x in the child frame to R x + p in the parent."""

    def __init__(self, rotation, translation):
        self.R, self.p = rotation, translation

    def __mul__(self, other: "_Pose") -> "_Pose":
        return _Pose(self.R @ other.R, self.R @ other.p + self.p)

    def act_point(self, x):
        return self.R @ x + self.p

    def inv_act_motion(self, lin, ang):
        """Motion [lin; ang] in the parent frame, expressed in the child frame."""
        return self.R.T @ (lin - ca.cross(self.p, ang)), self.R.T @ ang

    def act_force(self, f, n):
        """Force [f; n] in the child frame, expressed in the parent frame."""
        rf = self.R @ f
        return rf, self.R @ n + ca.cross(self.p, rf)


def _built_once(method):
    """Cache a no-argument method's result (a casadi.Function) on the instance, and on disk
    (:func:`fivebar_pin.disk_cache.cached_function`, keyed by the mechanism's fingerprint
    and the method's name): a later process reads it back instead of deriving it again."""
    key = "_built_" + method.__name__

    @functools.wraps(method)
    def wrapper(self):
        if key not in self.__dict__:
            material = {"function": f"SymbolicDynamics.{method.__name__}",
                        "mechanism": self.fingerprint}
            self.__dict__[key] = cached_function(material, lambda: method(self))
        return self.__dict__[key]

    return wrapper


def minimum_norm_solve(b, jac_t, rhs):
    """[tau; lambda; mu] of min 1/2 |tau|^2 subject to b tau + jac_t lambda = rhs (MX; b
    (nv, m) the actuation, jac_t (nv, nc) = J^T): the KKT system
    [I 0 B^T; 0 0 J; B J^T 0] [tau; lambda; mu] = [0; 0; rhs] of redundant actuation
    (:mod:`fivebar_pin.ocp.redundancy`), by LAPACK QR."""
    nv, m = b.shape
    nc = jac_t.shape[1]
    kkt = ca.blockcat([[ca.MX.eye(m), ca.MX(m, nc), b.T],
                       [ca.MX(nc, m), ca.MX(nc, nc), jac_t.T],
                       [b, jac_t, ca.MX(nv, nv)]])
    return ca.solve(kkt, ca.vertcat(ca.MX(m + nc, 1), rhs), "lapackqr")


def _const_pose(m: pin.SE3) -> _Pose:
    return _Pose(ca.SX(ca.DM(m.rotation)), ca.SX(ca.DM(m.translation)))


class SymbolicDynamics:
    """CasADi SX functions of a :class:`~fivebar_pin.mechanism.Mechanism`.

    Args:
        mechanism: the closed chain; its Pinocchio model is read, not modified.
    """

    def __init__(self, mechanism: Mechanism):
        self.mechanism = mechanism
        model = mechanism.model
        self._model = model
        self.nv = mechanism.nv
        self.nc = mechanism.n_constraints
        self.nu = mechanism.n_actuated
        self._B = ca.DM(mechanism.actuation_matrix)
        self._gravity = np.array(model.gravity.linear)
        self._axes = [joint_axis(model.joints[j]) for j in range(1, model.njoints)]
        self._q = ca.SX.sym("q", self.nv)
        self._v = ca.SX.sym("v", self.nv)
        self._a = ca.SX.sym("a", self.nv)
        self._tau = ca.SX.sym("tau", self.nu)
        self._passive = getattr(mechanism, "passive", None)  # None: no springs, no damping
        self._fingerprint: str | None = None
        armature = np.array(model.armature, float)
        self._armature = armature if np.any(armature != 0.0) else None

    @property
    def fingerprint(self) -> str:
        """The mechanism's fingerprint (:mod:`fivebar_pin.fingerprint`), computed once: what
        the functions depend on, the key of their on-disk cache."""
        if self._fingerprint is None:
            self._fingerprint = mechanism_fingerprint(self.mechanism)
        return self._fingerprint

    # ------------------------------------------------------------------ kinematics
    def _joint_pose(self, jid: int, q) -> _Pose:
        """Placement of joint jid's frame in its parent joint's frame: placement * X_J(q)."""
        ax = self._axes[jid - 1]
        qi = q[self._model.joints[jid].idx_q]
        axis = np.asarray(ax.axis)
        motion = (_Pose(_rotation(axis, qi), ca.SX.zeros(3)) if ax.revolute
                  else _Pose(ca.SX.eye(3), ca.SX(ca.DM(axis)) * qi))
        return _const_pose(self._model.jointPlacements[jid]) * motion

    def _subspace(self, jid: int):
        ax = self._axes[jid - 1]
        axis = ca.SX(ca.DM(np.asarray(ax.axis)))
        return (ca.SX.zeros(3), axis) if ax.revolute else (axis, ca.SX.zeros(3))

    def _world_poses(self, q) -> list[_Pose]:
        poses: list[_Pose] = [_Pose(ca.SX.eye(3), ca.SX.zeros(3))]
        for jid in range(1, self._model.njoints):
            poses.append(poses[self._model.parents[jid]] * self._joint_pose(jid, q))
        return poses

    def _world_motions(self, q, v, a=None) -> list[dict]:
        """Every joint frame's world pose, velocity and (with ``a``) acceleration.

        One forward pass (Featherstone, RBDA ch. 3.5; Pinocchio's ``forwardKinematics(q, v,
        a)`` and ``getFrameClassicalAcceleration``), all in world coordinates: rotation R,
        origin p [m]; angular velocity w [rad/s], origin velocity pd [m/s]; angular
        acceleration al [rad/s^2], classical origin acceleration pdd [m/s^2]. For joint i with
        parent p, r = p_i - p_p and world axis z = R_i s:
            w_i = w_p + z qd,  al_i = al_p + z qdd + w_p x z qd                 (revolute)
            pd_i = pd_p + w_p x r (+ z qd),
            pdd_i = pdd_p + al_p x r + w_p x (w_p x r) (+ 2 w_p x z qd + z qdd) (prismatic).
        A few dozen SX operations a joint, where the derivatives of eta(q) (d eta/dq v, and
        d(J v)/dq v for the acceleration rows) cost thousands for a long chain
        (docs/performance.md, the dual-Panda).
        """
        model = self._model
        zero = ca.SX.zeros(3)
        out = [{"R": ca.SX.eye(3), "p": zero, "w": zero, "pd": zero, "al": zero, "pdd": zero}]
        for jid in range(1, model.njoints):
            par = out[model.parents[jid]]
            ax = self._axes[jid - 1]
            idx = model.joints[jid].idx_v
            qi, vi = q[model.joints[jid].idx_q], v[idx]
            placement = model.jointPlacements[jid]
            r_pl = par["R"] @ ca.DM(placement.rotation)
            z = r_pl @ ca.DM(np.asarray(ax.axis))  # the axis in world (R_J keeps it)
            r = par["R"] @ ca.DM(placement.translation)
            w_p = par["w"]
            me = {"w": w_p, "al": par["al"]}
            if ax.revolute:
                me["R"] = r_pl @ _rotation(np.asarray(ax.axis), qi)
                me["w"] = w_p + z * vi
            else:
                me["R"] = r_pl
                r = r + z * qi
            me["p"] = par["p"] + r
            wr = ca.cross(w_p, r)
            me["pd"] = par["pd"] + wr + (0 if ax.revolute else z * vi)
            if a is not None:
                ai = a[idx]
                pdd = par["pdd"] + ca.cross(par["al"], r) + ca.cross(w_p, wr)
                if ax.revolute:
                    me["al"] = par["al"] + z * ai + ca.cross(w_p, z * vi)
                else:
                    pdd = pdd + 2 * ca.cross(w_p, z * vi) + z * ai
                me["pdd"] = pdd
            out.append(me)
        return out

    @staticmethod
    def _frame_motion(joint: dict, placement: pin.SE3, with_acceleration: bool) -> dict:
        """A frame fixed in a joint (``placement`` in it): the same quantities at its origin."""
        rot = joint["R"] @ ca.DM(placement.rotation)
        r = joint["R"] @ ca.DM(placement.translation)
        w = joint["w"]
        wr = ca.cross(w, r)
        out = {"R": rot, "p": joint["p"] + r, "w": w, "pd": joint["pd"] + wr}
        if with_acceleration:
            out["al"] = joint["al"]
            out["pdd"] = joint["pdd"] + ca.cross(joint["al"], r) + ca.cross(w, wr)
        return out

    def closure_rates_expr(self, q, v, a=None):
        """J(q) v [m/s, rad/s] and, with ``a``, J(q) a + Jdot(q, v) v [m/s^2, rad/s^2].

        The time derivatives of the rows of :meth:`closure_expr` (Eq. 5) from the loop
        frames' world velocities and accelerations (:meth:`_world_motions`), not by
        differentiating eta(q) (the same numbers to rounding; tests/test_dynamics.py). With
        gap = p1 - p2, a direction D = R1 d fixed in frame 1 (Dd = w1 x D,
        Ddd = al1 x D + w1 x Dd) and U = R1 u, W = R2 w of a rotation row:
            d . gap       -> d . gap_d,                    d . gap_dd
            D . gap       -> Dd . gap + D . gap_d,         Ddd . gap + 2 Dd . gap_d + D . gap_dd
            U . W         -> Ud . W + U . Wd,              Udd . W + 2 Ud . Wd + U . Wdd
        and a coupling row c . q -> c . v, c . a. Returns (jv, acc); acc is None without a.
        """
        acc_on = a is not None
        joints = self._world_motions(q, v, a)
        vel_rows, acc_rows = [], []
        for lc in self.mechanism.loops:
            m1 = self._frame_motion(joints[lc.joint1], lc.placement1, acc_on)
            m2 = self._frame_motion(joints[lc.joint2], lc.placement2, acc_on)
            rows = lc.residual_rows
            gap, gap_d = m1["p"] - m2["p"], m1["pd"] - m2["pd"]
            gap_dd = m1["pdd"] - m2["pdd"] if acc_on else None
            for d in rows.translation_world.T:
                dd = ca.DM(d)
                vel_rows.append(dd.T @ gap_d)
                if acc_on:
                    acc_rows.append(dd.T @ gap_dd)
            for d in rows.translation_frame1.T:
                big = m1["R"] @ ca.DM(d)
                big_d = ca.cross(m1["w"], big)
                vel_rows.append(ca.dot(big_d, gap) + ca.dot(big, gap_d))
                if acc_on:
                    big_dd = ca.cross(m1["al"], big) + ca.cross(m1["w"], big_d)
                    acc_rows.append(ca.dot(big_dd, gap) + 2 * ca.dot(big_d, gap_d)
                                    + ca.dot(big, gap_dd))
            for terms in rows.rotation:
                vel, acc = 0, 0
                for c, u, w in terms:
                    uu, ww = m1["R"] @ ca.DM(u), m2["R"] @ ca.DM(w)
                    ud, wd = ca.cross(m1["w"], uu), ca.cross(m2["w"], ww)
                    vel = vel + c * (ca.dot(ud, ww) + ca.dot(uu, wd))
                    if acc_on:
                        udd = ca.cross(m1["al"], uu) + ca.cross(m1["w"], ud)
                        wdd = ca.cross(m2["al"], ww) + ca.cross(m2["w"], wd)
                        acc = acc + c * (ca.dot(udd, ww) + 2 * ca.dot(ud, wd) + ca.dot(uu, wdd))
                vel_rows.append(vel)
                if acc_on:
                    acc_rows.append(acc)
        for cs in self.mechanism.couplings:
            coeff = ca.DM(cs.coefficients).T
            vel_rows.append(coeff @ v)
            if acc_on:
                acc_rows.append(coeff @ a)
        empty = ca.SX.zeros(0)
        jv = ca.vertcat(*vel_rows) if vel_rows else empty
        if not acc_on:
            return jv, None
        return jv, (ca.vertcat(*acc_rows) if acc_rows else empty)

    def closure_jacobian_expr(self, q):
        """J(q) = d eta/dq (nc, nv), as d(J v)/dv of :meth:`closure_rates_expr` (J v is
        linear in v: the geometric Jacobian of the loop frames, no derivative of eta)."""
        v = ca.SX.sym("v_jac", self.nv)
        jv, _ = self.closure_rates_expr(q, v)
        return ca.substitute(ca.jacobian(jv, v), v, ca.SX.zeros(self.nv))

    def closure_rates_by_differentiation(self, q, v, a):
        """(J v, J a + Jdot v) by differentiating eta(q): J = d eta/dq, Jdot v = d(J v)/dq v.

        The formulas used before :meth:`closure_rates_expr` (kept as the tests' reference);
        for a 14-joint chain their Hessian holds third derivatives of the kinematics.
        """
        jac = ca.jacobian(self.closure_expr(q), q)
        jv = jac @ v
        return jv, jac @ a + ca.jacobian(jv, q) @ v

    # ------------------------------------------------------------------ RNEA
    def _rnea(self, q, v, a, with_gravity: bool = True):
        """tau = M(q) a + C(q, v) v + G(q), by recursive Newton-Euler in local frames."""
        model = self._model
        n = model.njoints
        vel = [(ca.SX.zeros(3), ca.SX.zeros(3))] * n
        g = -self._gravity if with_gravity else np.zeros(3)
        acc = [(ca.SX(ca.DM(g)), ca.SX.zeros(3))] * n  # base accelerates against gravity
        force = [None] * n
        poses = [None] * n
        for jid in range(1, n):
            par = model.parents[jid]
            pose = self._joint_pose(jid, q)
            poses[jid] = pose
            s_lin, s_ang = self._subspace(jid)
            idx = model.joints[jid].idx_v
            vl, va = pose.inv_act_motion(*vel[par])
            vl, va = vl + s_lin * v[idx], va + s_ang * v[idx]
            al, aa = pose.inv_act_motion(*acc[par])
            # a_i = X a_parent + S qdd + v_i x (S qd)
            al = al + s_lin * a[idx] + ca.cross(va, s_lin * v[idx]) + ca.cross(vl, s_ang * v[idx])
            aa = aa + s_ang * a[idx] + ca.cross(va, s_ang * v[idx])
            vel[jid], acc[jid] = (vl, va), (al, aa)
            inertia = model.inertias[jid]
            m, c, ic = inertia.mass, ca.DM(inertia.lever), ca.DM(inertia.inertia)
            # f = I a + v x* I v, with I v = (m (v - c x w), Ic w + c x m (v - c x w))
            h_lin = m * (vl - ca.cross(c, va))
            h_ang = ic @ va + ca.cross(c, h_lin)
            ia_lin = m * (al - ca.cross(c, aa))
            ia_ang = ic @ aa + ca.cross(c, ia_lin)
            force[jid] = [ia_lin + ca.cross(va, h_lin),
                          ia_ang + ca.cross(va, h_ang) + ca.cross(vl, h_lin)]
        tau = [None] * self.nv
        arm = self._armature  # rotor inertia on the diagonal, as Pinocchio's rnea (or None)
        for jid in range(n - 1, 0, -1):
            s_lin, s_ang = self._subspace(jid)
            f_lin, f_ang = force[jid]
            tau[model.joints[jid].idx_v] = ca.dot(s_lin, f_lin) + ca.dot(s_ang, f_ang)
            if arm is not None and arm[model.joints[jid].idx_v] != 0.0:
                idx = model.joints[jid].idx_v
                tau[idx] = tau[idx] + float(arm[idx]) * a[idx]
            par = model.parents[jid]
            if par > 0:
                pf_lin, pf_ang = poses[jid].act_force(f_lin, f_ang)
                force[par] = [force[par][0] + pf_lin, force[par][1] + pf_ang]
        return ca.vertcat(*tau)

    # ------------------------------------------------------------------ expressions
    def closure_expr(self, q):
        """eta(q) [m, rad], world frame: the loops' rows, then the couplings' (Eq. 5).

        The rows are :func:`fivebar_pin.mechanism.loop_residual` of the loop frames' poses,
        the same definition as the numeric side, evaluated on CasADi symbols; the couplings
        are their linear rows ``c . q``.
        """
        poses = self._world_poses(q)
        rows = []
        for lc in self.mechanism.loops:
            f1 = poses[lc.joint1] * _const_pose(lc.placement1)
            f2 = poses[lc.joint2] * _const_pose(lc.placement2)
            rows += loop_residual(lc.residual_rows, f1.R, f1.p, f2.R, f2.p, const=ca.DM)
        rows += [ca.DM(cs.coefficients).T @ q for cs in self.mechanism.couplings]
        return ca.vertcat(*rows) if rows else ca.SX.zeros(0)

    def com_positions_expr(self, q) -> list:
        """World positions [m] of each joint's body centre of mass (Pinocchio inertias)."""
        poses = self._world_poses(q)
        return [poses[j].act_point(ca.DM(self._model.inertias[j].lever))
                for j in range(1, self._model.njoints)]

    def potential_energy_expr(self, q):
        """V(q) = -sum_i m_i g . c_i [J], plus the springs' 1/2 (q - q_ref)^T K (q - q_ref)."""
        masses = [self._model.inertias[j].mass for j in range(1, self._model.njoints)]
        v = -sum(m * ca.dot(ca.DM(self._gravity), c)
                 for m, c in zip(masses, self.com_positions_expr(q), strict=True))
        if self._passive is not None and self._passive.has_springs:
            k = self._passive.stiffness
            dq = q - ca.DM(self._passive.spring_reference)
            v = v + 0.5 * sum(float(k[i]) * dq[i] ** 2 for i in range(self.nv) if k[i] != 0.0)
        return v

    def passive_force_expr(self, q, v):
        """f_p(q, v) = -K (q - q_ref) - D v [N m or N], or None without springs and damping."""
        if self._passive is None:
            return None
        p = self._passive
        terms = [0] * self.nv
        for i in range(self.nv):
            f = 0
            if p.stiffness[i] != 0.0:
                f = f - float(p.stiffness[i]) * (q[i] - float(p.spring_reference[i]))
            if p.damping[i] != 0.0:
                f = f - float(p.damping[i]) * v[i]
            terms[i] = f
        return ca.vertcat(*terms)

    @_built_once
    def passive_force_fun(self) -> ca.Function:
        """f_p(q, v) (nv,) [N m or N]: springs and dampers (zeros without them)."""
        q, v = self._q, self._v
        f = self.passive_force_expr(q, v)
        return ca.Function("f_passive", [q, v], [ca.SX.zeros(self.nv) if f is None else f],
                           ["q", "v"], ["f_p"])

    @_built_once
    def dissipation_fun(self) -> ca.Function:
        """P_d(v) = v^T D v [W] >= 0: the power the dampers dissipate."""
        v = self._v
        d = (np.zeros(self.nv) if self._passive is None else self._passive.damping)
        expr = sum((float(d[i]) * v[i] ** 2 for i in range(self.nv) if d[i] != 0.0),
                   ca.SX(0))
        return ca.Function("P_dissipated", [v], [expr], ["v"], ["P_d"])

    # ------------------------------------------------------------------ functions
    @_built_once
    def inverse_dynamics_fun(self) -> ca.Function:
        """rnea(q, v, a) -> M a + C v + G [Nm or N], unconstrained open tree."""
        q, v, a = self._q, self._v, self._a
        return ca.Function("rnea", [q, v, a], [self._rnea(q, v, a)], ["q", "v", "a"], ["tau"])

    @_built_once
    def mass_matrix_fun(self) -> ca.Function:
        """M(q) (nv, nv) [kg m^2 ...]: exact, as d rnea / d a."""
        q = self._q
        m = ca.jacobian(self._rnea(q, ca.SX.zeros(self.nv), self._a, False), self._a)
        return ca.Function("M", [q], [ca.densify(m)], ["q"], ["M"])

    @_built_once
    def coriolis_fun(self) -> ca.Function:
        """C(q, v) v (nv,): Coriolis and centrifugal generalized forces."""
        q, v = self._q, self._v
        return ca.Function("Cv", [q, v], [self._rnea(q, v, ca.SX.zeros(self.nv), False)],
                           ["q", "v"], ["Cv"])

    @_built_once
    def gravity_fun(self) -> ca.Function:
        """G(q) (nv,): generalized gravity force, = dV/dq."""
        q = self._q
        zero = ca.SX.zeros(self.nv)
        return ca.Function("G", [q], [self._rnea(q, zero, zero, True)], ["q"], ["G"])

    @_built_once
    def closure_fun(self) -> ca.Function:
        """eta(q) (nc,) [m]."""
        return ca.Function("eta", [self._q], [self.closure_expr(self._q)], ["q"], ["eta"])

    @_built_once
    def closure_jacobian_fun(self) -> ca.Function:
        """J(q) = d eta / dq (nc, nv), the loop frames' geometric Jacobian
        (:meth:`closure_jacobian_expr`)."""
        q = self._q
        return ca.Function("J", [q], [ca.densify(self.closure_jacobian_expr(q))], ["q"], ["J"])

    @_built_once
    def closure_with_jacobian_fun(self) -> ca.Function:
        """q -> [eta, J] (nc, 1 + nv): the closure residual [m, rad] (Eq. 5) and d eta/dq
        side by side, one output (one conversion to numpy per call): what Newton's method
        on eta(q) = 0 evaluates (:class:`fivebar_pin.assembly.Assembler`, the guess's
        batched assembly)."""
        q = self._q
        eta = self.closure_expr(q)
        return ca.Function("eta_J", [q], [ca.horzcat(eta, ca.densify(ca.jacobian(eta, q)))],
                           ["q"], ["eta_J"], {"cse": True})

    @_built_once
    def closure_drift_fun(self) -> ca.Function:
        """Jdot(q, v) v (nc,) [m/s^2]: the loop frames' relative acceleration at a = 0."""
        q, v = self._q, self._v
        _, drift = self.closure_rates_expr(q, v, ca.SX.zeros(self.nv))
        return ca.Function("Jdot_v", [q, v], [drift], ["q", "v"], ["Jdot_v"])

    @_built_once
    def constraint_expr_fun(self) -> ca.Function:
        """f_c(x) = [eta(q); J(q) v] (2 nc,), the kinematic constraints of Eq. (10); J v from
        the loop frames' velocities (:meth:`closure_rates_expr`)."""
        q, v = self._q, self._v
        jv, _ = self.closure_rates_expr(q, v)
        return ca.Function("f_c", [ca.vertcat(q, v)], [ca.vertcat(self.closure_expr(q), jv)],
                           ["x"], ["f_c"])

    @_built_once
    def constraint_jacobian_fun(self) -> ca.Function:
        """d f_c/dx (2 nc, 2 nv) of :meth:`constraint_expr_fun`, the DF of Eq. (19):
        [[J, 0], [d(J v)/dq, J]] with J the loop frames' geometric Jacobian
        (:meth:`closure_jacobian_expr`) instead of the derivative of eta(q): the same
        numbers, but a Hessian of mu^T DF^T that holds second derivatives of J v rather than
        third derivatives of eta (dual-Panda: 207k -> 136k SX instructions, Eq. 19's rows).
        """
        x = ca.SX.sym("x", 2 * self.nv)
        q, v = x[: self.nv], x[self.nv:]
        jv, _ = self.closure_rates_expr(q, v)
        jac = ca.jacobian(jv, v)
        dfc = ca.blockcat([[jac, ca.SX.zeros(self.nc, self.nv)], [ca.jacobian(jv, q), jac]])
        return ca.Function("dfc_dx", [x], [dfc], ["x"], ["DF"])

    @_built_once
    def implicit_dynamics_fun(self) -> ca.Function:
        """Residuals of Eq. (7) and of the acceleration-level closure, for collocation.

        (q, v, a, tau, lambda) -> [M a + C v + G - B tau - J^T lambda;  J a + Jdot v].
        Both are zero exactly when a = f(x, tau) of Eq. (8) and lambda is the constraint force.
        J a + Jdot v is the loop frames' relative acceleration from one forward pass
        (:meth:`closure_rates_expr`), and J^T lambda its gradient in a (it is linear in a):
        no derivative of eta(q), so the element Hessian holds second derivatives of the
        kinematics, not third (dual-Panda: 14,728 -> ~1,800 SX instructions for the rows).
        """
        q, v, a, tau = self._q, self._v, self._a, self._tau
        lam = ca.SX.sym("lam", self.nc)
        _, r_acc = self.closure_rates_expr(q, v, a)
        jt_lam = ca.gradient(ca.dot(lam, r_acc), a) if self.nc else ca.SX.zeros(self.nv)
        r_dyn = self._rnea(q, v, a) - self._B @ tau - jt_lam
        passive = self.passive_force_expr(q, v)
        if passive is not None:
            r_dyn = r_dyn - passive
        return ca.Function("implicit_dynamics", [q, v, a, tau, lam], [r_dyn, r_acc],
                           ["q", "v", "a", "tau", "lam"], ["r_dyn", "r_acc"])

    @_built_once
    def forward_dynamics_generalized_fun(self) -> ca.Function:
        """(x, f) -> (x_dot, lambda) for a generalized force f (nv,) [N m or N] on all joints.

        The KKT system of Eq. (7) with J a = -Jdot v: [M J^T; J 0] [a; -lambda] =
        [f - C v - G; -Jdot v]; equivalent to a = M^-1 (h1 - J^T A^-1 h2) of Eq. (8) with
        A = J M^-1 J^T, and well defined wherever the KKT matrix is invertible.
        """
        x = ca.SX.sym("x", 2 * self.nv)
        f = ca.SX.sym("f", self.nv)
        q, v = x[: self.nv], x[self.nv:]
        m = self.mass_matrix_fun()(q)
        h = self._rnea(q, v, ca.SX.zeros(self.nv))
        passive = self.passive_force_expr(q, v)
        if passive is not None:
            h = h - passive
        jac = self.closure_jacobian_expr(q)
        _, drift = self.closure_rates_expr(q, v, ca.SX.zeros(self.nv))
        nc = self.nc
        kkt = ca.blockcat([[m, jac.T], [jac, ca.SX.zeros(nc, nc)]])
        sol = ca.solve(kkt, ca.vertcat(f - h, -drift))
        return ca.Function("f_generalized", [x, f], [ca.vertcat(v, sol[: self.nv]),
                                                      -sol[self.nv:]],
                           ["x", "f"], ["x_dot", "lam"])

    @_built_once
    def forward_dynamics_fun(self) -> ca.Function:
        """Eq. (8): (x, tau) -> (x_dot, lambda), x = [q; v], tau the actuator torques."""
        x = ca.SX.sym("x", 2 * self.nv)
        x_dot, lam = self.forward_dynamics_generalized_fun()(x, self._B @ self._tau)
        return ca.Function("f", [x, self._tau], [x_dot, lam], ["x", "tau"], ["x_dot", "lam"])

    @_built_once
    def constrained_inverse_dynamics_fun(self) -> ca.Function:
        """(q, v, a) -> (tau, lambda) solving B tau + J^T lambda = M a + C v + G (Eq. 7).

        Square [B J^T] (e.g. the five-bar): solved by LAPACK QR, unique away from input
        singularities. Redundant actuation (m + nc > nv, e.g. the dual-Panda: 14 torques for
        8 DOF): the MINIMUM-NORM torques, min |tau|^2 subject to Eq. (7), from the KKT system
        [I 0 B^T; 0 0 J; B J^T 0] [tau; lambda; mu] = [0; 0; rhs]
        (:mod:`fivebar_pin.ocp.redundancy`; lambda is then unique for a full-rank J).
        Otherwise (fewer: m + nc < nv) the least-squares solution of the normal equations.
        For a consistent (q, v, a) on the manifold the residual is zero.
        """
        q, v, a = self._q, self._v, self._a
        jac = self.closure_jacobian_expr(q)
        rhs = self._rnea(q, v, a)
        passive = self.passive_force_expr(q, v)
        if passive is not None:
            rhs = rhs - passive
        parts = ca.Function("id_parts", [q, v, a], [ca.horzcat(self._B, jac.T), rhs])
        qm, vm, am = (ca.MX.sym(s, self.nv) for s in "qva")
        basis, rhs = parts(qm, vm, am)
        m, nc, nv = self.nu, self.nc, self.nv
        if m + nc == nv:
            sol = ca.solve(basis, rhs, "lapackqr")
        elif m + nc > nv:  # redundant actuation: the minimum-norm torques
            sol = minimum_norm_solve(basis[:, :m], basis[:, m:], rhs)
        else:
            sol = ca.solve(basis.T @ basis, basis.T @ rhs, "lapackqr")
        return ca.Function("inverse_dynamics", [qm, vm, am], [sol[:m], sol[m: m + nc]],
                           ["q", "v", "a"], ["tau", "lam"])

    @_built_once
    def energy_fun(self) -> ca.Function:
        """E(q, v) = 1/2 v^T M v + V(q) [J]."""
        q, v = self._q, self._v
        kinetic = 0.5 * ca.dot(v, self.mass_matrix_fun()(q) @ v)
        return ca.Function("E", [q, v], [kinetic + self.potential_energy_expr(q)], ["q", "v"],
                           ["E"])

    @_built_once
    def energy_rate_fun(self) -> ca.Function:
        """dE/dt (q, v, a) = dE/dq v + dE/dv a [W]."""
        q, v, a = self._q, self._v, self._a
        e = self.energy_fun()(q, v)
        rate = ca.jacobian(e, q) @ v + ca.jacobian(e, v) @ a
        return ca.Function("E_dot", [q, v, a], [rate], ["q", "v", "a"], ["E_dot"])

    @property
    def is_redundant(self) -> bool:
        """More actuators than degrees of freedom (m + nc > nv): the torques of Eq. (7) are
        not unique; :meth:`constrained_inverse_dynamics_fun` gives the minimum-norm ones."""
        return self.mechanism.is_redundant

    def static_torques(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Holding torques [Nm or N] and constraint forces at rest: Eq. (8) with x_dot = 0
        (redundant actuation: the minimum-norm torques, :meth:`is_redundant`)."""
        zero = np.zeros(self.nv)
        tau, lam = self.constrained_inverse_dynamics_fun()(q, zero, zero)
        return np.array(tau).ravel(), np.array(lam).ravel()

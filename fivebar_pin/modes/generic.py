"""Mode kinematics of any closed chain with an output frame, from Pinocchio's Jacobians.

Legs. The *platform* is the body carrying the output frame (``end_effector``, by default the
first of :data:`OUTPUT_FRAME_NAMES` the model has). The tree path from the base to the
platform is the first leg (``end = "platform"``); every loop that ends on the platform closes
one more leg, whose joints are those on the tree path to the loop's other body that the
platform's path does not share. A mechanism with a loop that does not end on the platform is
not a parallel manipulator in this sense and gets no legs (only the assembly measure).

Task coordinates (world frame, SI): a planar mechanism (plane normal n, in-plane basis
e1, e2 = n x e1; x, y for n = +z) with 2 degrees of freedom: the output point (x, y) [m];
with 3: the platform pose (x, y, phi), phi [rad] the platform's rotation about n from its
orientation at q = 0, unwrapped (the sum of the revolute coordinates on the platform's path).
A spatial one with 3 degrees of freedom: the output point (x, y, z) [m].

Measures. Each leg's serial Jacobian maps its own joint rates to the motion of its end with
the platform held still: the output frame's task rows for the first leg, the loop's rows for
a closing leg. Its measure is det(J) / prod(column norms of J), with the rotation row scaled
by the mechanism's length L (so every column is in metres): a sine-like number in [-1, 1],
unchanged when all lengths are scaled, zero exactly at the leg's serial singularity (for a
planar RR dyad it is cross(B - A, P - B) / (|P - A| |P - B|)). The input measure is the same
ratio for the passive block J_p of the closure Jacobian; its sign is the assembly mode.

Universal joints. A leg that ends in two revolute joints whose (non-parallel) axes meet at a
point C (a universal joint, as at the Delta's elbows) reaches every pose of its end point P
twice: the last body turned half a turn about the line C-P is the same set of joint points,
with the second axis w2 reversed (for the Delta: B_ku + pi, pi - B_kw). det(J) changes sign
under that flip although no point moved (det(J) = (w1 . (w2 x (P - C))) times a factor of the
points alone: (a x r) x (b x r) = (a . (b x r)) r), so the sign of det(J) alone would label the
two representations of one pose as two working modes. Each such pair's *representation sign*
sign(w1 . (w2 x (P - C))), relative to its sign at the file's q = 0 (+1 if it is zero there),
multiplies the leg's measure, and the input measure when w2 is passive: the labels are then
those of the points (the same for both representations, unchanged in the branch of q = 0), and
the measures change sign only where the points' factor does (the legs' serial singularities).
The axes count as meeting when they pass within 1e-6 m of each other (the loops' own
tolerance; a file written with 6 significant digits misses exact intersection by 1e-8 m).
The pair need not end the leg: the joints after it may be prismatic joints along the line C-P
(a UPS leg: the universal joint at the base, the actuated prismatic along the leg), which the
half turn maps onto themselves. For such a leg (columns w1 x r, w2 x r, e with r = P - C and
the prismatic axis e = +-r / |r|) det(J) = (e . r) w1 . (w2 x r), so its corrected measure
changes sign only where the leg's signed length e . r passes through 0 (P through C): its two
working modes are P beyond C or behind it, and a flip of its universal joint is no mode change.
A pair followed by any other joint (a revolute, or a prismatic off the line) is not a universal
joint in this sense and gets no correction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import AssemblyError, ModelError
from ..fivebar import wrap_to_reference
from ..mechanism import Mechanism, in_plane_basis, joint_axis, other_indices
from .base import Leg, ModeKinematics, sign_of

#: output frames looked for, in this order, when none is named
OUTPUT_FRAME_NAMES = ("end_effector", "link_end_effector", "platform", "link_platform",
                      "link_payload")
_TWO_PI = 2.0 * np.pi
#: [m] two revolute axes closer than this meet (a universal joint); the loops' tolerance
UNIVERSAL_AXES_TOL_M = 1e-6


@dataclass(frozen=True)
class UniversalPair:
    """Two adjacent revolute joints of a leg that form a universal joint, with nothing after
    them but prismatic joints along the line C-P (see the module docstring): Pinocchio joint
    ids ``joints`` (parent, child), the child's velocity index
    ``second_v``, the local axes, the axes' intersection ``centre`` in the child joint's frame
    [m], and ``reference`` = sign(w1 . (w2 x (P - C))) at q = 0 (+1 where it is 0)."""

    leg: int
    joints: tuple[int, int]
    second_v: int
    axes: tuple[np.ndarray, np.ndarray]
    centre: np.ndarray
    reference: float = 1.0


def default_output_frame(mechanism: Mechanism) -> str | None:
    """The first of :data:`OUTPUT_FRAME_NAMES` that the model has, else None."""
    model = mechanism.model
    return next((n for n in OUTPUT_FRAME_NAMES if model.existFrame(n)), None)


def hadamard_ratio(matrix: np.ndarray) -> float:
    """det(A) / prod(column norms of A), in [-1, 1] (1.0 for an empty A, 0.0 if a column is
    zero; NaN for a matrix that is not square, which has no determinant)."""
    matrix = np.asarray(matrix, float)
    if matrix.ndim != 2 or matrix.shape[0] != matrix.shape[1]:
        return float("nan")
    if matrix.size == 0:
        return 1.0
    norms = np.linalg.norm(matrix, axis=0)
    if np.any(norms == 0.0):
        return 0.0
    return float(np.linalg.det(matrix / norms))


class GenericModes(ModeKinematics):
    """Legs, measures, modes and leg inverse kinematics of ``mechanism``.

    Args:
        mechanism: the closed chain.
        end_effector: the output frame (default: :func:`default_output_frame`); None and no
            default: no legs, no task coordinates, only the assembly measure.

    Raises:
        ModelError: ``end_effector`` names no frame of the model.
    """

    def __init__(self, mechanism: Mechanism, end_effector: str | None = None):
        self.mechanism = mechanism
        model = mechanism.model
        self._model, self._data = model, model.createData()
        if end_effector is not None and not model.existFrame(end_effector):
            raise ModelError(f"{mechanism.name}: no frame named \"{end_effector}\" (frames: "
                             f"{', '.join(f.name for f in model.frames)})")
        self.end_effector = end_effector or default_output_frame(mechanism)
        self._act = mechanism.actuated_indices()
        self._passive = other_indices(mechanism.nv, self._act)
        self._normal = mechanism.plane_normal
        self._basis = None if self._normal is None else in_plane_basis(self._normal)
        self.dof = mechanism.nv - mechanism.n_constraints
        self.length_m = self._length_scale()
        self._row_scale = self._closure_row_scale()
        self.no_legs_reason = ""
        self._task_kind = self._choose_task()
        self._legs, self._leg_ends = self._find_legs()
        self._revolute = np.array([joint_axis(model.joints[j]).revolute
                                   for j in range(1, model.njoints)])
        self._phi_row = self._platform_angle_row() if self._task_kind == "pose" else None
        self._pairs = self._universal_pairs()

    # ------------------------------------------------------------------ structure
    def _length_scale(self) -> float:
        """RMS distance [m] of the joint origins from their centroid at q = 0."""
        data = self._model.createData()
        pin.forwardKinematics(self._model, data, pin.neutral(self._model))
        pts = np.array([data.oMi[j].translation for j in range(1, self._model.njoints)])
        size = float(np.sqrt(np.mean(np.sum((pts - pts.mean(axis=0)) ** 2, axis=1))))
        return size if size > 0 else 1.0

    def _closure_row_scale(self) -> np.ndarray:
        """Per closure row: 1 for a translation row [m], L for a rotation or coupling row."""
        scale = []
        for lc in self.mechanism.loops:
            rows = lc.residual_rows
            n_t = rows.translation_world.shape[1] + rows.translation_frame1.shape[1]
            scale += [1.0] * n_t + [self.length_m] * len(rows.rotation)
        scale += [self.length_m] * len(getattr(self.mechanism, "couplings", ()))
        return np.asarray(scale, float)

    def _choose_task(self) -> str | None:
        if self.end_effector is None:
            self.no_legs_reason = "no output frame (name one with end_effector=...)"
            return None
        kinds = {(True, 2): "point", (True, 3): "pose", (False, 3): "point"}
        kind = kinds.get((self._normal is not None, self.dof))
        if kind is None:
            self.no_legs_reason = (f"{self.dof} degrees of freedom "
                                   f"({'planar' if self._normal is not None else 'spatial'}): "
                                   "no task coordinates for that")
        return kind

    def _find_legs(self):
        if self._task_kind is None:
            return (), ()
        model = self._model
        fid = model.getFrameId(self.end_effector)
        pf = model.frames[fid].parentJoint
        platform_path = [j for j in model.supports[pf] if j != 0]
        idx = lambda joints: tuple(model.joints[j].idx_v for j in joints)  # noqa: E731
        legs = [Leg("leg1", idx(platform_path), "platform")]
        ends = [None]
        for lc in self.mechanism.loops:
            if lc.joint1 == pf:
                other, placement = lc.joint2, lc.placement2
            elif lc.joint2 == pf:
                other, placement = lc.joint1, lc.placement1
            else:
                self.no_legs_reason = (f"loop {lc.name} does not end on the platform "
                                       f"({self.end_effector}'s body): not a parallel "
                                       "manipulator with legs")
                return (), ()
            if lc.residual_rows.translation_world.shape[1] != lc.dim:
                self.no_legs_reason = f"loop {lc.name} is not a point loop"
                return (), ()
            joints = [j for j in model.supports[other] if j != 0 and j not in platform_path]
            legs.append(Leg(f"leg{len(legs) + 1}", idx(joints), lc.name))
            ends.append((other, placement, lc.directions))
        sizes = [len(leg.joints) for leg in legs]
        rows = [self.task_dim] + [e[2].shape[1] for e in ends[1:]]
        if sizes != rows:
            self.no_legs_reason = (f"legs with {sizes} joints for {rows} rows: the legs' serial "
                                   "Jacobians are not square")
            return (), ()
        return tuple(legs), tuple(ends)

    def _universal_pairs(self) -> tuple[UniversalPair, ...]:
        """The legs' universal joints (module docstring), with their reference signs."""
        model, pairs = self._model, []
        if not self._legs:
            return ()
        self._kinematics(pin.neutral(model))  # the file's q = 0 (closed or not)
        data = self._data
        jid_of = {model.joints[j].idx_v: j for j in range(1, model.njoints)
                  if model.joints[j].nv == 1}
        for k, leg in enumerate(self._legs):
            if any(v not in jid_of for v in leg.joints):
                continue
            jids = [jid_of[v] for v in leg.joints]
            end = self._leg_end_point(k)
            # the last adjacent revolute pair; the joints after it must be prismatic on C-P
            for i in range(len(jids) - 2, -1, -1):
                j1, j2 = jids[i], jids[i + 1]
                ax = [joint_axis(model.joints[j]) for j in (j1, j2)]
                if not (ax[0].revolute and ax[1].revolute):
                    continue
                centre = self._axes_meeting_point(j1, j2, ax)
                if centre is not None and self._prismatic_along(jids[i + 2:], centre, end):
                    pairs.append(UniversalPair(
                        k, (j1, j2), leg.joints[i + 1],
                        tuple(np.asarray(a.axis, float) for a in ax),
                        data.oMi[j2].actInv(centre)))
                break  # the last revolute pair decides: one before it would not flip alone
        return tuple(UniversalPair(p.leg, p.joints, p.second_v, p.axes, p.centre,
                                   self._gimbal_sign(p)) for p in pairs)

    def _axes_meeting_point(self, j1: int, j2: int, ax) -> np.ndarray | None:
        """Where the (non-parallel) axes of joints ``j1`` -> ``j2`` (parent, child) meet, world
        frame [m], after :meth:`_kinematics`; None when they are parallel or skew (farther
        apart than :data:`UNIVERSAL_AXES_TOL_M`) or not parent and child."""
        model, data = self._model, self._data
        if model.parents[j2] != j1:
            return None
        w1, w2 = (data.oMi[j].rotation @ np.asarray(a.axis) for j, a in zip((j1, j2), ax,
                                                                             strict=True))
        o1, o2 = data.oMi[j1].translation, data.oMi[j2].translation
        n = np.cross(w1, w2)
        if np.linalg.norm(n) < 1e-3:  # parallel axes (a planar pair): no flip
            return None
        if abs((o2 - o1) @ n) / np.linalg.norm(n) > UNIVERSAL_AXES_TOL_M:  # skew axes
            return None
        # C = o2 + t w2 on axis 1: (o2 + t w2 - o1) x w1 = 0
        t = float(np.cross(o1 - o2, w1) @ np.cross(w2, w1)) / float(n @ n)
        return o2 + t * w2

    def _prismatic_along(self, jids, centre: np.ndarray, end: np.ndarray) -> bool:
        """Whether every joint of ``jids`` is prismatic along the line from ``centre`` to the
        leg's end ``end`` (world frame, after :meth:`_kinematics`): within
        :data:`UNIVERSAL_AXES_TOL_M` of it over the length |end - centre| [m]."""
        r = end - centre
        for j in jids:
            ax = joint_axis(self._model.joints[j])
            if ax.revolute:
                return False
            w = self._data.oMi[j].rotation @ np.asarray(ax.axis, float)
            if np.linalg.norm(np.cross(w / np.linalg.norm(w), r)) > UNIVERSAL_AXES_TOL_M:
                return False
        return True

    def _leg_end_point(self, k: int) -> np.ndarray:
        """World position [m] of leg k's end (the output frame's origin for the first leg,
        the loop point for the others), after :meth:`_kinematics`."""
        end = self._leg_ends[k]
        if end is None:
            return self._data.oMf[self._model.getFrameId(self.end_effector)].translation
        return (self._data.oMi[end[0]] * end[1]).translation

    def _gimbal(self, pair: UniversalPair) -> float:
        """w1 . (w2 x (P - C)) [m] of a universal pair, after :meth:`_kinematics` (the
        triple product as det[w1; w2; P - C])."""
        j1, j2 = pair.joints
        w1 = self._data.oMi[j1].rotation @ pair.axes[0]
        w2 = self._data.oMi[j2].rotation @ pair.axes[1]
        r = self._leg_end_point(pair.leg) - self._data.oMi[j2].act(pair.centre)
        return float(w1[0] * (w2[1] * r[2] - w2[2] * r[1]) + w1[1] * (w2[2] * r[0] - w2[0] * r[2])
                     + w1[2] * (w2[0] * r[1] - w2[1] * r[0]))

    def _gimbal_sign(self, pair: UniversalPair) -> float:
        """sign(w1 . (w2 x (P - C))), +1 where it is 0, after :meth:`_kinematics`."""
        return -1.0 if self._gimbal(pair) < 0 else 1.0

    def _representation_sign(self, pairs) -> float:
        """The product of the representation signs of ``pairs`` (module docstring), relative
        to their signs at q = 0, after :meth:`_kinematics`."""
        out = 1.0
        for p in pairs:
            out *= p.reference * self._gimbal_sign(p)
        return out

    @property
    def universal_pairs(self) -> tuple[UniversalPair, ...]:
        """The legs' universal joints whose flips the measures ignore (module docstring)."""
        return self._pairs

    @property
    def legs(self) -> tuple[Leg, ...]:
        return self._legs

    @property
    def default_guess(self) -> str:
        """Task-space paths for a mechanism with legs, else the paper's Case I / II."""
        return "taskspace" if self._legs else "paper"

    @property
    def task_dim(self) -> int:
        return {"point": 2 if self._normal is not None else 3, "pose": 3, None: 0}[self._task_kind]

    @property
    def task_labels(self) -> tuple[str, ...]:
        if self._task_kind is None:
            return ()
        if self._normal is None:
            return ("x [m]", "y [m]", "z [m]")
        names = []
        for k, e in enumerate(self._basis.T):  # a world axis names its in-plane coordinate
            i = int(np.argmax(np.abs(e)))
            names.append(f"{'xyz'[i]} [m]" if e[i] > 1 - 1e-12 else f"e{k + 1} [m]")
        return tuple(names) + (("phi [rad]",) if self._task_kind == "pose" else ())

    @property
    def is_planar(self) -> bool:
        return self._normal is not None

    # ------------------------------------------------------------------ kinematics
    def _kinematics(self, q: np.ndarray) -> None:
        pin.computeJointJacobians(self._model, self._data, np.asarray(q, float))
        pin.updateFramePlacements(self._model, self._data)

    def _platform_angle_row(self) -> np.ndarray:
        """(nv,) s with phi = s . q: +-1 for the revolute joints on the platform's path (the
        axes at q = 0, on a private Data so that no kinematics in use is overwritten)."""
        row = np.zeros(self._model.nv)
        data = self._model.createData()
        pin.forwardKinematics(self._model, data, pin.neutral(self._model))
        for i in self._legs[0].joints if self._legs else ():
            jid = next(j for j in range(1, self._model.njoints)
                       if self._model.joints[j].idx_v == i)
            ax = joint_axis(self._model.joints[jid])
            if ax.revolute:
                row[i] = float(data.oMi[jid].rotation @ np.asarray(ax.axis) @ self._normal)
        return row

    def _task_now(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Task coordinates and their Jacobian (rows: task, columns: nv; rotation unscaled)
        after :meth:`_kinematics`."""
        fid = self._model.getFrameId(self.end_effector)
        p = self._data.oMf[fid].translation
        jac = pin.getFrameJacobian(self._model, self._data, fid, pin.LOCAL_WORLD_ALIGNED)
        if self._normal is None:
            return p.copy(), jac[:3].copy()
        x, jx = self._basis.T @ p, self._basis.T @ jac[:3]
        if self._task_kind == "pose":
            x = np.append(x, self._phi_row @ q)
            jx = np.vstack([jx, self._normal @ jac[3:]])
        return x, jx

    def _loop_point(self, jid: int, placement: pin.SE3) -> tuple[np.ndarray, np.ndarray]:
        """World position [m] and point Jacobian (3, nv) of a frame fixed in joint ``jid``."""
        p = (self._data.oMi[jid] * placement).translation.copy()
        jac = pin.getFrameJacobian(self._model, self._data, jid, placement,
                                   pin.LOCAL_WORLD_ALIGNED)[:3]
        return p, jac

    def task_coordinates(self, q: np.ndarray) -> np.ndarray:
        if self._task_kind is None:
            raise ModelError(f"{self.mechanism.name}: no task coordinates ({self.no_legs_reason})")
        q = np.asarray(q, float)
        self._kinematics(q)
        return self._task_now(q)[0]

    def leg_jacobians(self, q: np.ndarray) -> list[np.ndarray]:
        """The legs' serial Jacobians (square; rotation rows scaled by L [m])."""
        q = np.asarray(q, float)
        self._kinematics(q)
        out = []
        for leg, end in zip(self._legs, self._leg_ends, strict=True):
            if end is None:
                _, jx = self._task_now(q)
                if self._task_kind == "pose":
                    jx[-1] *= self.length_m
            else:
                _, jp = self._loop_point(end[0], end[1])
                jx = end[2].T @ jp
            out.append(jx[:, list(leg.joints)])
        return out

    def leg_measures(self, q: np.ndarray) -> np.ndarray:
        """Each leg's Hadamard ratio, times its universal joint's representation sign (module
        docstring)."""
        out = np.array([hadamard_ratio(j) for j in self.leg_jacobians(q)])
        for p in self._pairs:  # leg_jacobians ran the kinematics at q
            out[p.leg] *= self._representation_sign((p,))
        return out

    def passive_jacobian(self, q: np.ndarray) -> np.ndarray:
        """J_p = d eta / d q_passive (rotation and coupling rows scaled by L)."""
        jac = self.mechanism.closure_jacobian(np.asarray(q, float))
        return (self._row_scale[:, None] * jac)[:, self._passive]

    @property
    def assembly_defined(self) -> bool:
        """Whether J_p is square (as many actuators as degrees of freedom): only then are the
        input measure and the assembly mode defined. Redundant actuation (more actuators)
        leaves fewer passive coordinates than closure rows; too few actuators, more."""
        return len(self._passive) == self.mechanism.n_constraints

    @property
    def no_assembly_reason(self) -> str:
        """Why there is no assembly mode ("" when there is one)."""
        if self.assembly_defined:
            return ""
        m, nc = self.mechanism.n_actuated, self.mechanism.n_constraints
        kind = "redundant actuation" if m > self.dof else "too few actuators"
        return (f"{kind} ({m} actuated joints for {self.dof} degrees of freedom): the passive "
                f"Jacobian is {nc} x {len(self._passive)}, not square, so there is no input "
                "measure and no assembly mode")

    def input_measure(self, q: np.ndarray) -> float:
        """The Hadamard ratio of J_p; NaN when J_p is not square (:attr:`assembly_defined`)."""
        if not self.assembly_defined:
            return float("nan")
        ratio = hadamard_ratio(self.passive_jacobian(q))
        flips = [p for p in self._pairs if p.second_v in self._passive]
        if flips:
            self._kinematics(np.asarray(q, float))
            ratio *= self._representation_sign(flips)
        return ratio

    def assembly_mode(self, q: np.ndarray) -> int | None:
        """The sign of the input measure; None when it is not defined (J_p not square)."""
        if not self.assembly_defined:
            return None
        return super().assembly_mode(q)

    def crossing_measures(self) -> dict:
        """As :meth:`ModeKinematics.crossing_measures`, without the input one when J_p is not
        square (no assembly mode to change)."""
        out = super().crossing_measures()
        if not self.assembly_defined:
            out.pop("input_assembly", None)
        return out

    def output_measure(self, q: np.ndarray) -> float:
        """Product of the leg measures; without legs, NaN."""
        return super().output_measure(q)

    # ------------------------------------------------------------------ inverse kinematics
    def _leg_residual(self, k: int, q: np.ndarray, x) -> tuple[np.ndarray, np.ndarray]:
        """Residual and its Jacobian in the leg's joints: leg k's end minus its target (the
        task x for the first leg, the platform's loop point for the others)."""
        self._kinematics(q)
        leg, end = self._legs[k], self._leg_ends[k]
        if end is None:
            xq, jx = self._task_now(q)
            return xq - x, jx[:, list(leg.joints)]
        lc = next(lc for lc in self.mechanism.loops if lc.name == leg.end)
        platform = (lc.joint1, lc.placement1) if end[0] == lc.joint2 else (lc.joint2, lc.placement2)
        p_leg, j_leg = self._loop_point(end[0], end[1])
        p_pf, _ = self._loop_point(*platform)
        d = end[2]
        return d.T @ (p_leg - p_pf), (d.T @ j_leg)[:, list(leg.joints)]

    def newton_leg(self, k: int, q: np.ndarray, x, tol: float = 1e-13, max_iter: int = 60,
                   max_step: float = 0.5) -> np.ndarray | None:
        """As :meth:`ModeKinematics.newton_leg`; steps capped at ``max_step`` [rad or m]."""
        q = np.array(q, float)
        cols = list(self._legs[k].joints)
        for _ in range(max_iter):
            r, jac = self._leg_residual(k, q, x)
            if np.max(np.abs(r)) < tol:
                return q
            try:
                step = np.linalg.solve(jac, r)
            except np.linalg.LinAlgError:
                step = np.linalg.lstsq(jac, r, rcond=None)[0]
            big = np.max(np.abs(step))
            q[cols] -= step * (min(1.0, max_step / big) if big > 0 else 1.0)
        return None

    def _wrap_leg(self, k: int, q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
        """Each revolute leg joint to its representative (mod 2 pi) nearest ``q_ref``; on the
        platform's path of a pose task, the last revolute joint absorbs the turns so that
        the unwrapped platform angle is kept."""
        q = q.copy()
        cols = [i for i in self._legs[k].joints if self._revolute[i]]
        keep_angle = k == 0 and self._task_kind == "pose"
        last = cols[-1] if keep_angle and cols else None
        for i in cols:
            if i == last:
                continue
            turns = np.round((q_ref[i] - q[i]) / _TWO_PI)
            q[i] += _TWO_PI * turns
            if last is not None:
                row = self._phi_row
                q[last] -= _TWO_PI * turns * row[i] / row[last]
        return q

    def wrap_near(self, q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
        """The same configuration as q (every position unchanged) with each revolute joint
        within pi of ``q_ref``'s, and for a pose task the unwrapped platform angle within pi
        of ``q_ref``'s (the last revolute joint on the platform's path takes the turns)."""
        q, q_ref = np.array(q, float), np.asarray(q_ref, float)
        rev = self._revolute
        q[rev] = wrap_to_reference(q[rev], q_ref[rev])
        if self._task_kind == "pose":
            row = self._phi_row
            last = [i for i in self._legs[0].joints if rev[i]][-1]
            phi, phi_ref = row @ q, row @ q_ref
            want = wrap_to_reference(phi, phi_ref)
            q[last] += (want - phi) / row[last]
        return q

    def leg_solutions(self, k: int, q_ref: np.ndarray, x, n_seeds: int = 24,
                      seed: int = 0) -> list[np.ndarray]:
        """Distinct solutions of leg k for task x (the other joints as in ``q_ref``), wrapped
        near ``q_ref``: Newton from q_ref and from ``n_seeds`` random leg angles."""
        q_ref = np.asarray(q_ref, float)
        cols = list(self._legs[k].joints)
        tol = 1e-13  # [m], [rad]
        rng = np.random.default_rng(seed)
        seeds = [q_ref.copy()]
        for _ in range(n_seeds):
            s = q_ref.copy()
            s[cols] = q_ref[cols] + rng.uniform(-np.pi, np.pi, len(cols))
            seeds.append(s)
        sols: list[np.ndarray] = []
        for s in seeds:
            q = self.newton_leg(k, s, x, tol)
            if q is None:
                continue
            q = self._wrap_leg(k, q, q_ref)
            if not any(self._same_leg_pose(q, o, cols) for o in sols):
                sols.append(q)
        sols.sort(key=lambda qq: float(np.linalg.norm(qq[cols] - q_ref[cols])))
        return sols

    def _same_leg_pose(self, q: np.ndarray, other: np.ndarray, cols: list[int]) -> bool:
        """Whether two leg solutions are one pose: equal joints (1e-7), revolute ones modulo
        2 pi (a solution pi from the reference wraps either way, and had been kept twice)."""
        d = q[cols] - other[cols]
        rev = self._revolute[cols]
        d[rev] = wrap_to_reference(d[rev])
        return bool(np.all(np.abs(d) <= 1e-7))

    def inverse_kinematics(self, x, working=None, assembly=None, q_ref=None) -> np.ndarray:
        if not self._legs:
            raise AssemblyError(f"{self.mechanism.name}: no leg inverse kinematics "
                                f"({self.no_legs_reason})")
        x = np.asarray(x, float)
        if x.shape != (self.task_dim,):
            raise AssemblyError(f"task coordinates need {self.task_dim} values "
                                f"({', '.join(self.task_labels)}), got {x.size}")
        q_ref = self.default_start() if q_ref is None else np.asarray(q_ref, float)
        working = (None,) * len(self._legs) if working is None else tuple(working)
        q = q_ref.copy()
        for k, leg in enumerate(self._legs):
            sols = self.leg_solutions(k, q, x)
            if not sols:
                raise AssemblyError(f"{leg.name} cannot reach the platform at "
                                    f"{np.round(x, 6).tolist()}: out of its workspace")
            want = working[k]
            if want is not None:
                ok = [s for s in sols if sign_of(self.leg_measures(s)[k]) == int(want)]
                if not ok:
                    raise AssemblyError(f"{leg.name} reaches {np.round(x, 6).tolist()} only "
                                        f"in working mode {-int(want):+d}, not {int(want):+d}")
                sols = ok
            q = sols[0]
        if np.max(np.abs(self.mechanism.closure_residual(q))) > 1e-9:
            raise AssemblyError("leg inverse kinematics did not close the loops "
                                f"(|eta| = {np.linalg.norm(self.mechanism.closure_residual(q)):.3g})")
        if assembly is not None and not self.assembly_defined:
            raise AssemblyError(f"no assembly mode to ask for: {self.no_assembly_reason}")
        if assembly is not None and self.assembly_mode(q) != int(assembly):
            raise AssemblyError(f"at {np.round(x, 6).tolist()} with working modes "
                                f"{self.working_modes(q)} the assembly mode is "
                                f"{self.assembly_mode(q):+d}, not {int(assembly):+d}")
        return q

    # ------------------------------------------------------------------ singular poses
    def leg_singular_configuration(self, x_target, leg: int, q_ref: np.ndarray,
                                   max_iter: int = 60) -> np.ndarray | None:
        """An assembled q where ``leg``'s measure is zero, with task coordinates as near
        ``x_target`` as the constraint allows (Gauss-Newton on eta = 0, m_leg = 0, least
        squares on the task error with the angle weighted by L), from ``q_ref``; None if it
        does not converge."""
        q = np.array(q_ref, float)
        x_target = np.asarray(x_target, float)
        w = np.ones(self.task_dim)
        if self._task_kind == "pose":
            w[-1] = self.length_m
        n = self.mechanism.nv
        eps = 1e-7
        for _ in range(max_iter):
            eta = self.mechanism.closure_residual(q)
            jeta = self.mechanism.closure_jacobian(q)
            m = self.leg_measures(q)[leg]
            grad = np.zeros(n)  # the leg's measure depends on its own joints only
            for i in self._legs[leg].joints:
                e = np.zeros(n)
                e[i] = eps
                grad[i] = (self.leg_measures(q + e)[leg] - self.leg_measures(q - e)[leg]) / (2 * eps)
            x = self.task_coordinates(q)
            self._kinematics(q)
            _, jx = self._task_now(q)
            a = np.vstack([jeta, grad[None]])
            b = -np.concatenate([eta, [m]])
            # min |W (jx dq + x - x_t)|^2 s.t. a dq = b (KKT)
            h = (w[:, None] * jx).T @ (w[:, None] * jx) + 1e-9 * np.eye(n)
            g = (w[:, None] * jx).T @ (w * (x - x_target))
            kkt = np.block([[h, a.T], [a, np.zeros((a.shape[0], a.shape[0]))]])
            try:
                sol = np.linalg.solve(kkt, np.concatenate([-g, b]))
            except np.linalg.LinAlgError:
                return None
            dq = sol[:n]
            big = np.max(np.abs(dq))
            q = q + dq * min(1.0, 0.3 / big) if big > 0 else q
            if big < 1e-11 and np.max(np.abs(eta)) < 1e-12 and abs(m) < 1e-10:
                return q
        eta = self.mechanism.closure_residual(q)
        if np.max(np.abs(eta)) < 1e-10 and abs(self.leg_measures(q)[leg]) < 1e-8:
            return q
        return None

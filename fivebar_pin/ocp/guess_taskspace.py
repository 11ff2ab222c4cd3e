"""Task-space guesses that know the modes: platform paths, joints from leg inverse kinematics.

A candidate is a chain of task-space waypoints x_0 (start), [x_via ...], x_F (goal); the
platform moves along each segment (a straight line, or a circular arc bulging sideways by a
fraction of the chord) with a rest-to-rest trapezoidal speed profile (accelerate over a third
of the segment, cruise, decelerate), so it stops at every waypoint. A leg whose working mode
must change gets one via point: a configuration where that leg is at its serial singularity
(stretched or folded), found by :meth:`~fivebar_pin.modes.base.ModeKinematics.
leg_singular_configuration` near a point of the start-goal line. Because the platform stops
there while the leg's serial Jacobian loses rank, the leg's elbow passes through the singular
configuration with a finite, nonzero velocity: the distance to the leg's workspace boundary is
quadratic in time, the elbow angle linear.

Joints along a segment: each leg by Newton from the previous sample (continuation keeps its
branch); right after a via point the flipping leg is started from its motion extrapolated
through the singular configuration, which lands on the other branch. Every sample's working
modes are checked against the segment's. The actuated angles at the samples are interpolated
by a cubic spline (zero velocity at t = 0 and T); the passive joints, velocities,
accelerations, torques and multipliers then follow on the transcription grid exactly as for
the paper's Case I arcs (:func:`fivebar_pin.ocp.guess.actuator_path_states`: Newton assembly,
velocity and acceleration lifts, constrained inverse dynamics), so the guess is a trajectory
of the dynamics. Candidates are scored by the Eq. (14) objective on the grid; the least
seeds the solve.

Units: task coordinates as the mode kinematics define them (m, rad), times [s].
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import permutations

import numpy as np

from ..assembly import Assembler
from ..errors import AssemblyError, ProblemError
from ..mechanism import other_indices
from ..modes import ModeKinematics, mode_kinematics, sign_of
from .guess import Guess, _all_times, _objective, _pack, trapezoid_profile
from .transcription import CollocationNLP

SAMPLES_PER_SEGMENT = 30
ARC_BULGES = (0.0, 0.3, -0.3)  # sideways bulge of a segment / its chord length
VIA_FRACTIONS = (0.5, 0.25, 0.75)  # where along the start-goal line a via point is sought
VIA_TURNS_RAD = (0.0, 0.3, -0.3)  # platform rotation added to a via point's target (pose)
VIA_SIDE = (0.0, 0.25, -0.25)  # sideways offset of a via target / the chord (point tasks)
_TWO_PI = 2.0 * np.pi
_MODE_TOL = 1e-3  # |leg measure| below this is "at the singular configuration"


@dataclass(frozen=True)
class PathCandidate:
    """One member of the family: its description and what came of it."""

    label: str
    assembled: bool
    objective_J: float | None  # Eq. (14) on the grid, None if it did not assemble
    reason: str = ""


@dataclass(frozen=True)
class _Waypoint:
    x: np.ndarray  # task coordinates
    q: np.ndarray  # an assembled configuration there
    flips: int | None = None  # the leg that passes its singular configuration here


def _task_distance(mk: ModeKinematics, a: np.ndarray, b: np.ndarray) -> float:
    d = b - a
    n_t = 3 if not getattr(mk, "is_planar", True) else 2
    length = getattr(mk, "length_m", 1.0)
    return float(np.linalg.norm(d[:n_t]) + length * np.linalg.norm(d[n_t:]))


def _segment_points(mk, a: np.ndarray, b: np.ndarray, bulge: float, s: np.ndarray):
    """Task coordinates along a straight line (bulge 0) or a circular arc through a and b
    whose sagitta is ``bulge`` times the chord (planar translation only; angles linear)."""
    x = a[None] + s[:, None] * (b - a)[None]
    if bulge == 0.0:
        return x
    n_t = 2 if getattr(mk, "is_planar", True) else 3
    chord = (b - a)[:n_t]
    length = np.linalg.norm(chord)
    if length < 1e-9:
        return x
    if n_t == 2:
        side = np.array([-chord[1], chord[0]]) / length
    else:  # spatial: bulge upwards-ish, normal to the chord in the plane with +z
        up = np.array([0.0, 0.0, 1.0])
        side = up - (up @ chord) * chord / length**2
        if np.linalg.norm(side) < 1e-9:
            side = np.array([1.0, 0.0, 0.0])
        side /= np.linalg.norm(side)
    x[:, :n_t] += (4 * bulge * length * s * (1 - s))[:, None] * side[None]  # parabola ~ arc
    return x


class _PathBuilder:
    def __init__(self, mk: ModeKinematics, q_start: np.ndarray, q_goal: np.ndarray,
                 horizon: float):
        self.mk = mk
        self.n = len(q_start)
        self.horizon = horizon
        self.q0, self.qg = np.array(q_start, float), np.array(q_goal, float)
        self.x0, self.xg = mk.task_coordinates(self.q0), mk.task_coordinates(self.qg)
        self.w0, self.wg = mk.working_modes(self.q0), mk.working_modes(self.qg)

    # -- joints along a segment
    def _follow(self, xs: np.ndarray, q_start: np.ndarray, modes: tuple[int, ...],
                flipped: int | None, q_end: np.ndarray | None) -> np.ndarray:
        """(M, nv) joints at task points xs, continuing from q_start (at xs[0]); the last
        one is ``q_end`` when given (a via point, singular for its leg)."""
        mk = self.mk
        out = [q_start]
        q = q_start.copy()
        for i, x in enumerate(xs[1:]):
            if q_end is not None and i == len(xs) - 2:
                out.append(q_end)
                break
            q_seed = q.copy()
            if flipped is not None and i == 0 and self._prev is not None:
                cols = list(mk.legs[flipped].joints)
                q_seed[cols] = 2 * q[cols] - self._prev[cols]  # through the singular pose
            q_new = q_seed.copy()
            for k in range(len(mk.legs)):
                sol = mk.newton_leg(k, q_new, x, 1e-13)
                if sol is None:
                    raise AssemblyError(f"{mk.legs[k].name} cannot follow the path at "
                                        f"{np.round(x, 4).tolist()}")
                q_new = sol
            m = mk.leg_measures(q_new)
            for k, want in enumerate(modes):
                if abs(m[k]) > _MODE_TOL and sign_of(m[k]) != want:
                    raise AssemblyError(f"{mk.legs[k].name} leaves working mode {want:+d} at "
                                        f"{np.round(x, 4).tolist()}")
            q = q_new
            out.append(q)
        return np.array(out)

    def joint_samples(self, waypoints: list[_Waypoint], bulge: float):
        """(times [s], q (K, nv)) of the whole path, segments timed by task distance."""
        T = self.horizon
        lengths = np.array([max(_task_distance(self.mk, a.x, b.x), 1e-6)
                            for a, b in zip(waypoints[:-1], waypoints[1:], strict=True)])
        bounds = np.concatenate([[0.0], np.cumsum(lengths) / lengths.sum() * T])
        modes = list(self.w0)
        times, qs = [0.0], [self.q0]
        self._prev = None
        for seg, (a, b) in enumerate(zip(waypoints[:-1], waypoints[1:], strict=True)):
            t_loc = np.linspace(0.0, bounds[seg + 1] - bounds[seg], SAMPLES_PER_SEGMENT + 1)
            s, _, _ = trapezoid_profile(t_loc, t_loc[-1])
            xs = _segment_points(self.mk, a.x, b.x, bulge, s)
            q_seg = self._follow(xs, qs[-1], tuple(modes), a.flips,
                                 b.q if b.flips is not None else None)
            times += list(bounds[seg] + t_loc[1:])
            qs += list(q_seg[1:])
            if b.flips is not None:
                modes[b.flips] = self.wg[b.flips]
                self._prev = qs[-2]
        return np.array(times), np.array(qs)

    # -- the family
    def _near(self, target: np.ndarray, q_ref: np.ndarray, modes) -> np.ndarray:
        """A configuration at ``target`` with every leg in ``modes``: Newton from q_ref (one
        seed), else the multi-seed inverse kinematics, else q_ref itself."""
        q = q_ref.copy()
        for k in range(len(self.mk.legs)):
            q = self.mk.newton_leg(k, q, target, 1e-13)
            if q is None:
                break
        if q is not None and self.mk.working_modes(q) == tuple(modes):
            return q
        try:
            return self.mk.inverse_kinematics(target, tuple(modes), q_ref=q_ref)
        except AssemblyError:
            return q_ref

    def offsets(self) -> list[np.ndarray]:
        """Offsets added to the via targets: platform turns (pose tasks) or sideways shifts
        normal to the start-goal chord (point tasks)."""
        d = self.xg - self.x0
        if self.mk.task_labels and self.mk.task_labels[-1].startswith("phi"):
            return [np.r_[np.zeros(len(d) - 1), t] for t in VIA_TURNS_RAD]
        n_t = len(d)
        chord = np.linalg.norm(d) or getattr(self.mk, "length_m", 1.0) * 0.1
        side = np.zeros(n_t)
        side[int(np.argmin(np.abs(d)))] = 1.0
        side -= (side @ d) * d / max(d @ d, 1e-30)
        side /= np.linalg.norm(side)
        return [f * chord * side for f in VIA_SIDE]

    def via_points(self, order: tuple[int, ...], fractions: tuple[float, ...],
                   offset: np.ndarray):
        """Via configurations, leg ``order[i]`` singular near the line point fractions[i]
        (plus ``offset``); the other legs in their current modes, the assembly mode the
        start's."""
        pts, q_ref = [], self.q0
        modes = list(self.w0)
        a0 = self.mk.assembly_mode(self.q0)
        for leg, frac in zip(order, fractions, strict=True):
            target = self.x0 + frac * (self.xg - self.x0) + offset
            q_ref = self._near(target, q_ref, modes)
            q_via = self.mk.leg_singular_configuration(target, leg, q_ref)
            name = self.mk.legs[leg].name
            if q_via is None:
                raise AssemblyError(f"no singular configuration of {name} near "
                                    f"{np.round(target, 4).tolist()}")
            got = self.mk.working_modes(q_via)
            if any(got[k] != modes[k] for k in range(len(modes)) if k != leg) \
                    or self.mk.assembly_mode(q_via) != a0:
                raise AssemblyError(f"the singular configuration of {name} near "
                                    f"{np.round(target, 4).tolist()} is in other modes "
                                    f"({self.mk.labels(q_via).describe(self.mk.legs)})")
            pts.append(_Waypoint(self.mk.task_coordinates(q_via), q_via, leg))
            modes[leg] = self.wg[leg]
            q_ref = q_via
        return pts

    def candidates(self):
        """(label, waypoints, bulge) of the family."""
        flips = [k for k, (a, b) in enumerate(zip(self.w0, self.wg, strict=True)) if a != b]
        start, goal = _Waypoint(self.x0, self.q0), _Waypoint(self.xg, self.qg)
        if not flips:
            for bulge in ARC_BULGES:
                yield (f"{'straight' if bulge == 0 else f'arc {bulge:+.1f}'}", [start, goal],
                       bulge)
            return
        if len(flips) == 1:
            fraction_sets = [(f,) for f in VIA_FRACTIONS]
        else:
            k = len(flips)
            fraction_sets = [tuple((i + 1) / (k + 1) for i in range(k))]
        for order in permutations(flips):
            for fr in fraction_sets:
                for j, offset in enumerate(self.offsets()):
                    names = ", ".join(f"{self.mk.legs[leg].name} at {f:.2f}"
                                      for leg, f in zip(order, fr, strict=True))
                    label = f"via {names}" + (f" offset {j}" if j else "")
                    try:
                        vias = self.via_points(order, fr, offset)
                    except AssemblyError as exc:
                        yield label, exc, 0.0
                        continue
                    yield label, [start, *vias, goal], 0.0


def grid_states(nlp: CollocationNLP, mk: ModeKinematics, assembler: Assembler, times,
                q_spline, act: np.ndarray):
    """x, a, tau, lam at ``times`` from a spline through assembled joint samples.

    The actuated joints and their first two derivatives come from the spline; the passive
    joints by Newton on eta = 0 from the spline's value (a few steps: the samples are
    assembled), then the velocity and acceleration lifts and the constrained inverse dynamics
    (as :func:`fivebar_pin.ocp.guess.actuator_path_states`). AssemblyError if Newton fails or
    the assembly mode changes (an input singularity between samples).
    """
    mech = nlp.problem.mechanism
    n = nlp.layout.n
    passive = other_indices(n, act)
    a0 = mk.assembly_mode(nlp.problem.x_start[:n])
    qs, qd, qdd = q_spline(times), q_spline(times, 1), q_spline(times, 2)
    x = np.zeros((len(times), 2 * n))
    acc = np.zeros((len(times), n))
    for i in range(len(times)):
        q = qs[i].copy()
        for _ in range(20):
            eta = mech.closure_residual(q)
            if np.max(np.abs(eta), initial=0.0) < 1e-13:
                break
            q[passive] -= np.linalg.solve(mech.closure_jacobian(q)[:, passive], eta)
        else:
            raise AssemblyError(f"the path does not assemble at t = {times[i]:.3f} s")
        if mk.assembly_mode(q) != a0:
            raise AssemblyError(f"crosses an input singularity near t = {times[i]:.3f} s")
        jac = mech.closure_jacobian(q)
        v = assembler.lift_velocity(q, qd[i, act], jac)
        x[i] = np.concatenate([q, v])
        acc[i] = assembler.lift_acceleration(q, v, qdd[i, act], jac)
    inv = nlp.dynamics.constrained_inverse_dynamics_fun().map(len(times))
    tau, lam = (np.array(r).T for r in inv(x[:, :n].T, x[:, n:].T, acc.T))
    return x, acc, tau, lam


def _turns(mk: ModeKinematics, q_end: np.ndarray, q_goal: np.ndarray) -> str | None:
    """A sentence naming the joints where q_end and q_goal differ by whole turns, else None."""
    names = mk.mechanism.joint_names
    diff = q_goal - q_end
    turns = np.round(diff / _TWO_PI)
    bad = [i for i in range(len(diff)) if turns[i] != 0 and abs(diff[i] - _TWO_PI * turns[i]) < 1e-6]
    if not bad:
        return None
    return ", ".join(f"{names[i]} by {int(turns[i]):+d} turn(s) (the path arrives at "
                     f"{q_end[i]:.6g} rad, the goal asks {q_goal[i]:.6g} rad)" for i in bad)


def natural_goal(mk: ModeKinematics, q_start: np.ndarray, q_goal: np.ndarray,
                 horizon: float = 1.0) -> np.ndarray:
    """``q_goal`` with its revolute joints moved by whole turns to where the first path of
    the family that assembles arrives (the same configuration; the winding a mode-aware
    path gives it). For task-space goals, whose joint angles the user did not choose;
    ``q_goal`` unchanged when no path assembles or none arrives there."""
    pb = _PathBuilder(mk, q_start, q_goal, horizon)
    if 0 in pb.w0 or 0 in pb.wg or not mk.legs:
        return np.array(q_goal, float)
    for _, waypoints, bulge in pb.candidates():
        if isinstance(waypoints, Exception):
            continue
        try:
            _, q_s = pb.joint_samples(waypoints, bulge)
        except AssemblyError:
            continue
        diff = q_goal - q_s[-1]
        turns = np.round(diff / _TWO_PI)
        if np.allclose(diff, _TWO_PI * turns, atol=1e-6):
            return np.array(q_goal, float) - _TWO_PI * turns
    return np.array(q_goal, float)


def taskspace_guess(nlp: CollocationNLP, modes: ModeKinematics | None = None,
                    only: str | None = None) -> Guess:
    """The least-objective member of the task-space family (module docstring).

    ``only``: build just the family member with this label (e.g. ``"via leg1 at 0.50"``), to
    compare seeds.

    Raises:
        AssemblyError: the mechanism has no legs, start and goal differ in assembly mode
            (no Type-2 crossing is planned by this family), or no candidate assembles.
        ProblemError: every candidate that assembles arrives at the goal's configuration but
            with some joint whole turns away from the asked angle (the reason names them).
    """
    mk = modes or mode_kinematics(nlp.problem.mechanism)
    if not mk.legs:
        raise AssemblyError(f"task-space guess: {getattr(mk, 'no_legs_reason', 'no legs')}")
    n = nlp.layout.n
    pb = _PathBuilder(mk, nlp.problem.x_start[:n], nlp.problem.x_goal[:n], nlp.problem.horizon)
    assembler = Assembler(nlp.dynamics)
    a0, ag = mk.assembly_mode(pb.q0), mk.assembly_mode(pb.qg)
    if a0 != ag:
        raise AssemblyError(f"start and goal differ in assembly mode ({a0:+d} -> {ag:+d}): "
                            "task-space paths keep the assembly mode")
    if 0 in pb.w0 or 0 in pb.wg:
        raise AssemblyError("start or goal is at a leg's serial singularity")
    if hasattr(mk, "wrap_near"):  # the winding a mode-aware path gives the goal's configuration
        q_nat = natural_goal(mk, pb.q0, mk.wrap_near(pb.qg, pb.q0), pb.horizon)
        turns = _turns(mk, q_nat, pb.qg)
        if turns:
            raise ProblemError(
                f"the goal asks joint {turns}: the same configuration, but wound by whole "
                "turns; a switch that also winds joints is not planned: give the goal with "
                "the angles the path arrives at")
    times_grid = _all_times(nlp)
    family, best = [], None
    turn_reasons = []
    for label, waypoints, bulge in pb.candidates():
        if only is not None and label != only:
            continue
        if isinstance(waypoints, Exception):
            family.append(PathCandidate(label, False, None, str(waypoints)))
            continue
        try:
            t_s, q_s = pb.joint_samples(waypoints, bulge)
            act = mk.mechanism.actuated_indices()
            keep = np.concatenate([[True], np.diff(t_s) > 1e-12])
            from scipy.interpolate import CubicSpline  # here: scipy's import is slow

            spline = CubicSpline(t_s[keep], q_s[keep], bc_type="clamped")
            x, a, tau, lam = grid_states(nlp, mk, assembler, times_grid, spline, act)
        except AssemblyError as exc:
            family.append(PathCandidate(label, False, None, str(exc).split(";")[0]))
            continue
        q_end = x[nlp.layout.N, :n]  # the last knot
        if not np.allclose(q_end, pb.qg, atol=1e-6):
            turns = _turns(mk, q_end, pb.qg)
            if turns:
                turn_reasons.append(turns)
            family.append(PathCandidate(label, False, None,
                                        f"winds {turns}" if turns else "ends on another branch"))
            continue
        nk = nlp.layout.N + 1
        obj = _objective(nlp, tau[nk:])
        family.append(PathCandidate(label, True, obj))
        if best is None or obj < best[0]:
            best = (obj, _pack(nlp, x, a, tau, lam), label)
    if best is None:
        if turn_reasons:
            raise ProblemError(
                "the goal is the configuration a mode-aware path reaches, but with joint "
                f"{turn_reasons[0]}; a switch that also winds a joint by whole turns is not "
                "planned: give the goal with the angle the path arrives at")
        raise AssemblyError("no task-space path assembles from start to goal: "
                            + "; ".join(f"{c.label}: {c.reason}" for c in family))
    return Guess(best[1], "task", best[0], None, tuple(family))

"""Start and goal states of a switch, from the command line's ways of naming them.

- ``--example K``: the paper's q_I and the q_F of Example K (paper angles, projected).
- ``--from Q --to Q``: configurations; for the paper's five-bar in its absolute angles
  [phi, psi, rho, theta] (rad), otherwise in Pinocchio joint order. Each is projected onto
  the closure manifold (refused if it is more than 0.05 away); both at rest.
- ``--from-actuated V.. / --to-actuated V..`` (any mechanism): actuated coordinates; the
  passive ones by Newton assembly from ``--branch Q`` (a configuration on the wanted
  branch, Pinocchio order; default the reference configuration for the start and the start
  for the goal).
- ``--to-point X Y --output-mode SA SB`` (five-bar): the inverse-kinematics solution at P in
  that output mode, on the start's input mode if there is one there.
"""

from __future__ import annotations

import numpy as np

from . import examples as ex
from . import fivebar as fb
from .assembly import Assembler, project_configuration
from .dynamics import SymbolicDynamics
from .errors import ProblemError


def _at_rest(q: np.ndarray) -> np.ndarray:
    return np.concatenate([q, np.zeros_like(q)])


def resolve_targets(mechanism, args) -> tuple[np.ndarray, np.ndarray, dict]:
    """(x_start, x_goal, labels) from parsed CLI arguments."""
    paper = ex.is_paper_fivebar(mechanism)
    names = mechanism.joint_names
    dyn = SymbolicDynamics(mechanism)
    labels: dict = {}

    def configuration(values, what):
        q = np.asarray(values, float)
        if q.shape != (mechanism.nv,):
            raise ProblemError(f"{what} needs {mechanism.nv} values, got {q.size}")
        if not np.all(np.isfinite(q)):
            raise ProblemError(f"{what} contains NaN or inf: {values}")
        if paper:
            # min-norm Newton first: converges from far away and says how far q is
            _, rough = fb.project_to_manifold(q, max_iter=200, nearest=False)
            if rough > 0.05:
                raise ProblemError(f"{what} = {q.tolist()} is about {rough:.3g} rad from the "
                                   "closure manifold: not an assembled configuration")
            q_paper, dist = fb.project_to_manifold(q)
            if dist > 0.05:
                raise ProblemError(f"{what} = {q.tolist()} is {dist:.3g} rad from the closure "
                                   "manifold: not an assembled configuration")
            labels[what] = {"q_paper_given": q.tolist(), "q_paper": q_paper.tolist(),
                            "projection_distance_rad": dist}
            return fb.q_paper_to_pinocchio(q_paper, names)
        q_proj, dist = project_configuration(dyn, q)
        labels[what] = {"q_given": q.tolist(), "projection_distance": dist}
        return q_proj

    if getattr(args, "example", None):
        if not paper:
            raise ProblemError("--example needs the paper's five-bar (models/fivebar.urdf)")
        cfg = ex.example_configurations(mechanism)
        goal = cfg[f"example{args.example}_q_F"]
        labels.update(example=args.example, q_F_paper_given=goal.q_paper_given.tolist(),
                      q_F_paper=goal.q_paper.tolist(),
                      q_F_projection_distance_rad=goal.projection_distance_rad)
        return _at_rest(cfg["q_I"].q), _at_rest(goal.q), labels
    branch = getattr(args, "branch", None)
    if branch is not None:
        branch = np.asarray(branch, float)
        if branch.shape != (mechanism.nv,) or not np.all(np.isfinite(branch)):
            raise ProblemError(f"--branch needs {mechanism.nv} finite values (Pinocchio order "
                               f"{', '.join(names)})")

    def assembled(values, what, q_ref):
        v = np.asarray(values, float)
        if v.shape != (mechanism.n_actuated,):
            raise ProblemError(f"{what} needs {mechanism.n_actuated} values, one per actuated "
                               f"joint ({', '.join(mechanism.actuated_joints)}), got {v.size}")
        if not np.all(np.isfinite(v)):
            raise ProblemError(f"{what} contains NaN or inf: {values}")
        q = Assembler(dyn).assemble(v, q_ref).q
        labels[what] = {"actuated": v.tolist(), "q": q.tolist()}
        return q

    if getattr(args, "from_actuated", None) is not None and args.q_from:
        raise ProblemError("give the start once: --from or --from-actuated, not both")
    if getattr(args, "to_actuated", None) is not None and args.q_to is not None:
        raise ProblemError("give the goal once: --to or --to-actuated, not both")
    if getattr(args, "from_actuated", None) is not None:
        q_start = assembled(args.from_actuated, "--from-actuated",
                            mechanism.neutral() if branch is None else branch)
    elif args.q_from:
        q_start = configuration(args.q_from, "--from")
    else:
        q_start = ex.example_configurations(mechanism)["q_I"].q if paper else mechanism.neutral()
    if getattr(args, "to_actuated", None) is not None:
        q_goal = assembled(args.to_actuated, "--to-actuated", q_start if branch is None else branch)
        return _at_rest(q_start), _at_rest(q_goal), labels
    if args.q_to is not None:
        return _at_rest(q_start), _at_rest(configuration(args.q_to, "--to")), labels
    if args.to_point is not None:
        if not paper:
            raise ProblemError("--to-point needs the paper's five-bar")
        if args.output_mode is None:
            raise ProblemError("--to-point needs --output-mode SA SB (each +1 or -1)")
        want = tuple(int(np.sign(s)) for s in args.output_mode)
        q_start_paper = fb.q_pinocchio_to_paper(q_start, names)
        sols = [s for s in fb.inverse_kinematics(np.asarray(args.to_point), q_ref=q_start_paper)
                if fb.output_mode(s) == want]
        if not sols:
            raise ProblemError(f"no assembly reaches P = {list(args.to_point)} m in output mode "
                               f"{want}: unreachable goal")
        same = [s for s in sols if fb.input_mode(s) == fb.input_mode(q_start_paper)]
        q_goal = (same or sols)[0]
        labels.update(to_point=list(args.to_point), output_mode=list(want),
                      q_F_paper=q_goal.tolist())
        return _at_rest(q_start), _at_rest(fb.q_paper_to_pinocchio(q_goal, names)), labels
    raise ProblemError("say where to go: --example K, --to Q, --to-actuated V.., or "
                       "--to-point X Y --output-mode SA SB")

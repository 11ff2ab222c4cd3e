"""Start and goal states of a switch, from the command line's ways of naming them.

Every way goes through the mechanism's mode kinematics (:func:`fivebar_pin.modes.mode_kinematics`),
so the paper's five-bar and any other mechanism are named the same way:

- ``--example K``: the mechanism's example K (the paper's five-bar: q_I and the q_F of
  Example K, paper angles, projected); refused together with any other way of naming the
  start or the goal (:func:`check_example_alone`).
- ``--from Q --to Q``: configurations in the mechanism's user coordinates (the five-bar: the
  paper's absolute angles [phi, psi, rho, theta] [rad]; otherwise Pinocchio joint order),
  projected onto the closure manifold (refused if more than 0.05 away); both at rest.
- ``--from-actuated V.. / --to-actuated V..``: actuated coordinates; the passive ones by
  Newton assembly from ``--branch Q`` (Pinocchio order; default the reference configuration
  for the start and the start for the goal).
- ``--to-point X Y [Z]`` (output point [m], world frame; planar: the in-plane coordinates)
  or ``--to-pose X Y PHI`` (planar platform: centre [m] and rotation PHI [rad] from its
  orientation at q = 0, unwrapped): the goal by inverse kinematics of each leg on the asked
  branch, ``--working-mode S1 S2 ..`` (one +1/-1 per leg; default the start's; the
  five-bar's ``--output-mode SA SB`` is the same) and ``--assembly-mode S`` (default: what
  the legs give). Refused with the reason when no such configuration exists, and when the
  mechanism has fewer actuators than degrees of freedom. Under redundant actuation (more
  actuators) there is no assembly mode: the labels give None and an ``assembly_note``.

The returned labels record the start's and the goal's modes (``start_modes``,
``goal_modes``) and, for a task-space goal, what was asked (``asked_modes``).
"""

from __future__ import annotations

import numpy as np

from .assembly import Assembler
from .dynamics import SymbolicDynamics
from .errors import AssemblyError, ProblemError
from .modes import mode_kinematics
from .ocp.guess_taskspace import natural_goal


#: every other way of naming the start or the goal (option, attribute of the parsed
#: arguments): none goes with ``--example K``, which has its own start and goal
TARGET_OPTIONS = (("--from", "q_from"), ("--to", "q_to"), ("--from-actuated", "from_actuated"),
                  ("--to-actuated", "to_actuated"), ("--to-point", "to_point"),
                  ("--to-pose", "to_pose"), ("--branch", "branch"),
                  ("--working-mode", "working_mode"), ("--assembly-mode", "assembly_mode"),
                  ("--output-mode", "output_mode"))


def check_example_alone(args) -> None:
    """ProblemError naming them when ``args`` give ``--example`` together with another way of
    naming the start or goal (:data:`TARGET_OPTIONS`; the boundary velocities
    ``--from-velocity`` / ``--to-velocity`` are not one). The one check of every command that
    takes ``--example``, before any work."""
    example = getattr(args, "example", None)
    if example is None:
        return
    given = [flag for flag, key in TARGET_OPTIONS if getattr(args, key, None) is not None]
    if given:
        raise ProblemError(f"--example {example} has its own start and goal; drop "
                           f"{', '.join(given)} (or drop --example)")


def _at_rest(q: np.ndarray) -> np.ndarray:
    return np.concatenate([q, np.zeros_like(q)])


def _mode_labels(mk, q) -> dict:
    """Working modes per leg and the assembly mode; the assembly mode None, with the reason
    in ``assembly_note``, when the mode kinematics define none (the generic ones under
    redundant actuation: the passive Jacobian has more rows than columns, no determinant)."""
    lab = mk.labels(q)
    out = {"working": list(lab.working), "assembly": lab.assembly,
           "legs": [leg.name for leg in mk.legs]}
    if lab.assembly is None:
        out["assembly_note"] = mk.no_assembly_reason
    return out


def _check_task_actuation(mechanism, flag: str) -> None:
    """ProblemError unless the mechanism has at least as many actuators as degrees of
    freedom: with fewer, the actuated coordinates do not determine the passive ones (as for
    --to-actuated)."""
    nv, m, nc = mechanism.nv, mechanism.n_actuated, mechanism.n_constraints
    dof, n_passive = nv - nc, nv - m
    if m < dof:
        raise ProblemError(
            f"{flag}: {mechanism.name} has {m} actuated joints "
            f"({', '.join(mechanism.actuated_joints)}) for {dof} degrees of freedom: too few "
            f"to hold a task-space goal ({n_passive} passive coordinates but {nc} closure "
            f"rows); actuate at least {dof} joints (--actuated)")


def _task_goal(mechanism, mk, args, q_start, labels) -> np.ndarray | None:
    """The goal of ``--to-point`` / ``--to-pose`` (None if neither is given)."""
    point, pose = getattr(args, "to_point", None), getattr(args, "to_pose", None)
    if point is None and pose is None:
        return None
    if point is not None and pose is not None:
        raise ProblemError("give the goal once: --to-point or --to-pose, not both")
    if not mk.legs:
        raise ProblemError(f"--to-point/--to-pose need a mechanism with an output frame and "
                           f"legs; {mechanism.name}: {getattr(mk, 'no_legs_reason', 'none')}")
    x = np.asarray(point if point is not None else pose, float)
    flag = "--to-point" if point is not None else "--to-pose"
    _check_task_actuation(mechanism, flag)
    n_task = len(mk.task_labels)
    want_pose = any(lab.startswith("phi") for lab in mk.task_labels)
    if flag == "--to-pose" and not want_pose:
        raise ProblemError(f"--to-pose needs a planar platform with 3 degrees of freedom; "
                           f"{mechanism.name}'s output is a point: use --to-point "
                           f"{' '.join(lab.split()[0].upper() for lab in mk.task_labels)}")
    if flag == "--to-point" and want_pose:
        raise ProblemError(f"{mechanism.name}'s platform has a pose (x, y, phi): use --to-pose "
                           "X Y PHI")
    if x.shape != (n_task,):
        raise ProblemError(f"{flag} needs {n_task} values ({', '.join(mk.task_labels)}), "
                           f"got {x.size}")
    if not np.all(np.isfinite(x)):
        raise ProblemError(f"{flag} contains NaN or inf: {x.tolist()}")
    working = getattr(args, "working_mode", None)
    output_mode = getattr(args, "output_mode", None)
    if working is not None and output_mode is not None:
        raise ProblemError("give the working modes once: --working-mode or --output-mode")
    working = working if working is not None else output_mode
    if working is None:
        working = mk.working_modes(q_start)
        if 0 in working:
            raise ProblemError("the start is at a leg's serial singularity: give "
                               "--working-mode explicitly")
    working = tuple(int(np.sign(s)) for s in working)
    if len(working) != len(mk.legs) or 0 in working:
        legs = ", ".join(leg.name for leg in mk.legs)
        if output_mode is not None:  # the five-bar's two-dyad form of --working-mode
            raise ProblemError(f"--output-mode SA SB is the five-bar's form (two dyads); "
                               f"{mechanism.name} has {len(mk.legs)} legs ({legs}): give "
                               f"--working-mode with one +1 or -1 per leg")
        raise ProblemError(f"--working-mode needs one +1 or -1 per leg ({legs}), got "
                           f"{list(working)}")
    assembly = getattr(args, "assembly_mode", None)
    if assembly is not None and mk.assembly_mode(q_start) is None:
        raise ProblemError(f"--assembly-mode: {mechanism.name} has none to ask for: "
                           f"{mk.no_assembly_reason}")
    try:
        q_goal = mk.inverse_kinematics(x, working, assembly, q_ref=q_start)
    except AssemblyError as exc:
        raise ProblemError(f"{flag} {' '.join(f'{v:g}' for v in x)}: unreachable goal: "
                           f"{exc}") from None
    if mk.default_guess == "taskspace":  # the joint angles a mode-aware path arrives at
        q_goal = natural_goal(mk, q_start, q_goal)
    labels["asked_modes"] = {"working": list(working), "assembly": assembly}
    labels["to_point" if point is not None else "to_pose"] = x.tolist()
    if output_mode is not None:
        labels["output_mode"] = list(working)
    return q_goal


def resolve_targets(mechanism, args) -> tuple[np.ndarray, np.ndarray, dict]:
    """(x_start, x_goal, labels) from parsed CLI arguments."""
    mk = mode_kinematics(mechanism, getattr(args, "end_effector", None))
    names = mechanism.joint_names
    dyn = SymbolicDynamics(mechanism)
    labels: dict = {}

    def finish(q_start, q_goal):
        if mk.legs or mechanism.n_actuated == mechanism.nv - mechanism.n_constraints:
            labels["start_modes"] = _mode_labels(mk, q_start)
            labels["goal_modes"] = _mode_labels(mk, q_goal)
        return _at_rest(q_start), _at_rest(q_goal), labels

    def configuration(values, what):
        q = np.asarray(values, float)
        if q.shape != (mechanism.nv,):
            raise ProblemError(f"{what} needs {mechanism.nv} values, got {q.size}")
        if not np.all(np.isfinite(q)):
            raise ProblemError(f"{what} contains NaN or inf: {values}")
        try:
            q_pin, lab = mk.user_configuration(q)
        except ProblemError as exc:
            raise ProblemError(f"{what} = {exc}") from None
        labels[what] = lab
        return q_pin

    check_example_alone(args)
    if getattr(args, "example", None) is not None:
        q_start, q_goal, lab = mk.example(args.example)
        labels.update(lab)
        return finish(q_start, q_goal)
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
        q = Assembler(dyn).assemble(v, q_ref, what=what).q
        labels[what] = {"actuated": v.tolist(), "q": q.tolist()}
        return q

    if getattr(args, "from_actuated", None) is not None and args.q_from:
        raise ProblemError("give the start once: --from or --from-actuated, not both")
    task_given = (getattr(args, "to_point", None) is not None
                  or getattr(args, "to_pose", None) is not None)
    goals = [getattr(args, "to_actuated", None) is not None, args.q_to is not None, task_given]
    if sum(goals) > 1:
        raise ProblemError("give the goal once: --to, --to-actuated, --to-point or --to-pose")
    if getattr(args, "from_actuated", None) is not None:
        q_start = assembled(args.from_actuated, "--from-actuated",
                            mechanism.neutral() if branch is None else branch)
    elif args.q_from:
        q_start = configuration(args.q_from, "--from")
    else:
        q_start = mk.default_start()
    if getattr(args, "to_actuated", None) is not None:
        q_goal = assembled(args.to_actuated, "--to-actuated", q_start if branch is None else branch)
        return finish(q_start, q_goal)
    if args.q_to is not None:
        return finish(q_start, configuration(args.q_to, "--to"))
    q_goal = _task_goal(mechanism, mk, args, q_start, labels)
    if q_goal is not None:
        if mk.result_arrays(q_goal[None]).get("q_paper") is not None:
            labels["q_F_paper"] = mk.result_arrays(q_goal[None])["q_paper"][0].tolist()
        return finish(q_start, q_goal)
    goals = ["--example K", "--to Q"] + [opt for opt, attr in (
        ("--to-actuated V..", "to_actuated"), ("--to-point X Y [Z]", "to_point"),
        ("--to-pose X Y PHI", "to_pose")) if hasattr(args, attr)]  # the command's own options
    task = (" (with --working-mode S.. per leg; the five-bar: --output-mode SA SB)"
            if hasattr(args, "to_point") else "")
    raise ProblemError(f"say where to go: {', '.join(goals[:-1])} or {goals[-1]}{task}")

"""3-RRR working- and assembly-mode switches (models/three_rrr.urdf): plan, check, time.

Cases (start: the reference configuration, platform centre at the origin, rotation 0, every
working mode -1, assembly mode -1; goals by leg inverse kinematics, as the CLI's
``--to-pose X Z PHI --working-mode ... --assembly-mode ...``):

- ``leg1``: leg 1's elbow flips, the platform moves to (0.04, -0.02) m and turns 0.3 rad;
- ``legs23``: the elbows of legs 2 and 3 flip, the platform moves to (0.02, -0.02) m;
- ``assembly``: same working modes, the assembly mode flips (a Type-2 crossing), the
  platform turns -1.0 rad about its centre;
- ``turn``: leg 1's goal of ``leg1`` with elbow B1 one turn (2 pi) away: refused up front.

Gravity: the file's default (-z, in the mechanism's x-z plane: a vertical 3-RRR holding its
weight) or, with ``--horizontal``, -y (normal to the plane: mounted on a table, no gravity
torque; how issue 11's targets were first measured and how tests/test_three_rrr.py's switch
tests load it).

For each case: the default guess (``auto``) solved ``--repeat`` times (median solve time
and iterations), and the best accepted Joule heat over every seed (each task-space family
member, Case II coarse-to-fine and direct). Prints one table; ``--markdown`` prints the rows
for docs/results.md. Timings depend on the machine's load: the script prints ``uptime``.

Usage: python scripts/three_rrr_example.py [--N 50] [--repeat 3] [--cases leg1 legs23 ...]
       [--horizontal] [--markdown]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from fivebar_pin.errors import FivebarPinError, ProblemError  # noqa: E402
from fivebar_pin.mechanism import Mechanism  # noqa: E402
from fivebar_pin.modes import mode_kinematics  # noqa: E402
from fivebar_pin.ocp.guess_taskspace import natural_goal, taskspace_guess  # noqa: E402
from fivebar_pin.ocp.problem import SwitchProblem  # noqa: E402
from fivebar_pin.ocp.transcription import TranscriptionSettings  # noqa: E402
from fivebar_pin.planner import plan_switch  # noqa: E402

URDF = REPO / "models" / "three_rrr.urdf"
HORIZON_S = 1.5
HORIZONTAL_GRAVITY = (0.0, -9.81, 0.0)  # [m/s^2] normal to the x-z plane: no gravity torque
CASES = {  # pose (x, z, phi) [m, m, rad], working modes, assembly mode
    "leg1": ((0.04, -0.02, 0.3), (1, -1, -1), -1),
    "legs23": ((0.02, -0.02, 0.0), (-1, 1, 1), -1),
    "assembly": ((0.0, 0.0, -1.0), (-1, -1, -1), 1),
}


def problem_for(mech, case: str) -> SwitchProblem:
    mk = mode_kinematics(mech)
    q0 = mech.reference_configuration()
    pose, working, assembly = CASES["leg1" if case == "turn" else case]
    qg = mk.inverse_kinematics(np.array(pose), working, assembly, q_ref=q0)
    qg = natural_goal(mk, q0, qg)  # as --to-pose does: the winding a mode-aware path gives
    if case == "turn":
        qg = qg.copy()
        qg[list(mech.joint_names).index("B1")] += 2 * np.pi
    labels = {"to_pose": list(pose), "asked_modes": {"working": list(working),
                                                     "assembly": assembly}}
    return SwitchProblem(mech, np.r_[q0, 0 * q0], np.r_[qg, 0 * qg], HORIZON_S, labels=labels)


def seeds(problem, settings):
    """(name, guess) of every seed tried for the best result."""
    from fivebar_pin.dynamics import SymbolicDynamics
    from fivebar_pin.ocp.transcription import CollocationNLP

    out = [("auto", "auto"), ("Case II", "linear")]
    nlp = CollocationNLP(problem, settings, SymbolicDynamics(problem.mechanism))
    try:
        family = taskspace_guess(nlp).family
    except FivebarPinError:
        return out
    for cand in family:
        if cand.assembled:
            out.append((cand.label, lambda nlp, lab=cand.label: taskspace_guess(nlp, only=lab)))
    return out


def run_case(mech, case: str, n: int, repeat: int) -> dict:
    settings = TranscriptionSettings(N=n)
    problem = problem_for(mech, case)
    if case == "turn":
        t0 = time.perf_counter()
        try:
            plan_switch(problem, settings, quiet=True)
            return {"case": case, "refused": None}
        except ProblemError as exc:
            return {"case": case, "refused": str(exc), "time_s": time.perf_counter() - t0}
    runs = [plan_switch(problem, settings, quiet=True) for _ in range(repeat)]
    first = runs[0].summary
    row = {"case": case, "accepted": all(r.accepted for r in runs),
           "joule_J": first["joule_energy_J"], "guess": first["guess"]["case"],
           "strategy": first["guess"].get("strategy"),
           "iterations": statistics.median(r.summary["iterations"] for r in runs),
           "solve_s": statistics.median(r.summary["time_solve_s"] for r in runs),
           "guess_s": statistics.median(r.summary["time_guess_s"] for r in runs),
           "crossings": {k: [round(t, 3) for t in v] for k, v in first["crossings_s"].items()
                         if v},
           "rejection": "; ".join(runs[0].rejection_reasons),
           "goal_modes_ok": runs[0].summary["labels"]["asked_modes"]["working"]
           == list(mode_kinematics(mech).working_modes(runs[0].q[-1]))}
    best = (np.inf, None)
    for name, guess in seeds(problem, settings):
        try:
            r = runs[0] if name == "auto" else plan_switch(problem, settings, guess=guess,
                                                           quiet=True)
        except FivebarPinError:
            continue
        if r.accepted and r.summary["joule_energy_J"] < best[0]:
            best = (r.summary["joule_energy_J"], name)
    row["best_joule_J"], row["best_seed"] = best
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--N", type=int, default=50)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--cases", nargs="+", default=[*CASES, "turn"],
                        choices=[*CASES, "turn"])
    parser.add_argument("--markdown", action="store_true")
    parser.add_argument("--horizontal", action="store_true",
                        help="gravity -y, normal to the plane (default: the file's, -z)")
    args = parser.parse_args()
    mech = Mechanism.from_urdf(URDF, gravity=HORIZONTAL_GRAVITY if args.horizontal else None)
    g = np.asarray(mech.model.gravity.linear).round(3).tolist()
    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f} "
          f"(1, 5, 15 min), N = {args.N}, T = {HORIZON_S} s, repeat {args.repeat}, gravity "
          f"{g} m/s^2")
    for case in args.cases:
        row = run_case(mech, case, args.N, args.repeat)
        if case == "turn":
            print(f"{case:9s} refused in {row.get('time_s', float('nan')):.2f} s: {row['refused']}")
            continue
        ratio = (f"{row['joule_J'] / row['best_joule_J']:.3f}" if np.isfinite(row["best_joule_J"])
                 else "none: no seed accepted")
        line = (f"{case:9s} accepted {row['accepted']}  Joule {row['joule_J']:.4e} J  best "
                f"{row['best_joule_J']:.4e} J ({row['best_seed']}, ratio {ratio})  "
                f"iterations {row['iterations']}  solve {row['solve_s']:.2f} s  guess "
                f"{row['guess_s']:.2f} s  seed {row['guess']} [{row['strategy']}]  goal modes "
                f"as asked {row['goal_modes_ok']}  crossings {row['crossings']}"
                + (f"  rejected: {row['rejection']}" if row["rejection"] else ""))
        if args.markdown:
            line = (f"| {case} | {row['accepted']} | {row['joule_J']:.4e} | "
                    f"{row['best_joule_J']:.4e} ({row['best_seed']}) | {row['iterations']} | "
                    f"{row['solve_s']:.2f} | {row['guess_s']:.2f} | {row['crossings']} |")
        print(line, flush=True)


if __name__ == "__main__":
    main()

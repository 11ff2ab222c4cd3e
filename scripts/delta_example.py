"""Delta robot (models/delta.urdf): a working-mode switch of leg 1, planned, saved and
exported for the browser.

Start: the reference configuration (platform point P at (0, 0, -0.1256) m, z up, every working
mode -1, assembly mode +1). Goal: P = (0, 0.03, -0.15) m with leg 1's elbow flipped
(working modes (+1, -1, -1)), the same as

    fivebar-pin switch --urdf models/delta.urdf --to-point 0 0.03 -0.15 --working-mode 1 -1 -1

Writes DIR/delta_leg1.npz (+ .json) and DIR/delta_leg1.html (Meshcat replay with the legs'
singularity crossings marked); prints the summary line for docs/results.md.

Usage: python scripts/delta_example.py [--N 30] [--out results]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from fivebar_pin.mechanism import Mechanism  # noqa: E402
from fivebar_pin.modes import mode_kinematics  # noqa: E402
from fivebar_pin.ocp.guess_taskspace import natural_goal  # noqa: E402
from fivebar_pin.ocp.problem import SwitchProblem  # noqa: E402
from fivebar_pin.ocp.transcription import TranscriptionSettings  # noqa: E402
from fivebar_pin.planner import plan_switch  # noqa: E402
from fivebar_pin.viz.player import export_html  # noqa: E402

URDF = REPO / "models" / "delta.urdf"
GOAL_M = (0.0, 0.03, -0.15)
WORKING = (1, -1, -1)
HORIZON_S = 1.5


def delta_problem(mech: Mechanism) -> SwitchProblem:
    mk = mode_kinematics(mech)
    q0 = mech.reference_configuration()
    qg = natural_goal(mk, q0, mk.inverse_kinematics(np.array(GOAL_M), WORKING, q_ref=q0))
    return SwitchProblem(mech, np.r_[q0, 0 * q0], np.r_[qg, 0 * qg], HORIZON_S,
                         labels={"to_point": list(GOAL_M),
                                 "asked_modes": {"working": list(WORKING), "assembly": None}})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--N", type=int, default=30)
    parser.add_argument("--out", type=Path, default=REPO / "results")
    args = parser.parse_args()
    mech = Mechanism.from_urdf(URDF)
    result = plan_switch(delta_problem(mech), TranscriptionSettings(N=args.N), quiet=True)
    s = result.summary
    mk = mode_kinematics(mech)
    args.out.mkdir(parents=True, exist_ok=True)
    path = result.save(args.out / "delta_leg1", force=True)
    markers = [(t, name, "input" if name.startswith("input") else "output")
               for name, ts in s["crossings_s"].items() for t in ts]
    page = export_html(mech, result.t, result.q, args.out / "delta_leg1.html",
                       ee_frame="end_effector", markers=markers)
    load = os.getloadavg()
    print(f"load {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; N = {args.N}, T = {HORIZON_S} s")
    print(f"accepted {result.accepted}  Joule {s['joule_energy_J']:.4f} J (guess "
          f"{s['guess_joule_energy_J']:.4f} J, {s['guess']['case']}, "
          f"{s['guess'].get('strategy')})  iterations {s['iterations']}  solve "
          f"{s['time_solve_s']:.2f} s  guess {s['time_guess_s']:.2f} s  build "
          f"{s['time_build_s']:.2f} s")
    print(f"modes start {mk.labels(result.q[0]).describe(mk.legs)}; goal "
          f"{mk.labels(result.q[-1]).describe(mk.legs)}")
    print("crossings " + ", ".join(f"{k}: {[round(t, 3) for t in v]} s"
                                   for k, v in s["crossings_s"].items()))
    print(f"saved {path}; replay {page}")


if __name__ == "__main__":
    main()

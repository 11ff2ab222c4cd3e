"""The ``fivebar-pin`` command line: parse, call the library, print. No logic of its own.

Commands: ``statics``, ``switch``, ``play``, ``plot``, ``robustness``. Errors of the library
(bad URDF, unreachable goal, failed solve, corrupt result) print one clear line on stderr
and exit non-zero (2 for bad input, 1 for a solve that did not succeed or was not accepted).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from pathlib import Path

import numpy as np

from .errors import FivebarPinError, ProblemError


def _print_json(obj) -> None:
    from .result import json_default

    print(json.dumps(obj, indent=2, default=json_default))


def _finite_floats(values, what: str) -> np.ndarray:
    arr = np.asarray(values, float)
    if not np.all(np.isfinite(arr)):
        raise FivebarPinError(f"{what}: NaN or inf in {values}")
    return arr


def _objective_scaling(text: str):
    """--objective-scaling: "hessian", "none" or a factor, checked by SolverOptions."""
    from .ocp.solve import SolverOptions

    named = {"hessian": "hessian", "none": None}
    try:
        value = named[text] if text in named else float(text)
        SolverOptions(objective_scaling=value)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"hessian, none or a positive number, got {text!r}") from None
    return value


def _mechanism(args):
    from .examples import FIVEBAR_URDF
    from .mechanism import Mechanism

    path = Path(args.urdf) if getattr(args, "urdf", None) else FIVEBAR_URDF
    gravity = _finite_floats(args.gravity, "--gravity") if getattr(args, "gravity", None) else None
    kw = {"gravity": gravity} if gravity is not None else {}
    return Mechanism.from_urdf(path, actuated=getattr(args, "actuated", None) or None, **kw)


# ---------------------------------------------------------------------- statics
def cmd_statics(args) -> int:
    from .examples import is_paper_fivebar
    from .statics import fivebar_statics_report, format_statics, generic_statics_report

    mech = _mechanism(args)
    if args.actuated_q is not None or not is_paper_fivebar(mech):
        q_act = None if args.actuated_q is None else _finite_floats(args.actuated_q, "--actuated-q")
        q_start = None if args.branch is None else _finite_floats(args.branch, "--branch")
        if q_start is not None and q_start.shape != (mech.nv,):
            raise ProblemError(f"--branch needs {mech.nv} values (Pinocchio order "
                               f"{', '.join(mech.joint_names)})")
        report = generic_statics_report(mech, q_act, q_start=q_start,
                                        end_effector=args.end_effector)
    else:
        report = fivebar_statics_report(mech)
    if args.json:
        _print_json(report)
    else:
        print(format_statics(report))
    return 0


# ---------------------------------------------------------------------- switch
def cmd_switch(args) -> int:
    from .ocp.collocation import CollocationScheme
    from .ocp.problem import SwitchProblem
    from .ocp.solve import SolverOptions
    from .ocp.transcription import Method, TranscriptionSettings
    from .planner import plan_switch
    from .result import TrajectoryResult
    from .switch_targets import resolve_targets

    mech = _mechanism(args)
    start, goal, labels = resolve_targets(mech, args)
    problem = SwitchProblem(mech, start, goal, args.T, labels=labels,
                            torque_bound=args.torque_bound, velocity_bound=args.velocity_bound)
    try:
        settings = TranscriptionSettings(method=Method(args.transcription), N=args.N, Nc=args.Nc,
                                         scheme=CollocationScheme(args.scheme),
                                         project_points=args.project_points)
    except ValueError as exc:
        raise ProblemError(str(exc)) from None
    guess = args.guess
    if guess not in ("auto", "linear"):
        guess = TrajectoryResult.load(guess)
        guess.check_mechanism(mech)
    result = plan_switch(problem, settings, guess=guess,
                         options=SolverOptions(max_iter=args.max_iter, progress=not args.quiet,
                                               objective_scaling=args.objective_scaling),
                         quiet=args.quiet)
    name = args.name or (f"example{args.example}" if args.example else "switch")
    path = (Path(args.out) / name).with_suffix(".npz")
    result.summary["result_file"] = str(path)  # the summary names its own file
    result.save(path)
    s = result.summary
    if args.json:
        _print_json({k: v for k, v in s.items() if k != "guess"} | {"guess_case": s["guess"]["case"]})
    else:
        print(_format_switch(s))
    return 0 if s["accepted"] else 1


def _format_switch(s: dict) -> str:
    lines = [
        f"status      {s['status']}  ({s['iterations']} iterations, build {s['time_build_s']:.2f} s,"
        f" guess {s['time_guess_s']:.2f} s, solve {s['time_solve_s']:.2f} s)",
        f"accepted    {s['accepted']}" + ("" if s["accepted"] else
                                          f"  ({'; '.join(s['rejection_reasons'])})"),
        f"Joule heat  {s['joule_energy_J']:.4f} J (guess {s['guess_joule_energy_J']:.4f} J, "
        f"Case {s['guess']['case']}), W_IF = {s['W_IF_J']:.4f} J",
        f"RMS torque  {np.round(s['rms_torque_Nm'], 4).tolist()} Nm",
        f"residuals   r_p = {s['r_p_m']:.2e} m, r_v = {s['r_v_mps']:.2e} m/s, e = {s['e_W']:.2e} W"
        f" (paper definition); projection jump {s['max_projection_jump']:.2e}",
        f"checks      element energy balance max {s['energy_balance_max_J']:.2e} J, "
        f"re-simulation error {s['resim_max_error_q']:.2e} rad",
        "crossings   " + ", ".join(f"{k}: {[round(t, 3) for t in v]} s"
                                   for k, v in s["crossings_s"].items()),
        *[f"warning     {w}" for w in s.get("warnings", [])],
        f"result      {s.get('result_file')}",
        f"watch it    fivebar-pin play {s.get('result_file')}   "
        f"(or --html FILE for a page to share)",
    ]
    return "\n".join(lines)


# ---------------------------------------------------------------------- play / plot / robustness
def _load_result(args, mech):
    from .result import TrajectoryResult

    result = TrajectoryResult.load(args.result)
    result.check_mechanism(mech)
    return result


def cmd_play(args) -> int:
    from .viz.player import export_html, serve, stop

    mech = _mechanism(args)
    result = _load_result(args, mech)
    kw = _player_kwargs(mech, result, args.end_effector)
    if args.html:
        path = export_html(mech, result.t, result.q, args.html, **kw)
        print(f"wrote {path} (open it in a browser: it replays with no server)")
        return 0
    vis, url = serve(mech, result.t, result.q, port=args.port, open_browser=not args.no_browser,
                     **kw)
    print(f"Meshcat viewer: {url}  (play/pause/scrub under Animations; Ctrl-C to stop)",
          flush=True)
    try:
        if not args.no_wait:
            signal.signal(signal.SIGTERM, _raise_interrupt)
            while True:
                time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        stop(vis)  # never leave a Meshcat server behind
    return 0


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def _player_kwargs(mech, result, frame: str | None = None) -> dict:
    """End-effector frame (given, else the five-bar's payload, else the last body) and the
    singularity crossings of the result as markers."""
    import pinocchio as pin

    markers = []
    for name, times in result.summary.get("crossings_s", {}).items():
        kind = "input" if name.startswith("input") else "output"
        markers += [(t, name, kind) for t in times]
    model = mech.model
    if frame is None:
        bodies = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
        frame = "link_payload" if model.existFrame("link_payload") else bodies[-1]
    elif not model.existFrame(frame):
        raise ProblemError(f"--end-effector: no frame named \"{frame}\" in {mech.name}")
    return {"ee_frame": frame, "markers": markers}


def cmd_plot(args) -> int:
    from .viz.plots import plot_result

    mech = _mechanism(args)
    result = _load_result(args, mech)
    out_dir = args.out or Path(args.result).parent
    runs = None
    if args.robustness:  # Fig. 6: the disturbed PI runs beside the optimum
        from .simulate import PIGains, robustness_study

        found: dict = {}
        robustness_study(mech, result, gains=PIGains(kp=args.kp, ki=args.ki, kd=args.kd),
                         joint_damping=args.joint_damping, runs_out=found)
        runs = dict(found)  # labelled "PI, tau_d <signs>" by the plot
    for path in plot_result(mech, result, out_dir=out_dir, robustness=runs):
        print(f"wrote {path}")
    return 0


def cmd_robustness(args) -> int:
    from .simulate import PIGains, robustness_study

    mech = _mechanism(args)
    result = _load_result(args, mech)
    report = robustness_study(mech, result, gains=PIGains(kp=args.kp, ki=args.ki, kd=args.kd),
                              joint_damping=args.joint_damping)
    if args.json:
        _print_json(report)
    else:
        for sign, run in report["runs"].items():
            ts = run["settling_time_s"]
            print(f"tau_d {sign}: settling {'never' if ts is None else f'{ts:.3f} s'}, "
                  f"thermal loss {run['thermal_loss_J']:.4f} J  {run.get('reason', '')}")
        print(f"worst thermal loss {report['worst_thermal_loss_J']:.4f} J, optimum "
              f"{report['optimal_thermal_loss_J']:.4f} J")
    return 0


# ---------------------------------------------------------------------- parser
def _add_model_args(p) -> None:
    p.add_argument("--urdf", help="URDF+ file of the mechanism (default: models/fivebar.urdf)")
    p.add_argument("--actuated", nargs="+", metavar="NAME",
                   help="actuated joints (default: those with a <transmission>)")
    p.add_argument("--gravity", nargs=3, type=float, metavar=("GX", "GY", "GZ"),
                   help="world gravity [m/s^2] (default 0 -9.81 0)")


def _add_gain_args(p) -> None:
    p.add_argument("--kp", type=float, default=1.0, help="[N m/rad] (paper: 1)")
    p.add_argument("--ki", type=float, default=0.1,
                   help="[N m/rad], multiplies the sum of errors over steps (paper: 0.1)")
    p.add_argument("--kd", type=float, default=0.0, help="[N m s/rad] (paper: none)")
    p.add_argument("--joint-damping", type=float, default=0.0, help="[N m s/rad] on every joint")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fivebar-pin",
        description="Dynamic output-mode switching of closed-chain mechanisms "
                    "(Pinocchio + CasADi + IPOPT).")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("statics", help="static holding torques, energies, modes")
    _add_model_args(p)
    p.add_argument("--actuated-q", nargs="+", type=float, metavar="V",
                   help="actuated coordinates [rad or m]: assemble and report (any mechanism)")
    p.add_argument("--branch", nargs="+", type=float, metavar="Q",
                   help="configuration (Pinocchio order) Newton starts from: picks the assembly "
                        "branch (default: the reference configuration)")
    p.add_argument("--end-effector", metavar="FRAME", help="frame for output singularities")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_statics)

    p = sub.add_parser("switch", help="plan a minimum-Joule-heat switch and save the result")
    _add_model_args(p)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--example", type=int, choices=(1, 2), help="the paper's Example 1 or 2")
    g.add_argument("--from", dest="q_from", nargs="+", type=float, metavar="Q",
                   help="start configuration (five-bar: paper angles phi psi rho theta [rad]; "
                        "other mechanisms: Pinocchio joint order); default: q_I = 0")
    p.add_argument("--to", dest="q_to", nargs="+", type=float, metavar="Q",
                   help="goal configuration, same convention as --from")
    p.add_argument("--from-actuated", nargs="+", type=float, metavar="V",
                   help="start: actuated coordinates, passive ones assembled (see --branch)")
    p.add_argument("--to-actuated", nargs="+", type=float, metavar="V",
                   help="goal: actuated coordinates, passive ones assembled (see --branch)")
    p.add_argument("--branch", nargs="+", type=float, metavar="Q",
                   help="configuration (Pinocchio order) on the assembly branch to use for "
                        "--from-actuated/--to-actuated (default: reference, then start)")
    p.add_argument("--to-point", nargs=2, type=float, metavar=("X", "Y"),
                   help="five-bar: goal end-effector point P [m] ...")
    p.add_argument("--output-mode", nargs=2, type=int, metavar=("SA", "SB"),
                   help="... and the wanted output mode (signs of dyads A0CP, B0DF: +1/-1)")
    p.add_argument("--N", type=int, default=100, help="elements (default 100)")
    p.add_argument("--Nc", type=int, default=4, help="collocation points per element (default 4)")
    p.add_argument("--T", type=float, default=1.5, help="horizon [s] (default 1.5)")
    p.add_argument("--transcription", choices=("projection", "plain"), default="projection")
    p.add_argument("--scheme", choices=("radau", "legendre"), default="radau")
    p.add_argument("--project-points", action="store_true",
                   help="also project the collocation states onto the closure manifold")
    p.add_argument("--guess", default="auto", help="auto | linear | a saved result (.npz)")
    p.add_argument("--torque-bound", type=float, help="|tau| bound [N m]")
    p.add_argument("--velocity-bound", type=float, help="|v| bound [rad/s]")
    p.add_argument("--max-iter", type=int, default=3000)
    p.add_argument("--objective-scaling", default="hessian", type=_objective_scaling,
                   metavar="hessian|none|FACTOR",
                   help="IPOPT objective scaling: hessian (default, unit mean torque Hessian), "
                        "none, or a positive factor")
    p.add_argument("--out", default="results", help="output directory (default results/)")
    p.add_argument("--name", help="result file stem (default exampleK or switch)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=cmd_switch)

    p = sub.add_parser("play", help="Meshcat playback of a result in a browser tab")
    _add_model_args(p)
    p.add_argument("result")
    p.add_argument("--html", metavar="FILE", help="write a self-contained HTML replay instead")
    p.add_argument("--port", type=int, help="Meshcat server port")
    p.add_argument("--end-effector", metavar="FRAME",
                   help="frame whose path is drawn (default: link_payload, else the last body)")
    p.add_argument("--no-browser", action="store_true", help="do not open a browser tab")
    p.add_argument("--no-wait", action="store_true", help="return after starting the server")
    p.set_defaults(func=cmd_play)

    p = sub.add_parser("plot", help="figures of a result (PNG and SVG next to it)")
    _add_model_args(p)
    p.add_argument("result")
    p.add_argument("--out", help="directory (default: beside the result)")
    p.add_argument("--robustness", action="store_true",
                   help="also simulate the disturbed PI runs (Eq. 21) for the thermal figure")
    _add_gain_args(p)
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("robustness", help="feedforward + PI under torque disturbances (Eq. 21)")
    _add_model_args(p)
    p.add_argument("result")
    _add_gain_args(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_robustness)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except FivebarPinError as exc:
        print(f"fivebar-pin {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"fivebar-pin {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

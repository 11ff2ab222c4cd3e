"""The ``fivebar-pin`` command line: parse, call the library, print. No logic of its own.

Commands: ``statics``, ``switch``, ``show``, ``play``, ``plot``, ``robustness``.

Exit codes (the same for every command; README.md and docs/reliability.md):

====  =====================================================================================
0     success (``switch``: the result is accepted: solver success AND every check)
1     ``switch`` solved but rejected, or the solver failed (the result is saved, marked
      rejected); a result that could not be written (disk full); an internal error (a bug:
      the message says so; ``--debug`` shows the traceback)
2     bad input, found before any work where possible: a bad argument, model file, result
      file, unreachable goal, an NLP that will not fit; one line on stderr naming the input
130   interrupted by SIGINT (Ctrl-C): the run stops at once, nothing is retried or written
141   standard output closed early (SIGPIPE, e.g. piped into ``head``)
143   terminated by SIGTERM: as for SIGINT
====  =====================================================================================

Every error is one line on stderr, ``fivebar-pin COMMAND: error: ...``; no traceback reaches
a user unless ``--debug`` is given.
"""

from __future__ import annotations

import argparse
import errno
import json
import math
import os
import signal
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from .errors import FivebarPinError, Interrupted, ModelError, ProblemError, SolveError

EXIT_OK, EXIT_REJECTED, EXIT_BAD_INPUT, EXIT_BROKEN_PIPE = 0, 1, 2, 141
DEFAULT_TIME_LIMIT_S = 900.0  # switch --time-limit: the whole planning call [s]
MAX_PORT = 65535


def _print_json(obj) -> None:
    """``obj`` as strict JSON (RFC 8259 has no NaN or Infinity: a non-finite number, e.g. a
    re-simulation that diverged, is printed as null)."""
    from .result import json_default

    loose = json.dumps(obj, default=json_default)
    strict = json.loads(loose, parse_constant=lambda name: None)  # NaN, Infinity, -Infinity
    print(json.dumps(strict, indent=2, allow_nan=False))


# ---------------------------------------------------------------------- argument types
# (every number is checked here, by its argparse type: finite, ranged; commands get no NaN)
MAX_MAGNITUDE = 1e9  # any number on the command line (SI units): larger is a unit slip, and
# its squares and products overflow downstream (a gravity of 1e308 m/s^2 printed Infinity)


def _number(kind: str, max_abs: float = MAX_MAGNITUDE):
    """An argparse type: a finite float that is 'any', 'positive' or 'nonnegative', at most
    ``max_abs`` in magnitude."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
        if abs(value) > max_abs:
            raise argparse.ArgumentTypeError(f"must be within +-{max_abs:g}, got {text!r}")
        if kind == "positive" and not value > 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
        if kind == "nonnegative" and not value >= 0:
            raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
        return value
    parse.__name__ = f"{kind} number"
    return parse


def _integer(low: int, high: int | None = None):
    """An argparse type: an integer within [low, high]."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if value < low or (high is not None and value > high):
            bound = f">= {low}" if high is None else f"within {low}..{high}"
            raise argparse.ArgumentTypeError(f"must be {bound}, got {text!r}")
        return value
    parse.__name__ = "integer"
    return parse


FINITE, POSITIVE, NONNEGATIVE = _number("any"), _number("positive"), _number("nonnegative")
MAX_COORDINATE = 1e3  # [rad or m]: 160 turns; beyond, a value is a typo (and assembly's
COORDINATE = _number("any", MAX_COORDINATE)  # continuation would take millions of steps)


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


def _result_name(text: str) -> str:
    """--name: a file name (kept whole: trial.1 -> trial.1.npz), not a path."""
    if not text or text in (".", "..") or "/" in text or os.sep in text or "\0" in text:
        raise argparse.ArgumentTypeError(f"a file name without directories, got {text!r} "
                                         "(use --out DIR for the directory)")
    return text


def _model_name(text: str) -> str:
    """A joint, frame, keyframe or element name: UTF-8 text (what model files hold). A
    command-line byte that is not UTF-8 reaches Python as a lone surrogate, which Pinocchio
    and the XML readers cannot encode: refused here, naming the option, not deep inside."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not valid UTF-8 text (model names are UTF-8)") from None
    return text


# ---------------------------------------------------------------------- shared checks
def _readable_file(path: Path, what: str, error=ModelError) -> Path:
    if not path.exists():
        raise error(f"{path}: no such file ({what})")
    if path.is_dir():
        raise error(f"{path}: is a directory, not a {what}")
    if not os.access(path, os.R_OK):
        raise error(f"{path}: not readable (permission denied)")
    return path


def _nearest_existing(path: Path) -> Path:
    """``path`` or its nearest existing ancestor (where a missing directory will be made)."""
    while not path.exists() and path.parent != path:
        path = path.parent
    return path


def writable_directory(path: Path, what: str = "--out") -> Path:
    """Check, before any work is done, that files can be created in ``path`` (which need not
    exist yet: then in its nearest existing ancestor, which is where it will be created).
    Nothing is created here. ProblemError naming the option and the reason otherwise."""
    path = Path(path)
    probe = _nearest_existing(path)
    if not probe.is_dir():
        raise ProblemError(f"{what} {path}: {probe} exists and is not a directory")
    try:
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as exc:
        raise ProblemError(f"{what} {path}: cannot write there ({exc.strerror or exc})") from None
    return path


TEMPORARY_NAME_EXTRA = 40  # bytes a save adds to a name: ".NAME.<pid>.<random>.tmp", "-2"


def _name_fits(directory: Path, file_name: str) -> None:
    """ProblemError before any work unless ``file_name`` and the save's temporary name
    (:func:`fivebar_pin.result.place_file`) fit the file system's name length."""
    probe = _nearest_existing(Path(directory))
    try:
        limit = os.pathconf(probe, "PC_NAME_MAX")
    except (OSError, ValueError):
        limit = 255
    size = len(os.fsencode(file_name))
    if size + TEMPORARY_NAME_EXTRA > limit:
        raise ProblemError(f"--name: {file_name!r} is {size} bytes; with the temporary name "
                           f"of its save it must fit the file system's {limit} (at most "
                           f"{limit - TEMPORARY_NAME_EXTRA} bytes)")


def _mechanism(args):
    from .examples import FIVEBAR_URDF
    from .mechanism import Mechanism

    path = Path(args.urdf) if getattr(args, "urdf", None) else FIVEBAR_URDF
    _readable_file(path, "model file")
    gravity = np.asarray(args.gravity, float) if getattr(args, "gravity", None) else None
    kw = {"gravity": gravity} if gravity is not None else {}
    for key in ("fixed_base", "keyframe", "lock"):  # given only when set: URDF files unchanged
        if getattr(args, key, None):
            kw[key] = tuple(args.lock) if key == "lock" else getattr(args, key)
    return Mechanism.from_file(path, actuated=getattr(args, "actuated", None) or None,
                               ignore=tuple(getattr(args, "ignore", None) or ()),
                               strict_inertia=bool(getattr(args, "strict_inertia", False)), **kw)


# ---------------------------------------------------------------------- statics
def cmd_statics(args) -> int:
    from .statics import examples_statics_report, format_statics, generic_statics_report
    from .statics import has_examples

    mech = _mechanism(args)
    generic = (args.actuated_q, args.branch, args.end_effector)
    if any(a is not None for a in generic) or not has_examples(mech):
        q_act = None if args.actuated_q is None else np.asarray(args.actuated_q, float)
        if q_act is not None and q_act.shape != (mech.n_actuated,):
            raise ProblemError(f"--actuated-q needs {mech.n_actuated} values (joints "
                               f"{', '.join(mech.actuated_joints)}), got {q_act.size}")
        q_start = None if args.branch is None else np.asarray(args.branch, float)
        if q_start is not None and q_start.shape != (mech.nv,):
            raise ProblemError(f"--branch needs {mech.nv} values (Pinocchio order "
                               f"{', '.join(mech.joint_names)})")
        report = generic_statics_report(mech, q_act, q_start=q_start,
                                        end_effector=args.end_effector)
    else:
        report = examples_statics_report(mech)
    if args.json:
        _print_json(report)
    else:
        print(format_statics(report))
    return EXIT_OK


# ---------------------------------------------------------------------- switch
def _targets(mech, args):
    """(x_start, x_goal, labels) of switch_targets.resolve_targets; ProblemError when the goal
    is the start (nothing to switch: every guess family degenerates there)."""
    from .switch_targets import resolve_targets

    start, goal, labels = resolve_targets(mech, args)
    if np.allclose(start, goal, rtol=0.0, atol=1e-9):  # [rad, m, rad/s]
        raise ProblemError("the goal is the start (the same configuration, at rest): nothing to "
                           "switch; give another --to / --to-actuated / --to-point")
    return start, goal, labels


def _example_arg(text: str):
    """--example: the paper's 1 or 2 (int), or a shipped benchmark's name
    (:data:`fivebar_pin.examples.EXAMPLES`, e.g. dual-panda)."""
    from .examples import EXAMPLES

    if text in ("1", "2"):
        return int(text)
    if text in EXAMPLES:
        return text
    raise argparse.ArgumentTypeError(f"invalid choice: {text!r} (choose from 1, 2, "
                                     f"{', '.join(EXAMPLES)})")


def _apply_example(args, mesh_defaults: dict) -> None:
    """A named --example (e.g. dual-panda): its model (when --urdf is omitted), its gravity
    (when --gravity is omitted), its start and goal, and its mesh/horizon/guess where the
    command line leaves them unset; otherwise the commands' usual defaults. Any --example
    (the paper's 1 and 2 too) with --from/--to or another start or goal is refused
    (:func:`fivebar_pin.switch_targets.check_example_alone`, the one check of every command
    that takes --example)."""
    from .examples import EXAMPLES
    from .switch_targets import check_example_alone

    check_example_alone(args)
    ex = EXAMPLES.get(args.example) if isinstance(args.example, str) else None
    if ex is not None:
        if not getattr(args, "urdf", None):
            args.urdf = str(ex.urdf)
        if not getattr(args, "gravity", None):
            args.gravity = list(ex.gravity)
        args.q_from, args.q_to = ex.start().tolist(), ex.goal().tolist()
        args._example = ex
        mesh = {"N": ex.N, "Nc": ex.Nc, "T": ex.horizon_s, "guess": ex.guess}
    else:
        args._example = None
        mesh = mesh_defaults
    for key, default in mesh_defaults.items():
        if getattr(args, key, None) is None:
            setattr(args, key, mesh.get(key, default))


def _example_mechanism(args):
    """The model of the command; for a named --example checked to be the example's
    (ProblemError naming both otherwise), and the example itself taken out of args so that
    the start and goal go through --from/--to."""
    mech = _mechanism(args)
    ex = getattr(args, "_example", None)
    if ex is not None:
        ex.check_mechanism(mech, args.urdf)
        args.example = None
    return mech


def _baumgarte_gains(args, methods) -> dict:
    """The TranscriptionSettings keywords of --baumgarte-gains (none when not given: the
    settings' defaults). ProblemError, naming both, when they are given and no method of
    ``methods`` uses them (only baumgarte does), as --project-points is refused without
    the projection method."""
    gains = getattr(args, "baumgarte_gains", None)
    if gains is None:
        return {}
    if "baumgarte" not in methods:
        given = f"--baumgarte-gains {gains[0]:g} {gains[1]:g}"
        if args.command == "switch":
            raise ProblemError(f"{given}: only the baumgarte transcription uses them, not "
                               f"--transcription {args.transcription}; give --transcription "
                               "baumgarte or drop them")
        raise ProblemError(f"{given}: only the baumgarte transcription uses them, and "
                           f"--methods {', '.join(methods)} does not include it; add "
                           "baumgarte or drop them")
    return {"baumgarte_alpha": gains[0], "baumgarte_beta": gains[1]}


def _check_multistart_args(args) -> None:
    """--store, --workers, --scheduler and --retry-failed serve a multi-start only: without
    --starts K > 1 they would be ignored (one solve, in this process, stored nowhere), so
    they are refused, naming them; --retry-failed also needs a --store to retry from."""
    given = [opt for opt, value in (("--store", args.store), ("--workers", args.workers),
                                    ("--scheduler", args.scheduler),
                                    ("--retry-failed", args.retry_failed or None))
             if value is not None]
    if args.starts == 1 and given:
        raise ProblemError(f"{', '.join(given)}: only a multi-start uses "
                           f"{'them' if len(given) > 1 else 'it'} (one solve runs here and is "
                           "saved in --out); give --starts K (K > 1) or drop "
                           f"{'them' if len(given) > 1 else 'it'}")
    if args.retry_failed and not args.store:
        raise ProblemError("--retry-failed: there is no --store to retry from; give --store DIR")
    if args.starts > 1 and args.winding == "nearest-guess":
        raise ProblemError("--winding nearest-guess: the goal's winding nearest a --guess FILE, "
                           "which --starts does not take (it builds its own guesses, the "
                           "goal's windings among them); give --winding as-given or "
                           "nearest-start, or drop --starts")


SWITCH_MESH_DEFAULTS = {"N": 100, "Nc": 4, "T": 1.5, "guess": "auto"}
COMPARE_MESH_DEFAULTS = {"N": 100, "Nc": 4, "T": 1.5}


def cmd_switch(args) -> int:
    from .ocp.collocation import CollocationScheme
    from .ocp.problem import SwitchProblem, with_velocity
    from .ocp.solve import SolverOptions
    from .ocp.transcription import Method, TranscriptionSettings
    from .result import TrajectoryResult, result_path

    _check_multistart_args(args)
    out_dir = writable_directory(Path(args.out))  # before any work: never fail after a solve
    _apply_example(args, SWITCH_MESH_DEFAULTS)
    example_name = args._example.name.replace("-", "_") if args._example else None
    name = args.name or example_name or (f"example{args.example}" if args.example else "switch")
    _name_fits(out_dir, result_path(name).name)
    try:
        method = Method(args.transcription)
        settings = TranscriptionSettings(method=method, N=args.N, Nc=args.Nc,
                                         scheme=CollocationScheme(args.scheme),
                                         project_points=args.project_points,
                                         **_baumgarte_gains(args, [method.value]))
        options = SolverOptions(max_iter=args.max_iter, progress=not args.quiet,
                                objective_scaling=args.objective_scaling,
                                fast_step=not args.kkt_refinement)
    except ValueError as exc:
        raise ProblemError(str(exc)) from None
    mech = _example_mechanism(args)
    guess = args.guess
    if guess not in ("auto", "linear"):
        guess = TrajectoryResult.load(_readable_file(Path(guess), "result file (--guess)",
                                                     ProblemError))
        guess.check_mechanism(mech)
    start, goal, labels = _targets(mech, args)
    if example_name:
        labels["example"] = args._example.name
    for key, given in (("from_velocity", args.from_velocity), ("to_velocity", args.to_velocity)):
        if given is not None:  # boundary states in motion, put on the manifold (J v = 0)
            x, labels[key] = with_velocity(mech, start if key == "from_velocity" else goal,
                                           given, "--" + key.replace("_", "-"))
            start, goal = (x, goal) if key == "from_velocity" else (start, x)
    problem = SwitchProblem(mech, start, goal, args.T, labels=labels,
                            torque_bound=args.torque_bound, velocity_bound=args.velocity_bound,
                            use_model_limits=not args.ignore_limits, objective=args.objective,
                            horizon_bounds=args.T_bounds)
    from .batch.engine import Engine  # the winding, then one solve or a multi-start (Dask)
    from .batch.multistart import DEFAULT_TIME_LIMIT_S as START_TIME_LIMIT_S
    from .batch.multistart import plan_with_starts

    time_limit = args.time_limit if args.time_limit is not None else (
        START_TIME_LIMIT_S if args.starts > 1 else DEFAULT_TIME_LIMIT_S)
    result = plan_with_starts(problem, settings, guess, options, args.quiet, time_limit,
                              args.starts, args.winding,
                              Engine(workers=args.workers, address=args.scheduler),
                              writable_directory(Path(args.store), "--store")
                              if args.store else None, retry_failed=args.retry_failed)
    wanted = result_path(out_dir / name)
    try:
        path = result.save(wanted, force=args.force)
    except OSError as exc:
        print(f"fivebar-pin switch: error: the result could not be written to {wanted} "
              f"({exc.strerror or exc}); nothing was saved", file=sys.stderr)
        return EXIT_REJECTED
    if path != wanted:
        print(f"fivebar-pin switch: {wanted} exists, kept; this result is {path} "
              "(--force replaces)", file=sys.stderr)
    s = result.summary
    if args.json:
        _print_json({k: v for k, v in s.items() if k != "guess"}
                    | {"guess_case": s["guess"]["case"], "result_file": str(path)})
    else:
        print(_format_switch(s, path))
    return EXIT_OK if result.accepted else EXIT_REJECTED


def _format_switch(s: dict, path: Path) -> str:
    lines = [
        *([f"gravity     {s['gravity']['text']} ({s['gravity']['reason']})"]
          if s.get("gravity") else []),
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
        + (f"dynamics residual {s['dynamics_residual_max']:.2e} N m, "
           if isinstance(s.get("dynamics_residual_max"), (int, float)) else "")
        + f"re-simulation error {s['resim_max_error_q']:.2e} rad",
        "crossings   " + ", ".join(f"{k}: {[round(t, 3) for t in v]} s"
                                   for k, v in s["crossings_s"].items()),
        *_format_limits(s.get("limits")),
        *_format_starts(s),
        *[f"warning     {w}" for w in s.get("warnings", [])],
        f"result      {path}" + ("" if s["accepted"] else "  (REJECTED: marked so in the file)"),
        f"watch it    fivebar-pin play {path}   (or --html FILE for a page to share)",
    ]
    return "\n".join(lines)


def _format_starts(s: dict) -> list[str]:
    """The goal's winding when it moved, and a multi-start's kept start and counts."""
    out = []
    w = s.get("winding") or {}
    turns = np.round(np.asarray(w.get("goal_shift_rad") or [], float) / (2 * np.pi))
    if np.any(turns):
        names = s.get("joint_names") or [str(i) for i in range(len(turns))]
        out.append("winding     goal " + ", ".join(f"{names[i]} {int(t):+d} turn(s)"
                                                  for i, t in enumerate(turns) if t)
                   + f" from the goal given (--winding {w.get('choice')}"
                   + (f", start {w['start_winding']}" if w.get("start_winding") not in
                      (None, "as given") else "") + ")")
    ms = s.get("multistart")
    if ms:
        starts = ms.get("starts", [])
        n_ok = sum(1 for st in starts if st.get("accepted"))
        out.append(f"starts      kept {ms.get('best')} of {len(starts)} ({n_ok} accepted, "
                   f"{ms.get('failed', 0)} failed; {ms.get('computed', 0)} computed, "
                   f"{ms.get('reused', 0)} from the store)")
    return out


def _format_limits(limits: dict | None) -> list[str]:
    if not limits:
        return []
    parts = [f"{kind} {u['use']:.3f} ({u['joint']})" for kind, u in limits["use"].items() if u]
    return [f"limit use   {', '.join(parts) or 'no limits'} (1 = at the bound"
            + ("" if limits["enforced"] else "; not enforced: --ignore-limits") + ")"]


# ---------------------------------------------------------------------- play / plot / robustness
def _load_result(args, mech):
    from .result import TrajectoryResult

    result = TrajectoryResult.load(args.result)
    result.check_mechanism(mech)
    if not result.accepted:  # said once the command has done its work (_flush_notes)
        _note(args, f"{args.result} is a REJECTED result ({'; '.join(result.rejection_reasons)})")
    return result


def _note(args, text: str) -> None:
    """A warning for the user, printed when the command succeeds (not before an error line:
    an error stays the only line on stderr)."""
    args.__dict__.setdefault("_notes", []).append(text)


def _flush_notes(args) -> None:
    for text in args.__dict__.pop("_notes", []):
        try:
            print(f"fivebar-pin {args.command}: warning: {_one_line(text)}", file=sys.stderr)
        except (OSError, ValueError):  # stderr closed: the warning cannot be shown
            pass


def _rejected_label(result) -> str | None:
    return None if result.accepted else "REJECTED: " + "; ".join(result.rejection_reasons)


def _distinct_methods(names) -> None:
    """ProblemError when two of ``names`` are one transcription (``basic`` is ``plain``):
    compare would solve it twice and print two rows of the same name."""
    from .ocp.transcription import Method

    first: dict = {}
    for name in names:
        method = Method(name)
        if method in first:
            same = name if first[method] == name else f"{first[method]} and {name}"
            raise ProblemError(f"--methods names one transcription twice ({same}: "
                               f"{method.value}); give each once")
        first[method] = name


def cmd_compare(args) -> int:
    from .compare import compare, format_table
    from .ocp.collocation import CollocationScheme
    from .ocp.problem import SwitchProblem
    from .ocp.solve import SolverOptions
    from .ocp.transcription import Method, TranscriptionSettings

    _apply_example(args, COMPARE_MESH_DEFAULTS)
    _distinct_methods(args.methods)
    try:
        gains = _baumgarte_gains(args, args.methods)
        settings = TranscriptionSettings(  # compare() sets each row's method
            method=Method.BAUMGARTE if gains else Method.PROJECTION, N=args.N, Nc=args.Nc,
            scheme=CollocationScheme(args.scheme), **gains)
        options = SolverOptions(max_iter=args.max_iter, progress=False)
    except ValueError as exc:
        raise ProblemError(str(exc)) from None
    mech = _example_mechanism(args)
    start, goal, labels = _targets(mech, args)
    guess = "auto"
    if args._example is not None:
        labels["example"], guess = args._example.name, args._example.guess
        if args.time_limit is None:
            args.time_limit = args._example.compare_time_limit_s
    problem = SwitchProblem(mech, start, goal, args.T, labels=labels,
                            torque_bound=args.torque_bound, objective=args.objective,
                            use_model_limits=not args.ignore_limits, horizon_bounds=args.T_bounds)
    t0 = time.perf_counter()
    rows = compare(problem, args.methods, settings, options, guess=guess, quiet=args.quiet,
                   time_limit_s=args.time_limit)
    wall = time.perf_counter() - t0
    if rows and all(r.get("refused") for r in rows):  # the input, not a transcription: exit 2
        raise ProblemError(rows[0]["reasons"][0].removeprefix("ProblemError: "))
    if args.json:
        _print_json({"rows": rows, "N": args.N, "Nc": args.Nc, "scheme": args.scheme,
                     "T_s": args.T, "objective": str(problem.objective),
                     "mechanism": mech.name, "labels": labels, "time_total_s": wall,
                     "time_limit_s": args.time_limit})
    else:
        print(format_table(rows))
        if any(r.get("method") == "baumgarte" for r in rows):
            print(f"baumgarte gains alpha {settings.baumgarte_alpha:g} 1/s, beta "
                  f"{settings.baumgarte_beta:g} 1/s^2")
        print(f"{len(rows)} methods in {wall:.1f} s")
    if rows and not any(r["accepted"] for r in rows):  # a table of failures: say so, exit 1
        print(f"fivebar-pin compare: none of the {len(rows)} methods gave an accepted result "
              "(statuses and reasons in the table)", file=sys.stderr)
        return EXIT_REJECTED
    return EXIT_OK


def cmd_show(args) -> int:
    from .result import TrajectoryResult

    result = TrajectoryResult.load(args.result)
    s = dict(result.summary)
    if args.json:
        _print_json(s)
    else:
        print(_format_switch(s, Path(args.result)))
    return EXIT_OK


def cmd_play(args) -> int:
    from .viz.player import export_html, serve, stop

    if args.html is not None and not args.html:  # "" is a path given empty, not no --html
        raise ProblemError("--html: an empty path")
    mech = _mechanism(args)
    result = _load_result(args, mech)
    kw = _player_kwargs(mech, result, args.end_effector, args)
    if args.html is not None:
        html = Path(args.html)
        writable_directory(html.parent if str(html.parent) else Path("."), "--html")
        if html.is_dir():
            raise ProblemError(f"--html {html}: is a directory; give a file name")
        from .result import SUFFIX, starts_like_a_result

        if html.suffix == SUFFIX:
            raise ProblemError(f"--html {html}: {SUFFIX} is the suffix of result files; give "
                               "the page a .html name")
        if starts_like_a_result(html):
            raise ProblemError(f"--html {html}: is a result file (a zip archive); the page is "
                               "never written over one")
        if html.exists() and not args.force:
            raise ProblemError(f"--html {html}: exists; pass --force to replace it")
        html.parent.mkdir(parents=True, exist_ok=True)
        path = export_html(mech, result.t, result.q, html, **kw)
        _flush_notes(args)
        print(f"wrote {path} (open it in a browser: it replays with no server)")
        return EXIT_OK
    from .viz.player import detached_idle_s

    idle_s = detached_idle_s() if args.no_wait else None

    vis, url = serve(mech, result.t, result.q, port=args.port, open_browser=not args.no_browser,
                     detach=args.no_wait, **kw)
    detached = False
    try:
        _flush_notes(args)
        if args.no_wait:  # the server outlives this command
            pid = vis.window.server_proc.pid
            print(f"Meshcat viewer: {url}  (play/pause/scrub under Animations; the server, "
                  f"process {pid}, keeps running: stop it with `kill {pid}`; it stops by "
                  f"itself once no browser tab has been open on it for "
                  + (f"{idle_s / 60:g} min)" if idle_s >= 60 else f"{idle_s:g} s)"),
                  flush=True)
            detached = True
            return EXIT_OK
        print(f"Meshcat viewer: {url}  (play/pause/scrub under Animations; Ctrl-C to stop)",
              flush=True)
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        if not detached:
            stop(vis)  # never leave a Meshcat server behind (but the one --no-wait promises)
    return EXIT_OK


def _raise_interrupted(signum, frame):
    raise Interrupted(signum)


def _player_kwargs(mech, result, frame: str | None = None, args=None) -> dict:
    """End-effector frame (given, else the mechanism's output frame as the modes layer
    defines it: :func:`fivebar_pin.viz.player.output_frame`) and the singularity crossings
    of the result as markers at it. A mechanism without an output frame gets neither path nor
    markers; when the result has crossings, a note (on ``args``) says they are not marked and
    names ``--end-effector``."""
    from .viz.player import output_frame

    markers = []
    for name, times in result.summary.get("crossings_s", {}).items():
        kind = "input" if name.startswith("input") else "output"
        markers += [(t, name, kind) for t in times]
    if frame is not None and not mech.model.existFrame(frame):
        raise ProblemError(f"--end-effector: no frame named \"{frame}\" in {mech.name}")
    frame = output_frame(mech, frame)
    if frame is None:
        if args is not None and markers:
            _note(args, f"{mech.name} has no output frame (end_effector, platform, "
                  f"link_payload, ...): no end-effector path is drawn and the result's "
                  f"{len(markers)} singularity crossings are not marked; name a frame with "
                  "--end-effector FRAME")
        markers = []
    return {"ee_frame": frame, "markers": markers, "banner": _rejected_label(result)}


def cmd_plot(args) -> int:
    from .viz.plots import plot_result

    _gains_of(args, args.robustness, "only the PI runs of --robustness use {it}; add "
              "--robustness or drop {it}")
    mech = _mechanism(args)
    result = _load_result(args, mech)
    out_dir = writable_directory(Path(args.out) if args.out else Path(args.result).parent)
    runs = None
    if args.robustness:  # Fig. 6: the disturbed PI runs beside the optimum
        from .simulate import PIGains, robustness_study

        found: dict = {}
        robustness_study(mech, result, gains=PIGains(kp=args.kp, ki=args.ki, kd=args.kd),
                         joint_damping=args.joint_damping, runs_out=found)
        runs = dict(found)  # labelled "PI, tau_d <signs>" by the plot
    plot_result(mech, result, out_dir=out_dir, robustness=runs,
                stem=Path(args.result).name.removesuffix(".npz"),
                on_written=lambda path: print(f"wrote {path}", flush=True))
    return EXIT_OK


def cmd_robustness(args) -> int:
    from .simulate import PIGains, robustness_study

    mech = _mechanism(args)
    result = _load_result(args, mech)
    report = robustness_study(mech, result, gains=PIGains(kp=args.kp, ki=args.ki, kd=args.kd),
                              joint_damping=args.joint_damping)
    if args.json:
        _print_json(report)
    else:
        if not report["result_accepted"]:
            print(f"result      REJECTED ({'; '.join(report['result_rejection_reasons'])})")
        for sign, run in report["runs"].items():
            ts = run["settling_time_s"]
            print(f"tau_d {sign}: settling {'never' if ts is None else f'{ts:.3f} s'}, "
                  f"thermal loss {run['thermal_loss_J']:.4f} J  {run.get('reason', '')}")
        print(f"worst thermal loss {report['worst_thermal_loss_J']:.4f} J, optimum "
              f"{report['optimal_thermal_loss_J']:.4f} J")
    return EXIT_OK


# ---------------------------------------------------------------------- parser
def _add_model_args(p) -> None:
    p.add_argument("--model", "--urdf", dest="urdf", metavar="FILE",
                   help="model file: URDF+ (<robot>) or MJCF (<mujoco>), picked by its root "
                        "element (default: models/fivebar.urdf)")
    p.add_argument("--fixed-base", action="store_true",
                   help="weld a free (floating) joint to the world (MJCF: at the keyframe pose)")
    p.add_argument("--keyframe", metavar="NAME", type=_model_name,
                   help="MJCF <key> to assemble from (name or index; default qpos0)")
    p.add_argument("--lock", nargs="+", metavar="JOINT", type=_model_name,
                   help="joints fixed at their reference value (e.g. idle spins)")
    p.add_argument("--actuated", nargs="+", metavar="NAME", type=_model_name,
                   help="actuated joints (default: those with a <transmission>)")
    p.add_argument("--gravity", nargs=3, type=FINITE, metavar=("GX", "GY", "GZ"),
                   help="world gravity [m/s^2] (default: the file's: URDF 0 0 -9.81 (REP 103, "
                        "z up), 0 -9.81 0 for a mechanism planar in the xy plane; MJCF its "
                        "<option gravity>; the first output line says which)")
    p.add_argument("--ignore", nargs="+", metavar="TAG", type=_model_name,
                   help="model elements to drop knowingly (otherwise an element describing a "
                        "closure, coupling or mimic that is not understood stops the load)")
    p.add_argument("--strict-inertia", action="store_true",
                   help="refuse a URDF link whose principal moments break the triangle "
                        "inequality (default: a warning for spatial mechanisms; an MJCF "
                        "file's are always refused, as MuJoCo refuses them)")


#: the PI study's defaults (Eq. 21, the paper's gains; no joint damping)
GAIN_DEFAULTS = {"kp": 1.0, "ki": 0.1, "kd": 0.0, "joint_damping": 0.0}


def _add_gain_args(p, defaults: bool = True) -> None:
    """--kp --ki --kd --joint-damping; ``defaults`` False (plot): None when not given, so
    that gains given without the study that uses them are refused (:func:`_gains_of`)."""
    d = GAIN_DEFAULTS if defaults else dict.fromkeys(GAIN_DEFAULTS)
    p.add_argument("--kp", type=NONNEGATIVE, default=d["kp"], help="[N m/rad] (paper: 1)")
    p.add_argument("--ki", type=NONNEGATIVE, default=d["ki"],
                   help="[N m/rad], multiplies the sum of errors over steps (paper: 0.1)")
    p.add_argument("--kd", type=NONNEGATIVE, default=d["kd"], help="[N m s/rad] (paper: none)")
    p.add_argument("--joint-damping", type=NONNEGATIVE, default=d["joint_damping"],
                   help="[N m s/rad] on every joint")


def _gains_of(args, used: bool, why_not: str) -> None:
    """Fill the gains not given with :data:`GAIN_DEFAULTS` when the study runs (``used``);
    when it does not, gains that were given are a ProblemError naming them."""
    given = [k for k in GAIN_DEFAULTS if getattr(args, k) is not None]
    if not used and given:
        names = ", ".join("--" + k.replace("_", "-") for k in given)
        raise ProblemError(f"{names}: {why_not.format(it='them' if len(given) > 1 else 'it')}")
    for key, value in GAIN_DEFAULTS.items():
        if getattr(args, key) is None:
            setattr(args, key, value)


def _add_engine_args(p, store_default: str | None = None) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=_integer(1, 512), metavar="K",
                   help="local Dask workers, one process each (default: one per core)")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--store", default=store_default, metavar="DIR",
                   help="per-task records (Parquet) read first: a repeated or interrupted run "
                        "recomputes nothing done" + (f" (default {store_default})"
                                                    if store_default else ""))
    p.add_argument("--retry-failed", action="store_true",
                   help="compute again the tasks whose record in --store is failed (by "
                        "default they are reused, and counted as failed)")


def _cmd_atlas(args) -> int:
    from .batch.atlas import cmd_atlas

    return cmd_atlas(args)


class _Parser(argparse.ArgumentParser):
    """argparse with errors in one line (the usage is one --help away), exit code 2."""

    def error(self, message):
        self.exit(EXIT_BAD_INPUT,
                  f"{self.prog}: error: {_one_line(message)} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from .ocp.objectives import objective_names
    from .ocp.transcriptions import transcription_names

    parser = _Parser(
        prog="fivebar-pin",
        description="Dynamic output-mode switching of closed-chain mechanisms "
                    "(Pinocchio + CasADi + IPOPT).")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("statics", help="static holding torques, energies, modes")
    _add_model_args(p)
    p.add_argument("--actuated-q", nargs="+", type=COORDINATE, metavar="V",
                   help="actuated coordinates [rad or m]: assemble and report (any mechanism)")
    p.add_argument("--branch", nargs="+", type=COORDINATE, metavar="Q",
                   help="configuration (Pinocchio order) Newton starts from: picks the assembly "
                        "branch (default: the reference configuration)")
    p.add_argument("--end-effector", metavar="FRAME", type=_model_name,
                   help="frame for output singularities")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_statics)

    p = sub.add_parser("switch", help="plan a minimum-Joule-heat switch and save the result")
    _add_model_args(p)
    p.add_argument("--example", type=_example_arg, metavar="1|2|dual-panda",
                   help="the paper's Example 1 or 2, or the dual-Panda benchmark (its model "
                        "models/dual_panda.urdf unless --urdf, gravity 0 0 -9.81 unless "
                        "--gravity; N 20, Nc 3, T 3 s, linear guess unless given); its own "
                        "start and goal: not with --from, --to or another goal")
    p.add_argument("--from", dest="q_from", nargs="+", type=FINITE, metavar="Q",
                   help="start configuration (five-bar: paper angles phi psi rho theta [rad]; "
                        "other mechanisms: Pinocchio joint order); default: q_I = 0")
    p.add_argument("--to", dest="q_to", nargs="+", type=FINITE, metavar="Q",
                   help="goal configuration, same convention as --from")
    p.add_argument("--from-actuated", nargs="+", type=COORDINATE, metavar="V",
                   help="start: actuated coordinates, passive ones assembled (see --branch)")
    p.add_argument("--to-actuated", nargs="+", type=COORDINATE, metavar="V",
                   help="goal: actuated coordinates, passive ones assembled (see --branch)")
    p.add_argument("--branch", nargs="+", type=COORDINATE, metavar="Q",
                   help="configuration (Pinocchio order) on the assembly branch to use for "
                        "--from-actuated/--to-actuated (default: reference, then start)")
    p.add_argument("--to-point", nargs="+", type=COORDINATE, metavar="X",
                   help="goal output point X Y (planar) or X Y Z (spatial) [m], joints by leg "
                        "inverse kinematics on the asked modes (see --working-mode)")
    p.add_argument("--to-pose", nargs=3, type=COORDINATE, metavar=("X", "Y", "PHI"),
                   help="planar platform goal: centre [m] and rotation from q = 0 [rad]")
    p.add_argument("--working-mode", nargs="+", type=int, choices=(-1, 1), metavar="S",
                   help="goal working mode per leg, +1/-1 (default: the start's)")
    p.add_argument("--assembly-mode", type=int, choices=(-1, 1), metavar="S",
                   help="goal assembly mode, +1/-1 (default: what the legs give)")
    p.add_argument("--output-mode", nargs=2, type=int, choices=(-1, 1), metavar=("SA", "SB"),
                   help="five-bar: the goal's output mode (signs of dyads A0CP, B0DF: +1/-1), "
                        "its name for --working-mode")
    p.add_argument("--N", type=_integer(1), help="elements (default 100; dual-panda 20)")
    p.add_argument("--Nc", type=_integer(1, 10),
                   help="collocation points per element, 1..10 (default 4; dual-panda 3)")
    p.add_argument("--T", type=POSITIVE, help="horizon [s] (default 1.5; dual-panda 3)")
    p.add_argument("--transcription", choices=transcription_names(), default="projection",
                   help="how the closure is transcribed (plain = basic; default projection)")
    p.add_argument("--baumgarte-gains", nargs=2, type=NONNEGATIVE, metavar=("ALPHA", "BETA"),
                   help="Baumgarte's alpha [1/s], beta [1/s^2] (default 2 0.5, Bordalba's); "
                        "--transcription baumgarte only")
    p.add_argument("--objective", default="joule", metavar="|".join(objective_names()),
                   help="what to minimise, or a weighted sum such as joule+0.1*time "
                        "(default joule, the paper's Eq. 14)")
    p.add_argument("--T-bounds", dest="T_bounds", nargs=2, type=POSITIVE, metavar=("MIN", "MAX"),
                   help="bounds [s] on a free horizon (objective time; default 0.1 T, 1.5 T)")
    p.add_argument("--scheme", choices=("radau", "legendre"), default="radau")
    p.add_argument("--project-points", action="store_true",
                   help="also project the collocation states onto the closure manifold")
    p.add_argument("--guess", help="auto | linear | a saved result (.npz) (default auto; "
                                   "dual-panda linear)")
    p.add_argument("--torque-bound", type=POSITIVE, help="|tau| bound [N m]")
    p.add_argument("--velocity-bound", type=POSITIVE, help="|v| bound [rad/s]")
    p.add_argument("--from-velocity", nargs="+", type=FINITE, metavar="V",
                   help="start in motion: nv joint rates (projected onto J v = 0) or the "
                        "actuated rates [rad/s] (default: at rest)")
    p.add_argument("--to-velocity", nargs="+", type=FINITE, metavar="V",
                   help="goal in motion, as --from-velocity (default: at rest)")
    p.add_argument("--ignore-limits", action="store_true",
                   help="do not bound q, v, tau by the model's <limit>s (their use is still "
                        "reported)")
    p.add_argument("--max-iter", type=_integer(0), default=3000,
                   help="IPOPT iterations per solve (default 3000)")
    p.add_argument("--time-limit", type=POSITIVE, metavar="S",
                   help=f"wall-clock limit of the planning [s] (default {DEFAULT_TIME_LIMIT_S:g});"
                        " with --starts, of each start (default 60); an NLP whose first "
                        "iterations would not fit is refused up front")
    p.add_argument("--objective-scaling", default="hessian", type=_objective_scaling,
                   metavar="hessian|none|FACTOR",
                   help="IPOPT objective scaling: hessian (default, unit mean torque Hessian), "
                        "none, or a positive factor")
    p.add_argument("--kkt-refinement", action="store_true",
                   help="solve every KKT system with IPOPT's residual check and iterative "
                        "refinement (slower; by default they are skipped, and a solve that "
                        "fails numerically without them is repeated with them)")
    p.add_argument("--out", default="results", help="output directory (default results/)")
    p.add_argument("--name", type=_result_name,
                   help="result file name, kept whole, .npz appended (default exampleK or "
                        "switch); an existing file is never replaced: NAME-2.npz, ... instead")
    p.add_argument("--force", action="store_true",
                   help="replace an existing result of that name (atomically)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument("--starts", type=_integer(1), default=1, metavar="K",
                   help="multi-start: solve K guesses of a portfolio in parallel (Dask), keep "
                        "the least accepted Joule energy (default 1)")
    p.add_argument("--winding", default="as-given",
                   choices=("as-given", "nearest-start", "nearest-guess"),
                   help="how the goal's revolute angles are represented mod 2 pi (default "
                        "as-given; nearest-guess needs --guess FILE)")
    _add_engine_args(p)
    p.set_defaults(func=cmd_switch)

    p = sub.add_parser("atlas", help="mode atlas: holding power, best mode, switch energy "
                                     "and payback over a grid of end-effector points (Dask)")
    _add_model_args(p)
    p.add_argument("--grid", type=_integer(1, 200), default=25, metavar="N",
                   help="N x N cells (default 25)")
    p.add_argument("--x-range", nargs=2, type=FINITE, metavar=("XMIN", "XMAX"),
                   help="[m] (default: the five-bar's workspace)")
    p.add_argument("--y-range", nargs=2, type=FINITE, metavar=("YMIN", "YMAX"), help="[m]")
    p.add_argument("--from", dest="q_from", nargs="+", type=FINITE, metavar="Q",
                   help="start configuration (as for switch; default q_I)")
    p.add_argument("--N", type=_integer(2), default=20,
                   help="elements of each switch solve (default 20)")
    p.add_argument("--T", type=POSITIVE, default=1.5, help="switch horizon [s] (default 1.5)")
    p.add_argument("--no-switch", action="store_true",
                   help="kinematics and holding power only (no switch solves)")
    p.add_argument("--max-iter", type=_integer(1), default=500,
                   help="IPOPT iterations per switch solve (default 500)")
    p.add_argument("--time-limit", type=POSITIVE, default=30.0, metavar="S",
                   help="wall-clock limit of each switch solve [s] (default 30)")
    p.add_argument("--out", default="results/atlas",
                   help="directory of the figures and atlas.html (default results/atlas)")
    p.add_argument("--json", action="store_true", help="print the cells as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    _add_engine_args(p, store_default="results/atlas/store")
    p.set_defaults(func=_cmd_atlas)

    p = sub.add_parser("compare", help="one problem, every transcription: iterations, time, "
                                       "objective, Bordalba's errors E_K, E_D")
    _add_model_args(p)
    p.add_argument("--example", type=_example_arg, metavar="1|2|dual-panda",
                   help="the paper's Example 1 or 2, or the dual-Panda benchmark (as for "
                        "switch)")
    p.add_argument("--from", dest="q_from", nargs="+", type=FINITE, metavar="Q",
                   help="start configuration (as for switch)")
    p.add_argument("--to", dest="q_to", nargs="+", type=FINITE, metavar="Q",
                   help="goal configuration (as for switch)")
    p.add_argument("--to-actuated", nargs="+", type=COORDINATE, metavar="V",
                   help="goal: actuated coordinates, passive ones assembled")
    p.add_argument("--methods", nargs="+", choices=transcription_names(),
                   default=[m for m in transcription_names() if m != "basic"],
                   help="transcriptions to compare (default: all)")
    p.add_argument("--N", type=_integer(1), help="elements (default 100; dual-panda 20)")
    p.add_argument("--Nc", type=_integer(1, 10), help="points per element (4; dual-panda 3)")
    p.add_argument("--T", type=POSITIVE, help="horizon [s] (default 1.5; dual-panda 3)")
    p.add_argument("--scheme", choices=("radau", "legendre"), default="radau")
    p.add_argument("--baumgarte-gains", nargs=2, type=NONNEGATIVE, metavar=("ALPHA", "BETA"),
                   help="Baumgarte's alpha [1/s], beta [1/s^2] of the baumgarte row (default "
                        "2 0.5); refused if baumgarte is not among --methods")
    p.add_argument("--objective", default="joule", metavar="|".join(objective_names()))
    p.add_argument("--T-bounds", dest="T_bounds", nargs=2, type=POSITIVE, metavar=("MIN", "MAX"))
    p.add_argument("--torque-bound", type=POSITIVE, help="|tau| bound [N m]")
    p.add_argument("--ignore-limits", action="store_true", help="do not bound by <limit>s")
    p.add_argument("--max-iter", type=_integer(0), default=3000)
    p.add_argument("--time-limit", type=POSITIVE, metavar="S",
                   help="wall-clock limit of each method's planning [s] (default none; "
                        "dual-panda 240)")
    p.add_argument("--json", action="store_true", help="print {\"rows\": [...]} as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("show", help="print a saved result's summary (checked on load)")
    p.add_argument("result")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("play", help="Meshcat playback of a result in a browser tab")
    _add_model_args(p)
    p.add_argument("result")
    p.add_argument("--html", metavar="FILE", help="write a self-contained HTML replay instead "
                   "(an existing file is never replaced without --force; a result file never)")
    p.add_argument("--force", action="store_true", help="replace an existing --html file")
    p.add_argument("--port", type=_integer(1, MAX_PORT), help="Meshcat server port (1..65535)")
    p.add_argument("--end-effector", metavar="FRAME", type=_model_name,
                   help="frame whose path is drawn and where the crossings are marked "
                   "(default: the output frame, as statics and switch: end_effector, "
                   "platform, link_payload, ...)")
    p.add_argument("--no-browser", action="store_true", help="do not open a browser tab")
    p.add_argument("--no-wait", action="store_true",
                   help="return after starting the server; it keeps running (its process id "
                   "is printed: stop it with kill PID; it stops by itself after 10 min with "
                   "no browser tab open)")
    p.set_defaults(func=cmd_play)

    p = sub.add_parser("plot", help="figures of a result (PNG and SVG next to it)")
    _add_model_args(p)
    p.add_argument("result")
    p.add_argument("--out", help="directory (default: beside the result)")
    p.add_argument("--robustness", action="store_true",
                   help="also simulate the disturbed PI runs (Eq. 21) for the thermal figure")
    _add_gain_args(p, defaults=False)
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("robustness", help="feedforward + PI under torque disturbances (Eq. 21)")
    _add_model_args(p)
    p.add_argument("result")
    _add_gain_args(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_robustness)
    for command in sub.choices.values():
        command.add_argument("--debug", action="store_true",
                             help="show the Python traceback of an error (for bug reports)")
    return parser


def _traceback_if_debug(args) -> None:
    """--debug: the traceback of the exception being handled, on stderr, before its one-line
    message; the exit code stays the one the table gives (2 for bad input, 1 otherwise)."""
    if getattr(args, "debug", False):
        import traceback

        traceback.print_exc(file=sys.stderr)


def main(argv=None) -> int:
    """Run one command; returns the exit code of the module table (never raises; --debug
    adds the traceback of an error to its message, with the same exit code)."""
    parser = build_parser()
    try:
        args, extra = parser.parse_known_args(argv)
        if extra:  # named by the command's own parser: "fivebar-pin switch: error: ..."
            commands = next(a for a in parser._actions
                            if isinstance(a, argparse._SubParsersAction)).choices
            commands[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    except SystemExit as exc:  # --help (0) or a malformed command line (2, one line printed)
        return int(exc.code or 0) if isinstance(exc.code, int) or exc.code is None else 2
    # warnings are held like notes: printed when the command ends without bad input (exit
    # 0, 1, an interrupt), dropped before an exit-2 error, which stays the only line
    show_warning, warnings.showwarning = warnings.showwarning, _held_warning(args)
    previous = None
    if signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None):
        try:  # SIGTERM unwinds like Ctrl-C (temporary files removed), exit 143
            previous = signal.signal(signal.SIGTERM, _raise_interrupted)
        except ValueError:  # not the main thread
            previous = None
    try:
        code = args.func(args)
        _flush_notes(args)
        return code
    except KeyboardInterrupt as exc:  # Interrupted (SIGTERM) is one too
        _flush_notes(args)
        signum = exc.signum if isinstance(exc, Interrupted) else int(signal.SIGINT)
        print(f"fivebar-pin {args.command}: interrupted ({signal.Signals(signum).name}); "
              f"{_after_interrupt(args, exc)}", file=sys.stderr)
        return 128 + signum
    except SolveError as exc:
        _flush_notes(args)
        _traceback_if_debug(args)
        print(f"fivebar-pin {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_REJECTED
    except FivebarPinError as exc:
        args.__dict__.pop("_notes", None)  # bad input: its line is the only one
        _traceback_if_debug(args)
        print(f"fivebar-pin {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    except OSError as exc:
        _traceback_if_debug(args)
        if exc.errno == errno.EPIPE:
            _silence_stdout()
            return EXIT_BROKEN_PIPE
        _flush_notes(args)
        where = f" ({exc.filename})" if exc.filename else ""
        print(f"fivebar-pin {args.command}: error: {_one_line(exc.strerror or exc)}"
              f"{_one_line(where)}", file=sys.stderr)
        return EXIT_REJECTED
    except Exception as exc:  # a bug: say so, in one line, and how to see the traceback
        _flush_notes(args)
        _traceback_if_debug(args)
        print(f"fivebar-pin {args.command}: internal error (a bug, please report it): "
              f"{type(exc).__name__}: {_one_line(exc)} (--debug shows the traceback)",
              file=sys.stderr)
        return EXIT_REJECTED
    finally:
        warnings.showwarning = show_warning
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        try:
            sys.stdout.flush()
        except (BrokenPipeError, ValueError, OSError):
            _silence_stdout()


def _after_interrupt(args, exc: BaseException) -> str:
    """What an interrupted command leaves: the result file if its save had already put it in
    place (``exc.written``, set by :meth:`TrajectoryResult.save`), the store's finished
    records, the figure files that had landed (``exc.files_written``, set by ``atlas``),
    else nothing."""
    written = getattr(exc, "written", None)
    if written is not None:
        return (f"the result {_one_line(written)} had been written, complete, before the "
                "interrupt")
    store = getattr(args, "store", None)
    if store and not _store_has_records(getattr(args, "command", None), store):
        store = None  # no record had finished, and none was there: nothing is kept
    files = getattr(exc, "files_written", None) or []
    kept = (f"the records finished so far are kept in --store {_one_line(store)} (the same "
            "command resumes from them)") if store else ""
    if files:  # an incomplete set of figures (each file whole: written, then renamed)
        shown = ", ".join(_one_line(f) for f in files[:2]) + (", ..." if len(files) > 2 else "")
        return ((kept + "; " if kept else "") + f"{len(files)} figure files had been written "
                f"before the interrupt ({shown}), an incomplete set that the same command "
                "writes whole; nothing else was written")
    if kept:
        return kept + "; nothing else was written"
    return "nothing was written"


#: the kind of records each command keeps in its --store (batch.store.TaskStore)
_STORE_KINDS = {"atlas": "cells", "switch": "starts"}


def _store_has_records(command: str | None, store) -> bool:
    """Whether ``--store`` holds any record of ``command``'s kind (True when unknown)."""
    from .batch.store import TaskStore

    kind = _STORE_KINDS.get(command)
    try:
        return kind is None or bool(TaskStore(store, kind).keys())
    except OSError:
        return True


def _one_line(text) -> str:
    """A message as one line: line breaks (e.g. inside a file name) shown as \\n."""
    return str(text).replace("\r", "\\r").replace("\n", "\\n")


def _held_warning(args):
    """warnings.showwarning for the command line: each warning becomes a note (printed as
    ``fivebar-pin CMD: warning: ...`` by :func:`_flush_notes`, not before an error line)."""
    def show(message, category, filename, lineno, file=None, line=None):
        _note(args, str(message))
    return show


def _silence_stdout() -> None:
    """After EPIPE: point stdout at /dev/null so the interpreter's final flush stays quiet."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    sys.exit(main())

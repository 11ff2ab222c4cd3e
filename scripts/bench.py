"""Benchmark: NLP build, guess and IPOPT solve for the paper's Examples 1 and 2; replanning.

Prints one table: medians over --runs runs (each in a fresh process, so imports and
CasADi's function construction are counted as a user sees them) of NLP build, guess, solve,
the whole `fivebar-pin switch` command (process start to saved, verified result), iterations,
time per iteration, peak resident memory; and the ratios to the targets of issue 12
(Example 1: whole command <= 1.0 s, IPOPT <= 0.25 s, Case I guess <= 0.1 s; Example 2:
<= 30 s). The header gives the machine's load average (compare runs at similar load),
and each row the share of CPU time the host stole during its runs (a virtual machine's
slow phases, docs/performance.md).

--replan measures replanning in one process (fivebar_pin.replan.Replanner): Example 1 on
N elements is solved once, then its goal's end-effector point is moved by --replan-mm
(x direction) and back, --runs times; each replan is timed (IPOPT alone and the whole call
with re-projection and verification) and compared with a cold solve of the moved goal
(target: within 1 % in <= 0.1 s).

Usage: python scripts/bench.py [--runs 3] [--N 100] [--examples 1 2]
           [--env KEY=VALUE ...] [--switch-args "..."] [--cold-cache | --no-warmup]
           [--replan [--replan-mm 2] [--ab-cache]]
       python scripts/bench.py --ab - "fast_step_computation=no" [--replan] --runs 10

--env and --switch-args measure variants the same way (the ablations in docs/performance.md),
e.g. --switch-args "--objective-scaling none" or --env FIVEBAR_PIN_MALLOPT=0; another version
of the code with --env PYTHONPATH=<its tree> (e.g. a `git worktree` of an older commit; the
measured processes run in a temporary directory, so the tree there is imported).

Element cache (fivebar_pin.ocp.element_cache): by default the measured processes use the
user's cache ($FIVEBAR_PIN_CACHE or ~/.cache/fivebar_pin/elements) and one untimed run per
example fills it first, so the table is the warm-cache case (--no-warmup: not filled first);
--cold-cache gives every run a fresh empty cache (each run compiles: the first-run case);
--env FIVEBAR_PIN_CACHE=off measures the symbolic element functions.

Bytecode: an installed package has its .pyc files; a process started with
PYTHONDONTWRITEBYTECODE=1 (as some sandboxes set it) compiles every module again (about
0.1 s). The measured processes get PYTHONPYCACHEPREFIX=<temp dir> and no
PYTHONDONTWRITEBYTECODE unless --env sets them; the header says which.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shlex
import statistics
import subprocess
import sys
import tempfile
import time

TARGETS = {1: {"wall_s": 1.0, "time_solve_s": 0.25, "time_guess_s": 0.1},
           2: {"wall_s": 30.0}}
REPLAN_TARGET_S = 0.1


PYCACHE = os.path.join(tempfile.gettempdir(), "fivebar_pin-bench-pycache")


def child_env(env=None, cold_cache: str | None = None) -> dict:
    """The measured process' environment: bytecode cached under PYCACHE (unless ``env``
    says otherwise), ``env`` on top, a fresh element cache for --cold-cache."""
    out = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    out["PYTHONPYCACHEPREFIX"] = PYCACHE
    out.update(env or {})
    if cold_cache is not None:
        out["FIVEBAR_PIN_CACHE"] = cold_cache
    return out


def env_pairs(parser: argparse.ArgumentParser, items: list[str]) -> dict:
    """``--env KEY=VALUE ...`` as a dict (``parser.error`` names a malformed item)."""
    bad = [item for item in items if "=" not in item or item.startswith("=")]
    if bad:
        parser.error(f"--env wants KEY=VALUE, got {', '.join(map(repr, bad))}")
    return dict(item.split("=", 1) for item in items)


def run_switch(switch_args, env: dict, python_flags=(), cwd=None,
               timeout_s: float = 600.0) -> tuple[dict, str, dict]:
    """One fresh ``python -m fivebar_pin.cli switch ARGS --out TMP --json --quiet`` process
    with environment ``env`` (exit 0 or 1, else RuntimeError with its stderr): its JSON
    summary, its stderr, and {wall_s, cpu_s (user + system), peak_MB (largest child
    resident set so far)}. It runs in ``cwd`` (default: the temporary directory TMP, so that
    ``python -m`` does not put a source tree in the working directory ahead of an
    ``--env PYTHONPATH=<other tree>``: that is how two versions of the code are compared)."""
    with tempfile.TemporaryDirectory() as tmp:
        cwd = tmp if cwd is None else cwd
        cmd = [sys.executable, *python_flags, "-m", "fivebar_pin.cli", "switch", *switch_args,
               "--out", tmp, "--json", "--quiet"]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, env=env,
                              cwd=cwd)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode not in (0, 1):
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return json.loads(proc.stdout), proc.stderr, {"wall_s": wall, "cpu_s": cpu,
                                                   "peak_MB": after.ru_maxrss / 1024}


def one_run(example: int, N: int, extra_args=(), env=None, cold_cache: bool = False) -> dict:
    with tempfile.TemporaryDirectory() as cache:
        s, stderr, times = run_switch(
            ["--example", str(example), "--N", str(N), *extra_args],
            child_env(env, os.path.join(cache, "elements") if cold_cache else None))
    warned = [ln for ln in stderr.splitlines() if "ElementCacheWarning" in ln
              or "element cache" in ln or "element functions" in ln]
    if warned:
        print(f"(run warned: {warned[0].strip()})", file=sys.stderr)
    return {"wall_s": times["wall_s"], "time_build_s": s["time_build_s"],
            "time_guess_s": s["time_guess_s"], "time_solve_s": s["time_solve_s"],
            "iterations": s["iterations"], "per_iter_ms": 1e3 * s["time_per_iteration_s"],
            "peak_MB": times["peak_MB"], "accepted": s["accepted"],
            "joule_J": s["joule_energy_J"]}


def cpu_ticks() -> tuple[int, int] | None:
    """(steal, total) clock ticks of all CPUs so far (/proc/stat; None off Linux). Steal is
    the time a virtual machine's CPUs were ready to run but the host ran something else: the
    host's slow phases of docs/performance.md, which no load average shows."""
    try:
        with open("/proc/stat") as f:
            fields = [int(v) for v in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return (fields[7] if len(fields) > 7 else 0), sum(fields[:8])


def steal_percent(before, after) -> str:
    """The share of CPU time the host stole between two :func:`cpu_ticks` [%], as text."""
    if before is None or after is None or after[1] <= before[1]:
        return "n/a"
    return f"{100.0 * (after[0] - before[0]) / (after[1] - before[1]):.0f} %"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--N", type=int, default=100)
    parser.add_argument("--examples", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--env", nargs="+", default=[], metavar="KEY=VALUE",
                        help="environment of the measured processes")
    parser.add_argument("--switch-args", default="", help="extra `fivebar-pin switch` arguments")
    parser.add_argument("--cold-cache", action="store_true",
                        help="every run with a fresh, empty element cache (each compiles)")
    parser.add_argument("--no-warmup", action="store_true",
                        help="do not fill the element cache with an untimed run first")
    parser.add_argument("--replan", action="store_true",
                        help="measure replanning (in-process) instead of the examples")
    parser.add_argument("--ab-cache", action="store_true",
                        help="with --replan: alternate compiled and symbolic element functions "
                             "in one process (two Replanners) and compare them")
    parser.add_argument("--replan-mm", type=float, default=2.0,
                        help="goal move [mm] for --replan (default 2)")
    parser.add_argument("--ab", nargs="+", metavar="OPTIONS",
                        help="paired A/B of IPOPT settings in one process: each OPTIONS is "
                             "space-separated NAME=VALUE IPOPT options, or - for the "
                             "defaults; Example 1's cold solve (with --replan: the replan) "
                             "alternated per round, --runs rounds")
    args = parser.parse_args(argv)
    if args.ab:
        return bench_ab(args.ab, args.runs, args.N, args.replan, args.replan_mm)
    if args.replan:
        if args.ab_cache:
            return bench_replan_ab(args.runs, args.N, args.replan_mm)
        return bench_replan(args.runs, args.N, args.replan_mm)
    env = env_pairs(parser, args.env)
    extra = shlex.split(args.switch_args)
    cols = ["wall_s", "time_build_s", "time_guess_s", "time_solve_s", "iterations",
            "per_iter_ms", "peak_MB"]
    probe = child_env(env)
    cache = ("fresh per run (cold)" if args.cold_cache else
             "off" if probe.get("FIVEBAR_PIN_CACHE", "").lower() == "off" else
             ("not warmed" if args.no_warmup else "warm") + " ("
             + (probe.get("FIVEBAR_PIN_CACHE") or "default location") + ")")
    bytecode = ("not written (PYTHONDONTWRITEBYTECODE)" if probe.get("PYTHONDONTWRITEBYTECODE")
                else f"cached in {probe.get('PYTHONPYCACHEPREFIX') or '__pycache__'}")
    print(f"median of {args.runs} runs, N = {args.N}, Nc = 4, load average "
          f"{os.getloadavg()[0]:.2f} (peak_MB: largest child resident set so far); element "
          f"cache {cache}; bytecode {bytecode}"
          + (f"; env {env}" if env else "") + (f"; switch {args.switch_args}" if extra else ""))
    print(f"{'example':8s} " + " ".join(f"{c:>13s}" for c in cols) + "  accepted  joule_J")
    for k in args.examples:
        if not (args.cold_cache or args.no_warmup):
            one_run(k, args.N, extra, env)  # fills the element cache and the bytecode cache
        ticks = cpu_ticks()
        runs = [one_run(k, args.N, extra, env, args.cold_cache) for _ in range(args.runs)]
        steal = steal_percent(ticks, cpu_ticks())
        med = {c: statistics.median(r[c] for r in runs) for c in cols}
        print(f"{k:<8d} " + " ".join(f"{med[c]:13.3f}" for c in cols)
              + f"  {all(r['accepted'] for r in runs)!s:8s}  {runs[0]['joule_J']:.4f}"
              + f"  (CPU steal during the runs: {steal})")
        if args.N == 100:
            for c, target in TARGETS[k].items():
                print(f"         {c}: median {med[c]:.3f} s / target {target} s = "
                      f"{med[c] / target:.2f}x")
    return 0


def _replan_problems(move_mm: float):
    """Example 1 (SwitchProblem) and the same with its goal's end-effector point moved by
    ``move_mm`` [mm] in x, on the goal's input and output modes."""
    import numpy as np

    from fivebar_pin import fivebar as fb
    from fivebar_pin.examples import example_configurations, load_fivebar
    from fivebar_pin.ocp.problem import SwitchProblem

    mech = load_fivebar()
    cfg = example_configurations(mech)["example1_q_F"]

    def problem_at(dx: float) -> SwitchProblem:
        p = fb.end_effector(cfg.q_paper) + np.array([dx, 0.0])
        want = (fb.input_mode(cfg.q_paper), fb.output_mode(cfg.q_paper))
        q = next(s for s in fb.inverse_kinematics(p, q_ref=cfg.q_paper)
                 if (fb.input_mode(s), fb.output_mode(s)) == want)
        q = fb.q_paper_to_pinocchio(q, mech.joint_names)
        return SwitchProblem(mech, np.zeros(8), np.r_[q, np.zeros(4)], horizon=1.5)

    return problem_at(0.0), problem_at(1e-3 * move_mm)


def bench_replan(runs: int, N: int, move_mm: float) -> int:
    """Replan Example 1 to a goal moved by ``move_mm`` and back, ``runs`` times."""

    from fivebar_pin.ocp.transcription import TranscriptionSettings
    from fivebar_pin.planner import plan_switch
    from fivebar_pin.replan import Replanner

    settings = TranscriptionSettings(N=N)
    base, moved = _replan_problems(move_mm)
    first = plan_switch(base, settings, quiet=True)
    cold = plan_switch(moved, settings, quiet=True)
    planner = Replanner(first)
    planner.replan(base)  # builds and caches the NLP (counted once, as in a loop)
    rows = []
    ticks = cpu_ticks()
    for _ in range(runs):
        for problem in (moved, base):
            r = planner.replan(problem)
            info = r.summary["replan"]
            rows.append((problem is moved, r.summary["time_solve_s"], info["time_call_s"],
                         r.summary["iterations"], r.summary["joule_energy_J"], r.accepted,
                         info["strategy"]))
    to_moved = [row for row in rows if row[0]]
    solve = statistics.median(row[1] for row in to_moved)
    call = statistics.median(row[2] for row in to_moved)
    rel = max(abs(row[4] / cold.summary["joule_energy_J"] - 1) for row in to_moved)
    compiled = planner._nlp.compiled
    print(f"replan Example 1, N = {N}: goal moved {move_mm:g} mm in x and back, {runs} runs, "
          f"load average {os.getloadavg()[0]:.2f}, element functions "
          + (f"compiled ({compiled.path})" if compiled is not None else "symbolic"))
    print(f"cold solve of the moved goal: {cold.summary['iterations']} iterations, "
          f"{cold.summary['time_solve_s']:.3f} s, {cold.summary['joule_energy_J']:.6f} J")
    print(f"replan (median): IPOPT {solve:.3f} s, whole call {call:.3f} s, iterations "
          f"{statistics.median(row[3] for row in to_moved):g}, strategy {to_moved[0][6]}, "
          f"all accepted {all(row[5] for row in rows)}, max |J / J_cold - 1| = {rel:.1e}")
    print(f"CPU steal during the replans: {steal_percent(ticks, cpu_ticks())}")
    print(f"         IPOPT: median {solve:.3f} s / target {REPLAN_TARGET_S} s = "
          f"{solve / REPLAN_TARGET_S:.2f}x")
    return 0


def bench_replan_ab(runs: int, N: int, move_mm: float) -> int:
    """The replan of :func:`bench_replan`, alternating a Replanner on compiled element
    functions (the element cache) with one on symbolic ones, ``runs`` times each, in one
    process: the comparison that a loaded machine does not blur as much as separate runs."""

    from fivebar_pin.ocp import element_cache
    from fivebar_pin.ocp.transcription import TranscriptionSettings
    from fivebar_pin.planner import plan_switch
    from fivebar_pin.replan import Replanner

    if element_cache.cache_dir() is None:
        print("--ab-cache needs the element cache (FIVEBAR_PIN_CACHE is off)")
        return 2
    settings = TranscriptionSettings(N=N)
    base, moved = _replan_problems(move_mm)
    first = plan_switch(base, settings, quiet=True)
    planners, saved = {}, os.environ.get(element_cache.ENV)
    try:
        for mode in ("compiled", "symbolic"):
            if mode == "symbolic":
                os.environ[element_cache.ENV] = "off"
            planners[mode] = Replanner(first)
            planners[mode].replan(base)
    finally:
        if saved is None:
            os.environ.pop(element_cache.ENV, None)
        else:
            os.environ[element_cache.ENV] = saved
    if planners["compiled"]._nlp.compiled is None:
        print("the element functions could not be compiled (see the warning above)")
        return 2
    rows = {mode: [] for mode in planners}
    for _ in range(runs):
        for mode, planner in planners.items():
            c0 = time.process_time()
            r = planner.replan(moved)
            rows[mode].append((r.summary["time_solve_s"], r.summary["replan"]["time_call_s"],
                               time.process_time() - c0, r.summary["iterations"],
                               r.summary["joule_energy_J"]))
            planner.replan(base)
    print(f"replan Example 1, N = {N}: goal moved {move_mm:g} mm in x and back, compiled and "
          f"symbolic element functions alternating, {runs} runs each, load average "
          f"{os.getloadavg()[0]:.2f}")
    for mode, r in rows.items():
        print(f"{mode:9s} IPOPT median {statistics.median(x[0] for x in r):.3f} s (min "
              f"{min(x[0] for x in r):.3f}), whole call {statistics.median(x[1] for x in r):.3f}"
              f" s, CPU of the call {statistics.median(x[2] for x in r):.3f} s, iterations "
              f"{statistics.median(x[3] for x in r):g}, J {r[0][4]:.10f}")
    return 0


def _ipopt_options(text: str) -> dict:
    """"mumps_pivot_order=0 mu_init=1e-3" -> {"mumps_pivot_order": 0, "mu_init": 0.001};
    "-" -> {} (the defaults)."""
    def value(v: str):
        for kind in (int, float):
            try:
                return kind(v)
            except ValueError:
                pass
        return v
    if text.strip() == "-":
        return {}
    pairs = [item.split("=", 1) for item in text.split()]
    if any(len(pair) != 2 or not pair[0] for pair in pairs):
        raise SystemExit(f"--ab: {text!r} is not NAME=VALUE ... or -")
    return {k: value(v) for k, v in pairs}


def bench_ab(configs: list[str], runs: int, N: int, replan: bool, move_mm: float) -> int:
    """Paired A/B of IPOPT settings in one process (docs/performance.md, "Stop 10").

    Cold: Example 1's NLP and guess are built once, then each round solves it once per
    setting, the order reversed every other round. Replan: one Replanner per setting, each
    round moves the goal by ``move_mm`` and back. Prints per setting the minimum and median
    IPOPT time and the median of the per-round ratios to the first setting (the comparison
    the machine's drift blurs least), iterations and the objective.
    """
    from fivebar_pin.dynamics import SymbolicDynamics
    from fivebar_pin.ocp.solve import SolverOptions, solve_nlp
    from fivebar_pin.ocp.transcription import CollocationNLP, TranscriptionSettings
    from fivebar_pin.planner import _default_guess, plan_switch
    from fivebar_pin.replan import Replanner

    extras = [_ipopt_options(c) for c in configs]
    settings = TranscriptionSettings(N=N)
    base, moved = _replan_problems(move_mm)
    if replan:
        first = plan_switch(base, settings, quiet=True)
        planners = [Replanner(first, options=SolverOptions(progress=False, extra=e))
                    for e in extras]
        for planner in planners:
            planner.replan(base)  # builds the NLP (counted once, as in a loop)

        def run(i):
            r = planners[i].replan(moved)
            planners[i].replan(base)
            return r.summary["time_solve_s"], r.summary["iterations"], r.summary["joule_energy_J"]
    else:
        nlp = CollocationNLP(base, settings, SymbolicDynamics(base.mechanism))
        w0 = _default_guess(nlp, True).w

        def run(i):
            o = solve_nlp(nlp, w0, SolverOptions(progress=False, extra=extras[i]))
            return o.time_solve_s, o.iterations, o.objective
    times = [[] for _ in configs]
    last = [None] * len(configs)
    for r in range(runs):
        order = range(len(configs)) if r % 2 == 0 else reversed(range(len(configs)))
        for i in order:
            t, its, obj = run(i)
            times[i].append(t)
            last[i] = (its, obj)
    print(f"A/B of IPOPT settings, Example 1, N = {N}, "
          + (f"replan ({move_mm:g} mm and back)" if replan else "cold solve")
          + f", {runs} rounds, load average {os.getloadavg()[0]:.2f}")
    for i, config in enumerate(configs):
        ratio = statistics.median(a / b for a, b in zip(times[i], times[0], strict=True))
        print(f"{config:50s} min {min(times[i]):.4f} s  median {statistics.median(times[i]):.4f}"
              f" s  paired ratio {ratio:.3f}  iterations {last[i][0]}  J {last[i][1]:.10f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

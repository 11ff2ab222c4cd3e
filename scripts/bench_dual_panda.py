"""Benchmark: the dual-Panda switch (issue 13): NLP build and IPOPT solve against the targets.

Each run is a fresh `fivebar-pin switch --example dual-panda` process (models/dual_panda.urdf,
start/goal models/dual_panda_{start,goal}.txt, N = 20, Nc = 3, T = 3 s, linear guess,
gravity 0 0 -9.81, every URDF limit a bound), so imports and CasADi's construction are
counted as a user meets them. Prints per run and as medians: NLP build, guess, IPOPT solve,
iterations, time per iteration, the whole command, CPU time of the process (user + system:
less sensitive than wall time to the other jobs on a shared machine), accepted, Joule
energy; then the ratios to the targets (build <= 10 s, solve <= 60 s) and the load average
before and after.

--explicit spells the example out (--urdf --gravity --from --to --guess --N --Nc --T) so
that code from before ``--example dual-panda`` existed can be measured the same way, e.g.
the previous commit unpacked into a directory:
    git archive HEAD~1 | tar -x -C /tmp/base
    python scripts/bench_dual_panda.py --explicit --env PYTHONPATH=/tmp/base
The element cache (ocp/element_cache.py) is used as the CLI uses it; FIVEBAR_PIN_CACHE=off
(--env) measures the symbolic element functions.

Usage: python scripts/bench_dual_panda.py [--runs 1] [--explicit] [--env KEY=VALUE ...]
           [--switch-args "..."]
"""

from __future__ import annotations

import argparse
import os
import shlex
import statistics
import sys
from pathlib import Path

from bench import env_pairs, run_switch  # scripts/bench.py, beside this file

REPO = Path(__file__).resolve().parents[1]
TARGETS = {"time_build_s": 10.0, "time_solve_s": 60.0}  # issue 13, "Done when"


def explicit_args() -> list[str]:
    """The example's settings spelled out (:data:`fivebar_pin.examples.DUAL_PANDA`)."""
    from fivebar_pin.examples import DUAL_PANDA as ex

    # the configurations as the files write them (fixed point: "-1.23e-13" would be read by
    # argparse as an option)
    return ["--urdf", str(ex.urdf), "--gravity", *map(str, ex.gravity),
            "--from", *ex.start_file.read_text().split(),
            "--to", *ex.goal_file.read_text().split(),
            "--guess", ex.guess, "--N", str(ex.N), "--Nc", str(ex.Nc), "--T", str(ex.horizon_s)]


def one_run(explicit: bool, extra=(), env=None, timeout_s: float = 1800.0) -> dict:
    how = explicit_args() if explicit else ["--example", "dual-panda"]
    # -P: the working directory is not put on sys.path, so PYTHONPATH (--env) picks the code
    # measured (else the installed package)
    s, _, times = run_switch([*how, *extra], {**os.environ, **(env or {})},
                             python_flags=("-P",), cwd=REPO, timeout_s=timeout_s)
    return {"wall_s": times["wall_s"], "cpu_s": times["cpu_s"],
            "time_build_s": s["time_build_s"], "time_guess_s": s["time_guess_s"],
            "time_solve_s": s["time_solve_s"], "iterations": s["iterations"],
            "per_iter_ms": 1e3 * s["time_per_iteration_s"], "accepted": s["accepted"],
            "joule_J": s["joule_energy_J"]}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1)
    parser.add_argument("--explicit", action="store_true",
                        help="spell the example out instead of --example dual-panda")
    parser.add_argument("--env", nargs="+", default=[], metavar="KEY=VALUE",
                        help="environment of the measured processes")
    parser.add_argument("--switch-args", default="", help="extra `fivebar-pin switch` arguments")
    args = parser.parse_args(argv)
    env = env_pairs(parser, args.env)
    if args.runs < 1:
        parser.error("--runs must be >= 1")
    extra = shlex.split(args.switch_args)
    cols = ["wall_s", "cpu_s", "time_build_s", "time_guess_s", "time_solve_s", "iterations",
            "per_iter_ms"]
    load0 = os.getloadavg()
    print(f"dual-Panda benchmark, {args.runs} run(s), load average {load0[0]:.2f} "
          f"{load0[1]:.2f} {load0[2]:.2f} (1, 5, 15 min)"
          + (f"; env {env}" if env else "") + (f"; switch {args.switch_args}" if extra else ""))
    print(f"{'run':8s} " + " ".join(f"{c:>13s}" for c in cols) + "  accepted  joule_J")
    runs = []
    for i in range(args.runs):
        r = one_run(args.explicit, extra, env)
        runs.append(r)
        print(f"{i + 1:<8d} " + " ".join(f"{r[c]:13.3f}" for c in cols)
              + f"  {r['accepted']!s:8s}  {r['joule_J']:.4f}", flush=True)
    med = {c: statistics.median(r[c] for r in runs) for c in cols}
    print(f"{'median':8s} " + " ".join(f"{med[c]:13.3f}" for c in cols)
          + f"  {all(r['accepted'] for r in runs)!s:8s}")
    for c, target in TARGETS.items():
        print(f"{c}: median {med[c]:.2f} s / target {target:g} s = {med[c] / target:.2f}x")
    load1 = os.getloadavg()
    print(f"load average after {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

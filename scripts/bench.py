"""Benchmark: NLP build, guess and IPOPT solve for the paper's Examples 1 and 2.

Prints one table: medians over --runs runs (each in a fresh process, so imports and
CasADi's function construction are counted as a user sees them) of NLP build, guess, solve,
the whole `fivebar-pin switch` command (process start to saved, verified result), iterations,
time per iteration, peak resident memory; and the ratios to the targets of the planning issue
(Example 1: build <= 1.0 s, solve <= 0.5 s, whole command <= 5 s; Example 2: <= 30 s).

Usage: python scripts/bench.py [--runs 3] [--N 100] [--examples 1 2]
           [--env KEY=VALUE ...] [--switch-args "..."]

--env and --switch-args measure variants the same way (the ablations in docs/performance.md),
e.g. --switch-args "--objective-scaling none" or --env FIVEBAR_PIN_MALLOPT=0.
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

TARGETS = {1: {"time_build_s": 1.0, "time_solve_s": 0.5, "wall_s": 5.0},
           2: {"wall_s": 30.0}}


def one_run(example: int, N: int, extra_args=(), env=None) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "fivebar_pin.cli", "switch", "--example", str(example),
               "--N", str(N), "--out", tmp, "--json", "--quiet", *extra_args]
        before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600,
                              env={**os.environ, **(env or {})})
        wall = time.perf_counter() - t0
        peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        if proc.returncode not in (0, 1):
            raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr}")
        s = json.loads(proc.stdout)
        return {"wall_s": wall, "time_build_s": s["time_build_s"],
                "time_guess_s": s["time_guess_s"], "time_solve_s": s["time_solve_s"],
                "iterations": s["iterations"], "per_iter_ms": 1e3 * s["time_per_iteration_s"],
                "peak_MB": max(peak_kb, before) / 1024, "accepted": s["accepted"],
                "joule_J": s["joule_energy_J"]}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--N", type=int, default=100)
    parser.add_argument("--examples", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--env", nargs="+", default=[], metavar="KEY=VALUE",
                        help="environment of the measured processes")
    parser.add_argument("--switch-args", default="", help="extra `fivebar-pin switch` arguments")
    args = parser.parse_args(argv)
    bad = [item for item in args.env if "=" not in item or item.startswith("=")]
    if bad:
        parser.error(f"--env wants KEY=VALUE, got {', '.join(map(repr, bad))}")
    env = dict(item.split("=", 1) for item in args.env)
    extra = shlex.split(args.switch_args)
    cols = ["wall_s", "time_build_s", "time_guess_s", "time_solve_s", "iterations",
            "per_iter_ms", "peak_MB"]
    print(f"median of {args.runs} runs, N = {args.N}, Nc = 4 "
          "(peak_MB: largest child resident set so far)"
          + (f"; env {env}" if env else "") + (f"; switch {args.switch_args}" if extra else ""))
    print(f"{'example':8s} " + " ".join(f"{c:>13s}" for c in cols) + "  accepted  joule_J")
    for k in args.examples:
        runs = [one_run(k, args.N, extra, env) for _ in range(args.runs)]
        med = {c: statistics.median(r[c] for r in runs) for c in cols}
        print(f"{k:<8d} " + " ".join(f"{med[c]:13.3f}" for c in cols)
              + f"  {all(r['accepted'] for r in runs)!s:8s}  {runs[0]['joule_J']:.4f}")
        if args.N == 100:
            for c, target in TARGETS[k].items():
                print(f"         {c}: median {med[c]:.3f} s / target {target} s = "
                      f"{med[c] / target:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())

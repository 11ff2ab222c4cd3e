"""Options that contradict each other are refused up front (exit 2, one line naming them):

- ``--example K`` (the paper's 1 and 2 as well as a named benchmark) with another way of
  naming the start or the goal (``--from``, ``--to``, ``--to-point``, ...), in every command
  that takes ``--example`` (switch, compare): the example has its own start and goal, and
  silently solving those instead of what was asked is wrong.
- ``--baumgarte-gains`` with a transcription that does not use them (switch: not
  ``--transcription baumgarte``; compare: no baumgarte among ``--methods``), as
  ``--project-points`` without the projection method is. Gains that are used are recorded:
  in the result summary's settings and in compare's JSON row of the baumgarte method.
"""

from __future__ import annotations

import json
import time

import pytest

from fivebar_pin.cli import main
from conftest import timed_run
from test_cli import REPO

REFUSAL_S = 5.0  # [s] a refusal happens before any solve


run = timed_run  # (exit code, stdout, stderr, wall time [s])


def assert_refused(code, err, elapsed, command, *fragments):
    assert code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"fivebar-pin {command}: error: "), lines[0]
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    assert elapsed < REFUSAL_S, f"refused after {elapsed:.1f} s: a solve ran first"
    return lines[0]


# ---------------------------------------------------------------------- --example K + goal
EXAMPLE_CONFLICTS = [
    (["--from", 0.3, 0, 0, 0], "--from"),
    (["--to", 0, 0, 0, 0], "--to"),
    (["--to", 0.5, 0.5, 0.5, 0.5], "--to"),
    (["--from-actuated", 0.1, 0.2], "--from-actuated"),
    (["--to-actuated", 0.1, 0.2], "--to-actuated"),
    (["--to-point", 0.1, 0.2], "--to-point"),
    (["--branch", 0, 0, 0, 0], "--branch"),
]
SWITCH_ONLY = [(["--to-pose", 0.1, 0.2, 0.0], "--to-pose"),
               (["--working-mode", 1, 1], "--working-mode"),
               (["--assembly-mode", 1], "--assembly-mode"),
               (["--output-mode", 1, -1], "--output-mode")]


@pytest.mark.parametrize("example", ["1", "2"])
@pytest.mark.parametrize("extra,option", EXAMPLE_CONFLICTS + SWITCH_ONLY)
def test_switch_example_with_another_start_or_goal_is_refused(capsys, tmp_path, example,
                                                              extra, option):
    code, out, err, elapsed = run(capsys, "switch", "--example", example, *extra, "--N", 10,
                                  "--quiet", "--json", "--out", tmp_path)
    assert_refused(code, err, elapsed, "switch", f"--example {example}", "own start and goal",
                   option)
    assert out == ""
    assert list(tmp_path.iterdir()) == []  # nothing solved, nothing saved


COMPARE_OPTIONS = {"--from", "--to", "--to-actuated"}  # what compare's parser takes


@pytest.mark.parametrize("example", ["1", "2"])
@pytest.mark.parametrize("extra,option", [c for c in EXAMPLE_CONFLICTS
                                          if c[1] in COMPARE_OPTIONS])
def test_compare_example_with_another_start_or_goal_is_refused(capsys, example, extra,
                                                               option):
    code, out, err, elapsed = run(capsys, "compare", "--example", example, *extra, "--N", 10,
                                  "--methods", "projection", "--quiet", "--json")
    assert_refused(code, err, elapsed, "compare", f"--example {example}",
                   "own start and goal", option)
    assert out == ""


def test_every_conflicting_option_is_named(capsys, tmp_path):
    code, _, err, elapsed = run(capsys, "switch", "--example", 1, "--from", 0.3, 0, 0, 0,
                                "--to", 0, 0, 0, 0, "--out", tmp_path)
    assert_refused(code, err, elapsed, "switch", "--from", "--to")


def test_named_example_still_refuses_a_goal(capsys, tmp_path):
    code, _, err, elapsed = run(capsys, "switch", "--example", "dual-panda", "--to",
                                *([0.0] * 14), "--out", tmp_path)
    assert_refused(code, err, elapsed, "switch", "--example dual-panda", "own start and goal",
                   "--to")


def test_example_velocities_are_not_a_conflict(capsys, tmp_path, monkeypatch):
    """--from-velocity / --to-velocity put the example's own start or goal in motion: allowed
    (the run is stopped before its solve)."""
    import fivebar_pin.batch.multistart as ms
    from fivebar_pin.errors import ProblemError

    def fake(*args, **kw):
        raise ProblemError("stopped by the test")

    monkeypatch.setattr(ms, "plan_with_starts", fake)
    code, _, err, _ = run(capsys, "switch", "--example", 1, "--to-velocity", 0.0, 0.0,
                          "--N", 10, "--quiet", "--out", tmp_path)
    assert code == 2 and "stopped by the test" in err, err


def test_resolve_targets_refuses_an_example_with_a_goal():
    """The library entry point refuses the same (not only the command line)."""
    import argparse

    from fivebar_pin.errors import ProblemError
    from fivebar_pin.examples import load_fivebar
    from fivebar_pin.switch_targets import resolve_targets

    args = argparse.Namespace(example=1, q_from=None, q_to=[0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ProblemError, match="--example 1 has its own start and goal; drop --to"):
        resolve_targets(load_fivebar(), args)


# ---------------------------------------------------------------------- --baumgarte-gains
@pytest.mark.parametrize("method", ["projection", "local", "plain", "basic"])
def test_switch_gains_without_baumgarte_are_refused(capsys, tmp_path, method):
    code, out, err, elapsed = run(capsys, "switch", "--example", 1, "--N", 10,
                                  "--transcription", method, "--baumgarte-gains", 50, 50,
                                  "--quiet", "--json", "--out", tmp_path)
    assert_refused(code, err, elapsed, "switch", "--baumgarte-gains", method,
                   "--transcription baumgarte")
    assert out == "" and list(tmp_path.iterdir()) == []


def test_switch_gains_default_transcription_is_refused(capsys, tmp_path):
    code, _, err, elapsed = run(capsys, "switch", "--example", 1, "--N", 10,
                                "--baumgarte-gains", 50, 50, "--quiet", "--out", tmp_path)
    assert_refused(code, err, elapsed, "switch", "--baumgarte-gains", "projection")


def test_compare_gains_without_baumgarte_among_methods_are_refused(capsys):
    code, out, err, elapsed = run(capsys, "compare", "--example", 1, "--N", 10, "--methods",
                                  "projection", "local", "--baumgarte-gains", 50, 50,
                                  "--quiet", "--json")
    assert_refused(code, err, elapsed, "compare", "--baumgarte-gains", "baumgarte",
                   "--methods", "projection, local")
    assert out == ""


@pytest.mark.parametrize("gains,expected", [((50, 25), (50.0, 25.0)), ((), (2.0, 0.5))])
def test_switch_records_the_gains_used(capsys, tmp_path, gains, expected):
    extra = ["--baumgarte-gains", *gains] if gains else []
    code, out, err, _ = run(capsys, "switch", "--example", 1, "--N", 10, "--transcription",
                            "baumgarte", *extra, "--quiet", "--json", "--out", tmp_path)
    assert code in (0, 1), err
    s = json.loads(out)
    assert s["settings"]["method"] == "baumgarte"
    assert (s["settings"]["baumgarte_alpha"], s["settings"]["baumgarte_beta"]) == expected
    code, out, err, _ = run(capsys, "show", s["result_file"], "--json")  # and in the file
    assert code == 0, err
    saved = json.loads(out)["settings"]
    assert (saved["baumgarte_alpha"], saved["baumgarte_beta"]) == expected


def test_switch_without_baumgarte_records_no_gains(capsys, tmp_path):
    code, out, err, _ = run(capsys, "switch", "--example", 1, "--N", 10, "--quiet", "--json",
                            "--out", tmp_path)
    assert code in (0, 1), err
    assert "baumgarte_alpha" not in json.loads(out)["settings"]


def test_compare_records_the_gains_in_the_baumgarte_row(capsys):
    code, out, err, _ = run(capsys, "compare", "--example", 1, "--N", 10, "--methods",
                            "projection", "baumgarte", "--baumgarte-gains", 50, 25, "--quiet",
                            "--json")
    assert code in (0, 1), err
    rows = {r["method"]: r for r in json.loads(out)["rows"]}
    assert (rows["baumgarte"]["baumgarte_alpha"], rows["baumgarte"]["baumgarte_beta"]) == \
        (50.0, 25.0)
    assert "baumgarte_alpha" not in rows["projection"]  # a method that did not use them


def test_compare_passes_the_gains_to_compare(capsys, monkeypatch):
    import fivebar_pin.compare as cmp

    seen = {}

    def fake(problem, methods, settings, options, guess="auto", quiet=True, time_limit_s=None):
        seen.update(settings=settings, methods=methods)
        return []

    monkeypatch.setattr(cmp, "compare", fake)
    code, _, err, _ = run(capsys, "compare", "--example", 1, "--N", 10, "--baumgarte-gains",
                          7, 3, "--quiet", "--json")  # default methods include baumgarte
    assert code == 0, err
    assert "baumgarte" in seen["methods"]
    assert (seen["settings"].baumgarte_alpha, seen["settings"].baumgarte_beta) == (7.0, 3.0)


@pytest.mark.parametrize("methods, named", [(["basic", "plain"], "basic and plain: plain"),
                                            (["local", "local"], "local: local")])
def test_compare_refuses_one_transcription_twice(capsys, methods, named):
    """`--methods basic plain` had solved the same transcription twice, two rows "plain"."""
    t0 = time.perf_counter()
    code = main(["compare", "--example", "1", "--N", "10", "--methods", *methods, "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and time.perf_counter() - t0 < 5.0
    assert len(err.strip().splitlines()) == 1 and f"twice ({named})" in err, err


def test_an_unreachable_input_mode_names_the_point_as_numbers(capsys):
    """The five-bar's inverse kinematics had written the point as numpy reprs:
    "no assembly at P = [np.float64(0.03), np.float64(-0.12)] m"."""
    code, _, err, elapsed = run(capsys, "switch", "--to-point", "0.03", "-0.12",
                                "--output-mode", "1", "-1", "--assembly-mode", "1", "--N", "10")
    assert code == 2 and elapsed < 5.0
    assert "no assembly at P = [0.03, -0.12] m in input mode +1" in err and "np." not in err


# ------------------------------------------------ multi-start options without a multi-start
@pytest.mark.parametrize("extra, named", [
    (["--store", "STORE"], "--store: only a multi-start uses it"),
    (["--workers", "2"], "--workers: only a multi-start uses it"),
    (["--scheduler", "tcp://127.0.0.1:9"], "--scheduler: only a multi-start uses it"),
    (["--retry-failed"], "--retry-failed: only a multi-start uses it"),
    (["--store", "STORE", "--workers", "2"], "--store, --workers: only a multi-start uses them"),
    (["--starts", "2", "--retry-failed"], "--retry-failed: there is no --store to retry from"),
    # the audit: it asked for --guess FILE, which --starts then refused ("drop --guess")
    (["--starts", "2", "--winding", "nearest-guess"],
     "--winding nearest-guess: the goal's winding nearest a --guess FILE, which --starts does "
     "not take"),
])
def test_multistart_options_without_a_multistart_are_refused(capsys, tmp_path, extra, named):
    """The audit: `switch --example 1 --store DIR` (or --workers, --scheduler with no
    scheduler there, --retry-failed) exited 0 having ignored them: no store was written
    and a rerun solved again. They are refused before any work, naming them."""
    extra = [str(tmp_path / "store") if a == "STORE" else a for a in extra]
    code, out, err, elapsed = run(capsys, "switch", "--example", 1, "--N", 10, *extra,
                                  "--quiet", "--out", tmp_path)
    assert_refused(code, err, elapsed, "switch", named)
    assert not (tmp_path / "store").exists() and not list(tmp_path.glob("*.npz"))


@pytest.mark.parametrize("command", ["switch", "compare"])
def test_the_missing_goal_message_names_only_the_commands_options(capsys, command):
    """The audit: `compare --N 10` answered "say where to go: ... --to-point X Y [Z] or
    --to-pose X Y PHI", options compare does not have (following it: "unrecognized
    arguments"). Every option the message names is now one of the command's."""
    import re

    from fivebar_pin.cli import build_parser

    code, out, err, elapsed = run(capsys, command, "--N", 10, "--quiet")
    line = assert_refused(code, err, elapsed, command, "say where to go: --example K, --to Q")
    sub = next(a for a in build_parser()._actions if a.dest == "command").choices[command]
    own = {s for a in sub._actions for s in a.option_strings}
    named = set(re.findall(r"--[a-z-]+", line))
    assert named <= own, named - own
    assert ("--to-point" in named) == (command == "switch")


def test_the_jump_warning_tells_a_stopped_solve_from_a_coarse_mesh(capsys, tmp_path):
    """The audit: a solve stopped by its time limit warned that "the projection jump
    reaches its bound (0.0373)" (the bound is 1e-4; 0.0373 was the jump) and advised refining
    the mesh. Beyond the bound the warning now says the solve stopped; at the bound (a
    converged coarse mesh) it keeps the mesh advice and names the bound."""
    code, out, err, _ = run(capsys, "switch", "--example", 2, "--N", 20, "--max-iter", 3,
                            "--quiet", "--json", "--out", tmp_path)
    s = json.loads(out)
    assert code == 1 and s["status"] == "Maximum_Iterations_Exceeded"
    jump = [w for w in s["warnings"] if "jump" in w]
    assert len(jump) == 1 and jump[0].startswith(
        f"the projection jump exceeds its bound 0.0001 (largest {s['max_projection_jump']:.3g})")
    assert "stopped (Maximum_Iterations_Exceeded)" in jump[0] and "refine" not in jump[0]
    code, out, err, _ = run(capsys, "switch", "--example", 1, "--N", 10, "--quiet", "--json",
                            "--out", tmp_path)
    s = json.loads(out)
    assert s["status"] == "Solve_Succeeded" and s["max_projection_jump"] <= 1e-4 * (1 + 1e-6)
    jump = [w for w in s["warnings"] if "jump" in w]
    assert len(jump) == 1 and jump[0].startswith("the projection jump reaches its bound 0.0001:")
    assert "refine the mesh (N = 10)" in jump[0]


@pytest.mark.parametrize("argv, named", [
    (["--urdf", "models/delta.urdf", "--to-point", 0, 0.03, -0.15, "--output-mode", 1, 1],
     "--output-mode SA SB is the five-bar's form (two dyads); delta has 3 legs (leg1, leg2, "
     "leg3): give --working-mode with one +1 or -1 per leg"),
    (["--example", 1, "--objective", "time", "--T-bounds", 1, 2, "--T", 3],
     "(--T-bounds) must satisfy 0 < T_min <= T <= T_max [s] with the horizon T (--T), got "
     "(1, 2) with T = 3"),
])
def test_refusals_name_the_options_given(capsys, tmp_path, monkeypatch, argv, named):
    """The audit: --output-mode (the five-bar's two-dyad form of --working-mode) given for the
    3-leg Delta was refused as "--working-mode needs ..." without saying why (a second pass:
    nor could "--output-mode" take 3 signs), and --T-bounds against --T named only the
    library's horizon_bounds."""
    monkeypatch.chdir(REPO)
    code, out, err, elapsed = run(capsys, "switch", *argv, "--N", 10, "--quiet", "--out",
                                  tmp_path)
    assert_refused(code, err, elapsed, "switch", named)


@pytest.mark.parametrize("argv, named", [
    (["switch", "--example", "1", "--forse"], "fivebar-pin switch: error: unrecognized "
                                              "arguments: --forse"),
    (["statics", "extra"], "fivebar-pin statics: error: unrecognized arguments: extra"),
])
def test_an_unknown_argument_is_named_by_its_command(capsys, argv, named):
    """The audit: a misspelt option was refused as "fivebar-pin: error: ...", not in the
    `fivebar-pin COMMAND: error:` form docs/reliability.md gives for every exit 2."""
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(named), err

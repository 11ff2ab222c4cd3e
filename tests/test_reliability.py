"""The trust contract (docs/reliability.md): a failure is never reported as success, a result
is never lost or trusted blindly, bad input never gets a traceback. One test per case found
by the hostile-user review; the documented exit codes are those of fivebar_pin/cli.py.
"""

from __future__ import annotations

import errno
import io
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fivebar_pin import cli
from fivebar_pin.cli import main
from fivebar_pin.errors import ProblemError, ResultFileError
from fivebar_pin.examples import example_configurations, load_fivebar
from fivebar_pin.mechanism import Mechanism
from fivebar_pin.ocp.problem import SwitchProblem
from fivebar_pin.ocp.transcription import TranscriptionSettings
from fivebar_pin.planner import plan_switch
from fivebar_pin.result import DIGEST_KEY, SUMMARY_KEY, TrajectoryResult

REPO = Path(__file__).resolve().parents[1]
CONSOLE_SCRIPT = Path(sys.executable).parent / "fivebar-pin"
N_SMALL = 20  # Example 1 on 20 elements: accepted in about 1 s


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err and "internal error" not in err, err
    return code, out, err


def one_line(err: str, *fragments) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def mech() -> Mechanism:
    return load_fivebar()


@pytest.fixture(scope="module")
def accepted(mech, tmp_path_factory) -> Path:
    """Example 1 on N = 20, accepted, saved once for the module."""
    q_f = example_configurations(mech)["example1_q_F"].q
    problem = SwitchProblem(mech, np.zeros(8), np.r_[q_f, np.zeros(4)], horizon=1.5)
    result = plan_switch(problem, TranscriptionSettings(N=N_SMALL), quiet=True)
    assert result.accepted
    return result.save(tmp_path_factory.mktemp("accepted") / "example1")


def _rewrite(src: Path, dst: Path, change) -> Path:
    """Copy a result file with its entries changed by ``change(dict)`` (digest kept)."""
    with np.load(src, allow_pickle=False) as data:
        entries = {k: np.array(data[k]) for k in data.files}
    change(entries)
    buffer = io.BytesIO()
    np.savez(buffer, **entries)
    dst.write_bytes(buffer.getvalue())
    return dst


# ---------------------------------------------------------------------- one truth for success
def test_max_iter_zero_is_not_accepted(capsys, tmp_path):
    """--max-iter 0 used to exit 0 with accepted True (the guess passed verification)."""
    code, out, _ = run(capsys, "switch", "--example", 1, "--N", N_SMALL, "--max-iter", 0,
                       "--quiet", "--out", tmp_path)
    assert code == 1
    assert "accepted    False" in out and "Maximum_Iterations_Exceeded" in out
    saved = TrajectoryResult.load(tmp_path / "example1.npz")
    assert not saved.accepted and saved.summary["accepted"] is False
    assert "IPOPT: Maximum_Iterations_Exceeded" in saved.rejection_reasons


def test_accepted_cannot_be_written_by_a_caller(accepted):
    """The summary's accepted is recomputed from the solver status and checks, whatever the
    caller put there."""
    result = TrajectoryResult.load(accepted)
    forged = TrajectoryResult(result.arrays, dict(result.summary, solved=False, accepted=True))
    assert not forged.accepted and forged.summary["accepted"] is False
    unverified = {k: v for k, v in result.summary.items() if k != "checks_passed"}
    assert not TrajectoryResult(result.arrays, unverified).accepted


# ---------------------------------------------------------------------- interrupts stop
def _interrupt_switch(tmp_path: Path, sig: int, example: int = 2) -> tuple[int, str, float]:
    proc = subprocess.Popen([str(CONSOLE_SCRIPT), "switch", "--example", str(example), "--out",
                             str(tmp_path / "out")], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    for line in proc.stderr:  # wait for IPOPT's first iteration
        if line.startswith("iter"):
            break
    sent = time.perf_counter()
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    return proc.returncode, err, time.perf_counter() - sent


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupt_during_ipopt_stops_and_writes_nothing(tmp_path, sig, code):
    """Ctrl-C used to become an IPOPT failure, retried, and an 'accepted' result was saved
    15 s later. Now: the run ends within a few iterations, no retry, nothing written."""
    rc, err, seconds = _interrupt_switch(tmp_path, sig)
    assert rc == code, err
    assert "Traceback" not in err and "nothing was written" in err
    assert seconds < 5.0, seconds  # measured 0.1 s
    assert not (tmp_path / "out").exists()


def test_interrupt_never_replaces_an_accepted_result(tmp_path, accepted):
    out = tmp_path / "out"
    out.mkdir()
    target = out / "example2.npz"
    target.write_bytes(accepted.read_bytes())
    before = target.read_bytes()
    for _ in range(2):  # repeated Ctrl-C
        rc, err, _ = _interrupt_switch(tmp_path, signal.SIGINT)
        assert rc == 130, err
    assert target.read_bytes() == before
    assert sorted(p.name for p in out.iterdir()) == ["example2.npz"]


# ---------------------------------------------------------------------- results never lost
def test_names_are_kept_whole(accepted, tmp_path):
    result = TrajectoryResult.load(accepted)
    assert result.save(tmp_path / "trial.1").name == "trial.1.npz"
    assert result.save(tmp_path / "trial.2").name == "trial.2.npz"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trial.1.npz", "trial.2.npz"]


def test_a_rejected_run_does_not_replace_an_accepted_one(capsys, tmp_path, accepted):
    target = tmp_path / "example1.npz"
    target.write_bytes(accepted.read_bytes())
    code, out, err = run(capsys, "switch", "--example", 1, "--N", N_SMALL, "--max-iter", 0,
                         "--quiet", "--out", tmp_path)
    assert code == 1
    assert target.read_bytes() == accepted.read_bytes()  # the accepted result is kept
    assert "example1.npz exists, kept; this result is" in err
    rejected = TrajectoryResult.load(tmp_path / "example1-2.npz")  # and the new one saved
    assert not rejected.accepted


def test_force_replaces(capsys, tmp_path, accepted):
    target = tmp_path / "example1.npz"
    target.write_bytes(accepted.read_bytes())
    code, _, _ = run(capsys, "switch", "--example", 1, "--N", N_SMALL, "--max-iter", 0,
                     "--quiet", "--force", "--out", tmp_path)
    assert code == 1
    assert [p.name for p in tmp_path.iterdir()] == ["example1.npz"]
    assert not TrajectoryResult.load(target).accepted


def test_two_runs_into_one_directory_both_survive(tmp_path):
    """Two concurrent switches into one --out used to keep one result and both exit 0."""
    cmd = [str(CONSOLE_SCRIPT), "switch", "--example", "1", "--N", str(N_SMALL), "--quiet",
           "--out", str(tmp_path)]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
             for _ in range(2)]
    codes = [p.wait(timeout=120) for p in procs]
    assert codes == [0, 0]
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["example1-2.npz", "example1.npz"]
    for name in names:
        assert TrajectoryResult.load(tmp_path / name).accepted


def test_figures_are_named_after_the_file_plotted(capsys, tmp_path, accepted):
    """plot used to name figures after the summary's result_file (and overwrite another
    result's figures)."""
    copy = tmp_path / "other_name.npz"
    copy.write_bytes(accepted.read_bytes())
    code, out, _ = run(capsys, "plot", copy, "--out", tmp_path / "fig")
    assert code == 0
    names = {p.name for p in (tmp_path / "fig").iterdir()}
    assert "other_name_torques.png" in names and not any(n.startswith("example1") for n in names)


def test_a_full_disk_is_reported_and_exits_1(capsys, tmp_path, monkeypatch):
    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr("fivebar_pin.result.place_file", full)
    code, _, err = run(capsys, "switch", "--example", 1, "--N", N_SMALL, "--quiet",
                       "--out", tmp_path)
    assert code == 1
    one_line(err, "could not be written", "No space left on device", "nothing was saved")
    assert not list(tmp_path.iterdir())


# ---------------------------------------------------------------------- checked on load
def test_an_edited_summary_is_refused(accepted, tmp_path):
    """Edits to the summary (joule_energy_J) used to pass: the hash covered the arrays only."""
    def edit(entries):
        text = entries[SUMMARY_KEY].tobytes().replace(b'"joule_energy_J": 0.', b'"joule_energy_J": 9.')
        entries[SUMMARY_KEY] = np.frombuffer(text, np.uint8)

    bad = _rewrite(accepted, tmp_path / "edited.npz", edit)
    with pytest.raises(ResultFileError, match="does not match its SHA-256"):
        TrajectoryResult.load(bad)


def test_an_edited_array_is_refused(accepted, tmp_path):
    def edit(entries):
        entries["tau"] = entries["tau"] * 1.01

    with pytest.raises(ResultFileError, match="does not match its SHA-256"):
        TrajectoryResult.load(_rewrite(accepted, tmp_path / "edited.npz", edit))


def test_the_digest_is_required(accepted, tmp_path):
    bad = _rewrite(accepted, tmp_path / "nodigest.npz", lambda e: e.pop(DIGEST_KEY))
    with pytest.raises(ResultFileError, match="no summary and digest"):
        TrajectoryResult.load(bad)


def test_a_result_for_another_mechanism_with_the_same_joint_names_is_refused(capsys, accepted):
    """fivebar_wide.urdf has the joints A0, C, B0, D too: a trajectory of the paper's
    five-bar is 0.21 m off its loop. Refused by the mechanism fingerprint."""
    wide = Mechanism.from_urdf(REPO / "models" / "fivebar_wide.urdf")
    assert wide.joint_names == load_fivebar().joint_names
    with pytest.raises(ResultFileError, match="another mechanism"):
        TrajectoryResult.load(accepted).check_mechanism(wide)
    code, _, err = run(capsys, "robustness", accepted, "--urdf", REPO / "models" /
                       "fivebar_wide.urdf")
    assert code == 2
    one_line(err, "another mechanism")
    # another gravity: named, with the option that gives the recorded one (the audit: the
    # message had said only "computed for <the same file>")
    other_gravity = Mechanism.from_urdf(REPO / "models" / "fivebar.urdf", gravity=(0, 0, -9.81))
    with pytest.raises(ResultFileError, match=r"computed with gravity \(0.0, -9.81, 0.0\) "
                       r"m/s\^2, and this 'fivebar' has \(0.0, 0.0, -9.81\) m/s\^2 \(on the "
                       r"command line: --gravity 0.0 -9.81 0.0\)$"):
        TrajectoryResult.load(accepted).check_mechanism(other_gravity)
    # another model AND another gravity: the model is named first, the gravity beside it
    wide_gravity = Mechanism.from_urdf(REPO / "models" / "fivebar_wide.urdf",
                                       gravity=(0, 0, -9.81))
    with pytest.raises(ResultFileError, match=r"another mechanism than 'fivebar_wide' .*; and "
                                              r"with gravity \(0.0, -9.81, 0.0\)"):
        TrajectoryResult.load(accepted).check_mechanism(wide_gravity)
    # no gravity recorded (a migrated format-1 result): gravity stays among the causes
    old = TrajectoryResult.load(accepted)
    old.summary = {k: v for k, v in old.summary.items() if k != "gravity"}
    with pytest.raises(ResultFileError, match="actuators or gravity differ"):
        old.check_mechanism(other_gravity)


def test_the_gravity_a_mismatch_suggests_is_the_recorded_one_exactly(tmp_path):
    """The audit: a result solved with --gravity 0 -9.8123456789 0 suggested
    --gravity 0 -9.81235 0 (6 digits), which was refused again. The numbers are exact now."""
    from conftest import example1_problem

    from fivebar_pin.ocp.transcription import TranscriptionSettings
    from fivebar_pin.planner import plan_switch

    g = (0.0, -9.8123456789, 0.0)
    mech = Mechanism.from_urdf(REPO / "models" / "fivebar.urdf", gravity=g)
    result = plan_switch(example1_problem(mech), TranscriptionSettings(N=5), quiet=True)
    with pytest.raises(ResultFileError) as exc:
        result.check_mechanism(load_fivebar())
    suggested = str(exc.value).split("--gravity ")[1].rstrip(")").split()
    again = Mechanism.from_urdf(REPO / "models" / "fivebar.urdf",
                                gravity=tuple(float(x) for x in suggested))
    result.check_mechanism(again)  # the suggestion is accepted


@pytest.mark.parametrize("change, message", [
    (lambda r: r.arrays["q"].__setitem__((3, 1), np.nan), "q has NaN or inf"),
    (lambda r: r.arrays.__setitem__("t", r.arrays["t"][::-1].copy()), "not strictly increasing"),
    (lambda r: r.arrays.__setitem__("tau", r.arrays["tau"][:, :1].copy()), "tau has shape"),
])
def test_malformed_arrays_are_refused_even_with_a_valid_digest(accepted, tmp_path, capsys,
                                                               change, message):
    """NaN rows, reversed time, wrong torque columns used to go through robustness with
    exit 0. Re-saved with a valid digest, they are still refused on load."""
    result = TrajectoryResult.load(accepted)
    result.arrays = {k: np.array(v) for k, v in result.arrays.items()}
    change(result)
    bad = result.save(tmp_path / "bad")
    with pytest.raises(ResultFileError, match=message):
        TrajectoryResult.load(bad)
    code, _, err = run(capsys, "robustness", bad)
    assert code == 2
    one_line(err, str(bad), message)


def test_random_bytes_named_npz(capsys, tmp_path):
    """Used to suggest an unsafe allow_pickle load."""
    rng = np.random.default_rng(9)
    bad = tmp_path / "random.npz"
    bad.write_bytes(rng.bytes(4096))
    code, _, err = run(capsys, "play", bad, "--no-browser", "--no-wait")
    assert code == 2
    line = one_line(err, str(bad), "not a fivebar_pin result file")
    assert "pickle" not in line


def test_a_pickled_array_is_never_loaded(accepted, tmp_path):
    def add_object(entries):
        entries["evil"] = np.array([{"x": 1}], dtype=object)

    with np.load(accepted, allow_pickle=False) as data:
        entries = {k: np.array(data[k]) for k in data.files}
    add_object(entries)
    buffer = io.BytesIO()
    np.savez(buffer, **entries)  # object arrays are pickled inside the archive
    bad = tmp_path / "pickled.npz"
    bad.write_bytes(buffer.getvalue())
    with pytest.raises(ResultFileError, match="never loaded") as info:
        TrajectoryResult.load(bad)
    assert "allow_pickle" not in str(info.value)
    assert zipfile.is_zipfile(bad)


def test_rejected_results_are_marked(capsys, tmp_path, accepted):
    result = TrajectoryResult.load(accepted)
    rejected = TrajectoryResult(result.arrays, dict(result.summary, solved=False,
                                                    status="Maximum_Iterations_Exceeded"))
    path = rejected.save(tmp_path / "rejected")
    html = tmp_path / "rejected.html"
    code, out, err = run(capsys, "play", path, "--html", html)
    assert code == 0
    assert "REJECTED" in err and "Maximum_Iterations_Exceeded" in err
    page = html.read_text()
    assert "fivebar-pin-banner" in page and "REJECTED: IPOPT: Maximum_Iterations_Exceeded" in page
    code, out, err = run(capsys, "robustness", path, "--kd", "0.05", "--ki", "0.01")
    assert code == 0 and out.startswith("result      REJECTED (IPOPT: Maximum_Iterations")
    from fivebar_pin.viz.plots import _title

    assert _title(TrajectoryResult.load(path)).endswith("[REJECTED]")


# ---------------------------------------------------------------------- validated up front
@pytest.mark.parametrize("argv, fragments", [
    (["switch", "--urdf", "models/fourbar.urdf", "--to-actuated", "0.1", "0.2"],
     ["--to-actuated needs 1 values", "got 2"]),
    (["switch", "--to-actuated", "0.1"], ["--to-actuated needs 2 values", "A0, B0", "got 1"]),
    (["switch", "--example", "1", "--max-iter", "-1"], ["--max-iter", "must be >= 0"]),
    (["switch", "--example", "1", "--N", "0"], ["--N", "must be >= 1"]),
    (["switch", "--example", "1", "--Nc", "40"], ["--Nc", "within 1..10"]),
    (["switch", "--example", "1", "--T", "nan"], ["--T", "must be finite"]),
    (["switch", "--example", "1", "--T", "-1"], ["--T", "must be > 0"]),
    (["switch", "--example", "1", "--torque-bound", "0"], ["--torque-bound", "must be > 0"]),
    (["switch", "--example", "1", "--name", "a/b"], ["--name", "without directories"]),
    (["robustness", "x.npz", "--kp", "nan"], ["--kp", "must be finite"]),
    (["robustness", "x.npz", "--ki", "-0.1"], ["--ki", "must be >= 0"]),
    (["play", "x.npz", "--port", "99999"], ["--port", "within 1..65535"]),
    (["switch", "--example", "1", "--output-mode", "2", "1"], ["--output-mode", "invalid choice"]),
])
def test_bad_arguments_exit_2_in_one_line(capsys, tmp_path, argv, fragments):
    code, _, err = run(capsys, *argv, *(["--out", tmp_path] if argv[0] == "switch" else []))
    assert code == 2
    one_line(err, *fragments)
    assert not any(tmp_path.iterdir())


def test_unknown_guess_name_is_refused(mech):
    q_f = example_configurations(mech)["example1_q_F"].q
    problem = SwitchProblem(mech, np.zeros(8), np.r_[q_f, np.zeros(4)], horizon=1.5)
    with pytest.raises(ProblemError, match="'lineer' is not one of auto, linear"):
        plan_switch(problem, TranscriptionSettings(N=5), guess="lineer", quiet=True)


def test_an_nlp_that_will_not_fit_is_refused_before_it_is_built(capsys, tmp_path):
    """--N 100000 used to build for 120 s and 5.3 GB."""
    t0 = time.perf_counter()
    code, _, err = run(capsys, "switch", "--example", 1, "--N", 100000, "--quiet",
                       "--out", tmp_path)
    elapsed = time.perf_counter() - t0
    assert code == 2
    one_line(err, "N = 100000 elements", "use N <=")
    assert elapsed < 10.0, elapsed
    assert not list(tmp_path.iterdir())


def test_a_long_horizon_ends_at_the_time_limit(capsys, tmp_path):
    """--T 1e6 used to run 5 minutes silently; the time limit ends it, said so, exit 1."""
    t0 = time.perf_counter()
    code, out, _ = run(capsys, "switch", "--example", 1, "--T", "1e6", "--N", N_SMALL,
                       "--time-limit", 3, "--quiet", "--out", tmp_path)
    elapsed = time.perf_counter() - t0
    assert code == 1
    assert "Maximum_WallTime_Exceeded" in out and "time limit of 3 s was reached" in out
    assert elapsed < 15.0, elapsed  # guess + up to 3 s of IPOPT + verification


@pytest.mark.parametrize("kind", ["directory", "unreadable", "missing"])
def test_bad_model_paths(capsys, tmp_path, kind):
    path = tmp_path / "model.urdf"
    if kind == "directory":
        path.mkdir()
    elif kind == "unreadable":
        path.write_text("<robot/>")
        path.chmod(0)
        if os.access(path, os.R_OK):  # root reads anything: use a path that cannot be read
            path = Path("/proc/self/mem")
    code, _, err = run(capsys, "statics", "--urdf", path)
    assert code == 2
    one_line(err, str(path), {"directory": "is a directory", "unreadable": "",
                              "missing": "no such file"}[kind])


def test_out_is_a_file_or_not_writable_before_the_solve(capsys, tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    t0 = time.perf_counter()
    code, _, err = run(capsys, "switch", "--example", 1, "--out", afile)
    assert code == 2 and time.perf_counter() - t0 < 5.0  # no solve first
    one_line(err, "--out", "not a directory")
    code, _, err = run(capsys, "switch", "--example", 1, "--out", "/proc/fivebar_pin_out")
    assert code == 2
    one_line(err, "--out", "cannot write there")


def test_a_broken_pipe_exits_141_without_a_traceback():
    """The reader is gone before the command writes (``| true`` exits at once)."""
    proc = subprocess.run(["bash", "-c", f"set -o pipefail; '{CONSOLE_SCRIPT}' statics --json"
                           " | true"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 141, proc.stderr
    assert proc.stderr == ""


def test_internal_errors_are_one_line(capsys, monkeypatch):
    def bug(args):
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(cli, "cmd_statics", bug)
    monkeypatch.setattr(cli, "build_parser", _parser_with(bug))
    code = main(["statics"])
    err = capsys.readouterr().err
    assert code == 1
    one_line(err, "internal error", "ZeroDivisionError", "--debug")
    assert main(["statics", "--debug"]) == 1  # the traceback, then the same line and code
    err = capsys.readouterr().err
    assert err.startswith("Traceback") and 'raise ZeroDivisionError("float division' in err
    assert err.strip().splitlines()[-1].startswith("fivebar-pin statics: internal error")


def test_debug_keeps_the_exit_code_of_bad_input(capsys, tmp_path):
    """The audit: `statics --urdf nothere.urdf --debug` had re-raised (a traceback and exit
    1): --debug only adds the traceback; bad input is still exit 2."""
    missing = str(tmp_path / "nothere.urdf")
    assert main(["statics", "--urdf", missing]) == 2
    plain = capsys.readouterr().err.strip()
    assert main(["statics", "--urdf", missing, "--debug"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("Traceback") and err.strip().splitlines()[-1] == plain


def _parser_with(func):
    original = cli.build_parser

    def build():
        parser = original()
        parser._subparsers._group_actions[0].choices["statics"].set_defaults(func=func)
        return parser
    return build


def test_help_exits_0(capsys):
    assert main(["switch", "--help"]) == 0
    assert "--time-limit" in capsys.readouterr().out


def test_sigpipe_constant():
    assert cli.EXIT_BROKEN_PIPE == 128 + signal.SIGPIPE


def test_a_json_file_is_pointed_to_its_result_only_when_there_is_one(tmp_path, accepted):
    """The audit: `show atlas3/atlas.json` answered "give atlas3/atlas.npz", a file that does
    not exist. The .npz beside a .json is suggested only when it exists."""
    import shutil

    other = tmp_path / "atlas.json"
    other.write_text("{}")
    with pytest.raises(ResultFileError, match="there is no atlas.npz beside it, and a .json "
                                              "file is not a result"):
        TrajectoryResult.load(other)
    shutil.copy(accepted, tmp_path / "run.npz")
    (tmp_path / "run.json").write_text("{}")
    with pytest.raises(ResultFileError, match=f"give {tmp_path / 'run.npz'}"):
        TrajectoryResult.load(tmp_path / "run.json")

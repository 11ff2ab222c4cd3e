"""What a command leaves behind when it is refused, interrupted or fails half-way: a result
is never overwritten by an export, figures land whole, an interrupt says what was written,
and numbers too large to mean anything are bad input (an audit of the CLI found each of
these; the tests fail on the code before the fix)."""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fivebar_pin import _entry, cli
from fivebar_pin import result as result_module
from fivebar_pin.errors import Interrupted
from fivebar_pin.examples import load_fivebar
from fivebar_pin.ocp.transcription import TranscriptionSettings
from fivebar_pin.planner import plan_switch
from fivebar_pin.result import TrajectoryResult
from test_cli import assert_one_line_error, run
from conftest import default_sigint, example1_problem


@pytest.fixture(scope="module")
def solved():
    """Example 1 on N = 20 (about a second)."""
    mech = load_fivebar()
    problem = example1_problem(mech)
    result = plan_switch(problem, TranscriptionSettings(N=20, Nc=4), quiet=True)
    assert result.accepted
    return mech, result


@pytest.fixture
def saved(solved, tmp_path) -> Path:
    return solved[1].save(tmp_path / "example1")


# ---------------------------------------------------------------------- play --html
def test_play_html_never_writes_over_a_result(capsys, saved, tmp_path):
    before = saved.read_bytes()
    for target, says in ((saved, ".npz is the suffix of result files"),
                         (tmp_path / "other.npz", ".npz is the suffix of result files")):
        code, _, err = run(capsys, "play", saved, "--html", target, "--force")
        assert code == 2
        assert_one_line_error(code, err, f"--html {target}", says, command="play")
    disguised = tmp_path / "disguised.html"
    disguised.write_bytes(before)
    code, _, err = run(capsys, "play", saved, "--html", disguised, "--force")
    assert_one_line_error(code, err, "is a result file", command="play")
    assert saved.read_bytes() == before and disguised.read_bytes() == before
    assert not (tmp_path / "other.npz").exists()


def test_play_html_replaces_a_page_only_with_force(capsys, saved, tmp_path):
    page = tmp_path / "page.html"
    page.write_text("mine")
    code, _, err = run(capsys, "play", saved, "--html", page)
    assert_one_line_error(code, err, "exists; pass --force", command="play")
    assert page.read_text() == "mine"
    code, out, _ = run(capsys, "play", saved, "--html", page, "--force")
    assert code == 0 and "wrote" in out and "<!DOCTYPE html>" in page.read_text()


def test_play_html_creates_its_directory(capsys, saved, tmp_path):
    page = tmp_path / "new" / "dir" / "page.html"
    code, out, _ = run(capsys, "play", saved, "--html", page)
    assert code == 0 and page.stat().st_size > 1000


# ---------------------------------------------------------------------- plot
def test_a_failing_plot_leaves_whole_files_and_names_them(solved, tmp_path, monkeypatch):
    """The third file fails (a full disk): the two before it are whole and reported, no
    partial or temporary file is left, an older figure under the failing name is untouched."""
    from matplotlib.figure import Figure

    from fivebar_pin.viz.plots import plot_result

    mech, result = solved
    stem = "ex"
    first = plot_result(mech, result, out_dir=tmp_path / "first", stem=stem)
    third_name = first[2].name
    old = tmp_path / third_name
    old.write_bytes(b"old figure")
    real = Figure.savefig
    calls = []

    def savefig(self, fname, *args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            fname.write(b"partial")
            raise OSError(28, "No space left on device")
        return real(self, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", savefig)
    landed = []
    with pytest.raises(OSError, match="No space left") as exc:
        plot_result(mech, result, out_dir=tmp_path, stem=stem, on_written=landed.append)
    assert exc.value.filename == str(tmp_path / third_name)  # the error names the file
    assert [p.name for p in landed] == [p.name for p in first[:2]]
    for p in landed:  # whole files (an SVG carries its date, so not compared byte by byte)
        data = p.read_bytes()
        assert data.endswith(b"IEND\xaeB`\x82") if p.suffix == ".png" else \
            data.rstrip().endswith(b"</svg>")
    assert old.read_bytes() == b"old figure"
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_file()) == sorted(
        [p.name for p in landed] + [third_name])


# ---------------------------------------------------------------------- interrupts
def test_an_interrupt_before_the_command_starts_is_one_line(capsys, monkeypatch):
    previous = signal.getsignal(signal.SIGTERM)  # run() installs its handler: put it back
    try:
        _interrupted_before_start(capsys, monkeypatch)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _interrupted_before_start(capsys, monkeypatch):
    for signum, code in ((signal.SIGTERM, 143), (signal.SIGINT, 130)):
        def stopped(argv=None, signum=signum):
            raise Interrupted(signum) if signum == signal.SIGTERM else KeyboardInterrupt
        monkeypatch.setattr(cli, "main", stopped)
        monkeypatch.setattr("sys.argv", ["fivebar-pin", "switch", "--example", "1"])
        assert _entry.run() == code
        err = capsys.readouterr().err
        assert err.strip().splitlines() == [
            f"fivebar-pin switch: interrupted ({signal.Signals(signum).name}) before the "
            "command started; nothing was written"]


# A command that ends with 0, then a SIGINT in the interpreter's module teardown (sent by an
# object of __main__ as it is finalized, after Python has given the signals back).
_SIGINT_IN_TEARDOWN = """
import os, signal, sys, types
from fivebar_pin import _entry

class Late:
    def __del__(self):
        os.kill(os.getpid(), signal.SIGINT)
        os.write(2, b"survived\\n")

late = Late()
sys.modules["fivebar_pin.cli"] = types.SimpleNamespace(main=lambda argv=None: 0)
sys.exit(_entry.run())
"""


def test_an_interrupt_in_the_interpreters_teardown_keeps_the_exit_code():
    """Ctrl-C just after `atlas` had printed its result killed the process (return code -2):
    the interpreter's garbage collection and module teardown (0.3-0.5 s there) run after
    Python has reset SIGINT to the system's default. The console script ignores SIGINT and
    SIGTERM for that last part: the command's exit code stands."""
    proc = subprocess.run([sys.executable, "-c", _SIGINT_IN_TEARDOWN], capture_output=True,
                          text=True, timeout=120, preexec_fn=default_sigint)
    assert (proc.returncode, proc.stderr) == (0, "survived\n")


def test_an_interrupt_after_the_save_placed_the_file_names_it(solved, tmp_path, monkeypatch):
    """A signal during the directory fsync that follows the link: the file is complete; the
    interrupt carries its path, and the command line says it was written."""
    _, result = solved

    def interrupted(directory):
        raise KeyboardInterrupt
    monkeypatch.setattr(result_module, "_fsync_dir", interrupted)
    with pytest.raises(KeyboardInterrupt) as exc:
        result.save(tmp_path / "r")
    path = tmp_path / "r.npz"
    assert exc.value.written == path
    assert TrajectoryResult.load(path).accepted
    assert [p.name for p in tmp_path.iterdir()] == ["r.npz"]  # no temporary left
    note = cli._after_interrupt(argparse.Namespace(), exc.value)
    assert note == f"the result {path} had been written, complete, before the interrupt"
    with pytest.raises(KeyboardInterrupt) as exc:
        result.save(tmp_path / "r", force=True)
    assert exc.value.written == path


def test_an_interrupted_run_with_a_store_says_the_store_keeps_its_records():
    note = cli._after_interrupt(argparse.Namespace(store="cells"), KeyboardInterrupt())
    assert "kept in --store cells" in note and "resumes" in note
    assert cli._after_interrupt(argparse.Namespace(), KeyboardInterrupt()) == \
        "nothing was written"


# ---------------------------------------------------------------------- bad input
@pytest.mark.parametrize("argv,fragment", [
    (("statics", "--gravity", "1e308", "0", "0", "--json"), "must be within +-1e+09"),
    (("switch", "--example", "1", "--T", "1e300"), "must be within +-1e+09"),
    (("robustness", "x.npz", "--kp", "1e160"), "must be within +-1e+09"),
])
def test_numbers_too_large_to_mean_anything_are_bad_input(capsys, tmp_path, argv, fragment):
    code, out, err = run(capsys, *argv, *(("--out", tmp_path) if argv[0] == "switch" else ()))
    assert code == 2 and out == ""
    assert fragment in err and "Traceback" not in err


def test_t_bounds_without_a_free_horizon_is_bad_input(capsys, tmp_path):
    code, _, err = run(capsys, "switch", "--example", "1", "--T-bounds", "0.5", "2",
                       "--out", tmp_path)
    assert_one_line_error(code, err, "--T-bounds", "keeps T fixed", command="switch")
    assert not any(tmp_path.iterdir())


def test_compare_exits_1_when_no_method_is_accepted(capsys):
    code, out, err = run(capsys, "compare", "--example", "1", "--N", "10", "--max-iter", "1",
                         "--methods", "projection", "plain", "--quiet")
    assert code == 1
    assert "none of the 2 methods gave an accepted result" in err
    assert "projection" in out and "plain" in out


def test_json_output_is_strict_json(capsys):
    import json

    cli._print_json({"a": float("nan"), "b": [1.0, float("inf")], "c": {"d": -float("inf")}})
    out = capsys.readouterr().out
    assert json.loads(out, parse_constant=lambda c: pytest.fail(f"{c} in the output")) == \
        {"a": None, "b": [1.0, None], "c": {"d": None}}


def test_a_name_too_long_to_save_is_refused_before_the_solve(capsys, tmp_path):
    code, _, err = run(capsys, "switch", "--example", "1", "--name", "n" * 250,
                       "--out", tmp_path)
    assert_one_line_error(code, err, "--name", "254 bytes", command="switch")
    assert not any(tmp_path.iterdir())


def test_compare_with_every_method_refused_is_bad_input(capsys):
    # 10 iterations of N = 10 take at least 0.018 s (budget.py's lower bound): 0.005 s is
    # refused before any solve, for every method
    code, out, err = run(capsys, "compare", "--example", "1", "--N", "10", "--time-limit",
                         "0.005", "--methods", "projection", "plain", "--quiet")
    assert_one_line_error(code, err, "time", command="compare")
    assert code == 2 and out == ""


def _resigned(path: Path, out: Path, **changes) -> Path:
    """``path`` with summary fields changed and the digest recomputed (a self-consistent
    file that only the content checks can refuse)."""
    import json

    from fivebar_pin.result import ARRAY_KEYS, DIGEST_KEY, SUMMARY_KEY, content_digest

    with np.load(path) as npz:
        members = {k: np.array(npz[k]) for k in npz.files}
    summary = json.loads(members.pop(SUMMARY_KEY).tobytes())
    summary.update(changes)
    text = json.dumps(summary).encode()
    members.pop(DIGEST_KEY)
    arrays = {k: v for k, v in members.items()}
    assert set(ARRAY_KEYS) <= set(arrays)
    np.savez(out, **arrays, **{SUMMARY_KEY: np.frombuffer(text, np.uint8),
                               DIGEST_KEY: np.array(content_digest(arrays, text))})
    return out


@pytest.mark.parametrize("field,value", [
    ("extra_rejections", 5), ("extra_rejections", [1]), ("limits", {"use": 5}),
    ("limits", "x"), ("gravity", 5), ("gravity", {"text": 1, "reason": "r"}),
    ("warnings", [3])])
def test_a_summary_field_of_the_wrong_shape_is_a_bad_result_file(capsys, saved, tmp_path,
                                                                   field, value):
    bad = _resigned(saved, tmp_path / "bad.npz", **{field: value})
    for argv in (("show", bad), ("show", bad, "--json"), ("play", bad, "--html",
                                                            tmp_path / "p.html")):
        code, out, err = run(capsys, *argv)
        assert_one_line_error(code, err, str(bad), f"the summary's {field!r}")
        assert code == 2 and out == ""

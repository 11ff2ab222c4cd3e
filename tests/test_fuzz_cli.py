"""Property-based fuzzing of the ``fivebar-pin`` command line, in-process through
``fivebar_pin.cli.main`` (captured with capfd, so C-level output counts too).

For every command, hypothesis draws a list of options taken from the real parser
(``build_parser()``: the option list cannot go stale) with values that are random text,
awkward numbers (nan, inf, -0, huge, negative, hex, unicode digits), empty strings, paths to
missing files, directories, a binary file, corrupt and valid results, and valid-looking
values. The contract of cli.py's module docstring must hold for every draw:

* ``main`` returns (never raises), with an exit code in {0, 1, 2};
* no traceback and no "internal error" (the message of a bug) on stderr;
* exit 2 (bad input): exactly one stderr line, starting with ``fivebar-pin``, and no file
  written;
* nothing partial is left behind: ``switch`` leaves only ``.npz`` files, each of which loads
  with ``TrajectoryResult.load``; ``plot`` only its figures; ``play --html`` only its page;
  nowhere a hidden temporary.

No draw can start a long solve: ``switch`` always ends with ``--max-iter 0|1 --N 1..3
--time-limit 5|0.05 --quiet`` (argparse keeps the last value), ``play`` with
``--no-browser --no-wait``. Every example runs in a fresh sandbox directory (the current
directory during the call, so relative paths in random text land there too).

Known contract violations found by this fuzzing have their own strict-xfail regression tests
at the end of the file; a draw that reaches one of them is discarded (``KNOWN_BUGS``), and
the text strategy leaves out line breaks (``_TEXT``), so that the fuzzing keeps looking for new
ones. ``FIVEBAR_FUZZ_SCALE=10`` multiplies the number of examples (a longer exploration).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, reject, settings
from hypothesis import strategies as st

from fivebar_pin.cli import build_parser, main
from fivebar_pin.examples import example_configurations, load_fivebar
from fivebar_pin.ocp.problem import SwitchProblem
from fivebar_pin.ocp.transcription import TranscriptionSettings
from fivebar_pin.planner import plan_switch
from fivebar_pin.result import TrajectoryResult

from conftest import FIVEBAR_URDF, REPO, URDFPLUS_DIR

FUZZ = dict(deadline=None, database=None, print_blob=True,
            suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
SCALE = float(os.environ.get("FIVEBAR_FUZZ_SCALE", "1"))  # > 1 to explore longer


def _n(examples: int) -> int:
    return max(1, int(examples * SCALE))


# --debug adds tracebacks (the fuzz asserts there are none); --help exits 0; --workers and
# --scheduler would start Dask clusters (up to 512 processes), should a draw ever reach the
# multi-start path (--starts is forced to 1)
NOT_FOR_FUZZING = {"-h", "--help", "--debug", "--workers", "--scheduler"}
FUZZED_COMMANDS = {"statics", "switch", "show", "play", "plot", "robustness"}
NOT_FUZZED = {  # command -> why not (a new command fails test_every_command_is_fuzzed_or_excused)
    "atlas": "a Dask cluster and a grid of switch solves per call",
    "compare": "a solve per transcription: ~4 s of CPU per call even on N = 2",
}
EXAMPLE_TIME_LIMIT_S = 60.0  # a draw that runs longer fails (something reached a long solve)


# ---------------------------------------------------------------------- the real parser
def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


SUBPARSERS = _subparsers()


def _options(command: str) -> list[argparse.Action]:
    return [a for a in SUBPARSERS[command]._actions
            if a.option_strings and not set(a.option_strings) & NOT_FOR_FUZZING]


def _positionals(command: str) -> list[argparse.Action]:
    return [a for a in SUBPARSERS[command]._actions if not a.option_strings]


def test_every_command_is_fuzzed_or_excused():
    assert FUZZED_COMMANDS <= set(SUBPARSERS)
    assert set(SUBPARSERS) - FUZZED_COMMANDS <= set(NOT_FUZZED), \
        "a new command: fuzz it here (with bounds that keep it fast) or say in NOT_FUZZED why not"
    assert all(_options(c) for c in FUZZED_COMMANDS if c != "show")


# ---------------------------------------------------------------------- the files to point at
@pytest.fixture(scope="module")
def pool(tmp_path_factory) -> Path:
    """Files every example gets a fresh copy of: an accepted and a rejected result, a
    truncated one, a binary file, an empty .npz, a text file and a directory."""
    root = tmp_path_factory.mktemp("fuzz_cli_pool")
    mech = load_fivebar()
    q_f = example_configurations(mech)["example1_q_F"].q
    problem = SwitchProblem(mech, np.zeros(8), np.r_[q_f, np.zeros(4)], horizon=1.5)
    result = plan_switch(problem, TranscriptionSettings(N=20, Nc=4), quiet=True)
    assert result.accepted
    result.save(root / "result")
    code = main(["switch", "--example", "2", "--N", "4", "--max-iter", "0", "--quiet",
                 "--out", str(root), "--name", "rejected"])
    assert code == 1
    assert not TrajectoryResult.load(root / "rejected.npz").accepted
    data = (root / "result.npz").read_bytes()
    (root / "truncated.npz").write_bytes(data[: len(data) // 2])
    (root / "binary.bin").write_bytes(bytes(range(256)) * 4)
    (root / "empty.npz").write_bytes(b"")
    (root / "notes.json").write_text('{"format_version": 2}\n')
    (root / "adir").mkdir()
    return root


@pytest.fixture
def sandbox(pool, tmp_path_factory):
    """sandbox() -> a fresh directory with a copy of the pool, made the current directory;
    the previous one is restored after the test."""
    old = os.getcwd()

    def make() -> Path:
        box = tmp_path_factory.mktemp("box")
        shutil.copytree(pool, box, dirs_exist_ok=True)
        os.chdir(box)
        return box

    yield make
    os.chdir(old)


def _files(root: Path) -> set[Path]:
    return {p for p in root.rglob("*") if not p.is_dir()}


# ---------------------------------------------------------------------- value strategies
# Random text: no "/" (an absolute or parent path could reach outside the sandbox; paths come
# from the pool) and no line breaks (they reach the one error line unescaped: see the
# regression test test_error_line_with_a_newline_in_an_argument below).
_LINE_BREAKS = "\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029"
_TEXT = st.text(st.characters(codec="utf-8", exclude_characters="/" + _LINE_BREAKS),
                max_size=12).filter(lambda text: text != "..")
_SURROGATES = st.sampled_from(["\udcff", "caf\udce9", "\udc80x"])  # undecodable argv bytes
_NUMBERS = st.one_of(
    st.sampled_from(["nan", "NaN", "inf", "-inf", "+Infinity", "-0", "0", "-0.0", "1e308",
                     "1e309", "-1e309", "1e-320", "-1", "-1e300", "99999999999999999999999",
                     "0x10", "1_0", " 1 ", "\u0661", "1e", "--1", "٣.5", "0.0001"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(2 ** 70), 2 ** 70).map(str),
)
_POOL_NAMES = ["result.npz", "rejected.npz", "truncated.npz", "binary.bin", "empty.npz",
               "notes.json", "adir", "missing.npz", "missing/dir/x.npz", "."]
_MODELS = [str(FIVEBAR_URDF), str(REPO / "models" / "fivebar_wide.urdf"),
           str(REPO / "models" / "fourbar.urdf"), str(URDFPLUS_DIR / "four_bar.urdf")]
JOINTS = ["A0", "C", "B0", "D", "j1", "nope"]
FRAMES = ["link_payload", "payload_P", "link_DF", "base_link", "universe", "nope"]


def _path(box: Path):
    return st.one_of(st.sampled_from(_POOL_NAMES).map(lambda n: str(box / n)),
                     st.sampled_from(_POOL_NAMES))  # relative to the sandbox


_PAPER_Q = ["0 0 0 0", "-3.25151683 1.50737626 -0.78508539 -1.46273768",  # q_I, Example 1/2 q_F
            "0.20505293 -3.73304615 2.17133342 -1.17635466", "-3.25 1.5 -0.785 -1.46", "0 0 1 1"]
_PINOCCHIO_Q = ["0 0 0 0", "-3.25151683 2.46643144 1.50737626 -2.97011394", "0.1 0 0 0"]


def _numbers(low, high, count):
    return st.lists(st.floats(low, high, allow_nan=False).map(lambda x: f"{x:.6g}"),
                    min_size=count, max_size=count)


def _friendly(action: argparse.Action, box: Path):
    """A strategy for the values (a list of strings) a user could plausibly give."""
    split = lambda choices: st.sampled_from(choices).map(str.split)  # noqa: E731
    special = {
        "--urdf": st.sampled_from(_MODELS).map(lambda m: [m]),
        "--actuated": split(["A0 B0", "B0 A0", "A0", "C D", "j1", "A0 A0"]),
        "--gravity": split(["0 -9.81 0", "0 0 -9.81", "1 2 3", "0 0 0", "0 -1e6 0"]),
        "--actuated-q": st.one_of(_numbers(-1, 1, 2), _numbers(-1, 1, 1)),
        "--from-actuated": st.one_of(_numbers(-1, 1, 2), split(["0 0"])),
        "--to-actuated": st.one_of(_numbers(-1, 1, 2), split(["0.3 -0.2", "-3 2"])),
        "--branch": st.one_of(split(_PINOCCHIO_Q), _numbers(-3, 3, 4)),
        "--from": st.one_of(split(_PAPER_Q), _numbers(-3, 3, 4)),
        "--to": st.one_of(split(_PAPER_Q), _numbers(-3, 3, 4)),
        "--to-point": st.one_of(split(["0.0319 -0.1175", "0.03237 -0.11758", "-0.0035 0.0979",
                                       "5 5"]), _numbers(-0.2, 0.2, 2)),
        "--end-effector": st.sampled_from(FRAMES).map(lambda f: [f]),
        "--out": st.sampled_from(["out", str(box / "out"), "", str(box / "adir"),
                                  str(box / "result.npz"), "deep/er", "."]).map(lambda o: [o]),
        "--html": st.sampled_from(["page.html", str(box / "p.html"), str(box / "adir"),
                                   "missing/p.html", "result.npz", "p"]).map(lambda h: [h]),
        "--name": st.sampled_from(["trial.1", "result", "x.npz", "a b", ".hidden", "-",
                                   "é"]).map(lambda n: [n]),
        "--guess": st.sampled_from(["auto", "linear", str(box / "result.npz"),
                                    str(box / "rejected.npz"), str(box / "truncated.npz"),
                                    "missing.npz", "adir"]).map(lambda g: [g]),
        "--port": st.integers(20000, 60000).map(lambda p: [str(p)]),
        "--objective-scaling": split(["hessian", "none", "2.5", "0", "1e-3"]),
        "--N": split(["1", "2", "3"]),
        "--Nc": split(["1", "2", "4", "10", "0", "11"]),
        "--max-iter": split(["0", "1"]),
        "--time-limit": split(["5", "0.05"]),
        "--T": st.one_of(_numbers(0.05, 3, 1), split(["1e-6", "1e6"])),
        "--T-bounds": st.one_of(split(["0.5 2", "2 0.5", "1 1"]), _numbers(0.01, 5, 2)),
        "--objective": split(["joule", "smooth", "time", "joule+0.1*time", "0.5*smooth",
                              "nope", "joule+", "time*-1"]),
        "--to-pose": st.one_of(split(["0.03 -0.11 0", "0 0 0"]), _numbers(-0.2, 0.2, 3)),
        "--ignore": split(["mimic", "coupling", "transmission", "nope"]),
        "--starts": split(["1"]),
        "--lock": split(["C", "A0", "nope", "A0 B0"]),
        "--keyframe": split(["home", "nope"]),
    }
    for flag in action.option_strings:  # an alias (--model/--urdf) shares the values
        if flag in special:
            return special[flag]
    nargs = 1 if action.nargs is None else 2 if action.nargs in ("+", "*") else action.nargs
    if not isinstance(nargs, int):  # "?" or argparse.REMAINDER
        nargs = 1
    if action.choices is not None:
        return st.lists(st.sampled_from([str(c) for c in action.choices]),
                        min_size=nargs, max_size=nargs)
    kind = getattr(action.type, "__name__", "")
    if "number" in kind:
        return _numbers(0 if kind != "any number" else -4, 10, nargs)
    if kind == "integer":
        return st.lists(st.integers(0, 5).map(str), min_size=nargs, max_size=nargs)
    return st.lists(_TEXT, min_size=nargs, max_size=nargs)


def _hostile_value(box):
    return st.one_of(_TEXT, _NUMBERS, st.just(""), _path(box), _SURROGATES)


@st.composite
def _option(draw, action, box, hostility: int) -> list[str]:
    """One option with its values; hostile (random values, wrong counts) with probability
    ``hostility`` / 10."""
    flag = draw(st.sampled_from(action.option_strings))
    if action.nargs == 0:
        return [flag]
    if draw(st.integers(0, 9)) >= hostility:
        return [flag] + draw(_friendly(action, box))
    nargs = action.nargs
    if nargs is None:
        count = draw(st.sampled_from([1, 1, 1, 0, 2]))
    elif nargs in ("+", "*", "?") or not isinstance(nargs, int):
        count = draw(st.integers(0, 5))
    else:
        count = draw(st.sampled_from([nargs, nargs, nargs - 1, nargs + 1]))
    values = [draw(_hostile_value(box)) for _ in range(count)]
    if values and draw(st.booleans()):  # one odd value among plausible ones
        friendly = draw(_friendly(action, box))
        values = friendly[:-1] + values[:1] if friendly else values
    return [flag] + values


_GOALS = ["--example 1", "--example 2", "--to -3.25151683 1.50737626 -0.78508539 -1.46273768",
          "--to-actuated 0.3 -0.2", "--to-point 0.0319 -0.1175 --output-mode -1 1",
          "--to-point -0.0035 0.0979 --output-mode -1 1"]


@st.composite
def command_line(draw, command: str, box: Path) -> list[str]:
    """argv: ``command``, up to 5 options of it, its positional (usually) in a random place."""
    levels = [1, 3, 10, 10] if command == "plot" else [0, 0, 1, 3, 10]  # a plot costs ~3 s CPU
    hostility = draw(st.sampled_from(levels))
    actions = _options(command)
    tokens: list[str] = []
    if command == "switch":
        if draw(st.integers(0, 19)) < 17:  # the Case I guess search costs ~1.5 s: mostly not
            tokens += ["--guess", "linear"]  # (first: a drawn --guess comes later and wins)
        if draw(st.integers(0, 9)) < 7:
            tokens += draw(st.sampled_from(_GOALS)).split()
    for _ in range(draw(st.integers(0, 4))):
        tokens += draw(_option(draw(st.sampled_from(actions)), box, hostility))
    for _ in _positionals(command):
        if draw(st.integers(0, 9)) < hostility:
            value = draw(st.one_of(_path(box), _TEXT, _SURROGATES, st.just("")))
            if draw(st.integers(0, 4)) > 0:
                tokens.insert(draw(st.integers(0, len(tokens))), value)
        else:
            name = draw(st.sampled_from(["result.npz", "rejected.npz"]))
            tokens.insert(draw(st.integers(0, len(tokens))),
                          name if draw(st.booleans()) else str(box / name))
    if command == "switch":  # never a long solve: the last value of an option wins
        forced = {"--max-iter": draw(st.sampled_from(["0", "1"])),
                  "--N": draw(st.sampled_from(["1", "2", "3"])),
                  "--time-limit": draw(st.sampled_from(["5", "5", "0.05"])),
                  "--starts": "1", "--winding": "as-given"}  # no multi-start on Dask
        known = {a.option_strings[-1] for a in _options("switch")}
        tokens += [t for flag, value in forced.items() if flag in known for t in (flag, value)]
        tokens += ["--quiet"]
        if "--out" not in tokens:
            tokens += ["--out", str(box / "out")]
    if command == "play":  # never a browser, never waiting for Ctrl-C
        tokens += ["--no-browser", "--no-wait"]
    return [command] + tokens


# ---------------------------------------------------------------------- the contract
# Open bugs found by this fuzzing, each with its own strict-xfail regression test at the end of
# the file: (command, stderr fragment) -> that test. A draw that reaches one is discarded, so
# the fuzzing keeps looking for new ones. Remove an entry when its bug is fixed.
KNOWN_BUGS: dict = {}  # none open: the seven found so far are fixed (tests at the end)


def _known_bug(argv, code, err, printed=()) -> str | None:
    lines = err.strip().splitlines()
    for (command, fragment), test in KNOWN_BUGS.items():
        if argv[0] != command or fragment not in err:
            continue
        if fragment == "is a REJECTED result" and not (code == 2 and len(lines) == 2):
            continue  # a warning, then exit 0/1: as designed
        if fragment == "Case I arcs" and not printed:
            continue  # the error alone is fine
        return test
    return None


# Warnings Python prints on stderr by default (the CLI sets no filter): under pytest they are
# recorded instead, so they are counted here as the stderr lines they would be.
_SILENT_BY_DEFAULT = (DeprecationWarning, PendingDeprecationWarning, ImportWarning,
                      ResourceWarning)


def _last_value(argv: list[str], flag: str) -> str | None:
    idx = [i for i, a in enumerate(argv) if a == flag and i + 1 < len(argv)]
    return argv[idx[-1] + 1] if idx else None


def check_contract(argv, code, out, err, box: Path, before: set[Path], caught=()) -> None:
    assert isinstance(code, int), (argv, code)
    printed = [f"{w.category.__name__}: {w.message}" for w in caught
               if not issubclass(w.category, _SILENT_BY_DEFAULT)]
    if _known_bug(argv, code, err, printed):
        reject()
    assert code in (0, 1, 2), (argv, code, err)
    assert "Traceback" not in err, (argv, err)
    assert "internal error" not in err, (argv, err)
    lines = err.strip().splitlines()
    if code == 2:
        assert len(lines) == 1, (argv, err)
        assert lines[0].startswith("fivebar-pin"), (argv, err)
        assert not printed, (argv, "warnings on stderr besides the error line", printed, err)
    new = _files(box) - before
    for path in new:
        assert not (path.name.startswith(".") and path.name.endswith(".tmp")), \
            (argv, f"temporary left behind: {path}")
    if code == 2:
        assert not new, (argv, "bad input, yet files were written", sorted(map(str, new)), err)
    command = argv[0]
    for path in new:
        if command == "switch":
            assert path.name.endswith(".npz"), (argv, f"partial or stray file {path}")
            TrajectoryResult.load(path)  # whole and valid
        elif command == "plot":
            assert path.suffix in (".png", ".svg"), (argv, f"stray file {path}")
        elif command == "play":
            html = _last_value(argv, "--html")
            assert html is not None, (argv, f"stray file {path}")
            assert path.resolve() == (box / html).resolve(), (argv, f"stray file {path}")
        else:
            pytest.fail(f"{argv}: {command} wrote {path}")


class _TooSlow(BaseException):  # not an Exception: main() does not turn it into exit 1
    pass


@contextlib.contextmanager
def _time_limit(argv):
    def alarm(signum, frame):
        raise _TooSlow(f"{argv} ran longer than {EXAMPLE_TIME_LIMIT_S} s")

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, EXAMPLE_TIME_LIMIT_S)
    try:
        yield
    except _TooSlow as exc:
        pytest.fail(str(exc))
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def _fuzz(command: str, data, sandbox, capfd) -> None:
    box = sandbox()
    argv = data.draw(command_line(command, box), label="argv")
    before = _files(box)
    capfd.readouterr()
    with warnings.catch_warnings(record=True) as caught, _time_limit(argv):
        warnings.simplefilter("always")  # but not what Python hides by default:
        for category in _SILENT_BY_DEFAULT:
            warnings.filterwarnings("ignore", category=category)
        code = main(argv)
    out, err = capfd.readouterr()
    event(f"exit {code}")
    if code == 2:
        event("exit 2: " + err.split("error:", 1)[-1].strip()[:25])
    for w in caught:
        event(f"warning (exit {code}): {w.category.__name__}: {str(w.message)[:40]}")
    check_contract(argv, code, out, err, box, before, caught)


# Budgets (2 cores): most draws stop in argparse (~ms); a draw that reaches work costs
# statics ~0.05 s, show ~0.01 s, robustness ~0.1 s, play ~0.3 s, switch 0.3-1.5 s, plot ~3 s.
@settings(max_examples=_n(60), **FUZZ)
@given(data=st.data())
def test_fuzz_statics(data, sandbox, capfd):
    _fuzz("statics", data, sandbox, capfd)


@settings(max_examples=_n(25), **FUZZ)
@given(data=st.data())
def test_fuzz_switch(data, sandbox, capfd):
    _fuzz("switch", data, sandbox, capfd)


@settings(max_examples=_n(150), **FUZZ)
@given(data=st.data())
def test_fuzz_show(data, sandbox, capfd):
    _fuzz("show", data, sandbox, capfd)


@settings(max_examples=_n(30), **FUZZ)
@given(data=st.data())
def test_fuzz_play(data, sandbox, capfd):
    _fuzz("play", data, sandbox, capfd)


@settings(max_examples=_n(4), **FUZZ)
@given(data=st.data())
def test_fuzz_plot(data, sandbox, capfd):
    _fuzz("plot", data, sandbox, capfd)


@settings(max_examples=_n(60), **FUZZ)
@given(data=st.data())
def test_fuzz_robustness(data, sandbox, capfd):
    _fuzz("robustness", data, sandbox, capfd)


# ---------------------------------------------------------------------- bugs found (regressions)
def run(capfd, *argv):
    code = main([str(a) for a in argv])
    out, err = capfd.readouterr()
    return code, out, err


def test_statics_without_gravity(capfd):
    code, out, err = run(capfd, "statics", "--gravity", 0, 0, 0)
    assert "internal error" not in err and "Traceback" not in err, err
    assert code in (0, 2), err


def test_bad_input_with_a_rejected_result_is_one_line(pool, tmp_path, capfd):
    code, out, err = run(capfd, "play", pool / "rejected.npz", "--html", tmp_path,
                         "--no-browser", "--no-wait")
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("argv", [["show", "a\nb.npz"], ["statics", "--urdf", "x\ny.urdf"],
                                  ["show", "r.npz", "extra\narg"]])
def test_error_line_with_a_newline_in_an_argument(capfd, tmp_path, argv):
    code, out, err = run(capfd, *argv)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1, err


def test_statics_rejects_an_unknown_end_effector(capfd):
    code, out, err = run(capfd, "statics", "--end-effector", "no_such_frame")
    assert code == 2, (code, err)
    assert "no_such_frame" in err


@pytest.mark.parametrize("value", ["1e308", "1e20"])
def test_switch_to_huge_actuated_coordinates(capfd, tmp_path, value):
    code, out, err = run(capfd, "switch", "--to-actuated", value, 0, "--max-iter", 0, "--N", 2,
                         "--quiet", "--out", tmp_path)
    assert "internal error" not in err, err
    assert code == 2, err


def test_switch_to_the_start_configuration(capfd, tmp_path):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code, out, err = run(capfd, "switch", "--to", 0, 0, 0, 0, "--max-iter", 0, "--N", 2,
                             "--quiet", "--out", tmp_path)
    printed = [str(w.message) for w in caught
               if not issubclass(w.category, _SILENT_BY_DEFAULT)]
    assert code in (0, 1, 2), err
    assert not printed, printed  # Python prints these on stderr outside pytest
    if code == 2:
        assert len(err.strip().splitlines()) == 1, err
        assert "Case I arcs" not in err, err


def test_main_restores_warnings_showwarning(capfd, tmp_path):
    before = warnings.showwarning
    run(capfd, "show", tmp_path / "missing.npz")
    assert warnings.showwarning is before

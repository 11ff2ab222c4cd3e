"""The ``fivebar-pin`` command line, in-process through ``fivebar_pin.cli.main`` (with capsys),
plus one run of the installed console script in a subprocess.

Bad input must give ONE clear line on stderr and a non-zero exit code, never a traceback.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fivebar_pin.cli import main
from fivebar_pin.examples import load_fivebar
from fivebar_pin.ocp.transcription import TranscriptionSettings
from fivebar_pin.planner import plan_switch
from fivebar_pin.result import TrajectoryResult

REPO = Path(__file__).resolve().parents[1]
from conftest import URDFPLUS_DIR, example1_problem  # noqa: E402

FOUR_BAR = URDFPLUS_DIR / "four_bar.urdf"
CONSOLE_SCRIPT = Path(sys.executable).parent / "fivebar-pin"


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code, err, *fragments, command=None):
    assert code != 0
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    line = lines[0]
    assert line.startswith(f"fivebar-pin {command}: error: " if command else "fivebar-pin "), line
    for fragment in fragments:
        assert fragment in line, line
    return line


@pytest.fixture(scope="module")
def saved_result(tmp_path_factory) -> Path:
    """A solved Example 1 on a coarse mesh, saved with the library (to play / corrupt)."""
    mech = load_fivebar()
    problem = example1_problem(mech)
    result = plan_switch(problem, TranscriptionSettings(N=20, Nc=4), quiet=True)
    assert result.accepted
    return result.save(tmp_path_factory.mktemp("results") / "example1")


# ---------------------------------------------------------------------- statics
def test_statics_json(capsys):
    code, out, err = run(capsys, "statics", "--json")
    assert code == 0, err
    report = json.loads(out)
    for key in ("q_I", "example1_q_F", "example2_q_F"):
        entry = report[key]
        assert len(entry["q_paper"]) == 4
        assert len(entry["tau_Nm"]) == 2
        tau = np.array(entry["tau_Nm"])
        assert entry["joule_power_W"] == pytest.approx(float(tau @ tau), rel=1e-12)  # R/Kt^2=1
    tau_i = np.array(report["q_I"]["tau_Nm"])
    print("tau_I", tau_i, "W_IF", report["W_IF_J"])
    np.testing.assert_allclose(tau_i, [-0.47, 0.13], rtol=0, atol=0.03)  # measured -0.453, 0.135
    assert set(report["W_IF_J"]) >= {"example1", "example2"}
    assert report["W_IF_J"]["example2"] == pytest.approx(1.24, abs=0.02)  # measured 1.2353
    assert report["W_IF_J"]["example1"] == pytest.approx(0.0499, abs=2e-3)  # paper: 0.062
    np.testing.assert_allclose(report["example1_q_F"]["tau_Nm"], [0.21, 0.04], atol=0.01)


def test_statics_text(capsys):
    code, out, err = run(capsys, "statics")
    assert code == 0, err
    assert out.strip() and "Traceback" not in err


# ---------------------------------------------------------------------- switch
SWITCH_KEYS = ("status", "accepted", "iterations", "time_build_s", "time_solve_s",
               "joule_energy_J", "guess_joule_energy_J", "W_IF_J", "rms_torque_Nm", "r_p_m",
               "r_v_mps", "e_W", "max_projection_jump", "result_file")


def test_switch_kkt_refinement(capsys, tmp_path):
    """--kkt-refinement turns IPOPT's fast step off (recorded in the solver options) and
    reaches the default's optimum (1e-9 relative)."""
    runs = {}
    for flag in ((), ("--kkt-refinement",)):
        code, out, err = run(capsys, "switch", "--example", 1, "--N", 20, "--json", "--out",
                             tmp_path / str(len(flag)), "--quiet", *flag)
        assert code == 0, err
        runs[flag] = json.loads(out)
    default, refined = runs[()], runs[("--kkt-refinement",)]
    assert default["solver_options"]["fast_step"] is True
    assert refined["solver_options"]["fast_step"] is False
    assert refined["joule_energy_J"] == pytest.approx(default["joule_energy_J"], rel=1e-9)


def test_switch_example1_json(capsys, tmp_path):
    code, out, err = run(capsys, "switch", "--example", 1, "--N", 20, "--json", "--out", tmp_path,
                         "--quiet")
    assert code == 0, err
    assert err == ""  # --quiet: no progress
    summary = json.loads(out)
    for key in SWITCH_KEYS:
        assert key in summary, key
    print({k: summary[k] for k in SWITCH_KEYS})
    assert summary["accepted"] is True and summary["status"] == "Solve_Succeeded"
    assert summary["iterations"] > 0 and summary["time_solve_s"] > 0
    assert summary["time_build_s"] > 0
    assert len(summary["rms_torque_Nm"]) == 2
    assert summary["joule_energy_J"] < summary["guess_joule_energy_J"]
    assert summary["r_p_m"] <= 1e-9 and summary["r_v_mps"] <= 1e-9 and summary["e_W"] <= 1e-4
    path = Path(summary["result_file"])
    assert path == tmp_path / "example1.npz"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["example1.npz"]  # one file
    saved = TrajectoryResult.load(path).summary
    assert saved["joule_energy_J"] == summary["joule_energy_J"]
    assert saved["accepted"] is True


def test_switch_failed_solve_exits_1_and_says_not_accepted(capsys, tmp_path):
    code, out, err = run(capsys, "switch", "--example", 1, "--N", 20, "--max-iter", 2, "--quiet",
                         "--out", tmp_path)
    assert "Traceback" not in err
    assert code == 1, err
    assert "accepted    False" in out
    assert "Maximum_Iterations_Exceeded" in out
    assert (tmp_path / "example1.npz").exists()  # the failed iterate is still saved


def test_switch_failed_solve_without_continuation_path(capsys, tmp_path):
    """The part of the contract that holds today, checked through the CLI's formatter:
    a solve that does not converge on a mesh with no continuation (N < 10) is reported as not
    accepted with exit 1. N = 8 is the smallest mesh on which the Case I guess assembles."""
    code, out, err = run(capsys, "switch", "--example", 1, "--N", 8, "--max-iter", 2, "--quiet",
                         "--out", tmp_path)
    assert "Traceback" not in err
    assert code == 1, err
    assert "accepted    False" in out and "Maximum_Iterations_Exceeded" in out
    assert (tmp_path / "example1.npz").exists()


# ---------------------------------------------------------------------- bad input
def test_urdf_not_xml(capsys, tmp_path):
    bad = tmp_path / "notes.urdf"
    bad.write_text("this is not XML <robot\n")
    code, _, err = run(capsys, "statics", "--urdf", bad)
    assert code == 2
    assert_one_line_error(code, err, str(bad), "XML", command="statics")


def test_urdf_with_a_closing_joint(capsys, tmp_path):
    text = (REPO / "models" / "fivebar.urdf").read_text()
    closing = ('<joint name="F" type="revolute"><parent link="link_CFP"/><child link="link_DF"/>'
               '<origin xyz="-0.0072 -0.0489 0"/><axis xyz="0 0 1"/></joint>\n'
               '  <loop_constraint name="loop_F">')
    assert '<loop_constraint name="loop_F">' in text
    bad = tmp_path / "closing.urdf"
    bad.write_text(text.replace('<loop_constraint name="loop_F">', closing))
    code, _, err = run(capsys, "switch", "--urdf", bad, "--example", 1, "--out", tmp_path)
    assert code == 2
    assert_one_line_error(code, err, str(bad), 'joint name="F"', "already has a parent",
                          "loop_constraint", command="switch")


def test_switch_unreachable_point(capsys, tmp_path):
    code, _, err = run(capsys, "switch", "--to-point", 5, 5, "--output-mode", 1, 1, "--quiet",
                       "--out", tmp_path)
    assert code == 2
    assert_one_line_error(code, err, "unreachable", command="switch")


def test_switch_goal_far_off_the_manifold(capsys, tmp_path):
    code, _, err = run(capsys, "switch", "--to", 0, 0, 1, 1, "--quiet", "--out", tmp_path)
    assert code == 2
    assert_one_line_error(code, err, "manifold", command="switch")
    assert not list(tmp_path.iterdir())  # nothing solved, nothing saved


def test_switch_goal_far_off_the_manifold_says_how_far(capsys, tmp_path):
    code, _, err = run(capsys, "switch", "--to", 0, 0, 1, 1, "--quiet", "--out", tmp_path)
    assert_one_line_error(code, err, "rad from the closure manifold",
                          "not an assembled configuration", command="switch")


def test_switch_nan_goal(capsys, tmp_path):
    code, _, err = run(capsys, "switch", "--to", "nan", 0, 0, 0, "--quiet", "--out", tmp_path)
    assert code == 2
    assert_one_line_error(code, err, "must be finite", "--to", command="switch")


def test_play_missing_result(capsys, tmp_path):
    missing = tmp_path / "nothing.npz"
    code, _, err = run(capsys, "play", missing, "--no-browser", "--no-wait")
    assert code == 2
    assert_one_line_error(code, err, str(missing), "no such result file", command="play")


def test_play_corrupt_result(capsys, tmp_path, saved_result):
    bad = tmp_path / "corrupt.npz"
    data = saved_result.read_bytes()
    bad.write_bytes(data[: len(data) // 2])
    code, _, err = run(capsys, "play", bad, "--no-browser", "--no-wait")
    assert code == 2
    assert_one_line_error(code, err, str(bad), "not a readable result file", command="play")


def test_play_result_of_another_mechanism(capsys, saved_result):
    if not FOUR_BAR.exists():
        pytest.skip(f"{FOUR_BAR} not found")
    code, _, err = run(capsys, "play", saved_result, "--urdf", FOUR_BAR, "--actuated", "joint1",
                       "--no-browser", "--no-wait")
    assert code == 2
    assert_one_line_error(code, err, "'fivebar'", "four_bar", "not", command="play")


# ---------------------------------------------------------------------- the installed script
def test_console_script_bad_urdf_in_a_subprocess(tmp_path):
    """The installed entry point maps the error to exit 2 and one stderr line."""
    assert CONSOLE_SCRIPT.exists(), CONSOLE_SCRIPT
    bad = tmp_path / "binary.urdf"
    bad.write_bytes(b"\x00\x01garbage")
    proc = subprocess.run([str(CONSOLE_SCRIPT), "statics", "--urdf", str(bad)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    assert_one_line_error(proc.returncode, proc.stderr, str(bad), command="statics")


@pytest.mark.parametrize("value", ["-3", "nan", "auto"])
def test_switch_bad_objective_scaling(capsys, tmp_path, value):
    code = main(["switch", "--example", "1", "--objective-scaling", value, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2
    assert_one_line_error(code, err, f"--objective-scaling: hessian, none or a positive number, "
                          f"got '{value}'", command="switch")
    assert not list(tmp_path.iterdir())


# ---------------------------------------------------------------------- --example dual-panda
def test_example_dual_panda_with_the_fivebar_urdf_names_both(capsys, tmp_path):
    for command in ("switch", "compare"):
        extra = ["--out", tmp_path] if command == "switch" else []
        code, _, err = run(capsys, command, "--example", "dual-panda", "--urdf",
                           REPO / "models" / "fivebar.urdf", *extra)
        assert code == 2
        assert_one_line_error(code, err, "--example dual-panda", "dual_panda.urdf",
                              "fivebar.urdf", "another mechanism", command=command)


def test_unknown_example_lists_the_choices(capsys, tmp_path):
    code, _, err = run(capsys, "switch", "--example", "panda", "--out", tmp_path)
    assert code == 2
    assert_one_line_error(code, err, "'panda'", "1, 2, dual-panda", command="switch")


def test_example_dual_panda_has_its_own_goal(capsys, tmp_path):
    code, _, err = run(capsys, "switch", "--example", "dual-panda", "--to", *([0.0] * 14),
                       "--out", tmp_path)
    assert_one_line_error(code, err, "own start and goal", "--to", command="switch")
    code, _, err = run(capsys, "compare", "--example", "dual-panda", "--from", *([0.0] * 14))
    assert_one_line_error(code, err, "own start and goal", "--from", command="compare")


def test_example_dual_panda_settings_reach_the_planner(capsys, tmp_path, monkeypatch):
    """Without --urdf/--gravity/--N/--Nc/--T/--guess the example's own (models/dual_panda.urdf,
    0 0 -9.81, 20, 3, 3 s, linear) reach plan_with_starts, with its start and goal (1e-12 rad
    from the files: they are closed to 1e-12); a given --N wins. The solve itself is
    tests/test_dual_panda.py's (slow)."""
    import fivebar_pin.batch.multistart as ms
    from fivebar_pin.errors import ProblemError

    seen = {}

    def fake(problem, settings, guess, *args, **kw):
        seen.update(problem=problem, settings=settings, guess=guess)
        raise ProblemError("stopped by the test")

    monkeypatch.setattr(ms, "plan_with_starts", fake)
    code, _, err = run(capsys, "switch", "--example", "dual-panda", "--out", tmp_path, "--quiet")
    assert code == 2 and "stopped by the test" in err
    p, s = seen["problem"], seen["settings"]
    assert (s.N, s.Nc, p.horizon, seen["guess"]) == (20, 3, 3.0, "linear")
    assert p.mechanism.name == "dual_panda"
    np.testing.assert_array_equal(p.mechanism.gravity, [0.0, 0.0, -9.81])
    for x, name in ((p.x_start, "start"), (p.x_goal, "goal")):
        q = np.loadtxt(REPO / "models" / f"dual_panda_{name}.txt")
        np.testing.assert_allclose(x, np.r_[q, np.zeros(14)], rtol=0, atol=1e-12)
    assert p.labels["example"] == "dual-panda"
    run(capsys, "switch", "--example", "dual-panda", "--N", "4", "--out", tmp_path, "--quiet")
    assert seen["settings"].N == 4 and seen["settings"].Nc == 3


def test_compare_example_dual_panda_defaults(capsys, monkeypatch):
    """compare --example dual-panda hands compare() the example's mesh and guess and a
    240 s limit per method (unless --time-limit), and prints that limit in its JSON."""
    import fivebar_pin.compare as cmp

    seen = {}

    def fake(problem, methods, settings, options, guess="auto", quiet=True, time_limit_s=None):
        seen.update(problem=problem, settings=settings, guess=guess, limit=time_limit_s,
                    methods=methods)
        return []

    monkeypatch.setattr(cmp, "compare", fake)
    code, out, _ = run(capsys, "compare", "--example", "dual-panda", "--json", "--quiet")
    assert code == 0
    s = seen["settings"]
    assert (s.N, s.Nc, seen["problem"].horizon, seen["guess"], seen["limit"]) == \
        (20, 3, 3.0, "linear", 240.0)
    assert json.loads(out)["time_limit_s"] == 240.0
    run(capsys, "compare", "--example", "dual-panda", "--time-limit", "50", "--json")
    assert seen["limit"] == 50.0


@pytest.mark.parametrize("argv,option", [
    (["statics", "--end-effector", "\udcff"], "--end-effector"),
    (["statics", "--actuated", "A0", "\udcfe"], "--actuated"),
    (["statics", "--lock", "\udcff"], "--lock"),
])
def test_a_name_that_is_not_utf8_is_bad_input(capsys, argv, option):
    """A command-line byte that is not UTF-8 (a lone surrogate in Python) given as a model
    name: exit 2 with one line naming the option (it used to reach Pinocchio's existFrame,
    an internal error; found by test_fuzz_statics)."""
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2
    assert_one_line_error(code, err, option, "not valid UTF-8")


def _switch_on_scheduler(address, tmp_path, capsys):
    """``switch --starts 2 --scheduler ADDRESS``: (exit code, stderr, names of the threads it
    left running)."""
    import threading

    before = set(threading.enumerate())
    code = main(["switch", "--example", "1", "--N", "10", "--starts", "2", "--scheduler",
                 address, "--out", str(tmp_path), "--quiet"])
    left = [t.name for t in set(threading.enumerate()) - before if t.is_alive()]
    return code, capsys.readouterr().err, left


def test_a_scheduler_address_nobody_listens_on_fails_at_once(capsys, tmp_path):
    """tcp://127.0.0.1:PORT with nothing listening (a port just freed): exit 2 in one line,
    in well under distributed's 30 s connect timeout (it retries a refused connection)."""
    import socket
    import time

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    t0 = time.perf_counter()
    code, err, left = _switch_on_scheduler(f"tcp://127.0.0.1:{port}", tmp_path, capsys)
    elapsed = time.perf_counter() - t0
    assert_one_line_error(code, err, "--scheduler", "ConnectionRefusedError")
    assert elapsed < 10, elapsed
    assert not list(tmp_path.iterdir())
    assert not left, left


@pytest.mark.parametrize("address", ["foo", "\udcff"])
def test_a_malformed_scheduler_address_is_bad_input(capsys, tmp_path, address):
    """No port: refused before a Client is made (a Client that fails to connect leaves its
    IO-loop thread running until the garbage collector finds it)."""
    code, err, left = _switch_on_scheduler(address, tmp_path, capsys)
    assert code == 2
    assert_one_line_error(code, err, "--scheduler", "cannot connect to a Dask scheduler",
                          "missing port number")
    assert not list(tmp_path.iterdir())  # nothing solved, nothing written
    assert not left, left


@pytest.mark.parametrize("address, reason", [
    ("tls://127.0.0.1:1", "TypeError"),  # no TLS configuration
    ("inproc://foo", "ValueError"),  # not an inproc address
])
def test_a_scheduler_address_a_client_cannot_use_is_bad_input(capsys, tmp_path, address,
                                                              reason):
    """Left to distributed's Client, which fails after starting its IO-loop thread: exit 2
    in one line, and no thread left running (the half-made Client is collected)."""
    code, err, left = _switch_on_scheduler(address, tmp_path, capsys)
    assert code == 2
    assert_one_line_error(code, err, "--scheduler", "cannot connect to a Dask scheduler",
                          reason)
    assert not list(tmp_path.iterdir())
    assert not left, left

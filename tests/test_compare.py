"""fivebar_pin.compare: Bordalba's error measures E_K, E_D and the comparison of every
transcription, on the closed double pendulum with a known solution (test_transcriptions)
and through the command line.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from fivebar_pin import cli
from fivebar_pin.compare import METHODS, ROW_KEYS, ErrorEvaluator, compare, format_table
from fivebar_pin.dynamics import SymbolicDynamics
from fivebar_pin.ocp.transcription import Method, TranscriptionSettings
from fivebar_pin.planner import plan_switch
from fivebar_pin.result import TrajectoryResult

from test_transcriptions import COST, I_EFF, parallelogram, problem  # noqa: F401 (fixtures)

SETTINGS = TranscriptionSettings(N=5, Nc=3)


@pytest.fixture(scope="module")
def rows(problem):  # noqa: F811
    return compare(problem, settings=SETTINGS, guess="linear")


def test_every_method_solves_the_known_answer_with_no_error(rows):
    """The exact optimum is a cubic in every joint, which each element's degree-3 polynomial
    (and the local chart's) reproduces: e_K and e_D vanish to solver tolerance everywhere,
    not only at the collocation points."""
    assert [r["method"] for r in rows] == list(METHODS)
    for r in rows:
        assert set(ROW_KEYS) <= set(r)
        assert r["solved"] and r["accepted"], (r["method"], r["reasons"])
        assert r["objective"] == pytest.approx(COST, rel=1e-6)
        assert r["E_K"] < 1e-8 and r["e_K_max"] < 1e-7, r
        assert r["E_D"] < 1e-5, r
        assert r["samples"] > 1000  # the ~1 ms grid over T = 1 s, plus knots and points
    table = format_table(rows)
    assert table.splitlines()[0].split()[:3] == ["method", "solved", "accepted"]


def test_dynamic_error_sees_a_torque_offset(problem, parallelogram):  # noqa: F811
    """Adding delta to every collocation torque leaves the states (so x_dot of the
    interpolant) unchanged but shifts f(x, u) by delta / I_eff along q'' = theta'' [1, -1, 1]:
    e_D becomes sqrt(3) delta / I_eff at every sample (to the solution's own ~1e-6)."""
    result = plan_switch(problem, SETTINGS, guess="linear", quiet=True)
    evaluator = ErrorEvaluator(SymbolicDynamics(parallelogram))
    base = evaluator.errors(result, "radau", "projection")
    delta = 0.01
    arrays = dict(result.arrays, tau_points=result.tau_points + delta)
    shifted = evaluator.errors(TrajectoryResult(arrays, result.summary), "radau", "projection")
    assert shifted["E_D"] == pytest.approx(np.sqrt(3) * delta / I_EFF, rel=1e-4)
    assert shifted["E_K"] == pytest.approx(base["E_K"], abs=1e-15)


def test_kinematic_error_sees_drift(problem, parallelogram):  # noqa: F811
    """Adding delta to the crank rate at the interior knots (positions kept) breaks J v = 0:
    the pin's velocity residual is the crank-rate part of the coupler tip's velocity,
    |r_tip| delta with r_tip = L (-sin theta, cos theta) + (D, 0) from the crank pivot (no
    Jacobian involved), largest at a knot (the node's Lagrange basis peaks there)."""
    from test_transcriptions import D, L

    result = plan_switch(problem, SETTINGS, guess="linear", quiet=True)
    evaluator = ErrorEvaluator(SymbolicDynamics(parallelogram))
    arrays = dict(result.arrays)
    v = result.v.copy()
    delta = 1e-3
    v[1:-1, 0] += delta
    arrays["v"] = v
    err = evaluator.errors(TrajectoryResult(arrays, result.summary), "radau", "plain")
    theta = result.q[1:-1, 0]
    r_tip = np.hypot(D - L * np.sin(theta), L * np.cos(theta))
    assert err["e_K_max"] == pytest.approx(delta * r_tip.max(), rel=1e-5)
    assert err["E_K"] > 1e-5


def test_a_method_that_cannot_be_built_says_why(problem):  # noqa: F811
    """A time limit too small for any solve: each row is there, not solved, with IPOPT's
    status or the budget's reason (never an exception)."""
    out = compare(problem, methods=("projection", "local"), settings=SETTINGS, guess="linear",
                  time_limit_s=1e-9)
    assert [r["method"] for r in out] == ["projection", "local"]
    for r in out:
        assert not r["solved"] and r["reasons"], r


def test_cli_compare_json_rows(tmp_path, capsys, monkeypatch):
    """`fivebar-pin compare --example 1 --N 10 --methods projection plain --json`: the rows
    with the documented keys; projection accepted, plain rejected for its drift."""
    rc = cli.main(["compare", "--example", "1", "--N", "10", "--methods", "projection",
                   "plain", "--json", "--quiet"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    rows = {r["method"]: r for r in out["rows"]}
    assert set(rows) == {"projection", "plain"}
    for key in ("method", "solved", "iterations", "time_solve_s", "objective", "E_K", "E_D"):
        assert key in rows["plain"]
    assert rows["projection"]["accepted"] and not rows["plain"]["accepted"]
    assert rows["projection"]["objective"] == pytest.approx(0.1608, abs=1e-3)
    assert Method(rows["plain"]["method"]) is Method.PLAIN


@pytest.mark.benchmark  # 2.5-10 minutes: not in CI's slow step (pytest -m benchmark)
def test_cli_compare_dual_panda_every_method_solves_or_says_why(capsys, monkeypatch):
    """`fivebar-pin compare --example dual-panda --json` (the dual-Panda benchmark's mesh,
    N = 20, Nc = 3, T = 3 s, linear guess; minutes: docs/performance.md): one row per
    transcription, each solved or with its reasons; the projection method (the benchmark's)
    accepted with the benchmark's optimum (measured by `switch --example dual-panda`:
    286.37 J, 0.1 % here)."""
    monkeypatch.setenv("FIVEBAR_PIN_CACHE", "off")  # see test_dual_panda's benchmark test
    rc = cli.main(["compare", "--example", "dual-panda", "--json", "--quiet"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["labels"]["example"] == "dual-panda" and (out["N"], out["Nc"]) == (20, 3)
    rows = {r["method"]: r for r in out["rows"]}
    assert set(rows) == set(METHODS)  # projection, plain, baumgarte, local
    for r in out["rows"]:
        assert r["solved"] or r["reasons"], r
    assert rows["projection"]["accepted"], rows["projection"]["reasons"]
    assert rows["projection"]["objective"] == pytest.approx(286.37, rel=1e-3)

"""Multi-start inputs (fivebar_pin.batch.multistart): ``starts`` is checked, the caller's
SolverOptions reach every start and its store key, the objective reaches the workers with
its exact weights (Objective's text round-trips), failed start records read back from the
store are counted and recomputed on request, and the time-limit refusal names the time
left (never a negative "time limit").

Dask runs in-process (one worker thread); solves are Example 1 on N = 10.
"""

from __future__ import annotations

import numpy as np
import pytest

from fivebar_pin.batch.engine import Engine, failure_record, run_tasks
from fivebar_pin.batch.multistart import (ModelSpec, ProblemSpec, Start, StartTask,
                                          _settings_dict, multistart, plan_with_starts,
                                          portfolio)
from fivebar_pin.batch.store import TaskStore
from fivebar_pin.errors import ProblemError
from fivebar_pin.examples import example_configurations, load_fivebar
from fivebar_pin.ocp.objectives import Objective, parse_objective
from fivebar_pin.ocp.problem import SwitchProblem
from fivebar_pin.ocp.solve import SolverOptions
from fivebar_pin.ocp.transcription import TranscriptionSettings
from test_multistart import _fails  # the task that always fails, shared

THREADS = Engine(workers=1, processes=False)
S10 = TranscriptionSettings(N=10)


@pytest.fixture(scope="module")
def fivebar():
    return load_fivebar()


def _example1(mech, **kw):
    q = example_configurations(mech)["example1_q_F"].q
    return SwitchProblem(mech, np.zeros(8), np.r_[q, np.zeros(4)], horizon=1.5, **kw)


@pytest.mark.parametrize("starts", [0, -1, -100, 2.5, "3", None, True])
def test_starts_must_be_an_integer_of_at_least_one(fivebar, starts):
    """0 and negative counts ran one plain solve without a word; 2.5, "3" and None raised a
    raw TypeError."""
    with pytest.raises(ProblemError, match=r"starts \(--starts\) must be an integer >= 1"):
        plan_with_starts(_example1(fivebar), S10, quiet=True, starts=starts, engine=THREADS)


def test_starts_without_settings_use_the_default_mesh(fivebar, monkeypatch):
    """settings=None with starts > 1 (an AttributeError on None.N): the default settings,
    as plan_switch takes them."""
    from fivebar_pin.batch import multistart as ms

    seen = {}

    def fake(problem, settings, k, *args, **kw):
        seen.update(settings=settings, kw=kw)
        raise KeyboardInterrupt

    monkeypatch.setattr(ms, "multistart", fake)
    with pytest.raises(KeyboardInterrupt):
        plan_with_starts(_example1(fivebar), None, quiet=True, starts=2, engine=THREADS)
    assert seen["settings"] == TranscriptionSettings()


def test_every_solver_option_reaches_the_starts_and_their_key(fivebar):
    """SolverOptions(tol=1e-3, ...) with starts=2: only max_iter and fast_step used to reach
    the workers (the summary said tol 1e-08). Now every field does (but the per-start
    objective scaling and progress), and it is part of the store key."""
    from fivebar_pin.batch.multistart import options_dict, start_options

    model, spec = ModelSpec.of(fivebar), ProblemSpec.of(_example1(fivebar))
    settings = _settings_dict(S10)
    given = SolverOptions(tol=1e-3, constr_viol_tol=1e-4, hessian="limited-memory",
                          max_wall_time=50.0, extra={"mu_init": 1e-3})
    task = StartTask(model, spec, settings, Start("case2-N5", "linear", 5, None),
                     options_dict(given))
    used = start_options(task)
    assert (used.tol, used.constr_viol_tol, used.hessian, used.max_wall_time, used.extra) == \
        (1e-3, 1e-4, "limited-memory", 50.0, {"mu_init": 1e-3})
    assert used.objective_scaling is None and used.progress is False  # the start's own
    default = StartTask(model, spec, settings, Start("case2-N5", "linear", 5, None))
    assert task.key() != default.key()
    assert task.key() != StartTask(model, spec, settings, Start("case2-N5", "linear", 5, None),
                                   options_dict(SolverOptions(tol=2e-3))).key()
    result = plan_with_starts(_example1(fivebar), S10, quiet=True, starts=2, engine=THREADS,
                              options=SolverOptions(tol=1e-3, constr_viol_tol=1e-4))
    assert result.summary["solver_options"]["tol"] == 1e-3
    assert result.summary["solver_options"]["constr_viol_tol"] == 1e-4


def test_an_unknown_ipopt_option_reaches_the_starts(fivebar):
    """A bogus option in SolverOptions.extra never reached IPOPT with starts=2 (the solve
    went through); now every start is refused with it, so no start has a result."""
    with pytest.raises(ProblemError, match="bogus_option"):
        plan_with_starts(_example1(fivebar), S10, quiet=True, starts=2, engine=THREADS,
                         options=SolverOptions(extra={"bogus_option": 1}))


@pytest.mark.parametrize("weight", [1.0000001, 0.1234567, 1e-12, 0.1, 2.0, 1e20, 1 / 3])
def test_objective_text_round_trips(weight):
    """str(Objective) wrote each weight with %g (6 digits): 0.1234567 became 0.123457 and
    1.0000001 became 1, the weight 1."""
    objective = Objective((("joule", 1.0), ("time", weight)))
    assert parse_objective(str(objective)) == objective


def test_simple_weights_keep_their_short_text():
    assert str(Objective((("joule", 1.0), ("time", 0.1)))) == "joule+0.1*time"
    assert str(Objective((("joule", 2.0), ("smooth", 1e-12)))) == "2*joule+1e-12*smooth"
    assert str(Objective((("time", 1.0000001),))) == "1.0000001*time"
    assert str(Objective((("joule", 1.0),))) == "joule"


def test_the_workers_solve_the_exact_objective_under_its_own_key(fivebar):
    """ProblemSpec carries the objective to the workers: the rebuilt problem has the same
    weights, and two weights equal to 6 digits are two store keys (they shared records)."""
    a = _example1(fivebar, objective="joule+0.1234567*time")
    b = _example1(fivebar, objective="joule+0.1234574*time")
    spec_a, spec_b = ProblemSpec.of(a), ProblemSpec.of(b)
    assert spec_a.build(fivebar).objective == a.objective
    assert spec_a.build(fivebar).objective.terms[1] == ("time", 0.1234567)
    model, settings = ModelSpec.of(fivebar), _settings_dict(S10)
    assert StartTask(model, spec_a, settings, Start("auto")).key() != \
        StartTask(model, spec_b, settings, Start("auto")).key()


def test_reused_failed_records_are_counted_and_retried_on_request(tmp_path):
    store = TaskStore(tmp_path, "t")
    tasks = {"a": "fine", "b": "boom"}
    run_tasks(_fails, tasks, store, THREADS)
    _, again = run_tasks(_fails, tasks, store, THREADS)
    assert (again["computed"], again["reused"], again["failed"]) == (0, 2, 1)
    assert (again["failed_reused"], again["failed_computed"]) == (1, 0)
    _, retried = run_tasks(_fails, tasks, store, THREADS, retry_failed=True)
    assert (retried["computed"], retried["reused"], retried["retried"]) == (1, 1, 1)
    assert (retried["failed"], retried["failed_computed"], retried["failed_reused"]) == (1, 1, 0)


def test_multistart_counts_a_failed_start_of_its_store(fivebar, tmp_path, capsys):
    """switch --starts 2 --store DIR with a failed start record there: it is reused (not
    computed), counted (failed_reused) and said on stderr; retry_failed computes it again."""
    problem = _example1(fivebar)
    first = multistart(problem, S10, 2, THREADS, tmp_path, quiet=True)
    assert first.summary["multistart"]["failed"] == 0
    starts = TaskStore(tmp_path, "starts")
    label = {starts.get(k)["label"]: k for k in starts.keys()}
    key = label["auto@A0-2pi"]
    starts.put(key, dict(failure_record(key, RuntimeError("worker died")), key=key,
                         label="auto@A0-2pi"))
    capsys.readouterr()
    again = multistart(problem, S10, 2, THREADS, tmp_path)
    ms = again.summary["multistart"]
    assert (ms["computed"], ms["reused"], ms["failed"], ms["failed_reused"]) == (0, 2, 1, 1)
    assert "1 failed start record(s) reused from the store" in capsys.readouterr().err
    retried = multistart(problem, S10, 2, THREADS, tmp_path, quiet=True, retry_failed=True)
    ms = retried.summary["multistart"]
    assert (ms["computed"], ms["reused"], ms["retried"], ms["failed"]) == (1, 1, 1, 0)


def test_the_time_limit_refusal_names_the_time_left_not_a_negative_limit():
    """plan_switch passes what is left of its limit; the message said "the time limit of
    -0.000765081 s" for --time-limit 0.0001."""
    from fivebar_pin.ocp.budget import check_budget, estimate

    est = estimate(10, 715)
    with pytest.raises(ProblemError) as spent:
        check_budget(est, time_limit_s=-0.000765081, memory_bytes=1e12)
    text = str(spent.value)
    assert "-0.000765" not in text and "time limit of -" not in text
    assert "used up" in text and "0.000765 s past the limit)" in text
    assert "--time-limit" in text
    with pytest.raises(ProblemError, match=r"the 0\.0001 s left of the time limit: use N <= "):
        check_budget(est, time_limit_s=1e-4, memory_bytes=1e12)
    # the caller's whole limit is named beside what is left of it
    with pytest.raises(ProblemError, match=r"the 0\.0001 s left of the time limit of 0\.5 s: "):
        check_budget(est, time_limit_s=1e-4, memory_bytes=1e12, limit_given_s=0.5)
    with pytest.raises(ProblemError, match=r"0\.002 s past the limit of 0\.5 s\)"):
        check_budget(est, time_limit_s=-0.002, memory_bytes=1e12, limit_given_s=0.5)


def test_a_coarse_mesh_as_fine_as_the_mesh_is_solved_directly(fivebar):
    """The portfolio on N = 10 has "case2-N10" (coarse N = 10); plan_switch takes only a
    coarse N within 1..N-1 (ProblemError), so that start failed. It is solved directly."""
    from fivebar_pin.batch.multistart import solve_start

    labels = [s.label for s in portfolio(_example1(fivebar), 20, N=10)]
    assert "case2-N10" in labels
    task = StartTask(ModelSpec.of(fivebar), ProblemSpec.of(_example1(fivebar)),
                     _settings_dict(S10), Start("case2-N10", "linear", 10))
    record = solve_start(task)
    assert record["status"] != "failed", record["reason"]
    assert record["result_npz"]


def test_the_time_check_does_not_refuse_a_solve_that_fits():
    """Example 1 (N = 100, 715 element nonzeros) solves in 0.2-0.45 s of IPOPT here, but
    the time check, when it used the slowest rate measured (1.7e-6 s per nonzero and
    iteration), refused `switch --example 1 --time-limit 1` before building the NLP
    ("10 iterations (about 1.21 s) would not fit"). It is now a lower bound: a limit of
    0.5 s passes, and what it refuses it refuses at 2.5e-7 s per nonzero."""
    from fivebar_pin.ocp.budget import check_budget, estimate

    est = estimate(100, 715)
    check_budget(est, time_limit_s=0.5, memory_bytes=1e12)  # no ProblemError
    assert est.iteration_s == pytest.approx(100 * 715 * 2.5e-7, rel=1e-12)
    with pytest.raises(ProblemError, match=r"at least 0\.179 s\) would not fit in the 0\.1 s"):
        check_budget(est, time_limit_s=0.1, memory_bytes=1e12)

"""Multi-start on Dask (fivebar_pin.batch.multistart), the engine and the task store.

Every test that runs Dask starts its own LocalCluster (threads: processes=False, or one
small process cluster through the CLI or a child process) and closes it; solves are on coarse
meshes.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from fivebar_pin.batch.engine import Engine, run_tasks
from fivebar_pin.batch.multistart import (ModelSpec, ProblemSpec, Start, StartTask,
                                          _settings_dict, multistart, portfolio)
from fivebar_pin.batch.store import TaskStore
from fivebar_pin.examples import example_configurations, load_fivebar
from fivebar_pin.ocp.problem import SwitchProblem
from fivebar_pin.ocp.transcription import TranscriptionSettings
from conftest import default_sigint

THREADS = dict(processes=False)


@pytest.fixture(scope="module")
def fivebar():
    return load_fivebar()


def _example(mech, k):
    q = example_configurations(mech)[f"example{k}_q_F"].q
    return SwitchProblem(mech, np.zeros(8), np.r_[q, np.zeros(4)], horizon=1.5)


def test_portfolios_of_the_two_examples(fivebar):
    """Example 1 (same input mode: Case I) starts with the least-objective arc, then the
    goal's actuated windings; Example 2 (input mode changes: Case II) with the coarse meshes
    and the unscaled objective (the start that reaches the paper's 0.1126 J)."""
    one = [s.label for s in portfolio(_example(fivebar, 1), 8, N=100)]
    assert one == ["auto", "auto@A0-2pi", "auto@A0+2pi", "auto@B0-2pi", "auto@B0+2pi",
                   "arc+", "arc-", "case2-N10"]
    two = portfolio(_example(fivebar, 2), 8, N=100)
    assert [s.label for s in two][:4] == ["auto", "case2-N10-unscaled", "case2-N5",
                                         "case2-N20"]
    assert two[1].objective_scaling is None and two[1].coarse == 10
    assert len({s.label for s in portfolio(_example(fivebar, 2), 20)}) == \
        len(portfolio(_example(fivebar, 2), 20))  # labels are unique


def test_task_keys_follow_their_inputs(fivebar):
    problem = _example(fivebar, 1)
    model, spec = ModelSpec.of(fivebar), ProblemSpec.of(problem)
    settings = _settings_dict(TranscriptionSettings(N=10))
    a = StartTask(model, spec, settings, Start("auto"))
    assert a.key() == StartTask(model, spec, settings, Start("auto")).key()
    assert a.key() != StartTask(model, spec, settings, Start("auto", seed=1)).key()
    other = _settings_dict(TranscriptionSettings(N=11))
    assert a.key() != StartTask(model, spec, other, Start("auto")).key()
    assert ModelSpec.of(model.load()) == model  # a worker rebuilds the same mechanism
    # with the client's gravity reason (the worker passes the vector explicitly, which
    # would otherwise read "as given")
    assert model.load().gravity_reason == fivebar.gravity_reason
    assert fivebar.gravity_reason.startswith("URDF, planar in the xy plane")


def test_store_round_trip(tmp_path):
    store = TaskStore(tmp_path, "starts")
    record = {"label": "x", "n": 3, "j": 0.25, "none": None, "ok": True,
              "nested": {"a": [1, 2], "b": None}, "blob": b"\x00\x01npz"}
    path = store.put("k1", record)
    assert path.name == "k1.parquet" and store.keys() == ["k1"]
    assert store.get("k1") == record
    assert store.get("missing") is None
    (tmp_path / "starts" / "bad.parquet").write_bytes(b"not parquet")
    assert store.get("bad") is None  # damaged: recomputed, not an error
    with pytest.raises(ValueError):
        store.path("../escape")


def test_multistart_keeps_the_least_accepted_and_reuses_its_store(fivebar, tmp_path):
    """K = 2 on N = 10 (2 threads): "auto" and the A0-2pi winding; the winner is the
    accepted start of least Joule energy, every start is listed, and a second run with the
    same store recomputes nothing (both starts read back)."""
    problem = _example(fivebar, 1)
    settings = TranscriptionSettings(N=10)
    result = multistart(problem, settings, 2, Engine(workers=1, **THREADS), tmp_path,
                        quiet=True)
    ms = result.summary["multistart"]
    assert [s["label"] for s in ms["starts"]] == ["auto", "auto@A0-2pi"]
    assert ms["computed"] == 2 and ms["reused"] == 0
    accepted = [s for s in ms["starts"] if s["accepted"]]
    assert accepted, ms["starts"]
    best = min(accepted, key=lambda s: s["joule_energy_J"])
    assert ms["best"] == best["label"]
    assert result.accepted
    assert result.summary["joule_energy_J"] == pytest.approx(best["joule_energy_J"], rel=1e-12)
    again = multistart(problem, settings, 2, Engine(workers=1, **THREADS), tmp_path,
                       quiet=True)
    assert again.summary["multistart"]["reused"] == 2
    assert again.summary["multistart"]["computed"] == 0
    assert again.summary["joule_energy_J"] == result.summary["joule_energy_J"]


def _fails(task):
    if task == "boom":
        raise RuntimeError("this task always fails")
    return {"status": "ok", "value": task}


def test_failed_task_is_recorded_not_retried(tmp_path):
    store = TaskStore(tmp_path, "t")
    tasks = {"a": "fine", "b": "boom"}
    records, stats = run_tasks(_fails, tasks, store, Engine(workers=1, **THREADS))
    assert records["a"] == {"status": "ok", "value": "fine", "key": "a"}
    assert records["b"]["status"] == "failed"
    assert "this task always fails" in records["b"]["reason"]
    assert stats["failed"] == 1 and stats["computed"] == 2
    records2, stats2 = run_tasks(_fails, tasks, store, Engine(workers=1, **THREADS))
    assert stats2["computed"] == 0 and stats2["reused"] == 2
    assert records2["b"]["reason"] == records["b"]["reason"]


def test_an_internal_error_says_so_and_is_reused_only_by_the_same_code(tmp_path):
    """A RuntimeError is none of our errors: a bug. The audit: the task-space guess's
    AttributeError was stored as an ordinary failed start, and the store (keyed by the
    inputs, not the code) would have reused it after the fix. Its record now says it is an
    internal error and carries the code version; another version computes it again."""
    from fivebar_pin.batch import engine
    from fivebar_pin.disk_cache import code_version
    from fivebar_pin.errors import ProblemError

    store = TaskStore(tmp_path, "t")
    records, _ = run_tasks(_fails, {"b": "boom"}, store, Engine(workers=1, **THREADS))
    rec = records["b"]
    assert rec["reason"] == (engine.INTERNAL_ERROR
                             + "RuntimeError: this task always fails")
    assert rec["internal_error_code_version"] == code_version()
    _, same = run_tasks(_fails, {"b": "boom"}, store, Engine(workers=1, **THREADS))
    assert (same["reused"], same["computed"]) == (1, 0)
    stored = store.get("b")
    store.put("b", dict(stored, internal_error_code_version="another version"))
    _, other = run_tasks(_fails, {"b": "boom"}, store, Engine(workers=1, **THREADS))
    assert (other["reused"], other["computed"]) == (0, 1)
    for exc in (ProblemError("no assembly"), OSError(28, "No space left on device")):
        ours = engine.failure_record("c", exc)  # an expected failure, or the machine's
        assert not ours["reason"].startswith(engine.INTERNAL_ERROR)
        assert "internal_error_code_version" not in ours


def _slow(task):
    import time

    time.sleep(0.05 if task == 0 else 2.0)
    return {"status": "ok", "task": task}


def test_interrupt_cancels_pending_tasks(tmp_path):
    """A KeyboardInterrupt in the client (here: raised by the progress callback after the
    first record) cancels the other futures and propagates; only the finished task is in
    the store, and the cluster is closed (the call returns at once, not after 4 x 2 s)."""
    import time

    store = TaskStore(tmp_path, "t")

    def stop(key, record, done, total):
        raise KeyboardInterrupt

    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        run_tasks(_slow, {str(i): i for i in range(5)}, store, Engine(workers=1, **THREADS),
                  progress=stop)
    assert store.keys() == ["0"]
    assert time.perf_counter() - t0 < 8.0


# A process that starts a LocalCluster of processes (Engine.connect) and waits in it; exit
# 128 + the signal on an interrupt (SIGTERM raises Interrupted, as in the CLI).
_CONNECT_AND_WAIT = """
import signal, sys, time
import distributed  # imported before the clock starts: the signal lands in the start
from fivebar_pin.batch.engine import Engine
from fivebar_pin.errors import Interrupted

def stop(signum, frame):
    raise Interrupted(signum)

signal.signal(signal.SIGTERM, stop)
print("starting", flush=True)
try:
    with Engine(workers=1).connect():
        print("started", flush=True)
        time.sleep(60)
except KeyboardInterrupt as exc:
    sys.exit(128 + getattr(exc, "signum", signal.SIGINT))
"""


def _alive_in_group(pgid: int) -> list[str]:
    """The processes of a process group that have not exited (zombies waiting for init to
    reap them are not counted)."""
    ps = subprocess.run(["ps", "-o", "pid=,stat=", "-g", str(pgid)], capture_output=True,
                        text=True).stdout.split("\n")
    return [line.split()[0] for line in ps if line.strip() and "Z" not in line.split()[1]]


def test_an_interrupt_while_the_cluster_starts_is_one_clean_stop():
    """Ctrl-C while a LocalCluster was starting printed, 1.5-2.5 s into `switch --starts 8`,
    distributed's "Exception ignored in atexit callback ... AssertionError: Status.init"
    (at times also "Nanny failed to start" tracebacks): the interrupt cancelled the start
    with a Nanny still starting, and nothing closed the half-made cluster but distributed's
    exit-time close, which fails on such a Nanny. Now the start runs to its end and the
    cluster is closed whole, then the interrupt stops the process: 130 (143 for SIGTERM),
    nothing on stderr, no process left. A race: the signal is sent at several times of the
    start (the old code failed in 31 of 32 such runs, so in every run of this test)."""
    for delay, signum in ((0.1, signal.SIGINT), (0.3, signal.SIGINT), (0.6, signal.SIGINT),
                          (0.3, signal.SIGTERM)):
        proc = subprocess.Popen([sys.executable, "-c", _CONNECT_AND_WAIT],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                start_new_session=True, preexec_fn=default_sigint)
        try:
            assert proc.stdout.readline() == "starting\n"
            time.sleep(delay)
            proc.send_signal(signum)
            sent = time.monotonic()
            out, err = proc.communicate(timeout=60)
            took = time.monotonic() - sent
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        where = f"{signal.Signals(signum).name} {delay} s into the start"
        assert proc.returncode == 128 + signum, (where, proc.returncode, err)
        assert "Traceback" not in err and "Error" not in err, (where, err)
        assert took < 30, (where, took)
        deadline = time.monotonic() + 10  # the worker process ended with the cluster's close
        while (left := _alive_in_group(proc.pid)) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert left == [], (where, f"processes left behind: {left}")


_LONG_SOLVE: list = []  # what _long_solve did, for the test in this (in-process) cluster


def _long_solve(N: int) -> dict:
    """Example 2 on N elements straight from its Case II guess (hundreds of iterations),
    saying in _LONG_SOLVE when IPOPT starts and how the solve ended."""
    from fivebar_pin.dynamics import SymbolicDynamics
    from fivebar_pin.errors import Cancelled
    from fivebar_pin.ocp.guess import case_two_guess
    from fivebar_pin.ocp.solve import SolverOptions, solve_nlp
    from fivebar_pin.ocp.transcription import CollocationNLP

    problem = _example(load_fivebar(), 2)
    nlp = CollocationNLP(problem, TranscriptionSettings(N=N), SymbolicDynamics(problem.mechanism))
    w0 = case_two_guess(nlp).w
    _LONG_SOLVE.append("solving")
    try:
        out = solve_nlp(nlp, w0, SolverOptions(progress=False))
    except Cancelled as exc:
        _LONG_SOLVE.append(("cancelled", str(exc)))
        raise
    _LONG_SOLVE.append(("finished", out.iterations))
    return {"status": "ok"}


@pytest.mark.parametrize("how", ["cancel", "close"])
def test_a_solve_in_a_cancelled_task_stops_at_its_next_iteration(how):
    """No signal reaches a solve in a Dask worker thread: on Ctrl-C the client cancels the
    futures and closes its LocalCluster, and a worker inside IPOPT had run on until its
    nanny killed it (3.3-4.1 s after the signal for `switch --example 2 --starts 8`; 0.44-0.53
    s now). The iteration callback now sees the task cancelled (``Client.cancel``) or the
    worker closing and stops IPOPT; solve_nlp raises Cancelled, which no task records as a
    failed solve. Example 2 from Case II takes 147-301 iterations to converge; stopped 0.3 s
    in, it ends after far fewer."""
    import time

    _LONG_SOLVE.clear()
    with Engine(workers=1, **THREADS).connect() as client:
        future = client.submit(_long_solve, 100, pure=False)
        t0 = time.perf_counter()
        while "solving" not in _LONG_SOLVE and time.perf_counter() - t0 < 60:
            time.sleep(0.01)
        assert "solving" in _LONG_SOLVE
        time.sleep(0.3)
        if how == "cancel":  # the cluster stays up until the solve has ended
            client.cancel(future, force=True)
            t1 = time.perf_counter()
            while len(_LONG_SOLVE) < 2 and time.perf_counter() - t1 < 30:
                time.sleep(0.01)
    # "close": leaving the block closes the cluster while IPOPT runs
    t1 = time.perf_counter()
    while len(_LONG_SOLVE) < 2 and time.perf_counter() - t1 < 30:
        time.sleep(0.01)
    assert len(_LONG_SOLVE) == 2 and _LONG_SOLVE[1][0] == "cancelled", _LONG_SOLVE
    stopped_after = int(_LONG_SOLVE[1][1].split("after ")[1].split()[0])
    assert stopped_after < 120, _LONG_SOLVE[1]
    assert "Dask task was cancelled or its worker is closing" in _LONG_SOLVE[1][1]


def _cancelled_task(task):
    from fivebar_pin.errors import Cancelled

    if task == 0:
        raise Cancelled("IPOPT stopped after 3 iterations: its Dask task was cancelled")
    return {"status": "ok", "task": task}


def test_a_cancelled_task_is_counted_but_not_stored(tmp_path):
    """A task whose solve stopped on a cancellation (e.g. left running by an interrupted
    client of a shared scheduler and seen by this run) is failed in this run, but its record
    says nothing about the task: it is not stored, and the next run computes it."""
    store = TaskStore(tmp_path, "t")
    records, stats = run_tasks(_cancelled_task, {"0": 0, "1": 1}, store,
                               Engine(workers=1, **THREADS))
    assert records["0"]["status"] == "failed" and records["0"]["cancelled"] is True
    assert records["0"]["reason"].startswith("Cancelled: IPOPT stopped after 3 iterations")
    assert stats["failed"] == 1 and store.keys() == ["1"]
    _, again = run_tasks(_slow, {"0": 0, "1": 1}, store, Engine(workers=1, **THREADS))
    assert (again["reused"], again["computed"], again["failed"]) == (1, 1, 0)


@pytest.mark.parametrize("winding", ["nearest-start"])
def test_cli_switch_with_two_starts(tmp_path, winding):
    """switch --example 1 --N 10 --starts 2 --workers 1 (a process cluster): exit 0, the
    summary lists both starts and the winding; --winding nearest-start puts A0's goal one
    turn the other way (paper phi -3.25 -> 3.03 rad)."""
    cmd = [sys.executable, "-m", "fivebar_pin.cli", "switch", "--example", "1", "--N", "10",
           "--starts", "2", "--workers", "1", "--winding", winding, "--out", str(tmp_path),
           "--json", "--quiet"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode in (0, 1), proc.stderr
    s = json.loads(proc.stdout)
    assert [st["label"] for st in s["multistart"]["starts"]] == ["auto", "auto@A0-2pi"]
    assert s["winding"]["choice"] == winding
    assert s["winding"]["choice_shift_rad"][0] == pytest.approx(2 * np.pi)
    # the goal planned against the goal given: the choice's turn plus the kept start's own
    # (the audit: a kept "auto@A0+2pi" had been reported with a zero shift)
    own = -2 * np.pi if s["multistart"]["best"] == "auto@A0-2pi" else 0.0
    assert s["winding"]["goal_shift_rad"][0] == pytest.approx(2 * np.pi + own, abs=1e-12)
    assert s["winding"]["start_winding"] == s["multistart"]["winding"]
    assert (proc.returncode == 0) == s["accepted"]


def test_when_no_start_is_accepted_the_least_infeasible_is_kept(fivebar, capsys):
    """max_iter = 0: every start stops at its guess. The least Joule energy had picked the
    most infeasible one (the audit: Case II's zero-torque line, 0.0000 J, dynamics residual
    0.6 N m); the key is now converged first, then fewer rejection reasons, then the energy,
    and a line says that none was accepted."""
    from fivebar_pin.batch.multistart import _least_rejected

    result = multistart(_example(fivebar, 1), TranscriptionSettings(N=10), 2,
                        Engine(workers=1, **THREADS), max_iter=0)
    ms = result.summary["multistart"]
    assert ms["none_accepted"] and not result.accepted
    assert ms["best"] == min(ms["starts"], key=_least_rejected)["label"]
    assert all(st["solved"] is False and st["rejections"] >= 1 for st in ms["starts"])
    assert "none of the 2 starts was accepted; kept " + ms["best"] in capsys.readouterr().err
    ranked = sorted([{"solved": False, "rejections": 1, "joule_energy_J": 0.0},
                     {"solved": True, "rejections": 2, "joule_energy_J": 5.0},
                     {"solved": True, "rejections": 1, "joule_energy_J": 9.0},
                     {"joule_energy_J": 0.1}], key=_least_rejected)
    assert [r["joule_energy_J"] for r in ranked] == [9.0, 5.0, 0.0, 0.1]


def test_refinement_reaches_every_start_and_keys_the_store(fivebar, tmp_path):
    """fast_step=False (switch --kkt-refinement --starts K) is what every start solves with:
    the winner's solver options say so, the starts are other store records than the
    default's (nothing reused), and the optimum is the fast step's (1e-9 relative)."""
    problem = _example(fivebar, 1)
    settings = TranscriptionSettings(N=10)
    fast = multistart(problem, settings, 1, Engine(workers=1, **THREADS), tmp_path, quiet=True)
    refined = multistart(problem, settings, 1, Engine(workers=1, **THREADS), tmp_path,
                         quiet=True, fast_step=False)
    assert fast.summary["solver_options"]["fast_step"] is True
    assert refined.summary["solver_options"]["fast_step"] is False
    assert refined.summary["multistart"]["computed"] == 1
    assert refined.summary["multistart"]["reused"] == 0
    assert refined.summary["joule_energy_J"] == pytest.approx(fast.summary["joule_energy_J"],
                                                              rel=1e-9)


def test_starts_refuse_an_objective_scaling_they_would_not_use(fivebar):
    from fivebar_pin.batch.multistart import plan_with_starts
    from fivebar_pin.errors import ProblemError
    from fivebar_pin.ocp.solve import SolverOptions

    with pytest.raises(ProblemError, match="drop --objective-scaling"):
        plan_with_starts(_example(fivebar, 1), TranscriptionSettings(N=10), "auto",
                         SolverOptions(objective_scaling=None), quiet=True, starts=2)


@pytest.mark.parametrize("given, per_start", [(None, 60.0), ("30", 30.0), ("2000", 2000.0)])
def test_each_start_gets_the_time_limit_given(monkeypatch, tmp_path, given, per_start):
    """switch --starts 2 [--time-limit S]: each start's limit is S (it was capped at 60 s
    without saying so), 60 s when omitted."""
    from fivebar_pin.batch import multistart as ms
    from fivebar_pin.cli import main

    seen = {}

    def fake(problem, settings, k, engine=None, store_dir=None, **kw):
        seen.update(kw)
        raise KeyboardInterrupt  # stop here: nothing is solved

    monkeypatch.setattr(ms, "multistart", fake)
    argv = ["switch", "--example", "1", "--N", "10", "--starts", "2", "--quiet",
            "--out", str(tmp_path)] + (["--time-limit", given] if given else [])
    assert main(argv) == 130  # "interrupted (SIGINT); nothing was written"
    assert seen["time_limit_s"] == per_start


def test_starts_run_on_a_scheduler_given_by_address(fivebar):
    """Engine(address=...) (switch --scheduler): the starts run on that cluster (here an
    in-process LocalCluster's scheduler, reached over TCP) and give the same result as the
    default engine."""
    from distributed import LocalCluster

    problem = _example(fivebar, 1)
    settings = TranscriptionSettings(N=10)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp",
                      dashboard_address=":0") as cluster:
        assert cluster.scheduler_address.startswith("tcp://")
        remote = multistart(problem, settings, 1, Engine(address=cluster.scheduler_address),
                            None, quiet=True)
    local = multistart(problem, settings, 1, Engine(workers=1, **THREADS), None, quiet=True)
    assert remote.accepted and remote.summary["multistart"]["computed"] == 1
    assert remote.summary["joule_energy_J"] == pytest.approx(local.summary["joule_energy_J"],
                                                             rel=1e-12)


def _future_cancelled(task):
    from distributed.client import FutureCancelledError

    if task == 0:  # as future.result() raises it when another client cancelled the key
        raise FutureCancelledError("start-0", reason="another client")
    return {"status": "ok", "task": task}


def test_a_future_cancelled_elsewhere_is_not_stored(tmp_path):
    """A second audit: distributed's FutureCancelledError (another client's Ctrl-C on a
    shared scheduler, a scheduler closing) was stored as a failed record, which every later
    run reused. Like Cancelled, it is counted in the run and not stored."""
    store = TaskStore(tmp_path, "t")
    records, stats = run_tasks(_future_cancelled, {"0": 0, "1": 1}, store,
                               Engine(workers=1, **THREADS))
    assert records["0"]["cancelled"] is True and stats["failed"] == 1
    assert store.keys() == ["1"]


def _raised_in(filename: str, message: str) -> BaseException:
    """A NameError raised by a function named ``cancel`` compiled as ``filename``."""
    scope: dict = {}
    exec(compile(f"def cancel():\n    raise NameError({message!r})\n", filename, "exec"), scope)
    try:
        scope["cancel"]()
    except NameError as exc:
        return exc
    raise AssertionError("cancel() did not raise")


def test_the_sync_cancel_traceback_of_distributed_is_dropped_and_nothing_else():
    """1 in about 10 interrupted atlas runs printed a tornado "Exception in callback"
    traceback: Ctrl-C inside distributed.utils.sync before its future existed made its cancel
    callback raise NameError. The client's filter drops exactly that record."""
    import logging

    from fivebar_pin.batch.engine import _not_sync_cancel_bug

    bug = "cannot access free variable 'future' where it is not associated with a value"

    def record(exc):
        return logging.LogRecord("tornado.application", logging.ERROR, __file__, 1,
                                 "Exception in callback", (), (type(exc), exc,
                                                               exc.__traceback__))

    assert not _not_sync_cancel_bug(record(_raised_in("/x/distributed/utils.py", bug)))
    assert _not_sync_cancel_bug(record(_raised_in("/x/fivebar_pin/utils.py", bug)))
    assert _not_sync_cancel_bug(record(_raised_in("/x/distributed/utils.py", "name 'x'")))
    plain = logging.LogRecord("tornado.application", logging.ERROR, __file__, 1, "other", (),
                              None)
    assert _not_sync_cancel_bug(plain)


def test_the_text_output_names_the_kept_start_and_the_goals_turns():
    """The audit: the text output of `switch --starts` never said which start was kept, nor
    that the goal planned was a turn away from the goal given."""
    from fivebar_pin.cli import _format_starts

    s = {"joint_names": ["A0", "B0", "C", "D"],
         "winding": {"choice": "as-given", "goal_shift_rad": [2 * np.pi, 0.0, 0.0, -2 * np.pi],
                     "start_winding": "A0+2pi"},
         "multistart": {"best": "auto@A0+2pi", "failed": 1, "computed": 3, "reused": 1,
                        "starts": [{"accepted": True}, {"accepted": True},
                                   {"accepted": False}, {"accepted": False}]}}
    assert _format_starts(s) == [
        "winding     goal A0 +1 turn(s), D -1 turn(s) from the goal given (--winding as-given, "
        "start A0+2pi)",
        "starts      kept auto@A0+2pi of 4 (2 accepted, 1 failed; 3 computed, 1 from the store)"]
    assert _format_starts({"winding": {"goal_shift_rad": [0.0] * 4}}) == []


def test_a_run_with_everything_stored_starts_no_cluster_and_says_so(tmp_path, capsys):
    """The audit: a repeated `switch --starts 4 --store DIR` said "4 starts on 2 local
    worker(s)" although every start came from the store and no cluster started. The engine
    announces what it found before connecting; with nothing to compute it never connects
    (the second run's scheduler address has nothing listening)."""
    store = TaskStore(tmp_path, "t")
    seen = []
    run_tasks(_fails, {"a": "fine"}, store, Engine(workers=1, **THREADS),
              announce=lambda reused, todo: seen.append((reused, todo)))
    _, stats = run_tasks(_fails, {"a": "fine"}, store, Engine(address="tcp://127.0.0.1:9"),
                         announce=lambda reused, todo: seen.append((reused, todo)))
    assert seen == [(0, 1), (1, 0)] and stats["reused"] == 1

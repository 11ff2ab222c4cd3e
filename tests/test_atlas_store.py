"""The atlas's counts, reasons and inputs (fivebar_pin.batch.atlas): failed records read back
from the store are counted (and recomputed only with retry_failed), failed switch solves are
counted and carry their reason, payback is null with a reason where a switch energy is
unknown, the inputs are checked up front, and the local worker processes ignore SIGINT.

Dask runs in-process (one worker thread) except for the SIGINT tests (one small process
cluster each); grids of 3 x 3 cells, switch solves on N = 10.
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

from fivebar_pin.batch import atlas as atlas_mod
from fivebar_pin.batch.atlas import AtlasSettings, atlas_json, run_atlas
from fivebar_pin.batch.engine import Engine, failure_record
from fivebar_pin.batch.store import TaskStore
from fivebar_pin.errors import ProblemError
from fivebar_pin.examples import load_fivebar
from conftest import default_sigint

THREADS = Engine(workers=1, processes=False)  # in-process: one worker thread (CasADi)
STATICS = AtlasSettings(N=10, switch=False)  # kinematics and holding power: fast cells
NO_ITER = AtlasSettings(N=10, max_iter=1, time_limit_s=5.0)  # every switch solve fails


@pytest.fixture(scope="module")
def fivebar():
    return load_fivebar()


def _fail_two(store_dir) -> list[str]:
    """Replace two cell records of the store by failure records (as the engine writes them
    for a cell that raised); returns their keys."""
    cells = TaskStore(store_dir, "cells")
    keys = cells.keys()[:2]
    for key in keys:
        cells.put(key, dict(failure_record(key, RuntimeError("the worker's file changed")),
                            key=key))
    return keys


def test_failed_records_from_the_store_are_counted_and_retried_on_request(fivebar, tmp_path):
    """A rerun reuses failed records (computes nothing) but counts them as failed (they
    were counted only when computed: "0 failed"); retry_failed computes exactly those
    again; after that nothing is failed."""
    first = run_atlas(fivebar, np.zeros(4), 3, tmp_path, THREADS, STATICS, quiet=True)
    assert first["stats"]["failed"] == 0 and first["stats"]["computed"] == 9
    failed_keys = _fail_two(tmp_path)
    again = run_atlas(fivebar, np.zeros(4), 3, tmp_path, THREADS, STATICS, quiet=True)
    st = again["stats"]
    assert (st["computed"], st["reused"], st["failed"]) == (0, 9, 2)
    assert (st["failed_reused"], st["failed_computed"]) == (2, 0)
    assert sum(c.get("status") == "failed" for c in atlas_json(again)["cells"]) == 2
    retried = run_atlas(fivebar, np.zeros(4), 3, tmp_path, THREADS, STATICS, quiet=True,
                        retry_failed=True)
    st = retried["stats"]
    assert (st["computed"], st["reused"], st["retried"], st["failed"]) == (2, 7, 2, 0)
    assert all(TaskStore(tmp_path, "cells").get(k)["status"] == "ok" for k in failed_keys)
    assert atlas_json(retried) == atlas_json(first)


def _atlas_args(tmp_path, *extra):
    from fivebar_pin.cli import build_parser

    return build_parser().parse_args(
        ["atlas", "--grid", "3", "--N", "10", "--workers", "1", "--store",
         str(tmp_path / "store"), "--out", str(tmp_path / "out"), *extra])


class _InProcess(Engine):
    """cmd_atlas's Engine(workers=..., address=...) as the in-process one."""

    def __init__(self, **kw):
        super().__init__(workers=1, processes=False)


@pytest.fixture
def in_process(monkeypatch):
    """cmd_atlas's engine: the in-process one (no process cluster in these tests)."""
    monkeypatch.setattr(atlas_mod, "Engine", _InProcess)


def test_cli_counts_reused_failed_cells_and_exits_1(fivebar, tmp_path, capsys, in_process):
    """atlas on a store with failed records: the summary says how many failed and that
    they were reused (and how to retry them), atlas.json's stats and atlas.html agree,
    exit 1 (docs/reliability.md: exit 1 when a cell failed); with retry_failed (the
    --retry-failed flag) they are computed again and it exits 0."""
    args = _atlas_args(tmp_path, "--no-switch")
    assert atlas_mod.cmd_atlas(args) == 0
    _fail_two(tmp_path / "store")
    capsys.readouterr()
    assert atlas_mod.cmd_atlas(args) == 1
    out = capsys.readouterr().out
    assert "0 computed, 9 from the store, 2 failed" in out
    assert "2 failed (2 of them failed records reused from the store)" in out
    assert "--retry-failed" in out
    doc = json.loads((tmp_path / "out" / "atlas.json").read_text())
    assert doc["stats"]["failed"] == 2 and doc["stats"]["failed_reused"] == 2
    assert "2 failed" in (tmp_path / "out" / "atlas.html").read_text()
    args.retry_failed = True
    assert atlas_mod.cmd_atlas(args) == 0
    assert ("2 computed (2 of them failed records of the store, computed again), 7 from the "
            "store, 0 failed") in capsys.readouterr().out


def test_failed_switch_solves_are_counted_with_their_reasons(fivebar, tmp_path, capsys,
                                                             in_process):
    """--max-iter 1: every switch solve fails. Before: exit 0, "0 failed", the energies null
    and no reason outside the Parquet records. Now each failed solve is counted
    (switch_failed, apart from unreachable cell modes), its reason is in the cell's
    switch_reason (atlas.json, --json), every payback that needs an unknown energy is null
    with a reason (the start's own mode too: it was 0.0), and the command exits 1."""
    atlas = run_atlas(fivebar, np.zeros(4), 3, None, THREADS, NO_ITER, quiet=True)
    st = atlas["stats"]
    assert st["failed"] == 0 and st["switch_solves"] > 0
    assert st["switch_failed"] == st["switch_solves"]
    modes = sum(len(c["reachable"]) for c in atlas["cells"])
    assert st["unreachable"] == modes - st["switch_solves"]
    for c in atlas["cells"]:
        assert all(e is None for e in c["switch_energy_J"].values())
        assert set(c["switch_reason"]) == set(c["switch_energy_J"])
        assert all(r.startswith(("not accepted: ", "refused: ")) for r in
                   c["switch_reason"].values())
        assert all(p is None for p in c["payback_s"].values())
        assert set(c["payback_reason"]) == set(c["payback_s"])
        if c["start_mode"] in c["payback_s"]:  # its own switch failed: no payback 0.0
            assert "switch energy into " + c["start_mode"] in \
                c["payback_reason"][c["start_mode"]]
    code = atlas_mod.cmd_atlas(_atlas_args(tmp_path, "--max-iter", "1", "--json"))
    captured = capsys.readouterr()
    assert code == 1
    cells = json.loads(captured.out)["cells"]
    with_reason = [c for c in cells if c.get("switch_reason")]
    assert len(with_reason) == sum(bool(c["switch_energy_J"]) for c in cells) > 0
    assert "Maximum_Iterations_Exceeded" in json.dumps(with_reason)
    assert f"{st['switch_failed']} of them failed" in captured.err
    doc = json.loads((tmp_path / "out" / "atlas.json").read_text())
    assert doc["stats"]["switch_failed"] == st["switch_failed"]
    assert [c.get("switch_reason") for c in doc["cells"]] == \
        [c.get("switch_reason") for c in cells]


def test_payback_keeps_its_meaning_where_the_energies_are_known():
    """The documented cases: (E[m] - E[m0]) / (P[m0] - P[m]), 0 for m0 and where switching
    costs no more; null with a reason for no saving, an unreachable m0, an unknown energy."""
    from fivebar_pin.batch.atlas import _payback

    power = {"a": 2.0, "b": 1.0, "c": 3.0}
    energy = {"a": 0.1, "b": 0.5, "c": 0.2}
    assert _payback("a", "a", power, energy, {}) == (0.0, None)
    assert _payback("b", "a", power, energy, {}) == (pytest.approx(0.4), None)
    assert _payback("b", "a", power, {"a": 0.6, "b": 0.5}, {}) == (0.0, None)
    value, why = _payback("c", "a", power, energy, {})
    assert value is None and why.startswith("no saving")
    value, why = _payback("b", "z", power, energy, {})
    assert value is None and "unreachable" in why
    value, why = _payback("b", "a", power, {"a": 0.1, "b": None}, {"b": "refused: X"})
    assert value is None and "switch energy into b is unknown" in why and "refused: X" in why
    value, why = _payback("a", "a", power, {"a": None}, {"a": "not accepted: Y"})
    assert value is None and "not accepted: Y" in why
    assert _payback("a", "a", power, {}, {}, switched=False) == (0.0, None)  # --no-switch


@pytest.mark.parametrize("kwargs, match", [
    (dict(q_start=np.rad2deg([0.1, 0.2, -0.3, 0.4])), "q_start is off the closure manifold"),
    (dict(q_start=np.zeros(2)), "q_start must be the 4 joint coordinates"),
    (dict(q_start=np.zeros(8)), "q_start must be the 4 joint coordinates"),
    (dict(q_start=np.full(4, np.nan)), "q_start contains NaN"),
    (dict(n=-2), r"n \(--grid\) must be an integer >= 1"),
    (dict(n=1.5), r"n \(--grid\) must be an integer >= 1"),
    (dict(n=0), r"n \(--grid\) must be an integer >= 1"),
    (dict(engine=None), "engine must be a fivebar_pin.batch.engine.Engine"),
    (dict(x_range=0.1), "x_range must be a pair"),
    (dict(x_range=(0.1, -0.1)), "x_range must satisfy MIN < MAX"),
    (dict(settings="fast"), "settings must be an AtlasSettings"),
])
def test_run_atlas_checks_its_inputs_up_front(fivebar, kwargs, match):
    """Each was accepted (every cell "ok" with null energies for an off-manifold start, a
    failed cell each for a wrong length) or raised a raw numpy/Python error."""
    args = dict(q_start=np.zeros(4), n=3, engine=THREADS, settings=STATICS) | kwargs
    q, n, engine, settings = (args.pop(k) for k in ("q_start", "n", "engine", "settings"))
    with pytest.raises(ProblemError, match=match):
        run_atlas(fivebar, q, n, None, engine, settings, quiet=True, **args)


@pytest.mark.parametrize("kwargs, match", [
    (dict(N=0), "AtlasSettings.N must be an integer >= 1"),
    (dict(Nc=11), "AtlasSettings.Nc must be an integer within 1..10"),
    (dict(horizon=-1), "AtlasSettings.horizon must be a positive number"),
    (dict(max_iter=2.5), "AtlasSettings.max_iter must be an integer >= 0"),
    (dict(time_limit_s=0), "AtlasSettings.time_limit_s must be a positive number"),
    (dict(switch="no"), "AtlasSettings.switch must be True or False"),
])
def test_atlas_settings_are_checked(kwargs, match):
    with pytest.raises(ProblemError, match=match):
        AtlasSettings(**kwargs)


def _sigint_handler() -> str:
    handler = signal.getsignal(signal.SIGINT)
    return "ignored" if handler == signal.SIG_IGN else repr(handler)


def test_local_worker_processes_ignore_sigint():
    """The worker processes of an Engine's LocalCluster ignore SIGINT (a terminal's Ctrl-C
    reaches the whole process group; each worker printed a KeyboardInterrupt traceback);
    this process keeps its own handler (Python's, unless it was started ignoring SIGINT,
    as a shell's background job is)."""
    before = signal.getsignal(signal.SIGINT)
    with Engine(workers=1).connect() as client:
        handler = client.submit(_sigint_handler, pure=False).result()
    assert handler == "ignored"
    assert signal.getsignal(signal.SIGINT) is before


def test_ctrl_c_on_the_process_group_prints_no_worker_traceback(tmp_path):
    """SIGINT to the atlas's whole process group (as Ctrl-C in a terminal): exit 130, the
    one-line message, no "Dask Worker process ... KeyboardInterrupt" traceback."""
    cmd = [sys.executable, "-m", "fivebar_pin.cli", "atlas", "--workers", "1", "--grid", "3",
           "--N", "10", "--out", str(tmp_path / "out"), "--store", str(tmp_path / "store")]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
                            start_new_session=True, preexec_fn=default_sigint)
    lines = []
    try:
        for line in proc.stderr:
            lines.append(line)
            if "cell 1/" in line:
                break
        time.sleep(0.5)  # inside the next cell's switch solves
        os.killpg(proc.pid, signal.SIGINT)
        _, rest = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    err = "".join(lines) + rest
    assert proc.returncode == 130, err
    assert "interrupted (SIGINT)" in err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err


def test_an_interrupt_while_the_figures_are_written_names_those_that_landed(
        fivebar, tmp_path, monkeypatch, capsys):
    """The audit: an atlas interrupted while writing its figures said "nothing else was
    written", with four heat-map files in --out. The files that landed (each whole) are now
    named, and called an incomplete set."""
    import argparse

    import fivebar_pin.result as result_module
    from fivebar_pin import cli
    from fivebar_pin.batch.atlas import write_figures

    atlas = run_atlas(fivebar, np.zeros(4), 2, None, THREADS, STATICS, quiet=True)
    real, calls = result_module.atomic_write, []

    def interrupted_third(path, write):
        calls.append(path)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(path, write)

    monkeypatch.setattr(result_module, "atomic_write", interrupted_third)
    written: list = []
    with pytest.raises(KeyboardInterrupt) as exc:
        write_figures(atlas, tmp_path / "out", written=written)
    assert written == calls[:2] and sorted(p.name for p in (tmp_path / "out").iterdir()) == \
        sorted(p.name for p in written)
    exc.value.files_written = [str(p) for p in written]
    note = cli._after_interrupt(argparse.Namespace(store="cells"), exc.value)
    assert note.startswith("the records finished so far are kept in --store cells")
    assert "2 figure files had been written before the interrupt" in note
    assert "incomplete set" in note and note.endswith("nothing else was written")
    assert cli._after_interrupt(argparse.Namespace(), KeyboardInterrupt()) == "nothing was written"
    # and through the command: `atlas` hands the landed files to the message (the cells
    # from above, as run_atlas would return them; the third file's write interrupted)
    import fivebar_pin.batch.atlas as atlas_module

    monkeypatch.setattr(atlas_module, "run_atlas", lambda *a, **k: atlas)
    calls.clear()
    code = cli.main(["atlas", "--grid", "2", "--no-switch", "--quiet", "--out",
                     str(tmp_path / "cli"), "--store", str(tmp_path / "store")])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert code == 130 and "2 figure files had been written before the interrupt" in err, err
    assert str(tmp_path / "cli" / "atlas_holding_power_W.png") in err


# ------------------------------------------------------------------ stop 16's atlas audit
REPO_MODELS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                           "models")


def _timed_out(problem, settings, **kw):
    """plan_switch as on a busy machine: every solve stopped by its wall-time limit."""
    import types

    return types.SimpleNamespace(accepted=False, summary={"status": "Maximum_WallTime_Exceeded"},
                                 rejection_reasons=["IPOPT: Maximum_WallTime_Exceeded"])


def _accepted(problem, settings, **kw):
    """plan_switch on an idle machine (a fixed energy: the cells stay fast)."""
    import types

    return types.SimpleNamespace(accepted=True, summary={"joule_energy_J": 0.25},
                                 rejection_reasons=[])


def test_retry_failed_computes_again_the_cells_whose_switch_solves_failed(
        tmp_path, capsys, monkeypatch, in_process):
    """The audit: `atlas --time-limit 0.05` failed 10 switch solves at the wall-time limit;
    with --retry-failed it said "0 computed, 4 from the store", the same 10 failures, exit 1,
    for good (docs/reliability.md promised --retry-failed computes it again). A rerun still
    reuses those cells (and says --retry-failed computes them again); --retry-failed
    computes exactly the cells with a failed switch solve again."""
    import fivebar_pin.planner as planner

    args = _atlas_args(tmp_path, "--grid", "2")
    monkeypatch.setattr(planner, "plan_switch", _timed_out)
    assert atlas_mod.cmd_atlas(args) == 1
    first = json.loads((tmp_path / "out" / "atlas.json").read_text())
    failing = sum(bool(c.get("switch_reason")) for c in first["cells"])
    assert first["stats"]["switch_failed"] == first["stats"]["switch_solves"] > 0
    assert 0 < failing < 4 and "Maximum_WallTime_Exceeded" in json.dumps(first["cells"])
    capsys.readouterr()
    monkeypatch.setattr(planner, "plan_switch", _accepted)
    assert atlas_mod.cmd_atlas(args) == 1  # reused: not computed again unasked
    out = capsys.readouterr().out
    assert "0 computed, 4 from the store" in out
    assert (f"the {first['stats']['switch_failed']} failed switch solves reused from the store "
            "were not computed again: --retry-failed") in out
    args.retry_failed = True
    assert atlas_mod.cmd_atlas(args) == 0
    out = capsys.readouterr().out
    assert (f"{failing} computed ({failing} of them cells of the store whose switch solves had "
            f"failed, computed again), {4 - failing} from the store, 0 failed") in out
    doc = json.loads((tmp_path / "out" / "atlas.json").read_text())
    assert doc["stats"]["switch_failed"] == 0 and doc["stats"]["retried_switch"] == failing
    assert all(e == 0.25 for c in doc["cells"] for e in c["switch_energy_J"].values())
    assert not any(rec.get("switch_reason") for rec in
                   map(TaskStore(tmp_path / "store", "cells").get,
                       TaskStore(tmp_path / "store", "cells").keys()))  # stored as computed


def _no_work(*args, **kwargs):
    raise AssertionError("a task ran (a cluster was started) for a refused input")


@pytest.mark.parametrize("model, what", [
    ("delta.urdf", "delta is spatial, 3 degrees of freedom, task coordinates (x, y, z)"),
    ("fourbar.urdf", "fourbar is planar, 1 degree of freedom, no output frame"),
])
def test_a_mechanism_the_atlas_cannot_map_is_refused_up_front(model, what, tmp_path, capsys,
                                                                monkeypatch):
    """The audit: `atlas --model models/delta.urdf` (and fourbar.urdf) computed every cell,
    exit 0, empty heat maps and `{}` cells, the reason ("task coordinates need 3 values",
    "no output frame") only inside the store. Now a ProblemError from run_atlas (library
    users get it too) and exit 2 from the command, before any task or cluster."""
    from fivebar_pin import cli
    from fivebar_pin.mechanism import Mechanism

    monkeypatch.setattr(atlas_mod, "run_tasks", _no_work)
    path = os.path.join(REPO_MODELS, model)
    mech = Mechanism.from_file(path)
    with pytest.raises(ProblemError, match="the atlas maps a 2-DOF planar closed chain with an "
                                           "output frame") as exc:
        run_atlas(mech, np.zeros(mech.nv), 2, None, THREADS, STATICS,
                  x_range=(-0.05, 0.05), y_range=(-0.05, 0.05), quiet=True)
    assert what in str(exc.value)
    code = cli.main(["atlas", "--model", path, "--grid", "2", "--x-range", "-0.05", "0.05",
                     "--y-range", "-0.05", "0.05", "--store", str(tmp_path / "store"),
                     "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith(f"fivebar-pin atlas: error: --model {path}: ") and what in err[0]
    assert not (tmp_path / "store").exists() and not (tmp_path / "out").exists()


def test_a_store_that_is_not_a_store_is_refused_up_front(fivebar, tmp_path, capsys,
                                                          monkeypatch):
    """The audit: `--store D` with D/cells a file failed with "File exists (D/cells)", exit
    1, after the first cell had been computed. Now refused before any work, exit 2, naming
    --store and the file (run_atlas: a ProblemError); so is a --store that is a file."""
    from fivebar_pin import cli

    monkeypatch.setattr(atlas_mod, "run_tasks", _no_work)
    (tmp_path / "cellsfile").mkdir()
    (tmp_path / "cellsfile" / "cells").write_text("not a directory")
    (tmp_path / "afile").write_text("not a directory")
    for store, bad in (("cellsfile", "cellsfile/cells"), ("afile", "afile"),
                       ("afile/sub", "afile")):
        where = tmp_path / store
        with pytest.raises(ProblemError, match=f"not a store of atlas cells: {tmp_path / bad} "
                                               "exists and is not a directory"):
            run_atlas(fivebar, np.zeros(4), 2, where, THREADS, STATICS, quiet=True)
        code = cli.main(["atlas", "--grid", "2", "--no-switch", "--quiet", "--store",
                         str(where), "--out", str(tmp_path / "out")])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1, err
        assert err[0].startswith(f"fivebar-pin atlas: error: --store {where}: not a store of "
                                 f"atlas cells: {tmp_path / bad} exists and is not a directory")
    assert (tmp_path / "cellsfile" / "cells").read_text() == "not a directory"


def test_a_read_only_store_is_read_back_when_it_holds_every_record(tmp_path, capsys,
                                                                   monkeypatch, in_process):
    """The audit: a read-only --store (an archived atlas) was refused, exit 2, even when it
    held every record. Now it is read back (exit 0, nothing computed); only when a cell
    needs computing is it refused, exit 2, before any work, saying how many and why. (The
    tests run as root, where a mode bit does not stop a write: the file system's refusal
    is simulated where the probes ask it, tempfile.TemporaryFile inside the store.)"""
    import errno
    import tempfile

    from fivebar_pin import cli

    args = _atlas_args(tmp_path, "--grid", "2", "--no-switch")
    assert atlas_mod.cmd_atlas(args) == 0
    store = tmp_path / "store"
    real = tempfile.TemporaryFile

    def read_only(*a, dir=None, **kw):
        if dir is not None and str(dir).startswith(str(store)):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS))
        return real(*a, dir=dir, **kw)

    monkeypatch.setattr(tempfile, "TemporaryFile", read_only)
    capsys.readouterr()
    assert atlas_mod.cmd_atlas(args) == 0
    assert "0 computed, 4 from the store, 0 failed" in capsys.readouterr().out
    monkeypatch.setattr(atlas_mod, "run_tasks", _no_work)
    code = cli.main(["atlas", "--grid", "3", "--no-switch", "--quiet", "--workers", "1",
                     "--store", str(store), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert (f"--store) {store}: cannot write in {store / 'cells'} (Read-only file system); "
            "9 of the 9 cells need computing (9 without a record)") in err[0]


def test_no_switch_writes_only_the_maps_it_computed(fivebar, tmp_path, capsys, in_process):
    """The audit: --no-switch wrote empty switch-energy and payback maps and said "4 heat
    maps". Now only the holding power and the best mode (the page and the summary say so),
    and the switch maps an earlier atlas had left in --out are removed (they would describe
    another atlas beside this one's atlas.json)."""
    out = tmp_path / "out"
    out.mkdir()
    for name in ("atlas_switch_energy_J.png", "atlas_payback_s.svg"):
        (out / name).write_bytes(b"an earlier atlas's map")
    assert atlas_mod.cmd_atlas(_atlas_args(tmp_path, "--grid", "2", "--no-switch")) == 0
    printed = capsys.readouterr().out
    assert "atlas.html (2 heat maps)\n" in printed
    assert ("holding power and best mode only: no switch solves (--no-switch), so no "
            "switch-energy or payback maps") in printed
    assert "removed 2 switch-energy and payback map files of an earlier atlas" in printed
    assert sorted(p.name for p in out.iterdir()) == [
        "atlas.html", "atlas.json", "atlas_best_mode.png", "atlas_best_mode.svg",
        "atlas_holding_power_W.png", "atlas_holding_power_W.svg"]
    html = (out / "atlas.html").read_text()
    assert html.count("data:image/png;base64,") == 2 and "no switch-energy or payback maps" in html


@pytest.fixture(scope="module")
def faked_switch_atlas(fivebar):
    """A 3 x 3 switch atlas whose solves are faked (fast): accepted with 0.25 J, except the
    solves into "--", refused at their time limit."""
    import fivebar_pin.planner as planner

    def plan(problem, settings, **kw):
        from fivebar_pin.modes import mode_kinematics

        labels = mode_kinematics(fivebar).labels(np.asarray(problem.x_goal)[:fivebar.nv])
        return (_timed_out if labels.working == (-1, -1) else _accepted)(problem, settings)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(planner, "plan_switch", plan)
        return run_atlas(fivebar, np.zeros(4), 3, None, THREADS, NO_ITER, quiet=True)


def test_every_empty_cell_of_a_map_is_explained(faked_switch_atlas):
    """The audit: white meant unreachable, unknown and undefined alike, with no legend, and
    the start mode's payback panel was a constant 0 on a +-0.1 colour scale. Now the start
    mode's payback is a category (no values, no colour scale), and each figure's legend
    names every category its cells show."""
    from fivebar_pin.batch.atlas import CATEGORIES, _category, _grid_values, map_figure

    atlas = faked_switch_atlas
    m0 = atlas["cells"][0]["start_mode"]
    assert np.isnan(_grid_values(atlas, "payback_s", m0)).all()
    seen = set()
    for what in ("holding_power_W", "switch_energy_J", "payback_s"):
        fig = map_figure(atlas, what)
        legend = {t.get_text() for lg in fig.legends for t in lg.get_texts()}
        modes = sorted({m for c in atlas["cells"] for m in c["reachable"]})
        for mode in modes:
            for c in atlas["cells"]:
                cat = _category(c, what, mode)
                if cat is None:
                    assert isinstance((c[what] or {}).get(mode), float)
                else:
                    seen.add(cat)
                    assert CATEGORIES[cat][1] in legend, (what, mode, cat)
        n_bars = len(fig.axes) - len(modes)
        if what == "payback_s":  # no colour bar for the start mode's panel
            assert n_bars == len(modes) - 1 - sum(
                np.isnan(_grid_values(atlas, what, m)).all() for m in modes if m != m0)
    assert {"unreachable", "unknown", "start", "no_saving"} <= seen


def test_colour_bar_labels_keep_clear_of_the_next_panel(faked_switch_atlas):
    """The audit: the colour bars' labels (W, J, s) and tick labels overlapped the next
    panel's tick labels (the old layout, redrawn, overlaps in each of the three maps)."""
    from fivebar_pin.batch.atlas import map_figure

    for what in ("holding_power_W", "switch_energy_J", "payback_s"):
        fig = map_figure(faked_switch_atlas, what)
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        bars = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
        panels = [ax for ax in fig.axes if ax not in bars]
        assert bars, what
        for bar in bars:
            for text in [bar.yaxis.label, *bar.get_yticklabels()]:
                if not text.get_text():
                    continue
                box = text.get_window_extent(renderer)
                for ax in panels:
                    assert not box.overlaps(ax.get_window_extent(renderer)), (what, text)
                    for tick in ax.get_yticklabels():
                        if tick.get_text():
                            assert not box.overlaps(tick.get_window_extent(renderer)), \
                                (what, text, tick)


def test_ctrl_c_before_any_record_says_nothing_was_stored(tmp_path, capsys, monkeypatch):
    """The audit: Ctrl-C before any record existed said the records were "kept in --store
    sj", with no store there. Now it says nothing was written; once the store holds records
    it still names them."""
    from fivebar_pin import cli

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(atlas_mod, "run_atlas", interrupted)
    argv = ["atlas", "--grid", "2", "--no-switch", "--quiet", "--out", str(tmp_path / "out"),
            "--store", str(tmp_path / "sj")]
    assert cli.main(argv) == 130
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "kept in --store" not in err and err.endswith("nothing was written"), err
    TaskStore(tmp_path / "sj", "cells").put("k" * 32, {"status": "ok"})
    assert cli.main(argv) == 130
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"the records finished so far are kept in --store {tmp_path / 'sj'}" in err, err
    # the message is the CLI's for every command with a store: a multi-start's, too
    args = cli.build_parser().parse_args(["switch", "--example", "1", "--starts", "2",
                                          "--store", str(tmp_path / "ms")])
    assert cli._after_interrupt(args, KeyboardInterrupt()) == "nothing was written"
    TaskStore(tmp_path / "ms", "starts").put("k" * 32, {"status": "ok"})
    assert "kept in --store" in cli._after_interrupt(args, KeyboardInterrupt())

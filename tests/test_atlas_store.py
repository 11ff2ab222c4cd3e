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

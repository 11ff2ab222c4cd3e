"""The mode atlas (fivebar_pin.batch.atlas) on a 3 x 3 grid: quantities, store, resumption
after a killed run, the CLI and its interrupt.

Dask runs on a LocalCluster of threads started and closed by each test (the CLI tests: one
small process cluster each). Switch solves on N = 10 keep a cell within a second or two.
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

from fivebar_pin.batch.atlas import (AtlasSettings, CellTask, atlas_json, cell_task,
                                     default_range, run_atlas, write_figures)
from fivebar_pin.batch.engine import Engine
from fivebar_pin.batch.multistart import ModelSpec
from fivebar_pin.batch.store import TaskStore
from fivebar_pin.examples import load_fivebar
from conftest import default_sigint

FAST = AtlasSettings(N=10, max_iter=100, time_limit_s=5.0)
THREADS = Engine(workers=1, processes=False)  # in-process: one worker thread (CasADi)
MODES = {"++", "+-", "-+", "--"}


@pytest.fixture(scope="module")
def fivebar():
    return load_fivebar()


@pytest.fixture(scope="module")
def atlas3(fivebar, tmp_path_factory):
    store = tmp_path_factory.mktemp("atlas_store")
    return run_atlas(fivebar, np.zeros(4), 3, store, THREADS, FAST, quiet=True), store


def test_atlas_cells_have_the_documented_quantities(atlas3):
    """9 cells in grid order; where a mode is reachable its holding power is positive, the
    best mode is the least holding power, payback is 0 in the start's own mode and follows
    (E[m] - E[m0]) / (P[m0] - P[m]) elsewhere."""
    atlas, _ = atlas3
    cells = atlas_json(atlas)["cells"]
    assert len(cells) == 9
    assert set(cells[0]) == {"x", "y", "holding_power_W", "best_mode", "switch_energy_J",
                             "payback_s", "start_mode"}
    # the start mode (the payback's no-switch alternative, payback 0) is in the JSON, and an
    # unreachable mode is absent from the per-mode dicts, not null (docs/conventions.md)
    assert {c["start_mode"] for c in cells} == {"+-"}
    for c, full in zip(cells, atlas["cells"], strict=True):
        reachable = {m for m, ok in full["reachable"].items() if ok}
        for key in ("holding_power_W", "switch_energy_J", "payback_s"):
            assert set(c[key]) == reachable, (key, c)
    xs = sorted({c["x"] for c in cells})
    assert len(xs) == 3 and [c["x"] for c in cells[:3]] == xs  # row by row, x inner
    full = atlas["cells"]
    reached = [c for c in full if c["holding_power_W"]]
    assert 3 <= len(reached) < 9  # the corners of the box are outside the workspace
    n_switch = 0
    for c in reached:
        assert set(c["holding_power_W"]) <= MODES
        assert all(p > 0 for p in c["holding_power_W"].values())
        power = c["holding_power_W"]
        assert c["best_mode"] == min(power, key=power.get)
        m0 = c["start_mode"]
        for m, pay in c["payback_s"].items():
            e, e0 = c["switch_energy_J"].get(m), c["switch_energy_J"].get(m0)
            if m == m0:
                assert pay == 0.0
            elif pay is not None:
                assert power[m] < power[m0]
                assert pay == pytest.approx(max(0.0, (e - e0) / (power[m0] - power[m])))
        n_switch += sum(v is not None for v in c["switch_energy_J"].values())
    assert n_switch >= 4  # accepted switch solves in several cells and modes
    assert all(c["status"] == "ok" for c in full)


def test_start_cell_matches_statics(fivebar):
    """The cell at the start's own end-effector point: holding power in the start's mode
    equals the Joule power of the static torques at q_I (README: tau_I = [-0.453, 0.135]
    Nm, so 0.223 W)."""
    from fivebar_pin import fivebar as fb
    from fivebar_pin.dynamics import SymbolicDynamics

    p = fb.end_effector(np.zeros(4))
    task = CellTask(ModelSpec.of(fivebar), float(p[0]), float(p[1]), (0.0,) * 4,
                    AtlasSettings(switch=False))
    rec = cell_task(task)
    tau, _ = SymbolicDynamics(fivebar).static_torques(np.zeros(4))
    assert rec["holding_power_W"][rec["start_mode"]] == pytest.approx(float(tau @ tau),
                                                                       rel=1e-9)
    assert rec["holding_power_W"][rec["start_mode"]] == pytest.approx(0.223, abs=2e-3)
    assert rec["switch_energy_J"] == {}
    assert rec["payback_s"][rec["start_mode"]] == 0.0


def test_second_run_reuses_the_store(fivebar, atlas3):
    atlas, store = atlas3
    again = run_atlas(fivebar, np.zeros(4), 3, store, THREADS, FAST, quiet=True)
    assert again["stats"]["reused"] == 9 and again["stats"]["computed"] == 0
    assert atlas_json(again) == atlas_json(atlas)
    assert len(TaskStore(store, "cells").keys()) == 9


def test_deleted_cells_are_the_only_ones_recomputed(fivebar, atlas3, tmp_path):
    import shutil

    atlas, store = atlas3
    copy = tmp_path / "store"
    shutil.copytree(store, copy)
    cells = TaskStore(copy, "cells")
    for key in cells.keys()[:3]:
        cells.path(key).unlink()
    again = run_atlas(fivebar, np.zeros(4), 3, copy, THREADS, FAST, quiet=True)
    assert again["stats"]["computed"] == 3 and again["stats"]["reused"] == 6
    assert atlas_json(again) == atlas_json(atlas)


# the settings of FAST (the resumed run must find the killed run's records)
KILLED_RUN = """
import sys, numpy as np
from fivebar_pin.examples import load_fivebar
from fivebar_pin.batch.atlas import AtlasSettings, run_atlas
from fivebar_pin.batch.engine import Engine
run_atlas(load_fivebar(), np.zeros(4), 3, sys.argv[1], Engine(workers=1, processes=False),
          AtlasSettings(N=10, max_iter=100, time_limit_s=5.0), quiet=True)
"""


def test_resumption_after_a_killed_run(fivebar, tmp_path):
    """SIGKILL an atlas run once two cells are stored: the next run reads those (whole:
    every record readable) and computes exactly the missing ones."""
    proc = subprocess.Popen([sys.executable, "-c", KILLED_RUN, str(tmp_path)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    cells = TaskStore(tmp_path, "cells")
    try:
        deadline = time.monotonic() + 240
        while len(cells.keys()) < 2 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    done = cells.keys()
    assert 2 <= len(done) < 9, "the run finished before it could be killed"
    assert all(cells.get(k) is not None for k in done)
    resumed = run_atlas(fivebar, np.zeros(4), 3, tmp_path, THREADS, FAST, quiet=True)
    assert resumed["stats"]["reused"] == len(done)
    assert resumed["stats"]["computed"] == 9 - len(done)


def test_figures_and_page(atlas3, tmp_path):
    atlas, _ = atlas3
    paths = write_figures(atlas, tmp_path)
    names = sorted(p.name for p in paths)
    assert "atlas.html" in names and "atlas_best_mode.png" in names
    assert sum(n.endswith(".svg") for n in names) == 4
    html = (tmp_path / "atlas.html").read_text()
    assert html.count("data:image/png;base64,") == 4


def test_default_range_is_the_workspace(fivebar):
    """The default box holds every reachable point of the five-bar (tested on a fine grid
    of the reach disc): points just outside it have no inverse kinematics."""
    from fivebar_pin import fivebar as fb

    (x0, x1), (y0, y1) = default_range(fivebar)
    assert x0 < 0 < x1 and y0 < y1
    for x in np.linspace(x0 - 0.02, x0 - 1e-4, 5):
        for y in np.linspace(y0, y1, 25):
            assert not fb.inverse_kinematics([x, y])


def test_cli_atlas_json_and_interrupt(tmp_path):
    """fivebar-pin atlas --grid 2 --no-switch --workers 1 --json: the documented JSON; then a
    switch atlas interrupted by SIGINT after its first cell exits 130 and leaves no worker
    process behind."""
    base = [sys.executable, "-m", "fivebar_pin.cli", "atlas", "--workers", "1",
            "--out", str(tmp_path / "out"), "--store", str(tmp_path / "store")]
    proc = subprocess.run(base + ["--grid", "2", "--no-switch", "--json", "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    cells = json.loads(proc.stdout)["cells"]
    assert len(cells) == 4 and all("holding_power_W" in c for c in cells)
    assert (tmp_path / "out" / "atlas.html").is_file()
    slow = subprocess.Popen(base + ["--grid", "4", "--N", "6"], stderr=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, text=True, start_new_session=True,
                            preexec_fn=default_sigint)
    try:
        for line in slow.stderr:
            if "cell 1/" in line:
                break
        slow.send_signal(signal.SIGINT)
        code = slow.wait(timeout=120)
        rest = slow.stderr.read()
    finally:
        if slow.poll() is None:
            os.killpg(slow.pid, signal.SIGKILL)
    assert code == 130
    # the cancelled tasks' workers log nothing (distributed's "... ended with
    # CancelledError" warning is filtered in them), and no traceback
    assert "CancelledError" not in rest and "Traceback" not in rest, rest
    assert "interrupted (SIGINT)" in rest
    deadline = time.monotonic() + 30  # worker processes end with their nanny, shortly after
    while time.monotonic() < deadline:
        left = subprocess.run(["pgrep", "-g", str(slow.pid)], capture_output=True, text=True)
        if not left.stdout.strip():
            break
        time.sleep(0.5)
    assert left.stdout.strip() == "", f"processes left behind: {left.stdout}"


def test_a_long_reason_is_cut_at_a_word_and_marked():
    """A cell's reasons are kept to 300 characters; they had been cut mid-word ("the
    torques do not produce the pl"), and a payback reason quoting one ended in "the )"."""
    from fivebar_pin.batch.atlas import clipped

    text = "not accepted: re-simulation: " + "the torques do not produce the planned motion " * 9
    out = clipped(text)
    assert len(out) <= 300 and out.endswith(" ...")
    assert text.startswith(out[:-4]) and text[len(out) - 4] == " "  # a whole word before
    assert clipped("short reason") == "short reason"

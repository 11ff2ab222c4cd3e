"""Mode atlas: over a grid of end-effector points, is it worth switching modes to hold a load?

For every cell (x, y) [m] of a grid and every output (working) mode of the mechanism's legs
(the five-bar: the paper's (s_A, s_B), labels "++", "+-", "-+", "--"):

- ``reachable``: the inverse kinematics has a solution in that mode (on the start's input
  mode if there is one there, else on any);
- ``holding_power_W``: the Joule power (R/Kt^2) tau^T tau [W] of the static holding torques
  (Eq. 8 with x_dot = 0) there;
- ``best_mode``: the reachable mode of least holding power;
- ``switch_energy_J``: the Joule energy [J] of the planned transfer from the atlas's start
  configuration (at rest) to the cell in that mode (an accepted :func:`plan_switch` on a
  coarse mesh, ``AtlasSettings.N``); None where the solve was refused or not accepted,
  and then ``switch_reason[mode]`` says why (a failed switch solve, counted in the stats'
  ``switch_failed``; an unreachable mode is not a switch solve, it is counted in
  ``unreachable``);
- ``payback_s``: how long holding in that mode must last before switching into it pays:
  (E[m] - E[m0]) / (P[m0] - P[m]) [s], with m0 the start's own output mode at the cell (the
  no-switch alternative). 0 for m0 itself and where switching costs no more than going
  there in m0. None where it is not defined, and then ``payback_reason[mode]`` says which
  case: m does not save holding power (P[m] >= P[m0]); m0 is unreachable at the cell; or a
  switch energy it needs, E[m] or E[m0], is unknown (that switch solve failed; m0's own
  payback is None too when E[m0] is unknown). Without switch solves
  (``AtlasSettings.switch`` False) only m0 has a payback, 0.

Each cell is one pure task (:func:`cell_task`) keyed by the SHA-256 of its inputs; records
go to a :class:`~.store.TaskStore` (``DIR/cells/<key>.parquet``) as they finish, so an
interrupted or repeated atlas resumes and recomputes nothing done; a cell that fails is
recorded with its reason, reused by the next run and counted as failed there too, and so is
a cell with a failed switch solve (``run_atlas(retry_failed=True)``, ``atlas
--retry-failed``, computes either again: a solve stopped by its time limit on a busy machine
is not failed for good). The inputs are checked up front, before any cluster starts
(ProblemError naming the argument): the mechanism, the start on the closure manifold, the
grid, the settings and the store (a directory whose ``cells/`` is a directory; writable
when some cell needs computing, so a read-only store holding every record is read back).
The mechanism is any 2-DOF planar closed chain with an output frame and mode kinematics
(:func:`fivebar_pin.modes.mode_kinematics`, :func:`check_mechanism`); the grid range defaults
to the paper's five-bar reach and must be given for other mechanisms.
"""

from __future__ import annotations

import itertools
import json
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .engine import Engine, is_failed, reusable, run_tasks, stderr_progress
from .multistart import ModelSpec
from .store import TaskStore, finite_or_none, task_key

VERSION = 2  # of the cell record; bump when cell_task's meaning changes
# 2: switch_reason and payback_reason; payback None where a switch energy it needs is unknown


@dataclass(frozen=True)
class AtlasSettings:
    """What every cell computes.

    Attributes:
        N: elements of the switch solves (coarse: 2500 solves for a 25 x 25 grid).
        Nc: collocation points per element.
        horizon: T [s] of the switch.
        switch: plan the switch energies (False: kinematics and statics only).
        max_iter: IPOPT iterations per switch solve.
        time_limit_s: per switch solve [s].
    """

    N: int = 20
    Nc: int = 4
    horizon: float = 1.5
    switch: bool = True
    max_iter: int = 500
    time_limit_s: float = 30.0

    def __post_init__(self):
        """ProblemError naming the field for a value no cell could use (numbers are kept
        as plain int / float, so that the store key does not depend on their type)."""
        from ..checks import check_flag, check_integer, check_number
        from ..ocp.transcription import MAX_NC

        for name, value in (("N", check_integer("AtlasSettings.N", self.N, 1)),
                            ("Nc", check_integer("AtlasSettings.Nc", self.Nc, 1, MAX_NC)),
                            ("horizon", check_number("AtlasSettings.horizon", self.horizon,
                                                     what="a positive number of seconds")),
                            ("switch", check_flag("AtlasSettings.switch", self.switch)),
                            ("max_iter", check_integer("AtlasSettings.max_iter",
                                                       self.max_iter, 0)),
                            ("time_limit_s", check_number(
                                "AtlasSettings.time_limit_s", self.time_limit_s,
                                what="a positive number of seconds"))):
            object.__setattr__(self, name, value)


@dataclass(frozen=True)
class CellTask:
    """Everything one cell needs; :meth:`key` hashes all of it."""

    model: ModelSpec
    x: float
    y: float
    q_start: tuple[float, ...]
    settings: AtlasSettings
    version: int = VERSION

    def key(self) -> str:
        return task_key(self)


def mode_label(working) -> str:
    """(+1, -1) -> "+-"."""
    return "".join("+" if s > 0 else "-" for s in working)


def _modes_of(mech):
    from ..modes import mode_kinematics

    kin = mode_kinematics(mech)
    return kin, [tuple(m) for m in itertools.product((1, -1), repeat=len(kin.legs))]


def check_mechanism(mechanism, what: str = "mechanism"):
    """The mode kinematics of ``mechanism`` if the atlas can map it: a planar closed chain
    with 2 degrees of freedom and an output frame, whose legs' inverse kinematics take the 2
    task coordinates (x, y) of a grid cell. ProblemError naming ``what`` and saying what
    this mechanism is otherwise (a spatial Delta's cells all needed (x, y, z); a four-bar
    without output frame had every cell empty: both had been "computed" to an empty atlas
    and exit 0)."""
    from ..errors import FivebarPinError, ProblemError

    name = getattr(mechanism, "name", "?")
    try:
        kin = _modes_of(mechanism)[0]
    except FivebarPinError as exc:
        raise ProblemError(f"{what}: the atlas cannot map {name} (no mode kinematics: "
                           f"{exc})") from None
    dof = mechanism.nv - mechanism.n_constraints
    planar = mechanism.plane_normal is not None
    labels = tuple(kin.task_labels)
    if planar and dof == 2 and kin.legs and len(labels) == 2:
        return kin
    is_ = [f"{'planar' if planar else 'spatial'}", f"{dof} degree{'s' if dof != 1 else ''} "
           "of freedom"]
    if not kin.legs:
        why = getattr(kin, "no_legs_reason", "") or "no legs to an output"
        is_.append("no output frame" if why.startswith("no output frame")
                   else f"no legs to an output ({why})")
    else:
        is_.append(f"task coordinates ({', '.join(lbl.split(' ')[0] for lbl in labels)})")
    raise ProblemError(f"{what}: the atlas maps a 2-DOF planar closed chain with an output "
                       f"frame over a grid of (x, y) points; {name} is " + ", ".join(is_))


def cell_task(task: CellTask) -> dict:
    """One cell of the atlas (pure; see the module docstring for the quantities)."""
    from ..dynamics import SymbolicDynamics
    from ..errors import FivebarPinError
    from ..ocp.problem import SwitchProblem
    from ..ocp.solve import SolverOptions
    from ..ocp.transcription import TranscriptionSettings
    from ..planner import plan_switch

    t0 = time.perf_counter()
    mech = task.model.load()
    kin, modes = _modes_of(mech)
    dyn = SymbolicDynamics(mech)
    q0 = np.asarray(task.q_start, float)
    start_labels = kin.labels(q0)
    m0 = mode_label(start_labels.working)
    point = np.array([task.x, task.y])
    reachable, power, energy, reasons, configs = {}, {}, {}, {}, {}
    switch_reason = {}
    for mode in modes:
        label = mode_label(mode)
        q = None
        for assembly in (start_labels.assembly, None):
            try:
                q = kin.inverse_kinematics(point, working=mode, assembly=assembly, q_ref=q0)
                break
            except FivebarPinError as exc:
                reasons[label] = clipped(str(exc))
        reachable[label] = q is not None
        if q is None:
            continue
        reasons.pop(label, None)
        configs[label] = q
        tau, _ = dyn.static_torques(q)
        power[label] = finite_or_none(float(tau @ tau))
    settings = TranscriptionSettings(N=task.settings.N, Nc=task.settings.Nc)
    options = SolverOptions(max_iter=task.settings.max_iter, progress=False)
    if task.settings.switch:
        for label, q in configs.items():
            try:
                problem = SwitchProblem(mech, np.r_[q0, np.zeros(mech.nv)],
                                        np.r_[q, np.zeros(mech.nv)], task.settings.horizon)
                result = plan_switch(problem, settings, options=options, quiet=True,
                                     time_limit_s=task.settings.time_limit_s)
            except FivebarPinError as exc:
                energy[label] = None
                switch_reason[label] = clipped(f"refused: {type(exc).__name__}: {exc}")
                continue
            energy[label] = (finite_or_none(result.summary["joule_energy_J"])
                             if result.accepted else None)
            if energy[label] is None:
                why = "; ".join(result.rejection_reasons) or (
                    "its Joule energy is not finite" if result.accepted
                    else result.summary.get("status", "not accepted"))
                switch_reason[label] = clipped(f"not accepted: {why}")
    best = min((lbl for lbl in power if power[lbl] is not None), key=lambda lbl: power[lbl],
               default=None)
    payback, payback_reason = {}, {}
    for label in power:
        payback[label], why = _payback(label, m0, power, energy, switch_reason,
                                       task.settings.switch)
        if why:
            payback_reason[label] = why
    return {"x": task.x, "y": task.y, "status": "ok", "start_mode": m0,
            "reachable": reachable, "holding_power_W": power, "best_mode": best,
            "switch_energy_J": energy, "switch_reason": switch_reason, "payback_s": payback,
            "payback_reason": payback_reason, "reasons": reasons,
            "time_s": time.perf_counter() - t0}


def clipped(text: str, limit: int = 300) -> str:
    """``text`` in at most ``limit`` characters for a cell's record: cut at a word boundary
    and marked with " ..." when it is longer (a reason cut mid-word had read "the torques
    do not produce the pl")."""
    if len(text) <= limit:
        return text
    head = text[: limit - 4]
    cut = head.rfind(" ")
    return (head[:cut] if cut > limit // 2 else head).rstrip(" ,;:(") + " ..."


def _payback(m, m0, power, energy, switch_reason, switched: bool = True):
    """(payback [s] or None, None or the reason it is None): see the module docstring."""
    def unknown(mode):
        return (f"the switch energy into {mode} is unknown (its switch solve "
                f"{switch_reason.get(mode, 'failed')})")

    p, p0 = power.get(m), power.get(m0)
    if m == m0:
        if p0 is None:
            return None, f"the holding power in the start's mode {m0} is unknown"
        if switched and energy.get(m0) is None:
            return None, unknown(m0)
        return 0.0, None
    if p0 is None:
        return None, (f"the start's mode {m0} is unreachable here (no no-switch "
                      "alternative to compare with)")
    if p is None:
        return None, f"the holding power in {m} is unknown"
    if p >= p0:
        return None, (f"no saving: holding in {m} takes {p:.4g} W, in the start's mode {m0} "
                      f"{p0:.4g} W")
    if not switched:
        return None, "no switch solves (AtlasSettings.switch False, atlas --no-switch)"
    e, e0 = energy.get(m), energy.get(m0)
    if e is None or e0 is None:
        return None, "; ".join(unknown(mode) for mode, v in ((m, e), (m0, e0)) if v is None)
    return max(0.0, (e - e0) / (p0 - p)), None


# ---------------------------------------------------------------------- the grid
def default_range(mechanism, samples: int = 121) -> tuple[tuple[float, float], tuple[float, float]]:
    """(x range, y range) [m] of the paper's five-bar's workspace: the bounding box of the
    points of a ``samples`` x ``samples`` grid over the disc P can reach around A0
    (l_A0C + l_CP) that have an inverse-kinematics solution, padded by one sample."""
    from .. import fivebar as fb
    from ..errors import ProblemError
    from ..examples import is_paper_fivebar

    if not is_paper_fivebar(mechanism):
        raise ProblemError("atlas: give --x-range and --y-range for this mechanism (the "
                           "default range is the paper's five-bar's)")
    g = fb.PAPER_GEOMETRY
    reach = g.l_A0C + g.l_CP
    xs = g.A0[0] + np.linspace(-reach, reach, samples)
    ys = g.A0[1] + np.linspace(-reach, reach, samples)
    ok = np.array([[bool(fb.inverse_kinematics([x, y])) for x in xs] for y in ys])
    iy, ix = np.nonzero(ok)
    step = xs[1] - xs[0]
    return ((float(xs[ix.min()] - step), float(xs[ix.max()] + step)),
            (float(ys[iy.min()] - step), float(ys[iy.max()] + step)))


def grid_points(x_range, y_range, n: int) -> list[tuple[float, float]]:
    """n x n cell centres [m], row by row (y outer, x inner)."""
    xs = np.linspace(*x_range, n + 1)
    ys = np.linspace(*y_range, n + 1)
    cx, cy = (xs[:-1] + xs[1:]) / 2, (ys[:-1] + ys[1:]) / 2
    return [(float(x), float(y)) for y in cy for x in cx]


def _check_range(name: str, value):
    """None or (MIN, MAX) [m], finite, MIN < MAX, as a tuple of floats."""
    from ..checks import check_pair
    from ..errors import ProblemError

    if value is None:
        return None
    lo, hi = check_pair(name, value, "a pair (MIN, MAX) of numbers [m] or None")
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ProblemError(f"{name} must satisfy MIN < MAX (finite, [m]), got ({lo}, {hi})")
    return lo, hi


def check_start(mechanism, q_start, settings: AtlasSettings | None = None) -> np.ndarray:
    """``q_start`` as a float array, checked as :class:`~fivebar_pin.ocp.problem.SwitchProblem`
    checks a boundary state: (nv,) finite entries, on the closure manifold within
    MANIFOLD_TOL, within the model's limits (when ``settings`` plans switches); ProblemError
    naming ``q_start`` otherwise (not one failed cell, or one refused switch, per cell)."""
    from ..checks import describe_value
    from ..errors import ProblemError
    from ..ocp.problem import MANIFOLD_TOL, SwitchProblem

    n = mechanism.nv
    try:
        q = np.array(q_start, dtype=float)
    except (TypeError, ValueError):
        q = None
    if q is None or q.shape != (n,):
        raise ProblemError(f"q_start must be the {n} joint coordinates of {mechanism.name} "
                           f"(Pinocchio order), got {describe_value(q_start)}")
    if not np.all(np.isfinite(q)):
        raise ProblemError(f"q_start contains NaN or inf: {q.tolist()}")
    gap = float(np.max(np.abs(mechanism.closure_residual(q)), initial=0.0))
    if gap > MANIFOLD_TOL:
        raise ProblemError(f"q_start is off the closure manifold by {gap:.3g} m (|eta|, "
                           f"tolerance {MANIFOLD_TOL:g} m; angles in radians?): project it "
                           f"first (atlas --from does), q_start = {q.tolist()}")
    if settings is not None and settings.switch:
        x = np.r_[q, np.zeros(n)]
        try:  # the checks every cell's switch problem would make of its start
            SwitchProblem(mechanism, x, x, settings.horizon)
        except ProblemError as exc:
            raise ProblemError(f"q_start: {exc}") from None
    return q


class _CellStore(TaskStore):
    """An atlas's cell records (``DIR/cells``), read once by :meth:`load` before anything is
    computed, so that :func:`run_atlas` knows what needs computing before any cluster starts
    (and refuses a store it cannot write to only then: a read-only store that holds every
    record is read back). :meth:`get` then answers from what was read and hides the records
    to compute again: with ``retry_failed``, a cell whose switch solves failed (a solve
    refused or not accepted, e.g. at its time limit on a busy machine) is computed again,
    as a failed cell is (run_tasks, which sees that one's failed status itself)."""

    def __init__(self, root):
        super().__init__(root, "cells")
        self.read: dict[str, dict] = {}  # key -> its record in the store
        self.missing: list[str] = []     # keys without a (readable) record
        self.retry: list[str] = []       # failed records, to compute again (retry_failed)
        self.redo: list[str] = []        # records with failed switch solves, likewise
        self._loaded = False

    def load(self, keys, retry_failed: bool) -> None:
        for key in keys:
            rec = TaskStore.get(self, key)
            if rec is None or not reusable(rec):  # none, or another code's internal error
                self.missing.append(key)
                continue
            self.read[key] = rec
            if retry_failed and is_failed(rec):
                self.retry.append(key)
            elif retry_failed and rec.get("switch_reason"):
                self.redo.append(key)
        self._redo = set(self.redo)
        self._loaded = True

    def get(self, key: str) -> dict | None:
        if not self._loaded:
            return super().get(key)
        return None if key in self._redo else self.read.get(key)

    def reused(self) -> list[str]:
        """The keys whose record of the store is the run's (not computed again)."""
        again = self._redo | set(self.retry)
        return [k for k in self.read if k not in again]


def run_atlas(mechanism, q_start: np.ndarray, n: int, store_dir: str | Path | None,
              engine: Engine, settings: AtlasSettings = AtlasSettings(),
              x_range=None, y_range=None, quiet: bool = False,
              retry_failed: bool = False) -> dict:
    """Compute (or read from the store) every cell of an n x n grid; returns
    ``{"cells": [...], "grid": {...}, "stats": {...}}`` with the cells in grid order.

    Stats: those of :func:`~.engine.run_tasks` (``failed`` counts every failed cell, read
    from the store or computed; ``failed_reused`` those read from the store; ``retried``
    the failed records computed again), and over the cells: ``switch_solves`` (planned),
    ``switch_failed`` (refused or not accepted, each with its ``switch_reason``),
    ``switch_failed_reused`` (those of them in records read from the store, not computed
    again), ``retried_switch`` (cells of the store computed again for their failed switch
    solves, ``retry_failed``), ``unreachable`` (cell modes without inverse kinematics).

    ``retry_failed``: compute again the cells whose stored record is failed and those whose
    record has a failed switch solve (by default they are reused, as every record, and
    counted as failed). ProblemError, before any work (before any cluster starts), for an
    argument of the wrong type or range (see :func:`check_start` for ``q_start``), a
    mechanism the atlas cannot map (:func:`check_mechanism`), a ``store_dir`` that is not
    a store (a file, or a file where its ``cells/`` directory goes), or a store that cannot
    be written to while some cell needs computing (a read-only store holding every record
    is read).
    """
    from ..checks import check_flag, check_instance, check_integer, describe_value
    from ..errors import ProblemError
    from ..mechanism import Mechanism
    from .engine import Engine as EngineClass  # the class, whatever the module's name holds

    check_instance("mechanism", mechanism, Mechanism,
                   what="a Mechanism (Mechanism.from_file(...))")
    check_mechanism(mechanism)
    check_instance("settings", settings, AtlasSettings, what="an AtlasSettings")
    check_instance("engine", engine, EngineClass,
                   what="a fivebar_pin.batch.engine.Engine (e.g. Engine(workers=2))")
    n = check_integer("n (--grid)", n, 1, what="an integer >= 1 (n x n cells)")
    check_flag("quiet", quiet)
    check_flag("retry_failed", retry_failed)
    if store_dir is not None and not isinstance(store_dir, (str, os.PathLike)):
        raise ProblemError(f"store_dir must be a directory path or None, got "
                           f"{describe_value(store_dir)}")
    store = _CellStore(store_dir) if store_dir is not None else None
    if store is not None and (problem := store.layout_problem()) is not None:
        raise ProblemError(f"store_dir (--store) {store.root}: not a store of atlas cells: "
                           f"{problem}")
    x_range, y_range = _check_range("x_range", x_range), _check_range("y_range", y_range)
    q_start = check_start(mechanism, q_start, settings)
    if x_range is None or y_range is None:
        dx, dy = default_range(mechanism)
        x_range, y_range = x_range or dx, y_range or dy
    try:
        model = ModelSpec.of(mechanism)
    except ValueError as exc:
        raise ProblemError(str(exc)) from None
    tasks = {}
    for x, y in grid_points(x_range, y_range, n):
        task = CellTask(model, x, y, tuple(map(float, q_start)), settings)
        tasks[task.key()] = task
    if store is not None:  # read once, up front: what needs computing, before any cluster
        store.load(tasks, retry_failed)
        need = len(store.missing) + len(store.retry) + len(store.redo)
        if need and (problem := store.write_problem()) is not None:
            parts = ([f"{len(store.missing)} without a record"] if store.missing else []) + (
                [f"{len(store.retry)} failed, to compute again (retry_failed)"]
                if store.retry else []) + (
                [f"{len(store.redo)} with failed switch solves, to compute again "
                 "(retry_failed)"] if store.redo else [])
            raise ProblemError(
                f"store_dir (--store) {store.root}: {problem}; {need} of the {len(tasks)} "
                f"cells need computing ({', '.join(parts)}), and their records could not be "
                "kept: give a writable store directory" + (
                    f" (a copy of this one resumes from its {len(store.read)} records)"
                    if store.read else ""))

    def describe(rec):
        if rec.get("status") == "failed":
            return f"failed: {rec.get('reason', '')[:80]}"
        failed = len(rec.get("switch_reason") or {})
        return (f"({rec['x']:.3f}, {rec['y']:.3f}) m: best mode {rec.get('best_mode')}, "
                f"{sum(bool(v) for v in rec.get('reachable', {}).values())} modes reachable"
                + (f", {failed} switch solve(s) failed" if failed else ""))

    progress = None if quiet else stderr_progress("cell", describe)
    records, stats = run_tasks(cell_task, tasks, store, engine, progress, prefix="cell",
                               retry_failed=retry_failed)
    cells = []
    for key, task in tasks.items():
        rec = dict(records[key])
        rec.setdefault("x", task.x)
        rec.setdefault("y", task.y)
        cells.append(rec)
    ok = [c for c in cells if c.get("status") != "failed"]
    reused = store.reused() if store is not None else []
    stats.update(
        switch_solves=sum(len(c.get("switch_energy_J") or {}) for c in ok),
        switch_failed=sum(len(c.get("switch_reason") or {}) for c in ok),
        switch_failed_reused=sum(len(records[k].get("switch_reason") or {}) for k in reused
                                 if not is_failed(records[k])),
        retried_switch=len(store.redo) if store is not None else 0,
        unreachable=sum(not v for c in ok for v in (c.get("reachable") or {}).values()))
    return {"cells": cells, "grid": {"n": n, "x_range_m": list(x_range),
                                     "y_range_m": list(y_range), "settings": asdict(settings)},
            "stats": stats}


def atlas_json(atlas: dict, reasons: bool = False) -> dict:
    """The documented JSON: ``{"cells": [{"x", "y", "holding_power_W", "best_mode",
    "switch_energy_J", "payback_s", "start_mode"}]}`` (plus status and reason of failed
    cells). The per-mode dicts hold the modes reachable at the cell only (an unreachable
    mode is absent, not null; a null is a reachable mode's unknown or undefined value);
    ``start_mode`` is the start's own output mode, the no-switch alternative the payback
    compares with (its payback is 0). ``reasons`` (what ``atlas --json`` and atlas.json
    give): also, in the cells that have any, ``switch_reason`` ({mode: why its switch
    solve was refused or not accepted, its energy null}) and ``payback_reason`` ({mode: why
    its payback is null})."""
    keys = ("x", "y", "holding_power_W", "best_mode", "switch_energy_J", "payback_s",
            "start_mode")
    cells = []
    for c in atlas["cells"]:
        entry = {k: c.get(k) for k in keys}
        for k in ("switch_reason", "payback_reason") if reasons else ():
            if c.get(k):
                entry[k] = c[k]
        if c.get("status") == "failed":
            entry.update(status="failed", reason=c.get("reason"))
        cells.append(entry)
    return {"cells": cells}


def summary_lines(atlas: dict) -> list[str]:
    """What the atlas command prints about its counts (also the page's first paragraph):
    cells computed / from the store / failed, failed records reused, switch solves failed,
    unreachable cell modes."""
    st = atlas["stats"]
    n = atlas["grid"]["n"]
    failed = st.get("failed", 0)
    reused_failed = st.get("failed_reused", 0)
    retried = st.get("retried", 0)
    retried_switch = st.get("retried_switch", 0)
    again = ([f"{retried} of them failed records of the store"] if retried else []) + (
        [f"{retried_switch} of them cells of the store whose switch solves had failed"]
        if retried_switch else [])
    head = (f"{n} x {n} cells: {st.get('computed', 0)} computed"
            + (f" ({'; '.join(again)}, computed again)" if again else "")
            + f", {st.get('reused', 0)} from the store, {failed} failed")
    if reused_failed:
        head += f" ({reused_failed} of them failed records reused from the store)"
    switch_reused = st.get("switch_failed_reused", 0)
    if "switch_solves" in st and atlas["grid"]["settings"].get("switch", True):
        head += (f"; {st['switch_solves']} switch solves, {st['switch_failed']} of them "
                 "failed (refused or not accepted"
                 + (f"; {switch_reused} of them in records reused from the store"
                    if switch_reused else "")
                 + f"); {st['unreachable']} cell modes unreachable")
    lines = [head]
    if reused_failed:
        lines.append(f"the {reused_failed} failed records reused from the store were not "
                     "computed again: --retry-failed (run_atlas(retry_failed=True)) computes "
                     "them again")
    if switch_reused:
        lines.append(f"the {switch_reused} failed switch solves reused from the store were "
                     "not computed again: --retry-failed (run_atlas(retry_failed=True)) "
                     "computes their cells again")
    if st.get("switch_failed"):
        lines.append("each failed switch solve's reason: switch_reason of its cell in "
                     "atlas.json (and --json)")
    return lines


# ---------------------------------------------------------------------- figures
#: what a heat map's cell without a value shows: (colour, legend text); drawn under the
#: values and named in each figure's legend (all of them had been white, unexplained)
CATEGORIES = {
    "failed": ("#606060", "cell failed (its reason in atlas.json)"),
    "unreachable": ("#cfcfcf", "mode unreachable here (no inverse kinematics)"),
    "none_reachable": ("#cfcfcf", "no mode reachable here"),
    "unknown": ("#f2a0a0", "unknown: a switch solve failed (switch_reason in atlas.json)"),
    "unknown_power": ("#f2a0a0", "unknown: holding power not finite"),
    "start": ("#b9d5ee", "start mode: no switch, payback 0"),
    "no_start": ("#f6d7a7", "undefined: the start mode is unreachable here"),
    "no_saving": ("#ffffff", "undefined: no holding-power saving over the start mode"),
}

#: the heat maps: (record field, colour-bar label, title, needs switch solves)
MAPS = (("holding_power_W", "W", "holding Joule power", False),
        ("switch_energy_J", "J", "switch energy from the start", True),
        ("payback_s", "s", "payback time", True))


def _value(cell, what: str, mode: str | None):
    v = cell.get(what)
    if isinstance(v, dict):
        v = v.get(mode)
    return v if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def _category(cell, what: str, mode: str) -> str | None:
    """The :data:`CATEGORIES` key of a cell's (what, mode) without a value to colour, or None
    where it has one. The start mode's payback (0 by definition) is a category, not a
    value: a colour scale of one constant had read as data."""
    if cell.get("status") == "failed":
        return "failed"
    if not (cell.get("reachable") or {}).get(mode):
        return "unreachable"
    value = _value(cell, what, mode)
    if what == "payback_s" and mode == cell.get("start_mode"):
        return "start" if value is not None else "unknown"
    if value is not None:
        return None
    if what == "holding_power_W":
        return "unknown_power"
    if what == "payback_s":
        power = cell.get("holding_power_W") or {}
        p, p0 = power.get(mode), power.get(cell.get("start_mode"))
        if p0 is None:
            return "no_start" if not (cell.get("reachable") or {}).get(
                cell.get("start_mode")) else "unknown_power"
        if p is None:
            return "unknown_power"
        if p >= p0:
            return "no_saving"
    return "unknown"


def _grid_values(atlas, what: str, mode: str | None):
    """(n, n) values of ``what`` (of ``mode``), NaN where :func:`_category` names none."""
    n = atlas["grid"]["n"]
    out = np.full((n, n), np.nan)
    for i, c in enumerate(atlas["cells"]):
        if mode is None or _category(c, what, mode) is None:
            v = _value(c, what, mode)
            if v is not None:
                out[i // n, i % n] = v
    return out


def _draw_categories(ax, cats: list[str | None], n: int, extent, used: dict) -> None:
    """The cells' categories as flat colours under the values; ``used`` collects them."""
    from matplotlib.colors import ListedColormap

    keys = sorted({c for c in cats if c is not None})
    if not keys:
        return
    index = np.full(n * n, np.nan)
    for i, c in enumerate(cats):
        if c is not None:
            index[i] = keys.index(c)
            used.setdefault(c, CATEGORIES[c])
    ax.imshow(index.reshape(n, n), origin="lower", extent=extent, interpolation="nearest",
              cmap=ListedColormap([CATEGORIES[k][0] for k in keys]), vmin=-0.5,
              vmax=len(keys) - 0.5)


def _legend(fig, used: dict) -> None:
    from matplotlib.patches import Patch

    if used:
        handles = [Patch(facecolor=colour, edgecolor="0.4", label=label)
                   for colour, label in dict.fromkeys(used.values())]
        fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 2),
                   fontsize="small", frameon=False)


def map_figure(atlas: dict, what: str):
    """The matplotlib figure of one heat map: ``what`` one of :data:`MAPS`' fields (a panel
    per mode, a colour bar per panel with values) or ``"best_mode"``; each cell without a
    value in the colour of its case, named in the legend (:data:`CATEGORIES`). Laid out
    with matplotlib's constrained layout, so a colour bar's label (W, J, s) keeps clear of
    the next panel's tick labels (they had overlapped)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = atlas["grid"]
    n = g["n"]
    extent = [*g["x_range_m"], *g["y_range_m"]]
    cells = atlas["cells"]
    modes = sorted({m for c in cells for m in (c.get("reachable") or {})})
    starts = {c.get("start_mode") for c in cells if c.get("start_mode")}
    used: dict = {}
    if what == "best_mode":
        best = np.full((n, n), np.nan)
        cats = []
        for i, c in enumerate(cells):
            cat = None
            if c.get("status") == "failed":
                cat = "failed"
            elif c.get("best_mode") in modes:
                best[i // n, i % n] = modes.index(c["best_mode"])
            elif not any((c.get("reachable") or {}).values()):
                cat = "none_reachable"
            else:
                cat = "unknown_power"
            cats.append(cat)
        fig, ax = plt.subplots(figsize=(4.8, 4.6), layout="constrained")
        _draw_categories(ax, cats, n, extent, used)
        cmap = plt.get_cmap("tab10", max(len(modes), 1))
        im = ax.imshow(best, origin="lower", extent=extent, cmap=cmap, vmin=-0.5,
                       vmax=max(len(modes), 1) - 0.5, interpolation="nearest")
        if modes:
            bar = fig.colorbar(im, ax=ax, ticks=range(len(modes)))
            bar.ax.set_yticklabels([m + (" (start)" if m in starts else "") for m in modes])
        ax.set_title("best mode (least holding power)")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        _legend(fig, used)
        return fig
    unit, title = {m[0]: m[1:3] for m in MAPS}[what]
    k = max(len(modes), 1)
    fig, axes = plt.subplots(1, k, figsize=(3.5 * k, 4.2), squeeze=False, layout="constrained")
    for ax, mode in zip(axes[0], modes, strict=False):
        _draw_categories(ax, [_category(c, what, mode) for c in cells], n, extent, used)
        values = _grid_values(atlas, what, mode)
        im = ax.imshow(values, origin="lower", extent=extent, cmap="viridis",
                       interpolation="nearest")
        ax.set_title(f"mode {mode}" + (" (start)" if mode in starts else ""))
        ax.set_xlabel("x [m]")
        if np.isfinite(values).any():
            fig.colorbar(im, ax=ax, shrink=0.85, label=unit)
        elif what == "payback_s" and mode in starts and "start" in used:
            ax.text(0.5, 0.5, "start mode:\nno switch, payback 0", ha="center", va="center",
                    transform=ax.transAxes, fontsize="small")
        ax.set_xlim(extent[:2])
        ax.set_ylim(extent[2:])
    axes[0][0].set_ylabel("y [m]")
    fig.suptitle(title)
    _legend(fig, used)
    return fig


def write_figures(atlas: dict, out_dir: str | Path, stem: str = "atlas",
                  written: list[Path] | None = None,
                  removed: list[Path] | None = None) -> list[Path]:
    """Heat maps (PNG and SVG, :func:`map_figure`) of holding power, switch energy and
    payback per mode and of the best mode, and ``<stem>.html``, one page embedding the PNGs;
    returns the paths, each also appended to ``written`` as it lands (so an interrupted
    call's caller knows them).

    A cell without a value is drawn in the colour of its case (:data:`CATEGORIES`: mode
    unreachable, cell failed, switch solve failed, start mode, payback undefined and why),
    each named in the figure's legend. Without switch solves (``settings.switch`` False,
    ``atlas --no-switch``) only the holding power and the best mode are drawn (the other
    maps would be empty) and the page says so; the switch-energy and payback maps of an
    earlier atlas in ``out_dir`` are then removed, as they would describe another atlas
    (each appended to ``removed``)."""
    import base64
    from html import escape as html_escape

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..result import atomic_write

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    g = atlas["grid"]
    switched = bool(g.get("settings", {}).get("switch", True))
    starts = {c.get("start_mode") for c in atlas["cells"] if c.get("start_mode")}
    written = [] if written is None else written
    pngs = []

    def save(fig, name):
        try:
            for ext in ("png", "svg"):
                path = out / f"{stem}_{name}.{ext}"
                atomic_write(path, lambda f, e=ext: fig.savefig(f, format=e, dpi=110,
                                                                bbox_inches="tight"))
                written.append(path)
        finally:
            plt.close(fig)
        pngs.append(out / f"{stem}_{name}.png")

    for what, _, _, needs_switch in MAPS:
        if needs_switch and not switched:
            for ext in ("png", "svg"):
                stale = out / f"{stem}_{what}.{ext}"
                if stale.is_file():
                    stale.unlink()
                    if removed is not None:
                        removed.append(stale)
            continue
        save(map_figure(atlas, what), what)
    save(map_figure(atlas, "best_mode"), "best_mode")
    counts = "; ".join(summary_lines(atlas)) if "stats" in atlas else ""
    note = ("" if switched else " No switch solves (--no-switch, AtlasSettings.switch "
            "False): no switch-energy or payback maps.")
    body = "".join(f'<h2>{p.stem.removeprefix(stem + "_")}</h2><img src="data:image/png;base64,'
                   f'{base64.b64encode(p.read_bytes()).decode()}">' for p in pngs)
    html = (f"<!doctype html><html><head><meta charset='utf-8'><title>Mode atlas</title>"
            f"</head><body><h1>Mode atlas</h1><p>x {g['x_range_m']} m, y {g['y_range_m']} m; "
            f"{html_escape(counts)}.{html_escape(note)}</p><p>Start mode (the start's own "
            f"output mode, the no-switch alternative of the payback): "
            f"{html_escape(', '.join(sorted(starts)) or 'none')}. A cell without a value is "
            f"drawn in the colour of its case, named in each figure's legend.</p>{body}"
            "</body></html>")
    path = out / f"{stem}.html"
    atomic_write(path, lambda f: f.write(html.encode()))
    written.append(path)
    return written


def cmd_atlas(args) -> int:
    """``fivebar-pin atlas``: compute (or resume) the atlas, write figures, atlas.json and
    atlas.html to ``--out``, print a summary or ``--json``. Exit 0 when every cell was
    computed and every switch solve accepted; 1 when a cell failed (now or in a record read
    from the store: each recorded with its reason; ``--retry-failed`` computes the failed
    records again) or a switch solve was refused or not accepted (its reason in the cell's
    ``switch_reason``; ``--retry-failed`` computes its cell again); 2 for bad input, before
    any cluster starts (a mechanism the atlas cannot map, a ``--store`` that is not a store
    or cannot be written to while some cell needs computing)."""
    from ..cli import EXIT_OK, EXIT_REJECTED, _mechanism, _print_json, writable_directory
    from ..errors import ProblemError
    from ..result import atomic_write, json_default

    out = writable_directory(Path(args.out))
    store = Path(args.store) if args.store else None
    # its layout now; whether it must be writable, once run_atlas knows what needs computing
    # (a read-only store holding every record is read back)
    if store is not None and (problem := TaskStore(store, "cells").layout_problem()):
        raise ProblemError(f"--store {store}: not a store of atlas cells: {problem}")
    mech = _mechanism(args)
    kin = check_mechanism(mech, f"--model {args.urdf}" if getattr(args, "urdf", None)
                          else "the model")
    if args.q_from:
        q_start, _ = kin.user_configuration(args.q_from)
    else:
        q_start = kin.default_start()
    for name in ("x_range", "y_range"):
        r = getattr(args, name)
        if r is not None and not r[0] < r[1]:
            raise ProblemError(f"--{name.replace('_', '-')}: want MIN < MAX, got {r}")
    settings = AtlasSettings(N=args.N, horizon=args.T, switch=not args.no_switch,
                             max_iter=args.max_iter, time_limit_s=args.time_limit)
    engine = Engine(workers=args.workers, address=args.scheduler)
    atlas = run_atlas(mech, q_start, args.grid, store, engine, settings,
                      tuple(args.x_range) if args.x_range else None,
                      tuple(args.y_range) if args.y_range else None, quiet=args.quiet,
                      retry_failed=bool(getattr(args, "retry_failed", False)))
    figures: list[Path] = []
    removed: list[Path] = []
    try:
        write_figures(atlas, out, written=figures, removed=removed)
        doc = {**atlas_json(atlas, reasons=True), "grid": atlas["grid"],
               "stats": atlas["stats"]}
        atomic_write(out / "atlas.json",
                     lambda f: f.write(json.dumps(doc, indent=1, default=json_default).encode()))
    except KeyboardInterrupt as exc:  # the files that landed, for the interrupt's message
        exc.files_written = [str(p) for p in figures]
        raise
    stats = atlas["stats"]
    head, *notes = summary_lines(atlas)
    if args.json:
        _print_json(atlas_json(atlas, reasons=True))
        for note in ([head] if stats["failed"] or stats["switch_failed"] else []) + notes:
            print(f"fivebar-pin atlas: {note}", file=sys.stderr)
    else:
        best = {}
        for c in atlas["cells"]:
            if c.get("best_mode"):
                best[c["best_mode"]] = best.get(c["best_mode"], 0) + 1
        print(f"atlas       {head}, {stats['wall_s']:.1f} s")
        for note in notes:
            print(f"            {note}")
        print("best mode   " + ", ".join(f"{m}: {k} cells" for m, k in sorted(best.items())))
        print(f"figures     {out / 'atlas.html'} "
              f"({sum(p.suffix == '.png' for p in figures)} heat maps)")
        if args.no_switch:
            print("            holding power and best mode only: no switch solves "
                  "(--no-switch), so no switch-energy or payback maps")
        if removed:
            print(f"            removed {len(removed)} switch-energy and payback map files of "
                  f"an earlier atlas in {out} (they described another atlas)")
        if store:
            print(f"store       {store / 'cells'}")
    return EXIT_OK if stats["failed"] == 0 and stats["switch_failed"] == 0 else EXIT_REJECTED

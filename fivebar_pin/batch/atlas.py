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
recorded with its reason, reused by the next run and counted as failed there too
(``run_atlas(retry_failed=True)``, ``atlas --retry-failed``, computes it again). The
inputs are checked up front (ProblemError naming the argument): the start on the closure
manifold, the grid and the settings. The mechanism is any 2-DOF planar closed chain with mode
kinematics (:func:`fivebar_pin.modes.mode_kinematics`); the grid range defaults to the
paper's five-bar reach and must be given for other mechanisms.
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

from .engine import Engine, run_tasks, stderr_progress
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


def run_atlas(mechanism, q_start: np.ndarray, n: int, store_dir: str | Path | None,
              engine: Engine, settings: AtlasSettings = AtlasSettings(),
              x_range=None, y_range=None, quiet: bool = False,
              retry_failed: bool = False) -> dict:
    """Compute (or read from the store) every cell of an n x n grid; returns
    ``{"cells": [...], "grid": {...}, "stats": {...}}`` with the cells in grid order.

    Stats: those of :func:`~.engine.run_tasks` (``failed`` counts every failed cell, read
    from the store or computed; ``failed_reused`` those read from the store), and over the
    cells: ``switch_solves`` (planned), ``switch_failed`` (refused or not accepted, each
    with its ``switch_reason``), ``unreachable`` (cell modes without inverse kinematics).

    ``retry_failed``: compute again the cells whose stored record is failed (by default
    they are reused, as every record). ProblemError, before any work, for an argument of the
    wrong type or range (see :func:`check_start` for ``q_start``).
    """
    from ..checks import check_flag, check_instance, check_integer, describe_value
    from ..errors import ProblemError
    from ..mechanism import Mechanism
    from .engine import Engine as EngineClass  # the class, whatever the module's name holds

    check_instance("mechanism", mechanism, Mechanism,
                   what="a Mechanism (Mechanism.from_file(...))")
    check_instance("settings", settings, AtlasSettings, what="an AtlasSettings")
    check_instance("engine", engine, EngineClass,
                   what="a fivebar_pin.batch.engine.Engine (e.g. Engine(workers=2))")
    n = check_integer("n (--grid)", n, 1, what="an integer >= 1 (n x n cells)")
    check_flag("quiet", quiet)
    check_flag("retry_failed", retry_failed)
    if store_dir is not None and not isinstance(store_dir, (str, os.PathLike)):
        raise ProblemError(f"store_dir must be a directory path or None, got "
                           f"{describe_value(store_dir)}")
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
    store = TaskStore(store_dir, "cells") if store_dir is not None else None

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
    stats.update(
        switch_solves=sum(len(c.get("switch_energy_J") or {}) for c in ok),
        switch_failed=sum(len(c.get("switch_reason") or {}) for c in ok),
        unreachable=sum(not v for c in ok for v in (c.get("reachable") or {}).values()))
    return {"cells": cells, "grid": {"n": n, "x_range_m": list(x_range),
                                     "y_range_m": list(y_range), "settings": asdict(settings)},
            "stats": stats}


def atlas_json(atlas: dict, reasons: bool = False) -> dict:
    """The documented JSON: ``{"cells": [{"x", "y", "holding_power_W", "best_mode",
    "switch_energy_J", "payback_s"}]}`` (plus status and reason of failed cells).
    ``reasons`` (what ``atlas --json`` and atlas.json give): also, in the cells that have
    any, ``switch_reason`` ({mode: why its switch solve was refused or not accepted, its
    energy null}) and ``payback_reason`` ({mode: why its payback is null})."""
    keys = ("x", "y", "holding_power_W", "best_mode", "switch_energy_J", "payback_s")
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
    head = (f"{n} x {n} cells: {st.get('computed', 0)} computed"
            + (f" ({retried} of them failed records of the store, computed again)"
               if retried else "")
            + f", {st.get('reused', 0)} from the store, {failed} failed")
    if reused_failed:
        head += f" ({reused_failed} of them failed records reused from the store)"
    if "switch_solves" in st and atlas["grid"]["settings"].get("switch", True):
        head += (f"; {st['switch_solves']} switch solves, {st['switch_failed']} of them "
                 f"failed (refused or not accepted); {st['unreachable']} cell modes "
                 "unreachable")
    lines = [head]
    if reused_failed:
        lines.append(f"the {reused_failed} failed records reused from the store were not "
                     "computed again: --retry-failed (run_atlas(retry_failed=True)) computes "
                     "them again")
    if st.get("switch_failed"):
        lines.append("each failed switch solve's reason: switch_reason of its cell in "
                     "atlas.json (and --json)")
    return lines


# ---------------------------------------------------------------------- figures
def _grid_values(atlas, what: str, mode: str | None):
    n = atlas["grid"]["n"]
    out = np.full((n, n), np.nan)
    for i, c in enumerate(atlas["cells"]):
        v = c.get(what)
        if isinstance(v, dict):
            v = v.get(mode)
        if v is not None and not isinstance(v, str):
            out[i // n, i % n] = v
    return out


def write_figures(atlas: dict, out_dir: str | Path, stem: str = "atlas",
                  written: list[Path] | None = None) -> list[Path]:
    """Heat maps (PNG and SVG) of holding power, switch energy and payback per mode and of
    the best mode, and ``<stem>.html``, one page embedding the PNGs; returns the paths, each
    also appended to ``written`` as it lands (so an interrupted call's caller knows them)."""
    import base64
    from html import escape as html_escape

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..result import atomic_write

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    g = atlas["grid"]
    extent = [*g["x_range_m"], *g["y_range_m"]]
    modes = sorted({m for c in atlas["cells"] for m in (c.get("reachable") or {})})
    written = [] if written is None else written
    pngs = []

    def save(fig, name):
        for ext in ("png", "svg"):
            path = out / f"{stem}_{name}.{ext}"
            atomic_write(path, lambda f, e=ext: fig.savefig(f, format=e, dpi=110,
                                                            bbox_inches="tight"))
            written.append(path)
        pngs.append(out / f"{stem}_{name}.png")
        plt.close(fig)

    for what, unit, title in (("holding_power_W", "W", "holding Joule power"),
                              ("switch_energy_J", "J", "switch energy from the start"),
                              ("payback_s", "s", "payback time")):
        fig, axes = plt.subplots(1, len(modes), figsize=(3.2 * len(modes), 3.2), squeeze=False)
        for ax, mode in zip(axes[0], modes, strict=True):
            im = ax.imshow(_grid_values(atlas, what, mode), origin="lower", extent=extent,
                           cmap="viridis")
            ax.set_title(f"mode {mode}")
            ax.set_xlabel("x [m]")
            fig.colorbar(im, ax=ax, shrink=0.8, label=unit)
        axes[0][0].set_ylabel("y [m]")
        fig.suptitle(title)
        save(fig, what)
    best = np.full((g["n"], g["n"]), np.nan)
    for i, c in enumerate(atlas["cells"]):
        if c.get("best_mode") in modes:
            best[i // g["n"], i % g["n"]] = modes.index(c["best_mode"])
    fig, ax = plt.subplots(figsize=(4.2, 3.6))
    cmap = plt.get_cmap("tab10", max(len(modes), 1))
    im = ax.imshow(best, origin="lower", extent=extent, cmap=cmap, vmin=-0.5,
                   vmax=len(modes) - 0.5)
    bar = fig.colorbar(im, ax=ax, ticks=range(len(modes)))
    bar.ax.set_yticklabels(modes)
    ax.set_title("best mode (least holding power)")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    save(fig, "best_mode")
    counts = "; ".join(summary_lines(atlas)) if "stats" in atlas else ""
    body = "".join(f'<h2>{p.stem.removeprefix(stem + "_")}</h2><img src="data:image/png;base64,'
                   f'{base64.b64encode(p.read_bytes()).decode()}">' for p in pngs)
    html = (f"<!doctype html><html><head><meta charset='utf-8'><title>Mode atlas</title>"
            f"</head><body><h1>Mode atlas</h1><p>x {g['x_range_m']} m, y {g['y_range_m']} m; "
            f"{html_escape(counts)}.</p>{body}</body></html>")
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
    ``switch_reason``)."""
    from ..cli import EXIT_OK, EXIT_REJECTED, _mechanism, _print_json, writable_directory
    from ..errors import ProblemError
    from ..modes import mode_kinematics
    from ..result import atomic_write, json_default

    out = writable_directory(Path(args.out))
    store = writable_directory(Path(args.store), "--store") if args.store else None
    mech = _mechanism(args)
    kin = mode_kinematics(mech)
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
    try:
        write_figures(atlas, out, written=figures)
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
        print(f"figures     {out / 'atlas.html'} ({sum(p.suffix == '.png' for p in figures)} heat maps)")
        if store:
            print(f"store       {store / 'cells'}")
    return EXIT_OK if stats["failed"] == 0 and stats["switch_failed"] == 0 else EXIT_REJECTED

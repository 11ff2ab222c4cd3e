"""Static figures of a saved trajectory (paper Figs. 4-6), written as PNG and SVG.

``plot_result`` writes ``<stem>_<figure>.png/.svg`` for any mechanism: ``torques`` (tau, and
for a mechanism with legs the legs' serial measures and the input measure of its mode
kinematics, with the singularity crossings marked), ``thermal`` (Fig. 6: Joule energy,
optionally with disturbed PI runs) and, for a mechanism with legs, ``mode_regions``: at
chosen instants, the task-space region where every leg reaches the platform in the working
modes current at that instant, shaded by whether the assembly mode is the current one (a
2-D plane for a planar mechanism at the platform's current rotation, a horizontal slice at
the platform's current height for a spatial one), with the path and the crossings. A
mechanism whose mode kinematics have closed-form figures (the paper's five-bar:
:data:`CLOSED_FORM_FIGURES`) gets those too: ``input_space`` and ``output_space`` (Figs. 4-5)
and its det measures in ``torques``.
"""

from __future__ import annotations

import importlib
from pathlib import Path

import numpy as np
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ..errors import ProblemError
from ..result import atomic_write
from ..modes import mode_kinematics

PAPER_INSTANTS_S = {1: (0.36, 0.735, 1.5), 2: (0.135, 0.885, 1.035, 1.5)}  # Figs. 4 and 5
MODE_COLORS = {(1, 1): "tab:blue", (1, -1): "tab:orange", (-1, 1): "tab:green",
               (-1, -1): "tab:purple"}
CROSSINGS = {"output_A0CP": ("crimson", "output singularity: A0-C-P aligned"),
             "output_B0DF": ("darkorange", "output singularity: B0-D-F aligned"),
             "input_CFD": ("darkviolet", "input singularity: C, F, D collinear"),
             "input_assembly": ("darkviolet", "input singularity (assembly mode changes)")}
LEG_COLORS = ("crimson", "darkorange", "seagreen", "royalblue", "saddlebrown", "teal")
#: mode-kinematics class name -> module (in this package) with its closed-form figures
CLOSED_FORM_FIGURES = {"FiveBarModes": ".fivebar_figures"}
REGION_GRID = 41  # grid points per axis of the generic mode regions
GRID = 241  # grid points per axis of the shaded regions


def _mode_label(mode) -> str:
    return "(" + ", ".join("+" if s > 0 else "-" for s in mode) + ")"


# ------------------------------------------------------------------ trajectory data
def _dense(result):
    """Times and Pinocchio q at knots and collocation points, sorted, duplicates dropped."""
    nv = result.q.shape[1]
    t = np.concatenate([result.t, result.t_points.ravel()])
    q = np.vstack([result.q, result.X_points[..., :nv].reshape(-1, nv)])
    order = np.argsort(t, kind="stable")
    t, q = t[order], q[order]
    keep = np.concatenate([[True], np.diff(t) > 1e-12])
    return t[keep], q[keep]


def _instants(result) -> list[float]:
    T = float(result.t[-1])
    paper = PAPER_INSTANTS_S.get(result.summary.get("labels", {}).get("example"))
    if paper and max(paper) <= T + 1e-9:
        return list(paper)
    return list(np.linspace(0.0, T, 3))


def _crossing_points(result):
    """[(label p1.., name, t)] of all singularity crossings, in time order."""
    items = sorted((t, n) for n, ts in result.summary.get("crossings_s", {}).items() for t in ts)
    return [(f"p{i + 1}", name, t) for i, (t, name) in enumerate(items)]


def _window(values, margin=0.6, min_span=2 * np.pi):
    """Path range plus margin, widened to at least one period of the shading."""
    lo, hi = float(np.min(values)) - margin, float(np.max(values)) + margin
    mid, half = 0.5 * (lo + hi), max(0.5 * (hi - lo), min_span / 2)
    return mid - half, mid + half


def _shade(ax, mask, extent, color):
    rgba = np.zeros(mask.shape + (4,))
    rgba[mask] = to_rgba(color, 0.3)
    ax.imshow(rgba, extent=extent, origin="lower", interpolation="nearest", aspect="equal")


# ------------------------------------------------------------------ figures
def _title(result) -> str:
    ex = result.summary.get("labels", {}).get("example")
    name = f"Example {ex}" if ex else str(result.summary.get("mechanism", "result"))
    n = result.summary.get("settings", {}).get("N", len(result.t) - 1)
    return f"{name} (N = {n})" + ("" if result.accepted else " [REJECTED]")


def crossing_style(name: str) -> tuple[str, str]:
    """(colour, legend text) of a crossing's measure name (``output_<leg>``: that leg's
    working mode changes; ``input_...``: the assembly mode changes)."""
    if name in CROSSINGS:
        return CROSSINGS[name]
    if name.startswith("output_leg"):
        k = int(name.removeprefix("output_leg") or 1) - 1
        return LEG_COLORS[k % len(LEG_COLORS)], f"{name[7:]} stretched or folded (working mode)"
    return "0.3", f"singularity crossing: {name}"


def _mark_crossings(axes, result):
    handles = {}
    for lab, name, t in _crossing_points(result):
        color, text = crossing_style(name)
        for ax in axes:
            ax.axvline(t, color=color, ls=":", lw=1.2)
        axes[0].annotate(lab, (t, 1.0), xycoords=("data", "axes fraction"), xytext=(2, -10),
                         textcoords="offset points", fontsize=8, color=color)
        handles[name] = Line2D([], [], color=color, ls=":", label=text)
    return list(handles.values())


def _closed_forms(mech):
    """The closed-form figure module of the mechanism's mode kinematics, or None."""
    mk = mode_kinematics(mech)
    module = CLOSED_FORM_FIGURES.get(type(mk).__name__)
    return None if module is None else importlib.import_module(module, __package__)


def _generic_panels(mk):
    """Measure panels from the mode kinematics: the legs' serial measures, the input one."""
    def legs(q):
        return mk.leg_measures(q)

    return [(legs, "leg measures [1]", "output (serial) measures of the legs (zero: a leg "
             "stretched or folded)", [leg.name for leg in mk.legs]),
            (mk.input_measure, "input measure [1]", "input (parallel) measure (zero: the "
             "assembly mode can change)", None)]


def _torque_figure(mech, result) -> Figure:
    closed = _closed_forms(mech)
    mk = mode_kinematics(mech)
    if closed is not None:
        panels = [(f, lab, title, None) for f, lab, title in closed.measure_panels(mech)]
    elif mk.legs:
        panels = _generic_panels(mk)
    else:
        panels = []
    rows = 1 + len(panels)
    fig = Figure(figsize=(8, 3.6 + 2.0 * (rows - 1)), layout="constrained")
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    names = result.summary.get("actuated_joints") or mech.actuated_joints
    for i in range(result.tau.shape[1]):
        line, = axes[0].plot(result.t, result.tau[:, i], "-o" if len(result.t) <= 41 else "-",
                             ms=3,
                             label=rf"$\tau_{i + 1}$ (joint {names[i]}), knots")
        axes[0].plot(result.t_points.ravel(), result.tau_points[..., i].ravel(), ".", ms=3,
                     color=line.get_color(), alpha=0.4)
    axes[0].plot([], [], ".", color="0.5", label="collocation points")
    axes[0].set(ylabel="torque [N m]", title=f"{_title(result)}: actuator torques"
                + (" and singularity measures" if panels else ""))
    if panels:
        t_d, q_d = _dense(result)
        for ax, (fun, lab, title, curves) in zip(axes[1:], panels, strict=True):
            values = np.array([fun(q) for q in q_d])
            if curves is None:
                ax.plot(t_d, values, "-", color="k", lw=1.3)
            else:
                for k, name in enumerate(curves):
                    ax.plot(t_d, values[:, k], "-", lw=1.3, label=name,
                            color=LEG_COLORS[k % len(LEG_COLORS)])
                ax.legend(fontsize=7, loc="best")
            ax.axhline(0.0, color="0.6", lw=0.8)
            ax.set_ylabel(lab)
            ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
            ax.set_title(title, fontsize=9)
    axes[-1].set_xlabel("t [s]")
    h, _ = axes[0].get_legend_handles_labels()
    axes[0].legend(handles=h + _mark_crossings(axes, result), fontsize=7, loc="best")
    for ax in axes:
        ax.grid(alpha=0.3)
    return fig


def mode_region_masks(mk, q_ref: np.ndarray, axes: tuple[int, int], grid_a: np.ndarray,
                      grid_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where every leg reaches the platform in ``q_ref``'s working modes, on a grid of two
    task coordinates (indices ``axes``; the others as at ``q_ref``).

    Returns (same, other): boolean (len(grid_b), len(grid_a)) arrays, True where the legs
    reach in those working modes with ``q_ref``'s assembly mode / with the other one. Each
    grid point is solved leg by leg by Newton from its solved neighbour (continuation row by
    row), so a region is resolved to one grid cell; a point whose Newton fails is outside.
    """
    x_ref = mk.task_coordinates(q_ref)
    modes, assembly = mk.working_modes(q_ref), mk.assembly_mode(q_ref)
    same = np.zeros((len(grid_b), len(grid_a)), bool)
    other = np.zeros_like(same)
    ia = int(np.argmin(np.abs(grid_a - x_ref[axes[0]])))
    ib = int(np.argmin(np.abs(grid_b - x_ref[axes[1]])))
    solved: dict = {}

    def solve(i, j, seed):
        x = x_ref.copy()
        x[axes[0]], x[axes[1]] = grid_a[i], grid_b[j]
        q = seed
        for k in range(len(mk.legs)):
            q = mk.newton_leg(k, q, x, 1e-12, max_iter=25)
            if q is None:
                return None
        if mk.working_modes(q) != modes:
            return None
        return q

    order = [(ia, ib)]
    solved[(ia, ib)] = q_ref
    seen = {(ia, ib)}
    while order:  # breadth-first from the reference point
        i, j = order.pop(0)
        q = solved[(i, j)]
        if q is None:
            continue
        if mk.assembly_mode(q) == assembly:
            same[j, i] = True
        else:
            other[j, i] = True
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            n = (i + di, j + dj)
            if 0 <= n[0] < len(grid_a) and 0 <= n[1] < len(grid_b) and n not in seen:
                seen.add(n)
                solved[n] = solve(*n, q)
                order.append(n)
    return same, other


def _regions_figure(mech, result) -> Figure:
    """Mode regions (see the module docstring) at the start, the middle and the end."""
    mk = mode_kinematics(mech)
    t_d, q_d = _dense(result)
    path = np.array([mk.task_coordinates(q) for q in q_d])
    if mk.is_planar:
        axes_idx, labels = (0, 1), mk.task_labels[:2]
    else:  # horizontal slices: the two task axes normal to gravity
        down = int(np.argmax(np.abs(mech.gravity)))
        axes_idx = tuple(i for i in range(3) if i != down)
        labels = tuple(mk.task_labels[i] for i in axes_idx)
    span = np.ptp(path[:, list(axes_idx)], axis=0).max()
    half = max(1.5 * span, 0.5 * mk.length_m)
    centre = path[:, list(axes_idx)].mean(axis=0)
    grid_a = np.linspace(centre[0] - half, centre[0] + half, REGION_GRID)
    grid_b = np.linspace(centre[1] - half, centre[1] + half, REGION_GRID)
    extent = (grid_a[0], grid_a[-1], grid_b[0], grid_b[-1])
    inst = list(np.linspace(0.0, float(result.t[-1]), 3))
    fig = Figure(figsize=(4.3 * len(inst), 5.0), layout="constrained")
    panels = fig.subplots(1, len(inst), squeeze=False)[0]
    crossings = [(lab, name, t) for lab, name, t in _crossing_points(result)]
    for ax, t in zip(panels, inst, strict=True):
        q = q_d[int(np.argmin(np.abs(t_d - t)))]
        same, other = mode_region_masks(mk, q, axes_idx, grid_a, grid_b)
        lab = mk.labels(q)
        _shade(ax, same, extent, "tab:blue")
        _shade(ax, other, extent, "tab:orange")
        ax.plot(path[:, axes_idx[0]], path[:, axes_idx[1]], "-", color="k", lw=1.5)
        ax.plot(*path[0, list(axes_idx)], "o", mfc="none", mec="tab:green", mew=2, ms=10)
        ax.plot(*path[-1, list(axes_idx)], "*", color="tab:red", ms=12)
        for name_lab, name, tc in crossings:
            pc = path[int(np.argmin(np.abs(t_d - tc)))]
            ax.plot(pc[axes_idx[0]], pc[axes_idx[1]], "D", ms=5, color=crossing_style(name)[0])
            ax.annotate(name_lab, (pc[axes_idx[0]], pc[axes_idx[1]]), xytext=(4, 4),
                        textcoords="offset points", fontsize=8)
        x_t = mk.task_coordinates(q)
        ax.plot(x_t[axes_idx[0]], x_t[axes_idx[1]], "o", ms=9, mfc="gold", mec="k")
        fixed = ", ".join(f"{mk.task_labels[i].split()[0]} = {x_t[i]:.3g}"
                          for i in range(len(x_t)) if i not in axes_idx)
        modes = "".join("+" if s > 0 else "-" for s in lab.working)
        ax.set(xlim=extent[:2], ylim=extent[2:], xlabel=labels[0], ylabel=labels[1],
               aspect="equal", title=f"t = {t:.3g} s, working modes {modes}"
               + (f"\n(slice {fixed})" if fixed else ""))
    handles = [Patch(color="tab:blue", alpha=0.4, label="reachable in the current working "
                     "modes, current assembly mode"),
               Patch(color="tab:orange", alpha=0.4, label="... other assembly mode"),
               Line2D([], [], color="k", lw=1.5, label="platform path"),
               Line2D([], [], ls="", marker="D", color="crimson",
                      label="singularity crossings (p$_i$)")]
    fig.legend(handles=handles, loc="outside lower center", ncol=2, fontsize=8)
    fig.suptitle(f"{_title(result)}: mode regions in task space")
    return fig


def joule_energy_curve(result) -> tuple[np.ndarray, np.ndarray]:
    """(t, E) at the knots: E(t) = (R/Kt^2) int_0^t tau^T tau dt [J], each element integrated
    with the interpolatory quadrature of its collocation torques (the NLP objective, Eq. 14)."""
    t, tp, tau = np.asarray(result.t), np.asarray(result.t_points), np.asarray(result.tau_points)
    coef = result.summary.get("settings", {}).get("joule_coefficient", 1.0)
    h = np.diff(t)
    c = (tp[0] - t[0]) / h[0]
    w = np.linalg.solve(np.vander(c, increasing=True).T, 1.0 / np.arange(1, c.size + 1))
    return t, np.concatenate([[0.0], np.cumsum(coef * h * (np.sum(tau ** 2, -1) @ w))])


def _run_curve(run):
    if hasattr(run, "thermal_energy"):
        return (np.asarray(run.t), np.asarray(run.thermal_energy), run.settling_time_s,
                run.reason)
    if isinstance(run, dict):
        raise ProblemError("robustness: need time series (TrackingRun or (t, E[, T_ss])), not "
                           "the summary dict of robustness_study")
    t, e, *rest = run
    return np.asarray(t, float), np.asarray(e, float), (rest[0] if rest else None), ""


def _thermal_figure(result, robustness) -> Figure:
    fig = Figure(figsize=(7, 4.2), layout="constrained")
    ax = fig.subplots()
    t, e = joule_energy_curve(result)
    ax.plot(t, e, "-", color="k", lw=2,
            label=f"optimal trajectory, E(T) = {e[-1]:.4f} J (collocation quadrature)")
    gt = result.arrays.get("guess_tau")
    if gt is not None and np.any(gt != 0):
        coef = result.summary.get("settings", {}).get("joule_coefficient", 1.0)
        eg = np.concatenate([[0.0], np.cumsum(coef * np.diff(t) * 0.5 * (
            np.sum(gt[1:] ** 2, 1) + np.sum(gt[:-1] ** 2, 1)))])
        ax.plot(t, eg, "--", color="0.5", label=f"initial guess (trapezoid), {eg[-1]:.4f} J")
    for name, run in (robustness or {}).items():
        tr, er, t_ss, why = _run_curve(run)
        if t_ss is not None:
            keep = tr <= t_ss + 1e-9
            tr, er = tr[keep], er[keep]
        lab = rf"PI, $\tau_d$ {name}: " + (rf"$T_{{ss}}$ = {t_ss:.3f} s, " if t_ss is not None
                                           else f"not settled ({why.split(':')[0] or 'no T_ss'}), ")
        lab += f"E = {er[-1]:.4f} J"
        line, = ax.plot(tr, er, "-", lw=1.2, label=lab)
        if t_ss is not None:
            ax.plot(tr[-1], er[-1], "o", color=line.get_color())
    ax.axvline(t[-1], color="0.6", ls=":", lw=1, label=f"T = {t[-1]:.3g} s")
    coef = result.summary.get("settings", {}).get("joule_coefficient", 1.0)
    ax.set(xlabel="t [s]", ylabel="thermal energy loss E [J]", title=f"{_title(result)}: Joule "
           r"heat $E(t)=\frac{R}{K_t^2}\int_0^t \tau^\top\tau\,dt$, " f"R/K$_t^2$ = {coef:g}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    return fig


def plot_result(mechanism, result, out_dir=None, robustness=None, stem: str | None = None,
                on_written=None) -> list[Path]:
    """Write the figures of ``result`` as ``<stem>_<figure>.png`` and ``.svg``.

    Each file is written whole or not at all (a temporary file renamed into place,
    :func:`fivebar_pin.result.atomic_write`): an interrupted or failed plot leaves every
    earlier figure as it was. ``on_written(path)`` is called as each file lands.

    ``stem``: default the name of the file the result was loaded from or saved to
    (``result.path``, without ``.npz``), so that figures are named after the file plotted.
    A rejected result's titles say [REJECTED] and its figures get a red frame.

    Args:
        mechanism: the Mechanism of the result (closed-form figures if its mode kinematics
            have them, mode_regions if it has legs, torques and thermal always).
        result: a TrajectoryResult (``guess_q`` / ``guess_tau`` are drawn if present).
        out_dir: directory; default the directory of ``result.path``.
        robustness: optional {name: TrackingRun or (t, E) or (t, E, T_ss)} runs for Fig. 6.

    Returns:
        Paths written, PNG then SVG for each figure.
    """
    src = result.path
    if out_dir is None:
        if src is None:
            raise ProblemError("plot_result: the result was not loaded from a file; pass out_dir")
        out_dir = Path(src).parent
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if stem is None:
        stem = (Path(src).name.removesuffix(".npz") if src is not None
                else str(result.summary.get("mechanism", "result")))
    closed = _closed_forms(mechanism)
    figures = []
    if closed is not None:
        figures += closed.figures(mechanism, result)
    elif mode_kinematics(mechanism).legs:
        figures.append(("mode_regions", lambda: _regions_figure(mechanism, result)))
    figures += [("torques", lambda: _torque_figure(mechanism, result)),
                ("thermal", lambda: _thermal_figure(result, robustness))]
    paths = []
    for name, make in figures:
        fig = make()
        if not result.accepted:  # a rejected result is marked on every figure
            fig.patch.set_edgecolor("#b00020")
            fig.patch.set_linewidth(6)
        for ext in ("png", "svg"):
            path = out_dir / f"{stem}_{name}.{ext}"
            atomic_write(path, lambda f, e=ext, fig=fig: fig.savefig(f, format=e, dpi=110))
            paths.append(path)
            if on_written is not None:
                on_written(path)
    return paths


def __getattr__(name: str):
    """The five-bar's closed-form masks, under their earlier names (plots.reachable_mask,
    plots.workspace_mask), imported on first use."""
    if name in ("reachable_mask", "workspace_mask"):
        return getattr(importlib.import_module(".fivebar_figures", __package__), name)
    raise AttributeError(name)

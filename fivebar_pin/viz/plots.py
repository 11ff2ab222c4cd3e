"""Static figures of a saved trajectory (paper Figs. 4-6), written as PNG and SVG.

``plot_result`` writes ``<stem>_<figure>.png/.svg``: ``input_space`` and ``output_space``
(Figs. 4-5: the region reachable in the output mode current at chosen instants, shaded, with
the path and the configuration), ``torques`` (tau and, for the five-bar, det(dg/dTheta) and
det(dg/dP) with the singularity crossings) and ``thermal`` (Fig. 6: Joule energy, optionally
with disturbed PI runs). Regions are exact sign tests on a grid, vectorised with complex
numbers: :func:`reachable_mask` (forward kinematics, both assembly branches) in the
(phi, psi) plane and :func:`workspace_mask` (inverse kinematics) in the output plane. The
output mode is the sign pair (s_A, s_B) of :func:`fivebar_pin.fivebar.output_mode_measures`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from .. import fivebar as fb
from ..errors import AssemblyError, ProblemError

PAPER_INSTANTS_S = {1: (0.36, 0.735, 1.5), 2: (0.135, 0.885, 1.035, 1.5)}  # Figs. 4 and 5
MODE_COLORS = {(1, 1): "tab:blue", (1, -1): "tab:orange", (-1, 1): "tab:green",
               (-1, -1): "tab:purple"}
CROSSINGS = {"output_A0CP": ("crimson", "output singularity: A0-C-P aligned"),
             "output_B0DF": ("darkorange", "output singularity: B0-D-F aligned"),
             "input_CFD": ("darkviolet", "input singularity: C, F, D collinear")}
GRID = 241  # grid points per axis of the shaded regions


def _z(v) -> complex:
    return complex(v[0], v[1])


def _meet(c1, r1, c2, r2):
    """Both intersections of circles (c1, r1), (c2, r2) (complex arrays; NaN where none)."""
    dz = c2 - c1
    d = np.abs(dz)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (r1 * r1 - r2 * r2 + d * d) / (2.0 * d)
        h = np.sqrt(r1 * r1 - a * a)
        u = dz / d
    return c1 + (a + 1j * h) * u, c1 + (a - 1j * h) * u


def _side(a, b):
    """Sign of cross(a, b) for complex a, b (NaN stays NaN, so it matches no mode)."""
    return np.sign((np.conj(a) * b).imag)


def reachable_mask(phi, psi, output_mode, geometry: fb.FiveBarGeometry | None = None):
    """Boolean array: the five-bar assembles at (phi, psi) [rad] in ``output_mode``.

    Both forward-kinematics branches (the two intersections F of the circles about C and D)
    are tested; a point is True if either has output-mode signs (s_A, s_B) equal to
    ``output_mode`` (s_A = sign cross(C-A0, P-C), s_B = sign cross(D-B0, F-D)).
    ``phi`` and ``psi`` broadcast (e.g. from ``np.meshgrid``).
    """
    g = geometry or fb.PAPER_GEOMETRY
    phi, psi = np.broadcast_arrays(np.asarray(phi, float), np.asarray(psi, float))
    c = _z(g.A0) + np.exp(1j * phi) * _z(g.C0 - g.A0)
    d = _z(g.B0) + np.exp(1j * psi) * _z(g.D0 - g.B0)
    ratio = _z(g.P0 - g.C0) / _z(g.F0 - g.C0)  # P - C = ratio (F - C) on the rigid triangle
    mask = np.zeros(phi.shape, bool)
    for f in _meet(c, g.l_CF, d, g.l_DF):
        mask |= ((_side(c - _z(g.A0), (f - c) * ratio) == output_mode[0])
                 & (_side(d - _z(g.B0), f - d) == output_mode[1]))
    return mask


def workspace_mask(x, y, output_mode, geometry: fb.FiveBarGeometry | None = None):
    """Boolean array: end-effector point P = (x, y) [m] is reachable in ``output_mode``
    (an inverse-kinematics solution with those output-mode signs exists)."""
    g = geometry or fb.PAPER_GEOMETRY
    x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
    p = x + 1j * y
    ratio = _z(g.F0 - g.C0) / _z(g.P0 - g.C0)
    mask = np.zeros(p.shape, bool)
    for c in _meet(_z(g.A0), g.l_A0C, p, g.l_CP):
        keep = _side(c - _z(g.A0), p - c) == output_mode[0]
        f = c + (p - c) * ratio
        for d in _meet(_z(g.B0), g.l_B0D, f, g.l_DF):
            mask |= keep & (_side(d - _z(g.B0), f - d) == output_mode[1])
    return mask


def _mode(q) -> tuple[int, int]:
    return tuple(1 if m >= 0 else -1 for m in fb.output_mode_measures(q))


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


def _paper(mech, q):
    return fb.q_pinocchio_to_paper(np.asarray(q).T, mech.joint_names).T


def _at(t_dense, qp_dense, t):
    """Paper q at time t: interpolated through the dense points, projected onto eta = 0."""
    q = np.array([np.interp(t, t_dense, qp_dense[:, i]) for i in range(4)])
    try:
        return fb.project_to_manifold(q)[0]
    except AssemblyError:  # rank-deficient closure Jacobian: keep the interpolant
        return q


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
def _space_figure(mech, result, space: str) -> Figure:
    """Fig. 4/5 style panels in the input (phi, psi) or output (x, y) plane."""
    g = fb.PAPER_GEOMETRY
    t_d, qp_d = _dense(result)
    qp_d = _paper(mech, qp_d)
    guess = _paper(mech, result.arrays["guess_q"]) if "guess_q" in result.arrays else None
    case = result.summary.get("guess", {}).get("case")
    P_d = np.array([fb.end_effector(q) for q in qp_d])
    crossings = [(lab, name, _at(t_d, qp_d, t)) for lab, name, t in _crossing_points(result)]
    if space == "input":
        path = qp_d[:, :2]
        gpath = None if guess is None else guess[:, :2]
        lims = [_window(path[:, 0]), _window(path[:, 1])]
        xy = lambda q: q[:2]  # noqa: E731
        labels = (r"$\phi$ (rotation of A$_0$C) [rad]", r"$\psi$ (rotation of B$_0$D) [rad]")
    else:
        path = P_d
        gpath = None if guess is None else np.array([fb.end_effector(q) for q in guess])
        r = g.l_A0C + g.l_CP
        lims = [(-r, r), (-r, r)]
        xy = fb.end_effector
        labels = ("x [m]", "y [m]")
    X, Y = np.meshgrid(*(np.linspace(*lim, GRID) for lim in lims))
    extent = (*lims[0], *lims[1])
    inst = _instants(result)
    fig = Figure(figsize=(4.3 * len(inst), 5.2), layout="constrained")
    axes = fig.subplots(1, len(inst), squeeze=False)[0]
    seen = {}
    for ax, t in zip(axes, inst, strict=True):
        q = _at(t_d, qp_d, t)
        mode = _mode(q)
        col = MODE_COLORS[mode]
        if space == "input":
            mask = reachable_mask(X, Y, mode)
            dist = np.abs(_z(g.A0) + np.exp(1j * X) * _z(g.C0 - g.A0)
                          - _z(g.B0) - np.exp(1j * Y) * _z(g.D0 - g.B0))
            ax.contour(X, Y, (dist - g.l_CF - g.l_DF) * (dist - abs(g.l_CF - g.l_DF)), [0.0],
                       colors="0.35", linewidths=0.7, linestyles="--")
        else:
            mask = workspace_mask(X, Y, mode)
            pts = fb.joint_positions(q)
            tri = np.array([pts[k] for k in ("C", "F", "P", "C")])
            ax.fill(tri[:, 0], tri[:, 1], color="0.6", alpha=0.5, zorder=4)
            for a, b in (("A0", "C"), ("B0", "D"), ("D", "F"), ("C", "F"), ("F", "P"), ("P", "C")):
                ax.plot(*np.c_[pts[a], pts[b]], color="0.3", lw=2.2, zorder=5)
            ax.plot(*np.array([pts[k] for k in "CDF"]).T, "o", ms=4, mfc="w", mec="k", zorder=6)
            ax.plot(*np.c_[pts["A0"], pts["B0"]], "^", ms=8, color="k", zorder=6)
        _shade(ax, mask, extent, col)
        seen[mode] = Patch(color=col, alpha=0.4,
                           label=f"reachable in output mode {_mode_label(mode)}")
        if gpath is not None:
            ax.plot(*gpath.T, "--", color="0.4", lw=1.2, zorder=6)
        ax.plot(*path.T, "-", color="k", lw=1.6, zorder=6)
        ax.plot(*path[0], "o", mfc="none", mec="tab:green", mew=2, ms=11, zorder=7)
        ax.plot(*path[-1], "*", color="tab:red", ms=12, zorder=7)
        for lab, name, qc in crossings:
            p = xy(qc)
            ax.plot(*p, "D", ms=5, color=CROSSINGS.get(name, ("k",))[0], zorder=7)
            ax.annotate(lab, p, xytext=(4, 4), textcoords="offset points", fontsize=8, zorder=8)
        ax.plot(*xy(q), "o", ms=9, mfc="gold", mec="k", zorder=8)
        ax.set(xlim=lims[0], ylim=lims[1], xlabel=labels[0], ylabel=labels[1],
               title=f"t = {t:.3g} s, output mode {_mode_label(mode)}")
    if guess is None:
        glabel = "initial guess (not stored in this result)"
    else:
        glabel = "initial guess" + (" (Case II: off the loop closure)" if case == "II" else "")
    handles = list(seen.values()) + [
        Line2D([], [], color="k", lw=1.6, label="optimal trajectory"),
        Line2D([], [], color="0.4", ls="--", lw=1.2 if guess is not None else 0, label=glabel),
        Line2D([], [], ls="", marker="o", mfc="none", mec="tab:green", mew=2, ms=9,
               label="start"),
        Line2D([], [], ls="", marker="*", ms=12, color="tab:red", label="goal"),
        Line2D([], [], ls="", marker="o", ms=9, mfc="gold", mec="k",
               label="configuration at t" if space == "input" else "end effector / links at t")]
    handles += [Line2D([], [], ls="", marker="D", color=CROSSINGS[n][0], label=f"{CROSSINGS[n][1]}"
                       " (p$_i$)") for n in sorted({n for _, n, _ in crossings}) if n in CROSSINGS]
    if space == "input":
        handles.append(Line2D([], [], color="0.35", ls="--", lw=0.7,
                              label="input singularities (assembly boundary)"))
    fig.legend(handles=handles, loc="outside lower center", ncol=min(4, len(handles)),
               fontsize=8)
    kind = "input (actuator) space" if space == "input" else "output (Cartesian) space"
    fig.suptitle(f"{_title(result)}: {kind}, regions of the current output mode shaded")
    return fig


def _title(result) -> str:
    ex = result.summary.get("labels", {}).get("example")
    name = f"Example {ex}" if ex else str(result.summary.get("mechanism", "result"))
    n = result.summary.get("settings", {}).get("N", len(result.t) - 1)
    return f"{name} (N = {n})" + ("" if result.accepted else " [REJECTED]")


def _mark_crossings(axes, result):
    handles = {}
    for lab, name, t in _crossing_points(result):
        color, text = CROSSINGS.get(name, ("0.3", f"singularity crossing: {name}"))
        for ax in axes:
            ax.axvline(t, color=color, ls=":", lw=1.2)
        axes[0].annotate(lab, (t, 1.0), xycoords=("data", "axes fraction"), xytext=(2, -10),
                         textcoords="offset points", fontsize=8, color=color)
        handles[name] = Line2D([], [], color=color, ls=":", label=text)
    return list(handles.values())


def _torque_figure(mech, result, fivebar: bool) -> Figure:
    rows = 3 if fivebar else 1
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
                + (" and singularity measures" if fivebar else ""))
    if fivebar:
        t_d, q_d = _dense(result)
        qp = _paper(mech, q_d)
        for ax, fun, lab in ((axes[1], fb.output_singularity_measure,
                              r"det($\partial g/\partial\Theta$) [m$^4$/rad$^2$]"),
                             (axes[2], fb.input_singularity_measure,
                              r"det($\partial g/\partial P$) [m$^2$]")):
            ax.plot(t_d, [fun(q) for q in qp], "-", color="k", lw=1.3)
            ax.axhline(0.0, color="0.6", lw=0.8)
            ax.set_ylabel(lab)
            ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
        axes[1].set_title("output singularity measure (zero: a dyad aligned)", fontsize=9)
        axes[2].set_title("input singularity measure (zero: C, F, D collinear)", fontsize=9)
    axes[-1].set_xlabel("t [s]")
    h, _ = axes[0].get_legend_handles_labels()
    axes[0].legend(handles=h + _mark_crossings(axes, result), fontsize=7, loc="best")
    for ax in axes:
        ax.grid(alpha=0.3)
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
                ) -> list[Path]:
    """Write the figures of ``result`` as ``<stem>_<figure>.png`` and ``.svg``.

    ``stem``: default the name of the file the result was loaded from or saved to
    (``result.path``, without ``.npz``), so that figures are named after the file plotted.
    A rejected result's titles say [REJECTED] and its figures get a red frame.

    Args:
        mechanism: the Mechanism of the result (the five-bar gets input_space, output_space
            and the det measures; any other mechanism torques and thermal only).
        result: a TrajectoryResult (``guess_q`` / ``guess_tau`` are drawn if present).
        out_dir: directory; default the directory of ``result.path``.
        robustness: optional {name: TrackingRun or (t, E) or (t, E, T_ss)} runs for Fig. 6.

    Returns:
        Paths written, PNG then SVG for each figure.
    """
    from ..examples import is_paper_fivebar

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
    fivebar = is_paper_fivebar(mechanism)
    figures = []
    if fivebar:
        figures += [("input_space", lambda: _space_figure(mechanism, result, "input")),
                    ("output_space", lambda: _space_figure(mechanism, result, "output"))]
    figures += [("torques", lambda: _torque_figure(mechanism, result, fivebar)),
                ("thermal", lambda: _thermal_figure(result, robustness))]
    paths = []
    for name, make in figures:
        fig = make()
        if not result.accepted:  # a rejected result is marked on every figure
            fig.patch.set_edgecolor("#b00020")
            fig.patch.set_linewidth(6)
        for ext in ("png", "svg"):
            path = out_dir / f"{stem}_{name}.{ext}"
            fig.savefig(path, dpi=110)
            paths.append(path)
    return paths

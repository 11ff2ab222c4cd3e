"""The paper's five-bar figures (Figs. 4-5): mode regions in the input (phi, psi) and output
(x, y) planes from its closed forms, and its det measures beside the torques.

Regions are exact sign tests on a grid, vectorised with complex numbers:
:func:`reachable_mask` (forward kinematics, both assembly branches) in the (phi, psi) plane and
:func:`workspace_mask` (inverse kinematics) in the output plane. The output mode is the sign
pair (s_A, s_B) of :func:`fivebar_pin.fivebar.output_mode_measures`. Used by
:func:`fivebar_pin.viz.plots.plot_result` through the five-bar's mode kinematics.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from .. import fivebar as fb
from ..errors import AssemblyError
from .plots import (CROSSINGS, GRID, MODE_COLORS, _crossing_points, _dense, _instants,
                    _mode_label, _shade, _title, _window)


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


def _mode(q) -> tuple[int, int]:
    return tuple(1 if m >= 0 else -1 for m in fb.output_mode_measures(q))


def _paper(mech, q):
    return fb.q_pinocchio_to_paper(np.asarray(q).T, mech.joint_names).T


def _at(t_dense, qp_dense, t):
    """Paper q at time t: interpolated through the dense points, projected onto eta = 0."""
    q = np.array([np.interp(t, t_dense, qp_dense[:, i]) for i in range(4)])
    try:
        return fb.project_to_manifold(q)[0]
    except AssemblyError:  # rank-deficient closure Jacobian: keep the interpolant
        return q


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


def measure_panels(mech):
    """(function of Pinocchio q, y label, title) of the torque figure's measure panels."""
    names = mech.joint_names

    def paper(fun):
        return lambda q: fun(fb.q_pinocchio_to_paper(q, names))

    return [(paper(fb.output_singularity_measure),
             r"det($\partial g/\partial\Theta$) [m$^4$/rad$^2$]",
             "output singularity measure (zero: a dyad aligned)"),
            (paper(fb.input_singularity_measure), r"det($\partial g/\partial P$) [m$^2$]",
             "input singularity measure (zero: C, F, D collinear)")]


def figures(mech, result) -> list:
    """(name, make) of the five-bar's space figures."""
    return [("input_space", lambda: _space_figure(mech, result, "input")),
            ("output_space", lambda: _space_figure(mech, result, "output"))]

"""Collocation schemes on the unit interval, computed for any degree.

Conventions (one mesh interval of length ``h``, local time ``t = t0 + h * tau``,
``tau`` in [0, 1], ``Nc`` collocation points ``tau_1 < ... < tau_Nc``):

* Eq. (16) of Ramesh, Wensing & Plecnik (output mode switching of five-bar
  manipulators): ``x(tau_j) = x(0) + h * sum_i beta[j, i] * xdot(tau_i)``, where
  ``beta[j, i]`` is the integral from 0 to ``tau_j`` of the Lagrange basis
  polynomial ``l_i`` on the collocation points. It is exact whenever ``xdot`` is a
  polynomial of degree <= Nc - 1.
* Eqs. (17)/(18): ``x(1) = x(0) + h * sum_j w[j] * xdot(tau_j)``, ``w[i]`` the integral
  of ``l_i`` over [0, 1]. Quadrature with ``w`` is exact for polynomials of degree
  <= 2Nc - 2 (Radau IIA) and <= 2Nc - 1 (Gauss-Legendre).

All polynomial algebra is done in the shifted Legendre basis ``P_k(2 tau - 1)``,
whose Vandermonde matrix stays well conditioned, so the tables are accurate to
~1e-14 far beyond the degrees used in practice.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass
from enum import Enum
from functools import lru_cache

import numpy as np
from numpy.polynomial import legendre as L


class CollocationScheme(Enum):
    """Family of collocation points."""

    RADAU = "radau"
    """Gauss-Radau IIA: roots of ``P_Nc(2t-1) - P_{Nc-1}(2t-1)``; last point is 1."""
    LEGENDRE = "legendre"
    """Gauss-Legendre: roots of ``P_Nc(2t-1)``; interior points only."""


@dataclass(frozen=True, eq=False)
class Collocation:
    """Read-only tables of one collocation scheme (see the module docstring).

    Attributes:
        scheme: The point family.
        degree: Number of collocation points ``Nc``.
        tau: ``(Nc,)`` increasing collocation points in (0, 1].
        beta: ``(Nc, Nc)`` integration matrix of Eq. (16), ``beta[j, i]``.
        w: ``(Nc,)`` quadrature weights of Eqs. (17)/(18); for Radau ``w == beta[-1]``.
        D: ``(Nc, Nc + 1)`` differentiation matrix on the points ``[0, tau_1..tau_Nc]``:
            ``h * xdot(tau_j) = sum_i D[j, i] * x_i`` with ``x_0 = x(0)``; exact for ``x``
            of degree <= Nc. ``D[:, 1:]`` is the inverse of ``beta``.
        end_weights: ``(Nc + 1,)`` with ``x(1) = sum_i end_weights[i] * x_i`` for the
            interpolant through ``[0, tau...]``; exactly ``[0, ..., 0, 1]`` for Radau.
    """

    scheme: CollocationScheme
    degree: int
    tau: np.ndarray
    beta: np.ndarray
    w: np.ndarray
    D: np.ndarray
    end_weights: np.ndarray


def _points(scheme: CollocationScheme, n: int) -> np.ndarray:
    """Collocation points on [-1, 1], polished by Newton steps on the Legendre series."""
    c = np.zeros(n + 1)
    c[n] = 1.0
    if scheme is CollocationScheme.RADAU:
        c[n - 1] = -1.0
    x = np.sort(L.legroots(c).real)
    dc = L.legder(c)
    for _ in range(3):
        x = x - L.legval(x, c) / L.legval(x, dc)
    if scheme is CollocationScheme.RADAU:
        if abs(x[-1] - 1.0) > 1e-10:  # pragma: no cover - guards the root finder
            raise ArithmeticError(f"Radau root finder missed tau = 1 (got {x[-1]!r})")
        x[-1] = 1.0
    return x


def lagrange_basis(nodes: np.ndarray, s: float) -> np.ndarray:
    """Values at ``s`` of the Lagrange basis polynomials l_j on ``nodes`` (l_j(nodes_i) = d_ij).

    ``lagrange_basis(tau, s) @ values`` interpolates values given at the nodes, e.g. the
    torque polynomial of one element at local time s in [0, 1].
    """
    nodes = np.asarray(nodes, float)
    return np.array([np.prod([(s - b) / (a - b) for b in np.delete(nodes, j)])
                     for j, a in enumerate(nodes)])


def knot_values(nodes: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N+1, m) values at the knots of quantities sampled at the collocation points (N, Nc,
    m): each element's Lagrange polynomial through its samples at the element's end
    (s = 1), and the first element's at its start (s = 0). The knot torques of a result."""
    points = np.asarray(points, float)
    start = lagrange_basis(nodes, 0.0) @ points[0]
    ends = np.einsum("j,kjm->km", lagrange_basis(nodes, 1.0), points)
    return np.vstack([start, ends])


def _int_basis(n: int, s: np.ndarray) -> np.ndarray:
    """``[k, m] -> integral from 0 to s_m of P_k(2t - 1) dt`` for k < n."""
    return np.array([0.5 * L.legval(2 * s - 1, L.legint(np.eye(n)[k], lbnd=-1)) for k in range(n)])


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=float)
    a.setflags(write=False)
    return a


def collocation(scheme: CollocationScheme, degree: int) -> Collocation:
    """Build the collocation tables of ``scheme`` with ``degree`` points.

    Args:
        scheme: ``CollocationScheme.RADAU`` or ``CollocationScheme.LEGENDRE``.
        degree: Number of collocation points ``Nc >= 1``.

    Returns:
        The (cached, read-only) :class:`Collocation`.

    Raises:
        ValueError: If ``scheme`` is not a :class:`CollocationScheme` or ``degree`` is not
            an integer >= 1.
    """
    if not isinstance(scheme, CollocationScheme):
        raise ValueError(f"scheme must be a CollocationScheme, got {scheme!r}")
    try:
        n = operator.index(degree)
    except TypeError:
        raise ValueError(f"collocation degree must be an integer, got {degree!r}") from None
    if isinstance(degree, bool) or n < 1:
        raise ValueError(f"collocation degree must be >= 1, got {degree!r}")
    return _build(scheme, n)


@lru_cache(maxsize=None)
def _build(scheme: CollocationScheme, n: int) -> Collocation:
    tau = (_points(scheme, n) + 1.0) / 2.0
    # Lagrange basis on tau: l_i(t) = sum_k C[k, i] P_k(2t - 1), with C = V^{-1}.
    V = L.legvander(2 * tau - 1, n - 1)
    beta = np.linalg.solve(V.T, _int_basis(n, tau)).T
    w = np.linalg.solve(V.T, _int_basis(n, np.array([1.0]))).ravel()
    # Degree-Nc interpolant on s = [0, tau]; d/dtau P_k(2tau - 1) = 2 P_k'(2tau - 1).
    s = np.concatenate(([0.0], tau))
    Vs = L.legvander(2 * s - 1, n)
    dP = np.array([2.0 * L.legval(2 * tau - 1, L.legder(np.eye(n + 1)[k])) for k in range(n + 1)])
    D = np.linalg.solve(Vs.T, dP).T
    if scheme is CollocationScheme.RADAU:
        w = beta[-1].copy()
        end = np.eye(n + 1)[n]
    else:
        end = np.linalg.solve(Vs.T, np.ones(n + 1))  # P_k(1) = 1
    return Collocation(scheme, n, *(_readonly(a) for a in (tau, beta, w, D, end)))

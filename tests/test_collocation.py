"""Collocation tables: exactness degrees, known closed forms, consistency, input errors."""

from __future__ import annotations

from math import factorial, sqrt

import numpy as np
import pytest

from fivebar_pin.ocp.collocation import Collocation, CollocationScheme, collocation

RADAU, LEGENDRE = CollocationScheme.RADAU, CollocationScheme.LEGENDRE
DEGREES = range(1, 9)  # the brief asks for 1..7; 8 checks the accuracy claim
CASES = [(s, n) for s in CollocationScheme for n in DEGREES]
TOL = 1e-12


def quad_degree(scheme: CollocationScheme, n: int) -> int:
    return 2 * n - 2 if scheme is RADAU else 2 * n - 1


def first_quad_error(scheme: CollocationScheme, n: int) -> float:
    """|integral - quadrature| of t^(q+1) on [0, 1], q the exactness degree (closed form)."""
    if scheme is RADAU:
        return n * factorial(n - 1) ** 4 / (2 * factorial(2 * n - 1) ** 2)
    return factorial(n) ** 4 / ((2 * n + 1) * factorial(2 * n) ** 2)


@pytest.mark.parametrize("scheme,n", CASES)
def test_shapes_and_points(scheme, n):
    c = collocation(scheme, n)
    assert isinstance(c, Collocation) and c.scheme is scheme and c.degree == n
    assert c.tau.shape == (n,) and c.beta.shape == (n, n) and c.w.shape == (n,)
    assert c.D.shape == (n, n + 1) and c.end_weights.shape == (n + 1,)
    assert np.all(np.diff(c.tau) > 0) and c.tau[0] > 0 and c.tau[-1] <= 1.0
    if scheme is LEGENDRE:
        assert c.tau[-1] < 1.0
        np.testing.assert_allclose(c.tau + c.tau[::-1], 1.0, rtol=0, atol=1e-15)


@pytest.mark.parametrize("scheme,n", CASES)
def test_quadrature_order(scheme, n):
    c, q = collocation(scheme, n), quad_degree(scheme, n)
    for k in range(q + 1):
        assert abs(c.w @ c.tau**k - 1.0 / (k + 1)) < TOL, k
    err = abs(c.w @ c.tau ** (q + 1) - 1.0 / (q + 2))
    # Not exact one degree higher: the error is the textbook constant (>= 3.5e-10 here).
    assert err > 1e-10
    assert err == pytest.approx(first_quad_error(scheme, n), rel=1e-6)


@pytest.mark.parametrize("scheme,n", CASES)
def test_beta_integrates_to_each_point(scheme, n):
    c = collocation(scheme, n)
    for k in range(n):
        np.testing.assert_allclose(c.beta @ c.tau**k, c.tau ** (k + 1) / (k + 1), rtol=0, atol=TOL)
    # One degree higher it is not exact (for Radau the last row is the quadrature).
    assert np.abs(c.beta @ c.tau**n - c.tau ** (n + 1) / (n + 1)).max() > 1e-10


@pytest.mark.parametrize("scheme,n", CASES)
def test_differentiation_and_end_weights(scheme, n):
    c = collocation(scheme, n)
    s = np.concatenate(([0.0], c.tau))
    for k in range(n + 1):
        dk = k * c.tau ** (k - 1) if k else np.zeros(n)
        np.testing.assert_allclose(c.D @ s**k, dk, rtol=0, atol=1e-11 * max(1, k))
        assert abs(c.end_weights @ s**k - 1.0) < TOL
    # D applied to x - x(0) inverts beta (h * xdot = D x and x - x0 = beta h xdot).
    np.testing.assert_allclose(c.D[:, 1:] @ c.beta, np.eye(n), rtol=0, atol=1e-12)
    np.testing.assert_allclose(c.D.sum(axis=1), 0.0, rtol=0, atol=1e-11)


@pytest.mark.parametrize("n", DEGREES)
def test_radau_specifics(n):
    c = collocation(RADAU, n)
    assert c.tau[-1] == 1.0
    assert np.array_equal(c.w, c.beta[-1])
    assert np.array_equal(c.end_weights, np.eye(n + 1)[n])


@pytest.mark.parametrize(
    "scheme,expected",
    [
        (RADAU, [1.0]),
        (RADAU, [1 / 3, 1.0]),
        (RADAU, [(4 - sqrt(6)) / 10, (4 + sqrt(6)) / 10, 1.0]),
        (LEGENDRE, [0.5]),
        (LEGENDRE, [0.5 - sqrt(3) / 6, 0.5 + sqrt(3) / 6]),
        (LEGENDRE, [0.5 - sqrt(15) / 10, 0.5, 0.5 + sqrt(15) / 10]),
    ],
)
def test_known_points(scheme, expected):
    c = collocation(scheme, len(expected))
    np.testing.assert_allclose(c.tau, expected, rtol=0, atol=1e-14)


def test_known_tables():
    r2 = collocation(RADAU, 2)
    np.testing.assert_allclose(r2.beta, [[5 / 12, -1 / 12], [3 / 4, 1 / 4]], rtol=0, atol=1e-15)
    np.testing.assert_allclose(collocation(LEGENDRE, 3).w, [5 / 18, 4 / 9, 5 / 18], atol=1e-15)
    assert collocation(RADAU, 1).beta[0, 0] == 1.0  # implicit Euler
    assert collocation(LEGENDRE, 1).beta[0, 0] == pytest.approx(0.5, abs=1e-16)  # midpoint


def test_immutable_and_cached():
    c = collocation(RADAU, 3)
    assert collocation(RADAU, 3) is c and collocation(RADAU, np.int64(3)) is c
    with pytest.raises(ValueError):
        c.beta[0, 0] = 1.0
    with pytest.raises(AttributeError):
        c.degree = 4  # type: ignore[misc]


@pytest.mark.parametrize("degree", [0, -1, 2.0, 1.5, True, "3", None])
def test_bad_degree(degree):
    with pytest.raises(ValueError, match="degree"):
        collocation(RADAU, degree)


@pytest.mark.parametrize("scheme", ["radau", None, 1])
def test_bad_scheme(scheme):
    with pytest.raises(ValueError, match="scheme"):
        collocation(scheme, 3)

"""fivebar_pin.fast_call.BufferedFunction: the same values as a plain CasADi call."""

from __future__ import annotations

import threading

import casadi as ca
import numpy as np
import pytest

from fivebar_pin.fast_call import BufferedFunction


def _plain(fun, *args):
    return [np.array(r) for r in fun.call([ca.DM(np.asarray(a, float)) for a in args])]


def test_values_are_bit_identical_to_a_plain_call_of_the_guess_map(mech, dyn):
    """The Case I scan's map (closure and Jacobian at 16 configurations)."""
    fun = dyn.closure_with_jacobian_fun().map(16)
    Q = np.random.default_rng(0).normal(size=(16, mech.nv))
    got, = BufferedFunction(fun)(Q.T)
    want, = _plain(fun, Q.T)
    assert got.shape == want.shape == fun.size_out(0)
    assert np.array_equal(got, want)


def test_sparse_outputs_are_returned_dense_with_zeros():
    x = ca.SX.sym("x", 3)
    y = ca.SX.sym("y", 2)
    # a diagonal output (structural zeros off the diagonal) and a scalar
    fun = ca.Function("f", [x, y], [ca.diag(x * y[0]), ca.sumsqr(x) + y[1]])
    assert not fun.sparsity_out(0).is_dense()
    buffered = BufferedFunction(fun)
    for seed in range(3):
        a, b = np.random.default_rng(seed).normal(size=(2, 3))
        got = buffered(a, b[:2])
        want = _plain(fun, a, b[:2])
        for g, w in zip(got, want, strict=True):
            assert g.shape == w.shape and np.array_equal(g, w)


def test_results_are_copies_not_views_of_the_buffers():
    x = ca.SX.sym("x", 2)
    buffered = BufferedFunction(ca.Function("f", [x], [2 * x]))
    first, = buffered(np.array([1.0, 2.0]))
    buffered(np.array([5.0, 7.0]))
    assert np.array_equal(first, [[2.0], [4.0]])


def test_wrong_inputs_are_named():
    x = ca.SX.sym("x", 2, 3)
    buffered = BufferedFunction(ca.Function("f", [x], [x.T], ["q"], ["r"]))
    with pytest.raises(ValueError, match=r"f: input q wants \(2, 3\), got shape \(5,\)"):
        buffered(np.zeros(5))
    with pytest.raises(TypeError, match="takes 1 arguments, got 2"):
        buffered(np.zeros((2, 3)), np.zeros(1))
    sparse = ca.SX.sym("s", ca.Sparsity.diag(3))
    with pytest.raises(ValueError, match="input i0 is sparse"):
        BufferedFunction(ca.Function("g", [sparse], [ca.sum1(sparse)]))


def test_concurrent_calls_from_threads_get_their_own_results():
    """The buffers are shared: the lock keeps one thread's inputs out of another's call."""
    x = ca.SX.sym("x", 50)
    fun = ca.Function("f", [x], [ca.cumsum(x) * 3])
    buffered = BufferedFunction(fun)
    errors = []

    def work(seed):
        rng = np.random.default_rng(seed)
        for _ in range(300):
            v = rng.normal(size=50)
            got, = buffered(v)
            if not np.allclose(got.ravel(), np.cumsum(v) * 3, rtol=1e-14, atol=1e-12):
                errors.append(seed)

    threads = [threading.Thread(target=work, args=(s,)) for s in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors

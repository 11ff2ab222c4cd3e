"""Evaluating a small CasADi function many times from numpy, with little overhead.

A plain call ``fun(x)`` converts every numpy argument to a ``DM`` and every result back
(``np.array(DM)``); for the batched Newton iterations of the Case I scan
(:class:`fivebar_pin.ocp.guess.BatchAssembler`, about 300 calls of a map of 8-72
closure evaluations) that conversion cost more than the evaluation: 0.16-0.2 ms per call
against about 0.04 ms through :meth:`casadi.Function.buffer`, which evaluates directly on
caller-owned contiguous arrays (docs/performance.md, "Stop 11"). The sequential
:class:`fivebar_pin.assembly.Assembler` (one configuration per call, every Newton step of
the task-space guesses and the continuation) goes through it too: 37 us -> 4 us a call on
the 3-RRR.

:class:`BufferedFunction` owns those arrays: one per input and output, holding the
nonzeros in CasADi's column-major order. Values are bit-identical to a plain call (the same
evaluation; tests/test_fast_call.py). The buffers are shared by every call, so calls are
serialised by a lock (a Dask worker may run several tasks in threads of one process).
"""

from __future__ import annotations

import threading

import casadi as ca
import numpy as np

__all__ = ["BufferedFunction"]


class BufferedFunction:
    """``fun`` evaluated on preallocated buffers; called like ``fun`` with numpy arrays.

    Inputs must be dense (any array of the input's shape, or of its number of entries,
    read in column-major order); outputs are returned as new dense arrays of the output's
    shape (structural zeros filled with 0.0), as ``np.array(fun(...)[i])`` would give.
    """

    def __init__(self, fun: ca.Function):
        for i in range(fun.n_in()):
            if not fun.sparsity_in(i).is_dense():
                raise ValueError(f"{fun.name()}: input {fun.name_in(i)} is sparse; "
                                 "BufferedFunction needs dense inputs")
        self.function = fun
        self._shape_in = [fun.size_in(i) for i in range(fun.n_in())]
        self._shape_out = [fun.size_out(i) for i in range(fun.n_out())]
        self._args = [np.zeros(fun.nnz_in(i)) for i in range(fun.n_in())]
        self._res = [np.zeros(fun.nnz_out(i)) for i in range(fun.n_out())]
        # column-major positions of each output's nonzeros (None: dense)
        self._where = []
        for i in range(fun.n_out()):
            sp = fun.sparsity_out(i)
            if sp.is_dense():
                self._where.append(None)
            else:
                rows, cols = sp.get_triplet()
                self._where.append(np.asarray(rows) + np.asarray(cols) * sp.size1())
        self._buffer, self._evaluate = fun.buffer()
        for i, a in enumerate(self._args):
            self._buffer.set_arg(i, memoryview(a))
        for i, r in enumerate(self._res):
            self._buffer.set_res(i, memoryview(r))
        self._lock = threading.Lock()

    def __call__(self, *args) -> list[np.ndarray]:
        if len(args) != len(self._args):
            raise TypeError(f"{self.function.name()} takes {len(self._args)} arguments, "
                            f"got {len(args)}")
        with self._lock:
            for i, (buf, value) in enumerate(zip(self._args, args, strict=True)):
                value = np.asarray(value, float)
                if value.size != buf.size:
                    raise ValueError(f"{self.function.name()}: input {self.function.name_in(i)}"
                                     f" wants {self._shape_in[i]}, got shape {value.shape}")
                buf[:] = value.ravel(order="F") if value.ndim > 1 else value
            self._evaluate()
            if self._buffer.ret() != 0:
                raise RuntimeError(f"{self.function.name()}: evaluation failed "
                                   f"(return code {self._buffer.ret()})")
            out = []
            for res, shape, where in zip(self._res, self._shape_out, self._where, strict=True):
                if where is None:
                    dense = res.copy()
                else:
                    dense = np.zeros(shape[0] * shape[1])
                    dense[where] = res
                out.append(dense.reshape(shape, order="F"))
            return out

"""Will an NLP fit? Memory and time estimates made before the global NLP is assembled.

The cost of a transcription grows with the number of nonzeros of its constraint Jacobian
and Lagrangian Hessian, N times those of one element (known as soon as the element
functions exist, before anything of size N is built).

Memory: measured on this project's 2-core machine (Example 1, Nc = 4: 715 element nonzeros;
N = 100, 1000 and 4000), building the NLP and running IPOPT's first iterations took 260 to
370 bytes of resident memory per global nonzero; the estimate uses the upper end, rounded up
(400 bytes), so it refuses early rather than fail late.

Time: the check is the other way round, a LOWER bound, because refusing a solve that would
have fitted is a wrong answer too (the solver's own wall-time limit stops a solve that runs
long, and says so). One IPOPT iteration took, per global nonzero, 2.9e-7 s (Example 1, N =
100, compiled elements, the host's fast phase: 21 ms for 71,500 nonzeros) to 1.5e-6 s (the
dual-Panda benchmark: 76-94 ms for 64,290, whose denser elements fill MUMPS' fronts more);
the check uses 2.5e-7 s, below both, so it refuses only an NLP whose first MIN_ITERATIONS
iterations could not fit the limit even at the fastest rate seen here.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from ..errors import ProblemError

BYTES_PER_NONZERO = 400.0  # [B] resident memory per global Jacobian + Hessian nonzero
SECONDS_PER_NONZERO_ITERATION = 2.5e-7  # [s] one IPOPT iteration per global nonzero, at least
MIN_ITERATIONS = 10  # the fewest iterations a cold solve takes here (Example 1: 11)
MEMORY_FRACTION = 0.8  # of the memory available now, the most one NLP may plan to use


@dataclass(frozen=True)
class ResourceEstimate:
    """Estimated memory [B] and time per IPOPT iteration [s] of an N-element NLP."""

    N: int
    nonzeros: int  # global Jacobian + Hessian nonzeros (estimate: N times one element's)
    memory_bytes: float
    iteration_s: float  # at least (a lower bound: module docstring)

    def largest_N(self, memory_bytes: float | None = None, seconds: float | None = None,
                  ) -> int:
        """The largest N whose estimate stays within ``memory_bytes`` and whose first
        MIN_ITERATIONS iterations fit in ``seconds``."""
        per_element = self.nonzeros / self.N
        limits = []
        if memory_bytes is not None:
            limits.append(memory_bytes / (BYTES_PER_NONZERO * per_element))
        if seconds is not None:
            limits.append(seconds / (MIN_ITERATIONS * SECONDS_PER_NONZERO_ITERATION * per_element))
        return max(1, int(min(limits))) if limits else self.N


def estimate(N: int, element_nonzeros: int) -> ResourceEstimate:
    """The estimate for N elements of ``element_nonzeros`` Jacobian + Hessian nonzeros."""
    nnz = int(N) * int(element_nonzeros)
    return ResourceEstimate(int(N), nnz, BYTES_PER_NONZERO * nnz,
                            SECONDS_PER_NONZERO_ITERATION * nnz)


def available_memory_bytes() -> float | None:
    """MemAvailable of /proc/meminfo [B] (Linux), else physical memory, else None."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def check_budget(est: ResourceEstimate, time_limit_s: float | None = None,
                 memory_bytes: float | None = None, limit_given_s: float | None = None,
                 ) -> None:
    """ProblemError, saying what would fit, if the NLP would not fit in memory or if its first
    MIN_ITERATIONS IPOPT iterations would not fit in ``time_limit_s``, the time left of the
    caller's limit [s] (<= 0: spent already; the message says so, not "a limit of -0.1 s").

    ``memory_bytes``: the memory it may use (default MEMORY_FRACTION of what is available).
    ``limit_given_s``: the caller's whole limit [s], named in the message beside what is left.
    """
    if memory_bytes is None:
        available = available_memory_bytes()
        memory_bytes = None if available is None else MEMORY_FRACTION * available
    gib = 1024.0 ** 3
    if memory_bytes is not None and est.memory_bytes > memory_bytes:
        raise ProblemError(
            f"N = {est.N} elements would need about {est.memory_bytes / gib:.1f} GiB "
            f"({est.nonzeros:,} derivative nonzeros), more than the {memory_bytes / gib:.1f} GiB "
            f"this machine can give it now: use N <= {est.largest_N(memory_bytes=memory_bytes)}")
    if time_limit_s is not None and MIN_ITERATIONS * est.iteration_s > time_limit_s:
        # time_limit_s is the time LEFT of the caller's limit (plan_switch passes what its
        # deadline has left once the dynamics and the element functions are built), so it is
        # named as that, and it can be spent already (<= 0): then no smaller N would help
        given = "" if limit_given_s is None else f" of {limit_given_s:.3g} s"
        first = (f"N = {est.N} elements: one IPOPT iteration would take at least about "
                 f"{est.iteration_s:.3g} s, so even {MIN_ITERATIONS} iterations (at least "
                 f"{MIN_ITERATIONS * est.iteration_s:.3g} s)")
        if time_limit_s <= 0:
            raise ProblemError(
                f"{first} could not run: the time limit was used up before the NLP was "
                f"assembled ({-time_limit_s:.3g} s past the limit{given}): give a larger time limit "
                "(--time-limit)")
        raise ProblemError(
            f"{first} would not fit in the {time_limit_s:.3g} s left of the time limit{given}: "
            f"use "
            f"N <= {est.largest_N(seconds=time_limit_s)} or a larger time limit (--time-limit)")

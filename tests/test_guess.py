"""The batched Case I scan (ocp/guess.py) against the sequential reference.

The batch assembles every arc at once; it must take, arc by arc, the decisions of the
one-arc-at-a-time Newton continuation (assembled or not, the same reason, the same
objective), pick the same arc, and give Example 1 the same optimum (0.1601 J).
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from fivebar_pin.assembly import Assembler
from fivebar_pin.errors import AssemblyError
from fivebar_pin.examples import example_configurations, load_fivebar
from fivebar_pin.ocp import guess as G
from fivebar_pin.ocp.problem import SwitchProblem
from fivebar_pin.ocp.transcription import CollocationNLP, TranscriptionSettings
from fivebar_pin.planner import plan_switch


@pytest.fixture(scope="module")
def fivebar():
    return load_fivebar()


@pytest.fixture(scope="module")
def example1(fivebar):
    q_f = example_configurations(fivebar)["example1_q_F"].q
    return SwitchProblem(fivebar, np.zeros(8), np.r_[q_f, np.zeros(4)], horizon=1.5)


@pytest.fixture(scope="module")
def nlp100(example1):
    return CollocationNLP(example1, TranscriptionSettings(N=100))


def _reference_family(nlp, gammas, times):
    """The scan as it was: each arc alone, plain Newton from the previous sample."""
    prob, n = nlp.problem, nlp.layout.n
    asm = Assembler(nlp.dynamics)
    act = asm.independent
    ti, tf = prob.x_start[:n][act], prob.x_goal[:n][act]
    out = []
    for gamma in gammas:
        try:
            x, _, tau, _ = G._arc_states(nlp, asm, ti, tf, gamma, times, continuation_steps=0)
        except AssemblyError as exc:
            out.append((False, None, str(exc).split(";")[0]))
            continue
        if not np.allclose(x[-1, :n], prob.x_goal[:n], atol=1e-6):
            out.append((False, None, "ends on another branch"))
            continue
        out.append((True, float(np.trapezoid(np.sum(tau**2, axis=1), times)), ""))
    return out


# arcs of Example 1 with every outcome of the scan (measured): too large a Newton step
# (-350, -130, -10, 10, 260), no convergence in 30 steps (-210, 190), assembled (the rest)
SOME_ARCS_DEG = [-350, -260, -240, -220, -210, -130, -10, 10, 190, 200, 210, 250, 260]


def _compare_with_reference(nlp, gammas_deg):
    coarse = np.linspace(0.0, 1.5, 61)
    gammas = np.deg2rad(np.asarray(gammas_deg, float))
    batch = G.batch_assembler(nlp.dynamics)
    family, configurations = G.scan_arcs(nlp, batch, gammas, coarse)
    reference = _reference_family(nlp, gammas, coarse)
    assert len(family) == len(reference) == len(gammas)
    for cand, (ok, obj, reason) in zip(family, reference, strict=True):
        assert cand.assembled == ok, np.rad2deg(cand.gamma_rad)
        assert cand.reason == reason
        if ok:
            assert cand.objective_J == pytest.approx(obj, rel=1e-10)
    assert set(configurations) == {c.gamma_rad for c in family if c.assembled}
    return family


def test_batched_scan_takes_the_sequential_decisions(nlp100):
    """13 arcs of Example 1 covering every outcome: the same flags, failure messages and
    objectives (1e-10 relative) as assembling each arc on its own (Assembler.newton)."""
    family = _compare_with_reference(nlp100, SOME_ARCS_DEG)
    assert [round(np.rad2deg(c.gamma_rad)) for c in family if c.assembled] == \
        [-260, -240, -220, 200, 210, 250]
    assert sum("not reachable" in c.reason for c in family) == 5
    assert sum("no convergence" in c.reason for c in family) == 2


@pytest.mark.slow
def test_batched_scan_whole_family_matches(nlp100):
    """All 70 arcs (the sequential reference takes about 20 s): 11 assemble."""
    family = _compare_with_reference(nlp100, np.rad2deg(G.DEFAULT_ARC_ANGLES))
    assert sum(c.assembled for c in family) == 11


def test_batched_singularity_measure_matches_assembly(fivebar):
    """The stacked measure equals assembly.singularity_measure matrix by matrix (1e-14),
    with the mechanism's closure scales, singular, badly scaled and non-finite matrices
    included."""
    from fivebar_pin.assembly import singularity_measure

    rng = np.random.default_rng(3)
    mats = rng.normal(size=(30, 2, 2)) * np.logspace(-6, 6, 30)[:, None, None]
    mats[3] = [[1.0, 2.0], [2.0, 4.0]]  # singular
    mats[4] = [[1e-9, 0.0], [0.0, 1.0]]  # badly scaled
    mats[5, 0, 0] = np.nan
    rows, cols = fivebar.closure_scales()
    scales = (rows, cols[:2])
    got = G.singularity_measures(mats, *scales)
    want = np.array([singularity_measure(m, *scales) for m in mats])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)
    assert got[3] < 1e-15 and got[5] == 0.0
    # the determinant bound that skips the SVD decides exactly as the measure does,
    # including matrices just below and above the threshold
    from fivebar_pin.dynamics import SymbolicDynamics

    batch = G.BatchAssembler(SymbolicDynamics(fivebar))
    near = np.array([[[1.0, 1.0], [1.0, 1.0 + e]] for e in np.logspace(-13, -7, 25)])
    stack = np.concatenate([mats[np.isfinite(mats).all(axis=(1, 2))], near])
    decided = batch._singular(stack, np.linalg.det(stack))
    exact = G.singularity_measures(stack, *batch._scales) < 1e-10
    np.testing.assert_array_equal(decided, exact)
    assert 0 < exact[-25:].sum() < 25  # both sides of the threshold are in the test


def test_case_one_guess_picks_the_same_arc(nlp100):
    """Winner -220 deg with the guess objective 0.3212483 J (the sequential code:
    0.321248326385 J)."""
    guess = G.case_one_guess(nlp100)
    assert np.rad2deg(guess.arc_gamma_rad) == pytest.approx(-220.0)
    assert guess.objective_J == pytest.approx(0.321248326385, abs=1e-9)


def test_winner_grid_equals_the_sequential_continuation(example1):
    """On N = 30 (the same acceleration fraction 1/3 as N = 100): the batched full-grid
    states equal the sequential continuation's to 1e-8 (measured 9e-10 on N = 100: the two
    Newton runs stop at 1e-12 closure residual from different starts)."""
    nlp = CollocationNLP(example1, TranscriptionSettings(N=30))
    guess = G.case_one_guess(nlp)
    prob, n = nlp.problem, nlp.layout.n
    asm = Assembler(nlp.dynamics)
    act = asm.independent
    x, a, tau, lam = G._arc_states(nlp, asm, prob.x_start[:n][act], prob.x_goal[:n][act],
                                   guess.arc_gamma_rad, G._all_times(nlp))
    w_ref = G._pack(nlp, x, a, tau, lam)
    assert np.max(np.abs(guess.w - w_ref)) < 1e-8


def test_case_one_guess_is_fast(nlp100):
    """The scan of 70 arcs and the winner's grid: measured 0.07-0.13 s on 2 idle cores (the
    sequential scan took 0.8-1.4 s); asserted below 0.6 s so a loaded machine passes."""
    G.case_one_guess(nlp100)  # first call builds the mapped functions
    t0 = time.perf_counter()
    G.case_one_guess(nlp100)
    assert time.perf_counter() - t0 < 0.6


def test_batch_newton_matches_assembler_newton(fivebar):
    """Random actuated targets from random starts: the same solutions (1e-12) and the same
    failures (messages) as Assembler.newton row by row."""
    from fivebar_pin.dynamics import SymbolicDynamics

    dyn = SymbolicDynamics(fivebar)
    asm, batch = Assembler(dyn), G.BatchAssembler(dyn)
    rng = np.random.default_rng(7)
    q0 = np.zeros(4)
    targets = rng.uniform(-1.0, 1.0, (40, 2))
    starts = np.tile(q0, (40, 1))
    Q, det, _, reasons = batch.newton(targets, starts)
    n_ok = 0
    for b in range(40):
        try:
            rep = asm.newton(targets[b], starts[b])
        except AssemblyError as exc:
            assert reasons[b] == str(exc)
            continue
        n_ok += 1
        assert reasons[b] is None
        np.testing.assert_allclose(Q[b], rep.q, atol=1e-12)
        assert np.sign(det[b]) == np.sign(rep.det_passive)
    assert 5 < n_ok < 40  # both outcomes are exercised


def test_example1_optimum_unchanged(example1):
    """The paper's Example 1 on N = 100 from the batched guess: 0.160132 J, accepted, as
    before the change (docs/performance.md: 0.160132 J to all printed digits)."""
    result = plan_switch(example1, TranscriptionSettings(N=100), quiet=True)
    assert result.accepted
    assert result.summary["guess"]["arc_gamma_deg"] == pytest.approx(-220.0)
    assert result.summary["joule_energy_J"] == pytest.approx(0.160132, abs=2e-6)

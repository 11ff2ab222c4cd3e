"""Replanning (fivebar_pin.replan) and goal windings (fivebar_pin.batch.winding).

Coarse mesh (N = 20) so that the file runs in seconds; the N = 100 numbers are in
docs/performance.md (scripts/bench.py --replan).
"""

from __future__ import annotations

import numpy as np
import pytest

from fivebar_pin import fivebar as fb
from fivebar_pin.batch.winding import choose_winding, goal_windings, nearest_winding
from fivebar_pin.examples import example_configurations, load_fivebar
from fivebar_pin.ocp import element_cache
from fivebar_pin.ocp.problem import SwitchProblem
from fivebar_pin.ocp.transcription import CollocationNLP, Method, TranscriptionSettings
from fivebar_pin.planner import plan_switch
from fivebar_pin.replan import Replanner, WarmStart, replan

SETTINGS = TranscriptionSettings(N=20)


@pytest.fixture(scope="module", autouse=True)
def element_cache_dir(tmp_path_factory):
    """Replans use compiled element functions where a compiler exists (one compile for the
    module, in a temporary cache: never the user's)."""
    mp = pytest.MonkeyPatch()
    mp.setenv("FIVEBAR_PIN_CACHE", str(tmp_path_factory.mktemp("elements")))
    yield
    mp.undo()


@pytest.fixture(scope="module")
def fivebar():
    return load_fivebar()


@pytest.fixture(scope="module")
def goal_cfg(fivebar):
    return example_configurations(fivebar)["example1_q_F"]


@pytest.fixture(scope="module")
def example1(fivebar, goal_cfg):
    return SwitchProblem(fivebar, np.zeros(8), np.r_[goal_cfg.q, np.zeros(4)], horizon=1.5)


@pytest.fixture(scope="module")
def first(example1):
    return plan_switch(example1, SETTINGS, quiet=True)


def moved_goal(fivebar, goal_cfg, dx, dy) -> SwitchProblem:
    """Example 1 with the goal's end-effector point moved by (dx, dy) [m], same modes."""
    p = fb.end_effector(goal_cfg.q_paper) + np.array([dx, dy])
    want = (fb.input_mode(goal_cfg.q_paper), fb.output_mode(goal_cfg.q_paper))
    sols = [s for s in fb.inverse_kinematics(p, q_ref=goal_cfg.q_paper)
            if (fb.input_mode(s), fb.output_mode(s)) == want]
    q = fb.q_paper_to_pinocchio(sols[0], fivebar.joint_names)
    return SwitchProblem(fivebar, np.zeros(8), np.r_[q, np.zeros(4)], horizon=1.5)


def test_replan_a_perturbed_goal_matches_a_cold_solve(fivebar, goal_cfg, first):
    """Goal moved by 2 mm in x (actuated change 0.035 rad): the primal-dual warm start
    converges in 4 iterations (measured; the cold solve of the same problem: 14) to the cold
    optimum (1e-9 relative; measured 2e-14), accepted."""
    problem = moved_goal(fivebar, goal_cfg, 0.002, 0.0)
    warm = replan(first, problem)
    cold = plan_switch(problem, SETTINGS, quiet=True)
    info = warm.summary["replan"]
    assert warm.accepted and cold.accepted
    assert info["strategy"] == "primal-dual warm start" and not info["fallback"]
    assert info["actuated_move"] == pytest.approx(0.035, abs=0.005)
    assert warm.summary["iterations"] <= 6 < cold.summary["iterations"]
    assert warm.summary["joule_energy_J"] == pytest.approx(cold.summary["joule_energy_J"],
                                                           rel=1e-9)
    np.testing.assert_allclose(warm.arrays["q"][-1], problem.x_goal[:4], atol=1e-12)


def test_replanner_in_a_loop_reuses_its_nlp(fivebar, goal_cfg, first):
    """Three goals in a row: each warm-starts from the last; the reused NLP has exactly the
    bounds a fresh NLP of the new problem has."""
    planner = Replanner(first)
    energies = []
    for dx in (0.001, 0.002, 0.003):
        problem = moved_goal(fivebar, goal_cfg, dx, 0.0)
        result = planner.replan(problem)
        assert result.accepted
        energies.append(result.summary["joule_energy_J"])
        nlp, _ = planner.nlp_for(problem)
        fresh = CollocationNLP(problem, SETTINGS, nlp.dynamics)
        for key in ("lbw", "ubw", "lbg", "ubg"):
            np.testing.assert_array_equal(getattr(nlp, key), getattr(fresh, key))
    assert planner.nlp_for(problem)[0].jac_g is planner.nlp_for(problem)[0].jac_g
    # with a compiler, the replans ran on the compiled element functions (same optimum)
    assert (planner._nlp.compiled is not None) == (element_cache.compiler() is not None)
    # the optimum moves smoothly with the goal (0.1601 J at dx = 0)
    assert all(abs(e - 0.1601) < 0.005 for e in energies)


def test_replan_keeps_the_previous_winding(fivebar, goal_cfg, first):
    """The same goal with A0's angle given one turn further (+2 pi): replanning shifts it
    back (winding "previous") and lands on the previous optimum in a few iterations; with
    "as-given" the goal keeps its extra turn."""
    x_goal = first.summary["x_goal"]
    turned = np.array(x_goal, float)
    a0 = fivebar.joint_names.index("A0")
    turned[a0] += 2 * np.pi
    problem = SwitchProblem(fivebar, np.zeros(8), turned, horizon=1.5)
    result = replan(first, problem)
    info = result.summary["replan"]
    assert info["winding_shift_rad"][a0] == pytest.approx(-2 * np.pi)
    assert info["actuated_move"] == pytest.approx(0.0, abs=1e-12)
    assert result.summary["x_goal"] == pytest.approx(list(x_goal), abs=1e-12)
    assert result.summary["joule_energy_J"] == pytest.approx(first.summary["joule_energy_J"],
                                                             rel=1e-9)
    assert result.summary["iterations"] <= 3
    q = nearest_winding(problem, turned[:4], np.asarray(x_goal[:4]))
    np.testing.assert_allclose(q, x_goal[:4], atol=1e-12)


def test_large_move_falls_through_to_the_primal_warm_start(fivebar, goal_cfg, first):
    """A 3 mm move in y near an output singularity changes B0 by about 0.25 rad: beyond the
    primal-dual strategy's 0.05 rad; the primal warm start reaches the cold optimum."""
    problem = moved_goal(fivebar, goal_cfg, 0.0, 0.003)
    warm = Replanner(first).replan(problem)
    cold = plan_switch(problem, SETTINGS, quiet=True)
    info = warm.summary["replan"]
    assert info["actuated_move"] > 0.1
    assert info["strategy"] == "primal warm start"
    assert warm.accepted
    assert warm.summary["joule_energy_J"] == pytest.approx(cold.summary["joule_energy_J"],
                                                           rel=1e-6)


def test_homotopy_strategy_reaches_the_goal_in_steps(fivebar, goal_cfg, first):
    """Only the homotopy (0.02 rad steps): a 2 mm x move (0.035 rad) is two warm-started
    solves; the result equals the cold optimum."""
    problem = moved_goal(fivebar, goal_cfg, 0.002, 0.0)
    only = (WarmStart("homotopy", homotopy_step=0.02),)
    warm = Replanner(first, strategies=only, fallback=False).replan(problem)
    steps = warm.summary["replan"]["attempts"][0]["steps"]
    assert len(steps) == 2 and all(s["status"] == "Solve_Succeeded" for s in steps)
    cold = plan_switch(problem, SETTINGS, quiet=True)
    assert warm.summary["joule_energy_J"] == pytest.approx(cold.summary["joule_energy_J"],
                                                           rel=1e-9)


def test_goal_windings_of_example1(example1):
    """All four five-bar joints are unbounded revolute joints: 8 other windings, each the
    same pose (closure 0), actuated links first. "A0+2pi" turns the paper's phi (link A0C)
    once more: Pinocchio's A0 +2 pi and the relative joint C -2 pi (rho unchanged)."""
    from fivebar_pin.examples import is_paper_fivebar

    windings = dict(goal_windings(example1))
    assert list(windings)[:4] == ["A0-2pi", "A0+2pi", "B0-2pi", "B0+2pi"]
    assert len(windings) == 8
    mech = example1.mechanism
    names = mech.joint_names
    q0 = example1.x_goal[:4]
    dq = windings["A0+2pi"] - q0
    assert dq[names.index("A0")] == pytest.approx(2 * np.pi)
    assert dq[names.index("C")] == pytest.approx(-2 * np.pi)
    assert is_paper_fivebar(mech)
    paper = fb.q_pinocchio_to_paper(windings["A0+2pi"], names) - \
        fb.q_pinocchio_to_paper(q0, names)
    np.testing.assert_allclose(paper, [2 * np.pi, 0, 0, 0], atol=1e-12)
    for q in windings.values():
        assert np.max(np.abs(mech.closure_residual(q))) < 1e-9


def test_choose_winding(example1):
    """nearest-start puts every paper angle within pi of the start's: Example 1's phi goal
    -3.25 rad becomes -3.25 + 2 pi = 3.03 rad (the issue's cheap way round)."""
    names = example1.mechanism.joint_names
    q = choose_winding(example1, "nearest-start")
    paper = fb.q_pinocchio_to_paper(q, names)
    assert np.all(np.abs(paper - fb.q_pinocchio_to_paper(example1.x_start[:4], names)) <= np.pi)
    given = fb.q_pinocchio_to_paper(example1.x_goal[:4], names)
    assert paper[0] == pytest.approx(given[0] + 2 * np.pi)
    np.testing.assert_array_equal(choose_winding(example1, "as-given"), example1.x_goal[:4])
    with pytest.raises(ValueError, match="needs a guess"):
        choose_winding(example1, "nearest-guess")


def test_bench_replan_runs_on_a_small_mesh():
    """scripts/bench.py --replan (the numbers of docs/performance.md) on N = 10, one run."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "scripts" / "bench.py"
    proc = subprocess.run([sys.executable, str(script), "--replan", "--runs", "1", "--N", "10"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "replan (median): IPOPT" in proc.stdout
    assert "all accepted True" in proc.stdout
    rel = float(proc.stdout.split("max |J / J_cold - 1| = ")[1].split()[0])
    assert rel < 1e-6


def test_replan_of_a_tangent_goal_transcription_reaches_the_new_goal(fivebar, goal_cfg):
    """Basic (plain) holds x_N by goal rows Z^T (x_N - x_goal) = 0 inside the last element
    (x_N free otherwise: it drifts off the manifold in the normal directions), not by
    bounds. A replan must rebuild those rows and leave x_N free: before, the second replan
    reused the first one's rows with x_N fixed by bounds to the new goal (infeasible: the
    warm start failed and the cold fallback ran). Now: no fallback, and the cold solve's
    optimum and end state (1e-6; the solver's tolerances are 1e-8)."""
    settings = TranscriptionSettings(N=10, method=Method.PLAIN)
    start = plan_switch(moved_goal(fivebar, goal_cfg, 0.0, 0.0), settings, quiet=True)
    planner = Replanner(start)
    for dx in (0.001, 0.002):  # the first replan builds its NLP for its goal; the second
        problem = moved_goal(fivebar, goal_cfg, dx, 0.0)  # is the one that reused it
        result = planner.replan(problem)
        assert result.summary["solved"] and not result.summary["replan"]["fallback"]
    cold = plan_switch(problem, settings, quiet=True)
    assert result.summary["joule_energy_J"] == pytest.approx(cold.summary["joule_energy_J"],
                                                             rel=1e-6)
    np.testing.assert_allclose(result.arrays["q"][-1], cold.arrays["q"][-1], atol=1e-6)
    assert np.abs(result.arrays["q"][-1] - problem.x_goal[:4]).max() < 2e-3  # drift only
    assert planner.nlp_for(problem)[0].jac_g is planner._nlp.jac_g  # rebuilt once, reused


def test_a_replan_with_another_objective_solves_that_objective(fivebar, goal_cfg, first,
                                                              example1):
    """The NLP is rebuilt when the objective (or its weights) changes: the replanned result
    is the cold solve's of the new objective (an audit found the old objective solved)."""
    from dataclasses import replace

    planner = Replanner(first)
    smooth = replace(example1, objective="smooth")
    warm = planner.replan(smooth)
    cold = plan_switch(smooth, SETTINGS, quiet=True)
    assert warm.summary["objective"]["expression"] == "smooth"
    assert warm.accepted and cold.accepted
    assert warm.summary["objective"]["value"] == pytest.approx(cold.summary["objective"]["value"],
                                                               rel=1e-6)
    assert planner.nlp_for(smooth)[0].problem.objective == smooth.objective


def test_a_baumgarte_result_replans_with_its_own_gains(fivebar, goal_cfg):
    """Baumgarte's gains are recorded with a baumgarte result (summary.settings) and read
    back by the Replanner: they had been dropped, so a replan of a result solved with
    alpha = 20, beta = 100 had used the default 2 and 0.5 without saying so."""
    from fivebar_pin.replan import settings_of

    settings = TranscriptionSettings(N=10, method=Method.BAUMGARTE, baumgarte_alpha=20.0,
                                     baumgarte_beta=100.0)
    start = plan_switch(moved_goal(fivebar, goal_cfg, 0.0, 0.0), settings, quiet=True)
    assert (start.summary["settings"]["baumgarte_alpha"],
            start.summary["settings"]["baumgarte_beta"]) == (20.0, 100.0)
    assert settings_of(start) == settings
    planner = Replanner(start)
    nlp, _ = planner.nlp_for(moved_goal(fivebar, goal_cfg, 0.001, 0.0))
    assert (nlp.settings.baumgarte_alpha, nlp.settings.baumgarte_beta) == (20.0, 100.0)

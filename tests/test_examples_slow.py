"""The paper's two examples at full size (T = 1.5 s, N = 100, Nc = 4), Radau + projection.

Run in CI's separate step: ``pytest -m slow`` (the default run deselects them). Each test
prints the numbers next to the paper's; measured on the development machine:

Example 1 (Case I arc guess): 0.1601 J (paper 0.413 J), guess 0.3212 J (paper 0.621 J),
    W_IF 0.0499 J (paper 0.062 J), RMS torque [0.260, 0.205] Nm (paper [0.386, 0.354]);
    11 iterations.
Example 2 (Case II linear guess, coarse to fine N = 10 then 100): 0.1126 J (paper 0.117 J),
    W_IF 1.2353 J (paper 1.24 J), RMS torque [0.159, 0.225] Nm (paper [0.162, 0.228]):
    the paper's local optimum (docs/results.md; stop 8's code reached another, 0.1322 J),
    crossing B0DF, A0CP and the input singularity at 0.173, 0.991 and 1.061 s.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from fivebar_pin.examples import (HORIZON_S, N_COLLOCATION, N_ELEMENTS, PAPER_REPORTED,
                                  example_configurations, load_fivebar)
from fivebar_pin.ocp.problem import SwitchProblem
from fivebar_pin.ocp.transcription import Method, TranscriptionSettings
from fivebar_pin.planner import plan_switch

pytestmark = pytest.mark.slow

FULL = TranscriptionSettings(method=Method.PROJECTION, N=N_ELEMENTS, Nc=N_COLLOCATION)


@pytest.fixture(scope="module")
def fivebar():
    return load_fivebar()


def _problem(mech, k: int) -> SwitchProblem:
    q_f = example_configurations(mech)[f"example{k}_q_F"].q
    return SwitchProblem(mech, np.zeros(8), np.r_[q_f, np.zeros(4)], horizon=HORIZON_S,
                         labels={"example": k})


def _report(k: int, s: dict, wall_s: float) -> None:
    print(f"\nExample {k}: {s['status']}, accepted {s['accepted']}, {s['iterations']} iterations, "
          f"wall {wall_s:.1f} s (build {s['time_build_s']:.2f}, guess {s['time_guess_s']:.2f}, "
          f"solve {s['time_solve_s']:.2f} s)")
    print(f"  Joule {s['joule_energy_J']:.4f} J (paper {PAPER_REPORTED['joule_energy_J'][k]} J), "
          f"guess {s['guess_joule_energy_J']:.4f} J (Case {s['guess']['case']}), "
          f"W_IF {s['W_IF_J']:.4f} J (paper {PAPER_REPORTED['W_IF_J'][k]} J)")
    print(f"  RMS torque {np.round(s['rms_torque_Nm'], 4).tolist()} Nm "
          f"(paper {PAPER_REPORTED['rms_torque_Nm'][k]})")
    print(f"  r_p {s['r_p_m']:.3g} m, r_v {s['r_v_mps']:.3g} m/s, e {s['e_W']:.3g} W, "
          f"jump {s['max_projection_jump']:.3g}, energy balance {s['energy_balance_max_J']:.3g} J, "
          f"resim {s['resim_max_error_q']:.3g} rad / {s['resim_max_error_v']:.3g} rad/s")
    print(f"  crossings {s['crossings_s']}")


def _assert_accepted(s: dict) -> None:
    assert s["solved"] and s["accepted"], s["rejection_reasons"]
    assert s["r_p_m"] <= 1e-9 and s["r_v_mps"] <= 1e-9 and s["e_W"] <= 1e-4
    # at N = 100 the projection only removes truncation error: the brief's 1e-6 holds here
    assert s["max_projection_jump"] <= 1e-6
    # re-simulation and element energy balance: measured <= 2e-7 rad/s and 2.1e-8 J
    assert s["resim_max_error_q"] < 1e-6 and s["resim_max_error_v"] < 1e-5
    assert s["energy_balance_max_J"] < 1e-6


def test_example1_full_size(fivebar):
    start = time.perf_counter()
    result = plan_switch(_problem(fivebar, 1), FULL, quiet=True)
    wall = time.perf_counter() - start
    s = result.summary
    _report(1, s, wall)
    _assert_accepted(s)
    assert s["guess"]["case"] == "I"
    assert s["joule_energy_J"] <= PAPER_REPORTED["joule_energy_J"][1]  # no worse than 0.413 J
    assert s["joule_energy_J"] < s["guess_joule_energy_J"]
    cross = s["crossings_s"]
    assert cross["output_A0CP"] and cross["output_B0DF"]
    assert cross["input_CFD"] == []


def test_example2_full_size_from_case_two(fivebar):
    start = time.perf_counter()
    result = plan_switch(_problem(fivebar, 2), FULL, guess="linear", quiet=True)
    wall = time.perf_counter() - start
    s = result.summary
    _report(2, s, wall)
    _assert_accepted(s)
    assert s["guess"]["case"] == "II"
    assert s["guess"]["strategy"].startswith("coarse-to-fine")  # plan_switch's default here
    # the planning issue's target: within 0.14 J (paper 0.117 J); measured 0.1126 J
    assert s["joule_energy_J"] <= 0.14
    assert s["W_IF_J"] == pytest.approx(PAPER_REPORTED["W_IF_J"][2], abs=0.02)
    cross = s["crossings_s"]
    assert cross["input_CFD"], "must cross the input singularity (C, F, D collinear)"
    assert cross["output_A0CP"] and cross["output_B0DF"]

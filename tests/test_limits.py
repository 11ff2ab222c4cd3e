"""Joint limits from the model (fivebar_pin.ocp.limits): read from Pinocchio, NLP bounds by
default, reported, and a trajectory that breaks them is rejected.

Known answer: the 1 kg cart x'' = u from rest at 0 to rest at 1 m in 1 s. Unbounded, the
minimum of int u^2 dt is u = 6 - 12 t (cost 12, |u| up to 6 N). An effort limit of 5 N must
be active (|u| = 5 at the ends) and costs more than 12; an effort limit of 1 N cannot do it at
all (bang-bang +-1 N moves the cart only 0.25 m in 1 s).
"""

from __future__ import annotations

import numpy as np
import pytest

from fivebar_pin.errors import ProblemError
from fivebar_pin.examples import load_fivebar
from fivebar_pin.mechanism import Mechanism
from fivebar_pin.ocp.limits import UNBOUNDED, JointLimits, limit_use, limit_violations
from fivebar_pin.ocp.problem import SwitchProblem
from fivebar_pin.ocp.transcription import Method, TranscriptionSettings
from fivebar_pin.planner import plan_switch

from conftest import cart


SETTINGS = TranscriptionSettings(method=Method.PROJECTION, N=10, Nc=3)


def test_fivebar_limits_are_read_from_its_urdf():
    lim = JointLimits.from_mechanism(load_fivebar())
    np.testing.assert_array_equal(lim.q_lower, [-1000.0] * 4)
    np.testing.assert_array_equal(lim.q_upper, [1000.0] * 4)
    np.testing.assert_array_equal(lim.v_max, [100.0] * 4)
    np.testing.assert_array_equal(lim.tau_max, [10.0] * 2)  # A0, B0
    assert lim.bounded == {"position": True, "velocity": True, "effort": True}


def test_continuous_joints_are_unbounded(fourbar_file):
    """The small four-bar of conftest has continuous joints: +-1e10 in Pinocchio, no bound."""
    mech = Mechanism.from_urdf(fourbar_file())
    assert np.all(np.abs(mech.model.upperPositionLimit) >= UNBOUNDED)
    lim = JointLimits.from_mechanism(mech)
    assert np.all(np.isinf(lim.q_lower)) and np.all(np.isinf(lim.q_upper))
    assert not lim.bounded["position"]


def test_limit_use_measures_the_way_to_the_bound():
    lim = JointLimits([-1.0], [3.0], [2.0], [4.0], ("j",), ("j",))
    t = np.array([0.0, 0.5, 1.0])
    q = np.array([[1.0], [2.0], [-0.5]])  # middle 1, half-range 2: use 0, 0.5, 0.75
    v = np.array([[0.0], [-1.5], [1.0]])
    tau = np.array([[4.0], [1.0], [0.0]])
    use = limit_use(lim, t, q, v, tau)
    assert use["position"]["use"] == pytest.approx(0.75) and use["position"]["t_s"] == 1.0
    assert use["velocity"]["use"] == pytest.approx(0.75) and use["velocity"]["value"] == -1.5
    assert use["effort"]["use"] == pytest.approx(1.0)
    assert limit_violations(lim, t, q, v, tau) == []  # at the bound is within it
    tau[0, 0] = 4.01
    (why,) = limit_violations(lim, t, q, v, tau)
    assert why.startswith("effort limit of joint j broken")


def test_goal_outside_the_position_limits_is_refused(tmp_path):
    mech = cart(tmp_path, lower=-0.5, upper=0.5)
    with pytest.raises(ProblemError, match="x_goal: joint slider at 1 is outside its position "
                                           "limits"):
        SwitchProblem(mech, [0.0, 0.0], [1.0, 0.0], horizon=1.0)
    SwitchProblem(mech, [0.0, 0.0], [1.0, 0.0], horizon=1.0, use_model_limits=False)


def test_active_effort_limit_is_kept_and_reported(tmp_path):
    """Effort limit 5 N < the unbounded optimum's 6 N: the bound is active (use 1 within
    IPOPT's bound tolerance), the cost rises above 12 (measured 12.090 at N = 10, Nc = 3)."""
    problem = SwitchProblem(cart(tmp_path, effort=5), [0.0, 0.0], [1.0, 0.0], horizon=1.0)
    result = plan_switch(problem, SETTINGS, guess="linear", quiet=True)
    s = result.summary
    assert s["accepted"], s["rejection_reasons"]
    assert np.max(np.abs(result.tau_points)) <= 5.0 * (1 + 1e-6)
    assert s["limits"]["enforced"] and s["limits"]["use"]["effort"]["use"] == pytest.approx(
        1.0, abs=1e-6)
    assert s["joule_energy_J"] == pytest.approx(12.090, abs=2e-3)
    assert s["extra_rejections"] == []


def test_ignored_limit_is_broken_and_warned_not_rejected(tmp_path):
    problem = SwitchProblem(cart(tmp_path, effort=5), [0.0, 0.0], [1.0, 0.0], horizon=1.0,
                            use_model_limits=False)
    result = plan_switch(problem, SETTINGS, guess="linear", quiet=True)
    s = result.summary
    assert s["accepted"] and not s["limits"]["enforced"]
    assert s["joule_energy_J"] == pytest.approx(12.0, rel=1e-6)  # the unbounded optimum
    assert s["limits"]["use"]["effort"]["use"] > 1.1  # |u| reaches 6 - 12 t_1 > 5.5
    assert any("effort limit of joint slider broken" in w and "ignored" in w
               for w in s["warnings"])


def test_an_impossible_effort_limit_is_not_accepted(tmp_path):
    """1 N cannot move the cart 1 m in 1 s: IPOPT reports infeasibility (or fails), and the
    result is not accepted (measured: Infeasible_Problem_Detected)."""
    problem = SwitchProblem(cart(tmp_path, effort=1), [0.0, 0.0], [1.0, 0.0], horizon=1.0)
    result = plan_switch(problem, SETTINGS, guess="linear", quiet=True, continuation=False)
    assert not result.summary["solved"] and not result.accepted
    assert np.max(np.abs(result.tau_points)) <= 1.0 * (1 + 1e-6)


def test_a_limit_breaking_summary_is_rejected_through_extra_rejections(tmp_path):
    """The decision stays result.acceptance's: a summary with extra_rejections is rejected."""
    from fivebar_pin.result import TrajectoryResult

    problem = SwitchProblem(cart(tmp_path, effort=5), [0.0, 0.0], [1.0, 0.0], horizon=1.0,
                            use_model_limits=False)
    result = plan_switch(problem, SETTINGS, guess="linear", quiet=True)
    summary = dict(result.summary, extra_rejections=["effort limit of joint slider broken"])
    assert not TrajectoryResult(result.arrays, summary).accepted

"""Library calls with vectors of the wrong length, non-finite or non-numeric values: a
ProblemError (or ModelError, ResultFileError) naming the argument, never Pinocchio's C++
error, a numpy broadcast or a silently clamped value (an audit of the API found each)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fivebar_pin.errors import ModelError, ProblemError, ResultFileError
from fivebar_pin.examples import load_fivebar
from fivebar_pin.mechanism import Mechanism
from fivebar_pin.ocp.transcription import TranscriptionSettings
from fivebar_pin.planner import plan_switch
from fivebar_pin.result import TrajectoryResult
from fivebar_pin.statics import generic_statics_report
import mjcf_models as mm
from test_cli import REPO
from conftest import example1_problem

FOURBAR = REPO / "models" / "fourbar.urdf"


@pytest.fixture(scope="module")
def fivebar():
    return load_fivebar()


@pytest.mark.parametrize("method,args,says", [
    ("closure_residual", ([0, 0],), "q must be 4 numbers"),
    ("closure_jacobian", (np.zeros((2, 4)),), "q must be 4 numbers"),
    ("closure_drift", (np.zeros(4), [1.0]), "v must be 4 numbers"),
    ("project_to_closure", ("abc",), "q must be 4 numbers"),
    ("forward_dynamics_pinocchio", (np.zeros(4), np.zeros(4), [1, 2, 3]), "tau must be 2"),
    ("forward_dynamics_pinocchio", (np.zeros(4), np.zeros(4)), "needs tau"),
])
def test_mechanism_methods_check_their_vectors(fivebar, method, args, says):
    with pytest.raises(ProblemError, match=says):
        getattr(fivebar, method)(*args)


def test_mechanism_methods_still_take_lists(fivebar):
    np.testing.assert_array_equal(fivebar.closure_residual([0.0] * 4),
                                  fivebar.closure_residual(np.zeros(4)))


@pytest.mark.parametrize("kwargs,error,says", [
    (dict(q_check=[0.0, 0.0]), ProblemError, "q_check must be 3 numbers"),
    (dict(q_check=[math.nan] * 3), ModelError, "q_check must be finite"),
    (dict(coincidence_tol=-1), ModelError, "coincidence_tol must be >= 0"),
    (dict(gravity="down"), ModelError, "gravity must be 3 finite numbers"),
])
def test_loader_options_are_checked(kwargs, error, says):
    with pytest.raises(error, match=says):
        Mechanism.from_file(FOURBAR, **kwargs)


def test_a_model_path_must_be_a_path():
    with pytest.raises(ModelError, match="a model file's path"):
        Mechanism.from_file(None)


@pytest.mark.parametrize("kwargs,error,says", [
    (dict(q_actuated=[math.nan]), ProblemError, "must be finite"),
    (dict(q_actuated=[math.inf]), ProblemError, "must be finite"),
    (dict(q_actuated=["a"]), ProblemError, "must be numbers"),
    (dict(q_actuated=[[1.0, 2.0]]), ProblemError, "shape (1, 2)"),
    (dict(q_start=[0.0]), ProblemError, "q_start (--branch) must be 3 numbers"),
    (dict(end_effector=3), ProblemError, "end_effector (--end-effector) must be a frame name"),
])
def test_statics_inputs_are_checked(kwargs, error, says):
    mech = Mechanism.from_file(FOURBAR)
    with pytest.raises(error) as exc:
        generic_statics_report(mech, **kwargs)
    assert says in str(exc.value)


@pytest.mark.parametrize("kwargs,says", [
    (dict(q_actuated=["a"]), "q_actuated (--actuated-q) must be numbers"),
    (dict(q_actuated=[math.nan]), "q_actuated (--actuated-q) must be finite"),
    (dict(q_actuated=[0.1, 0.2]), "--actuated-q needs 1 values (joints crank), got 2"),
    (dict(q_start=[0.0]), "q_start (--branch) must be 5 numbers"),
    (dict(q_start=[math.nan] * 5), "q_start (--branch) must be finite"),
])
def test_spring_statics_inputs_are_checked(tmp_path, kwargs, says):
    """The spring path had passed these to numpy and LAPACK: ValueError, IndexError, or
    LinAlgError ("SVD did not converge") after LAPACK's DLASCL messages on stderr."""
    mech = Mechanism.from_file(mm.rod(tmp_path))
    assert mech.passive.has_springs
    with pytest.raises(ProblemError) as exc:
        generic_statics_report(mech, **kwargs)
    assert says in str(exc.value)


@pytest.fixture(scope="module")
def solved(fivebar):
    problem = example1_problem(fivebar)
    return plan_switch(problem, TranscriptionSettings(N=10, Nc=4), quiet=True)


def test_sample_holds_the_ends_and_refuses_non_finite_times(solved):
    out = solved.sample(np.array([-1.0, 0.0, 1.5, 9.0]))
    np.testing.assert_array_equal(out["x"][0], out["x"][1])  # before t_0: held
    np.testing.assert_array_equal(out["x"][3], out["x"][2])  # after t_N: held
    for bad in ([math.nan], [0.1, math.inf], ["x"], None):
        with pytest.raises(ProblemError, match="sample: times must be"):
            solved.sample(bad)


def test_load_finds_the_name_save_was_given_and_save_refuses_a_directory(solved, tmp_path):
    written = solved.save(tmp_path / "ex1")
    assert written == tmp_path / "ex1.npz"
    assert TrajectoryResult.load(tmp_path / "ex1").path == written
    (tmp_path / "dir").mkdir()
    for bad, says in ((tmp_path / "dir", "is a directory"), (None, "a file name is needed"),
                      ("", "a file name is needed")):
        with pytest.raises(ResultFileError, match=says):
            solved.save(bad)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir", "ex1.npz"]


def test_replanner_and_check_mechanism_refuse_other_types(solved, fivebar):
    from fivebar_pin.replan import Replanner

    for bad in (None, "result.npz"):
        with pytest.raises(ProblemError, match="needs a TrajectoryResult"):
            Replanner(bad)
    with pytest.raises(ProblemError, match="strategies must be"):
        Replanner(solved, strategies=None)
    with pytest.raises(ProblemError, match="replan needs a SwitchProblem"):
        Replanner(solved).replan(None)
    with pytest.raises(ResultFileError, match="check against a Mechanism"):
        solved.check_mechanism(None)
    with pytest.raises(ResultFileError, match="check against a Mechanism"):
        solved.verify("fivebar.urdf")

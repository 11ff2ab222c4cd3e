"""Task-space goals (--to-point / --to-pose) with an actuation that is not square.

- Too few actuators (m + nc < nv): the passive coordinates cannot be assembled from the
  actuated ones: refused up front (exit 2), naming the counts, as --to-actuated is.
- Redundant actuation (m + nc > nv, supported): the passive Jacobian J_p is not square, so
  there is no input (Type 2) measure and no assembly mode: the labels say so (assembly None
  and a note), never an internal error, and the goal reaches the planner.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import timed_run

REFUSAL_S = 5.0  # [s]
MODELS = Path(__file__).resolve().parents[1] / "models"
THREE_RRR, DELTA = MODELS / "three_rrr.urdf", MODELS / "delta.urdf"


@pytest.fixture
def stopped_planner(monkeypatch):
    """plan_with_starts replaced: records the problem, stops before any solve (exit 2)."""
    import fivebar_pin.batch.multistart as ms
    from fivebar_pin.errors import ProblemError

    seen = {}

    def fake(problem, settings, guess, *args, **kw):
        seen["problem"] = problem
        raise ProblemError("stopped by the test")

    monkeypatch.setattr(ms, "plan_with_starts", fake)
    return seen


run = timed_run  # (exit code, stdout, stderr, wall time [s])


TOO_FEW = [
    (["--urdf", THREE_RRR, "--actuated", "A1", "A2", "--to-pose", 0.01, 0.0, 0.1],
     "2 actuated joints", "3 degrees of freedom"),
    (["--urdf", DELTA, "--actuated", "A1", "A2", "--to-point", 0, 0.03, -0.15],
     "2 actuated joints", "3 degrees of freedom"),
]


@pytest.mark.parametrize("argv,count,dof", TOO_FEW)
def test_too_few_actuators_for_a_task_goal_is_bad_input(capsys, tmp_path, argv, count, dof):
    code, out, err, elapsed = run(capsys, "switch", *argv, "--N", 10, "--quiet", "--out",
                                  tmp_path)
    assert code == 2, err
    assert "internal error" not in err and "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    line = lines[0]
    assert line.startswith("fivebar-pin switch: error: ")
    for fragment in (count, dof, "too few", "passive coordinates", "closure rows"):
        assert fragment in line, line
    assert elapsed < REFUSAL_S
    assert list(tmp_path.iterdir()) == []


REDUNDANT = [
    (["--urdf", THREE_RRR, "--actuated", "A1", "A2", "A3", "B1",
      "--to-pose", 0.01, 0.0, 0.1], 3),
    (["--urdf", DELTA, "--actuated", "A1", "A2", "A3", "B1u",
      "--to-point", 0, 0.03, -0.15], 3),
]


@pytest.mark.parametrize("argv,n_legs", REDUNDANT)
def test_redundant_actuation_task_goal_has_no_assembly_label(capsys, tmp_path, stopped_planner,
                                                             argv, n_legs):
    code, _, err, _ = run(capsys, "switch", *argv, "--N", 10, "--quiet", "--out", tmp_path)
    assert "internal error" not in err, err
    assert code == 2 and "stopped by the test" in err, err  # it reached the planner
    labels = stopped_planner["problem"].labels
    for key in ("start_modes", "goal_modes"):
        modes = labels[key]
        assert modes["assembly"] is None
        assert "redundant actuation" in modes["assembly_note"]
        assert len(modes["working"]) == n_legs and 0 not in modes["working"]
    assert labels["asked_modes"]["assembly"] is None


def test_redundant_actuation_asked_assembly_mode_is_bad_input(capsys, tmp_path):
    code, _, err, elapsed = run(capsys, "switch", "--urdf", THREE_RRR,
                                "--actuated", "A1", "A2", "A3", "B1", "--to-pose", 0.01, 0.0,
                                0.1, "--assembly-mode", 1, "--N", 10, "--quiet", "--out",
                                tmp_path)
    assert code == 2, err
    assert "internal error" not in err
    assert "--assembly-mode" in err and "redundant actuation" in err, err
    assert len(err.strip().splitlines()) == 1
    assert elapsed < REFUSAL_S


def test_square_actuation_keeps_its_assembly_label(capsys, tmp_path, stopped_planner):
    code, _, err, _ = run(capsys, "switch", "--urdf", THREE_RRR, "--to-pose",
                          0.01, 0.0, 0.1, "--N", 10, "--quiet", "--out", tmp_path)
    assert code == 2 and "stopped by the test" in err, err
    modes = stopped_planner["problem"].labels["start_modes"]
    assert modes["assembly"] in (-1, 1) and "assembly_note" not in modes


def test_generic_modes_redundant_measures():
    """The generic mode kinematics: NaN input measure and no assembly mode for a non-square
    J_p; the working modes are still defined."""
    from fivebar_pin.mechanism import Mechanism
    from fivebar_pin.modes import GenericModes, hadamard_ratio

    mech = Mechanism.from_file(THREE_RRR, actuated=["A1", "A2", "A3", "B1"])
    mk = GenericModes(mech)
    q = mk.default_start()
    assert np.isnan(mk.input_measure(q))
    assert mk.assembly_mode(q) is None
    lab = mk.labels(q)
    assert lab.assembly is None and len(lab.working) == 3
    assert np.isnan(hadamard_ratio(np.ones((3, 2))))
    assert hadamard_ratio(np.eye(2)) == 1.0

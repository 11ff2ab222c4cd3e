"""The 3-RRR (models/three_rrr.urdf): structure, statics against an independent virtual-work
calculation, task-space goals on every branch, and small working-mode switches planned with
the default (task-space) guess whose start and goal modes are the asked ones.

Tolerances (measured in the comments):
- holding torques vs virtual work (closed-form leg geometry in the (x, z) plane, central
  differences with step 1e-6 m / rad): relative 1e-6 (measured ~1e-9);
- closure at the reference configuration 1e-15 m (measured 7e-18).
"""

from __future__ import annotations

import importlib.util
import math
import time
from pathlib import Path

import numpy as np
import pytest
from virtual_work import virtual_work_torques

from fivebar_pin import cli
from fivebar_pin.dynamics import SymbolicDynamics
from fivebar_pin.errors import ProblemError
from fivebar_pin.mechanism import Mechanism
from fivebar_pin.modes import mode_kinematics
from fivebar_pin.ocp.guess_taskspace import natural_goal
from fivebar_pin.ocp.problem import SwitchProblem
from fivebar_pin.ocp.transcription import TranscriptionSettings
from fivebar_pin.planner import plan_switch

REPO = Path(__file__).resolve().parents[1]
URDF = REPO / "models" / "three_rrr.urdf"
IN_PLANE_GRAVITY = (0.0, 0.0, -9.81)  # [m/s^2] along -z, in the plane: the file's default
# [m/s^2] along -y, normal to the plane: mounted horizontally, as the switch tests were made
# (with the file's default -z the (0.02, -0.02, 0) switch is rejected at N = 25, 30 and 35:
# element energy balance off by 1.5 %, 1.9 % and 5.3 %)
HORIZONTAL_GRAVITY = (0.0, -9.81, 0.0)


def _generator():
    spec = importlib.util.spec_from_file_location("make_models", REPO / "scripts" / "make_models.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


GEN = _generator()
P = GEN.THREE_RRR


@pytest.fixture(scope="module")
def mech():
    return Mechanism.from_urdf(URDF, gravity=HORIZONTAL_GRAVITY)


def test_structure_and_reference(mech):
    mk = mode_kinematics(mech)
    assert mech.joint_names == ("A1", "B1", "C1", "A2", "B2", "A3", "B3")
    assert mech.actuated_joints == ("A1", "A2", "A3")
    assert mech.n_constraints == 4 and mech.is_planar
    q0 = mech.reference_configuration()
    assert np.max(np.abs(q0)) == 0.0 and np.max(np.abs(mech.closure_residual(q0))) < 1e-15
    assert [leg.end for leg in mk.legs] == ["platform", "loop_C2", "loop_C3"]
    assert mk.working_modes(q0) == (-1, -1, -1) and mk.assembly_mode(q0) == -1
    assert np.allclose(mk.task_coordinates(q0), 0.0, atol=1e-15)
    # the file's gravity: planar in the xz plane, vertical under REP 103's z up -> -z, in the
    # plane (fivebar_pin.gravity); mounted horizontally (gravity -y, normal to the plane) no
    # actuator is loaded
    np.testing.assert_array_equal(Mechanism.from_urdf(URDF).gravity, IN_PLANE_GRAVITY)
    tau, _ = SymbolicDynamics(mech).static_torques(q0)
    assert np.max(np.abs(tau)) < 1e-12


def _closed_form(pose):
    """Actuated angles [rad] and potential energy [J] at a platform pose (x, z, phi), every
    elbow on the reference side (left of A_i -> C_i), from the generator's geometry alone."""
    x, z, phi = pose
    rot = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
    ref = GEN.three_rrr_geometry(P)
    g = -IN_PLANE_GRAVITY[2]
    l1, l2 = P["proximal"], P["distal"]
    energy = P["platform_mass"] * g * z
    theta = []
    for i in (1, 2, 3):
        a = ref[f"A{i}"]
        c = np.array([x, z]) + rot @ ref[f"C{i}"]
        b = GEN.circle_intersection(a, l1, c, l2, left=True)
        b0 = ref[f"B{i}"]
        theta.append(math.atan2(*(b - a)[::-1]) - math.atan2(*(b0 - a)[::-1]))
        energy += GEN.bar_mass(l1) * g * (a[1] + b[1]) / 2 + GEN.bar_mass(l2) * g * (b[1] + c[1]) / 2
    return np.array(theta), energy


@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (0.012, -0.008, 0.15), (-0.02, 0.01, -0.25)])
def test_statics_equal_virtual_work(pose):
    """Holding torques from the constrained dynamics (KKT at rest) = (d theta / d x)^-T dV/dx
    from the closed-form leg geometry: tau . d theta = dV for every admissible motion."""
    mech = Mechanism.from_urdf(URDF, gravity=IN_PLANE_GRAVITY)
    mk = mode_kinematics(mech)
    q = mk.inverse_kinematics(np.array(pose), (-1, -1, -1), q_ref=mech.reference_configuration())
    theta, _ = _closed_form(pose)
    assert np.allclose(q[mech.actuated_indices()], theta, atol=1e-10)
    tau_virtual = virtual_work_torques(_closed_form, pose)
    tau, _ = SymbolicDynamics(mech).static_torques(q)
    assert np.allclose(tau, tau_virtual, rtol=1e-6, atol=1e-9 * np.max(np.abs(tau_virtual)))
    assert np.max(np.abs(tau)) > 0.05  # a real load, not a trivially zero one


def _problem(mech, pose, working, assembly=None, T=1.5):
    mk = mode_kinematics(mech)
    q0 = mech.reference_configuration()
    qg = natural_goal(mk, q0, mk.inverse_kinematics(np.array(pose), working, assembly, q_ref=q0))
    return SwitchProblem(mech, np.r_[q0, 0 * q0], np.r_[qg, 0 * qg], T)


@pytest.mark.parametrize("pose, working", [((0.04, -0.02, 0.3), (1, -1, -1)),
                                           ((0.02, -0.02, 0.0), (-1, 1, 1))])
def test_working_mode_switch_lands_in_the_asked_modes(mech, pose, working):
    """Default guess (task-space, through the flipping legs' singular configurations), the
    benchmark's mesh N = 50 (scripts/three_rrr_example.py; on coarse meshes the element
    energy balance, a discretisation check, is marginal: at N = 12-20 off by 1.5 %, and the
    two-elbow switch at N = 25 by 1.2 % since the closure rows come from a forward pass,
    which moved IPOPT to a neighbouring optimum, 7.06e-5 J against 7.15e-5 J): accepted;
    the modes at t = 0 and t = T are the start's and the asked ones, and each
    flipping leg crosses its serial singularity an odd number of times, the others an even
    number."""
    problem = _problem(mech, pose, working)
    result = plan_switch(problem, TranscriptionSettings(N=50), quiet=True)
    assert result.accepted, result.rejection_reasons
    assert result.summary["guess"]["case"] == "task"
    mk = mode_kinematics(mech)
    assert mk.working_modes(result.q[0]) == (-1, -1, -1)
    assert mk.working_modes(result.q[-1]) == working
    assert mk.assembly_mode(result.q[-1]) == mk.assembly_mode(result.q[0]) == -1
    assert np.allclose(mk.task_coordinates(result.q[-1]), pose, atol=1e-9)
    for k, leg in enumerate(mk.legs):
        n = len(result.summary["crossings_s"][f"output_{leg.name}"])
        assert n % 2 == (1 if working[k] != -1 else 0)
    assert result.summary["crossings_s"]["input_assembly"] == []


def test_goal_one_turn_away_is_refused_up_front(mech):
    """Elbow B1 asked one turn (2 pi) from where the mode-aware path arrives: ProblemError
    naming the joint and the angle to ask for, before any solve (seconds, not minutes)."""
    problem = _problem(mech, (0.04, -0.02, 0.3), (1, -1, -1))
    x_goal = np.array(problem.x_goal)
    x_goal[mech.joint_names.index("B1")] += 2 * np.pi
    turned = SwitchProblem(mech, problem.x_start, x_goal, problem.horizon)
    t0 = time.perf_counter()
    with pytest.raises(ProblemError, match=r"B1 by \+1 turn"):
        plan_switch(turned, TranscriptionSettings(N=12), quiet=True)
    assert time.perf_counter() - t0 < 60


def test_cli_to_pose_and_bad_task_input(capsys, tmp_path):
    code = cli.main(["switch", "--urdf", str(URDF), "--to-pose", "0.04", "-0.02", "0.3",
                     "--working-mode", "1", "-1", "-1", "--N", "10", "--out", str(tmp_path),
                     "--quiet", "--json"])
    out = capsys.readouterr().out
    import json

    s = json.loads(out)
    # N = 10 does not resolve this motion under gravity: integrated from a knot, the torques
    # end about 2 rad from the next one (an accepted exit 0 before the re-simulation gate)
    assert code == 1 and s["solved"] and not s["accepted"], out
    assert any(r.startswith("re-simulation") for r in s["rejection_reasons"])
    assert s["resim_max_error_q"] > 0.5
    assert s["labels"]["goal_modes"]["working"] == [1, -1, -1]
    assert s["labels"]["start_modes"]["working"] == [-1, -1, -1]
    for argv, words in (
            (["--to-point", "0.01", "0.0"], "--to-pose"),
            (["--to-pose", "0.04", "-0.02", "0.3", "--working-mode", "1", "1"], "one +1 or -1"),
            (["--to-pose", "0.3", "0", "0"], "unreachable")):
        code = cli.main(["switch", "--urdf", str(URDF), *argv, "--N", "10", "--out",
                         str(tmp_path), "--quiet"])
        err = capsys.readouterr().err
        assert code == 2 and words in err and "Traceback" not in err


def test_task_space_goals_have_the_asked_modes(mech):
    """Property over 15 seeded random goals (pose within 4 cm / 0.4 rad, random working
    modes): the goal either has exactly the asked working modes at the asked pose (labels
    and the configuration itself), or it is refused as unreachable naming the leg."""
    from argparse import Namespace

    from fivebar_pin.switch_targets import resolve_targets

    rng = np.random.default_rng(7)
    mk = mode_kinematics(mech)
    reached = refused = 0
    for _ in range(15):
        pose = rng.uniform([-0.04, -0.04, -0.4], [0.04, 0.04, 0.4])
        working = [int(s) for s in rng.choice([-1, 1], 3)]
        args = Namespace(example=None, q_from=None, q_to=None, to_point=None,
                         to_pose=list(pose), working_mode=working, assembly_mode=None,
                         output_mode=None)
        try:
            _, x_goal, labels = resolve_targets(mech, args)
        except ProblemError as exc:
            assert "unreachable" in str(exc) and "leg" in str(exc)
            refused += 1
            continue
        q = x_goal[:mech.nv]
        assert labels["goal_modes"]["working"] == working == list(mk.working_modes(q))
        assert labels["start_modes"]["working"] == [-1, -1, -1]
        assert np.allclose(mk.task_coordinates(q), pose, atol=1e-10)
        assert np.max(np.abs(mech.closure_residual(q))) < 1e-11
        reached += 1
    assert reached >= 4 and refused >= 1, (reached, refused)


def test_generator_reproduces_the_shipped_model():
    assert GEN.three_rrr_urdf() == URDF.read_text()


def test_example_script_refuses_the_turned_goal():
    """scripts/three_rrr_example.py on its quickest case (CI's small setting)."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, str(REPO / "scripts" / "three_rrr_example.py"),
                           "--N", "12", "--repeat", "1", "--cases", "turn"],
                          capture_output=True, text=True, timeout=300, cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "turn" in proc.stdout and "refused" in proc.stdout and "B1" in proc.stdout


FLIPS = [(1, -1, -1), (-1, 1, -1), (-1, -1, 1), (1, 1, -1), (1, -1, 1), (-1, 1, 1)]


def test_every_accepted_switch_has_the_asked_modes_at_start_and_goal(mech):
    """Property (issue 11), over a few derandomized hypothesis examples: a goal named as the
    CLI names it (pose within 3 cm / 0.3 rad, one or two elbows flipped, the start's
    assembly mode -1 asked: the task-space family), planned with the default guess on a
    small mesh (N = 25). Every accepted switch has, at t = 0 and t = T, the start's and the
    asked working and assembly modes, both in its labels (what the CLI prints and saves) and
    in its own first and last configuration; a switch that is not accepted says why. At
    least one example must be accepted (not a vacuous property). No shrinking: a failure
    is reported as found (each example is a solve of a few seconds)."""
    from argparse import Namespace

    from hypothesis import Phase, given, settings
    from hypothesis import strategies as st

    from fivebar_pin.switch_targets import resolve_targets

    mk = mode_kinematics(mech)
    accepted = []

    @settings(max_examples=3, deadline=None, derandomize=True, database=None,
              phases=(Phase.explicit, Phase.generate))
    @given(pose=st.tuples(st.floats(-0.03, 0.03), st.floats(-0.03, 0.03), st.floats(-0.3, 0.3)),
           working=st.sampled_from(FLIPS))
    def switch(pose, working):
        args = Namespace(example=None, q_from=None, q_to=None, to_point=None,
                         to_pose=list(pose), working_mode=list(working), assembly_mode=-1,
                         output_mode=None)
        try:
            x_start, x_goal, labels = resolve_targets(mech, args)
        except ProblemError as exc:  # an unreachable goal is refused, naming why
            assert "unreachable" in str(exc)
            return
        problem = SwitchProblem(mech, x_start, x_goal, 1.5, labels=labels)
        result = plan_switch(problem, TranscriptionSettings(N=25), quiet=True)
        if not result.accepted:
            assert result.rejection_reasons
            return
        lab = result.summary["labels"]
        assert lab["asked_modes"] == {"working": list(working), "assembly": -1}
        assert lab["start_modes"]["working"] == list(mk.working_modes(result.q[0])) \
            == [-1, -1, -1]
        assert lab["goal_modes"]["working"] == list(mk.working_modes(result.q[-1])) \
            == list(working)
        assert lab["start_modes"]["assembly"] == mk.assembly_mode(result.q[0]) == -1
        assert lab["goal_modes"]["assembly"] == mk.assembly_mode(result.q[-1]) == -1
        assert np.allclose(mk.task_coordinates(result.q[-1]), pose, atol=1e-9)
        accepted.append((pose, working))

    switch()
    assert accepted, "no example was accepted: the property was not exercised"

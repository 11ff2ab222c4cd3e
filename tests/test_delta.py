"""The Delta robot (models/delta.urdf): structure, holding torques against an independent
virtual-work calculation (closed-form Delta inverse kinematics), leg measures at a serial
singularity, and (slow) a planned working-mode switch landing in the asked modes.

Tolerances (measured in the comments): holding torques vs virtual work, relative 1e-6
(measured ~1e-9); closed-form vs generic inverse kinematics 1e-10 rad (measured ~1e-15).
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from virtual_work import virtual_work_torques

from fivebar_pin.dynamics import SymbolicDynamics
from fivebar_pin.mechanism import Mechanism
from fivebar_pin.modes import mode_kinematics
from fivebar_pin.ocp.transcription import TranscriptionSettings
from fivebar_pin.planner import plan_switch

REPO = Path(__file__).resolve().parents[1]
URDF = REPO / "models" / "delta.urdf"
G = 9.81
GRAVITY = np.array([0.0, 0.0, -G])  # [m/s^2] the file's default: spatial URDF, REP 103 z up


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


GEN = _load("make_models", REPO / "scripts" / "make_models.py")
P = GEN.DELTA


@pytest.fixture(scope="module")
def mech():
    return Mechanism.from_urdf(URDF)


def test_structure_and_reference(mech):
    mk = mode_kinematics(mech)
    np.testing.assert_array_equal(mech.gravity, GRAVITY)
    assert mech.nv == 9 and mech.n_constraints == 6 and not mech.is_planar
    assert mech.actuated_joints == ("A1", "A2", "A3")
    q0 = mech.reference_configuration()
    assert np.max(np.abs(mech.closure_residual(q0))) < 1e-15
    assert [len(leg.joints) for leg in mk.legs] == [3, 3, 3]
    assert mk.task_labels == ("x [m]", "y [m]", "z [m]")
    assert np.allclose(mk.task_coordinates(q0), GEN.delta_geometry(P)["P"], atol=1e-15)
    assert mk.working_modes(q0) == (-1, -1, -1) and mk.assembly_mode(q0) == 1
    # the legs are alike: the same measure by symmetry
    assert np.ptp(mk.leg_measures(q0)) < 1e-12


def _arm_angles(point):
    """Closed-form inverse kinematics: arm rotations about u_i from the reference [rad] with
    |P - B_i| = rod, the branch of the reference; B_i and the potential energy [J] in
    :data:`GRAVITY`, V = -sum m g . c (c: centres of mass)."""
    g = GEN.delta_geometry(P)
    up = np.array([0.0, 0.0, 1.0])  # the file is z up
    beta = math.radians(P["arm_down_deg"])
    la, lb = P["arm"], P["rod"]
    theta, energy = [], -P["platform_mass"] * GRAVITY @ point
    for i in (1, 2, 3):
        a = g[f"A{i}"]
        r = (a - 0) / np.linalg.norm(a)
        p = np.asarray(point) - a
        k = (p @ p + la**2 - lb**2) / (2 * la)
        big_r, delta = math.hypot(p @ r, p @ up), math.atan2(p @ up, p @ r)
        phis = [s * math.acos(k / big_r) - delta for s in (1, -1)]
        phi = min(phis, key=lambda f: abs(math.remainder(f - beta, 2 * math.pi)))
        theta.append(math.remainder(phi - beta, 2 * math.pi))
        b = a + la * (math.cos(phi) * r - math.sin(phi) * up)
        energy -= GEN.bar_mass(la) * GRAVITY @ (a + b) / 2
        energy -= GEN.bar_mass(lb) * GRAVITY @ (b + point) / 2
    return np.array(theta), energy


@pytest.mark.parametrize("point", [(0.0, 0.0, -0.1256), (0.02, 0.01, -0.15),
                                   (-0.03, -0.02, -0.17)])
def test_statics_equal_virtual_work(mech, point):
    """tau . d theta = dV: tau = (d theta / d P)^-T grad V, both from the closed form."""
    mk = mode_kinematics(mech)
    q = mk.inverse_kinematics(np.array(point), (-1, -1, -1), q_ref=mech.reference_configuration())
    theta, _ = _arm_angles(point)
    assert np.allclose(q[mech.actuated_indices()], theta, atol=1e-10)
    tau_virtual = virtual_work_torques(_arm_angles, point)
    tau, _ = SymbolicDynamics(mech).static_torques(q)
    assert np.allclose(tau, tau_virtual, rtol=1e-6, atol=1e-9)
    assert np.min(np.abs(tau)) > 0.05


def test_leg_singular_configuration_has_the_rod_normal_to_the_elbow_velocity(mech):
    """Leg 1's serial singularity: the rod B1P normal to the elbow's velocity u1 x (B1 - A1)."""
    import pinocchio as pin

    mk = mode_kinematics(mech)
    q = mk.leg_singular_configuration(np.array([0.0, 0.03, -0.15]), 0,
                                      mech.reference_configuration())
    assert q is not None and abs(mk.leg_measures(q)[0]) < 1e-9
    model = mech.model
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    a = data.oMi[model.getJointId("A1")].translation
    b = data.oMi[model.getJointId("B1u")].translation
    u = data.oMi[model.getJointId("A1")].rotation @ GEN.delta_geometry(P)["u1"]
    point = mk.task_coordinates(q)
    elbow_velocity = np.cross(u, b - a)
    rod = point - b
    assert abs(elbow_velocity @ rod) / (np.linalg.norm(elbow_velocity) * np.linalg.norm(rod)) < 1e-8


@pytest.mark.parametrize("point", [(0.0, 0.0, -0.1256), (0.02, 0.01, -0.15)])
def test_a_universal_joint_flip_keeps_every_label(mech, point):
    """Turning a leg's rod half a turn about its own axis (B_ku + pi, pi - B_kw: the same
    joint points, the universal joint's other representation) is not a mode change. The
    sign of det(J_leg) alone flips there (the audit found the two labels in leg_solutions);
    the measures now carry each universal joint's representation sign (modes/generic.py),
    so every working mode and the assembly mode stay, and the measures' magnitudes too."""
    mk = mode_kinematics(mech)
    assert [p.leg for p in mk.universal_pairs] == [0, 1, 2]
    q = mk.inverse_kinematics(np.array(point), (-1, -1, -1), q_ref=mech.reference_configuration())
    for leg in mk.legs:
        flipped = q.copy()
        u, w = leg.joints[1:]
        flipped[u], flipped[w] = flipped[u] + np.pi, np.pi - flipped[w]
        assert np.max(np.abs(mech.closure_residual(flipped))) < 1e-12
        assert np.allclose(mk.task_coordinates(flipped), point, atol=1e-12)
        for labels in (mk.labels(flipped), mk.labels(q)):
            assert (labels.working, labels.assembly) == ((-1, -1, -1), 1)
        np.testing.assert_allclose(mk.leg_measures(flipped), mk.leg_measures(q), atol=1e-12)
        assert mk.input_measure(flipped) == pytest.approx(mk.input_measure(q), abs=1e-12)


def _variant(tmp_path, name: str, edit) -> Mechanism:
    """models/delta.urdf with ``edit(text) -> text`` applied, loaded."""
    path = tmp_path / f"{name}.urdf"
    path.write_text(edit(URDF.read_text()))
    return Mechanism.from_urdf(path)


def _tilt_wrist_axes(text: str, degrees: float) -> str:
    """Each B_kw axis turned by ``degrees`` towards its B_ku axis (the axes still meet)."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(text)
    joints = {j.get("name"): j for j in root.iter("joint")}
    a = math.radians(degrees)
    for k in (1, 2, 3):
        u = np.array(joints[f"B{k}u"].find("axis").get("xyz").split(), float)
        w = np.array(joints[f"B{k}w"].find("axis").get("xyz").split(), float)
        tilted = math.cos(a) * w + math.sin(a) * u
        joints[f"B{k}w"].find("axis").set("xyz", " ".join(repr(float(c)) for c in tilted))
    return ET.tostring(root, encoding="unicode")


@pytest.mark.parametrize("variant", ["rounded to 6 digits", "wrist axes tilted 10 deg"])
def test_universal_joints_of_an_imprecise_or_skewed_file_are_seen(tmp_path, variant):
    """The audit's Delta written with 6 significant digits (the axes then miss perpendicular
    by 5e-8 and meeting by 1e-8 m; the loops close to 6e-14) had lost the correction on legs
    2 and 3, and intersecting axes at 10 deg from perpendicular on every leg: each leg's flip
    gave opposite labels again. The axes now only have to meet within 1e-6 m, at any angle."""
    import re

    if variant.startswith("rounded"):
        mech = _variant(tmp_path, "rounded", lambda t: re.sub(
            r"-?\d+\.\d+(?:e-?\d+)?", lambda m: f"{float(m.group(0)):.6g}", t))
    else:
        mech = _variant(tmp_path, "tilted", lambda t: _tilt_wrist_axes(t, 10.0))
    mk = mode_kinematics(mech)
    assert [p.leg for p in mk.universal_pairs] == [0, 1, 2]
    point = np.array([0.02, 0.01, -0.15])
    q = mk.inverse_kinematics(point, (-1, -1, -1), q_ref=mech.reference_configuration())
    for k, leg in enumerate(mk.legs):
        sols = mk.leg_solutions(k, q, point)
        by_arm = {}
        for s in sols:
            arm = round(math.remainder(s[leg.joints[0]], 2 * math.pi), 6)
            by_arm.setdefault(arm, set()).add(mk.working_modes(s)[k])
        assert len(by_arm) == 2 and sorted(len(v) for v in by_arm.values()) == [1, 1], by_arm
        assert {next(iter(v)) for v in by_arm.values()} == {-1, 1}


def test_leg_solutions_are_distinct_poses(mech):
    """A solution exactly pi from the reference wraps to +pi or -pi: the audit found 8
    "distinct" solutions of leg 1 at (0, 0.03, -0.15) that were 4 poses. Now each pose once
    (revolute joints compared modulo 2 pi): two elbows x two universal-joint representations."""
    mk = mode_kinematics(mech)
    q0 = mech.reference_configuration()
    for point in ([0.0, 0.03, -0.15], [0.02, 0.01, -0.15]):
        q = mk.inverse_kinematics(np.array(point), (-1, -1, -1), q_ref=q0)
        for k, leg in enumerate(mk.legs):
            sols = mk.leg_solutions(k, q, np.array(point))
            assert len(sols) == 4, (point, k, [s[list(leg.joints)] for s in sols])


def test_the_working_mode_is_the_elbow_branch(mech):
    """Every solution of a leg's inverse kinematics (both elbows, each in both universal-joint
    representations) is labelled by its elbow alone: -1 on the reference's branch of the
    closed-form arm angle (:func:`_arm_angles`), +1 on the other. (Each leg is solved with
    the platform at the point, as the inverse kinematics does.)"""
    mk = mode_kinematics(mech)
    point = np.array([0.02, 0.01, -0.15])
    theta, _ = _arm_angles(point)
    q = mk.inverse_kinematics(point, (-1, -1, -1), q_ref=mech.reference_configuration())
    for k, leg in enumerate(mk.legs):
        sols = mk.leg_solutions(k, q, point)
        arms = [math.remainder(s[leg.joints[0]] - theta[k], 2 * math.pi) for s in sols]
        same = [abs(a) < 1e-9 for a in arms]
        assert sum(same) >= 2 and len(sols) - sum(same) >= 2  # two representations each
        for s, on_reference_branch in zip(sols, same, strict=True):
            assert mk.working_modes(s)[k] == (-1 if on_reference_branch else 1)


@pytest.mark.slow
def test_working_mode_switch_is_accepted_in_the_asked_modes(mech):
    """scripts/delta_example.py's switch on a small mesh: accepted, leg 1 flipped, the others
    and the assembly mode as at the start."""
    example = _load("delta_example", REPO / "scripts" / "delta_example.py")
    result = plan_switch(example.delta_problem(mech), TranscriptionSettings(N=20), quiet=True)
    assert result.accepted, result.rejection_reasons
    mk = mode_kinematics(mech)
    assert mk.working_modes(result.q[-1]) == example.WORKING
    assert mk.assembly_mode(result.q[-1]) == mk.assembly_mode(result.q[0])
    assert len(result.summary["crossings_s"]["output_leg1"]) % 2 == 1


def test_generator_reproduces_the_shipped_model():
    assert GEN.delta_urdf() == URDF.read_text()


@pytest.mark.slow
def test_example_script_saves_and_exports(tmp_path):
    """scripts/delta_example.py on a small mesh: the result and the browser page."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, str(REPO / "scripts" / "delta_example.py"), "--N",
                           "12", "--out", str(tmp_path)], capture_output=True, text=True,
                          timeout=900, cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "delta_leg1.npz").exists()
    assert (tmp_path / "delta_leg1.html").stat().st_size > 100_000

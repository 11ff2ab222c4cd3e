"""Mode kinematics (fivebar_pin.modes): the generic measures from the Jacobians against the
paper's five-bar closed forms and against hand-derived 3-RRR geometry; scale invariance;
Jacobians against finite differences; leg inverse kinematics on every branch.

Tolerances (measured in the comments):
- generic raw leg determinants vs the closed-form dyad cross products: relative 1e-9
  (measured ~1e-13); the passive-Jacobian determinant vs -cross(F - C, F - D): 1e-9;
- measures of a mechanism scaled by 2.5 vs the original at the same angles: 1e-12
  (measured ~1e-15);
- task Jacobian vs central differences (step 1e-6): 1e-7 (measured ~1e-10);
- inverse kinematics: task error and closure 1e-11 (measured ~1e-16).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from fivebar_pin import fivebar as fb
from fivebar_pin.errors import AssemblyError
from fivebar_pin.examples import load_fivebar
from fivebar_pin.mechanism import Mechanism
from fivebar_pin.modes import GenericModes, mode_kinematics
from fivebar_pin.modes.fivebar import FiveBarModes

REPO = Path(__file__).resolve().parents[1]
THREE_RRR = REPO / "models" / "three_rrr.urdf"
RNG_SEED = 20240611


def _generator():
    spec = importlib.util.spec_from_file_location("make_models", REPO / "scripts" / "make_models.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


GEN = _generator()


@pytest.fixture(scope="module")
def five():
    mech = load_fivebar()
    return mech, mode_kinematics(mech, generic=True), mode_kinematics(mech)


@pytest.fixture(scope="module")
def rrr():
    mech = Mechanism.from_urdf(THREE_RRR)
    return mech, mode_kinematics(mech)


def _fivebar_configurations(mech, count=40):
    """Assembled configurations (Pinocchio order) on both forward-kinematics branches."""
    rng = np.random.default_rng(RNG_SEED)
    out = []
    while len(out) < count:
        phi, psi = rng.uniform(-np.pi, np.pi, 2)
        for qp in fb.forward_kinematics_all(phi, psi):
            out.append((qp, fb.q_paper_to_pinocchio(qp, mech.joint_names)))
    return out


def test_registry_picks_the_closed_form_only_for_the_paper_fivebar(five, rrr):
    mech, generic, closed = five
    assert isinstance(closed, FiveBarModes) and isinstance(generic, GenericModes)
    assert isinstance(rrr[1], GenericModes)
    assert [leg.name for leg in generic.legs] == ["leg1", "leg2"]
    assert [tuple(mech.joint_names[i] for i in leg.joints) for leg in generic.legs] == \
        [("A0", "C"), ("B0", "D")]
    fourbar = Mechanism.from_urdf(REPO / "models" / "fourbar.urdf")
    mk = mode_kinematics(fourbar)
    assert mk.legs == () and "no output frame" in mk.no_legs_reason


def test_generic_leg_measures_are_the_fivebar_dyad_cross_products(five):
    """det J_leg = cross(C - A0, P - C) = l_A0C l_CP m_A and cross(D - B0, F - D) =
    l_B0D l_DF m_B (Eq. 2's det(dg/dTheta) / 4 is their product); the normalised measures
    have the closed forms' signs, so the working modes are the paper's output modes."""
    mech, generic, closed = five
    g = fb.PAPER_GEOMETRY
    for qp, q in _fivebar_configurations(mech):
        det_a, det_b = (np.linalg.det(j) for j in generic.leg_jacobians(q))
        m_a, m_b = fb.output_mode_measures(qp)
        assert det_a == pytest.approx(g.l_A0C * g.l_CP * m_a, rel=1e-9, abs=1e-15)
        assert det_b == pytest.approx(g.l_B0D * g.l_DF * m_b, rel=1e-9, abs=1e-15)
        assert generic.working_modes(q) == closed.working_modes(q) == fb.output_mode(qp)
        assert np.prod(generic.leg_measures(q)) * fb.output_singularity_measure(qp) >= 0


def test_generic_assembly_mode_is_minus_the_paper_input_mode(five):
    """With the loop cut at F, det J_p = -cross(F - C, F - D) = -l_CF l_DF sin(CFD): the
    generic assembly mode is the opposite of the paper's input mode, everywhere."""
    mech, generic, closed = five
    g = fb.PAPER_GEOMETRY
    for qp, q in _fivebar_configurations(mech):
        det_p = np.linalg.det(generic.passive_jacobian(q))
        assert det_p == pytest.approx(-g.l_CF * g.l_DF * fb.input_mode_measure(qp), rel=1e-9,
                                      abs=1e-15)
        assert generic.assembly_mode(q) == -closed.assembly_mode(q) == -fb.input_mode(qp)


def test_generic_measures_vanish_at_the_fivebar_singularities(five):
    """A stretched dyad A0-C-P (phi chosen so C lies on A0P) and C, F, D collinear."""
    mech, generic, _ = five
    g = fb.PAPER_GEOMETRY
    # dyad A0-C-P stretched: P on the ray through C at distance l_A0C + l_CP from A0
    qs = fb.inverse_kinematics(g.A0 + (g.l_A0C + g.l_CP - 1e-12) * np.array([0.6, -0.8]))
    assert qs, "the stretched dyad A0-C-P must be reachable"
    for qp in qs:
        q = fb.q_paper_to_pinocchio(qp, mech.joint_names)
        assert abs(generic.leg_measures(q)[0]) < 1e-5
    # input singularity: forward kinematics at |C - D| = l_CF + l_DF (tangent circles)
    found = 0
    for phi in np.linspace(-np.pi, np.pi, 721):
        c = g.A0 + fb.rotation(phi) @ (g.C0 - g.A0)
        for psi in np.linspace(-np.pi, np.pi, 721):
            d = g.B0 + fb.rotation(psi) @ (g.D0 - g.B0)
            if abs(np.linalg.norm(c - d) - (g.l_CF + g.l_DF)) < 2e-5:
                sols = fb.forward_kinematics_all(phi, psi)
                if sols:
                    q = fb.q_paper_to_pinocchio(sols[0], mech.joint_names)
                    assert abs(generic.input_measure(q)) < 0.05
                    found += 1
                break
        if found >= 3:
            break
    assert found >= 3


def test_generic_inverse_kinematics_matches_the_fivebar_closed_form(five):
    """All four output modes at Example 1's P: the same configurations modulo 2 pi."""
    mech, generic, closed = five
    q_ref = closed.default_start()
    for qp, _ in _fivebar_configurations(mech, 6):
        p = fb.end_effector(qp)
        for mode in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
            try:
                q_closed = closed.inverse_kinematics(p, mode, q_ref=q_ref)
            except AssemblyError:
                with pytest.raises(AssemblyError):
                    generic.inverse_kinematics(p, mode, q_ref=q_ref)
                continue
            q_gen = generic.inverse_kinematics(p, mode, q_ref=q_ref)
            d = np.mod(q_gen - q_closed + np.pi, 2 * np.pi) - np.pi
            assert np.max(np.abs(d)) < 1e-8
            assert generic.working_modes(q_gen) == mode


@pytest.mark.parametrize("which", ["closed form", "generic"])
def test_crossing_values_are_the_measures_row_by_row(five, which):
    """crossing_values(Q) (the five-bar's array arithmetic, and the generic default) equals
    each crossing measure called per configuration, to rounding (1e-15)."""
    mech, generic, closed = five
    modes = closed if which == "closed form" else generic
    Q = np.array([q for _, q in _fivebar_configurations(mech, 30)])
    values = modes.crossing_values(Q)
    measures = modes.crossing_measures()
    assert list(values) == list(measures)
    for name, fun in measures.items():
        row_by_row = np.array([fun(q) for q in Q])
        assert values[name].shape == (len(Q),)
        np.testing.assert_allclose(values[name], row_by_row, rtol=0, atol=1e-15)
        assert np.all(np.sign(values[name]) == np.sign(row_by_row))


def test_mode_measures_along_refuses_a_wrong_shape():
    from fivebar_pin.errors import ProblemError

    with pytest.raises(ProblemError, match=r"shape \(4, K\), got shape \(3, 2\)"):
        fb.mode_measures_along(np.zeros((3, 2)))


def test_rr_leg_measure_is_the_sine_of_its_closed_form(rrr):
    """A closing RR leg (A_i, B_i -> C_i): measure = cross(B - A, C - B) / (|C - A| |C - B|)
    (the two joint screws' columns E(C - A), E(C - B) normalised), from the joint positions
    of Pinocchio's forward kinematics in the (x, z) plane."""
    import pinocchio as pin

    mech, mk = rrr
    model = mech.model
    data = model.createData()
    rng = np.random.default_rng(RNG_SEED)
    x0 = np.zeros(3)
    for _ in range(10):
        x = x0 + rng.uniform([-0.03, -0.03, -0.3], [0.03, 0.03, 0.3])
        modes = tuple(rng.choice([-1, 1], 3))
        try:
            q = mk.inverse_kinematics(x, modes, q_ref=mech.reference_configuration())
        except AssemblyError:
            continue
        pin.forwardKinematics(model, data, q)
        xz = lambda name: data.oMi[model.getJointId(name)].translation[[0, 2]]  # noqa: E731
        for k, leg in enumerate(mk.legs[1:], start=1):
            a, b = xz(f"A{k + 1}"), xz(f"B{k + 1}")
            lc = next(lc for lc in mech.loops if lc.name == leg.end)
            c = (data.oMi[lc.joint2] * lc.placement2).translation[[0, 2]]
            cross = (b - a)[0] * (c - b)[1] - (b - a)[1] * (c - b)[0]
            expect = cross / (np.linalg.norm(c - a) * np.linalg.norm(c - b))
            assert mk.leg_measures(q)[k] == pytest.approx(expect, rel=1e-10, abs=1e-14)


def test_measures_are_scale_invariant(tmp_path):
    """The 3-RRR with every length times 2.5: same angles, same measures (1e-12)."""
    p = dict(GEN.THREE_RRR)
    for key in ("base_radius", "platform_radius", "proximal", "distal"):
        p[key] = 2.5 * p[key]
    path = tmp_path / "big.urdf"
    path.write_text(GEN.three_rrr_urdf(p))
    small = mode_kinematics(Mechanism.from_urdf(THREE_RRR))
    big = mode_kinematics(Mechanism.from_urdf(path))
    rng = np.random.default_rng(RNG_SEED)
    checked = 0
    for _ in range(20):
        x = rng.uniform([-0.03, -0.03, -0.3], [0.03, 0.03, 0.3])
        try:
            q = small.inverse_kinematics(x, (-1, -1, -1))
        except AssemblyError:
            continue
        assert np.allclose(big.leg_measures(q), small.leg_measures(q), atol=1e-12)
        assert big.input_measure(q) == pytest.approx(small.input_measure(q), abs=1e-12)
        checked += 1
    assert checked >= 10


def test_task_jacobian_matches_finite_differences(rrr):
    """Leg 1's serial Jacobian (the platform pose (x, z, phi) by leg 1's joints; the phi row
    scaled by L) against central differences of task_coordinates."""
    mech, mk = rrr
    q = mk.inverse_kinematics(np.array([0.01, -0.02, 0.2]), (-1, -1, -1))
    jac = mk.leg_jacobians(q)[0]
    eps = 1e-6
    cols = []
    for i in mk.legs[0].joints:
        e = np.zeros(mech.nv)
        e[i] = eps
        cols.append((mk.task_coordinates(q + e) - mk.task_coordinates(q - e)) / (2 * eps))
    fd = np.array(cols).T
    fd[2] *= mk.length_m
    assert np.allclose(jac, fd, atol=1e-7)


def test_three_rrr_inverse_kinematics_every_working_mode(rrr):
    """Each of the 8 working-mode combinations at the reference pose: closed loops, the asked
    pose and modes; a mode the leg cannot take is refused with the leg's name."""
    mech, mk = rrr
    x = np.zeros(3)
    for modes in np.ndindex(2, 2, 2):
        want = tuple(1 if m else -1 for m in modes)
        q = mk.inverse_kinematics(x, want, q_ref=mech.reference_configuration())
        assert np.max(np.abs(mech.closure_residual(q))) < 1e-11
        assert np.allclose(mk.task_coordinates(q), x, atol=1e-11)
        assert mk.working_modes(q) == want
    with pytest.raises(AssemblyError, match="leg1"):
        mk.inverse_kinematics(np.array([0.2, 0.0, 0.0]), (-1, -1, -1))


def test_leg_singular_configuration_is_stretched_or_folded(rrr):
    """The via configuration of the task-space guess: leg 1's measure zero exactly where
    |C1 - A1| = l1 + l2 (stretched) or |l1 - l2| (folded), the loops closed."""
    import pinocchio as pin

    mech, mk = rrr
    q0 = mech.reference_configuration()
    q = mk.leg_singular_configuration(np.array([0.03, -0.03, 0.3]), 0, q0)
    assert q is not None
    assert np.max(np.abs(mech.closure_residual(q))) < 1e-11
    model = mech.model
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    a = data.oMi[model.getJointId("A1")].translation
    c = data.oMi[model.getJointId("C1")].translation
    p = GEN.THREE_RRR
    dist = np.linalg.norm(c - a)
    assert min(abs(dist - p["proximal"] - p["distal"]),
               abs(dist - abs(p["proximal"] - p["distal"]))) < 1e-9
    assert abs(mk.leg_measures(q)[0]) < 1e-9


def test_generic_pipeline_files_never_name_the_fivebar():
    """Issue 11: `grep -n "fivebar" fivebar_pin/planner.py fivebar_pin/statics.py` finds
    nothing: the five-bar lives behind the generic mode interface (modes/fivebar.py)."""
    from pathlib import Path

    package = Path(__file__).resolve().parents[1] / "fivebar_pin"
    for name in ("planner.py", "statics.py"):
        lines = [f"{name}:{i}: {line}" for i, line in
                 enumerate((package / name).read_text().splitlines(), start=1)
                 if "fivebar" in line]
        assert lines == [], lines


def test_a_closed_form_applies_to_its_own_output_frame_only():
    """FiveBarModes knows P (link_payload) only: asked for another frame it had reported P's
    modes under that frame's name; mode_kinematics now gives that frame the generic modes."""
    from fivebar_pin.errors import ModelError

    mech = load_fivebar()
    assert isinstance(mode_kinematics(mech), FiveBarModes)
    assert isinstance(mode_kinematics(mech, "link_payload"), FiveBarModes)
    other = mode_kinematics(mech, "link_B0D")
    assert isinstance(other, GenericModes) and other.end_effector == "link_B0D"
    with pytest.raises(ModelError, match="link_payload"):
        FiveBarModes(mech, "link_B0D")


def test_statics_prints_the_assembly_mode_switch_takes(capsys, tmp_path):
    """The audit: `statics --actuated A0 B0 --actuated-q 0.1 0.2` (the generic statics path)
    printed the paper's five-bar at assembly mode +1 (the sign of det J_p, the generic
    convention), and `switch --to-point` of its point with `--assembly-mode +1` was refused
    ("no assembly ... in input mode +1"). Statics now labels with the mode kinematics switch
    uses (the paper's input mode, -sign det J_p): -1, and switch takes exactly those modes."""
    import json

    from fivebar_pin.cli import main

    assert main(["statics", "--actuated", "A0", "B0", "--actuated-q", "0.1", "0.2",
                 "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["det_passive_jacobian"] > 0 and rep["input_mode"] == rep["assembly_mode"] == -1
    x, y = rep["task_coordinates"]
    w1, w2 = rep["working_modes"]
    code = main(["switch", "--to-point", repr(x), repr(y), "--output-mode", str(w1), str(w2),
                 "--assembly-mode", str(rep["assembly_mode"]), "--N", "10", "--quiet",
                 "--json", "--out", str(tmp_path)])
    out, err = capsys.readouterr()
    assert code in (0, 1), err
    goal = json.loads(out)["labels"]["goal_modes"]
    assert (goal["working"], goal["assembly"]) == ([w1, w2], rep["assembly_mode"])


def test_statics_prints_one_assembly_mode_whatever_the_output_frame(capsys):
    """A second audit: with `--end-effector payload_P` (P's own frame, not link_payload)
    statics printed assembly mode +1 for the pose it prints as -1 with link_payload: the
    assembly mode came from the frame's (generic) mode kinematics. It does not depend on the
    output frame, and is now the mechanism's own (the paper's sign here), as switch reads it."""
    import json

    from fivebar_pin.cli import main

    seen = []
    for frame in ("link_payload", "payload_P"):
        assert main(["statics", "--actuated-q", "0.3", "2.8", "--end-effector", frame,
                     "--json"]) == 0
        rep = json.loads(capsys.readouterr().out)
        seen.append((rep["input_mode"], rep["assembly_mode"], round(rep["input_measure"], 12),
                     tuple(rep["working_modes"])))
    assert seen[0] == seen[1] and seen[0][:2] == (-1, -1), seen


def test_crossing_values_of_no_configuration_are_empty():
    """crossing_values(np.zeros((0, nv))) had raised (a reshape of size 0 to (0, -1))."""
    mech = Mechanism.from_urdf(REPO / "models" / "delta.urdf")
    values = mode_kinematics(mech).crossing_values(np.zeros((0, mech.nv)))
    assert values and all(v.shape == (0,) for v in values.values())


def test_the_closed_forms_move_legs_and_find_singular_poses_like_the_generic_ones(five):
    """The task-space guess and the mode-region figure call ``newton_leg`` and
    ``leg_singular_configuration`` of whatever mode kinematics the mechanism has; the paper's
    five-bar's (closed forms) had neither (the audit: every multi-start of 10 or more starts
    lost its "taskspace" start to "AttributeError: 'FiveBarModes' object has no attribute
    '_newton_leg'"). They now come from the generic modes on the same legs. Tolerances: the
    task point and the closure 1e-12 (measured ~1e-15), the leg measure at the singular pose
    1e-9 (measured ~2e-16)."""
    five, _, mk = five
    assert isinstance(mk, FiveBarModes)
    q = mk.default_start()
    x = mk.task_coordinates(q)
    target = x + np.array([1e-3, -5e-4])  # [m]
    q1 = mk.newton_leg(1, mk.newton_leg(0, q, target), target)
    np.testing.assert_allclose(mk.task_coordinates(q1), target, atol=1e-12)
    assert np.max(np.abs(five.closure_residual(q1))) < 1e-12
    assert mk.labels(q1) == mk.labels(q)  # Newton from q keeps every branch
    for leg in (0, 1):
        qs = mk.leg_singular_configuration(x, leg, q)
        assert qs is not None and abs(mk.leg_measures(qs)[leg]) < 1e-9
        assert np.max(np.abs(five.closure_residual(qs))) < 1e-12


def test_the_taskspace_guess_of_the_paper_fivebar_fails_with_its_reasons(five):
    """Example 1 changes both legs' working modes, (+1, -1) -> (-1, +1). None of the
    task-space family's paths assembles there (measured: B0DF cannot follow the path after
    the first via point, or A0CP's singular pose near the line is in other modes): an
    AssemblyError listing each path's reason. It had been an AttributeError, a bug that the
    multi-start recorded as a failed start."""
    from conftest import example1_problem
    from fivebar_pin.ocp.transcription import TranscriptionSettings
    from fivebar_pin.planner import plan_switch

    with pytest.raises(AssemblyError, match="no task-space path assembles") as exc:
        plan_switch(example1_problem(five[0]), TranscriptionSettings(N=20), "taskspace", quiet=True)
    assert "B0DF" in str(exc.value) and "A0CP" in str(exc.value)

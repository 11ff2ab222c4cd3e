"""The additional mechanism models (models/fourbar.urdf, models/fivebar_wide.urdf,
models/rssr.urdf, written by scripts/make_models.py) and the two URDF+ files of Chignoli et al.:
structure, closure, CasADi vs Pinocchio constrained dynamics on the closure manifold, the
four-bar's statics against an independent virtual-work calculation, small planning problems,
and bad input.

Tolerances (measured values in the comments):
- closure residual at the reference configuration: 1e-12 m (measured <= 1e-16 m);
- CasADi forward dynamics vs Pinocchio's proximal constrained dynamics (mu = 1e-8), relative
  to max |a|: planar models 1e-10 (measured: fourbar 1.9e-12, fivebar_wide 2.1e-13, planar
  leg 1.6e-13); rssr 5e-9 (measured 8.9e-10). The RSSR's KKT matrix has cond ~4e5 (the
  coupler's axial inertia, 2.8e-7 kg m^2, is all that resists the idle spin), and the CasADi
  side is the less accurate one: against a dense LAPACK solve of the same KKT system, built
  from Pinocchio's crba / nonLinearEffects, Pinocchio agrees to ~1e-14 and CasADi's symbolic
  (SX) solve to ~9e-10;
- four-bar holding torque vs virtual work (5-point central difference of a closed-form V):
  relative 1e-6 (measured ~1e-11).
"""

from __future__ import annotations

import importlib.util
import json
import math
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from fivebar_pin import cli
from fivebar_pin.assembly import Assembler, project_configuration
from fivebar_pin.dynamics import SymbolicDynamics
from fivebar_pin.errors import AssemblyError, ModelError
from fivebar_pin.mechanism import Mechanism
from fivebar_pin.ocp.problem import SwitchProblem
from fivebar_pin.ocp.transcription import TranscriptionSettings
from fivebar_pin.planner import plan_switch
from fivebar_pin.statics import generic_statics_report
from fivebar_pin.verify import ACCEPT_JUMP
from fivebar_pin.viz.player import export_html

REPO = Path(__file__).resolve().parents[1]
# the two URDF+ examples of Chignoli et al., beside the project (as in conftest.py)
from conftest import URDFPLUS_DIR  # noqa: E402  (the shared URDF+ examples)
MODELS = REPO / "models"
FOURBAR = MODELS / "fourbar.urdf"
FIVEBAR_WIDE = MODELS / "fivebar_wide.urdf"
RSSR = MODELS / "rssr.urdf"
DYN_RTOL = {"fourbar": 1e-10, "fivebar_wide": 1e-10, "planar_leg_linkage": 1e-10,
            "rssr": 5e-9}
N_STATES = 12


def _load_generator():
    spec = importlib.util.spec_from_file_location("make_models", REPO / "scripts" / "make_models.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


GEN = _load_generator()

# name -> (file, actuated (None: the file's transmissions), rows per loop)
CASES = {
    "fourbar": (FOURBAR, None, 2),
    "fivebar_wide": (FIVEBAR_WIDE, None, 2),
    "rssr": (RSSR, None, 3),
    "four_bar": (URDFPLUS_DIR / "four_bar.urdf", ["joint1"], 2),
    "planar_leg_linkage": (URDFPLUS_DIR / "planar_leg_linkage.urdf",
                           ["base_to_thigh", "thigh_to_driver"], 2),
}
SHIPPED = ("fourbar", "fivebar_wide", "rssr")
EXTERNAL = ("four_bar", "planar_leg_linkage")

_CACHE: dict = {}


def load(name: str) -> tuple[Mechanism, SymbolicDynamics]:
    """Mechanism and SymbolicDynamics of a case, built once per session."""
    if name not in _CACHE:
        path, actuated, _ = CASES[name]
        if name in EXTERNAL and not path.is_file():
            pytest.skip(f"URDF+ examples not found in {URDFPLUS_DIR} (set FIVEBAR_URDFPLUS_DIR)")
        mech = Mechanism.from_urdf(path, actuated=actuated)
        _CACHE[name] = (mech, SymbolicDynamics(mech))
    return _CACHE[name]


def base_configuration(name: str, mech: Mechanism) -> np.ndarray:
    """An assembled, non-singular configuration to sample around.

    The planar leg's linkage is a parallelogram (driver 0.096 m, support 0.096 m, pivots
    0.031 m apart on the thigh and on the foot), collinear and singular at q = 0: use the
    parallelogram branch at a driver angle of 0.6 rad (support +0.6, foot -0.6 relative).
    """
    q = mech.neutral()
    if name == "planar_leg_linkage":
        idx = {j: i for i, j in enumerate(mech.joint_names)}
        q[idx["thigh_to_driver"]] = 0.6
        q[idx["thigh_to_support"]] = 0.6
        q[idx["driver_to_foot"]] = -0.6
    return q


def null_space(jac: np.ndarray) -> np.ndarray:
    _, s, vt = np.linalg.svd(jac)
    rank = int(np.sum(s > 1e-10 * s[0]))
    return vt[rank:].T


def manifold_states(name: str, mech: Mechanism, dyn: SymbolicDynamics, count: int, seed: int):
    """``count`` seeded random (q, v) with eta(q) = 0 and J(q) v = 0, away from singularities.

    Planar models with as many actuators as degrees of freedom: Assembler.assemble from
    perturbed actuated values; the RSSR (an idle coupler spin, so 2 DOF for 1 actuator):
    project_configuration of a perturbed q. v: random, projected onto the null space of J.
    """
    rng = np.random.default_rng(seed)
    q_base = base_configuration(name, mech)
    dof = mech.nv - mech.n_constraints
    asm = Assembler(dyn) if mech.n_actuated == dof else None
    states = []
    while len(states) < count:
        if asm is not None:
            act = q_base[asm.independent] + rng.uniform(-0.4, 0.4, len(asm.independent))
            q = asm.assemble(act, q_base).q
        else:
            q, _ = project_configuration(dyn, q_base + rng.normal(0.0, 0.1, mech.nq),
                                         max_distance=1.0)
        jac = mech.closure_jacobian(q)
        s = np.linalg.svd(jac, compute_uv=False)
        if s[-1] < 1e-2 * s[0]:  # near a singularity: draw again
            continue
        basis = null_space(jac)
        v = basis @ rng.normal(0.0, 2.0, basis.shape[1])
        states.append((q, v))
    return states


# ---------------------------------------------------------------------- structure
@pytest.mark.parametrize("name", list(CASES))
def test_loads_and_closes_at_reference(name):
    mech, dyn = load(name)
    _, actuated, rows = CASES[name]
    q0 = mech.neutral()
    assert mech.nq == mech.nv
    assert len(mech.loops) == 1
    assert [lc.dim for lc in mech.loops] == [rows]
    assert mech.n_constraints == rows and mech.is_planar == (rows == 2)
    assert np.max(np.abs(mech.closure_residual(q0))) < 1e-12
    assert np.max(np.abs(np.array(dyn.closure_fun()(q0)))) < 1e-12
    # the file's gravity (fivebar_pin.gravity): these planar models are drawn in the xy plane
    # (-y); the spatial RSSR takes REP 103's z up (-z)
    assert mech.plane_normal is None or abs(abs(mech.plane_normal[2]) - 1) < 1e-12
    assert np.allclose(mech.gravity, [0.0, -9.81, 0.0] if mech.is_planar else [0.0, 0.0, -9.81])
    if actuated is not None:
        assert mech.actuated_joints == tuple(actuated)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_model_files(name):
    """Generated by scripts/make_models.py (up to date), a visual for every link in a URDF
    colour, a transmission for every actuated joint, one loop constraint."""
    path = CASES[name][0]
    assert path.read_text() == GEN.MODELS[path.name](), f"regenerate {path.name}"
    root = ET.parse(path).getroot()
    colours = {m.get("name"): m.find("color").get("rgba") for m in root.findall("material")}
    assert colours and all(len(c.split()) == 4 for c in colours.values())
    for link in root.findall("link"):
        visuals = link.findall("visual")
        assert visuals, f"link {link.get('name')} has no visual"
        assert all(v.find("material").get("name") in colours for v in visuals)
    mech, _ = load(name)
    transmissions = [t.find("joint").get("name") for t in root.findall("transmission")]
    assert tuple(transmissions) == mech.actuated_joints
    assert len(root.findall("loop_constraint")) == 1


def test_model_summaries():
    """What is actuated, and the degrees of freedom of each shipped model."""
    expected = {"fourbar": (("crank", "coupler", "rocker"), ("crank",), 1),
                "fivebar_wide": (("A0", "C", "B0", "D"), ("A0", "B0"), 2),
                "rssr": (("crank", "sA_z", "sA_y", "sA_x", "rocker"), ("crank",), 2)}
    for name, (joints, actuated, dof) in expected.items():
        mech, _ = load(name)
        assert mech.joint_names == joints and mech.actuated_joints == actuated
        assert mech.nv - mech.n_constraints == dof
        assert np.linalg.matrix_rank(mech.closure_jacobian(mech.neutral())) == mech.n_constraints


def test_reference_configurations_are_not_singular():
    for name in ("fourbar", "fivebar_wide"):
        mech, _ = load(name)
        report = generic_statics_report(mech)
        assert report["input_singular"] is False and report["closure_residual"] < 1e-15
        assert report["tau"] is not None
    mech, dyn = load("rssr")
    asm = Assembler(dyn, independent=[0, 3])  # crank and the coupler spin sA_x
    assert np.linalg.cond(mech.closure_jacobian(mech.neutral())[:, asm.passive]) < 10


def test_four_bar_urdfplus_is_singular():
    """four_bar.urdf: pivots coincide, links 0.1 + 0.2 = 0.3: always collinear, singular."""
    mech, _ = load("four_bar")
    report = generic_statics_report(mech)
    assert report["input_singular"] is True and report["tau"] is None
    assert report["closure_residual"] < 1e-12


def test_rssr_crank_turns_fully():
    """With the coupler spin fixed, the RSSR assembles around a full crank turn, continuously."""
    mech, dyn = load("rssr")
    asm = Assembler(dyn, independent=[0, 3])
    q = mech.neutral()
    sign = np.sign(asm.input_mode_measure(q))
    for theta in np.linspace(0.0, 2 * np.pi, 73)[1:]:
        rep = asm.assemble([theta, 0.0], q)
        assert np.max(np.abs(mech.closure_residual(rep.q))) < 1e-12
        assert np.sign(rep.det_passive) == sign
        assert np.linalg.cond(mech.closure_jacobian(rep.q)[:, asm.passive]) < 10
        q = rep.q
    assert np.allclose(q[1:], 0.0, atol=1e-9)  # back at the reference after one turn


# ---------------------------------------------------------------------- dynamics
DYNAMICS_CASES = [
    "fourbar", "fivebar_wide", "rssr", "planar_leg_linkage",
    pytest.param("four_bar", marks=pytest.mark.skip(
        reason="four_bar.urdf is collinear at every configuration (0.1 + 0.2 = 0.3, coinciding "
               "pivots): its closure Jacobian is rank-deficient everywhere, so the constrained "
               "dynamics are not defined")),
]


def kkt_acceleration(mech: Mechanism, q, v, tau) -> np.ndarray:
    """[M J^T; J 0] [a; -lambda] = [B tau - h; -Jdot v] with M, h from Pinocchio."""
    import pinocchio as pin

    model = mech.model
    data = model.createData()
    m = pin.crba(model, data, q)
    m = np.triu(m) + np.triu(m, 1).T
    h = pin.nonLinearEffects(model, data, q, v)
    jac, nc = mech.closure_jacobian(q), mech.n_constraints
    kkt = np.block([[m, jac.T], [jac, np.zeros((nc, nc))]])
    rhs = np.r_[mech.actuation_matrix @ tau - h, -mech.closure_drift(q, v)]
    return np.linalg.solve(kkt, rhs)[: mech.nv]


@pytest.mark.parametrize("name", DYNAMICS_CASES)
def test_casadi_dynamics_match_pinocchio_on_manifold(name):
    """a from SymbolicDynamics.forward_dynamics_fun (KKT) == Pinocchio constraintDynamics."""
    mech, dyn = load(name)
    fun = dyn.forward_dynamics_fun()
    rng = np.random.default_rng(7)
    worst = 0.0
    for q, v in manifold_states(name, mech, dyn, N_STATES, seed=11):
        assert np.max(np.abs(mech.closure_residual(q))) < 1e-12
        assert np.max(np.abs(mech.closure_jacobian(q) @ v)) < 1e-12
        tau = rng.normal(0.0, 0.05, mech.n_actuated)
        xdot, _ = fun(np.r_[q, v], tau)
        a_ca = np.array(xdot).ravel()[mech.nv:]
        a_pin = mech.forward_dynamics_pinocchio(q, v, tau)
        scale = max(np.max(np.abs(a_ca)), 1.0)
        # the CasADi acceleration keeps the loop closed: J a + Jdot v = 0
        acc = mech.closure_jacobian(q) @ a_ca + mech.closure_drift(q, v)
        assert np.max(np.abs(acc)) < 1e-10 * scale
        worst = max(worst, np.max(np.abs(a_ca - a_pin)) / scale)
        # a third opinion: dense LAPACK solve of the KKT system from Pinocchio's terms
        assert np.max(np.abs(a_pin - kkt_acceleration(mech, q, v, tau))) < 1e-12 * scale
    assert worst < DYN_RTOL[name], f"{name}: relative difference {worst:.2e}"


# ---------------------------------------------------------------------- four-bar statics
def _urdf_masses(path: Path) -> dict[str, float]:
    root = ET.parse(path).getroot()
    return {link.get("name"): float(link.find("inertial/mass").get("value"))
            for link in root.findall("link") if link.find("inertial") is not None}


def fourbar_positions(theta: float, p: dict) -> dict[str, np.ndarray]:
    """Closed-form position analysis of the crank-rocker, open branch: the coupler turns
    counter-clockwise from the direction A -> O4 by the angle at A of triangle A B O4."""
    o4 = np.asarray(p["O4"], float)
    a = np.asarray(p["O2"], float) + p["crank"] * np.array([math.cos(theta), math.sin(theta)])
    s = o4 - a
    f = math.hypot(*s)
    beta = math.acos((p["coupler"] ** 2 + f**2 - p["rocker"] ** 2) / (2 * p["coupler"] * f))
    th3 = math.atan2(s[1], s[0]) + beta
    e = np.array([math.cos(th3), math.sin(th3)])
    b = a + p["coupler"] * e
    pt = a + p["point_along"] * e + p["point_across"] * np.array([-e[1], e[0]])
    return {"A": a, "B": b, "P": pt, "th3": th3}


def fourbar_potential(theta: float, p: dict, masses: dict, g: float = 9.81) -> float:
    """V [J] of uniform bars (centre of mass at the midpoint) and the coupler point mass."""
    pos = fourbar_positions(theta, p)
    o2, o4 = np.asarray(p["O2"], float), np.asarray(p["O4"], float)
    y = {"link_crank": (o2[1] + pos["A"][1]) / 2, "link_coupler": (pos["A"][1] + pos["B"][1]) / 2,
         "link_coupler_point": pos["P"][1], "link_rocker": (o4[1] + pos["B"][1]) / 2}
    return g * sum(masses[k] * y[k] for k in y)


def test_fourbar_masses_are_steel_bars():
    masses = _urdf_masses(FOURBAR)
    p = GEN.FOURBAR
    area_rho = math.pi * 0.004**2 * 7850.0
    assert masses["link_crank"] == pytest.approx(area_rho * p["crank"], rel=1e-12)
    assert masses["link_coupler"] == pytest.approx(area_rho * p["coupler"], rel=1e-12)
    assert masses["link_rocker"] == pytest.approx(area_rho * p["rocker"], rel=1e-12)
    assert masses["link_coupler_point"] == 0.05


@pytest.mark.parametrize("theta_deg", [-150.0, -60.0, 0.0, 45.0, 60.0, 100.0, 170.0, 250.0])
def test_fourbar_static_torque_equals_virtual_work(theta_deg):
    """tau_crank = dV/dtheta (virtual work), V from the closed-form position analysis."""
    mech, dyn = load("fourbar")
    p, masses = GEN.FOURBAR, _urdf_masses(FOURBAR)
    theta = math.radians(theta_deg)
    q_crank = theta - math.radians(p["theta_ref_deg"])  # link frames are world-aligned at q = 0
    rep = Assembler(dyn).assemble([q_crank], mech.neutral())
    q = rep.q
    # same branch as the closed form: the rocker tip B of the model is the closed-form B
    pos = fourbar_positions(theta, p)
    b_model = np.asarray(p["O4"]) + np.array([[math.cos(q[2]), -math.sin(q[2])],
                                              [math.sin(q[2]), math.cos(q[2])]]) @ (
        fourbar_positions(math.radians(p["theta_ref_deg"]), p)["B"] - np.asarray(p["O4"]))
    assert np.allclose(b_model, pos["B"], atol=1e-12)
    h = 1e-3
    v = [fourbar_potential(theta + k * h, p, masses) for k in (-2, -1, 1, 2)]
    tau_vw = (v[0] - 8 * v[1] + 8 * v[2] - v[3]) / (12 * h)
    tau, _ = dyn.static_torques(q)
    assert tau.shape == (1,)
    assert tau[0] == pytest.approx(tau_vw, rel=1e-6, abs=1e-12)


# ---------------------------------------------------------------------- planning
def walk(asm: Assembler, q: np.ndarray, target) -> np.ndarray:
    """Assemble at ``target`` by small steps from ``q``, on q's branch."""
    start = q[asm.independent].copy()
    for s in np.linspace(0.0, 1.0, 41)[1:]:
        q = asm.assemble(start + s * (np.asarray(target) - start), q).q
    return q


def _dyad_sign(q: np.ndarray, mech: Mechanism) -> int:
    """Output mode of the left dyad A0-C-P of fivebar_wide: sign of (C - A0) x (P - C)."""
    import pinocchio as pin

    model = mech.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    a0, c, pt = (data.oMf[model.getFrameId(f)].translation for f in ("A0", "C", "link_payload"))
    u, w = c - a0, pt - c
    return int(np.sign(u[0] * w[1] - u[1] * w[0]))


def planning_problem(name: str) -> tuple[Mechanism, SwitchProblem, str]:
    mech, dyn = load(name)
    asm = Assembler(dyn)
    q0 = mech.neutral()
    if name == "fourbar":  # crank rotated by +90 deg, rest to rest
        q1, frame = walk(asm, q0, [np.pi / 2]), "link_coupler_point"
    else:  # fivebar_wide: A0C turned by -1.3 rad, through the left dyad's output singularity
        q1, frame = walk(asm, q0, [-1.3, 0.0]), "link_payload"
        assert _dyad_sign(q0, mech) == -_dyad_sign(q1, mech)  # an output-mode switch
        assert np.sign(asm.input_mode_measure(q0)) == np.sign(asm.input_mode_measure(q1))
    n = mech.nv
    return mech, SwitchProblem(mech, np.r_[q0, np.zeros(n)], np.r_[q1, np.zeros(n)], 1.0), frame


@pytest.mark.parametrize("name", ["fourbar", "fivebar_wide"])
def test_plan_switch_and_export(name, tmp_path):
    """N = 20, Nc = 3 with the NLP jump bound at half the acceptance threshold."""
    mech, problem, frame = planning_problem(name)
    t0 = time.perf_counter()
    settings = TranscriptionSettings(N=20, Nc=3, jump_bound=ACCEPT_JUMP / 2)
    result = plan_switch(problem, settings, quiet=True)
    elapsed = time.perf_counter() - t0
    s = result.summary
    assert s["accepted"], s["rejection_reasons"]
    assert elapsed < 20.0
    assert np.allclose(result.q[0], problem.x_start[: mech.nq])
    assert np.allclose(result.q[-1], problem.x_goal[: mech.nq])
    page = export_html(mech, result.t, result.q, tmp_path / f"{name}.html", ee_frame=frame)
    assert page.stat().st_size > 100_000


def test_plan_switch_default_jump_bound_is_accepted():
    _, problem, _ = planning_problem("fourbar")
    problem = SwitchProblem(problem.mechanism, problem.x_start, problem.x_goal, 1.5)
    result = plan_switch(problem, TranscriptionSettings(N=20, Nc=3), quiet=True)
    assert result.summary["accepted"], result.summary["rejection_reasons"]


# ---------------------------------------------------------------------- bad input
def test_unknown_actuated_joint():
    with pytest.raises(ModelError) as info:
        Mechanism.from_urdf(FOURBAR, actuated=["crank", "motor_7"])
    msg = str(info.value)
    assert str(FOURBAR) in msg and 'actuated joint "motor_7" does not exist' in msg
    assert "crank, coupler, rocker" in msg


def test_loop_points_apart(tmp_path):
    """child_origin moved by 1 cm: refused, the message gives the distance."""
    root = ET.parse(FOURBAR).getroot()
    origin = root.find("loop_constraint/child_origin")
    xyz = [float(x) for x in origin.get("xyz").split()]
    origin.set("xyz", " ".join(repr(x) for x in (xyz[0] + 0.01, xyz[1], xyz[2])))
    bad = tmp_path / "fourbar_bad.urdf"
    ET.ElementTree(root).write(bad)
    with pytest.raises(ModelError) as info:
        Mechanism.from_urdf(bad)
    msg = str(info.value)
    assert str(bad) in msg and '<loop_constraint name="loop_B">' in msg
    assert "0.01 m apart" in msg and "tolerance 1e-06 m" in msg


def test_fourbar_rocker_angle_out_of_reach():
    """Driven from the rocker, the crank-rocker only reaches rocker angles between its two
    extreme positions (crank and coupler collinear): psi in [54.9, 128.7] deg from +x."""
    mech, dyn = load("fourbar")
    p = GEN.FOURBAR
    psi_ref = math.atan2(*(fourbar_positions(math.radians(p["theta_ref_deg"]), p)["B"]
                           - np.asarray(p["O4"]))[::-1])
    rocker = Assembler(dyn, independent=[2])
    q = rocker.assemble([math.radians(90.0) - psi_ref], mech.neutral()).q  # inside: fine
    assert np.max(np.abs(mech.closure_residual(q))) < 1e-12
    for psi_deg in (30.0, 150.0):
        with pytest.raises(AssemblyError):
            rocker.assemble([math.radians(psi_deg) - psi_ref], mech.neutral())


def test_fivebar_wide_actuators_too_far_apart():
    """A0C at 206 deg and B0D at -26 deg put C and D 0.204 m apart > 2 x 0.10 m."""
    mech, dyn = load("fivebar_wide")
    with pytest.raises(AssemblyError) as info:
        Assembler(dyn).assemble([1.5, -1.5], mech.neutral())
    assert "reachable" in str(info.value) or "convergence" in str(info.value)


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_statics_unreachable(capsys):
    code, out, err = run_cli(capsys, "statics", "--urdf", str(FIVEBAR_WIDE),
                             "--actuated-q", "1.5", "-1.5")
    assert code == 2 and out == ""
    assert err.startswith("fivebar-pin statics: error: fivebar_wide: cannot assemble at actuated "
                          "coordinates [1.5, -1.5]")
    assert len(err.strip().splitlines()) == 1


def test_cli_statics_bad_values(capsys):
    code, _, err = run_cli(capsys, "statics", "--urdf", str(FOURBAR), "--actuated-q", "1", "2")
    assert code == 2 and "--actuated-q needs 1 values (joints crank), got 2" in err
    code, _, err = run_cli(capsys, "statics", "--urdf", str(FOURBAR), "--actuated-q", "nan")
    assert code == 2 and "--actuated-q: must be finite" in err


def test_cli_statics_fourbar(capsys):
    code, out, err = run_cli(capsys, "statics", "--urdf", str(FOURBAR), "--actuated-q", "0.5")
    assert code == 0 and err == "" and "holding torques" in out


def test_assemble_far_crank_angle():
    """The crank turns fully: 99 rad (15 turns + 4.752 rad) assembles by continuation."""
    mech, dyn = load("fourbar")
    asm = Assembler(dyn)
    wrapped = 99.0 - 30 * np.pi  # 99 rad is 15 full turns plus 4.752 rad
    q_wrapped = asm.assemble([wrapped], mech.neutral()).q
    q = asm.assemble([99.0], mech.neutral()).q
    assert q[0] == 99.0 and np.max(np.abs(mech.closure_residual(q))) < 1e-12
    assert np.allclose(np.angle(np.exp(1j * (q - q_wrapped))), 0.0, atol=1e-9)


def test_cli_statics_crank_99(capsys):
    code, out, err = run_cli(capsys, "statics", "--urdf", str(FOURBAR), "--actuated-q", "99")
    assert code == 0, err
    assert "holding torques" in out


# ---------------------------------------------------------------------- several loops
def two_fourbars(tmp_path: Path) -> Path:
    """models/fourbar.urdf twice in one file: the second copy's links, joints, loop and
    transmission renamed with a "b_" prefix and its ground joints moved 0.3 m along y.
    Two loops, two actuators."""
    root = ET.parse(MODELS / "fourbar.urdf").getroot()

    copies = []
    for elem in list(root):
        if elem.tag in ("link", "joint", "loop_constraint", "transmission") and \
                elem.get("name") != "base_link":
            dup = ET.fromstring(ET.tostring(elem))
            dup.set("name", "b_" + dup.get("name"))
            for sub in dup.iter():
                if sub is not dup and sub.tag in ("parent", "child") and sub.get("link") \
                        and sub.get("link") != "base_link":
                    sub.set("link", "b_" + sub.get("link"))
                if sub.tag == "joint" and sub is not dup:
                    sub.set("name", "b_" + sub.get("name"))
            if dup.tag == "joint" and dup.find("parent").get("link") == "base_link":
                origin = dup.find("origin")
                xyz = [float(v) for v in origin.get("xyz").split()]
                origin.set("xyz", f"{xyz[0]} {xyz[1] + 0.3} {xyz[2]}")
            copies.append(dup)
    root.extend(copies)
    path = tmp_path / "two_fourbars.urdf"
    path.write_text(ET.tostring(root, encoding="unicode"))
    return path


def test_several_loop_constraints(tmp_path):
    """Two loops in one file: 4 closure rows, both closed at the reference, actuators from
    both transmissions, and CasADi forward dynamics equal to Pinocchio's constrained
    dynamics with two RigidConstraintModels at seeded states on the manifold (1e-10)."""
    mech = Mechanism.from_urdf(two_fourbars(tmp_path))
    dyn = SymbolicDynamics(mech)
    assert len(mech.loops) == 2 and mech.n_constraints == 4
    assert set(mech.actuated_joints) == {"crank", "b_crank"}
    assert np.max(np.abs(mech.closure_residual(mech.neutral()))) < 1e-12
    asm = Assembler(dyn)
    fun = dyn.forward_dynamics_fun()
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(10):
        q = asm.assemble(rng.uniform(-0.5, 0.5, 2), mech.neutral()).q
        jac = mech.closure_jacobian(q)
        v = null_space(jac) @ rng.normal(size=mech.nv - 4)
        tau = rng.normal(0, 0.2, 2)
        ref = np.array(fun(np.r_[q, v], tau)[0]).ravel()[mech.nv:]
        worst = max(worst, np.max(np.abs(mech.forward_dynamics_pinocchio(q, v, tau) - ref))
                    / np.max(np.abs(ref)))
    assert worst < 1e-10


def test_robustness_for_one_actuator(tmp_path, capsys):
    """The robustness study is not tied to two actuators: the four-bar (one) gets the two
    disturbance signs "+" and "-", each with a finite thermal loss."""
    code, _, err = run_cli(capsys, "switch", "--urdf", str(FOURBAR), "--to-actuated", "1.5",
                           "--N", "10", "--Nc", "3", "--T", "1.0", "--out", str(tmp_path),
                           "--quiet")
    assert code in (0, 1), err
    code, out, err = run_cli(capsys, "robustness", str(tmp_path / "switch.npz"), "--urdf",
                             str(FOURBAR), "--json")
    assert code == 0, err
    report = json.loads(out)
    assert set(report["runs"]) == {"+", "-"}
    assert all(np.isfinite(r["thermal_loss_J"]) for r in report["runs"].values())

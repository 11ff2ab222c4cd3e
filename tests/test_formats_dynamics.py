"""Every closure kind the readers produce, checked numerically on its closure manifold.

Cases (built by tests/test_formats_builders.py unless published): a spatial revolute loop
joint (5 rows), a spatial prismatic loop joint (5), a spatial weld (6), a planar weld (3), a
planar prismatic loop (slider-crank, 2), a planar four-bar with a geared rotor (loop 2 +
coupling 1), the published Mini Cheetah leg (3 couplings), a Drake ball constraint (rssr,
3) and the published parallel chain (planar revolute loop, 2).

For each, at seeded states (q, v) on the manifold (eta = 0, J v = 0):
- the analytic closure Jacobian and drift Jdot v (Pinocchio) against central differences of
  the residual (J: h = 1e-6, abs 1e-8; drift: five-point second difference along v,
  h = 1e-3, 1e-8 relative to max(1, |drift|); measured <= 1.1e-10 and 7.2e-10), and against
  the CasADi expressions (abs 1e-12; measured <= 4e-15);
- the rows remove exactly the intended motions: for v in null(J), the velocity of frame 2
  relative to frame 1 (from Pinocchio frame Jacobians) is a rotation about the axis
  (revolute), a translation along it (prismatic), zero (weld), a rotation (point), 1e-12;
- the CasADi forward dynamics (SymbolicDynamics.forward_dynamics_fun) against (i) a dense KKT
  solve with Pinocchio's crba / nonLinearEffects and the analytic J, drift (1e-10 relative to
  max(1, |a|); measured <= 2e-12; the rssr 5e-9, measured 4.1e-11: its KKT matrix has
  cond ~4e5 and CasADi's SX solve is the less accurate side, see tests/test_models.py),
  (ii) the same KKT with finite-difference J and drift (1e-6; measured <= 9.9e-9) and
  (iii) Pinocchio's constraintDynamics where a Pinocchio constraint model exists
  (CONTACT_6D for welds, CONTACT_3D for points and planar revolute loops; same tolerances
  as (i), measured <= 3.7e-13, rssr 4.1e-11); where none exists (spatial revolute and
  prismatic loop joints, couplings) forward_dynamics_pinocchio raises a ModelError instead.
"""

from __future__ import annotations

import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

import test_formats_builders as tb
from conftest import URDFPLUS_DIR
from fivebar_pin.dynamics import SymbolicDynamics
from fivebar_pin.errors import ModelError
from fivebar_pin.formats import LoopType
from fivebar_pin.mechanism import InertiaWarning, Mechanism

REPO_MODELS = Path(__file__).resolve().parents[1] / "models"
CHEETAH_JOINTS = ["base_to_abduct", "abduct_to_thigh_j", "thigh_to_knee_j"]
N_STATES = 6


def drake_rssr(tmp_path) -> Path:
    """models/rssr.urdf with its <loop_constraint> written as a <drake:ball_constraint>."""
    text = (REPO_MODELS / "rssr.urdf").read_text()
    root = ET.fromstring(text)
    lc = root.find("loop_constraint")
    ball = ('<drake:ball_constraint name="loop_B">'
            f'<drake:ball_constraint_body_A name="{lc.find("parent").get("link")}"/>'
            f'<drake:ball_constraint_p_AP value="{lc.find("parent_origin").get("xyz")}"/>'
            f'<drake:ball_constraint_body_B name="{lc.find("child").get("link")}"/>'
            f'<drake:ball_constraint_p_BQ value="{lc.find("child_origin").get("xyz")}"/>'
            '</drake:ball_constraint>')
    start, end = text.index("<loop_constraint"), text.index("</loop_constraint>")
    text = text[:start] + ball + text[end + len("</loop_constraint>"):]
    return tb.write(tmp_path, "rssr_drake", text)


def build(name: str, tmp_path) -> Mechanism:
    makers = {
        "spatial_revolute": lambda: tb.spatial_loop(tmp_path, "revolute"),
        "spatial_prismatic": lambda: tb.spatial_loop(tmp_path, "prismatic"),
        "spatial_weld": lambda: tb.spatial_loop(tmp_path, "fixed", extra_joint=True),
        "planar_weld": lambda: tb.planar_weld(tmp_path),
        "slider_crank": lambda: tb.slider_crank(tmp_path),
        "geared_fourbar": lambda: tb.geared_fourbar(tmp_path),
        "drake_rssr": lambda: drake_rssr(tmp_path),
    }
    if name in makers:
        return Mechanism.from_urdf(makers[name]())
    path = URDFPLUS_DIR / "published" / f"{name}.urdf"
    if not path.is_file():
        pytest.skip(f"URDF+ examples not found in {URDFPLUS_DIR}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", InertiaWarning)  # the Mini Cheetah's, tested elsewhere
        return Mechanism.from_urdf(path, actuated=CHEETAH_JOINTS if "cheetah" in name else None)


DYN_RTOL = {"drake_rssr": 5e-9}  # default 1e-10 (see the module docstring)
# name -> (rows, Pinocchio can express it)
CASES = {"spatial_revolute": (5, False), "spatial_prismatic": (5, False),
         "spatial_weld": (6, True), "planar_weld": (3, True), "slider_crank": (2, False),
         "geared_fourbar": (3, False), "mini_cheetah_leg": (3, False), "drake_rssr": (3, True),
         "parallel_chain_d5_l3": (2, True)}


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    cache: dict = {}

    def get(name):
        if name not in cache:
            mech = build(name, tmp_path_factory.mktemp(name))
            cache[name] = (mech, SymbolicDynamics(mech))
        return cache[name]

    return get


@pytest.mark.parametrize("name", list(CASES))
def test_jacobian_and_drift_against_finite_differences_and_casadi(built, name):
    mech, dyn = built(name)
    assert mech.n_constraints == CASES[name][0]
    jac_fun, drift_fun = dyn.closure_jacobian_fun(), dyn.closure_drift_fun()
    for q, v in tb.manifold_states(mech, N_STATES, seed=3):
        assert np.max(np.abs(mech.closure_residual(q))) < 1e-12
        jac, drift = mech.closure_jacobian(q), mech.closure_drift(q, v)
        np.testing.assert_allclose(jac, tb.fd_jacobian(mech.closure_residual, q), rtol=0,
                                   atol=1e-8)
        fd = tb.fd_drift(mech.closure_residual, q, v)
        assert np.max(np.abs(drift - fd)) < 1e-8 * max(1.0, np.max(np.abs(drift)))
        np.testing.assert_allclose(np.array(jac_fun(q)), jac, rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.array(drift_fun(q, v)).ravel(), drift, rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.array(dyn.closure_fun()(q)).ravel(),
                                   mech.closure_residual(q), rtol=0, atol=1e-14)


@pytest.mark.parametrize("name,kind", [("spatial_revolute", LoopType.REVOLUTE),
                                       ("spatial_prismatic", LoopType.PRISMATIC),
                                       ("spatial_weld", LoopType.FIXED),
                                       ("drake_rssr", LoopType.POINT)])
def test_rows_remove_exactly_the_loop_joints_motions(built, name, kind):
    """Velocities in null(J): frame 2 moves relative to frame 1 only as the loop joint allows,
    and null(J) has nv - rows dimensions (the rows are independent)."""
    mech, _ = built(name)
    (lc,) = mech.loops
    assert lc.loop_type is kind
    axis = np.asarray(tb.SPATIAL_AXIS if kind in (LoopType.REVOLUTE, LoopType.PRISMATIC)
                      else (0.0, 0.0, 1.0))
    axis = axis / np.linalg.norm(axis)
    moved = 0.0
    for q, _ in tb.manifold_states(mech, 3, seed=9):
        basis = tb.null_space(mech.closure_jacobian(q))
        assert basis.shape[1] == mech.nv - mech.n_constraints
        for v in basis.T:
            linear, angular = tb.relative_twist(mech, lc, q, v)
            if kind is LoopType.REVOLUTE:
                assert np.max(np.abs(linear)) < 1e-12
                assert np.max(np.abs(np.cross(angular, axis))) < 1e-12
                moved = max(moved, np.linalg.norm(angular))
            elif kind is LoopType.PRISMATIC:
                assert np.max(np.abs(angular)) < 1e-12
                assert np.max(np.abs(np.cross(linear, axis))) < 1e-12
                moved = max(moved, np.linalg.norm(linear))
            elif kind is LoopType.FIXED:
                assert max(np.max(np.abs(linear)), np.max(np.abs(angular))) < 1e-12
                moved = 1.0
            else:
                assert np.max(np.abs(linear)) < 1e-12
                moved = max(moved, np.linalg.norm(angular))
    assert moved > 1e-3  # the allowed motion does happen (the test could fail)


@pytest.mark.parametrize("name", list(CASES))
def test_casadi_forward_dynamics_on_the_manifold(built, name):
    mech, dyn = built(name)
    fun = dyn.forward_dynamics_fun()
    rng = np.random.default_rng(17)
    worst = {"kkt": 0.0, "kkt_fd": 0.0, "pinocchio": 0.0}
    for q, v in tb.manifold_states(mech, N_STATES, seed=5):
        tau = rng.normal(0.0, 0.3, mech.n_actuated)
        a = np.array(fun(np.r_[q, v], tau)[0]).ravel()[mech.nv:]
        scale = max(1.0, np.max(np.abs(a)))
        jac, drift = mech.closure_jacobian(q), mech.closure_drift(q, v)
        assert np.max(np.abs(jac @ a + drift)) < 1e-10 * scale  # the loop stays closed
        a_kkt = tb.kkt_acceleration(mech, q, v, tau, jac, drift)
        a_fd = tb.kkt_acceleration(mech, q, v, tau, tb.fd_jacobian(mech.closure_residual, q),
                                   tb.fd_drift(mech.closure_residual, q, v))
        worst["kkt"] = max(worst["kkt"], np.max(np.abs(a - a_kkt)) / scale)
        worst["kkt_fd"] = max(worst["kkt_fd"], np.max(np.abs(a - a_fd)) / scale)
        if CASES[name][1]:
            a_pin = mech.forward_dynamics_pinocchio(q, v, tau)
            worst["pinocchio"] = max(worst["pinocchio"], np.max(np.abs(a - a_pin)) / scale)
    rtol = DYN_RTOL.get(name, 1e-10)
    assert worst["kkt"] < rtol, worst
    assert worst["kkt_fd"] < 1e-6, worst
    assert worst["pinocchio"] < rtol, worst


@pytest.mark.parametrize("name", [n for n, (_, ok) in CASES.items() if not ok])
def test_pinocchio_refuses_what_it_cannot_express(built, name):
    """Spatial revolute / prismatic loop joints and couplings have no Pinocchio rigid
    constraint model: the numeric Pinocchio dynamics raise a ModelError naming them, rather
    than computing the dynamics of other constraints."""
    mech, _ = built(name)
    with pytest.raises(ModelError) as info:
        mech.forward_dynamics_pinocchio(mech.reference_configuration(), np.zeros(mech.nv),
                                        np.zeros(mech.n_actuated))
    msg = str(info.value)
    assert mech.name in msg and "CasADi" in msg
    names = [lc.name for lc in mech.loops if lc.loop_type is not LoopType.POINT]
    names += [cs.name for cs in mech.couplings]
    assert any(f'"{n}"' in msg for n in names)


def test_drake_ball_equals_the_loop_constraint(built):
    """The Drake ball constraint of the rssr and its <loop_constraint> describe one closure:
    same residual, Jacobian and drift at seeded states (1e-15)."""
    drake_mech, _ = built("drake_rssr")
    plain = Mechanism.from_urdf(REPO_MODELS / "rssr.urdf")
    rng = np.random.default_rng(4)
    for _ in range(5):
        q, v = rng.uniform(-1, 1, plain.nv), rng.normal(size=plain.nv)
        for f in ("closure_residual", "closure_jacobian"):
            np.testing.assert_allclose(getattr(drake_mech, f)(q), getattr(plain, f)(q),
                                       rtol=0, atol=1e-15)
        np.testing.assert_allclose(drake_mech.closure_drift(q, v), plain.closure_drift(q, v),
                                   rtol=0, atol=1e-15)

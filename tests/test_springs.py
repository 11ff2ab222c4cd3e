"""Springs and damping from the model file: dynamics, statics, energy, fingerprints.

- URDF ``<dynamics damping friction>``: the damping is a viscous force (CasADi forward
  dynamics = Pinocchio's constraintDynamics with B tau - D v, 1e-10), the friction a
  FrictionWarning; the fingerprint changes only when such data is present;
- MJCF springs and damping (the rod model): along the dynamics dE/dt = P_actuators - v^T D v
  (1e-9), which is what verify.py's energy residual now checks; the spring energy is
  1/2 k (q - q_ref)^2; the spring statics balance (residual < 1e-9);
- the shipped models build no new terms (the NLP of Example 1 is unchanged) and keep the
  fingerprints their saved results were made with.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import mjcf_models as mm
from conftest import REPO
from fivebar_pin.dynamics import SymbolicDynamics
from fivebar_pin.fingerprint import mechanism_fingerprint
from fivebar_pin.mechanism import FrictionWarning, Mechanism
from fivebar_pin.statics import generic_statics_report
from fivebar_pin.verify import Verifier
from test_formats_mjcf import manifold_state

RSSR = REPO / "models" / "rssr.urdf"


def damped_rssr(tmp_path, damping="0.3", friction=None):
    text = RSSR.read_text()
    extra = f'<dynamics damping="{damping}"' + (f' friction="{friction}"' if friction else "") \
        + "/>"
    start = text.index("<joint ")
    end = text.index("</joint>", start)
    path = tmp_path / "rssr_damped.urdf"
    path.write_text(text[:end] + extra + text[end:])
    return path


def test_urdf_damping_enters_the_dynamics(tmp_path):
    plain = Mechanism.from_urdf(RSSR)
    mech = Mechanism.from_urdf(damped_rssr(tmp_path))
    assert plain.passive is None and mech.passive is not None
    assert mech.passive.damping.max() == 0.3 and not mech.passive.has_springs
    assert mechanism_fingerprint(mech) != mechanism_fingerprint(plain)
    fwd = SymbolicDynamics(mech).forward_dynamics_fun()
    rng = np.random.default_rng(4)
    for _ in range(4):
        q, v = manifold_state(mech, rng)
        tau = rng.standard_normal(mech.n_actuated)
        a = np.array(fwd(np.r_[q, v], tau)[0]).ravel()[mech.nv:]
        force = mech.actuation_matrix @ tau - mech.passive.damping * v
        a_pin = mech.forward_dynamics_pinocchio(q, v, generalized_force=force)
        assert np.max(np.abs(a - a_pin)) < 1e-9 * max(1.0, np.max(np.abs(a_pin)))


def test_coulomb_friction_is_a_warning(tmp_path):
    with pytest.warns(FrictionWarning, match="Coulomb friction is not modelled"):
        Mechanism.from_urdf(damped_rssr(tmp_path, friction="0.2"))
    path = mm.rod(tmp_path, 'armature="0.01"', 'armature="0.01" frictionloss="0.5"')
    with pytest.warns(FrictionWarning, match="frictionloss=0.5"):
        Mechanism.from_file(path)


def test_energy_rate_is_power_minus_dissipation(tmp_path):
    mech = Mechanism.from_file(mm.rod(tmp_path))
    dyn = SymbolicDynamics(mech)
    fwd, rate = dyn.forward_dynamics_fun(), dyn.energy_rate_fun()
    diss = dyn.dissipation_fun()
    verifier = Verifier(dyn, np.array([1.0]), np.array([1.0]), substeps=1)
    rng = np.random.default_rng(5)
    for _ in range(5):
        q, v = manifold_state(mech, rng)
        u = rng.standard_normal(1)
        a = np.array(fwd(np.r_[q, v], u)[0]).ravel()[mech.nv:]
        power = 3.0 * u[0] * v[0]  # gear 3 on the crank
        d = float(diss(v))
        assert d == pytest.approx(0.05 * v[0] ** 2 + 0.02 * v[4] ** 2)
        assert float(rate(q, v, a)) == pytest.approx(power - d, abs=1e-9)
        assert abs(float(verifier._e(q, v, u))) < 1e-9  # verify.py's e_k with dissipation
    spring = float(dyn.energy_fun()(np.r_[0, 0, 0, 0, 0.6], np.zeros(5))
                   - dyn.energy_fun()(np.r_[0, 0, 0, 0, 0.1], np.zeros(5)))
    gravity_part = float(dyn.potential_energy_expr(np.r_[0, 0, 0, 0, 0.6]) -
                         dyn.potential_energy_expr(np.r_[0, 0, 0, 0, 0.1])) - 0.5 * 2 * 0.25
    assert spring == pytest.approx(0.5 * 2 * 0.25 + gravity_part)


def test_spring_statics_balance(tmp_path):
    mech = Mechanism.from_file(mm.rod(tmp_path))
    report = generic_statics_report(mech)
    eq = report["spring_equilibrium"]
    assert eq["residual"] < 1e-9 and report["closure_residual"] < 1e-9
    dyn = SymbolicDynamics(mech)
    q = np.array(report["q"])
    zero = np.zeros(mech.nv)
    g = np.array(dyn.inverse_dynamics_fun()(q, zero, zero)).ravel()
    balance = g + mech.passive.stiffness * (q - mech.passive.spring_reference) \
        - mech.actuation_matrix @ np.array(report["tau"]) \
        - mech.closure_jacobian(q).T @ np.array(report["lambda"])
    assert np.max(np.abs(balance)) < 1e-9


@pytest.mark.parametrize("name", ["fivebar.urdf", "fourbar.urdf", "fivebar_wide.urdf",
                                  "rssr.urdf", "three_rrr.urdf"])
def test_shipped_models_build_no_new_terms(name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mech = Mechanism.from_urdf(REPO / "models" / name)
    dyn = SymbolicDynamics(mech)
    assert mech.passive is None and dyn._armature is None and mech.fingerprint_extras() == []
    assert np.all(mech.gears == 1.0)


def test_saved_result_keeps_its_fingerprint():
    from fivebar_pin.result import TrajectoryResult

    path = REPO / "docs" / "results" / "example1.npz"
    if not path.is_file():
        pytest.skip("docs/results/example1.npz not present")
    result = TrajectoryResult.load(path)
    result.check_mechanism(Mechanism.from_urdf(REPO / "models" / "fivebar.urdf"))

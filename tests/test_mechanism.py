"""Mechanism.from_urdf: bad input refused with a ModelError naming the file, the element and the
value; the real URDF+ files and the paper's five-bar loaded with the right structure."""

from __future__ import annotations

import numpy as np
import pytest

from fivebar_pin.errors import ModelError
from fivebar_pin.mechanism import Mechanism

NO_TRANSMISSION = ""


def load_error(path, **kwargs) -> str:
    with pytest.raises(ModelError) as info:
        Mechanism.from_urdf(path, **kwargs)
    return str(info.value)


# ---------------------------------------------------------------------- bad input
def test_template_loads(fourbar_file):
    mech = Mechanism.from_urdf(fourbar_file())
    assert mech.joint_names == ("j1", "j2", "j3") and mech.actuated_joints == ("j1",)
    assert mech.n_constraints == 2 and mech.is_planar
    assert np.max(np.abs(mech.closure_residual(mech.neutral()))) < 1e-15


def test_loop_points_do_not_coincide(fourbar_file):
    """The rocker's point is 5 cm off the coupler's at q = 0: the message gives the distance."""
    path = fourbar_file(child_origin="0 0.25 0")
    msg = load_error(path)
    assert str(path) in msg and '<loop_constraint name="loop">' in msg
    assert "0.05 m apart" in msg and "tolerance 1e-06 m" in msg


def test_loop_gap_tolerance_and_q_check(fourbar_file):
    """The same file loads with a looser coincidence_tol, or at a q_check where it closes."""
    path = fourbar_file(child_origin="0 0.25 0")
    assert Mechanism.from_urdf(path, coincidence_tol=0.06).n_constraints == 2
    # the gap is still measured, and reported by loop_gap
    mech = Mechanism.from_urdf(path, coincidence_tol=0.06)
    assert mech.loop_gap(mech.neutral(), mech.loops[0]) == pytest.approx(0.05, abs=1e-12)
    # a configuration where the original four-bar closes: refused at the wrong check point
    msg = load_error(fourbar_file(), q_check=np.array([0.3, 0.0, 0.0]))
    assert "m apart at q = [0.3 0.  0. ]" in msg


def test_no_actuated_joint(fourbar_file):
    path = fourbar_file(transmission=NO_TRANSMISSION)
    msg = load_error(path)
    assert str(path) in msg and "no actuated joint" in msg and "<transmission>" in msg
    # naming them explicitly is the documented way out
    assert Mechanism.from_urdf(path, actuated=["j1"]).actuated_joints == ("j1",)


def test_actuated_joint_does_not_exist(fourbar_file):
    path = fourbar_file()
    msg = load_error(path, actuated=["j1", "motor_9"])
    assert str(path) in msg and 'actuated joint "motor_9" does not exist' in msg
    assert "j1, j2, j3" in msg  # lists the joints that do exist


# ---------------------------------------------------------------------- real files
@pytest.mark.parametrize("name,actuated,nq", [
    ("four_bar.urdf", ["joint1"], 3),
    ("planar_leg_linkage.urdf", ["base_to_thigh", "thigh_to_driver"], 4),
])
def test_real_urdfplus_files_load(urdfplus_dir, name, actuated, nq):
    mech = Mechanism.from_urdf(urdfplus_dir / name, actuated=actuated)
    assert mech.nq == mech.nv == nq  # continuous joints are single angles
    assert mech.actuated_joints == tuple(actuated)
    assert mech.n_constraints == 2 and mech.is_planar
    q0 = np.zeros(nq)
    assert np.max(np.abs(mech.closure_residual(q0))) < 1e-15
    jac = mech.closure_jacobian(q0)
    assert jac.shape == (2, nq)
    # closure Jacobian vs central differences of the residual (h = 1e-6, abs 1e-9 m/rad)
    rng = np.random.default_rng(3)
    q = rng.uniform(-1, 1, nq)
    eta = mech.closure_residual
    fd = np.column_stack([(eta(q + 1e-6 * e) - eta(q - 1e-6 * e)) / 2e-6 for e in np.eye(nq)])
    np.testing.assert_allclose(mech.closure_jacobian(q), fd, rtol=0, atol=1e-9)
    # the actuation matrix selects the named joints
    b = mech.actuation_matrix
    assert b.shape == (nq, len(actuated)) and b.sum() == len(actuated)
    assert list(np.argmax(b, axis=0)) == list(mech.actuated_indices())


def test_fivebar_structure(mech):
    assert mech.joint_names == ("A0", "C", "B0", "D")
    assert mech.actuated_joints == ("A0", "B0")
    assert mech.nq == mech.nv == 4 and mech.n_constraints == 2 and mech.is_planar
    np.testing.assert_array_equal(mech.gravity, [0.0, -9.81, 0.0])
    np.testing.assert_array_equal(mech.model.gravity.linear, [0.0, -9.81, 0.0])
    np.testing.assert_array_equal(mech.actuation_matrix,
                                  [[1, 0], [0, 0], [0, 1], [0, 0]])
    assert np.max(np.abs(mech.closure_residual(mech.neutral()))) < 1e-15
    # total mass: 3 bars (6 mm steel) + plate 0.2 kg + payload 0.5 kg
    lengths_cm = [np.hypot(4.71, 1.56), np.hypot(1.23, 1.56), np.hypot(4.20, 0.14)]
    bars = sum(np.pi * 0.003**2 * 8000 * length / 100 for length in lengths_cm)
    total = sum(inertia.mass for inertia in mech.model.inertias)
    assert total == pytest.approx(bars + 0.7, abs=1e-9)


def test_model_is_a_copy_and_gravity_is_honoured(fivebar_urdf):
    mech = Mechanism.from_urdf(fivebar_urdf, gravity=(0.0, 0.0, -9.81))
    np.testing.assert_array_equal(mech.gravity, [0.0, 0.0, -9.81])
    model = mech.model
    model.gravity.linear[:] = [1.0, 2.0, 3.0]
    model.inertias[1].mass = 99.0
    np.testing.assert_array_equal(mech.gravity, [0.0, 0.0, -9.81])
    assert mech.model.inertias[1].mass != 99.0
    with pytest.raises(ValueError):
        mech.actuation_matrix[0, 0] = 5.0  # read-only


# ---------------------------------------------------------------------- assembly from anywhere
def open_published_fourbar(fourbar_file, child_origin: str, name: str = "open.urdf"):
    """The conftest four-bar with a URDF+ <loop> instead of its <loop_constraint>, the
    successor's origin at ``child_origin`` (the template closes with "0 0.2 0")."""
    path = fourbar_file(name=name, child_origin=child_origin)
    text = path.read_text()
    start, end = text.index("<loop_constraint"), text.index("</loop_constraint>") + 18
    loop = ('<loop name="loop" type="revolute"><predecessor link="link2"><origin xyz="0.2 0.2 0"/>'
            f'</predecessor><successor link="link3"><origin xyz="{child_origin}"/></successor>'
            '<axis xyz="0 0 1"/></loop>')
    path.write_text(text[:start] + loop + text[end:])
    return path


def nearest_on_branch(mech, q_ref) -> float:
    """min |q| over the assembled configurations of q_ref's branch (crank swept once around
    by 0.5 deg steps of continuation, angles wrapped): the nearest point, by brute force."""
    from fivebar_pin.assembly import Assembler
    from fivebar_pin.dynamics import SymbolicDynamics

    asm = Assembler(SymbolicDynamics(mech))
    q, best = q_ref.copy(), np.linalg.norm(q_ref)
    for theta in q_ref[0] + np.linspace(0.0, 2 * np.pi, 721)[1:]:
        q = asm.assemble([theta], q).q
        best = min(best, np.linalg.norm(np.angle(np.exp(1j * q))))
    return best


@pytest.mark.parametrize("child_origin,distance", [("0 0.25 0", 0.2180), ("0 0.3 0", 0.4220),
                                                   ("0.05 0.2 0", 0.2612)])
def test_loop_open_at_zero_is_assembled(fourbar_file, child_origin, distance):
    """A <loop> whose frames are apart at q = 0 loads; its reference configuration is closed
    (1e-12 m), found by min-norm Newton from q = 0, and within 1 % of the nearest assembled
    configuration found by brute force (measured: 0.2180 vs 0.2180, 0.4220 vs 0.4219, 0.2612
    vs 0.2599 rad)."""
    mech = Mechanism.from_urdf(open_published_fourbar(fourbar_file, child_origin))
    q = mech.reference_configuration()
    assert np.max(np.abs(mech.closure_residual(q))) < 1e-12
    assert mech.reference_distance == pytest.approx(np.linalg.norm(q), abs=1e-15)
    assert mech.reference_distance == pytest.approx(distance, abs=5e-5)
    assert mech.reference_distance <= 1.01 * nearest_on_branch(mech, q)
    np.testing.assert_array_equal(mech.neutral(), np.zeros(3))  # q = 0 is still the file's zero
    q[0] += 1.0
    assert not np.allclose(mech.reference_configuration(), q)  # a copy, not the cached array


def test_old_syntax_keeps_its_check_but_can_be_assembled(fourbar_file):
    """The <loop_constraint> form still refuses a gap at q = 0 by default (its contract);
    coincidence_tol=inf accepts it and gives the same reference as the <loop> form."""
    import math

    old = fourbar_file(child_origin="0 0.25 0")
    assert "0.05 m apart" in load_error(old)
    mech = Mechanism.from_urdf(old, coincidence_tol=math.inf)
    new = Mechanism.from_urdf(open_published_fourbar(fourbar_file, "0 0.25 0"))
    np.testing.assert_allclose(mech.reference_configuration(), new.reference_configuration(),
                               atol=1e-15)
    # asking for the check applies it to the <loop> form too
    msg = load_error(open_published_fourbar(fourbar_file, "0 0.25 0", "b.urdf"),
                     coincidence_tol=1e-6)
    assert '<loop name="loop">' in msg and "0.05 m apart" in msg


def test_loop_that_cannot_close_is_refused(fourbar_file):
    """A rocker point 5 m from the coupler's: the links cannot reach, Newton cannot converge."""
    path = open_published_fourbar(fourbar_file, "0 5 0")
    msg = load_error(path)
    assert str(path) in msg and "cannot be assembled from q = 0" in msg
    assert "did not converge" in msg


# ---------------------------------------------------------------------- singularity measure
def test_singularity_measure_does_not_shrink_with_the_number_of_loops(tmp_path):
    """Nested parallelograms (d = 0.3 m, cranks 0.2 m) at crank angle 1.25 rad: the relative
    determinant of J_p is 0.315 per level, 9.4e-11 for 20 levels (below the old threshold
    1e-10: "singular"), while cond(J_p) stays 6.72 and the measure stays 0.932... for every
    n (here equal to 1e-12). Newton assembles the 20-level chain."""
    from test_formats_builders import nested_parallelograms

    from fivebar_pin.assembly import Assembler, is_singular, singularity_measure
    from fivebar_pin.dynamics import SymbolicDynamics

    measures = {}
    for n in (1, 5, 20):
        mech = Mechanism.from_urdf(nested_parallelograms(tmp_path, n))
        asm = Assembler(SymbolicDynamics(mech))
        q = np.zeros(mech.nv)
        for k in range(1, n + 1):
            for joint, value in ((f"crank{k}", 1.25), (f"coupler{k}", -1.25), (f"rocker{k}", 1.25)):
                q[mech.joint_names.index(joint)] = value
        assert np.max(np.abs(mech.closure_residual(q))) < 1e-14
        jp = mech.closure_jacobian(q)[:, asm.passive]
        relative_det = abs(np.linalg.det(jp)) / np.prod(np.linalg.norm(jp, axis=0))
        assert relative_det == pytest.approx(0.3153223624 ** n, rel=1e-6)
        assert np.linalg.cond(jp) == pytest.approx(6.7225213, rel=1e-6)
        rows, cols = mech.closure_scales()
        measures[n] = singularity_measure(jp, rows, cols[asm.passive])
        assert not asm.is_input_singular(q) and not is_singular(jp)
    assert relative_det < 1e-10  # what the determinant test reported for 20 loops
    assert measures[5] == pytest.approx(measures[1], rel=1e-12)
    assert measures[20] == pytest.approx(measures[1], rel=1e-12)
    start = q + np.random.default_rng(0).normal(0.0, 0.05, q.size)
    rep = asm.assemble(q[asm.independent], start)
    assert np.max(np.abs(mech.closure_residual(rep.q))) < 1e-12


def test_singularity_measure_is_unit_invariant(tmp_path):
    """The same mechanisms in metres and in millimetres (every length x 1000) at the same
    configuration: the scaled measure is equal (1e-9 relative), the plain reciprocal
    condition number is not (rotation rows [rad] beside translation rows [m]; a prismatic
    column [m] beside revolute ones [rad])."""
    from test_formats_builders import slider_in_tree, spatial_loop

    from fivebar_pin.assembly import Assembler, singularity_measure
    from fivebar_pin.dynamics import SymbolicDynamics

    for make in (lambda s: spatial_loop(tmp_path, "revolute", scale=s),
                 lambda s: slider_in_tree(tmp_path, s)):
        metres, millimetres = (Mechanism.from_urdf(make(s)) for s in (1.0, 1000.0))
        q, ok = metres.project_to_closure(metres.neutral() + 0.05 * np.arange(metres.nv) - 0.1)
        assert ok
        prismatic = [i for i, j in enumerate(metres.joint_names) if j == "slide"]
        q_mm = q.copy()
        q_mm[prismatic] *= 1000.0
        assert np.max(np.abs(millimetres.closure_residual(q_mm))) < 1e-9
        got = []
        for mech, qq in ((metres, q), (millimetres, q_mm)):
            asm = Assembler(SymbolicDynamics(mech))
            if prismatic:
                assert prismatic[0] in asm.passive  # the prismatic column is in J_p
            jp = mech.closure_jacobian(qq)[:, asm.passive]
            rows, cols = mech.closure_scales()
            got.append((singularity_measure(jp, rows, cols[asm.passive]), singularity_measure(jp)))
        assert got[1][0] == pytest.approx(got[0][0], rel=1e-9)
        assert abs(got[1][1] / got[0][1] - 1) > 0.5


def test_singularity_measure_sees_a_near_collinear_four_bar(urdfplus_dir):
    """The published parallelogram four-bar at q1 = eps on its branch: the measure is 0.4 eps
    (0 at the collinear q = 0), so J_p is singular for eps = 1e-12 and regular for 1e-6. (A
    measure that equilibrated J_p by its own rows reported 0.93 at every eps: the vanishing
    row is the singularity.)"""
    from fivebar_pin.assembly import Assembler, singularity_measure
    from fivebar_pin.dynamics import SymbolicDynamics

    mech = Mechanism.from_urdf(urdfplus_dir / "published" / "four_bar.urdf")
    asm = Assembler(SymbolicDynamics(mech))
    rows, cols = mech.closure_scales()
    for eps in (1e-2, 1e-6, 1e-12):
        jp = mech.closure_jacobian(np.array([eps, -eps, eps]))[:, asm.passive]
        assert singularity_measure(jp, rows, cols[asm.passive]) == pytest.approx(0.4 * eps,
                                                                             rel=1e-6)
    assert asm.is_input_singular(np.array([1e-12, -1e-12, 1e-12]))
    assert not asm.is_input_singular(np.array([1e-6, -1e-6, 1e-6]))


@pytest.mark.parametrize("n,indices", [(5, [3, 0]), (4, []), (3, [0, 1, 2]), (8, [7, 2, 2])])
def test_other_indices_is_the_sorted_complement(n, indices):
    from fivebar_pin.mechanism import other_indices

    got = other_indices(n, indices)
    np.testing.assert_array_equal(got, np.setdiff1d(np.arange(n), indices))
    assert got.dtype.kind == "i"

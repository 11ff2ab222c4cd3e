"""Mechanism.from_urdf: bad input refused with a ModelError naming the file, the element and the
value; the real URDF+ files and the paper's five-bar loaded with the right structure."""

from __future__ import annotations

from pathlib import Path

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


# ---------------------------------------------------------------------- closure structure
# Mechanism._check_closure_structure: the closure Jacobian's rank is the largest over the
# file's configuration and 3 seeded random configurations of the open tree, singular values
# below 1e-8 x max(1, |J|) (J dimensionless) counted as 0. The refused files below have
# singular values of 0 to 1e-16 there; every shipped model has its smallest one >= 0.19
# (test_shipped_closures_are_independent_with_a_wide_margin).
SECOND_LOOP = ('<loop_constraint name="loop2"><parent link="link2"/><parent_origin xyz="0.2 0.2 0"/>'
               '<child link="link3"/><child_origin xyz="0 0.2 0"/></loop_constraint>')
ON_J2 = ('<loop name="on_j2" type="revolute"><predecessor link="link1"><origin xyz="0.1 0 0"/>'
         '</predecessor><successor link="link2"/><axis xyz="0 0 1"/></loop>')
ON_J1 = ('<loop name="on_j1" type="continuous"><predecessor link="base"/>'
         '<successor link="link1"/><axis xyz="0 0 1"/></loop>')


def line_in(path, needle: str) -> int:
    text = path.read_text()
    return text[:text.index(needle)].count("\n") + 1


def test_a_loop_declared_twice_is_refused_naming_both(fourbar_file):
    """The audit's fourbar_dup.urdf: 4 rows of which 2 are independent; it had loaded with
    "1 actuators for -1 degrees of freedom"."""
    from conftest import TRANSMISSION_J1

    path = fourbar_file(transmission=TRANSMISSION_J1 + SECOND_LOOP)  # after the first loop
    msg = load_error(path)
    assert msg.startswith(f"{path}: small_fourbar: ")
    assert (f'<loop_constraint name="loop2"> (line {line_in(path, "loop2")}): its 2 closure rows '
            f'are not independent of those of <loop_constraint name="loop"> (line '
            f'{line_in(path, "name=" + chr(34) + "loop" + chr(34))})') in msg
    assert "together they remove 2 motions, not 4" in msg and "tolerance 1e-8" in msg


@pytest.mark.parametrize("loop,joint", [(ON_J2, "j2"), (ON_J1, "j1")])
def test_a_loop_on_a_tree_joint_is_refused_naming_the_joint(fourbar_file, loop, joint):
    """A revolute loop at a tree joint's own point and axis: its rows are 0 at every
    configuration (the audit's loop_dup_joint.urdf and loop_on_joint2.urdf)."""
    path = fourbar_file(extra=loop)
    name = loop.split('"')[1]
    msg = load_error(path)
    assert str(path) in msg and f'<loop name="{name}"> (line {line_in(path, name)})' in msg
    assert f'tree joints between its links ("{joint}")' in msg
    assert "repeats a tree joint" in msg


def test_a_weld_that_makes_the_four_bar_rigid_is_refused(fourbar_file):
    """A planar fixed loop has 3 rows: 3 joints - 3 rows = 0 degrees of freedom (the audit's
    loop_fixed_rigid.urdf reported a holding torque for it)."""
    path = open_published_fourbar(fourbar_file, "0 0.2 0")
    path.write_text(path.read_text().replace('type="revolute"', 'type="fixed"'))
    msg = load_error(path)
    assert (f'small_fourbar: 0 degrees of freedom: 3 joint coordinates and 3 independent '
            f'closure rows (<loop name="loop"> (line {line_in(path, "<loop ")}): 3)') in msg


def test_locking_the_last_degree_of_freedom_is_refused(fourbar_file):
    msg = load_error(fourbar_file(), lock=["j2"])
    assert "0 degrees of freedom: 2 joint coordinates and 2 independent closure rows" in msg


def test_singular_mechanisms_and_redundant_actuation_keep_loading(urdfplus_dir):
    """Rank-deficient only where the mechanism is singular is not a redundant closure: the
    published parallelogram four-bar is collinear at its reference q = 0, the earlier
    four_bar.urdf (0.1 + 0.2 = 0.3 m) at every assembled configuration; the dual Panda has 14
    actuators for 8 degrees of freedom."""
    for path in (urdfplus_dir / "published" / "four_bar.urdf", urdfplus_dir / "four_bar.urdf"):
        mech = Mechanism.from_urdf(path, actuated=["joint1"])
        q = mech.reference_configuration()
        assert np.linalg.matrix_rank(mech.closure_jacobian(q), tol=1e-12) == 1
        assert (mech.nv, mech.n_constraints) == (3, 2)
    panda = Mechanism.from_urdf(Path(__file__).resolve().parents[1] / "models" / "dual_panda.urdf")
    assert (panda.nv, panda.n_constraints, panda.n_actuated) == (14, 6, 14)


def shipped_models():
    repo = Path(__file__).resolve().parents[1]
    from conftest import URDFPLUS_DIR

    return (sorted((repo / "models").glob("*.urdf")) + sorted(URDFPLUS_DIR.glob("*.urdf"))
            + sorted(URDFPLUS_DIR.glob("published/*.urdf")))


ACTUATED = {"four_bar.urdf": ["joint1"], "planar_leg_linkage.urdf": ["base_to_thigh"],
            "mini_cheetah_leg.urdf": ["base_to_abduct", "abduct_to_thigh_j", "thigh_to_knee_j"]}


@pytest.mark.filterwarnings("ignore::UserWarning")  # the Mini Cheetah's inertias
@pytest.mark.parametrize("path", shipped_models(), ids=lambda p: p.parent.name + "/" + p.name)
def test_shipped_closures_are_independent_with_a_wide_margin(path):
    """The structure check's samples: every shipped model's smallest singular value, relative
    to max(1, |J|), is >= 0.1 at one sample at least (measured 0.19, the dual Panda, to 0.98),
    seven orders above the tolerance 1e-8."""
    mech = Mechanism.from_urdf(path, actuated=ACTUATED.get(path.name))
    best = max(np.linalg.svd(jac, compute_uv=False)[-1] / max(1.0, np.linalg.norm(jac, 2))
               for jac in mech._structure_jacobians())
    assert best >= 0.1 and mech.nv - mech.n_constraints >= 1


# ---------------------------------------------------------------------- out-of-plane gaps
def test_planar_loop_gap_along_the_normal_is_refused(fourbar_file):
    """A <loop> whose successor origin is 0.3 m out of the plane (the audit's new_z_gap.urdf):
    the planar rows are closed, the dropped one is not; refused as the <loop_constraint> form
    refuses its gap (tolerance coincidence_tol, default 1e-6 m). coincidence_tol=inf accepts
    it knowingly."""
    import math

    path = open_published_fourbar(fourbar_file, "0 0.2 0.3")
    msg = load_error(path)
    assert msg.startswith(f'{path}, line {line_in(path, "<loop ")}: <loop name="loop">: its two '
                          'points are 0.3 m apart along the normal of this planar mechanism '
                          '(normal [0.0, 0.0, 1.0])')
    assert "tolerance 1e-06 m" in msg
    assert Mechanism.from_urdf(path, coincidence_tol=math.inf).n_constraints == 2
    # 1e-7 m out of the plane is within the tolerance
    assert Mechanism.from_urdf(open_published_fourbar(fourbar_file, "0 0.2 1e-7", "ok.urdf"))


def test_planar_loop_axis_tilted_out_of_the_plane_is_refused(fourbar_file):
    """The successor's loop frame turned 0.2 rad about x: its axis leaves the plane normal by
    sin(0.2) = 0.199 (the revolute loop's dropped rows), refused at tolerance 1e-6."""
    path = open_published_fourbar(fourbar_file, "0 0.2 0")
    path.write_text(path.read_text().replace('<origin xyz="0 0.2 0"/></successor>',
                                             '<origin xyz="0 0.2 0" rpy="0.2 0 0"/></successor>'))
    msg = load_error(path)
    assert '<loop name="loop">: the successor\'s loop axis is tilted out of the plane' in msg
    assert f"rotation residual {np.sin(0.2):.6g}" in msg


# ---------------------------------------------------------------------- keyword options
def test_a_misspelt_option_is_named_as_no_option(fourbar_file, tmp_path):
    """fixd_base= had been called "an option of MJCF files only"; it is no option at all."""
    path = fourbar_file()
    msg = load_error(path, fixd_base=True)
    assert msg == (f"{path}: fixd_base=True is not an option (did you mean 'fixed_base'?); the "
                   "options for a URDF file: actuated, gravity, q_check, coincidence_tol, "
                   "ignore, strict_inertia, fixed_base, lock")
    assert "keyframe: an option of MJCF files only" in load_error(path, keyframe="home")
    from mjcf_models import rod

    # an MJCF file given to from_urdf goes to from_mjcf with every option, and is refused
    # there, not dropped (from_mjcf names its own options)
    with pytest.raises(ModelError, match="fixd_base"):
        Mechanism.from_urdf(rod(tmp_path), fixd_base=True)

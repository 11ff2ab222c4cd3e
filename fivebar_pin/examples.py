"""The paper's five-bar and its two examples (Sec. IV), with the numbers the paper reports.

Configurations are given in the paper's absolute angles q = [phi, psi, rho, theta] [rad]
and mapped to Pinocchio's relative joint angles by :mod:`fivebar_pin.fivebar`. The paper's
q_F are rounded to three decimals and lie 0.2-0.4 mm off the loop closure; they are
projected onto the manifold (nearest point) and the distance moved is reported.

Beyond the paper: :data:`EXAMPLES`, the shipped benchmarks that ``--example NAME`` names
(:class:`Example`: model file, start and goal, mesh, guess, gravity), so far ``dual-panda``
(:data:`DUAL_PANDA`, issue 13).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import fivebar as fb
from .dynamics import SymbolicDynamics
from .mechanism import Mechanism

def _models_dir() -> Path:
    """models/ of the repository (editable install), else the copy a wheel installs."""
    repo = Path(__file__).resolve().parents[1] / "models"
    if (repo / "fivebar.urdf").exists():
        return repo
    return Path(sys.prefix) / "share" / "fivebar_pin" / "models"


MODELS_DIR = _models_dir()
FIVEBAR_URDF = MODELS_DIR / "fivebar.urdf"

Q_I_PAPER = np.zeros(4)
Q_F_PAPER = {
    1: np.array([-3.250, 1.509, -0.789, -1.468]),  # Eq. (22)
    2: np.array([0.204, -3.733, 2.172, -1.181]),  # Eq. (24)
}
HORIZON_S = 1.5
N_ELEMENTS = 100
N_COLLOCATION = 4

# What the paper reports (Sec. IV), for side-by-side comparison only.
PAPER_REPORTED = {
    "tau_I_Nm": [-0.47, 0.13],
    "tau_F_Nm": {1: [0.21, 0.04]},
    "holding_power_drop_percent": {1: 80.0},
    "W_IF_J": {1: 0.062, 2: 1.24},
    "guess_joule_energy_J": {1: 0.621},
    "joule_energy_J": {1: 0.413, 2: 0.117},
    "guess_rms_torque_Nm": {1: [0.578, 0.275]},
    "rms_torque_Nm": {1: [0.386, 0.354], 2: [0.162, 0.228]},
    "r_p_m": {1: 5.57e-11, 2: 3.78e-10},
    "r_v_mps": {1: 7.82e-11, 2: 4.36e-10},
    "e_W": {1: 2.33e-6, 2: 3.09e-5},
    "settling_time_s": {1: 1.725, 2: 1.875},
    "pi_thermal_loss_J": {1: 0.434},
    "pi_thermal_excess_J": {1: 0.021, 2: 0.027},
}


def load_fivebar(path: str | Path = FIVEBAR_URDF) -> Mechanism:
    """The paper's five-bar (models/fivebar.urdf), gravity (0, -9.81, 0) m/s^2."""
    return Mechanism.from_urdf(path)


@dataclass(frozen=True, eq=False)
class PaperConfiguration:
    name: str
    q_paper_given: np.ndarray  # as printed [rad]
    q_paper: np.ndarray  # projected onto the closure manifold [rad]
    q: np.ndarray  # Pinocchio joint order [rad]
    projection_distance_rad: float


def paper_configuration(mechanism: Mechanism, name: str, q_paper_given) -> PaperConfiguration:
    """Project a configuration given in paper angles and map it to Pinocchio's order."""
    q_given = np.asarray(q_paper_given, float)
    q_paper, dist = fb.project_to_manifold(q_given)
    return PaperConfiguration(name, q_given, q_paper,
                              fb.q_paper_to_pinocchio(q_paper, mechanism.joint_names), float(dist))


def require_paper_fivebar(mechanism: Mechanism, what: str) -> None:
    """ProblemError naming the first differences unless :func:`is_paper_fivebar`: the paper's
    configurations and closed forms (Table I geometry) are meaningless on another mechanism."""
    diffs = paper_fivebar_kinematic_differences(mechanism)
    if diffs:
        from .errors import ProblemError

        more = f" (+{len(diffs) - 3} more)" if len(diffs) > 3 else ""
        raise ProblemError(f"{what} needs the paper's five-bar (Table I geometry); "
                           f"{getattr(mechanism, 'name', 'the mechanism')} is another: "
                           f"{'; '.join(diffs[:3])}{more}")


def example_configurations(mechanism: Mechanism) -> dict[str, PaperConfiguration]:
    """q_I and the q_F of Examples 1 and 2, keyed as in ``fivebar-pin statics --json``.

    Raises:
        ProblemError: the mechanism is not the paper's five-bar (:func:`is_paper_fivebar`).
    """
    require_paper_fivebar(mechanism, "the paper's Examples 1 and 2")
    return {
        "q_I": paper_configuration(mechanism, "q_I", Q_I_PAPER),
        "example1_q_F": paper_configuration(mechanism, "example1_q_F", Q_F_PAPER[1]),
        "example2_q_F": paper_configuration(mechanism, "example2_q_F", Q_F_PAPER[2]),
    }


def fivebar_measures(mechanism: Mechanism) -> dict:
    """Signed singularity measures of the five-bar as functions of Pinocchio's q.

    ``output_A0CP`` / ``output_B0DF``: the dyad cross products whose zeros are the output
    singularities (det(dg/dTheta) is their product); ``input_CFD``: the measure whose zero
    is the input singularity (C, F, D collinear; det(dg/dP)). Only for the paper's five-bar
    (:func:`is_paper_fivebar`; ProblemError otherwise): the measures use Table I.
    """
    require_paper_fivebar(mechanism, "the five-bar's closed-form measures")
    names = mechanism.joint_names

    def paper(q):
        return fb.q_pinocchio_to_paper(q, names)

    return {
        "output_A0CP": lambda q: float(fb.output_mode_measures(paper(q))[0]),
        "output_B0DF": lambda q: float(fb.output_mode_measures(paper(q))[1]),
        "input_CFD": lambda q: float(fb.input_mode_measure(paper(q))),
    }


# ------------------------------------------------------------ is this the paper's five-bar?
#: Relative tolerance of :func:`is_paper_fivebar` and :func:`has_paper_dynamics`: a length
#: [m] matches when it is within ``PAPER_IDENTITY_RTOL * PAPER_LENGTH_SCALE_M`` of the
#: paper's (1.2e-10 m), a rotation matrix or axis entry within ``PAPER_IDENTITY_RTOL``, a
#: mass, centre of mass or inertia within ``PAPER_IDENTITY_RTOL`` of the paper's magnitude.
#: The shipped URDF prints 10 significant digits, 1e-11 m here.
PAPER_IDENTITY_RTOL = 1e-9

#: The length [m] the positions are compared against: the largest distance of a Table I
#: point from the origin A0 (|P0| = 0.122 m).
PAPER_LENGTH_SCALE_M = max(float(np.linalg.norm(getattr(fb.PAPER_GEOMETRY, k)))
                           for k in ("A0", "B0", "C0", "D0", "F0", "P0"))

#: The mass model of models/fivebar.urdf (scripts/make_fivebar_urdf.py writes it from
#: these values, paper Sec. IV):
#: bars A0C, B0D, DF solid steel cylinders (radius [m], density [kg/m^3]) with the centre of
#: mass at their midpoint; plate CFP [kg] with the centre of mass at the centroid of C, F, P;
#: payload [kg], a point mass at P; every link's moment of inertia about its centre of mass
#: (ixx = iyy = izz) [kg m^2]; the payload's own inertia 0.
PAPER_MASS_MODEL = {"bar_radius_m": 0.003, "bar_density_kgpm3": 8000.0,
                    "plate_mass_kg": 0.2, "payload_mass_kg": 0.5, "link_inertia_kgm2": 0.01}

#: Gravity of the paper's examples [m/s^2], world frame (y up).
PAPER_GRAVITY_MPS2 = (0.0, -9.81, 0.0)

#: Actuated joints of the paper's five-bar (its inputs Theta = [phi, psi], Eq. 2).
PAPER_ACTUATED = ("A0", "B0")


def has_paper_fivebar_joint_names(mechanism: Mechanism) -> bool:
    """True when the mechanism's joints are named as the paper's five-bar's tree (A0, C, B0,
    D in any order; :data:`fivebar_pin.fivebar.PINOCCHIO_JOINT_NAMES`).

    Names only: the mapping of :func:`fivebar_pin.fivebar.q_pinocchio_to_paper` applies, but
    nothing is said about the link lengths (models/fivebar_wide.urdf has these names and
    another geometry). Whether it *is* the paper's mechanism: :func:`is_paper_fivebar`.
    """
    return sorted(getattr(mechanism, "joint_names", ())) == sorted(fb.PINOCCHIO_JOINT_NAMES)


def _paper_tree(geometry: fb.FiveBarGeometry) -> dict[str, tuple[str | None, np.ndarray]]:
    """joint -> (parent joint or None for the ground, placement translation [m], 3D, in the
    parent joint's frame) of the paper's open tree, all rotations identity, axes +z."""
    g = geometry

    def v(p):
        return np.array([p[0], p[1], 0.0])

    return {"A0": (None, v(g.A0)), "C": ("A0", v(g.C0 - g.A0)),
            "B0": (None, v(g.B0)), "D": ("B0", v(g.D0 - g.B0))}


def paper_fivebar_kinematic_differences(mechanism: Mechanism,
                                        rtol: float = PAPER_IDENTITY_RTOL) -> list[str]:
    """How the mechanism's kinematic geometry differs from the paper's five-bar ([] : none).

    Compared with Table I as :mod:`fivebar_pin.fivebar` uses it
    (:data:`~fivebar_pin.fivebar.PAPER_GEOMETRY`, metres, world frame x right, y up, origin
    at A0), read from the Pinocchio model: the joints are A0, C, B0, D, each revolute about
    its frame's +z; A0 and B0 hang from the ground, C from A0, D from B0; every joint
    placement (in its parent joint's frame) has the identity rotation and the translation
    A0, B0, C0 - A0, D0 - B0 (z = 0); there is one point loop and no coupling, joining F
    on C's body (F0 - C0) and on D's body (F0 - D0), with in-plane (x, y) residual rows; a
    frame on C's body sits at the output point P (P0 - C0). Tolerances:
    :data:`PAPER_IDENTITY_RTOL`. Gravity, actuators, masses and inertias are not compared
    (:func:`paper_fivebar_dynamics_differences`).
    """
    if not has_paper_fivebar_joint_names(mechanism):
        return [f"joints {list(getattr(mechanism, 'joint_names', ()))} are not the paper's "
                f"{list(fb.PINOCCHIO_JOINT_NAMES)}"]
    try:
        model = mechanism.model
        loops = tuple(mechanism.loops)
        couplings = tuple(getattr(mechanism, "couplings", ()))
    except AttributeError as exc:  # not a Mechanism
        return [f"no Pinocchio model to compare ({exc})"]
    g = fb.PAPER_GEOMETRY
    tol_m = rtol * PAPER_LENGTH_SCALE_M
    out: list[str] = []
    jid = {n: model.getJointId(n) for n in fb.PINOCCHIO_JOINT_NAMES}
    for name, (parent, xyz) in _paper_tree(g).items():
        j = jid[name]
        kind = model.joints[j].shortname()
        axis = None
        if kind == "JointModelRZ":
            axis = np.array([0.0, 0.0, 1.0])
        elif kind == "JointModelRevoluteUnaligned":
            axis = np.asarray(model.joints[j].extract().axis, float).ravel()
            axis = axis / np.linalg.norm(axis)
        if axis is None or np.max(np.abs(axis - [0.0, 0.0, 1.0])) > rtol:
            out.append(f"joint {name}: {kind} (axis {None if axis is None else axis.tolist()}),"
                       " not revolute about +z")
        want_parent = 0 if parent is None else jid[parent]
        if int(model.parents[j]) != want_parent:
            out.append(f"joint {name}: parent {model.names[int(model.parents[j])]}, not "
                       f"{'the ground' if parent is None else parent}")
        pl = model.jointPlacements[j]
        if np.max(np.abs(pl.rotation - np.eye(3))) > rtol:
            out.append(f"joint {name}: placement rotated (rotation {np.round(pl.rotation, 6).tolist()})")
        if np.max(np.abs(pl.translation - xyz)) > tol_m:
            out.append(f"joint {name}: placement {np.round(pl.translation, 9).tolist()} m, the "
                       f"paper's {np.round(xyz, 9).tolist()} m")
    if couplings:
        out.append(f"{len(couplings)} coupling(s); the paper's five-bar has none")
    f_c = np.array([*(g.F0 - g.C0), 0.0])
    f_d = np.array([*(g.F0 - g.D0), 0.0])
    if len(loops) != 1:
        out.append(f"{len(loops)} loops; the paper's five-bar has one (at F)")
    else:
        lc = loops[0]
        ends = {int(lc.joint1): lc.placement1, int(lc.joint2): lc.placement2}
        if type(lc).__name__ != "LoopConstraint" or set(ends) != {jid["C"], jid["D"]}:
            out.append(f"loop {lc.name}: not a point loop between C's and D's bodies")
        else:
            for name, want in (("C", f_c), ("D", f_d)):
                got = ends[jid[name]].translation
                if np.max(np.abs(got - want)) > tol_m:
                    out.append(f"loop {lc.name}: F at {np.round(got, 9).tolist()} m on {name}'s "
                               f"body, the paper's {np.round(want, 9).tolist()} m")
            d = np.asarray(lc.directions, float)
            if (d.shape != (3, 2) or np.max(np.abs(d[2])) > rtol
                    or abs(abs(np.linalg.det(d[:2])) - 1.0) > rtol):
                out.append(f"loop {lc.name}: residual rows {d.T.round(6).tolist()} are not the "
                           "in-plane (x, y) directions")
    p_c = np.array([*(g.P0 - g.C0), 0.0])
    if not paper_output_frames(mechanism, rtol):
        out.append(f"no frame on C's body at P (P0 - C0 = {np.round(p_c, 9).tolist()} m)")
    return out


def paper_output_frames(mechanism: Mechanism, rtol: float = PAPER_IDENTITY_RTOL) -> list[str]:
    """Names of the frames fixed to C's body (the plate CFP) at the paper's output point P
    (placement translation P0 - C0 [m] in C's joint frame, to :data:`PAPER_IDENTITY_RTOL`
    times :data:`PAPER_LENGTH_SCALE_M`); [] if there is none or no joint C."""
    model = mechanism.model
    if not model.existJointName("C"):
        return []
    g = fb.PAPER_GEOMETRY
    p_c = np.array([*(g.P0 - g.C0), 0.0])
    jc = model.getJointId("C")
    tol_m = rtol * PAPER_LENGTH_SCALE_M
    return [f.name for f in model.frames if int(f.parentJoint) == jc
            and np.max(np.abs(np.asarray(f.placement.translation) - p_c)) <= tol_m]


def is_paper_fivebar(mechanism: Mechanism, rtol: float = PAPER_IDENTITY_RTOL) -> bool:
    """True when the mechanism is the paper's five-bar kinematically: its joint names AND
    its geometry (joint placements, loop at F, output point P; metres, world frame) are
    Table I's to ``rtol`` (:func:`paper_fivebar_kinematic_differences`).

    This is what the closed forms of :mod:`fivebar_pin.fivebar` (which take no geometry)
    and the paper's example configurations need. Gravity, actuators and inertias do not
    enter; the paper's dynamics numbers need :func:`has_paper_dynamics` as well.
    """
    return not paper_fivebar_kinematic_differences(mechanism, rtol)


def _paper_inertias(geometry: fb.FiveBarGeometry) -> dict:
    """joint -> pinocchio.Inertia of its body (in the joint frame; mass [kg], centre of mass
    [m], rotational inertia about it [kg m^2]) of the :data:`PAPER_MASS_MODEL`; C's body is
    the plate CFP with the payload merged in (as Pinocchio merges a fixed joint)."""
    import pinocchio as pin

    g, mm = geometry, PAPER_MASS_MODEL
    izz = mm["link_inertia_kgm2"] * np.eye(3)

    def v(p):
        return np.array([p[0], p[1], 0.0])

    def bar(vec):
        mass = np.pi * mm["bar_radius_m"] ** 2 * mm["bar_density_kgpm3"] * np.linalg.norm(vec)
        return pin.Inertia(mass, v(vec) / 2, izz)

    centroid = (g.C0 + g.F0 + g.P0) / 3
    plate = (pin.Inertia(mm["plate_mass_kg"], v(centroid - g.C0), izz)
             + pin.Inertia(mm["payload_mass_kg"], v(g.P0 - g.C0), np.zeros((3, 3))))
    return {"A0": bar(g.C0 - g.A0), "C": plate, "B0": bar(g.D0 - g.B0), "D": bar(g.F0 - g.D0)}


def paper_fivebar_dynamics_differences(mechanism: Mechanism,
                                       rtol: float = PAPER_IDENTITY_RTOL) -> list[str]:
    """How the mechanism differs from the paper's five-bar as a dynamic system ([] : none):
    :func:`paper_fivebar_kinematic_differences`, then each body's mass [kg], centre of mass
    [m] and rotational inertia [kg m^2] (joint frames; :data:`PAPER_MASS_MODEL`), gravity
    [m/s^2] (:data:`PAPER_GRAVITY_MPS2`), the actuated joints in order
    (:data:`PAPER_ACTUATED`) with gear 1, and no springs, damping or armature. Relative
    tolerance ``rtol`` of each quantity's paper magnitude."""
    out = paper_fivebar_kinematic_differences(mechanism, rtol)
    if out and not has_paper_fivebar_joint_names(mechanism):
        return out
    model = mechanism.model
    for name, want in _paper_inertias(fb.PAPER_GEOMETRY).items():
        got = model.inertias[model.getJointId(name)]
        for what, a, b, scale in (
                ("mass [kg]", got.mass, want.mass, want.mass),
                ("centre of mass [m]", np.asarray(got.lever), np.asarray(want.lever),
                 PAPER_LENGTH_SCALE_M),
                ("inertia [kg m^2]", np.asarray(got.inertia), np.asarray(want.inertia),
                 float(np.max(np.abs(want.inertia))))):
            if np.max(np.abs(np.asarray(a) - np.asarray(b))) > rtol * scale:
                out.append(f"body of {name}: {what} {np.round(a, 9).tolist()}, the paper's "
                           f"{np.round(b, 9).tolist()}")
    gravity = np.asarray(mechanism.gravity, float)
    if np.max(np.abs(gravity - PAPER_GRAVITY_MPS2)) > rtol * 9.81:
        out.append(f"gravity {gravity.tolist()} m/s^2, the paper's {list(PAPER_GRAVITY_MPS2)}")
    if tuple(mechanism.actuated_joints) != PAPER_ACTUATED:
        out.append(f"actuated {list(mechanism.actuated_joints)}, the paper's "
                   f"{list(PAPER_ACTUATED)}")
    if np.any(np.asarray(getattr(mechanism, "gears", np.ones(2)), float) != 1.0):
        out.append(f"gears {np.asarray(mechanism.gears).tolist()}, the paper's [1, 1]")
    if getattr(mechanism, "passive", None) is not None:
        out.append("springs or damping; the paper's five-bar has none")
    if np.any(np.asarray(model.armature, float) != 0.0):
        out.append("rotor armature; the paper's five-bar has none")
    return out


def has_paper_dynamics(mechanism: Mechanism, rtol: float = PAPER_IDENTITY_RTOL) -> bool:
    """True when the mechanism is the paper's five-bar with the paper's masses, gravity and
    actuators (:func:`paper_fivebar_dynamics_differences`): only then are the paper's own
    torques, energies and powers (:data:`PAPER_REPORTED`) comparable with its numbers."""
    return not paper_fivebar_dynamics_differences(mechanism, rtol)


def _holding(dyn: SymbolicDynamics, q: np.ndarray) -> dict:
    tau, lam = dyn.static_torques(q)
    energy = float(dyn.energy_fun()(q, np.zeros(dyn.nv)))
    return {"tau_Nm": tau.tolist(), "joule_power_W": float(tau @ tau),
            "lambda_N": lam.tolist(), "energy_J": energy}


def fivebar_statics_report(mechanism: Mechanism) -> dict:
    """q_I, example1_q_F, example2_q_F: torques, Joule power, energy, modes; W_IF (paper
    Eq. 8 with x_dot = 0 and Eq. 11; ``fivebar-pin statics`` prints it).

    Only for the paper's five-bar (:func:`is_paper_fivebar`, kinematic identity; ProblemError
    otherwise): the configurations, end effector P [m, world frame] and mode labels come
    from the closed forms of Table I. Torques [N m], powers [W] and energies [J] are the
    mechanism's own (its masses and gravity); ``paper_dynamics_match`` says whether they are
    comparable with ``paper_reported`` (:func:`has_paper_dynamics`: the paper's masses,
    gravity (0, -9.81, 0) m/s^2 and actuators A0, B0), ``paper_dynamics_differences`` why
    not.
    """
    configurations = example_configurations(mechanism)  # ProblemError unless the paper's
    dyn = SymbolicDynamics(mechanism)
    dyn_diffs = paper_fivebar_dynamics_differences(mechanism)
    report: dict = {"mechanism": mechanism.name, "joint_names": list(mechanism.joint_names),
                    "gravity_mps2": mechanism.gravity.tolist(), "joule_coefficient": 1.0,
                    "paper_dynamics_match": not dyn_diffs,
                    "paper_dynamics_differences": dyn_diffs}
    for key, cfg in configurations.items():
        m = fb.modes(cfg.q_paper)
        report[key] = {
            "q_paper_given": cfg.q_paper_given.tolist(), "q_paper": cfg.q_paper.tolist(),
            "q": cfg.q.tolist(), "projection_distance_rad": cfg.projection_distance_rad,
            **_holding(dyn, cfg.q),
            "end_effector_m": fb.end_effector(cfg.q_paper).tolist(),
            "input_mode": m.input_mode, "output_mode": list(m.output_mode),
            "output_singularity_measure": fb.output_singularity_measure(cfg.q_paper),
            "input_singularity_measure": fb.input_singularity_measure(cfg.q_paper),
        }
    e_i = report["q_I"]["energy_J"]
    report["W_IF_J"] = {"example1": report["example1_q_F"]["energy_J"] - e_i,
                        "example2": report["example2_q_F"]["energy_J"] - e_i}
    p_i = report["q_I"]["joule_power_W"]
    report["holding_power_drop_percent"] = {  # None without a holding power (no gravity)
        k: 100 * (1 - report[f"{k}_q_F"]["joule_power_W"] / p_i) if p_i > 0 else None
        for k in ("example1", "example2")}
    report["paper_reported"] = {"tau_I_Nm": PAPER_REPORTED["tau_I_Nm"],
                                "tau_F_example1_Nm": PAPER_REPORTED["tau_F_Nm"][1],
                                "W_IF_J": {"example1": 0.062, "example2": 1.24},
                                "holding_power_drop_percent": {"example1": 80.0}}
    return report


# ---------------------------------------------------------------------- benchmark examples
@dataclass(frozen=True)
class Example:
    """A shipped benchmark beyond the paper's five-bar: model, boundary states, mesh.

    Attributes:
        name: the ``--example`` value (e.g. ``dual-panda``).
        urdf: the model file (in :data:`MODELS_DIR`).
        start_file, goal_file: configurations [rad], Pinocchio joint order, one value a line
            (both at rest: v = 0).
        horizon_s: T [s]; N, Nc: the mesh; guess: the planner's initial-guess rule.
        gravity: world gravity [m/s^2] passed to the model explicitly (not the file default).
        joint_names: the model's joints, Pinocchio order (checks that a given file is it).
        description: one line for help texts and reports.
        compare_time_limit_s: ``compare``'s wall-clock limit [s] of each method's planning
            (None: none), so that a transcription that does not converge ends with its
            reason instead of running to IPOPT's iteration limit.
    """

    name: str
    urdf: Path
    start_file: Path
    goal_file: Path
    horizon_s: float
    N: int
    Nc: int
    guess: str
    gravity: tuple[float, float, float]
    joint_names: tuple[str, ...]
    description: str
    compare_time_limit_s: float | None = None

    def load(self, path: str | Path | None = None) -> Mechanism:
        """The example's mechanism from ``path`` (default: its URDF) with its gravity.

        Raises:
            ProblemError: the file is not this example's model (its joints differ), naming
                both the example and the file.
        """
        path = Path(path) if path is not None else self.urdf
        mech = Mechanism.from_urdf(path, gravity=self.gravity)
        self.check_mechanism(mech, path)
        return mech

    def check_mechanism(self, mech: Mechanism, path: str | Path) -> None:
        """ProblemError unless ``mech`` (read from ``path``) has this example's joints."""
        from .errors import ProblemError

        if tuple(mech.joint_names) != self.joint_names:
            raise ProblemError(
                f"--example {self.name} is {self.description} ({self.urdf.name}, joints "
                f"{self.joint_names[0]} .. {self.joint_names[-1]}); {path} is another "
                f"mechanism ({mech.name}, {mech.nv} joints {', '.join(mech.joint_names[:4])}"
                f"{' ..' if mech.nv > 4 else ''}): omit --urdf or give {self.urdf.name}")

    def start(self) -> np.ndarray:
        """q_start [rad] (Pinocchio order)."""
        return self._read(self.start_file)

    def goal(self) -> np.ndarray:
        """q_goal [rad] (Pinocchio order)."""
        return self._read(self.goal_file)

    def _read(self, path: Path) -> np.ndarray:
        from .errors import ProblemError

        q = np.loadtxt(path, ndmin=1)
        if q.shape != (len(self.joint_names),) or not np.all(np.isfinite(q)):
            raise ProblemError(f"{path}: {len(self.joint_names)} finite joint values expected "
                               f"(example {self.name}), got shape {q.shape}")
        return q


DUAL_PANDA = Example(
    name="dual-panda",
    urdf=MODELS_DIR / "dual_panda.urdf",
    start_file=MODELS_DIR / "dual_panda_start.txt",
    goal_file=MODELS_DIR / "dual_panda_goal.txt",
    horizon_s=3.0, N=20, Nc=3, guess="linear",  # N = 10 is rejected: re-simulation 4 %
    gravity=(0.0, 0.0, -9.81),
    joint_names=tuple(f"{side}_panda_joint{i}" for side in ("left", "right")
                      for i in range(1, 8)),
    description=("the dual-Panda benchmark (two Franka Panda arms welded to a bar, 14 joints, "
                 "8 DOF, 14 actuators: the bar lifted 0.1 m and turned 30 deg, rest to rest)"),
    compare_time_limit_s=240.0,  # projection: 130 s build + solve at load 7 (performance.md)
)

EXAMPLES: dict[str, Example] = {DUAL_PANDA.name: DUAL_PANDA}

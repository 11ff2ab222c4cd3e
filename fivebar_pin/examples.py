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


def example_configurations(mechanism: Mechanism) -> dict[str, PaperConfiguration]:
    """q_I and the q_F of Examples 1 and 2, keyed as in ``fivebar-pin statics --json``."""
    return {
        "q_I": paper_configuration(mechanism, "q_I", Q_I_PAPER),
        "example1_q_F": paper_configuration(mechanism, "example1_q_F", Q_F_PAPER[1]),
        "example2_q_F": paper_configuration(mechanism, "example2_q_F", Q_F_PAPER[2]),
    }


def fivebar_measures(mechanism: Mechanism) -> dict:
    """Signed singularity measures of the five-bar as functions of Pinocchio's q.

    ``output_A0CP`` / ``output_B0DF``: the dyad cross products whose zeros are the output
    singularities (det(dg/dTheta) is their product); ``input_CFD``: the measure whose zero
    is the input singularity (C, F, D collinear; det(dg/dP)).
    """
    names = mechanism.joint_names

    def paper(q):
        return fb.q_pinocchio_to_paper(q, names)

    return {
        "output_A0CP": lambda q: float(fb.output_mode_measures(paper(q))[0]),
        "output_B0DF": lambda q: float(fb.output_mode_measures(paper(q))[1]),
        "input_CFD": lambda q: float(fb.input_mode_measure(paper(q))),
    }


def is_paper_fivebar(mechanism: Mechanism) -> bool:
    """True when the mechanism has the five-bar's joints (A0, C, B0, D), actuated A0, B0."""
    return (sorted(mechanism.joint_names) == sorted(fb.PINOCCHIO_JOINT_NAMES)
            and tuple(mechanism.actuated_joints) == ("A0", "B0"))


def _holding(dyn: SymbolicDynamics, q: np.ndarray) -> dict:
    tau, lam = dyn.static_torques(q)
    energy = float(dyn.energy_fun()(q, np.zeros(dyn.nv)))
    return {"tau_Nm": tau.tolist(), "joule_power_W": float(tau @ tau),
            "lambda_N": lam.tolist(), "energy_J": energy}


def fivebar_statics_report(mechanism: Mechanism) -> dict:
    """q_I, example1_q_F, example2_q_F: torques, Joule power, energy, modes; W_IF (paper
    Eq. 8 with x_dot = 0 and Eq. 11; ``fivebar-pin statics`` prints it)."""
    dyn = SymbolicDynamics(mechanism)
    report: dict = {"mechanism": mechanism.name, "joint_names": list(mechanism.joint_names),
                    "gravity_mps2": mechanism.gravity.tolist(), "joule_coefficient": 1.0}
    for key, cfg in example_configurations(mechanism).items():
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
    horizon_s=3.0, N=10, Nc=3, guess="linear",
    gravity=(0.0, 0.0, -9.81),
    joint_names=tuple(f"{side}_panda_joint{i}" for side in ("left", "right")
                      for i in range(1, 8)),
    description=("the dual-Panda benchmark (two Franka Panda arms welded to a bar, 14 joints, "
                 "8 DOF, 14 actuators: the bar lifted 0.1 m and turned 30 deg, rest to rest)"),
    compare_time_limit_s=240.0,  # projection: 130 s build + solve at load 7 (performance.md)
)

EXAMPLES: dict[str, Example] = {DUAL_PANDA.name: DUAL_PANDA}

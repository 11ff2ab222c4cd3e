"""The paper's five-bar behind the mode interface, from its closed forms.

The closed forms live in :mod:`fivebar_pin.fivebar` (paper angles, Eqs. 2-6); this adapter
maps Pinocchio's q to them. Legs: ``A0CP`` (joints A0, C; the output point P on the triangle)
and ``B0DF`` (joints B0, D; closed at F). Leg measures are the dyad sines m_A, m_B of
:func:`fivebar_pin.fivebar.output_mode_measures` (working modes = the paper's output mode
(s_A, s_B)); the input measure is sin(angle from F - C to F - D) (assembly mode = the paper's
input mode). The generic measures of :class:`~fivebar_pin.modes.generic.GenericModes` have
the same signs for the legs and the opposite sign for the assembly (with the loop cut at F,
det J_p = -cross(F - C, F - D)): tests/test_modes.py checks both relations.

Crossings keep the names of the paper's figures: ``output_A0CP``, ``output_B0DF``,
``input_CFD``. User configurations (``--from`` / ``--to``) are paper angles
[phi, psi, rho, theta] [rad].
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from .. import examples as ex
from .. import fivebar as fb
from ..errors import AssemblyError, ModelError, ProblemError
from ..mechanism import Mechanism
from .base import Leg, ModeKinematics, sign_of


class FiveBarModes(ModeKinematics):
    """Modes of the paper's five-bar (see the module docstring)."""

    default_guess = "paper"  # Case I arcs or the Case II line (Sec. III-B)
    output_frame = "link_payload"  # the paper's P, the only output the closed forms know

    def __init__(self, mechanism: Mechanism, end_effector: str | None = None):
        if end_effector not in (None, self.output_frame):
            raise ModelError(f"the paper's five-bar closed forms know the output P "
                             f"({self.output_frame}) only, not {end_effector!r}: use "
                             "GenericModes (mode_kinematics does)")
        self.mechanism = mechanism
        self.end_effector = self.output_frame
        names = list(mechanism.joint_names)
        self._names = names
        self._legs = (Leg("A0CP", (names.index("A0"), names.index("C")), "platform"),
                      Leg("B0DF", (names.index("B0"), names.index("D")),
                          mechanism.loops[0].name))

    @staticmethod
    def applies(mechanism: Mechanism) -> bool:
        """True for the paper's five-bar only: its Table I geometry
        (:func:`fivebar_pin.examples.is_paper_fivebar`, joint placements, loop at F and
        output point P to 1e-9 relative; names alone are not enough), actuated at A0 and
        B0 in this order (the closed forms' inputs Theta = [phi, psi], Eq. 2, whose
        singularities are the input and output modes). Gravity and inertias do not enter."""
        return (ex.is_paper_fivebar(mechanism)
                and tuple(mechanism.actuated_joints) == ex.PAPER_ACTUATED)

    def paper(self, q) -> np.ndarray:
        """Paper angles [phi, psi, rho, theta] of Pinocchio's q (also (4, K) arrays)."""
        return fb.q_pinocchio_to_paper(np.asarray(q, float), self._names)

    @property
    def legs(self) -> tuple[Leg, ...]:
        return self._legs

    @property
    def task_labels(self) -> tuple[str, ...]:
        return ("x [m]", "y [m]")

    def leg_measures(self, q) -> np.ndarray:
        return np.array(fb.output_mode_measures(self.paper(q)))

    def input_measure(self, q) -> float:
        return float(fb.input_mode_measure(self.paper(q)))

    def crossing_measures(self) -> dict[str, Callable[[np.ndarray], float]]:
        return {"output_A0CP": lambda q: float(self.leg_measures(q)[0]),
                "output_B0DF": lambda q: float(self.leg_measures(q)[1]),
                "input_CFD": self.input_measure}

    def crossing_values(self, Q) -> dict[str, np.ndarray]:
        """:meth:`crossing_measures` at the rows of ``Q`` (K, nv) at once."""
        m_a, m_b, m_in = fb.mode_measures_along(self.paper(np.asarray(Q, float).T))
        return {"output_A0CP": m_a, "output_B0DF": m_b, "input_CFD": m_in}

    def task_coordinates(self, q) -> np.ndarray:
        return fb.end_effector(self.paper(q))

    def inverse_kinematics(self, x, working=None, assembly=None, q_ref=None) -> np.ndarray:
        """Closed-form inverse kinematics at P = x (Sec. II): the solution in the asked output
        mode (s_A, s_B), on the asked input mode if given, else preferring that of ``q_ref``."""
        q_ref = self.default_start() if q_ref is None else np.asarray(q_ref, float)
        ref_paper = self.paper(q_ref)
        sols = fb.inverse_kinematics(np.asarray(x, float), q_ref=ref_paper)
        if not sols:
            raise AssemblyError(f"P = {np.round(x, 6).tolist()} m is out of the five-bar's "
                                "workspace")
        if working is not None:
            want = tuple(int(s) for s in working)
            sols = [s for s in sols if fb.output_mode(s) == want]
            if not sols:
                raise AssemblyError(f"no assembly reaches P = {np.round(x, 6).tolist()} m in output "
                                    f"mode {want}: unreachable goal")
        if assembly is not None:
            sols = [s for s in sols if fb.input_mode(s) == int(assembly)]
            if not sols:
                raise AssemblyError(f"no assembly at P = {np.round(x, 6).tolist()} m in input "
                                    f"mode {int(assembly):+d}")
        same = [s for s in sols if sign_of(fb.input_mode_measure(s))
                == sign_of(fb.input_mode_measure(ref_paper))]
        return fb.q_paper_to_pinocchio((same or sols)[0], self._names)

    def user_configuration(self, values) -> tuple[np.ndarray, dict]:
        """Paper angles -> Pinocchio q, projected onto the closure manifold (nearest point)."""
        q = np.asarray(values, float)
        # min-norm Newton first: converges from far away and says how far q is
        _, rough = fb.project_to_manifold(q, max_iter=200, nearest=False)
        if rough > 0.05:
            raise ProblemError(f"{q.tolist()} is about {rough:.3g} rad from the closure "
                               "manifold: not an assembled configuration")
        q_paper, dist = fb.project_to_manifold(q)
        if dist > 0.05:
            raise ProblemError(f"{q.tolist()} is {dist:.3g} rad from the closure manifold: "
                               "not an assembled configuration")
        return (fb.q_paper_to_pinocchio(q_paper, self._names),
                {"q_paper_given": q.tolist(), "q_paper": q_paper.tolist(),
                 "projection_distance_rad": dist})

    def default_start(self) -> np.ndarray:
        return ex.example_configurations(self.mechanism)["q_I"].q

    def result_arrays(self, q: np.ndarray) -> dict[str, np.ndarray]:
        return {"q_paper": self.paper(np.asarray(q).T).T}

    def examples_statics_report(self) -> dict:
        """q_I and the q_F of Examples 1 and 2: torques, Joule power, energy, modes; W_IF."""
        return ex.fivebar_statics_report(self.mechanism)

    def example(self, k: int):
        cfg = ex.example_configurations(self.mechanism)
        goal = cfg[f"example{k}_q_F"]
        labels = {"example": k, "q_F_paper_given": goal.q_paper_given.tolist(),
                  "q_F_paper": goal.q_paper.tolist(),
                  "q_F_projection_distance_rad": goal.projection_distance_rad}
        return cfg["q_I"].q, goal.q, labels

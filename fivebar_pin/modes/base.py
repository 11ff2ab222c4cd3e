"""The mode-kinematics interface: singularity measures, legs, working and assembly modes.

A closed-chain manipulator with an output (an end-effector frame or a platform) has two kinds
of singularity (Gosselin and Angeles 1990; the paper's Sec. II):

- output, serial or Type 1: with the output held still the actuators can still move; some
  leg is stretched or folded. Per leg, the sign of its serial measure is the leg's
  *working mode*; the product of the leg measures is the output measure (the paper's
  det(dg/dTheta)).
- input, parallel or Type 2: with the actuators locked the output can still move; the
  passive Jacobian J_p = d eta / d q_passive is singular. The sign of its measure is the
  *assembly mode* (the paper's input mode, det(dg/dP)).

Every measure is signed and scale-invariant (a sine-like number in [-1, 1]: scaling all
lengths of the mechanism leaves it unchanged); a sign can only change where it vanishes, so
two configurations with different signs are in different modes.

Implementations: :class:`fivebar_pin.modes.generic.GenericModes` (from the Jacobians, any
mechanism) and :class:`fivebar_pin.modes.fivebar.FiveBarModes` (the paper's closed forms,
checked against the generic one in tests/test_modes.py). :func:`fivebar_pin.modes.mode_kinematics`
picks one. Configurations q are in Pinocchio joint order [rad, m].
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class Leg:
    """A chain from the base to the platform.

    Attributes:
        name: label used in measures and plots (e.g. ``"leg1"``, the five-bar's ``"A0CP"``).
        joints: indices into q of the leg's own joints, base first.
        end: where the leg meets the platform: ``"platform"`` (the tree path carrying the
            output frame) or the name of the loop that closes it.
    """

    name: str
    joints: tuple[int, ...]
    end: str


@dataclass(frozen=True)
class ModeLabels:
    """The modes of one configuration: ``working`` per leg (+1/-1, 0 at the leg's serial
    singularity) and ``assembly`` (+1/-1, 0 at an input singularity)."""

    working: tuple[int, ...]
    assembly: int

    def describe(self, legs: tuple[Leg, ...] = ()) -> str:
        names = [leg.name for leg in legs] or [f"leg{i + 1}" for i in range(len(self.working))]
        w = ", ".join(f"{n} {'+' if s > 0 else '-' if s < 0 else '0'}"
                      for n, s in zip(names, self.working, strict=True))
        a = "+" if self.assembly > 0 else "-" if self.assembly < 0 else "0"
        return f"working modes ({w}), assembly mode {a}"


def sign_of(value: float) -> int:
    """+1, -1, or 0 for an exact zero (a measure exactly at its singularity)."""
    return 1 if value > 0 else -1 if value < 0 else 0


class ModeKinematics(ABC):
    """Modes of one mechanism; see the module docstring for the definitions."""

    #: the mechanism this describes
    mechanism = None
    #: the planner's "auto" guess: "paper" (Case I arcs / Case II line, Sec. III-B) or
    #: "taskspace" (:mod:`fivebar_pin.ocp.guess_taskspace`)
    default_guess = "paper"
    #: a callable () -> dict with the statics of the mechanism's examples, or None
    examples_statics_report = None
    #: why :meth:`assembly_mode` is None ("": it is defined; the generic modes say why not
    #: under redundant actuation)
    no_assembly_reason = ""
    #: the legs' final universal joints, whose two representations are one mode
    #: (:class:`~fivebar_pin.modes.generic.UniversalPair`; none unless the generic modes find them)
    universal_pairs: tuple = ()

    @property
    @abstractmethod
    def legs(self) -> tuple[Leg, ...]:
        """The legs, in a fixed order (empty when the mechanism has no output)."""

    @property
    def has_output(self) -> bool:
        return bool(self.legs)

    @property
    @abstractmethod
    def task_labels(self) -> tuple[str, ...]:
        """Names and units of the task coordinates, e.g. ``("x [m]", "y [m]", "phi [rad]")``;
        empty when the mechanism has no output."""

    @abstractmethod
    def leg_measures(self, q: np.ndarray) -> np.ndarray:
        """(n_legs,) signed, scale-invariant serial (Type 1) measure of each leg."""

    @abstractmethod
    def input_measure(self, q: np.ndarray) -> float:
        """Signed, scale-invariant input (parallel, Type 2) measure; its sign is the assembly
        mode."""

    def output_measure(self, q: np.ndarray) -> float:
        """Output (serial, Type 1) measure: the product of the leg measures (zero iff a leg is
        at its serial singularity); NaN for a mechanism without output."""
        m = self.leg_measures(q)
        return float(np.prod(m)) if m.size else float("nan")

    def working_modes(self, q: np.ndarray) -> tuple[int, ...]:
        return tuple(sign_of(float(m)) for m in self.leg_measures(q))

    def assembly_mode(self, q: np.ndarray) -> int:
        return sign_of(self.input_measure(q))

    def labels(self, q: np.ndarray) -> ModeLabels:
        return ModeLabels(self.working_modes(q), self.assembly_mode(q))

    def crossing_measures(self) -> dict[str, Callable[[np.ndarray], float]]:
        """Named signed measures of q whose sign changes are reported as crossings: one per
        leg (``output_<leg>``: its working mode changes there) and the input one
        (``input_assembly``: the assembly mode changes there)."""
        out: dict[str, Callable[[np.ndarray], float]] = {
            f"output_{leg.name}": (lambda q, i=i: float(self.leg_measures(q)[i]))
            for i, leg in enumerate(self.legs)}
        out["input_assembly"] = self.input_measure
        return out

    def crossing_values(self, Q: np.ndarray) -> dict[str, np.ndarray]:
        """Every :meth:`crossing_measures` measure at the configurations ``Q`` (K, nv):
        name -> (K,). This default evaluates the measures per row (the legs' together, one
        :meth:`leg_measures` call per row); a mechanism with closed-form measures overrides
        it with array arithmetic (the same numbers)."""
        measures = self.crossing_measures()
        leg_of = {f"output_{leg.name}": i for i, leg in enumerate(self.legs)}
        legs = (np.array([self.leg_measures(q) for q in Q], dtype=float).reshape(
            len(Q), len(self.legs)) if any(name in leg_of for name in measures) else None)
        return {name: (legs[:, leg_of[name]] if name in leg_of else
                       np.array([fun(q) for q in Q], dtype=float))
                for name, fun in measures.items()}

    @abstractmethod
    def task_coordinates(self, q: np.ndarray) -> np.ndarray:
        """The output's task coordinates at q (see :attr:`task_labels`)."""

    @abstractmethod
    def inverse_kinematics(self, x, working: tuple[int, ...] | None = None,
                           assembly: int | None = None, q_ref: np.ndarray | None = None,
                           ) -> np.ndarray:
        """An assembled q with task coordinates ``x``, each leg in the asked working mode
        (None: any) and the asked assembly mode (None: any), nearest ``q_ref``.

        Raises:
            AssemblyError: no such configuration (the reason says which leg fails).
        """

    def newton_leg(self, k: int, q: np.ndarray, x, tol: float = 1e-13,
                   max_iter: int = 60) -> np.ndarray | None:
        """``q`` with leg k's joints moved by Newton from ``q`` (every other joint held, so
        the leg keeps its branch) until the leg's end reaches its target: the task
        coordinates ``x`` for the first leg, the platform's loop point for the others; None
        if Newton does not converge to ``tol`` [m, rad] in ``max_iter`` steps. Default: the
        generic modes' (from Pinocchio's Jacobians) on the same leg (:meth:`_generic_leg`)."""
        generic, j = self._generic_leg(k)
        return generic.newton_leg(j, q, x, tol, max_iter)

    def leg_singular_configuration(self, x, leg: int, q_ref: np.ndarray) -> np.ndarray | None:
        """A configuration with task coordinates x where ``leg`` is at its serial singularity
        (stretched or folded), None if there is none near. Default: the generic modes' on the
        same leg (:meth:`_generic_leg`; a leg's serial singularity does not depend on how its
        measure is written)."""
        generic, j = self._generic_leg(leg)
        return generic.leg_singular_configuration(x, j, q_ref)

    def _generic_leg(self, k: int):
        """(the generic mode kinematics of this mechanism and output frame, the index of leg
        k's joints among its legs), built once; AssemblyError if it has no such leg."""
        from ..errors import AssemblyError
        from .generic import GenericModes

        generic = self.__dict__.get("_generic_modes")
        if generic is None:
            generic = GenericModes(self.mechanism, getattr(self, "end_effector", None))
            self.__dict__["_generic_modes"] = generic
        want = set(self.legs[k].joints)
        for j, leg in enumerate(generic.legs):
            if set(leg.joints) == want:
                return generic, j
        raise AssemblyError(f"{self.legs[k].name}: no leg of the generic mode kinematics has "
                            f"its joints ({generic.no_legs_reason or 'the legs differ'})")

    # ------------------------------------------------------------------ coordinates
    def user_configuration(self, values) -> tuple[np.ndarray, dict]:
        """A configuration given by a user (``--from`` / ``--to``) -> (q Pinocchio order,
        provenance labels). Default: Pinocchio order, projected onto the closure manifold."""
        from ..assembly import project_configuration
        from ..dynamics import SymbolicDynamics

        q = np.asarray(values, float)
        q_proj, dist = project_configuration(SymbolicDynamics(self.mechanism), q)
        return q_proj, {"q_given": q.tolist(), "projection_distance": dist}

    def default_start(self) -> np.ndarray:
        """The start when none is given: the reference configuration."""
        return self.mechanism.reference_configuration()

    def result_arrays(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Extra arrays to save with a result, from its (K, nv) knot configurations."""
        return {}

    def example(self, k: int):
        """The paper's example k as (q_start, q_goal, labels); ProblemError if none."""
        from ..errors import ProblemError

        raise ProblemError(f"--example needs the paper's five-bar (models/fivebar.urdf); "
                           f"{self.mechanism.name} has no examples")

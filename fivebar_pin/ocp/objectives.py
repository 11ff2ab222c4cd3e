"""Objectives, registered by name: Joule heat (the paper), smoothness (Bordalba), minimum time,
and weighted sums of them.

Each term is written for ONE mesh element (and, for smoothness, for the pair of samples that
straddles a knot), as the NLP assembly wants it; tau_kj are the collocation torques [N m],
h = T / N the element length [s], w_j the quadrature weights, tau_j the nodes in (0, 1].

===========  ===========================================================================  =====
``joule``    paper Eq. (14): (R/Kt^2) sum_k h sum_j w_j |tau_kj|^2                        [J]
``smooth``   Bordalba's sum_k 1/2 |U_{k+1} - U_k|^2 h over the torque samples in time     [N^2
             order. His U_k are first-order-hold knot values (spacing h); ours are the    m^2 s]
             collocation torques, spaced h delta_i (delta_i = tau_{j+1} - tau_j inside
             an element, 1 - tau_Nc + tau_1 across a knot), each difference weighted
             h / delta_i: his sum for uniform samples, ~ (h^2/2) int |dtau/dt|^2 dt
``time``     T: the horizon becomes a decision variable within ``problem.horizon_range``  [s]
             (each element h = T / N: the mesh scales with it)
===========  ===========================================================================  =====

A weighted sum is written ``"joule+0.1*time"`` (:func:`parse_objective`); the weights
multiply the terms as they are (no normalisation), so choose them in the units above.
"""

from __future__ import annotations

import re
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import casadi as ca
import numpy as np

from ..errors import ProblemError


class ObjectiveTerm(ABC):
    """One registered objective term."""

    name: ClassVar[str]
    unit: ClassVar[str]
    summary: ClassVar[str]
    free_time: ClassVar[bool] = False  # makes T a decision variable

    @abstractmethod
    def element(self, taus: list, h, colloc, coefficient: float):
        """Cost of one element from its collocation torques ``taus`` (Nc SX vectors)."""

    def across_knot(self, tau_before, tau_after, h, colloc):
        """Cost of the two samples on either side of a knot (None: no such term)."""
        return None

    @abstractmethod
    def value(self, tau_points: np.ndarray, h: float, colloc, coefficient: float) -> float:
        """The term's value from collocation torques (N, Nc, m) [N m], numerically."""

    def torque_hessian(self, h: float, colloc, coefficient: float) -> float:
        """Mean diagonal of the term's Hessian with respect to one torque sample (for
        IPOPT's objective scaling, :func:`fivebar_pin.ocp.solve.objective_scale`)."""
        return 0.0


class Joule(ObjectiveTerm):
    name, unit = "joule", "J"
    summary = "Joule heat (R/Kt^2) int |tau|^2 dt, paper Eq. (14)"

    def element(self, taus, h, colloc, coefficient):
        return coefficient * h * sum(colloc.w[j] * ca.sumsqr(taus[j]) for j in range(len(taus)))

    def value(self, tau_points, h, colloc, coefficient):
        return float(coefficient * h * np.einsum("j,kjm->", colloc.w, np.square(tau_points)))

    def torque_hessian(self, h, colloc, coefficient):
        return 2.0 * coefficient * h * float(np.mean(colloc.w))


class Smooth(ObjectiveTerm):
    name, unit = "smooth", "N^2 m^2 s"
    summary = "Bordalba's sum 1/2 |U_i+1 - U_i|^2 h over the torque samples"

    # Bordalba's samples are uniform (first-order hold at the knots, spacing h); ours are the
    # collocation torques, spaced d_i = h delta_i. Each difference is weighted h / delta_i, so
    # uniform samples (delta = 1) give his sum exactly, and in general the sum approximates
    # (h^2 / 2) int |d tau/dt|^2 dt. (Weighting by the spacing itself, h delta_i, would make
    # jumps cheapest where the Radau nodes crowd.)
    @staticmethod
    def _gaps(colloc) -> np.ndarray:
        t = np.asarray(colloc.tau)
        return np.r_[np.diff(t), 1.0 - t[-1] + t[0]]  # inside the element, then across a knot

    def element(self, taus, h, colloc, coefficient):
        gaps = self._gaps(colloc)
        return sum(0.5 * h / gaps[j] * ca.sumsqr(taus[j + 1] - taus[j])
                   for j in range(len(taus) - 1)) if len(taus) > 1 else ca.SX(0)

    def across_knot(self, tau_before, tau_after, h, colloc):
        return 0.5 * h / self._gaps(colloc)[-1] * ca.sumsqr(tau_after - tau_before)

    def value(self, tau_points, h, colloc, coefficient):
        N, Nc, m = tau_points.shape
        weights = np.tile(self._gaps(colloc), N)[:-1]  # the last sample has no successor
        u = tau_points.reshape(N * Nc, m)
        return float(0.5 * h * np.sum(np.sum(np.diff(u, axis=0) ** 2, axis=1) / weights))

    def torque_hessian(self, h, colloc, coefficient):
        gaps = self._gaps(colloc)  # per sample: h / delta_before + h / delta_after
        return float(2.0 * h * np.sum(1.0 / gaps) / len(gaps))


class Time(ObjectiveTerm):
    name, unit = "time", "s"
    summary = "minimum time: T free within the horizon bounds"
    free_time = True

    def element(self, taus, h, colloc, coefficient):
        return h

    def value(self, tau_points, h, colloc, coefficient):
        return float(h * tau_points.shape[0])


OBJECTIVES: dict[str, type[ObjectiveTerm]] = {cls.name: cls for cls in (Joule, Smooth, Time)}


def objective_names() -> tuple[str, ...]:
    """The registered term names (the CLI's choices; weighted sums combine them)."""
    return tuple(OBJECTIVES)


@dataclass(frozen=True)
class Objective:
    """A weighted sum of registered terms: ``terms = (("joule", 1.0), ("time", 0.1))``."""

    terms: tuple[tuple[str, float], ...] = (("joule", 1.0),)

    def __post_init__(self):
        terms = tuple((str(n), float(w)) for n, w in self.terms)
        if not terms:
            raise ProblemError("an objective needs at least one term")
        for name, weight in terms:
            if name not in OBJECTIVES:
                raise ProblemError(f"unknown objective term {name!r}: one of "
                                   f"{', '.join(OBJECTIVES)}")
            if not (np.isfinite(weight) and weight > 0):
                raise ProblemError(f"objective weight of {name} must be a positive number, "
                                   f"got {weight}")
        if len({n for n, _ in terms}) != len(terms):
            raise ProblemError(f"objective names a term twice: {terms}")
        object.__setattr__(self, "terms", terms)

    @property
    def free_time(self) -> bool:
        return any(OBJECTIVES[n].free_time for n, _ in self.terms)

    @property
    def is_joule(self) -> bool:
        """The paper's objective alone (weight 1)."""
        return self.terms == (("joule", 1.0),)

    def instances(self) -> list[tuple[ObjectiveTerm, float]]:
        return [(OBJECTIVES[n](), w) for n, w in self.terms]

    def __str__(self) -> str:
        """The text :func:`parse_objective` reads back to this objective exactly
        (``parse_objective(str(obj)) == obj``): each weight in its shortest form that
        round-trips ("0.1", "2", "0.1234567", "1e-12"), weight 1 left out."""
        return "+".join(n if w == 1.0 else f"{_weight_text(w)}*{n}" for n, w in self.terms)


def _weight_text(weight: float) -> str:
    """``weight`` as text that reads back as the same float: %g where that is exact (2, 0.1),
    else the shortest round-trip repr (0.1234567, 1.0000001); an exponent without its "+"
    (1e20, not 1e+20), since "+" separates the terms of an objective."""
    text = f"{weight:g}"
    if float(text) != weight:
        text = repr(weight)
    return text.replace("e+", "e")


JOULE = Objective()


def parse_objective(text: str | Objective) -> Objective:
    """``"joule"``, ``"smooth"``, ``"time"`` or a weighted sum ``"joule+0.1*time"``."""
    if isinstance(text, Objective):
        return text
    terms = []
    for part in str(text).replace(" ", "").split("+"):
        m = re.fullmatch(r"(?:([0-9.eE+-]+)\*)?([a-z_]+)", part)
        if not m:
            raise ProblemError(f"objective {text!r}: cannot read {part!r} (write e.g. "
                               f"joule+0.1*time)")
        try:
            weight = float(m.group(1)) if m.group(1) else 1.0
        except ValueError:
            raise ProblemError(f"objective {text!r}: bad weight in {part!r}") from None
        terms.append((m.group(2), weight))
    return Objective(tuple(terms))

"""Mode kinematics behind one interface (:class:`~.base.ModeKinematics`).

:func:`mode_kinematics` returns the registered closed-form implementation that applies to a
mechanism (the paper's five-bar: :class:`~.fivebar.FiveBarModes`), else the generic one
computed from the Jacobians (:class:`~.generic.GenericModes`). A new closed form is one file
with an ``applies(mechanism)`` test plus one line in :data:`CLOSED_FORMS`.

``applies`` must test the mechanism's geometry, not its names: the closed forms of
:mod:`fivebar_pin.fivebar` take no geometry (Table I), so FiveBarModes applies only when
:func:`fivebar_pin.examples.is_paper_fivebar` finds Table I's joint placements, loop and
output point in the Pinocchio model (models/fivebar_wide.urdf has the same joint names and
other lengths: GenericModes).
"""

from __future__ import annotations

import importlib

from .base import Leg, ModeKinematics, ModeLabels, sign_of
from .generic import GenericModes, default_output_frame, hadamard_ratio

__all__ = ["CLOSED_FORMS", "GenericModes", "Leg", "ModeKinematics", "ModeLabels",
           "default_output_frame", "hadamard_ratio", "mode_kinematics", "sign_of"]

#: (module, class) of the closed-form implementations, tried in order
CLOSED_FORMS = ((".fivebar", "FiveBarModes"),)


def mode_kinematics(mechanism, end_effector: str | None = None,
                    generic: bool = False) -> ModeKinematics:
    """The mode kinematics of ``mechanism``: a closed form that applies, else generic.

    Args:
        mechanism: the closed chain.
        end_effector: output frame (default: the implementation's choice). A closed form
            applies only to its own output frame (``output_frame``; the five-bar's P,
            ``link_payload``): another frame gets the generic implementation.
        generic: always the generic implementation (to compare against a closed form).
    """
    if not generic:
        for module, name in CLOSED_FORMS:
            cls = getattr(importlib.import_module(module, __name__), name)
            if cls.applies(mechanism) and end_effector in (None, cls.output_frame):
                return cls(mechanism, end_effector)
    return GenericModes(mechanism, end_effector)

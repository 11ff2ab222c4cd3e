"""Compatibility module: the URDF+ reader lives in :mod:`fivebar_pin.formats`.

``from fivebar_pin.urdfplus import read_urdfplus, UrdfPlus, ...`` keeps working.
"""

from __future__ import annotations

from .formats.specs import (CouplingSpec, IgnoredElement, InertiaIssue, JointSpec,
                            LoopConstraintSpec, LoopSpec, LoopType, UrdfPlus)
from .formats.urdfplus import SUPPORTED_JOINT_TYPES, read_urdfplus

__all__ = ["SUPPORTED_JOINT_TYPES", "CouplingSpec", "IgnoredElement", "InertiaIssue", "JointSpec",
           "LoopConstraintSpec", "LoopSpec", "LoopType", "UrdfPlus", "read_urdfplus"]

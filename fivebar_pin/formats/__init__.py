"""Model file readers, one module per format, registered by name in :data:`READERS`.

- :mod:`.urdfplus`: URDF+ (the tree, ``<loop>``, ``<loop_constraint>``, ``<coupling>``,
  ``independent``), with physical checks of every ``<inertial>``;
- :mod:`.drake`: Drake's ``<drake:ball_constraint>`` inside a URDF (read by the URDF+ reader).

Every reader returns a :class:`~.specs.UrdfPlus` record and raises
:class:`~fivebar_pin.errors.ModelError` naming the file, line, element and value.
"""

from __future__ import annotations

from .specs import (CouplingSpec, IgnoredElement, InertiaIssue, JointSpec, LoopConstraintSpec,
                    LoopSpec, LoopType, UrdfPlus)
from .urdfplus import SUPPORTED_JOINT_TYPES, read_urdfplus

READERS = {"urdf": read_urdfplus}  # file suffix -> reader

__all__ = ["READERS", "SUPPORTED_JOINT_TYPES", "CouplingSpec", "IgnoredElement", "InertiaIssue",
           "JointSpec", "LoopConstraintSpec", "LoopSpec", "LoopType", "UrdfPlus",
           "read_urdfplus"]

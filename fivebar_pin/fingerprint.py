"""A mechanism's identity: one SHA-256 over everything that changes its dynamics.

A saved result records the fingerprint of the mechanism it was computed for, and loading it
for another mechanism is refused even when the joint names agree (two files with the same
joint names but other link lengths, masses, closures, actuators or gravity would give a
trajectory that is off the other's loop or wrong in its torques).

What is hashed, in Pinocchio's model order: for each joint its type (short name), parent,
placement in the parent joint's frame (4x4 homogeneous, [m]), position and velocity limits,
and the spatial inertia of its body (mass [kg], centre of mass [m], rotational inertia
[kg m^2]); every closure (its kind and every field of its record: joints, placements,
directions, ratios, ...); the actuated joints in order; gravity [m/s^2]. Floats enter as
their IEEE-754 bytes, so the same file always gives the same fingerprint; names of links
and frames do not enter (renaming a link does not change the mechanism).
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pinocchio as pin


def _feed(h, value) -> None:
    """Hash ``value`` with a type tag, recursively for records and sequences."""
    if isinstance(value, pin.SE3):
        h.update(b"SE3")
        h.update(np.ascontiguousarray(value.homogeneous, dtype=np.float64).tobytes())
    elif isinstance(value, np.ndarray):
        arr = np.ascontiguousarray(value, dtype=np.float64)
        h.update(f"nd{arr.shape}".encode())
        h.update(arr.tobytes())
    elif isinstance(value, (bool, np.bool_)):
        h.update(b"b1" if value else b"b0")
    elif isinstance(value, (int, np.integer)):
        h.update(f"i{int(value)}".encode())
    elif isinstance(value, (float, np.floating)):
        h.update(b"f")
        h.update(np.float64(value).tobytes())
    elif isinstance(value, str):
        h.update(f"s{len(value)}:".encode() + value.encode())
    elif value is None:
        h.update(b"none")
    elif dataclasses.is_dataclass(value):
        h.update(f"rec:{type(value).__name__}".encode())
        for f in dataclasses.fields(value):
            if f.name == "name":  # a closure's label, like a link name, is not geometry
                continue
            h.update(f.name.encode())
            _feed(h, getattr(value, f.name))
    elif isinstance(value, (list, tuple)):
        h.update(f"seq{len(value)}".encode())
        for item in value:
            _feed(h, item)
    elif isinstance(value, dict):
        h.update(f"map{len(value)}".encode())
        for key in sorted(value):
            _feed(h, str(key))
            _feed(h, value[key])
    else:
        raise TypeError(f"fingerprint: cannot hash a {type(value).__name__}")


def mechanism_fingerprint(mechanism, gravity=None) -> str:
    """Hex SHA-256 of the mechanism's tree, inertias, closures, actuators and gravity
    (``gravity`` [m/s^2]: hash that vector instead of the mechanism's, to tell whether two
    mechanisms differ by their gravity alone)."""
    model = mechanism.model
    h = hashlib.sha256(b"fivebar_pin mechanism v1")
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        inertia = model.inertias[jid]
        _feed(h, [joint.shortname(), int(model.parents[jid]), model.jointPlacements[jid],
                  float(inertia.mass), np.array(inertia.lever), np.array(inertia.inertia)])
        if joint.shortname() in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
            _feed(h, np.asarray(joint.extract().axis, float))
        iq, nq = joint.idx_q, joint.nq
        iv, nv = joint.idx_v, joint.nv
        _feed(h, [model.lowerPositionLimit[iq:iq + nq], model.upperPositionLimit[iq:iq + nq],
                  model.velocityLimit[iv:iv + nv], model.effortLimit[iv:iv + nv]])
    for attr in ("loops", "couplings", "closures"):  # every kind of closure the mechanism has
        _feed(h, [attr, list(getattr(mechanism, attr, ()) or ())])
    _feed(h, ["actuated", list(mechanism.actuated_joints)])
    _feed(h, ["gravity", np.asarray(mechanism.gravity if gravity is None else gravity, float)])
    extras = getattr(mechanism, "fingerprint_extras", None)
    extras = extras() if callable(extras) else None
    if extras:  # gears, springs, damping, armature: hashed only where present
        _feed(h, ["extras", extras])
    return h.hexdigest()

"""Physical checks of a URDF ``<inertial>``: what Pinocchio would accept silently.

A link without ``<inertial>`` is massless, as URDF allows. With one: the mass [kg] must be
finite and > 0, the six inertia entries [kg m^2] (about the centre of mass, in the
``<inertial><origin>`` frame) finite, and the tensor positive semi-definite. The principal
moments I1 <= I2 <= I3 of a rigid body obey the triangle inequality I1 + I2 >= I3; a
violation is returned as an :class:`InertiaIssue` for the caller to refuse or report
(published URDF+ models violate it: idealised planar links with only izz, the Mini Cheetah's
abduction and thigh links).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from ..errors import ModelError
from ._xml import XmlDocument, origin_of, parse_float, single_child
from .specs import InertiaIssue

RELATIVE_TOLERANCE = 1e-9  # of the largest principal moment, for PSD and the triangle test
_ENTRIES = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def _tolerance(moments: np.ndarray) -> float:
    """RELATIVE_TOLERANCE of the largest principal moment [kg m^2]."""
    return RELATIVE_TOLERANCE * max(float(np.abs(moments).max()), np.finfo(float).tiny)


def violates_triangle(moments: np.ndarray) -> bool:
    """Whether ascending principal moments I1 <= I2 <= I3 [kg m^2] break I1 + I2 >= I3
    beyond :data:`RELATIVE_TOLERANCE` (no rigid body has such an inertia)."""
    return bool(moments[0] + moments[1] < moments[2] - _tolerance(moments))


def _inertia_matrix(inertia: ET.Element, where: str) -> np.ndarray:
    missing = [k for k in _ENTRIES if k not in inertia.attrib]
    if missing:
        raise ModelError(f"{where} <inertia>: missing {', '.join(missing)}")
    ixx, ixy, ixz, iyy, iyz, izz = (parse_float(inertia.get(k), where + " <inertia>", k)
                                    for k in _ENTRIES)
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def _mass(inertial: ET.Element, where: str) -> float:
    mass = single_child(inertial, "mass", where)
    if mass is None:
        raise ModelError(f"{where}: <inertial> has no <mass value=\"...\"/>")
    text = mass.get("value")
    try:
        value = float(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ModelError(f"{where}: <mass value={text!r}> is not a number") from None
    if not np.isfinite(value) or value <= 0.0:
        raise ModelError(f"{where}: <mass value={text!r}>: the mass must be finite and > 0 kg "
                         "(a massless link has no <inertial>)")
    return parse_float(text, where + " <mass>", "value")


def check_inertial(doc: XmlDocument, link: ET.Element) -> InertiaIssue | None:
    """Validate one ``<link>``'s ``<inertial>``.

    Returns:
        An InertiaIssue if the principal moments violate the triangle inequality (beyond
        RELATIVE_TOLERANCE), else None.

    Raises:
        ModelError: naming the file, line, link and value: two ``<inertial>``, no mass, a mass
            that is not finite and > 0, a missing or non-finite inertia entry, a tensor that is
            not positive semi-definite.
    """
    name = link.get("name", "")
    where = doc.where(link, name)
    inertial = single_child(link, "inertial", where)
    if inertial is None:
        return None
    origin_of(single_child(inertial, "origin", where + " <inertial>"), where + " <inertial>")
    _mass(inertial, where)
    inertia = single_child(inertial, "inertia", where)
    if inertia is None:
        raise ModelError(f"{where}: <inertial> has no <inertia .../>")
    moments = np.linalg.eigvalsh(_inertia_matrix(inertia, where))
    if moments[0] < -_tolerance(moments):
        raise ModelError(f"{where}: the inertia tensor is not positive semi-definite "
                         f"(principal moments {np.array2string(moments, precision=6)} kg m^2)")
    if violates_triangle(moments):
        return InertiaIssue(name, tuple(float(m) for m in moments), doc.line(link))
    return None

"""What an MJCF file may say, element by element, and which of it this reader can honour.

MuJoCo's own parser refuses an attribute its schema does not list (``unrecognized attribute``),
so a misspelt attribute (``dampin="0.05"``) is an error there; here too. The attribute lists
below are MuJoCo 3's schema for the elements that shape the multibody model (bodies, joints,
inertials, geoms and sites, equalities, motors, keyframes, compiler and option, and their
``<default>`` forms); elements that cannot change the dynamics (``<visual>``, ``<asset>``
children, sensors, contact pairs) are not checked attribute by attribute. Inside
``<default>`` only the elements MuJoCo allows there (:data:`DEFAULT_CHILDREN`), each once
per class, are accepted: a misspelt ``<jiont damping="5"/>`` would otherwise set nothing.
More than one orientation (``quat``, ``axisangle``, ``xyaxes``, ``zaxis``, ``euler``) on one
element is refused, as MuJoCo refuses it.

Three more checks, because Pinocchio's MJCF parser would accept the value silently:

* every numeric attribute Pinocchio or this reader uses has the right count of finite
  numbers (``pos="0.2,0 0"`` made Pinocchio fill the missing entry with uninitialised memory);
* physical values: masses, densities and principal inertias >= 0 (Pinocchio zeroes a
  negative mass), a full inertia positive semi-definite, directions and quaternions nonzero;
* settings that change the physics and are not modelled (a total-mass rescale, gravity
  compensation, mocap bodies, disabled springs, limits or equalities, fluid forces,
  actuator-level damping, armature or delay) are refused, naming the file, the line, the
  element and the value. (``<compiler eulerseq>`` of any case and ``inertiagrouprange`` are
  honoured by :mod:`.mjcf`.)
"""

from __future__ import annotations

import difflib
import xml.etree.ElementTree as ET

import numpy as np

from ..errors import ModelError
from ._xml import MAGNITUDE_BOUND, XmlDocument, parse_float

_FRAME = ("pos", "quat", "axisangle", "xyaxes", "zaxis", "euler")
_JOINT = ("type", "group", "pos", "axis", "springdamper", "limited", "actuatorfrclimited",
          "solreflimit", "solimplimit", "solreffriction", "solimpfriction", "stiffness",
          "range", "actuatorfrcrange", "actuatorgravcomp", "margin", "ref", "springref",
          "armature", "damping", "frictionloss", "user")
_GEOM = ("type", "contype", "conaffinity", "condim", "group", "priority", "size", "material",
         "friction", "mass", "density", "shellinertia", "solmix", "solref", "solimp", "margin",
         "gap", "surfacevel", "fromto", "hfield", "mesh", "fitscale", "rgba", "fluidshape",
         "fluidcoef", "user") + _FRAME
_SITE = ("type", "group", "material", "size", "fromto", "rgba", "user") + _FRAME
_CAMERA = ("projection", "fovy", "ipd", "resolution", "output", "mode", "target", "focal",
           "focalpixel", "principal", "principalpixel", "sensorsize", "user") + _FRAME
_LIGHT = ("directional", "type", "castshadow", "active", "pos", "dir", "bulbradius",
          "intensity", "range", "attenuation", "cutoff", "exponent", "ambient", "diffuse",
          "specular", "mode", "target", "texture")
_ACTUATOR = ("group", "nsample", "interp", "delay", "ctrllimited", "forcelimited", "ctrlrange",
             "forcerange", "lengthrange", "gear", "damping", "armature", "cranklength", "user",
             "joint", "jointinparent", "tendon", "slidersite", "cranksite", "site", "refsite")

#: tag -> the attributes MuJoCo's schema allows (under ``<worldbody>``, ``<equality>``,
#: ``<actuator>``, ``<keyframe>`` and at the top); ``<default>`` children below.
ATTRIBUTES: dict[str, tuple[str, ...]] = {
    "mujoco": ("model",),
    "compiler": ("autolimits", "boundmass", "boundinertia", "settotalmass", "balanceinertia",
                 "strippath", "coordinate", "angle", "fitaabb", "eulerseq", "meshdir",
                 "texturedir", "discardvisual", "usethread", "fusestatic", "inertiafromgeom",
                 "inertiagrouprange", "saveinertial", "assetdir", "alignfree", "conflict"),
    "option": ("timestep", "impratio", "tolerance", "ls_tolerance", "noslip_tolerance",
               "ccd_tolerance", "sleep_tolerance", "gravity", "wind", "magnetic", "density",
               "viscosity", "o_margin", "o_solref", "o_solimp", "o_friction", "integrator",
               "cone", "jacobian", "solver", "iterations", "ls_iterations",
               "noslip_iterations", "ccd_iterations", "sdf_iterations", "sdf_initpoints",
               "actuatorgroupdisable", "apirate", "collision", "mpr_tolerance",
               "mpr_iterations"),
    "flag": ("constraint", "equality", "frictionloss", "limit", "contact", "spring", "damper",
             "gravity", "clampctrl", "warmstart", "filterparent", "actuation", "refsafe",
             "sensor", "midphase", "eulerdamp", "autoreset", "nativeccd", "island",
             "override", "energy", "fwdinv", "invdiscrete", "multiccd", "sleep", "diagexact"),
    "body": ("name", "childclass", "mocap", "gravcomp", "sleep", "simple", "user") + _FRAME,
    "inertial": ("mass", "diaginertia", "fullinertia") + _FRAME,
    "joint": ("name", "class") + _JOINT,
    "freejoint": ("name", "group", "align"),
    "geom": ("name", "class") + _GEOM,
    "site": ("name", "class") + _SITE,
    "camera": ("name", "class") + _CAMERA,
    "light": ("name", "class") + _LIGHT,
    "connect": ("name", "class", "body1", "body2", "anchor", "site1", "site2", "active",
                "solref", "solimp"),
    "weld": ("name", "class", "body1", "body2", "relpose", "anchor", "site1", "site2",
             "active", "solref", "solimp", "torquescale"),
    "motor": ("name", "class") + _ACTUATOR,
    "key": ("name", "time", "qpos", "qvel", "act", "ctrl", "mpos", "mquat"),
}
DEFAULT_ATTRIBUTES: dict[str, tuple[str, ...]] = {
    "joint": _JOINT, "geom": _GEOM, "site": _SITE, "camera": _CAMERA, "light": _LIGHT,
    "equality": ("active", "solref", "solimp"),
    "motor": _ACTUATOR[:12],
    "general": _ACTUATOR[:12] + ("actlimited", "actrange", "actdim", "dyntype", "gaintype",
                                 "biastype", "dynprm", "gainprm", "biasprm", "actearly"),
    "default": ("class",),
}
#: the elements MuJoCo's schema allows inside ``<default>``, each at most once per class;
#: those without an attribute list above are not checked attribute by attribute (meshes,
#: materials and contact pairs do not shape the multibody model; tendons and the other
#: actuators are refused where they are used)
DEFAULT_CHILDREN = ("mesh", "material", "joint", "geom", "site", "camera", "light", "pair",
                    "equality", "tendon", "general", "motor", "position", "velocity",
                    "intvelocity", "orientation", "pid", "damper", "cylinder", "muscle",
                    "adhesion", "dcmotor", "default")
_ORIENTATIONS = ("quat", "axisangle", "xyaxes", "zaxis", "euler")

#: attribute -> allowed counts of numbers, where Pinocchio or this reader reads them
_COUNTS = {"pos": (3,), "quat": (4,), "axisangle": (4,), "xyaxes": (6,), "zaxis": (3,),
           "euler": (3,), "axis": (3,), "mass": (1,), "diaginertia": (3,),
           "fullinertia": (6,), "size": (1, 2, 3), "fromto": (6,), "density": (1,),
           "range": (2,), "ref": (1,), "springref": (1,), "stiffness": (1,),
           "damping": (1,), "armature": (1,), "frictionloss": (1,), "gear": (1, 2, 3, 4, 5, 6),
           "ctrlrange": (2,), "forcerange": (2,), "actuatorfrcrange": (2,), "anchor": (3,),
           "relpose": (7,), "gravity": (3,), "gravcomp": (1,), "delay": (1,),
           "settotalmass": (1,), "boundmass": (1,), "boundinertia": (1,),
           "inertiagrouprange": (2,), "viscosity": (1,), "wind": (3,)}
_NONNEGATIVE = ("mass", "density", "diaginertia", "damping", "armature", "frictionloss",
                "stiffness")
_DIRECTIONS = ("quat", "axisangle", "zaxis", "axis")
_NUMERIC_TAGS = ("body", "inertial", "joint", "geom", "site", "connect", "weld", "motor",
                 "option", "compiler")
_NUMERIC_DEFAULTS = ("joint", "geom", "site", "motor", "general")


def _numbers(doc: XmlDocument, elem: ET.Element, key: str) -> np.ndarray:
    text = elem.get(key, "")
    parts = text.split()
    counts = _COUNTS[key]
    where = doc.where(elem)
    if counts == (1,):
        return np.array([parse_float(text, where, key)])
    want = " or ".join(str(c) for c in counts)
    if len(parts) not in counts:
        raise ModelError(f"{where}: {key}={text!r} is not {want} numbers")
    try:
        return np.array([parse_float(p, where, key) for p in parts])
    except ModelError:
        raise ModelError(f"{where}: {key}={text!r} is not {want} finite numbers of magnitude "
                         f"<= {MAGNITUDE_BOUND:g}") from None


def _check_values(doc: XmlDocument, elem: ET.Element) -> None:
    """Counts, finiteness and physical signs of the numeric attributes of one element."""
    where = doc.where(elem)
    for key in elem.attrib:
        if key not in _COUNTS:
            continue
        values = _numbers(doc, elem, key)
        if key in _NONNEGATIVE and np.any(values < 0):
            raise ModelError(f"{where}: {key}={elem.get(key)!r} must be >= 0")
        if key in _DIRECTIONS and not np.linalg.norm(values[:3] if key == "axisangle"
                                                      else values) > 0:
            raise ModelError(f"{where}: {key}={elem.get(key)!r} is not a direction")
        if key == "xyaxes" and not np.linalg.norm(np.cross(values[:3], values[3:])) > 0:
            raise ModelError(f"{where}: xyaxes={elem.get(key)!r}: the two axes are parallel")
        if key == "fullinertia":
            ixx, iyy, izz, ixy, ixz, iyz = values
            moments = np.linalg.eigvalsh(np.array([[ixx, ixy, ixz], [ixy, iyy, iyz],
                                                   [ixz, iyz, izz]]))
            if moments[0] < -1e-9 * max(abs(moments).max(), np.finfo(float).tiny):
                raise ModelError(f"{where}: fullinertia={elem.get(key)!r} is not positive "
                                 "semi-definite (principal moments "
                                 f"{np.array2string(moments, precision=6)} kg m^2)")


def _check_attributes(doc: XmlDocument, elem: ET.Element, allowed: tuple[str, ...],
                      context: str) -> None:
    unknown = [k for k in elem.attrib if k not in allowed]
    if unknown:
        raise ModelError(f"{doc.where(elem)}: {unknown[0]}={elem.get(unknown[0])!r} is not an "
                         f"attribute of <{elem.tag}>{context} in MJCF (MuJoCo refuses it too; "
                         f"allowed: {', '.join(allowed)})")


def _refuse_value(doc: XmlDocument, elem: ET.Element, key: str, why: str) -> None:
    raise ModelError(f"{doc.where(elem)}: {key}={elem.get(key)!r}: {why}")


def _not_zero(doc, elem, key, why):
    if elem.get(key) is not None and np.any(_numbers(doc, elem, key) != 0):
        _refuse_value(doc, elem, key, why)


def _not_modelled(doc: XmlDocument, elem: ET.Element) -> None:
    """Refuse settings of ``elem`` that change the physics and are not modelled."""
    tag = elem.tag
    if tag == "compiler":
        if elem.get("settotalmass") is not None and _numbers(doc, elem, "settotalmass")[0] > 0:
            _refuse_value(doc, elem, "settotalmass", "rescaling the masses is not modelled: "
                          "give the bodies their final masses")
        for key in ("boundmass", "boundinertia"):
            _not_zero(doc, elem, key, "a lower bound on masses or inertias is not modelled")
        if elem.get("balanceinertia", "false") != "false":
            _refuse_value(doc, elem, "balanceinertia", "rebalancing inertias is not modelled")
        if elem.get("coordinate", "local") != "local":
            _refuse_value(doc, elem, "coordinate", "only local coordinates are read")
        if elem.get("alignfree", "false") != "false":
            _refuse_value(doc, elem, "alignfree", "aligning free bodies is not modelled")
        seq = elem.get("eulerseq")
        if seq is not None and (len(seq) != 3 or any(c not in "xyzXYZ" for c in seq)):
            _refuse_value(doc, elem, "eulerseq", "expected three axes, each x, y or z "
                          "(lower case: rotating axes) or X, Y or Z (upper case: fixed axes)")
        if elem.get("inertiagrouprange") is not None and \
                not np.all(np.mod(_numbers(doc, elem, "inertiagrouprange"), 1) == 0):
            _refuse_value(doc, elem, "inertiagrouprange", "expected two integers")
    elif tag == "option":
        for key in ("density", "viscosity"):
            _not_zero(doc, elem, key, "fluid forces are not modelled")
        if elem.get("wind") is not None and np.any(_numbers(doc, elem, "wind") != 0):
            _refuse_value(doc, elem, "wind", "fluid forces are not modelled")
    elif tag == "flag":
        for key in ("constraint", "equality", "limit", "spring", "damper", "actuation",
                    "clampctrl"):
            if elem.get(key, "enable") != "enable":
                _refuse_value(doc, elem, key, "a disabled part of the physics is not "
                              "modelled (the closures, limits, springs, dampers and "
                              "actuator bounds are always on here)")
    elif tag == "body":
        _not_zero(doc, elem, "gravcomp", "gravity compensation is not modelled")
        if elem.get("mocap", "false") != "false":
            _refuse_value(doc, elem, "mocap", "a mocap body is not modelled")
    elif tag in ("joint", "motor", "general"):
        if elem.get("actuatorgravcomp", "false") != "false":
            _refuse_value(doc, elem, "actuatorgravcomp", "gravity compensation is not "
                          "modelled")
        if tag != "joint":
            for key in ("damping", "armature", "delay"):
                _not_zero(doc, elem, key, "actuator-level damping, armature or delay is not "
                          "modelled (give the joint's damping and armature)")


def check_schema(doc: XmlDocument) -> None:
    """Every check of the module docstring, over the whole file; ModelError on the first."""
    parents = {id(c): p for p in doc.root.iter() for c in p}

    def under(elem, tag):
        node = parents.get(id(elem))
        while node is not None:
            if node.tag == tag:
                return True
            node = parents.get(id(node))
        return False

    for elem in doc.root.iter():
        parent = parents.get(id(elem))
        in_default = parent is not None and parent.tag == "default"
        if in_default:
            _check_default_child(doc, elem, parent)
            allowed = DEFAULT_ATTRIBUTES.get(elem.tag)
            context = " inside <default>"
        elif elem.tag in ("body", "inertial", "joint", "freejoint", "geom", "site", "camera",
                          "light") and not under(elem, "worldbody"):
            continue  # e.g. <tendon><fixed><joint>, refused or dropped elsewhere
        elif elem.tag in ("connect", "weld") and (parent is None or parent.tag != "equality"):
            continue
        elif elem.tag == "motor" and (parent is None or parent.tag != "actuator"):
            continue
        elif elem.tag == "key" and (parent is None or parent.tag != "keyframe"):
            continue
        else:
            allowed = ATTRIBUTES.get(elem.tag)
            context = ""
        if allowed is None:
            continue
        _check_attributes(doc, elem, allowed, context)
        if elem.tag in (_NUMERIC_DEFAULTS if in_default else _NUMERIC_TAGS):
            _check_values(doc, elem)
        given = [k for k in _ORIENTATIONS if k in elem.attrib]
        if len(given) > 1:
            _refuse_value(doc, elem, given[1], f"{given[0]}= gives the orientation already "
                          "(MuJoCo refuses more than one of quat, axisangle, xyaxes, zaxis, "
                          "euler)")
        _not_modelled(doc, elem)


def _check_default_child(doc: XmlDocument, elem: ET.Element, parent: ET.Element) -> None:
    """An element MuJoCo allows in ``<default>``, once per class (a misspelt ``<jiont>`` would
    otherwise set nothing, silently)."""
    if elem.tag not in DEFAULT_CHILDREN:
        close = difflib.get_close_matches(elem.tag, DEFAULT_CHILDREN, n=1)
        hint = f"did you mean <{close[0]}>? " if close else ""
        raise ModelError(f"{doc.where(elem)}: <{elem.tag}> is not an element of <default> in "
                         f"MJCF ({hint}MuJoCo refuses it too; allowed: "
                         f"{', '.join(DEFAULT_CHILDREN)})")
    if elem.tag != "default":
        first = next(c for c in parent if c.tag == elem.tag)
        if first is not elem:
            raise ModelError(f"{doc.where(elem)}: a second <{elem.tag}> in one <default> (the "
                             f"first is on line {doc.line(first)}; MuJoCo refuses it)")

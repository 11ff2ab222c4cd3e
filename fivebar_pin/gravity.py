"""Which gravity fits a model file (issue 13, item 4): one decision, no project imports.

- URDF: ROS REP 103 puts z up, so a SPATIAL mechanism gets g = (0, 0, -9.81) m/s^2.
- URDF, planar, drawn in the xy plane (every revolute axis along z): gravity along -z would
  be normal to the plane and produce no torque at all, and this project's planar models
  (the paper's five-bar, drawn with y up) are drawn that way: g = (0, -9.81, 0).
- URDF, planar in another plane (normal not along z): z is up (in the plane when it is
  vertical; a tilted plane feels the in-plane part), so g = (0, 0, -9.81).
- MJCF: the file's ``<option gravity>`` (or MuJoCo's default 0 0 -9.81, or zero when the file
  disables gravity), which :mod:`fivebar_pin.formats.mjcf` reads; never overridden here.
- An explicit gravity (``--gravity``, ``gravity=`` of the loaders) always wins.

:func:`default_gravity` returns the vector and a one-line reason, for the summary and the
first line of the command's output.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

G = 9.81  # [m/s^2]
_ALONG_Z_TOL = 1e-9


@dataclass(frozen=True)
class GravityChoice:
    """World gravity [m/s^2] and why it was chosen."""

    vector: tuple[float, float, float]
    reason: str


def default_gravity(file_format: str, plane_normal=None, mjcf_gravity=None,
                    mjcf_source: str | None = None) -> GravityChoice:
    """The default gravity of a model.

    Args:
        file_format: "urdf" or "mjcf".
        plane_normal: the mechanism's plane normal (world frame) if planar, else None.
        mjcf_gravity, mjcf_source: what the MJCF reader found (vector, and "option",
            "mujoco-default" or "flag").
    """
    if file_format == "mjcf":
        g = tuple(float(x) for x in (mjcf_gravity if mjcf_gravity is not None else (0, 0, -G)))
        why = {"option": "the file's <option gravity>", "flag": "disabled by the file's <flag>",
               "mujoco-default": "MuJoCo's default (no <option gravity>)"}
        return GravityChoice(g, f"MJCF: {why.get(mjcf_source or 'mujoco-default', mjcf_source)}")
    if file_format != "urdf":
        raise ValueError(f"unknown model format {file_format!r}")
    if plane_normal is not None:
        n = np.asarray(plane_normal, float)
        n = n / np.linalg.norm(n)
        if abs(abs(n[2]) - 1.0) < _ALONG_Z_TOL:
            return GravityChoice((0.0, -G, 0.0), "URDF, planar in the xy plane: -y "
                                                 "(-z would be normal to the plane)")
        if abs(n[2]) < _ALONG_Z_TOL:
            return GravityChoice((0.0, 0.0, -G), "URDF, planar in a vertical plane: -z (REP 103: "
                                                 "z up)")
        normal = ", ".join(f"{x:.3g}" for x in n)
        return GravityChoice((0.0, 0.0, -G), f"URDF, planar in a tilted plane (normal {normal}):"
                                             " -z (REP 103: z up)")
    return GravityChoice((0.0, 0.0, -G), "URDF, spatial: -z (REP 103: z up)")


def describe(gravity) -> str:
    """'(0, -9.81, 0) m/s^2' for a summary line."""
    return "(" + ", ".join(f"{float(x):g}" for x in gravity) + ") m/s^2"

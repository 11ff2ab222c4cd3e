"""Write models/fivebar.urdf: the paper's five-bar as a URDF+ open tree cut at joint F.

Table I of the paper is read in CENTIMETRES (see docs/conventions.md and the paper notes):
its own statics and work numbers only come out with centimetres. Everything written to the
URDF is SI (m, kg, kg m^2).

Mass model (paper Sec. IV; docs/conventions.md):
- bars A0C, B0D, DF: solid steel cylinders, diameter 6 mm, density 8000 kg/m^3,
  mass = pi r^2 rho L, centre of mass at the midpoint;
- plate CFP: 0.2 kg, centre of mass at the centroid (C + F + P) / 3;
- payload: 0.5 kg point mass at P, on a fixed joint (Pinocchio merges it into CFP);
- every link's moment of inertia about its centre of mass: 0.01 kg m^2 (the payload is a
  point mass: zero inertia of its own).

Usage: python scripts/make_fivebar_urdf.py [--out models/fivebar.urdf]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from fivebar_pin.examples import PAPER_MASS_MODEL

CM = 0.01  # [m] / [cm]
TABLE_I_CM = {  # reference configuration, world frame, x right, y up
    "A0": (0.0, 0.0),
    "B0": (0.0, -4.75),
    "C0": (-4.71, -1.56),
    "D0": (-1.23, -6.31),
    "F0": (-5.43, -6.45),
    "P0": (3.19, -11.75),
}
# the mass model, as fivebar_pin.examples states it (its identity check compares with it)
BAR_RADIUS = PAPER_MASS_MODEL["bar_radius_m"]  # [m]
DENSITY = PAPER_MASS_MODEL["bar_density_kgpm3"]  # [kg/m^3]
PLATE_MASS = PAPER_MASS_MODEL["plate_mass_kg"]  # [kg]
PAYLOAD_MASS = PAPER_MASS_MODEL["payload_mass_kg"]  # [kg]
IZZ = PAPER_MASS_MODEL["link_inertia_kgm2"]  # [kg m^2] about each centre of mass

COLOURS = {
    "bar": "0.20 0.45 0.80 1",
    "plate": "0.90 0.55 0.10 1",
    "payload": "0.80 0.15 0.15 1",
    "joint": "0.15 0.15 0.15 1",
}


def _v(p) -> str:
    return " ".join(f"{x:.10g}" for x in p)


def _bar_visual(start, end, material: str, radius: float = BAR_RADIUS) -> str:
    """A cylinder from start to end (link frame, metres); URDF cylinders lie along z."""
    d = np.asarray(end, float) - np.asarray(start, float)
    mid = (np.asarray(start, float) + np.asarray(end, float)) / 2
    yaw = math.atan2(d[1], d[0])
    return (
        f'    <visual>\n      <origin xyz="{_v([mid[0], mid[1], 0])}" '
        f'rpy="0 {math.pi / 2:.10g} {yaw:.10g}"/>\n'
        f'      <geometry><cylinder radius="{radius}" length="{np.linalg.norm(d):.10g}"/></geometry>\n'
        f'      <material name="{material}"/>\n    </visual>\n'
    )


def _pin_visual(at) -> str:
    return (
        f'    <visual>\n      <origin xyz="{_v([at[0], at[1], 0])}" rpy="0 0 0"/>\n'
        f'      <geometry><cylinder radius="0.0045" length="0.008"/></geometry>\n'
        f'      <material name="joint"/>\n    </visual>\n'
    )


def _inertial(mass: float, com, izz: float) -> str:
    return (
        f'    <inertial>\n      <origin xyz="{_v([com[0], com[1], 0])}" rpy="0 0 0"/>\n'
        f'      <mass value="{mass:.10g}"/>\n'
        f'      <inertia ixx="{izz:.10g}" ixy="0" ixz="0" iyy="{izz:.10g}" iyz="0" izz="{izz:.10g}"/>\n'
        f'    </inertial>\n'
    )


def _bar_link(name: str, length_vec) -> str:
    length = float(np.linalg.norm(length_vec))
    mass = math.pi * BAR_RADIUS**2 * DENSITY * length
    return (
        f'  <link name="{name}">\n'
        + _inertial(mass, np.asarray(length_vec) / 2, IZZ)
        + _bar_visual((0, 0), length_vec, "bar")
        + _pin_visual((0, 0))
        + "  </link>\n"
    )


def _joint(name: str, parent: str, child: str, xyz, kind: str = "revolute") -> str:
    limit = (
        '    <limit lower="-1e3" upper="1e3" effort="10" velocity="100"/>\n'
        if kind == "revolute" else ""
    )
    axis = '    <axis xyz="0 0 1"/>\n' if kind != "fixed" else ""
    return (
        f'  <joint name="{name}" type="{kind}">\n    <parent link="{parent}"/>\n'
        f'    <child link="{child}"/>\n    <origin xyz="{_v([xyz[0], xyz[1], 0])}" rpy="0 0 0"/>\n'
        + axis + limit + "  </joint>\n"
    )


def _transmission(joint: str) -> str:
    return (
        f'  <transmission name="transmission_{joint}">\n'
        f'    <type>transmission_interface/SimpleTransmission</type>\n'
        f'    <joint name="{joint}"><hardwareInterface>hardware_interface/EffortJointInterface'
        f'</hardwareInterface></joint>\n'
        f'    <actuator name="motor_{joint}"><mechanicalReduction>1</mechanicalReduction></actuator>\n'
        f'  </transmission>\n'
    )


def fivebar_urdf() -> str:
    p = {k: np.array(v) * CM for k, v in TABLE_I_CM.items()}
    a0, b0, c0, d0, f0, p0 = (p[k] for k in ("A0", "B0", "C0", "D0", "F0", "P0"))
    centroid = (c0 + f0 + p0) / 3
    plate = (
        '  <link name="link_CFP">\n'
        + _inertial(PLATE_MASS, centroid - c0, IZZ)
        + _bar_visual((0, 0), f0 - c0, "plate", 0.0035)
        + _bar_visual(f0 - c0, p0 - c0, "plate", 0.0035)
        + _bar_visual(p0 - c0, (0, 0), "plate", 0.0035)
        + _pin_visual((0, 0))
        + _pin_visual(f0 - c0)
        + "  </link>\n"
    )
    payload = (
        '  <link name="link_payload">\n'
        + _inertial(PAYLOAD_MASS, (0, 0), 0.0)
        + '    <visual>\n      <origin xyz="0 0 0" rpy="0 0 0"/>\n'
        '      <geometry><sphere radius="0.008"/></geometry>\n'
        '      <material name="payload"/>\n    </visual>\n'
        + "  </link>\n"
    )
    materials = "".join(
        f'  <material name="{k}"><color rgba="{v}"/></material>\n' for k, v in COLOURS.items()
    )
    return (
        '<?xml version="1.0"?>\n'
        "<!-- Generated by scripts/make_fivebar_urdf.py: the five-bar of Ramesh, Wensing and\n"
        "     Plecnik (output mode switching), Table I read in centimetres, SI units here.\n"
        "     Open tree cut at joint F; the cut is closed by the URDF+ <loop_constraint>.\n"
        "     Plane of motion: xy; gravity of the paper: -y (9.81 m/s^2). -->\n"
        '<robot name="fivebar">\n'
        + materials
        + '  <link name="base_link">\n'
        + _bar_visual(a0, b0, "joint", 0.002)
        + "  </link>\n"
        + _joint("A0", "base_link", "link_A0C", a0)
        + _bar_link("link_A0C", c0 - a0)
        + _joint("C", "link_A0C", "link_CFP", c0 - a0)
        + plate
        + _joint("payload_P", "link_CFP", "link_payload", p0 - c0, kind="fixed")
        + payload
        + _joint("B0", "base_link", "link_B0D", b0)
        + _bar_link("link_B0D", d0 - b0)
        + _joint("D", "link_B0D", "link_DF", d0 - b0)
        + _bar_link("link_DF", f0 - d0)
        + '  <loop_constraint name="loop_F">\n'
        '    <parent link="link_CFP"/>\n'
        f'    <parent_origin xyz="{_v([*(f0 - c0), 0])}"/>\n'
        '    <child link="link_DF"/>\n'
        f'    <child_origin xyz="{_v([*(f0 - d0), 0])}"/>\n'
        "  </loop_constraint>\n"
        + _transmission("A0")
        + _transmission("B0")
        + "</robot>\n"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).parents[1] / "models" / "fivebar.urdf")
    args = parser.parse_args()
    args.out.write_text(fivebar_urdf())
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

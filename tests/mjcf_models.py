"""Small MJCF files for the tests, written to tmp_path: one element changed at a time."""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CASSIE = REPO / "models" / "third_party" / "agility_cassie" / "cassie.xml"

# A spatial crank - rod - rocker: the crank (hinge about z, a motor with gear 3, damping,
# armature) carries a rod on a ball joint; the rod's far end is <connect>ed to a rocker
# (hinge about y, a spring and damping) that is a second top-level body (so the file is
# wrapped for Pinocchio; its tip moves along the rod at qpos0, so the loop is regular there). The
# rod's centre of mass is off its axis, so its spin is a
# pendulum, not a free spin. Non-default gravity.
ROD = """<mujoco model="rod">
  <compiler angle="radian"/>
  <option gravity="0 -9.81 -3"/>
  <default>
    <joint damping="0.05"/>
    <default class="spring">
      <joint stiffness="2" springref="0.1" damping="0.02"/>
    </default>
  </default>
  <worldbody>
    <body name="crank" pos="0 0 0">
      <joint name="crank" type="hinge" axis="0 0 1" armature="0.01" range="-3 3"/>
      <inertial pos="0.1 0 0" mass="0.5" diaginertia="0.001 0.002 0.002"/>
      <body name="rod" pos="0.2 0 0">
        <joint name="rod_ball" type="ball" damping="0"/>
        <inertial pos="0.25 0.01 0" mass="0.3" diaginertia="0.0005 0.006 0.006"/>
      </body>
    </body>
    <body name="rocker" pos="0.7 0.3 -0.1">
      <joint name="rocker" class="spring" type="hinge" axis="0 1 0"/>
      <inertial pos="0 -0.1 0" mass="0.4" diaginertia="0.002 0.001 0.002"/>
      <geom type="capsule" fromto="0 0 0 0 -0.3 0.1" size="0.01" mass="0"/>
    </body>
  </worldbody>
  <equality>
    <connect name="tip" body1="rod" body2="rocker" anchor="0.5 0 0"/>
  </equality>
  <actuator>
    <motor name="m" joint="crank" gear="3" ctrlrange="-2 2"/>
  </actuator>
  <keyframe>
    <key name="tilted" qpos="0.1 0.9987502603949663 0 0 0.04997916927067833 0.05"/>
  </keyframe>
</mujoco>
"""


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / f"{name}.xml"
    path.write_text(text)
    return path


def rod(tmp_path: Path, old: str = "", new: str = "", name: str = "rod") -> Path:
    """The rod model with ``old`` replaced by ``new`` (once; ``old`` must occur)."""
    text = ROD
    if old:
        assert old in text, old
        text = text.replace(old, new, 1)
    return write(tmp_path, name, text)


# A pendulum: one hinge about y at the origin, gravity -z (MuJoCo's default), the body's
# geoms, inertials and the <default> block given by the test. At q = 0 its generalized
# gravity is -9.81 * sum(m x) and its mass matrix the moment of inertia about the y axis.
PENDULUM = """<mujoco model="pendulum">
  <compiler angle="degree"{compiler}/>
  <default>{defaults}</default>
  <worldbody>
    <body name="arm"{body}>
      <joint name="hinge" axis="0 1 0"{joint}/>
      {inside}
    </body>{more}
  </worldbody>
  <actuator><motor joint="hinge"/></actuator>
</mujoco>
"""


def pendulum(tmp_path: Path, name: str, inside: str, defaults: str = "", body: str = "",
             joint: str = "", compiler: str = "", more: str = "") -> Path:
    """The pendulum (PENDULUM) with the given pieces, written to ``tmp_path / name.xml``."""
    return write(tmp_path, name, PENDULUM.format(inside=inside, defaults=defaults, body=body,
                                                 joint=joint, compiler=compiler, more=more))

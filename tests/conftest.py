"""Shared fixtures: the paper's five-bar (Mechanism + SymbolicDynamics), the shared URDF+ example
files, and a small planar four-bar URDF+ written to tmp_path with one thing changed."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# The compiled element cache (fivebar_pin/ocp/element_cache.py) is off for the suite, and for
# the commands its tests start (they inherit the environment): every new mechanism and mesh
# would otherwise compile for 2-4 s and fill the user's ~/.cache. tests/test_element_cache.py
# and tests/test_replan.py turn it on in temporary directories.
os.environ.setdefault("FIVEBAR_PIN_CACHE", "off")
# `play --no-wait` leaves its Meshcat server running until no browser tab has been open on it
# for 10 min (fivebar_pin.viz.player.detached_idle_s): the servers the suite starts (the CLI
# fuzz reaches play --no-wait) stop after 3 s instead
os.environ.setdefault("FIVEBAR_PIN_DETACHED_IDLE_S", "3")

from fivebar_pin.dynamics import SymbolicDynamics
from fivebar_pin.mechanism import Mechanism

REPO = Path(__file__).resolve().parents[1]
FIVEBAR_URDF = REPO / "models" / "fivebar.urdf"
# The two URDF+ examples of Chignoli et al. shipped beside the project (not in the repo).
def _urdfplus_dir() -> Path:
    """The shared URDF+ examples: $FIVEBAR_URDFPLUS_DIR, else ../shared/urdfplus beside the
    repository (where CI puts shared/), else /work/shared/urdfplus."""
    if os.environ.get("FIVEBAR_URDFPLUS_DIR"):
        return Path(os.environ["FIVEBAR_URDFPLUS_DIR"])
    beside = Path(__file__).resolve().parents[2] / "shared" / "urdfplus"
    return beside if beside.is_dir() else Path("/work/shared/urdfplus")


URDFPLUS_DIR = _urdfplus_dir()


# A 1 kg cart on a prismatic x joint, no loop (x'' = u with no gravity).
SLIDER_URDF = """<?xml version="1.0"?>
<robot name="slider_1d">
  <link name="base"/>
  <link name="cart">
    <inertial><origin xyz="0 0 0"/><mass value="1"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <joint name="slider" type="prismatic">
    <parent link="base"/><child link="cart"/>
    <origin xyz="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-10" upper="10" effort="100" velocity="100"/>
  </joint>
</robot>
"""


@pytest.fixture(scope="session")
def fivebar_urdf() -> Path:
    return FIVEBAR_URDF


@pytest.fixture(scope="session")
def mech(fivebar_urdf) -> Mechanism:
    """The paper's five-bar, loaded from models/fivebar.urdf with the default gravity."""
    return Mechanism.from_urdf(fivebar_urdf)


@pytest.fixture(scope="session")
def dyn(mech) -> SymbolicDynamics:
    return SymbolicDynamics(mech)


@pytest.fixture(scope="session")
def urdfplus_dir() -> Path:
    if not URDFPLUS_DIR.is_dir():
        pytest.skip(f"URDF+ examples not found in {URDFPLUS_DIR} (set FIVEBAR_URDFPLUS_DIR)")
    return URDFPLUS_DIR


FOURBAR_TEMPLATE = """<?xml version="1.0"?>
<robot name="small_fourbar">
  <link name="base"/>
  <link name="link1"><inertial><origin xyz="0.05 0 0"/><mass value="1"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="link2"><inertial><origin xyz="0.1 0.1 0"/><mass value="1"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="link3"><inertial><origin xyz="0 0.1 0"/><mass value="1"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="j1" type="continuous"><parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/></joint>
  <joint name="j2" type="continuous"><parent link="link1"/><child link="link2"/>
    <origin xyz="0.1 0 0"/><axis xyz="0 0 1"/></joint>
  <joint name="j3" type="{j3_type}"><parent link="base"/><child link="link3"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 0 1"/></joint>
  {extra}
  <loop_constraint name="loop">
    <parent link="{loop_parent}"/><parent_origin xyz="0.2 0.2 0"/>
    <child link="{loop_child}"/><child_origin xyz="{child_origin}"/>
  </loop_constraint>
  {transmission}
</robot>
"""
TRANSMISSION_J1 = '<transmission name="t1"><joint name="j1"/><actuator name="m1"/></transmission>'


@pytest.fixture
def fourbar_file(tmp_path):
    """fourbar_file(**changes) -> Path of a small valid planar four-bar URDF+ (crank j1, coupler
    link2, rocker j3; the loop point (0.3, 0.2) m coincides at q = 0), with one thing changed.

    Keywords: j3_type ("continuous"), extra (XML inserted after the joints), loop_parent
    ("link2"), loop_child ("link3"), child_origin ("0 0.2 0"), transmission (on j1).
    """

    def _write(name: str = "fourbar.urdf", **changes) -> Path:
        fields = dict(j3_type="continuous", extra="", loop_parent="link2", loop_child="link3",
                      child_origin="0 0.2 0", transmission=TRANSMISSION_J1)
        unknown = set(changes) - set(fields)
        assert not unknown, unknown
        fields.update(changes)
        path = tmp_path / name
        path.write_text(FOURBAR_TEMPLATE.format(**fields))
        return path

    return _write


def default_sigint() -> None:
    """preexec_fn for a command the tests interrupt: the child starts with SIGINT's default
    action, as a command typed in a terminal does, even when the tests run in a background
    job (which ignores SIGINT, and its children inherit that)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def example1_problem(mechanism):
    """The paper's Example 1 at rest: q = 0 to q_F (the five-bar of ``load_fivebar()``),
    T = 1.5 s, as the tests that need a quick solve pose it."""
    import numpy as np

    from fivebar_pin.examples import example_configurations
    from fivebar_pin.ocp.problem import SwitchProblem

    q_f = example_configurations(mechanism)["example1_q_F"].q
    return SwitchProblem(mechanism, np.zeros(8), np.r_[q_f, np.zeros(4)], horizon=1.5)


# A 1 kg cart on a prismatic x joint with the limits given (tests/test_limits*.py)
CART_TEMPLATE = """<?xml version="1.0"?>
<robot name="cart">
  <link name="base"/>
  <link name="cart"><inertial><origin xyz="0 0 0"/><mass value="1"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="slider" type="prismatic"><parent link="base"/><child link="cart"/>
    <origin xyz="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="{lower}" upper="{upper}" effort="{effort}" velocity="{velocity}"/></joint>
</robot>
"""


def cart(tmp_path, lower=-10, upper=10, effort=100, velocity=100) -> Mechanism:
    """The cart of CART_TEMPLATE with these limits (a file in tmp_path), slider actuated."""
    path = tmp_path / f"cart_{effort}_{velocity}_{upper}.urdf"
    path.write_text(CART_TEMPLATE.format(lower=lower, upper=upper, effort=effort,
                                         velocity=velocity))
    return Mechanism.from_urdf(path, actuated=["slider"], gravity=(0, 0, 0))


def timed_run(capsys, *argv) -> tuple[int, str, str, float]:
    """fivebar_pin.cli.main(argv): (exit code, stdout, stderr, wall time [s])."""
    import time

    from fivebar_pin.cli import main

    t0 = time.perf_counter()
    code = main([str(a) for a in argv])
    elapsed = time.perf_counter() - t0
    out, err = capsys.readouterr()
    return code, out, err, elapsed

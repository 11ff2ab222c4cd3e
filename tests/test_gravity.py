"""fivebar_pin.gravity: the default gravity that fits a model file (REP 103 z up for URDF,
-y for planar mechanisms drawn in the xy plane, MJCF's own <option gravity>)."""

from __future__ import annotations

import numpy as np
import pytest

from fivebar_pin.examples import load_fivebar
from fivebar_pin.gravity import default_gravity, describe


def test_planar_xy_mechanisms_keep_minus_y():
    choice = default_gravity("urdf", plane_normal=[0, 0, 1])
    assert choice.vector == (0.0, -9.81, 0.0) and "xy plane" in choice.reason
    assert default_gravity("urdf", plane_normal=[0, 0, -2]).vector == (0.0, -9.81, 0.0)


def test_spatial_and_vertical_plane_urdf_get_minus_z():
    assert default_gravity("urdf").vector == (0.0, 0.0, -9.81)
    assert "REP 103" in default_gravity("urdf").reason
    assert default_gravity("urdf", plane_normal=[0, 1, 0]).vector == (0.0, 0.0, -9.81)


def test_mjcf_gravity_is_the_files():
    assert default_gravity("mjcf", mjcf_gravity=(0, 0, -3.7), mjcf_source="option").vector == \
        (0.0, 0.0, -3.7)
    choice = default_gravity("mjcf", mjcf_gravity=(0, 0, 0), mjcf_source="flag")
    assert choice.vector == (0.0, 0.0, 0.0) and "disabled" in choice.reason
    with pytest.raises(ValueError, match="unknown model format"):
        default_gravity("sdf")


def test_the_paper_fivebar_is_planar_in_xy_and_its_gravity_is_the_choice():
    """The decision reproduces what the five-bar uses today (-y), so wiring it in changes
    nothing for the paper's examples."""
    mech = load_fivebar()
    assert mech.is_planar
    choice = default_gravity("urdf", plane_normal=mech.plane_normal)
    np.testing.assert_array_equal(mech.gravity, choice.vector)
    assert describe(mech.gravity) == "(0, -9.81, 0) m/s^2"

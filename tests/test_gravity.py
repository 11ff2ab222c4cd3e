"""fivebar_pin.gravity: the default gravity that fits a model file (REP 103 z up for URDF,
-y for planar mechanisms drawn in the xy plane, MJCF's own <option gravity>)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import mjcf_models as mm
from conftest import SLIDER_URDF
from fivebar_pin.errors import ModelError
from fivebar_pin.examples import load_fivebar
from fivebar_pin.gravity import default_gravity, describe
from fivebar_pin.mechanism import Mechanism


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


# ---------------------------------------------------------------------- wired into the loaders
MODELS = Path(__file__).resolve().parents[1] / "models"


@pytest.mark.parametrize("name, vector, words", [
    ("fivebar.urdf", (0.0, -9.81, 0.0), "planar in the xy plane"),
    ("fourbar.urdf", (0.0, -9.81, 0.0), "planar in the xy plane"),
    ("three_rrr.urdf", (0.0, 0.0, -9.81), "planar in a vertical plane"),
    ("rssr.urdf", (0.0, 0.0, -9.81), "spatial"),
    ("delta.urdf", (0.0, 0.0, -9.81), "spatial"),
])
def test_loaders_take_the_files_gravity_and_say_why(name, vector, words):
    for load in (Mechanism.from_urdf, Mechanism.from_file):
        mech = load(MODELS / name)
        np.testing.assert_array_equal(mech.gravity, vector)
        np.testing.assert_array_equal(mech.model.gravity.linear, vector)
        assert words in mech.gravity_reason and mech.gravity_reason.startswith("URDF")


def test_an_explicit_gravity_wins_and_is_reported_as_given():
    mech = Mechanism.from_urdf(MODELS / "delta.urdf", gravity=(0.0, -9.81, 0.0))
    np.testing.assert_array_equal(mech.gravity, [0.0, -9.81, 0.0])
    assert mech.gravity_reason.startswith("as given")
    assert "(0, 0, -9.81) m/s^2" in mech.gravity_reason  # the default it overrode
    same = Mechanism.from_file(MODELS / "fivebar.urdf", gravity=np.array([0.0, -9.81, 0.0]))
    assert same.gravity_reason.startswith("as given, also the file's default")
    with pytest.raises(ModelError, match="gravity must be 3 finite numbers"):
        Mechanism.from_urdf(MODELS / "fivebar.urdf", gravity=(0.0, np.nan, 0.0))


def test_a_locked_mechanism_keeps_the_unlocked_files_gravity_and_reason(tmp_path):
    mjcf = mm.rod(tmp_path)
    plain, locked = Mechanism.from_file(mjcf), Mechanism.from_file(mjcf, lock=("rod_ball_rx",))
    np.testing.assert_array_equal(locked.gravity, plain.gravity)
    assert locked.gravity_reason == plain.gravity_reason
    assert plain.gravity_reason.startswith("MJCF:")


def test_mjcf_reason_names_the_source(tmp_path):
    option = mm.rod(tmp_path, '<option gravity="0 -9.81 -3"/>', '<option gravity="0 -9.81 -3"/>',
                    "opt")
    mech = Mechanism.from_file(option)
    np.testing.assert_allclose(mech.gravity, [0, -9.81, -3])
    assert mech.gravity_reason == "MJCF: the file's <option gravity>"
    absent = mm.rod(tmp_path, '<option gravity="0 -9.81 -3"/>', "", "none")
    assert "MuJoCo's default" in Mechanism.from_file(absent).gravity_reason




@pytest.mark.parametrize("gravity, reason", [
    (None, "URDF, spatial: -z (REP 103: z up)"),  # one prismatic joint: no plane normal
    ((0.0, 0.0, 0.0), "as given; the file's default would be (0, 0, -9.81) m/s^2: URDF, "
                      "spatial: -z (REP 103: z up)"),
])
def test_the_solution_report_states_the_gravity_and_why(tmp_path, gravity, reason):
    """The OCP report (the result summary's "gravity", which ``fivebar-pin switch`` prints
    on its first line) carries the vector, its text and the reason."""
    from fivebar_pin.ocp.problem import SwitchProblem
    from fivebar_pin.ocp.solve import SolverOptions, solve_nlp
    from fivebar_pin.ocp.transcription import CollocationNLP, TranscriptionSettings

    path = tmp_path / "slider.urdf"
    path.write_text(SLIDER_URDF)
    mech = Mechanism.from_urdf(path, actuated=["slider"], gravity=gravity)
    nlp = CollocationNLP(SwitchProblem(mech, [0.0, 0.0], [1.0, 0.0], horizon=1.0),
                         TranscriptionSettings(N=5, Nc=3))
    out = solve_nlp(nlp, np.zeros(nlp.layout.nw), SolverOptions(progress=False))
    report = nlp.solution_report(out.w)["gravity"]
    vector = [0.0, 0.0, -9.81] if gravity is None else list(gravity)
    assert report["vector_mps2"] == vector and report["reason"] == reason
    assert report["text"] == describe(vector)


def test_a_tilted_plane_gets_minus_z_and_says_tilted():
    choice = default_gravity("urdf", plane_normal=[0.0, 1.0, 1.0])
    assert choice.vector == (0.0, 0.0, -9.81)
    assert choice.reason == "URDF, planar in a tilted plane (normal 0, 0.707, 0.707): -z (REP 103: z up)"

"""Property-based fuzz of the URDF+ loader: random mutations of the shipped models and the
shared URDF+ files (attribute values replaced by random text, numbers, NaN or inf; elements
deleted or duplicated) either load or raise ModelError, never anything else.

Deterministic (derandomize=True) so that CI runs the same 150 cases every time (about 4 s);
run ``FIVEBAR_FUZZ_EXAMPLES=5000 pytest tests/test_formats_fuzz.py`` to search further.
"""

from __future__ import annotations

import os
import tempfile
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import URDFPLUS_DIR
from xml_fuzz import mutate
from fivebar_pin.errors import ModelError
from fivebar_pin.mechanism import Mechanism

REPO = Path(__file__).resolve().parents[1]
SOURCES = sorted(REPO.glob("models/*.urdf")) + sorted(URDFPLUS_DIR.glob("*.urdf")) + \
    sorted(URDFPLUS_DIR.glob("published/*.urdf"))
CHEETAH_JOINTS = ["base_to_abduct", "abduct_to_thigh_j", "thigh_to_knee_j"]
EXAMPLES = int(os.environ.get("FIVEBAR_FUZZ_EXAMPLES", "150"))

SPECIAL = ["nan", "NaN", "inf", "-inf", "1e300", "-1e300", "0", "-1", "1e-320", "", " ", "fasle",
           "True", "helical", "fixed", "prismatic", "rolling", "0 0", "0 0 0 0", "nan 0 0",
           "1 2 3", "base", "link1", "joint1", "-0.0", "1e9", "1e10"]
VALUES = st.one_of(
    st.sampled_from(SPECIAL),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=12),
    st.lists(st.floats(-10, 10), min_size=1, max_size=4).map(lambda v: " ".join(map(repr, v))),
)


@st.composite
def mutated(draw):
    """(source name, mutated XML text): 1 to 3 mutations of one source file."""
    source = draw(st.sampled_from(SOURCES))
    root = mutate(draw, ET.parse(source).getroot(), VALUES)
    return source.name, ET.tostring(root, encoding="unicode")


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_mutated_files_load_or_raise_model_error(case):
    name, text = case
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / name
        path.write_text(text, encoding="utf-8")
        actuated = CHEETAH_JOINTS if "cheetah" in name else None
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # InertiaWarning, urdfdom's complaints: not errors
            try:
                mech = Mechanism.from_urdf(path, actuated=actuated)
            except ModelError as exc:
                assert str(path) in str(exc) or mech_name_in(str(exc), text)
                return
    # loaded: the reference configuration is closed
    q = mech.reference_configuration()
    assert abs(mech.closure_residual(q)).max(initial=0.0) < 1e-9


def mech_name_in(message: str, text: str) -> bool:
    """A few messages name the robot rather than the file (raised by Mechanism itself)."""
    try:
        return ET.fromstring(text).get("name", "") in message
    except ET.ParseError:
        return False

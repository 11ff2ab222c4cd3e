"""Shared fixtures: the paper's five-bar (Mechanism + SymbolicDynamics), the shared URDF+ files,
and a writer for small bad-input URDF files in tmp_path."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from fivebar_pin.dynamics import SymbolicDynamics
from fivebar_pin.mechanism import Mechanism

REPO = Path(__file__).resolve().parents[1]
FIVEBAR_URDF = REPO / "models" / "fivebar.urdf"
# The two URDF+ examples of Chignoli et al. shipped beside the project (not in the repo).
URDFPLUS_DIR = Path(os.environ.get("FIVEBAR_URDFPLUS_DIR", "/work/shared/urdfplus"))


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


@pytest.fixture
def write_urdf(tmp_path):
    """write_urdf(body, name="robot.urdf") -> Path of a file holding <robot name="bad">body</robot>.

    ``body`` may also be a complete document (starting with '<?xml' or '<robot'), written as is.
    """

    def _write(body: str, name: str = "robot.urdf") -> Path:
        path = tmp_path / name
        text = body if body.lstrip().startswith(("<?xml", "<robot")) else (
            f'<?xml version="1.0"?>\n<robot name="bad">\n{body}\n</robot>\n')
        path.write_text(text)
        return path

    return _write

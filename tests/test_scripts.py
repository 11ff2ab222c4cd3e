"""Every script under scripts/ runs, on a small setting (the full runs are documented in
docs/results.md and measured by scripts/bench.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run_script(*args, timeout=300) -> subprocess.CompletedProcess:
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def test_make_fivebar_urdf_reproduces_the_shipped_model(tmp_path):
    out = tmp_path / "fivebar.urdf"
    run_script(ROOT / "scripts" / "make_fivebar_urdf.py", "--out", out)
    assert out.read_text() == (ROOT / "models" / "fivebar.urdf").read_text()


def test_reproduce_paper_small(tmp_path):
    """N = 10: statics, three solves, the robustness study and the figures; results.md has
    every section and the numbers it was given, and keeps the previous file's hand-written
    part (from the marker on) unchanged at its end."""
    marker = ("<!-- Sections below are written by hand; scripts/reproduce_paper.py keeps them "
              "as they are. -->")
    hand = f"{marker}\n\n## A table of another issue\n\n| a | b |\n|---|---|\n| 1 | 2 |\n"
    (tmp_path / "results.md").write_text("## Statics\nold generated text\n\n" + hand)
    run_script(ROOT / "scripts" / "reproduce_paper.py", "--N", 10, "--out", tmp_path)
    text = (tmp_path / "results.md").read_text()
    assert text.endswith(hand) and text.count(marker) == 1
    assert "old generated text" not in text
    for heading in ("## Statics", "## Example 1 (Case I)", "## Example 2 (Case II guess, coarse",
                    "## Example 2 (Case II guess, directly",
                    "## Example 2: which local minimum, by coarse mesh",
                    "## Example 2: the paper-like local minimum (warm start)",
                    "## Robustness", "## Figures", "## Why ours differ"):
        assert heading in text
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["example1"]["settings"]["N"] == 10
    assert f"{data['example1']['joule_energy_J']:.4g}" in text
    pngs = sorted((tmp_path / "figures").glob("*.png"))
    assert len(pngs) == 16 and all(p.stat().st_size > 10_000 for p in pngs)
    assert all((tmp_path / "results" / f"{k}.npz").exists()
               for k in ("example1", "example1_paper_arc", "example2", "example2_direct",
                         "example2_coarse5", "example2_coarse8", "example2_paper_like"))
    assert set(data["example2_coarse_mesh_survey"]) == {"5", "8"}  # coarse meshes below N


@pytest.mark.parametrize("example", [1])
def test_bench_small(example):
    proc = run_script(ROOT / "scripts" / "bench.py", "--runs", 1, "--N", 10, "--examples", example)
    lines = proc.stdout.splitlines()
    assert lines[1].split()[:3] == ["example", "wall_s", "time_build_s"]
    row = lines[2].split()
    assert row[0] == str(example) and all(float(x) > 0 for x in row[1:5])
    assert "(CPU steal during the runs: " in lines[2]  # the host's share, or n/a off Linux


def test_bench_ab_small():
    """--ab on N = 10, 2 rounds: one line per setting, the first's paired ratio exactly 1,
    both at the same optimum (the refinement changes the steps' accuracy, not the KKT
    point); a malformed setting is refused."""
    proc = run_script(ROOT / "scripts" / "bench.py", "--ab", "-", "fast_step_computation=no",
                      "--runs", 2, "--N", 10)
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("A/B of IPOPT settings, Example 1, N = 10, cold solve")
    rows = [line.split() for line in lines[1:]]
    assert [r[0] for r in rows] == ["-", "fast_step_computation=no"]
    assert rows[0][rows[0].index("ratio") + 1] == "1.000"
    objectives = [float(r[r.index("J") + 1]) for r in rows]
    assert objectives[1] == pytest.approx(objectives[0], rel=1e-8)
    bad = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench.py"), "--ab", "nonsense"],
                         capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert bad.returncode != 0 and "NAME=VALUE" in bad.stderr

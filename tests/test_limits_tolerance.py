"""Joint-limit tolerance and use (fivebar_pin.ocp.limits) for ranges with one huge side.

A limit written as lower="-1e3" (or "-1e8") upper="0.5" means "at most 0.5": the tolerance
of the 0.5 side is LIMIT_ATOL + LIMIT_RTOL * 0.5 = 5.01e-7, not LIMIT_RTOL * 1e3 = 1e-3 (or
100 rad for -1e8, which hid C1 at 1.52 rad in a --ignore-limits switch of the 3-RRR), and the
use of the 0.5 side is scaled by min(half-range, 0.5 + 1) = 1.5, not by the half-range 500.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fivebar_pin import cli
from fivebar_pin.ocp.limits import (LIMIT_ATOL, LIMIT_RTOL, JointLimits, limit_use,
                                    limit_violations, limits_report)
from fivebar_pin.ocp.problem import SwitchProblem
from conftest import cart

REPO = Path(__file__).resolve().parents[1]
T = np.array([0.0, 1.0])


def one_joint(lower, upper) -> JointLimits:
    return JointLimits([lower], [upper], [100.0], [10.0], ("C1",), ("C1",))


def samples(*q):
    q = np.array(q, float)[:, None]
    return q, np.zeros_like(q), np.zeros_like(q)


def test_a_sample_past_the_small_bound_is_a_violation():
    """q = 0.5009 is 9e-4 past the 0.5 bound of [-1e3, 0.5]: broken (the old tolerance
    1e-6 * max(|lo|, |hi|) = 1e-3 let it pass), as state_violations says too."""
    lim = one_joint(-1e3, 0.5)
    q, v, tau = samples(0.0, 0.5009)
    (why,) = limit_violations(lim, np.array([0.0, 1.0]), q, v, tau)
    assert why.startswith("position limit of joint C1 broken: 0.5009 at t = 1.000 s")
    assert lim.state_violations(np.array([0.5009, 0.0]), "x") != []


@pytest.mark.parametrize("lower, upper", [(-1e3, 0.5), (-1e8, 0.5), (-0.5, 1e3), (-1e3, 1e3)])
def test_each_side_has_its_own_tolerance_in_both_checks(lower, upper):
    """Just inside / just outside each side's own slack (0.8 and 1.2 times
    LIMIT_ATOL + LIMIT_RTOL * |that bound|): limit_violations and state_violations agree."""
    lim = one_joint(lower, upper)
    for bound, sign in ((upper, 1.0), (lower, -1.0)):
        slack = LIMIT_ATOL + LIMIT_RTOL * abs(bound)
        for factor, broken in ((0.8, False), (1.2, True)):
            x = bound + sign * factor * slack
            q, v, tau = samples(0.0, x)
            traj = limit_violations(lim, T, q, v, tau)
            state = lim.state_violations(np.array([x, 0.0]), "x")
            assert (traj != []) == broken == (state != []), (bound, factor, traj, state)


def test_ignored_huge_sided_limit_is_warned(tmp_path):
    """The end-to-end defect in small: a slider with <limit lower="-1e8" upper="0.5">,
    --ignore-limits, a trajectory reaching 1.521 (1.021 past 0.5): a warning naming it (the
    old code: use 1.00000002, within 1 + 2e-6, no warning); enforced, it is a rejection."""
    mech = cart(tmp_path, lower="-1e8", upper="0.5")
    t = np.linspace(0.0, 1.0, 5)
    q = np.array([0.0, 0.8, 1.521, 0.8, 0.4])[:, None]
    v, tau = np.zeros_like(q), np.zeros_like(q)
    ignored = SwitchProblem(mech, [0.0, 0.0], [0.4, 0.0], horizon=1.0, use_model_limits=False)
    entry, rejections, warnings = limits_report(ignored, t, q, v, tau)
    assert rejections == [] and not entry["enforced"]
    (w,) = warnings
    assert w.startswith("position limit of joint slider broken: 1.521 at t = 0.500 s")
    assert "model limits ignored: --ignore-limits" in w
    # use of the 0.5 side: 1 + 1.021 / min(half-range 5e7, 0.5 + 1) = 1.6807
    assert entry["use"]["position"]["use"] == pytest.approx(1 + 1.021 / 1.5, abs=1e-12)
    assert entry["use"]["position"]["value"] == 1.521
    enforced = SwitchProblem(mech, [0.0, 0.0], [0.4, 0.0], horizon=1.0)
    _, rejections, warnings = limits_report(enforced, t, q, v, tau)
    assert len(rejections) == 1 and "slider broken: 1.521" in rejections[0] and warnings == []


def test_use_names_the_approach_to_the_meaningful_bound():
    """C1 in [-1e3, 0.5] staying in [-0.9, -0.005]: use 1 - 0.505 / 1.5 = 0.66333 at
    -0.005 (the old |x - mid| / half-range said 0.999 near 0 whatever x did); 1 at 0.5;
    below 1 - 0.9 / 1.5 it tends to 0 and it never goes negative."""
    lim = one_joint(-1e3, 0.5)
    q, v, tau = samples(-0.9, -0.3, -0.005, -0.2)
    u = limit_use(lim, np.arange(4.0), q, v, tau)["position"]
    assert u["use"] == pytest.approx(1 - 0.505 / 1.5, abs=1e-12)
    assert u["value"] == -0.005 and u["t_s"] == 2.0 and u["limit"] == [-1000.0, 0.5]
    q, v, tau = samples(-0.9, 0.5)
    assert limit_use(lim, T, q, v, tau)["position"]["use"] == pytest.approx(1.0, abs=1e-15)
    q, v, tau = samples(-10.0, -20.0)  # farther than the scale 1.5 from 0.5, far from -1e3
    assert limit_use(lim, T, q, v, tau)["position"]["use"] == 0.0


def test_use_of_ordinary_and_symmetric_ranges_is_unchanged():
    """Where half-range <= |bound| + 1 on both sides the use is |x - mid| / half-range as
    documented before: the shipped [-1e3, 1e3] gives |x| / 1e3 (docs/results.json: A0 at
    -3.4433 -> 0.0034433), [-1, 3] gives 0.75 at -0.5, [0, 2] gives 0.5 at 1.5, and the
    symmetric velocity and effort limits |x| / L; beyond a bound > 1."""
    for (lo, hi), x, want in (((-1e3, 1e3), -3.4432725398825568, 0.0034432725398825568),
                              ((-1.0, 3.0), -0.5, 0.75), ((-1.0, 3.0), 2.0, 0.5),
                              ((0.0, 2.0), 1.5, 0.5), ((0.0, 2.0), -0.1, 1.1)):
        q, v, tau = samples(x, 0.5 * (lo + hi))
        assert limit_use(one_joint(lo, hi), T, q, v, tau)["position"]["use"] == \
            pytest.approx(want, abs=1e-12), (lo, hi, x)
    lim = one_joint(-1e3, 1e3)
    v = np.array([[-75.0], [10.0]])
    tau = np.array([[2.5], [-9.0]])
    use = limit_use(lim, T, np.zeros((2, 1)), v, tau)
    assert use["velocity"]["use"] == pytest.approx(0.75, abs=1e-15)
    assert use["effort"]["use"] == pytest.approx(0.9, abs=1e-15)


@pytest.mark.slow
def test_three_rrr_switch_ignoring_a_huge_sided_limit_warns(tmp_path, capsys):
    """The auditor's run: three_rrr.urdf with C1 lower="-1e8" upper="0.5", switch --to-pose
    0.04 -0.02 0.3 --working-mode 1 -1 -1 --N 30 --ignore-limits: C1 reaches 1.521 rad
    (measured 1.52076), the summary warns "model limits ignored" for it, use 1.68 (was
    1.00000002 and no warning). About 20 s."""
    text = (REPO / "models" / "three_rrr.urdf").read_text()
    i = text.index('<joint name="C1"')
    j = text.index("</joint>", i)
    joint = text[i:j].replace('lower="-1e3" upper="1e3"', 'lower="-1e8" upper="0.5"')
    assert 'upper="0.5"' in joint
    urdf = tmp_path / "rrr_lim8.urdf"
    urdf.write_text(text[:i] + joint + text[j:])
    cli.main(["switch", "--urdf", str(urdf), "--to-pose", "0.04", "-0.02", "0.3",
              "--working-mode", "1", "-1", "-1", "--N", "30", "--ignore-limits", "--json",
              "--quiet", "--out", str(tmp_path / "out")])
    s = json.loads(capsys.readouterr().out)
    pos = s["limits"]["use"]["position"]
    assert pos["joint"] == "C1" and pos["value"] > 1.5 and pos["use"] > 1.6
    assert any(w.startswith("position limit of joint C1 broken") and
               "model limits ignored" in w for w in s["warnings"]), s["warnings"]

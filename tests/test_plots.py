"""Static figures (fivebar_pin.viz.plots): files written, CLI ``plot``, and the shaded regions
checked point by point against the five-bar's forward and inverse kinematics."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.image import imread

from fivebar_pin import cli
from fivebar_pin import fivebar as fb
from fivebar_pin.errors import ProblemError
from fivebar_pin.mechanism import Mechanism
from fivebar_pin.result import TrajectoryResult
from fivebar_pin.viz import plots

FIVEBAR_FIGURES = ("input_space", "output_space", "torques", "thermal")
MODES = ((1, 1), (1, -1), (-1, 1), (-1, -1))


@pytest.fixture(scope="module")
def ex1(tmp_path_factory):
    """A small Example 1 result (N = 20; the CLI exits 1 when it is not accepted, fine here)."""
    out = tmp_path_factory.mktemp("ex1")
    cli.main(["switch", "--example", "1", "--N", "20", "--out", str(out), "--quiet"])
    path = out / "example1.npz"
    assert path.exists()
    return path


@pytest.fixture(scope="module")
def ex1_result(ex1):
    return TrajectoryResult.load(ex1)


def check_files(paths, stem, figures):
    assert sorted(p.name for p in paths) == sorted(
        f"{stem}_{f}.{e}" for f in figures for e in ("png", "svg"))
    for p in paths:
        assert p.exists() and p.stat().st_size > 1000, p
        if p.suffix == ".png":
            img = imread(p)
            assert img.ndim == 3 and img.shape[2] in (3, 4)
            assert 300 <= img.shape[0] <= 2500 and 500 <= img.shape[1] <= 3000, img.shape
            assert img[..., :3].std() > 0.05  # not a blank canvas
        else:
            assert "<svg" in p.read_text()[:2000]


def test_plot_result_writes_every_figure_beside_the_result(mech, ex1, ex1_result):
    paths = plots.plot_result(mech, ex1_result)
    assert all(p.parent == ex1.parent for p in paths)
    check_files(paths, "example1", FIVEBAR_FIGURES)


def test_cli_plot_prints_the_paths(ex1, tmp_path, capsys):
    capsys.readouterr()
    assert cli.main(["plot", str(ex1), "--out", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 8 and all(line.startswith("wrote ") for line in lines)
    paths = [tmp_path / line.split()[-1].rsplit("/", 1)[-1] for line in lines]
    check_files(paths, "example1", FIVEBAR_FIGURES)


def test_without_guess_and_with_robustness_runs(mech, ex1_result, tmp_path):
    arrays = {k: v for k, v in ex1_result.arrays.items() if not k.startswith("guess")}
    result = TrajectoryResult(arrays, dict(ex1_result.summary))
    runs = {"++": (np.linspace(0, 1.8, 50), np.linspace(0, 0.2, 50), 1.7),
            "--": (np.linspace(0, 1.6, 40), np.linspace(0, 0.3, 40))}
    # a result built in memory has no file: the stem is given
    check_files(plots.plot_result(mech, result, out_dir=tmp_path, robustness=runs,
                                  stem="example1"), "example1", FIVEBAR_FIGURES)


def test_start_and_goal_lie_in_the_shaded_input_region(ex1_result):
    for q in (ex1_result.q_paper[0], ex1_result.q_paper[-1]):
        mode = fb.output_mode(q, atol=1e-6)
        grid = np.meshgrid(q[0] + np.linspace(-0.02, 0.02, 3), q[1] + np.linspace(-0.02, 0.02, 3))
        assert plots.reachable_mask(*grid, mode).all(), mode
        others = set(MODES) - {fb.output_mode(s) for s in fb.forward_kinematics_all(q[0], q[1])}
        assert others  # two branches at most: some mode is not reachable here
        for m in others:
            assert not plots.reachable_mask(q[0], q[1], m)
        P = fb.end_effector(q)
        assert plots.workspace_mask(P[0], P[1], mode)
    # start (0, 0) and goal are in different output modes (the switch)
    assert fb.output_mode(ex1_result.q_paper[0]) != fb.output_mode(ex1_result.q_paper[-1])


def test_reachable_mask_matches_forward_kinematics():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-2 * np.pi, 2 * np.pi, (600, 2))
    mask = {m: plots.reachable_mask(pts[:, 0], pts[:, 1], m) for m in MODES}
    checked = empty = 0
    for i, (phi, psi) in enumerate(pts):
        sols = fb.forward_kinematics_all(phi, psi)
        if any(min(abs(v) for v in fb.output_mode_measures(s)) < 1e-6 for s in sols):
            continue
        want = {fb.output_mode(s) for s in sols}
        empty += not sols
        for m in MODES:
            assert mask[m][i] == (m in want), (phi, psi, m, want)
        checked += 1
    assert checked > 500 and 50 < empty < checked - 50


def test_workspace_mask_matches_inverse_kinematics():
    rng = np.random.default_rng(1)
    pts = rng.uniform(-0.18, 0.18, (600, 2))
    mask = {m: plots.workspace_mask(pts[:, 0], pts[:, 1], m) for m in MODES}
    counts = dict.fromkeys(MODES, 0)
    for i, P in enumerate(pts):
        sols = fb.inverse_kinematics(P)
        want = {fb.output_mode(s) for s in sols}
        for m in MODES:
            assert mask[m][i] == (m in want), (P, m, want)
            counts[m] += m in want
    assert all(50 < c < 550 for c in counts.values()), counts


def test_joule_energy_curve_is_the_objective(ex1_result):
    t, e = plots.joule_energy_curve(ex1_result)
    assert t.shape == e.shape and e[0] == 0.0 and np.all(np.diff(e) >= 0)
    assert e[-1] == pytest.approx(ex1_result.summary["joule_energy_J"], rel=1e-9)


def test_other_mechanism_gets_torques_and_thermal_only(fourbar_file, tmp_path):
    mech = Mechanism.from_urdf(fourbar_file())
    n, nc = 10, 3
    t = np.linspace(0.0, 1.0, n + 1)
    tp = t[:-1, None] + np.diff(t)[:, None] * np.array([0.155, 0.645, 1.0])
    arrays = {"t": t, "q": np.zeros((n + 1, mech.nv)), "tau": np.sin(t)[:, None],
              "t_points": tp, "tau_points": np.sin(tp)[..., None],
              "X_points": np.zeros((n, nc, 2 * mech.nv))}
    result = TrajectoryResult(arrays, {"mechanism": "fourbar", "crossings_s": {"x": [0.5]}})
    with pytest.raises(ProblemError, match="out_dir"):
        plots.plot_result(mech, result)
    check_files(plots.plot_result(mech, result, out_dir=tmp_path), "fourbar",
                ("torques", "thermal"))


def test_tracking_runs_are_drawn_until_settling(mech, ex1_result, tmp_path):
    from fivebar_pin.simulate import TrackingRun, PIGains

    t = np.linspace(0.0, 2.0, 41)
    run = TrackingRun(t, np.zeros((41, 4)), np.zeros((41, 4)), np.zeros((41, 2)),
                      np.linspace(0.0, 0.2, 41), True, 1.7, 0.17, "settled", 0.0, (0.0, 0.0),
                      PIGains(), np.zeros(2), 0.0, 0.05)
    assert plots._run_curve(run)[2] == 1.7
    fig = plots._thermal_figure(ex1_result, {"++": run})
    line = next(ln for ln in fig.axes[0].lines if "++" in ln.get_label())
    assert line.get_xdata().max() == pytest.approx(1.7)
    assert "T_{ss}" in line.get_label() and "0.1700 J" in line.get_label()
    with pytest.raises(ProblemError, match="time series"):
        plots._thermal_figure(ex1_result, {"++": {"settling_time_s": 1.7}})


def test_cli_plot_with_robustness_runs(tmp_path, capsys):
    """plot --robustness simulates the disturbed PI runs and draws them in the thermal
    figure (Fig. 6); every figure is still written."""
    from fivebar_pin import cli

    assert cli.main(["switch", "--example", "1", "--N", "10", "--out", str(tmp_path),
                     "--quiet"]) == 0
    capsys.readouterr()
    code = cli.main(["plot", str(tmp_path / "example1.npz"), "--robustness", "--kd", "0.05",
                     "--ki", "0.01"])
    out = capsys.readouterr().out
    assert code == 0
    assert out.count("wrote") == 8 and (tmp_path / "example1_thermal.png").stat().st_size > 10_000


@pytest.mark.parametrize("gains, named", [(["--kd", "0.1"], "--kd: only the PI runs of "
                                           "--robustness use it"),
                                          (["--kp", "2", "--joint-damping", "0.01"],
                                           "--kp, --joint-damping: only the PI runs of "
                                           "--robustness use them")])
def test_cli_plot_refuses_gains_without_robustness(tmp_path, capsys, gains, named):
    """The audit: `plot RESULT --kd 0.1` exited 0 and drew no PI run (the gains ignored)."""
    from fivebar_pin import cli

    assert cli.main(["switch", "--example", "1", "--N", "10", "--out", str(tmp_path),
                     "--quiet"]) == 0
    capsys.readouterr()
    code = cli.main(["plot", str(tmp_path / "example1.npz"), *gains])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and named in err[0], err
    assert not list(tmp_path.glob("*.png"))

"""Bad input to the library's API is a ProblemError (a FivebarPinError, also a ValueError)
whose message names the argument and the value: never a TypeError, AttributeError or
IndexError from numpy, CasADi or Pinocchio, and never a silently wrong result.

Covers TranscriptionSettings, SolverOptions (and IPOPT options CasADi refuses), SwitchProblem,
plan_switch's arguments, simulate_tracking / robustness_study (their arguments and the
result's R/Kt^2). One solve: Example 1 on N = 10 with R/Kt^2 = 2 (module fixture, ~2 s).
"""

from __future__ import annotations

import contextlib

import numpy as np
import pytest

from conftest import example1_problem

from fivebar_pin.checks import check_flag, check_integer, check_number, describe_value
from fivebar_pin.errors import FivebarPinError, ProblemError, ResultFileError
from fivebar_pin.examples import example_configurations
from fivebar_pin.mechanism import Mechanism
from fivebar_pin.ocp.guess import Guess
from fivebar_pin.ocp.problem import SwitchProblem
from fivebar_pin.ocp.solve import SolverOptions, refused_extra, solve_nlp
from fivebar_pin.ocp.transcription import CollocationNLP, Method, TranscriptionSettings
from fivebar_pin.planner import plan_switch
from fivebar_pin.result import TrajectoryResult
from fivebar_pin.simulate import (PIGains, optimal_thermal_loss, result_joule_coefficient,
                                  robustness_study, simulate_tracking)

T = 1.5
COEF = 2.0  # R/Kt^2 of the fixture's problem


def case(value, *texts: str):
    """A parametrize entry: the argument(s) and the texts the message must contain."""
    return pytest.param(value, texts, id=" ".join(texts)[:60])


@contextlib.contextmanager
def raises(argument: str, *also: str):
    """pytest.raises(ProblemError) whose one-line message names ``argument`` (and contains
    each of ``also``)."""
    with pytest.raises(ProblemError) as info:
        yield info
    message = str(info.value)
    assert "\n" not in message, message
    for text in (argument, *also):
        assert text in message, f"{text!r} not in {message!r}"


@pytest.fixture(scope="module")
def x_goal(mech):
    return np.r_[example_configurations(mech)["example1_q_F"].q, np.zeros(mech.nv)]


@pytest.fixture(scope="module")
def problem(mech, x_goal):
    return SwitchProblem(mech, np.zeros(2 * mech.nv), x_goal, T, joule_coefficient=COEF)


@pytest.fixture(scope="module")
def planned(problem):
    """Example 1, N = 10, R/Kt^2 = 2: accepted."""
    result = plan_switch(problem, TranscriptionSettings(N=10), quiet=True)
    assert result.accepted, result.summary["rejection_reasons"]
    assert result.summary["settings"]["joule_coefficient"] == COEF
    return result


@pytest.fixture(scope="module")
def tiny_nlp(mech, x_goal):
    return CollocationNLP(SwitchProblem(mech, np.zeros(2 * mech.nv), x_goal, T),
                          TranscriptionSettings(N=2))


# ---------------------------------------------------------------------- the error types
def test_problem_error_is_a_library_error_and_a_value_error():
    """``except FivebarPinError`` and the older ``except ValueError`` both catch it."""
    assert issubclass(ProblemError, FivebarPinError) and issubclass(ProblemError, ValueError)
    for make in (lambda: TranscriptionSettings(N=0), lambda: SolverOptions(tol=0)):
        with pytest.raises(FivebarPinError):
            make()
        try:
            make()
        except ValueError as exc:  # what cli.py and older callers catch
            assert isinstance(exc, ProblemError)


@pytest.mark.parametrize("value, ok", [
    (1, True), (2.5, True), (np.float32(0.5), True), (np.int64(3), True), (np.float64(1), True),
    (True, False), (np.bool_(True), False), ("1", False), (None, False), (1j, False),
    (np.array(1.5), False), (np.array([1.5]), False), ([1.5], False), (0, False), (-1, False),
    (float("nan"), False), (float("inf"), False)])
def test_check_number(value, ok):
    if ok:
        assert check_number("x", value) == float(value)
        assert type(check_number("x", value)) is float
    else:
        with raises("x must be a positive number", describe_value(value)):
            check_number("x", value)


def test_check_integer_and_flag():
    assert check_integer("n", np.int32(4), 1) == 4
    for bad in (2.0, True, "3", None, 0):
        with raises("n must be an integer >= 1"):
            check_integer("n", bad, 1)
    assert check_flag("f", np.bool_(False)) is False
    for bad in ("no", 0, 1, None):
        with raises("f must be True or False", repr(bad)):
            check_flag("f", bad)


# ---------------------------------------------------------------------- TranscriptionSettings
@pytest.mark.parametrize("kwargs, named", [
    case(dict(N=0), "N=0"), case(dict(N=-3), "N=-3"), case(dict(N=10.0), "N must be an integer"),
    case(dict(N="10"), "N must be an integer"), case(dict(N=True), "N must be an integer"),
    case(dict(Nc=None), "Nc must be an integer"), case(dict(Nc=11), "Nc=11"),
    case(dict(method="projection"), "method must be a Method"),
    case(dict(scheme="radau"), "scheme a CollocationScheme"),
    case(dict(jump_bound=0), "jump_bound"), case(dict(jump_bound=True), "jump_bound"),
    case(dict(jump_bound="1e-4"), "jump_bound"), case(dict(length_scale=float("nan")), "length_scale"),
    case(dict(project_points="yes"), "project_points"), case(dict(project_points=1), "project_points"),
    case(dict(project_points=True, method=Method.PLAIN), "project_points"),
    case(dict(baumgarte_alpha=-1), "baumgarte_alpha"), case(dict(baumgarte_beta=None), "baumgarte_beta"),
])
def test_transcription_settings_refuse_bad_values(kwargs, named):
    with raises(*named):
        TranscriptionSettings(**kwargs)


@pytest.mark.parametrize("method", [Method.PROJECTION, Method.PLAIN, Method.LOCAL])
def test_baumgarte_gains_with_another_method_are_refused(method):
    """TranscriptionSettings(method=LOCAL, baumgarte_alpha=50) had been accepted, and the
    gains silently ignored: only the command line refused them."""
    with raises("baumgarte_alpha=50, baumgarte_beta=0.5", f"not {method.value}",
                "Method.BAUMGARTE"):
        TranscriptionSettings(method=method, baumgarte_alpha=50)
    with raises("baumgarte_alpha=2, baumgarte_beta=0"):
        TranscriptionSettings(method=method, baumgarte_beta=0)
    s = TranscriptionSettings(method=method, baumgarte_alpha=2.0, baumgarte_beta=0.5)
    assert s.gains() == {}  # the defaults: nothing to refuse, nothing recorded
    assert TranscriptionSettings(method=Method.BAUMGARTE, baumgarte_alpha=50).gains() == {
        "baumgarte_alpha": 50.0, "baumgarte_beta": 0.5}


def test_compare_uses_the_gains_for_the_baumgarte_row_only(mech, monkeypatch):
    """compare() reuses one settings object for every method: the baumgarte row gets its
    gains (and records them), the others the defaults, which they do not use."""
    import fivebar_pin.compare as cmp
    import fivebar_pin.planner as planner

    seen = []

    def fake_plan(problem, settings, **kw):
        seen.append(settings)
        raise ProblemError("not solved here")

    monkeypatch.setattr(planner, "plan_switch", fake_plan)
    rows = cmp.compare(example1_problem(mech), ["projection", "baumgarte", "local"],
                       TranscriptionSettings(method=Method.BAUMGARTE, N=10,
                                             baumgarte_alpha=50, baumgarte_beta=25))
    assert [s.method for s in seen] == [Method.PROJECTION, Method.BAUMGARTE, Method.LOCAL]
    assert [(s.baumgarte_alpha, s.baumgarte_beta) for s in seen] == [(2.0, 0.5), (50.0, 25.0),
                                                                    (2.0, 0.5)]
    assert [r.get("baumgarte_alpha") for r in rows] == [None, 50.0, None]


def test_transcription_settings_take_numpy_scalars_as_plain_numbers():
    s = TranscriptionSettings(N=np.int64(10), Nc=np.int32(3), jump_bound=np.float32(1e-3),
                              length_scale=np.float64(0.05), project_points=np.bool_(False))
    assert (s.N, s.Nc) == (10, 3) and type(s.N) is int and type(s.Nc) is int
    assert type(s.jump_bound) is float and s.jump_bound == pytest.approx(1e-3)
    assert s.project_points is False


# ---------------------------------------------------------------------- SolverOptions
@pytest.mark.parametrize("kwargs, named", [
    case(dict(tol=0), "tol"), case(dict(tol=True), "tol must be a positive number, got True"),
    case(dict(tol="1e-8"), "tol"), case(dict(constr_viol_tol=float("inf")), "constr_viol_tol"),
    case(dict(max_iter=-1), "max_iter"), case(dict(max_iter=1.5), "max_iter"),
    case(dict(max_iter=True), "max_iter"), case(dict(hessian="bfgs"), "hessian"),
    case(dict(hessian=None), "hessian"), case(dict(linear_solver="ma27"), "linear_solver"),
    case(dict(objective_scaling="auto"), "objective_scaling"),
    case(dict(objective_scaling=True), "objective_scaling"),
    case(dict(max_wall_time=0), "max_wall_time"), case(dict(max_wall_time="5"), "max_wall_time"),
    case(dict(progress="no"), "progress must be True or False, got 'no'"),
    case(dict(fast_step=1), "fast_step"),
    case(dict(extra=None), "extra must be a mapping", "None"),
    case(dict(extra=[1]), "extra must be a mapping", "[1]"),
    case(dict(extra="mu_init=1e-4"), "extra must be a mapping"),
    case(dict(extra={1: 2}), "extra", "1"),
    case(dict(extra={"mu_init": None}), "extra['mu_init']", "None"),
    case(dict(extra={"mu_init": [1e-4]}), "extra['mu_init']"),
    case(dict(extra={"warm_start_init_point": True}), "extra['warm_start_init_point']", "'yes'"),
])
def test_solver_options_refuse_bad_values(kwargs, named):
    with raises(*named):
        SolverOptions(**kwargs)


def test_solver_options_normalise_numpy_values_and_copy_extra():
    extra = {"mu_init": np.float32(1e-4), "max_soc": np.int64(2), "mu_strategy": "adaptive"}
    o = SolverOptions(tol=np.float32(1e-6), max_iter=np.int64(50), extra=extra)
    assert type(o.tol) is float and o.max_iter == 50 and type(o.max_iter) is int
    assert o.extra == {"mu_init": pytest.approx(1e-4), "max_soc": 2, "mu_strategy": "adaptive"}
    assert type(o.extra["mu_init"]) is float and type(o.extra["max_soc"]) is int
    extra["mu_init"] = "changed"
    assert o.extra["mu_init"] == pytest.approx(1e-4)  # a copy, not the caller's dict


@pytest.mark.parametrize("extra, named", [
    case({"bogus_option": 1}, "'bogus_option'"),
    case({"tol": "abc"}, "tol='abc'", "a number"),
    case({"max_iter": "x"}, "max_iter='x'", "an integer"),
    case({"mu_strategy": 3}, "mu_strategy=3", "a string"),
    case({"mu_init": 1e-3, "mu_strategy": "nonsense"}, "mu_strategy='nonsense'", "valid settings"),
    case({"mu_init": 1e-3, "bound_push": "far"}, "bound_push='far'", "a number"),
])
def test_ipopt_options_casadi_refuses_are_named(tiny_nlp, extra, named):
    """An unknown IPOPT option or a value of the wrong type in extra: CasADi's RuntimeError
    at nlpsol creation becomes a one-line ProblemError naming the option."""
    with raises("SolverOptions extra", *named):
        solve_nlp(tiny_nlp, np.zeros(tiny_nlp.layout.nw),
                  SolverOptions(progress=False, extra=extra))


def test_an_error_unrelated_to_extra_is_not_rewritten():
    assert refused_extra({}, "some internal CasADi error") is None
    assert refused_extra({"mu_init": 1e-3, "tol": 1e-6}, "some internal CasADi error") is None


# ---------------------------------------------------------------------- SwitchProblem
def _problem_kwargs(mech, x_goal, **changes):
    kw = dict(mechanism=mech, x_start=np.zeros(2 * mech.nv), x_goal=x_goal, horizon=T)
    kw.update(changes)
    return kw


@pytest.mark.parametrize("changes, named", [
    case(dict(mechanism=None), "mechanism must be a Mechanism"),
    case(dict(mechanism="models/fivebar.urdf"), "mechanism must be a Mechanism"),
    case(dict(x_start=None), "x_start must be a vector of 2 nv = 8", "None"),
    case(dict(x_start="abc"), "x_start", "'abc'"),
    case(dict(x_start={"a": 1}), "x_start", "dict"),
    case(dict(x_start=0.0), "x_start", "scalar"),
    case(dict(x_start=np.zeros(4)), "x_start has 4 entries"),
    case(dict(x_start=np.zeros((2, 4))), "x_start", "shape (2, 4)"),
    case(dict(x_start=np.zeros((1, 8))), "x_start", "shape (1, 8)"),
    case(dict(x_start=np.zeros(8, complex)), "x_start", "complex"),
    case(dict(x_start=np.zeros(8, bool)), "x_start", "booleans"),
    case(dict(x_start=["0"] * 8), "x_start", "strings"),
    case(dict(x_start=[0.0] * 7 + [None]), "x_start"),
    case(dict(horizon=np.array([1.5])), "horizon", "shape (1,)"),
    case(dict(horizon=True), "horizon", "True"),
    case(dict(horizon="1.5"), "horizon", "'1.5'"),
    case(dict(horizon=None), "horizon", "None"),
    case(dict(horizon=[1.5]), "horizon", "[1.5]"),
    case(dict(horizon=1.5 + 0j), "horizon"),
    case(dict(joule_coefficient="1"), "joule_coefficient", "'1'"),
    case(dict(joule_coefficient=None), "joule_coefficient", "None"),
    case(dict(joule_coefficient=0), "joule_coefficient", "0"),
    case(dict(torque_bound=[1, 2]), "torque_bound", "[1, 2]"),
    case(dict(torque_bound="1"), "torque_bound", "'1'"),
    case(dict(velocity_bound="x"), "velocity_bound", "'x'"),
    case(dict(velocity_bound=True), "velocity_bound", "True"),
    case(dict(use_model_limits="no"), "use_model_limits", "'no'"),
    case(dict(use_model_limits=None), "use_model_limits", "None"),
    case(dict(objective="time", horizon_bounds=2), "horizon_bounds", "2"),
    case(dict(objective="time", horizon_bounds=(1, 2, 3)), "horizon_bounds", "(1, 2, 3)"),
    case(dict(objective="time", horizon_bounds="ab"), "horizon_bounds", "'ab'"),
])
def test_switch_problem_refuses_bad_values(mech, x_goal, changes, named):
    with raises(*named):
        SwitchProblem(**_problem_kwargs(mech, x_goal, **changes))


def test_switch_problem_normalises_good_values(mech, x_goal):
    p = SwitchProblem(mech, [0] * 8, np.array(list(x_goal), dtype=object), np.float32(1.5),
                      torque_bound=np.int64(5), use_model_limits=np.bool_(True))
    assert type(p.horizon) is float and p.horizon == 1.5 and p.torque_bound == 5.0
    assert p.x_start.dtype == float and p.x_goal.dtype == float and p.use_model_limits is True


# ---------------------------------------------------------------------- plan_switch
@pytest.mark.parametrize("kwargs, named", [
    case(dict(settings="N=10"), "settings must be a TranscriptionSettings", "'N=10'"),
    case(dict(settings={"N": 10}), "settings must be a TranscriptionSettings", "dict"),
    case(dict(options={"tol": 1e-6}), "options must be a SolverOptions", "dict"),
    case(dict(time_limit_s="5"), "time_limit_s", "'5'"),
    case(dict(time_limit_s=0), "time_limit_s", "0"),
    case(dict(time_limit_s=True), "time_limit_s", "True"),
    case(dict(coarse_to_fine=2.5), "coarse_to_fine", "2.5"),
    case(dict(coarse_to_fine="x"), "coarse_to_fine", "'x'"),
    case(dict(coarse_to_fine=-5), "coarse_to_fine", "-5"),
    case(dict(coarse_to_fine=0), "coarse_to_fine", "0"),
    case(dict(coarse_to_fine=10), "coarse_to_fine", "1..9 (N = 10)"),
    case(dict(coarse_to_fine=100), "coarse_to_fine", "100"),
    case(dict(coarse_to_fine=True), "coarse_to_fine", "True"),
    case(dict(quiet="yes"), "quiet", "'yes'"),
    case(dict(continuation=None), "continuation", "None"),
    case(dict(raise_on_failure=1), "raise_on_failure", "1"),
])
def test_plan_switch_refuses_bad_arguments_before_building(problem, kwargs, named):
    kwargs = {"settings": TranscriptionSettings(N=10), "quiet": True, **kwargs}
    with raises(*named):
        plan_switch(problem, **kwargs)


@pytest.mark.parametrize("bad", [None, "problem", 3])
def test_plan_switch_refuses_a_problem_that_is_not_one(bad):
    with raises("problem must be a SwitchProblem"):
        plan_switch(bad, TranscriptionSettings(N=10), quiet=True)


def test_plan_switch_refuses_guesses_that_do_not_fit(problem, tiny_nlp):
    """A guess callable returning None, or a Guess of another grid's length: ProblemError
    once the NLP is built (N = 2: only the build, no solve)."""
    settings = TranscriptionSettings(N=2)
    def nothing(nlp):
        return None
    with raises("guess: the callable 'nothing' returned None, not a Guess"):
        plan_switch(problem, settings, nothing, quiet=True)
    short = Guess(np.zeros(tiny_nlp.layout.nw - 5), "warm")
    with raises("guess", f"{tiny_nlp.layout.nw} real decision variables"):
        plan_switch(problem, settings, short, quiet=True)
    with raises("guess", "returned"):
        plan_switch(problem, settings, lambda nlp: short, quiet=True)


# ---------------------------------------------------------------------- simulate_tracking
def test_the_results_joule_coefficient_is_used(mech, planned):
    """R/Kt^2 = 2 is read from summary["settings"] (where plan_switch writes it): the
    open-loop run's thermal loss is 2x that of the same run with R/Kt^2 = 1 (it was 1x),
    and on a fine step (h/100) it is the optimum's Joule energy E* to the step's first-order
    discretisation error (measured 1.7e-3 relative; the simulator integrates the
    zero-order-held torque with the rectangle rule, E* is the collocation quadrature)."""
    assert result_joule_coefficient(planned) == COEF
    e_opt = planned.summary["joule_energy_J"]
    h = T / 10 / 100
    kw = dict(control=False, t_max=T, step=h, diverge_rad=10.0)
    run = simulate_tracking(mech, planned, np.zeros(2), **kw)
    unit = simulate_tracking(mech, planned, np.zeros(2), joule_coefficient=1.0, **kw)
    assert run.thermal_loss_J == pytest.approx(COEF * unit.thermal_loss_J, rel=1e-13)
    assert np.allclose(run.thermal_energy, COEF * h * np.cumsum(np.sum(run.tau ** 2, 1)),
                       rtol=1e-13, atol=0)
    before_T = run.thermal_energy[np.searchsorted(run.t, T - h / 2) - 1]  # steps in [0, T)
    assert before_T == pytest.approx(e_opt, rel=5e-3)
    assert optimal_thermal_loss(planned) == (e_opt, "summary")
    assert optimal_thermal_loss(planned, 1.0)[0] == pytest.approx(e_opt / COEF, rel=1e-15)


def test_robustness_study_uses_the_results_joule_coefficient(mech, planned):
    """worst / optimal thermal loss scale together with R/Kt^2 (t_max = T: a short run)."""
    own = robustness_study(mech, planned, t_max=T)
    unit = robustness_study(mech, planned, t_max=T, joule_coefficient=1.0)
    assert own["worst_thermal_loss_J"] == pytest.approx(COEF * unit["worst_thermal_loss_J"],
                                                        rel=1e-12)
    assert own["optimal_thermal_loss_J"] == planned.summary["joule_energy_J"]
    assert own["optimal_thermal_loss_J"] == pytest.approx(
        COEF * unit["optimal_thermal_loss_J"], rel=1e-15)


def test_a_result_without_the_coefficient_uses_the_default(mech, planned):
    """An older result file with no settings.joule_coefficient: R/Kt^2 = 1, as documented;
    a recorded value that is not a positive number is a bad result file."""
    settings = {k: v for k, v in planned.summary["settings"].items() if k != "joule_coefficient"}
    old = TrajectoryResult(planned.arrays, {**planned.summary, "settings": settings})
    assert result_joule_coefficient(old) == 1.0
    kw = dict(control=False, t_max=0.3)
    assert simulate_tracking(mech, old, np.zeros(2), **kw).thermal_loss_J == pytest.approx(
        simulate_tracking(mech, planned, np.zeros(2), **kw).thermal_loss_J / COEF, rel=1e-13)
    for bad in (0, -1.0, "2", float("nan")):
        broken = TrajectoryResult(planned.arrays, {**planned.summary, "settings": {
            **settings, "joule_coefficient": bad}})
        with pytest.raises(ResultFileError, match="joule_coefficient"):
            result_joule_coefficient(broken)


@pytest.mark.parametrize("kwargs, named", [
    case(dict(disturbance=np.array([0.05])), "disturbance must be 2 finite torques", "[0.05]"),
    case(dict(disturbance=0.05), "disturbance", "scalar 0.05"),
    case(dict(disturbance=[0.1, 0.2, 0.3]), "disturbance", "[0.1, 0.2, 0.3]"),
    case(dict(disturbance=np.zeros((2, 1))), "disturbance", "shape (2, 1)"),
    case(dict(disturbance=np.array([np.nan, 0.0])), "disturbance", "nan", "NaN or inf"),
    case(dict(disturbance=[np.inf, 0.0]), "disturbance", "inf"),
    case(dict(disturbance=None), "disturbance", "None"),
    case(dict(disturbance=["a", "b"]), "disturbance", "'a'"),
    case(dict(disturbance=[1j, 0]), "disturbance", "complex"),
    case(dict(step=-0.1), "step", "-0.1"), case(dict(step=0), "step", "0"),
    case(dict(step="0.1"), "step", "'0.1'"),
    case(dict(t_max=-1), "t_max", "-1"), case(dict(t_max=0.0), "t_max", "0.0"),
    case(dict(settle_band_deg=-1), "settle_band_deg", "-1"),
    case(dict(stop_band_deg=0), "stop_band_deg", "0"),
    case(dict(joint_damping=-0.1), "joint_damping", "-0.1"),
    case(dict(max_substep=0), "max_substep", "0"),
    case(dict(dwell_s=-1), "dwell_s", "-1"),
    case(dict(diverge_rad=float("nan")), "diverge_rad", "nan"),
    case(dict(joule_coefficient=0), "joule_coefficient", "0"),
    case(dict(joule_coefficient="2"), "joule_coefficient", "'2'"),
    case(dict(dynamics="mujoco"), "dynamics", "'mujoco'"),
    case(dict(control="no"), "control", "'no'"),
    case(dict(feedforward=0), "feedforward", "0"),
    case(dict(gains={"kp": 1}), "gains must be a PIGains", "dict"),
    case(dict(symbolic="sym"), "symbolic", "'sym'"),
])
def test_simulate_tracking_refuses_bad_arguments(mech, planned, kwargs, named):
    kwargs = {"disturbance": np.zeros(2), **kwargs}
    with raises(*named):
        simulate_tracking(mech, planned, **kwargs)


def test_simulate_tracking_checks_mechanism_and_result(mech, planned):
    with raises("mechanism must be a Mechanism", "None"):
        simulate_tracking(None, planned, np.zeros(2))
    with raises("result must be a TrajectoryResult", "'results/ex1'"):
        simulate_tracking(mech, "results/ex1", np.zeros(2))
    wide = Mechanism.from_file("models/fivebar_wide.urdf")
    with pytest.raises(ResultFileError, match="another mechanism"):
        simulate_tracking(wide, planned, np.zeros(2))  # was: a NaN state "at a singularity"


def test_simulate_tracking_copies_the_disturbance(mech, planned):
    d = np.array([0.01, -0.02])
    run = simulate_tracking(mech, planned, d, t_max=0.3)
    d[:] = 5.0
    assert run.disturbance.tolist() == [0.01, -0.02]
    run_list = simulate_tracking(mech, planned, [0.01, -0.02], t_max=0.3)
    assert np.array_equal(run_list.tau, run.tau)


def test_robustness_study_refuses_bad_arguments(mech, planned):
    with raises("mechanism must be a Mechanism"):
        robustness_study(None, planned)
    with raises("result must be a TrajectoryResult"):
        robustness_study(mech, None)
    with raises("unknown keyword argument", "foo"):
        robustness_study(mech, planned, foo=1)
    with raises("fraction", "-0.1"):
        robustness_study(mech, planned, fraction=-0.1)
    with raises("gains must be a PIGains"):
        robustness_study(mech, planned, gains={"kp": 1})
    with raises("PI gain kp", "True"):
        PIGains(kp=True)
    assert PIGains(kp=np.float32(2.0)).kp == 2.0

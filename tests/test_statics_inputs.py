"""Input handling of the generic statics report and of assembly by continuation on the 3-RRR
(models/three_rrr.urdf, three actuated joints A1 A2 A3, reference configuration q = 0).

- An unknown --end-effector is bad input (exit 2, one line) with and without redundant
  actuation (the redundant path used to skip the check and exit 0).
- An unreachable --to-actuated / --actuated-q names the target as given and how far the
  continuation got (it used to name an intermediate continuation step as "the independent
  coordinates").
- "output singular: None" says why it is not evaluated.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fivebar_pin import cli
from fivebar_pin.assembly import Assembler, ContinuationError, format_vector
from fivebar_pin.dynamics import SymbolicDynamics
from fivebar_pin.mechanism import Mechanism

THREE_RRR = Path(__file__).resolve().parents[1] / "models" / "three_rrr.urdf"


def run(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def rrr():
    mech = Mechanism.from_urdf(THREE_RRR)
    return mech, Assembler(SymbolicDynamics(mech))


@pytest.mark.parametrize("actuated", [[], ["--actuated", "A1", "A2", "A3", "B1"]],
                         ids=["3 actuators", "4 actuators (redundant)"])
def test_unknown_end_effector_is_bad_input_on_every_path(capsys, actuated):
    code, out, err = run(capsys, "statics", "--urdf", THREE_RRR, *actuated,
                         "--end-effector", "nope")
    assert code == 2 and out == "", (code, out)
    assert err.startswith('fivebar-pin statics: error: three_rrr: no frame named "nope"')
    assert len(err.strip().splitlines()) == 1


def test_redundant_statics_with_a_frame_say_the_output_test_is_not_done(capsys):
    code, out, err = run(capsys, "statics", "--urdf", THREE_RRR, "--actuated", "A1", "A2",
                         "A3", "B1", "--end-effector", "end_effector")
    assert code == 0, err
    assert ("output singular: None (not evaluated under redundant actuation, 4 actuators for "
            "3 degrees of freedom)") in out.splitlines()


def test_output_singular_none_says_why(capsys):
    """3 actuators, but the output test takes the frame's position along the loop's 2
    in-plane directions: the printed line gives the JSON's output_note beside None."""
    code, out, err = run(capsys, "statics", "--urdf", THREE_RRR, "--end-effector",
                         "end_effector")
    assert code == 0, err
    (line,) = [ln for ln in out.splitlines() if ln.startswith("output singular")]
    assert line.startswith("output singular: None (not evaluated: 3 actuators but 2 output "
                           "coordinates")


def test_continuation_reports_the_target_and_how_far_it_got(rrr):
    """From q = 0 to [2, 2, 2]: 64 continuation steps of 2/64 rad; step 3 (0.09375) fails,
    so the continuation reached 2 * 2/64 = 0.0625 per joint, which assembles (closure
    residual < 1e-12 m)."""
    mech, asm = rrr
    q0 = mech.neutral()
    with pytest.raises(ContinuationError) as info:
        asm.assemble([2.0, 2.0, 2.0], q0, what="--to-actuated")
    exc = info.value
    np.testing.assert_allclose(exc.reached, [0.0625] * 3, rtol=0, atol=1e-15)
    np.testing.assert_allclose(exc.target, [2.0] * 3, rtol=0, atol=0)
    assert exc.fraction == pytest.approx(2 / 64, abs=1e-15)
    msg = str(exc)
    assert msg.startswith("--to-actuated [2, 2, 2]: not reachable on this branch (the "
                          "continuation from [0.0000, 0.0000, 0.0000] reached "
                          "[0.0625, 0.0625, 0.0625], 3 % of the way, and stopped: ")
    assert "the independent coordinates [0.0938" not in msg
    rep = asm.assemble(exc.reached, q0)
    assert np.max(np.abs(mech.closure_residual(rep.q))) < 1e-12
    with pytest.raises(ContinuationError, match=r"^independent coordinates \(A1, A2, A3\) = "
                                                r"\[2, 2, 2\]: not reachable on this branch"):
        asm.assemble([2.0, 2.0, 2.0], q0)


def test_switch_to_actuated_names_the_given_target(capsys, tmp_path):
    code, out, err = run(capsys, "switch", "--urdf", THREE_RRR, "--to-actuated", "2", "2",
                         "2", "--out", tmp_path)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "--to-actuated [2, 2, 2]: not reachable on this branch" in err  # the option too
    assert "reached [0.0625, 0.0625, 0.0625]" in err
    assert "the independent coordinates [0.0938, 0.0938, 0.0938] are not reachable" not in err


def test_statics_actuated_q_names_the_option_and_the_reached_value(capsys, rrr):
    mech, asm = rrr
    with pytest.raises(ContinuationError) as info:
        asm.assemble([0.2, -0.1, 0.3], mech.neutral())
    reached = info.value.reached
    np.testing.assert_allclose(reached / np.array([0.2, -0.1, 0.3]), info.value.fraction,
                               rtol=1e-12)
    code, out, err = run(capsys, "statics", "--urdf", THREE_RRR, "--actuated-q", "0.2",
                         "-0.1", "0.3")
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    assert err.startswith("fivebar-pin statics: error: three_rrr: cannot assemble at actuated "
                          "coordinates [0.2, -0.1, 0.3] (--actuated-q): not reachable on this "
                          "branch (the continuation from [0.0000, 0.0000, 0.0000] reached "
                          f"{format_vector(reached)}, ")


def test_paper_table_says_when_the_dynamics_are_not_the_papers(capsys):
    """The five-bar's table prints the paper's W_IF and power drop beside ours; under
    another gravity (here normal to the plane: no holding torque) they are another model's
    figures, and the table says so; with the paper's own, it does not."""
    code, out, _ = run(capsys, "statics", "--gravity", "0", "0", "-9.81")
    assert code == 0 and "W_IF: example 1 0.0000 J (paper 0.062)" in out
    assert "not the paper's dynamics, so its figures are not comparable: gravity" in out
    code, out, _ = run(capsys, "statics")
    assert code == 0 and "W_IF: example 1 0.0499 J" in out and "not the paper's" not in out


FOURBAR = Path(__file__).resolve().parents[1] / "models" / "fourbar.urdf"


def _fourbar_with_limits(tmp_path, crank: str) -> Path:
    """models/fourbar.urdf with the crank's <limit> replaced by ``crank``."""
    text = FOURBAR.read_text()
    old = '<limit lower="-1e3" upper="1e3" effort="10" velocity="100"/>'
    assert text.count(old) == 3
    path = tmp_path / "fourbar_limits.urdf"
    path.write_text(text.replace(old, crank, 1))  # the first one is the crank's
    return path


def test_statics_names_the_limits_its_pose_and_torques_break(tmp_path, capsys):
    """The audit: a crank whose effort limit is 0.001 N m printed a holding torque of
    -0.01312 N m, and a <limit> without lower/upper (URDF's range [0, 0]) a configuration
    outside it, both without a word. Statics still reports the numbers (they size a motor),
    and names each limit it breaks; the ratio is computed from the printed torque."""
    weak = _fourbar_with_limits(tmp_path, '<limit lower="-1e3" upper="1e3" effort="0.001" '
                                          'velocity="100"/>')
    code, out, err = run(capsys, "statics", "--urdf", weak, "--actuated-q", "1.0", "--json")
    report = json.loads(out)
    assert code == 0
    tau = report["tau"][0]
    assert report["limit_violations"] == [
        f"the holding torque of crank, {tau:.6g}, is {abs(tau) / 0.001:.3g} times its effort "
        "limit 0.001 (the model file's)"]
    assert abs(tau) > 0.01  # measured -0.01312 N m
    locked = _fourbar_with_limits(tmp_path, '<limit effort="10" velocity="100"/>')
    code, out, err = run(capsys, "statics", "--urdf", locked, "--actuated-q", "1.0")
    assert code == 0
    assert ("LIMIT: the configuration: joint crank at 1 is outside its position limits [0, 0] "
            "(the model file's <limit> or range)") in out
    code, out, err = run(capsys, "statics", "--urdf", FOURBAR, "--actuated-q", "1.0", "--json")
    assert code == 0 and json.loads(out)["limit_violations"] == []

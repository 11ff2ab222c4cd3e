"""Serialised dynamics functions on disk (fivebar_pin.disk_cache): a hit reads the function
back without building it and evaluates exactly as the built one; the key follows the
mechanism; a damaged file is rebuilt with a warning; ``off`` writes nothing."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from fivebar_pin import disk_cache
from fivebar_pin.dynamics import SymbolicDynamics
from fivebar_pin.examples import load_fivebar
from fivebar_pin.mechanism import Mechanism


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv(disk_cache.ENV, str(tmp_path / "cache"))
    return tmp_path / "cache" / disk_cache.FUNCTIONS


def _inputs(fun, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.uniform(-1, 1, fun.size_in(i)) for i in range(fun.n_in())]


def _same_values(f, g, seed=0):
    args = _inputs(f, seed)
    for a, b in zip(f(*args) if f.n_out() > 1 else [f(*args)],
                    g(*args) if g.n_out() > 1 else [g(*args)], strict=True):
        np.testing.assert_array_equal(np.array(a), np.array(b))  # bit for bit


@pytest.mark.parametrize("name", ["forward_dynamics_fun", "implicit_dynamics_fun",
                                  "mass_matrix_fun", "energy_fun"])
def test_a_hit_is_read_back_not_built_and_evaluates_identically(cache, name):
    mech = load_fivebar()
    built = getattr(SymbolicDynamics(mech), name)()
    before = disk_cache.function_builds
    again = getattr(SymbolicDynamics(mech), name)()  # a new instance: only the disk has it
    assert disk_cache.function_builds == before
    assert again.name() == built.name() and again.n_instructions() == built.n_instructions()
    _same_values(built, again)
    assert len(list(cache.glob("*.json"))) >= 1


def test_the_key_follows_the_mechanism(cache):
    """The same file with gravity changed is another mechanism: its functions are built,
    not read back, and give other values."""
    path = load_fivebar().source.path
    upright = SymbolicDynamics(Mechanism.from_urdf(path, gravity=(0.0, -9.81, 0.0)))
    tilted = SymbolicDynamics(Mechanism.from_urdf(path, gravity=(0.0, -9.81 * 0.5, 0.0)))
    g1 = upright.gravity_fun()
    before = disk_cache.function_builds
    g2 = tilted.gravity_fun()
    assert disk_cache.function_builds == before + 1
    assert upright.fingerprint != tilted.fingerprint
    q = _inputs(g1)[0]
    np.testing.assert_allclose(np.array(g2(q)), 0.5 * np.array(g1(q)), rtol=1e-12, atol=1e-15)


def test_a_damaged_file_is_rebuilt_with_a_warning(cache):
    mech = load_fivebar()
    SymbolicDynamics(mech).mass_matrix_fun()
    (path,) = [p for p in cache.glob("*.json")
               if json.loads(p.read_text())["name"] == "M"]
    record = json.loads(path.read_text())
    record["serialized"] = record["serialized"][:-40]  # truncated
    path.write_text(json.dumps(record))
    before = disk_cache.function_builds
    with pytest.warns(disk_cache.CacheWarning, match="damaged.*SHA-256"):
        fun = SymbolicDynamics(mech).mass_matrix_fun()
    assert disk_cache.function_builds == before + 1
    assert json.loads(path.read_text())["sha256"] == record["sha256"]  # rewritten intact
    _same_values(fun, SymbolicDynamics(mech).mass_matrix_fun())


def test_off_builds_and_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setenv(disk_cache.ENV, "off")
    before = disk_cache.function_builds
    SymbolicDynamics(load_fivebar()).energy_fun()
    assert disk_cache.function_builds == before  # counted only when a cache is in use
    assert not (tmp_path / "xdg").exists()


def test_an_unwritable_directory_is_a_warning_and_the_function_still_built(tmp_path,
                                                                             monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setenv(disk_cache.ENV, str(blocker))
    with pytest.warns(disk_cache.CacheWarning, match="not writable"):
        fun = SymbolicDynamics(load_fivebar()).energy_fun()
    assert fun.name() == "E"


def test_the_least_recently_used_files_beyond_the_limit_are_deleted(cache):
    """And temporary files of killed writers once they are an hour old."""
    cache.mkdir(parents=True)
    for i in range(5):
        (cache / f"{i:064x}.json").write_text("{}")
        os.utime(cache / f"{i:064x}.json", (1000 + i, 1000 + i))
    (cache / "old.tmp").write_text("")
    os.utime(cache / "old.tmp", (1000, 1000))
    (cache / "fresh.tmp").write_text("")
    disk_cache._prune_functions(cache, limit=3)
    assert sorted(p.name[-6:] for p in cache.glob("*.json")) == \
        ["2.json", "3.json", "4.json"]
    assert sorted(p.name for p in cache.glob("*.tmp")) == ["fresh.tmp"]


def test_a_plan_from_read_back_functions_is_the_same_plan(cache):
    """Example 1 on N = 20 planned twice (new mechanism objects, so the second plan's guess
    and verification read their functions from disk): nothing built the second time, and
    the same trajectory bit for bit, verified alike."""
    from fivebar_pin.examples import example_configurations
    from fivebar_pin.ocp.problem import SwitchProblem
    from fivebar_pin.ocp.transcription import TranscriptionSettings
    from fivebar_pin.planner import plan_switch

    def plan():
        mech = load_fivebar()
        q_f = example_configurations(mech)["example1_q_F"].q
        problem = SwitchProblem(mech, np.zeros(8), np.r_[q_f, np.zeros(4)], horizon=1.5)
        return plan_switch(problem, TranscriptionSettings(N=20), quiet=True)

    first = plan()
    before = disk_cache.function_builds
    second = plan()
    assert disk_cache.function_builds == before
    assert first.accepted and second.accepted
    np.testing.assert_array_equal(second.arrays["w"], first.arrays["w"])
    for key in ("joule_energy_J", "energy_balance_max_J", "resim_max_error_q"):
        assert second.summary[key] == first.summary[key]


def test_the_verifier_functions_are_keyed_by_nodes_and_substeps(cache):
    """The re-simulation depends on the collocation nodes and the RK4 steps: another
    choice of either is built, not read back, and integrates differently."""
    from fivebar_pin.ocp.collocation import CollocationScheme, collocation
    from fivebar_pin.verify import Verifier

    dyn = SymbolicDynamics(load_fivebar())
    radau = collocation(CollocationScheme.RADAU, 4)
    first = Verifier(dyn, radau.tau, radau.w, substeps=20)
    before = disk_cache.function_builds
    again = Verifier(SymbolicDynamics(load_fivebar()), radau.tau, radau.w, substeps=20)
    assert disk_cache.function_builds == before  # both read back
    _same_values(first._resim, again._resim)
    coarser = Verifier(dyn, radau.tau, radau.w, substeps=5)
    legendre = collocation(CollocationScheme.LEGENDRE, 4)
    other_nodes = Verifier(dyn, legendre.tau, legendre.w, substeps=20)
    assert disk_cache.function_builds == before + 2
    args = _inputs(first._resim, seed=1)
    args[2] = np.array(0.05)  # one element of h = 50 ms
    x20 = np.array(first._resim(*args))
    assert not np.array_equal(x20, np.array(coarser._resim(*args)))
    assert not np.array_equal(x20, np.array(other_nodes._resim(*args)))

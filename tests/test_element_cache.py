"""Compiled element functions cached on disk (fivebar_pin.ocp.element_cache).

Every test uses its own temporary cache directory (FIVEBAR_PIN_CACHE or the element_cache
argument), never the user's ~/.cache. Tests that compile need gcc (skipped without one);
the disabled and no-compiler paths run everywhere. One compile is about 2-4 s.
"""

from __future__ import annotations

import json
import os
import shutil
import warnings

import casadi as ca
import numpy as np
import pytest

from fivebar_pin.examples import example_configurations, load_fivebar
from fivebar_pin.ocp import element_cache
from fivebar_pin.ocp.element_cache import ElementCacheWarning
from fivebar_pin.ocp.problem import SwitchProblem
from fivebar_pin.ocp.solve import SolverOptions, solve_nlp
from fivebar_pin.ocp.transcription import CollocationNLP, Method, TranscriptionSettings
from fivebar_pin.planner import plan_switch

needs_cc = pytest.mark.skipif(element_cache.compiler() is None, reason="no C compiler")
SMALL = TranscriptionSettings(N=3, Nc=4)


@pytest.fixture(scope="module")
def problem():
    mech = load_fivebar()
    q_f = example_configurations(mech)["example1_q_F"].q
    return SwitchProblem(mech, np.zeros(8), np.r_[q_f, np.zeros(4)], horizon=1.5)


@pytest.fixture(scope="module")
def shared_cache(tmp_path_factory):
    """One cache for the tests that only read it (each compile costs seconds)."""
    return tmp_path_factory.mktemp("elements")


@pytest.fixture(scope="module")
def pair(problem, shared_cache):
    """(symbolic, compiled) NLPs of the same Example 1 problem on 3 elements."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", ElementCacheWarning)  # a compile problem fails here
        compiled = CollocationNLP(problem, SMALL, element_cache=shared_cache)
    symbolic = CollocationNLP(problem, SMALL, element_cache=None)
    return symbolic, compiled


def _entries(directory):
    return sorted(p for p in directory.iterdir() if (p / element_cache.RECORD).is_file())


@needs_cc
def test_compiled_element_functions_equal_the_symbolic_ones(pair):
    """g, Jacobian, Hessian, gradient, cost and x~ of one element, compiled against CasADi's
    SX functions at 5 seeded random points each: equal to 1e-12 (relative to the largest
    entry); the assembled jac_g and hess_lag of the whole NLP too."""
    symbolic, compiled = pair
    assert symbolic.compiled is None and compiled.compiled is not None
    rng = np.random.default_rng(12)
    names = ("_f_g", "_f_jac", "_f_hess", "_f_grad", "_f_cost", "_f_x_tilde")
    for name in names:
        sym, comp = getattr(symbolic, name), getattr(compiled, name)
        assert isinstance(comp, ca.Function) and comp.class_name() == "External", name
        for _ in range(5):
            args = [rng.uniform(-2.0, 2.0, sym.nnz_in(i)) for i in range(sym.n_in())]
            for a, b in zip(sym.call(args), comp.call(args), strict=True):
                a, b = np.array(a).ravel(), np.array(b).ravel()
                scale = max(1.0, np.abs(a).max(initial=0.0))
                assert np.abs(a).max(initial=0.0) > 0 or a.size == 0
                np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * scale, err_msg=name)
    w = rng.uniform(-1.0, 1.0, symbolic.layout.nw)
    lam_g = rng.uniform(-1.0, 1.0, symbolic.ng)
    p = ca.DM.zeros(0, 1)
    assert compiled.jac_sparsity == symbolic.jac_sparsity
    assert compiled.hess_sparsity == symbolic.hess_sparsity
    for fs, fc, args in ((symbolic.jac_g, compiled.jac_g, (w, p)),
                         (symbolic.hess_lag, compiled.hess_lag, (w, p, 0.7, lam_g)),
                         (symbolic.grad_f, compiled.grad_f, (w, p)),
                         (symbolic.solver_nlp, compiled.solver_nlp, (w, p))):
        for a, b in zip(fs.call(list(args)), fc.call(list(args)), strict=True):
            a, b = np.array(ca.DM(a)).ravel(), np.array(ca.DM(b)).ravel()
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * max(1.0, np.abs(a).max()))


@needs_cc
def test_a_cache_hit_loads_without_compiling_or_deriving(problem, pair, shared_cache,
                                                         monkeypatch):
    """The second build of the same element: no compiler call (the module's counter), the
    library untouched (mtime), its record's text unchanged (its mtime is refreshed: the
    least-recently-used order), and no symbolic derivation at all."""
    (entry,) = _entries(shared_cache)
    so, record = entry / element_cache.LIBRARY, entry / element_cache.RECORD
    stamps = (so.stat().st_mtime_ns, record.read_text())
    compiles = element_cache.compile_count

    def no_derivation(self, terms):
        raise AssertionError("a cache hit derived the element symbolically")

    monkeypatch.setattr(CollocationNLP, "_symbolic_element_functions", no_derivation)
    monkeypatch.setattr("subprocess.run", no_derivation)
    monkeypatch.setattr("subprocess.Popen", no_derivation)
    again = CollocationNLP(problem, SMALL, element_cache=shared_cache)
    assert again.compiled is not None and again.compiled.path == entry
    assert element_cache.compile_count == compiles
    assert (so.stat().st_mtime_ns, record.read_text()) == stamps
    assert again.ng == pair[0].ng and again.group_rows("jump") == pair[0].group_rows("jump")
    meta = json.loads(record.read_text())
    assert meta["so_sha256"] == element_cache._sha256_file(so)
    assert len(meta["c_sha256"]) == 64 and meta["cflags"][0] == "-O1"


@needs_cc
def test_nlp_stays_differentiable_with_compiled_elements(pair):
    """``nlp`` (CasADi AD of it is what some callers do) is symbolic even when the elements
    are compiled; its values equal solver_nlp's."""
    _, compiled = pair
    w = ca.MX.sym("w", compiled.layout.nw)
    f, g = compiled.nlp(w, ca.DM.zeros(0, 1))
    jac = ca.Function("j", [w], [ca.jacobian(g, w)])
    w0 = np.random.default_rng(3).uniform(-1, 1, compiled.layout.nw)
    np.testing.assert_allclose(np.array(jac(w0)),
                               np.array(compiled.jac_g(w0, ca.DM.zeros(0, 1))[1]),
                               rtol=0, atol=1e-12)
    assert compiled.compiled is not None  # still the compiled functions for IPOPT
    assert compiled._f_hess.class_name() == "External"


@needs_cc
@pytest.mark.parametrize("damage", ["truncate", "flip"])
def test_a_damaged_library_is_rebuilt_not_loaded(problem, pair, shared_cache, tmp_path,
                                                damage):
    """A truncated or modified elements.so (its SHA-256 no longer that of the record) is
    never loaded: a warning names it, it is compiled again, and the result is correct.
    (The damaged entry is a copy: overwriting a library this process has loaded would
    crash it, which no check can prevent.)"""
    first = pair[0]
    (loaded,) = _entries(shared_cache)
    entry = tmp_path / loaded.name
    shutil.copytree(loaded, entry)
    so = entry / element_cache.LIBRARY
    data = bytearray(so.read_bytes())
    if damage == "truncate":
        data = data[: len(data) // 2]
    else:
        data[len(data) // 2] ^= 0xFF
    so.write_bytes(bytes(data))
    compiles = element_cache.compile_count
    with pytest.warns(ElementCacheWarning, match="does not match its recorded SHA-256"):
        again = CollocationNLP(problem, SMALL, element_cache=tmp_path)
    assert element_cache.compile_count == compiles + 1
    assert again.compiled is not None
    assert element_cache._sha256_file(so) == json.loads(
        (entry / element_cache.RECORD).read_text())["so_sha256"]
    w0 = np.random.default_rng(5).uniform(-1, 1, first.layout.nw)
    np.testing.assert_allclose(np.array(again.jac_g(w0, [])[1]),
                               np.array(first.jac_g(w0, [])[1]), rtol=0, atol=1e-12)


def test_cache_off_and_the_default_location(problem, tmp_path, monkeypatch):
    """FIVEBAR_PIN_CACHE=off: symbolic elements, nothing written; unset: XDG_CACHE_HOME (here
    a temporary directory) / fivebar_pin / elements; a path: that directory."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setenv(element_cache.ENV, "off")
    assert element_cache.cache_dir() is None
    nlp = CollocationNLP(problem, SMALL)
    assert nlp.compiled is None and nlp._f_hess.class_name() == "SXFunction"
    assert not (tmp_path / "xdg").exists()
    monkeypatch.delenv(element_cache.ENV)
    assert element_cache.cache_dir() == tmp_path / "xdg" / "fivebar_pin" / "elements"
    monkeypatch.setenv(element_cache.ENV, str(tmp_path / "mine"))
    assert element_cache.cache_dir() == tmp_path / "mine"


def test_no_compiler_warns_once_and_stays_symbolic(problem, tmp_path, monkeypatch):
    monkeypatch.setenv("FIVEBAR_PIN_CC", str(tmp_path / "no-such-gcc"))
    with pytest.warns(ElementCacheWarning, match="no C compiler"):
        nlp = CollocationNLP(problem, SMALL, element_cache=tmp_path)
    assert nlp.compiled is None and not _entries(tmp_path)


def test_a_failing_compile_is_a_warning_with_its_error(problem, tmp_path, monkeypatch):
    """A compiler that fails: the warning quotes its error line and names the log; the
    element functions stay symbolic (the NLP is still right)."""
    fake = tmp_path / "badcc"
    fake.write_text("#!/bin/sh\necho 'elements.c:1: error: this compiler is broken' >&2\n"
                    "exit 1\n")
    fake.chmod(0o755)
    monkeypatch.setenv("FIVEBAR_PIN_CC", str(fake))
    cache = tmp_path / "cache"
    with pytest.warns(ElementCacheWarning, match="error: this compiler is broken"):
        nlp = CollocationNLP(problem, SMALL, element_cache=cache)
    assert nlp.compiled is None and not _entries(cache)
    assert "this compiler is broken" in (cache / "last-compile-error.log").read_text()


def test_the_key_follows_what_the_element_depends_on(problem, monkeypatch):
    """Other h (horizon), Nc, method, objective, mechanism or code: another key."""
    base = CollocationNLP(problem, SMALL, element_cache=None)
    key = element_cache.key_of(base._element_key_material())
    assert key == element_cache.key_of(
        CollocationNLP(problem, SMALL, element_cache=None)._element_key_material())
    others = [
        CollocationNLP(SwitchProblem(problem.mechanism, problem.x_start, problem.x_goal,
                                     horizon=1.4), SMALL, element_cache=None),
        CollocationNLP(problem, TranscriptionSettings(N=3, Nc=3), element_cache=None),
        CollocationNLP(problem, TranscriptionSettings(N=3, method=Method.PLAIN),
                       element_cache=None),
        CollocationNLP(SwitchProblem(problem.mechanism, problem.x_start, problem.x_goal,
                                     horizon=1.5, objective="smooth"), SMALL,
                       element_cache=None),
    ]
    keys = {element_cache.key_of(n._element_key_material()) for n in others}
    assert len(keys) == len(others) and key not in keys
    # a change of any source file (dynamics.py, ...) changes the code version
    from fivebar_pin import disk_cache

    monkeypatch.setattr(disk_cache, "code_version", lambda: "0" * 64)
    assert element_cache.key_of(base._element_key_material()) != key


@needs_cc
def test_ipopt_with_compiled_elements_reaches_the_same_optimum(problem, tmp_path):
    """Example 1 on N = 20: the same iterations and optimum as with symbolic elements (the
    compiled functions are the same arithmetic: measured identical to 1e-16 J)."""
    settings = TranscriptionSettings(N=20)
    results = []
    for cache in (None, tmp_path):
        nlp = CollocationNLP(problem, settings, element_cache=cache)
        assert (nlp.compiled is None) == (cache is None)
        if not results:
            from fivebar_pin.ocp.guess import automatic_guess
            w0 = automatic_guess(nlp).w
        results.append(solve_nlp(nlp, w0, SolverOptions(progress=False)))
    sym, comp = results
    assert sym.success and comp.success
    assert comp.iterations == sym.iterations
    assert comp.objective == pytest.approx(sym.objective, rel=1e-10, abs=1e-12)
    np.testing.assert_allclose(comp.w, sym.w, rtol=0, atol=1e-8)


@needs_cc
def test_plan_switch_uses_the_cache_from_the_environment(problem, tmp_path, monkeypatch):
    """The default ("auto") reads FIVEBAR_PIN_CACHE at build time."""
    monkeypatch.setenv(element_cache.ENV, str(tmp_path))
    result = plan_switch(problem, TranscriptionSettings(N=10), quiet=True)
    assert result.summary["solved"]
    assert len(_entries(tmp_path)) == 1
    assert os.access(_entries(tmp_path)[0] / element_cache.LIBRARY, os.R_OK)


def test_build_directories_of_killed_processes_are_removed_after_an_hour(tmp_path):
    """A process killed while compiling leaves <key>.tmp-XXXX; the next compile in that cache
    deletes those older than 1 h and leaves a younger one (another process may be using it)
    and the entries alone."""
    old, young, entry = (tmp_path / "abc.tmp-old", tmp_path / "abc.tmp-young", tmp_path / "k")
    for d in (old, young, entry):
        d.mkdir()
        (d / "elements.c").write_text("int x;")
    two_hours_ago = os.path.getmtime(old) - 7200
    os.utime(old, (two_hours_ago, two_hours_ago))
    element_cache._remove_stale(tmp_path)
    assert not old.exists() and young.is_dir() and entry.is_dir()


SCRIPT = """
import sys, numpy as np
from fivebar_pin.examples import example_configurations, load_fivebar
from fivebar_pin.ocp import element_cache
from fivebar_pin.ocp.problem import SwitchProblem
from fivebar_pin.ocp.transcription import CollocationNLP, TranscriptionSettings
mech = load_fivebar()
q_f = example_configurations(mech)["example1_q_F"].q
problem = SwitchProblem(mech, np.zeros(8), np.r_[q_f, np.zeros(4)], horizon=1.5)
nlp = CollocationNLP(problem, TranscriptionSettings(N=3, Nc=4))
print(element_cache.compile_count, nlp.compiled is not None, nlp.compiled.path.name)
"""


@needs_cc
def test_two_processes_missing_the_same_key_compile_it_once(tmp_path):
    """Two processes (as two Dask workers) build the same element at once on an empty
    cache: one compiles, the other waits on the key's lock and loads that entry."""
    import subprocess
    import sys

    env = {**os.environ, element_cache.ENV: str(tmp_path)}
    procs = [subprocess.Popen([sys.executable, "-c", SCRIPT], env=env, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
             for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), [err for _, err in outs]
    rows = [out.split() for out, _ in outs]
    assert sorted(int(r[0]) for r in rows) == [0, 1]
    assert all(r[1] == "True" for r in rows) and rows[0][2] == rows[1][2]
    assert len(_entries(tmp_path)) == 1


def test_the_least_recently_used_entries_beyond_the_limit_are_deleted(tmp_path):
    """A bounded cache: every source edit makes new keys. Entries are ordered by their
    record's mtime (a hit refreshes it); the newest ``limit`` and the one just written stay."""
    for i in range(5):
        entry = tmp_path / f"key{i}"
        entry.mkdir()
        (entry / element_cache.RECORD).write_text("{}")
        os.utime(entry / element_cache.RECORD, (1000.0 + i, 1000.0 + i))
    element_cache._prune(tmp_path, keep="key0", limit=2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["key0", "key3", "key4"]


def test_too_large_or_too_slow_elements_stay_symbolic(problem, tmp_path, monkeypatch):
    """An element above the instruction limit is not compiled (a warning says why); a
    compile that exceeds the timeout is stopped, the key marked, and the next build does not
    try again."""
    monkeypatch.setenv("FIVEBAR_PIN_CACHE_MAX_INSTRUCTIONS", "1000")  # the five-bar: ~15,000
    with pytest.warns(ElementCacheWarning, match="not compiled"):
        nlp = CollocationNLP(problem, SMALL, element_cache=tmp_path)
    assert nlp.compiled is None and not _entries(tmp_path)
    monkeypatch.delenv("FIVEBAR_PIN_CACHE_MAX_INSTRUCTIONS")
    slow = tmp_path / "slowcc"
    slow.write_text("#!/bin/sh\nsleep 30\n")
    slow.chmod(0o755)
    monkeypatch.setenv("FIVEBAR_PIN_CC", str(slow))
    monkeypatch.setenv("FIVEBAR_PIN_CC_TIMEOUT", "0.5")
    cache = tmp_path / "cache"
    with pytest.warns(ElementCacheWarning, match="was stopped"):
        assert CollocationNLP(problem, SMALL, element_cache=cache).compiled is None
    compiles = element_cache.compile_count
    with pytest.warns(ElementCacheWarning, match="failed before"):
        assert CollocationNLP(problem, SMALL, element_cache=cache).compiled is None
    assert element_cache.compile_count == compiles  # not tried again

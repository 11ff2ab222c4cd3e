"""Compiled element functions, cached on disk (docs/performance.md, "Compiled elements").

IPOPT evaluates the per-element constraint, Jacobian, Lagrangian-Hessian, gradient and cost
functions of :class:`~fivebar_pin.ocp.transcription.CollocationNLP` every iteration. CasADi's
SX virtual machine runs them about 3x slower than the same expressions compiled to C; and
deriving them symbolically is most of the NLP build. So the first build of an element
generates C for them (``casadi.CodeGenerator``), compiles it with gcc into a shared library,
and stores it with a small JSON record (group sizes, sparsity patterns, SHA-256 of the C
source and of the library); later builds of the same element load the library
(``casadi.external``) and skip the symbolic derivation.

The key (SHA-256) covers everything the element's expressions depend on: the mechanism's
fingerprint (:mod:`fivebar_pin.fingerprint`), a hash of the package's Python sources (any
change to dynamics.py, the transcriptions, the objectives, ... gives a new key, so a stale
library is never loaded), the transcription settings (method, scheme, N, Nc, length scale,
...), the element length h [s], the objective and its Joule coefficient, the goal rows of
tangent-space goals, the CasADi version and the compiler flags.

Where (:func:`fivebar_pin.disk_cache.cache_dir`): ``$FIVEBAR_PIN_CACHE`` (a directory;
``off`` disables the cache), else ``$XDG_CACHE_HOME/fivebar_pin/elements``, else
``~/.cache/fivebar_pin/elements``; the serialised dynamics functions of
:mod:`fivebar_pin.disk_cache` share it (its ``functions/`` subdirectory). Each key
is one directory ``<key>/`` holding ``elements.so`` and ``meta.json``, built in a temporary
directory and renamed into place (atomic: concurrent workers that compile the same key at
once keep the first complete one). A library whose SHA-256 does not match its record, or
whose functions do not have the recorded shapes, is never loaded: it is moved aside and
rebuilt, with a warning. No compiler, or a failed compile: one warning naming the compiler
and its first error line, and the symbolic functions (slower, same result).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import signal
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from ..disk_cache import (ENV, CacheWarning, cache_dir, cache_key, code_version,
                          least_recently_used, older_than)

#: bump when the layout of a cache entry or the meaning of its record changes
FORMAT = 1
#: gcc flags. -O1 against -O2/-O3/-O0 (docs/performance.md): -O1 compiles in about 2.2 s and
#: runs the element Hessian 3.5x faster than CasADi's virtual machine; -O2/-O3 take 2.8-2.9 s
#: and are not faster; -O0 compiles in 0.7 s and is about 30 % slower than -O1.
CFLAGS = ("-O1", "-shared", "-fPIC")
LIBRARY, RECORD = "elements.so", "meta.json"
#: entries kept per cache directory (about 0.35 MB each): after a compile, the least
#: recently used beyond this are deleted (a hit refreshes its record's mtime). Every source
#: edit makes new keys, so without a bound a working tree's cache only grows.
MAX_ENTRIES = 64
#: elements larger than this (SX instructions of the six functions together) are not
#: compiled: gcc's time grows faster than the code (the five-bar's 11,400 instructions
#: take 2.2 s at -O1; the Delta's 186,000 took about 100 s at load 6, a first run's NLP
#: build of 102 s; the dual-Panda's element, 2.4 million before its dynamics were
#: rewritten, did not finish in 13 min). The 3-RRR's 26,700 are compiled.
#: FIVEBAR_PIN_CACHE_MAX_INSTRUCTIONS overrides.
MAX_INSTRUCTIONS = 60_000
#: a compile that takes longer is stopped [s] (FIVEBAR_PIN_CC_TIMEOUT overrides); the key
#: is then marked so that later builds do not try again (delete <key>.failed to retry)
COMPILE_TIMEOUT_S = 300.0

#: compiles done by this process (the tests' evidence that a cache hit does not compile)
compile_count = 0


class ElementCacheWarning(CacheWarning):
    """The element cache could not be used (no compiler, failed compile, bad entry)."""


def compiler() -> str | None:
    """The C compiler: ``$FIVEBAR_PIN_CC``, else gcc, else cc (None: not found)."""
    name = os.environ.get("FIVEBAR_PIN_CC", "").strip()
    if name:
        return shutil.which(name)
    return shutil.which("gcc") or shutil.which("cc")


def key_of(material: dict) -> str:
    """SHA-256 of the key material + the compiler flags (:func:`fivebar_pin.disk_cache.
    cache_key`: + format, CasADi version, code version)."""
    return cache_key({**material, "cflags": list(CFLAGS)}, FORMAT)


def _sha256_file(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@dataclass(frozen=True, eq=False)
class CompiledElements:
    """A loaded cache entry: the functions by name and the record (``meta``)."""

    path: Path
    functions: dict
    meta: dict


def _warn(msg: str) -> None:
    warnings.warn(msg, ElementCacheWarning, stacklevel=4)


def _check_functions(functions: dict, meta: dict) -> str | None:
    """Why the loaded functions do not match the record (None: they do)."""
    shapes = meta["shapes"]
    for name, (nnz_in, nnz_out) in shapes.items():
        f = functions.get(name)
        if f is None:
            return f"function {name} missing"
        got = ([f.nnz_in(i) for i in range(f.n_in())], [f.nnz_out(i) for i in range(f.n_out())])
        if got != (nnz_in, nnz_out):
            return f"function {name} has nonzeros in/out {got}, the record {nnz_in, nnz_out}"
    return None


def load(directory: Path, key: str) -> CompiledElements | None:
    """The entry ``key`` if present and intact; None if absent. A damaged entry (unreadable
    record, library SHA-256 mismatch, functions of other shapes) is moved aside with a
    warning and None returned (the caller rebuilds it)."""
    entry = Path(directory) / key
    record = entry / RECORD
    if not record.is_file():
        return None
    problem = None
    try:
        meta = json.loads(record.read_text())
        library = entry / LIBRARY
        if meta.get("key") != key or meta.get("format") != FORMAT:
            problem = "its record is for another key or format"
        elif not library.is_file():
            problem = f"{LIBRARY} is missing"
        elif _sha256_file(library) != meta.get("so_sha256"):
            problem = f"{LIBRARY} does not match its recorded SHA-256 (truncated or modified)"
        else:
            importer = ca.Importer(str(library), "dll")
            functions = {name: ca.external(name, importer) for name in meta["shapes"]}
            problem = _check_functions(functions, meta)
            if problem is None:
                with contextlib.suppress(OSError):
                    os.utime(record)  # most recently used (see MAX_ENTRIES)
                return CompiledElements(entry, functions, meta)
    except (OSError, ValueError, KeyError, TypeError, RuntimeError) as exc:
        problem = f"it cannot be read ({type(exc).__name__}: {str(exc).splitlines()[0]})"
    _warn(f"element cache entry {entry} is damaged: {problem}; rebuilding it")
    _discard(entry)
    return None


def _discard(entry: Path) -> None:
    """Move a damaged entry aside (so that no other process loads it) and delete it."""
    aside = entry.with_name(f"{entry.name}.bad-{os.getpid()}-{time.monotonic_ns()}")
    try:
        os.rename(entry, aside)
    except OSError:
        return
    shutil.rmtree(aside, ignore_errors=True)


def _prune(directory: Path, keep: str, limit: int | None = None) -> None:
    """Delete the least recently used entries beyond ``limit`` (default MAX_ENTRIES),
    never ``keep``."""
    limit = MAX_ENTRIES if limit is None else limit
    for record in least_recently_used(directory.glob(f"*/{RECORD}"), limit):
        if record.parent.name != keep:
            _discard(record.parent)


def _remove_stale(directory: Path, age_s: float = 3600.0) -> None:
    """Delete build directories left by killed processes (``*.tmp-*``, older than 1 h)."""
    for path in older_than(directory.glob("*.tmp-*"), age_s):
        shutil.rmtree(path, ignore_errors=True)


def store(directory: Path, key: str, functions: list, meta: dict) -> CompiledElements | None:
    """Generate C for ``functions``, compile, write the entry ``key`` atomically, load it.

    ``meta``: what the caller needs on a hit (JSON-serialisable); the record adds the
    library's and the source's SHA-256, the functions' shapes, flags and compile time.
    None (with one warning) when there is no compiler, the compile fails or the directory
    cannot be written: the caller keeps its symbolic functions.
    """
    size = sum(f.n_instructions() for f in functions)
    limit = int(os.environ.get("FIVEBAR_PIN_CACHE_MAX_INSTRUCTIONS", MAX_INSTRUCTIONS))
    if size > limit:
        _warn(f"element functions of {size} SX instructions are not compiled (more than "
              f"{limit}: gcc would take minutes); they stay symbolic")
        return None
    cc = compiler()
    if cc is None:
        _warn("no C compiler (gcc or cc) found: element functions stay symbolic (slower "
              f"IPOPT iterations); install gcc or set {ENV}=off to silence this")
        return None
    directory = Path(directory)
    failed = directory / f"{key}.failed"
    if failed.is_file():
        _warn(f"compiling this element failed before ({failed}: "
              f"{failed.read_text().strip()[:200]}); element functions stay symbolic (delete "
              "the file to try again)")
        return None
    try:
        directory.mkdir(parents=True, exist_ok=True)
        _remove_stale(directory)
        lock = _compile_lock(directory / f"{key}.lock")
    except OSError as exc:
        _warn(f"element cache {directory} is not writable ({exc}): element functions stay "
              "symbolic")
        return None
    try:
        with lock:
            entry = load(directory, key)  # another process compiled it while we waited
            if entry is not None:
                return entry
            return _compile(directory, key, functions, meta, cc)
    except OSError as exc:  # the lock file could not be opened
        _warn(f"element cache {directory}: {exc}; element functions stay symbolic")
        return None


@contextlib.contextmanager
def _compile_lock(path: Path):
    """An exclusive lock while one key is compiled (flock; none where fcntl is missing):
    concurrent workers that miss the same key wait for the first compile instead of
    compiling it again. Correctness does not depend on it (the entry is renamed into
    place atomically)."""
    try:
        import fcntl
    except ImportError:  # not POSIX
        yield
        return
    with open(path, "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _compile(directory: Path, key: str, functions: list, meta: dict,
             cc: str) -> CompiledElements | None:
    """Generate, compile, record and rename one entry into place (see :func:`store`)."""
    import subprocess  # only on a miss (about 10 ms of imports a hit does not need)
    import tempfile

    global compile_count
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f"{key[:16]}.tmp-", dir=directory))
    except OSError as exc:
        _warn(f"element cache {directory} is not writable ({exc}): element functions stay "
              "symbolic")
        return None
    try:
        t0 = time.perf_counter()
        source = tmp / "elements.c"
        cg = ca.CodeGenerator(source.name, {"with_header": False})
        for f in functions:
            cg.add(f)
        cg.generate(f"{tmp}{os.sep}")  # a prefix: no chdir (other threads may be running)
        t_gen = time.perf_counter() - t0
        cmd = [cc, *CFLAGS, source.name, "-o", LIBRARY, "-lm"]
        compile_count += 1
        timeout = float(os.environ.get("FIVEBAR_PIN_CC_TIMEOUT", COMPILE_TIMEOUT_S))
        proc = subprocess.Popen(cmd, cwd=tmp, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, start_new_session=True)  # own group: see below
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(OSError):  # the driver and its cc1 / as / ld children
                os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
            with contextlib.suppress(OSError):
                (directory / f"{key}.failed").write_text(
                    f"{' '.join(cmd)} took more than {timeout:g} s\n")
            _warn(f"compiling the element functions took more than {timeout:g} s and was "
                  f"stopped; element functions stay symbolic (marked {key}.failed)")
            return None
        t_cc = time.perf_counter() - t0 - t_gen
        if proc.returncode != 0:
            lines = [ln for ln in (err or out).splitlines()
                     if ln.strip()]
            first = next((ln for ln in lines if "error" in ln.lower()), lines[0] if lines
                         else f"exit status {proc.returncode}")
            log = directory / "last-compile-error.log"
            with contextlib.suppress(OSError):
                log.write_text(f"{' '.join(cmd)}\n{out}\n{err}")
            _warn(f"compiling the element functions failed ({' '.join(cmd)}): {first.strip()} "
                  f"(full output in {log}); element functions stay symbolic")
            return None
        record = {**meta, "key": key, "format": FORMAT, "casadi": ca.__version__,
                  "compiler": cc, "cflags": list(CFLAGS),
                  "c_sha256": _sha256_file(source), "so_sha256": _sha256_file(tmp / LIBRARY),
                  "time_generate_s": t_gen, "time_compile_s": t_cc,
                  "shapes": {f.name(): ([f.nnz_in(i) for i in range(f.n_in())],
                                        [f.nnz_out(i) for i in range(f.n_out())])
                             for f in functions}}
        source.unlink()
        (tmp / RECORD).write_text(json.dumps(record, indent=1))
        entry = directory / key
        try:
            os.rename(tmp, entry)  # atomic; fails if another process was first
        except OSError:
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            tmp = None
        _prune(directory, keep=key)
        return load(directory, key)
    except (OSError, RuntimeError) as exc:
        _warn(f"element cache: {type(exc).__name__}: {str(exc).splitlines()[0]}; element "
              "functions stay symbolic")
        return None
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


__all__ = ["CFLAGS", "CompiledElements", "ElementCacheWarning", "ENV", "cache_dir",
           "code_version", "compiler", "key_of", "load", "store"]

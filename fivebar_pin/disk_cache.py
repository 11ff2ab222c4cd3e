"""What fivebar_pin derives once per machine, on disk: where, under which key, how safely.

Two kinds of entries share one cache directory and one switch:

- compiled element functions (:mod:`fivebar_pin.ocp.element_cache`: shared libraries);
- serialised CasADi functions (:func:`cached_function`, this module): the mechanism's
  dynamics functions that :class:`~fivebar_pin.dynamics.SymbolicDynamics` builds for the
  guess, the verification and the simulation (forward dynamics, implicit dynamics, mass
  matrix, energy, ...). Building them evaluates Pinocchio's model with CasADi symbols in
  Python, 3-20 ms each on the five-bar (about 45 ms per ``switch``); a serialised
  function is read back in well under 1 ms (``casadi.Function.deserialize``), the same
  algorithm instruction for instruction.

Where: ``$FIVEBAR_PIN_CACHE`` (a directory; ``off`` disables both kinds), else
``$XDG_CACHE_HOME/fivebar_pin/elements``, else ``~/.cache/fivebar_pin/elements``;
serialised functions live in its ``functions/`` subdirectory, one JSON file per key.

A key (SHA-256) covers what the function depends on: the caller's material (the
mechanism's fingerprint, :mod:`fivebar_pin.fingerprint`, and the function's name), a hash
of the package's Python sources (any edit gives new keys, so a function built by other
code is never loaded), the CasADi version and this module's format. A file is written
atomically (a temporary file renamed into place) with the SHA-256 of its serialised text;
one that does not match, or does not deserialise, is deleted with a warning and the
function built again. At most :data:`MAX_FUNCTIONS` files are kept (least recently used
deleted).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import tempfile
import time
import warnings
from pathlib import Path
from typing import Callable

import casadi as ca

ENV = "FIVEBAR_PIN_CACHE"
#: bump when the layout of a serialised-function file changes
FUNCTION_FORMAT = 1
FUNCTIONS = "functions"
#: serialised functions kept (a five-bar's are 3-60 kB each; a robot's a few MB)
MAX_FUNCTIONS = 256

#: functions built because the cache had no (intact) entry, by this process (the tests'
#: evidence that a hit does not build)
function_builds = 0
_unwritable: set = set()  # directories already warned about


class CacheWarning(RuntimeWarning):
    """The on-disk cache could not be used as intended (unwritable, damaged entry, ...)."""


def cache_dir() -> Path | None:
    """The cache directory, or None when ``FIVEBAR_PIN_CACHE=off`` (read at every call)."""
    value = os.environ.get(ENV, "").strip()
    if value.lower() in ("off", "0", "no", "false", "none"):
        return None
    if value:
        return Path(value).expanduser()
    base = os.environ.get("XDG_CACHE_HOME", "").strip() or str(Path.home() / ".cache")
    return Path(base) / "fivebar_pin" / "elements"


@functools.cache
def code_version() -> str:
    """SHA-256 over the package's Python sources (path and bytes of every .py file).

    Deliberately broad: any module may take part in writing a cached function (the
    dynamics, the transcriptions, the objectives, a mechanism's springs), and one derived
    by other code must never be loaded. An edit anywhere costs one rebuild.
    """
    root = Path(__file__).resolve().parent  # the fivebar_pin package
    h = hashlib.sha256(b"fivebar_pin sources")
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode() + b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def _warn(msg: str) -> None:
    warnings.warn(msg, CacheWarning, stacklevel=4)


def cache_key(material: dict, entry_format: int) -> str:
    """SHA-256 of ``material`` (JSON-serialisable) + the entry format, the CasADi version
    and the code version: the key recipe of both kinds of entries."""
    full = {**material, "format": entry_format, "casadi": ca.__version__,
            "code": code_version()}
    return hashlib.sha256(json.dumps(full, sort_keys=True).encode()).hexdigest()


def function_key(material: dict) -> str:
    """The key of a serialised function (:func:`cache_key`, :data:`FUNCTION_FORMAT`)."""
    return cache_key(material, FUNCTION_FORMAT)


def _load_function(path: Path, key: str) -> ca.Function | None:
    """The function stored at ``path`` if intact; None if absent. A damaged file is
    deleted with a warning (None: the caller builds the function again)."""
    try:
        text = path.read_text()
    except (FileNotFoundError, NotADirectoryError):  # absent (or no directory: see store)
        return None
    except OSError as exc:
        _warn(f"serialised function {path} cannot be read ({exc}); building it again")
        return None
    try:
        record = json.loads(text)
        serialised = record["serialized"]
        if record.get("key") != key or record.get("format") != FUNCTION_FORMAT:
            problem = "it is for another key or format"
        elif hashlib.sha256(serialised.encode()).hexdigest() != record.get("sha256"):
            problem = "its text does not match its recorded SHA-256 (truncated or modified)"
        else:
            fun = ca.Function.deserialize(serialised)
            with contextlib.suppress(OSError):
                os.utime(path)  # most recently used (see MAX_FUNCTIONS)
            return fun
    except (ValueError, KeyError, TypeError, RuntimeError) as exc:
        problem = f"it cannot be read ({type(exc).__name__}: {str(exc).splitlines()[0]})"
    _warn(f"serialised function {path} is damaged: {problem}; building it again")
    with contextlib.suppress(OSError):
        path.unlink()
    return None


def _store_function(directory: Path, path: Path, key: str, fun: ca.Function,
                    material: dict) -> None:
    """Write ``fun`` at ``path`` atomically, then prune the directory (warn if unwritable)."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
        serialised = fun.serialize()
        record = {"key": key, "format": FUNCTION_FORMAT, "material": material,
                  "name": fun.name(), "sha256": hashlib.sha256(serialised.encode()).hexdigest(),
                  "serialized": serialised}
        handle, tmp = tempfile.mkstemp(prefix=f"{key[:16]}.", suffix=".tmp", dir=directory)
        try:
            with os.fdopen(handle, "w") as out:
                json.dump(record, out)
            os.replace(tmp, path)  # atomic: a reader sees the old file, none, or this one
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
    except (OSError, RuntimeError) as exc:
        if directory not in _unwritable:  # once per directory and process
            _unwritable.add(directory)
            _warn(f"function cache {directory} is not writable ({exc}): dynamics functions "
                  f"are built in every process (set {ENV}=off to silence this)")
        return
    _prune_functions(directory)


def least_recently_used(paths, keep: int) -> list[Path]:
    """``paths`` beyond the ``keep`` most recently modified (those gone meanwhile skipped):
    what a cache deletes to stay within its size."""
    dated = []
    for path in paths:
        with contextlib.suppress(OSError):
            dated.append((path.stat().st_mtime, path))
    dated.sort(reverse=True)
    return [path for _, path in dated[keep:]]


def older_than(paths, age_s: float) -> list[Path]:
    """``paths`` last modified more than ``age_s`` seconds ago: the temporary files or
    directories of a process killed while writing."""
    now, out = time.time(), []
    for path in paths:
        with contextlib.suppress(OSError):
            if now - path.stat().st_mtime > age_s:
                out.append(path)
    return out


def _prune_functions(directory: Path, limit: int | None = None,
                     stale_age_s: float = 3600.0) -> None:
    """Delete the least recently used files beyond ``limit`` (default MAX_FUNCTIONS), and
    temporary files older than ``stale_age_s`` (left by a process killed while writing)."""
    limit = MAX_FUNCTIONS if limit is None else limit
    for path in (older_than(directory.glob("*.tmp"), stale_age_s)
                 + least_recently_used(directory.glob("*.json"), limit)):
        with contextlib.suppress(OSError):
            path.unlink()


def cached_function(material: dict, build: Callable[[], ca.Function]) -> ca.Function:
    """``build()``, or the same function read back from the cache.

    ``material``: JSON-serialisable, everything the function depends on besides the code
    (for a mechanism's function: its fingerprint and the function's name). Without a cache
    (``FIVEBAR_PIN_CACHE=off``) this is ``build()``.
    """
    global function_builds
    root = cache_dir()
    if root is None:
        return build()
    directory = root / FUNCTIONS
    key = function_key(material)
    path = directory / f"{key}.json"
    fun = _load_function(path, key)
    if fun is None:
        fun = build()
        function_builds += 1
        _store_function(directory, path, key, fun, material)
    return fun


__all__ = ["CacheWarning", "ENV", "cache_dir", "cache_key", "cached_function",
           "code_version", "function_key"]

"""A store of task records: one Parquet file per task, written atomically, read first.

``TaskStore(DIR, "cells")`` keeps ``DIR/cells/<key>.parquet``, one row per file: the record
a task returned (or the failure the engine recorded for it). A record is written to a
temporary file beside its name, flushed and renamed into place (:func:`result.atomic_write`),
so a reader sees a whole record or none, and an interrupted or repeated run finds every
finished task and recomputes nothing done. A file that cannot be read (a foreign or
damaged file) counts as missing and is recomputed.

Columns: the record's scalars as they are (str, int, float, bool, None), bytes as binary
(a result file), and nested values (dicts, lists) as JSON text, named in the schema
metadata ``json_columns`` so that :meth:`TaskStore.get` returns the record as written.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import tempfile
from dataclasses import asdict
from pathlib import Path

from ..result import atomic_write, json_default

SUFFIX = ".parquet"
_JSON = b"json_columns"


def task_key(task) -> str:
    """The store key of a task dataclass: SHA-256 (32 hex digits) of all its fields as
    sorted JSON, so any change of a task's inputs gives another record."""
    text = json.dumps(asdict(task), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _encode(record: dict):
    import pyarrow as pa

    columns, encoded = {}, []
    for name, value in record.items():
        if isinstance(value, (dict, list, tuple)):
            columns[name] = pa.array([json.dumps(value, default=json_default)], pa.string())
            encoded.append(name)
        elif isinstance(value, (bytes, bytearray)):
            columns[name] = pa.array([bytes(value)], pa.binary())
        elif isinstance(value, bool) or value is None or isinstance(value, str):
            columns[name] = pa.array([value])
        elif isinstance(value, (int, float)) or hasattr(value, "__float__"):
            as_float = float(value)
            columns[name] = pa.array([int(value) if isinstance(value, int) else as_float])
        else:
            columns[name] = pa.array([json.dumps(value, default=json_default)], pa.string())
            encoded.append(name)
    table = pa.table(columns)
    return table.replace_schema_metadata({_JSON: json.dumps(encoded).encode()})


def _decode(table) -> dict:
    meta = table.schema.metadata or {}
    encoded = set(json.loads(meta.get(_JSON, b"[]")))
    row = table.to_pylist()[0]
    for name in encoded:
        if row.get(name) is not None:
            row[name] = json.loads(row[name])
    return row


class TaskStore:
    """Per-task records of one kind under ``root`` (see the module docstring).

    Args:
        root: the store directory (created on the first write).
        kind: a sub-directory per kind of task ("cells", "starts").
    """

    def __init__(self, root: str | Path, kind: str):
        self.root = Path(root)
        self.kind = kind
        self.directory = self.root / kind

    def path(self, key: str) -> Path:
        if not key or "/" in key or key.startswith("."):
            raise ValueError(f"not a task key: {key!r}")
        return self.directory / f"{key}{SUFFIX}"

    def get(self, key: str) -> dict | None:
        """The record of ``key``, or None if there is none (or it cannot be read)."""
        import pyarrow.parquet as pq

        path = self.path(key)
        if not path.is_file():
            return None
        try:
            return _decode(pq.read_table(path))
        except Exception:  # noqa: BLE001 - a damaged or foreign file: recompute the task
            return None

    def put(self, key: str, record: dict) -> Path:
        """Write ``record`` for ``key`` atomically (replacing an earlier record)."""
        import pyarrow.parquet as pq

        self.directory.mkdir(parents=True, exist_ok=True)
        buffer = io.BytesIO()
        pq.write_table(_encode(record), buffer)
        path = self.path(key)
        atomic_write(path, lambda f: f.write(buffer.getvalue()))
        return path

    def keys(self) -> list[str]:
        """Keys with a record file (readable or not)."""
        if not self.directory.is_dir():
            return []
        return sorted(p.name[: -len(SUFFIX)] for p in self.directory.glob(f"*{SUFFIX}"))

    def __contains__(self, key: str) -> bool:
        return self.get(key) is not None

    def layout_problem(self) -> str | None:
        """Why ``root`` cannot hold this kind's records, or None (it can, or nothing of it
        exists yet: it is made on the first write): ``root``, ``root/kind`` or the nearest
        existing directory on the way is a file (or a dangling symbolic link). Nothing is
        created or read here."""
        for path in (self.root, self.directory):
            if path.is_symlink() and not path.exists():
                return f"{path} is a dangling symbolic link"
            if path.exists() and not path.is_dir():
                return (f"{path} exists and is not a directory (a store keeps its records in "
                        f"{self.root / self.kind}/)")
        probe = _nearest_existing(self.directory)
        if not probe.is_dir():
            return f"{probe} exists and is not a directory"
        return None

    def write_problem(self) -> str | None:
        """Why a record could not be written now, or None: :meth:`layout_problem`, or no file
        can be created in ``root/kind`` (before it exists: in the nearest existing directory
        on the way, where it would be made), e.g. a read-only file system or directory.
        Probed with an anonymous temporary file; nothing is left behind."""
        problem = self.layout_problem()
        if problem is not None:
            return problem
        probe = _nearest_existing(self.directory)
        try:
            with tempfile.TemporaryFile(dir=probe):
                pass
        except OSError as exc:
            return f"cannot write in {probe} ({exc.strerror or exc})"
        return None


def _nearest_existing(path: Path) -> Path:
    """``path`` or its nearest existing ancestor (where a missing directory will be made)."""
    while not os.path.lexists(path) and path.parent != path:
        path = path.parent
    return path


def finite_or_none(value):
    """A float for JSON and Parquet: NaN and inf become None."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None

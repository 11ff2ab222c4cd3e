"""Convert results of format 1 (NAME.npz arrays + NAME.json summary) to format 2 (one file),
or re-check a format-2 result for a mechanism whose fingerprint definition changed.

Format 1 tied the summary to the arrays by the SHA-256 of the .npz recorded in the .json;
that digest is required here (a pair without it, or whose digest does not match, is
refused). The checks are recomputed from the arrays for the given mechanism (the
verification of fivebar_pin.verify), so the converted file says accepted only if the
solver had succeeded and the checks pass today; the mechanism's fingerprint is recorded.
The .npz is replaced atomically by the one-file result and the .json removed.

Usage: python scripts/migrate_results.py FILE.npz [FILE.npz ...] [--urdf models/fivebar.urdf]
Exit codes: 0 all converted, 2 a file refused (its message names it).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fivebar_pin.errors import FivebarPinError, ResultFileError  # noqa: E402
from fivebar_pin.fingerprint import mechanism_fingerprint  # noqa: E402
from fivebar_pin.mechanism import Mechanism  # noqa: E402
from fivebar_pin.result import TrajectoryResult, validate_arrays  # noqa: E402

OLD_KEYS = ("accepted", "rejection_reasons", "reasons", "arrays_sha256", "format_version",
            "result_file")


def recheck(path: Path, urdf: Path) -> Path:
    """A format-2 result, verified again for ``urdf`` and saved with its fingerprint."""
    result = TrajectoryResult.load(path)
    mech = Mechanism.from_urdf(urdf)
    if tuple(result.summary.get("joint_names", ())) != mech.joint_names:
        raise ResultFileError(f"{path}: joints {result.summary.get('joint_names')} are not "
                              f"those of {urdf}")
    summary = dict(result.summary, mechanism_sha256=mechanism_fingerprint(mech))
    result = TrajectoryResult(result.arrays, summary)
    result.summary.update(result.verify(mech).as_dict())
    result = TrajectoryResult(result.arrays, result.summary)
    out = result.save(path, force=True)
    print(f"{out}: re-checked, accepted {result.accepted}")
    return out


def migrate(path: Path, urdf: Path) -> Path:
    meta = path.with_suffix(".json")
    if not meta.exists():
        return recheck(path, urdf)
    try:
        summary = json.loads(meta.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ResultFileError(f"{meta}: cannot read the format-1 summary ({exc})") from None
    digest = summary.get("arrays_sha256")
    if summary.get("format_version") != 1 or digest is None:
        raise ResultFileError(f"{meta}: not a format-1 summary with arrays_sha256")
    if digest != hashlib.sha256(path.read_bytes()).hexdigest():
        raise ResultFileError(f"{meta}: does not belong to {path.name} (SHA-256 differs)")
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: np.array(data[k]) for k in data.files}
    validate_arrays(arrays, summary, str(path))
    mech = Mechanism.from_urdf(urdf)
    old_accepted = summary.get("accepted")
    summary = {k: v for k, v in summary.items() if k not in OLD_KEYS}
    summary["mechanism_sha256"] = mechanism_fingerprint(mech)
    summary["urdf"] = str(urdf.relative_to(ROOT)) if urdf.is_relative_to(ROOT) else str(urdf)
    result = TrajectoryResult(arrays, summary)
    check = result.verify(mech)  # checks recomputed for this mechanism
    result.summary.update(check.as_dict())
    result = TrajectoryResult(arrays, result.summary)
    out = result.save(path, force=True)
    meta.unlink()
    print(f"{out}: format 2, accepted {result.accepted} (format 1 said {old_accepted})")
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="+", type=Path)
    parser.add_argument("--urdf", type=Path, default=ROOT / "models" / "fivebar.urdf")
    args = parser.parse_args(argv)
    code = 0
    for path in args.files:
        try:
            migrate(path, args.urdf.resolve())
        except FivebarPinError as exc:
            print(f"migrate_results: error: {exc}", file=sys.stderr)
            code = 2
    return code


if __name__ == "__main__":
    sys.exit(main())

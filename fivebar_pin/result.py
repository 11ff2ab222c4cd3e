"""A solved (or failed) trajectory: arrays at knots and collocation points, saved atomically.

One result is ONE file, ``NAME.npz`` (format 2): the arrays below, the JSON summary (status,
settings, metrics, mechanism name, joints and fingerprint) as the entry ``_summary_json``,
and ``_sha256``, one SHA-256 over every array (name, dtype, shape, bytes) and the summary.
:meth:`TrajectoryResult.load` requires that digest and refuses a file whose content does not
match it, a file for another mechanism, and arrays of the wrong shape, non-finite or out of
time order. ``fivebar-pin show NAME.npz`` prints the summary. Arrays, SI units,
Pinocchio joint order (``joint_names``), actuated order (``actuated_joints``) for torques:

=================  ==============  ==================================================
key                shape           meaning
=================  ==============  ==================================================
t                  (N+1,)          knot times [s]
q, v               (N+1, nv)       knot configurations [rad, m] and velocities
tau                (N+1, m)        torques at the knots [N m]: the end-of-element value
                                   of each element's torque polynomial (Radau: its last
                                   collocation point), and the first element's
                                   polynomial extrapolated to t = 0
t_points           (N, Nc)         collocation times [s]
X_points           (N, Nc, 2nv)    collocation states [q; v]
a_points           (N, Nc, nv)     collocation accelerations
tau_points         (N, Nc, m)      collocation torques (the NLP's controls)
lam_points         (N, Nc, nc)     loop forces at collocation points [N]
mu                 (N, 2nc)        projection multipliers of Eq. (19)
x_tilde            (N, 2nv)        unprojected end states of Eq. (18)
q_paper            (N+1, 4)        five-bar only: the paper's absolute angles
w                  (nw,)           the raw NLP decision vector (exact warm start)
lam_g              (ng,)           IPOPT's constraint multipliers
lam_x              (nw,)           IPOPT's bound multipliers (warm starts, replan)
guess_q, guess_tau (N+1, nv/m)     the initial guess at the knots
X_points_unprojected, nu           with projected collocation states only: the states
                   (N, Nc, ...)    before projection and their multipliers
=================  ==============  ==================================================
"""

from __future__ import annotations

import hashlib
import io
import itertools
import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import ResultFileError

ARRAY_KEYS = ("t", "q", "v", "tau", "t_points", "X_points", "a_points", "tau_points",
              "lam_points", "mu", "x_tilde")
FORMAT_VERSION = 2
SUMMARY_KEY = "_summary_json"  # the summary, UTF-8 JSON bytes as a uint8 array
DIGEST_KEY = "_sha256"  # content digest, see content_digest()
SUFFIX = ".npz"
_SIGNATURE = b"PK\x03\x04"  # every .npz is a zip archive


def acceptance(summary: dict) -> tuple[bool, list[str]]:
    """THE decision (the only one): a result is accepted when the solver succeeded AND
    every verification check passed (and nothing else rejected it).

    Reads ``solved`` and ``status`` (the solver), ``checks_passed`` and ``check_reasons``
    (:class:`fivebar_pin.verify.Verification`) and ``extra_rejections`` (e.g. a limit a
    trajectory breaks). A summary without verification is not accepted. Returns
    (accepted, reasons for rejection).
    """
    reasons = []
    if not summary.get("solved", False):
        reasons.append(f"IPOPT: {summary.get('status', 'not solved')}")
    if "checks_passed" not in summary:
        reasons.append("not verified")
    elif not summary["checks_passed"]:
        reasons += [str(r) for r in summary.get("check_reasons", ())] or ["verification failed"]
    reasons += [str(r) for r in summary.get("extra_rejections", ())]
    return not reasons, reasons


@dataclass(eq=False)
class TrajectoryResult:
    """A trajectory of a closed chain with its provenance and checks.

    ``arrays`` holds the keys of the module table; ``summary`` the JSON-serialisable
    metadata (status, settings, metrics, mechanism name and joint names). ``accepted`` and
    ``rejection_reasons`` in the summary are always those of :func:`acceptance`: they are
    (re)computed here from the solver status and the checks, whatever the caller passed.
    ``path``: the file it was loaded from or last saved to (None for a fresh result).
    """

    arrays: dict[str, np.ndarray]
    summary: dict = field(default_factory=dict)
    path: Path | None = None

    def __post_init__(self):
        self.summary = dict(self.summary)
        accepted, reasons = acceptance(self.summary)
        self.summary["accepted"] = accepted
        self.summary["rejection_reasons"] = reasons

    def __getattr__(self, name):
        arrays = self.__dict__.get("arrays", {})
        if name in arrays:
            return arrays[name]
        raise AttributeError(name)

    @property
    def x(self) -> np.ndarray:
        """(N+1, 2nv) knot states."""
        return np.hstack([self.arrays["q"], self.arrays["v"]])

    @property
    def accepted(self) -> bool:
        """Solver success and every check (:func:`acceptance`)."""
        return acceptance(self.summary)[0]

    @property
    def rejection_reasons(self) -> list[str]:
        return acceptance(self.summary)[1]

    # ------------------------------------------------------------------ sampling
    def sample(self, times: np.ndarray) -> dict[str, np.ndarray]:
        """States, accelerations, torques and loop forces at arbitrary times [s].

        Piecewise-linear interpolation through the knots (their projected states and knot
        torques) and the collocation points (where a point falls on a knot time, as Radau's
        last point does, the knot's value is kept). Accelerations and loop forces exist only
        at collocation points and are interpolated between them. Times before t_0 or after
        t_N take the end values (held: a guess for a longer horizon rests at the goal).
        Use: an initial guess on another grid. ProblemError for a time that is not a finite
        number.
        """
        from .errors import ProblemError

        try:
            requested = np.asarray(times, float)
        except (TypeError, ValueError):
            raise ProblemError(f"sample: times must be numbers [s], got {times!r:.80}") from None
        if not np.all(np.isfinite(requested)):
            raise ProblemError("sample: times must be finite numbers [s], got "
                               f"{np.array2string(requested[~np.isfinite(requested)][:5])}")
        arr = self.arrays
        n = arr["q"].shape[1]
        t_knots = arr["t"]
        tp = arr["t_points"].ravel()
        X = arr["X_points"].reshape(-1, 2 * n)
        tol = 1e-9 * max(t_knots[-1] - t_knots[0], 1.0)
        off_knot = np.min(np.abs(tp[:, None] - t_knots[None, :]), axis=1) > tol
        t_all = np.concatenate([t_knots, tp[off_knot]])
        x_all = np.vstack([np.hstack([arr["q"], arr["v"]]), X[off_knot]])
        tau_p = arr["tau_points"].reshape(-1, arr["tau_points"].shape[-1])
        tau_all = np.vstack([arr["tau"], tau_p[off_knot]])
        order = np.argsort(t_all, kind="stable")
        times = np.clip(requested, t_knots[0], t_knots[-1])

        def interp(tt, values):
            return np.stack([np.interp(times, tt, values[:, i]) for i in range(values.shape[1])],
                            axis=-1)

        out = {"x": interp(t_all[order], x_all[order]),
               "tau": interp(t_all[order], tau_all[order])}
        p_order = np.argsort(tp, kind="stable")
        for key in ("a", "lam"):
            values = arr[f"{key}_points"].reshape(len(tp), -1)[p_order]
            out[key] = (interp(tp[p_order], values) if values.shape[1]
                        else np.zeros((len(times), 0)))
        return out

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path, force: bool = False) -> Path:
        """Write the result as ONE file, atomically; never overwrite without ``force``.

        ``path`` gets the suffix ``.npz`` appended unless it already ends with it (a name
        such as ``trial.1`` is kept whole: ``trial.1.npz``). The file is written to a
        temporary file beside it, flushed to disk, and then linked into place under the
        first free name among ``NAME.npz``, ``NAME-2.npz``, ``NAME-3.npz``, ... (an existing
        result, accepted or not, is never replaced, and two concurrent saves to one name
        both survive under distinct names); ``force=True`` replaces ``NAME.npz`` atomically.
        A reader sees the old file or the new one, whole, never a part.

        Returns the path written (also kept as ``self.path``). OSError (disk full,
        permission) propagates after the temporary file is removed.
        """
        if not isinstance(path, (str, Path)) or not str(path):
            raise ResultFileError(f"save: a file name is needed, got {path!r:.80}")
        if Path(path).is_dir():
            raise ResultFileError(f"save: {path} is a directory; give a file name in it "
                                  f"(e.g. {Path(path) / 'result'})")
        target = result_path(path)
        target.parent.mkdir(parents=True, exist_ok=True)
        blob = self.to_bytes()
        written = place_file(target, blob, replace=force)
        self.path = written
        return written

    def to_bytes(self) -> bytes:
        """The file's bytes: arrays, summary and digest in one .npz (format 2)."""
        accepted, reasons = acceptance(self.summary)
        summary = dict(self.summary, format_version=FORMAT_VERSION, accepted=accepted,
                       rejection_reasons=reasons)
        summary.pop("result_file", None)  # a file does not name itself: it can be moved
        text = json.dumps(summary, indent=2, sort_keys=True, default=json_default,
                          allow_nan=True).encode("utf-8")
        arrays = {k: np.asarray(v) for k, v in self.arrays.items()}
        for key, value in arrays.items():
            if value.dtype == object:
                raise TypeError(f"result array {key!r} has dtype object (not storable)")
        digest = content_digest(arrays, text)
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays, **{SUMMARY_KEY: np.frombuffer(text, np.uint8),
                                                 DIGEST_KEY: np.array(digest)})
        return buffer.getvalue()

    @classmethod
    def load(cls, path: str | Path) -> "TrajectoryResult":
        """Read and check a result written by :meth:`save` (``path`` as given to save:
        ``NAME`` finds ``NAME.npz``).

        Raises ResultFileError, naming the file, when it is missing, not a result file,
        from an older format, altered (its digest does not match its content), or holds
        arrays of the wrong shape, non-finite values or times out of order.
        """
        path = Path(path)
        if path.suffix == ".json":
            beside = path.with_suffix(SUFFIX)
            raise ResultFileError(
                f"{path}: a result is its .npz file (format {FORMAT_VERSION}: arrays and "
                "summary in one file); "
                + (f"give {beside}" if beside.exists() else
                   f"there is no {beside.name} beside it, and a .json file is not a result"))
        if path.is_dir():
            raise ResultFileError(f"{path}: is a directory, not a result file")
        if not path.exists() and path.suffix != SUFFIX and result_path(path).exists():
            path = result_path(path)  # the name save() was given: NAME -> NAME.npz
        if not path.exists():
            raise ResultFileError(f"{path}: no such result file")
        try:
            blob = path.read_bytes()  # results are MBs: read once, parse from memory
        except OSError as exc:
            raise ResultFileError(f"{path}: cannot read ({exc.strerror or exc})") from None
        if blob[:4] != _SIGNATURE:
            raise ResultFileError(f"{path}: not a fivebar_pin result file (not a .npz archive)")
        try:
            with np.load(io.BytesIO(blob), allow_pickle=False) as data:
                arrays = {k: np.array(data[k]) for k in data.files}
        except ValueError as exc:
            why = ("it holds Python objects, which are never loaded (unsafe)"
                   if "pickle" in str(exc) else str(exc))
            raise ResultFileError(f"{path}: not a readable result file ({why})") from None
        except Exception as exc:  # noqa: BLE001 - zip, zlib, npy-header parsing: all "corrupt"
            raise ResultFileError(f"{path}: not a readable result file (truncated or corrupt:"
                                  f" {type(exc).__name__}: {exc})") from None
        if SUMMARY_KEY not in arrays or DIGEST_KEY not in arrays:
            old = "arrays_sha256" in (path.with_suffix(".json").read_text(errors="replace")
                                      if path.with_suffix(".json").is_file() else "")
            raise ResultFileError(
                f"{path}: " + ("written by an older fivebar_pin (format 1, summary in a "
                               "separate .json); convert it with python scripts/"
                               "migrate_results.py FILE, or solve again" if old else
                               "not a fivebar_pin result file (no summary and digest inside)"))
        text = arrays.pop(SUMMARY_KEY)
        digest = arrays.pop(DIGEST_KEY)
        if text.dtype != np.uint8 or text.ndim != 1 or digest.ndim != 0 or digest.dtype.kind != "U":
            raise ResultFileError(f"{path}: malformed summary or digest entry")
        text = text.tobytes()
        if str(digest) != content_digest(arrays, text):
            raise ResultFileError(f"{path}: content does not match its SHA-256 (the file was "
                                  "altered or damaged); solve again")
        try:
            summary = json.loads(text.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ResultFileError(f"{path}: corrupt summary ({exc})") from None
        if not isinstance(summary, dict):
            raise ResultFileError(f"{path}: the summary is not a JSON object")
        validate_summary(summary, str(path))
        if summary.get("format_version") != FORMAT_VERSION:
            raise ResultFileError(f"{path}: format {summary.get('format_version')!r}, this "
                                  f"fivebar_pin reads format {FORMAT_VERSION}")
        validate_arrays(arrays, summary, str(path))
        return cls(arrays, summary, path=path)

    def verify(self, mechanism):
        """Recompute the feasibility checks of :mod:`fivebar_pin.verify` from the arrays.

        Returns a :class:`~fivebar_pin.verify.Verification`; compare it with the saved
        summary, or use ``.accepted``. Raises ResultFileError for another mechanism.
        """
        from .dynamics import SymbolicDynamics
        from .ocp.collocation import CollocationScheme, collocation
        from .verify import Verifier

        self.check_mechanism(mechanism)
        settings = self.summary.get("settings", {})
        scheme = CollocationScheme(settings.get("scheme", "radau"))
        col = collocation(scheme, self.arrays["tau_points"].shape[1])
        a = self.arrays
        from .ocp.transcriptions import TRANSCRIPTIONS, Method

        try:
            method = Method(settings.get("method", "projection"))
        except ValueError:
            raise ResultFileError(f"{self.path or 'result'}: unknown transcription "
                                  f"{settings.get('method')!r}") from None
        verifier = Verifier(SymbolicDynamics(mechanism), col.tau, col.w)
        return verifier.verify(a["t"], a["q"], a["v"], a["tau"], a["X_points"], a["tau_points"],
                               a["x_tilde"], check_jump=TRANSCRIPTIONS[method].checks_jump,
                               a_points=a["a_points"], lam_points=a["lam_points"])

    def check_mechanism(self, mechanism) -> None:
        """ResultFileError unless this result was computed for ``mechanism``: the same joints,
        actuators and fingerprint (tree, inertias, closures, gravity; fivebar_pin.fingerprint)."""
        from .fingerprint import mechanism_fingerprint
        from .mechanism import Mechanism

        if not isinstance(mechanism, Mechanism):
            raise ResultFileError(f"{self.path or 'result'}: check against a Mechanism, got "
                                  f"{type(mechanism).__name__}")
        names = tuple(self.summary.get("joint_names", ()))
        where = f"{self.path}: " if self.path else ""
        if names != tuple(mechanism.joint_names) or \
                tuple(self.summary.get("actuated_joints", ())) != tuple(mechanism.actuated_joints):
            raise ResultFileError(
                f"{where}result is for mechanism {self.summary.get('mechanism')!r} with joints "
                f"{list(names)}, not {mechanism.name!r} with joints {list(mechanism.joint_names)}")
        saved = self.summary.get("mechanism_sha256")
        if saved is None:
            raise ResultFileError(f"{where}result records no mechanism fingerprint; solve again")
        if saved != mechanism_fingerprint(mechanism):
            src = self.summary.get("urdf")
            recorded = (self.summary.get("gravity") or {}).get("vector_mps2")
            other_gravity = recorded is not None and list(map(float, recorded)) != list(
                map(float, mechanism.gravity))
            gravity = (f"gravity {_vector_text(recorded)} m/s^2, and this {mechanism.name!r} "
                       f"has {_vector_text(mechanism.gravity)} m/s^2 (on the command line: "
                       f"--gravity {' '.join(repr(float(g)) for g in recorded)})"
                       if other_gravity else "")
            if other_gravity and saved == mechanism_fingerprint(mechanism, gravity=recorded):
                raise ResultFileError(f"{where}result was computed with {gravity}")
            differ = ("geometry, inertias, closures or actuators differ" if recorded is not None
                      else "geometry, inertias, closures, actuators or gravity differ")
            raise ResultFileError(
                f"{where}result is for another mechanism than {mechanism.name!r} (same joint "
                f"names, but its {differ}" + (f"; it was computed for {src}" if src else "")
                + (f"; and with {gravity}" if other_gravity else "") + ")")


def _vector_text(v) -> str:
    """(0.0, -9.81, 0.0): a short vector, each number exactly (repr)."""
    return "(" + ", ".join(repr(float(x)) for x in v) + ")"


def starts_like_a_result(path: str | Path) -> bool:
    """True for an existing file whose first bytes are a zip archive's, as every result's
    are (the test :meth:`TrajectoryResult.load` makes first); False if unreadable."""
    try:
        with open(path, "rb") as fh:
            return fh.read(len(_SIGNATURE)) == _SIGNATURE
    except OSError:
        return False


def result_path(path: str | Path) -> Path:
    """``path`` with ``.npz`` appended unless it ends with it (names are kept whole)."""
    path = Path(path)
    return path if path.name.endswith(SUFFIX) else path.with_name(path.name + SUFFIX)


def content_digest(arrays: dict[str, np.ndarray], summary_json: bytes) -> str:
    """SHA-256 over the summary's JSON bytes and every array's name, dtype, shape and bytes
    (sorted by name): an edit anywhere, in the arrays or the summary, changes it."""
    h = hashlib.sha256(b"fivebar_pin result v2\0")
    h.update(len(summary_json).to_bytes(8, "little"))
    h.update(summary_json)
    for key in sorted(arrays):
        arr = np.ascontiguousarray(arrays[key])
        h.update(f"\0{key}\0{arr.dtype.str}\0{arr.shape}\0".encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def validate_arrays(arrays: dict, summary: dict, where: str) -> None:
    """ResultFileError unless the arrays have the shapes of the module table, consistent
    with the summary's joints and actuators, are finite, and times increase."""
    missing = [k for k in ARRAY_KEYS if k not in arrays]
    if missing:
        raise ResultFileError(f"{where}: missing arrays {', '.join(missing)}")
    for key in ("joint_names", "actuated_joints"):
        names = summary.get(key)
        if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
            raise ResultFileError(f"{where}: the summary's {key} is not a list of joint names "
                                  f"({names!r})")
    nv, m = len(summary["joint_names"]), len(summary["actuated_joints"])
    t, tp = arrays["t"], arrays["t_points"]
    if t.ndim != 1 or t.size < 2 or tp.ndim != 2 or tp.shape[0] != t.size - 1:
        raise ResultFileError(f"{where}: t has shape {t.shape} and t_points {tp.shape}: "
                              "expected (N+1,) and (N, Nc)")
    n_el, nc_pts = tp.shape
    expected = {"q": (n_el + 1, nv), "v": (n_el + 1, nv), "tau": (n_el + 1, m),
                "X_points": (n_el, nc_pts, 2 * nv), "a_points": (n_el, nc_pts, nv),
                "tau_points": (n_el, nc_pts, m), "x_tilde": (n_el, 2 * nv)}
    for key, shape in expected.items():
        if arrays[key].shape != shape:
            raise ResultFileError(f"{where}: {key} has shape {arrays[key].shape}, expected "
                                  f"{shape} for {n_el} elements, {nv} joints, {m} actuators")
    lam = arrays["lam_points"]
    if lam.ndim != 3 or lam.shape[:2] != (n_el, nc_pts):
        raise ResultFileError(f"{where}: lam_points has shape {lam.shape}, expected "
                              f"({n_el}, {nc_pts}, closure rows)")
    n_rows = lam.shape[2]
    if arrays["mu"].ndim != 2 or arrays["mu"].shape[0] != n_el or \
            arrays["mu"].shape[1] not in (0, 2 * n_rows):
        raise ResultFileError(f"{where}: mu has shape {arrays['mu'].shape}, expected ({n_el}, "
                              f"{2 * n_rows}) or ({n_el}, 0) for {n_rows} closure rows")
    optional = {"guess_q": (n_el + 1, nv), "guess_tau": (n_el + 1, m),
                "X_points_unprojected": (n_el, nc_pts, 2 * nv)}
    for key, shape in optional.items():
        if key in arrays and arrays[key].shape != shape:
            raise ResultFileError(f"{where}: {key} has shape {arrays[key].shape}, expected {shape}")
    for key in ("w", "lam_g"):
        if key in arrays and arrays[key].ndim != 1:
            raise ResultFileError(f"{where}: {key} has shape {arrays[key].shape}, expected 1-D")
    for key in arrays:
        arr = arrays[key]
        if arr.dtype.kind not in "fiu":
            raise ResultFileError(f"{where}: {key} is not numeric (dtype {arr.dtype})")
        if not np.all(np.isfinite(arr)):
            rows = np.unique(np.nonzero(~np.isfinite(arr.reshape(arr.shape[0], -1)))[0])
            raise ResultFileError(f"{where}: {key} has NaN or inf (rows {rows[:5].tolist()})")
    if not np.all(np.diff(t) > 0):
        raise ResultFileError(f"{where}: knot times t are not strictly increasing")
    inside = (tp > t[:-1, None]) & (tp <= t[1:, None] + 1e-12 * max(1.0, abs(t[-1])))
    if not np.all(inside) or not np.all(np.diff(tp, axis=1) > 0):
        raise ResultFileError(f"{where}: collocation times t_points are not inside their "
                              "elements in increasing order")


_NUMBER = (int, float)
# summary fields the tools read (show, play, plot, robustness, warm starts), with their types
SUMMARY_SCHEMA: dict[str, tuple] = {
    "mechanism": (str,), "mechanism_sha256": (str,), "status": (str,), "solved": (bool,),
    "iterations": (int,), "time_build_s": _NUMBER, "time_guess_s": _NUMBER,
    "time_solve_s": _NUMBER, "joule_energy_J": _NUMBER, "guess_joule_energy_J": _NUMBER,
    "W_IF_J": _NUMBER, "r_p_m": _NUMBER, "r_v_mps": _NUMBER, "e_W": _NUMBER,
    "max_projection_jump": _NUMBER, "energy_balance_max_J": _NUMBER,
    "resim_max_error_q": _NUMBER, "rms_torque_Nm": (list,), "crossings_s": (dict,),
    "warnings": (list,), "guess": (dict,), "settings": (dict,), "checks_passed": (bool,),
    "check_reasons": (list,),
}


def _text_list(value) -> bool:
    return isinstance(value, list) and all(isinstance(v, str) for v in value)


def _limits_field(value) -> bool:
    """{"use": {kind: None | {"use": number, "joint": str}}, "enforced": bool, ...}"""
    use = value.get("use") if isinstance(value, dict) else None
    return isinstance(use, dict) and isinstance(value.get("enforced", True), bool) and all(
        u is None or (isinstance(u, dict) and isinstance(u.get("use"), _NUMBER)
                      and not isinstance(u.get("use"), bool) and isinstance(u.get("joint"), str))
        for u in use.values())


def _gravity_field(value) -> bool:
    return isinstance(value, dict) and all(isinstance(value.get(k), str)
                                           for k in ("text", "reason"))


# fields a result may lack (older files, other commands) that the tools read when present:
# each with the check of its shape (extra_rejections feeds acceptance)
OPTIONAL_SUMMARY_SCHEMA = {
    "extra_rejections": (_text_list, "a list of texts"),
    "warnings": (_text_list, "a list of texts"),
    "limits": (_limits_field, "a map with use {kind: {use, joint}} and enforced"),
    "gravity": (_gravity_field, "a map with text and reason"),
}


def validate_summary(summary: dict, where: str) -> None:
    """ResultFileError unless every field of SUMMARY_SCHEMA is present with its type (the
    crossings a {name: [times]} map, torques and times numbers), and every field of
    OPTIONAL_SUMMARY_SCHEMA that is present has its shape."""
    for key, (ok, shape) in OPTIONAL_SUMMARY_SCHEMA.items():
        if key in summary and summary[key] is not None and not ok(summary[key]):
            raise ResultFileError(f"{where}: the summary's {key!r} is {summary[key]!r:.80}, "
                                  f"not {shape}")
    for key, types in SUMMARY_SCHEMA.items():
        value = summary.get(key, None)
        ok = key in summary and isinstance(value, types) and not (
            isinstance(value, bool) and bool not in types)
        if not ok:
            raise ResultFileError(f"{where}: the summary's {key!r} is "
                                  + ("missing" if key not in summary else
                                     f"{value!r}, not a {'/'.join(t.__name__ for t in types)}"))
    def numbers(values):
        return isinstance(values, list) and all(
            isinstance(v, _NUMBER) and not isinstance(v, bool) for v in values)
    if not numbers(summary["rms_torque_Nm"]):
        raise ResultFileError(f"{where}: the summary's rms_torque_Nm is not a list of numbers")
    if not all(isinstance(k, str) and numbers(v) for k, v in summary["crossings_s"].items()):
        raise ResultFileError(f"{where}: the summary's crossings_s is not a map of time lists")
    if not isinstance(summary["guess"].get("case"), (str, type(None))):
        raise ResultFileError(f"{where}: the summary's guess.case is not a string")


def json_default(obj):
    """json.dumps default for numpy arrays and scalars and enums."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "value"):
        return obj.value
    raise TypeError(f"not JSON serialisable: {type(obj)}")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _sweep_stale_temporaries(path: Path) -> None:
    """Remove temporaries of ``path`` left by a process that was killed mid-write."""
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        parts = tmp.name[len(path.name) + 2:].split(".")
        if parts and parts[0].isdigit() and not _pid_alive(int(parts[0])):
            try:
                tmp.unlink()
            except OSError:
                pass


def _write_temporary(path: Path, write) -> str:
    """A flushed, fsynced temporary file beside ``path`` written by ``write(binary_file)``."""
    _sweep_stale_temporaries(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}.",
                               suffix=".tmp")
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; results are ordinary files
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename is None:  # a full disk: name the file
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
        raise
    return tmp


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _candidates(path: Path):
    yield path
    stem = path.name[: -len(SUFFIX)] if path.name.endswith(SUFFIX) else path.name
    k = 2
    while True:
        yield path.with_name(f"{stem}-{k}{SUFFIX if path.name.endswith(SUFFIX) else ''}")
        k += 1


def _rename_if_free(tmp: str, candidate: Path) -> bool:
    """Without hard links: rename ``tmp`` onto ``candidate`` unless it exists, holding an
    exclusive ``flock`` on the directory itself, so that concurrent writers never both take
    the name. The kernel releases the lock when its holder dies: a killed writer leaves no
    stale lock to break (breaking one would race with a live writer) and no lock file. The
    final name never exists in part: it appears by the rename, whole. Returns False if the
    name is taken."""
    import fcntl

    fd = os.open(candidate.parent, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # a short critical section: wait for it
        if candidate.exists():
            return False
        os.replace(tmp, candidate)
        return True
    finally:
        os.close(fd)  # releases the lock


def place_file(path: Path, data: bytes, replace: bool = False, max_names: int = 10000) -> Path:
    """Write ``data`` to ``path`` atomically: the whole file appears at once or not at all.

    ``replace``: atomically replace an existing ``path``. Otherwise the first free name of
    ``path``, ``NAME-2.npz``, ``NAME-3.npz``, ... is taken with a hard link (which fails if
    the name exists, so concurrent writers never overwrite each other). Returns the path.
    """
    if replace:
        atomic_write(path, lambda f: f.write(data))
        return path
    tmp = _write_temporary(path, lambda f: f.write(data))
    placed = None
    try:
        for candidate in itertools.islice(_candidates(path), max_names):
            try:
                os.link(tmp, candidate)
            except FileExistsError:
                continue
            except OSError:  # no hard links on this file system (vfat, some mounts)
                if not _rename_if_free(tmp, candidate):
                    continue
                tmp = None
            placed = candidate
            _fsync_dir(path.parent)
            return candidate
        raise FileExistsError(f"{path}: {max_names} results of this name exist already")
    except KeyboardInterrupt as exc:
        _mark_written(exc, placed)
        raise
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


def _mark_written(exc: BaseException, placed: Path | None) -> None:
    """An interrupt (Ctrl-C, SIGTERM) that came after the file was in place, whole: it
    carries the path as ``exc.written``, so that the caller says the file exists."""
    if placed is not None:
        exc.written = placed


def atomic_write(path: Path, write) -> None:
    """Write ``path`` through ``write(binary_file)`` into a temp file beside it, then rename
    onto ``path`` (replacing it): exports (HTML pages), and results saved with force."""
    path = Path(path)
    tmp = _write_temporary(path, write)
    try:
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    try:
        _fsync_dir(path.parent)
    except KeyboardInterrupt as exc:
        _mark_written(exc, path)
        raise

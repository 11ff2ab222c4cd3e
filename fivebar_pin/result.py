"""A solved (or failed) trajectory: arrays at knots and collocation points, saved atomically.

Files: ``NAME.npz`` (arrays) and ``NAME.json`` (summary and settings). Arrays, SI units,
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
guess_q, guess_tau (N+1, nv/m)     the initial guess at the knots
X_points_unprojected, nu           with projected collocation states only: the states
                   (N, Nc, ...)    before projection and their multipliers
=================  ==============  ==================================================
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import ResultFileError

ARRAY_KEYS = ("t", "q", "v", "tau", "t_points", "X_points", "a_points", "tau_points",
              "lam_points", "mu", "x_tilde")
FORMAT_VERSION = 1


@dataclass(eq=False)
class TrajectoryResult:
    """A trajectory of a closed chain with its provenance and checks.

    ``arrays`` holds the keys of the module table; ``summary`` the JSON-serialisable
    metadata (status, settings, metrics, mechanism name and joint names).
    """

    arrays: dict[str, np.ndarray]
    summary: dict = field(default_factory=dict)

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
        return bool(self.summary.get("accepted", False))

    # ------------------------------------------------------------------ sampling
    def sample(self, times: np.ndarray) -> dict[str, np.ndarray]:
        """States, accelerations, torques and loop forces at arbitrary times [s].

        Piecewise-linear interpolation through the knots (their projected states and knot
        torques) and the collocation points (where a point falls on a knot time, as Radau's
        last point does, the knot's value is kept). Accelerations and loop forces exist only
        at collocation points and are interpolated between them. Use: an initial guess on
        another grid.
        """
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
        times = np.clip(np.asarray(times, float), t_knots[0], t_knots[-1])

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
    def save(self, path: str | Path) -> Path:
        """Write ``path`` (.npz) and its .json summary, each atomically (temp file + rename).

        The summary records the SHA-256 of the .npz, so a pair left mismatched by an
        interrupted save (new arrays, old summary) is refused by :meth:`load`.
        """
        path = Path(path).with_suffix(".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **self.arrays)
        blob = buffer.getvalue()
        summary = dict(self.summary, format_version=FORMAT_VERSION,
                       arrays_sha256=hashlib.sha256(blob).hexdigest())
        atomic_write(path, lambda f: f.write(blob))
        atomic_write(path.with_suffix(".json"),
                      lambda f: f.write(json.dumps(summary, indent=2, default=json_default).encode()))
        return path

    @classmethod
    def load(cls, path: str | Path) -> "TrajectoryResult":
        """Read a result written by :meth:`save`; ResultFileError if missing or corrupt."""
        path = Path(path)
        if path.suffix == ".json":
            path = path.with_suffix(".npz")
        if not path.exists():
            raise ResultFileError(f"{path}: no such result file")
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: np.array(data[k]) for k in data.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise ResultFileError(f"{path}: not a readable result file ({exc})") from None
        missing = [k for k in ARRAY_KEYS if k not in arrays]
        if missing:
            raise ResultFileError(f"{path}: missing arrays {', '.join(missing)}")
        meta = path.with_suffix(".json")
        try:
            summary = json.loads(meta.read_text())
        except FileNotFoundError:
            raise ResultFileError(f"{meta}: summary file missing beside {path.name}") from None
        except json.JSONDecodeError as exc:
            raise ResultFileError(f"{meta}: corrupt JSON ({exc})") from None
        digest = summary.get("arrays_sha256")
        if digest is not None and digest != hashlib.sha256(path.read_bytes()).hexdigest():
            raise ResultFileError(f"{meta}: summary does not belong to {path.name} (SHA-256 "
                                  "differs: an interrupted or partial save?)")
        n_knots = arrays["t"].shape[0]
        if arrays["q"].shape[0] != n_knots or arrays["tau"].shape[0] != n_knots:
            raise ResultFileError(f"{path}: inconsistent array lengths")
        return cls(arrays, summary)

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
        verifier = Verifier(SymbolicDynamics(mechanism), col.tau, col.w)
        return verifier.verify(a["t"], a["q"], a["v"], a["tau"], a["X_points"], a["tau_points"],
                               a["x_tilde"], check_jump=settings.get("method") != "plain")

    def check_mechanism(self, mechanism) -> None:
        """ResultFileError unless this result was computed for ``mechanism``'s joints."""
        names = tuple(self.summary.get("joint_names", ()))
        if names != tuple(mechanism.joint_names) or \
                tuple(self.summary.get("actuated_joints", ())) != tuple(mechanism.actuated_joints):
            raise ResultFileError(
                f"result is for mechanism {self.summary.get('mechanism')!r} with joints "
                f"{list(names)}, not {mechanism.name!r} with joints {list(mechanism.joint_names)}")


def json_default(obj):
    """json.dumps default for numpy arrays and scalars and enums."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    if hasattr(obj, "value"):
        return obj.value
    raise TypeError(f"not JSON serialisable: {type(obj)}")


def atomic_write(path: Path, write) -> None:
    """Write ``path`` through ``write(binary_file)`` into a temp file beside it, then rename."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; results are ordinary files
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise

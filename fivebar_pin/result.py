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
=================  ==============  ==================================================
"""

from __future__ import annotations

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
        """States and torques at arbitrary times [s], by piecewise-linear interpolation
        through the knots and collocation points (an initial guess for a finer grid)."""
        t_all, order = self._dense_grid()
        times = np.clip(np.asarray(times, float), t_all[0], t_all[-1])
        out = {}
        for key, values in self._dense_values(order).items():
            out[key] = np.stack([np.interp(times, t_all, values[:, i])
                                 for i in range(values.shape[1])], axis=-1)
        return out

    def _dense_grid(self):
        t = self.arrays["t"]
        tp = self.arrays["t_points"]
        t_all = np.concatenate([t[:1], tp.ravel()])
        order = np.argsort(t_all, kind="stable")
        t_all = t_all[order]
        keep = np.concatenate([[True], np.diff(t_all) > 1e-12])
        return t_all[keep], order[keep]

    def _dense_values(self, order):
        n = self.arrays["q"].shape[1]
        X = self.arrays["X_points"].reshape(-1, 2 * n)
        x0 = np.concatenate([self.arrays["q"][0], self.arrays["v"][0]])
        a = self.arrays["a_points"].reshape(-1, n)
        tau = self.arrays["tau_points"].reshape(-1, self.arrays["tau_points"].shape[-1])
        lam = self.arrays["lam_points"].reshape(-1, self.arrays["lam_points"].shape[-1])
        return {
            "x": np.vstack([x0, X])[order],
            "a": np.vstack([a[:1], a])[order],
            "tau": np.vstack([self.arrays["tau"][:1], tau])[order],
            "lam": np.vstack([lam[:1], lam])[order],
        }

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> Path:
        """Write ``path`` (.npz) and its .json summary, each atomically (temp file + rename)."""
        path = Path(path).with_suffix(".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        summary = dict(self.summary, format_version=FORMAT_VERSION)
        _atomic_write(path, lambda f: np.savez_compressed(f, **self.arrays))
        _atomic_write(path.with_suffix(".json"),
                      lambda f: f.write(json.dumps(summary, indent=2, default=_json).encode()))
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
        n_knots = arrays["t"].shape[0]
        if arrays["q"].shape[0] != n_knots or arrays["tau"].shape[0] != n_knots:
            raise ResultFileError(f"{path}: inconsistent array lengths")
        return cls(arrays, summary)

    def check_mechanism(self, mechanism) -> None:
        """ResultFileError unless this result was computed for ``mechanism``'s joints."""
        names = tuple(self.summary.get("joint_names", ()))
        if names != tuple(mechanism.joint_names) or \
                tuple(self.summary.get("actuated_joints", ())) != tuple(mechanism.actuated_joints):
            raise ResultFileError(
                f"result is for mechanism {self.summary.get('mechanism')!r} with joints "
                f"{list(names)}, not {mechanism.name!r} with joints {list(mechanism.joint_names)}")


def _json(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    if hasattr(obj, "value"):
        return obj.value
    raise TypeError(f"not JSON serialisable: {type(obj)}")


def _atomic_write(path: Path, write) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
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

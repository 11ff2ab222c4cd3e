"""Joint limits from the model: position, velocity and effort bounds of the NLP.

Pinocchio fills ``model.lowerPositionLimit`` / ``upperPositionLimit`` (nq), ``velocityLimit``
and ``effortLimit`` (nv) from URDF ``<limit lower upper velocity effort>``; an MJCF file's
reader (:mod:`fivebar_pin.formats.mjcf`) writes the joint ``range`` and, as ``effortLimit``,
the bound on the motor command from ``ctrlrange``, ``forcerange`` and ``actuatorfrcrange``
over the gear. Conventions read here:

- a bound whose magnitude is >= :data:`UNBOUNDED` (1e9) is no bound: URDF continuous joints
  are loaded as revolute joints with +-1e10 limits (``fivebar_pin.formats``), and Pinocchio
  writes +-inf or float max where a file gives none;
- a velocity or effort limit of exactly 0 is no bound either (URDF makes both attributes
  mandatory in ``<limit>``, and files write 0 for "not given"; a true zero effort limit would
  mean an actuator that cannot act);
- the effort limit of an actuator is the ``effortLimit`` of its joint [N m or N], a bound on
  the actuator's own tau (for a geared MJCF motor, the command; joint torque = gear * tau).

Units: positions [rad or m], velocities [rad/s or m/s], efforts [N m or N], in Pinocchio joint
order (nq == nv here) and actuated order for efforts. Unbounded entries are +-inf.

The planner makes them bounds of the NLP (:mod:`fivebar_pin.ocp.transcription`) at every knot
and collocation point, unless the problem says ``use_model_limits=False``
(``--ignore-limits``). :func:`limit_use` reports, per kind, the largest use of a limit along a
trajectory (1 = at the bound; how close a sample comes to the nearer bound, each side on its
own scale, defined there); :func:`limit_violations` names the samples beyond them, with the
tolerance of :func:`outside_limits` (each side's own bound sets its slack), which
:meth:`JointLimits.state_violations` applies to a start or goal as well.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

UNBOUNDED = 1e9  # |limit| >= this is no limit
LIMIT_RTOL = 1e-6  # a sample beyond a bound by more than this fraction of that bound: violation
LIMIT_ATOL = 1e-9  # ... plus this absolute slack [rad, rad/s, N m] (IPOPT's bound relaxation)
KINDS = ("position", "velocity", "effort")


def _readonly(a) -> np.ndarray:
    out = np.array(a, dtype=float).ravel()
    out.setflags(write=False)
    return out


def _clean(values, sign: float = 1.0, zero_is_none: bool = False) -> np.ndarray:
    v = np.array(values, dtype=float).ravel()
    none = ~np.isfinite(v) | (np.abs(v) >= UNBOUNDED)
    if zero_is_none:
        none |= v == 0.0
    v[none] = sign * np.inf
    return v


@dataclass(frozen=True, eq=False)
class JointLimits:
    """Bounds of one mechanism (read-only arrays; +-inf where there is none).

    Attributes:
        q_lower, q_upper: (nv,) position bounds [rad or m].
        v_max: (nv,) |v_i| <= v_max_i [rad/s or m/s].
        tau_max: (m,) |tau_i| <= tau_max_i [N m or N], actuated order.
        joint_names, actuated_joints: names for reports.
    """

    q_lower: np.ndarray
    q_upper: np.ndarray
    v_max: np.ndarray
    tau_max: np.ndarray
    joint_names: tuple[str, ...] = ()
    actuated_joints: tuple[str, ...] = ()

    def __post_init__(self):
        for name in ("q_lower", "q_upper", "v_max", "tau_max"):
            object.__setattr__(self, name, _readonly(getattr(self, name)))
        if np.any(self.q_lower > self.q_upper):
            bad = int(np.flatnonzero(self.q_lower > self.q_upper)[0])
            raise ValueError(f"position limits of joint {bad} have lower > upper "
                             f"({self.q_lower[bad]} > {self.q_upper[bad]})")
        if np.any(self.v_max <= 0) or np.any(self.tau_max <= 0):
            raise ValueError("velocity and effort limits must be positive (or inf)")

    @classmethod
    def from_mechanism(cls, mechanism) -> "JointLimits":
        """The limits of ``mechanism``'s Pinocchio model (conventions of the module)."""
        model = mechanism.model
        act = mechanism.actuated_indices()
        effort = _clean(model.effortLimit, zero_is_none=True)
        return cls(_clean(model.lowerPositionLimit, -1.0), _clean(model.upperPositionLimit),
                   _clean(model.velocityLimit, zero_is_none=True), effort[act],
                   tuple(mechanism.joint_names), tuple(mechanism.actuated_joints))

    @classmethod
    def none(cls, mechanism) -> "JointLimits":
        """No bounds at all."""
        n, m = mechanism.nv, mechanism.n_actuated
        return cls(np.full(n, -np.inf), np.full(n, np.inf), np.full(n, np.inf),
                   np.full(m, np.inf), tuple(mechanism.joint_names),
                   tuple(mechanism.actuated_joints))

    def tightened(self, velocity_bound: float | None = None,
                  torque_bound: float | None = None) -> "JointLimits":
        """These limits with scalar bounds on every |v_i| and |tau_i| folded in (the smaller
        of the two wins)."""
        v = self.v_max if velocity_bound is None else np.minimum(self.v_max, velocity_bound)
        t = self.tau_max if torque_bound is None else np.minimum(self.tau_max, torque_bound)
        return JointLimits(self.q_lower, self.q_upper, v, t, self.joint_names,
                           self.actuated_joints)

    @property
    def bounded(self) -> dict[str, bool]:
        """Per kind: does any joint have a finite bound?"""
        return {"position": bool(np.any(np.isfinite(self.q_lower) | np.isfinite(self.q_upper))),
                "velocity": bool(np.any(np.isfinite(self.v_max))),
                "effort": bool(np.any(np.isfinite(self.tau_max)))}

    def as_dict(self) -> dict:
        """JSON-ready (None for no bound)."""
        def js(a):
            return [None if not np.isfinite(x) else float(x) for x in a]
        return {"q_lower": js(self.q_lower), "q_upper": js(self.q_upper),
                "v_max": js(self.v_max), "tau_max": js(self.tau_max)}

    def state_violations(self, x: np.ndarray, what: str) -> list[str]:
        """Why a state [q; v] breaks the position or velocity limits (empty if it does not).

        The tolerance is :func:`outside_limits`'s, the one :func:`limit_violations` applies
        to a trajectory."""
        n = self.q_lower.size
        q, v = np.asarray(x[:n], float), np.asarray(x[n:], float)
        bad_q = outside_limits(q, self.q_lower, self.q_upper)
        bad_v = outside_limits(v, -self.v_max, self.v_max)
        out = []
        for i in range(n):
            name = self.joint_names[i] if i < len(self.joint_names) else str(i)
            lo, hi = self.q_lower[i], self.q_upper[i]
            if bad_q[i]:
                out.append(f"{what}: joint {name} at {q[i]:.6g} is outside its position limits "
                           f"[{lo:.6g}, {hi:.6g}]")
            if bad_v[i]:
                out.append(f"{what}: joint {name} moves at {v[i]:.6g}, beyond its velocity "
                           f"limit {self.v_max[i]:.6g}")
        return out


def _slack(bound) -> np.ndarray:
    """The tolerance of one bound: LIMIT_ATOL + LIMIT_RTOL * |bound| (0 for no bound)."""
    b = np.asarray(bound, float)
    with np.errstate(invalid="ignore", over="ignore"):
        return np.where(np.isfinite(b), LIMIT_ATOL + LIMIT_RTOL * np.abs(b), 0.0)


def outside_limits(values, lower, upper) -> np.ndarray:
    """Which ``values`` (..., n) break the bounds ``lower``, ``upper`` (n,): below
    ``lower - slack(lower)`` or above ``upper + slack(upper)``, where the slack of each side is
    LIMIT_ATOL + LIMIT_RTOL * |that side's bound| (the bound that is crossed, not the larger
    one: with limits [-1e3, 0.5] the upper side's tolerance is 5e-7, not 1e-3). NaN is
    outside. The one test of :meth:`JointLimits.state_violations` and
    :func:`limit_violations`."""
    x = np.asarray(values, float)
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    inside = (x >= lo - _slack(lo)) & (x <= hi + _slack(hi))
    return ~inside


USE_UNIT = 1.0  # [rad or m, rad/s or m/s, N m or N]: floor of a side's use scale, |bound| + 1


def _use(values: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """(K, n) use of the bounds (definition in :func:`limit_use`); 0 where unbounded."""
    x = np.asarray(values, float)
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    with np.errstate(invalid="ignore", over="ignore"):
        half = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (hi - lo), np.inf)
        use = np.zeros_like(x)
        for bound, dist in ((lo, x - lo[None, :]), (hi, hi[None, :] - x)):
            scale = np.maximum(np.minimum(half, np.abs(bound) + USE_UNIT), 1e-300)
            side = np.where(np.isfinite(bound)[None, :], 1.0 - dist / scale[None, :], 0.0)
            use = np.maximum(use, side)  # NaN (a NaN sample) propagates
    return use


def limit_use(limits: JointLimits, times: np.ndarray, q: np.ndarray, v: np.ndarray,
              tau: np.ndarray, tau_times: np.ndarray | None = None) -> dict:
    """The largest use of each kind of limit over samples (K,) of q, v (K, nv) and tau
    (K', m) at ``tau_times`` (K',) (default: ``times``).

    Returns ``{kind: {"use": u, "joint": name, "value": x, "limit": [lo, hi] or L, "t_s": t}``
    or ``{kind: None}`` where no joint has that limit; ``value`` and ``t_s`` are the sample
    of largest use.

    ``use`` says how close a sample comes to the nearer bound it approaches: per side with a
    bound b, u_b = 1 - d_b / S_b, where d_b is the distance from x to b (negative beyond it)
    and S_b = min(half-range, |b| + USE_UNIT) with USE_UNIT = 1 [rad or m; rad/s; N m]; the
    use is the larger of the two sides' u_b, and never below 0. So 1 = at a bound, > 1 beyond
    it, 0 at the middle or farther than S_b from both bounds.

    - For an ordinary range (half-range <= |b| + 1 on both sides: every symmetric [-L, L],
      hence every velocity and effort limit, and e.g. [-1, 3]) this is the earlier measure,
      |x - mid| / half-range: |x| / L for symmetric bounds, 0.5 half-way from the middle.
    - For a range with one huge side, e.g. [-1e3, 0.5] (a one-sided limit written with a
      large stand-in), the half-range (500) no longer sets the scale of the 0.5 side: x = 0
      has use 1 - 0.5 / 1.5 = 0.667 (|x - mid| / half-range said 0.999 for any x near 0),
      and x = 0.5 use 1. The scale of a side stays finite for huge bounds of the other side,
      and does not vanish for a bound at 0 (S_b >= 1).
    - A one-sided bound (the other side none): S_b = |b| + 1.
    """
    out: dict = {}
    times = np.asarray(times, float)
    sets = {"position": (np.asarray(q), limits.q_lower, limits.q_upper, limits.joint_names),
            "velocity": (np.asarray(v), -limits.v_max, limits.v_max, limits.joint_names),
            "effort": (np.asarray(tau), -limits.tau_max, limits.tau_max, limits.actuated_joints)}
    for kind, (values, lo, hi, names) in sets.items():
        if not limits.bounded[kind] or values.size == 0:
            out[kind] = None
            continue
        use = _use(values, lo, hi)
        k, i = np.unravel_index(int(np.argmax(use)), use.shape)
        t = times if kind != "effort" or tau_times is None else np.asarray(tau_times, float)
        out[kind] = _use_entry(kind, use, values, lo, hi, names, t, k, i)
    return out


def _use_entry(kind, use, values, lo, hi, names, t, k, i) -> dict:
    limit = [float(lo[i]), float(hi[i])] if kind == "position" else float(hi[i])
    return {"use": float(use[k, i]), "joint": names[i] if i < len(names) else str(i),
            "value": float(values[k, i]), "limit": limit, "t_s": float(t[k])}


def limit_violations(limits: JointLimits, times, q, v, tau, tau_times=None) -> list[str]:
    """One line per kind whose limit a sample breaks (:func:`outside_limits`: beyond the
    crossed bound by more than LIMIT_RTOL of that bound plus LIMIT_ATOL), naming the worst
    joint (largest use among the breaking samples), its value and time; empty when all are
    kept."""
    times = np.asarray(times, float)
    sets = {"position": (np.asarray(q), limits.q_lower, limits.q_upper, limits.joint_names),
            "velocity": (np.asarray(v), -limits.v_max, limits.v_max, limits.joint_names),
            "effort": (np.asarray(tau), -limits.tau_max, limits.tau_max, limits.actuated_joints)}
    out = []
    for kind, (values, lo, hi, names) in sets.items():
        if not limits.bounded[kind] or values.size == 0:
            continue
        values = np.asarray(values, float).reshape(-1, lo.size)
        bounded = (np.isfinite(lo) | np.isfinite(hi))[None, :]
        bad = outside_limits(values, lo, hi) & bounded
        if not np.any(bad):
            continue
        use = _use(values, lo, hi)
        rank = np.where(bad, np.nan_to_num(use, nan=np.inf), -np.inf)
        k, i = np.unravel_index(int(np.argmax(rank)), rank.shape)
        t = times if kind != "effort" or tau_times is None else np.asarray(tau_times, float)
        u = _use_entry(kind, use, values, lo, hi, names, t, k, i)
        out.append(f"{kind} limit of joint {u['joint']} broken: {u['value']:.6g} at "
                   f"t = {u['t_s']:.3f} s (limit {u['limit']}, use {u['use']:.4f})")
    return out


def limits_report(problem, times, q, v, tau, tau_times=None
                  ) -> tuple[dict, list[str], list[str]]:
    """(summary entry, rejections, warnings) of a trajectory's samples against the limits.

    The bounds the NLP had to respect (``problem.limits``) reject a trajectory that breaks
    them. With ``use_model_limits=False`` the model's own limits are still reported, and
    breaking them is a warning, not a rejection (the user asked to ignore them).
    """
    enforced = problem.limits
    model = JointLimits.from_mechanism(problem.mechanism)
    reported = model.tightened(problem.velocity_bound, problem.torque_bound)
    entry = {"enforced": bool(problem.use_model_limits), "bounded": reported.bounded,
             "use": limit_use(reported, times, q, v, tau, tau_times)}
    rejections = limit_violations(enforced, times, q, v, tau, tau_times)
    warnings = []
    if not problem.use_model_limits:
        warnings = [f"{w} (model limits ignored: --ignore-limits)"
                    for w in limit_violations(model, times, q, v, tau, tau_times)]
    return entry, rejections, warnings

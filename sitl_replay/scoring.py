"""The paper's prediction-error metric and the flight phases, as pure numpy functions.

Metric (paper, Fig. 3): for a prediction made at t0 for the horizon h,
``e = |R_est(t0 + h) - R_true(t0 + h)| / s`` in % of ``s = |V_true(t0)| h``, the arc
length flown in h at the speed of t0 (400 ft/s * 1 s = 400 ft).

Phases, from the truth (the paper's steady / maneuvering / quasi-steady segments of
its turn reversals):

- a truth sample is *active* when the bank-angle rate |dphi/dt| exceeds
  ``roll_rate_radps`` or the rate of change of the c.g. acceleration in body axes,
  |d(a_G)/dt|_B (the quantity the paper's blend weight K_W switches on), exceeds
  ``accel_rate_mps3``;
- active runs closer than ``merge_gap_s`` are merged and runs shorter than
  ``min_run_s`` dropped; the maneuver spans from the first run's start to the last
  run's end;
- a prediction (t0, h) is *steady* when its whole window [t0, t0 + h] ends before the
  maneuver starts, *quasi-steady* when t0 is at or after the maneuver's end, and
  *maneuvering* otherwise (its window overlaps the maneuver). With no maneuver every
  prediction is steady. The phase of a prediction thus depends on h: a prediction
  made in steady flight that reaches into the maneuver is not counted as steady.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

STEADY, MANEUVERING, QUASI_STEADY = 0, 1, 2
PHASE_NAMES: tuple[str, ...] = ("steady", "maneuvering", "quasi-steady")
DEG = np.pi / 180.0
FT_M = 0.3048


@dataclass(frozen=True)
class PhaseRule:
    """Thresholds of the phase detection (see the module docstring)."""

    roll_rate_radps: float = 3.0 * DEG
    accel_rate_mps3: float = 3.0 * FT_M  # the paper's K_W = 1 threshold, 3 ft/s^3
    merge_gap_s: float = 1.0
    min_run_s: float = 0.25

    def __post_init__(self) -> None:
        for name in ("roll_rate_radps", "accel_rate_mps3", "merge_gap_s", "min_run_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be finite and >= 0, got {v}")

    def describe(self) -> str:
        return (f"maneuvering where |dphi/dt| > {self.roll_rate_radps / DEG:g} deg/s or "
                f"|d(a_G)/dt|_body > {self.accel_rate_mps3:g} m/s^3 "
                f"({self.accel_rate_mps3 / FT_M:g} ft/s^3); runs merged across gaps "
                f"< {self.merge_gap_s:g} s, runs < {self.min_run_s:g} s dropped; a "
                f"prediction is steady if [t0, t0+h] ends before the maneuver, "
                f"quasi-steady if t0 is after it, else maneuvering")


@dataclass(frozen=True)
class ManeuverSpan:
    """The maneuver found in a truth: [start_s, end_s) on the truth's time base, and the
    merged active runs it is made of, ``(R, 2)`` seconds. ``start_s`` is None when the
    truth has no maneuver."""

    start_s: float | None
    end_s: float | None
    runs_s: np.ndarray


def R_ned_from_body(euler_rad: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations from 3-2-1 Euler angles (roll, pitch, yaw): v_ned = R @ v_body."""
    phi, theta, psi = euler_rad[:, 0], euler_rad[:, 1], euler_rad[:, 2]
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    R = np.empty((euler_rad.shape[0], 3, 3))
    R[:, 0, 0] = ct * cp
    R[:, 0, 1] = sf * st * cp - cf * sp
    R[:, 0, 2] = cf * st * cp + sf * sp
    R[:, 1, 0] = ct * sp
    R[:, 1, 1] = sf * st * sp + cf * cp
    R[:, 1, 2] = cf * st * sp - sf * cp
    R[:, 2, 0] = -st
    R[:, 2, 1] = sf * ct
    R[:, 2, 2] = cf * ct
    return R


def roll_rate_radps(euler_rad: np.ndarray, omega_body_radps: np.ndarray) -> np.ndarray:
    """Bank-angle rate dphi/dt = p + tan(theta) (q sin(phi) + r cos(phi)), (N,)."""
    phi, theta = euler_rad[:, 0], euler_rad[:, 1]
    p, q, r = omega_body_radps.T
    return p + np.tan(theta) * (q * np.sin(phi) + r * np.cos(phi))


def accel_rate_body_mps3(euler_rad: np.ndarray, omega_body_radps: np.ndarray,
                         acc_ned_mps2: np.ndarray, jerk_ned_mps3: np.ndarray) -> np.ndarray:
    """d(a_G)/dt in body axes, (N, 3): a_B = L_BI a, so da_B/dt = L_BI jerk - w x a_B
    (Eq. 10 read backwards: A = da_B/dt + w x a_B)."""
    R = R_ned_from_body(euler_rad)
    a_b = np.einsum("nji,nj->ni", R, acc_ned_mps2)
    j_b = np.einsum("nji,nj->ni", R, jerk_ned_mps3)
    return j_b - np.cross(omega_body_radps, a_b)


def curvature_torsion(vel: np.ndarray, acc: np.ndarray, jerk: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """k1 = |V x a| / |V|^3 and k2 = det(V, a, A) / |V x a|^2 (Eq. 2), with A the jerk,
    all in one inertial frame, (N,) each; k2 is NaN where |V x a| is ~0."""
    va = np.cross(vel, acc)
    n_va = np.linalg.norm(va, axis=1)
    speed = np.linalg.norm(vel, axis=1)
    k1 = n_va / np.maximum(speed, 1e-12) ** 3
    det = np.einsum("ni,ni->n", va, jerk)
    with np.errstate(divide="ignore", invalid="ignore"):
        k2 = np.where(n_va > 1e-9 * np.maximum(speed, 1.0) ** 2, det / n_va**2, np.nan)
    return k1, k2


def active_mask(time_s: np.ndarray, roll_rate: np.ndarray, accel_rate_norm: np.ndarray,
                rule: PhaseRule) -> np.ndarray:
    """Per-sample maneuvering indicator before merging, (N,) bool."""
    del time_s
    return (np.abs(roll_rate) > rule.roll_rate_radps) | (accel_rate_norm > rule.accel_rate_mps3)


def _runs(mask: np.ndarray) -> np.ndarray:
    """Index runs [i0, i1) of True in ``mask``, (R, 2)."""
    m = np.concatenate([[False], mask.astype(bool), [False]])
    d = np.diff(m.astype(np.int8))
    return np.column_stack([np.flatnonzero(d == 1), np.flatnonzero(d == -1)])


def find_maneuver(time_s: np.ndarray, active: np.ndarray, rule: PhaseRule) -> ManeuverSpan:
    """Merge and filter the active runs and return the maneuver's span."""
    runs = _runs(active)
    if runs.size == 0:
        return ManeuverSpan(None, None, np.zeros((0, 2)))
    dt = float(np.median(np.diff(time_s))) if time_s.size > 1 else 0.0
    t_run = np.column_stack([time_s[runs[:, 0]], time_s[runs[:, 1] - 1] + dt])
    merged: list[list[float]] = [list(t_run[0])]
    for a, b in t_run[1:]:
        if a - merged[-1][1] < rule.merge_gap_s:
            merged[-1][1] = b
        else:
            merged.append([a, b])
    kept = np.array([r for r in merged if r[1] - r[0] >= rule.min_run_s]).reshape(-1, 2)
    if kept.size == 0:
        return ManeuverSpan(None, None, kept)
    return ManeuverSpan(float(kept[0, 0]), float(kept[-1, 1]), kept)


def classify(t0_s: np.ndarray, horizons_s: np.ndarray, span: ManeuverSpan) -> np.ndarray:
    """Phase code of each prediction (t0_s[i], horizons_s[j]), (N, H) int8."""
    n, h = t0_s.shape[0], horizons_s.shape[0]
    out = np.full((n, h), STEADY, dtype=np.int8)
    if span.start_s is None:
        return out
    t_end = t0_s[:, None] + horizons_s[None, :]
    out[t_end >= span.start_s] = MANEUVERING
    out[np.broadcast_to(t0_s[:, None] >= span.end_s, (n, h))] = QUASI_STEADY
    return out


def hermite(t_s: np.ndarray, x: np.ndarray, dx: np.ndarray, tq_s: np.ndarray) -> np.ndarray:
    """Cubic Hermite interpolation of samples x (N, 3) with derivatives dx (N, 3) at the
    times ``tq_s`` (any shape); NaN outside [t_s[0], t_s[-1]]. Exact at the samples and
    for cubics; error O(dt^4 |x''''|)."""
    tq = np.asarray(tq_s, dtype=np.float64)
    flat = tq.reshape(-1)
    out = np.full((flat.size, x.shape[1]), np.nan)
    ok = (flat >= t_s[0]) & (flat <= t_s[-1])
    tk = flat[ok]
    i = np.clip(np.searchsorted(t_s, tk, side="right") - 1, 0, t_s.size - 2)
    h = t_s[i + 1] - t_s[i]
    u = ((tk - t_s[i]) / h)[:, None]
    u2, u3 = u * u, u * u * u
    h00 = 2 * u3 - 3 * u2 + 1
    h10 = u3 - 2 * u2 + u
    h01 = -2 * u3 + 3 * u2
    h11 = u3 - u2
    hh = h[:, None]
    out[ok] = h00 * x[i] + h10 * hh * dx[i] + h01 * x[i + 1] + h11 * hh * dx[i + 1]
    return out.reshape((*tq.shape, x.shape[1]))


def error_pct(pred_ned_m: np.ndarray, true_ned_m: np.ndarray, speed_mps: np.ndarray,
              horizons_s: np.ndarray) -> np.ndarray:
    """|R_est - R_true| / (|V(t0)| h) * 100, (N, H); inputs (N, H, 3), (N, H, 3), (N,), (H,).
    NaN where the prediction or the truth is missing."""
    dist = np.linalg.norm(pred_ned_m - true_ned_m, axis=2)
    s_m = speed_mps[:, None] * horizons_s[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(s_m > 0, 100.0 * dist / s_m, np.nan)


def cell_stats(values: np.ndarray) -> dict[str, float | int]:
    """mean, 95th percentile, max and count of the finite values (NaN when none)."""
    v = values[np.isfinite(values)]
    if v.size == 0:
        return {"mean": float("nan"), "p95": float("nan"), "max": float("nan"), "n": 0}
    return {"mean": float(v.mean()), "p95": float(np.percentile(v, 95)),
            "max": float(v.max()), "n": int(v.size)}


def arc_length_m(time_s: np.ndarray, vel_ned_mps: np.ndarray) -> np.ndarray:
    """Curvilinear abscissa s0 along the truth (trapezoidal |V| dt), (N,), 0 at the start."""
    speed = np.linalg.norm(vel_ned_mps, axis=1)
    ds = 0.5 * (speed[1:] + speed[:-1]) * np.diff(time_s)
    return np.concatenate([[0.0], np.cumsum(ds)])


__all__ = ["MANEUVERING", "PHASE_NAMES", "QUASI_STEADY", "STEADY", "ManeuverSpan", "PhaseRule",
           "R_ned_from_body", "accel_rate_body_mps3", "active_mask", "arc_length_m",
           "cell_stats", "classify", "curvature_torsion", "error_pct", "find_maneuver",
           "hermite", "roll_rate_radps"]

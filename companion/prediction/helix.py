"""The helix predictor (Eq. 5): steady flight as a cylindrical helix in the Frenet frame.

With K = sqrt(k1^2 + k2^2) and u = K s (s the curvilinear abscissa, |V| (t - t0)):

    x_F = (k2^2/K^2) s + (k1^2/K^3) sin(K s)  = s - k1^2 s^3 f3(u)
    y_F = (k1/K^2) (1 - cos(K s))             = k1 s^2 f2(u)
    z_F = (k1 k2/K^2) s - (k1 k2/K^3) sin(K s) = k1 k2 s^3 f3(u)

with f2(u) = (1 - cos u)/u^2 and f3(u) = (u - sin u)/u^3. The right-hand forms are
the same numbers written so that nothing cancels as K s -> 0: below u = 0.25 the
f's are their Taylor series (truncation below 1e-15 relative), so the predictor is
exact to rounding for a circle, a helix, a nearly straight path and a straight line
(k1 = k2 = 0) alike. Everything is vectorised over the horizons (and broadcasts over
arrays of k1, k2).
"""

from __future__ import annotations

import math

import numpy as np

SERIES_BELOW = 0.25  # |u| below which f2, f3, sinc are their Taylor series
SMALL_N = 16  # up to this many arc lengths plain floats beat numpy's per-call cost
_NAN3 = (math.nan, math.nan, math.nan)


def _series_f2(u2: np.ndarray) -> np.ndarray:
    """(1 - cos u)/u^2 from u^2."""
    return 0.5 - u2 * (1 / 24 - u2 * (1 / 720 - u2 * (1 / 40320 - u2 / 3628800)))


def _series_f3(u2: np.ndarray) -> np.ndarray:
    """(u - sin u)/u^3 from u^2."""
    return 1 / 6 - u2 * (1 / 120 - u2 * (1 / 5040 - u2 * (1 / 362880 - u2 / 39916800)))


def _series_sinc(u2: np.ndarray) -> np.ndarray:
    """sin(u)/u from u^2."""
    return 1.0 - u2 * (1 / 6 - u2 * (1 / 120 - u2 * (1 / 5040 - u2 / 362880)))


def _direct_functions(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """f2, f3, sinc by their closed forms (for |u| >= SERIES_BELOW)."""
    sin_u = np.sin(u)
    half = np.sin(0.5 * u) / (0.5 * u)
    return 0.5 * half * half, (u - sin_u) / (u * u * u), sin_u / u


def helix_functions_float(u: float) -> tuple[float, float, float]:
    """``helix_functions`` of one float (the same operations, so the same numbers)."""
    if abs(u) < SERIES_BELOW:
        u2 = u * u
        return _series_f2(u2), _series_f3(u2), _series_sinc(u2)
    if not math.isfinite(u):
        return _NAN3
    sin_u = math.sin(u)
    half = math.sin(0.5 * u) / (0.5 * u)
    return 0.5 * half * half, (u - sin_u) / (u * u * u), sin_u / u


def _small(s: np.ndarray, k1: np.ndarray, k2: np.ndarray) -> bool:
    return s.ndim == 1 and s.size <= SMALL_N and k1.ndim == 0 and k2.ndim == 0


def _into(vals: list[float], n: int, out: np.ndarray | None) -> np.ndarray:
    if out is None:
        return np.array(vals).reshape(n, 3)
    out[...] = np.array(vals).reshape(n, 3)
    return out


def helix_functions(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """f2(u) = (1 - cos u)/u^2, f3(u) = (u - sin u)/u^3 and sinc(u) = sin(u)/u, stable at 0."""
    u = np.asarray(u, dtype=np.float64)
    small = np.abs(u) < SERIES_BELOW
    if u.ndim == 1:
        # the same numbers without evaluating both branches everywhere
        n_small = int(np.count_nonzero(small))
        if n_small == 0:
            return _direct_functions(u)
        if n_small == u.size:
            u2 = u * u
            return _series_f2(u2), _series_f3(u2), _series_sinc(u2)
        f2, f3, sinc = np.empty(u.size), np.empty(u.size), np.empty(u.size)
        us = u[small]
        u2 = us * us
        f2[small], f3[small], sinc[small] = _series_f2(u2), _series_f3(u2), _series_sinc(u2)
        big = ~small
        f2[big], f3[big], sinc[big] = _direct_functions(u[big])
        return f2, f3, sinc
    u2 = u * u
    us = np.where(small, 1.0, u)
    sin_u = np.sin(us)
    half = np.sin(0.5 * us) / (0.5 * us)
    f2 = np.where(small, _series_f2(u2), 0.5 * half * half)
    f3 = np.where(small, _series_f3(u2), (us - sin_u) / (us * us * us))
    sinc = np.where(small, _series_sinc(u2), sin_u / us)
    return f2, f3, sinc


def helix_frenet(k1_per_m: float | np.ndarray, k2_per_m: float | np.ndarray,
                 s_m: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Eq. 5: position increment (x_F, y_F, z_F) along the helix at arc lengths ``s_m``.

    ``s_m`` is ``(H,)`` (broadcasts with ``k1_per_m``, ``k2_per_m``); the result is
    ``s_m.shape + (3,)``, written into ``out`` when given.
    """
    s = np.asarray(s_m, dtype=np.float64)
    k1 = np.asarray(k1_per_m, dtype=np.float64)
    k2 = np.asarray(k2_per_m, dtype=np.float64)
    if _small(s, k1, k2):
        k1f, k2f = float(k1), float(k2)
        K = math.sqrt(k1f * k1f + k2f * k2f)
        kk, k12 = k1f * k1f, k1f * k2f
        vals: list[float] = []
        for si in s.tolist():
            f2, f3, _ = helix_functions_float(K * si)
            s2 = si * si
            s3f3 = s2 * si * f3
            vals += (si - kk * s3f3, k1f * s2 * f2, k12 * s3f3)
        return _into(vals, s.size, out)
    K = np.sqrt(k1 * k1 + k2 * k2)
    f2, f3, _ = helix_functions(K * s)
    s2 = s * s
    s3f3 = s2 * s * f3
    shape = (*np.broadcast_shapes(s.shape, k1.shape, k2.shape), 3)
    if out is None:
        out = np.empty(shape)
    out[..., 0] = s - k1 * k1 * s3f3
    out[..., 1] = k1 * s2 * f2
    out[..., 2] = k1 * k2 * s3f3
    return out


def helix_frenet_tangent(k1_per_m: float | np.ndarray, k2_per_m: float | np.ndarray,
                         s_m: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """d(x_F, y_F, z_F)/ds of Eq. 5: the unit tangent along the helix (times |V|: velocity).

    dx/ds = 1 - k1^2 s^2 f2, dy/ds = k1 s sinc(K s), dz/ds = k1 k2 s^2 f2.
    """
    s = np.asarray(s_m, dtype=np.float64)
    k1 = np.asarray(k1_per_m, dtype=np.float64)
    k2 = np.asarray(k2_per_m, dtype=np.float64)
    if _small(s, k1, k2):
        k1f, k2f = float(k1), float(k2)
        K = math.sqrt(k1f * k1f + k2f * k2f)
        kk, k12 = k1f * k1f, k1f * k2f
        vals: list[float] = []
        for si in s.tolist():
            f2, _, sinc = helix_functions_float(K * si)
            s2f2 = si * si * f2
            vals += (1.0 - kk * s2f2, k1f * si * sinc, k12 * s2f2)
        return _into(vals, s.size, out)
    K = np.sqrt(k1 * k1 + k2 * k2)
    f2, _, sinc = helix_functions(K * s)
    s2f2 = s * s * f2
    shape = (*np.broadcast_shapes(s.shape, k1.shape, k2.shape), 3)
    if out is None:
        out = np.empty(shape)
    out[..., 0] = 1.0 - k1 * k1 * s2f2
    out[..., 1] = k1 * s * sinc
    out[..., 2] = k1 * k2 * s2f2
    return out

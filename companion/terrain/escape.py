"""Escape maneuvers as kinematic point-mass paths, vectorised over start states.

After the reaction delay the aircraft rolls at the roll-rate limit toward a target
bank, then pulls with the load factor rising at the onset rate to n_max, until the
climb angle reaches ``escape_climb_rad`` (then holds it). Flight-path (wind) axes,
constant speed, flat Earth:

    dgamma/dt = g (n cos(mu) - cos(gamma)) / V
    dchi/dt   = g n sin(mu) / (V cos(gamma))
    dR/dt     = V (cos(gamma) cos(chi), cos(gamma) sin(chi), -sin(gamma))   (NED)

gamma climb angle, chi track angle (from north, east positive), mu bank about the
velocity (right wing down positive), n normal load factor. The escapes, in the spirit
of the F-16 Auto-GCAS roll-to-wings-level-and-pull and the cones of Eq. 17:

- ``wings_level_pull``: roll to mu = 0 unloaded (n <= 1), then pull;
- ``climb_left`` / ``climb_right``: roll to -/+ bank_limit, then pull (climbing turn);
- ``pull_now``: pull at the present bank, no roll.

Speed loss in the pull is not modelled (energy is assumed sufficient).
"""

from __future__ import annotations

import math

import numpy as np

from companion.terrain.params import GpwsParams

G_MPS2 = 9.80665
ESCAPE_NAMES: tuple[str, ...] = ("wings_level_pull", "climb_left", "climb_right", "pull_now")
_GAMMA_MIN = -0.5 * math.pi + 1e-3


def bank_and_load_factor(vel_ned_mps: np.ndarray, acc_ned_mps2: np.ndarray,
                         euler_rad: np.ndarray) -> tuple[float, float]:
    """Bank about the velocity (rad) and normal load factor of the present state.

    n = -(a - g) . z_body / g (specific force along body -z); the bank is the angle
    of the body -z axis (the lift direction) about the velocity from the vertical
    plane. Falls back to the Euler roll when the velocity is near vertical.
    """
    phi, theta, psi = float(euler_rad[0]), float(euler_rad[1]), float(euler_rad[2])
    cph, sph = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cps, sps = math.cos(psi), math.sin(psi)
    # third column of R_ned_from_body (3-2-1 Euler): body z in NED
    zb = (cph * sth * cps + sph * sps, cph * sth * sps - sph * cps, cph * cth)
    fx, fy, fz = float(acc_ned_mps2[0]), float(acc_ned_mps2[1]), float(acc_ned_mps2[2]) - G_MPS2
    n = -(fx * zb[0] + fy * zb[1] + fz * zb[2]) / G_MPS2
    vx, vy, vz = float(vel_ned_mps[0]), float(vel_ned_mps[1]), float(vel_ned_mps[2])
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    if speed < 1e-6:
        return phi, n
    tx, ty, tz = vx / speed, vy / speed, vz / speed
    # up (0, 0, -1) normal to t
    ux, uy, uz = tz * tx, tz * ty, -1.0 + tz * tz
    un = math.sqrt(ux * ux + uy * uy + uz * uz)
    if un < 1e-3:
        return phi, n
    ux, uy, uz = ux / un, uy / un, uz / un
    # right = t x up
    rx, ry, rz = ty * uz - tz * uy, tz * ux - tx * uz, tx * uy - ty * ux
    lx, ly, lz = -zb[0], -zb[1], -zb[2]
    mu = math.atan2(lx * rx + ly * ry + lz * rz, lx * ux + ly * uy + lz * uz)
    return mu, n


def escape_paths(start_pos_ned_m: np.ndarray, speed_mps: np.ndarray, gamma_rad: np.ndarray,
                 chi_rad: np.ndarray, bank_rad: np.ndarray, load_factor: np.ndarray,
                 params: GpwsParams, n_steps: int) -> np.ndarray:
    """Positions (E, K, n_steps + 1, 3) of the E escapes from K start states.

    Start states: positions (K, 3), speed, climb angle, track angle, bank about the
    velocity and load factor (K,) each. Row j is at j * ``params.path_dt_s`` after
    the start of the maneuver (the reaction delay is the caller's: it starts the
    escape that much later along the predicted path).
    """
    p0 = np.asarray(start_pos_ned_m, dtype=np.float64).reshape(-1, 3)
    V = np.maximum(np.asarray(speed_mps, dtype=np.float64), 1.0)
    g0 = np.asarray(gamma_rad, dtype=np.float64)
    c0 = np.asarray(chi_rad, dtype=np.float64)
    mu0 = np.asarray(bank_rad, dtype=np.float64)
    n0 = np.asarray(load_factor, dtype=np.float64)
    dt = params.path_dt_s
    E = len(ESCAPE_NAMES)
    u = dt * np.arange(n_steps + 1)  # (J,)

    target = np.stack([np.zeros_like(mu0), np.full_like(mu0, -params.bank_limit_rad),
                       np.full_like(mu0, params.bank_limit_rad), mu0])  # (E, K)
    dmu = np.remainder(target - mu0 + math.pi, 2.0 * math.pi) - math.pi
    dmu[3] = 0.0
    t_roll = np.abs(dmu) / params.roll_rate_radps  # (E, K)
    n_start = np.empty((E, mu0.size))
    n_start[:3] = np.clip(n0, 0.0, 1.0)
    n_start[3] = np.clip(n0, 0.0, params.n_max)

    um = u[:-1] + 0.5 * dt  # midpoints (J-1,)
    mu_m = mu0[:, None] + np.sign(dmu)[..., None] * np.minimum(
        params.roll_rate_radps * um, np.abs(dmu)[..., None])  # (E, K, J-1)
    n_m = np.where(um < t_roll[..., None], n_start[..., None],
                   np.minimum(params.n_max,
                              n_start[..., None] + params.load_onset_per_s
                              * (um - t_roll[..., None])))
    gV = G_MPS2 / V  # (K,)
    A = gV[:, None] * n_m * np.cos(mu_m)  # (E, K, J-1)
    S = gV[:, None] * n_m * np.sin(mu_m)
    cap = np.maximum(params.escape_climb_rad, g0)  # (K,)

    gam = np.empty((E, mu0.size, n_steps + 1))
    g = np.broadcast_to(g0, (E, mu0.size)).copy()
    gam[..., 0] = g
    half = 0.5 * dt
    A_half = half * A
    A_dt = dt * A
    gV_half = half * gV
    gV_dt = dt * gV
    gm = np.empty_like(g)
    for j in range(n_steps):  # midpoint rule on dgamma/dt
        np.cos(g, out=gm)
        gm *= -gV_half
        gm += g
        gm += A_half[..., j]
        np.cos(gm, out=gm)
        gm *= -gV_dt
        g += gm
        g += A_dt[..., j]
        np.minimum(g, cap, out=g)
        np.maximum(g, _GAMMA_MIN, out=g)
        gam[..., j + 1] = g
    cg = np.cos(gam)
    gam_m = 0.5 * (gam[..., 1:] + gam[..., :-1])
    chi_rate = S / np.maximum(np.cos(gam_m), 0.05)
    chi = np.empty_like(gam)
    chi[..., 0] = c0
    chi[..., 1:] = c0[:, None] + dt * np.cumsum(chi_rate, axis=-1)
    d = np.stack([cg * np.cos(chi), cg * np.sin(chi), -np.sin(gam)], axis=-1)  # (E,K,J,3)
    step = (0.5 * dt) * (d[..., 1:, :] + d[..., :-1, :]) * V[None, :, None, None]
    pos = np.empty_like(d)
    pos[..., 0, :] = p0
    pos[..., 1:, :] = p0[None, :, None, :] + np.cumsum(step, axis=-2)
    return pos

"""The fast paths of the ground-proximity code give the numbers of the straightforward
numpy forms they stand in for, to the bit: the escape integration laid out step-major,
the interpolation and velocity of the escape search, the one-point mode 2 ceiling, the
grid look-up's all-inside branch, the look-up by coordinates, and the prepared time grid
that ``GroundProximity`` keeps across calls."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.terrain import (
    ESCAPE_NAMES,
    FlatTerrain,
    GeodeticGrid,
    GpwsParams,
    GroundProximity,
    NedTerrain,
    TerrainHealth,
    assess_path,
    escape_paths,
    mode2_inside,
    mode2_top_m,
    straight_line_path,
)
from companion.terrain.envelopes import mode2_inside_float, mode2_top_m_float
from companion.terrain.escape import G_MPS2, _climb_angles, escape_paths_ned
from companion.terrain.gpws import _interp_rows, _path_velocity, _PathGrid

ORIGIN = (46.2, 7.3, 1500.0)
_GAMMA_MIN = -0.5 * math.pi + 1e-3


def _escape_paths_direct(p0, V, g0, c0, mu0, n0, params, n_steps):
    """The escape model written per escape, (E, K, J, 3), step by step as its docstring
    states it (the layout and operations the step-major form must reproduce)."""
    V = np.maximum(V, 1.0)
    dt = params.path_dt_s
    E = len(ESCAPE_NAMES)
    u = dt * np.arange(n_steps + 1)
    target = np.stack([np.zeros_like(mu0), np.full_like(mu0, -params.bank_limit_rad),
                       np.full_like(mu0, params.bank_limit_rad), mu0])
    dmu = np.remainder(target - mu0 + math.pi, 2.0 * math.pi) - math.pi
    dmu[3] = 0.0
    t_roll = np.abs(dmu) / params.roll_rate_radps
    n_start = np.empty((E, mu0.size))
    n_start[:3] = np.clip(n0, 0.0, 1.0)
    n_start[3] = np.clip(n0, 0.0, params.n_max)
    um = u[:-1] + 0.5 * dt
    mu_m = mu0[:, None] + np.sign(dmu)[..., None] * np.minimum(
        params.roll_rate_radps * um, np.abs(dmu)[..., None])
    n_m = np.where(um < t_roll[..., None], n_start[..., None],
                   np.minimum(params.n_max, n_start[..., None] + params.load_onset_per_s
                              * (um - t_roll[..., None])))
    gV = G_MPS2 / V
    A = gV[:, None] * n_m * np.cos(mu_m)
    S = gV[:, None] * n_m * np.sin(mu_m)
    cap = np.maximum(params.escape_climb_rad, g0)
    gam = np.empty((E, mu0.size, n_steps + 1))
    g = np.broadcast_to(g0, (E, mu0.size)).copy()
    gam[..., 0] = g
    for j in range(n_steps):
        gm = np.cos(g) * -(0.5 * dt * gV) + g + (0.5 * dt) * A[..., j]
        g = g + np.cos(gm) * -(dt * gV) + dt * A[..., j]
        g = np.maximum(np.minimum(g, cap), _GAMMA_MIN)
        gam[..., j + 1] = g
    cg = np.cos(gam)
    gam_m = 0.5 * (gam[..., 1:] + gam[..., :-1])
    a_flown = np.diff(gam, axis=-1) / dt + gV[:, None] * np.cos(gam_m)
    with np.errstate(divide="ignore", invalid="ignore"):
        S = S * np.where((gam[..., 1:] >= cap[:, None]) & (A > 0.0),
                         np.clip(a_flown / A, 0.0, 1.0), 1.0)
    chi_rate = S / np.maximum(np.cos(gam_m), 0.05)
    chi = np.empty_like(gam)
    chi[..., 0] = c0
    chi[..., 1:] = c0[:, None] + dt * np.cumsum(chi_rate, axis=-1)
    d = np.stack([cg * np.cos(chi), cg * np.sin(chi), -np.sin(gam)], axis=-1)
    step = (0.5 * dt) * (d[..., 1:, :] + d[..., :-1, :]) * V[None, :, None, None]
    pos = np.empty_like(d)
    pos[..., 0, :] = p0
    pos[..., 1:, :] = p0[None, :, None, :] + np.cumsum(step, axis=-2)
    return pos


def test_escape_paths_step_major_equal_the_per_escape_form_to_the_bit():
    rng = np.random.default_rng(11)
    for trial in range(60):
        K = int(rng.integers(1, 8))
        n_steps = int(rng.integers(1, 45))
        params = GpwsParams(roll_rate_radps=math.radians(rng.uniform(5.0, 200.0)),
                            bank_limit_rad=math.radians(rng.uniform(0.0, 85.0)),
                            n_max=rng.uniform(1.1, 9.0), path_dt_s=rng.uniform(0.02, 1.0),
                            load_onset_per_s=rng.uniform(0.2, 20.0))
        p0 = rng.normal(size=(K, 3)) * 1000.0
        V = rng.uniform(0.0, 300.0, K)
        g0 = rng.uniform(-1.5, 1.5, K)
        c0 = rng.uniform(-7.0, 7.0, K)
        mu0 = rng.uniform(-4.0, 4.0, K)
        n0 = rng.uniform(-2.0, 10.0, K)
        if trial % 7 == 0:
            mu0[0] = np.nan  # no roll end to find: every step computed
        want = _escape_paths_direct(p0, V, g0, c0, mu0, n0, params, n_steps)
        got = escape_paths(p0, V, g0, c0, mu0, n0, params, n_steps)
        assert got.shape == want.shape
        assert np.array_equal(got, want, equal_nan=True)
        ned = escape_paths_ned(p0, V, g0, c0, mu0, n0, params, n_steps)
        assert np.array_equal(ned.transpose(2, 3, 1, 0), want, equal_nan=True)
        down = escape_paths_ned(p0, V, g0, c0, mu0, n0, params, n_steps, horizontal=False)
        assert down.shape == (1, *ned.shape[1:])
        assert np.array_equal(down[0], ned[2], equal_nan=True)


def test_interp_rows_equal_numpy_interp_per_column():
    rng = np.random.default_rng(3)
    xp = 0.25 * np.arange(89)
    fp = rng.normal(size=(89, 6)) * 100.0
    cases = [1.0 + np.arange(16.0),  # on grid points (the search's own start times)
             rng.uniform(0.0, 22.0, 40),  # between them
             np.array([0.0, 22.0, 23.5, 21.99999999]),  # the ends, beyond the last
             np.array([-0.5, 3.0])]  # left of the grid: numpy's own path
    for s in cases:
        want = np.column_stack([np.interp(s, xp, fp[:, k]) for k in range(6)])
        assert np.array_equal(_interp_rows(s, xp, fp), want)
    xq = np.cumsum(rng.uniform(0.1, 1.0, 30))  # a non-uniform grid
    fq = rng.normal(size=(30, 3))
    s = rng.uniform(xq[0], xq[-1], 25)
    want = np.column_stack([np.interp(s, xq, fq[:, k]) for k in range(3)])
    assert np.array_equal(_interp_rows(s, xq, fq), want)


@pytest.mark.parametrize("t", [0.25 * np.arange(89),
                               np.concatenate([0.25 * np.arange(40), 10.0 + 0.5 * np.arange(20)])],
                         ids=["uniform", "two-steps"])
def test_path_velocity_equals_numpy_gradient(t):
    pp = np.random.default_rng(4).normal(size=(t.size, 3)) * 50.0
    grid = _PathGrid(t, 0.05)
    for usable in (2, 3, 17, 40, 41, t.size):
        want = np.gradient(pp[:usable], t[:usable], axis=0)
        assert np.array_equal(_path_velocity(pp[:usable], grid, usable), want)


def test_one_point_mode2_ceiling_and_envelope_equal_the_array_forms():
    rng = np.random.default_rng(5)
    v = np.concatenate([rng.uniform(0.0, 300.0, 4000), [113.2, 159.5, 0.0, np.inf, np.nan]])
    for scale in (1.0, 0.2, 3.0):
        want = mode2_top_m(v, scale)
        got = np.array([mode2_top_m_float(float(x), scale) for x in v])
        assert np.array_equal(got, want, equal_nan=True)
    h = rng.uniform(-50.0, 900.0, 3000)
    c = rng.uniform(-20.0, 80.0, 3000)
    sp = rng.uniform(50.0, 250.0, 3000)
    for scale, top in ((1.0, None), (1.0, 0.0), (0.5, 100.0), (2.0, 10.0)):
        want = mode2_inside(h, c, sp, scale, top)
        got = np.array([mode2_inside_float(float(a), float(b), float(x), scale, top)
                        for a, b, x in zip(h, c, sp, strict=True)])
        assert np.array_equal(got, want)


def _grid() -> GeodeticGrid:
    lat = np.linspace(46.0, 46.4, 161)
    lon = np.linspace(7.1, 7.5, 201)
    h = (1200.0 + 300.0 * np.sin(lat[:, None] * 60.0) * np.cos(lon[None, :] * 45.0))
    h[40:43, 50:52] = np.nan  # a void
    return GeodeticGrid(lat, lon, h)


def test_grid_lookup_gives_the_same_heights_with_and_without_points_off_the_grid():
    grid = _grid()
    rng = np.random.default_rng(6)
    lat = rng.uniform(46.0, 46.4, 500)
    lon = rng.uniform(7.1, 7.5, 500)
    lat[:3], lon[:3] = (46.0, 46.4, 46.2), (7.1, 7.5, 7.5)  # on the edges
    h_in, ok_in = grid.height_msl_m(lat, lon)  # every point inside
    h_mix, ok_mix = grid.height_msl_m(np.append(lat, [47.0, np.nan]), np.append(lon, [7.2, 7.2]))
    assert np.array_equal(h_mix[:500], h_in, equal_nan=True)
    assert np.array_equal(ok_mix[:500], ok_in)
    assert not ok_mix[500:].any() and np.isnan(h_mix[500:]).all()
    # the void is invalid and NaN in both branches
    i, j = 41, 50
    at = (np.array([grid.lat_deg[i] + 0.3 * grid.dlat_deg]),
          np.array([grid.lon_deg[j] + 0.3 * grid.dlon_deg]))
    assert not grid.height_msl_m(*at)[1][0]
    assert not grid.height_msl_m(np.append(at[0], 47.0), np.append(at[1], 7.2))[1][0]


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # pymap3d on an infinite point
@pytest.mark.parametrize("model", [FlatTerrain(600.0), _grid()], ids=["flat", "grid"])
def test_lookup_by_coordinates_equals_the_lookup_of_points(model):
    terrain = NedTerrain(model, ORIGIN)
    rng = np.random.default_rng(7)
    p = rng.uniform([-15e3, -15e3, -800.0], [15e3, 15e3, 800.0], size=(300, 3))
    bad = p.copy()
    bad[5, 2] = np.nan
    bad[6, 0] = np.inf
    big = p.copy()
    big[7, 2] = 2.0e7  # down beyond the all-columns bound: flat takes the two-column check
    big[8, 2] = np.nan
    for q, health in ((p, TerrainHealth.OK), (bad, TerrainHealth.UNAVAILABLE),
                      (big, TerrainHealth.UNAVAILABLE)):
        want = terrain.clearance_m(q)
        got = terrain.clearance_ned_m(q[:, 0].copy(), q[:, 1].copy(), q[:, 2].copy())
        assert np.array_equal(got[0], want[0], equal_nan=True)
        assert np.array_equal(got[1], want[1])
        assert got[2] is want[2] is health
    reach = float(np.abs(p[:, :2]).max())
    assert terrain.flat_within(reach) == isinstance(model, FlatTerrain)
    if isinstance(model, FlatTerrain):  # the down coordinates alone give the same answer
        for q in (p, big):
            want = terrain.clearance_ned_m(q[:, 0], q[:, 1], q[:, 2])
            got = terrain.flat_clearance_m(q[:, 2])
            assert np.array_equal(got[0], want[0], equal_nan=True)
            assert np.array_equal(got[1], want[1]) and got[2] is want[2]
        assert not terrain.flat_within(2.0e7)
        assert not NedTerrain(model).flat_within(reach)  # no origin
        c, ok, _ = terrain.clearance_m(big)
        assert np.array_equal(c[ok], (ORIGIN[2] - big[ok, 2]) - model.elevation_msl_m)
        assert ok.sum() == 299 and not ok[8]


def _fields(r) -> dict:
    return {k: getattr(r, k) for k in r.__slots__}


def test_monitor_with_its_kept_time_grids_equals_fresh_assessments():
    """Alternating path grids (the pipeline's and the reactive one-point grid), a
    read-only grid (kept by identity), a new grid and a writable grid changed in place:
    each call answers as a fresh ``assess_path`` on that grid."""
    params = GpwsParams(escape_interval_s=0.0)  # no carried escape: calls independent
    terrain = NedTerrain(FlatTerrain(0.0), (46.0, 7.0, 1000.0))
    gp = GroundProximity(params)
    t = gp.path_time_grid()
    vel = np.array([120.0, 0.0, 12.0])
    euler = np.array([0.0, math.atan2(-vel[2], 120.0), 0.0])
    for k in range(12):
        pos = np.array([0.0, 0.0, -600.0 + 10.0 * k])
        if k % 3 == 2:
            r = gp.assess_reactive(k * 50_000, pos, vel, terrain)
            want = assess_path(params, k * 50_000, pos, vel, np.zeros(3), np.zeros(3),
                               np.zeros(1), pos[None, :], 0.0, terrain,
                               mode2_inside_for_s=0.0)
        else:
            if k == 1:
                t.setflags(write=False)
            if k == 7:
                t = t.copy()
                t[-1] += 0.1
            if k == 10:
                t *= 0.5  # the same writable array object is not assumed unchanged
            path = straight_line_path(pos, vel, t)
            r = gp.assess(k * 50_000, pos, vel, np.zeros(3), euler, t, path, 1.0, terrain)
            want = assess_path(params, k * 50_000, pos, vel, np.zeros(3), euler, t, path, 1.0,
                               terrain)
        got, exp = _fields(r), _fields(want)
        got.pop("alert"), exp.pop("alert")  # the monitor's hysteresis
        assert got == exp


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # overflow inside, as intended
def test_huge_finite_paths_are_assessed_and_non_finite_ones_are_bad_input():
    params = GpwsParams()
    terrain = NedTerrain(FlatTerrain(0.0), (46.0, 7.0, 1000.0))
    t = GroundProximity(params).path_time_grid()
    pos = np.array([0.0, 0.0, -500.0])
    vel = np.array([100.0, 0.0, 0.0])
    path = straight_line_path(pos, vel, t)
    path[-1] = (1e308, 1e308, -1e308)  # finite, but the sum overflows
    r = assess_path(params, 0, pos, vel, np.zeros(3), np.zeros(3), t, path, 1.0, terrain)
    assert r.reason != "bad_input"
    path[-1, 0] = np.nan
    r = assess_path(params, 0, pos, vel, np.zeros(3), np.zeros(3), t, path, 1.0, terrain)
    assert r.reason == "bad_input"
    big = np.array([1e308, 0.0, -500.0])
    r = assess_path(params, 0, big, np.array([1e308, 0.0, 0.0]), np.zeros(3), np.zeros(3), t,
                    straight_line_path(pos, vel, t), 1.0, terrain)
    assert r.reason != "bad_input"


@pytest.mark.parametrize("binds", [False, True], ids=["free", "at-lower-limit"])
def test_climb_angles_with_the_lower_limit_checked_after_the_steps_equal_the_limited_steps(
        binds):
    rng = np.random.default_rng(8)
    E, K, n_steps, dt = 4, 5, 40, 0.25
    g0 = rng.uniform(-0.3, 0.2, K) if not binds else np.full(K, -1.5)
    gV = G_MPS2 / rng.uniform(60.0, 200.0, K)
    # pushing over (n cos(mu) < 0) drives a steep dive onto the lower limit
    n_cos_mu = rng.uniform(0.5, 4.0, (n_steps, E, K)) * (-1.0 if binds else 1.0)
    A = gV * n_cos_mu
    cap = np.maximum(math.radians(20.0), g0)
    gam, cg = _climb_angles(g0, gV, A, cap, dt, n_steps)
    want = np.empty_like(gam)
    want[0] = g0
    g = np.broadcast_to(g0, (E, K)).copy()
    for j in range(n_steps):
        gm = np.cos(g) * -(0.5 * dt * gV) + g + (0.5 * dt) * A[j]
        g = np.maximum(np.minimum(g + np.cos(gm) * -(dt * gV) + dt * A[j], cap), _GAMMA_MIN)
        want[j + 1] = g
    assert np.array_equal(gam, want)
    assert np.array_equal(cg, np.cos(want))
    assert (want.min() == _GAMMA_MIN) == binds

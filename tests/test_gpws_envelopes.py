"""Mode 1/2 envelopes at the boundaries of Honeywell 965-1176-601 Rev D (6.2.1, 6.2.2.1),
written here independently in feet and feet per minute."""

from __future__ import annotations

import numpy as np
import pytest

from companion.terrain import mode1_level, mode2_inside, mode2_top_m

FT = 0.3048
FPM = 0.3048 / 60.0
KT = 1852.0 / 3600.0


def m1_caution_ft(d_fpm):
    return -572.0 + 0.6035 * d_fpm


def m1_warning_ft(d_fpm):
    return min(-1620.0 + 1.1133 * d_fpm, -400.0 + 0.4 * d_fpm)


def m2_ceiling_ft(c_fpm, speed_kt):
    top = float(np.interp(speed_kt, [220.0, 310.0], [1650.0, 2450.0]))
    return min(-1579.0 + 0.7895 * c_fpm, 522.0 + 0.1968 * c_fpm, top)


@pytest.mark.parametrize("d_fpm", [1200.0, 1500.0, 2000.0, 3000.0, 4000.0, 5000.0])
def test_mode1_caution_boundary(d_fpm):
    b = m1_caution_ft(d_fpm)
    assert 11.0 < b < 2449.0
    below = mode1_level((b - 1.0) * FT, d_fpm * FPM)
    above = mode1_level((b + 1.0) * FT, d_fpm * FPM)
    assert below >= 1 and above == 0


@pytest.mark.parametrize("d_fpm", [1500.0, 1710.0, 2500.0, 4000.0, 6000.0, 7000.0])
def test_mode1_warning_boundary(d_fpm):
    b = m1_warning_ft(d_fpm)
    assert 11.0 < b < 2449.0
    assert mode1_level((b - 1.0) * FT, d_fpm * FPM) == 2
    assert mode1_level((b + 1.0) * FT, d_fpm * FPM) == 1  # still inside the outer curve


def test_mode1_corner_points_of_the_published_figures():
    # inner lines cross at 1710 ft/min, 284 ft; the upper one reaches 2450 ft at 7125 ft/min
    assert mode1_level(283.0 * FT, 1712.0 * FPM) == 2
    assert mode1_level(286.0 * FT, 1708.0 * FPM) < 2
    assert mode1_level(2449.0 * FT, 7130.0 * FPM) == 2
    assert mode1_level(2449.0 * FT, 7110.0 * FPM) == 1
    # outer curve reaches 2450 ft at 5007 ft/min
    assert mode1_level(2449.0 * FT, 5010.0 * FPM) == 1
    assert mode1_level(2449.0 * FT, 5000.0 * FPM) == 0


def test_mode1_is_active_only_between_10_and_2450_ft():
    d = 20000.0 * FPM
    assert mode1_level(9.0 * FT, d) == 0
    assert mode1_level(11.0 * FT, d) == 2
    assert mode1_level(2449.0 * FT, d) == 2
    assert mode1_level(2451.0 * FT, d) == 0
    assert mode1_level(500.0 * FT, -3000.0 * FPM) == 0  # climbing


@pytest.mark.parametrize(("c_fpm", "speed_kt"), [(2500.0, 200.0), (3545.0, 200.0),
                                                 (5000.0, 200.0), (8000.0, 260.0),
                                                 (8000.0, 350.0), (9000.0, 350.0)])
def test_mode2_boundary(c_fpm, speed_kt):
    b = m2_ceiling_ft(c_fpm, speed_kt)
    assert 51.0 < b
    assert mode2_inside((b - 1.0) * FT, c_fpm * FPM, speed_kt * KT)
    assert not mode2_inside((b + 1.0) * FT, c_fpm * FPM, speed_kt * KT)


def test_mode2_corner_points_and_limits():
    # lines cross at 3545 ft/min, 1220 ft; 1650 ft reached at 5733 ft/min; 2450 ft at 9800 ft/min
    assert mode2_inside(1219.0 * FT, 3550.0 * FPM, 200.0 * KT)
    assert not mode2_inside(1222.0 * FT, 3540.0 * FPM, 200.0 * KT)
    assert mode2_inside(1649.0 * FT, 5740.0 * FPM, 200.0 * KT)
    assert not mode2_inside(1649.0 * FT, 5720.0 * FPM, 200.0 * KT)
    assert not mode2_inside(1651.0 * FT, 20000.0 * FPM, 200.0 * KT)  # top at <= 220 kt
    assert mode2_inside(2449.0 * FT, 9810.0 * FPM, 320.0 * KT)
    assert not mode2_inside(2449.0 * FT, 9780.0 * FPM, 320.0 * KT)
    assert not mode2_inside(49.0 * FT, 20000.0 * FPM, 300.0 * KT)  # below 50 ft
    assert abs(mode2_top_m(265.0 * KT) - 2050.0 * FT) < 1e-9


def test_envelope_scale_keeps_the_times_and_scales_heights_and_speeds():
    rng = np.random.default_rng(7)
    h = rng.uniform(0.0, 900.0, 5000)
    d = rng.uniform(-10.0, 60.0, 5000)
    v = rng.uniform(50.0, 200.0, 5000)
    s = 0.25
    assert np.array_equal(mode1_level(s * h, s * d, s), mode1_level(h, d, 1.0))
    assert np.array_equal(mode2_inside(s * h, s * d, s * v, s), mode2_inside(h, d, v, 1.0))
    assert mode1_level(h, d, 1.0).max() == 2 and mode2_inside(h, d, v).any()


def test_non_finite_inputs_raise_no_alert():
    assert mode1_level(np.nan, 50.0) == 0
    assert not mode2_inside(100.0, np.nan, 100.0)

"""Phase detection (steady / maneuvering / quasi-steady) on constructed truths."""

from __future__ import annotations

import numpy as np
import pytest

from sitl_replay import scoring
from sitl_replay.scoring import MANEUVERING, QUASI_STEADY, STEADY, PhaseRule

RATE_HZ = 200.0
DT = 1.0 / RATE_HZ


def reversal(t_s: np.ndarray, t_start: float, duration: float, bank0: float
             ) -> tuple[np.ndarray, np.ndarray]:
    """Bank angle +bank0 -> -bank0 over [t_start, t_start + duration] by a half cosine,
    and its rate."""
    u = np.clip((t_s - t_start) / duration, 0.0, 1.0)
    phi = bank0 * np.cos(np.pi * u)
    inside = (t_s > t_start) & (t_s < t_start + duration)
    dphi = np.where(inside, -bank0 * np.pi / duration * np.sin(np.pi * u), 0.0)
    return phi, dphi


def phases_of(t_s, euler, omega, acc, jerk, rule: PhaseRule | None = None):
    rule = rule or PhaseRule()
    roll_rate = scoring.roll_rate_radps(euler, omega)
    acc_rate = np.linalg.norm(scoring.accel_rate_body_mps3(euler, omega, acc, jerk), axis=1)
    return scoring.find_maneuver(t_s, scoring.active_mask(t_s, roll_rate, acc_rate, rule), rule)


@pytest.mark.parametrize(("t_start", "duration"), [(10.0, 4.5), (10.0, 9.0), (5.0, 10.0)])
def test_roll_reversal_is_found_where_the_bank_rate_crosses_the_threshold(
        t_start: float, duration: float) -> None:
    t_s = np.arange(0, 30.0, DT)
    bank0 = np.deg2rad(60.0)
    phi, dphi = reversal(t_s, t_start, duration, bank0)
    n = t_s.size
    euler = np.column_stack([phi, np.zeros(n), np.zeros(n)])
    omega = np.column_stack([dphi, np.zeros(n), np.zeros(n)])  # level: p = dphi/dt
    zeros = np.zeros((n, 3))
    rule = PhaseRule()
    span = phases_of(t_s, euler, omega, zeros, zeros, rule)
    # |dphi/dt| = A sin(pi u) > thr  <=>  u in (u1, 1 - u1), u1 = asin(thr / A) / pi
    amp = bank0 * np.pi / duration
    u1 = np.arcsin(rule.roll_rate_radps / amp) / np.pi
    assert abs(span.start_s - (t_start + u1 * duration)) <= DT
    assert abs(span.end_s - (t_start + (1 - u1) * duration)) <= 2 * DT
    assert span.runs_s.shape == (1, 2)


def test_steady_turn_and_steady_climbing_turn_have_no_maneuver() -> None:
    """A steady turn has an inertial jerk (V w^2) but d(a_G)/dt in body axes is zero."""
    t_s = np.arange(0, 20.0, DT)
    n = t_s.size
    v, w = 122.0, np.deg2rad(14.5)
    bank, pitch = np.arctan(v * w / 9.80665), np.deg2rad(5.0)
    yaw = w * t_s
    euler = np.column_stack([np.full(n, bank), np.full(n, pitch), yaw])
    # body rates of a constant yaw rate at constant bank and pitch (Euler kinematics)
    omega = np.column_stack([-w * np.sin(pitch) * np.ones(n),
                             w * np.sin(bank) * np.cos(pitch) * np.ones(n),
                             w * np.cos(bank) * np.cos(pitch) * np.ones(n)])
    acc = np.column_stack([-v * w * np.sin(yaw), v * w * np.cos(yaw), np.zeros(n)])
    jerk = np.column_stack([-v * w**2 * np.cos(yaw), -v * w**2 * np.sin(yaw), np.zeros(n)])
    acc_rate = scoring.accel_rate_body_mps3(euler, omega, acc, jerk)
    assert np.max(np.abs(acc_rate)) < 1e-9
    assert np.max(np.abs(scoring.roll_rate_radps(euler, omega))) < 1e-12
    span = phases_of(t_s, euler, omega, acc, jerk)
    assert span.start_s is None
    ph = scoring.classify(np.array([1.0, 5.0]), np.array([1.0, 4.0]), span)
    assert np.all(ph == STEADY)


def test_acceleration_onset_alone_marks_a_maneuver() -> None:
    """Wings level, along-track acceleration ramp 0 -> 2 m/s^2 over [5, 7] s: the jerk
    1 m/s^3 exceeds the 3 ft/s^3 threshold exactly on the ramp."""
    t_s = np.arange(0, 15.0, DT)
    n = t_s.size
    on = (t_s >= 5.0) & (t_s < 7.0)
    jerk = np.column_stack([np.where(on, 1.0, 0.0), np.zeros(n), np.zeros(n)])
    acc = np.column_stack([np.clip(t_s - 5.0, 0.0, 2.0), np.zeros(n), np.zeros(n)])
    zeros = np.zeros((n, 3))
    span = phases_of(t_s, zeros, zeros, acc, jerk)
    assert abs(span.start_s - 5.0) <= DT and abs(span.end_s - 7.0) <= DT


def test_runs_close_together_merge_and_short_blips_are_dropped() -> None:
    t_s = np.arange(0, 30.0, DT)
    active = np.zeros(t_s.size, bool)
    active[(t_s >= 2.0) & (t_s < 2.1)] = True  # 0.1 s blip: dropped
    active[(t_s >= 10.0) & (t_s < 12.0)] = True
    active[(t_s >= 12.5) & (t_s < 14.0)] = True  # 0.5 s gap: merged
    active[(t_s >= 20.0) & (t_s < 21.0)] = True  # 6 s gap: a second run, same span
    span = scoring.find_maneuver(t_s, active, PhaseRule())
    assert span.runs_s.shape == (2, 2)
    np.testing.assert_allclose(span.runs_s, [[10.0, 14.0], [20.0, 21.0]], atol=1e-9)
    assert span.start_s == pytest.approx(10.0) and span.end_s == pytest.approx(21.0)


def test_prediction_window_decides_the_phase() -> None:
    span = scoring.ManeuverSpan(10.0, 14.5, np.array([[10.0, 14.5]]))
    t0 = np.array([5.0, 8.5, 9.9, 12.0, 14.5, 20.0])
    h = np.array([1.0, 2.0])
    ph = scoring.classify(t0, h, span)
    expected = np.array([[STEADY, STEADY],
                         [STEADY, MANEUVERING],  # 8.5 + 2 reaches into the maneuver
                         [MANEUVERING, MANEUVERING],
                         [MANEUVERING, MANEUVERING],
                         [QUASI_STEADY, QUASI_STEADY],
                         [QUASI_STEADY, QUASI_STEADY]])
    np.testing.assert_array_equal(ph, expected)


def test_curvature_and_torsion_of_a_helix() -> None:
    """Helix of radius r and pitch 2 pi c: k1 = r / (r^2 + c^2), k2 = c / (r^2 + c^2)."""
    r, c, w = 800.0, 150.0, 0.2
    t = np.linspace(0, 10, 50)
    vel = np.column_stack([-r * w * np.sin(w * t), r * w * np.cos(w * t), np.full(t.size, c * w)])
    acc = np.column_stack([-r * w**2 * np.cos(w * t), -r * w**2 * np.sin(w * t), np.zeros(t.size)])
    jerk = np.column_stack([r * w**3 * np.sin(w * t), -r * w**3 * np.cos(w * t),
                            np.zeros(t.size)])
    k1, k2 = scoring.curvature_torsion(vel, acc, jerk)
    assert np.max(np.abs(k1 - r / (r**2 + c**2))) < 1e-15
    assert np.max(np.abs(k2 - c / (r**2 + c**2))) < 1e-15


def test_hermite_is_exact_for_cubics_and_nan_outside() -> None:
    t = np.linspace(0.0, 2.0, 41)
    coef = np.array([[1.0, -2.0, 0.5, 0.25], [0.0, 1.0, -1.0, 2.0], [3.0, 0.0, 0.0, -0.5]])
    x = np.column_stack([np.polyval(c, t) for c in coef])
    dx = np.column_stack([np.polyval(np.polyder(c), t) for c in coef])
    tq = np.array([[0.013, 0.77], [1.999, -0.1]])
    out = scoring.hermite(t, x, dx, tq)
    assert out.shape == (2, 2, 3)
    for (i, j), tv in np.ndenumerate(tq):
        if tv < 0:
            assert np.all(np.isnan(out[i, j]))
        else:
            exact = [np.polyval(c, tv) for c in coef]
            assert np.max(np.abs(out[i, j] - exact)) < 1e-12


@pytest.mark.slow
def test_phases_of_the_simulated_maneuver_a_bracket_its_reversal(tmp_path) -> None:
    """JSBSim maneuver A: steady turn, reversal commanded at 10 s and done in 4.5 s."""
    import subprocess
    import sys

    from sitl_replay.evaluate import evaluate
    from sitl_replay.predlog_read import read_predictions
    from sitl_replay.truth import read_truth

    proc = subprocess.run([sys.executable, "-m", "sitl_replay.cli", "simulate", "--maneuver",
                           "A", "--out", str(tmp_path)], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    truth = read_truth(tmp_path / "A.truth.csv")
    (tmp_path / "empty.jsonl").write_text("")
    ev = evaluate(truth, read_predictions(tmp_path / "empty.jsonl"))
    assert 10.0 <= ev.span.start_s <= 11.5, ev.span
    assert 14.5 <= ev.span.end_s <= 20.0, ev.span
    assert [iv["phase"] for iv in ev.intervals()] == ["steady", "maneuvering", "quasi-steady"]

"""c.g. acceleration, its derivative and the agility vector (Eqs. 9-11) against a rigid
body whose motion is known in closed form.

The attitude is R(t) = Rz(psi(t)) Ry(theta(t)) Rx(phi(t)) with sinusoidal angles and the
c.g. path R_G(t) a sum of sinusoids; every time derivative of R and R_G is written out
(product rule), so the IMU's specific force at R_A, its body-frame derivative and the
body rates w, dw, d2w follow from the motion itself, and the truth a_G = R^T R_G'',
A_G = R^T R_G''' and d(a_G)/dt = A_G - w x a_G do not use Eqs. 9-11.
"""

from __future__ import annotations

import numpy as np
import pytest

from companion.geometry.cg_kinematics import (
    cg_kinematics,
    cg_kinematics_floats,
    gravity_body_mps2,
)
from companion.geometry.rotations import R_ned_from_body

G = np.array([0.0, 0.0, 9.80665])
_AXES = {
    "x": (np.diag([0.0, 1.0, 1.0]), np.array([[0, 0, 0], [0, 0, -1], [0, 1, 0]], float)),
    "y": (np.diag([1.0, 0.0, 1.0]), np.array([[0, 0, 1], [0, 0, 0], [-1, 0, 0]], float)),
    "z": (np.diag([1.0, 1.0, 0.0]), np.array([[0, -1, 0], [1, 0, 0], [0, 0, 0]], float)),
}


def _axis_rotation(axis: str, a: float, ad: float, add: float, addd: float) -> list[np.ndarray]:
    """Rotation about a coordinate axis by angle a(t) and its first three time derivatives."""
    C, S = _AXES[axis]
    P = np.eye(3) - C
    M = [P + np.cos(a) * C + np.sin(a) * S, -np.sin(a) * C + np.cos(a) * S,
         -np.cos(a) * C - np.sin(a) * S, np.sin(a) * C - np.cos(a) * S]  # d^k/da^k
    return [M[0], ad * M[1], add * M[1] + ad ** 2 * M[2],
            addd * M[1] + 3 * ad * add * M[2] + ad ** 3 * M[3]]


def _product(A: list[np.ndarray], B: list[np.ndarray]) -> list[np.ndarray]:
    """Derivatives 0..3 of A(t) B(t) (Leibniz)."""
    return [A[0] @ B[0], A[1] @ B[0] + A[0] @ B[1],
            A[2] @ B[0] + 2 * A[1] @ B[1] + A[0] @ B[2],
            A[3] @ B[0] + 3 * A[2] @ B[1] + 3 * A[1] @ B[2] + A[0] @ B[3]]


def _sinusoid(amp: float, w: float, ph: float, c: float, t: float) -> tuple[float, ...]:
    x = w * t + ph
    return (c + amp * np.sin(x), amp * w * np.cos(x), -amp * w * w * np.sin(x),
            -amp * w ** 3 * np.cos(x))


def _rigid_body(t: float, r_a: np.ndarray) -> dict[str, np.ndarray]:
    phi = _sinusoid(0.9, 1.7, 0.2, 0.3, t)
    theta = _sinusoid(0.4, 1.1, -0.5, 0.1, t)
    psi = _sinusoid(1.5, 0.6, 1.0, 2.0, t)
    R = _product(_product(_axis_rotation("z", *psi), _axis_rotation("y", *theta)),
                 _axis_rotation("x", *phi))
    # c.g. path: sums of sinusoids per axis (position and its derivatives 0..3)
    comps = [_sinusoid(300.0, 0.25, 0.1, 0.0, t), _sinusoid(150.0, 0.4, 1.2, 0.0, t),
             _sinusoid(40.0, 0.9, -0.7, -500.0, t)]
    P = [np.array([c[k] for c in comps]) for k in range(4)]
    W1 = R[0].T @ R[1]
    W2 = R[1].T @ R[1] + R[0].T @ R[2]
    W3 = R[2].T @ R[1] + 2 * R[1].T @ R[2] + R[0].T @ R[3]

    def vee(W: np.ndarray) -> np.ndarray:
        return np.array([W[2, 1], W[0, 2], W[1, 0]])

    a_imu_ned = P[2] + R[2] @ r_a
    j_imu_ned = P[3] + R[3] @ r_a
    f = R[0].T @ (a_imu_ned - G)
    f_dot = R[1].T @ (a_imu_ned - G) + R[0].T @ j_imu_ned
    a_g = R[0].T @ P[2]
    A_g = R[0].T @ P[3]
    return {"R": R[0], "w": vee(W1), "dw": vee(W2), "d2w": vee(W3), "f": f, "f_dot": f_dot,
            "a_g": a_g, "A_g": A_g, "a_g_dot": R[1].T @ P[2] + R[0].T @ P[3]}


def test_rigid_body_rates_match_the_euler_rotation() -> None:
    rb = _rigid_body(0.7, np.zeros(3))
    # the product of axis rotations is the 3-2-1 convention of R_ned_from_body
    phi, theta, psi = 0.3 + 0.9 * np.sin(1.7 * 0.7 + 0.2), 0.1 + 0.4 * np.sin(
        1.1 * 0.7 - 0.5), 2.0 + 1.5 * np.sin(0.6 * 0.7 + 1.0)
    assert np.max(np.abs(rb["R"] - R_ned_from_body(np.array([phi, theta, psi])))) < 1e-14
    W = rb["R"].T @ rb["R"]
    assert np.max(np.abs(W - np.eye(3))) < 1e-14


@pytest.mark.parametrize("r_a", [(0.0, 0.0, 0.0), (3.0, 0.0, 0.0), (3.048, -0.4, 0.7)])
@pytest.mark.parametrize("t", [0.0, 0.9, 2.3, 5.1])
def test_cg_kinematics_reproduce_the_rigid_body(r_a: tuple[float, ...], t: float) -> None:
    ra = np.array(r_a)
    rb = _rigid_body(t, ra)
    out = cg_kinematics(rb["f"], rb["f_dot"], rb["w"], rb["dw"], rb["d2w"], rb["R"], ra)
    assert np.max(np.abs(out.acc_cg_body_mps2 - rb["a_g"])) < 1e-10
    assert np.max(np.abs(out.acc_cg_dot_body_mps3 - rb["a_g_dot"])) < 1e-10
    assert np.max(np.abs(out.agility_body_mps3 - rb["A_g"])) < 1e-10
    fl = cg_kinematics_floats(tuple(rb["f"]), tuple(rb["f_dot"]), tuple(rb["w"]),
                              tuple(rb["dw"]), tuple(rb["d2w"]),
                              tuple(gravity_body_mps2(rb["R"])), tuple(ra))
    assert np.max(np.abs(np.array(fl[0]) - rb["a_g"])) < 1e-10
    assert np.max(np.abs(np.array(fl[1]) - rb["a_g_dot"])) < 1e-10
    assert np.max(np.abs(np.array(fl[2]) - rb["A_g"])) < 1e-10


def test_cg_kinematics_vectorised_over_samples_equals_one_by_one() -> None:
    ra = np.array([3.0, 0.2, -0.5])
    rbs = [_rigid_body(t, ra) for t in np.linspace(0.0, 4.0, 9)]
    stack = {k: np.array([rb[k] for rb in rbs]) for k in rbs[0]}
    out = cg_kinematics(stack["f"], stack["f_dot"], stack["w"], stack["dw"], stack["d2w"],
                        stack["R"], ra)
    assert out.agility_body_mps3.shape == (9, 3)
    assert np.max(np.abs(out.acc_cg_body_mps2 - stack["a_g"])) < 1e-10
    assert np.max(np.abs(out.agility_body_mps3 - stack["A_g"])) < 1e-10


def test_offset_imu_without_the_lever_arm_terms_would_be_wrong() -> None:
    """The lever-arm terms matter: the specific force at a 3 m offset differs from the
    c.g.'s by more than the test tolerance (so the tests above can fail)."""
    ra = np.array([3.0, 0.0, 0.0])
    rb = _rigid_body(0.9, ra)
    naive = rb["f"] + gravity_body_mps2(rb["R"])
    assert np.max(np.abs(naive - rb["a_g"])) > 0.1

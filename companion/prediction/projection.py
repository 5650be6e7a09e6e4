"""From the Frenet frame to the inertial frame and the cockpit (Eq. 7).

L_BF = [t n b] (columns, body components) takes Frenet components to body ones;
with L_IB = R_ned_from_body, R_est(t) = R(t0) + L_IB L_BF dR_F(s) (Eq. 7), and
dR_B = L_BF dR_F is the prediction as seen from the cockpit. When the frame is
built in NED directly, ``R_ned_from_frenet`` = L_IB L_BF = [t n b] in NED.
"""

from __future__ import annotations

import numpy as np


def frame_matrix(t: tuple[float, float, float] | np.ndarray, n: tuple[float, float, float]
                 | np.ndarray, b: tuple[float, float, float] | np.ndarray) -> np.ndarray:
    """[t n b] as a (3, 3) matrix with the unit vectors as columns."""
    return np.column_stack([t, n, b]).astype(np.float64)


def frenet_to_ned(pos0_ned_m: np.ndarray, R_ned_from_frenet: np.ndarray, dR_F: np.ndarray,
                  out: np.ndarray | None = None) -> np.ndarray:
    """Eq. 7: R_est = R(t0) + L_IF dR_F for ``dR_F`` ``(H, 3)`` -> ``(H, 3)`` NED."""
    if out is None:
        return pos0_ned_m + dR_F @ R_ned_from_frenet.T
    np.matmul(dR_F, R_ned_from_frenet.T, out=out)
    out += pos0_ned_m
    return out


def frenet_to_body(R_body_from_frenet: np.ndarray, dR_F: np.ndarray) -> np.ndarray:
    """The cockpit view dR_B = L_BF dR_F, ``(H, 3)`` body FRD, metres from the c.g."""
    return dR_F @ R_body_from_frenet.T


def ned_to_body(R_ned_from_body: np.ndarray, d_ned: np.ndarray) -> np.ndarray:
    """Body components of NED vectors ``(H, 3)``: L_BI d = R_ned_from_body^T d."""
    return d_ned @ R_ned_from_body

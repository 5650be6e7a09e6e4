"""The helix/series blend weight K_W from the jerk |d(a_G)/dt| (paper Sec. III).

R = K_W R1 + (1 - K_W) R2 with K_W = 1 below ``jerk_helix_mps3``, 0 above
``jerk_series_mps3`` and linear between: the paper's (20 - j)/17 with j in ft/s^3
for the F-16 thresholds 3 and 20 ft/s^3 (PredictionParams).
"""

from __future__ import annotations

import numpy as np


def blend_weight(jerk_mps3: float, jerk_helix_mps3: float, jerk_series_mps3: float) -> float:
    """K_W for one jerk value (a NaN jerk gives 0, i.e. trust the short-term series)."""
    if jerk_mps3 < jerk_helix_mps3:
        return 1.0
    if jerk_mps3 <= jerk_series_mps3:
        return (jerk_series_mps3 - jerk_mps3) / (jerk_series_mps3 - jerk_helix_mps3)
    return 0.0


def blend_weights(jerk_mps3: np.ndarray, jerk_helix_mps3: float, jerk_series_mps3: float
                  ) -> np.ndarray:
    """K_W vectorised over an array of jerks."""
    j = np.asarray(jerk_mps3, dtype=np.float64)
    w = (jerk_series_mps3 - j) / (jerk_series_mps3 - jerk_helix_mps3)
    return np.where(j < jerk_helix_mps3, 1.0, np.where(j <= jerk_series_mps3, w, 0.0))

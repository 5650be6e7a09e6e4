"""Signal smoother and derivative estimator (paper Sec. II): integrator-chain model,
steady-state Kalman and fixed-lag smoother gains, and the tuning of the process
noise from the sample signal of Eq. 16."""

from companion.estimation.chain_model import ChainModel, chain_model, lag_rule
from companion.estimation.fixed_lag import FixedLagSmoother, SensorSmoother
from companion.estimation.tuning import TuneResult, tune_process_noise

__all__ = [
    "ChainModel",
    "FixedLagSmoother",
    "SensorSmoother",
    "TuneResult",
    "chain_model",
    "lag_rule",
    "tune_process_noise",
]

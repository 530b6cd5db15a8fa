"""Online identification of the one-way delay of a received wave stream (paper §IV)."""

from wavetele.common.identification.base import DelayEstimate, DelayEstimator, IdentificationConfig
from wavetele.common.identification.correlation import CorrelationEstimator
from wavetele.common.identification.correlation_plus import CorrelationPlusEstimator
from wavetele.common.identification.gcc_phat import GccPhatEstimator
from wavetele.common.identification.timestamp import TimestampEstimator

__all__ = [
    "CorrelationEstimator",
    "CorrelationPlusEstimator",
    "DelayEstimate",
    "DelayEstimator",
    "GccPhatEstimator",
    "IdentificationConfig",
    "TimestampEstimator",
    "make_estimator",
]


def make_estimator(cfg: IdentificationConfig, dt: float, dof: int = 1) -> DelayEstimator | None:
    """The estimator a scenario asks for (``None`` for ``estimator = "none"``), fed ``dof``-joint waves."""
    if cfg.estimator == "correlation":
        return CorrelationEstimator(cfg, dt, dof)
    if cfg.estimator == "correlation-plus":
        return CorrelationPlusEstimator(cfg, dt, dof)
    if cfg.estimator == "gcc-phat":
        return GccPhatEstimator(cfg, dt, dof)
    if cfg.estimator == "timestamp":
        return TimestampEstimator()
    return None

"""Spatial Attention: score models, the estimator, labels and the forecaster (paper §III–IV)."""

from sahorizon.attention.estimator import EstimatorConfig, HeldoutRow, SpatialAttentionEstimator

__all__ = ["EstimatorConfig", "HeldoutRow", "SpatialAttentionEstimator"]

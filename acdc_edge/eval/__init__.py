"""Evaluation: the paper's depth metrics (numpy only, shared by training and the runtime)."""

from acdc_edge.eval.metrics import (
    METRIC_NAMES,
    DepthMetrics,
    depth_errors,
    image_metrics,
)

__all__ = ["METRIC_NAMES", "DepthMetrics", "depth_errors", "image_metrics"]

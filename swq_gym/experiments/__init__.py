"""Experiments on top of the envs: evaluation, training, resilience sweeps and the demo."""

from __future__ import annotations

from .evaluate import METRIC_KEYS, evaluate
from .sweep import sweep

__all__ = ["METRIC_KEYS", "evaluate", "sweep"]

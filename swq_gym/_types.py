"""Shared type aliases (one module: docs/architecture.md, style 11)."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
JSONDict = dict[str, Any]

__all__ = ["FloatArray", "IntArray", "BoolArray", "JSONDict"]

"""The numpy array types vosa's signatures use (shapes and units are in each function's docstring)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
"""Coordinates, distances, confidences: float64."""
IndexArray = npt.NDArray[np.intp]
"""Indices and labels (-1 where a function says "none")."""
BoolArray = npt.NDArray[np.bool_]
"""Masks."""

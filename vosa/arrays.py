"""The numpy array types vosa's signatures use (shapes and units are in each function's docstring), and the
small-vector helpers the control loop uses (numpy's values without its per-call dispatch)."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
"""Coordinates, distances, confidences, transforms."""
Float32Array = npt.NDArray[np.float32]
"""Per-pixel work on an image (float32 halves the memory traffic; its 1e-7 relative error is far below noise)."""
IndexArray = npt.NDArray[np.intp]
"""Indices and labels (-1 where a function says "none")."""
BoolArray = npt.NDArray[np.bool_]
"""Masks."""
RGBImage = npt.NDArray[np.uint8]
"""(H, W, 3) colour image."""
IdImage = npt.NDArray[np.int32]
"""(H, W) integer ids per pixel (segmentation)."""


def norm(v: FloatArray) -> float:
    """The Euclidean norm of the 1-D float64 array ``v``, equal bit for bit to ``np.linalg.norm(v)``.

    The same dot product, then the same correctly rounded square root, without ``np.linalg.norm``'s
    dispatch (a third of its cost for a 3-vector), which the control loop pays some twenty times a tick.
    """
    return math.sqrt(v.dot(v))


def any_nonzero(v: FloatArray) -> bool:
    """Whether any element of the 1-D array ``v`` is non-zero (NaN counts, as it does for numpy): the value of
    ``bool(np.any(v))`` without its dispatch (a twentieth of its cost for a 3-vector)."""
    return any(v.tolist())


def all_finite(v: FloatArray) -> bool:
    """Whether every element of the 1-D array ``v`` is finite: ``bool(np.all(np.isfinite(v)))`` without the
    two calls' dispatch."""
    return all(map(math.isfinite, v.tolist()))

"""Array type aliases for the whole package (typing only; shapes are stated in the docstrings).

One meaning each: ``FloatArray`` is a float64 array (every array the package computes is float64);
``IndexArray`` holds indices (``np.intp``), ``StampArray`` nanosecond stamps (``np.int64``) and
``BoolArray`` masks.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
IndexArray = NDArray[np.intp]
StampArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

__all__ = ["ArrayLike", "BoolArray", "FloatArray", "IndexArray", "StampArray"]

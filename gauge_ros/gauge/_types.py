"""Array type aliases shared by the gauge core (typing only)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: real float array returned by the core (float64 in practice; shapes in the docstrings).
#: ``floating[Any]`` because numpy's own stubs type e.g. ``linalg.solve`` that way.
FloatArray = NDArray[np.floating[Any]]

__all__ = ["ArrayLike", "FloatArray"]

"""Array aliases for the replay package (numpy arrays; the first axis is the sample)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeAlias

import numpy as np
import numpy.typing as npt

# floating[Any], as in gauge_ros.gauge._types: numpy's stubs type e.g. linalg.solve that way
FloatArray: TypeAlias = npt.NDArray[np.floating[Any]]
IntArray: TypeAlias = npt.NDArray[np.int64]
BoolArray: TypeAlias = npt.NDArray[np.bool_]

ProgressCallback: TypeAlias = Callable[[int, int], None]
"""``progress(done, total)``: ``done`` of ``total`` centroidal evaluations finished; a pass
ends with ``done == total`` (a pass is repeated, with a smaller total, when samples with a
singular locked inertia had to be dropped)."""

"""Array aliases for the replay package (numpy arrays; the first axis is the sample)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeAlias

import numpy as np
import numpy.typing as npt

FloatArray: TypeAlias = npt.NDArray[np.float64]
IntArray: TypeAlias = npt.NDArray[np.int64]
BoolArray: TypeAlias = npt.NDArray[np.bool_]

ProgressCallback: TypeAlias = Callable[[int, int], None]
"""``progress(done, total)``: ``done`` of ``total`` centroidal evaluations finished; a pass
ends with ``done == total`` (a pass is repeated, with a smaller total, when samples with a
singular locked inertia had to be dropped)."""

"""Callback aliases for the replay package (the array aliases are in :mod:`gauge_ros._typing`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeAlias

ProgressCallback: TypeAlias = Callable[[int, int], None]
"""``progress(done, total)``: ``done`` of ``total`` centroidal evaluations finished; a pass
ends with ``done == total`` (a pass is repeated, with a smaller total, when samples with a
singular locked inertia had to be dropped)."""

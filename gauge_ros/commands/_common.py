"""Helpers shared by the ``gauge-ros`` subcommands (not a subcommand: the name starts with
``_``)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from gauge_ros.errors import BadInputError, ModelError

if TYPE_CHECKING:
    from gauge_ros.model import FreeFloatingModel


def parse_name_values(items: Iterable[str] | None, option: str) -> list[tuple[str, float]]:
    """``NAME=VALUE`` words of ``--<option>`` -> [(name, value), ...] in the given order.

    Names are stripped of white space, values must be finite numbers; anything else raises
    BadInputError with a one-line message naming the option.
    """
    out = []
    for it in items or []:
        if '=' not in it:
            raise BadInputError(f'--{option} expects NAME=VALUE, got {it!r}')
        nm, val = it.split('=', 1)
        try:
            v = float(val)
        except ValueError:
            raise BadInputError(f'--{option} {nm}: {val!r} is not a number') from None
        if not math.isfinite(v):
            raise BadInputError(f'--{option} {nm}: value must be finite')
        out.append((nm.strip(), v))
    return out


def add_robot_argument(p: argparse.ArgumentParser, robot_help: str) -> None:
    """``--urdf FILE|NAME`` (required; see :func:`load_model`)."""
    p.add_argument('--urdf', required=True, metavar='FILE|NAME', help=robot_help)


def add_reference_frame_argument(p: argparse.ArgumentParser, frame_help: str) -> None:
    """``--reference-frame LINK`` (default None: the URDF root link; see :func:`load_model`)."""
    p.add_argument('--reference-frame', metavar='LINK', default=None, help=frame_help)


def load_model(spec: str, reference_frame: str | None) -> tuple[FreeFloatingModel, Path]:
    """The robot of ``--urdf`` (a URDF path, a bundled name or an example-robot-data name,
    :func:`gauge_ros.model.resolve_robot`) with ``--reference-frame``, and its URDF path."""
    from gauge_ros.model import FreeFloatingModel, resolve_robot  # noqa: PLC0415 - CLI start-up: loaded when run

    path = resolve_robot(spec)
    try:
        model = FreeFloatingModel.from_urdf_file(path, reference_frame=reference_frame)
    except TypeError:
        raise ModelError(f'{path}: cannot build the model') from None
    return model, path

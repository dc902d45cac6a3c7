"""Helpers shared by the ``gauge-ros`` subcommands (not a subcommand: the name starts with ``_``)."""

from __future__ import annotations

import math

from gauge_ros.errors import BadInputError


def parse_name_values(items, option):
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

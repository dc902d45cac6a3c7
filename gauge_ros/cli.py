"""The ``gauge-ros`` command.

Each subcommand lives in its own module under :mod:`gauge_ros.commands` and exposes
``NAME`` (the subcommand), ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``.  Modules are discovered, so a feature adds its subcommand by adding
one file.  Errors the user can fix are raised as :class:`gauge_ros.errors.GaugeRosError`
and printed as one line, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

import gauge_ros.commands
from gauge_ros import __version__
from gauge_ros.errors import GaugeRosError


def _commands():
    pkg = gauge_ros.commands
    mods = []
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda i: i.name):
        if info.name.startswith('_'):
            continue
        mods.append(importlib.import_module(f'{pkg.__name__}.{info.name}'))
    return sorted(mods, key=lambda m: m.NAME)


def build_parser() -> argparse.ArgumentParser:
    """The ``gauge-ros`` argument parser, one subparser per discovered subcommand."""
    parser = argparse.ArgumentParser(
        prog='gauge-ros',
        description='Gauge theory of shape dynamics for free-floating robots (ROS 2).',
    )
    parser.add_argument('--version', action='version', version=f'gauge-ros {__version__}')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    for mod in _commands():
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv=None) -> int:
    """Run ``gauge-ros`` with ``argv`` (default ``sys.argv[1:]``).

    Returns:
        The exit status: the subcommand's, 2 without a subcommand, 1 after a
        :class:`~gauge_ros.errors.GaugeRosError` (printed as one line), 130 on Ctrl-C."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, '_run', None):
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except GaugeRosError as exc:
        print(f'gauge-ros {args.command}: error: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())

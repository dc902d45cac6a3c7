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
from collections.abc import Collection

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


def build_parser(only: Collection[str] | None = None) -> argparse.ArgumentParser:
    """The ``gauge-ros`` argument parser, one subparser per discovered subcommand.

    Args:
        only: the subcommands whose arguments are added (default: all).  The others are
            listed with their one-line help but take no arguments, so a run of one
            subcommand does not pay for the others' ``add_arguments`` (``replay`` imports the
            bag readers there for its defaults).
    """
    parser = argparse.ArgumentParser(
        prog='gauge-ros',
        description='Gauge theory of shape dynamics for free-floating robots (ROS 2).',
    )
    parser.add_argument('--version', action='version', version=f'gauge-ros {__version__}')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    for mod in _commands():
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        if only is None or mod.NAME in only:
            mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def _command_word(argv: list[str]) -> str | None:
    """The subcommand named in ``argv``: its first word not starting with ``-`` (the options
    before a subcommand, ``-h/--help`` and ``--version``, take no value), or None."""
    return next((a for a in argv if not a.startswith('-')), None)


def main(argv=None) -> int:
    """Run ``gauge-ros`` with ``argv`` (default ``sys.argv[1:]``).

    Returns:
        The exit status: the subcommand's, 2 without a subcommand, 1 after a
        :class:`~gauge_ros.errors.GaugeRosError` (printed as one line), 130 on Ctrl-C."""
    argv = sys.argv[1:] if argv is None else list(argv)
    # Only the named subcommand's arguments: start-up of one run pays for one subcommand.
    word = _command_word(argv)
    parser = build_parser(only=(word,) if word else ())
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

"""``gauge-ros launch`` arguments parsed as the CLI parses them (shared by the launch tests)."""

from __future__ import annotations

import argparse

from gauge_ros.commands import launch as launch_cmd

__all__ = ["launch_args"]


def launch_args(argv: list[str]) -> argparse.Namespace:
    """The namespace ``gauge-ros launch`` builds from ``argv`` (its subcommand parser alone).

    Args:
        argv: the arguments after ``gauge-ros launch``, e.g. ``['sim', '--robot', 'solo12']``.

    Returns:
        The parsed arguments, as :func:`gauge_ros.commands.launch.build_plan` takes them.
    """
    p = argparse.ArgumentParser()
    launch_cmd.add_arguments(p)
    return p.parse_args(argv)

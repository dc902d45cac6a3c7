"""gauge-ros start-up: what a run imports (issue 23 item 7), and the parser it builds.

A run of one subcommand adds only that subcommand's arguments (:func:`gauge_ros.cli.main`),
so ``plan`` and ``inspect`` do not load the bag readers, the replay pipeline or ROS, which
``replay`` needs for its defaults, and ``plan`` does not load scipy.interpolate.  Each check
runs the command in a fresh interpreter and reads ``sys.modules`` at its end; ``replay
--help`` is the control that shows the check sees those modules when they are loaded.
No timings: ``bench/cli_startup.py`` measures them.
"""

import json
import subprocess
import sys

import pytest

from gauge_ros import cli

# Not needed by `gauge-ros plan` (nor by inspect): ROS, its messages, the simulator, plotting,
# the fleet's cluster client, the bag readers and the replay / estimation / node layers.
HEAVY = (
    'rclpy',
    'rosbag2_py',
    'gauge_ros_interfaces',
    'sensor_msgs',
    'std_msgs',
    'builtin_interfaces',
    'mujoco',
    'matplotlib',
    'dask',
    'distributed',
    'mcap',
    'gauge_ros.io',
    'gauge_ros.replay',
    'gauge_ros.estimation',
    'gauge_ros.nodes',
    'gauge_ros.sim',
    'gauge_ros.mission.mission',
)

_PROBE = """
import json, sys
from gauge_ros.cli import main
try:
    rc = main(sys.argv[1:])
except SystemExit as exc:  # --help
    rc = exc.code
print('\\nMODULES ' + json.dumps({'rc': rc, 'modules': sorted(sys.modules)}))
"""


def _loaded(*argv):
    """(exit status, modules loaded) of ``gauge-ros ARGV`` run in a fresh interpreter."""
    r = subprocess.run(
        [sys.executable, '-c', _PROBE, *argv],
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )
    assert 'MODULES ' in r.stdout, r.stderr[-2000:]
    d = json.loads(r.stdout.rsplit('MODULES ', 1)[1])
    return d['rc'], set(d['modules'])


def _heavy(modules):
    return sorted(m for m in modules if any(m == h or m.startswith(h + '.') for h in HEAVY))


def test_replay_help_loads_the_bag_readers():
    """Control: the probe sees the heavy modules when a command loads them."""
    rc, mods = _loaded('replay', '--help')
    assert rc == 0
    assert 'gauge_ros.replay' in mods and 'gauge_ros.io' in mods


@pytest.mark.parametrize('command', ['plan', 'inspect'])
def test_help_loads_nothing_heavy(command):
    rc, mods = _loaded(command, '--help')
    assert rc == 0
    assert f'gauge_ros.commands.{command}' in mods
    assert _heavy(mods) == []
    # the help alone compiles nothing: no model, no planner, no numba
    assert not {'gauge_ros.planning', 'pinocchio', 'numba'} & mods


def test_plan_run_loads_only_the_planner(tmp_path):
    out = tmp_path / 'plan.json'
    rc, mods = _loaded(
        'plan', '--urdf', 'falling_cat', '--rotation-rpy', '20', '0', '0', '--out', str(out)
    )  # fmt: skip
    assert rc == 0
    points = json.loads(out.read_text())['points']
    # every point carries the plan's accelerations and effort feed-forward
    assert points and all({'accelerations', 'effort'} <= set(p) for p in points)
    assert {'gauge_ros.planning', 'gauge_ros.model', 'pinocchio'} <= mods
    assert _heavy(mods) == []
    # the prediction's shape interpolant is numpy (gauge.attitude._Hermite): scipy.interpolate
    # (and the scipy.optimize/special/sparse it loads) stays out
    assert 'scipy.interpolate' not in mods


def test_inspect_run_loads_nothing_heavy():
    rc, mods = _loaded('inspect', '--urdf', 'falling_cat')
    assert rc == 0
    assert 'gauge_ros.model' in mods
    assert _heavy(mods) == []


def _sub(parser, name):
    return parser._subparsers._group_actions[0].choices[name]


def test_parser_of_one_command_is_that_of_the_full_parser():
    """``build_parser(only=(name,))`` gives ``name`` the arguments and help of the full parser,
    and the top-level help is unchanged (every subcommand listed)."""
    full = cli.build_parser()
    assert cli.build_parser(only=()).format_help() == full.format_help()
    names = list(full._subparsers._group_actions[0].choices)
    assert {'plan', 'replay', 'inspect'} <= set(names)
    for name in names:
        one = cli.build_parser(only=(name,))
        assert _sub(one, name).format_help() == _sub(full, name).format_help(), name
        others = [n for n in names if n != name]
        # the other subcommands are listed without their arguments (nothing built for them)
        assert all(len(_sub(one, n)._actions) == 1 for n in others)  # -h only


@pytest.mark.parametrize(
    ('argv', 'word'),
    [
        (['plan', '--urdf', 'x'], 'plan'),
        (['--version'], None),
        ([], None),
        (['-h', 'replay'], 'replay'),
        (['--', 'inspect', '--urdf', 'x'], 'inspect'),
        (['no-such-command'], 'no-such-command'),
    ],
)
def test_command_word(argv, word):
    assert cli._command_word(argv) == word


def test_unknown_command_still_lists_every_choice(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(['no-such-command'])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'no-such-command'" in err
    for name in ('plan', 'replay', 'inspect', 'launch'):
        assert f"'{name}'" in err

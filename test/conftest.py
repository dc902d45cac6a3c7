"""Test-session isolation for ROS 2.

At import time (before any test imports rclpy) this sets, for this process and every child
process a test starts:
  * ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST  (kilted ignores ROS_LOCALHOST_ONLY),
  * a ROS_DOMAIN_ID unique to this test session (held for the whole session),
  * a temporary ROS_LOG_DIR.
Fixtures: ``ros_context`` gives an initialised rclpy context and shuts it down cleanly.
"""

import os
import signal
import sys
import warnings

import pytest

warnings.filterwarnings('ignore', category=DeprecationWarning, module='lark')

from gauge_ros.rosenv import isolated_env  # noqa: E402

_ISOLATION = isolated_env(prefix='gauge_ros_test_')
_ISOLATION.__enter__()
os.environ.setdefault('FASTDDS_BUILTIN_TRANSPORTS', 'UDPv4')


def _children(pid):
    """PIDs whose parent is ``pid`` (Linux /proc)."""
    out = []
    for d in os.listdir('/proc'):
        if d.isdigit():
            try:
                with open(f'/proc/{d}/stat') as f:
                    ppid = int(f.read().rsplit(')', 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            if ppid == pid:
                out.append(int(d))
    return out


def pytest_sessionfinish(session, exitstatus):
    """Safety net: a test that failed before stopping its launcher must not leave it running
    (it would keep publishing on this domain id, which the next session may be handed)."""
    for pid in _children(os.getpid()):
        try:
            with open(f'/proc/{pid}/cmdline', 'rb') as f:
                cmd = f.read().replace(b'\0', b' ').decode(errors='replace')
        except OSError:
            continue
        if 'gauge_ros' not in cmd and 'gauge-ros' not in cmd:
            continue
        print(f'\nconftest: killing leftover test process {pid}: {cmd[:120]}', file=sys.stderr)
        try:
            pgid = os.getpgid(pid)
            if pgid != os.getpgid(0):
                os.killpg(pgid, signal.SIGKILL)
            else:
                os.kill(pid, signal.SIGKILL)
        except OSError:
            pass


def pytest_unconfigure(config):
    try:
        _ISOLATION.__exit__(None, None, None)
    except Exception:  # pragma: no cover - best effort at teardown
        pass


def pytest_addoption(parser):
    parser.addoption(
        '--lane',
        choices=('ros', 'cpu'),
        default=None,
        help='run only the tests that start ROS nodes (ros) or only the others (cpu); '
        'test/lanes.py runs both lanes side by side',
    )


def in_ros_lane(item):
    """The test starts ROS nodes: marked ``ros``, or it takes the ``ros_context`` fixture."""
    return item.get_closest_marker('ros') is not None or 'ros_context' in getattr(
        item, 'fixturenames', ()
    )


def pytest_collection_modifyitems(session, config, items):
    """``--lane``: keep the tests of that lane only (test/lanes.py); then the tests marked
    ``slow`` first (stable order otherwise)."""
    lane = config.getoption('lane')
    if lane is not None:
        keep = [it for it in items if in_ros_lane(it) == (lane == 'ros')]
        dropped = [it for it in items if in_ros_lane(it) != (lane == 'ros')]
        if dropped:
            config.hook.pytest_deselected(items=dropped)
        items[:] = keep
    items.sort(key=lambda item: item.get_closest_marker('slow') is None)


def pytest_report_header(config):
    return (
        'ROS isolation: '
        f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']} "
        f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} ROS_LOG_DIR={os.environ['ROS_LOG_DIR']}"
    )


@pytest.fixture
def ros_context():
    """An initialised rclpy Context; shut down (with its nodes) after the test."""
    import rclpy  # noqa: PLC0415 - only ROS tests load rclpy (and after the isolation above)
    from rclpy.context import Context  # noqa: PLC0415 - as rclpy

    ctx = Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)


@pytest.fixture
def venv_python():
    """The interpreter of this venv, for child processes (the ROS wheels bootstrap per venv)."""
    return sys.executable

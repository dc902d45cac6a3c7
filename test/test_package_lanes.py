"""``make test``'s two lanes (test/lanes.py, ``--lane`` in test/conftest.py) split the suite:
every test is in exactly one lane, the ROS tests in the ``ros`` lane and the others in ``cpu``.
Observed through pytest's own collection in a child process."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

TEST_DIR = Path(__file__).resolve().parent


def _collect(*args):
    """(selected node ids, deselected count) of ``pytest --collect-only -q`` with ``args``."""
    out = subprocess.run(
        [sys.executable, '-m', 'pytest', str(TEST_DIR), '--collect-only', '-q', *args],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=TEST_DIR.parent,
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    ids = [ln for ln in out.stdout.splitlines() if '::' in ln]
    m = re.search(r'(\d+) deselected', out.stdout)
    return ids, int(m[1]) if m else 0


@pytest.mark.slow
def test_the_lanes_split_the_suite():
    ros, ros_dropped = _collect('--lane', 'ros')
    cpu, cpu_dropped = _collect('--lane', 'cpu')
    assert not set(ros) & set(cpu)
    # each lane deselects exactly the other lane's tests: together they are the whole suite
    assert ros_dropped == len(cpu) and cpu_dropped == len(ros)
    assert any(i.startswith('test/test_nodes_planner.py::') for i in ros)
    # a test that takes the ros_context fixture without the ros marker is in the ros lane
    assert any(i.startswith('test/test_planning_effort.py::test_planner_node_') for i in ros)
    assert any(i.startswith('test/test_gauge_') for i in cpu)
    assert not any(i.startswith('test/test_nodes_planner.py::') for i in cpu)

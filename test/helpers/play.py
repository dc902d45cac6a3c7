"""``gauge-ros play`` driven from a test: the player as a child process, an executor spun until
it ends, and the received attitudes by stamp."""

from __future__ import annotations

import subprocess
import sys
import time

from gauge_ros.nodes.convert import quat_msg_to_wxyz, stamp_to_ns

__all__ = ['play', 'quat_rows', 'spin_while']


def play(bag, *extra):
    """``gauge-ros play BAG --wait-for-subscribers EXTRA`` as a child process (pipes kept)."""
    return subprocess.Popen(
        [sys.executable, '-m', 'gauge_ros.cli', 'play', str(bag), '--wait-for-subscribers', *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def spin_while(ex, proc, timeout=120):
    """Spin executor ``ex`` while ``proc`` runs (at most ``timeout`` s), then 50 more short
    spins for the last messages; assert that ``proc`` exited 0."""
    deadline = time.monotonic() + timeout
    while proc.poll() is None and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.01)
    for _ in range(50):
        ex.spin_once(timeout_sec=0.01)
    _out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err[-3000:]


def quat_rows(msgs):
    """{stamp ns: wxyz} of QuaternionStamped messages."""
    return {stamp_to_ns(m.header.stamp): quat_msg_to_wxyz(m.quaternion) for m in msgs}

"""``gauge-ros play`` driven from a test: the player as a child process, an executor spun until
it ends, a probe collecting the gauge node's attitude, and the received attitudes by stamp."""

from __future__ import annotations

import contextlib
import subprocess
import sys
import time

import rclpy
from geometry_msgs.msg import QuaternionStamped
from rclpy.executors import SingleThreadedExecutor

from gauge_ros.io.qos import sensor_qos
from gauge_ros.nodes.convert import quat_msg_to_wxyz, stamp_to_ns

__all__ = ['attitude_probe', 'play', 'quat_rows', 'spin_while']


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


@contextlib.contextmanager
def attitude_probe(ros_context, gauge):
    """An executor with ``gauge`` and a probe node subscribed to ``gauge/attitude``.

    Yields:
        (the executor, the list the probe appends each QuaternionStamped to); on exit both
        nodes are removed from the executor and destroyed.
    """
    probe = rclpy.create_node('attitude_probe', context=ros_context)
    got = []
    probe.create_subscription(QuaternionStamped, 'gauge/attitude', got.append, sensor_qos())
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(gauge)
    ex.add_node(probe)
    try:
        yield ex, got
    finally:
        ex.remove_node(gauge)
        ex.remove_node(probe)
        gauge.destroy_node()
        probe.destroy_node()

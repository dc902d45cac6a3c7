"""Helpers of the ROS tests: message builders and attitude comparisons.

Attitudes are compared as rotations (``so3.angle_between``: the geodesic distance
``|log(R1^T R2)|``, accurate for tiny angles), quaternions in gauge_ros' (w, x, y, z) order.
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import threading

import numpy as np
from sensor_msgs.msg import JointState

from gauge_ros.gauge import so3
from gauge_ros.nodes.convert import ns_to_stamp


def joint_state(names, positions, velocities=None, t: float = 0.0):
    """sensor_msgs/JointState stamped ``t`` seconds (0: unset, the node takes its clock)."""
    m = JointState(name=list(names), position=[float(p) for p in positions])
    if velocities is not None:
        m.velocity = [float(v) for v in velocities]
    ns_to_stamp(int(round(t * 1e9)), m.header.stamp)
    return m


def angle_deg(R1, R2) -> float:
    """Angle between two rotations in degrees."""
    return math.degrees(float(so3.angle_between(R1, R2)))


def attitude_error_deg(
    predicted: dict[int, np.ndarray],
    truth: dict[int, np.ndarray],
    t0_ns: int,
    t1_ns: int | None = None,
):
    """(max error deg, matched samples, net true rotation deg) over stamps in [t0, t1].

    ``predicted`` / ``truth``: {stamp ns: quaternion wxyz}.  Both attitudes are taken relative
    to their value at the first common stamp >= t0, so the comparison does not depend on when
    the gauge node started integrating.
    """
    common = sorted(
        s for s in predicted.keys() & truth.keys() if s >= t0_ns and (t1_ns is None or s <= t1_ns)
    )
    if not common:
        return math.inf, 0, 0.0
    P = so3.matrix_from_quat(np.array([predicted[s] for s in common]))
    T = so3.matrix_from_quat(np.array([truth[s] for s in common]))
    P_rel = np.swapaxes(P[0], -1, -2) @ P
    T_rel = np.swapaxes(T[0], -1, -2) @ T
    worst = math.degrees(float(np.max(so3.angle_between(P_rel, T_rel))))
    net = math.degrees(float(np.max(so3.angle_between(np.eye(3), T_rel))))
    return worst, len(common), net


class ChildProcess:
    """A child process (this venv's interpreter) whose output is kept for failure messages.

    ``new_session``: its own process group, so a terminal Ctrl-C does not reach it twice."""

    def __init__(self, argv, new_session: bool = True):
        self.cmd = list(argv)
        self.proc = subprocess.Popen(
            self.cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=new_session,
        )
        self.lines: list[str] = []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip('\n'))

    def output(self, n: int = 60) -> str:
        """The last ``n`` lines of the child's output."""
        return '\n'.join(self.lines[-n:])

    def stop(self, sig=signal.SIGINT, timeout: float = 30.0) -> int:
        """Send ``sig`` (if still running), wait ``timeout`` s, kill; the exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            rc = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait()
        self.reader.join(2.0)
        return rc


def launch_sim(args) -> ChildProcess:
    """``gauge-ros launch sim ARGS`` as a child process."""
    return ChildProcess([sys.executable, '-m', 'gauge_ros.cli', 'launch', 'sim', *args])

"""The execution of a ``reorient`` goal of the planner node (:mod:`gauge_ros.nodes.planner`).

* :class:`ReorientRun` -- one executing goal: feedback ticks, the end of the motion (joint_states
  stamps, settle time), the result; the rotation so far ``R0^T R`` from the gauge estimate;
* :class:`MotionMonitor` -- when the joints started moving and came to rest;
* :class:`GyroRotation` -- ``measure: imu``: the gyro integrated on SO(3) (paper eq. (31) with
  omega measured);
* :class:`ControllerGoals` -- ``execution: action``: one FollowJointTrajectory goal per
  controller, as MoveIt sends a plan.
"""

from __future__ import annotations

import bisect
import functools
import math
import os
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from action_msgs.msg import GoalStatus
from control_msgs.action import FollowJointTrajectory
from rclpy.action.client import ClientGoalHandle
from rclpy.action.server import ServerGoalHandle
from rclpy.task import Future
from unique_identifier_msgs.msg import UUID

from gauge_ros.gauge import so3
from gauge_ros.nodes.convert import trajectory_goals, wxyz_to_quat_msg
from gauge_ros_interfaces.action import Reorient

if TYPE_CHECKING:
    from gauge_ros.nodes.planner import PlannerNode
    from gauge_ros.planning import AttitudePlan
    from gauge_ros.trajectory import JointTrajectory


#: s (the robot's joint_states stamps, or the node clock while no joint sample comes) past the
#: nominal end plus ``settle_time`` before a motion that has not settled stops the goal
SETTLE_TIMEOUT = 10.0

#: s (monotonic) without a newer ``gauge/attitude`` stamp, while the joints are at rest and the
#: latest estimate is stamped before the end of the motion, after which the motion ends as
#: ``'stale'``: a gauge node working through a backlog advances its stamps and is waited for;
#: one that has stopped does not, and no residual is judged on its estimate from mid-motion
ESTIMATE_STALL = 10.0


class ReorientRun:
    """One executing ``reorient`` goal: feedback ticks, the end of the motion, the result.

    The rotation so far is ``R0^T R`` with ``R0`` the gauge estimate stamped at the start of
    the motion (its stamps may lag the node clock) and ``R`` the latest ``gauge/attitude``;
    the error is its geodesic distance to the plan's target rotation.
    """

    def __init__(
        self, node: PlannerNode, goal_handle: ServerGoalHandle, plan: AttitudePlan
    ) -> None:
        self.node = node
        self.goal_handle = goal_handle
        self.duration = plan.duration
        self.R_target = plan.target_rotation
        self.t_start = node.now_s()
        self.t_start_ns = int(self.t_start * 1e9)
        self.monitor = MotionMonitor(self.t_start_ns, node.rest_velocity)
        self.done: Future[str] = Future()
        self.feedback = Reorient.Feedback()
        self._R0: np.ndarray | None = None
        self.controller_goals: ControllerGoals | None = None  # with execution=action
        self._cancel_t: float | None = (
            None  # monotonic time the cancel was forwarded to the controllers
        )
        self.corrections = 0
        # while the joints rest and the estimate lags: its newest stamp, and when it advanced
        self._att_seen_ns = -1
        self._att_progress = 0.0
        #: s the latest estimate is stamped before the end of the motion (a 'stale' end)
        self.estimate_lag = 0.0

    def correction(self, plan: AttitudePlan) -> ReorientRun:
        """The run of correction ``plan``: same goal, reference attitude R0 and target."""
        nxt = ReorientRun(self.node, self.goal_handle, plan)
        nxt._R0, nxt.R_target = self.reference_attitude(), self.R_target
        nxt.feedback, nxt.corrections = self.feedback, self.corrections + 1
        return nxt

    # the attitude ------------------------------------------------------------------------------
    def reference_attitude(self) -> np.ndarray | None:
        """R0: the first gauge estimate stamped at or after the start (None before it came)."""
        if self._R0 is None:
            self._R0 = self.motion_start_attitude()
        return self._R0

    def motion_start_attitude(self) -> np.ndarray | None:
        """The first gauge estimate stamped at or after the start of this motion (None before
        it came); a correction's own start, where :meth:`reference_attitude` is the goal's."""
        for ns, q in self.node.att_hist:
            if ns >= self.t_start_ns:
                return so3.matrix_from_quat(q)
        return None

    def rotation_so_far(self) -> np.ndarray | None:
        """R0^T R of the gauge estimate (``measure: imu``: of the integrated gyro), or None
        while there is none."""
        gyro = self.node.gyro
        if gyro is not None:
            return gyro.rotation()
        R0 = self.reference_attitude()
        if R0 is None or self.node.last_att is None:
            return None
        return R0.T @ so3.matrix_from_quat(self.node.last_att)

    # feedback ticks ----------------------------------------------------------------------------
    def tick(self) -> None:
        """Timer callback (``feedback_rate``): cancel, feedback, and the end of the motion."""
        if self.done.done():
            return
        cg = self.controller_goals
        if self.goal_handle.is_cancel_requested:
            if cg is None:
                self.node.hold_current_joints()
                self.done.set_result('canceled')
            elif self._cancel_t is None:
                cg.cancel()  # forwarded: the controllers hold where the joints are
                self._cancel_t = time.monotonic()
            elif cg.settled() or time.monotonic() - self._cancel_t > 5.0:
                self.done.set_result('canceled')
            return
        self._publish_feedback()
        if cg is not None and cg.failure() is not None:
            self.done.set_result('controller')
            return
        end = self._motion_finished()
        if end is not None:
            self.done.set_result(end)

    def _publish_feedback(self) -> None:
        # progress in the simulator's (robot's) time: from the first joint sample that moves,
        # by the joint_states stamps
        mon, fb = self.monitor, self.feedback
        if mon.first_move_ns is not None:
            el_robot = (mon.last_ns - mon.first_move_ns) * 1e-9
        else:
            el_robot = 0.0
        fb.progress = float(min(max(el_robot / self.duration, 0.0), 1.0))
        fb.corrections = self.corrections
        Rs = self.rotation_so_far()
        if Rs is not None:
            wxyz_to_quat_msg(so3.quat_from_matrix(Rs), fb.rotation_so_far)
            fb.error = float(so3.angle_between(Rs, self.R_target))
        self.goal_handle.publish_feedback(fb)

    def _motion_finished(self) -> str | None:
        """``'done'`` once the robot has executed the trajectory in ITS time (joint_states
        stamps: the sim may start late and run slower than the clock we read), the joints have
        been at rest for settle_time, and the gauge node's estimate covers that instant.
        ``'unsettled'`` when the joints have not come to rest :data:`SETTLE_TIMEOUT` s past the
        nominal end in the robot's own time, when no joint sample came for
        :data:`SETTLE_TIMEOUT` s (monotonic) after that on the node clock, or at the latest
        ``3 (T + settle_time) + 60`` s of the node clock.  Joints at rest with an estimate
        stamped before that instant: waited for while its stamps advance (a gauge node working
        through a backlog), ``'stale'`` once they have not for :data:`ESTIMATE_STALL` s
        (monotonic) or at that latest time; no residual is then judged on an estimate from
        mid-motion (:attr:`estimate_lag` says by how much it lags).  None before."""
        node, T, mon = self.node, self.duration, self.monitor
        el = node.now_s() - self.t_start
        wait = T + node.settle_time
        if el < wait:
            return None
        settle_ns = int(node.settle_time * 1e9)
        end_ns = mon.end_ns(int(T * 1e9))
        cg = self.controller_goals
        at_rest = (
            end_ns is not None
            and (cg is None or cg.settled())  # execution=action: the controllers' results too
            and mon.last_ns >= end_ns + settle_ns
        )
        if at_rest and end_ns is not None:
            if self._measured_ns() >= end_ns + settle_ns:
                return 'done'
            return self._wait_for_estimate(end_ns + settle_ns, el >= 3 * wait + 60.0)
        robot_el = (mon.last_ns - self.t_start_ns) * 1e-9 if mon.last_ns else 0.0
        stalled = time.monotonic() - mon.last_arrival > SETTLE_TIMEOUT
        late = el >= wait + SETTLE_TIMEOUT
        if not (robot_el >= wait + SETTLE_TIMEOUT or (late and stalled) or el >= 3 * wait + 60.0):
            return None
        moving = (
            'no joint motion seen'
            if mon.first_move_ns is None
            else f'a joint faster than rest_velocity {mon.rest:g} rad/s '
            f'{(mon.last_ns - (mon.last_move_ns or 0)) * 1e-9:.3g} s before the latest sample'
        )
        node.get_logger().warning(
            f'reorient: no settled end of the motion within {SETTLE_TIMEOUT:g} s past the '
            f'nominal end ({moving}; {robot_el:.3g} s of joint_states, {el:.3g} s of the node '
            f'clock since the goal)'
        )
        return 'unsettled'

    def _measured_ns(self) -> int:
        """The stamp up to which the rotation is measured: the latest ``gauge/attitude``'s
        (``measure: imu``: the latest gyro sample's); 0 before any."""
        gyro = self.node.gyro
        if gyro is not None:
            return gyro.last[0] if gyro.last is not None else 0
        return int(self.node.last_att_ns)

    def _wait_for_estimate(self, end_ns: int, out_of_time: bool) -> str | None:
        """The joints rest since ``end_ns`` but the latest measurement is stamped before:
        None (wait) while its stamps advance, ``'stale'`` once they have not for
        :data:`ESTIMATE_STALL` s or when ``out_of_time``."""
        node, now, seen = self.node, time.monotonic(), self._measured_ns()
        if seen > self._att_seen_ns:
            self._att_seen_ns, self._att_progress = seen, now
        if now - self._att_progress < ESTIMATE_STALL and not out_of_time:
            return None
        self.estimate_lag = (end_ns - seen) * 1e-9 if seen else math.inf
        source = 'imu' if node.gyro is not None else 'gauge/attitude'
        node.get_logger().warning(
            'reorient: the joints are at rest, but '
            + (
                f'the latest {source} is stamped {self.estimate_lag:.3g} s before the end '
                f'of the motion and has not advanced for {now - self._att_progress:.3g} s'
                if seen
                else f'no {source} came'
            )
        )
        return 'stale'

    # the result --------------------------------------------------------------------------------
    def finish(self, outcome: str | None, result: Any, stop: tuple[int, str] | None = None) -> Any:
        """Fill ``result`` (final rotation and error) and end the goal: canceled, aborted with a
        controller's or the closed loop's error code (``stop``: (code, why)), or succeeded;
        ``success`` only within the planner's ``tolerance`` (FollowJointTrajectory's
        convention: anything else aborts with an error code and the measured error)."""
        Rs = self.rotation_so_far()
        if Rs is not None:
            wxyz_to_quat_msg(so3.quat_from_matrix(Rs), result.final_rotation)
            result.final_error = float(so3.angle_between(Rs, self.R_target))
        else:
            result.final_error = float('nan')
        result.tolerance_met = bool(
            Rs is not None and result.final_error <= self.node.tolerance_rad
        )
        result.success = False
        if outcome == 'canceled':
            result.message = 'canceled: holding the current joint positions'
            self.goal_handle.canceled()
            return result
        cg = self.controller_goals
        failure = None if cg is None else cg.failure()
        if failure is not None:
            result.error_code, result.message = failure
            self.goal_handle.abort()
            return result
        R = Reorient.Result
        if stop is None and outcome == 'unsettled':
            stop = (R.MOTION_NOT_SETTLED, 'stopped: the motion did not settle')
        if Rs is None:
            result.error_code = R.NO_MEASUREMENT
            result.message = (
                'open loop: no attitude measurement (no '
                + ('imu' if self.node.measure == 'imu' else 'gauge/attitude')
                + '): error unknown'
            )
            self.goal_handle.abort()
            return result
        source = '(imu gyro)' if self.node.measure == 'imu' else '(gauge/attitude estimate)'
        after = f' after {self.corrections} correction(s)' if self.corrections else ''
        err = (
            f'error {math.degrees(result.final_error):.3g} deg {source}{after}, '
            f'tolerance {math.degrees(self.node.tolerance_rad):.3g} deg'
        )
        if stop is None and result.tolerance_met:
            result.success, result.error_code = True, R.SUCCESSFUL
            result.message = f'done, {err}'
            self.goal_handle.succeed()
            return result
        code, why = stop or (R.GOAL_TOLERANCE_VIOLATED, 'outside tolerance')
        result.error_code, result.message = code, f'{why}: {err}'
        self.goal_handle.abort()
        return result


class GyroRotation:
    """The base rotation since ``t_start_ns`` from the gyro (``measure: imu``): body rates in
    the reference frame integrated on SO(3), ``R0^T R = prod exp([omega_k dt_k]x)`` (paper eq.
    (31) with omega measured instead of predicted from the shape; midpoint of each pair of
    samples).  Samples stamped before the start are dropped."""

    def __init__(self, t_start_ns: int, history: bool = False) -> None:
        self.t_start_ns = t_start_ns
        self.R = np.eye(3)
        self.last: tuple[int, np.ndarray] | None = None  # (stamp ns, omega) of the previous
        self.samples = 0
        self.max_gap_ns = 0  # the longest step integrated (dropped samples widen it)
        # history=True: (stamp ns, R0^T R) after every sample, for :meth:`rotation_at`
        self.history: list[tuple[int, np.ndarray]] | None = [] if history else None

    def update(self, ns: int, omega: np.ndarray) -> None:
        """Integrate the gyro sample ``omega`` stamped ``ns`` (midpoint rule)."""
        if ns < self.t_start_ns or not np.all(np.isfinite(omega)):
            return
        if self.last is not None:
            ns0, w0 = self.last
            if ns <= ns0:
                return
            self.R = self.R @ so3.exp(0.5 * (w0 + omega) * ((ns - ns0) * 1e-9))
            self.max_gap_ns = max(self.max_gap_ns, ns - ns0)
        self.last = (ns, np.asarray(omega, dtype=float))
        self.samples += 1
        if self.history is not None:
            self.history.append((ns, self.R))

    def rotation(self) -> np.ndarray | None:
        """R0^T R, or None before the first sample."""
        return self.R.copy() if self.samples else None

    def rotation_at(self, ns: int) -> np.ndarray | None:
        """R0^T R at the latest sample stamped at or before ``ns`` (``history=True``), or None
        before it."""
        hist = self.history or []
        k = bisect.bisect_right([h[0] for h in hist], ns)
        return hist[k - 1][1] if k else None


class ControllerGoals:
    """One FollowJointTrajectory goal per controller for one trajectory (as MoveIt sends a
    plan): sent at once, results collected by callback.  ``failure()``: (error_code, one-line
    message) of the first controller that rejected or failed its goal, else None.

    Each goal carries an id made here, so that the action's status topic
    (:meth:`PlannerNode.fjt_goal_status`) also tells when it has ended: DDS drops a service
    response until its reader has matched, and a goal whose goal or result response was lost
    so would otherwise never be seen to settle (seen under load: the plan executed, the
    motion "did not settle")."""

    def __init__(self, node: PlannerNode, traj: JointTrajectory) -> None:
        self.node = node
        self.handles: dict[str, ClientGoalHandle] = {}
        self.results: dict[str, Any] = {}
        self._failure: tuple[int, str] | None = None
        goals = trajectory_goals(
            traj,
            node.controller_map(),
            node.path_tolerance,
            node.goal_tolerance,
            node.goal_time_tolerance,
            effort=node.send_effort,
        )
        self.goal_ids: dict[str, bytes] = {}
        self.rejected: set[str] = set()
        #: a cancel was forwarded: a goal accepted after it is canceled when its response comes
        self.cancel_requested = False
        for c, g in goals.items():
            uid = UUID(uuid=list(os.urandom(16)))
            self.goal_ids[c] = bytes(uid.uuid)
            fut = node.fjt_client(c).send_goal_async(g, goal_uuid=uid)
            fut.add_done_callback(functools.partial(self._on_response, c))

    def _on_response(self, controller: str, fut: Future) -> None:
        gh = fut.result()
        if gh is None or not gh.accepted:
            self.rejected.add(controller)
            self._fail(
                FollowJointTrajectory.Result.INVALID_GOAL,
                f'controller {controller} rejected the goal',
            )
            return
        self.handles[controller] = gh
        gh.get_result_async().add_done_callback(lambda f: self._on_result(controller, f))
        if self.cancel_requested:  # the cancel came before this goal's response
            gh.cancel_goal_async()

    def _on_result(self, controller: str, fut: Future) -> None:
        res: Any = fut.result()
        self.results[controller] = res
        if res.status == GoalStatus.STATUS_CANCELED:
            return
        code = int(res.result.error_code)
        if code != 0 or res.status != GoalStatus.STATUS_SUCCEEDED:
            text = ' '.join(str(res.result.error_string).split()) or f'status {res.status}'
            self._fail(code, f'controller {controller}: error_code {code}: {text}')

    def _fail(self, code: int, message: str) -> None:
        if self._failure is None:
            self._failure = (int(code), message)
            self.node.get_logger().warning(f'reorient: {message}')
            self.cancel()  # as MoveIt: one controller failed, the others stop too

    def failure(self) -> tuple[int, str] | None:
        """(error_code, message) of the first controller that failed, else None."""
        return self._failure

    def settled(self) -> bool:
        """Every goal was rejected, has its result, or has ended by the status topic
        (succeeded or canceled; an abort waits for its result and error code)."""
        ended = (GoalStatus.STATUS_SUCCEEDED, GoalStatus.STATUS_CANCELED)
        return all(
            c in self.results or c in self.rejected or self.node.fjt_goal_status(c, uid) in ended
            for c, uid in self.goal_ids.items()
        )

    def cancel(self) -> None:
        """Forward a cancel to every controller's goal, also to those whose goal response
        has not come yet (canceled when it comes: a cancel right after the goal was sent)."""
        self.cancel_requested = True
        for gh in self.handles.values():
            gh.cancel_goal_async()


class MotionMonitor:
    """Watches joint_states during a reorient goal (stamps: the robot's time).

    ``first_move_ns``: the first sample after the goal started with a joint faster than
    ``rest_velocity``; ``last_move_ns``: the latest such sample; ``last_ns``: the latest sample.
    The motion has ended (``end_ns``) once it started, the nominal duration has passed since,
    and the joints are at rest: ``max(first_move + T, last_move)``."""

    def __init__(self, t_start_ns: int, rest_velocity: float) -> None:
        self.t_start_ns = int(t_start_ns)
        self.rest = float(rest_velocity)
        self.first_move_ns: int | None = None
        self.last_move_ns: int | None = None
        self.last_ns = 0
        self.last_arrival = time.monotonic()  # monotonic s of the latest sample (or the start)
        self._prev: tuple[int, list[float]] | None = None

    def update(self, ns: int, positions: Sequence[float], velocities: Sequence[float]) -> None:
        """A joint_states sample stamped ``ns``: speed from the velocities, else from the
        positions' difference to the previous sample."""
        self.last_arrival = time.monotonic()
        if ns < self.t_start_ns:
            return
        if len(velocities) == len(positions) and len(velocities):
            speed = max(abs(v) for v in velocities)
        elif self._prev is not None and ns > self._prev[0]:
            dt = (ns - self._prev[0]) * 1e-9
            speed = max(abs(a - b) for a, b in zip(positions, self._prev[1])) / dt
        else:
            speed = 0.0
        self._prev = (ns, list(positions))
        if not math.isfinite(speed):
            return
        self.last_ns = max(self.last_ns, ns)
        if speed > self.rest:
            if self.first_move_ns is None:
                self.first_move_ns = ns
            self.last_move_ns = ns

    def end_ns(self, duration_ns: int) -> int | None:
        """The stamp the motion ended at (None before it started)."""
        if self.first_move_ns is None or self.last_move_ns is None:  # both set at once
            return None
        return max(self.first_move_ns + duration_ns, self.last_move_ns)

"""The whole mission, as a user runs it: ``gauge-ros demo`` / ``make demo``.

1. start the MuJoCo sim of a bundled robot with the shape estimator, gauge node, planner and
   logger, composed in one process (``gauge-ros launch sim``), on a private ROS domain;
2. call ``plan_attitude`` through ROS as a client process would;
3. execute through the ``reorient`` action, printing its feedback live;
4. report target, achieved (simulator truth) and predicted (gauge node) rotations;
5. stop the nodes (SIGINT), let the logger close the bag, and replay the bag offline;
6. draw pictures.
Exit status 0 only when every step worked and the achieved error is within ``tolerance_deg``.
"""

from __future__ import annotations

import math
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.qos import qos_profile_sensor_data

from gauge_ros.errors import GaugeRosError
from gauge_ros.gauge import so3
from gauge_ros.io import open_bag
from gauge_ros.mission import figures
from gauge_ros.mission.targets import DEFAULT_TARGET, TARGETS
from gauge_ros.nodes.convert import quat_msg_to_wxyz, wxyz_to_quat_msg
from gauge_ros.nodes.observer import Observer
from gauge_ros.replay import joint_samples, load_model, replay
from gauge_ros.rosenv import isolated_env
from gauge_ros_interfaces.action import Reorient
from gauge_ros_interfaces.srv import PlanAttitude

__all__ = ['DEFAULT_TARGET', 'TARGETS', 'MissionError', 'MissionResult', 'run_mission']


class MissionError(GaugeRosError):
    """A step of the mission failed (the message says which and why)."""


def describe(R) -> str:
    v = so3.log(R)
    ang = float(np.linalg.norm(v))
    ax = v / ang if ang > 1e-12 else np.array([0.0, 0.0, 1.0])
    return f'{math.degrees(ang):7.3f} deg about [{ax[0]:+.3f} {ax[1]:+.3f} {ax[2]:+.3f}]'


@dataclass
class MissionResult:
    """What one run measured: the target and the achieved (simulator truth), predicted (gauge node),
    planned and offline (replay) rotations, the errors in degrees, and whether every step worked
    (``ok``)."""

    robot: str
    target: np.ndarray
    achieved: np.ndarray | None = None
    predicted: np.ndarray | None = None
    planned: np.ndarray | None = None
    offline: np.ndarray | None = None
    errors: dict = field(default_factory=dict)
    bag: str = ''
    pictures: list = field(default_factory=list)
    ok: bool = False


class _Launch:
    """``gauge-ros launch sim`` as a child process; its output goes to a log file."""

    def __init__(self, robot, bag, log_path, say, extra=()):
        cmd = [
            sys.executable,
            '-m',
            'gauge_ros.cli',
            'launch',
            'sim',
            '--robot',
            robot,
            '--set',
            f'logger.bag_path={bag}',
            *extra,
        ]
        self.log_path = Path(log_path)
        self.log = open(self.log_path, 'w')
        self.say = say
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1
        )
        self.lines = []
        self.thread = threading.Thread(target=self._pump, daemon=True)
        self.thread.start()

    def _pump(self):
        for line in self.proc.stdout:
            self.log.write(line)
            self.log.flush()
            self.lines.append(line.rstrip())
            if (
                line.startswith(('composed', 'gauge_ros'))
                or 'recording to' in line
                or 'bag closed' in line
                or 'ERROR' in line
            ):
                self.say('    [launch] ' + line.rstrip())

    def alive(self):
        return self.proc.poll() is None

    def stop(self, timeout=30.0) -> int:
        if self.alive():
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.terminate()
                self.proc.wait(10)
        self.thread.join(5.0)
        self.log.close()
        return self.proc.returncode


def _wait(pred, timeout, what):
    """Poll ``pred`` until true; :class:`MissionError` after ``timeout`` s."""
    if not Observer.wait(pred, timeout, poll=0.05):
        raise MissionError(f'timed out after {timeout:.0f} s waiting for {what}')


def _angle_deg(R1, R2) -> float:
    """Geodesic distance between two rotations, degrees."""
    return math.degrees(float(so3.angle_between(R1, R2)))


def _quat_msg(R):
    return wxyz_to_quat_msg(so3.quat_from_matrix(R))


def _trajectory_array(traj):
    return np.array([list(p.positions) for p in traj.points], dtype=float)


def _launch_args(real_time_factor, processes, sets, foxglove=None) -> list[str]:
    extra = ['--real-time-factor', str(real_time_factor)] if real_time_factor else []
    if foxglove:
        extra += ['--foxglove', foxglove]
    if processes:
        extra.append('--processes')
    for item in sets:
        extra += ['--set', item]
    return extra


class _Mission:
    """One run of the mission; each step of the module docstring is one method."""

    def __init__(self, robot, rotation_rpy, duration, out_dir, tolerance_deg, say):
        rpy, T = TARGETS.get(robot, DEFAULT_TARGET)
        self.robot = robot
        self.rpy = tuple(rotation_rpy) if rotation_rpy is not None else rpy
        self.T = float(duration) if duration is not None else T
        self.R_target = so3.from_rpy(*np.radians(self.rpy))
        self.tolerance_deg = tolerance_deg
        self.say = say
        self.out = Path(out_dir) / Path(robot).stem
        self.out.mkdir(parents=True, exist_ok=True)
        self.bag = self.out / 'bag'
        if self.bag.exists():
            shutil.rmtree(self.bag)
        self.res = MissionResult(robot=robot, target=self.R_target, bag=str(self.bag))
        self.launch = None
        self.context = None
        self.observer = None
        self.truth0 = None  # (stamp ns, R) of sim/ground_truth when the motion starts
        self.t_start_ns = self.t_end_ns = None  # truth stamps around the motion
        self.planned_path = None
        self.planned_names = []
        self.replayed = None

    # 1. start ----------------------------------------------------------------------------------
    def start(self, env, launch_args, processes) -> None:
        say = self.say
        say(
            f'gauge_ros demo: robot {self.robot}; target roll/pitch/yaw {self.rpy} deg '
            f'in {self.T:g} s'
        )
        say(
            '  ROS: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, '
            f'ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]}, ROS_LOG_DIR={env["ROS_LOG_DIR"]}'
        )
        say(
            '[1/6] start: MuJoCo sim + shape_estimator + gauge + planner + logger '
            f'({"one process each" if processes else "composed"})'
        )
        self.launch = _Launch(self.robot, self.bag, self.out / 'launch.log', say, launch_args)

    def connect(self) -> None:
        """The mission's own node (the observer) in its own context; wait for the planner
        and for joint_states, sim/ground_truth and gauge/attitude."""
        self.context = Context()
        rclpy.init(context=self.context)
        # a sensor-data (best effort) subscription also takes reliable publishers
        self.observer = Observer(
            self.context,
            name='gauge_ros_demo',
            qos=qos_profile_sensor_data,
            count_joint_states=True,
            commands=False,
            diagnostics=False,
            planner_clients=True,
        )
        _wait(self._planner_up, 90, 'plan_attitude')
        if not self.launch.alive():
            raise MissionError(
                f'the launcher exited ({self.launch.proc.returncode}); see {self.launch.log_path}'
            )
        _wait(self._streams_up, 60, 'joint_states, sim/ground_truth and gauge/attitude')
        topics = sorted(
            n
            for n, _t in self.observer.node.get_topic_names_and_types()
            if not n.startswith(('/rosout', '/parameter_events'))
        )
        self.say('    topics: ' + ' '.join(topics))
        self.say(f'    bag: {self.bag}')

    def _planner_up(self) -> bool:
        return not self.launch.alive() or self.observer.plan.service_is_ready()

    def _streams_up(self) -> bool:
        return all(self.observer.snapshot()) and self.observer.n_js > 10

    # 2. plan -----------------------------------------------------------------------------------
    def plan(self) -> None:
        say = self.say
        say('[2/6] call plan_attitude (service, as a client process would)')
        req = PlanAttitude.Request(
            target_rotation=_quat_msg(self.R_target),
            duration=self.T,
            return_to_start=True,
            execute=False,
        )
        plan = self.observer.wait_future(self.observer.plan.call_async(req), 120)
        if plan is None:
            raise MissionError('plan_attitude did not answer within 120 s')
        if not plan.success:
            raise MissionError(f'plan_attitude failed: {plan.message}')
        self.res.planned = so3.matrix_from_quat(quat_msg_to_wxyz(plan.predicted_rotation))
        for line in plan.message.splitlines():
            say('    ' + line)
        say(
            f'    predicted rotation {describe(self.res.planned)}; predicted error '
            f'{math.degrees(plan.predicted_error):.2e} deg; '
            f'planning time {plan.planning_time:.3f} s; '
            f'{len(plan.trajectory.points)} points over {len(plan.trajectory.joint_names)} joints'
        )
        self.planned_path = _trajectory_array(plan.trajectory)
        self.planned_names = list(plan.trajectory.joint_names)

    # 3. execute --------------------------------------------------------------------------------
    def execute(self) -> None:
        obs = self.observer
        self.say('[3/6] execute through the reorient action')
        if not obs.reorient.wait_for_server(timeout_sec=30):
            raise MissionError('the reorient action server is not there')
        self.truth0, est0 = obs.snapshot()
        self.t_start_ns = self.truth0[0]
        goal = Reorient.Goal(
            target_rotation=_quat_msg(self.R_target), duration=self.T, return_to_start=True
        )
        gfut = obs.reorient.send_goal_async(goal, feedback_callback=self._on_feedback)
        handle = obs.wait_future(gfut, 120)
        if handle is None or not handle.accepted:
            raise MissionError('the reorient goal was rejected')
        result = obs.wait_future(handle.get_result_async(), self.T * 10 + 120)
        if sys.stdout.isatty():
            sys.stdout.write('\n')
        if result is None:
            raise MissionError('the reorient action did not finish in time')
        r = result.result
        time.sleep(0.5)  # let the last truth / estimate samples arrive
        truth1, est1 = obs.snapshot()
        self.t_end_ns = truth1[0]
        self.res.achieved = self.truth0[1].T @ truth1[1]
        self.res.predicted = est0[1].T @ est1[1]
        self.say(
            f'    reorient: success={r.success} "{r.message}"; final error (gauge node) '
            f'{math.degrees(r.final_error):.3f} deg'
        )

    def _on_feedback(self, fb) -> None:
        """Reorient feedback, printed live: predicted (planner) and true rotation so far."""
        f = fb.feedback
        truth, _ = self.observer.snapshot()
        R_true = self.truth0[1].T @ truth[1]
        R_pred = so3.matrix_from_quat(quat_msg_to_wxyz(f.rotation_so_far))
        eye = np.eye(3)
        line = (
            f'\r    progress {100 * f.progress:5.1f} %  '
            f'predicted {_angle_deg(eye, R_pred):7.2f} deg'
            f'  true {_angle_deg(eye, R_true):7.2f} deg'
            f'  error to target {math.degrees(f.error):7.2f} deg'
        )
        if sys.stdout.isatty():
            sys.stdout.write(line)
            sys.stdout.flush()
        elif int(f.progress * 100) % 20 == 0:
            self.say(line.strip())

    # 4. result ---------------------------------------------------------------------------------
    def report(self) -> None:
        res, R_target, say = self.res, self.R_target, self.say
        say('[4/6] result')
        res.errors = {
            'achieved_vs_target_deg': _angle_deg(res.achieved, R_target),
            'predicted_vs_target_deg': _angle_deg(res.predicted, R_target),
            'predicted_vs_achieved_deg': _angle_deg(res.predicted, res.achieved),
            'planned_vs_target_deg': _angle_deg(res.planned, R_target),
        }
        say(f'    target    {describe(R_target)}')
        say(f'    achieved  {describe(res.achieved)}   (simulator truth)')
        say(f'    predicted {describe(res.predicted)}   (gauge node, from joint states only)')
        say(
            f'    error achieved-target {res.errors["achieved_vs_target_deg"]:.2e} deg, '
            f'predicted-target {res.errors["predicted_vs_target_deg"]:.2e} deg, '
            f'predicted-achieved {res.errors["predicted_vs_achieved_deg"]:.2e} deg'
        )

    # 5. stop, replay ---------------------------------------------------------------------------
    def stop(self) -> None:
        """Close the observer and its context, then SIGINT the launcher (the bag closes)."""
        if self.observer is not None:
            self.observer.close()
        if self.context is not None and self.context.ok():
            rclpy.shutdown(context=self.context)
        self.say('[5/6] stop all nodes (SIGINT), close the bag, replay it offline')
        rc = self.launch.stop()
        if rc not in (0, -signal.SIGINT, 130):
            self.say(f'    launcher exit status {rc} (see {self.launch.log_path})')

    def replay(self) -> None:
        """Replay the bag offline; compare its rotation over the motion with the live one."""
        bag, res = self.bag, self.res
        if not (bag / 'metadata.yaml').is_file():
            raise MissionError(f'the bag {bag} was not closed (no metadata.yaml)')
        rep = replay(bag, progress=False)
        k0 = min(int(np.searchsorted(rep.stamp_ns, self.t_start_ns)), rep.n_samples - 1)
        k1 = min(int(np.searchsorted(rep.stamp_ns, self.t_end_ns)), rep.n_samples - 1)
        res.offline = rep.R[k0].T @ rep.R[k1]
        res.errors['offline_vs_live_deg'] = _angle_deg(res.offline, res.predicted)
        self.say(
            f'    replay: {rep.n_samples} joint-state samples; '
            f'offline rotation {describe(res.offline)}; '
            f'offline vs live prediction {res.errors["offline_vs_live_deg"]:.2e} deg'
        )
        self.replayed = rep

    # 6. pictures -------------------------------------------------------------------------------
    def draw(self) -> None:
        self.say('[6/6] pictures')
        self.res.pictures = _pictures(
            self.out,
            self.robot,
            self.replayed,
            self.bag,
            self.R_target,
            self.rpy,
            self.planned_path,
            self.planned_names,
            (self.t_start_ns, self.t_end_ns),
        )
        for p in self.res.pictures:
            self.say(f'    {p}')

    def hints(self) -> None:
        bag, out = self.bag, self.out
        mcaps = sorted(bag.glob('*.mcap'))
        self.say(
            f'    open the log in Foxglove: File > Open local file > {mcaps[0] if mcaps else bag} '
            '(topics /gauge/attitude, /sim/ground_truth, /gauge/omega, /joint_states)'
        )
        self.say(
            f'    or: gauge-ros replay {bag} --csv {out / "replay.csv"} --plot {out / "replay.png"}'
        )

    def verdict(self) -> MissionResult:
        res = self.res
        res.ok = res.errors['achieved_vs_target_deg'] <= self.tolerance_deg
        self.say(
            f'gauge_ros demo {"PASS" if res.ok else "FAIL"}: achieved error '
            f'{res.errors["achieved_vs_target_deg"]:.2e} deg (tolerance {self.tolerance_deg} deg)'
        )
        return res


def run_mission(
    robot='falling_cat',
    rotation_rpy=None,
    duration=None,
    out_dir='demo_output',
    tolerance_deg=0.5,
    say=print,
    pictures=True,
    real_time_factor=None,
    processes=False,
    sets=(),
    foxglove=None,
) -> MissionResult:
    """Run the mission (see module docstring); raises :class:`MissionError` on a failed step.
    ``foxglove``: ``HOST:PORT`` of a Foxglove live server the launcher runs meanwhile."""
    mission = _Mission(robot, rotation_rpy, duration, out_dir, tolerance_deg, say)
    with isolated_env(prefix='gauge_ros_demo_') as env:
        mission.start(env, _launch_args(real_time_factor, processes, sets, foxglove), processes)
        try:
            mission.connect()
            mission.plan()
            mission.execute()
            mission.report()
        finally:
            mission.stop()
        mission.replay()
        if pictures:
            mission.draw()
        mission.hints()
    return mission.verdict()


def _pictures(out, robot, rep, bag, R_target, rpy, planned_path, planned_names, window_ns):
    t = rep.t - rep.t[0]
    # stamps here are numpy int ns arrays from the bag (not messages): plain arithmetic
    w = ((window_ns[0] - rep.stamp_ns[0]) * 1e-9, (window_ns[1] - rep.stamp_ns[0]) * 1e-9)
    paths = []
    p = out / 'attitude.png'
    figures.attitude_figure(p, t, rep.quaternion, rep.gt_quaternion, target_rpy=rpy, window=w)
    paths.append(p)
    p = out / 'omega.png'
    figures.omega_figure(p, t, rep.Omega, window=w)
    paths.append(p)
    with open_bag(bag) as reader:
        model, _src = load_model(reader, None, rep.reference_frame)
        s = joint_samples(reader, rep.joint_states_topic, model)
    k0 = int(np.searchsorted(s.stamp_ns, window_ns[0]))
    k1 = int(np.searchsorted(s.stamp_ns, window_ns[1]))
    q_path = s.q[k0 : k1 + 1] if k1 > k0 + 1 else s.q
    planned = None
    if planned_names == list(model.joint_names):
        planned = planned_path
    elif planned_names:
        planned = np.repeat(q_path[:1], len(planned_path), axis=0)
        for j, name in enumerate(planned_names):
            planned[:, model.joint_names.index(name)] = planned_path[:, j]
    axis = so3.log(R_target)
    p = out / 'loop.png'
    figures.loop_figure(p, model, q_path, axis, planned=planned)
    paths.append(p)
    # silhouettes: before, during (3), after, with the true base attitude
    if rep.gt_quaternion is not None:
        idx = np.linspace(k0, min(k1, len(s.q) - 1), 5).astype(int)
        R_gt = [so3.matrix_from_quat(rep.gt_quaternion[min(i, rep.n_samples - 1)]) for i in idx]
        labels = (
            ['before']
            + [f't = {(s.stamp_ns[i] - s.stamp_ns[k0]) * 1e-9:.1f} s' for i in idx[1:-1]]
            + ['after']
        )
        p = out / 'silhouettes.png'
        # look along the target axis expressed in the inertial frame at the start
        figures.silhouette_figure(
            p, model, [(s.q[i], R) for i, R in zip(idx, R_gt)], R_gt[0] @ axis, labels
        )
        paths.append(p)
    return [str(x) for x in paths]

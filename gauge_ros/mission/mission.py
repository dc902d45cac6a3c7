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
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gauge_ros.errors import GaugeRosError
from gauge_ros.gauge import so3

#: default reorientation per bundled robot: (roll, pitch, yaw) in degrees, duration in s
TARGETS = {
    'falling_cat': ((90.0, 0.0, 0.0), 6.0),
    'satellite_arm': ((0.0, 0.0, 20.0), 8.0),
    'drone_arm': ((15.0, 0.0, 0.0), 8.0),
    'planar_three_link': ((0.0, 0.0, 30.0), 6.0),
}
DEFAULT_TARGET = ((0.0, 0.0, 20.0), 6.0)


class MissionError(GaugeRosError):
    """A step of the mission failed (the message says which and why)."""


def rpy_to_matrix(rpy_deg) -> np.ndarray:
    """ROS fixed-axis convention R = Rz(yaw) Ry(pitch) Rx(roll), angles in degrees."""
    r, p, y = np.radians(rpy_deg)
    return so3.exp([0, 0, y]) @ so3.exp([0, p, 0]) @ so3.exp([r, 0, 0])


def describe(R) -> str:
    v = so3.log(R)
    ang = float(np.linalg.norm(v))
    ax = v / ang if ang > 1e-12 else np.array([0.0, 0.0, 1.0])
    return f'{math.degrees(ang):7.3f} deg about [{ax[0]:+.3f} {ax[1]:+.3f} {ax[2]:+.3f}]'


@dataclass
class MissionResult:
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


class _Client:
    """The mission's own ROS node: a client of the planner, a listener of truth and estimate."""

    def __init__(self, context, namespace=''):
        import rclpy
        from geometry_msgs.msg import QuaternionStamped
        from nav_msgs.msg import Odometry
        from rclpy.action import ActionClient
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import JointState

        from gauge_ros.nodes.common import BackgroundSpin
        from gauge_ros_interfaces.action import Reorient
        from gauge_ros_interfaces.srv import PlanAttitude

        self.node = rclpy.create_node(
            'gauge_ros_demo', context=context, namespace=namespace or None
        )
        self.lock = threading.Lock()
        self.truth = None  # latest (stamp_ns, R) of sim/ground_truth
        self.estimate = None  # latest (stamp_ns, R) of gauge/attitude
        self.joint_states = 0
        qos = qos_profile_sensor_data
        self.node.create_subscription(Odometry, 'sim/ground_truth', self._on_truth, qos)
        self.node.create_subscription(QuaternionStamped, 'gauge/attitude', self._on_est, qos)
        self.node.create_subscription(JointState, 'joint_states', self._on_js, qos)
        # also take reliable publishers (a sensor-data subscription matches both)
        self.plan = self.node.create_client(PlanAttitude, 'plan_attitude')
        self.reorient = ActionClient(self.node, Reorient, 'reorient')
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.spinner = BackgroundSpin(self.executor)

    @staticmethod
    def _stamp(h):
        return int(h.stamp.sec) * 1_000_000_000 + int(h.stamp.nanosec)

    def _on_truth(self, m):
        q = m.pose.pose.orientation
        with self.lock:
            self.truth = (self._stamp(m.header), so3.matrix_from_quat([q.w, q.x, q.y, q.z]))

    def _on_est(self, m):
        q = m.quaternion
        with self.lock:
            self.estimate = (self._stamp(m.header), so3.matrix_from_quat([q.w, q.x, q.y, q.z]))

    def _on_js(self, _m):
        with self.lock:
            self.joint_states += 1

    def snapshot(self):
        with self.lock:
            return self.truth, self.estimate

    def wait_future(self, fut, timeout):
        deadline = time.monotonic() + timeout
        while not fut.done():
            if time.monotonic() > deadline:
                return None
            time.sleep(0.01)
        return fut.result()

    def close(self):
        self.spinner.stop(2.0)
        try:
            self.executor.remove_node(self.node)
            self.reorient.destroy()
            self.node.destroy_node()
        except Exception:
            pass


def _wait(pred, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.05)
    raise MissionError(f'timed out after {timeout:.0f} s waiting for {what}')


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


def _quat_msg(R):
    from geometry_msgs.msg import Quaternion

    w, x, y, z = so3.quat_from_matrix(R)
    return Quaternion(w=float(w), x=float(x), y=float(y), z=float(z))


def _trajectory_array(traj):
    return np.array([list(p.positions) for p in traj.points], dtype=float)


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
) -> MissionResult:
    """Run the mission (see module docstring); raises :class:`MissionError` on a failed step."""
    from gauge_ros.rosenv import isolated_env

    rpy, T = TARGETS.get(robot, DEFAULT_TARGET)
    rpy = tuple(rotation_rpy) if rotation_rpy is not None else rpy
    T = float(duration) if duration is not None else T
    R_target = rpy_to_matrix(rpy)
    out = Path(out_dir) / Path(robot).stem
    out.mkdir(parents=True, exist_ok=True)
    bag = out / 'bag'
    if bag.exists():
        import shutil

        shutil.rmtree(bag)
    res = MissionResult(robot=robot, target=R_target, bag=str(bag))

    with isolated_env(prefix='gauge_ros_demo_') as env:
        say(f'gauge_ros demo: robot {robot}; target roll/pitch/yaw {rpy} deg in {T:g} s')
        say(
            f'  ROS: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]}, '
            f'ROS_LOG_DIR={env["ROS_LOG_DIR"]}'
        )
        say(
            '[1/6] start: MuJoCo sim + shape_estimator + gauge + planner + logger '
            f'({"one process each" if processes else "composed"})'
        )
        extra = ['--real-time-factor', str(real_time_factor)] if real_time_factor else []
        if processes:
            extra.append('--processes')
        for item in sets:
            extra += ['--set', item]
        launch = _Launch(robot, bag, out / 'launch.log', say, extra)
        import rclpy
        from rclpy.context import Context

        ctx = Context()
        rclpy.init(context=ctx)
        client = None
        t_start_truth = None
        try:
            client = _Client(ctx)
            _wait(lambda: not launch.alive() or client.plan.service_is_ready(), 90, 'plan_attitude')
            if not launch.alive():
                raise MissionError(
                    f'the launcher exited ({launch.proc.returncode}); see {launch.log_path}'
                )
            _wait(
                lambda: all(client.snapshot()) and client.joint_states > 10,
                60,
                'joint_states, sim/ground_truth and gauge/attitude',
            )
            topics = sorted(
                n
                for n, _t in client.node.get_topic_names_and_types()
                if not n.startswith(('/rosout', '/parameter_events'))
            )
            say('    topics: ' + ' '.join(topics))
            say(f'    bag: {bag}')

            say('[2/6] call plan_attitude (service, as a client process would)')
            from gauge_ros_interfaces.action import Reorient
            from gauge_ros_interfaces.srv import PlanAttitude

            req = PlanAttitude.Request(
                target_rotation=_quat_msg(R_target), duration=T, return_to_start=True, execute=False
            )
            fut = client.plan.call_async(req)
            plan = client.wait_future(fut, 120)
            if plan is None:
                raise MissionError('plan_attitude did not answer within 120 s')
            if not plan.success:
                raise MissionError(f'plan_attitude failed: {plan.message}')
            pq = plan.predicted_rotation
            res.planned = so3.matrix_from_quat([pq.w, pq.x, pq.y, pq.z])
            for line in plan.message.splitlines():
                say('    ' + line)
            say(
                f'    predicted rotation {describe(res.planned)}; predicted error '
                f'{math.degrees(plan.predicted_error):.2e} deg; planning time {plan.planning_time:.3f} s; '
                f'{len(plan.trajectory.points)} points over {len(plan.trajectory.joint_names)} joints'
            )
            planned_path = _trajectory_array(plan.trajectory)
            planned_names = list(plan.trajectory.joint_names)

            say('[3/6] execute through the reorient action')
            if not client.reorient.wait_for_server(timeout_sec=30):
                raise MissionError('the reorient action server is not there')
            truth0, est0 = client.snapshot()
            t_start_truth = truth0[0]
            goal = Reorient.Goal(
                target_rotation=_quat_msg(R_target), duration=T, return_to_start=True
            )

            def feedback(fb):
                f = fb.feedback
                truth, _ = client.snapshot()
                R_true = truth0[1].T @ truth[1]
                q = f.rotation_so_far
                R_pred = so3.matrix_from_quat([q.w, q.x, q.y, q.z])
                line = (
                    f'\r    progress {100 * f.progress:5.1f} %  predicted {math.degrees(np.linalg.norm(so3.log(R_pred))):7.2f} deg'
                    f'  true {math.degrees(np.linalg.norm(so3.log(R_true))):7.2f} deg'
                    f'  error to target {math.degrees(f.error):7.2f} deg'
                )
                if sys.stdout.isatty():
                    sys.stdout.write(line)
                    sys.stdout.flush()
                elif int(f.progress * 100) % 20 == 0:
                    say(line.strip())

            gfut = client.reorient.send_goal_async(goal, feedback_callback=feedback)
            handle = client.wait_future(gfut, 120)
            if handle is None or not handle.accepted:
                raise MissionError('the reorient goal was rejected')
            rfut = handle.get_result_async()
            result = client.wait_future(rfut, T * 10 + 120)
            if sys.stdout.isatty():
                sys.stdout.write('\n')
            if result is None:
                raise MissionError('the reorient action did not finish in time')
            r = result.result
            time.sleep(0.5)  # let the last truth / estimate samples arrive
            truth1, est1 = client.snapshot()
            res.achieved = truth0[1].T @ truth1[1]
            res.predicted = est0[1].T @ est1[1]
            say(
                f'    reorient: success={r.success} "{r.message}"; final error (gauge node) '
                f'{math.degrees(r.final_error):.3f} deg'
            )

            say('[4/6] result')
            err = lambda A, B: math.degrees(so3.angle_between(A, B))  # noqa: E731
            res.errors = {
                'achieved_vs_target_deg': err(res.achieved, R_target),
                'predicted_vs_target_deg': err(res.predicted, R_target),
                'predicted_vs_achieved_deg': err(res.predicted, res.achieved),
                'planned_vs_target_deg': err(res.planned, R_target),
            }
            say(f'    target    {describe(R_target)}')
            say(f'    achieved  {describe(res.achieved)}   (simulator truth)')
            say(f'    predicted {describe(res.predicted)}   (gauge node, from joint states only)')
            say(
                f'    error achieved-target {res.errors["achieved_vs_target_deg"]:.2e} deg, '
                f'predicted-target {res.errors["predicted_vs_target_deg"]:.2e} deg, '
                f'predicted-achieved {res.errors["predicted_vs_achieved_deg"]:.2e} deg'
            )
            t_end_truth = truth1[0]
        finally:
            if client is not None:
                client.close()
            if ctx.ok():
                rclpy.shutdown(context=ctx)
            say('[5/6] stop all nodes (SIGINT), close the bag, replay it offline')
            rc = launch.stop()
            if rc not in (0, -signal.SIGINT, 130):
                say(f'    launcher exit status {rc} (see {launch.log_path})')

        if not (bag / 'metadata.yaml').is_file():
            raise MissionError(f'the bag {bag} was not closed (no metadata.yaml)')
        from gauge_ros.replay import replay

        rep = replay(bag, progress=False)
        k0 = min(int(np.searchsorted(rep.stamp_ns, t_start_truth)), rep.n_samples - 1)
        k1 = min(int(np.searchsorted(rep.stamp_ns, t_end_truth)), rep.n_samples - 1)
        res.offline = rep.R[k0].T @ rep.R[k1]
        res.errors['offline_vs_live_deg'] = math.degrees(
            so3.angle_between(res.offline, res.predicted)
        )
        say(
            f'    replay: {rep.n_samples} joint-state samples; offline rotation {describe(res.offline)}; '
            f'offline vs live prediction {res.errors["offline_vs_live_deg"]:.2e} deg'
        )

        if pictures:
            say('[6/6] pictures')
            res.pictures = _pictures(
                out,
                robot,
                rep,
                bag,
                R_target,
                rpy,
                planned_path,
                planned_names,
                (t_start_truth, t_end_truth),
            )
            for p in res.pictures:
                say(f'    {p}')
        mcaps = sorted(bag.glob('*.mcap'))
        say(
            f'    open the log in Foxglove: File > Open local file > {mcaps[0] if mcaps else bag} '
            '(topics /gauge/attitude, /sim/ground_truth, /gauge/omega, /joint_states)'
        )
        say(
            f'    or: gauge-ros replay {bag} --csv {out / "replay.csv"} --plot {out / "replay.png"}'
        )

    res.ok = res.errors['achieved_vs_target_deg'] <= tolerance_deg
    verdict = 'PASS' if res.ok else 'FAIL'
    say(
        f'gauge_ros demo {verdict}: achieved error {res.errors["achieved_vs_target_deg"]:.2e} deg '
        f'(tolerance {tolerance_deg} deg)'
    )
    return res


def _pictures(out, robot, rep, bag, R_target, rpy, planned_path, planned_names, window_ns):
    from gauge_ros.io import BagReader
    from gauge_ros.mission import figures
    from gauge_ros.replay import joint_samples

    t = rep.t - rep.t[0]
    w = ((window_ns[0] - rep.stamp_ns[0]) * 1e-9, (window_ns[1] - rep.stamp_ns[0]) * 1e-9)
    paths = []
    p = out / 'attitude.png'
    figures.attitude_figure(p, t, rep.quaternion, rep.gt_quaternion, target_rpy=rpy, window=w)
    paths.append(p)
    p = out / 'omega.png'
    figures.omega_figure(p, t, rep.Omega, window=w)
    paths.append(p)
    with BagReader(bag) as reader:
        from gauge_ros.replay import load_model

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

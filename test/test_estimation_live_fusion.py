"""IMU fusion in the live gauge node against the MuJoCo sim node's truth, with a bad gyro.

The sim node publishes an ideal gyro (``imu``); a relay node here adds white noise and a
constant bias and republishes it as ``imu_noisy``.  Two gauge nodes read it: ``imu_mode:
fuse`` (GyroFusion: attitude, L and bias from every gyro sample with the gauge prediction of
paper eq. (31) between them) and ``imu_mode: latch`` (L from the first gyro sample, eq. (31),
then held).  The base tumbles (L != 0) while the spine runs a joint loop; both estimates are
compared with ``sim/ground_truth`` over the same stamps.  The latch carries the first
sample's noise and the bias into L for good; the filter learns the bias and averages the noise.
"""

import math

import numpy as np
import pytest
from geometry_msgs.msg import QuaternionStamped
from helpers.ros import attitude_error_deg
from helpers.trajectories import loop_trajectory
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu

from gauge_ros.gauge import so3
from gauge_ros.io.qos import sensor_qos
from gauge_ros.nodes.convert import quat_msg_to_wxyz, stamp_to_ns
from gauge_ros.nodes.gauge_node import GaugeNode
from gauge_ros.nodes.lifecycle import BackgroundSpin
from gauge_ros.nodes.observer import Observer
from gauge_ros.nodes.sim_node import SimNode
from gauge_ros_interfaces.msg import GaugeState

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RATE = 250.0  # Hz, joint_states and imu
NOISE = 0.002  # rad/s per gyro sample
BIAS = np.array([0.003, -0.003, 0.003])  # rad/s, IMU (root link) axes
WINDOW_S = 10.0


class NoisyGyro:
    """Relay ``imu`` -> ``imu_noisy`` with white noise and a constant bias on the gyro."""

    def __init__(self, node, seed=7):
        self.rng = np.random.default_rng(seed)
        self.pub = node.create_publisher(Imu, 'imu_noisy', sensor_qos())
        node.create_subscription(Imu, 'imu', self._relay, sensor_qos())

    def _relay(self, m) -> None:
        w = m.angular_velocity
        n = BIAS + NOISE * self.rng.standard_normal(3)
        w.x, w.y, w.z = w.x + n[0], w.y + n[1], w.z + n[2]
        self.pub.publish(m)


def test_fused_gyro_beats_the_latch_by_the_sim_truth(ros_context):
    sim = SimNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('robot', value='falling_cat'),
            Parameter('publish_rate', value=RATE),
            Parameter('base_angular_velocity', value=[0.3, -0.2, 0.15]),
            Parameter('real_time_factor', value=1.0),
            Parameter('publish_tf', value=False),
        ],
    )
    common = [
        Parameter('urdf_path', value='falling_cat'),
        Parameter('publish_tf', value=False),
        Parameter('gyro_noise_density', value=NOISE / math.sqrt(RATE)),
        Parameter('imu_rate', value=RATE),
    ]
    gauges = {
        mode: GaugeNode(
            context=ros_context,
            node_name=f'gauge_{mode}',
            parameter_overrides=common + [Parameter('imu_mode', value=mode)],
            cli_args=[
                '--ros-args',
                '-r',
                'imu:=imu_noisy',
                '-r',
                f'gauge/attitude:={mode}/attitude',
                '-r',
                f'gauge/odometry:={mode}/odometry',
                '-r',
                f'gauge_state:={mode}/gauge_state',
                '-r',
                f'gauge/omega:={mode}/omega',
            ],
        )
        for mode in ('fuse', 'latch')
    }
    probe = Observer(ros_context)
    relay = NoisyGyro(probe.node)
    est = {mode: {} for mode in gauges}
    odom, states = [], []

    def record(mode):
        def cb(m):
            est[mode][stamp_to_ns(m.header.stamp)] = quat_msg_to_wxyz(m.quaternion)

        return cb

    for mode in gauges:
        probe.node.create_subscription(
            QuaternionStamped, f'{mode}/attitude', record(mode), sensor_qos()
        )
    probe.node.create_subscription(Odometry, 'fuse/odometry', odom.append, sensor_qos())
    probe.node.create_subscription(GaugeState, 'fuse/gauge_state', states.append, sensor_qos())
    ex = SingleThreadedExecutor(context=ros_context)
    for n in (sim, *gauges.values()):
        ex.add_node(n)
    spin = BackgroundSpin(ex)
    try:
        assert probe.wait(lambda: relay.pub.get_subscription_count() == 2, timeout=20)
        assert probe.wait(
            lambda: (
                gauges['fuse'].fusion is not None
                and gauges['fuse'].fusion.initialized
                and gauges['latch'].imu_latched
            ),
            timeout=30,
        ), {m: probe.diag(f'gauge_{m}') for m in gauges}
        assert probe.wait(lambda: probe.pub_traj.get_subscription_count() > 0, timeout=20)
        assert probe.wait(lambda: all(est.values()))
        t0 = max(max(e) for e in est.values())
        probe.pub_traj.publish(
            loop_trajectory(['spine_pitch', 'spine_yaw'], 'spine_pitch', 'spine_yaw', 0.5, 8.0)
        )
        t1 = t0 + int(WINDOW_S * 1e9)
        assert probe.wait(
            lambda: probe.latest_stamp('truth') > t1 and all(max(e) > t1 for e in est.values()),
            timeout=120,
        )
        err = {}
        for mode, e in est.items():
            worst, matched, net = attitude_error_deg(e, probe.truth, t0, t1)
            err[mode] = worst
            print(f'{mode}: max attitude error {worst:.4f} deg over {matched} samples')
            assert matched > 0.5 * WINDOW_S * RATE
        assert net > 30.0  # the base turned: the comparison means something
        fu = gauges['fuse'].fusion
        print(
            f'fused bias {fu.bias} (true {BIAS}), L {fu.angular_momentum}, '
            f'rejected {fu.rejected}, late {fu.late}, skipped {gauges["fuse"]._imu_skipped}'
        )
        assert err['fuse'] < 0.5 * err['latch'], err
        # and absolutely: no more than a bias error of 1e-3 rad/s per axis (the bound below)
        # turns the attitude by over the window
        assert err['fuse'] < math.degrees(math.sqrt(3) * 1e-3 * WINDOW_S), err
        # the bias is learnt while the shape moves (docs/estimation.md, observability): the
        # published estimate (gauge_state) against the relay's
        s = states[-1]
        assert np.all(np.abs(np.array(s.gyro_bias) - BIAS) < 1e-3), s.gyro_bias
        Pl = np.array(s.angular_momentum_covariance).reshape(3, 3)
        assert np.all(np.linalg.eigvalsh(Pl) > 0)
        # the published covariance is honest: each Odometry's attitude, relative to the first
        # of the window, against the truth's, within 3 sigma of what its own covariance and
        # the first one's allow (for any correlation, std(e - e0) <= sigma + sigma0)
        win = []
        for m in odom:
            ns = stamp_to_ns(m.header.stamp)
            if t0 <= ns <= t1 and ns in probe.truth:
                o = m.pose.pose.orientation
                pose = np.array(m.pose.covariance).reshape(6, 6)
                win.append((ns, (o.w, o.x, o.y, o.z), pose))
        assert len(win) > 0.5 * WINDOW_S * RATE, len(win)
        pose = win[-1][2]
        assert np.all(np.linalg.eigvalsh(pose[3:, 3:]) > 0) and pose[0, 0] == 1e6
        Rp = so3.matrix_from_quat(np.array([w[1] for w in win]))
        Rt = so3.matrix_from_quat(np.array([probe.truth[w[0]] for w in win]))
        e = so3.angle_between(Rp[0].T @ Rp, Rt[0].T @ Rt)
        sd = np.sqrt([np.trace(w[2][3:, 3:]) for w in win])
        ratio = e / (sd + sd[0])
        print(
            f'published attitude sigma {np.degrees(sd[0]):.3f} -> {np.degrees(sd[-1]):.3f} deg; '
            f'error / (sigma + sigma0) at most {ratio.max():.2f} over {len(win)} odometry messages'
        )
        assert ratio.max() < 3.0, (float(ratio.max()), float(np.degrees(sd[-1])))
    finally:
        sim.stop()
        spin.stop(3.0)
        probe.close()
        for n in (sim, *gauges.values()):
            ex.remove_node(n)
            n.destroy_node()

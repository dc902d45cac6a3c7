"""Live integration: the MuJoCo sim node beside our nodes, launched by ``gauge-ros launch sim``.

A closed joint loop is sent on ``joint_trajectory``; over 10 s of simulated time the gauge
node's ``gauge/attitude`` (integrated from the measured joint states only) must match the
simulator's ``sim/ground_truth`` base attitude (independent physics: MuJoCo RK4) to 0.05 deg.
Run for a bundled robot and for example-robot-data's Solo12, composed (one process, one
executor) and as processes under the supervisor.
"""

import pytest
from helpers.ros import attitude_error_deg, launch_sim
from helpers.trajectories import loop_trajectory

from gauge_ros.model import FreeFloatingModel
from gauge_ros.nodes.observer import Observer

pytestmark = pytest.mark.ros

TOL_DEG = 0.05
WINDOW_S = 10.0

# robot -> (two joints the loop runs in, amplitude rad)
LOOPS = {
    'falling_cat': ('spine_pitch', 'spine_yaw', 0.5),
    'solo12': ('FL_HAA', 'FL_HFE', 0.5),
}


def sim_args(robot, mode, extra=()):
    return [
        '--robot',
        robot,
        f'--{mode}',
        '--no-record',
        '--no-planner',
        # 250 Hz joint states are plenty for the RKMK4 integrator and keep 2 shared
        # cores from falling behind; faster than real time where the machine allows
        '--set',
        'sim.publish_rate=250.0',
        '--set',
        'sim.real_time_factor=1.5',
        '--set',
        'gauge.diagnostics_period=0.5',
        *extra,
    ]


@pytest.mark.slow
@pytest.mark.parametrize('mode', ['composed', 'processes'])
@pytest.mark.parametrize('robot', ['falling_cat', 'solo12'])
def test_attitude_matches_ground_truth_over_a_joint_loop(ros_context, robot, mode):
    a, b, amp = LOOPS[robot]
    launch = launch_sim(sim_args(robot, mode))
    probe = Observer(ros_context)
    try:
        assert probe.wait(lambda: len(probe.attitude) > 50 and len(probe.truth) > 50, timeout=60), (
            f'no gauge/attitude or sim/ground_truth:\n{launch.output()}'
        )
        assert probe.wait(lambda: probe.pub_traj.get_subscription_count() > 0, timeout=20), (
            'the sim does not subscribe to joint_trajectory'
        )
        names = FreeFloatingModel.from_robot(robot).joint_names
        # header stamp 0: the sim starts the loop when it receives it (the loop starts at the
        # current joint positions); the window starts at the last sample seen before that
        t0 = probe.latest_stamp()
        msg = loop_trajectory(names, a, b, amp, duration=8.0)
        probe.pub_traj.publish(msg)
        t1 = t0 + int(WINDOW_S * 1e9)
        assert probe.wait(
            lambda: probe.latest_stamp('truth') > t1 and probe.latest_stamp('attitude') > t1,
            timeout=120,
        ), f'simulation did not reach {WINDOW_S} s:\n{launch.output()}'
        err, matched, net = attitude_error_deg(probe.attitude, probe.truth, t0, t1)
        expected = WINDOW_S * 250
        print(
            f'{robot} {mode}: max attitude error {err:.5f} deg over {matched} samples '
            f'(of {expected:.0f}), base turned up to {net:.2f} deg'
        )
        assert net > 1.0, 'the joint loop did not turn the base: the test would prove nothing'
        assert matched > 0.5 * expected, f'only {matched} matched samples of {expected:.0f}'
        assert err <= TOL_DEG, f'{err:.4f} deg > {TOL_DEG} deg'
        # /diagnostics comes at 1 Hz, a loaded machine's first report late (seen in CI)
        probe.wait(lambda: int(probe.diag('gauge').get('messages', 0)) > 0, timeout=15)
        diag = probe.diag('gauge')
        assert diag and int(diag['messages']) > 0, diag
    finally:
        probe.close()
        rc = launch.stop()
    assert rc == 0, f'launcher exit code {rc}:\n{launch.output(120)}'
    if mode == 'processes':
        assert any('forwarding SIGINT' in line for line in launch.lines), launch.output()
    assert any('ROS_AUTOMATIC_DISCOVERY_RANGE=' in line for line in launch.lines)


@pytest.mark.slow
def test_tumbling_robot_angular_momentum_from_the_imu(ros_context):
    """L != 0: the sim starts the base tumbling; the gauge node takes L from the first imu
    sample (L = R I^S (omega_imu + Omega)) and must still follow the ground truth through a
    joint loop (omega = (I^S)^-1 R^T L - Omega, paper eq. (31))."""
    a, b, amp = LOOPS['falling_cat']
    launch = launch_sim(
        sim_args(
            'falling_cat',
            'composed',
            [
                '--set',
                'sim.base_angular_velocity=[0.3, -0.2, 0.15]',
                '--set',
                'sim.publish_rate=500.0',
            ],
        )
    )
    probe = Observer(ros_context)
    try:
        assert probe.wait(lambda: len(probe.attitude) > 50 and len(probe.truth) > 50, timeout=60), (
            launch.output()
        )
        assert probe.wait(lambda: probe.pub_traj.get_subscription_count() > 0, timeout=20)
        assert probe.wait(lambda: probe.diag('gauge').get('imu_latched') == 'True', timeout=20), (
            launch.output()
        )
        t0 = probe.latest_stamp()
        msg = loop_trajectory(['spine_pitch', 'spine_yaw'], a, b, amp, duration=8.0)
        probe.pub_traj.publish(msg)
        t1 = t0 + int(WINDOW_S * 1e9)
        assert probe.wait(
            lambda: probe.latest_stamp('truth') > t1 and probe.latest_stamp('attitude') > t1,
            timeout=120,
        ), launch.output()
        err, matched, net = attitude_error_deg(probe.attitude, probe.truth, t0, t1)
        print(
            f'tumbling falling_cat: max attitude error {err:.5f} deg over {matched} samples, '
            f'base turned up to {net:.1f} deg'
        )
        assert net > 30.0
        assert matched > 0.5 * WINDOW_S * 500
        assert err <= TOL_DEG, f'{err:.4f} deg > {TOL_DEG} deg'
    finally:
        probe.close()
        rc = launch.stop()
    assert rc == 0, f'launcher exit code {rc}:\n{launch.output(120)}'

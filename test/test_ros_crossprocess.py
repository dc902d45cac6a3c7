"""Cross-process ROS 2 with our own interface type: a JointState crosses processes and a
PlanAttitude service in another process answers with what it received."""

import subprocess
import textwrap
import time

import pytest

pytestmark = pytest.mark.ros

SERVER = textwrap.dedent('''
    import sys, rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from gauge_ros_interfaces.srv import PlanAttitude

    class Server(Node):
        def __init__(self):
            super().__init__('xproc_server')
            self.last = None
            self.create_subscription(JointState, 'joint_states', self.on_js, 10)
            self.create_service(PlanAttitude, 'plan_attitude', self.on_plan)
        def on_js(self, msg):
            self.last = msg
        def on_plan(self, req, res):
            if self.last is None:
                res.success = False
                res.message = 'no joint_states yet'
            else:
                res.success = True
                res.message = ','.join(f'{n}={p:g}' for n, p in zip(self.last.name, self.last.position))
                res.trajectory.joint_names = list(self.last.name)
                res.predicted_rotation = req.target_rotation
                res.planning_time = req.duration
            return res

    rclpy.init()
    node = Server()
    print('ready', flush=True)
    try:
        rclpy.spin(node)
    except Exception:
        pass
''')


def test_jointstate_and_planattitude_across_processes(ros_context, venv_python):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    from gauge_ros_interfaces.srv import PlanAttitude

    proc = subprocess.Popen([venv_python, '-c', SERVER], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == 'ready'
        node = rclpy.create_node('xproc_client', context=ros_context)
        ex = SingleThreadedExecutor(context=ros_context)
        ex.add_node(node)
        pub = node.create_publisher(JointState, 'joint_states', 10)
        cli = node.create_client(PlanAttitude, 'plan_attitude')
        assert cli.wait_for_service(timeout_sec=20.0), 'service never appeared'

        js = JointState(name=['spine', 'tail'], position=[0.25, -1.5])
        req = PlanAttitude.Request(duration=2.5)
        req.target_rotation.z = 0.38268343236508984
        req.target_rotation.w = 0.9238795325112867
        deadline = time.monotonic() + 20.0
        res = None
        while time.monotonic() < deadline:
            pub.publish(js)
            fut = cli.call_async(req)
            ex.spin_until_future_complete(fut, timeout_sec=2.0)
            res = fut.result()
            if res is not None and res.success:
                break
            time.sleep(0.1)
        assert res is not None and res.success, res
        assert res.message == 'spine=0.25,tail=-1.5'
        assert list(res.trajectory.joint_names) == ['spine', 'tail']
        assert res.predicted_rotation.z == pytest.approx(0.38268343236508984)
        assert res.planning_time == 2.5
        node.destroy_node()
    finally:
        proc.terminate()
        proc.wait(timeout=10)

"""``gauge-ros launch`` composed (the default) runs the planner in its own process, so a solve
never blocks the gauge node or the shape estimator (issue 23 item 1).

* the default and the opt-out (``--compose planner``), and a conflict refused in one line;
* the separate planner gets the composed nodes' ``--ros-args``: namespace, remapping,
  parameter files, ``--set`` and ``use_sim_time`` read back over its parameter service equal
  the files' values and those of the composed gauge node in the same launch;
* SIGTERM to the launcher stops it with exit code 0; SIGKILL to the launcher takes it along;
* while a slow ``plan_attitude`` (Solo12, effort objective: seconds) runs, the gauge node keeps
  answering: joint_states and gauge/attitude go back and forth, one sample at a time, many
  times before the call returns (composed in one process, none can: the executor is busy
  with the solve until it ends).  Counts only, no timing bound.
"""

import math
import os
import signal
import sys
import time

import pytest
import yaml
from helpers.launch_args import launch_args
from helpers.ros import ChildProcess
from helpers.ros import joint_state as js
from rcl_interfaces.srv import GetParameters
from rclpy.parameter import parameter_value_to_python

from gauge_ros.commands import launch as launch_cmd
from gauge_ros.errors import GaugeRosError
from gauge_ros.gauge import so3
from gauge_ros.model import FreeFloatingModel
from gauge_ros.nodes import composition
from gauge_ros.nodes.convert import stamp_to_ns, wxyz_to_quat_msg
from gauge_ros.nodes.observer import Observer
from gauge_ros_interfaces.srv import PlanAttitude


def _launch(*args):
    return ChildProcess([sys.executable, '-m', 'gauge_ros.cli', 'launch', *args])


def _planner_pid(proc, timeout=60.0):
    """The planner's pid from the launcher's line "planner runs in its own process (pid N)",
    once the composed nodes spin ("composed N nodes on a ...")."""
    needle = 'planner runs in its own process (pid '
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        lines = list(proc.lines)
        if any(' nodes on a ' in x for x in lines):
            for x in lines:
                if needle in x:
                    return int(x.split(needle, 1)[1].split(')', 1)[0].split(',')[0])
            raise AssertionError(f'no separate planner:\n{proc.output()}')
        assert proc.proc.poll() is None, proc.output()
        time.sleep(0.05)
    raise AssertionError(f'the launcher did not start its nodes:\n{proc.output()}')


def _alive(pid):
    """The process exists and is not a zombie."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except OSError:
        return False


def _stat(pid, field):
    """Field ``field`` of /proc/PID/stat (1-based, as proc(5) numbers them) as an int."""
    with open(f'/proc/{pid}/stat') as f:
        return int(f.read().rsplit(')', 1)[1].split()[field - 3])


def _ppid(pid):
    return _stat(pid, 4)


def test_planner_separate_by_default_and_opt_out():
    assert launch_cmd.SEPARABLE == composition.SEPARABLE
    assert composition.SEPARATE_BY_DEFAULT == ('planner', 'foxglove')
    assert composition.separate_nodes() == ('planner', 'foxglove')
    assert composition.separate_nodes(compose=['planner', 'foxglove']) == ()
    assert composition.separate_nodes(['logger']) == ('logger', 'planner', 'foxglove')
    assert composition.separate_nodes(['logger'], ['planner']) == ('logger', 'foxglove')
    with pytest.raises(GaugeRosError, match='both --separate and --compose'):
        composition.separate_nodes(['planner'], ['planner'])
    with pytest.raises(GaugeRosError, match='cannot run gauge separately'):
        composition.separate_nodes(['gauge'])
    args = launch_args(['estimator', '--urdf', 'falling_cat', '--compose', 'planner'])
    assert args.compose == ['planner'] and args.mode == 'composed'
    r = ChildProcess(
        [sys.executable, '-m', 'gauge_ros.cli', 'launch', 'estimator', '--help'], False
    )
    assert r.proc.wait(60) == 0
    r.reader.join(2.0)
    assert '--compose NODE' in r.output(200), r.output(200)
    bad = _launch('estimator', '--separate', 'planner', '--compose', 'planner')
    rc = bad.proc.wait(60)  # refused before any node starts
    bad.reader.join(2.0)
    out = bad.output()
    assert rc != 0 and 'both --separate and --compose' in out and 'Traceback' not in out, out


def _get_params(probe, node, names):
    cli = probe.node.create_client(GetParameters, f'{node}/get_parameters')
    assert cli.wait_for_service(timeout_sec=30.0), node
    fut = cli.call_async(GetParameters.Request(names=list(names)))
    assert probe.wait(fut.done, timeout=30), node
    return dict(zip(names, (parameter_value_to_python(v) for v in fut.result().values)))


@pytest.mark.ros
def test_separate_planner_gets_the_composed_ros_args_and_stops_cleanly(ros_context, tmp_path):
    params = tmp_path / 'planner.yaml'
    params.write_text(
        yaml.safe_dump({'/r1/planner': {'ros__parameters': {'trajectory_rate': 40.0}}})
    )
    argv = [
        'estimator',
        '--urdf',
        'falling_cat',
        '--namespace',
        'r1',
        '--use-sim-time',
        '--remap',
        'joint_states:=/robot/joint_states',
        '--params',
        str(params),
        '--set',
        'planner.settle_time=0.25',
        '--set',
        'gauge.use_imu=false',
    ]
    plan, _ = launch_cmd.build_plan(launch_args(argv), log=lambda s: None)
    proc = _launch(*argv)
    probe = Observer(ros_context, namespace='r1', diagnostics=False, commands=False)
    pid = None
    try:
        pid = _planner_pid(proc)
        assert pid != proc.proc.pid and _ppid(pid) == proc.proc.pid, proc.output()
        spin_line = next(x for x in proc.lines if ' nodes on a ' in x)
        assert 'composed 2 nodes' in spin_line and '/r1/gauge' in spin_line, spin_line
        assert 'planner' not in spin_line, spin_line
        shared = ['use_sim_time', 'reference_frame', 'diagnostics_period', 'urdf_path']
        own = ['trajectory_rate', 'settle_time']
        got = _get_params(probe, '/r1/planner', shared + own)
        gauge = _get_params(probe, '/r1/gauge', shared)
        # the files' and --set values, as composed ...
        assert got['trajectory_rate'] == 40.0 and got['settle_time'] == 0.25, got
        assert got['use_sim_time'] is True and got['reference_frame'] == 'front', got
        assert got['urdf_path'] == plan.node('planner').overrides['urdf_path'], got
        # ... and the composed gauge node's, read the same way in the same launch
        assert {k: got[k] for k in shared} == gauge, (got, gauge)
        # the graph may list the planner's reader before its node's name is discovered
        # (_NODE_NAME_UNKNOWN_, seen in a clean clone's run): wait for the name

        def planner_reads():
            readers = probe.node.get_subscriptions_info_by_topic('/robot/joint_states')
            return ('planner', '/r1') in {(i.node_name, i.node_namespace) for i in readers}

        assert probe.wait(planner_reads, timeout=20), [
            (i.node_name, i.node_namespace)
            for i in probe.node.get_subscriptions_info_by_topic('/robot/joint_states')
        ]
    finally:
        probe.close()
        rc = proc.stop(signal.SIGTERM, timeout=40)
    out = proc.output(200)
    assert rc == 0, out
    assert 'shutting down' in out and 'Traceback' not in out, out
    assert pid is not None and not _alive(pid), out


@pytest.mark.ros
def test_killed_launcher_takes_the_separate_planner_along():
    proc = _launch('estimator', '--urdf', 'falling_cat', '--set', 'gauge.use_imu=false')
    pid = None
    try:
        pid = _planner_pid(proc)
        assert _alive(pid), proc.output()
        os.kill(proc.proc.pid, signal.SIGKILL)  # the launcher alone, not its process group
        proc.proc.wait(10)
        assert Observer.wait(lambda: not _alive(pid), timeout=30), proc.output()
    finally:
        if pid is not None and _alive(pid):
            os.kill(pid, signal.SIGKILL)
        proc.stop(timeout=10)


@pytest.mark.ros
@pytest.mark.slow
def test_gauge_node_answers_joint_states_while_the_planner_plans(ros_context):
    """Solo12's effort objective takes seconds; every sample sent during the call is answered,
    and the call returns only after many such round trips."""
    proc = _launch(
        'estimator',
        '--urdf',
        'solo12',
        '--set',
        'gauge.use_imu=false',
        '--set',
        'planner.objective=effort',
    )
    probe = Observer(ros_context, name='plan_and_estimate', planner_clients=True)
    try:
        planner_pid = _planner_pid(proc)
        assert planner_pid != proc.proc.pid  # the gauge node runs in the launcher's process
        m = FreeFloatingModel.from_robot('solo12')
        names, q0 = m.joint_names, m.neutral()
        assert probe.wait(lambda: probe.pub_js.get_subscription_count() >= 3, 60), proc.output()
        stamp = [1.0]

        def send():
            """Publish the next sample; its stamp (ns)."""
            stamp[0] += 0.002
            msg = js(names, q0, [0.0] * len(names), t=stamp[0])
            probe.pub_js.publish(msg)
            return stamp_to_ns(msg.header.stamp)

        # best effort: repeat a first sample until it comes back (the readers have matched; a
        # repeat is counted and ignored by the nodes)
        m0 = js(names, q0, [0.0] * len(names), t=stamp[0])
        s0 = stamp_to_ns(m0.header.stamp)
        assert probe.wait(lambda: probe.pub_js.publish(m0) or s0 in probe.attitude, 30), (
            proc.output()
        )
        assert probe.plan.wait_for_service(timeout_sec=30.0), proc.output()
        # the start shape in the request: the planner's own joint_states reader may match the
        # probe's writer later than the gauge node's did
        req = PlanAttitude.Request(duration=4.0, return_to_start=True, start=m0)
        req.target_rotation = wxyz_to_quat_msg(
            so3.quat_from_matrix(so3.rotation_about([1, 0, 0], math.radians(15.0)))
        )
        fut = probe.plan.call_async(req)
        during = 0  # samples sent and answered while the call had not returned
        unanswered = []
        while not fut.done():
            s = send()
            if not probe.wait(lambda s=s: s in probe.attitude, timeout=30, poll=0.001):
                unanswered.append(s)
                break
            if not fut.done():
                during += 1
        assert probe.wait(fut.done, timeout=120), proc.output()
        res = fut.result()
        assert res.success, res.message
        print(
            f'solo12 effort plan in {res.planning_time:.2f} s: {during} joint_states answered '
            'by the gauge node before the call returned'
        )
        assert not unanswered, f'samples never answered: {unanswered}\n{proc.output()}'
        # composed in the launcher's process this is 0 (at most 1: a sample taken just before
        # the request): the executor runs the solve to its end first
        assert during >= 20, f'only {during} samples answered during the plan\n{proc.output()}'
    finally:
        probe.close()
        rc = proc.stop(timeout=40)
    assert rc == 0, proc.output(100)

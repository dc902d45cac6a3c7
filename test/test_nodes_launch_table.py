"""One table of nodes and launch parameters (gauge_ros.nodes.launch_table): the console scripts
(``ros2 run gauge_ros <executable>``), the ros2 launch files and ``gauge-ros launch`` agree
with it; each console script starts its node; ``--remap`` and ``--use-sim-time`` reach every
node, and a remapped joint_states works."""

import ast
import importlib
import importlib.metadata
import inspect
import signal
import sys
import time
from pathlib import Path

import pytest
import yaml
from helpers.launch_args import launch_args
from helpers.ros import ChildProcess
from helpers.ros import joint_state as js
from sensor_msgs.msg import JointState

from gauge_ros.commands import launch as launch_cmd
from gauge_ros.errors import GaugeRosError
from gauge_ros.io.qos import sensor_qos
from gauge_ros.nodes.composition import namespaced_params_file
from gauge_ros.nodes.convert import stamp_to_ns
from gauge_ros.nodes.launch_table import LAUNCH_ARGUMENTS, NODES, TARGETS, check_remap
from gauge_ros.nodes.observer import Observer
from gauge_ros.nodes.ros2_launch import generate, node_specs
from gauge_ros.nodes.sim_node import PARAMS as SIM_PARAMS
from gauge_ros.sim.mujoco_sim import FreeFloatingSim

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _console_scripts():
    dist = importlib.metadata.distribution('gauge_ros')
    return {e.name: e.value for e in dist.entry_points if e.group == 'console_scripts'}


def test_table_matches_console_scripts_and_node_classes():
    scripts = _console_scripts()
    assert {e.executable for e in NODES} == {
        'gauge_node',
        'shape_estimator',
        'planner',
        'sim_node',
        'logger',
    }
    for e in NODES:
        assert scripts.get(e.executable) == f'{e.module}:main', e
        mod = importlib.import_module(e.module)
        assert callable(mod.main) and isinstance(getattr(mod, e.cls), type)
        assert (BIN / e.executable).is_file(), f'{e.executable} is not installed in {BIN}'


def test_launch_files_are_built_from_the_table():
    for target in TARGETS:
        path = REPO / 'launch' / f'{target}.launch.py'
        tree = ast.parse(path.read_text())
        funcs = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
        assert 'generate_launch_description' in funcs
        assert f"generate('{target}')" in path.read_text()
        # `ros2 launch gauge_ros sim.py` finds launch_scripts/sim.py in share/ as well
        script = (REPO / 'launch_scripts' / f'{target}.py').read_text()
        assert 'def generate_launch_description' in script and f"generate('{target}')" in script
        names = [a[0] for a in LAUNCH_ARGUMENTS[target]]
        assert {'robot', 'namespace', 'use_sim_time', 'record'} <= set(names)


@pytest.mark.parametrize(
    'config,argv',
    [
        (
            {'robot': 'falling_cat', 'use_sim_time': 'true', 'record': 'true', 'planner': 'true'},
            ['sim', '--robot', 'falling_cat', '--processes'],
        ),
        (
            {'robot': 'solo12', 'use_sim_time': 'false', 'record': 'false', 'planner': 'false'},
            [
                'sim',
                '--robot',
                'solo12',
                '--processes',
                '--no-sim-time',
                '--no-record',
                '--no-planner',
            ],
        ),
        (
            {'robot': 'g1', 'use_sim_time': 'true', 'record': 'true', 'namespace': 'r1'},
            [
                'estimator',
                '--urdf',
                'g1',
                '--processes',
                '--use-sim-time',
                '--record',
                '--namespace',
                'r1',
            ],
        ),
        ({'robot': ''}, ['estimator', '--processes']),
        (
            {'robot': 'falling_cat', 'record': 'true', 'autostart': 'false'},
            ['sim', '--robot', 'falling_cat', '--processes', '--no-autostart'],
        ),
    ],
)
def test_ros2_launch_nodes_equal_gauge_ros_launch_processes(config, argv, tmp_path):
    """The launch files' nodes and parameters are those of ``gauge-ros launch --processes``
    (in a namespace the same namespaced copies of the parameter files)."""
    target = argv[0]
    defaults = {n: d for n, d, _ in LAUNCH_ARGUMENTS[target]}
    specs = node_specs(target, {**defaults, **config})
    plan, mode = launch_cmd.build_plan(launch_args(argv), log=lambda s: None)
    assert mode == 'processes'
    assert [s['name'] for s in specs] == [n.name for n in plan.nodes]
    for spec, n in zip(specs, plan.nodes):
        *files, overrides = spec['parameters']
        want = [
            namespaced_params_file(f, plan.namespace, str(tmp_path), i)
            for i, f in enumerate(plan.params_files)
        ]
        assert [yaml.safe_load(Path(f).read_text()) for f in files] == [
            yaml.safe_load(Path(f).read_text()) for f in want
        ]
        assert (files == plan.params_files) == (not plan.namespace)
        # a sim in a namespace gets its clock there; an estimator follows the robot's /clock
        assert 'remappings' not in spec or (target == 'sim' and plan.namespace)
        assert overrides == n.overrides, n.name
        assert spec['namespace'] == plan.namespace
        assert spec['executable'] == next(e.executable for e in NODES if e.name == n.name)
        # autostart false reaches the managed nodes only (the sim is plain)
        managed = {'shape_estimator', 'gauge', 'planner', 'logger'}
        assert ('autostart' in n.overrides) == (
            config.get('autostart') == 'false' and n.name in managed
        ), n.name


def test_generated_launch_description():
    """Only where launch_ros is importable (a full ROS 2 install; it is not a wheel)."""
    pytest.importorskip('launch_ros')
    # launch / launch_ros: only in a full ROS 2 install (the skip above)
    from launch.actions import (  # noqa: PLC0415 - ros2 launch only
        DeclareLaunchArgument,
        OpaqueFunction,
    )
    from launch_ros.actions import Node  # noqa: PLC0415 - ros2 launch only

    from launch import LaunchContext, LaunchDescription  # noqa: PLC0415 - ros2 launch only

    for target in TARGETS:
        ld = generate(target)
        assert isinstance(ld, LaunchDescription)
        declared = {e.name for e in ld.entities if isinstance(e, DeclareLaunchArgument)}
        assert declared == {n for n, _, _ in LAUNCH_ARGUMENTS[target]}
        ctx = LaunchContext()
        for n, d, _ in LAUNCH_ARGUMENTS[target]:
            ctx.launch_configurations[n] = d or ('falling_cat' if n == 'robot' else '')
        (opaque,) = [e for e in ld.entities if isinstance(e, OpaqueFunction)]
        nodes = opaque.execute(ctx)
        assert nodes and all(isinstance(x, Node) for x in nodes)


def test_remap_and_use_sim_time_reach_every_node():
    plan, _ = launch_cmd.build_plan(
        launch_args(
            [
                'estimator',
                '--urdf',
                'falling_cat',
                '--use-sim-time',
                '--remap',
                'joint_states:=/robot/joint_states',
                '--remap',
                'imu:=/robot/imu',
            ]
        ),
        log=lambda s: None,
    )
    assert all(n.overrides['use_sim_time'] is True for n in plan.nodes)
    args = plan.ros_args(None)
    assert args[args.index('joint_states:=/robot/joint_states') - 1] == '-r'
    assert args[args.index('imu:=/robot/imu') - 1] == '-r'
    plan, _ = launch_cmd.build_plan(launch_args(['estimator']), log=lambda s: None)
    assert all('use_sim_time' not in n.overrides for n in plan.nodes)
    for bad in ('joint_states', 'joint_states:=', ':=x', 'a b:=c'):
        with pytest.raises(GaugeRosError, match='expected FROM:=TO'):
            check_remap(bad)
    proc = ChildProcess(
        [sys.executable, '-m', 'gauge_ros.cli', 'launch', 'estimator', '--remap', 'oops']
    )
    rc = proc.proc.wait(60)  # exits by itself: a bad rule is refused before any node starts
    proc.reader.join(2.0)
    out = proc.output()
    assert rc != 0 and 'expected FROM:=TO' in out and 'Traceback' not in out, out


STARTS = {
    'gauge_node': (['-p', 'urdf_path:=falling_cat', '-p', 'use_imu:=false'], 'robot model built'),
    'shape_estimator': (['-p', 'urdf_path:=falling_cat'], 'robot model built'),
    'planner': (['-p', 'urdf_path:=falling_cat'], 'robot model built'),
    'sim_node': (['-p', 'robot:=falling_cat'], 'simulating falling_cat.urdf'),
    'logger': (None, 'recording to'),
}


@pytest.mark.ros
@pytest.mark.parametrize('exe', list(STARTS))
def test_console_script_starts_its_node(exe, tmp_path):
    """``ros2 run gauge_ros <exe>``: the installed console script starts the node (the colcon
    build test runs the lib/gauge_ros copies)."""
    params, expect = STARTS[exe]
    if params is None:
        params = ['-p', f'bag_path:={tmp_path / "bag"}']
    proc = ChildProcess([str(BIN / exe), '--ros-args', *params])
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not any(expect in x for x in proc.lines):
            assert proc.proc.poll() is None, proc.output()
            time.sleep(0.05)
        assert any(expect in x for x in proc.lines), proc.output()
    finally:
        rc = proc.stop(signal.SIGINT, timeout=30)
    assert rc == 0, proc.output()
    assert 'Traceback' not in proc.output()


@pytest.mark.ros
def test_remapped_joint_states_work(ros_context):
    """``gauge-ros launch estimator --remap joint_states:=/robot/joint_states``: the nodes read
    the robot's topic (a Gazebo or Isaac robot) and the attitude comes back."""
    proc = ChildProcess(
        [
            sys.executable,
            '-m',
            'gauge_ros.cli',
            'launch',
            'estimator',
            '--urdf',
            'falling_cat',
            '--no-planner',
            '--remap',
            'joint_states:=/robot/joint_states',
            '--set',
            'gauge.use_imu=false',
        ]
    )
    probe = Observer(ros_context)
    try:
        pub = probe.node.create_publisher(JointState, '/robot/joint_states', sensor_qos())
        node = probe.node
        assert probe.wait(lambda: pub.get_subscription_count() >= 2, timeout=60), proc.output()
        # no launched node reads /joint_states (by node name: a participant an earlier test
        # killed on this domain stays listed until its lease ends)
        readers = {i.node_name for i in node.get_subscriptions_info_by_topic('/joint_states')}
        assert not readers & {'gauge', 'shape_estimator'}, readers
        # best effort: what goes out before the nodes' readers (and this probe's reader of
        # their attitude) have matched is lost, so first samples are sent, each with a new
        # stamp (a repeated stamp is refused, and would never come back), until the attitude
        # of one comes back; then the twenty
        sent = []

        def first_sample_back():
            m0 = js(['spine_pitch', 'spine_yaw'], [0.0, 0.0], [0.2, 0.0], t=0.5 + 1e-5 * len(sent))
            sent.append(stamp_to_ns(m0.header.stamp))
            pub.publish(m0)
            return any(s in probe.attitude for s in sent)

        assert probe.wait(first_sample_back, 30), proc.output()
        stamps = []
        for k in range(20):
            m = js(['spine_pitch', 'spine_yaw'], [0.02 * k, 0.0], [0.2, 0.0], t=1.0 + 0.01 * k)
            stamps.append(stamp_to_ns(m.header.stamp))
            pub.publish(m)
            time.sleep(0.01)
        assert probe.wait(lambda: set(stamps) <= set(probe.attitude), timeout=20), proc.output()
    finally:
        probe.close()
        rc = proc.stop(signal.SIGINT, timeout=30)
    assert rc == 0, proc.output()


def test_launch_sim_hands_the_planner_the_sims_servo_law():
    """Beside our sim the planner aims through the sim's servos: its servo parameters are the
    sim's (gain rule at the sim node's servo_frequency, damping ratio and torque feed-forward
    of FreeFloatingSim's defaults); a ``--set sim.servo_frequency`` reaches the planner too.
    Beside a robot of its own (estimator) nothing is known: ideal tracking."""
    sim_defaults = inspect.signature(FreeFloatingSim).parameters
    sim_f = next(p.default for p in SIM_PARAMS if p.name == 'servo_frequency')

    def planner(argv):
        plan, _ = launch_cmd.build_plan(launch_args(argv), log=lambda s: None)
        return next(n.overrides for n in plan.nodes if n.name == 'planner')

    p = planner(['sim', '--robot', 'falling_cat', '--processes'])
    assert p['servo_model'] == 'sim' and p['servo_frequency'] == sim_f
    assert p['servo_torque_feedforward'] is (
        sim_defaults['feedforward'].default == 'inverse_dynamics'
    )
    assert sim_defaults['servo_damping_ratio'].default == 1.0  # the planner's default zeta
    p = planner(['sim', '--robot', 'falling_cat', '--processes', '--set', 'sim.servo_frequency=12'])
    assert p['servo_frequency'] == 12
    p = planner(
        ['sim', '--robot', 'falling_cat', '--processes', '--set', 'sim.servo_frequency=12',
         '--set', 'planner.servo_frequency=8']
    )  # fmt: skip
    assert p['servo_frequency'] == 8
    p = planner(['estimator', '--urdf', 'falling_cat', '--processes'])
    assert 'servo_model' not in p

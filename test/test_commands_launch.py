"""``gauge-ros launch``: plans, parameter files, discovery range, launch_scripts, and a node
process that dies under ``--processes --respawn`` being reported and restarted."""

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml
from helpers.launch_args import launch_args

from gauge_ros.commands import launch as launch_cmd
from gauge_ros.errors import GaugeRosError
from gauge_ros.model.robots import list_bundled
from gauge_ros.nodes.composition import launch_scripts_dir, parse_set
from gauge_ros.nodes.launch_table import config_dir, default_params_file
from gauge_ros.rosenv import ensure_local_discovery

REPO = Path(__file__).resolve().parents[1]


def test_every_bundled_robot_and_solo12_has_a_parameter_file():
    for robot in list_bundled() + ['solo12']:
        path = default_params_file(robot)
        assert path is not None, robot
        doc = yaml.safe_load(path.read_text())
        assert doc['sim']['ros__parameters']['robot'] == robot
        assert '/**' in doc and 'gauge' in doc and 'shape_estimator' in doc
        for key, val in doc.items():
            assert 'ros__parameters' in val, (path, key)


def test_sim_plan_composed_and_processes():
    plan, mode = launch_cmd.build_plan(
        launch_args(
            ['sim', '--robot', 'falling_cat', '--no-record', '--set', 'gauge.use_imu=false']
        ),
        log=lambda s: None,
    )
    assert mode == 'composed'
    names = [n.name for n in plan.nodes]
    assert names[:3] == ['sim', 'shape_estimator', 'gauge']
    assert 'logger' not in names
    assert plan.params_files == [str(config_dir() / 'falling_cat.yaml')]
    assert plan.node('sim').overrides['robot'].endswith('falling_cat.urdf')
    assert plan.node('gauge').overrides == {
        'use_sim_time': True,
        'input': 'joint_states',
        'use_imu': False,
    }
    assert plan.parameter_services
    plan, mode = launch_cmd.build_plan(
        launch_args(['sim', '--robot', 'solo12', '--processes', '--no-parameter-services']),
        log=lambda s: None,
    )
    assert mode == 'processes' and not plan.parameter_services
    assert plan.node('gauge').overrides['input'] == 'shape_state'


def test_estimator_plan_points_every_node_at_the_urdf(tmp_path):
    urdf = tmp_path / 'my_robot.urdf'
    urdf.write_text((config_dir() / 'robots' / 'falling_cat.urdf').read_text())
    plan, _ = launch_cmd.build_plan(
        launch_args(['estimator', '--urdf', str(urdf), '--no-planner']), log=lambda s: None
    )
    assert [n.name for n in plan.nodes] == ['shape_estimator', 'gauge']
    assert all(n.overrides['urdf_path'] == str(urdf) for n in plan.nodes)
    assert plan.params_files == []  # no config/my_robot.yaml
    # no --urdf: the nodes listen to the robot's robot_description topic
    plan, _ = launch_cmd.build_plan(launch_args(['estimator']), log=lambda s: None)
    assert all('urdf_path' not in n.overrides for n in plan.nodes)


def test_overrides_file_and_ros_args(tmp_path):
    plan, _ = launch_cmd.build_plan(
        launch_args(
            ['sim', '--robot', 'falling_cat', '--namespace', 'cat1', '--no-record', '--no-planner']
        ),
        log=lambda s: None,
    )
    path = plan.write_overrides(str(tmp_path))
    doc = yaml.safe_load(Path(path).read_text())
    assert set(doc) == {'/cat1/sim', '/cat1/shape_estimator', '/cat1/gauge'}
    args = plan.ros_args(path)
    assert args[:3] == ['--ros-args', '-r', '__ns:=/cat1']
    assert args[-2:] == ['--params-file', path]
    # a sim in a namespace: its clock there (two sims in one domain), the user's rule first
    assert args[3:5] == ['-r', '/clock:=/cat1/clock']


def test_namespace_reaches_the_parameter_files_node_sections(tmp_path):
    """rcl applies a plain ``sim:`` key to /sim only: in a namespace the launcher passes a
    copy keyed /cat1/sim, /cat1/gauge ... (``/**`` as it was)."""
    plan, _ = launch_cmd.build_plan(
        launch_args(
            ['sim', '--robot', 'falling_cat', '--namespace', 'cat1', '--remap', 'imu:=/my/imu']
        ),
        log=lambda s: None,
    )
    assert plan.remaps == ['imu:=/my/imu', '/clock:=/cat1/clock']
    args = plan.ros_args(None, str(tmp_path))
    files = [args[i + 1] for i, a in enumerate(args) if a == '--params-file']
    assert len(files) == 1 and Path(files[0]).parent == tmp_path
    original = yaml.safe_load((config_dir() / 'falling_cat.yaml').read_text())
    copy = yaml.safe_load(Path(files[0]).read_text())
    assert copy == {(k if k.startswith('/') else f'/cat1/{k}'): v for k, v in original.items()}
    assert copy['/cat1/sim']['ros__parameters']['publish_rate'] == 250.0
    # the root namespace: the files as they are, no clock remap
    plan, _ = launch_cmd.build_plan(launch_args(['sim', '--robot', 'falling_cat']), lambda s: None)
    assert plan.remaps == [] and plan.ros_args(None, str(tmp_path))[1:3] == [
        '--params-file',
        str(config_dir() / 'falling_cat.yaml'),
    ]


@pytest.mark.parametrize(
    'bad, match',
    [
        (['sim.robot'], 'NODE.PARAMETER=VALUE'),
        (['robot=x'], 'NODE.PARAMETER=VALUE'),
    ],
)
def test_bad_set_is_one_line_error(bad, match):
    with pytest.raises(GaugeRosError, match=match):
        parse_set(bad)


def test_bad_inputs_are_one_line_errors(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('gauge:\n  use_imu: false\n')
    for argv, match in [
        (
            ['sim', '--robot', 'falling_cat', '--params', str(tmp_path / 'missing.yaml')],
            'not found',
        ),
        (['sim', '--robot', 'falling_cat', '--params', str(bad)], 'ros__parameters'),
        (['sim', '--robot', 'no_such_robot_xyz'], 'no_such_robot_xyz'),
        (['sim', '--robot', 'falling_cat', '--set', 'nonode.x=1'], 'unknown node'),
    ]:
        with pytest.raises(GaugeRosError, match=match):
            launch_cmd.build_plan(launch_args(argv), log=lambda s: None)
    r = subprocess.run(
        [sys.executable, '-m', 'gauge_ros.cli', 'launch', 'sim', '--robot', 'no_such_robot_xyz'],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 1
    assert r.stderr.strip().count('\n') <= 1 and 'Traceback' not in r.stderr, r.stderr


def test_launch_scripts_exist_and_parse(tmp_path):
    for name in ('sim', 'estimator'):
        script = launch_scripts_dir() / f'{name}.py'
        assert script.is_file()
        r = subprocess.run(
            [sys.executable, str(script), '--help'], capture_output=True, text=True, timeout=60
        )
        assert r.returncode == 0, r.stderr
        assert '--processes' in r.stdout and '--composed' in r.stdout


def test_discovery_range_kept_when_user_set_it():
    env = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}
    line = ensure_local_discovery(env)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET' and 'set by you' in line
    env = {}
    ensure_local_discovery(env)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'


@pytest.mark.ros
def test_processes_respawn_restarts_a_killed_node():
    """--processes --respawn: SIGKILL the gauge node process; it is reported and restarted,
    and SIGTERM to the launcher stops every node."""
    cmd = [
        sys.executable,
        '-m',
        'gauge_ros.cli',
        'launch',
        'estimator',
        '--urdf',
        'falling_cat',
        '--processes',
        '--respawn',
        '--no-planner',
    ]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
    )
    lines = []
    th = threading.Thread(
        target=lambda: [lines.append(ln.rstrip()) for ln in proc.stdout], daemon=True
    )
    th.start()

    def wait_for(pattern, timeout=60.0, after=0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for ln in lines[after:]:
                m = re.search(pattern, ln)
                if m:
                    return m
            time.sleep(0.05)
        return None

    try:
        m = wait_for(r'started gauge \(pid (\d+)\)')
        assert m, '\n'.join(lines)
        assert wait_for(r'\[gauge\].*input: shape_state'), '\n'.join(lines)
        pid = int(m.group(1))
        mark = len(lines)
        os.kill(pid, signal.SIGKILL)
        assert wait_for(r'child gauge killed by signal SIGKILL', after=mark), '\n'.join(lines)
        m2 = wait_for(r'started gauge \(pid (\d+)\)', after=mark)
        assert m2 and int(m2.group(1)) != pid, '\n'.join(lines)
        assert wait_for(r'\[gauge\].*input: shape_state', after=mark), '\n'.join(lines)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        rc = proc.wait(30)
        th.join(2)
    text = '\n'.join(lines)
    assert 'forwarding SIGTERM to shape_estimator, gauge' in text, text
    assert 'all children stopped' in text, text
    assert rc == 1  # a child had failed during the run
    assert 'LOCALHOST' in text


@pytest.mark.ros
def test_launch_sim_defaults_start_logger_and_planner_and_stop_cleanly(tmp_path):
    """The default `launch sim` (composed): sim, estimator, gauge and logger in one process,
    the planner in its own (its solves must not stall the estimate); SIGINT stops both with exit
    code 0 and the logger has written a bag."""
    proc = subprocess.Popen(
        [sys.executable, '-m', 'gauge_ros.cli', 'launch', 'sim', '--robot', 'falling_cat'],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    lines = []
    th = threading.Thread(
        target=lambda: [lines.append(ln.rstrip()) for ln in proc.stdout], daemon=True
    )
    th.start()
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not any('composed 4 nodes' in ln for ln in lines):
            time.sleep(0.1)
        text = '\n'.join(lines)
        assert any('composed 4 nodes' in ln for ln in lines), text
        time.sleep(3.0)
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(30)
    finally:
        if proc.poll() is None:  # a failed assertion above must not leave the launcher running
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    th.join(2)
    text = '\n'.join(lines)
    assert rc == 0, text
    assert '/sim, /shape_estimator, /gauge, /logger' in text
    assert 'composed launcher: planner runs in its own process (pid ' in text, text
    assert 'planner process exited' not in text, text  # it stopped with exit code 0
    assert 'Traceback' not in text, text
    bags = list((tmp_path / 'bags').glob('*/metadata.yaml'))
    assert bags, text

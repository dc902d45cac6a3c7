"""The two packages build the way a ROS 2 user builds them (colcon), and install what
ament_python packages install."""

import ast
import importlib
import os
import shutil
import signal
import subprocess
import sys
import threading
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from gauge_ros.nodes.launch_table import NODES

ROOT = Path(__file__).resolve().parents[1]


def test_package_xml_declares_real_dependencies():
    root = ET.parse(ROOT / 'package.xml').getroot()
    assert root.get('format') == '3'
    deps = {e.text for e in root if e.tag.endswith('depend')}
    for dep in (
        'rclpy',
        'sensor_msgs',
        'geometry_msgs',
        'trajectory_msgs',
        'nav_msgs',
        'diagnostic_msgs',
        'gauge_ros_interfaces',
        'python3-numpy',
        'python3-scipy',
        'pinocchio',
    ):
        assert dep in deps, dep
    assert root.find('export/build_type').text == 'ament_python'
    ifc = ET.parse(ROOT / 'gauge_ros_interfaces/package.xml').getroot()
    assert ifc.find('export/build_type').text == 'ament_cmake'
    assert ifc.find('member_of_group').text == 'rosidl_interface_packages'


# The subcommands a user is promised (README); a new one is added here with its feature.
SUBCOMMANDS = ('calibrate', 'demo', 'inspect', 'launch', 'play', 'plan', 'record', 'replay')


def _gauge_ros(*args):
    return subprocess.run(
        [str(Path(sys.executable).with_name('gauge-ros')), *args],
        capture_output=True,
        text=True,
        check=False,
    )


def test_cli_lists_subcommands():
    """`gauge-ros --help` lists every subcommand with its one-line help, and each one answers
    its own --help with its usage (the installed console script, not the module)."""
    proc = _gauge_ros('--help')
    assert proc.returncode == 0, proc.stderr
    listed = proc.stdout.split('positional arguments:')[1].split('options:')[0]
    for name in SUBCOMMANDS:
        mod = importlib.import_module(f'gauge_ros.commands.{name}')
        assert mod.NAME == name
        # argparse may wrap a help text onto the next line: compare with whitespace folded
        entry = ' '.join([name, *mod.HELP.split()[:3]])
        assert f' {entry}' in ' ' + ' '.join(listed.split()), (
            f'{name!r} with help {mod.HELP!r} not listed in:\n{listed}'
        )
        sub = _gauge_ros(name, '--help')
        assert sub.returncode == 0, sub.stderr
        assert sub.stdout.startswith(f'usage: gauge-ros {name}'), sub.stdout[:200]
    # an unknown subcommand is refused in one line (argparse), not a traceback
    bad = _gauge_ros('no-such-command')
    assert bad.returncode == 2 and 'Traceback' not in bad.stderr
    assert "invalid choice: 'no-such-command'" in bad.stderr


@pytest.mark.slow
def test_colcon_build_of_both_packages(tmp_path):
    colcon = Path(sys.executable).with_name('colcon')
    if not colcon.exists():
        pytest.fail('colcon is a pinned test dependency (requirements-test.txt) but is missing')
    src = tmp_path / 'src'
    src.mkdir()
    # A workspace with the two packages, as a user would clone them (no venv inside).
    ignore = shutil.ignore_patterns(
        '.venv',
        '.git',
        'build',
        'install',
        'log',
        '__pycache__',
        '*.egg-info',
        'bags',
        'demo_output',
    )
    shutil.copytree(ROOT, src / 'gauge_ros', ignore=ignore)
    env = dict(os.environ, AMENT_PREFIX_PATH=sys.prefix, CMAKE_PREFIX_PATH=sys.prefix)
    # gauge_ros_interfaces sits inside the gauge_ros repository; colcon does not crawl into a
    # package, so both paths are named (README: "Building with colcon").
    proc = subprocess.run(
        [
            str(colcon),
            '--log-base',
            str(tmp_path / 'log'),
            'build',
            '--base-paths',
            str(src / 'gauge_ros'),
            str(src / 'gauge_ros' / 'gauge_ros_interfaces'),
            '--build-base',
            str(tmp_path / 'build'),
            '--install-base',
            str(tmp_path / 'install'),
            '--event-handlers',
            'console_direct-',
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    inst = tmp_path / 'install'
    share = inst / 'gauge_ros' / 'share' / 'gauge_ros'
    assert (share / 'package.xml').is_file()
    assert (
        inst / 'gauge_ros' / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'gauge_ros'
    ).is_file()
    assert (inst / 'gauge_ros' / 'lib' / 'gauge_ros' / 'gauge-ros').is_file()
    # `ros2 run gauge_ros <executable>` looks in lib/gauge_ros; `ros2 launch gauge_ros
    # sim.launch.py` in share/gauge_ros/launch
    lib = inst / 'gauge_ros' / 'lib' / 'gauge_ros'
    for e in NODES:
        assert (lib / e.executable).is_file(), e.executable
    for target in ('sim', 'estimator'):
        assert (share / 'launch' / f'{target}.launch.py').is_file()
    for folder in ('config', 'launch_scripts', 'launch'):
        src_files = sorted(
            p.relative_to(ROOT).as_posix()
            for p in (ROOT / folder).rglob('*')
            if p.is_file() and '__pycache__' not in p.parts
        )
        inst_files = sorted(
            p.relative_to(share).as_posix() for p in (share / folder).rglob('*') if p.is_file()
        )
        assert inst_files == src_files
    # The interfaces built by colcon import and work from the install tree.
    ifc = inst / 'gauge_ros_interfaces'
    site = next(ifc.glob('lib/python3*/site-packages'))
    code = (
        'from gauge_ros_interfaces.srv import PlanAttitude\n'
        'from gauge_ros_interfaces.action import Reorient\n'
        'import gauge_ros_interfaces, rclpy.serialization as s\n'
        f'assert gauge_ros_interfaces.__file__.startswith({str(site)!r})\n'
        'r = PlanAttitude.Request(duration=1.5)\n'
        'back = s.deserialize_message(s.serialize_message(r), PlanAttitude.Request)\n'
        'assert back.duration == 1.5\n'
        'print("ok")'
    )
    env2 = dict(
        os.environ,
        PYTHONPATH=str(site),
        LD_LIBRARY_PATH=f"{ifc / 'lib'}:{os.environ.get('LD_LIBRARY_PATH', '')}",
    )
    env2.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    out = subprocess.run(
        [sys.executable, '-c', code], env=env2, capture_output=True, text=True, cwd=tmp_path
    )
    assert out.stdout.strip().endswith('ok'), out.stderr[-2000:]
    # the installed lib/gauge_ros/gauge_node starts the node from the install tree (as
    # `ros2 run gauge_ros gauge_node` does), with the install's gauge_ros and interfaces
    ros_site = next((inst / 'gauge_ros').glob('lib/python3*/site-packages'))
    env3 = dict(env2, PYTHONPATH=f'{ros_site}:{site}')
    # a bundled robot by name, as a colcon user types it: found in the install's share/
    node = subprocess.Popen(
        [
            str(lib / 'gauge_node'),
            '--ros-args',
            '-p',
            'urdf_path:=falling_cat',
            '-p',
            'use_imu:=false',
        ],
        env=env3,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=tmp_path,
    )
    lines = []
    built = threading.Event()

    def read():
        for line in node.stdout:
            lines.append(line)
            if 'robot model built' in line:
                built.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        built.wait(60)
    finally:
        node.send_signal(signal.SIGINT)
        try:
            node.wait(30)
        except subprocess.TimeoutExpired:
            node.kill()
            node.wait()
        reader.join(5)
    text = ''.join(lines)
    assert built.is_set() and node.returncode == 0, text[-3000:]
    assert 'Traceback' not in text, text[-3000:]
    # ... and from the install's share/gauge_ros/config, not from this source tree
    where = subprocess.run(
        [
            sys.executable,
            '-c',
            'from gauge_ros.model.robots import bundled_dir; print(bundled_dir())',
        ],
        env=env3,
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert where.stdout.strip() == str(share / 'config' / 'robots'), where.stdout + where.stderr


def test_test_files_are_named_after_what_they_test_and_import_no_other_test():
    """Each ``test/test_<prefix>_*.py`` names a subpackage or a top-level module of gauge_ros,
    ``interfaces`` (gauge_ros_interfaces and the upstream ones) or ``package`` (this repository
    as a whole); a shared helper lives in ``test/helpers/``, so no test module imports another."""
    pkg = ROOT / 'gauge_ros'
    allowed = {p.name for p in pkg.iterdir() if (p / '__init__.py').is_file()}
    allowed |= {p.stem for p in pkg.glob('*.py') if not p.stem.startswith('_')}
    allowed |= {'interfaces', 'package'}
    files = sorted((ROOT / 'test').glob('test_*.py'))
    assert len(files) > 50
    misnamed = [f.name for f in files if f.stem.split('_')[1] not in allowed]
    assert not misnamed, f'prefix not in {sorted(allowed)}: {misnamed}'
    cross = []
    for f in [*files, *sorted((ROOT / 'test' / 'helpers').glob('*.py'))]:
        for node in ast.walk(ast.parse(f.read_text())):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or '']
                if isinstance(node, ast.ImportFrom)
                else []
            )
            cross += [f'{f.name}: {n}' for n in names if n.split('.')[0].startswith('test_')]
    assert not cross, cross

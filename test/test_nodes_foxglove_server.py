"""The Foxglove live server (``gauge-ros launch ... --foxglove [HOST:]PORT``), seen by a real
third-party client: @foxglove/ws-protocol on node subscribes to every advertised channel and
decodes every message with its ros2msg schema (@foxglove/rosmsg + rosmsg2-serialization).

The layout's panels (config/foxglove/) name only advertised channels and fields their decoded
messages have; the latched topics reach a client that connects late; the transforms chain
every link to the root link and world, and turn while the robot turns; under ``--namespace``
the channels carry the layout's names.  Bad ``--foxglove`` values are one-line errors."""

import json
import math
import signal
import socket
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from helpers.foxglove_client import client_command, layout_paths, resolve_path, summary, topic_of
from helpers.launch_args import launch_args
from helpers.ros import ChildProcess, launch_sim
from helpers.trajectories import loop_trajectory

from gauge_ros.commands import launch as launch_cmd
from gauge_ros.errors import GaugeRosError
from gauge_ros.gauge import so3
from gauge_ros.nodes.composition import separate_nodes
from gauge_ros.nodes.foxglove_address import parse_address, warning
from gauge_ros.nodes.foxglove_server import served_name
from gauge_ros.nodes.launch_table import config_dir
from gauge_ros.nodes.observer import Observer

REPO = Path(__file__).resolve().parents[1]
LAYOUT = json.loads((REPO / 'config' / 'foxglove' / 'gauge_ros_layout.json').read_text())
ROBOT = 'satellite_arm'  # small, and with fixed joints: /tf_static has transforms
NS = 'sat'


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def test_address_and_served_names():
    assert parse_address('8765') == ('127.0.0.1', 8765)
    assert parse_address('0.0.0.0:9000') == ('0.0.0.0', 9000)
    assert parse_address('[::1]:9001') == ('::1', 9001)
    assert served_name('/tf', '/') == '/tf'
    assert served_name('/sat/gauge/omega', '/sat') == '/gauge/omega'
    assert served_name('/tf_static', '/sat') == '/tf_static'
    assert served_name('/other/gauge/omega', '/sat') is None
    assert served_name('/reorient/_action/status', '/') is None


def test_plan_runs_the_server_in_its_own_process_with_the_launch_clock():
    port = _free_port()
    plan, _ = launch_cmd.build_plan(
        launch_args(['sim', '--robot', 'falling_cat', '--foxglove', str(port)]), log=print
    )
    assert plan.node('foxglove').overrides == {
        'host': '127.0.0.1',
        'port': port,
        'use_sim_time': True,
    }
    assert 'foxglove' in separate_nodes()  # beside the composed nodes unless --compose foxglove
    plan, _ = launch_cmd.build_plan(
        launch_args(['estimator', '--foxglove', f'127.0.0.1:{port}']), log=print
    )
    assert plan.node('foxglove').overrides == {'host': '127.0.0.1', 'port': port}
    assert warning('127.0.0.1') is None and warning('localhost') is None
    assert 'not only on this machine' in warning('0.0.0.0')


@pytest.mark.parametrize(
    ('value', 'match'),
    [
        ('abc', r'expected \[HOST:\]PORT'),
        ('70000', 'not in 1..65535'),
        ('0', 'not in 1..65535'),
        ('localhost:', r'expected \[HOST:\]PORT'),
        (':8765', 'empty host'),
    ],
)
def test_bad_foxglove_value_is_one_line_error(value, match):
    with pytest.raises(GaugeRosError, match=match):
        launch_cmd.build_plan(
            launch_args(['sim', '--robot', 'falling_cat', '--foxglove', value]), log=print
        )


def test_port_in_use_is_one_line_error_from_the_cli():
    with socket.socket() as busy:
        busy.bind(('127.0.0.1', 0))
        busy.listen()
        port = busy.getsockname()[1]
        r = subprocess.run(
            [sys.executable, '-m', 'gauge_ros.cli', 'launch', 'sim', '--robot', 'falling_cat']
            + ['--foxglove', str(port)],
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
    assert r.returncode == 1, r.stdout + r.stderr
    assert 'Traceback' not in r.stderr
    errors = [ln for ln in r.stderr.splitlines() if 'error' in ln]
    why = 'cannot listen there (the port is in use)'
    assert errors == [f'gauge-ros launch: error: --foxglove 127.0.0.1:{port}: {why}'], r.stderr


def _links(urdf: str) -> tuple[set[str], str]:
    """(every link, the root link) of a URDF, read with ElementTree alone."""
    root = ET.fromstring(urdf)
    links = {e.get('name') for e in root.findall('link')}
    children = {e.find('child').get('link') for e in root.findall('joint')}
    (base,) = links - children
    return links, base


def _wait_line(proc: ChildProcess, text: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not any(text in ln for ln in proc.lines):
        assert proc.proc.poll() is None, proc.output()
        time.sleep(0.05)
    assert any(text in ln for ln in proc.lines), proc.output()


def _rotation(tr) -> np.ndarray:
    x, y, z, w = tr[4]
    return so3.matrix_from_quat(np.array([w, x, y, z]))


@pytest.mark.ros
@pytest.mark.slow
def test_live_server_serves_the_layout_to_a_third_party_client(ros_context):
    port = _free_port()
    command = client_command(f'ws://127.0.0.1:{port}', seconds=120)  # npm install first (once)
    sim = launch_sim(
        ['--robot', ROBOT, '--no-planner', '--no-record', '--namespace', NS]
        + ['--foxglove', str(port)]
        # the robot's parameter file names un-namespaced nodes: its sim rates by hand (2 cores)
        + ['--set', 'sim.timestep=0.0005', '--set', 'sim.publish_rate=250.0']
    )
    probe = Observer(ros_context, namespace=NS, diagnostics=False)
    client = None
    names = [f'arm_joint{i}' for i in range(1, 8)]
    # the loop starts and ends at the sim's initial (bent) shape: no step for the servos
    bent = [0.0, 0.8, 0.0, 1.2, 0.0, 0.6, 0.0]  # config/satellite_arm.yaml initial_positions
    traj = loop_trajectory(names, 'arm_joint2', 'arm_joint4', 0.6, duration=2.0, center=bent)
    try:
        _wait_line(sim, 'Foxglove server on ws://127.0.0.1:', 60)
        for topic in ('/tf_static', '/robot_description', '/joint_trajectory'):
            _wait_line(sim, f' as {topic} [', 60)
        assert probe.wait(lambda: probe.latest_stamp('attitude') > 0, timeout=60)
        time.sleep(0.5)  # the latched messages reach the server before the client connects
        client = ChildProcess(command)
        _wait_line(client, '"event":"ready"', 30)
        # the sim and the Foxglove server both read the plan
        assert probe.wait(lambda: probe.pub_traj.get_subscription_count() >= 2, timeout=30)
        t0 = probe.latest_stamp('truth')
        probe.pub_traj.publish(traj)
        # the estimate has followed the whole motion (the arm's loop turns the base)
        t_end = t0 + 3_000_000_000
        assert probe.wait(lambda: probe.latest_stamp('attitude') > t_end, timeout=90), sim.output()
        time.sleep(0.5)  # the server forwards what the probe has seen
        client.proc.send_signal(signal.SIGINT)
        assert client.proc.wait(30) == 0, client.output()
        client.reader.join(5.0)
    finally:
        if client is not None and client.proc.poll() is None:
            client.stop()
        probe.close()
        rc = sim.stop()
    assert rc == 0, sim.output()
    assert 'Traceback' not in '\n'.join(sim.lines), sim.output()
    out = summary(client)
    assert out['protocol'] == 'foxglove.sdk.v1'
    assert out['errors'] == {}
    channels = {c['topic']: c for c in out['channels']}
    assert all(
        c['encoding'] == 'cdr' and c['schemaEncoding'] == 'ros2msg' for c in channels.values()
    )
    assert channels['/tf']['schemaName'] == 'tf2_msgs/msg/TFMessage'
    assert not any(t.startswith(f'/{NS}/') for t in channels)  # the namespace is served off

    # every topic the layout's panels name is advertised, carried messages, and has the fields
    paths = layout_paths(LAYOUT)
    for topic in {topic_of(p) for p in paths}:
        assert topic in channels, (topic, sorted(channels))
        assert out['counts'].get(topic, 0) > 0, (topic, out['counts'])
    for path in paths:
        values = resolve_path(out['first'][topic_of(path)], path)
        assert values, path
    # the decoded plan is the one sent; the model is the sim's URDF (latched, late client)
    got = out['first']['/joint_trajectory']
    assert got['joint_names'] == names
    np.testing.assert_allclose(
        [p['positions'] for p in got['points']], [list(p.positions) for p in traj.points]
    )
    urdf = (config_dir() / 'robots' / f'{ROBOT}.urdf').read_text()
    assert out['first']['/robot_description']['data'] == urdf

    # TF: every link reaches the root link, the root reaches the robot's world; estimate and
    # truth/, under the namespace's frame prefix (NS/, NS/truth/, NS/world: several robots)
    links, base = _links(urdf)
    parent = {}
    for tr in out['transforms']:
        parent[tr[2]] = tr[1]
    P = f'{NS}/'
    for prefix in (P, P + 'truth/'):
        assert parent[prefix + base] == P + 'world', sorted(parent)
        for link in links:
            frame, hops = prefix + link, 0
            while frame != prefix + base and hops < len(links):
                frame, hops = parent[frame], hops + 1
            assert frame == prefix + base, (link, prefix)
    static = {tr[2] for tr in out['transforms'] if tr[0] == '/tf_static'}
    assert {P + 'left_panel', P + 'truth/left_panel'} <= static, static

    # the robot turns while the arm loops: world -> root turns as MuJoCo's base (the probe's
    # sim/ground_truth, every sample) turns, and so do the truth/ frames
    def series(child):
        return {tr[5]: _rotation(tr) for tr in out['transforms'] if tr[2] == child and tr[5] >= t0}

    est, truth_tf = series(P + base), series(P + 'truth/' + base)
    truth = {s: so3.matrix_from_quat(q) for s, q in probe.truth.items()}
    common = sorted(set(est) & set(truth))
    assert len(common) > 20 and common[-1] > t_end, (len(common), t0, t_end)
    assert max(truth_tf) > t_end
    s0 = common[0]
    turned = max(math.degrees(so3.angle_between(truth[s0], truth[s])) for s in common)
    assert turned > 1.0, turned
    for s in common:
        Re, Rt = est[s0].T @ est[s], truth[s0].T @ truth[s]
        assert math.degrees(so3.angle_between(Re, Rt)) < 0.02 * turned
    for s, R in truth_tf.items():  # the sim's own TF is its truth
        if s in truth:
            assert math.degrees(so3.angle_between(R, truth[s])) < 1e-6

"""Upstream interface packages without a PyPI wheel, built into the venv from their exact
definitions in the venv's ROS 2 distribution (gauge_ros.rosdistro names the folders): kilted
(interfaces/tf2_msgs: ros2/geometry2 0.41.7; interfaces/control_msgs: ros-controls/control_msgs
6.10.0; interfaces/rosbag2_interfaces: ros2/rosbag2 0.32.0) or jazzy (interfaces/tf2_msgs, whose
files are also geometry2 0.36.20's; interfaces/jazzy/control_msgs: 5.9.0;
interfaces/jazzy/rosbag2_interfaces: 0.26.10); see their README.md.  Checked as follows.

* the copies are the upstream files, byte for byte (git blob SHA-1 of upstream's tree), for
  both distributions whichever venv runs the test; all of them are generated, and the
  generated share/ copies are the same bytes;
* every type imports and survives serialize/deserialize; the CDR bytes are also read by an
  independent reader (rosbags) with the upstream definitions;
* the type hashes (RIHS01) that rosidl generated are those an independent implementation
  (rosbags) computes from the upstream text, those rclpy reports on the graph, and, for
  tf2_msgs/msg/TFMessage, the hash real kilted/jazzy systems report (for
  rosbag2_interfaces: rosbags' own kilted WriteSplitEvent and a ROS build's IsPaused);
* a TFMessage and a FollowJointTrajectory goal cross processes (a child process with the same
  venv interpreter publishes /tf-like data and serves the action);
* colcon does not pick the packages up (COLCON_IGNORE), and would without it.
"""

import argparse
import hashlib
import importlib
import json
import math
import re
import shutil
import sys
import threading
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import rclpy
from action_msgs.msg import GoalStatus
from colcon_core.package_discovery import add_package_discovery_arguments, discover_packages
from colcon_core.package_identification import get_package_identification_extensions
from control_msgs.action import FollowJointTrajectory
from control_msgs.msg import JointComponentTolerance, JointTolerance
from geometry_msgs.msg import TransformStamped
from helpers.ros import ChildProcess
from rclpy.action import ActionClient
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from tf2_msgs.msg import TF2Error, TFMessage
from trajectory_msgs.msg import JointTrajectoryPoint

from gauge_ros import rosdistro

ROOT = Path(__file__).resolve().parents[1]
IFACES = ROOT / 'interfaces'
DISTRO = rosdistro.current()
# the distribution's rosbags typestore (the upstream types are registered on top of it)
STORE = {'kilted': Stores.ROS2_KILTED, 'jazzy': Stores.ROS2_JAZZY}[DISTRO.name]
SHARE = Path(sys.prefix) / 'share'
PACKAGES = ('tf2_msgs', 'control_msgs', 'rosbag2_interfaces')
KINDS = ('msg', 'srv', 'action')
ACTION_PARTS = ['_Goal', '_Result', '_Feedback']

# What `ros2 topic info --verbose /tf` prints as "Topic type hash" on ROS 2 jazzy and kilted
# systems (robot_state_publisher's /tf, published in many public captures); TFMessage.msg has
# not changed since 2019, so every distro since Iron has this hash.
TF_MESSAGE_HASH = 'RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087'
# Generated here from control_msgs 6.10.0 (kilted) and 5.9.0 (jazzy: FollowJointTrajectory.action
# is another blob, so another hash); no published value found to compare against; kept so that
# a change of the definitions or of the generators shows up.  The hashes of its Goal, Result,
# Feedback and FeedbackMessage are checked independently (rosbags) below.
FOLLOW_JOINT_TRAJECTORY_HASH = {
    'kilted': 'RIHS01_ff29901b2693f5deb847e96084a1c2cdb26e70b7c847be21859b70a55fb29cf0',
    'jazzy': 'RIHS01_738ebcb7a2d7cfa42f9f1001cc99ce3a4383d1cfe508015d9be8485e4b1c66f6',
}[DISTRO.name]
# rosbag2_interfaces 0.32.0 (kilted) and 0.26.10 (jazzy) have the same WriteSplitEvent.msg and
# IsPaused.srv (git blobs), hence these hashes on both: rosbags ships kilted's and jazzy's
# WriteSplitEvent (its own definition text);
# the IsPaused hash is the one rosidl_generator_c wrote into a ROS 2 build's
# is_paused__description.c (a public build tree).  Rolling's (0.33) SplitBagfile has fields
# and so another hash (a public build of it: RIHS01_d2ffa105...).
WRITE_SPLIT_EVENT_HASH = 'RIHS01_4a50733d58c48fe31919ae8c8516beda7326d70c8e99aee98af3fdfd44ec5ae6'
IS_PAUSED_HASH = 'RIHS01_c4d007c4a9ca1a76729d96b81c20db85b88b454eee371c0d8afe3aa31b899a40'
VERSIONS = {pkg: version for pkg, (version, _) in DISTRO.interfaces.items()}
# Python types per package: msg, srv Request/Response, action Goal/Result/Feedback
ROUND_TRIPS = {
    'kilted': {
        'tf2_msgs': 2 + 2 + 3,
        'control_msgs': 39 + 2 * 3 + 3 * 8,
        'rosbag2_interfaces': 2 + 2 * 13,
    },
    'jazzy': {
        'tf2_msgs': 2 + 2 + 3,
        'control_msgs': 26 + 2 * 3 + 3 * 7,
        'rosbag2_interfaces': 2 + 2 * 17,
    },
}[DISTRO.name]
# rosidl types per package: msg, srv Request/Response, action Goal/Result/Feedback/FeedbackMessage
RIHS01_TYPES = {
    'kilted': {'tf2_msgs': 8, 'control_msgs': 77, 'rosbag2_interfaces': 28},
    'jazzy': {'tf2_msgs': 8, 'control_msgs': 60, 'rosbag2_interfaces': 36},
}[DISTRO.name]


def _folder(pkg: str, distro: rosdistro.DistroFacts = DISTRO) -> Path:
    """``interfaces/<pkg>`` or ``interfaces/<distro>/<pkg>``: what make builds for ``distro``."""
    return IFACES / distro.interfaces[pkg][1]


def _interface_files(folder: Path) -> set[str]:
    return {
        p.relative_to(folder).as_posix()
        for kind in KINDS
        for p in (folder / kind).glob(f'*.{kind}')
        if p.is_file()
    }


def _git_blob_sha1(data: bytes) -> str:
    """The object id git gives a file with these bytes (``git hash-object``)."""
    return hashlib.sha1(b'blob %d\0' % len(data) + data).hexdigest()


def _type_hashes(pkg: str, kind: str, stem: str) -> dict[str, str]:
    """{type name: RIHS01 hash} from the generated ``share/<pkg>/<kind>/<stem>.json``."""
    data = json.loads((SHARE / pkg / kind / f'{stem}.json').read_text())
    return {e['type_name']: e['hash_string'] for e in data['type_hashes']}


# ---------------------------------------------------------------------------------------------
# The files


@pytest.mark.parametrize('distro', rosdistro.SUPPORTED)
@pytest.mark.parametrize('pkg', PACKAGES)
def test_copies_are_the_upstream_files(pkg, distro):
    """Each interface file and LICENSE has the git blob id upstream's tree lists for it
    (upstream-files.txt, from ``git ls-tree`` of the upstream tag of that distribution's
    release; upstream-files-<distro>.txt where the folder serves a second distribution), and
    there is no other."""
    folder = _folder(pkg, rosdistro.FACTS[distro])
    listing = folder / f'upstream-files-{distro}.txt'
    if not listing.is_file():
        listing = folder / 'upstream-files.txt'
    listed = {}
    for line in listing.read_text().splitlines():
        if line.strip() and not line.startswith('#'):
            sha, upstream_path = line.split()
            local = 'LICENSE' if upstream_path == 'LICENSE' else upstream_path[len(pkg) + 1 :]
            assert upstream_path in ('LICENSE', f'{pkg}/{local}'), upstream_path
            listed[local] = sha
    assert 'LICENSE' in listed
    assert set(listed) - {'LICENSE'} == _interface_files(folder)
    for local, sha in listed.items():
        assert _git_blob_sha1((folder / local).read_bytes()) == sha, f'{pkg}/{local} was edited'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_every_upstream_interface_is_generated_and_installed_unchanged(pkg):
    """CMakeLists.txt generates every copied file, and the venv's share/<pkg>/ holds exactly
    these definitions, byte for byte (what rosbag2 schemas and `ros2 interface show` read)."""
    folder = _folder(pkg)
    ours = _interface_files(folder)
    cmake = (folder / 'CMakeLists.txt').read_text()
    generated = set(re.findall(r'\b((?:msg|srv|action)/\w+\.(?:msg|srv|action))\b', cmake))
    assert generated == ours
    assert _interface_files(SHARE / pkg) == ours
    for rel in sorted(ours):
        assert (SHARE / pkg / rel).read_bytes() == (folder / rel).read_bytes(), rel
        assert (SHARE / pkg / rel).with_suffix('.json').is_file(), rel


@pytest.mark.parametrize('pkg', PACKAGES)
def test_package_xml_is_upstreams_name_and_version(pkg):
    root = ET.parse(_folder(pkg) / 'package.xml').getroot()
    version = VERSIONS[pkg]
    assert root.findtext('name') == pkg
    assert root.findtext('version') == version
    assert root.findtext('export/build_type') == 'ament_cmake'
    assert root.findtext('member_of_group') == 'rosidl_interface_packages'
    installed = ET.parse(SHARE / pkg / 'package.xml').getroot()
    assert installed.findtext('version') == version
    assert f'version = "{version}"' in (_folder(pkg) / 'pyproject.toml').read_text()


# ---------------------------------------------------------------------------------------------
# An independent reader: rosbags, given the upstream text

_PRIMITIVES = {
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring',
}  # fmt: skip


def _qualified(text: str, pkg: str) -> str:
    """Definition text with the package's own types spelled ``pkg/msg/Type`` (rosbags would
    resolve a bare ``JointTolerance`` in an action or service to the wrong namespace)."""
    out = []
    for line in text.splitlines():
        m = re.match(r'^(\s*)([A-Za-z][\w/]*)(.*)$', line)
        if m and '/' not in m[2] and m[2] not in _PRIMITIVES:
            line = f'{m[1]}{pkg}/msg/{m[2]}{m[3]}'
        out.append(line)
    return '\n'.join(out)


def _upstream_typestore(pkg: str):
    """The distribution's rosbags typestore with every type of the package's folder registered
    from the copied upstream text (services and actions split as rosidl splits them), and the
    names."""
    folder = _folder(pkg)
    suffixes = {'msg': [''], 'srv': ['_Request', '_Response'], 'action': ACTION_PARTS}
    types = {}
    for rel in sorted(_interface_files(folder)):
        kind, stem = rel.split('/')[0], Path(rel).stem
        parts = re.split(r'^---\s*$', (folder / rel).read_text(), flags=re.M)
        assert len(parts) == len(suffixes[kind]), rel
        for suffix, text in zip(suffixes[kind], parts):
            name = f'{pkg}/{kind}/{stem}{suffix}'
            types.update(get_types_from_msg(_qualified(text, pkg), name))
        if kind == 'action':
            # the type of the <action>/_action/feedback topic
            text = f'unique_identifier_msgs/UUID goal_id\n{pkg}/action/{stem}_Feedback feedback'
            types.update(get_types_from_msg(text, f'{pkg}/action/{stem}_FeedbackMessage'))
    # rosbags files pkg/srv/X under pkg/srv/msg/X; rosidl names it pkg/srv/X
    types = {name.replace('/srv/msg/', '/srv/'): t for name, t in types.items()}
    store = get_typestore(STORE)
    store.register(types)
    return store, sorted(types)


@pytest.mark.parametrize('pkg', PACKAGES)
def test_type_hashes_equal_an_independent_rihs01_of_the_upstream_text(pkg):
    """Every RIHS01 hash rosidl generated (share/<pkg>/**/*.json) equals the one rosbags
    computes from the upstream definitions: messages, service requests/responses, action
    goals, results, feedback and feedback messages (what goes on the wire)."""
    store, names = _upstream_typestore(pkg)
    assert len(names) == RIHS01_TYPES[pkg]
    for name in names:
        _, kind, stem = name.split('/')
        generated = _type_hashes(pkg, kind, stem if kind == 'msg' else stem.split('_')[0])
        assert generated[name] == store.hash_rihs01(name), name


def test_tf_message_hash_is_the_one_ros_reports():
    assert _type_hashes('tf2_msgs', 'msg', 'TFMessage')['tf2_msgs/msg/TFMessage'] == TF_MESSAGE_HASH
    # rosbags ships its own kilted and jazzy tf2_msgs definitions
    builtin = get_typestore(STORE)
    assert builtin.hash_rihs01('tf2_msgs/msg/TFMessage') == TF_MESSAGE_HASH
    action = _type_hashes('control_msgs', 'action', 'FollowJointTrajectory')
    assert action['control_msgs/action/FollowJointTrajectory'] == FOLLOW_JOINT_TRAJECTORY_HASH
    # what the action depends on inside control_msgs is the same type as the msg package's
    for dep in ('JointTolerance', 'JointComponentTolerance'):
        name = f'control_msgs/msg/{dep}'
        assert action[name] == _type_hashes('control_msgs', 'msg', dep)[name]


def test_rosbag2_interfaces_hashes_are_the_releases_ones():
    """WriteSplitEvent as rosbags' kilted and jazzy typestores have it (their own copies of the
    definition), IsPaused as a ROS 2 build generated it, and the recorder's Pause, Resume and
    SplitBagfile have empty requests and responses, as in kilted and jazzy (rolling's Resume and
    SplitBagfile do not)."""
    name = 'rosbag2_interfaces/msg/WriteSplitEvent'
    generated = _type_hashes('rosbag2_interfaces', 'msg', 'WriteSplitEvent')[name]
    assert generated == get_typestore(STORE).hash_rihs01(name)
    assert generated == WRITE_SPLIT_EVENT_HASH
    srv = 'rosbag2_interfaces/srv/IsPaused'
    assert _type_hashes('rosbag2_interfaces', 'srv', 'IsPaused')[srv] == IS_PAUSED_HASH
    srvs = importlib.import_module('rosbag2_interfaces.srv')
    for stem in ('Pause', 'Resume', 'SplitBagfile'):
        cls = getattr(srvs, stem)
        assert cls.Request.get_fields_and_field_types() == {}, stem
        assert cls.Response.get_fields_and_field_types() == {}, stem


# ---------------------------------------------------------------------------------------------
# Messages


def _tf_message():
    msg = TFMessage()
    for i, (child, yaw) in enumerate((('shoulder', 0.3), ('elbow', -1.1))):
        t = TransformStamped()
        t.header.frame_id = 'base_link'
        t.header.stamp.sec, t.header.stamp.nanosec = 17 + i, 250_000_000
        t.child_frame_id = child
        t.transform.translation.x, t.transform.translation.z = 0.1 * (i + 1), -0.25
        t.transform.rotation.z, t.transform.rotation.w = math.sin(yaw / 2), math.cos(yaw / 2)
        msg.transforms.append(t)
    return msg


def _follow_joint_trajectory_goal():
    goal = FollowJointTrajectory.Goal()
    goal.trajectory.joint_names = ['hip', 'knee']
    for k in range(3):
        # all four arrays filled: for an empty float64[] the length rclpy reports counts 4 bytes
        # of alignment the data does not use (unwritten bytes at the end), which rosbags'
        # strict reader (used below) refuses
        p = JointTrajectoryPoint(
            positions=[0.1 * k, -0.2 * k],
            velocities=[0.5, -0.5],
            accelerations=[0.0, 1.5],
            effort=[2.0, -2.0],
        )
        p.time_from_start.sec, p.time_from_start.nanosec = k, 500_000_000
        goal.trajectory.points.append(p)
    goal.path_tolerance = [JointTolerance(name='hip', position=0.05, velocity=0.5)]
    goal.goal_tolerance = [JointTolerance(name='knee', position=0.01, acceleration=2.0)]
    goal.component_path_tolerance = [
        JointComponentTolerance(
            joint_name='hip', component=JointComponentTolerance.ROTATION, position=0.02
        )
    ]
    goal.goal_time_tolerance.sec = 2
    return goal


def test_tf_message_round_trip_and_third_party_reader():
    msg = _tf_message()
    raw = serialize_message(msg)
    assert deserialize_message(raw, TFMessage) == msg
    store, _ = _upstream_typestore('tf2_msgs')
    other = store.deserialize_cdr(raw, 'tf2_msgs/msg/TFMessage')
    assert [t.child_frame_id for t in other.transforms] == ['shoulder', 'elbow']
    assert other.transforms[1].header.stamp.sec == 18
    assert other.transforms[1].transform.rotation.z == math.sin(-0.55)
    assert TF2Error.TIMEOUT_ERROR == 5 and TF2Error.TRANSFORM_ERROR == 6


def test_follow_joint_trajectory_goal_round_trip_and_third_party_reader():
    goal = _follow_joint_trajectory_goal()
    raw = serialize_message(goal)
    assert deserialize_message(raw, FollowJointTrajectory.Goal) == goal
    store, _ = _upstream_typestore('control_msgs')
    other = store.deserialize_cdr(raw, 'control_msgs/action/FollowJointTrajectory_Goal')
    assert list(other.trajectory.joint_names) == ['hip', 'knee']
    assert [list(p.positions) for p in other.trajectory.points] == [
        list(p.positions) for p in goal.trajectory.points
    ]
    assert other.goal_tolerance[0].acceleration == 2.0
    assert other.component_path_tolerance[0].component == 5  # ROTATION
    assert other.goal_time_tolerance.sec == 2
    result = FollowJointTrajectory.Result(
        error_code=FollowJointTrajectory.Result.GOAL_TOLERANCE_VIOLATED, error_string='knee'
    )
    assert deserialize_message(serialize_message(result), FollowJointTrajectory.Result) == result
    assert result.error_code == -5


@pytest.mark.parametrize('pkg', PACKAGES)
def test_every_type_imports_and_round_trips(pkg):
    """Every generated Python type (default-constructed) serializes and comes back equal."""
    parts = {'msg': [''], 'srv': ['Request', 'Response'], 'action': ['Goal', 'Result', 'Feedback']}
    checked = 0
    for rel in sorted(_interface_files(_folder(pkg))):
        kind, stem = rel.split('/')[0], Path(rel).stem
        cls = getattr(importlib.import_module(f'{pkg}.{kind}'), stem)
        for part in parts[kind]:
            typ = getattr(cls, part) if part else cls
            value = typ()
            assert deserialize_message(serialize_message(value), typ) == value, (rel, part)
            checked += 1
    assert checked == ROUND_TRIPS[pkg]


# ---------------------------------------------------------------------------------------------
# Across processes

CHILD = '''
import sys, time
import rclpy
from rclpy.action import ActionServer
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, QoSProfile
from control_msgs.action import FollowJointTrajectory
from tf2_msgs.msg import TFMessage
from geometry_msgs.msg import TransformStamped

rclpy.init()
node = rclpy.create_node('upstream_ifaces_child')
latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
pub = node.create_publisher(TFMessage, 'upstream_tf', latched)
msg = TFMessage()
for i, child in enumerate(sys.argv[1:]):
    t = TransformStamped(child_frame_id=child)
    t.header.frame_id = 'base_link'
    t.header.stamp.sec = 100 + i
    t.transform.translation.y = 0.5 * i
    t.transform.rotation.x, t.transform.rotation.w = 0.6, 0.8
    msg.transforms.append(t)
pub.publish(msg)

def execute(goal_handle):
    goal = goal_handle.request
    feedback = FollowJointTrajectory.Feedback(joint_names=list(goal.trajectory.joint_names))
    feedback.desired = goal.trajectory.points[-1]
    if hasattr(feedback, 'index'):  # control_msgs 6 (kilted); jazzy's 5.9.0 has no index
        feedback.index = len(goal.trajectory.points) - 1
    # volatile feedback: repeat so the client's subscription surely sees one
    for _ in range(20):
        goal_handle.publish_feedback(feedback)
        time.sleep(0.05)
    goal_handle.succeed()
    tol = ','.join(f'{t.name}:{t.position:g}' for t in goal.goal_tolerance)
    return FollowJointTrajectory.Result(
        error_code=FollowJointTrajectory.Result.SUCCESSFUL,
        error_string=f'{len(goal.trajectory.points)} points; goal tolerance {tol}',
    )

server = ActionServer(node, FollowJointTrajectory, 'upstream_fjt', execute)
print('ready', flush=True)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
server.destroy()
node.destroy_node()
rclpy.try_shutdown()
'''


def _spin_until(executor, done, timeout_s: float = 60.0) -> bool:
    """Spin until ``done()`` or the (generous, not asserted) deadline."""
    deadline = time.monotonic() + timeout_s
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    return done()


def _remote_hashes(node, executor, topic: str) -> set[str]:
    """The type hashes the child's publishers on ``topic`` advertise (DDS discovery; the node
    name comes with the child's graph info, possibly after its first message)."""

    def hashes():
        return {
            str(info.topic_type_hash)
            for info in node.get_publishers_info_by_topic(topic)
            if info.node_name == 'upstream_ifaces_child'
        }

    _spin_until(executor, lambda: bool(hashes()))
    return hashes()


@pytest.mark.ros
def test_tf_message_and_follow_joint_trajectory_cross_processes(ros_context, venv_python, tmp_path):
    script = tmp_path / 'gauge_ros_upstream_ifaces_child.py'
    script.write_text(CHILD)
    frames = ['upper_arm', 'forearm', 'wrist']
    child = ChildProcess([venv_python, str(script), *frames], new_session=False)
    node = rclpy.create_node('upstream_ifaces_test', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    received, feedback, lock = [], [], threading.Lock()

    def on_tf(m):
        with lock:
            received.append(m)

    def on_feedback(m):
        with lock:
            feedback.append(m.feedback)

    try:
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(TFMessage, 'upstream_tf', on_tf, latched)
        assert _spin_until(executor, lambda: bool(received)), child.output()
        tf = received[0]
        assert [t.child_frame_id for t in tf.transforms] == frames
        assert [t.header.stamp.sec for t in tf.transforms] == [100, 101, 102]
        assert [t.transform.translation.y for t in tf.transforms] == [0.0, 0.5, 1.0]
        assert all(t.transform.rotation.w == 0.8 for t in tf.transforms)
        tf_hash = _type_hashes('tf2_msgs', 'msg', 'TFMessage')['tf2_msgs/msg/TFMessage']
        assert _remote_hashes(node, executor, '/upstream_tf') == {tf_hash} == {TF_MESSAGE_HASH}

        client = ActionClient(node, FollowJointTrajectory, 'upstream_fjt')
        assert client.wait_for_server(timeout_sec=60.0), child.output()
        goal = _follow_joint_trajectory_goal()
        sent = client.send_goal_async(goal, feedback_callback=on_feedback)
        assert _spin_until(executor, sent.done), child.output()
        handle = sent.result()
        assert handle.accepted
        result_future = handle.get_result_async()
        assert _spin_until(executor, result_future.done), child.output()
        assert result_future.result().status == GoalStatus.STATUS_SUCCEEDED, child.output()
        result = result_future.result().result
        assert result.error_code == FollowJointTrajectory.Result.SUCCESSFUL
        assert result.error_string == '3 points; goal tolerance knee:0.01'
        assert feedback, 'no feedback arrived'
        for f in feedback:
            assert list(f.joint_names) == ['hip', 'knee']
            assert f.desired == goal.trajectory.points[-1]
            # the Feedback field kilted's 6.10.0 added; jazzy's 5.9.0 has none
            assert f.index == 2 if DISTRO.name == 'kilted' else not hasattr(f, 'index')
        fb_name = 'control_msgs/action/FollowJointTrajectory_FeedbackMessage'
        fb_hash = _type_hashes('control_msgs', 'action', 'FollowJointTrajectory')[fb_name]
        assert _remote_hashes(node, executor, '/upstream_fjt/_action/feedback') == {fb_hash}
        client.destroy()
    finally:
        executor.remove_node(node)
        node.destroy_node()
        rc = child.stop()
    assert rc == 0, child.output()
    assert 'ready' in child.lines, child.output()


# ---------------------------------------------------------------------------------------------
# colcon


def _colcon_names(*base_paths: Path) -> list[str]:
    """The packages colcon finds under ``--base-paths`` (the discovery `colcon build` runs;
    `colcon list` would print the same but needs colcon-package-information)."""
    parser = argparse.ArgumentParser()
    add_package_discovery_arguments(parser)
    args = parser.parse_args(['--base-paths', *map(str, base_paths)])
    return sorted(d.name for d in discover_packages(args, get_package_identification_extensions()))


def test_colcon_skips_the_upstream_packages(tmp_path):
    """Named or crawled, colcon finds only gauge_ros and gauge_ros_interfaces; the same package
    folder without its COLCON_IGNORE is an ament_cmake package colcon would build (every
    distribution's folders)."""
    folders = sorted(
        {(pkg, _folder(pkg, facts)) for facts in rosdistro.FACTS.values() for pkg in PACKAGES}
    )
    assert len(folders) == 5  # tf2_msgs: one folder for both
    names = _colcon_names(ROOT, ROOT / 'gauge_ros_interfaces', IFACES, *(f for _, f in folders))
    assert names == ['gauge_ros', 'gauge_ros_interfaces']
    for i, (pkg, folder) in enumerate(folders):
        assert (folder / 'COLCON_IGNORE').is_file()
        bare = tmp_path / f'bare{i}' / pkg
        shutil.copytree(folder, bare, ignore=shutil.ignore_patterns('COLCON_IGNORE'))
        assert _colcon_names(bare) == [pkg]

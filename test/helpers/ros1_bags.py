"""ROS 1 bags as Noetic's ``rosbag`` writes them, and seeded MuJoCo runs to write as both.

:func:`write_noetic_bag` copies a bag (any format :func:`gauge_ros.io.open_bag` reads) to a
ROS 1 ``.bag`` with ``rosbags``' ROS 1 writer and its **Noetic** typestore: every connection
header carries the ROS 1 message definition (``std_msgs/Header`` with ``uint32 seq``; for
JointState with the comments of its .msg files, as genpy gives it to ``rosbag``) and its
md5sum, the callerid and ``latching``; every Header gets ``seq`` counting from 0 per
connection, as ``rospy`` fills it; the chunks are uncompressed, bz2 or lz4 (``rosbag record``,
``--bz2``, ``--lz4``).  The messages are decoded by ``rosbags`` from CDR (Humble typestore) and
serialized by its ROS 1 serializer, so nothing of ours takes part in writing.

:func:`scenario` draws a case from a seed (robot, the two joints that move, rate, duration,
spin, gyro or not, chunk compression) and :func:`sim_case_bag` simulates it in MuJoCo (zero
gravity) and writes it as MCAP with ``rosbags``' rosbag2 writer (Humble typestore).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Rosbag2Writer
from rosbags.typesys import Stores, get_typestore

from gauge_ros.io import open_bag
from gauge_ros.model import resolve_robot
from gauge_ros.sim import FreeFloatingSim, circle_loop

T0_NS = 1_700_000_000_000_000_000
"""First joint-state stamp of :func:`sim_case_bag`."""

NOETIC = get_typestore(Stores.ROS1_NOETIC)
HUMBLE = get_typestore(Stores.ROS2_HUMBLE)
LATCHED = ('/robot_description',)

_SEP = '=' * 80
JOINT_STATE_FULL_TEXT = f"""\
# This is a message that holds data to describe the state of a set of torque controlled joints.
#
# The state of each joint (revolute or prismatic) is defined by:
#  * the position of the joint (rad or m),
#  * the velocity of the joint (rad/s or m/s) and
#  * the effort that is applied in the joint (Nm or N).
#
# Each joint is uniquely identified by its name
# The header specifies the time at which the joint states were recorded. All the joint states
# in one message have to be recorded at the same time.

Header header

string[] name
float64[] position
float64[] velocity
float64[] effort

{_SEP}
MSG: std_msgs/Header
# Standard metadata for higher-level stamped data types.
# This is generally used to communicate timestamped data
# in a particular coordinate frame.
#
# sequence ID: consecutively increasing ID
uint32 seq
#Two-integer timestamp that is expressed as:
# * stamp.sec: seconds (stamp_secs) since epoch (in Python the variable is called 'secs')
# * stamp.nsec: nanoseconds since stamp_secs (in Python the variable is called 'nsecs')
# time-handling sugar is provided by the client library
time stamp
#Frame this data is associated with
string frame_id
"""
"""``sensor_msgs/JointState``'s definition as ``rosbag`` writes it (genpy's ``_full_text``:
the .msg files with their comments, ``Header`` unqualified), not ``rosbags``' bare one."""

ROBOTS = {  # robot -> the pairs of joints a case may circle
    'falling_cat': [('spine_pitch', 'spine_yaw')],
    'solo12': [('FL_HFE', 'FL_KFE'), ('HR_HAA', 'HR_HFE'), ('FR_HAA', 'FR_KFE')],
    'panda': [('panda_joint2', 'panda_joint4'), ('panda_joint4', 'panda_joint6')],
}


def unindex(bag: Path) -> None:
    """Set the bag header's ``index_pos`` to 0, as a ``rosbag record`` killed before it closed
    the bag leaves it (the chunks are all there; ``rosbag reindex`` would repair it)."""
    data = bytearray(bag.read_bytes())
    at = data.index(b'index_pos=', 0, 4096) + len(b'index_pos=')
    data[at : at + 8] = bytes(8)
    bag.write_bytes(bytes(data))


def _to_noetic(msg: Any, msgtype: str, seq: int) -> Any:
    """A ``rosbags`` message of the Humble typestore -> the Noetic one (Header gets ``seq``)."""
    cls = NOETIC.types[msgtype]
    _consts, fields = NOETIC.fielddefs[msgtype]
    kwargs: dict[str, Any] = {}
    for name, (kind, sub) in fields:
        if msgtype == 'std_msgs/msg/Header' and name == 'seq':
            kwargs[name] = seq
            continue
        value = getattr(msg, name)
        if kind == Nodetype.NAME:  # a nested message
            kwargs[name] = _to_noetic(value, sub, seq)
        elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE) and sub[0][0] == Nodetype.NAME:
            kwargs[name] = [_to_noetic(v, sub[0][1], seq) for v in value]
        else:
            kwargs[name] = value
    return cls(**kwargs)


def _full_text(msgtype: str) -> dict[str, str]:
    """``add_connection`` keywords: JointState with its commented definition and md5sum."""
    if msgtype != 'sensor_msgs/msg/JointState':
        return {}
    return {'msgdef': JOINT_STATE_FULL_TEXT, 'md5sum': NOETIC.generate_msgdef(msgtype)[1]}


def write_noetic_bag(
    src: Path, dst: Path, compression: str = 'none', chunk_bytes: int = 768 * 1024
) -> Path:
    """``src`` copied to the ROS 1 bag ``dst`` as Noetic's ``rosbag record`` writes it (see
    module doc); ``compression``: 'none', 'bz2' or 'lz4'; a chunk is closed once it holds
    ``chunk_bytes`` (``rosbag record``'s default 768 KiB).  Returns ``dst``."""
    with open_bag(src) as reader:
        topics = dict(reader.topics)
        records = list(reader.messages())
    w = Ros1Writer(dst)
    w.chunk_threshold = chunk_bytes
    if compression != 'none':
        w.set_compression(getattr(Ros1Writer.CompressionFormat, compression.upper()))
    seqs: dict[str, int] = {}
    with w:
        conns = {
            name: w.add_connection(
                name,
                t.type,
                typestore=NOETIC,
                **_full_text(t.type),
                callerid='/record_1700000000',
                latching=int(name in LATCHED),
            )
            for name, t in topics.items()
        }
        for r in records:
            seq = seqs.get(r.topic, 0)
            seqs[r.topic] = seq + 1
            msg = _to_noetic(HUMBLE.deserialize_cdr(r.data, r.msgtype), r.msgtype, seq)
            w.write(conns[r.topic], r.log_time, bytes(NOETIC.serialize_ros1(msg, r.msgtype)))
    return dst


@dataclasses.dataclass(frozen=True)
class Case:
    """One drawn scenario (see :func:`scenario`)."""

    seed: int
    robot: str
    joints: tuple[str, str]
    rate_hz: float
    period_s: float
    amplitude: float
    spin: tuple[float, float, float] | None
    imu: bool
    compression: str

    @property
    def label(self) -> str:
        """A short id for test names."""
        spin = 'spin' if self.spin else 'L0'
        imu = '+imu' if self.imu else ''
        return f'{self.seed}-{self.robot}-{self.rate_hz:g}Hz-{spin}{imu}-{self.compression}'


def scenario(seed: int) -> Case:
    """The case of ``seed``: robot and joint pair, rate 200-1000 Hz (whole 0.2 ms steps), loop
    period, amplitude, an ideal gyro on the root link or none, L = 0 or a spin (only with the
    gyro: without one the replay takes L = 0), the ROS 1 chunk compression."""
    rng = np.random.default_rng(seed)
    robot = sorted(ROBOTS)[int(rng.integers(len(ROBOTS)))]
    pairs = ROBOTS[robot]
    imu = bool(rng.random() < 0.6)
    spin = rng.uniform(-0.3, 0.3, 3) if imu and rng.random() < 0.6 else None
    return Case(
        seed=seed,
        robot=robot,
        joints=pairs[int(rng.integers(len(pairs)))],
        rate_hz=float(rng.choice([200.0, 250.0, 500.0, 1000.0])),
        period_s=float(rng.uniform(0.4, 0.8)),
        amplitude=float(rng.uniform(0.3, 0.6)),
        spin=None if spin is None else (float(spin[0]), float(spin[1]), float(spin[2])),
        imu=imu,
        compression=str(rng.choice(['none', 'bz2', 'lz4'])),
    )


def _stamp(ns: int) -> Any:
    sec, nsec = divmod(ns, 10**9)
    return HUMBLE.types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec)


def sim_case_bag(case: Case, path: Path) -> tuple[Any, str]:
    """``case`` simulated in MuJoCo (zero gravity, 0.2 ms steps; one circle of its joints,
    sampled at its rate until 0.05 s after) and written as MCAP by ``rosbags``: the latched
    robot_description 1 s before, joint_states (stamp = sim time, log time 0.1 ms later) and,
    with ``case.imu``, an ideal gyro on the root link with the joints' stamps (log time 0.2 ms
    later).  Returns (the :class:`gauge_ros.sim.SimRecord`, the URDF text)."""
    xml = resolve_robot(case.robot).read_text()
    sim = FreeFloatingSim(xml, timestep=2e-4, gravity=(0, 0, 0), base_angular_velocity=case.spin)
    traj = circle_loop(
        sim.joint_names,
        *case.joints,
        amplitude=case.amplitude,
        period=case.period_s,
        loops=1,
        q0=sim.joint_positions(),
        rate_hz=50.0,
    )
    sim.set_trajectory(traj)
    rec = sim.record(traj.duration + 0.05, rate_hz=case.rate_hz)
    t = HUMBLE.types
    header, js_t, imu_t = t['std_msgs/msg/Header'], t['sensor_msgs/msg/JointState'], None
    names = list(rec.joint_names)
    w = Rosbag2Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    with w:
        desc = w.add_connection('/robot_description', 'std_msgs/msg/String', typestore=HUMBLE)
        js = w.add_connection('/joint_states', 'sensor_msgs/msg/JointState', typestore=HUMBLE)
        w.write(desc, T0_NS - 10**9, HUMBLE.serialize_cdr(t['std_msgs/msg/String'](data=xml),
                                                          'std_msgs/msg/String'))  # fmt: skip
        if case.imu:
            imu = w.add_connection('/imu', 'sensor_msgs/msg/Imu', typestore=HUMBLE)
            imu_t = t['sensor_msgs/msg/Imu']
        for k in range(len(rec.t)):
            ns = T0_NS + int(round(rec.t[k] * 1e9))
            msg = js_t(
                header=header(stamp=_stamp(ns), frame_id=''),
                name=names,
                position=np.asarray(rec.q[k], dtype=np.float64),
                velocity=np.asarray(rec.qdot[k], dtype=np.float64),
                effort=np.zeros(0),
            )
            w.write(js, ns + 100_000, HUMBLE.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))
            if imu_t is not None:
                w.write(imu, ns + 200_000, HUMBLE.serialize_cdr(_gyro(imu_t, rec, k, ns, sim),
                                                                'sensor_msgs/msg/Imu'))  # fmt: skip
    return rec, xml


def _gyro(imu_t: Any, rec: Any, k: int, ns: int, sim: FreeFloatingSim) -> Any:
    """An ideal gyro sample (MuJoCo's root-link rate), frame_id the root link."""
    t = HUMBLE.types
    vec, quat = t['geometry_msgs/msg/Vector3'], t['geometry_msgs/msg/Quaternion']
    w = rec.base_angular_velocity[k]
    cov = np.zeros(9)
    return imu_t(
        header=t['std_msgs/msg/Header'](stamp=_stamp(ns), frame_id=sim.root_link),
        orientation=quat(x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=np.r_[-1.0, cov[1:]],
        angular_velocity=vec(x=float(w[0]), y=float(w[1]), z=float(w[2])),
        angular_velocity_covariance=cov,
        linear_acceleration=vec(x=0.0, y=0.0, z=0.0),
        linear_acceleration_covariance=np.r_[-1.0, cov[1:]],
    )

"""Seeded payload-calibration cases: a MuJoCo run of a robot carrying a payload its URDF lacks,
written as a bag by ``rosbags`` in one of the formats real tools write.

:func:`calibration_case` draws, from a seed:

* the robot and the payload's link: the base, a mid link, an end link, or a link on a fixed
  joint with moving children (Panda's ``panda_hand``, whose fingers move) -- see :data:`LINKS`;
* the payload: mass (a fraction of the robot's), CoM offset up to 5 cm, a box-like inertia;
* L = 0 (at rest at the start, the usual case) or a spinning base;
* the rate (250-1000 Hz) and the motion: two loops of three joints on the way from the root to
  the payload's link (any three for a base payload), starting and ending at rest;
* the gyro: ideal, or white noise 0.002 rad/s plus a bias of 0.003 rad/s per axis;
* the bag format: MCAP or ``.db3`` (``rosbags``' rosbag2 writer, Humble typestore), or a ROS 1
  bag as Noetic's ``rosbag`` writes it (:func:`helpers.ros1_bags.write_noetic_bag`).

:func:`write_case_bag` simulates it (zero gravity, 1 ms steps) and writes joint_states
(positions only: the calibration fits the velocities, as from a robot that logs none) and the
gyro on the root link.  The truth is the payload the simulator carried.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Rosbag2Writer

from gauge_ros.model import FreeFloatingModel, resolve_robot
from gauge_ros.sim import FreeFloatingSim
from gauge_ros.trajectory import JointTrajectory

from .ros1_bags import HUMBLE, T0_NS, write_noetic_bag

LINKS = {  # robot -> {payload link: the joints that may move it (root to link)}
    'panda': {
        'panda_link0': ['panda_joint1', 'panda_joint2', 'panda_joint4', 'panda_joint6'],
        'panda_link4': ['panda_joint1', 'panda_joint2', 'panda_joint3', 'panda_joint4'],
        'panda_link7': ['panda_joint2', 'panda_joint4', 'panda_joint5', 'panda_joint6'],
        'panda_hand': ['panda_joint2', 'panda_joint4', 'panda_joint6', 'panda_joint7'],
    },
    'solo12': {
        'base_link': ['FL_HAA', 'FL_HFE', 'FL_KFE', 'HR_HFE'],
        'FL_LOWER_LEG': ['FL_HAA', 'FL_HFE', 'FL_KFE'],
        'HR_FOOT': ['HR_HAA', 'HR_HFE', 'HR_KFE'],
    },
}
MASS_FRACTION = {'panda': (0.04, 0.1), 'solo12': (0.06, 0.16)}  # payload / robot mass
GYRO_NOISE = 0.002  # rad/s per sample, white
GYRO_BIAS = np.array([0.003, -0.003, 0.003])  # rad/s, root-link axes


@dataclasses.dataclass(frozen=True)
class CalibrationCase:
    """One drawn case (see :func:`calibration_case`)."""

    seed: int
    robot: str
    link: str
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float]  # principal moments about the CoM, link axes
    joints: tuple[str, ...]
    amplitude: tuple[float, ...]
    rate_hz: float
    duration_s: float
    spin: tuple[float, float, float] | None
    noisy_gyro: bool
    fmt: str  # 'mcap', 'db3' or 'ros1'

    @property
    def label(self) -> str:
        """A short id for test names and tables."""
        spin = 'spin' if self.spin else 'L0'
        gyro = 'noisy' if self.noisy_gyro else 'ideal'
        return f'{self.seed}-{self.robot}-{self.link}-{self.mass:.2f}kg-{spin}-{gyro}-{self.fmt}'

    def payload_urdf(self) -> str:
        """The robot's URDF with the payload on its link: what the simulator runs."""
        (cx, cy, cz), (ix, iy, iz) = self.com, self.inertia
        extra = (
            f'<link name="true_payload"><inertial><origin xyz="{cx} {cy} {cz}" rpy="0 0 0"/>'
            f'<mass value="{self.mass}"/><inertia ixx="{ix}" ixy="0" ixz="0" iyy="{iy}" iyz="0"'
            f' izz="{iz}"/></inertial></link><joint name="true_payload_joint" type="fixed">'
            f'<parent link="{self.link}"/><child link="true_payload"/><origin xyz="0 0 0"/>'
            '</joint></robot>'
        )
        return nominal_urdf(self.robot).replace('</robot>', extra)


def nominal_urdf(robot: str) -> str:
    """The bundled URDF of ``robot`` (without any payload)."""
    return resolve_robot(robot).read_text(encoding='utf-8')


def calibration_case(seed: int, *, fmt: str | None = None, spin: bool | None = None,
                     noisy_gyro: bool | None = None) -> CalibrationCase:  # fmt: skip
    """The case of ``seed``; ``fmt``, ``spin`` and ``noisy_gyro`` fix those axes when given."""
    rng = np.random.default_rng(seed)
    robot = sorted(LINKS)[int(rng.integers(len(LINKS)))]
    links = LINKS[robot]
    link = sorted(links)[int(rng.integers(len(links)))]
    chain = links[link]
    joints = tuple(sorted(rng.choice(chain, size=3, replace=False).tolist()))
    total = FreeFloatingModel.from_urdf_string(nominal_urdf(robot)).total_mass
    mass = float(total * rng.uniform(*MASS_FRACTION[robot]))
    side = rng.uniform(0.03, 0.08, 3)  # a box's sides, m
    inertia = (
        mass
        / 12
        * np.array(
            [side[1] ** 2 + side[2] ** 2, side[0] ** 2 + side[2] ** 2, side[0] ** 2 + side[1] ** 2]
        )
    )
    spin_ = bool(rng.random() < 0.4) if spin is None else spin
    w = rng.uniform(-0.3, 0.3, 3)
    return CalibrationCase(
        seed=seed,
        robot=robot,
        link=link,
        mass=round(mass, 4),
        com=tuple(float(v) for v in np.round(rng.uniform(-0.05, 0.05, 3), 4)),
        inertia=tuple(float(v) for v in inertia),
        joints=joints,
        amplitude=tuple(float(a) for a in rng.uniform(0.35, 0.6, 3)),
        rate_hz=float(rng.choice([250.0, 500.0, 1000.0])),
        duration_s=float(rng.uniform(3.0, 4.0)),
        spin=(float(w[0]), float(w[1]), float(w[2])) if spin_ else None,
        noisy_gyro=bool(rng.random() < 0.5) if noisy_gyro is None else noisy_gyro,
        fmt=str(rng.choice(['mcap', 'db3', 'ros1'])) if fmt is None else fmt,
    )


def simulate_case(case: CalibrationCase, seed_offset: int = 0) -> Any:
    """MuJoCo run of ``case`` (another motion with ``seed_offset`` != 0: the phases change):
    the :class:`gauge_ros.sim.SimRecord` at the case's rate."""
    rng = np.random.default_rng(case.seed * 1000 + 17 + seed_offset)
    sim = FreeFloatingSim(
        case.payload_urdf(), timestep=1e-3, gravity=(0, 0, 0), base_angular_velocity=case.spin
    )
    names = list(sim.joint_names)
    q0 = np.asarray(sim.joint_positions(), dtype=float)
    T = case.duration_s
    tt = np.linspace(0.0, T, int(T * 100) + 1)
    env = np.sin(np.pi * tt / T) ** 2  # at rest at both ends
    q = np.tile(q0, (tt.size, 1))
    for j, a in zip(case.joints, case.amplitude):
        ph = rng.uniform(0, 2 * np.pi)
        q[:, names.index(j)] += a * env * np.sin(2 * np.pi * 2 * tt / T + ph)  # two loops
    traj = JointTrajectory(names, tt, q, np.gradient(q, tt, axis=0))
    sim.set_trajectory(traj)
    return sim.record(T, rate_hz=case.rate_hz)


def gyro_samples(case: CalibrationCase, rec: Any) -> np.ndarray:
    """The gyro of ``case`` at the record's samples (root-link axes)."""
    w = np.asarray(rec.base_angular_velocity, dtype=float)
    if not case.noisy_gyro:
        return w
    rng = np.random.default_rng(case.seed + 99)
    return w + GYRO_BIAS + GYRO_NOISE * rng.standard_normal(w.shape)


def write_case_bag(case: CalibrationCase, rec: Any, path: Path, root_link: str) -> Path:
    """``rec`` written in ``case.fmt`` at ``path`` (a bag directory, or ``path.bag`` for ROS 1):
    joint_states (positions only) and the gyro on ``/imu`` (frame_id ``root_link``), header
    stamps ``T0_NS + t``.  Returns the path to pass to the CLI."""
    t = HUMBLE.types
    header, stamp = t['std_msgs/msg/Header'], t['builtin_interfaces/msg/Time']
    vec, quat = t['geometry_msgs/msg/Vector3'], t['geometry_msgs/msg/Quaternion']
    gyro = gyro_samples(case, rec)
    names = list(rec.joint_names)
    plugin = StoragePlugin.SQLITE3 if case.fmt == 'db3' else StoragePlugin.MCAP
    dst = path if case.fmt != 'ros1' else path.with_name(path.name + '_rosbag2')
    with Rosbag2Writer(dst, version=9, storage_plugin=plugin) as w:
        js = w.add_connection('/joint_states', 'sensor_msgs/msg/JointState', typestore=HUMBLE)
        imu = w.add_connection('/imu', 'sensor_msgs/msg/Imu', typestore=HUMBLE)
        cov = np.zeros(9)
        for k in range(len(rec.t)):
            ns = T0_NS + int(round(rec.t[k] * 1e9))
            st = stamp(sec=ns // 10**9, nanosec=ns % 10**9)
            msg = t['sensor_msgs/msg/JointState'](
                header=header(stamp=st, frame_id=''),
                name=names,
                position=np.asarray(rec.q[k], dtype=np.float64),
                velocity=np.zeros(0),
                effort=np.zeros(0),
            )
            w.write(js, ns + 100_000, HUMBLE.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))
            g = gyro[k]
            m = t['sensor_msgs/msg/Imu'](
                header=header(stamp=st, frame_id=root_link),
                orientation=quat(x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=np.r_[-1.0, cov[1:]],
                angular_velocity=vec(x=float(g[0]), y=float(g[1]), z=float(g[2])),
                angular_velocity_covariance=cov,
                linear_acceleration=vec(x=0.0, y=0.0, z=0.0),
                linear_acceleration_covariance=np.r_[-1.0, cov[1:]],
            )
            w.write(imu, ns + 200_000, HUMBLE.serialize_cdr(m, 'sensor_msgs/msg/Imu'))
    if case.fmt != 'ros1':
        return dst
    return write_noetic_bag(dst, path.with_suffix('.bag'))

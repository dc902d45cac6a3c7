"""``gauge-ros calibrate``: inertial parameters from momentum conservation (recorded bags).

Examples::

    gauge-ros calibrate bags/run1 --urdf panda --payload-link panda_hand --out panda_cal.urdf
    gauge-ros calibrate bags/run1 bags/run2 --urdf robot.urdf --out robot_cal.urdf

With ``--payload-link`` it identifies an unknown rigid payload on that link (mass, CoM,
inertia) and writes the URDF with the payload as a new fixed link; without, corrections of
every link's inertial parameters but an anchor (Tikhonov prior towards the URDF).  It needs
joint states and an IMU (sensor_msgs/Imu) in every bag and refuses with one line when the
motion does not excite the parameters.  See docs/estimation.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gauge_ros.commands._common import load_model
from gauge_ros.errors import BadInputError, GaugeRosError

if TYPE_CHECKING:
    from gauge_ros.estimation.calibration import CalibrationData
    from gauge_ros.io import BagReader
    from gauge_ros.model import FreeFloatingModel

NAME = 'calibrate'
HELP = 'identify a payload or link inertial parameters from bags (momentum conservation)'


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add ``gauge-ros calibrate``'s arguments to ``p``."""
    p.add_argument('bags', nargs='+', metavar='BAG', help='bag directories or .mcap files')
    p.add_argument('--urdf', required=True, metavar='FILE|NAME', help='the nominal robot')
    p.add_argument('--out', required=True, metavar='FILE', help='calibrated URDF to write')
    p.add_argument(
        '--payload-link', metavar='LINK', default=None, help='identify a payload on LINK'
    )
    p.add_argument('--joint-topic', default=None, metavar='TOPIC', help='joint states topic')
    p.add_argument('--imu-topic', default=None, metavar='TOPIC', help='IMU topic')
    p.add_argument(
        '--imu-link',
        default=None,
        metavar='LINK',
        help="link the IMU is on, fixed to the root link (default: the messages' frame_id "
        'when it names a link, else the root link)',
    )
    p.add_argument(
        '--gyro-bias',
        nargs=3,
        type=float,
        default=(0.0, 0.0, 0.0),
        metavar=('X', 'Y', 'Z'),
        help='gyro bias in IMU axes, rad/s, where the fit starts (default 0)',
    )
    p.add_argument(
        '--fixed-bias',
        action='store_true',
        help='hold the gyro bias at --gyro-bias instead of fitting one per bag',
    )
    p.add_argument(
        '--prior',
        type=float,
        default=0.5,
        help='without --payload-link: relative prior size of the link corrections (0.5)',
    )
    p.add_argument(
        '--anchor-link',
        default=None,
        metavar='LINK',
        help='without --payload-link: the link held at its URDF values (default: the root)',
    )
    p.add_argument(
        '--total-mass',
        type=float,
        default=None,
        metavar='KG',
        help='without --payload-link: the weighed total mass to hold (default: free)',
    )


VELOCITY_WINDOW, VELOCITY_ORDER = 9, 4
"""The centred polynomial fit of joint velocities from positions (a bag without velocities)."""


def _imu_series(reader: BagReader, topic: str) -> tuple[np.ndarray, np.ndarray, str]:
    from gauge_ros.io.serde import deserialize  # noqa: PLC0415 - CLI start-up: loaded when run

    ts, ws = [], []
    frame = ''
    for rec in reader.messages(topic):
        try:
            m = deserialize(rec.data, rec.msgtype)
        except GaugeRosError:
            continue
        w = (m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z)
        st = (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec) or rec.log_time
        if np.isfinite(w).all():
            frame = frame or str(m.header.frame_id)
            ts.append(int(st))
            ws.append(w)
    t = np.asarray(ts, dtype=np.int64)
    order = np.argsort(t, kind='stable')
    return t[order], np.asarray(ws, dtype=float).reshape(-1, 3)[order], frame


def _links(model: FreeFloatingModel) -> set[str]:
    import pinocchio as pin  # noqa: PLC0415 - pinocchio: ~0.5 s import, paid when a model is built

    return {f.name for f in model.pin_model.frames if f.type == pin.FrameType.BODY}


def _run_data(
    path: str, args: argparse.Namespace, model: FreeFloatingModel
) -> tuple[CalibrationData, list[str]]:
    """One bag as a calibration run, and the lines to print about it."""
    from gauge_ros.estimation.calibration import CalibrationData  # noqa: PLC0415 - CLI start-up: loaded when run
    from gauge_ros.estimation.fusion import imu_rotation  # noqa: PLC0415 - CLI start-up: loaded when run
    from gauge_ros.estimation.gaps import GapMonitor  # noqa: PLC0415 - CLI start-up: loaded when run
    from gauge_ros.estimation.velocity import polynomial_velocity  # noqa: PLC0415 - CLI start-up: loaded when run
    from gauge_ros.io import open_bag  # noqa: PLC0415 - CLI start-up: loaded when run
    from gauge_ros.replay.inputs import IMU, JOINT_STATE, pick_topic  # noqa: PLC0415 - CLI start-up: loaded when run
    from gauge_ros.replay.joint_samples import joint_samples  # noqa: PLC0415 - CLI start-up: loaded when run

    with open_bag(path) as reader:
        jt = pick_topic(reader, args.joint_topic, JOINT_STATE, 'joint_states', 'joint state')
        it = pick_topic(reader, args.imu_topic, IMU, 'imu', 'IMU', required=False)
        if not it:
            raise BadInputError(f'{path}: no IMU (sensor_msgs/Imu) topic: cannot calibrate')
        js = joint_samples(reader, jt, model)
        ti, wi, frame = _imu_series(reader, it)
    if ti.size < 20:
        raise BadInputError(f'{path}: only {ti.size} usable IMU samples on {it}')
    t = (js.stamp_ns - js.stamp_ns[0]) * 1e-9
    q, qdot = js.q, js.qdot
    if qdot is None:  # order 4: an order-2 fit's q''' h^2 bias moves the payload's CoM by cm
        q, qdot = polynomial_velocity(t, js.q, window=VELOCITY_WINDOW, order=VELOCITY_ORDER)
    tim = (ti - js.stamp_ns[0]) * 1e-9
    inside = (t >= tim[0]) & (t <= tim[-1])
    if inside.sum() < 20:
        raise BadInputError(f'{path}: the IMU and joint-state stamps hardly overlap')
    gyro = np.stack([np.interp(t[inside], tim, wi[:, a]) for a in range(3)], axis=1)
    imu_link = args.imu_link or (frame if frame in _links(model) else '')
    R_ri = imu_rotation(model, imu_link) if imu_link else np.eye(3)
    data = CalibrationData(
        t[inside], q[inside], qdot[inside], gyro, R_ri, np.asarray(args.gyro_bias, dtype=float)
    )
    vel = 'measured velocities' if js.qdot is not None else 'velocities fitted from positions'
    lines = [
        f'{path}: {int(inside.sum())} samples of {jt} ({vel}), IMU {it} '
        f'(frame {imu_link or model.root_link})'
    ]
    lines += [f'{path}: {w}' for w in js.warnings]
    gaps = GapMonitor()
    for tk in t:
        gaps.push(float(tk))
    if gaps.report().gaps:
        lines.append(f'{path}: {gaps.report().line()} (integrated across)')
    return data, lines


def run(args: argparse.Namespace) -> int:
    """Calibrate from the bags of ``args``, write the URDF, print the fit; returns 0."""
    from gauge_ros.estimation import calibration as cal  # noqa: PLC0415 - CLI start-up: loaded when run

    model, path = load_model(args.urdf, None)
    runs = []
    for b in args.bags:
        data, info = _run_data(b, args, model)
        runs.append(data)
        for ln in info:
            print(ln)
    xml = Path(path).read_text(encoding='utf-8')
    if args.payload_link:
        fit = cal.identify_payload(
            model, runs, args.payload_link, estimate_bias=not args.fixed_bias
        )
        out_xml = cal.urdf_with_payload(xml, fit)
        lines = fit.lines()
    else:
        lfit = cal.identify_links(
            model,
            runs,
            prior=args.prior,
            total_mass=args.total_mass,
            anchor=args.anchor_link,
            estimate_bias=not args.fixed_bias,
        )
        out_xml = cal.urdf_with_link_corrections(xml, lfit)
        lines = lfit.lines()
    from gauge_ros.model import FreeFloatingModel  # noqa: PLC0415 - CLI start-up: loaded when run

    FreeFloatingModel.from_urdf_string(out_xml)  # the written URDF must build
    try:
        Path(args.out).write_text(out_xml, encoding='utf-8')
    except OSError as exc:
        raise BadInputError(f'cannot write {args.out}: {exc.strerror or exc}') from None
    for ln in lines:
        print(ln)
    print(f'wrote {args.out}')
    return 0

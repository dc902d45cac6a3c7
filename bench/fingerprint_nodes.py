r"""Fingerprint of the live nodes: sha256 per published topic and of the declared parameters.

Runs the sim, gauge (joint_states and shape_state input), shape_estimator and planner nodes
in this process, deterministically: no executor spins the sim (its loop's body, one step and
one publish, is called here), the samples are fed to the subscription callbacks in a fixed
order, every ``Publisher.publish`` is captured (the repr of the message: exact floats; the CDR
bytes carry uninitialised padding), wall-clock fields are
left out (diagnostics rates and lags, ``planning_time``; the gauge node's monitor clock is a
counter).  Live parameters are set mid-run, and the reasons of rejected values and the
start-up errors of bad overrides are hashed too.  DDS stays on this machine
(:func:`gauge_ros.rosenv.isolated_env`).

Usage (compare the outputs byte for byte)::

    cd /work/base && PYTHONPATH=/work/base /work/main/.venv/bin/python \
        /work/wt/nodes/bench/fingerprint_nodes.py > /tmp/base.txt
    cd WT && PYTHONPATH=WT /work/main/.venv/bin/python bench/fingerprint_nodes.py > /tmp/wt.txt
    diff /tmp/base.txt /tmp/wt.txt   # the base output: /work/fp/nodes_base.txt

``-v`` also prints the lines behind the ``log`` hash (parameter results, diagnostics values).
"""

from __future__ import annotations

import hashlib
import itertools
import math
import shutil
import sys
import tempfile
import types
from collections import defaultdict
from pathlib import Path

import rclpy
import rclpy.publisher
from geometry_msgs.msg import Quaternion, QuaternionStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu, JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

import gauge_ros
from gauge_ros.model.robots import resolve_robot
from gauge_ros.nodes import gauge_node as gauge_mod
from gauge_ros.nodes.gauge_node import GaugeNode
from gauge_ros.nodes.logger import LoggerNode
from gauge_ros.nodes.planner import PlannerNode
from gauge_ros.nodes.shape_estimator import ShapeEstimatorNode
from gauge_ros.nodes.sim_node import SimNode
from gauge_ros.rosenv import isolated_env
from gauge_ros_interfaces.msg import ShapeState
from gauge_ros_interfaces.srv import PlanAttitude

STEPS = 240  # sim publish periods (publish_rate 500 Hz: 0.48 s)
CAPTURE: dict[str, list[bytes]] = defaultdict(list)  # repr of every message, by topic
RAW: dict[str, list[bytes]] = defaultdict(list)  # the serialized messages (to feed them on)
_ORIG_PUBLISH = rclpy.publisher.Publisher.publish
TMP = tempfile.mkdtemp(prefix='gauge_ros_fp_')


def _publish(self, msg):
    # repr, not the CDR bytes: rclpy leaves the CDR alignment padding uninitialised
    if isinstance(msg, bytes):
        data, msg = msg, deserialize_message(msg, self.msg_type)
    else:
        data = serialize_message(msg)
    CAPTURE[self.topic_name].append(repr(msg).encode())
    RAW[self.topic_name].append(data)
    return _ORIG_PUBLISH(self, msg)


def _digest(chunks) -> str:
    h = hashlib.sha256()
    for c in chunks:
        h.update(len(c).to_bytes(8, 'little'))
        h.update(c)
    return h.hexdigest()


def _params_digest(node) -> tuple[str, list[str]]:
    """sha256 of the declared parameters (order, name, value, descriptor, spec) and lines."""
    lines = []
    for name, p in node._parameters.items():
        d = node.describe_parameter(name)
        lines.append(f'{name} {p.type_.name} {p.value!r} {d!r}')
    reg = getattr(node, '_gauge_ros_params', None)
    if reg is not None:
        for name, s in reg.specs.items():
            lines.append(
                f'spec {name} {s.kind} ro={s.read_only} range={s.range!r} '
                f'choices={s.choices!r} check={s.check is not None} '
                f'live={s.on_change is not None} list={s.list_kind!r}'
            )
    lines = [x.replace(TMP, 'TMP') for x in lines]
    return _digest(x.encode() for x in lines), lines


def _bad_value(spec):
    """A value each check of ``spec`` refuses (several where it has several)."""
    out = []
    if spec.range is not None:
        lo, hi = spec.range
        out.append(hi * 2 + 1 if spec.kind == 'float' else int(hi) * 2 + 1)
        out.append(lo - 1.0 if spec.kind == 'float' else int(lo) - 1)
    if spec.kind == 'float':
        out.append(math.nan)
    if spec.choices is not None:
        out.append('bogus')
    if spec.check is not None:
        out.append(
            {'str': '', 'list': [1.0] if spec.list_kind == 'double' else ['x=y=z']}.get(
                spec.kind, 'x'
            )
        )
    if spec.read_only:
        out.append({'bool': True, 'int': 1, 'float': 1.0, 'str': 'x', 'list': []}[spec.kind])
    return out


def _rejections(node) -> list[str]:
    """The SetParametersResult reasons of refused values, by parameter."""
    reg = node._gauge_ros_params
    lines = []
    for name, spec in list(reg.specs.items()):
        for v in _bad_value(spec):
            if spec.kind == 'list' and v == []:
                ptype = Parameter.Type.STRING_ARRAY
                v = ['x']
                r = node.set_parameters([Parameter(name, ptype, v)])[0]
            else:
                r = node.set_parameters([Parameter(name, value=v)])[0]
            lines.append(f'{name}={v!r}: {r.successful} {r.reason}')
    return lines


def _startup_errors(ctx, cls, overrides_list) -> list[str]:
    lines = []
    for k, v in overrides_list:
        try:
            n = cls(context=ctx, parameter_overrides=[Parameter(k, value=v)])
        except Exception as exc:
            lines.append(f'{cls.__name__} {k}={v!r}: {type(exc).__name__}: {exc}')
        else:
            lines.append(f'{cls.__name__} {k}={v!r}: accepted')
            n.destroy_node()
    return lines


def _set(node, **kw):
    out = []
    for k, v in kw.items():
        r = node.set_parameters([Parameter(k.replace('__', '.'), value=v)])[0]
        out.append(f'{node.get_name()} {k}={v!r}: {r.successful} {r.reason}')
    return out


def main() -> int:
    """Run the sequence, print one line per hash."""
    rclpy.publisher.Publisher.publish = _publish
    rclpy.publisher.Publisher.get_subscription_count = lambda self: 1
    counter = itertools.count()
    gauge_mod.time = types.SimpleNamespace(monotonic=lambda: 1000.0 + 0.003 * next(counter))

    cat = Path(resolve_robot('falling_cat')).read_text()
    out: list[str] = []
    log: list[str] = []
    tmp = Path(TMP)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        sim = SimNode(
            context=ctx,
            parameter_overrides=[
                Parameter('robot', value='falling_cat'),
                Parameter('publish_rate', value=500.0),
                Parameter('base_angular_velocity', value=[0.0, 0.0, 0.05]),
            ],
        )
        gauge = GaugeNode(
            context=ctx,
            parameter_overrides=[
                Parameter('robot_description', value=cat),
                Parameter('monitor_rate', value=100),
            ],
        )
        gauge._imu_publisher_count = lambda: 1
        gauge_latch = GaugeNode(
            context=ctx,
            parameter_overrides=[
                Parameter('robot_description', value=cat),
                Parameter('imu_mode', value='latch'),
            ],
            node_name='gauge_latch',
        )
        gauge_latch._imu_publisher_count = lambda: 1
        gauge_ss = GaugeNode(
            context=ctx,
            parameter_overrides=[Parameter('input', value='shape_state')],
            node_name='gauge_ss',
        )
        gauge_ss._imu_publisher_count = lambda: 0
        est = ShapeEstimatorNode(
            context=ctx, parameter_overrides=[Parameter('robot_description', value=cat)]
        )
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(est)
        names = list(sim.names)
        traj = JointTrajectory(joint_names=names)
        for k, t in enumerate((0.1, 0.25, 0.4)):
            pt = JointTrajectoryPoint(
                positions=[0.3 * (-1) ** k + 0.1 * i for i in range(len(names))],
                velocities=[0.0] * len(names),
            )
            pt.time_from_start.nanosec = int(t * 1e9)
            traj.points.append(pt)
        sim._on_trajectory(traj)
        seen = defaultdict(int)

        def fresh(topic):
            msgs = RAW[topic][seen[topic] :]
            seen[topic] = len(RAW[topic])
            return msgs

        for k in range(STEPS):
            if k == STEPS // 3:
                log += _set(gauge, aux_rate=50, odom_frame='odom2', monitor_rate=5.0)
                log += _set(gauge, imu_wait=3, imu_reorder_window=0.05, imu_max_offset=0.002)
                log += _set(
                    gauge, tf_rate=20.0, frame_prefix='p/', angular_momentum=[0.0, 0.0, 0.01]
                )
                log += _set(gauge_latch, publish_gauge_state=False, publish_tf=False)
                log += _set(est, max_rate=100.0, publish_bodies=False, tf_rate=0.0)
                log += _set(est, ignore_joints=['gripper'])
                log += _set(sim, clock_rate=50.0, world_frame='w2', tf_rate=25.0)
                log += _set(sim, frame_prefix='t2/', real_time_factor=0.0)
                log += _set(gauge_ss, diagnostics_period=0.0, max_gap=0.001, expected_rate=400.0)
                ex.spin_once(timeout_sec=0.05)  # the shape estimator's model rebuild
                ex.spin_once(timeout_sec=0.0)
            if k == 2 * STEPS // 3:
                log += _set(gauge_latch, publish_gauge_state=True, publish_tf=True)
                log += _set(est, publish_bodies=True, max_rate=0.0)
                log += _set(gauge, aux_rate=0.0, angular_momentum=[])
                # a model rebuild with a joint held: the latch node's mapper skips spine_yaw
                log += _set(gauge_latch, ignore_joints=['gripper'], fixed_joints=['spine_yaw=0.1'])
                gauge_latch.models._rebuild_once()
            with sim.lock:
                sim.sim.step(sim.steps_per_pub)
            sim._publish()
            imu = [deserialize_message(b, Imu) for b in fresh('/imu')]
            js = [deserialize_message(b, JointState) for b in fresh('/joint_states')]
            for m in imu:
                gauge._on_imu(m)
                gauge_latch._on_imu(m)
            for m in js:
                gauge._on_joint_states(m)
                gauge_latch._on_joint_states(m)
                est._on_joint_states(m)
            for b in fresh('/shape_state'):
                gauge_ss._on_shape_state(deserialize_message(b, ShapeState))
            for b in fresh('/gauge/attitude'):
                sim.error._on_estimate(b)
        # bad input is counted, the nodes keep going
        bad = JointState(name=names, position=[math.nan] * len(names))
        bad.header.stamp.sec = 99
        gauge._on_joint_states(bad)
        est._on_joint_states(bad)
        gauge_ss._on_shape_state(ShapeState())
        # the planner: one plan, executed on joint_trajectory
        planner = PlannerNode(
            context=ctx,
            parameter_overrides=[
                Parameter('robot_description', value=cat),
                Parameter('trajectory_rate', value=40),
            ],
        )
        last_js = deserialize_message(RAW['/joint_states'][-1], JointState)
        planner._on_js_raw(serialize_message(last_js))
        att = QuaternionStamped()
        att.quaternion.w = 1.0
        planner._on_att_raw(serialize_message(att))
        req = PlanAttitude.Request()
        c, s = math.cos(0.15), math.sin(0.15)
        req.target_rotation = Quaternion(w=c, x=s, y=0.0, z=0.0)
        req.duration = 3.0
        req.return_to_start = True
        req.start = JointState(name=names, position=[0.0] * len(names))
        req.execute = True
        res = planner._on_plan(req, PlanAttitude.Response())
        res.planning_time = 0.0
        log.append(f'plan: {res.success} {res.message}')
        CAPTURE['plan_attitude response'].append(repr(res).encode())
        req.duration = -1.0
        res = planner._on_plan(req, PlanAttitude.Response())
        log.append(f'plan: {res.success} {res.message}')
        log += _set(planner, settle_time=1.0, tolerance=0.5, execution='action')
        log += _set(planner, use_angular_momentum=True, rest_velocity=0.01)

        logger = LoggerNode(
            context=ctx, parameter_overrides=[Parameter('bag_path', value=str(tmp / 'bag'))]
        )
        nodes = (sim, gauge, gauge_latch, gauge_ss, est, planner)
        for node in nodes:
            d = node.diag
            vals = dict(d.values.items())
            log.append(
                f'diag {node.get_name()}: good={d.good} counts={sorted(d.counts.items())} '
                f'values={sorted(vals.items())} waiting={d.waiting!r} hw={d.hardware_id!r}'
            )
        live = {
            'gauge': [
                'aux_dt_ns',
                'monitor_rate',
                'odom_frame',
                'publish_state',
                'L0',
            ],
            'sim': ['rtf', 'clock_rate', 'clock_every', 'world_frame'],
            'planner': [
                'rate_hz',
                'settle_time',
                'feedback_rate',
                'use_L',
                'min_drift',
                'rest_velocity',
                'execution',
                'tolerance_rad',
                'max_corrections',
                'correction_duration',
                'measure',
                'objective',
                'correction_objective',
                'path_tolerance',
                'goal_tolerance',
                'goal_time_tolerance',
                'server_timeout',
                'controllers',
            ],
            'shape_estimator': ['min_dt_ns', 'publish_bodies'],
        }
        for node in nodes:
            for a in live.get(node.get_name(), ()):
                log.append(f'attr {node.get_name()}.{a} = {getattr(node, a)!r}')
        fjt = sim.fjt
        for a in (
            'allow_partial',
            'monitor_rate',
            'path_tol',
            'goal_tol',
            'stopped_vel',
            'goal_time',
            'joints',
        ):
            log.append(f'attr sim.fjt.{a} = {getattr(fjt, a)!r}')
        log += _set(
            sim,
            allow_partial_joints_goal=True,
            action_monitor_rate=30,
            constraints__goal=0.1,
            constraints__goal_time=2.0,
        )
        for a in ('allow_partial', 'monitor_rate', 'goal_tol', 'goal_time'):
            log.append(f'attr sim.fjt.{a} = {getattr(fjt, a)!r}')
        for a in ('expected_rate', 'rate_tolerance', 'max_stamp_lag', 'max_gap', 'max_gap_ns'):
            log.append(f'attr gauge_ss.diag.input.{a} = {getattr(gauge_ss.diag.input, a)!r}')
        log.append(f'attr gauge.imu = {gauge.imu.wait} {gauge.imu.reorder_window_ns}')
        log.append(f'attr gauge.imu.max_offset_ns = {gauge.imu.max_offset_ns}')

        for node in (*nodes, logger):
            digest, lines = _params_digest(node)
            out.append(f'params {node.get_name():16s} {len(lines):3d} {digest}')
            rej = _rejections(node)
            out.append(
                f'rejects {node.get_name():15s} {len(rej):3d} {_digest(r.encode() for r in rej)}'
            )
            log += rej
        log += _startup_errors(
            ctx,
            GaugeNode,
            [
                ('imu_mode', 'bogus'),
                ('gyro_noise_density', -1.0),
                ('imu_rate', 10),
                ('odom_frame', ' '),
                ('angular_momentum', [1.0, 2.0]),
                ('fixed_joints', ['a=b']),
                ('use_imu', 'yes'),
            ],
        )
        log += _startup_errors(ctx, ShapeEstimatorNode, [('max_rate', -1.0)])
        log += _startup_errors(
            ctx,
            SimNode,
            [('robot', ''), ('payload', 'x'), ('timestep', 0.0), ('gravity', [0.0])],
        )
        log += _startup_errors(
            ctx, PlannerNode, [('controllers', ['a', 'a']), ('objective', 'x'), ('tolerance', 200)]
        )
        for topic in sorted(CAPTURE):
            if topic in ('/diagnostics', '/parameter_events', '/rosout', '/tf_static'):
                continue  # wall-clock stamps and rates (the diagnostics values are in 'log')
            out.append(f'topic {topic:28s} {len(CAPTURE[topic]):5d} {_digest(CAPTURE[topic])}')
        root = str(Path(gauge_ros.__file__).resolve().parents[1])  # the checkout's own path
        log = [x.replace(root, 'ROOT') for x in log]
        out.append(f'log {len(log):3d} {_digest(x.encode() for x in log)}')
        for node in (*nodes, logger):
            node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
        shutil.rmtree(TMP, ignore_errors=True)
    print('\n'.join(out))
    if '-v' in sys.argv:
        print('\n'.join(log))
    return 0


if __name__ == '__main__':
    with isolated_env(prefix='gauge_ros_fp_'):
        raise SystemExit(main())

"""``replay --midpoints causal --imu fuse|latch``: the live gauge node's imu stage
(:class:`gauge_ros.estimation.imu_stream.ImuStage`) over a bag's joint_states and imu in log
order, against MuJoCo (zero gravity, a tumbling base, a noisy biased gyro), a third-party
reader (rosbags) driving the stage by hand, and the gauge node itself with the bag played
into it (issue 12, "live equals offline" with an IMU)."""

import subprocess
import sys

import numpy as np
import pytest
from helpers.imu_bags import T0_NS, sim_imu_bag
from helpers.play import attitude_probe, play, quat_rows, spin_while
from helpers.sim_bags import sim_joint_bag
from rclpy.parameter import Parameter
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from gauge_ros.estimation.imu_stream import HOLD, PUBLISH, SKIP, ImuStage
from gauge_ros.estimation.joints import JointStateMapper
from gauge_ros.estimation.stream import JointStateStream
from gauge_ros.gauge import so3
from gauge_ros.gauge.attitude import AttitudeIntegrator
from gauge_ros.io import BagWriter, open_bag
from gauge_ros.io.cdr import decode_header_stamp
from gauge_ros.model import FreeFloatingModel, resolve_robot
from gauge_ros.nodes.convert import stamp_to_ns
from gauge_ros.nodes.gauge_node import GaugeNode
from gauge_ros.replay import ReplayOptions, replay

#: what sim_imu_bag(bad=True) puts in, kind by kind (as the node counts)
BAD = {'imu_nan': 1, 'stamp_repeated': 1}


@pytest.fixture(scope='module')
def imu_run(tmp_path_factory):
    bag = tmp_path_factory.mktemp('causal_imu') / 'imu_run'
    stamps, R = sim_imu_bag(bag, bad=True)
    return bag, stamps, R


def _truth_error_deg(res, stamps, R):
    """Largest angle (deg) between the replayed attitude and MuJoCo's, both relative to the
    first replayed sample."""
    index = {int(s): k for k, s in enumerate(stamps)}
    ks = [index[int(s)] for s in res.stamp_ns]
    Rt = np.einsum('ji,njk->nik', R[ks[0]], R[ks])
    Re = np.einsum('ji,njk->nik', res.R[0], res.R)
    return max(np.degrees(so3.angle_between(a, b)) for a, b in zip(Rt, Re))


def test_causal_fuse_and_latch_follow_mujoco_and_count_like_the_node(imu_run):
    bag, stamps, R = imu_run
    res = {
        m: replay(bag, ReplayOptions(imu=m, midpoints='causal'), progress=False)
        for m in ('fuse', 'latch')
    }
    res['off'] = replay(bag, ReplayOptions(imu='off', midpoints='causal'), progress=False)
    err = {m: _truth_error_deg(r, stamps, R) for m, r in res.items()}
    print(f'causal replay vs MuJoCo, max attitude error (deg): {err}')
    for m, r in res.items():
        assert r.imu_mode == m
        want = dict(BAD) if m != 'off' else {'stamp_repeated': 1}
        assert r.skipped == want, (m, r.skipped)
    # fuse: every joint sample but the first (held until the first gyro sample sets L)
    assert res['fuse'].stamp_ns.tolist() == stamps[1:].tolist()
    # latch: 20 joint samples wait for an imu sample stamped like one (the imu lies 1 ms off),
    # then the nearest within 5 ms sets L; the waiting samples are not integrated
    assert res['latch'].stamp_ns.tolist() == stamps[20:].tolist()
    assert res['off'].stamp_ns.tolist() == stamps.tolist()
    fu = res['fuse'].fusion
    assert fu is not None and fu.updates >= len(stamps) - 3 and fu.dropped == 0
    assert res['fuse'].imu_topic == '/imu' and res['latch'].fusion is None
    # L != 0: off is far off; the filter beats the one-sample latch (noise and bias in L)
    assert err['off'] > 10.0
    assert err['fuse'] < 0.5 * err['latch'], err
    assert err['fuse'] < 0.3, err


def _rosbags_messages(bag):
    """The bag's joint_states and imu as rosbags reads them (its own decoder), in its log
    order: (topic, log ns, header stamp ns, message)."""
    out = []
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic in ('/joint_states', '/imu')]
        for conn, log_ns, raw in reader.messages(connections=conns):
            m = reader.deserialize(raw, conn.msgtype)
            st = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            out.append((conn.topic, log_ns, st, m))
    return out


def _stage_by_hand(messages, mode, **options):
    """The joint path and the imu stage driven by hand over ``messages`` in the given order:
    ({published stamp: wxyz}, counts per kind, the stage); ``options``: ImuStage's."""
    model = FreeFloatingModel.from_urdf_string(resolve_robot('falling_cat').read_text())
    now = [0]
    stream = JointStateStream(lambda: now[0])
    stream.set_model(model, JointStateMapper(model))
    stage = ImuStage(stream.integrator, mode, lambda: True, **options)
    stage.set_model(model)
    got = {}
    for topic, log_ns, st, m in messages:
        now[0] = log_ns
        if topic == '/imu':
            av = m.angular_velocity
            stage.imu(st, [av.x, av.y, av.z], m.header.frame_id, lambda: now[0])
            continue
        out = stream.push_imu_stage(stage, st, list(m.name), m.position, m.velocity)
        if out is not None and out[1] == PUBLISH:
            got[out[0].t_ns] = stage.quaternion.copy()
    return got, {**stream.counts, **stage.events.counts}, stage


def test_causal_imu_is_the_stage_over_a_third_party_reader(imu_run):
    """Rosbags reads the bag (its own decoder and log order); the joint path and the imu stage
    driven by hand over those messages give the causal replay's numbers bit for bit."""
    bag, _stamps, _R = imu_run
    for mode in ('fuse', 'latch'):
        res = replay(bag, ReplayOptions(imu=mode, midpoints='causal'), progress=False)
        got, counts, _stage = _stage_by_hand(_rosbags_messages(bag), mode)
        assert sorted(got) == res.stamp_ns.tolist()
        q = np.array([got[s] for s in sorted(got)])
        assert np.degrees(so3.quat_angle(q, res.quaternion)).max() < 1e-12
        assert counts == res.skipped == BAD


def test_causal_fuse_takes_the_filter_options(imu_run):
    """``gyro_noise_density`` / ``gyro_bias_random_walk`` given to a causal replay reach the
    node's filter (the stage by hand with the same options gives the same bits); not given,
    the node's defaults (the test above)."""
    bag, _stamps, _R = imu_run
    opts = dict(gyro_noise_density=4e-4, gyro_bias_random_walk=1e-4)
    res = replay(bag, ReplayOptions(imu='fuse', midpoints='causal', **opts), progress=False)
    base = replay(bag, ReplayOptions(imu='fuse', midpoints='causal'), progress=False)
    got, _counts, _stage = _stage_by_hand(_rosbags_messages(bag), 'fuse', **opts)
    q = np.array([got[s] for s in sorted(got)])
    assert np.degrees(so3.quat_angle(q, res.quaternion)).max() < 1e-12
    assert np.degrees(so3.quat_angle(base.quaternion, res.quaternion)).max() > 1e-6


def test_causal_imu_refusals_are_one_line(imu_run, tmp_path):
    """--imu fuse|latch on a bag without an IMU topic: one line, no traceback."""
    bag = tmp_path / 'no_imu'
    sim_joint_bag(bag)
    for imu in ('fuse', 'latch'):
        r = subprocess.run(
            [sys.executable, '-m', 'gauge_ros.cli', 'replay', str(bag), '--midpoints', 'causal']
            + ['--imu', imu],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert r.returncode == 1 and 'Traceback' not in r.stderr, r.stderr
        assert r.stderr.strip().count('\n') == 0 and 'IMU' in r.stderr, r.stderr


class _ArrivalGauge:
    """A GaugeNode that records the order its joint_states and imu callbacks run in."""

    @staticmethod
    def make(ros_context, params):
        class Recording(GaugeNode):
            def __init__(self, **kw):
                self.arrivals = []
                super().__init__(**kw)

            def _on_imu(self, msg):
                self.arrivals.append(('/imu', stamp_to_ns(msg.header.stamp)))
                super()._on_imu(msg)

            def _on_joint_states(self, js):
                self.arrivals.append(('/joint_states', stamp_to_ns(js.header.stamp)))
                super()._on_joint_states(js)

        return Recording(context=ros_context, parameter_overrides=params)


PLAY_RATE = '0.2'
"""Play speed of the live test: 200 messages/s (a message every 5 ms), which the node keeps
up with unless it is kept off the CPU for longer than that.  A node behind the player takes
the ready subscriptions in creation order (imu first) and so can process an imu message
before an older joint message.  Seen on this 2-core machine: order kept for both modes at 0.25
once, lost for both at 0.25 with a load average of 8.7, at 0.2 with 5 (one or both modes)
and even at 0.1 with 5 (messages 10 ms apart: the node was kept off the CPU for longer).
The test records the arrival order and replays the bag rewritten in that order (log times
1 ns apart in arrival order, stamps and bytes as recorded: :func:`_in_arrival_order`), so the
live-vs-causal-replay comparison runs whatever the order."""


def _in_arrival_order(bag, out, arrivals):
    """``bag`` rewritten to ``out`` with its joint_states and imu messages in the order
    ``arrivals`` lists them ((topic, header stamp ns), as the node recorded them): the same
    bytes and stamps, log times 1 ns apart from the first original one, so the causal replay
    (log order) gets them in the order the node got them.  Other topics keep their times."""
    queued, others, first = {}, [], None
    with open_bag(bag) as reader:
        topics = {n: (t.type, t.offered_qos_profiles) for n, t in reader.topics.items()}
        for r in reader.messages():
            if r.topic in ('/joint_states', '/imu'):
                key = (r.topic, decode_header_stamp(r.data))
                queued.setdefault(key, []).append(r)
                first = r.log_time if first is None else min(first, r.log_time)
            else:
                others.append(r)
    assert all(r.log_time < first for r in others)
    with BagWriter(out) as w:
        for name, (msgtype, qos) in topics.items():
            w.add_topic(name, msgtype, qos_profiles=qos)
        for r in others:
            w.write(r.topic, r.data, r.log_time)
        for i, key in enumerate(arrivals):
            w.write(key[0], queued[key].pop(0).data, first + i)
    assert not any(queued.values())  # every message written once


@pytest.fixture(scope='module')
def live_run(tmp_path_factory):
    """``sim_imu_bag(gap_s=0.3, bad=True)``, written once for both modes (only read)."""
    bag = tmp_path_factory.mktemp('causal_imu_live') / 'imu_run'
    sim_imu_bag(bag, gap_s=0.3, bad=True)
    return bag


@pytest.mark.ros
@pytest.mark.parametrize('mode', ['fuse', 'latch'])
def test_live_equals_offline_with_an_imu(ros_context, tmp_path, live_run, mode):
    """Issue 12, "live equals offline" with an IMU: the bag played into the gauge node
    (imu_mode ``mode``) and replayed with ``--midpoints causal --imu mode`` in the order the
    node received the messages (recorded; see PLAY_RATE) give the same attitude at every
    stamp (1e-9 deg), the same published stamps and the same bad-input counts; so does the
    imu stage driven by hand over the messages in that order.  The causal replay of the bag
    as recorded (log order) counts the bad inputs put in (BAD)."""
    bag = live_run
    gauge = _ArrivalGauge.make(ros_context, [Parameter('imu_mode', value=mode)])
    with attitude_probe(ros_context, gauge) as (ex, got):
        spin_while(ex, play(bag, '--rate', PLAY_RATE))
        live_bad = dict(gauge.diag.counts)
        arrivals = list(gauge.arrivals)
        fu = gauge.fusion
        live_bias = None if fu is None else fu.bias.copy()
        live_final = None if fu is None else (fu.R, fu.bias, fu.angular_momentum, fu.P)
    messages = _rosbags_messages(bag)
    log_order = [(topic, st) for topic, _t, st, _m in messages]
    live = quat_rows(got)
    # the node is the stage over what it got, in the order it got it (bit for bit here) ...
    by_key = {}
    for item in messages:
        by_key.setdefault((item[0], item[2]), []).append(item)
    arrived = [by_key[key].pop(0) for key in arrivals]
    hand, hand_counts, _stage = _stage_by_hand(arrived, mode)
    assert sorted(live) == sorted(hand) and live_bad == hand_counts
    qh = np.array([hand[s] for s in sorted(hand)])
    ql = np.array([live[s] for s in sorted(hand)])
    assert float(np.degrees(so3.quat_angle(ql, qh)).max()) < 1e-9
    in_order = arrivals == log_order
    if mode == 'fuse':
        # the filter fuses in stamp order whatever the arrival order (ImuStage, late imu
        # samples): the node's filter ends where the stage over the log order (the causal
        # replay, test above) ends, bit for bit, even when the node fell behind the player
        _, _, logged = _stage_by_hand(messages, mode)
        lf = logged.fusion
        assert live_final is not None and lf is not None
        assert all(
            np.array_equal(a, b)
            for a, b in zip(live_final, (lf.R, lf.bias, lf.angular_momentum, lf.P))
        )
    # ... and the causal replay of the bag as the node got it
    print(f'{mode}: the node got the messages in log order: {in_order}')
    assert sorted(arrivals) == sorted(log_order)  # every message came
    arrival_bag = tmp_path / 'imu_run_as_received'
    _in_arrival_order(bag, arrival_bag, arrivals)
    res = replay(arrival_bag, ReplayOptions(imu=mode, midpoints='causal'), progress=False)
    assert sorted(live) == res.stamp_ns.tolist()
    ql = np.array([live[s] for s in res.stamp_ns.tolist()])
    diff = float(np.degrees(so3.quat_angle(ql, res.quaternion)).max())
    print(f'{mode}: live vs causal replay {diff:.3g} deg over {len(live)} samples; bad {live_bad}')
    assert live_bad == res.skipped
    assert diff < 1e-9
    if mode == 'fuse':
        assert np.array_equal(live_bias, res.fusion.bias[-1])
    # the bag as recorded, in log order: the bad inputs put in, counted as the node counts them
    logged = replay(bag, ReplayOptions(imu=mode, midpoints='causal'), progress=False)
    assert logged.skipped == BAD
    assert logged.stamp_ns[0] - T0_NS == (2_000_000 if mode == 'fuse' else 40_000_000)


@pytest.mark.parametrize('mode', ['latch', 'fuse'])
def test_stage_outcomes_and_a_frozen_shape_in_closed_form(mode):
    """A frozen shape (Omega = 0, I^S constant) with an ideal gyro w0 along a principal axis:
    L = R I^S w0 (eq. (31)) from the gyro, then the body turns rigidly about that axis,
    R(t) = R(t_1) exp((t - t_1) [w0]x) from the first published sample t_1.  The outcomes
    follow the module's rules: before any gyro sample the stage waits (latch: skip, fuse:
    hold), a gyro sample 1 ms off a joint sample is used after 20 joint samples (latch) or at
    once, between two joint samples (fuse)."""
    I = np.diag([0.2, 0.3, 0.4])
    w0 = np.array([0.0, 0.0, 0.5])  # a principal axis of I: omega stays w0
    stage = ImuStage(AttitudeIntegrator(), mode, lambda: True)
    dt = 2_000_000
    outcomes, first, R1, err = [], None, np.eye(3), 0.0
    for k in range(60):
        t = k * dt
        out = stage.joint(t, np.zeros(3), I)
        outcomes.append(out)
        if out == PUBLISH:
            if first is None:
                first, R1 = t, stage.attitude.copy()
            R = so3.exp((t - first) * 1e-9 * w0)
            err = max(err, so3.angle_between(R1.T @ stage.attitude, R))
        stage.imu(t + 1_000_000, w0, '', lambda: 0)
    wait = SKIP if mode == 'latch' else HOLD
    n_wait = 20 if mode == 'latch' else 1
    assert outcomes == [wait] * n_wait + [PUBLISH] * (60 - n_wait)
    assert np.allclose(stage.attitude.T @ stage.angular_momentum, I @ w0, rtol=1e-9)
    assert np.degrees(err) < 1e-9, np.degrees(err)
    assert np.degrees(so3.angle_between(R1, stage.attitude)) > 1.0  # it really turned
    assert stage.events.counts == {}

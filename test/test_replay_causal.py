"""``replay --midpoints causal``: the live gauge node's joint path
(:class:`gauge_ros.estimation.stream.JointStateStream`) over a bag's joint states in log order.

Checked against the construction of the bag (which message is bad, and how), a third-party
reader (rosbags decodes the messages, in its own log order, for a hand-driven stream), MuJoCo
(the attitude the run really had) and, for the stream itself, the closed form of a constant
gauge potential.  That it is the live node's computation is test_commands_play's
``test_live_equals_offline_*``."""

import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from helpers.sim_bags import sim_joint_bag
from helpers.sim_truth import relative_truth_quat
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from gauge_ros.errors import BadInputError
from gauge_ros.estimation.cleaning import BadSample
from gauge_ros.estimation.joints import JointStateMapper
from gauge_ros.estimation.stream import JointStateStream
from gauge_ros.gauge import so3
from gauge_ros.io import BagWriter
from gauge_ros.model import FreeFloatingModel, resolve_robot
from gauge_ros.replay import ReplayOptions, replay

#: what sim_joint_bag(bad=True, more_bad=True) puts in, kind by kind (as the node counts)
BAD = {
    'nan': 1,
    'stamp_backwards': 1,
    'stamp_repeated': 1,
    'length_mismatch': 1,
    'unknown_joint': 1,
}


@pytest.fixture(scope='module')
def bad_run(tmp_path_factory):
    bag = tmp_path_factory.mktemp('causal') / 'bad_run'
    rec = sim_joint_bag(bag, bad=True, more_bad=True)
    return bag, rec


def _angle_deg(qa, qb):
    return np.degrees(so3.quat_angle(qa, qb))


def test_causal_counts_and_samples_follow_the_bag_and_the_attitude_follows_mujoco(bad_run):
    bag, rec = bad_run
    res = replay(bag, ReplayOptions(imu='off', midpoints='causal'), progress=False)
    assert res.skipped == BAD
    assert res.ignored_joints == {'tail': 1}
    assert res.velocity_source == 'measured' and res.imu_mode == 'off'
    assert any('tail' in w for w in res.warnings)
    # every sample of the run, in order; sample 350 has no stamp: its log time (0.1 ms later)
    t0 = 1_700_000_000_000_000_000
    want = t0 + np.round(rec.t * 1e9).astype(np.int64)
    want[350] += 100_000
    assert res.stamp_ns.tolist() == want.tolist()
    assert np.array_equal(res.log_ns, t0 + np.round(rec.t * 1e9).astype(np.int64) + 100_000)
    # the attitude the robot had (MuJoCo), relative to the first sample
    ref = relative_truth_quat(rec)
    assert _angle_deg(ref[-1:], np.array([[1.0, 0, 0, 0]]))[0] > 10.0  # it really turned
    err = _angle_deg(res.quaternion, ref)
    print(f'causal replay vs MuJoCo: max {err.max():.3g} deg')
    assert err.max() < 0.05
    # R and the quaternion are the same attitude; the quaternion rows are sign-continuous
    assert _angle_deg(so3.quat_from_matrix(res.R), res.quaternion).max() < 1e-9
    assert (np.sum(res.quaternion[1:] * res.quaternion[:-1], axis=1) > 0).all()
    # omega = -Omega at L = 0 (eq. (35))
    assert np.array_equal(res.omega, -res.Omega)


def test_causal_equals_the_stream_run_by_hand_on_messages_read_by_rosbags(bad_run):
    """Rosbags (a third-party reader) decodes the messages, in its log order; a fresh
    JointStateStream is driven by hand: the same attitudes, bit for bit, and counts."""
    bag, _rec = bad_run
    res = replay(bag, ReplayOptions(imu='off', midpoints='causal'), progress=False)
    with AnyReader([bag]) as reader:
        msgs = [
            (c.topic, t, reader.deserialize(raw, c.msgtype))
            for c, t, raw in reader.messages(connections=reader.connections)
        ]
    xml = next(m.data for topic, _t, m in msgs if topic == '/robot_description')
    model = FreeFloatingModel.from_urdf_string(xml)
    now = [0]
    stream = JointStateStream(lambda: now[0])
    stream.set_model(model, JointStateMapper(model))
    stamps, quats = [], []
    for topic, t, m in msgs:
        if topic != '/joint_states':
            continue
        now[0] = t
        s = stream.push(
            m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.name, m.position, m.velocity
        )
        if s is not None:
            stamps.append(s.t_ns)
            quats.append(stream.integrator.quaternion)
    assert stream.counts == BAD == res.skipped
    assert stamps == res.stamp_ns.tolist()
    quats = np.array(quats)
    sign = np.sign(np.sum(quats * res.quaternion, axis=1))[:, None]
    assert np.array_equal(quats * sign, res.quaternion)


def test_causal_cli_writes_the_csv_and_reports_the_counts(bad_run, tmp_path):
    bag, rec = bad_run
    out = tmp_path / 'att.csv'
    cmd = [sys.executable, '-m', 'gauge_ros.cli', 'replay', str(bag), '--no-progress']
    r = subprocess.run(
        [*cmd, '--midpoints', 'causal', '--imu', 'off', '--csv', str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    kinds = ', '.join(f'{k}={v}' for k, v in sorted(BAD.items()))
    assert f'skipped 5 joint-state samples ({kinds})' in r.stderr
    rows = np.loadtxt(out, delimiter=',', skiprows=1)
    res = replay(bag, ReplayOptions(imu='off', midpoints='causal'), progress=False)
    assert rows.shape[0] == res.n_samples == len(rec.t)
    assert np.allclose(rows[:, 1:5], res.quaternion, atol=1e-9)
    h = subprocess.run([*cmd, '--help'], capture_output=True, text=True, timeout=120)
    assert 'causal (what the live gauge node computes' in ' '.join(h.stdout.split())


def test_causal_imu_modes_need_an_imu_topic_and_use_it_by_default(bad_run, tmp_path):
    """Without an IMU topic --imu fuse|latch is refused in one line; with one, the default
    --imu is fuse (the node's imu stage, test_replay_causal_imu) and --imu off is L = 0."""
    bag, _rec = bad_run
    for imu in ('latch', 'fuse'):
        with pytest.raises(BadInputError, match='IMU'):
            replay(bag, ReplayOptions(imu=imu, midpoints='causal'), progress=False)
    choices = 'connection, exact, spline, causal'
    with pytest.raises(BadInputError, match=f'--midpoints must be one of {choices}'):
        replay(bag, ReplayOptions(midpoints='live'), progress=False)
    # a bag with an IMU topic: the default --imu uses it
    imu_bag = tmp_path / 'with_imu'
    with BagWriter(imu_bag) as w:
        w.add_topic('/robot_description', 'std_msgs/msg/String')
        w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        w.add_topic('/imu', 'sensor_msgs/msg/Imu')
        w.write_message(
            '/robot_description', String(data=resolve_robot('falling_cat').read_text()), 1
        )
        for k in range(1, 4):
            js = JointState(name=['spine_pitch', 'spine_yaw'], position=[0.0, 0.0])
            js.header.stamp.sec = k
            w.write_message('/joint_states', js, k * 10**9)
            w.write_message('/imu', Imu(), k * 10**9)
    r = subprocess.run(
        [sys.executable, '-m', 'gauge_ros.cli', 'replay', str(imu_bag), '--midpoints', 'causal'],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0 and 'Traceback' not in r.stderr, r.stderr
    # fuse: the first joint sample comes before any gyro sample (held, not published); the
    # gyro (stamp 0: its log time, 1 s) then sets L = I^S omega = 0 at rest
    fused = replay(imu_bag, ReplayOptions(midpoints='causal'), progress=False)
    assert fused.imu_mode == 'fuse' and fused.stamp_ns.tolist() == [2 * 10**9, 3 * 10**9]
    # three gyro samples: the first sets L, the other two update the filter
    assert fused.fusion is not None and fused.fusion.updates == 2
    assert np.allclose(fused.angular_momentum, 0.0, atol=1e-12)
    ok = replay(imu_bag, ReplayOptions(imu='off', midpoints='causal'), progress=False)
    assert ok.n_samples == 3 and ok.velocity_source == 'differentiated positions'
    assert ok.imu_mode == 'off'


class _ConstantGauge:
    """A model whose gauge potential is constant: Omega = w, I^S = diag(1, 2, 3)."""

    joint_names = ('a',)
    ignore_joints = ()

    def __init__(self, w):
        self.w = np.asarray(w, dtype=float)

    def neutral(self):
        return np.zeros(1)

    def gauge_terms(self, q, qdot):
        if not np.isfinite(q).all():
            raise AssertionError('the mapper lets no NaN through')
        return SimpleNamespace(Omega=self.w, locked_inertia=np.diag([1.0, 2.0, 3.0]))


def test_stream_at_constant_omega_is_the_closed_form_and_counts_each_kind():
    """Omega = -Omega (eq. (35)) constant: R(t) = exp(-[Omega]x t), which RKMK4 gets to
    rounding; the bad kinds land in ``counts`` and leave the integral untouched."""
    w = np.array([0.3, -0.2, 0.5])
    model = _ConstantGauge(w)
    clock = [0]
    stream = JointStateStream(lambda: clock[0])
    assert stream.push(5, ['a'], [0.0]) is None  # no model yet
    assert stream.counts == {'no_robot_description': 1}
    with pytest.raises(BadSample):
        stream.sample(5, ['a'], [0.0])
    stream.set_model(model, JointStateMapper(model))
    t_ns = [10**9 + 2_000_000 * k for k in range(200)]
    for k, t in enumerate(t_ns):
        assert stream.push(t, ['a'], [0.01 * k]).t_ns == t  # no velocities: differentiated
        if k == 50:
            stream.push(t, ['a'], [0.0])  # repeated
            stream.push(t - 1, ['a'], [0.0])  # backwards
            stream.push(t + 1, ['a'], [float('nan')])
            stream.push(t + 1, ['a', 'a'], [0.0, 0.0])  # repeated names
            stream.push(t + 1, ['a'], [0.0, 1.0])  # 1 name, 2 positions
    assert stream.counts == {
        'no_robot_description': 1,
        'stamp_repeated': 1,
        'stamp_backwards': 1,
        'nan': 1,
        'length_mismatch': 2,
    }
    T = (t_ns[-1] - t_ns[0]) * 1e-9
    R = so3.exp(-w * T)
    assert np.abs(stream.integrator.R - R).max() < 1e-13
    # a message stamped 0 takes the clock
    clock[0] = t_ns[-1] + 5
    assert stream.push(0, ['a'], [0.0]).t_ns == t_ns[-1] + 5
    # L != 0: the stream hands I^S to the integrator (eq. (31)); reset forgets the history
    stream.reset()
    stream.integrator.set_angular_momentum([0.0, 0.0, 1e-3])
    for t in t_ns[:3]:
        stream.push(t, ['a'], [0.0])
    assert stream.integrator.n_samples == 3 and 'bad_input' not in stream.counts

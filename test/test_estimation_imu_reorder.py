"""imu samples that arrive after later joint samples are fused in stamp order
(:class:`gauge_ros.estimation.imu_stream.ImuStage`, module docstring): the filter's state is a
function of the stamps, not of the arrival order, bit for bit.

The stream is synthetic but physically consistent: a body with a changing locked inertia
I^S(t) and gauge potential Omega(t) at a known inertial L, its true attitude integrated
finely from eq. (31) ``omega = (I^S)^-1 R^T L - Omega``, joint samples at 1 kHz and a biased,
noisy gyro at 250 Hz stamped like every fourth joint sample.  On a loaded machine (and through
a relay) each gyro sample arrives one to several joint samples late; before this the stage
used such a sample at the filter's time with the latest prediction held, and in the live test
the learnt bias ended 4e-3 rad/s off (tolerance 1e-3)."""

import numpy as np
import pytest

from gauge_ros.estimation.imu_stream import PUBLISH, ImuEvents, ImuStage
from gauge_ros.gauge import so3
from gauge_ros.gauge.attitude import AttitudeIntegrator

DT_NS = 1_000_000  # joint samples at 1 kHz
IMU_EVERY = 4  # gyro at 250 Hz
N = 3000  # 3 s
L_TRUE = np.array([0.02, -0.01, 0.015])
BIAS = np.array([0.003, -0.003, 0.002])
NOISE = 2e-4  # rad/s per sample


def _Omega(t):
    return np.array(
        [0.4 * np.sin(2.1 * t), 0.3 * np.cos(1.3 * t + 0.2), 0.25 * np.sin(3.2 * t + 1.0)]
    )


def _I(t):
    a = 0.05 * np.array([1.0 + 0.3 * np.sin(1.7 * t), 1.2 + 0.2 * np.cos(2.3 * t), 0.9])
    c = 0.004 * np.sin(1.1 * t)
    return np.diag(a) + c * (np.ones((3, 3)) - np.eye(3))


def _omega(R, t):
    return np.linalg.solve(_I(t), R.T @ L_TRUE) - _Omega(t)


@pytest.fixture(scope='module')
def stream():
    """(joint samples [(t_ns, Omega, I)], imu samples [(t_ns, gyro)], true R at each joint
    sample) in stamp order."""
    rng = np.random.default_rng(7)
    R = np.eye(3)
    sub = 10
    joints, imus, truth = [], [], []
    for k in range(N):
        t = k * DT_NS * 1e-9
        joints.append((k * DT_NS, _Omega(t), _I(t)))
        truth.append(R.copy())
        if k % IMU_EVERY == 0:
            imus.append((k * DT_NS, _omega(R, t) + BIAS + NOISE * rng.standard_normal(3)))
        h = DT_NS * 1e-9 / sub
        for j in range(sub):  # RK4 on the rotation vector increment (fine steps)
            tj = t + j * h
            w1 = _omega(R, tj)
            w2 = _omega(R @ so3.exp(0.5 * h * w1), tj + 0.5 * h)
            w3 = _omega(R @ so3.exp(0.5 * h * w2), tj + 0.5 * h)
            w4 = _omega(R @ so3.exp(h * w3), tj + h)
            R = so3.project_to_so3(R @ so3.exp(h * (w1 + 2 * w2 + 2 * w3 + w4) / 6.0))
    return joints, imus, truth


def _stage(**kw):
    return ImuStage(
        AttitudeIntegrator(),
        'fuse',
        lambda: True,
        ImuEvents(),
        gyro_noise_density=NOISE / np.sqrt(250.0),
        imu_rate=250.0,
        **kw,
    )


def _run(stream, delays, **kw):
    """Feed the stage with imu sample i arriving after joint sample (its index + delays[i]);
    returns (stage, published R per joint stamp)."""
    joints, imus, _ = stream
    arrivals = {}
    for i, (t_ns, w) in enumerate(imus):
        arrivals.setdefault(t_ns // DT_NS + int(delays[i]), []).append((t_ns, w))
    stage = _stage(**kw)
    published = {}
    for k, (t_ns, Om, I) in enumerate(joints):
        # imu samples due before this joint sample (delay 0 at an equal stamp: after it, as a
        # sim that publishes joint_states first)
        if stage.joint(t_ns, Om, I) == PUBLISH:
            published[t_ns] = stage.attitude.copy()
        for t_i, w in arrivals.pop(k, []):
            stage.imu(t_i, w, '', lambda: 0)
    for batch in arrivals.values():  # after the last joint sample
        for t_i, w in batch:
            stage.imu(t_i, w, '', lambda: 0)
    return stage, published


def _max_error(stream, published, after_ns=0):
    """deg: the largest angle between a published attitude and the truth (stamps >= after)."""
    truth = stream[2]
    return max(
        np.degrees(so3.angle_between(truth[0].T @ truth[t // DT_NS], R))
        for t, R in published.items()
        if t >= after_ns
    )


def _state(stage):
    fu = stage.fusion
    return fu.R, fu.bias, fu.angular_momentum, fu.P, fu.model_nis, fu.model_error, fu.updates


def _equal(a, b):
    return all(np.array_equal(x, y) for x, y in zip(a, b))


def test_late_gyro_samples_give_the_in_order_state_bit_for_bit(stream):
    n = len(stream[1])
    in_order, pub0 = _run(stream, np.zeros(n))
    rng = np.random.default_rng(3)
    late, pub1 = _run(stream, rng.integers(0, 30, n))  # up to 30 ms late, in any order
    assert late.reordered > 0.8 * n
    assert late.events.counts == in_order.events.counts == {}
    assert _equal(_state(late), _state(in_order))
    assert late.fusion.late == in_order.fusion.late == 0
    # every imu sample was fused once, in both
    assert late.fusion.updates == in_order.fusion.updates == n - 1  # the first sets L
    # published before the late samples came: a little off the in-order estimate (that is
    # the price of not waiting), never more, and from the first gyro sample on (L from it)
    assert pub1.keys() <= pub0.keys() and len(pub1) > N - 40
    after = 100 * DT_NS  # the first 0.1 s: L and the bias not yet learnt
    e0, e1 = (_max_error(stream, p, after) for p in (pub0, pub1))
    print(
        f'published after 0.1 s, max error by the truth: in order {e0:.4f} deg, '
        f'up to 30 ms late {e1:.4f} deg'
    )
    assert e1 <= 1.1 * e0 and e0 < 0.1


def test_one_joint_sample_late_learns_the_bias_as_in_order(stream):
    """The load the live test meets: every gyro sample arrives after the next joint sample.
    Same bias and attitude as in order; before this the bias was not learnt."""
    n = len(stream[1])
    late, published = _run(stream, np.ones(n))
    fu = late.fusion
    assert late.reordered == n
    assert np.all(np.abs(fu.bias - BIAS) < 5e-4), fu.bias
    in_order, pub0 = _run(stream, np.zeros(n))
    assert _equal(_state(late), _state(in_order))
    e0, e1 = (_max_error(stream, p) for p in (pub0, published))
    print(f'published, max error by the truth: in order {e0:.4f} deg, 1 ms late {e1:.4f} deg')
    print(f'bias {fu.bias} (true {BIAS})')
    assert e1 <= e0 + 0.005 and e0 < 0.1


def test_older_than_the_window_is_counted_not_fused(stream):
    n = len(stream[1])
    delays = np.zeros(n)
    delays[100] = 60  # 60 ms late, window 20 ms
    stage, _ = _run(stream, delays, reorder_window_ns=20_000_000)
    assert stage.events.counts == {'imu_too_late': 1}
    assert stage.fusion.updates == n - 2
    # the same as a stream without that sample
    joints, imus, _ = stream
    short = (joints, imus[:100] + imus[101:], None)
    ref, _ = _run(short, np.zeros(n - 1), reorder_window_ns=20_000_000)
    assert _equal(_state(stage), _state(ref))


def test_a_refused_joint_sample_keeps_its_gyro_samples_for_the_next(stream):
    """A joint sample the filter refuses (singular I^S) is not a step: the gyro sample held
    for it (stamped like it, arrived before it) goes to the next joint sample, as if the
    refused one had never come."""
    joints, imus, _ = stream
    bad = 404  # a gyro sample is stamped 404 ms
    stage, ref = _stage(), _stage()
    imu_at = dict(imus)
    for k, (t_ns, Om, I) in enumerate(joints):
        if k == bad:
            with pytest.raises(Exception, match='singular'):
                stage.joint(t_ns, Om, np.zeros((3, 3)))
            assert [t for t, _ in stage.pending] == [t_ns]
        else:
            stage.joint(t_ns, Om, I)
            ref.joint(t_ns, Om, I)
        nxt = t_ns + DT_NS  # the gyro sample stamped like the next joint sample comes first
        if nxt in imu_at:
            for st in (stage, ref):
                st.imu(nxt, imu_at[nxt], '', lambda: 0)
    assert stage.skipped == ref.skipped == 1  # in the 2 ms gap the refusal left, in both
    assert _equal(_state(stage), _state(ref))

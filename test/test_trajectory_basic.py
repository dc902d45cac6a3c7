"""JointTrajectory: interpolation against closed forms, holding, validation, serialisation."""

import json

import numpy as np
import pytest

from gauge_ros.errors import BadInputError, GaugeRosError, UnknownJointError
from gauge_ros.trajectory import JointTrajectory


def _sine_knots(K=9, n=2):
    t = np.linspace(0.0, 2.0, K)
    w = np.array([1.3, 0.7])[:n]
    q = np.sin(np.outer(t, w))
    v = np.cos(np.outer(t, w)) * w
    a = -np.sin(np.outer(t, w)) * w**2
    return t, q, v, a, w


def test_linear_interpolation_and_slope():
    traj = JointTrajectory(['a', 'b'], [0.0, 1.0, 3.0], [[0, 0], [1, -2], [2, 2]])
    assert traj.interpolation == 'linear'
    q, qd = traj.sample(0.25)
    np.testing.assert_allclose(q, [0.25, -0.5])
    np.testing.assert_allclose(qd, [1.0, -2.0])
    q, qd = traj.sample(2.0)
    np.testing.assert_allclose(q, [1.5, 0.0])
    np.testing.assert_allclose(qd, [0.5, 2.0])


def test_cubic_reproduces_cubic_polynomial_exactly():
    # A cubic Hermite segment is exact for a cubic with the right end slopes.
    def f(t):
        return 0.3 - 0.5 * t + 0.8 * t**2 - 0.2 * t**3

    def df(t):
        return -0.5 + 1.6 * t - 0.6 * t**2

    def ddf(t):
        return 1.6 - 1.2 * t

    t = np.array([0.0, 0.7, 1.5, 2.2])
    traj = JointTrajectory(['j'], t, f(t)[:, None], df(t)[:, None])
    assert traj.interpolation == 'cubic'
    ts = np.linspace(0.0, 2.2, 57)[1:-1]
    q, qd, qdd = traj.evaluate(ts)
    np.testing.assert_allclose(q[:, 0], f(ts), atol=1e-12)
    np.testing.assert_allclose(qd[:, 0], df(ts), atol=1e-12)
    np.testing.assert_allclose(qdd[:, 0], ddf(ts), atol=1e-11)


def test_quintic_reproduces_quintic_polynomial_exactly():
    c = np.array([0.1, -0.4, 0.9, 0.3, -0.7, 0.25])
    f = np.polynomial.Polynomial(c)
    t = np.array([0.0, 0.4, 1.1, 1.9])
    traj = JointTrajectory(['j'], t, f(t)[:, None], f.deriv()(t)[:, None], f.deriv(2)(t)[:, None])
    assert traj.interpolation == 'quintic'
    ts = np.linspace(0.0, 1.9, 41)[1:-1]
    q, qd, qdd = traj.evaluate(ts)
    np.testing.assert_allclose(q[:, 0], f(ts), atol=1e-12)
    np.testing.assert_allclose(qd[:, 0], f.deriv()(ts), atol=1e-11)
    np.testing.assert_allclose(qdd[:, 0], f.deriv(2)(ts), atol=1e-10)


def test_knots_are_interpolated_and_hermite_error_is_fourth_order():
    t, q, v, a, w = _sine_knots(K=9)
    traj = JointTrajectory(['a', 'b'], t, q, v)
    for k in range(len(t)):
        qk, vk = traj.sample(t[k])
        np.testing.assert_allclose(qk, q[k], atol=1e-14)
        if 0 < k < len(t) - 1:
            np.testing.assert_allclose(vk, v[k], atol=1e-12)
    ts = np.linspace(0, 2, 401)
    err = []
    for K in (9, 17):
        t, q, v, a, w = _sine_knots(K=K)
        tr = JointTrajectory(['a', 'b'], t, q, v)
        err.append(np.max(np.abs(tr.sample(ts)[0] - np.sin(np.outer(ts, w)))))
    ratio = err[0] / err[1]
    assert 12.0 < ratio < 20.0, ratio  # h^4: halving h divides error by ~16


def test_hold_before_and_after():
    t, q, v, a, _ = _sine_knots()
    traj = JointTrajectory(['a', 'b'], t + 1.0, q, v, a)
    q0, qd0, qdd0 = traj.evaluate(0.0)
    np.testing.assert_allclose(q0, q[0])
    np.testing.assert_array_equal(qd0, 0.0)
    np.testing.assert_array_equal(qdd0, 0.0)
    q1, qd1 = traj.sample(100.0)
    np.testing.assert_allclose(q1, q[-1])
    np.testing.assert_array_equal(qd1, 0.0)
    assert traj.duration == pytest.approx(2.0)
    assert traj.start_time == pytest.approx(1.0) and traj.end_time == pytest.approx(3.0)


def test_single_point_trajectory_holds():
    traj = JointTrajectory(['a'], [0.5], [[0.3]])
    for tt in (0.0, 0.5, 7.0):
        q, qd = traj.sample(tt)
        np.testing.assert_allclose(q, [0.3])
        np.testing.assert_allclose(qd, [0.0])


def test_vectorised_sampling_matches_scalar():
    t, q, v, a, _ = _sine_knots()
    traj = JointTrajectory(['a', 'b'], t, q, v)
    ts = np.array([-1.0, 0.0, 0.13, 1.0, 1.999, 2.0, 5.0])
    Q, QD = traj.sample(ts)
    for i, tt in enumerate(ts):
        qs, qds = traj.sample(tt)
        np.testing.assert_allclose(Q[i], qs)
        np.testing.assert_allclose(QD[i], qds)
    tr, qr, qdr = traj.resample(100.0)
    assert tr.shape == (201,) and qr.shape == (201, 2)
    assert tr[-1] == pytest.approx(2.0)


@pytest.mark.parametrize(
    'kwargs, needle',
    [
        (dict(times=[0.0, 0.0], positions=[[0.0], [1.0]]), 'strictly increasing'),
        (dict(times=[0.0, 1.0, 0.5], positions=[[0.0], [1.0], [2.0]]), 'strictly increasing'),
        (dict(times=[0.0, 1.0], positions=[[0.0, 1.0], [1.0, 2.0]]), 'shape'),
        (dict(times=[0.0, 1.0], positions=[[0.0], [np.nan]]), 'NaN'),
        (dict(times=[0.0, np.nan], positions=[[0.0], [1.0]]), 'NaN'),
        (dict(times=[0.0, 1.0], positions=[[0.0], [1.0]], velocities=[[0.0]]), 'shape'),
        (dict(times=[0.0, 1.0], positions=[[0.0], [1.0]], velocities=[[0.0], [np.inf]]), 'NaN'),
        (dict(times=[0.0, 1.0], positions=[[0.0], [1.0]], accelerations=[[0.0], [0.0]]), 'without'),
        (dict(times=[], positions=np.zeros((0, 1))), 'no points'),
    ],
)
def test_validation_raises_bad_input(kwargs, needle):
    with pytest.raises(BadInputError) as exc:
        JointTrajectory(['j'], **kwargs)
    msg = str(exc.value)
    assert needle in msg and '\n' not in msg
    assert isinstance(exc.value, GaugeRosError)


def test_duplicate_names_and_bad_sample_time():
    with pytest.raises(BadInputError, match='duplicate'):
        JointTrajectory(['a', 'a'], [0.0], [[0.0, 0.0]])
    traj = JointTrajectory(['a'], [0.0, 1.0], [[0.0], [1.0]])
    with pytest.raises(BadInputError):
        traj.sample(np.nan)


def test_dict_round_trip_through_json():
    t, q, v, a, _ = _sine_knots()
    for vel, acc in ((None, None), (v, None), (v, a)):
        traj = JointTrajectory(['a', 'b'], t, q, vel, acc)
        d = json.loads(json.dumps(traj.to_dict()))
        assert d['joint_names'] == ['a', 'b']
        assert set(d['points'][0]) == {'t', 'positions'} | (
            {'velocities'} if vel is not None else set()
        ) | ({'accelerations'} if acc is not None else set())
        back = JointTrajectory.from_dict(d)
        assert back.interpolation == traj.interpolation
        ts = np.linspace(-0.5, 2.5, 33)
        for x, y in zip(back.evaluate(ts), traj.evaluate(ts)):
            np.testing.assert_array_equal(x, y)


def test_efforts_ride_along_without_changing_the_interpolation():
    """The effort feed-forward is carried through to_dict/from_dict, subset, expand and
    shifted, and leaves the interpolation alone."""
    t, q, v, a, _ = _sine_knots()
    e = np.column_stack([np.sin(3 * t), np.cos(2 * t)])
    traj = JointTrajectory(['a', 'b'], t, q, v, a, e)
    plain = JointTrajectory(['a', 'b'], t, q, v, a)
    ts = np.linspace(-0.5, 2.5, 33)
    for x, y in zip(traj.evaluate(ts), plain.evaluate(ts)):
        np.testing.assert_array_equal(x, y)
    d = json.loads(json.dumps(traj.to_dict()))
    assert set(d['points'][0]) == {'t', 'positions', 'velocities', 'accelerations', 'effort'}
    np.testing.assert_array_equal(JointTrajectory.from_dict(d).efforts, e)
    np.testing.assert_array_equal(traj.subset(['b']).efforts, e[:, [1]])
    big = traj.expand(['z', 'b', 'a'])
    np.testing.assert_array_equal(
        big.efforts, np.column_stack([np.zeros(len(t)), e[:, 1], e[:, 0]])
    )
    np.testing.assert_array_equal(traj.shifted(1.0).efforts, e)
    with pytest.raises(BadInputError, match='effort'):
        JointTrajectory(['a', 'b'], t, q, v, a, e[:, :1])
    d['points'][1].pop('effort')
    with pytest.raises(BadInputError, match='"effort" missing'):
        JointTrajectory.from_dict(d)


@pytest.mark.parametrize(
    'data, needle',
    [
        ([], 'mapping'),
        ({'points': []}, 'joint_names'),
        ({'joint_names': ['a'], 'points': []}, 'non-empty'),
        ({'joint_names': ['a'], 'points': [{'t': 0}]}, 'positions'),
        ({'joint_names': ['a'], 'points': [{'t': 0, 'positions': [1, 2]}]}, '2 positions for 1'),
        ({'joint_names': ['a'], 'points': [{'t': 0, 'positions': ['x']}]}, 'non-numeric'),
        (
            {
                'joint_names': ['a'],
                'points': [
                    {'t': 0, 'positions': [0], 'velocities': [0]},
                    {'t': 1, 'positions': [1]},
                ],
            },
            'velocities',
        ),
        (
            {
                'joint_names': ['a'],
                'points': [{'t': 1, 'positions': [0]}, {'t': 0, 'positions': [1]}],
            },
            'increasing',
        ),
    ],
)
def test_from_dict_rejects_malformed(data, needle):
    with pytest.raises(BadInputError, match=needle):
        JointTrajectory.from_dict(data)


def test_subset_reorder_expand():
    t, q, v, a, _ = _sine_knots()
    traj = JointTrajectory(['a', 'b'], t, q, v)
    r = traj.reorder(['b', 'a'])
    assert r.joint_names == ['b', 'a']
    np.testing.assert_allclose(r.sample(0.37)[0], traj.sample(0.37)[0][::-1])
    s = traj.subset(['b'])
    np.testing.assert_allclose(s.sample(0.37)[1], traj.sample(0.37)[1][1:])
    with pytest.raises(UnknownJointError, match="'c'"):
        traj.subset(['c'])
    with pytest.raises(BadInputError):
        traj.reorder(['a'])
    e = traj.expand(['x', 'b', 'a'], default_positions=[0.5, 0, 0])
    qe, qde = e.sample(0.9)
    q0, qd0 = traj.sample(0.9)
    np.testing.assert_allclose(qe, [0.5, q0[1], q0[0]])
    np.testing.assert_allclose(qde, [0.0, qd0[1], qd0[0]])
    with pytest.raises(UnknownJointError):
        traj.expand(['a'])
    sh = traj.shifted(2.0)
    np.testing.assert_allclose(sh.sample(2.5)[0], traj.sample(0.5)[0])

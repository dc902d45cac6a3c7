"""The fusion filter's compiled steps (gauge_ros/estimation/_fusion_kernel.py, issue 22 item 6)
against the numpy code they replaced (helpers/fusion_numpy.py, the previous implementation kept
as the oracle), on generated cases: each step alone (random states, covariances, rates and
inertias, both hypotheses), and whole filter runs (a spinning body whose shape moves, a noisy
biased gyro in tilted axes, with and without the second hypothesis), where the attitude, L,
bias, covariance and the hypothesis reported must agree at every sample.

The two sum in different orders (loops against BLAS and LAPACK), so they agree to round-off,
not bit for bit; live and offline run the same kernels and agree bit for bit
(test/test_replay_causal_imu.py, test/test_estimation_imu_reorder.py).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.fusion_numpy import NumpyHypothesis, numpy_fusion

from gauge_ros.errors import DegenerateInertiaError
from gauge_ros.estimation import _fusion_kernel as kernel
from gauge_ros.estimation.fusion import GyroFusion, _Hypothesis
from gauge_ros.gauge import so3

TOL = 1e-12  # relative to the magnitude of each quantity (a few hundred round-offs)


def _close(a, b, tol=TOL):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = max(1.0, float(np.abs(b).max()))
    assert a.shape == b.shape
    assert float(np.abs(a - b).max()) <= tol * scale, float(np.abs(a - b).max()) / scale


def _spd(rng, n, scale):
    A = rng.standard_normal((n, n))
    return scale * (A @ A.T + 0.1 * np.eye(n))


def _pair(rng, rel):
    """The same random hypothesis twice: compiled and numpy."""
    R = so3.exp(rng.standard_normal(3))
    b = 0.01 * rng.standard_normal(3)
    P9 = _spd(rng, 9, 1e-4)
    hy = _Hypothesis(rel, 0.2, R, b, P9)
    hy.L = rng.standard_normal(3)
    hy.e = 0.3 * rng.standard_normal(3) if rel > 0 else np.zeros(3)
    hy.P = _spd(rng, hy.n, 1e-4)
    ref = NumpyHypothesis(rel, 0.2, R, b, P9)
    ref.L, ref.e, ref.P = hy.L.copy(), hy.e.copy(), hy.P.copy()
    return hy, ref


def _inertia(rng):
    I = _spd(rng, 3, 0.5) + np.diag([0.5, 1.0, 1.5])
    return I, np.linalg.inv(I)


@pytest.mark.parametrize('rel', [0.0, 0.3])
def test_each_step_is_the_numpy_step(rel):
    rng = np.random.default_rng(7 if rel else 8)
    for _ in range(200):
        hy, ref = _pair(rng, rel)
        I0, Iinv0 = _inertia(rng)
        _, Iinv1 = _inertia(rng)
        Om0, Om1 = rng.standard_normal(3), rng.standard_normal(3)
        R_ri = so3.exp(rng.standard_normal(3))
        _close(hy.rate(hy.R, Iinv0, Om0), ref.rate(ref.R, Iinv0, Om0))
        h = float(rng.uniform(1e-4, 5e-3))
        q = (1e-10 * h, 1e-10 * h, 1e-10 * h)
        hy.propagate(h, Om0, Iinv0, Om1, Iinv1, q)
        ref.propagate(h, Om0, Iinv0, Om1, Iinv1, q)
        for a, b in ((hy.R, ref.R), (hy.e, ref.e), (hy.P, ref.P)):
            _close(a, b)
        z = rng.standard_normal(3)
        var = float(rng.uniform(1e-8, 1e-4))
        inn, inn_ref = (
            hy.innovation(z, R_ri, Iinv1, Om1, var),
            ref.innovation(z, R_ri, Iinv1, Om1, var),
        )
        for a, b in zip(inn, inn_ref):
            _close(a, b)
        assert hy.nis == pytest.approx(ref.nis, rel=1e-10)
        hy.correct(*inn, var, Iinv1, Om1)
        ref.correct(*inn_ref, var, Iinv1, Om1)
        for a, b in ((hy.R, ref.R), (hy.L, ref.L), (hy.b, ref.b), (hy.e, ref.e)):
            _close(a, b, 1e-10)
        _close(hy.P, ref.P, 1e-10)
        _close(hy.omega, ref.omega, 1e-10)
        assert np.allclose(hy.R.T @ hy.R, np.eye(3), atol=1e-14)  # projected onto SO(3)


def test_small_kernels_are_numpys():
    rng = np.random.default_rng(3)
    for _ in range(200):
        M = rng.standard_normal((3, 3))
        if abs(np.linalg.det(M)) > 1e-3:
            _close(kernel.inverse3(M), np.linalg.inv(M), 1e-9)
        v = rng.standard_normal(3)
        assert kernel.all_finite(v)
        v[rng.integers(3)] = [np.nan, np.inf, -np.inf][rng.integers(3)]
        assert not kernel.all_finite(v)
    with pytest.raises(np.linalg.LinAlgError, match='Singular matrix'):
        kernel.inverse3(np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]))
    fu = GyroFusion(1e-4, 1e-5, imu_rate=500.0)
    with pytest.raises(DegenerateInertiaError):
        fu.gauge(0.0, [0.0, 0.0, 0.0], np.zeros((3, 3)))


def _case(seed, n=2500, rate=500.0):
    """A body spinning about a tilted axis (L != 0) while its shape moves: Omega and I^S on
    sinusoids, the gyro the gauge prediction's rate (eq. (31)) in tilted axes, plus white
    noise and a bias."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    L = np.array([0.3, -0.2, 0.5])
    Om = np.stack([0.4 * np.sin(3 * t), 0.3 * np.cos(2 * t + 1), 0.2 * np.sin(5 * t)], 1)
    I = np.empty((n, 3, 3))
    for k in range(n):
        c = 0.15 * math.sin(1.7 * t[k])
        I[k] = np.diag([1.0, 1.4, 1.9]) + np.array([[0, c, 0.02], [c, 0, 0], [0.02, 0, 0]])
    R_ri = so3.exp([0.3, -0.5, 0.8])
    R = np.eye(3)
    z = np.empty((n, 3))
    for k in range(n):  # the true rate, integrated as the filter's model says
        w = np.linalg.solve(I[k], R.T @ L) - Om[k]
        z[k] = R_ri.T @ w
        R = R @ so3.exp(w / rate)
    z += 0.003 + 0.002 * rng.standard_normal((n, 3))
    return t, Om, I, z, R_ri


@pytest.mark.parametrize(
    'kw', [{}, {'shape_rate_noise': 0.0}, {'angular_momentum': [0.3, -0.2, 0.5]}]
)
def test_a_whole_run_is_the_numpy_run(kw):
    t, Om, I, z, R_ri = _case(5)
    args = (0.002 / math.sqrt(500.0), 1e-5)
    opts = dict(imu_rate=500.0, imu_rotation=R_ri, **kw)
    fu = GyroFusion(*args, **opts)
    ref = numpy_fusion(GyroFusion(*args, **opts))
    switches, was = 0, False
    for k in range(len(t)):
        fu.step(t[k], Om[k], I[k], z[k])
        ref.step(t[k], Om[k], I[k], z[k])
        assert fu.model_error == ref.model_error, k
        switches += fu.model_error != was
        was = fu.model_error
        _close(fu.R, ref.R, 1e-11)
        _close(fu.angular_momentum, ref.angular_momentum, 1e-10)
        _close(fu.bias, ref.bias, 1e-10)
        _close(fu.P, ref.P, 1e-9)
        assert fu.nis == pytest.approx(ref.nis, rel=1e-6, abs=1e-9)
    assert fu.updates == ref.updates == len(t) - 1 + ('angular_momentum' in kw)
    # the filter did its work: the bias (0.003 per axis) learnt from the shape motion
    assert np.abs(fu.bias - 0.003).max() < 1e-3, fu.bias
    if kw.get('shape_rate_noise', 0.3):
        assert switches >= 1  # the second hypothesis took part


def test_inputs_of_any_layout_give_the_same_bits():
    """The kernels take C-contiguous float64 only; the filter copies what it is given."""
    t, Om, I, z, R_ri = _case(9, n=50)
    a = GyroFusion(1e-4, 1e-5, imu_rate=500.0, imu_rotation=np.asfortranarray(R_ri))
    b = GyroFusion(1e-4, 1e-5, imu_rate=500.0, imu_rotation=R_ri)
    wide = np.zeros((len(t), 6))
    wide[:, ::2] = Om
    for k in range(len(t)):
        Ra = a.step(t[k], wide[k, ::2], np.asfortranarray(I[k]), z[k].tolist())
        Rb = b.step(t[k], Om[k].copy(), I[k].copy(), z[k].copy())
        assert np.array_equal(Ra, Rb)
    assert np.array_equal(a.P, b.P)

"""Rough joint data (velocity fit + gap monitor) against MuJoCo: the attitude stays within 0.05 deg.

The satellite arm moves all seven joints at zero angular momentum (omega = -Omega, paper eq.
(35)).  Joint samples at 300 Hz with +-20 % jitter of the sampling instants (the stamps say
when), 2 % dropped, encoder noise 2e-4 rad, no velocity field.  q and qdot come from
:func:`polynomial_velocity` (window 9, order 2), the attitude from the gauge core's
``integrate_shape_path`` across the gaps.  Truth: MuJoCo's base attitude at the same instants.
"""

import numpy as np
import pytest

from gauge_ros.errors import BadInputError
from gauge_ros.estimation.gaps import GapMonitor, ShapePathIntegrator
from gauge_ros.estimation.velocity import LocalPolynomialVelocity, fit_weights, polynomial_velocity
from gauge_ros.gauge import so3
from gauge_ros.gauge.attitude import integrate_shape_path
from gauge_ros.model import FreeFloatingModel
from gauge_ros.sim import FreeFloatingSim
from gauge_ros.trajectory import JointTrajectory


@pytest.fixture(scope='module')
def rough_run():
    m = FreeFloatingModel.from_robot('satellite_arm')
    T = 4.0
    tt = np.linspace(0, T, 161)
    amp = 0.8 * np.ones(m.n)
    f = 0.5 + 0.1 * np.arange(m.n)
    q = amp * np.sin(2 * np.pi * f * tt[:, None]) ** 2
    qd = amp * 2 * np.pi * f * np.sin(4 * np.pi * f * tt[:, None])
    sim = FreeFloatingSim(m.urdf_xml, timestep=1 / 3000)
    sim.set_trajectory(JointTrajectory(m.joint_names, tt, q, qd))
    rec = sim.record(T, 3000)  # 10 sim samples per nominal 300 Hz period
    rng = np.random.default_rng(2)
    K = int(T * 300)
    idx = np.concatenate([[0], 10 * np.arange(1, K) + rng.integers(-2, 3, K - 1)])
    keep = rng.random(idx.size) > 0.02
    keep[:3] = keep[-3:] = True
    idx = idx[keep]
    ts = rec.t[idx]
    qs = rec.q[idx] + 2e-4 * rng.standard_normal((idx.size, m.n))
    return m, ts, qs, rec.rotations()[idx], int((~keep).sum())


def test_rough_joints_attitude(rough_run):
    m, ts, qs, Rtrue, dropped = rough_run
    gaps = GapMonitor(period=1 / 300)
    missed = sum(gaps.push(t) for t in ts)
    q_s, qd_s = polynomial_velocity(ts, qs, window=9, order=2)
    R = integrate_shape_path(m.connection, ts, q_s, qd_s, R0=Rtrue[0])
    e = np.degrees(so3.angle_between(R, Rtrue))
    turned = np.degrees(so3.angle_between(Rtrue, Rtrue[0])).max()
    bd = np.vstack([np.zeros(m.n), np.diff(qs, axis=0) / np.diff(ts)[:, None]])
    e_bd = np.degrees(
        so3.angle_between(integrate_shape_path(m.connection, ts, qs, bd, R0=Rtrue[0]), Rtrue)
    )
    print(
        f'\nrough joints: base turned up to {turned:.1f} deg; error max {e.max():.4f} deg '
        f'(backward differences: {e_bd.max():.3f} deg); {gaps.report().line()}'
    )
    assert e.max() < 0.05
    assert missed == dropped == gaps.report().missing
    # the live form: causal-with-lag fit (4 samples, 13 ms) + streaming shape-path integral
    fit, integ, e_live = LocalPolynomialVelocity(window=9, order=2), None, []
    for t, q in zip(ts, qs):
        out = fit.push(t, q)
        if out is None:
            continue
        t_eval, q_eval, qd_eval = out
        k = int(np.searchsorted(ts, t_eval))
        if integ is None:
            integ = ShapePathIntegrator(m, R0=Rtrue[k])
        e_live.append(np.degrees(so3.angle_between(integ.push(t_eval, q_eval, qd_eval), Rtrue[k])))
    print(f'live form (lag {fit.delay_samples} samples): error max {max(e_live):.4f} deg')
    assert max(e_live) < 0.05
    assert gaps.report().gaps <= dropped  # two drops in a row make one gap


def test_gap_monitor_warns_once_past_threshold():
    g = GapMonitor(warn_fraction=0.05)
    t = 0.0
    msgs = []
    for k in range(400):
        t += 0.01 if k % 10 else 0.03  # every 10th interval misses two samples
        g.push(t)
        w = g.warning()
        if w:
            msgs.append(w)
    r = g.report()
    assert abs(r.period - 0.01) < 1e-12
    assert r.missing == 2 * r.gaps > 0
    assert 1 <= len(msgs) <= 8 and "missing" in msgs[0]  # again only when doubled
    with pytest.raises(BadInputError):
        g.push(t)


def test_fit_is_exact_for_polynomials_and_reports_noise_gain():
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0, 0.05, 9))
    q = 1.0 + 2.0 * t - 3.0 * t**2
    for lag in (0, 4):
        f = LocalPolynomialVelocity(window=9, order=2, lag=lag)
        out = None
        for a, b in zip(t, q):
            out = f.push(a, [b])
        te, qs, qd = out
        assert te == t[8 - lag]
        assert np.allclose(qs, 1.0 + 2.0 * te - 3.0 * te**2, atol=1e-12)
        assert np.allclose(qd, 2.0 - 6.0 * te, atol=1e-9)
    # uniform spacing, centred: sigma_qdot / sigma_q = sqrt(12 / (W (W^2 - 1))) / h
    h, W = 0.01, 9
    _, w1 = fit_weights(np.arange(W) * h, 4 * h, 2)
    assert np.isclose(np.sqrt(w1 @ w1), np.sqrt(12 / (W * (W * W - 1))) / h)
    with pytest.raises(BadInputError):
        polynomial_velocity(t[:5], q[:5], window=9)


def test_shape_path_integrator_matches_batch_with_momentum():
    m = FreeFloatingModel.from_robot('satellite_arm')
    rng = np.random.default_rng(4)
    t = np.cumsum(rng.uniform(0.002, 0.006, 300))
    w = 2 * np.pi * (0.4 + 0.1 * np.arange(m.n))
    q = 0.5 * np.sin(w * t[:, None])
    qd = 0.5 * w * np.cos(w * t[:, None])
    L = np.array([0.3, -0.2, 0.5])
    R0 = so3.exp([0.1, 0.2, -0.3])
    batch = integrate_shape_path(
        m.connection, t, q, qd, inertia=m.locked_inertia, angular_momentum=L, R0=R0
    )
    integ = ShapePathIntegrator(m, R0=R0, angular_momentum=L)
    live = np.array([integ.push(a, b, c) for a, b, c in zip(t, q, qd)])
    assert np.degrees(so3.angle_between(live, batch)).max() < 1e-6
    with pytest.raises(BadInputError):
        integ.push(t[-1], q[-1], qd[-1])

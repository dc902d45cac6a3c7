"""An angular momentum set at run time (``gauge/set_angular_momentum``) is held by the fused
filter (:class:`gauge_ros.estimation.imu_stream.ImuStage`, ``imu_mode: fuse``): a robot at rest
with a biased gyro keeps its attitude, the offset is learnt as the gyro's bias.

At rest the gyro alone cannot tell a slow spin from its bias (paper eq. (31): ``omega =
(I^S)^-1 R^T L - Omega`` with Omega = 0 is a constant either way), so the split is the priors'.
Seen live: with the set L's prior at 1e-3 N m s the hextilt's estimate followed its 0.003 rad/s
gyro bias, 2.7 deg in the 8 s a servo-aware plan took, while MuJoCo's robot stood still; the
closed loop then measured the motion from a wrong start and ended 1-3 deg off.

The oracle is the physics: nothing moves (Omega = 0, L = 0), so the true attitude is the
identity throughout."""

import numpy as np

from gauge_ros.estimation import imu_stream
from gauge_ros.estimation.imu_stream import PUBLISH, ImuEvents, ImuStage
from gauge_ros.gauge import so3
from gauge_ros.gauge.attitude import AttitudeIntegrator

RATE = 250.0
DT_NS = int(1e9 / RATE)
BIAS = np.array([0.003, -0.003, 0.003])  # rad/s, the live case's
NOISE = 0.002  # rad/s per sample
I_S = np.diag([0.02, 0.03, 0.04])  # kg m^2, the hextilt's order


def _rest(seconds, set_L):
    """Published attitudes of a robot at rest over ``seconds``, L set to 0 after the first
    joint sample when ``set_L``; (stage, worst angle from the identity in deg)."""
    stage = ImuStage(
        AttitudeIntegrator(),
        'fuse',
        lambda: True,
        ImuEvents(),
        gyro_noise_density=NOISE / np.sqrt(RATE),
        imu_rate=RATE,
    )
    rng = np.random.default_rng(11)
    worst = 0.0
    for k in range(int(seconds * RATE)):
        t_ns = k * DT_NS
        if stage.joint(t_ns, np.zeros(3), I_S) == PUBLISH:
            worst = max(worst, float(np.degrees(so3.angle_between(stage.attitude, np.eye(3)))))
        if k == 0 and set_L:
            stage.set_angular_momentum(np.zeros(3))
        stage.imu(t_ns, BIAS + NOISE * rng.standard_normal(3), '', lambda: 0)
    return stage, worst


def test_a_set_momentum_holds_a_robot_at_rest_and_the_offset_is_bias():
    stage, worst = _rest(12.0, set_L=True)
    assert worst < 0.01, f'{worst:.4f} deg of drift at rest'  # 0.0006 measured
    np.testing.assert_allclose(stage.fusion.bias, BIAS, atol=1e-3)
    assert np.linalg.norm(stage.fusion.angular_momentum) < 1e-4


def test_a_loose_prior_on_the_set_momentum_let_the_bias_turn_the_estimate(monkeypatch):
    """The check can fail: with the former 1e-3 N m s prior the same rest drifts."""
    monkeypatch.setattr(imu_stream, 'SET_MOMENTUM_STD', 1e-3)
    _, worst = _rest(8.0, set_L=True)
    print(f'loose prior: {worst:.3f} deg')
    assert worst > 0.5, f'{worst:.3f} deg'


def test_the_default_random_walk_on_a_set_momentum_let_the_bias_turn_the_estimate(monkeypatch):
    """The check can fail: with the filter's default random walk on L (1e-5 N m s/sqrt(s))
    the prior alone does not hold the set L, and the same rest drifts (0.23 deg in 12 s)."""
    monkeypatch.setattr(imu_stream, 'SET_MOMENTUM_RANDOM_WALK', 1e-5)
    _, worst = _rest(12.0, set_L=True)
    print(f'default random walk: {worst:.3f} deg')
    assert worst > 0.1, f'{worst:.3f} deg'

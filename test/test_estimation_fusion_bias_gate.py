"""The URDF hypothesis of :class:`gauge_ros.estimation.fusion.GyroFusion` is not reported while
its gyro bias lies outside the bias prior (``MODEL_BIAS_LIMIT``).

The defect this guards against (seen live: the hextilt closed loop with an unknown 0.4 kg
payload, the fused estimate 100-165 deg off the truth for 6-11 samples, 1 run in 2): with a
URDF whose shape term is off, the hypothesis "the URDF is right" learns, at the first shape
motion, a gyro bias no gyro has and a wrong L; at rest that bias hides from the gyro how its
wrong L turns its attitude, which drifts away for good; its NIS test alone then passed it
again after some later motion it happened to fit, and its attitude was reported.

The stream is synthetic and exact: a body at L = 0 (so omega = -Omega, eq. (31)) that moves
its shape for 2 s and rests for 2 s, for 60 s; the filter's joint data are Omega scaled by
``scale`` (a URDF that is off, as a payload it lacks makes it), the gyro is the true rate plus
white noise.  Without the gate the reported estimate is 175 deg (scale 0.9) and 176 deg
(1.1) off the truth in some samples (136, 44 and 180 deg at 0.8, 0.95 and 1.2); with it
0.009 and 0.011 deg, the URDF hypothesis' bias reaching 0.43 and 0.29 rad/s."""

import numpy as np
import pytest

from gauge_ros.estimation.fusion import GyroFusion
from gauge_ros.gauge import so3

DT = 0.004  # 250 Hz, joint and gyro samples at the same stamps
T_END = 60.0
NOISE = 1e-4  # rad/s per sample


def _Omega(t):
    ph = t % 4.0
    a = np.sin(np.pi * ph / 2.0) ** 2 if ph < 2.0 else 0.0  # 2 s of motion, 2 s of rest
    return a * np.array(
        [0.5 * np.sin(3.1 * t), 0.4 * np.cos(2.3 * t + 0.2), 0.3 * np.sin(4.2 * t + 1)]
    )


def _I(t):
    return 0.05 * np.diag([1.0 + 0.3 * np.sin(1.7 * t), 1.2, 0.9])


def _run(scale):
    """(worst reported error deg, share of samples with the URDF hypothesis reported, the
    largest |bias| of the URDF hypothesis, the largest angle deg between the hypotheses)."""
    rng = np.random.default_rng(1)
    fu = GyroFusion(
        NOISE / np.sqrt(250.0),
        1e-5,
        imu_rate=250.0,
        angular_momentum=np.zeros(3),
        momentum_std=1e-3,
    )
    R = np.eye(3)
    worst, urdf, max_bias, apart = 0.0, 0, 0.0, 0.0
    n = int(T_END / DT)
    for k in range(n):
        t = k * DT
        fu.gauge(t, scale * _Omega(t), _I(t))
        fu.gyro(t, -_Omega(t) + NOISE * rng.standard_normal(3))
        worst = max(worst, float(np.degrees(so3.angle_between(R, fu.R))))
        urdf += not fu.model_error
        max_bias = max(max_bias, float(np.linalg.norm(fu._hyp[0].b)))
        if k % 25 == 0:
            apart = max(apart, float(so3.angle_between(fu._hyp[0].R, fu._hyp[1].R)))
        R = R @ so3.exp(-0.5 * DT * (_Omega(t) + _Omega(t + DT)))  # omega = -Omega (L = 0)
    return worst, urdf / n, max_bias, float(np.degrees(apart))


@pytest.mark.parametrize('scale', [0.9, 1.1])
def test_a_urdf_hypothesis_with_an_impossible_bias_is_not_reported(scale):
    worst, urdf_share, max_bias, drift = _run(scale)
    print(
        f'shape term x{scale}: reported error max {worst:.4f} deg; the URDF hypothesis: bias up '
        f'to {max_bias:.3f} rad/s, up to {drift:.1f} deg off the other, reported in '
        f'{100 * urdf_share:.1f} % of the samples'
    )
    assert max_bias > 0.1 and drift > 90.0  # the mechanism is there: a diverged hypothesis
    assert worst < 0.05  # and it is never reported


def test_the_right_urdf_is_still_reported():
    worst, urdf_share, max_bias, _apart = _run(1.0)
    print(f'right URDF: error max {worst:.4f} deg, reported {100 * urdf_share:.1f} %')
    assert urdf_share > 0.95 and max_bias < 0.01 and worst < 0.2

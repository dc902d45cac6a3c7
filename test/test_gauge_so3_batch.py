"""so3 batch paths: quat_from_matrix_batch (the vectorised Shepperd conversion) gives the scalar
one's bits; exp (Rodrigues, summed in place) gives the bits of its closed form."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gauge_ros.gauge import so3


def _rotations(n: int, seed: int = 0) -> np.ndarray:
    """Random rotations plus rotations by almost pi about each axis (the x, y and z branches of
    Shepperd's method) and slightly non-orthogonal matrices (the normalisation matters)."""
    rng = np.random.default_rng(seed)
    R = so3.exp(rng.normal(size=(n, 3)) * 2.0)
    axes = np.eye(3)[np.arange(30) % 3]
    R[:30] = so3.exp(np.pi * axes * (1.0 - 1e-9 * rng.random((30, 1))))
    R[30:60] += 0.05 * rng.normal(size=(30, 3, 3))
    R[60] = np.eye(3)
    return R


def _branches(R: np.ndarray) -> np.ndarray:
    """Which of trace, R00, R11, R22 is largest (the branch Shepperd's method takes)."""
    d = np.stack([np.trace(R, axis1=1, axis2=2), R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1)
    return np.bincount(np.argmax(d, axis=1), minlength=4)


def test_batch_equals_scalar_bit_for_bit_in_every_branch():
    R = _rotations(2000)
    assert (_branches(R) > 100).all()  # every branch is exercised
    a = so3.quat_from_matrix(R)
    b = so3.quat_from_matrix_batch(R)
    assert a.shape == b.shape == (2000, 4)
    assert np.array_equal(a.view(np.int64), b.view(np.int64))


def test_batch_against_scipy_and_shapes():
    R = _rotations(500, seed=3)[60:]  # orthogonal rows only
    q = so3.quat_from_matrix_batch(R)
    ref = Rotation.from_matrix(R).as_quat()[:, [3, 0, 1, 2]]  # xyzw -> wxyz
    ref[ref[:, 0] < 0] *= -1.0
    assert np.abs(q - ref).max() < 1e-12
    assert (q[:, 0] >= 0).all()
    one = so3.quat_from_matrix_batch(R[0])
    assert one.shape == (4,) and np.array_equal(one, so3.quat_from_matrix(R[0]))
    grid = so3.quat_from_matrix_batch(R[:12].reshape(3, 4, 3, 3))
    assert grid.shape == (3, 4, 4) and np.array_equal(grid.reshape(12, 4), q[:12])
    assert so3.quat_from_matrix_batch(np.empty((0, 3, 3))).shape == (0, 4)


def test_one_matrix_path_equals_the_batch_bit_for_bit():
    """quat_from_matrix of a single 3x3 (Python floats, the TF and hot paths) gives the bits of
    the array path, in every branch, on non-orthogonal input and at exactly pi."""
    R = np.concatenate([_rotations(2000, seed=5), so3.exp(np.pi * np.eye(3))])
    ref = so3.quat_from_matrix(R)  # the array path (shape (N, 3, 3))
    one = np.array([so3.quat_from_matrix(r) for r in R])
    assert one.shape == ref.shape
    assert np.array_equal(one.view(np.int64), ref.view(np.int64))


@pytest.mark.parametrize('axis', [0, 1, 2])
def test_batch_at_exactly_pi(axis):
    R = so3.exp(np.pi * np.eye(3)[axis])[None].repeat(3, axis=0)
    assert np.array_equal(so3.quat_from_matrix_batch(R), so3.quat_from_matrix(R))


def test_exp_equals_its_closed_form_bit_for_bit():
    rng = np.random.default_rng(5)
    w = rng.normal(size=(3000, 3)) * np.array([1e-6, 1.0, 10.0])[rng.integers(0, 3, 3000)][:, None]
    w[:3] = 0.0
    for x in (w, w[7], w.reshape(30, 100, 3)):
        th2 = np.sum(x * x, axis=-1)[..., None, None]
        small = th2 < 1e-8
        ths = np.where(small, 1.0, np.sqrt(th2))
        a = np.where(small, 1.0 - th2 / 6.0 + th2 * th2 / 120.0, np.sin(ths) / ths)
        b = np.where(small, 0.5 - th2 / 24.0 + th2 * th2 / 720.0, (1.0 - np.cos(ths)) / ths**2)
        W = so3.hat(x)
        ref = np.eye(3) + a * W + b * (W @ W)
        got = so3.exp(x)
        assert got.shape == ref.shape and np.array_equal(got.view(np.int64), ref.view(np.int64))
    R = so3.exp(w)
    assert np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)).max() < 1e-13  # a rotation
    assert np.allclose(so3.exp([0.0, 0.0, np.pi / 2]) @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])


def test_dexp_inv_coefficients_match_the_scalar_and_the_series():
    th2 = np.concatenate([[0.0, 1e-12, 0.99e-8, 1.01e-8], np.geomspace(1e-6, 9.0, 200)])
    c = so3.dexp_inv_coefficients(th2)
    ref = np.array([so3._dexp_inv_coefficient(float(x)) for x in th2])
    assert c.shape == th2.shape and np.abs(c - ref).max() <= 1e-15
    th = np.sqrt(th2[4:])  # closed form against cot from numpy's tan in longdouble
    half = (0.5 * th).astype(np.longdouble)
    exact = (1 - half * np.cos(half) / np.sin(half)) / half**2 / 4
    assert np.abs(c[4:] - exact.astype(float)).max() < 1e-9  # cancellation near 0 bounds it
    assert abs(c[0] - 1.0 / 12.0) == 0.0

"""FreeFloatingModel.omega_batch and connection_batch, the planner's batched forms of
gauge_terms(q, qdot).Omega and connection(q): on robots whose joints the compiled kernel
takes (gauge_ros.model.composite) they agree with the single calls to rounding (1e-12); with
the per-row Pinocchio path (a continuous joint, a reference link other than the root, or the
kernel switched off) they equal them bit for bit.  On every bundled robot, with a
continuous joint (test_model_crosscheck's telescope), with another reference link, and
through the gauge core's integrate_shape_path."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.robots import TELESCOPE

from gauge_ros.errors import BadInputError, DegenerateInertiaError
from gauge_ros.gauge import so3
from gauge_ros.gauge.attitude import integrate_shape_path
from gauge_ros.model import FreeFloatingModel, resolve_robot

BUNDLED = ['falling_cat', 'planar_three_link', 'satellite_arm', 'drone_arm']


def _samples(m: FreeFloatingModel, N: int = 40, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    Q = np.asarray(m.neutral(), dtype=float)[None, :] + 0.4 * rng.normal(size=(N, m.n))
    return Q, rng.normal(size=(N, m.n))


def _check(m: FreeFloatingModel) -> None:
    Q, V = _samples(m)
    Om = m.omega_batch(Q, V)
    assert Om.shape == (len(Q), 3)
    ref = np.stack([m.gauge_terms(q, v).Omega for q, v in zip(Q, V)])
    A = m.connection_batch(Q)
    Aref = np.stack([m.connection(q) for q in Q])
    if m._composite is None or not m._ref_plain:
        np.testing.assert_array_equal(Om, ref)
        np.testing.assert_array_equal(A, Aref)
    else:
        np.testing.assert_allclose(Om, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
        np.testing.assert_allclose(A, Aref, rtol=1e-12, atol=1e-12 * np.abs(Aref).max())
        m._composite = None  # the per-row Pinocchio path
        np.testing.assert_array_equal(m.omega_batch(Q, V), ref)
        np.testing.assert_array_equal(m.connection_batch(Q), Aref)
    # Omega = A qdot: the two batched forms agree with each other too (to rounding)
    np.testing.assert_allclose(np.einsum('iaj,ij->ia', A, V), Om, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize('name', BUNDLED)
def test_batches_equal_the_single_calls(name: str) -> None:
    _check(FreeFloatingModel.from_urdf_file(resolve_robot(name)))


def test_continuous_joint_and_another_reference_link() -> None:
    m = FreeFloatingModel.from_urdf_string(TELESCOPE)  # prismatic, continuous, revolute
    assert not m._q_tail  # the (cos, sin) configuration path
    _check(m)
    ref = FreeFloatingModel.from_urdf_file(resolve_robot('satellite_arm'), 'arm_link5')
    assert not ref._ref_plain  # the per-row fallback
    _check(ref)


def test_integrate_shape_path_with_the_batch_is_the_same_to_the_last_bit() -> None:
    m = FreeFloatingModel.from_urdf_file(resolve_robot('drone_arm'))
    t = np.linspace(0.0, 2.0, 201)
    q0 = np.asarray(m.neutral(), dtype=float)
    w = np.pi  # one loop in 2 s: joint j runs 0.3 (cos(j) sin + sin(j) (1 - cos))
    c1, c2 = 0.3 * np.cos(np.arange(m.n)), 0.3 * np.sin(np.arange(m.n))
    Q = q0 + np.outer(np.sin(w * t), c1) + np.outer(1 - np.cos(w * t), c2)
    V = w * (np.outer(np.cos(w * t), c1) + np.outer(np.sin(w * t), c2))
    plain = integrate_shape_path(m.connection, t, Q, V)
    batched = integrate_shape_path(m.connection, t, Q, V, connection_batch=m.connection_batch)
    np.testing.assert_array_equal(plain, batched)
    assert so3.angle_between(np.eye(3), plain[-1]) > 1e-3  # the loop does turn the base


def test_bad_shapes_and_a_degenerate_inertia_are_one_line_errors() -> None:
    m = FreeFloatingModel.from_urdf_file(resolve_robot('falling_cat'))
    with pytest.raises(BadInputError, match=r'must be \(N, 2\)'):
        m.omega_batch(np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(BadInputError, match=r'must be \(N, 2\)'):
        m.connection_batch(np.zeros(2))
    line = FreeFloatingModel.from_urdf_string(
        """<robot name="rod">
  <link name="a"><inertial><mass value="1"/><inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0"
    iyz="0"/></inertial></link>
  <link name="b"><inertial><mass value="1"/><inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0"
    iyz="0"/></inertial></link>
  <joint name="j" type="revolute"><parent link="a"/><child link="b"/><origin xyz="1 0 0"/>
    <axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>"""
    )
    with pytest.raises(DegenerateInertiaError, match='singular'):
        line.omega_batch(np.zeros((2, 1)), np.ones((2, 1)))
    with pytest.raises(DegenerateInertiaError, match='singular'):
        line.gauge_terms(np.zeros(1), np.ones(1))


@pytest.mark.parametrize('name', ['satellite_arm', 'falling_cat', 'planar_three_link'])
def test_omega_derivative_is_the_derivative_of_omega(name: str) -> None:
    """omega_derivative_batch: A equals connection_batch bit for bit, and G = d(A(q) qdot)/dq
    at fixed qdot agrees with central differences of omega_batch (O(h^2), h = 1e-5) to 1e-8
    of its size; None where the reference link is not the root."""
    m = FreeFloatingModel.from_urdf_file(resolve_robot(name))
    Q, V = _samples(m, N=12, seed=3)
    out = m.omega_derivative_batch(Q, V)
    assert out is not None
    A, G = out
    np.testing.assert_array_equal(A, m.connection_batch(Q))
    h = 1e-5
    Gc = np.empty_like(G)
    for j in range(m.n):
        Qp, Qm = Q.copy(), Q.copy()
        Qp[:, j] += h
        Qm[:, j] -= h
        Gc[:, :, j] = (m.omega_batch(Qp, V) - m.omega_batch(Qm, V)) / (2 * h)
    assert np.max(np.abs(G - Gc)) <= 1e-8 * np.max(np.abs(Gc))
    assert np.max(np.abs(Gc)) > 1e-3  # the connection does vary with the shape
    other = FreeFloatingModel.from_urdf_file(resolve_robot('satellite_arm'), 'arm_link5')
    assert other.omega_derivative_batch(*_samples(other, N=2)) is None

"""The compiled composite-inertia kernel (gauge_ros.model.composite) against Pinocchio's
``ccrba``, row by row: the locked inertia I^S, the shape momentum L^S and the momentum map
dL^S/dqdot (Ag's angular rows) to 1e-12 of their size, at large random shapes and speeds, on
robots with revolute joints about x, y, z and unaligned axes and with aligned and unaligned
prismatic joints (Panda's fingers); trees it does not compile fall back to Pinocchio."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.robots import TELESCOPE

from gauge_ros.model import FreeFloatingModel, resolve_robot
from gauge_ros.model.composite import CompositeKernel

COMPILED = ['g1', 'solo12', 'panda', 'hextilt', 'satellite_arm', 'falling_cat',
            'planar_three_link']  # fmt: skip


@pytest.mark.parametrize('name', COMPILED)
def test_kernel_is_pinocchios_ccrba(name: str) -> None:
    m = FreeFloatingModel.from_urdf_file(resolve_robot(name))
    K = m._composite
    assert K is not None and K.n == m.n
    rng = np.random.default_rng(7)
    N = 64
    Q = rng.uniform(-2.5, 2.5, size=(N, m.n))
    Qd = rng.normal(scale=2.0, size=(N, m.n))
    I_pin, L_pin, Ag = m._ccrba_rows(Q, Qd, True)
    assert Ag is not None
    I, L = K.inertia_momentum(Q, Qd)
    I2, M = K.inertia_map(Q)

    def close(x: np.ndarray, ref: np.ndarray) -> None:
        assert np.abs(x - ref).max() <= 1e-12 * np.abs(ref).max(), np.abs(x - ref).max()

    close(I, I_pin)
    close(L, L_pin)
    close(I2, Ag[:, :, 3:6])
    close(M, Ag[:, :, 6:])
    assert np.abs(L_pin).max() > 1e-3 and np.abs(M).max() > 1e-3  # not a trivial case
    # the map is the momentum's derivative: L^S = M qdot
    close(np.einsum('kij,kj->ki', M, Qd), L_pin)


def test_panda_has_the_prismatic_kinds() -> None:
    m = FreeFloatingModel.from_urdf_file(resolve_robot('panda'))
    kinds = {j.shortname() for j in m.pin_model.joints}
    assert {'JointModelPY', 'JointModelPrismaticUnaligned'} <= kinds
    K = m._composite
    assert K is not None and int(K.prismatic.sum()) == 2


def test_trees_it_does_not_compile_fall_back() -> None:
    for m in (
        FreeFloatingModel.from_urdf_file(resolve_robot('drone_arm')),  # continuous joints
        FreeFloatingModel.from_urdf_string(TELESCOPE),
    ):
        assert m._composite is None
        assert CompositeKernel.from_pinocchio(m.pin_model) is None
        Q = np.zeros((3, m.n))
        assert m.omega_batch(Q, np.ones((3, m.n))).shape == (3, 3)

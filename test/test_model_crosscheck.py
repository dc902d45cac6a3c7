"""Cross-checks of gauge_ros.model on real URDFs (bundled + example-robot-data).

Two independent routes to the same physics:
  * the core's formula (gauge_ros.gauge.assembly.RigidBodies) applied to the bodies that
    Pinocchio's forward kinematics gives (mass, CoM, inertia, velocities per body), and
  * Pinocchio's centroidal map (ccrba / computeCentroidalMap), which FreeFloatingModel uses.
They must agree to 1e-10 for I^S, L^S, Omega and A (paper: Omega = (I^S)^-1 L^S).
Also: the connection predicts zero total angular momentum; the curvature from finite
differences agrees with Pinocchio's analytic centroidal derivatives (two analytic routes);
holonomies seen from two reference links agree up to conjugation (gauge covariance).
"""

import numpy as np
import pinocchio as pin
import pytest
from helpers.robots import model

from gauge_ros.gauge import attitude, so3
from gauge_ros.model.robots import example_robot_data_dir

ERD = example_robot_data_dir() is not None

# (robot, a non-root reference link deep in the tree)
ROBOTS = [
    ('falling_cat', 'rear'),
    ('planar_three_link', 'right'),
    ('satellite_arm', 'arm_link5'),
    ('drone_arm', 'arm_link2'),
    pytest.param(
        'solo12', 'FL_LOWER_LEG', marks=pytest.mark.skipif(not ERD, reason='no example-robot-data')
    ),
    pytest.param(
        'borinot_flying_arm_2',
        'flying_arm_2__link2',
        marks=pytest.mark.skipif(not ERD, reason='no example-robot-data'),
    ),
    pytest.param(
        'hextilt_flying_arm_5',
        'flying_arm_5__link_5',
        marks=pytest.mark.skipif(not ERD, reason='no example-robot-data'),
    ),
    pytest.param(
        'g1',
        'left_wrist_yaw_link',
        marks=pytest.mark.skipif(not ERD, reason='no example-robot-data'),
    ),
    ('telescope', 'tip'),
]


def random_state(m, seed):
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(m.lower), m.lower, -np.pi)
    hi = np.where(np.isfinite(m.upper), m.upper, np.pi)
    q = lo + (hi - lo) * rng.uniform(0.1, 0.9, m.n)
    return q, rng.normal(size=m.n)


def close(a, b, tol=1e-10):
    a, b = np.asarray(a), np.asarray(b)
    scale = max(1.0, float(np.abs(b).max()))
    err = float(np.abs(a - b).max()) / scale
    assert err <= tol, f'relative error {err:.3e} > {tol:g}\n{a}\n{b}'


@pytest.mark.parametrize('name,ref', ROBOTS)
def test_core_formula_matches_centroidal_map(name, ref):
    for frame in (None, ref):
        m = model(name, frame)
        for seed in range(3):
            q, qd = random_state(m, seed)
            gt = m.gauge_terms(q, qd)
            bodies = m.bodies(q, qd)
            close(bodies.locked_inertia(), gt.locked_inertia)
            close(bodies.shape_momentum(), gt.shape_momentum)
            close(bodies.gauge_potential(), gt.Omega)
            close(bodies.com, gt.com)
            assert bodies.total_mass == pytest.approx(m.total_mass, rel=1e-12)
            # the connection column by column: Omega for qdot = e_k
            A = gt.connection
            cols = np.column_stack(
                [m.bodies(q, np.eye(m.n)[k]).gauge_potential() for k in range(m.n)]
            )
            close(cols, A)
            close(A @ qd, gt.Omega)


@pytest.mark.parametrize('name,ref', ROBOTS)
def test_connection_predicts_zero_angular_momentum(name, ref):
    """Full free-flyer velocity v = [v_lin; omega_root = -A qdot; qdot] at a random base pose:
    Pinocchio's centroidal momentum (linear and angular) vanishes, and the reference link's own
    body angular velocity is -A_ref qdot (paper's cat equation omega = -Omega)."""
    m, mr = model(name), model(name, ref)
    pm, data = m.pin_model, pm_data(m)
    rng = np.random.default_rng(7)
    for seed in range(2):
        q, qd = random_state(m, 10 + seed)
        qp = m.pin_configuration(
            q, base_pose=(rng.normal(size=3), so3.quat_from_matrix(so3.exp(rng.normal(size=3))))
        )
        w = -m.connection(q) @ qd
        # linear base velocity (root frame) that makes the CoM still
        Ag0 = pin.computeCentroidalMap(pm, data, m.pin_configuration(q))
        vlin = -(Ag0[0:3, 3:6] @ w + Ag0[0:3, 6:] @ qd) / m.total_mass
        v = np.concatenate([vlin, w, qd])
        h = pin.computeCentroidalMomentum(pm, data, qp, v)
        scale = m.total_mass * max(1.0, float(np.abs(v).max()))
        assert np.abs(h.angular).max() < 1e-12 * scale
        assert np.abs(h.linear).max() < 1e-12 * scale
        pin.forwardKinematics(pm, data, qp, v)
        pin.updateFramePlacements(pm, data)
        fid = pm.getFrameId(ref, pin.FrameType.BODY)
        w_ref = pin.getFrameVelocity(pm, data, fid, pin.LOCAL).angular
        close(w_ref, -mr.connection(q) @ qd, 1e-12)
        close(w_ref, -mr.gauge_terms(q, qd).Omega, 1e-12)


def pm_data(m):
    return m.pin_model.createData()


def _dh_dq_connection_derivative(m, q):
    """Second analytic route: d_a A from computeCentroidalDynamicsDerivatives' dh/dq, column
    by column (v = e_b gives d(Ag e_b)/dq)."""
    pm, data = m.pin_model, pm_data(m)
    qp = m.pin_configuration(q)
    Ag = pin.computeCentroidalMap(pm, data, qp).copy()
    I, Aj = Ag[3:6, 3:6], Ag[3:6, 6:]
    dcol = np.empty((pm.nv, 3, m.n))  # [b, :, a] = d_a Ag_ang[:, b]
    for b in list(range(3, 6)) + list(range(6, pm.nv)):
        v = np.zeros(pm.nv)
        v[b] = 1.0
        dh_dq = pin.computeCentroidalDynamicsDerivatives(pm, data, qp, v, np.zeros(pm.nv))[0]
        dcol[b] = dh_dq[3:6, 6:]
    A = np.linalg.solve(I, Aj)
    out = np.empty((m.n, 3, m.n))
    for a in range(m.n):
        dI = dcol[3:6, :, a].T  # d_a I (columns = base angular)
        dAj = dcol[6:, :, a].T
        out[a] = np.linalg.solve(I, dAj - dI @ A)
    return out


@pytest.mark.parametrize('name,ref', ROBOTS)
def test_curvature_fd_matches_analytic(name, ref):
    m, mr = model(name), model(name, ref)
    q, _ = random_state(m, 3)
    F = m.curvature_matrix(q)
    assert np.allclose(F, -F.transpose(1, 0, 2), atol=1e-14)
    # the two analytic routes to dA/dq agree
    close(_dh_dq_connection_derivative(m, q), m.connection_derivatives(q), 1e-10)
    pairs = [(0, 1)] + ([(m.n - 2, m.n - 1), (1, m.n // 2)] if m.n > 3 else [])
    scale = max(1.0, float(np.abs(F).max()))
    for a, b in pairs:
        fd = m.curvature(q, a, b)  # Richardson-extrapolated central differences
        assert np.abs(fd - F[a, b]).max() < 1e-9 * scale, (a, b, fd, F[a, b])
        plain = m.curvature(q, a, b, h=1e-5)  # h -> h/2 Richardson; compare magnitude
        assert np.abs(plain - F[a, b]).max() < 1e-7 * scale
    # another reference link: FD of A_ref (a different function of q) vs U^T F_root
    Fr = mr.curvature_matrix(q)
    U = mr.reference_rotation(q)
    close(Fr[0, 1], U.T @ F[0, 1], 1e-12)
    close(mr.curvature(q, 0, 1), Fr[0, 1], 1e-9)


def _loop(q0, a, b, radius):
    def loop(tau):
        q = q0.copy()
        q[a] += radius * (np.cos(2 * np.pi * tau) - 1.0)
        q[b] += radius * np.sin(2 * np.pi * tau)
        return q

    def dloop(tau):
        d = np.zeros_like(q0)
        d[a] = -2 * np.pi * radius * np.sin(2 * np.pi * tau)
        d[b] = 2 * np.pi * radius * np.cos(2 * np.pi * tau)
        return d

    return loop, dloop


@pytest.mark.parametrize(
    'name,ref,a,b',
    [
        ('falling_cat', 'rear', 0, 1),
        ('drone_arm', 'arm_link2', 0, 1),
        ('satellite_arm', 'arm_link7', 1, 3),
    ],
)
def test_holonomy_same_up_to_conjugation_for_two_reference_links(name, ref, a, b):
    """A closed shape loop: H_ref = U(q0)^T H_root U(q0) (the reference link returns with the
    shape, so the net rotations are conjugate; paper: omega -> U^-1 omega U - U^-1 dU/dt)."""
    m, mr = model(name), model(name, ref)
    q0 = m.neutral() + 0.3
    loop, dloop = _loop(q0, a, b, 0.6)
    H_root = attitude.holonomy(m.connection, loop, n=400, dloop=dloop)
    H_ref = attitude.holonomy(mr.connection, loop, n=400, dloop=dloop)
    U0 = mr.reference_rotation(q0)
    assert so3.angle_between(H_root, np.eye(3)) > 1e-2  # a real, non-trivial rotation
    assert so3.angle_between(H_ref, U0.T @ H_root @ U0) < 1e-9
    assert so3.angle_between(H_ref, H_root) > 1e-6 or np.allclose(U0, np.eye(3))

    # the same loop sampled at 1 kHz through the streaming integrator and gauge_terms
    T = 2.0
    t = np.linspace(0.0, T, 2001)
    integ = {frame: attitude.AttitudeIntegrator() for frame in ('root', 'ref')}
    for tk in t:
        q, qd = loop(tk / T), dloop(tk / T) / T
        integ['root'].push(tk, m.gauge_terms(q, qd).Omega)
        integ['ref'].push(tk, mr.gauge_terms(q, qd).Omega)
    assert so3.angle_between(integ['root'].R, H_root) < 1e-8
    assert so3.angle_between(integ['ref'].R, H_ref) < 1e-8


def test_small_loop_rotates_by_minus_area_times_curvature():
    """C4 on a bundled robot: a small counter-clockwise circle of area pi r^2 in (q_a, q_b)
    turns the reference frame by the rotation vector -area F_ab, relative error O(r)."""
    m = model('satellite_arm')
    q0 = m.neutral() + np.array([0.3, 0.8, -0.2, 1.1, 0.4, -0.6, 0.2])
    a, b = 1, 3
    F = m.curvature_matrix(q0)[a, b]
    errs = []
    for r in (0.02, 0.01):
        loop, dloop = _loop(q0, a, b, r)
        # the loop is centred at q0 + r e_a... shift so that q0 is its centre
        centre = q0.copy()
        centre[a] += r
        loop, dloop = _loop(centre, a, b, r)
        H = attitude.holonomy(m.connection, loop, n=200, dloop=dloop)
        phi = so3.log(H)
        pred = -np.pi * r * r * F
        errs.append(np.linalg.norm(phi - pred) / np.linalg.norm(pred))
    assert errs[0] < 0.05 and errs[1] < 0.5 * errs[0] + 1e-4, errs


def test_falling_cat_cone_motion_turns_it_over():
    """Kane-Scher cone motion (bend direction circles once at a fixed bend angle) turns the
    bundled cat by a large angle about (mostly) its spine; a small cone turns it the way C4
    predicts from F at the straight shape (F_x > 0: counter-clockwise gives -x), and running
    the cone backwards undoes it."""
    m = model('falling_cat')

    def cone(beta, sign=1.0):
        return lambda tau: (
            beta * np.array([np.cos(2 * np.pi * tau), sign * np.sin(2 * np.pi * tau)])
        )

    H = attitude.holonomy(m.connection, cone(1.2), n=1000)
    assert np.degrees(so3.angle_between(H, np.eye(3))) > 150
    Hb = attitude.holonomy(m.connection, cone(1.2, -1.0), n=1000)
    assert so3.angle_between(Hb, H.T) < 1e-6  # reversed loop (same start) gives the inverse
    small = so3.log(attitude.holonomy(m.connection, cone(0.05), n=400))
    F = m.curvature(np.zeros(2), 0, 1)
    assert F[0] > 1.0
    pred = -np.pi * 0.05**2 * F
    assert np.linalg.norm(small - pred) < 0.05 * np.linalg.norm(pred)  # O(eps) relative


def test_reference_link_fixed_to_the_root_with_a_rotation():
    """A link welded to the root (a solar panel turned 90 deg about z): constant U, no J_rel:
    Omega_panel = U^T Omega_bus, I_panel = U^T I U, and the core formula agrees."""
    m, mp = model('satellite_arm'), model('satellite_arm', 'left_panel')
    U = mp.reference_rotation(m.neutral())
    assert np.allclose(U, so3.exp([0, 0, np.pi / 2]), atol=1e-12)
    q, qd = random_state(m, 5)
    g, gp = m.gauge_terms(q, qd), mp.gauge_terms(q, qd)
    close(gp.Omega, U.T @ g.Omega, 1e-12)
    close(gp.locked_inertia, U.T @ g.locked_inertia @ U, 1e-12)
    close(gp.connection, U.T @ g.connection, 1e-12)
    b = mp.bodies(q, qd)
    close(b.locked_inertia(), gp.locked_inertia)
    close(b.gauge_potential(), gp.Omega)
    close(b.com, gp.com)


def test_body_arrays_cross_product_is_numpy_cross_bit_for_bit():
    """body_arrays' 3-vector cross product (the kinetic energy monitor's, on the 1 kHz path)
    is np.cross's value to the last bit, signed zeros, infinities and NaN included."""
    from gauge_ros.model.robot import _cross3  # noqa: PLC0415 - a private helper, this test only

    rng = np.random.default_rng(7)
    vecs = rng.normal(size=(4000, 2, 3)) * 10.0 ** rng.uniform(-150, 150, size=(4000, 2, 1))
    special = np.array([[0.0, -0.0, np.inf], [-np.inf, np.nan, 1e-310]])
    with np.errstate(over='ignore', invalid='ignore'):  # inf - inf, 1e300 * 1e300 are cases
        for a, b in list(vecs) + [(special[0], special[1]), (special[1], special[0])]:
            assert _cross3(a, b).tobytes() == np.cross(a, b).tobytes()

#!/usr/bin/env python3
"""Fingerprint of the core's outputs on fixed inputs: one sha256 over exact bytes per case.

Covers the gauge core (locked inertia, connection, curvature, holonomy, the attitude
integrators incl. ``AttitudeIntegrator.push``, monitors, any-D), the model
(``FreeFloatingModel`` for falling_cat, satellite_arm, solo12, g1, hextilt_flying_arm_5:
gauge_terms, connection, connection_batch / omega_batch / omega_derivative_batch with and
without the compiled kernel, curvature, inverse dynamics, actuator limits), the estimation
(cleaning, joints, velocity fit, gaps, the fusion filter, imu_stream, a calibration on a small
generated case, the momentum regressor) and the ``gauge-ros inspect`` output.  Arrays are
hashed as dtype + shape + ``tobytes()``, floats as ``repr``, errors as class name and message,
so two runs agree only if every bit does.  No tolerances.

Run this one script (it is new in this tree) against the starting commit and against a work
tree, each first on ``PYTHONPATH``, and compare (no line may differ)::

    PY=/work/main/.venv/bin/python  # any interpreter with the project's requirements
    cd /work/base && PYTHONPATH=/work/base $PY WT/bench/fingerprint_core.py > base.txt
    cd WT && PYTHONPATH=WT $PY bench/fingerprint_core.py > wt.txt
    diff base.txt wt.txt && echo identical

It uses the API both trees share (and ``model._composite = None`` for Pinocchio's per-row
path).  ``--only SUBSTRING`` runs the cases whose name contains it, ``-v`` prints the errors
that cases catch on purpose (they are hashed too); a case that raises as a whole is named on
stderr.  The last line is the sha256 over all cases.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import gauge_ros
from gauge_ros import cli
from gauge_ros.estimation import calibration, cleaning, fusion, gaps, imu_stream, joints, velocity
from gauge_ros.gauge import (
    assembly,
    attitude,
    attitude_nd,
    curvature,
    dynamics,
    gauge,
    lie,
    monitor,
    so3,
)
from gauge_ros.model import FreeFloatingModel
from gauge_ros.model.dynamics import actuator_limits

ROBOTS = ('falling_cat', 'satellite_arm', 'solo12', 'g1', 'hextilt_flying_arm_5')
_VERBOSE = False
ROOT = str(Path(gauge_ros.__file__).resolve().parents[1])


def _feed(h: Any, x: Any) -> None:
    """Hash x by exact bytes (arrays, floats by repr, containers recursively)."""
    if isinstance(x, np.ndarray):
        h.update(f'A{x.dtype.str}{x.shape}'.encode())
        h.update(np.ascontiguousarray(x).tobytes())
    elif isinstance(x, (bool, np.bool_)):
        h.update(f'b{bool(x)}'.encode())
    elif isinstance(x, (int, np.integer)):
        h.update(f'i{int(x)}'.encode())
    elif isinstance(x, (float, np.floating)):
        h.update(f'f{float(x)!r}'.encode())
    elif isinstance(x, str):
        h.update(f's{len(x)}:{x}'.encode())
    elif x is None:
        h.update(b'N')
    elif isinstance(x, dict):
        h.update(f'd{len(x)}'.encode())
        for k in sorted(x, key=str):
            _feed(h, str(k))
            _feed(h, x[k])
    elif isinstance(x, (list, tuple)):
        h.update(f'l{len(x)}'.encode())
        for v in x:
            _feed(h, v)
    elif isinstance(x, BaseException):
        _feed(h, f'E{type(x).__name__}:{x}')
    else:
        _feed(h, np.asarray(x))


def _run(fn: Callable[[], Any]) -> Any:
    try:
        return fn()
    except Exception as exc:  # the error is part of the fingerprint
        if _VERBOSE:
            print(f'  (expected?) {type(exc).__name__}: {exc}', file=sys.stderr)
        return exc


# ------------------------------------------------------------------------------ gauge core
def _points(seed: int, N: int = 5, D: int = 3) -> tuple[Any, Any, Any]:
    rng = np.random.default_rng(seed)
    return rng.uniform(0.5, 2.0, N), rng.standard_normal((N, D)), rng.standard_normal((N, D))


def _loop(tau: float) -> Any:
    return np.array([0.3 * np.cos(2 * np.pi * tau), 0.2 * np.sin(2 * np.pi * tau)])


def _shape(q: Any) -> Any:
    """Three masses whose positions depend on two shape coordinates (a planar-ish linkage)."""
    a, b = q
    return np.array(
        [[0.0, 0.0, 0.1], [np.cos(a), np.sin(a), 0.2 * b], [np.cos(a) + np.cos(b), 0.3, np.sin(b)]]
    )


def gauge_cases() -> dict[str, Callable[[], Any]]:
    """The gauge core's cases (name -> what to hash)."""
    m, s, sd = _points(1)
    w = np.array([0.3, -0.2, 0.5])
    conn = assembly.connection_from_shape(np.array([1.0, 2.0, 1.5]), _shape)
    q0 = np.array([0.4, -0.3])
    t = np.linspace(0.0, 1.0, 41)
    Om = np.stack([np.sin(3 * t), np.cos(2 * t), t * t], axis=1)
    Omd = np.stack([3 * np.cos(3 * t), -2 * np.sin(2 * t), 2 * t], axis=1)
    I = np.array([[2.0, 0.1, 0.0], [0.1, 3.0, 0.2], [0.0, 0.2, 4.0]])
    Is = np.broadcast_to(I, (t.size, 3, 3)) * (1 + 0.1 * t)[:, None, None]
    L = np.array([0.1, 0.0, -0.2])
    qs = np.stack([0.3 * np.sin(2 * np.pi * t), 0.2 * np.cos(2 * np.pi * t)], axis=1)

    def push(L0: Any, with_I: bool) -> Any:
        integ = attitude.AttitudeIntegrator(angular_momentum=L0)
        out = []
        for k in range(t.size):
            out.append(integ.push(t[k], Om[k], Is[k] if with_I else None))
        out.append(integ.push(t[-1], Om[-1], Is[-1] if with_I else None))  # same stamp
        out.append(_run(lambda: integ.push(t[0], Om[0], Is[0] if with_I else None)))
        integ2 = attitude.AttitudeIntegrator()
        integ2.set_angular_momentum_from_body_rate(w, I, Om[0])
        # L set after samples without I^S: the midpoint inertia from the two newest samples
        integ3 = attitude.AttitudeIntegrator()
        mixed = [integ3.push(t[0], Om[0]), integ3.push(t[1], Om[1], Is[1])]
        integ3.set_angular_momentum(L)
        mixed += [integ3.push(t[k], Om[k], Is[k]) for k in range(2, 8)]
        integ4 = attitude.AttitudeIntegrator()
        integ4.push(t[0], Om[0])
        integ4.set_angular_momentum(L)
        mixed.append(_run(lambda: integ4.push(t[1], Om[1], Is[1])))
        mixed.append(_run(lambda: integ4.push(t[2], Om[2])))
        mixed.append(_run(lambda: integ4.push(t[2], [np.nan, 0, 0], Is[2])))
        mixed.append(_run(lambda: integ4.push(t[2], Om[2], Is[2][:2])))
        return (
            out,
            integ.quaternion,
            integ.omega,
            integ.angular_momentum,
            integ2.angular_momentum,
            mixed,
            integ3.n_samples,
        )

    def nd(D: int) -> Any:
        rng = np.random.default_rng(D)
        P = lie.n_pairs(D)
        tt = np.linspace(0, 1, 21)
        Omg = 0.3 * np.sin(np.outer(tt, np.arange(1, P + 1)))
        Ic = [np.eye(P) + 0.1 * np.diag(np.arange(P))] * tt.size
        mm, ss = rng.uniform(1, 2, 4), rng.standard_normal((tt.size, 4, D))
        v = rng.standard_normal(P)
        Rr = lie.project(np.eye(D) + 0.1 * rng.standard_normal((D, D)))
        return (
            lie.pairs(D),
            lie.hat(v, D),
            lie.vee(lie.hat(v, D)),
            lie.bracket(v, v[::-1].copy(), D),
            lie.expm(v, D),
            lie.dexp_inv(v, v[::-1].copy(), D),
            Rr,
            lie.rotate_pair(Rr, v),
            lie.adjoint(Rr),
            attitude_nd.integrate_attitude_nd(tt, Omg),
            attitude_nd.integrate_attitude_nd(tt, Omg, Ic, 0.1 * v),
            _run(lambda: attitude_nd.integrate_point_masses(mm, tt, ss)),
            attitude.path_ordered_rotation(np.diff(tt), Omg[:-1], Omg[1:], Omg[1:], D),
            attitude_nd.pair_momentum(np.eye(D) - np.eye(D).T + lie.hat(v, D), D),
        )

    U = so3.rotation_about([1.0, 2.0, 3.0], 0.7)
    Ud = U @ so3.hat([0.1, 0.2, -0.3])
    return {
        'so3': lambda: (
            so3.hat(w),
            so3.vee(so3.hat(w)),
            so3.exp(w),
            so3.exp(np.stack([w, 1e-6 * w, 0 * w])),
            so3.log(so3.exp(w)),
            so3.log(so3.exp(3.1 * w / np.linalg.norm(w))),
            so3.quat_from_matrix(U),
            so3.quat_from_matrix(np.stack([U, U.T, so3.exp([3.1, 0, 0])])),
            so3.quat_from_matrix_batch(np.stack([U, U.T, so3.exp([0, 3.1, 0])])),
            so3.matrix_from_quat([0.5, 0.5, -0.5, 0.1]),
            so3.quat_multiply([1, 2, 3, 4], [0.5, -1, 0.2, 0.3]),
            so3.angle_between(U, U.T),
            so3.quat_angle([1, 0, 0, 0], [0.9, 0.1, 0, 0]),
            so3.project_to_so3(U + 0.01),
            so3.dexp_inv(w, w[::-1].copy()),
            so3.dexp_inv_coefficients([0.0, 1e-9, 0.5, 4.0]),
            so3.dexp_inv_matrix(w),
        ),
        'lie_d2': lambda: nd(2),
        'lie_d3': lambda: nd(3),
        'lie_d4': lambda: nd(4),
        'assembly': lambda: (
            assembly.center(m, s, sd),
            assembly.locked_inertia(m, s),
            assembly.locked_inertia_tilde(m, s),
            assembly.inertia_tensor(m, s),
            assembly.shape_momentum(m, s, sd),
            assembly.rotational_momentum(m, s, w),
            assembly.gauge_potential(m, s, sd),
            assembly.gauge_potential_matrix(m, s, sd),
            assembly.angular_momentum(m, s, sd, w),
            assembly.kinetic_energy(m, s, sd, w),
            assembly.shape_kinetic_energy(m, s, sd),
            _run(lambda: assembly.check_invertible(np.zeros((3, 3)))),
            assembly.locked_inertia(*_points(2, 4, 4)[:2]),
            conn(q0),
        ),
        'bodies': lambda: (
            lambda b: (
                b.total_mass,
                b.com,
                b.shape,
                b.locked_inertia(),
                b.shape_momentum(),
                b.gauge_potential(),
                b.angular_momentum_body(w),
                b.kinetic_energy(w),
                b.shape_kinetic_energy(),
                monitor.kinetic_energy_split_bodies(b, w),
                gauge.transform_bodies(b, U, [0.1, 0.0, 0.2]).locked_inertia(),
            )
        )(
            assembly.RigidBodies(
                m, s, sd, np.broadcast_to(0.01 * np.eye(3), (5, 3, 3)), 0.1 * sd, list('abcde')
            )
        ),
        'curvature': lambda: (
            curvature.connection_derivative(conn, q0, 0),
            curvature.curvature(conn, q0, 0, 1),
            curvature.curvature_matrix(conn, q0),
            curvature.curvature(conn, q0, 0, 1, h=1e-3),
        ),
        'holonomy': lambda: (
            attitude.holonomy(conn, _loop, n=200),
            attitude.holonomy(conn, _loop, n=64, corners=(0.25, 0.5)),
            attitude.holonomy(
                conn,
                _loop,
                n=100,
                dloop=lambda x: (
                    2
                    * np.pi
                    * np.array([-0.3 * np.sin(2 * np.pi * x), 0.2 * np.cos(2 * np.pi * x)])
                ),
            ),
        ),
        'integrate_attitude': lambda: (
            attitude.integrate_attitude(t, Om),
            attitude.integrate_attitude(t, Om, Omega_dot=Omd),
            attitude.integrate_attitude(t, Om, method='euler'),
            attitude.integrate_attitude(t, Om, Is, L),
            attitude.integrate_attitude(t, Om, Is, L, method='euler'),
            attitude.integrate_attitude(t[:3], Om[:3]),
            _run(lambda: attitude.integrate_attitude(t[::-1], Om)),
        ),
        'integrate_shape_path': lambda: (
            attitude.integrate_shape_path(conn, t, qs),
            attitude.integrate_shape_path(conn, t, qs, np.gradient(qs, t, axis=0)),
            attitude.integrate_shape_path(conn, t, qs, method='euler'),
            attitude.integrate_shape_path(
                conn, t, qs, inertia=lambda q: I + 0.1 * q[0], angular_momentum=L
            ),
            attitude.integrate_sampled(t, Om, 0.5 * (Om[1:] + Om[:-1])),
            attitude.integrate_sampled(
                t, Om, 0.5 * (Om[1:] + Om[:-1]), Is, Is[:-1], np.tile(L, (t.size, 1))
            ),
            attitude.rkmk4_increments(np.diff(t), Om[:-1], Om[1:], Om[1:]),
            attitude.compose_increments(np.eye(3), np.tile(0.01 * w, (200, 1))),
        ),
        'push_L0': lambda: push(None, False),
        'push_L': lambda: push(L, True),
        'push_I_only': lambda: push(None, True),
        'monitor': lambda: (
            monitor.condition_number(I),
            monitor.conserved_quantity(I, w, Om[0]),
            monitor.conserved_quantity(I, w, Om[0], full_index_sum=True),
            monitor.kinetic_energy_split(m, s, sd, w),
            monitor.vibrational_energy(I, Om[0], 2.0),
            monitor.adiabatic_residual(t, Om, Om[::-1].copy()),
            monitor.discrepant_action(t, t * t),
            monitor.discrepant_action(t, t * t, Om, Is),
        ),
        'dynamics': lambda: (
            dynamics.body_rate(U, I, L, Om[0]),
            dynamics.angular_momentum_from_body_rate(U, I, w, Om[0]),
            dynamics.euler_rhs(I, L),
            dynamics.euler_rhs(I, L, w),
            dynamics.rigid_body_energy(I, w),
            dynamics.integrate_with_torque(t, Om, Is, L),
            dynamics.integrate_with_torque(t, Om, Is, L, torque=lambda x: np.array([x, 0, -x])),
            dynamics.integrate_rigid_body(t, I, omega0=w),
            dynamics.integrate_rigid_body(t, I, L0=L, torque=lambda x: np.array([0, x, 0])),
            dynamics.covariant_derivative(I, I.T, w),
            dynamics.dynamical_equation_rhs(m, s, sd, 0.1 * s, w, 0.5 * w),
            dynamics.dynamical_residual(m, s, sd, 0.1 * s, w, 0.5 * w, U, L),
        ),
        'gauge_frames': lambda: (
            gauge.frame_rate(U, Ud),
            gauge.transform_shape(s, U),
            gauge.transform_shape_velocity(s, sd, U, Ud),
            gauge.transform_attitude(U.T, U),
            gauge.transform_omega(w, U, Ud),
            gauge.transform_gauge_potential(w, U, Ud),
            gauge.transform_locked_inertia(I, U),
            gauge.principal_axes_frame(I),
            gauge.principal_axes_path(Is),
            gauge.eckart_frame(m, s, s + 0.01),
            gauge.body_frame(np.stack([U, U.T]), 1),
        ),
    }


# ------------------------------------------------------------------------------------ model
def _shapes(model: FreeFloatingModel, N: int, seed: int) -> tuple[Any, Any]:
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(model.lower), model.lower, -1.0)
    hi = np.where(np.isfinite(model.upper), model.upper, 1.0)
    Q = lo + (hi - lo) * rng.uniform(0.2, 0.8, (N, model.n))
    return Q, rng.standard_normal((N, model.n))


def model_cases(name: str) -> dict[str, Callable[[], Any]]:
    """The cases of one robot model (bundled or example-robot-data ``name``)."""
    cache: dict[str, Any] = {}

    def model() -> FreeFloatingModel:
        if 'm' not in cache:
            cache['m'] = FreeFloatingModel.from_robot(name)
        return cache['m']

    def terms() -> Any:
        mdl = model()
        Q, Qd = _shapes(mdl, 6, 0)
        out = []
        for q, qd in zip(Q, Qd):
            g = mdl.gauge_terms(q, qd)
            out += [g.locked_inertia, g.shape_momentum, g.Omega, g.total_mass, g.connection, g.com]
        q = Q[0]
        out += [
            mdl.connection(q),
            mdl.locked_inertia(q),
            mdl.shape_momentum(q, Qd[0]),
            mdl.com(q),
            mdl.reference_rotation(q),
            mdl.body_arrays(q, Qd[0]),
            mdl.neutral(),
            mdl.pin_configuration(q),
            mdl.pin_configuration(q, ([1.0, 2.0, 3.0], [0.5, 0.5, 0.5, 0.5])),
            mdl.q_from_pin_configuration(mdl.pin_configuration(q)),
            mdl.joint_names,
            mdl.body_names,
            actuator_limits(mdl),
            mdl.effort_limit,
            mdl.joint_damping,
            mdl.joint_friction,
            _run(lambda: mdl.gauge_terms(q[:-1], q)),
        ]
        b = mdl.bodies(q, Qd[0])
        out += [b.locked_inertia(), b.shape_momentum()]
        return out

    def batch(compiled: bool) -> Any:
        mdl = model()
        if not compiled:
            mdl = FreeFloatingModel.from_robot(name)
            mdl._composite = None  # Pinocchio's per-row path
        Q, Qd = _shapes(mdl, 12, 1)
        odb = mdl.omega_derivative_batch(Q, Qd)
        return (
            mdl._composite is not None,
            mdl.omega_batch(Q, Qd),
            mdl.connection_batch(Q),
            odb,
            _run(lambda: mdl.omega_batch(Q[:, :-1], Qd)),
        )

    def curv() -> Any:
        mdl = model()
        Q, _ = _shapes(mdl, 2, 2)
        q = Q[0]
        n = mdl.n
        out: list[Any] = [mdl.connection_derivatives(q, [0, n - 1])]
        out.append(mdl.curvature(q, 0, n - 1, method='analytic'))
        out.append(mdl.curvature(q, 0, min(1, n - 1), method='fd'))
        if n <= 12:
            out.append(mdl.curvature_matrix(q))
        return out

    def invdyn() -> Any:
        mdl = model()
        Q, V = _shapes(mdl, 5, 3)
        A = np.random.default_rng(4).standard_normal(Q.shape)
        Lb = np.random.default_rng(5).standard_normal((5, 3))
        return mdl.inverse_dynamics(Q, V, A), mdl.inverse_dynamics(Q, V, A, Lb)

    def other_ref() -> Any:
        mdl = model()
        link = mdl.body_names[-1]
        ref = FreeFloatingModel.from_robot(name, link)
        Q, Qd = _shapes(ref, 3, 6)
        g = ref.gauge_terms(Q[0], Qd[0])
        return (
            link,
            g.locked_inertia,
            g.Omega,
            g.connection,
            g.com,
            ref.omega_batch(Q, Qd),
            ref.connection_batch(Q),
            ref.omega_derivative_batch(Q, Qd),
            ref.curvature(Q[0], 0, ref.n - 1, method='analytic'),
        )

    return {
        f'model_{name}_terms': terms,
        f'model_{name}_batch_compiled': lambda: batch(True),
        f'model_{name}_batch_pinocchio': lambda: batch(False),
        f'model_{name}_curvature': curv,
        f'model_{name}_inverse_dynamics': invdyn,
        f'model_{name}_other_reference': other_ref,
    }


# ------------------------------------------------------------------------------- estimation
def _cat_motion(N: int = 400, rate: float = 500.0) -> tuple[FreeFloatingModel, Any, Any, Any]:
    mdl = FreeFloatingModel.from_robot('falling_cat')
    t = np.arange(N) / rate
    w = np.arange(1, mdl.n + 1) * 1.3
    Q = 0.4 * np.sin(np.outer(t, w) + 0.3)
    Qd = 0.4 * w * np.cos(np.outer(t, w) + 0.3)
    return mdl, t, Q, Qd


def estimation_cases() -> dict[str, Callable[[], Any]]:
    """The estimation's cases."""

    def clean() -> Any:
        now = [5_000]
        g = cleaning.StampGuard(lambda: now[0])
        out: list[Any] = []
        for ns in (1000, 2000, 2000, 1500, 0, 3000):
            r = _run(lambda ns=ns: g.check(ns))
            out.append(r)
            if not isinstance(r, Exception):
                g.accept(r)
        vf = cleaning.VelocityFallback()
        q = np.array([0.1, 0.2])
        out += [vf(1000, q, None), vf(2_000_000, q + 0.01, None), vf(3_000_000, q, q)]
        exc = cleaning.BadSample('nan', 'x\ny')
        out += [cleaning.one_line(ValueError('a\n b')), cleaning.error_kind(exc), str(exc)]
        return out

    def jmap() -> Any:
        mdl = FreeFloatingModel.from_robot('satellite_arm')
        seen: list[str] = []
        mp = joints.JointStateMapper(mdl, ['grip'], on_unknown=seen.append)
        names = list(mdl.joint_names)
        out: list[Any] = []
        for msg in (
            (names, np.arange(len(names)) * 0.1, None),
            (names[::-1] + ['extra'], np.arange(len(names) + 1) * 0.2, np.ones(len(names) + 1)),
            (names[:2], [0.5, 0.6], [1.0, 2.0]),
            (names, [np.nan] * len(names), None),
            (['nope'], [1.0], None),
            (names, [0.0], None),
            (['grip'] + names, np.zeros(len(names) + 1), []),
        ):
            out.append(_run(lambda msg=msg: mp.map(*msg)))
        strict = joints.JointStateMapper(mdl, strict=True)
        out.append(_run(lambda: strict.map(names + ['x'], np.zeros(len(names) + 1))))
        out += [seen, mp.ignored, mp.last_ignored, joints.unknown_joint_warning('foo')]
        return out

    def vel() -> Any:
        t = np.cumsum(np.r_[0.0, 0.002 + 1e-4 * np.sin(np.arange(59))])
        q = np.stack([np.sin(3 * t), t * t], axis=1)
        lp = velocity.LocalPolynomialVelocity(window=9, order=2)
        lp1 = velocity.LocalPolynomialVelocity(window=7, order=3, lag=1)
        pushed = [lp.push(float(a), b) for a, b in zip(t, q)]
        pushed1 = [lp1.push(float(a), b) for a, b in zip(t, q)]
        return (
            pushed,
            pushed1,
            lp.delay_samples,
            velocity.polynomial_velocity(t, q),
            velocity.polynomial_velocity(t, q[:, 0], window=5, order=1),
            velocity.fit_weights(t[:9], float(t[4]), 2),
            _run(lambda: velocity.polynomial_velocity(t[:3], q[:3])),
        )

    def gap() -> Any:
        mdl, t, Q, Qd = _cat_motion(120)
        sp = gaps.ShapePathIntegrator(mdl)
        Rs = [sp.push(float(a), b, c) for a, b, c in zip(t, Q, Qd)]
        sp2 = gaps.ShapePathIntegrator(mdl, angular_momentum=[0.01, 0.0, 0.02])
        Rs2 = [sp2.push(float(a), b, c) for a, b, c in zip(t, Q, Qd)]
        gm = gaps.GapMonitor()
        stamps = [k * 0.002 for k in range(40)] + [0.2 + k * 0.002 for k in range(40)]
        missed = [gm.push(s) for s in stamps]
        rep = gm.report()
        return (
            Rs,
            Rs2,
            sp.steps,
            missed,
            rep.line(),
            rep.missing_fraction,
            gm.warning(),
            _run(lambda: gaps.GapMonitor(-1.0)),
        )

    def fuse(shape_rate_noise: float) -> Any:
        mdl, t, Q, Qd = _cat_motion(400)
        G = [mdl.gauge_terms(a, b) for a, b in zip(Q, Qd)]
        Om = np.array([g.Omega for g in G])
        Is = np.array([g.locked_inertia for g in G])
        rng = np.random.default_rng(7)
        gyro = -Om + 0.003 + 0.002 * rng.standard_normal(Om.shape)
        fu = fusion.GyroFusion(
            1e-4, 1e-5, imu_rate=500.0, shape_rate_noise=shape_rate_noise, outlier_nis=30.0
        )
        Rs = fusion.run_fusion(fu, t, Om, Is, gyro)
        fu2 = fusion.GyroFusion(1e-4, 1e-5, imu_rate=500.0, angular_momentum=[0.0, 0.01, 0.0])
        Rs2 = []
        for k in range(50):
            fu2.gauge(float(t[k]), Om[k], Is[k])
            if k % 3 == 0:
                Rs2.append(fu2.gyro(float(t[k]) - 0.001, gyro[k]))  # late by 1 ms
        return (
            Rs,
            fu.P,
            fu.nis,
            fu.quaternion,
            fu.angular_momentum,
            fu.bias,
            fu.omega,
            fu.covariance,
            fu.attitude_covariance,
            fu.attitude_covariance_world,
            fu.angular_momentum_covariance,
            fu.bias_covariance,
            fu.omega_covariance,
            fu.odometry_covariance(),
            fu.state(),
            fu.model_error,
            fu.model_error_rate,
            fu.updates,
            fu.rejected,
            fu.late,
            Rs2,
            fu2.state(),
            fu2.late,
            fusion.imu_rotation(mdl, mdl.body_names[0]),
            _run(lambda: fusion.GyroFusion(-1.0, 0.0, imu_rate=1.0)),
        )

    def stage(mode: str) -> Any:
        mdl, t, Q, Qd = _cat_motion(300)
        G = [mdl.gauge_terms(a, b) for a, b in zip(Q, Qd)]
        rng = np.random.default_rng(11)
        integ = attitude.AttitudeIntegrator()
        log: list[Any] = []

        class Events(imu_stream.ImuEvents):
            def bad(self, kind: str, detail: str) -> None:
                log.append(('bad', kind, detail))

            def info(self, text: str) -> None:
                log.append(('info', text))

            def warning(self, text: str) -> None:
                log.append(('warning', text))

            def waiting(self, text: str | None) -> None:
                log.append(('waiting', text))

        st = imu_stream.ImuStage(integ, mode, lambda: True, Events())
        st.set_model(mdl)
        ns = (t * 1e9).astype(np.int64) + 1_000_000_000
        out = []
        for k in range(len(t)):
            g = G[k]
            gyro = -g.Omega + 0.002 * rng.standard_normal(3)
            if k % 7 == 3 and k > 10:  # a late imu sample (after a later joint sample)
                out.append(st.joint(int(ns[k]), g.Omega, g.locked_inertia))
                st.imu(int(ns[k] - 1_500_000), gyro, '', lambda: 0)
            else:
                st.imu(int(ns[k] - 250_000), gyro, '', lambda: 0)
                out.append(st.joint(int(ns[k]), g.Omega, g.locked_inertia))
            if k % 50 == 0:
                out += [st.attitude, st.quaternion, st.body_rate, st.angular_momentum]
        st.set_angular_momentum(np.array([0.0, 0.0, 0.01]))
        g = G[-1]
        out.append(_run(lambda: st.joint(int(ns[-1] + 2_000_000), g.Omega, g.locked_inertia)))
        st.reset()
        out.append(_run(lambda: st.joint(int(ns[-1] + 4_000_000), g.Omega, g.locked_inertia)))
        return out, log, st.skipped, st.reordered, st.attitude, st.quaternion

    def calib() -> Any:
        """A 0.3 kg payload on the cat's last body, from a motion the true model integrates
        (L = 0: omega = -Omega) plus a gyro bias; identified on the nominal model."""
        nominal = FreeFloatingModel.from_robot('satellite_arm')
        link = nominal.body_names[-1]
        xml = nominal.urdf_xml.replace(
            '</robot>',
            f'<link name="pl"><inertial><origin xyz="0.03 -0.02 0.05"/><mass value="0.3"/>'
            f'<inertia ixx="0.002" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.001"/>'
            f'</inertial></link><joint name="plj" type="fixed"><parent link="{link}"/>'
            f'<child link="pl"/><origin xyz="0 0 0"/></joint></robot>',
        )
        true = FreeFloatingModel.from_urdf_string(xml)
        N, rate = 300, 200.0
        t = np.arange(N) / rate
        w = 0.7 + 0.35 * np.arange(true.n)
        env = np.sin(np.pi * t / t[-1])[:, None]
        Q = 0.6 * env * np.sin(np.outer(t, w) + 0.5 * np.arange(true.n))
        Qd = np.gradient(Q, t, axis=0)
        gyro = np.array([-true.gauge_terms(a, b).Omega for a, b in zip(Q, Qd)]) + 0.002
        data = calibration.CalibrationData(t, Q, Qd, gyro)
        fit = _run(lambda: calibration.identify_payload(nominal, [data], link))
        out: list[Any] = [link, calibration.gyro_attitude(t, gyro)]
        out.append(calibration.momentum_residual(nominal, data))
        if isinstance(fit, Exception):
            out.append(fit)
        else:
            out += [vars(fit), fit.lines(), calibration.urdf_with_payload(nominal.urdf_xml, fit)]
        lf = _run(lambda: calibration.identify_links(nominal, [data], total_mass=true.total_mass))
        if isinstance(lf, Exception):
            out.append(lf)
        else:
            out += [
                vars(lf),
                lf.lines(),
                calibration.mass_change(lf),
                calibration.urdf_with_link_corrections(nominal.urdf_xml, lf),
            ]
        still = calibration.CalibrationData(t, 0 * Q, 0 * Qd, gyro)
        out.append(_run(lambda: calibration.identify_payload(nominal, [still], link)))
        return out

    def regressor() -> Any:
        rng = np.random.default_rng(3)
        return [calibration.momentum_regressor(*rng.standard_normal((2, 3))) for _ in range(4)]

    return {
        'estimation_cleaning': clean,
        'estimation_joints': jmap,
        'estimation_velocity': vel,
        'estimation_gaps': gap,
        'estimation_fusion_two_hypotheses': lambda: fuse(0.3),
        'estimation_fusion_one_hypothesis': lambda: fuse(0.0),
        'estimation_imu_stream_fuse': lambda: stage('fuse'),
        'estimation_imu_stream_latch': lambda: stage('latch'),
        'estimation_imu_stream_off': lambda: stage('off'),
        'estimation_calibration': calib,
        'estimation_regressor': regressor,
    }


# -------------------------------------------------------------------------------------- cli
def cli_cases() -> dict[str, Callable[[], Any]]:
    """``gauge-ros inspect`` runs: exit code, stdout and stderr (the source tree's path
    replaced by ``<root>``)."""

    def inspect(argv: list[str]) -> Any:
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = cli.main(['inspect', *argv])
            except SystemExit as exc:  # argparse
                rc = exc.code

        # the venv first: it may lie inside the source tree (bundled robots vs example-robot-data)
        def clean(text: str) -> str:
            return text.replace(sys.prefix, '<prefix>').replace(ROOT, '<root>')

        return rc, clean(out.getvalue()), clean(err.getvalue())

    return {
        'inspect_falling_cat': lambda: inspect(['--urdf', 'falling_cat']),
        'inspect_satellite_arm': lambda: inspect(['--urdf', 'satellite_arm', '--top', '2']),
        'inspect_solo12': lambda: inspect(['--urdf', 'solo12', '--positions', 'FL_KFE=-1.2']),
        'inspect_bad': lambda: inspect(['--urdf', 'falling_cat', '--top', '0']),
    }


def all_cases() -> dict[str, Callable[[], Any]]:
    """Every case, in a fixed order."""
    cases = gauge_cases()
    for name in ROBOTS:
        cases.update(model_cases(name))
    cases.update(estimation_cases())
    cases.update(cli_cases())
    return cases


def main(argv: list[str] | None = None) -> int:
    """Print ``name sha256`` per case and the sha256 over all of them."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--only', default='', help='run the cases whose name contains this')
    ap.add_argument('-v', action='store_true', help='print the errors that cases catch')
    args = ap.parse_args(argv)
    global _VERBOSE
    _VERBOSE = args.v
    total = hashlib.sha256()
    for name, fn in all_cases().items():
        if args.only not in name:
            continue
        h = hashlib.sha256()
        res = _run(fn)
        if isinstance(res, Exception):  # a case itself failed: say so (it is hashed too)
            print(f'{name}: raised {type(res).__name__}: {res}', file=sys.stderr)
        _feed(h, res)
        line = f'{name} {h.hexdigest()}'
        total.update(line.encode())
        print(line, flush=True)
    print(f'ALL {total.hexdigest()}')
    return 0


if __name__ == '__main__':
    sys.exit(main())

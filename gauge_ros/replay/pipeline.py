"""The offline pipeline: a recorded bag in, a :class:`ReplayResult` out (pure; no ROS node,
nothing printed).

From the joint-state samples of a bag and a robot model, predict the attitude ``R(t)`` of the
reference frame (relative to its attitude at the first sample), the gauge potential
``Omega = (I^S)^-1 L^S = A(q) qdot`` (paper eq. (15)) and the body angular velocity
``omega = (I^S)^-1 R^T L - Omega`` (eq. (31); ``omega = -Omega`` at L = 0, eq. (35)), by
integrating ``dR/dt = R [omega]x`` with the gauge core's RKMK4 scheme (4th order on SO(3),
:func:`gauge_ros.gauge.attitude.integrate_sampled`), Omega evaluated exactly at every sample
and every mid-step with ``midpoints='exact'``; by default (``'connection'``) at every sample,
the mid-steps ``A_m qdot_m`` from the local cubic of the connection and the shape interpolant's
joint velocity; with ``'spline'`` from the local cubic through Omega's sample values
(:mod:`.integration`).
With ``imu='fuse'`` the attitude, L and gyro bias come from the Kalman filter of
:mod:`gauge_ros.estimation.fusion` run over every gyro sample instead (:mod:`.imu`).
``midpoints='causal'`` is what the live gauge node computes: the bag's joint-state messages in
log order through the node's own streaming joint path (:mod:`.causal`,
:class:`gauge_ros.estimation.stream.JointStateStream`), at L = 0, or with the imu messages
merged in log order through the node's imu stage
(:class:`gauge_ros.estimation.imu_stream.ImuStage`, ``imu='fuse'`` or ``'latch'``).

Steps, batched for speed: the joint states are decoded, mapped to the model's joint order and
cleaned (:mod:`.joint_samples`); the mid-step shapes come from the shape interpolant
(:mod:`.shape`); one centroidal evaluation per sample and mid-step (:mod:`.centroidal`); the
first IMU sample, if any, sets the angular momentum ``L = R I^S (omega_imu + Omega)``
(:mod:`.imu`); one integration (:mod:`.integration`); the ground truth, when the bag has it
(:mod:`.ground_truth`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from gauge_ros._typing import FloatArray, StampArray
from gauge_ros.errors import BadInputError, ModelError
from gauge_ros.io import open_bag

from .aliases import ProgressCallback
from .causal import causal_replay
from .centroidal import connection_series, gauge_series
from .ground_truth import ground_truth
from .imu import (
    FusedImu,
    imu_angular_momentum,
    imu_link_rotation,
    read_imu,
)
from .inputs import IMU, ODOMETRY, joint_states_and_model, pick_topic
from .integration import MIDPOINTS, SampledGauge, connection_midpoints, spline_midpoints
from .joint_samples import JointSamples, count, joint_samples
from .options import ReplayOptions
from .quaternions import continuous_quaternions
from .result import ReplayResult
from .shape import shape_midpoints
from .smoother import smooth_imu

if TYPE_CHECKING:
    from gauge_ros.io import BagReader
    from gauge_ros.model import FreeFloatingModel

MAX_PASSES = 4
"""Passes over the samples, each dropping those with a singular locked inertia."""


def _ticker(
    progress: ProgressCallback | None, offset: int, total: int
) -> Callable[[int], None] | None:
    """``on_sample(k)`` for the k-th evaluation of a series starting at ``offset``."""
    if progress is None:
        return None
    return lambda k: progress(offset + k, total)


def sample_gauge(
    model: FreeFloatingModel,
    s: JointSamples,
    progress: ProgressCallback | None = None,
    midpoints: str = 'connection',
) -> tuple[SampledGauge, JointSamples]:
    """Omega and I^S at every sample and RKMK4 mid-step, and the samples they belong to.

    RKMK4 (eq. (31) integrated on SO(3)) needs the body rate at every sample and at every
    mid-step: Omega is evaluated exactly there (one centroidal map each), with the mid-step
    (q, qdot) from the shape interpolant, so each step sees the measured joint increment
    (interpolating the Omega samples instead, ``midpoints='spline'``, loses it: 2e-6 .. 6e-6
    deg against ~1e-8 deg on the 500 Hz MuJoCo runs of test_replay_accuracy).  A sample with
    a singular I^S, or the end sample of a step whose mid-step is singular, is dropped
    (counted in ``s.skipped`` as ``degenerate_inertia``) and the pass repeated on the rest.
    ``progress(done, total)``: 2N - 1 evaluations per pass (N with ``spline``).

    ``midpoints='connection'`` (the default): the connection A(q) and I^S from the local cubic
    through their sample values, times the shape interpolant's mid-step joint velocity
    (:func:`.integration.connection_midpoints`): one centroidal map per sample, and the joint
    increment seen as with ``'exact'`` (within 5 % of its error on G1's MuJoCo runs).
    ``midpoints='spline'``: the mid-step Omega and I^S from the local cubic in time through the
    sample values instead (:func:`.integration.spline_midpoints`): one centroidal map per
    sample (N evaluations per pass), O(h^4), but blind to the joint increment between samples.
    ``midpoints='exact'``: 2N - 1 evaluations per pass.
    """
    if midpoints not in MIDPOINTS:
        raise BadInputError(f'--midpoints must be one of {", ".join(MIDPOINTS)}, not {midpoints!r}')
    spline = midpoints == 'spline'
    connection = midpoints == 'connection'
    stamp, log_ns, q, qdot = s.stamp_ns, s.log_ns, s.q, s.qdot
    for _pass in range(MAX_PASSES):
        t = (stamp - stamp[0]) * 1e-9
        N = len(t)
        if spline:
            qd = shape_midpoints(t, q, qdot)[0] if qdot is None else qdot
            total = N
        else:
            qd, qm, qdm = shape_midpoints(t, q, qdot)
            total = N if connection else 2 * N - 1
        if connection:
            Om, I, ok, A = connection_series(model, q, qd, _ticker(progress, 0, total))
        else:
            Om, I, ok = gauge_series(model, q, qd, _ticker(progress, 0, total))
        if spline or connection:
            okm = np.ones(N - 1, dtype=bool)
            if ok.all() and spline:
                Omm, Im = spline_midpoints(t, Om, I)
            elif ok.all():
                Omm, Im = connection_midpoints(t, A, I, qdm)
        else:
            Omm, Im, okm = gauge_series(model, qm, qdm, _ticker(progress, N, total))
        if progress is not None:
            progress(total, total)
        bad = ~ok
        bad[1:] |= ~okm  # a singular mid-step: drop the step's end sample
        if not bad.any():
            kept = JointSamples(stamp, log_ns, q, qdot, s.skipped, s.warnings, s.ignored_joints)
            return SampledGauge(t, Om, Omm, I, Im), kept
        count(s.skipped, 'degenerate_inertia', int(bad.sum()))
        keep = ~bad
        if keep.sum() < 2:
            raise BadInputError('the locked inertia is singular at (almost) every sample')
        stamp, log_ns, q = stamp[keep], log_ns[keep], q[keep]
        qdot = qdot[keep] if qdot is not None else None
    raise BadInputError('the locked inertia is singular at too many samples')


def _require_finite(name: str, a: FloatArray) -> None:
    if not np.isfinite(a).all():
        raise BadInputError(f'non-finite {name} computed; the input is unusable')


def replay(
    bag: str | Path,
    options: ReplayOptions | None = None,
    *,
    progress: ProgressCallback | Literal[False] | None = None,
) -> ReplayResult:
    """Run the offline pipeline on ``bag`` (directory or .mcap); see the module docstring.

    A pure function of the bag and the options (it opens and closes its own reader, prints
    nothing, keeps no state), so bags can be replayed in parallel processes.

    Args:
        bag: a rosbag2 directory or a single .mcap file.
        options: what to read and how (:class:`.options.ReplayOptions`; None: the defaults).
        progress: ``progress(done, total)`` called during the centroidal evaluations (the
            joint-state messages with ``midpoints='causal'``); None or False: not called.

    Returns:
        The :class:`ReplayResult`, with the ground truth when the bag has one.

    Raises:
        GaugeRosError: a user-fixable problem (one line).
    """
    opts = ReplayOptions() if options is None else options
    opts.check()
    on_progress = progress if callable(progress) else None
    with open_bag(bag) as reader:
        warnings = list(reader.warnings)
        js_topic, model = joint_states_and_model(reader, opts)
        if opts.midpoints == 'causal':
            return _causal(reader, model, js_topic, opts, warnings, on_progress)
        return _whole_bag(reader, model, js_topic, opts, warnings, on_progress)


def _whole_bag(
    reader: BagReader,
    model: FreeFloatingModel,
    js_topic: str,
    opts: ReplayOptions,
    warnings: list[str],
    progress: ProgressCallback | None,
) -> ReplayResult:
    """``midpoints`` 'connection', 'spline' or 'exact': the cleaned samples, Omega and I^S at
    the samples and mid-steps (:func:`sample_gauge`), L from the IMU (:func:`_imu_momentum`),
    then the RKMK4 attitude and the body rate (eq. (31)), or the filter's with ``imu='fuse'``."""
    s = joint_samples(reader, js_topic, model, opts.strict_joints)
    warnings += s.warnings
    s.skipped = dict(s.skipped)
    vsrc = 'measured' if s.qdot is not None else 'differentiated positions'
    gauge, s = sample_gauge(model, s, progress, opts.midpoints)
    _require_finite('attitude', gauge.Omega)  # what a non-finite Omega would give
    _require_finite('attitude', gauge.Omega_mid)
    topic, mode, L, fused = _imu_momentum(reader, model, opts, s, gauge, warnings)
    if fused is not None:
        R, omega = fused.R, fused.omega
    else:
        use_L = bool(np.any(L != 0))
        R = gauge.attitude(L if use_L else None)
        omega = gauge.body_rate(R, L if use_L else None)
    return _result(
        reader,
        model,
        js_topic,
        s.stamp_ns,
        s.log_ns,
        s.q,
        continuous_quaternions(R),
        R,
        gauge.Omega,
        omega,
        gauge.locked_inertia,
        L,
        vsrc,
        s.skipped,
        warnings,
        topic,
        dict(s.ignored_joints),
        mode,
        fused,
        opts.namespace,
    )


def _imu_momentum(
    reader: BagReader,
    model: FreeFloatingModel,
    opts: ReplayOptions,
    s: JointSamples,
    gauge: SampledGauge,
    warnings: list[str],
) -> tuple[str, str, FloatArray, FusedImu | None]:
    """The IMU topic, the mode used ('fuse', 'latch' or 'off'), the inertial L and, with
    fuse, the whole-bag smoother's (:func:`.smoother.smooth_imu`; the causal filter of
    :func:`.imu.fuse_imu` is what the live node and ``midpoints='causal'`` run).  A fuse that
    was not asked for falls back to the latch when the IMU link is unknown (a warning)."""
    topic = ''
    imu = opts.imu
    if imu != 'off' and opts.imu_topic != '':
        required = bool(opts.imu_topic) or imu == 'fuse'
        topic = pick_topic(
            reader, opts.imu_topic, IMU, 'imu', 'IMU', required=required, namespace=opts.namespace
        )
    if imu == 'fuse' and not topic:
        raise BadInputError("--imu fuse needs an IMU topic (--imu-topic '' turns it off)")
    mode = 'off' if not topic else (imu or 'fuse')
    L: FloatArray = np.zeros(3)
    fused: FusedImu | None = None
    if mode == 'fuse':
        series = read_imu(reader, topic)
        if series.stamp_ns.size == 0:
            raise BadInputError(f'{topic}: no usable IMU sample to fuse')
        try:
            R_ri, link = imu_link_rotation(model, opts.imu_link, series.frame_id)
        except ModelError as exc:
            if imu == 'fuse' or opts.imu_link:
                raise
            warnings.append(f'{topic}: cannot fuse ({exc}); latching L from the first sample')
            mode = 'latch'
        else:
            fused = smooth_imu(
                series, int(s.stamp_ns[0]), s.stamp_ns, gauge, R_ri, link, opts.gyro_noise_density
            )
            L = fused.angular_momentum[-1]
    if mode == 'latch':
        Lm = imu_angular_momentum(reader, topic, model, s.stamp_ns, s.q, gauge, warnings)
        if Lm is not None:
            L = Lm
    return topic, mode, L, fused


def _causal(
    reader: BagReader,
    model: FreeFloatingModel,
    js_topic: str,
    opts: ReplayOptions,
    warnings: list[str],
    progress: ProgressCallback | None,
) -> ReplayResult:
    """``midpoints='causal'``: the live node's streaming estimate (:mod:`.causal`): L = 0
    (``imu`` 'off', or no IMU topic), or the node's imu stage over joint_states and imu in log
    order (``imu`` 'fuse' or 'latch'; None: 'fuse' when the bag has an IMU topic), with the
    filter options given (:meth:`.options.ReplayOptions.node_fusion`; the node's parameters
    of the same names)."""
    imu, imu_topic = opts.imu, opts.imu_topic
    topic = ''
    if imu != 'off' and imu_topic != '':
        required = bool(imu_topic) or imu in ('fuse', 'latch')
        topic = (
            pick_topic(
                reader, imu_topic, IMU, 'imu', 'IMU', required=required, namespace=opts.namespace
            )
            or ''
        )
    mode = (imu or 'fuse') if topic else 'off'
    run = causal_replay(
        reader, js_topic, model, opts.strict_joints, progress, None, topic, mode,
        opts.node_fusion(),
    )  # fmt: skip
    L = np.zeros(3) if run.angular_momentum is None else run.angular_momentum[-1]
    fused = None
    stage = run.stage
    if mode == 'fuse' and stage is not None and stage.fusion is not None:
        fu = stage.fusion
        assert run.angular_momentum is not None and run.gyro_bias is not None
        fused = FusedImu(
            run.R,
            run.omega,
            run.angular_momentum,
            run.gyro_bias,
            fu.updates,
            fu.rejected,
            fu.late,
            stage.skipped,
            stage.imu_link,
            fu.model_error,
        )
    return _result(
        reader,
        model,
        js_topic,
        run.stamp_ns,
        run.log_ns,
        run.q,
        run.quaternion,
        run.R,
        run.Omega,
        run.omega,
        run.locked_inertia,
        L,
        run.velocity_source,
        run.skipped,
        warnings + run.warnings,
        topic,
        run.ignored_joints,
        mode,
        fused,
        opts.namespace,
    )


def _result(
    reader: BagReader,
    model: FreeFloatingModel,
    js_topic: str,
    stamp_ns: StampArray,
    log_ns: StampArray,
    q: FloatArray,
    quat: FloatArray,
    R: FloatArray,
    Omega: FloatArray,
    omega: FloatArray,
    locked_inertia: FloatArray,
    L: FloatArray,
    vsrc: str,
    skipped: dict[str, int],
    warnings: list[str],
    imu_topic: str,
    ignored: dict[str, int],
    mode: str,
    fused: FusedImu | None,
    namespace: str | None = None,
) -> ReplayResult:
    """The :class:`ReplayResult`, with the bag's ground truth (when it has one, under
    ``namespace``) at the stamps; a non-finite attitude, Omega or omega is refused."""
    gt_topic = pick_topic(
        reader, None, ODOMETRY, 'ground_truth', 'ground truth', required=False, namespace=namespace
    )
    gt = None
    if gt_topic and 'ground_truth' in gt_topic:
        gt = ground_truth(reader, gt_topic, model, stamp_ns, q)
    for name, a in (('attitude', quat), ('Omega', Omega), ('omega', omega)):
        _require_finite(name, a)
    return ReplayResult(
        stamp_ns=stamp_ns,
        log_ns=log_ns,
        quaternion=quat,
        R=R,
        Omega=Omega,
        omega=omega,
        locked_inertia=locked_inertia,
        angular_momentum=L,
        joint_names=list(model.joint_names),
        reference_frame=model.reference_frame,
        joint_states_topic=js_topic,
        velocity_source=vsrc,
        skipped=skipped,
        warnings=warnings,
        imu_topic=imu_topic,
        gt_quaternion=gt,
        gt_topic=gt_topic if gt is not None else '',
        ignored_joints=ignored,
        imu_mode=mode,
        fusion=fused,
    )

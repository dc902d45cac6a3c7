"""The live gauge node's joint_states path, one message at a time (pure: numpy, no rclpy).

:class:`JointStateStream` is what :class:`gauge_ros.nodes.gauge_node.GaugeNode` does with a
sensor_msgs/JointState, in its order, so that offline replay can run the very same steps over
a bag's joint states in log order (``gauge-ros replay --midpoints causal``) and get the live
node's numbers bit for bit:

1. :class:`~gauge_ros.estimation.cleaning.StampGuard` -- the stamp must increase
   (``stamp_backwards``, ``stamp_repeated``; a zero stamp takes ``clock_ns()``);
2. :class:`~gauge_ros.estimation.joints.JointStateMapper` -- names, positions, velocities onto
   the model's shape coordinates q (paper eq. (1), ``x^j = R s^j + c``: q parametrises the
   shape ``s``); ``length_mismatch``, ``nan``, ``unknown_joint``;
3. :class:`~gauge_ros.estimation.cleaning.VelocityFallback` -- qdot by backward difference
   when the message has no velocities (causal: no look-ahead);
4. ``model.gauge_terms(q, qdot)`` -- one centroidal map: I^S, L^S and the gauge potential
   ``Omega = (I^S)^-1 L^S = A(q) qdot`` (eq. (15)); ``degenerate_inertia``;
5. :meth:`gauge_ros.gauge.attitude.AttitudeIntegrator.push` -- one RKMK4 step of
   ``dR/dt = R [omega]x``, ``omega = (I^S)^-1 R^T L - Omega`` (eq. (31); ``-Omega`` at L = 0,
   eq. (35)), its mid-step Omega from the cubic through the last four samples (causal);
   then the stamp is accepted.

A message that fails a step is counted under its kind (:func:`error_kind`) in ``counts`` --
the same kinds and numbers as the node's ``/diagnostics`` ``bad.*`` -- and changes nothing
after that step (steps 2 and 3 keep the message's q as the latest, as the node does).  The
node runs steps 1-4 with :meth:`JointStateStream.sample` and step 5 in its ``_step``
through the imu stage (:class:`gauge_ros.estimation.imu_stream.ImuStage`: the latch or the
fusion, or the plain step 5); :meth:`JointStateStream.push` runs all five,
:meth:`JointStateStream.push_imu_stage` steps 1-4 and the stage, as the node.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from gauge_ros._typing import FloatArray
from gauge_ros.estimation.cleaning import (
    BadSample,
    StampGuard,
    VelocityFallback,
    error_kind,
    one_line,
)
from gauge_ros.estimation.imu_stream import SKIP, ImuStage
from gauge_ros.estimation.joints import JointStateMapper
from gauge_ros.gauge.attitude import AttitudeIntegrator

if TYPE_CHECKING:
    from gauge_ros.model import FreeFloatingModel
    from gauge_ros.model.robot import GaugeTerms


NO_MODEL = 'joint_states before any robot model: dropped'
"""Detail of the ``no_robot_description`` kind (a message before the model is known)."""

WARM_SAMPLES = 8
"""Made-up joint samples of :func:`warm_up` (the cubic mid-step needs four)."""


def describe(exc: BaseException) -> tuple[str, str]:
    """``(kind, detail)`` of an exception met on a message: the counter (:func:`error_kind`)
    and one line (a :class:`BadSample`'s own text, else :func:`one_line`)."""
    return error_kind(exc), str(exc) if isinstance(exc, BadSample) else one_line(exc)


@dataclass
class JointSample:
    """One usable joint-state message: its stamp ``t_ns`` (int ns, after the guard), the shape
    ``q``, ``qdot`` (measured or differentiated) and the centroidal ``terms`` (I^S, L^S,
    Omega)."""

    t_ns: int
    q: FloatArray
    qdot: FloatArray
    terms: GaugeTerms


class JointStateStream:
    """joint_states -> attitude, message by message, as the live gauge node (module docstring).

    ``clock_ns()``: the stamp of a message stamped 0 (the node's clock; replay: the log time).
    ``angular_momentum``: the inertial L of the integrator (default 0).  :meth:`set_model`
    gives the model and its mapper; ``guard``, ``velocity``, ``integrator`` are the state.
    ``counts``: bad messages per kind; ``last_error``: the latest one's one-line detail.
    """

    def __init__(
        self, clock_ns: Callable[[], int], angular_momentum: ArrayLike | None = None
    ) -> None:
        self.guard = StampGuard(clock_ns)
        self.velocity = VelocityFallback()
        self.integrator = AttitudeIntegrator(angular_momentum=angular_momentum)
        self.model: FreeFloatingModel | None = None
        self.mapper: JointStateMapper | None = None
        self.counts: dict[str, int] = {}
        self.last_error = ''

    def set_model(self, model: FreeFloatingModel, mapper: JointStateMapper) -> None:
        """The robot model and the mapper of its joint names (the history is kept)."""
        self.model, self.mapper = model, mapper

    def reset(self) -> None:
        """Forget the sample history (attitude back to identity; L, model and mapper kept)."""
        self.integrator.reset()
        self.guard.reset()
        self.velocity = VelocityFallback()

    def sample(
        self,
        stamp_ns: int,
        names: Sequence[str],
        positions: ArrayLike,
        velocities: ArrayLike | None = None,
    ) -> JointSample:
        """Steps 1-4 on one message; raises (a :class:`BadSample` or the model's error) for a
        message that cannot be used -- :func:`error_kind` names its counter."""
        model, mapper = self.model, self.mapper
        if model is None or mapper is None:
            raise BadSample('no_robot_description', NO_MODEL)
        t_ns = self.guard.check(stamp_ns)
        q, qdot = mapper.map(names, positions, velocities)
        qdot = self.velocity(t_ns, q, qdot)
        return JointSample(t_ns, q, qdot, model.gauge_terms(q, qdot))

    def integrate(self, t_ns: int, Omega: ArrayLike, locked_inertia: ArrayLike) -> None:
        """Step 5: the integrator to ``t_ns`` (I^S passed only while L != 0, as the node does),
        then the stamp accepted by the guard."""
        integ = self.integrator
        use_L = bool(np.any(integ.angular_momentum != 0.0))
        integ.push(t_ns * 1e-9, Omega, locked_inertia if use_L else None)
        self.guard.accept(t_ns)

    def bad(self, exc: BaseException) -> None:
        """Count a message that failed (:func:`describe`)."""
        kind, self.last_error = describe(exc)
        self.counts[kind] = self.counts.get(kind, 0) + 1

    def push_imu_stage(
        self,
        stage: ImuStage,
        stamp_ns: int,
        names: Sequence[str],
        positions: ArrayLike,
        velocities: ArrayLike | None = None,
    ) -> tuple[JointSample, int] | None:
        """Steps 1-4, then the imu stage in place of step 5 (:meth:`ImuStage.joint`: the latch
        or the filter, on this stream's integrator), the stamp accepted unless the stage
        skipped the sample -- the gauge node's ``_on_joint_states``.  Returns the sample and
        the stage's outcome (``SKIP``, ``HOLD``, ``PUBLISH``), or None when it was bad
        (counted)."""
        try:
            s = self.sample(stamp_ns, names, positions, velocities)
            outcome = stage.joint(s.t_ns, s.terms.Omega, s.terms.locked_inertia)
        except Exception as exc:
            self.bad(exc)
            return None
        if outcome != SKIP:
            self.guard.accept(s.t_ns)
        return s, outcome

    def push(
        self,
        stamp_ns: int,
        names: Sequence[str],
        positions: ArrayLike,
        velocities: ArrayLike | None = None,
    ) -> JointSample | None:
        """All five steps on one message: the sample, or None when it was bad (counted)."""
        try:
            s = self.sample(stamp_ns, names, positions, velocities)
        except Exception as exc:
            self.bad(exc)
            return None
        try:
            self.integrate(s.t_ns, s.terms.Omega, s.terms.locked_inertia)
        except Exception as exc:
            self.bad(exc)
            return None
        return s


def warm_up(
    model: FreeFloatingModel, stage: ImuStage | None = None, samples: int = WARM_SAMPLES
) -> JointSample | None:
    """The one-time work of the per-sample path, done now (issue 22 item 7: a node calls this
    when its model arrives, so that its first joint sample is answered as fast as the rest).

    A throwaway :class:`JointStateStream` on ``model`` runs steps 1-5 over ``samples`` made-up
    samples about the neutral shape, 1 ms apart (the last one without velocities: the
    fallback's difference): the mapper's plan, the centroidal map (eq. (15)), the RKMK4 step of
    eq. (31).  With ``stage``, a throwaway copy of it (:meth:`ImuStage.spare`) takes step 5: the
    plain integrator for the first half (no imu publisher yet), then, fuse, the filter (made,
    fed the gyro the gauge predicts at L = 0, ``-Omega`` of eq. (35), and one late imu sample
    for the reorder path) or, latch, the latch.  Nothing is shared with a caller's state but
    ``model``'s scratch buffers, which every evaluation overwrites, so what the caller computes
    afterwards is bit for bit what it computed without this.

    Returns:
        The last sample (its ``terms`` are the centroidal map's), or None where the made-up
        samples were refused (e.g. a locked inertia singular at the neutral shape): then the
        real samples are refused and reported as they come.
    """
    stream = JointStateStream(lambda: 0, angular_momentum=None if stage is None else stage.L0)
    stream.set_model(model, JointStateMapper(model))
    imu_seen = [False]
    spare = None if stage is None else stage.spare(stream.integrator, lambda: imu_seen[0])
    names = list(model.joint_names)
    q0 = np.asarray(model.neutral(), dtype=float)
    rate = np.full(len(names), 0.1)
    last = None

    def clock() -> int:  # the stamp of an imu sample stamped 0 (none is)
        return 1_000_000_000

    try:
        for k in range(samples):
            t_ns = 1_000_000_000 + 1_000_000 * k
            q = q0 + 1e-3 * k * rate
            s = stream.sample(t_ns, names, q, rate if k < samples - 1 else None)
            if spare is None:
                stream.integrate(s.t_ns, s.terms.Omega, s.terms.locked_inertia)
            else:
                imu_seen[0] = 2 * k >= samples
                if imu_seen[0]:
                    gyro = -s.terms.Omega  # eq. (35): L = 0
                    spare.imu(t_ns, gyro, '', clock)
                    if k == samples - 1:  # one late sample: the filter goes back to it
                        spare.imu(t_ns - 1_500_000, gyro, '', clock)
                if spare.joint(s.t_ns, s.terms.Omega, s.terms.locked_inertia) != SKIP:
                    stream.guard.accept(s.t_ns)
                _read_state(spare)
            last = s
    except Exception:
        return None
    return last


def _read_state(stage: ImuStage) -> None:
    """What the node reads of the stage per sample (``fusion`` runs a pending reorder)."""
    stage.attitude.tolist()
    fu = stage.fusion
    if fu is None:
        stage.integrator.quaternion.tolist()
        stage.integrator.omega.tolist()
        return
    fu.quaternion.tolist()
    fu.omega.tolist()
    fu.odometry_covariance(1.0)
    fu.angular_momentum.tolist()
    fu.bias.tolist()
    fu.angular_momentum_covariance.ravel().tolist()
    np.diag(fu.covariance)
    _ = (fu.initialized, fu.model_error, fu.updates, fu.rejected, fu.late, stage.skipped)

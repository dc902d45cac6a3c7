"""The live gauge node's IMU rules, one message at a time (pure: numpy, no rclpy).

:class:`ImuStage` is what :class:`gauge_ros.nodes.gauge_node.GaugeNode` does with a
sensor_msgs/Imu and with each usable joint sample (from
:meth:`gauge_ros.estimation.stream.JointStateStream.sample`), in arrival order, so that
``gauge-ros replay --midpoints causal --imu fuse|latch`` runs the very same steps over a bag's
joint_states and imu messages merged in log order and gets the node's numbers bit for bit.
Its inputs are the messages in the order they arrive and one fact about the ROS graph, "an imu
publisher exists" (``imu_publisher()``; live: a graph query, offline: the bag has an imu
topic).  Modes:

``fuse``: :class:`gauge_ros.estimation.fusion.GyroFusion`, the error-state Kalman filter on
  (R, L, gyro bias) with the gauge prediction of paper eq. (31), ``omega = (I^S)^-1 R^T L -
  Omega``, fed by every joint sample and the gyro by every imu sample, in stamp order
  whatever the arrival order.  An imu sample newer than the latest joint sample is held until
  the joint sample after it; one between two joint samples is compared with Omega and I^S
  interpolated linearly to its stamp (inside a gap of the joint stream, over 1.5 nominal
  periods, it is skipped and counted).  An imu sample that arrives after joint samples stamped
  later (a loaded machine, a relay, another transport) is fused where its stamp puts it: the
  stage keeps the filter's state before each joint sample of the last ``reorder_window_ns``
  (:meth:`GyroFusion.snapshot`), goes back to the one before the late sample and runs the
  joint and imu samples from there again in stamp order, before the next joint sample or
  state read (lazily: a burst of late samples costs one pass).  So the filter's state depends
  on the stamps, not on the arrival order, bit for bit; what was published meanwhile stays as
  it was.  An imu sample older than the window is counted (``imu_too_late``), not fused.
  The filter exists
  from the first joint sample once an imu publisher exists; until then (a robot without an
  imu) the plain integrator runs.  While L is not known from the gyro, and an imu publisher
  exists, nothing is published, for at most ``wait`` joint samples.
``latch``: the imu sample nearest a joint sample (same stamp preferred for 20 samples, then
  within ``max_offset_ns``, at most ``wait`` samples, then the latest) sets
  ``L = R I^S (omega_imu + Omega)`` (eq. (31)); L is then held in the inertial frame.  The
  joint samples before that are not integrated (the stamp guard does not accept them).
``off``: no imu; the integrator at the given L.

What a caller does with the outcome of :meth:`ImuStage.joint`: :data:`SKIP` (not integrated,
the stamp not accepted), :data:`HOLD` (integrated and accepted, nothing published) or
:data:`PUBLISH`.  Side effects a node reports (bad-input counts, log lines, the "waiting"
diagnostic, a new L) go through :class:`ImuEvents`.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from gauge_ros._typing import FloatArray
from gauge_ros.errors import ModelError
from gauge_ros.estimation.cleaning import error_kind, one_line
from gauge_ros.estimation.fusion import GyroFusion, imu_rotation

if TYPE_CHECKING:
    from gauge_ros.gauge.attitude import AttitudeIntegrator
    from gauge_ros.model import FreeFloatingModel


IMU_MODES = ('fuse', 'latch', 'off')

SKIP, HOLD, PUBLISH = 0, 1, 2
"""Outcomes of :meth:`ImuStage.joint` (module docstring)."""

MAX_PENDING_IMU = 1000
"""imu samples held for the next joint sample at most (older ones are dropped and counted)."""
MAX_HISTORY = 2000
"""fuse: joint steps kept for late imu samples at most (besides ``reorder_window_ns``)."""

# the gauge node's parameter defaults (``GaugeNode`` declares its parameters with these)
GYRO_NOISE_DENSITY = 1e-4
"""fuse: white gyro noise, rad/s/sqrt(Hz)."""
GYRO_BIAS_RANDOM_WALK = 1e-5
"""fuse: gyro bias random walk, rad/s/sqrt(s)."""
GYRO_BIAS_STD = 0.01
"""fuse: standard deviation of the gyro bias prior, rad/s (GyroFusion ``bias_std``)."""
IMU_RATE = 500.0
"""fuse: nominal imu rate, Hz (per-sample gyro noise)."""
SHAPE_RATE_NOISE = 0.3
"""fuse: relative error of the gauge prediction under the "URDF is off" hypothesis."""
IMU_MAX_OFFSET = 0.005
"""latch: s, the imu sample that sets L lies this close to a joint sample."""
IMU_WAIT = 500
"""joint samples to wait for a matching imu sample while an imu publisher exists."""
IMU_REORDER_WINDOW = 0.1
"""fuse: s; an imu sample up to this much older than the latest joint sample is fused in
stamp order (the filter goes back to it); an older one is counted and not fused."""

WAITING = 'waiting for the first imu sample (it sets the angular momentum)'


_Saved = tuple[Any, ...]  # (GyroFusion.snapshot(), last_gauge, joint_dt, gap skips)


#: N m s: the std of an L set at run time (``gauge/set_angular_momentum``), the filter's
#: prior on it.  A set L is a statement, not a guess: at rest the gyro cannot tell a slow spin
#: from its bias (paper eq. (31): a constant offset either way), so a loose prior let a biased
#: gyro turn into L.  At 1e-3 (before) the hextilt's estimate followed its 0.003 rad/s bias
#: at rest, 2.7 deg in 8 s while the robot stood still (a servo-aware plan takes that long);
#: at 1e-6 N m s the rate it allows is below 1e-4 rad/s on the bundled robots (locked inertia
#: above 0.01 kg m^2) and the offset is learnt as bias.
SET_MOMENTUM_STD = 1e-6

#: N m s/sqrt(s): the random walk of an L set at run time (the filter's default, 1e-5, is for
#: an L found from the gyro).  The prior alone does not hold it: the random walk reopens L at
#: (1e-5)^2 per second, and at rest the gyro's bias flows into it again: 0.23 deg of drift in
#: 12 s at rest (test_estimation_imu_set_momentum), which the fused report then undid in one
#: step when the first motion switched it to the model-error hypothesis (that one does not
#: take the bias into L).  At 1e-7 the rest drifts 0.0006 deg in 12 s.
SET_MOMENTUM_RANDOM_WALK = 1e-7


class _JointStep:
    """One joint sample in the filter: stamp, Omega, I^S, the imu samples of its interval
    (previous joint stamp, this stamp] in stamp order, and the state before it."""

    __slots__ = ('t_ns', 'Omega', 'I', 'imus', 'before')

    def __init__(
        self,
        t_ns: int,
        Omega: FloatArray,
        I: FloatArray,
        imus: list[tuple[int, FloatArray]],
        before: _Saved,
    ) -> None:
        self.t_ns = t_ns
        self.Omega = Omega
        self.I = I
        self.imus = imus
        self.before = before


class ImuEvents:
    """What an :class:`ImuStage` reports; the default counts bad samples (``counts``) and
    keeps log lines (``lines``), as replay needs; the node sends them to ROS."""

    def __init__(self) -> None:
        self.counts: dict[str, int] = {}
        self.lines: list[str] = []

    def bad(self, kind: str, detail: str) -> None:
        """A bad input of ``kind`` (counted in ``counts``; ``detail`` for a log)."""
        self.counts[kind] = self.counts.get(kind, 0) + 1

    def info(self, text: str) -> None:
        """An informational log line (kept in ``lines``)."""
        self.lines.append(text)

    def warning(self, text: str) -> None:
        """A warning log line (kept in ``lines``)."""
        self.lines.append(text)

    def waiting(self, text: str | None) -> None:
        """The node's "waiting for ..." diagnostic (None: no longer waiting)."""

    def momentum(self) -> None:
        """L (or the filter) changed."""


class ImuStage:
    """The imu latch / fusion of the live gauge node (module docstring).

    ``integrator``: the joint path's :class:`AttitudeIntegrator` (latch, off, and fuse before
    an imu publisher exists).  ``imu_publisher()``: True while an imu publisher exists.
    ``angular_momentum``: the node's ``angular_momentum`` parameter (inertial L; None or []: 0;
    the integrator is given it by its owner).  The other keywords are the node's parameters of
    the same names (``imu_outlier_nis`` is ``outlier_nis``, ``imu_max_offset`` in ns is
    ``max_offset_ns``, ``imu_wait`` is ``wait``).
    """

    def __init__(
        self,
        integrator: AttitudeIntegrator,
        mode: str = 'fuse',
        imu_publisher: Callable[[], bool] = lambda: False,
        events: ImuEvents | None = None,
        *,
        angular_momentum: ArrayLike | None = None,
        gyro_noise_density: float = GYRO_NOISE_DENSITY,
        gyro_bias_random_walk: float = GYRO_BIAS_RANDOM_WALK,
        gyro_bias_std: float = GYRO_BIAS_STD,
        imu_rate: float = IMU_RATE,
        imu_link: str = '',
        shape_rate_noise: float = SHAPE_RATE_NOISE,
        outlier_nis: float = 0.0,
        max_offset_ns: int = int(1e9 * IMU_MAX_OFFSET),
        wait: int = IMU_WAIT,
        reorder_window_ns: int = int(1e9 * IMU_REORDER_WINDOW),
    ) -> None:
        if mode not in IMU_MODES:
            raise ValueError(f'imu mode must be one of {", ".join(IMU_MODES)}, not {mode!r}')
        self.integrator = integrator
        self.mode = mode
        self.imu_publisher = imu_publisher
        self.events = events if events is not None else ImuEvents()
        self.gyro_noise_density = gyro_noise_density
        self.gyro_bias_random_walk = gyro_bias_random_walk
        self.gyro_bias_std = gyro_bias_std
        self.imu_rate = imu_rate
        self.imu_link = imu_link
        self.shape_rate_noise = shape_rate_noise
        self.outlier_nis = outlier_nis
        self.max_offset_ns = max_offset_ns
        self.wait = wait
        self.reorder_window_ns = int(reorder_window_ns)
        self.model: FreeFloatingModel | None = None
        self._fusion: GyroFusion | None = None  # fuse: made at the first joint sample
        self.pending: list[tuple[int, FloatArray]] = []  # imu newer than the latest joint sample
        self.last_gauge: tuple[int, FloatArray, FloatArray] | None = None  # (ns, Omega, I^S)
        self.joint_dt: int | None = None  # nominal joint period (ns): smallest recent interval
        self._gap_skipped = 0  # imu samples not fused: in a gap of the joint stream
        self._overflow = 0  # imu samples dropped: held too long without joint samples
        # fuse: the joint samples of the last reorder_window_ns, each with the imu samples of
        # its interval (previous stamp, its stamp] and the state before it (_JointStep)
        self.history: list[_JointStep] = []
        self.dirty: int | None = None  # the first step of history to run again (late imu)
        self.reordered = 0  # imu samples fused in stamp order after later joint samples
        self._replaying = False
        self.R_ri: FloatArray | None = None  # imu axes -> reference frame, once known
        self.omega: FloatArray | None = None  # latest imu body rate
        self.samples: list[tuple[int, FloatArray]] = []  # latch: recent (ns, rate)
        self.waits = 0
        self.latch = mode == 'latch'  # the next usable imu sample latches L
        self.latched = False
        given = angular_momentum is not None and np.size(angular_momentum) > 0
        self.L0 = np.array(angular_momentum, dtype=float) if given else np.zeros(3)
        self.use_L = bool(np.any(integrator.angular_momentum != 0.0))

    @property
    def skipped(self) -> int:
        """Imu samples not fused: in a gap of the joint stream, or held too long without
        joint samples."""
        return self._gap_skipped + self._overflow

    @property
    def fusion(self) -> GyroFusion | None:
        """fuse: the filter (None before the first joint sample with an imu publisher), with
        every imu sample received so far fused in stamp order."""
        if self.dirty is not None:
            self._catch_up()
        return self._fusion

    @fusion.setter
    def fusion(self, fu: GyroFusion | None) -> None:
        self._fusion = fu
        self.history = []
        self.dirty = None

    def spare(self, integrator: AttitudeIntegrator, imu_publisher: Callable[[], bool]) -> ImuStage:
        """A stage with this one's settings and none of its state: its own ``integrator`` and
        ``imu_publisher``, its reports kept in a plain :class:`ImuEvents`, this one's model.
        The throwaway copy that :func:`gauge_ros.estimation.stream.warm_up` runs."""
        stage = ImuStage(
            integrator,
            self.mode,
            imu_publisher,
            ImuEvents(),
            angular_momentum=self.L0,
            gyro_noise_density=self.gyro_noise_density,
            gyro_bias_random_walk=self.gyro_bias_random_walk,
            gyro_bias_std=self.gyro_bias_std,
            imu_rate=self.imu_rate,
            imu_link=self.imu_link,
            shape_rate_noise=self.shape_rate_noise,
            outlier_nis=self.outlier_nis,
            max_offset_ns=self.max_offset_ns,
            wait=self.wait,
            reorder_window_ns=self.reorder_window_ns,
        )
        if self.model is not None:
            stage.set_model(self.model)
        return stage

    # model, parameters, services ---------------------------------------------------------------
    def set_model(self, model: FreeFloatingModel) -> None:
        """A (new) robot model: the imu axes are looked up again."""
        self.model = model
        self.R_ri = None
        if self.mode == 'fuse':
            self._imu_axes(model)

    def set_parameter_momentum(self, L: ArrayLike | None) -> None:
        """The ``angular_momentum`` parameter (inertial; None or empty: 0).  fuse: the L in
        force until a filter exists, and for a filter, L from now (attitude and bias kept);
        latch / off: the integrator's L, and an explicit L wins over the imu latch."""
        given = L is not None and np.size(L) > 0
        self.L0 = np.array(L, dtype=float) if given else np.zeros(3)
        if self.mode == 'fuse':
            self.integrator.set_angular_momentum(self.L0)
            if self.fusion is not None:
                self.fusion = self._new_fusion(self.fusion, self.L0 if given else None)
        else:
            self.integrator.set_angular_momentum(self.L0)
            self.latch = False
        self._momentum_changed()
        self.events.info(f'angular momentum L = {self.L0.tolist()} (parameter)')

    def set_angular_momentum(self, L: FloatArray) -> None:
        """L from now (inertial; the ``gauge/set_angular_momentum`` service).  fuse: a filter
        with that L (attitude and bias kept; the gyro still corrects it)."""
        if self.mode == 'fuse':
            self.fusion = self._new_fusion(self.fusion, L)
        else:
            self.integrator.set_angular_momentum(L)
        self.latch = False
        self._momentum_changed()

    def reset(self) -> None:
        """Forget the imu history: a new filter at the next joint sample, latch again."""
        self.fusion = None
        if self.mode != 'off':
            self.latch = self.mode == 'latch'
            self.latched = False
            self.samples = []
            self.waits = 0

    @property
    def attitude(self) -> FloatArray:
        """The current attitude R (3x3): the filter's (fuse) or the integrator's."""
        return self.fusion.R if self.fusion is not None else self.integrator.R

    @property
    def quaternion(self) -> FloatArray:
        """The current attitude (wxyz): the filter's or the integrator's."""
        fu = self.fusion
        return fu.quaternion if fu is not None else self.integrator.quaternion

    @property
    def body_rate(self) -> FloatArray:
        """The current body angular velocity: the filter's or the integrator's."""
        fu = self.fusion
        return fu.omega if fu is not None else self.integrator.omega

    @property
    def angular_momentum(self) -> FloatArray:
        """The inertial L in force: the filter's or the integrator's."""
        fu = self.fusion
        return fu.angular_momentum if fu is not None else self.integrator.angular_momentum

    # inputs --------------------------------------------------------------------------------------
    def imu(
        self, stamp_ns: int, angular_velocity: ArrayLike, frame_id: str, clock_ns: Callable[[], int]
    ) -> None:
        """One imu message: its stamp (int ns; 0: ``clock_ns()``), gyro (imu axes) and
        ``frame_id``.  A non-finite rate is counted (``imu_nan``)."""
        w = np.asarray(angular_velocity, dtype=float)
        if not np.isfinite(w).all():
            self.events.bad('imu_nan', 'non-finite imu angular velocity')
            return
        self.omega = w
        if self.mode == 'fuse':
            self._on_fused_imu(stamp_ns, w, frame_id, clock_ns)
            return
        if self.latch:
            self.samples.append((stamp_ns, w))
            del self.samples[:-50]

    def joint(self, t_ns: int, Omega: FloatArray, locked_inertia: FloatArray) -> int:
        """One usable joint sample (stamp after the guard, Omega, I^S): into the filter or the
        integrator.  Returns :data:`SKIP`, :data:`HOLD` or :data:`PUBLISH`; raises what the
        filter or integrator raises (the caller counts it, the stamp not accepted)."""
        fu = self.fusion
        # fuse: the filter once an imu publishes; until then (a robot without an imu) the
        # plain integrator, which costs a sixth of a filter step on the 1 kHz path
        if self.mode == 'fuse' and (fu is not None or self.imu_publisher()):
            if fu is None:
                L0 = self.L0 if np.any(self.L0 != 0.0) else None
                integ = self.integrator
                R0 = integ.R if integ.n_samples else None
                fu = self.fusion = self._new_fusion(None, L0, R0=R0)
            self._fuse_joint(fu, t_ns, Omega, locked_inertia)
        else:
            if self.latch and not self._latch_from_imu(t_ns, locked_inertia, Omega):
                return SKIP  # waiting for the imu sample that sets L (see _latch_from_imu)
            self.integrator.push(t_ns * 1e-9, Omega, locked_inertia if self.use_L else None)
        if fu is not None and not fu.initialized and self._imu_expected():
            return HOLD  # the filter has the sample; nothing to publish before L is known
        return PUBLISH

    # internals -----------------------------------------------------------------------------------
    def _momentum_changed(self) -> None:
        self.use_L = self.fusion is not None or bool(np.any(self.integrator.angular_momentum != 0))
        self.events.momentum()

    def _imu_expected(self) -> bool:
        """True (and counts a wait) while an imu publisher exists and its first sample has
        not come, for at most ``wait`` joint samples."""
        if self.waits < self.wait and self.imu_publisher():
            self.waits += 1
            self.events.waiting(WAITING)
            return True
        return False

    def _imu_axes(self, model: FreeFloatingModel, frame_id: str = '') -> None:
        """``R_ri`` (imu axes -> reference frame) from ``imu_link`` or the imu ``frame_id``."""
        link = self.imu_link or frame_id
        if not link:
            return  # not known yet: the reference frame until an imu message names its frame
        try:
            self.R_ri = imu_rotation(model, link)
        except ModelError as exc:
            if self.imu_link:
                self.events.bad('bad_imu_link', f'{exc}: imu axes taken as the reference frame')
            self.R_ri = np.eye(3)
        if self.fusion is not None and not self.fusion.initialized:
            self.fusion.R_ri = self.R_ri

    def _new_fusion(
        self,
        previous: GyroFusion | None = None,
        angular_momentum: ArrayLike | None = None,
        R0: FloatArray | None = None,
    ) -> GyroFusion:
        """A :class:`GyroFusion` from the parameters; ``previous``: keep its attitude, bias and
        counts (a new L at run time); ``R0``: start from this attitude (the integrator's, when
        an imu appears after joint samples were integrated without one)."""
        kw: dict[str, Any] = {}
        if R0 is not None:
            kw.update(R0=R0)
        if previous is not None:
            kw.update(R0=previous.R, bias=previous.bias)
        if angular_momentum is not None:
            kw.update(
                angular_momentum=angular_momentum,
                momentum_std=SET_MOMENTUM_STD,
                momentum_random_walk=SET_MOMENTUM_RANDOM_WALK,
            )
        fu = GyroFusion(
            self.gyro_noise_density,
            self.gyro_bias_random_walk,
            bias_std=self.gyro_bias_std,
            imu_rate=self.imu_rate,
            imu_rotation=self.R_ri,
            outlier_nis=self.outlier_nis or None,
            shape_rate_noise=self.shape_rate_noise,
            **kw,
        )
        if previous is not None:
            fu.rejected, fu.late, fu.updates = previous.rejected, previous.late, previous.updates
        self.pending = []
        self.last_gauge = None
        return fu

    def _on_fused_imu(
        self, stamp_ns: int, w: FloatArray, frame_id: str, clock_ns: Callable[[], int]
    ) -> None:
        """An imu sample in ``fuse`` mode: into the filter now if a joint sample at or after its
        stamp has been seen, else held until the next joint sample (see :meth:`_fuse_joint`)."""
        if self.R_ri is None and self.model is not None and frame_id:
            self._imu_axes(self.model, frame_id)
        if self._fusion is None or self.last_gauge is None:
            return  # no joint sample yet: nothing to correct (not a bad sample)
        t_ns = stamp_ns or clock_ns()
        if t_ns <= self.last_gauge[0]:
            self._late_imu(t_ns, w)
            return
        pending = self.pending
        pending.append((t_ns, w))
        if len(pending) > MAX_PENDING_IMU:  # no joint samples: no prediction to compare with
            pending.pop(0)
            self._overflow += 1

    def _late_imu(self, t_ns: int, w: FloatArray) -> None:
        """An imu sample stamped at or before the latest joint sample: into the interval of the
        joint step it belongs to, (previous stamp, step stamp], and that step and the ones
        after it run again from the state before it at the next joint sample or state read
        (:meth:`_catch_up`).  At the latest joint stamp with nothing to redo: fused now."""
        h = self.history
        if not h:  # no steps kept (only right after a new filter): as the filter takes it
            self._fuse_gyro(t_ns, w)
            return
        k = bisect.bisect_left([st.t_ns for st in h], t_ns)  # first step stamped >= t_ns
        if k == 0:
            first = h[0].before[1]  # last_gauge before the oldest step kept
            if first is None:
                if t_ns < h[0].t_ns:
                    return  # before the filter's first joint sample: nothing to compare with
            elif t_ns <= first[0]:
                self.events.bad(
                    'imu_too_late',
                    f'imu sample stamped {t_ns * 1e-9:.9f} s arrived '
                    f'{(h[-1].t_ns - t_ns) * 1e-9:.6f} s behind the joint samples (more than '
                    f'the reorder window, {self.reorder_window_ns * 1e-9:g} s): not fused',
                )
                return
        step = h[k]
        imus = step.imus
        at = bisect.bisect_right([s[0] for s in imus], t_ns)
        imus.insert(at, (t_ns, w))
        if self.dirty is None and k == len(h) - 1 and at == len(imus) - 1 and t_ns == step.t_ns:
            self._fuse_gyro(t_ns, w)  # in stamp order after all: what running again would do
            return
        self.reordered += 1
        self.dirty = k if self.dirty is None else min(self.dirty, k)

    def _state(self, fu: GyroFusion) -> _Saved:
        return fu.snapshot(), self.last_gauge, self.joint_dt, self._gap_skipped

    def _restore(self, fu: GyroFusion, saved: _Saved) -> None:
        snap, self.last_gauge, self.joint_dt, self._gap_skipped = saved
        fu.restore(snap)

    def _catch_up(self) -> None:
        """Run the joint steps from the first one a late imu sample went into (:attr:`dirty`)
        again, from the state saved before it, in stamp order (module docstring)."""
        k, self.dirty = self.dirty, None
        fu = self._fusion
        if k is None or fu is None:
            return
        was = fu.initialized
        self._restore(fu, self.history[k].before)
        self._replaying = was  # L was known: the "L from imu" events happened already
        try:
            for step in self.history[k:]:
                step.before = self._state(fu)
                self._run_step(fu, step)
        finally:
            self._replaying = False

    def _fuse_joint(self, fu: GyroFusion, t_ns: int, Omega: FloatArray, I: FloatArray) -> None:
        """A joint sample into the filter, with the imu samples held before it (at or before
        its stamp) in stamp order (:meth:`_run_step`); the step is kept for
        ``reorder_window_ns`` with the state before it, for imu samples that come late.  When
        the filter refuses the joint sample, its imu samples stay held for the next one."""
        pending = self.pending
        mine = [p for p in pending if p[0] <= t_ns]
        if mine:
            pending[:] = [p for p in pending if p[0] > t_ns]
            mine.sort(key=lambda p: p[0])  # stable: equal stamps keep their arrival order
        step = _JointStep(
            t_ns, np.array(Omega, dtype=float), np.array(I, dtype=float), mine, self._state(fu)
        )
        try:
            self._run_step(fu, step)
        except Exception:
            self._restore(fu, step.before)
            pending[:0] = mine
            raise
        h = self.history
        h.append(step)
        oldest = t_ns - self.reorder_window_ns
        n = 0
        while n < len(h) - 1 and (h[n].t_ns < oldest or len(h) - n > MAX_HISTORY):
            n += 1
        if n:
            del h[:n]

    def _run_step(self, fu: GyroFusion, step: _JointStep) -> None:
        """One joint step: its imu samples before its stamp, then the joint sample, then its
        imu samples at its stamp.

        The gyro is compared with the gauge prediction at its own stamp (eq. (31)); an imu
        sample between two joint samples gets Omega and I^S interpolated linearly between them
        (a held Omega would lag the prediction by up to a sample period and bias the filter).
        Inside a gap of the joint stream (an interval over 1.5 nominal periods: samples lost)
        the interpolated prediction is not trusted: those imu samples are skipped (counted)."""
        t_ns, Omega, I = step.t_ns, step.Omega, step.I
        last = self.last_gauge
        gap = False
        if last is not None:
            dt = t_ns - last[0]
            ref = self.joint_dt
            self.joint_dt = dt if ref is None else min(dt, ref + (ref >> 10) + 1)
            gap = dt > 1.5 * self.joint_dt
        at_stamp = []
        for t_i, w_i in step.imus:
            if t_i == t_ns:
                at_stamp.append((t_i, w_i))
                continue
            if last is not None and gap and t_i > last[0]:
                self._gap_skipped += 1
                continue
            if last is not None and last[0] < t_i:
                a = (t_i - last[0]) / (t_ns - last[0])
                fu.gauge(t_i * 1e-9, (1.0 - a) * last[1] + a * Omega, (1.0 - a) * last[2] + a * I)
            self._fuse_gyro(t_i, w_i)
        fu.gauge(t_ns * 1e-9, Omega, I)
        self.last_gauge = (t_ns, Omega, I)
        for t_i, w_i in at_stamp:
            self._fuse_gyro(t_i, w_i)

    def _fuse_gyro(self, t_ns: int, w: FloatArray) -> None:
        """One imu sample into the filter (propagate with the held gauge sample, correct)."""
        fu = self._fusion
        assert fu is not None
        was = fu.initialized
        try:
            fu.gyro(t_ns * 1e-9, w)
        except Exception as exc:
            self.events.bad('imu_' + error_kind(exc), one_line(exc))
            return
        if not was and fu.initialized and not self._replaying:
            self.events.waiting(None)
            self._momentum_changed()
            self.events.info(
                f'angular momentum from imu: L = {np.round(fu.angular_momentum, 9).tolist()} '
                '(inertial frame; fused with every imu sample from now on)'
            )

    def _latch_from_imu(self, t_ns: int, I: FloatArray, Omega: FloatArray) -> bool:
        """Set L = R I^S (omega_imu + Omega) (eq. (31)) from the imu sample nearest this joint
        sample.  Returns False to skip this sample: an imu publisher exists but no imu sample
        lies within ``max_offset_ns`` yet (at most ``wait`` samples, then the latest imu
        sample is used).  Without an imu publisher the stage integrates with the current L."""
        integ = self.integrator
        if not self.samples:
            return not self._imu_expected()
        t_imu, w_imu = min(self.samples, key=lambda s: abs(s[0] - t_ns))
        if t_imu != t_ns and self.waits < min(20, self.wait):
            # prefer an imu sample stamped like a joint sample (the sim stamps both alike): a
            # tumbling body's rate changes within one period, and L must match I^S and Omega
            self.waits += 1
            return False
        if abs(t_imu - t_ns) > self.max_offset_ns:
            if self.waits < self.wait:
                self.waits += 1
                return False
            t_imu, w_imu = self.samples[-1]
            self.events.warning(
                f'no imu sample within {self.max_offset_ns * 1e-6:g} ms of the '
                'joint samples: using the latest one for L'
            )
        if integ.n_samples:
            integ.reset(integ.R)  # the integral restarts here, consistent with the new L
        integ.set_angular_momentum_from_body_rate(w_imu, I, Omega)
        self.latch = False
        self.latched = True
        self.samples = []
        self.events.waiting(None)
        self._momentum_changed()
        self.events.info(
            f'angular momentum from imu (stamp offset {(t_imu - t_ns) * 1e-6:.3f} ms): '
            f'L = {np.round(integ.angular_momentum, 9).tolist()} (inertial frame, held from now on)'
        )
        return True

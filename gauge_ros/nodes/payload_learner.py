"""The ``reorient`` closed loop's learning in the planner node (:mod:`gauge_ros.nodes.planner`).

:class:`GoalLearner` -- one goal's learning: the joint_states and ``imu`` gyro samples the
planner receives over each motion, after the motion a payload fit on the candidate links
(:func:`gauge_ros.estimation.payload_learning.learn_payload`, from the latest
:data:`LEARN_RUNS` motions), and the corrected model the next correction is planned with.
The learnt model lives only as long as the goal: the next goal starts from the nominal URDF
again (a payload may be dropped between goals, and a model that changes silently across goals
would surprise a user); ``learnt_urdf_path`` writes it for a user who wants to keep it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gauge_ros.errors import GaugeRosError
from gauge_ros.estimation.calibration import PayloadFit, urdf_with_payload
from gauge_ros.estimation.cleaning import one_line
from gauge_ros.estimation.payload_learning import calibration_run, learn_payload
from gauge_ros.model import FreeFloatingModel

if TYPE_CHECKING:
    from gauge_ros.estimation.calibration import CalibrationData

#: the motions a fit uses (the latest ones; each adds its own L and gyro bias)
LEARN_RUNS = 3


class GoalLearner:
    """One ``reorient`` goal's learning of the payload its nominal model lacks.

    Args:
        nominal: the planner's model (the URDF without the payload).
        links: the candidate links (empty: the root and leaf links).
        rate_hz: the grid the samples are resampled on for a fit.
        urdf_path: where to write the calibrated URDF after each accepted fit ('' = nowhere).
    """

    def __init__(
        self, nominal: FreeFloatingModel, links: Sequence[str], rate_hz: float, urdf_path: str
    ) -> None:
        self.nominal = nominal
        self._own: FreeFloatingModel | None = None  # a copy for the fit's thread (below)
        self.links = list(links)
        self.rate_hz = float(rate_hz)
        self.urdf_path = urdf_path
        #: the corrected model (None: plan with the nominal one)
        self.model: FreeFloatingModel | None = None
        self.fit: PayloadFit | None = None
        #: one line: what was learnt, or why nothing
        self.line = 'learning: no correction so far'
        self.attempts = 0  # motions learnt from, or tried to
        self.fit_time = 0.0  # s of wall time of the latest fit
        self.fit_cpu = 0.0  # s of this thread's CPU time in it
        self.runs: list[CalibrationData] = []
        self._t0_ns = 0
        self._joints: list[tuple[int, list[str], list[float], list[float]]] = []
        self._gyro: list[tuple[int, np.ndarray]] = []
        self._imu_frame = ''

    def start_motion(self, t_start_ns: int) -> None:
        """A motion starts at ``t_start_ns``: samples stamped before are not kept."""
        self._t0_ns = int(t_start_ns)
        self._joints, self._gyro = [], []

    def joint_sample(
        self, ns: int, names: Sequence[str], positions: Sequence[float], velocities: Sequence[float]
    ) -> None:
        """A joint_states sample of the motion (names, positions, velocities as received)."""
        if ns >= self._t0_ns:
            self._joints.append((ns, list(names), list(positions), list(velocities)))

    def gyro_sample(self, ns: int, omega: np.ndarray, frame_id: str) -> None:
        """An ``imu`` gyro sample of the motion (body rates, the IMU's axes ``frame_id``)."""
        if ns >= self._t0_ns and np.all(np.isfinite(omega)):
            self._gyro.append((ns, np.asarray(omega, dtype=float)))
            self._imu_frame = self._imu_frame or frame_id

    def learn(self, window_ns: tuple[int, int] | None = None) -> str:
        """After a motion: :meth:`_learn`, and any unforeseen error (a bug, not a refusal) as a
        line that keeps the model as it was, never an exception that would end the goal.

        Safe to run in a thread of its own while the node's executor goes on (the planner does):
        it reads only the samples recorded before it started and fits on its own copy of the
        nominal model (a model's Pinocchio data is not thread-safe, and the node's model may
        plan a ``plan_attitude`` request meanwhile)."""
        try:
            return self._learn(window_ns)
        except Exception as exc:
            self.line = f'learning: internal error ({one_line(exc)}); ' + self._kept()
            return self.line

    def _model(self) -> FreeFloatingModel:
        if self._own is None:
            self._own = self.nominal.with_reference_frame(self.nominal.reference_frame)
        return self._own

    def _learn(self, window_ns: tuple[int, int] | None) -> str:
        """After a motion: add it as a run and fit the payload from the latest
        :data:`LEARN_RUNS` runs, on the candidate links (once a payload is learnt, on its link
        first: the candidates again only if that fit is refused).  An accepted fit replaces
        :attr:`model`; a refusal keeps the model as it was (nominal, or the previous fit) and
        says why.  Never raises.

        Args:
            window_ns: (first, last) stamps of the samples to use (default all of the motion):
                the motion from just before it started moving to its settled end.

        Returns:
            :attr:`line`.
        """
        t0, c0 = time.perf_counter(), time.thread_time()
        self.attempts += 1
        if window_ns is not None:
            lo, hi = window_ns
            self._joints = [s for s in self._joints if lo <= s[0] <= hi]
            self._gyro = [s for s in self._gyro if lo <= s[0] <= hi]
        try:
            run = self._run()
        except GaugeRosError as exc:
            self.line = f'learning: this motion is not used ({one_line(exc)}); ' + self._kept()
            return self.line
        if run is None:
            self.line = (
                'no learning: no imu gyro samples over the motion (the model error cannot be '
                'identified from the joints alone); ' + self._kept()
            )
            return self.line
        self.runs = (self.runs + [run])[-LEARN_RUNS:]
        try:
            out = None
            if self.fit is not None:
                out = learn_payload(self._model(), self.runs, [self.fit.link])
            if out is None or out.fit is None:
                out = learn_payload(self._model(), self.runs, self.links)
        except GaugeRosError as exc:
            self.fit_time = time.perf_counter() - t0
            self.fit_cpu = time.thread_time() - c0
            self.line = f'learning: no fit ({one_line(exc)}); ' + self._kept()
            return self.line
        self.fit_time = time.perf_counter() - t0
        self.fit_cpu = time.thread_time() - c0
        if out.fit is None:
            self.line = f'learning: {out.summary}; ' + self._kept()
            return self.line
        try:
            xml = urdf_with_payload(self.nominal.urdf_xml, out.fit)
            nom = self.nominal
            model = FreeFloatingModel(
                xml,
                nom.reference_frame,
                locked_joints=nom.locked_joints,
                ignore_joints=nom.ignore_joints,
                source='learnt payload',
            )
            if model.joint_names != nom.joint_names:
                raise GaugeRosError('the calibrated model has other joints')
        except GaugeRosError as exc:
            self.line = f'learning: {out.summary}, not usable ({one_line(exc)}); ' + self._kept()
            return self.line
        self.model, self.fit = model, out.fit
        n = len(self.runs)
        samples = sum(int(r.t.size) for r in self.runs)
        self.line = (
            f'learnt {out.summary} from {n} motion(s) ({samples} samples at '
            f'{self.rate_hz:g} Hz, {len(self._joints)} joint_states and {len(self._gyro)} imu '
            f'over the latest; {self.fit_time:.2g} s, {self.fit_cpu:.2g} s of CPU); '
            'planning the corrections with it'
        )
        if self.urdf_path:
            try:
                Path(self.urdf_path).write_text(xml, encoding='utf-8')
                self.line += f'; calibrated URDF written to {self.urdf_path}'
            except OSError as exc:
                self.line += f'; calibrated URDF not written ({one_line(exc)})'
        return self.line

    def _kept(self) -> str:
        if self.fit is None:
            return 'planning on the nominal model'
        return f'keeping the payload learnt before ({self.fit.mass:.3g} kg on {self.fit.link})'

    def _run(self) -> CalibrationData | None:
        """The motion's samples as a calibration run (None without gyro samples)."""
        if len(self._gyro) < 2:
            return None
        m = self._model()
        js = sorted(self._joints, key=lambda s: s[0])
        if len(js) < 2:
            raise GaugeRosError(f'{len(js)} joint_states samples over the motion')
        q = np.empty((len(js), m.n))
        qd = np.empty((len(js), m.n))
        have_v = True
        for k, (_, names, pos, vel) in enumerate(js):
            v = vel if len(vel) == len(pos) else None
            have_v = have_v and v is not None
            q[k], qd[k] = m.joint_state_to_q(names, pos, v, q_default=m.neutral())
        tj = np.array([s[0] for s in js], dtype=np.int64)
        keep = np.concatenate([[True], np.diff(tj) > 0])  # one sample per stamp
        gy = sorted(self._gyro, key=lambda s: s[0])
        tg = np.array([s[0] for s in gy], dtype=np.int64)
        gkeep = np.concatenate([[True], np.diff(tg) > 0])
        ns0 = int(min(tj[0], tg[0]))
        R = None
        if self._imu_frame and self._imu_frame != m.reference_frame:
            from gauge_ros.estimation.fusion import imu_rotation  # noqa: PLC0415 - rare path

            try:
                R = imu_rotation(m, self._imu_frame)
            except GaugeRosError:
                R = None  # not a link of the model: its axes are the reference frame's
        return calibration_run(
            (tj[keep] - ns0) * 1e-9,
            q[keep],
            qd[keep] if have_v else None,
            (tg[gkeep] - ns0) * 1e-9,
            np.array([s[1] for s in gy])[gkeep],
            rate_hz=self.rate_hz,
            imu_rotation=R,
        )

    def fill(self, msg: Any) -> None:
        """Set the ``learnt_*`` and ``learning`` fields of a Reorient feedback or result."""
        msg.learning = self.line
        fit = self.fit
        if fit is None:
            msg.learnt_link = ''
            msg.learnt_mass = msg.learnt_mass_std = 0.0
            return
        msg.learnt_link = fit.link
        msg.learnt_mass = float(fit.mass)
        msg.learnt_mass_std = float(fit.mass_std)
        msg.learnt_com.x, msg.learnt_com.y, msg.learnt_com.z = (float(c) for c in fit.com)
        sx, sy, sz = (float(c) for c in fit.com_std)
        msg.learnt_com_std.x, msg.learnt_com_std.y, msg.learnt_com_std.z = sx, sy, sz

    def diagnostics(self, diag: Any) -> None:
        """The learnt payload as ``/diagnostics`` key-values (``learnt_link`` '' = none)."""
        fit = self.fit
        diag.set('learning', self.line)
        diag.set('learnt_link', fit.link if fit else '')
        diag.set('learnt_mass', float(fit.mass) if fit else math.nan)
        diag.set('learnt_mass_std', float(fit.mass_std) if fit else math.nan)
        diag.set(
            'learnt_com',
            ' '.join(f'{c:.4g}' for c in fit.com) if fit else '',
        )
        diag.set('learn_time', float(self.fit_time))

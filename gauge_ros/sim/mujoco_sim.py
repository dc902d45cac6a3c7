"""MuJoCo free-floating simulator: the independent physics that the gauge core is checked against.

A URDF (any ``robot_description``) is loaded with MuJoCo's own URDF parser, with mesh geometry
and visuals stripped (no ``package://`` files needed; only the ``<inertial>`` elements matter),
and a free joint is added to the root link through :class:`mujoco.MjSpec`.  No contacts, no
armature, no springs.  The hardware is honest by default: the URDF's joint ``<dynamics damping
friction>`` is kept (viscous damping and Coulomb friction loss) and every servo's torque is
clamped at the URDF ``<limit effort>``.  All joint forces (servos, damping, friction, limits) are
*internal* (equal and opposite torques on the two links of a joint), so the total linear and
angular momentum are conserved, as the paper assumes (L = R I^S (omega + Omega) constant,
paper eq. for L with ``omega = (I^S)^-1 R^T L - Omega``).

Conventions (the gauge_ros ones, see docs/DESIGN.md):

* ``joint_names``: one coordinate per movable URDF joint (revolute, continuous, prismatic), in
  the order Pinocchio's URDF parser gives them (depth first from the root link, the child joints
  of each link sorted by joint name), so the same order as ``gauge_ros.model``.
* Base: the URDF root link frame (not its inertial frame).  ``base_pose() -> (p, q_wxyz)`` maps
  root-link coordinates to world ones (``R`` of paper eq. (1) ``x = R s + c`` up to the CoM
  offset).  MuJoCo's free joint stores ``qpos = [p (world), quat (w, x, y, z)]`` and
  ``qvel = [v (world), omega (root-link axes)]``; ``alignfree`` is off so the body frame stays
  the link frame.
* Base angular velocity ``omega`` in root-link axes: ``dR/dt = R [omega]x``.
* Angular momentum about the total CoM in world axes.

Servos: one MuJoCo ``general`` actuator per joint, an affine PD
``tau = kp (q_ref - q) + kd (qdot_ref - qdot) + tau_ff`` evaluated inside every RK4 stage:
gain ``kp`` on the activation ``u = q_ref + (kd/kp) qdot_ref + tau_ff/kp``, bias
``[0, -kp, -kd]``.  The activation is an integrator state (``u' = ctrl``) set to the target at
each step boundary with ``ctrl`` its slope over the step, so the target moves continuously
within a step instead of jumping (a held target would make the joint accelerations, and the
IMU, saw-tooth at the step rate by ``wn^2 qdot dt``).  ``tau_ff`` (default on) is the
free-floating inverse dynamics at the reference, evaluated every few steps and interpolated
linearly.  All of it is joint torque, i.e. internal: it cannot change the total momentum.
Gains come from the joint-space inertia: with ``m_i = 1 / (M^-1)_ii`` the inertia joint i
sees when pushed with the base and the other joints free (M: MuJoCo's full mass matrix, base
included; this choice bounds every servo mode by ``sqrt(n) wn``),
``kp_i = m_i wn^2`` and ``kd_i = 2 zeta m_i wn``, ``wn = 2 pi servo_frequency``; computed at
the reset configuration and (default) rescheduled at the reference every few steps.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from gauge_ros._typing import FloatArray
from gauge_ros.errors import BadInputError, ModelError, UnknownJointError
from gauge_ros.trajectory import JointTrajectory

from .mjcf import (
    FREE_JOINT,
    WORLD_ALIAS,
    build_spec,
    compile_spec,
    mj_body_name,
    strip_urdf,
    urdf_joint_order,
    vec3,
)

__all__ = ['FreeFloatingSim', 'SimRecord', 'strip_urdf', 'urdf_joint_order']

#: joint values: (n,) in ``joint_names`` order, a mapping name -> value, or None (a default)
PositionsArg = ArrayLike | Mapping[str, float] | None


@dataclass
class SimRecord:
    """Samples taken by :meth:`FreeFloatingSim.record` (arrays, first axis = sample)."""

    t: np.ndarray  # (N,) s
    q: np.ndarray  # (N, n) measured joint positions
    qdot: np.ndarray  # (N, n) measured joint velocities
    base_position: np.ndarray  # (N, 3) root link origin, world
    base_quaternion: np.ndarray  # (N, 4) wxyz, root link -> world
    base_angular_velocity: np.ndarray  # (N, 3) root-link axes
    angular_momentum: np.ndarray  # (N, 3) about the CoM, world axes
    joint_names: list

    def rotations(self) -> np.ndarray:
        """(N, 3, 3) base rotation matrices."""
        out = np.empty((len(self.t), 3, 3))
        for k, qu in enumerate(self.base_quaternion):
            m = np.empty(9)
            mujoco.mju_quat2Mat(m, qu)
            out[k] = m.reshape(3, 3)
        return out


class FreeFloatingSim:
    """A free-floating robot in MuJoCo (see module docstring for conventions).

    Parameters
    ----------
    urdf_xml : URDF text (``robot_description``).
    timestep : RK4 step in s (default 2e-4).
    gravity : world gravity (default zero: free floating).
    base_angular_velocity : initial base angular velocity (root-link axes), with the CoM at rest.
    initial_positions : initial joint positions, (n,) in ``joint_names`` order or a mapping
        name -> value (missing joints: 0 clipped into the limits).
    servo_frequency : servo natural frequency in Hz (``wn = 2 pi f``), default 20.
    servo_damping_ratio : zeta, default 1 (critical).
    joint_limits : keep the URDF position limits as MuJoCo limit constraints (internal forces;
        default True).
    effort_limits : clamp each joint's total servo torque (PD + feedforward) to the URDF
        ``<limit effort>`` (default True; an effort <= 0 counts as no limit).  False: unlimited.
    joint_damping : viscous joint damping in N m s/rad for every joint; default None keeps the
        URDF's ``<dynamics damping>`` (0 where it gives none).
    joint_friction : Coulomb friction loss in N m for every joint; default None keeps the URDF's
        ``<dynamics friction>`` (MuJoCo ``frictionloss``).
    payload : ``(link, mass, (x, y, z))``: a point mass welded to ``link`` at ``(x, y, z)`` in
        the link frame, in the MuJoCo model only (a mass error against the URDF that a planner
        or estimator receives).  Default None.
    integrator : MuJoCo integrator name, default 'RK4' (the default Euler does not conserve
        angular momentum well for light links).
    joint_order : optional list of the movable joint names in the order wanted (default
        Pinocchio's order, :func:`urdf_joint_order`).
    gain_schedule : recompute the gains from the joint-space inertia at the reference every
        ``feedforward_every`` steps (default True; the apparent inertia of a joint can change by
        orders of magnitude as the robot folds).  False: gains from the reset configuration.
    feedforward : 'inverse_dynamics' (default): add the joint torques of the free-floating
        inverse dynamics at the reference (exact computed torque for the whole robot, base
        free), refreshed every ``feedforward_every`` steps; 'none': PD only.
    balance_inertia : let MuJoCo repair inertias that violate the triangle inequality (changes
        the physics against the URDF; default False, such a URDF raises ModelError).
    """

    # servo gains (per joint) and the apparent inertia they come from, set at every reset
    _m_app: FloatArray
    _kp: FloatArray
    _kd: FloatArray

    def __init__(
        self,
        urdf_xml: str,
        timestep: float = 2e-4,
        gravity: ArrayLike = (0.0, 0.0, 0.0),
        base_angular_velocity: ArrayLike | None = None,
        initial_positions: PositionsArg = None,
        *,
        servo_frequency: float = 20.0,
        servo_damping_ratio: float = 1.0,
        joint_limits: bool = True,
        effort_limits: bool = True,
        joint_damping: float | None = None,
        joint_friction: float | None = None,
        payload: tuple[str, float, ArrayLike] | None = None,
        integrator: str = 'RK4',
        joint_order: Sequence[str] | None = None,
        balance_inertia: bool = False,
        feedforward: str = 'inverse_dynamics',
        feedforward_every: int = 10,
        gain_schedule: bool = True,
    ) -> None:
        if not (timestep > 0 and math.isfinite(timestep)):
            raise BadInputError(f'timestep must be a positive number, got {timestep!r}')
        if not (servo_frequency > 0 and math.isfinite(servo_frequency)):
            raise BadInputError(f'servo_frequency must be positive, got {servo_frequency!r}')
        self.urdf_xml = urdf_xml
        self._root_link, names = urdf_joint_order(urdf_xml)
        if joint_order is not None:
            jo = [str(j) for j in joint_order]
            if sorted(jo) != sorted(names):
                raise BadInputError(
                    f'joint_order {jo} is not a permutation of the URDF movable joints {names}'
                )
            names = jo
        self._names = names
        self._index = {j: i for i, j in enumerate(names)}
        self._build(
            strip_urdf(urdf_xml),
            timestep,
            gravity,
            joint_limits,
            effort_limits,
            (joint_damping, joint_friction),
            integrator,
            balance_inertia,
            payload,
        )
        if feedforward not in ('inverse_dynamics', 'none'):
            raise BadInputError(
                f"feedforward must be 'inverse_dynamics' or 'none', got {feedforward!r}"
            )
        self._ff_mode = feedforward
        self._ff_every = max(1, int(feedforward_every))
        self._gain_schedule = bool(gain_schedule)
        self._ff_last: tuple[float, FloatArray] | None = None
        self._scratch = mujoco.MjData(self.model)
        self._Mbuf = np.zeros((self.model.nv, self.model.nv))
        self._wn = 2.0 * math.pi * float(servo_frequency)
        self._zeta = float(servo_damping_ratio)
        self._servo_on = True
        self._traj: JointTrajectory | None = None
        self._traj_cols: np.ndarray | None = None
        self._traj_t0 = 0.0
        self._hold_q = np.zeros(self.num_joints)
        self._hold_qd = np.zeros(self.num_joints)
        self._init_positions = self._positions_arg(initial_positions, self.neutral())
        self._init_omega = (
            None
            if base_angular_velocity is None
            else vec3(base_angular_velocity, 'base_angular_velocity')
        )
        self.reset(self._init_positions, base_angular_velocity=self._init_omega)

    # ------------------------------------------------------------------ construction
    def _build(
        self,
        xml: str,
        timestep: float,
        gravity: ArrayLike,
        joint_limits: bool,
        effort_limits: bool,
        passive: tuple[float | None, float | None],
        integrator: str,
        balance_inertia: bool,
        payload: tuple[str, float, ArrayLike] | None,
    ) -> None:
        """The MuJoCo model of the stripped URDF (:func:`.mjcf.build_spec`) and its address
        tables."""
        spec = build_spec(
            xml,
            self._root_link,
            self._names,
            timestep,
            gravity,
            joint_limits,
            effort_limits,
            passive,
            integrator,
            balance_inertia,
            payload,
        )
        self._spec = spec
        self._address_tables(compile_spec(spec), timestep)

    def _address_tables(self, model: mujoco.MjModel, timestep: float) -> None:
        """Data, and the addresses of the joints, servos and sensors in ``joint_names`` order;
        the position limits."""
        self.model = model
        self.data = mujoco.MjData(model)
        self._root_body = model.body(mj_body_name(self._root_link)).id
        free = model.joint(FREE_JOINT)
        if free.id != 0 or model.jnt_qposadr[free.id] != 0 or model.jnt_dofadr[free.id] != 0:
            raise ModelError('internal: the free joint is not the first MuJoCo joint')
        mj_names = [model.joint(i).name for i in range(1, model.njnt)]
        if sorted(mj_names) != sorted(self._names):
            raise ModelError(
                f'MuJoCo joints {mj_names} differ from the URDF movable joints {self._names}'
            )
        jid = [model.joint(j).id for j in self._names]
        self._qadr = np.array([model.jnt_qposadr[i] for i in jid], dtype=int)
        self._vadr = np.array([model.jnt_dofadr[i] for i in jid], dtype=int)
        self._act = np.array([model.actuator('servo_' + j).id for j in self._names], dtype=int)
        self._actadr = np.array([model.actuator_actadr[a] for a in self._act], dtype=int)
        # views into MuJoCo's memory (attribute access builds a new view each time: slow)
        self._v_gain = model.actuator_gainprm
        self._v_bias = model.actuator_biasprm
        lo = np.full(len(jid), -np.inf)
        hi = np.full(len(jid), np.inf)
        for k, i in enumerate(jid):
            if model.jnt_limited[i]:
                lo[k], hi[k] = model.jnt_range[i]
        self.lower, self.upper = lo, hi
        self._damping = np.array(model.dof_damping[self._vadr], dtype=float)
        self._friction = np.array(model.dof_frictionloss[self._vadr], dtype=float)
        eff = np.full(len(jid), np.inf)
        for k, i in enumerate(jid):
            if model.jnt_actfrclimited[i]:
                eff[k] = float(np.max(np.abs(model.jnt_actfrcrange[i])))
        self._effort = eff
        gyro, acc = model.sensor('gyro'), model.sensor('accelerometer')
        self._gyro_adr = int(model.sensor_adr[gyro.id])
        self._acc_adr = int(model.sensor_adr[acc.id])
        self._dt = float(timestep)
        self._fresh = False

    def _positions_arg(
        self, q: PositionsArg, default: FloatArray, what: str = 'joint positions'
    ) -> FloatArray:
        n = self.num_joints
        if q is None:
            return default.copy()
        out = default.copy()
        if isinstance(q, Mapping):
            for name, val in q.items():
                if name not in self._index:
                    raise UnknownJointError(
                        f'{what}: unknown joint {name!r} (the robot has {self._names})'
                    )
                out[self._index[name]] = float(val)
        else:
            try:
                a = np.asarray(q, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                raise BadInputError(f'{what}: not numeric') from None
            if a.shape != (n,):
                raise BadInputError(f'{what}: {a.shape[0]} values for {n} joints')
            out = a.copy()
        if not np.all(np.isfinite(out)):
            raise BadInputError(f'{what}: NaN or infinite value')
        return out

    # ------------------------------------------------------------------ properties
    @property
    def joint_names(self) -> list[str]:
        """The movable joints, one coordinate each, in the simulator's order."""
        return list(self._names)

    @property
    def num_joints(self) -> int:
        """n, the number of movable joints."""
        return len(self._names)

    @property
    def root_link(self) -> str:
        """The URDF root link (the floating base)."""
        return self._root_link

    @property
    def body_names(self) -> list[str]:
        """The MuJoCo bodies (URDF links and the payload; ``world`` by its URDF name)."""
        names = [self.model.body(i).name for i in range(1, self.model.nbody)]
        return ['world' if b == WORLD_ALIAS else b for b in names]

    @property
    def total_mass(self) -> float:
        """Mass of the whole robot (kg), payload included."""
        return float(self.model.body_subtreemass[self._root_body])

    @property
    def timestep(self) -> float:
        """The integrator step (s)."""
        return self._dt

    @property
    def time(self) -> float:
        """Simulated time (s)."""
        return float(self.data.time)

    @property
    def effort_limit(self) -> FloatArray:
        """(n,) servo torque clamp per joint (N m or N; inf: unlimited)."""
        return self._effort.copy()

    @property
    def joint_damping(self) -> FloatArray:
        """(n,) viscous damping per joint in the MuJoCo model (N m s/rad)."""
        return self._damping.copy()

    @property
    def joint_friction(self) -> FloatArray:
        """(n,) Coulomb friction loss per joint in the MuJoCo model (N m)."""
        return self._friction.copy()

    @property
    def kp(self) -> np.ndarray:
        """(n,) servo stiffness ``kp_i = m_i wn^2`` now."""
        return self._kp.copy()

    @property
    def kd(self) -> np.ndarray:
        """(n,) servo damping ``kd_i = 2 zeta m_i wn`` now."""
        return self._kd.copy()

    @property
    def apparent_inertia(self) -> np.ndarray:
        """``m_i = 1/(M^-1)_ii`` (kg m^2 or kg), the servo gains' basis (at the last reset, or
        the last scheduling point)."""
        return self._m_app.copy()

    def neutral(self) -> np.ndarray:
        """Zero joint positions clipped into the limits."""
        return np.clip(np.zeros(self.num_joints), self.lower, self.upper)

    # ------------------------------------------------------------------ state
    def reset(
        self,
        q0: PositionsArg = None,
        qdot0: PositionsArg = None,
        base_angular_velocity: ArrayLike | None = None,
        time: float = 0.0,
    ) -> None:
        """Base at the world origin with identity attitude, joints at ``q0`` (default: the
        constructor's ``initial_positions``) with velocities ``qdot0`` (default 0).

        The base velocity is chosen so that the total linear momentum is zero (CoM at rest), and
        the total angular momentum is zero unless ``base_angular_velocity`` (root-link axes) is
        given, which then fixes the base rate (L follows from it).  Servo gains are recomputed
        at this configuration and the servo holds ``q0``; any trajectory is dropped.
        """
        q0 = self._positions_arg(q0, self._init_positions)
        qd0 = self._positions_arg(qdot0, np.zeros(self.num_joints), 'joint velocities')
        if base_angular_velocity is None and qdot0 is None:
            base_angular_velocity = self._init_omega
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[0:3] = 0.0
        d.qpos[3:7] = [1.0, 0.0, 0.0, 0.0]
        d.qpos[self._qadr] = q0
        d.qvel[:] = 0.0
        d.qvel[self._vadr] = qd0
        mujoco.mj_forward(m, d)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        # p = M qvel: p[0:3] total linear momentum (world), p[3:6] angular momentum about the
        # root-link origin in root-link axes.  Solve the base rows for the wanted momenta.
        if base_angular_velocity is None:
            rhs = -M[0:6, 6:] @ d.qvel[6:]
            d.qvel[0:6] = np.linalg.solve(M[0:6, 0:6], rhs)
        else:
            w = vec3(base_angular_velocity, 'base_angular_velocity')
            d.qvel[3:6] = w
            rhs = -M[0:3, 3:] @ d.qvel[3:]
            d.qvel[0:3] = np.linalg.solve(M[0:3, 0:3], rhs)
        d.time = float(time)
        self._t0_steps = float(time)
        self._nsteps = 0
        mujoco.mj_forward(m, d)
        self._fresh = True
        self._set_gains_from_mass_matrix(M)
        self._apply_gains()
        self._traj = None
        self._ff_last = None
        self._hold_q = q0.copy()
        self._hold_qd = np.zeros(self.num_joints)
        self._sync_activation()

    def _sync_activation(self) -> None:
        """Activation = the target now (so accessors before the next step see the servo force)."""
        tau = None
        if self._ff_mode == 'inverse_dynamics' and self._servo_on:
            tau_now = self._block_dynamics(self.time, False, True)
            assert tau_now is not None  # asked for the feedforward: it is returned
            tau = tau_now[None, :]
        self.data.act[self._actadr] = self._targets(np.array([self.time]), tau)[0]
        self.data.ctrl[self._act] = 0.0
        self._fresh = False

    def _apply_gains(self) -> None:
        on = 1.0 if self._servo_on else 0.0
        self._v_gain[self._act, 0] = on * self._kp
        self._v_bias[self._act, 1] = -on * self._kp
        self._v_bias[self._act, 2] = -on * self._kd
        pos = self._kp > 0
        safe = np.where(pos, self._kp, 1.0)
        self._kd_over_kp = np.where(pos, self._kd / safe, 0.0)
        self._inv_kp = np.where(pos, 1.0 / safe, 0.0)
        self._fresh = False

    def set_servo_enabled(self, enabled: bool) -> None:
        """Servos off: the joints move freely (passive dynamics)."""
        self._ff_last = None
        self._servo_on = bool(enabled)
        self._apply_gains()
        self._sync_activation()

    def set_servo_gains(self, kp: PositionsArg = None, kd: PositionsArg = None) -> None:
        """Fixed per-joint gains (N m/rad, N m s/rad), (n,) each; turns gain scheduling off."""
        self._gain_schedule = False
        self._ff_last = None
        if kp is not None:
            self._kp = self._positions_arg(kp, self._kp, 'kp')
        if kd is not None:
            self._kd = self._positions_arg(kd, self._kd, 'kd')
        self._apply_gains()
        self._sync_activation()

    def set_joint_targets(self, q: PositionsArg, qdot: PositionsArg = None) -> None:
        """Hold constant targets (array in ``joint_names`` order or mapping; missing joints keep
        their current targets).  Drops any trajectory."""
        q_now, qd_now = self.targets_at(self.time)
        self._hold_q = self._positions_arg(q, q_now, 'joint targets')
        self._hold_qd = self._positions_arg(
            qdot, np.zeros(self.num_joints), 'joint target velocities'
        )
        self._traj = None
        self._ff_last = None
        self._sync_activation()

    def set_trajectory(self, trajectory: JointTrajectory, start_time: float | None = None) -> None:
        """Track ``trajectory`` (positions, velocities, and accelerations as feedforward),
        trajectory time ``t`` at sim time ``start_time + t`` (default: now).  Joints the
        trajectory lacks hold their current targets; after the end the last point is held."""
        if not isinstance(trajectory, JointTrajectory):
            raise BadInputError('set_trajectory needs a gauge_ros.trajectory.JointTrajectory')
        unknown = [j for j in trajectory.joint_names if j not in self._index]
        if unknown:
            raise UnknownJointError(
                f'trajectory joints {unknown} are not joints of the robot ({self._names})'
            )
        q_now, _ = self.targets_at(self.time)
        self._hold_q = q_now
        self._hold_qd = np.zeros(self.num_joints)
        self._traj = trajectory
        self._traj_cols = np.array([self._index[j] for j in trajectory.joint_names], dtype=int)
        self._traj_t0 = self.time if start_time is None else float(start_time)
        self._ff_last = None
        self._sync_activation()

    def targets_at(self, t: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``(q_ref, qdot_ref)`` the servos track at sim time(s) ``t``."""
        q, qd, _ = self._reference(np.asarray(t, dtype=float))
        return q, qd

    def _reference(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        scalar = t.ndim == 0
        tt = t.reshape(-1)
        M, n = tt.shape[0], self.num_joints
        q = np.empty((M, n))
        q[:] = self._hold_q
        qd = np.empty((M, n))
        qd[:] = self._hold_qd
        qdd = np.zeros((M, n))
        if self._traj is not None:
            rel = tt - self._traj_t0
            tr = self._traj
            if rel.size and float(rel.min()) >= float(tr.times[-1]):
                # after the last point: held (JointTrajectory.evaluate's rule), without the
                # interpolation's cost (most of a live run is holding between motions)
                q[:, self._traj_cols] = tr.positions[-1]
                qd[:, self._traj_cols] = 0.0
                if scalar:
                    return q[0], qd[0], qdd[0]
                return q, qd, qdd
            tq, tqd, tqdd = tr.evaluate(rel)
            q[:, self._traj_cols] = tq
            qd[:, self._traj_cols] = tqd
            qdd[:, self._traj_cols] = tqdd
        if scalar:
            return q[0], qd[0], qdd[0]
        return q, qd, qdd

    def _targets(self, t: FloatArray, tau: FloatArray | None = None) -> FloatArray:
        """The servo's combined target ``u = q_ref + (kd/kp) qdot_ref (+ tau_ff / kp)`` at
        times ``t`` (k,), so that the actuator force ``kp u - kp q - kd qdot`` is
        ``kp (q_ref - q) + kd (qdot_ref - qdot) + tau_ff``."""
        q, qd, _ = self._reference(t)
        u = q + self._kd_over_kp * qd
        if tau is not None:
            u = u + tau * self._inv_kp
        return u

    def _block_dynamics(self, t: float, schedule: bool, ff: bool) -> FloatArray | None:
        """Gains and feedforward at the reference of time ``t``.

        At the reference configuration of time ``t`` (base: the current pose and twist):

        * gain scheduling: ``m_i = 1/(M^-1)_ii``, ``kp = m_i wn^2``, ``kd = 2 zeta m_i wn``;
        * feedforward (returned): the free-floating inverse dynamics, the joint torques that
          give the reference joint acceleration with the base free (no force on it):
          ``M [a_b; qdd] + c = [0; tau]`` -> ``a_b = -M_bb^-1 (c_b + M_bj qdd)``,
          ``tau = M_jb a_b + M_jj qdd + c_j``.
        """
        m, d, s = self.model, self.data, self._scratch
        q, qd, qdd = self._reference(np.asarray(t))
        s.qpos[:] = d.qpos
        s.qvel[:] = d.qvel
        s.qpos[self._qadr] = q
        s.qvel[self._vadr] = qd
        mujoco.mj_fwdPosition(m, s)
        M = self._Mbuf
        mujoco.mj_fullM(m, s, M)
        j = self._vadr
        if schedule:
            self._set_gains_from_mass_matrix(M)
            self._apply_gains()
        if not ff:
            return None
        mujoco.mj_fwdVelocity(m, s)
        c = s.qfrc_bias
        a_b = -np.linalg.solve(M[0:6, 0:6], c[0:6] + M[0:6, j] @ qdd)
        # plus the URDF viscous damping at the reference speed (a known, linear term; Coulomb
        # friction is left to the PD part, as on hardware)
        return M[j, 0:6] @ a_b + M[np.ix_(j, j)] @ qdd + c[j] + self._damping * qd

    def _set_gains_from_mass_matrix(self, M: np.ndarray) -> None:
        """``m_i = 1 / (M^-1)_ii``: the inertia joint i sees when it is pushed while the base and
        the other joints are free.  With ``K = diag(m) wn^2`` every servo mode has
        ``w^2 <= trace(M_red^-1 K) = n wn^2`` (M_red^-1 = the joint block of M^-1), so the
        fastest mode is at most ``sqrt(n) wn`` in every configuration (RK4 stays stable for
        ``sqrt(n) wn dt < 2.8``).  Gains from the diagonal of M_red itself would be stiffer
        but unbounded as M_red nears singularity (a straight arm: aligned joint axes)."""
        Minv = np.linalg.inv(M)
        self._m_app = 1.0 / np.diag(Minv)[self._vadr]
        self._kp = self._m_app * self._wn**2
        self._kd = 2.0 * self._zeta * self._m_app * self._wn

    # ------------------------------------------------------------------ stepping
    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps of ``timestep``.  The servo target moves linearly within each step
        between the reference's values at the step boundaries.  Every ``feedforward_every``
        steps the gains (when scheduled) are refreshed and the inverse-dynamics feedforward is
        evaluated at the block's end; in between it is interpolated linearly (so the joint
        torques stay continuous in time)."""
        n = int(n)
        if n <= 0:
            return
        m, d, dt = self.model, self.data, self._dt
        act, actadr = self._act, self._actadr
        ff = self._ff_mode == 'inverse_dynamics' and self._servo_on
        sched = self._gain_schedule and self._servo_on
        block = self._ff_every if (ff or sched) else 4096
        done = 0
        while done < n:
            k = min(block, n - done)
            base = self._t0_steps + self._nsteps * dt
            frac = np.arange(k + 1) / k  # step boundaries in the block
            tau = None
            if ff or sched:
                last = self._ff_last
                if ff and (last is None or abs(last[0] - base) > 0.25 * dt):
                    tau0 = self._block_dynamics(base, False, True)
                else:
                    tau0 = None if last is None else last[1]
                t_end = base + k * dt
                tau1 = self._block_dynamics(t_end, sched, ff)
                if ff:
                    assert tau0 is not None and tau1 is not None  # feedforward on: both set
                    tau = tau0[None, :] + frac[:, None] * (tau1 - tau0)[None, :]
                    self._ff_last = (t_end, tau1)
            # the actuator's activation is the target u; within each step it moves linearly
            # from u(t_i) to u(t_i+1) (act' = ctrl, integrated by the RK4 stages with the state)
            U = self._targets(base + frac * k * dt, tau)
            rate = np.diff(U, axis=0) / dt
            d_act, d_ctrl, mj_step = d.act, d.ctrl, mujoco.mj_step
            for i in range(k):
                d_act[actadr] = U[i]
                d_ctrl[act] = rate[i]
                mj_step(m, d)
            self._nsteps += k
            done += k
        # keep time exact (no accumulated rounding of d.time += dt)
        d.time = self._t0_steps + self._nsteps * dt
        self._fresh = False
        if not np.all(np.isfinite(d.qpos)):
            raise BadInputError(
                'simulation diverged (NaN state): lower the timestep or the servo frequency'
            )

    def steps_until(self, t: float) -> int:
        """Number of steps from now to reach sim time ``t`` (rounded to the step grid)."""
        return max(0, int(round((float(t) - self.time) / self._dt)))

    def run_until(
        self,
        t: float,
        callback: Callable[[FreeFloatingSim], None] | None = None,
        callback_every: float | None = None,
    ) -> None:
        """Step until sim time ``t`` as fast as possible; with ``callback_every`` (s) call
        ``callback(self)`` after every such interval (and once at the end if it falls on it)."""
        total = self.steps_until(t)
        if callback is None or callback_every is None:
            self.step(total)
            if callback is not None:
                callback(self)
            return
        every = self._steps_per(callback_every)
        while total > 0:
            k = min(every, total)
            self.step(k)
            total -= k
            if k == every:
                callback(self)

    def _steps_per(self, interval: float) -> int:
        if not (interval > 0 and math.isfinite(interval)):
            raise BadInputError(f'interval must be positive, got {interval!r}')
        k = interval / self._dt
        kr = int(round(k))
        if kr < 1 or abs(k - kr) > 1e-6 * max(1.0, k):
            raise BadInputError(
                f'interval {interval} s is not a whole number of timesteps ({self._dt} s)'
            )
        return kr

    def record(self, duration: float, rate_hz: float = 500.0) -> SimRecord:
        """Run ``duration`` seconds, sampling the state at ``rate_hz`` (the current state is the
        first sample; ``1/rate_hz`` must be a whole number of timesteps)."""
        every = self._steps_per(1.0 / rate_hz)
        nsamp = int(round(duration * rate_hz)) + 1
        t = np.empty(nsamp)
        q = np.empty((nsamp, self.num_joints))
        qd = np.empty_like(q)
        p = np.empty((nsamp, 3))
        quat = np.empty((nsamp, 4))
        w = np.empty((nsamp, 3))
        L = np.empty((nsamp, 3))
        for k in range(nsamp):
            if k:
                self.step(every)
            t[k] = self.time
            q[k] = self.joint_positions()
            qd[k] = self.joint_velocities()
            p[k], quat[k] = self.base_pose()
            w[k] = self.base_angular_velocity()
            L[k] = self.angular_momentum()
        return SimRecord(t, q, qd, p, quat, w, L, self.joint_names)

    # ------------------------------------------------------------------ accessors
    def _forward(self) -> None:
        if not self._fresh:
            mujoco.mj_forward(self.model, self.data)
            mujoco.mj_subtreeVel(self.model, self.data)
            self._fresh = True

    def joint_positions(self) -> np.ndarray:
        """(n,) joint positions now."""
        return self.data.qpos[self._qadr].copy()

    def joint_velocities(self) -> np.ndarray:
        """(n,) joint velocities now."""
        return self.data.qvel[self._vadr].copy()

    def joint_efforts(self) -> np.ndarray:
        """Servo torques/forces now (N m or N), after the effort clamp (``effort_limit``)."""
        self._forward()
        return np.array(self.data.qfrc_actuator[self._vadr], dtype=float)

    def base_pose(self) -> tuple[FloatArray, FloatArray]:
        """``(p (3,), quat_wxyz (4,))``: root link origin and attitude in the world."""
        qu = self.data.qpos[3:7].copy()
        return self.data.qpos[0:3].copy(), qu / np.linalg.norm(qu)

    def base_rotation(self) -> np.ndarray:
        """3x3 ``R``: root-link coordinates -> world."""
        m = np.empty(9)
        mujoco.mju_quat2Mat(m, self.base_pose()[1])
        return m.reshape(3, 3)

    def base_angular_velocity(self) -> np.ndarray:
        """The base angular velocity omega in root-link axes (``dR/dt = R [omega]x``)."""
        return self.data.qvel[3:6].copy()

    def base_linear_velocity(self) -> np.ndarray:
        """Velocity of the root link origin, world axes."""
        return self.data.qvel[0:3].copy()

    def com(self) -> np.ndarray:
        """Total centre of mass, world."""
        self._forward()
        return self.data.subtree_com[self._root_body].copy()

    def linear_momentum(self) -> np.ndarray:
        """Total linear momentum, world axes (CoM velocity times the total mass)."""
        self._forward()
        return self.data.subtree_linvel[self._root_body] * self.total_mass

    def angular_momentum(self) -> np.ndarray:
        """Total angular momentum about the CoM, world axes (MuJoCo ``subtree_angmom``)."""
        self._forward()
        return self.data.subtree_angmom[self._root_body].copy()

    def kinetic_energy(self) -> float:
        """``0.5 qvel^T M qvel``."""
        self._forward()
        out = np.empty(self.model.nv)
        mujoco.mj_mulM(self.model, self.data, out, self.data.qvel)
        return 0.5 * float(self.data.qvel @ out)

    def locked_inertia(self) -> np.ndarray:
        """I^S: the inertia of the whole robot, frozen, about its CoM in root-link axes
        (paper's locked inertia tensor), from MuJoCo's compiled bodies."""
        self._forward()
        m, d = self.model, self.data
        c = d.subtree_com[self._root_body]
        I = np.zeros((3, 3))
        for b in range(1, m.nbody):
            mass = m.body_mass[b]
            Rb = d.ximat[b].reshape(3, 3)
            r = d.xipos[b] - c
            I += Rb @ np.diag(m.body_inertia[b]) @ Rb.T + mass * (
                r @ r * np.eye(3) - np.outer(r, r)
            )
        R = self.base_rotation()
        return R.T @ I @ R

    def imu(self) -> tuple[FloatArray, FloatArray]:
        """``(angular_velocity, linear_acceleration)`` of an ideal IMU at the root-link origin in
        root-link axes; the acceleration is the specific force (a - g), as a real IMU reads it."""
        self._forward()
        s = self.data.sensordata
        return (
            s[self._gyro_adr : self._gyro_adr + 3].copy(),
            s[self._acc_adr : self._acc_adr + 3].copy(),
        )

    def link_pose(self, link: str) -> tuple[FloatArray, FloatArray]:
        """``(p, quat_wxyz)`` of any URDF link frame in the world."""
        try:
            b = self.model.body(mj_body_name(link)).id
        except KeyError:
            raise BadInputError(f'no link {link!r} (links: {self.body_names})') from None
        self._forward()
        return self.data.xpos[b].copy(), self.data.xquat[b].copy()

"""A URDF robot as a free-floating body: its shape, locked inertia, connection and curvature.

Conventions are those of docs/DESIGN.md and the paper
(../shared/paper/gauge-symmetry-in-shape-dynamics.tex, Wilczek):

* ``x^j = R s^j + c`` (paper eq. (1) x = R s): ``s^j`` is body j's CoM in the *reference frame*
  (a link of the robot, by default the URDF root link) relative to the total CoM; ``R`` maps
  reference-frame coordinates to the world.
* body angular velocity ``omega`` of the reference frame, ``dR/dt = R [omega]x``.
* ``L = R I^S (omega + Omega)`` (paper: R^-1 L = I^S(omega + Omega)), ``Omega = (I^S)^-1 L^S``
  (paper: Omega dt = (I^S)^-1 L^S dt), so with zero angular momentum ``omega = -Omega``
  (paper's cat equation omega dt = -Omega dt).
* connection ``A(q)`` (3 x n): ``Omega = A(q) qdot``; q = one coordinate per movable joint
  (:mod:`gauge_ros.model.joints`).
* curvature (body convention, test-cases C4) ``F_ab = d_a A_b - d_b A_a - A_a x A_b``; a small
  counter-clockwise loop of area ``a`` in (q_a, q_b) turns the body by ``-a F_ab``.

How Pinocchio gives these (see docs/model.md): put the free flyer at the identity pose, so the
world axes are the root link's axes.  ``computeCentroidalMap`` gives ``Ag`` (6 x nv, rows
[linear; angular] momentum at the CoM in world axes; columns [base linear, base angular (root
frame), joints]).  Its angular rows are ``[0 | I^S | L^S-per-joint]``: the base-angular block is
the locked inertia I^S about the CoM (the composite rigid-body inertia), and the joint block
maps qdot to the shape angular momentum L^S (angular momentum about the CoM with the root
frame held still).  Zero total momentum, ``Ag [v_base; qdot] = 0``, solved for the base gives
``omega_root = -(I^S)^-1 Ag_ang,joints qdot``, hence ``A_root = (I^S)^-1 Ag[3:6, 6:]``.

For another reference link with rotation ``U`` relative to the root and relative angular
velocity Jacobian ``J_rel`` (in its own axes), the gauge transformation (paper:
omega -> U^-1 omega U - U^-1 dU/dt) gives ``A_ref = U^T A_root - J_rel``,
``I^S_ref = U^T I^S_root U`` and ``F_ref = U^T F_root`` (curvature is covariant).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from gauge_ros import urdf
from gauge_ros._typing import FloatArray
from gauge_ros.errors import BadInputError, DegenerateInertiaError, ModelError, UnknownJointError
from gauge_ros.gauge import so3
from gauge_ros.gauge.assembly import RigidBodies
from gauge_ros.model.composite import CompositeKernel
from gauge_ros.model.dynamics import FreeFloatingDynamics, actuator_limits
from gauge_ros.model.joints import JointMap
from gauge_ros.model.robots import resolve_robot

_EYE3 = np.eye(3)


def _cross3(a: FloatArray, b: FloatArray) -> FloatArray:
    """``a x b`` of two 3-vectors: ``np.cross``'s products and differences in its order, so
    bit for bit its result, without its ~15 us of dispatch per call (:meth:`FreeFloatingModel.
    body_arrays` makes two per body: the gauge node's kinetic energy monitor)."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))


def _parse_urdf(
    xml: str, source: str
) -> tuple[str, str, dict[str | None, dict[str, float]], dict[str | None, str | None]]:
    """Parse and clean a URDF (:mod:`gauge_ros.urdf`): drop <visual>/<collision> of the links
    (meshes are never needed here).

    Returns (clean_xml, root_link, limits{joint: {lower, upper, velocity}},
    joint_types{joint: type}).
    """
    root = urdf.parse(xml, source)
    urdf.remove_elements(root, ('visual', 'collision'), parent_tag='link')
    links = urdf.link_names(root)
    if not links:
        raise ModelError(f'{source}: the URDF has no <link>')
    joints = urdf.joints(root)
    limits = urdf.numeric_limits(joints, source)
    types = {j.name: j.type for j in joints}
    roots = urdf.root_links(links, joints)
    if len(roots) != 1:
        raise ModelError(
            f'{source}: the URDF must have exactly one root link, found {len(roots)} '
            f'({", ".join(map(str, roots[:5]))})'
        )
    return urdf.to_string(root), str(roots[0]), limits, types


class GaugeTerms:
    """What one centroidal evaluation gives (all in the reference frame).

    ``locked_inertia`` I^S (3x3, about the CoM), ``shape_momentum`` L^S (3,),
    ``Omega`` = (I^S)^-1 L^S (3,) (paper: Omega dt = (I^S)^-1 L^S dt), ``connection`` A
    (3 x n, Omega = A qdot), ``com`` (3,) the total CoM in the reference frame (relative to the
    reference link's origin), ``total_mass``.  ``connection`` and ``com`` are computed on first
    access (the 1 kHz estimator mostly needs Omega and I^S only).
    """

    __slots__ = (
        'locked_inertia',
        'shape_momentum',
        'Omega',
        'total_mass',
        '_Ag',
        '_model',
        '_connection',
        '_com',
        '_ref',
    )

    def __init__(
        self,
        locked_inertia: FloatArray,
        shape_momentum: FloatArray,
        Omega: FloatArray,
        total_mass: float,
        Ag: FloatArray,
        model: FreeFloatingModel,
        ref: tuple[FloatArray, FloatArray, FloatArray | None] | None = None,
    ) -> None:
        self.locked_inertia = locked_inertia
        self.shape_momentum = shape_momentum
        self.Omega = Omega
        self.total_mass = total_mass
        self._Ag = Ag  # the centroidal map of this sample (root frame, base at identity)
        self._model = model
        self._ref = ref  # (U, p, Jrel) for a reference link other than the root
        self._connection: FloatArray | None = None
        self._com: FloatArray | None = None

    @property
    def connection(self) -> FloatArray:
        """A (3 x n), Omega = A qdot, reference frame (computed on first access)."""
        if self._connection is None:
            Ag = self._Ag
            # A_root = (I^S)^-1 Ag_ang,joints
            A = np.asarray(np.linalg.solve(Ag[3:6, 3:6], Ag[3:6, 6:]), dtype=float)
            if self._ref is not None:
                U, _, Jrel = self._ref
                A = U.T @ A
                if Jrel is not None:
                    A = A - Jrel  # A_ref = U^T A_root - J_rel
            self._connection = A
        return self._connection

    @property
    def com(self) -> FloatArray:
        """Total CoM (3,) in the reference frame, relative to the reference link's origin."""
        if self._com is None:
            Ag, m = self._Ag, self.total_mass
            # linear rows of Ag at the base-angular columns: m [c]x^T (base at the origin)
            c = np.array((-Ag[2, 4] / m, -Ag[0, 5] / m, -Ag[1, 3] / m))
            if self._ref is not None:
                U, p, _ = self._ref
                c = U.T @ (c - p)
            elif self._model._ref_p is not None and self._model._ref_p.any():
                c = c - self._model._ref_p
            self._com = c
        return self._com

    def __repr__(self) -> str:
        return (
            f'GaugeTerms(Omega={self.Omega}, shape_momentum={self.shape_momentum}, '
            f'locked_inertia={self.locked_inertia.tolist()}, total_mass={self.total_mass})'
        )


class FreeFloatingModel:
    """A URDF robot with a free-flyer root joint, seen as a deformable body (paper Sec. 2).

    Build it with :meth:`from_urdf_file` / :meth:`from_urdf_string` / :meth:`from_robot`.
    One Pinocchio ``Data`` is reused by all calls: not thread-safe (one model per thread);
    results returned are copies and stay valid.  Options:
    ``reference_frame`` (a link name; default the URDF root link), ``locked_joints``
    ({joint: value}: held fixed, removed from the shape), ``ignore_joints`` (names that
    :meth:`joint_state_to_q` skips silently, e.g. grippers not in the URDF).
    """

    def __init__(
        self,
        urdf_xml: str,
        reference_frame: str | None = None,
        *,
        locked_joints: Mapping[str, float] | None = None,
        ignore_joints: Collection[str] = (),
        source: str = 'robot_description',
    ) -> None:
        import pinocchio as pin  # noqa: PLC0415 - pinocchio: ~0.5 s import, paid when a model is built

        self._pin = pin
        clean, root_link, limits, types = _parse_urdf(urdf_xml, source)
        self.urdf_xml = urdf_xml
        self.source = source
        self.root_link = root_link
        try:
            model = pin.buildModelFromXML(clean, pin.JointModelFreeFlyer())
        except Exception as exc:  # Pinocchio raises RuntimeError / ValueError with long text
            raise ModelError(
                f'{source}: Pinocchio cannot build a model ({urdf.one_line(exc)})'
            ) from None
        if locked_joints:
            model = self._lock(model, dict(locked_joints), source)
        self.locked_joints = dict(locked_joints or {})
        self.ignore_joints = (
            frozenset(ignore_joints)
            | frozenset(self.locked_joints)
            | frozenset(nm for nm, t in types.items() if t == 'fixed' and nm is not None)
        )
        self.pin_model = model
        self._data = model.createData()
        self._jmap = JointMap(model, limits)
        self.joint_names = list(self._jmap.names)
        self.joint_kinds = list(self._jmap.kinds)
        self.n = self._jmap.n
        self.lower = self._jmap.lower
        self.upper = self._jmap.upper
        self.velocity_limit = self._jmap.velocity_limit
        self._dynamics: FreeFloatingDynamics | None = None
        self.total_mass = float(pin.computeTotalMass(model))
        if not self.total_mass > 0:
            raise ModelError(f'{source}: the robot has no mass (no <inertial> with mass > 0)')
        # bodies = Pinocchio joints 1.. (each carries the merged inertia of its fixed links)
        self._body_joint: list[int] = []
        names: list[str] = []
        for j in range(1, model.njoints):
            if model.inertias[j].mass <= 0.0:
                continue
            self._body_joint.append(j)
            names.append(self._body_name(model, j))
        self.body_names = names
        self._qp = self._jmap.base_identity_config()
        self._v = np.zeros(model.nv)
        self._shape = (self.n,)
        # q maps onto Pinocchio's q[7:] directly when there is no continuous joint
        self._q_tail = not self._jmap.has_continuous and np.array_equal(
            self._jmap._sc_q, 7 + np.arange(self.n)
        )
        self._ccrba = pin.ccrba
        self._Ig = self._data.Ig  # references into Pinocchio's data, updated by ccrba
        self._hg = self._data.hg
        self._set_reference(reference_frame)
        # URDF <limit effort> (inf where none) and <dynamics damping friction>, per joint
        self.effort_limit, self.joint_damping, self.joint_friction = actuator_limits(self)

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def from_urdf_file(
        cls, path: str | Path, reference_frame: str | None = None, **kw: Any
    ) -> FreeFloatingModel:
        """The model of the URDF at ``path`` (ModelError if it cannot be read); ``kw`` as the
        constructor's."""
        p = Path(path)
        try:
            xml = p.read_text(encoding='utf-8')
        except FileNotFoundError:
            raise ModelError(f'URDF file not found: {p}') from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ModelError(f'cannot read URDF {p}: {urdf.one_line(exc)}') from None
        return cls(xml, reference_frame, source=str(p), **kw)

    @classmethod
    def from_urdf_string(
        cls, xml: str, reference_frame: str | None = None, **kw: Any
    ) -> FreeFloatingModel:
        """The model of a URDF given as text; ``kw`` as the constructor's."""
        return cls(xml, reference_frame, **kw)

    @classmethod
    def from_robot(
        cls, spec: str | Path, reference_frame: str | None = None, **kw: Any
    ) -> FreeFloatingModel:
        """A file path, a bundled robot name or an example-robot-data name (resolve_robot)."""
        return cls.from_urdf_file(resolve_robot(spec), reference_frame, **kw)

    def _lock(self, model: Any, locked: dict[str, Any], source: str) -> Any:
        pin = self._pin
        ids, qref = [], pin.neutral(model)
        for nm, val in locked.items():
            if not model.existJointName(nm):
                raise ModelError(f'{source}: cannot hold joint {nm!r} fixed: no such joint')
            jid = model.getJointId(nm)
            jm = model.joints[jid]
            try:
                val = float(val)
            except (TypeError, ValueError):
                raise ModelError(
                    f'{source}: held joint {nm!r} needs a number, got {val!r}'
                ) from None
            if jm.nq == 2 and jm.nv == 1:
                qref[jm.idx_q], qref[jm.idx_q + 1] = math.cos(val), math.sin(val)
            elif jm.nq == 1:
                qref[jm.idx_q] = val
            else:
                raise ModelError(f'{source}: cannot hold multi-DOF joint {nm!r} fixed')
            ids.append(jid)
        return pin.buildReducedModel(model, sorted(ids), qref)

    @staticmethod
    def _body_name(model: Any, j: int) -> str:
        import pinocchio as pin  # noqa: PLC0415 - pinocchio: ~0.5 s import, paid when a model is built

        first = None
        for f in model.frames:
            if f.parentJoint != j or f.type != pin.FrameType.BODY:
                continue
            if first is None:
                first = f.name
            prev = model.frames[f.parentFrame] if f.parentFrame < len(model.frames) else None
            if (
                prev is not None
                and prev.type == pin.FrameType.JOINT
                and prev.name == model.names[j]
            ):
                return f.name
        return first or model.names[j]

    def _set_reference(self, reference_frame: str | None) -> None:
        pin, model = self._pin, self.pin_model
        name = reference_frame or self.root_link
        fid = None
        if model.existFrame(name, pin.FrameType.BODY):
            fid = model.getFrameId(name, pin.FrameType.BODY)
        if fid is None or fid >= len(model.frames):
            links = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
            more = ', ...' if len(links) > 12 else ''
            raise ModelError(
                f'reference frame {name!r} is not a link of the model '
                f'(links: {", ".join(links[:12])}{more})'
            )
        self.reference_frame = name
        self._ref_fid = fid
        frame = model.frames[fid]
        self._ref_on_root = frame.parentJoint == 1
        if self._ref_on_root:
            # fixed to the root link: constant rotation, no relative angular velocity
            R = np.array(frame.placement.rotation)
            self._ref_U: FloatArray | None = (
                None if np.allclose(R, _EYE3, atol=1e-15, rtol=0) else R
            )
            self._ref_p: FloatArray | None = np.array(frame.placement.translation)
        else:
            self._ref_U = None
            self._ref_p = None
        self._ref_plain = self._ref_on_root and self._ref_U is None

    def with_reference_frame(self, reference_frame: str | None) -> FreeFloatingModel:
        """The same robot with another reference link (a new model object)."""
        return FreeFloatingModel(
            self.urdf_xml,
            reference_frame,
            locked_joints=self.locked_joints,
            ignore_joints=self.ignore_joints,
            source=self.source,
        )

    # -- coordinates ----------------------------------------------------------------------------
    def inverse_dynamics(
        self,
        Q: ArrayLike,
        V: ArrayLike,
        A: ArrayLike,
        body_angular_momentum: ArrayLike | None = None,
    ) -> FloatArray:
        """(N, n) joint torques of the free-floating inverse dynamics (base free, zero gravity).

        :class:`gauge_ros.model.dynamics.FreeFloatingDynamics` (built on first use), with zero
        linear momentum.

        Args:
            Q: joint positions (N, n).
            V: joint velocities (N, n).
            A: joint accelerations (N, n).
            body_angular_momentum: ``R^T L`` per sample (N, 3), base axes; default zero.

        Returns:
            tau (N, n).
        """
        if self._dynamics is None:
            self._dynamics = FreeFloatingDynamics(self)
        return self._dynamics.joint_torques(Q, V, A, body_angular_momentum)

    def neutral(self) -> FloatArray:
        """All joints at 0, clipped into their position limits."""
        return self._jmap.neutral()

    def joint_state_to_q(
        self,
        names: Sequence[str],
        positions: ArrayLike,
        velocities: ArrayLike | None = None,
        q_default: ArrayLike | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """JointState -> (q, qdot); see :meth:`gauge_ros.model.joints.JointMap.joint_state_to_q`."""
        return self._jmap.joint_state_to_q(
            names, positions, velocities, q_default, ignore=self.ignore_joints
        )

    def pin_configuration(
        self, q: ArrayLike, base_pose: tuple[ArrayLike, ArrayLike] | None = None
    ) -> FloatArray:
        """Pinocchio configuration (nq,) for q, base at the identity pose (or ``base_pose`` =
        (xyz, quaternion wxyz))."""
        q = self._check_q(q)
        qp = self._jmap.fill_pin_q(q, self._jmap.base_identity_config())
        if base_pose is not None:
            p, quat = base_pose
            qp[0:3] = p
            w, x, y, z = np.asarray(quat, dtype=float)
            qp[3:7] = (x, y, z, w)  # Pinocchio: (qx, qy, qz, qw)
        return qp

    def q_from_pin_configuration(self, qp: ArrayLike) -> FloatArray:
        """The shape q (n,) of a Pinocchio configuration (nq,) (the base part is ignored)."""
        return self._jmap.from_pin_q(np.asarray(qp, dtype=float))

    def _check_q(self, q: ArrayLike, what: str = 'q') -> FloatArray:
        qa = np.asarray(q, dtype=float)
        if qa.shape != (self.n,):
            raise BadInputError(
                f'{what} must have {self.n} entries ({", ".join(self.joint_names)}), '
                f'got shape {qa.shape}'
            )
        return qa

    def _joint_index(self, a: int | str) -> int:
        if isinstance(a, (int, np.integer)):
            if not 0 <= int(a) < self.n:
                raise BadInputError(f'joint index {a} out of range 0..{self.n - 1}')
            return int(a)
        try:
            return self.joint_names.index(a)
        except ValueError:
            raise UnknownJointError(
                f'unknown joint {a!r}; the model has: {", ".join(self.joint_names)}'
            ) from None

    # -- the hot path ---------------------------------------------------------------------------
    def gauge_terms(self, q: ArrayLike, qdot: ArrayLike) -> GaugeTerms:
        """I^S, L^S, Omega (A and the CoM on demand) from ONE Pinocchio ``ccrba`` call.

        ``ccrba`` computes the centroidal map Ag, the locked composite inertia Ig and the
        centroidal momentum hg = Ag v for v = [0 (base held still); qdot] in one pass.  With the
        base at the identity pose: I^S = Ig's rotational inertia about the CoM, L^S = hg's
        angular part (paper: L^S, the shape angular momentum), Omega = (I^S)^-1 L^S.
        This is the 1 kHz path: no Python loop, 3x3 solve by Cramer's rule on floats.
        Raises DegenerateInertiaError when I^S is singular.
        """
        q = np.asarray(q, dtype=float)
        qdot = np.asarray(qdot, dtype=float)
        if q.shape != self._shape or qdot.shape != self._shape:
            raise BadInputError(
                f'q and qdot must have {self.n} entries, got {q.shape} and {qdot.shape}'
            )
        qp = self._qp
        if self._q_tail:
            qp[7:] = q
        else:
            self._jmap.fill_pin_q(q, qp)
        v = self._v
        v[6:] = qdot
        Ag = self._ccrba(self.pin_model, self._data, qp, v)
        I = self._Ig.inertia
        L = self._hg.angular.copy()  # a view into data.hg: copy (the next call overwrites it)
        (a, b, c), (_, e, f), (_, _, i) = I.tolist()
        Lx, Ly, Lz = L.tolist()
        # Omega = (I^S)^-1 L^S, I^S symmetric: cofactors
        A_, B_, C_ = e * i - f * f, c * f - b * i, b * f - c * e
        D_, E_, F_ = a * i - c * c, b * c - a * f, a * e - b * b
        det = a * A_ + b * B_ + c * C_
        tr = a + e + i
        if not det > 1e-12 * tr * tr * tr:
            raise DegenerateInertiaError(
                f'locked inertia I^S is singular (det={det:.3g}): all mass lies on a line'
            )
        Om = np.array(
            (
                (A_ * Lx + B_ * Ly + C_ * Lz) / det,
                (B_ * Lx + D_ * Ly + E_ * Lz) / det,
                (C_ * Lx + E_ * Ly + F_ * Lz) / det,
            )
        )
        if self._ref_plain:
            return GaugeTerms(I, L, Om, self.total_mass, Ag, self)
        return self._to_reference(qp, I, L, Om, Ag, qdot)

    def omega_batch(self, Q: ArrayLike, Qdot: ArrayLike) -> FloatArray:
        """(N, 3) Omega = (I^S)^-1 L^S at the rows of (Q, Qdot): :meth:`gauge_terms`' Omega,
        bit for bit, with one ``ccrba`` per row and the 3x3 cofactor solve in one numpy batch
        (the planner's holonomies evaluate Omega at thousands of samples per plan; this costs
        about half of a :meth:`gauge_terms` call per row).  Same errors as :meth:`gauge_terms`."""
        Q, Qd = self._rows(Q, Qdot)
        if not self._ref_plain:
            return np.array([self.gauge_terms(q, v).Omega for q, v in zip(Q, Qd)]).reshape(-1, 3)
        K = self._composite
        I, L = K.inertia_momentum(Q, Qd) if K is not None else self._ccrba_rows(Q, Qd, False)[:2]
        a, b, c = I[:, 0, 0], I[:, 0, 1], I[:, 0, 2]
        e, f, i = I[:, 1, 1], I[:, 1, 2], I[:, 2, 2]
        Lx, Ly, Lz = L[:, 0], L[:, 1], L[:, 2]
        # the cofactors of gauge_terms, the same operations in the same order
        A_, B_, C_ = e * i - f * f, c * f - b * i, b * f - c * e
        D_, E_, F_ = a * i - c * c, b * c - a * f, a * e - b * b
        det = a * A_ + b * B_ + c * C_
        _check_locked_inertias(det, a + e + i)
        out: FloatArray = np.stack(
            (
                (A_ * Lx + B_ * Ly + C_ * Lz) / det,
                (B_ * Lx + D_ * Ly + E_ * Lz) / det,
                (C_ * Lx + E_ * Ly + F_ * Lz) / det,
            ),
            axis=1,
        )
        return out

    def connection_batch(self, Q: ArrayLike) -> FloatArray:
        """(N, 3, n) connection A(q) at the rows of Q: :meth:`connection`, bit for bit, with
        one ``ccrba`` per row and the solves in one numpy batch."""
        Q, _ = self._rows(Q, np.zeros_like(np.asarray(Q, dtype=float)))
        if not self._ref_plain:
            return np.array([self.connection(q) for q in Q]).reshape(-1, 3, self.n)
        return self._connection_rows(Q)[1]

    def omega_derivative_batch(
        self, Q: ArrayLike, Qdot: ArrayLike
    ) -> tuple[FloatArray, FloatArray] | None:
        """At the rows of (Q, Qdot): the connection A(q) (N, 3, n) and ``G = d(A(q) qdot)/dq``
        at fixed qdot (N, 3, n), analytic; None for a reference link other than the root or
        a continuous joint (differences of :meth:`omega_batch` serve there).

        ``Omega = (I^S)^-1 L^S`` with ``I^S Omega`` and ``L^S`` the angular rows of the
        centroidal momentum ``h = Ag(q) u`` (base at the identity) for ``u = [0; Omega; 0]``
        and ``[0; 0; qdot]``, so ``d_j Omega = (I^S)^-1 d_j (Ag(q) u)`` with ``u = [0; -Omega;
        qdot]`` held fixed: one ``ccrba`` and one ``computeCentroidalDynamicsDerivatives`` (its
        momentum derivative ``dh/dq``) per row, where differences take one centroidal pass
        per joint."""
        Q, Qd = self._rows(Q, Qdot)
        if not (self._ref_plain and self._q_tail):
            return None
        pin, pm, data, qp = self._pin, self.pin_model, self._data, self._qp
        N, n = len(Q), self.n
        I, A = self._connection_rows(Q)
        Om = (A @ Qd[:, :, None])[..., 0]
        u = np.zeros(pm.nv)
        a0 = np.zeros(pm.nv)
        D = np.empty((N, 3, n))
        for k in range(N):
            qp[7:] = Q[k]
            u[3:6] = -Om[k]
            u[6:] = Qd[k]
            D[k] = pin.computeCentroidalDynamicsDerivatives(pm, data, qp, u, a0)[0][3:6, 6:]
        G: FloatArray = np.asarray(np.linalg.solve(I, D), dtype=float)
        return A, G

    def _connection_rows(self, Q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(I^S (N, 3, 3) as the angular block of the centroidal map, A(q) (N, 3, n)) at the
        rows of Q, root reference: :meth:`connection`'s solve, in one batch; raises
        DegenerateInertiaError where I^S is singular."""
        K = self._composite
        if K is not None:
            I, M = K.inertia_map(Q)
        else:
            _, _, Ag = self._ccrba_rows(Q, np.zeros_like(Q), True)
            assert Ag is not None
            I, M = Ag[:, :, 3:6], Ag[:, :, 6:]
        _check_locked_inertias(np.linalg.det(I), np.trace(I, axis1=1, axis2=2))
        A: FloatArray = np.asarray(np.linalg.solve(I, M), dtype=float)
        return I, A

    def warm_up(self) -> None:
        """Build (and load, or on the first run on a machine compile) the batch forms'
        kernel now, so that the first plan does not pay for it (a planning node calls this
        when its model arrives)."""
        if self._ref_plain:
            try:
                self.connection_batch(np.asarray(self.neutral(), dtype=float)[None, :])
            except DegenerateInertiaError:
                pass  # the kernel is built; this shape is simply singular

    @functools.cached_property
    def _composite(self) -> CompositeKernel | None:
        """The compiled tree (:mod:`gauge_ros.model.composite`) for the batch forms, built
        on first use (numba is imported then); None where the joints are not compiled (set
        it to None to use Pinocchio's per-row path)."""
        return CompositeKernel.from_pinocchio(self.pin_model) if self._q_tail else None

    def _rows(self, Q: ArrayLike, Qdot: ArrayLike) -> tuple[FloatArray, FloatArray]:
        Qa = np.asarray(Q, dtype=float)
        Qd = np.asarray(Qdot, dtype=float)
        N = Qa.shape[0] if Qa.ndim == 2 else -1
        if Qa.shape != (N, self.n) or Qd.shape != (N, self.n):
            raise BadInputError(f'Q and Qdot must be (N, {self.n}), got {Qa.shape} and {Qd.shape}')
        return Qa, Qd

    def _ccrba_rows(
        self, Q: FloatArray, Qd: FloatArray, angular_map: bool
    ) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        """One ``ccrba`` per row (base at the identity, held still): I^S (N, 3, 3), L^S (N, 3)
        and, if ``angular_map``, the angular rows of the centroidal map (N, 3, nv)."""
        pm, data, ccrba = self.pin_model, self._data, self._ccrba
        Ig, hg = self._Ig, self._hg
        N = len(Q)
        QP = np.empty((N, pm.nq))
        if self._q_tail:
            QP[:] = self._qp
            QP[:, 7:] = Q
        else:
            for k in range(N):
                QP[k] = self._jmap.fill_pin_q(Q[k], self._qp.copy())
        V = np.zeros((N, pm.nv))
        V[:, 6:] = Qd
        I = np.empty((N, 3, 3))
        L = np.empty((N, 3))
        Ag = np.empty((N, 3, pm.nv)) if angular_map else None
        for k, (q, v) in enumerate(zip(QP, V)):
            Agk = ccrba(pm, data, q, v)
            I[k] = Ig.inertia
            L[k] = hg.angular
            if Ag is not None:
                Ag[k] = Agk[3:6]
        return I, L, Ag

    def _to_reference(
        self,
        qp: FloatArray,
        I: FloatArray,
        L: FloatArray,
        Om: FloatArray,
        Ag: FloatArray,
        qdot: FloatArray,
    ) -> GaugeTerms:
        """Gauge transformation from the root frame to the reference link (module docstring):
        Omega_ref = U^T Omega_root - J_rel qdot, I_ref = U^T I U, L_ref = I_ref Omega_ref."""
        pin, model, data = self._pin, self.pin_model, self._data
        Jrel: FloatArray | None
        if self._ref_on_root:
            # not the plain case, so the reference link is turned against the root (U set)
            assert self._ref_U is not None and self._ref_p is not None
            U, p, Jrel = self._ref_U, self._ref_p, None
            Om_ref = U.T @ Om
        else:
            J = pin.computeFrameJacobian(model, data, qp, self._ref_fid, pin.LOCAL)
            pl = pin.updateFramePlacement(model, data, self._ref_fid)
            U, p = np.array(pl.rotation), np.array(pl.translation)
            Jrel = J[3:6, 6:]
            Om_ref = U.T @ Om - Jrel @ qdot
        I_ref = U.T @ I @ U
        return GaugeTerms(
            I_ref, I_ref @ Om_ref, Om_ref, self.total_mass, Ag, self, ref=(U, p, Jrel)
        )

    # -- convenience forms ---------------------------------------------------------------------
    def connection(self, q: ArrayLike) -> FloatArray:
        """A(q), 3 x n, Omega = A qdot (reference-frame axes)."""
        return self.gauge_terms(q, np.zeros(self.n)).connection

    def locked_inertia(self, q: ArrayLike) -> FloatArray:
        """I^S(q) about the total CoM in reference-frame axes (paper: I^S_ab = sum m (s^2 d - s s))
        plus the bodies' own rotational inertias."""
        return self.gauge_terms(q, np.zeros(self.n)).locked_inertia

    def shape_momentum(self, q: ArrayLike, qdot: ArrayLike) -> FloatArray:
        """L^S(q, qdot) (3,) about the CoM, reference axes (paper eq. (44))."""
        return self.gauge_terms(q, qdot).shape_momentum

    def com(self, q: ArrayLike) -> FloatArray:
        """Total CoM in the reference frame (relative to the reference link's origin)."""
        return self.gauge_terms(q, np.zeros(self.n)).com

    def reference_rotation(self, q: ArrayLike) -> FloatArray:
        """U(q): the reference link's rotation relative to the root link."""
        pin = self._pin
        if self._ref_on_root:
            return _EYE3.copy() if self._ref_U is None else self._ref_U.copy()
        qp = self.pin_configuration(q)
        pin.framesForwardKinematics(self.pin_model, self._data, qp)
        return np.array(self._data.oMf[self._ref_fid].rotation)

    # -- the bodies (the shape) ------------------------------------------------------------------
    def body_arrays(
        self, q: ArrayLike, qdot: ArrayLike | None = None
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """Per body (``body_names`` order), in the reference frame: masses (N,), CoM positions
        (N,3) relative to the reference link origin, CoM velocities (N,3) (reference frame held
        still), inertias about each body's CoM in reference axes (N,3,3), spins (N,3) (angular
        velocity relative to the reference frame, reference axes).  From Pinocchio's forward
        kinematics (independent of the centroidal map)."""
        pin, model, data = self._pin, self.pin_model, self._data
        q = self._check_q(q)
        qd = np.zeros(self.n) if qdot is None else self._check_q(qdot, 'qdot')
        qp = self._jmap.fill_pin_q(q, self._jmap.base_identity_config())
        v = np.zeros(model.nv)
        v[6:] = qd
        pin.forwardKinematics(model, data, qp, v)
        pin.updateFramePlacements(model, data)
        fr = data.oMf[self._ref_fid]
        U, p = np.array(fr.rotation), np.array(fr.translation)
        vref = pin.getFrameVelocity(model, data, self._ref_fid, pin.LOCAL_WORLD_ALIGNED)
        pdot, wref = np.array(vref.linear), np.array(vref.angular)
        N = len(self._body_joint)
        masses = np.empty(N)
        pos = np.empty((N, 3))
        vel = np.empty((N, 3))
        inert = np.empty((N, 3, 3))
        spin = np.empty((N, 3))
        for k, j in enumerate(self._body_joint):
            Y = model.inertias[j]
            M = data.oMi[j]
            Rj = np.array(M.rotation)
            lever = np.array(Y.lever)
            x = Rj @ lever + np.array(M.translation)
            vj = data.v[j]  # LOCAL (joint frame) spatial velocity
            wj = Rj @ np.array(vj.angular)
            xd = Rj @ (np.array(vj.linear) + _cross3(np.array(vj.angular), lever))
            r = x - p
            masses[k] = Y.mass
            pos[k] = U.T @ r
            vel[k] = U.T @ (xd - pdot - _cross3(wref, r))
            inert[k] = U.T @ Rj @ np.array(Y.inertia) @ Rj.T @ U
            spin[k] = U.T @ (wj - wref)
        return masses, pos, vel, inert, spin

    def bodies(self, q: ArrayLike, qdot: ArrayLike | None = None) -> RigidBodies:
        """The shape as :class:`gauge_ros.gauge.assembly.RigidBodies` (reference frame)."""
        m, s, sd, inert, spin = self.body_arrays(q, qdot)
        return RigidBodies(
            m,
            s,
            None if qdot is None else sd,
            inert,
            None if qdot is None else spin,
            list(self.body_names),
        )

    # -- curvature -------------------------------------------------------------------------------
    def connection_derivatives(
        self, q: ArrayLike, coordinates: Sequence[int | str] | None = None
    ) -> FloatArray:
        """dA/dq_a for the ROOT reference frame, shape (k, 3, n) [i, :, b] = d_a A_b for
        a = coordinates[i] (default: all n), analytic
        from ``computeCentroidalMapTimeVariation`` (dAg/dt with v = e_a is d_a Ag):
        d_a A = (I^S)^-1 (d_a Ag_ang,joints - d_a I^S A)."""
        pin, model, data = self._pin, self.pin_model, self._data
        qp = self.pin_configuration(q)
        Ag = np.array(pin.computeCentroidalMap(model, data, qp))
        I, Aj = Ag[3:6, 3:6], Ag[3:6, 6:]
        Iinv = np.linalg.inv(I)
        A = Iinv @ Aj
        coords = (
            range(self.n) if coordinates is None else [self._joint_index(c) for c in coordinates]
        )
        out = np.empty((len(coords), 3, self.n))
        v = np.zeros(model.nv)
        for k, a in enumerate(coords):
            v[:] = 0.0
            v[6 + a] = 1.0
            dAg = np.array(pin.computeCentroidalMapTimeVariation(model, data, qp, v))
            # Pinocchio's dAg is d/dt Ag only up to terms that vanish on v: its angular rows
            # carry an extra +[cdot]x Ag_lin (transport of the moving CoM); remove it to get the
            # partial derivative d_a Ag (checked against finite differences in the tests)
            cdot = Ag[0:3, 6 + a] / self.total_mass
            dang = dAg[3:6] - so3.hat(cdot) @ Ag[0:3]
            out[k] = Iinv @ (dang[:, 6:] - dang[:, 3:6] @ A)
        return out

    def curvature_matrix(self, q: ArrayLike) -> FloatArray:
        """F (n, n, 3): F[a, b] = d_a A_b - d_b A_a - A_a x A_b (reference frame), analytic.

        Root frame from Pinocchio's centroidal map derivative; another reference link by
        covariance F_ref = U^T F_root (paper: Omega is a gauge potential, F transforms
        homogeneously)."""
        q = self._check_q(q)
        root = self if self._ref_plain else self._root_model()
        dA = root.connection_derivatives(q)
        A = root.connection(q)
        curl = dA.transpose(0, 2, 1)  # [a, b, :] = d_a A_b
        F = curl - curl.transpose(1, 0, 2) - np.cross(A.T[:, None, :], A.T[None, :, :])
        if root is not self:
            U = self.reference_rotation(q)
            F = F @ U  # row vectors: (U^T F)^T = F^T U
        return F

    def _root_model(self) -> FreeFloatingModel:
        if getattr(self, '_root_cache', None) is None:
            self._root_cache = self.with_reference_frame(None)
        return self._root_cache

    def curvature(
        self, q: ArrayLike, a: int | str, b: int | str, method: str = 'fd', h: float | None = None
    ) -> FloatArray:
        """F_ab(q) (3,), reference frame, body convention (docs/DESIGN.md).

        Args:
            q: the shape (n,).
            a: first joint, an index or a name.
            b: second joint, an index or a name.
            method: ``'fd'``: central finite differences of :meth:`connection` with one Richardson
                step (error O(h^4)), valid for any reference frame; ``'analytic'``: from Pinocchio's
                ``computeCentroidalMapTimeVariation`` (:meth:`curvature_matrix`).
            h: the finite-difference step (rad or m; default 2e-3).

        Returns:
            F_ab (3,); zero for a == b.

        Raises:
            BadInputError: an unknown method, or q of the wrong shape.
            UnknownJointError: a joint name the model lacks.
        """
        q = self._check_q(q)
        a, b = self._joint_index(a), self._joint_index(b)
        if method == 'analytic':
            if a == b:
                return np.zeros(3)
            root = self if self._ref_plain else self._root_model()
            dA = root.connection_derivatives(q, [a, b])
            A = root.connection(q)
            F = dA[0][:, b] - dA[1][:, a] - np.cross(A[:, a], A[:, b])
            return F if root is self else self.reference_rotation(q).T @ F
        if method != 'fd':
            raise BadInputError(f"curvature method must be 'fd' or 'analytic', got {method!r}")
        if a == b:
            return np.zeros(3)
        h = 2e-3 if h is None else float(h)

        def d(k: int, col: int, step: float) -> FloatArray:
            e = np.zeros(self.n)
            e[k] = step
            return (self.connection(q + e)[:, col] - self.connection(q - e)[:, col]) / (2 * step)

        def curl(step: float) -> FloatArray:
            return d(a, b, step) - d(b, a, step)

        c = (4.0 * curl(h / 2) - curl(h)) / 3.0
        A = self.connection(q)
        return c - np.cross(A[:, a], A[:, b])


def _check_locked_inertias(det: FloatArray, tr: FloatArray) -> None:
    """:meth:`FreeFloatingModel.gauge_terms`' test of I^S, on a batch of determinants and
    traces: DegenerateInertiaError where I^S is singular."""
    bad = ~(det > 1e-12 * tr * tr * tr)
    if bad.any():
        raise DegenerateInertiaError(
            f'locked inertia I^S is singular (det={det[bad][0]:.3g}): all mass lies on a line'
        )

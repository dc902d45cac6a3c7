"""The MuJoCo model of a URDF: what :class:`gauge_ros.sim.FreeFloatingSim` simulates.

MuJoCo's own URDF parser reads the URDF with mesh geometry and visuals stripped
(:func:`strip_urdf`: only the ``<inertial>`` elements matter), and the :class:`mujoco.MjSpec`
is completed here (:func:`build_spec`): a free joint and an IMU site on the root link, the
URDF's joint damping, friction loss and effort limits (or the overrides), an optional point
payload, one affine PD servo with an integrator activation per movable joint, and the
options (integrator, step, gravity; no contacts, no automatic reset).  The joint order is
Pinocchio's (:func:`urdf_joint_order`), the one ``gauge_ros.model`` uses.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from gauge_ros import urdf
from gauge_ros._typing import FloatArray
from gauge_ros.errors import BadInputError, ModelError

FREE_JOINT = 'gauge_ros_base_free'
IMU_SITE = 'gauge_ros_imu'
MOVABLE = ('revolute', 'continuous', 'prismatic')
_STRIP_TAGS = ('visual', 'collision', 'gazebo', 'transmission', 'mujoco', 'material')
# massless links (e.g. between two joints of a universal joint) get this mass/inertia so that
# MuJoCo accepts them as moving bodies; negligible against any real link.
MIN_MASS = 1e-9
MIN_INERTIA = 1e-12


WORLD_ALIAS = 'gauge_ros_world_link'
PAYLOAD_BODY = 'gauge_ros_payload'


def strip_urdf(urdf_xml: str) -> str:
    """The URDF without visuals, collisions, materials, gazebo/transmission/mujoco blocks.

    Inertials, links and joints are kept unchanged, so the dynamics are those of the URDF.  A
    link named ``world`` (fixed-base descriptions) is renamed :data:`WORLD_ALIAS`, since MuJoCo
    would take it for its world body; here it is just the (massless) root link that floats."""
    root = urdf.parse(urdf_xml)
    urdf.remove_elements(root, _STRIP_TAGS)
    for el in root.iter():
        if el.tag == 'link' and el.get('name') == 'world':
            el.set('name', WORLD_ALIAS)
        elif el.tag in ('parent', 'child') and el.get('link') == 'world':
            el.set('link', WORLD_ALIAS)
    return urdf.to_string(root)


def mj_body_name(link: str) -> str:
    """The MuJoCo body of a URDF link (``world`` is renamed, :func:`strip_urdf`)."""
    return WORLD_ALIAS if link == 'world' else link


def urdf_joint_order(urdf_xml: str) -> tuple[str, list[str]]:
    """``(root_link, movable_joint_names)`` in Pinocchio's order (depth first from the root
    link, each link's child joints sorted by name as urdfdom's joint map holds them)."""
    root = urdf.parse(urdf_xml)
    links = urdf.link_names(root)
    children: dict[str | None, list[tuple[str, str, str]]] = {ln: [] for ln in links}
    urdf_joints = urdf.joints(root)
    for j in urdf_joints:
        name, jtype = j.name, j.type
        if not (j.has_parent and j.has_child):
            raise ModelError(f'URDF joint {name!r} lacks <parent> or <child>')
        if j.parent not in children or j.child not in children:
            raise ModelError(f'URDF joint {name!r} refers to an unknown link')
        if jtype in ('floating', 'planar'):
            raise ModelError(
                f'URDF joint {name!r} has type {jtype!r}; only revolute, continuous, '
                f'prismatic and fixed joints are supported'
            )
        if jtype not in MOVABLE + ('fixed',):
            raise ModelError(f'URDF joint {name!r} has unknown type {jtype!r}')
        children[j.parent].append((str(name), str(jtype), str(j.child)))
    roots = urdf.root_links(links, urdf_joints)
    if len(roots) != 1:
        raise ModelError(f'URDF must have exactly one root link, found {roots}')
    order: list[str] = []
    stack = [iter(sorted(children[roots[0]]))]
    while stack:
        try:
            name, jtype, child = next(stack[-1])
        except StopIteration:
            stack.pop()
            continue
        if jtype in MOVABLE:
            order.append(name)
        stack.append(iter(sorted(children[child])))
    return str(roots[0]), order


def vec3(v: ArrayLike, what: str) -> FloatArray:
    """``v`` as 3 finite floats; BadInputError (naming ``what``) otherwise."""
    try:
        a = np.asarray(v, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise BadInputError(f'{what}: expected 3 numbers, got {v!r}') from None
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise BadInputError(f'{what}: expected 3 finite numbers, got {v!r}')
    return a


def parse_spec(xml: str, balance_inertia: bool) -> mujoco.MjSpec:
    """MuJoCo's URDF import, every link its own body, inertias as in the URDF."""
    try:
        spec = mujoco.MjSpec.from_string(xml)
    except Exception as exc:  # mujoco raises ValueError with a multi-line text
        raise ModelError('MuJoCo cannot parse the URDF: ' + urdf.one_line(exc, None)) from None
    c = spec.compiler
    c.fusestatic = False  # keep every link as its own body (fixed joints = welds)
    c.balanceinertia = bool(balance_inertia)
    c.discardvisual = True
    c.alignfree = False  # body frame of the root = URDF root link frame
    c.boundmass = MIN_MASS
    c.boundinertia = MIN_INERTIA
    c.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    return spec


def add_floating_base(spec: mujoco.MjSpec, root_link: str) -> None:
    """A free joint on the root link, and an IMU (gyro, accelerometer) at its origin."""
    body = spec.body(mj_body_name(root_link))
    if body is None:
        raise ModelError(f'MuJoCo has no body for the URDF root link {root_link!r}')
    body.add_freejoint(name=FREE_JOINT)
    body.add_site(name=IMU_SITE, pos=[0.0, 0.0, 0.0])
    spec.add_sensor(
        name='gyro',
        type=mujoco.mjtSensor.mjSENS_GYRO,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname=IMU_SITE,
    )
    spec.add_sensor(
        name='accelerometer',
        type=mujoco.mjtSensor.mjSENS_ACCELEROMETER,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname=IMU_SITE,
    )


def add_payload(spec: mujoco.MjSpec, payload: tuple[str, float, ArrayLike]) -> None:
    """A point mass welded to a link (a body without a joint; ``fusestatic`` is off, so
    it stays a body of its own): a mass error the URDF does not know about."""
    try:
        link, mass, xyz = payload
        m = float(mass)
    except (TypeError, ValueError):
        raise BadInputError(f'payload: expected (link, mass, (x, y, z)), got {payload!r}') from None
    if not (m > 0 and math.isfinite(m)):
        raise BadInputError(f'payload mass must be a positive number, got {mass!r}')
    pos = vec3(xyz, 'payload position')
    body = spec.body(mj_body_name(str(link))) if str(link) != FREE_JOINT else None
    if body is None:
        raise BadInputError(f'payload: the robot has no link {link!r}')
    child = body.add_body(name=PAYLOAD_BODY, pos=pos)
    child.explicitinertial = True
    child.mass = m
    child.ipos = [0.0, 0.0, 0.0]
    child.inertia = [MIN_INERTIA] * 3


def plain_joints(
    spec: mujoco.MjSpec,
    passive: tuple[float | None, float | None],
    joint_limits: bool,
    effort_limits: bool,
) -> None:
    """No armature or springs (the model has none); the URDF's damping and friction loss
    (MuJoCo's URDF import reads ``<dynamics damping friction>``) unless overridden; position
    and effort limits as asked."""
    damping, friction = passive
    for v, what in ((damping, 'joint_damping'), (friction, 'joint_friction')):
        if v is not None and not (float(v) >= 0 and math.isfinite(float(v))):
            raise BadInputError(f'{what} must be a number >= 0, got {v!r}')
    for j in spec.joints:
        if j.name == FREE_JOINT:
            continue
        if damping is not None:
            j.damping = [float(damping), 0.0, 0.0]
        if friction is not None:
            j.frictionloss = float(friction)
        j.armature = 0.0  # armature would add rotor inertia the model does not have
        j.stiffness = [0.0, 0.0, 0.0]
        j.springdamper = [0.0, 0.0]
        if not joint_limits:
            j.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        # MuJoCo's URDF import turns <limit effort> into a joint actuator-force clamp; an
        # effort of 0 (or none) is no limit
        lim = float(np.max(np.abs(np.asarray(j.actfrcrange, dtype=float))))
        if not effort_limits or not lim > 0:
            j.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE
        else:
            j.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE


def add_servos(spec: mujoco.MjSpec, names: Sequence[str]) -> None:
    """One affine PD actuator with an integrator activation per joint (module docstring);
    gains are set later (:meth:`.FreeFloatingSim._apply_gains`)."""
    for name in names:
        spec.add_actuator(
            name='servo_' + name,
            target=name,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE,
            gainprm=[0.0] * 10,
            biasprm=[0.0] * 10,
            dyntype=mujoco.mjtDyn.mjDYN_INTEGRATOR,
            ctrllimited=mujoco.mjtLimited.mjLIMITED_FALSE,
            actlimited=mujoco.mjtLimited.mjLIMITED_FALSE,
            forcelimited=mujoco.mjtLimited.mjLIMITED_FALSE,
        )


def set_options(spec: mujoco.MjSpec, integrator: str, timestep: float, gravity: ArrayLike) -> None:
    """Integrator, step, gravity; no contacts, no automatic reset."""
    opt = spec.option
    try:
        opt.integrator = getattr(mujoco.mjtIntegrator, 'mjINT_' + integrator.upper())
    except AttributeError:
        raise BadInputError(
            f'unknown MuJoCo integrator {integrator!r} (Euler, RK4, implicit, implicitfast)'
        ) from None
    opt.timestep = float(timestep)
    opt.gravity = vec3(gravity, 'gravity')
    opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    # an unstable run must show as NaN (BadInputError in step), not silently restart at qpos0
    opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)


def compile_spec(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """The compiled model; ModelError (one line) when MuJoCo refuses it."""
    try:
        return spec.compile()
    except Exception as exc:
        msg = urdf.one_line(exc, None)
        hint = (
            ' (pass balance_inertia=True to let MuJoCo repair it)'
            if 'inertia' in msg.lower()
            else ''
        )
        raise ModelError(f'MuJoCo cannot compile the robot: {msg}{hint}') from None


def build_spec(
    xml: str,
    root_link: str,
    names: Sequence[str],
    timestep: float,
    gravity: ArrayLike,
    joint_limits: bool,
    effort_limits: bool,
    passive: tuple[float | None, float | None],
    integrator: str,
    balance_inertia: bool,
    payload: tuple[str, float, ArrayLike] | None,
) -> mujoco.MjSpec:
    """The MuJoCo spec of the stripped URDF ``xml``: floating base with an IMU, joints with the
    URDF's damping, friction and effort limits (or the overrides), an optional payload, one
    servo per movable joint.

    Args:
        xml: the URDF after :func:`strip_urdf`.
        root_link: its root link (the floating base).
        names: the movable joints, in the simulator's order (one servo each).
        timestep: the integrator step (s).
        gravity: world gravity (3 numbers).
        joint_limits: keep the URDF position limits.
        effort_limits: clamp each joint's actuator force at the URDF ``<limit effort>``.
        passive: ``(damping, friction)`` for every joint; None keeps the URDF's.
        integrator: MuJoCo integrator name (Euler, RK4, implicit, implicitfast).
        balance_inertia: let MuJoCo repair inertias that violate the triangle inequality.
        payload: ``(link, mass, (x, y, z))``, a point mass welded to ``link``; None: none.

    Returns:
        The spec, ready for :func:`compile_spec`.
    """
    spec = parse_spec(xml, balance_inertia)
    add_floating_base(spec, root_link)
    if payload is not None:
        add_payload(spec, payload)
    plain_joints(spec, passive, joint_limits, effort_limits)
    add_servos(spec, names)
    set_options(spec, integrator, timestep, gravity)
    return spec

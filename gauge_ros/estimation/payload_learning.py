"""Learning the payload a URDF lacks from the motions a closed loop has just made.

A ``reorient`` goal's closed loop (:mod:`gauge_ros.nodes.planner`) records, over each motion, the
joint samples the robot published and the gyro.  Each motion starts and ends at rest, so the
angular momentum about the CoM is constant over it, and :func:`identify_payload` (momentum
conservation, a gyro bias and an L per motion fitted) identifies a rigid payload the nominal
model lacks.  Which link carries it is not known: :func:`learn_payload` fits it on each
candidate link (default :func:`candidate_links`: the root link and the leaf links, one link per
rigid body; a leaf whose joints from the root did not move is the root's body and skipped) and
keeps the accepted fit whose momentum residual is smallest (within :data:`TIE` of it, the
earlier candidate: the root before the leaves).  A fit is accepted when calibration accepts it
(excited, positive mass with a 1-sigma within :data:`MAX_MASS_REL_STD`, CoM determined), its
mass is at least :data:`MIN_SIGNIFICANCE` times its 1-sigma (a payload, not noise) and below
:data:`MAX_MASS_FRACTION` of the robot's mass, its CoM lies within the robot's own extent
seen from that link (:func:`robot_reach`: a payload off in space beside the robot is no
payload it carries), and it lowers the momentum residual to :data:`MIN_RESIDUAL_GAIN` of the
nominal's or less; otherwise the outcome has no fit and says why (the caller keeps its model).

The samples are resampled on a uniform grid of at most ``rate_hz`` (default
:data:`LEARN_RATE_HZ`, 50 Hz): the joints interpolated, the gyro averaged over each grid
interval (the integral of the gyro over the motion is kept, its white noise averaged).  The
reorient loops are slower than 2 Hz; a Solo12 motion (30 deg of yaw, 3 s, 0.25 kg on a foot,
noisy biased gyro) fits in a third of its 100 Hz time (0.8 s for five candidates) and within
0.5 % of that mass.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from gauge_ros import urdf
from gauge_ros._typing import FloatArray
from gauge_ros.errors import GaugeRosError
from gauge_ros.estimation.calibration import CalibrationData, PayloadFit, identify_payload
from gauge_ros.estimation.cleaning import one_line

if TYPE_CHECKING:
    from gauge_ros.model import FreeFloatingModel

__all__ = [
    'LEARN_RATE_HZ',
    'MAX_MASS_FRACTION',
    'MAX_MASS_REL_STD',
    'MIN_RESIDUAL_GAIN',
    'MIN_JOINT_TRAVEL',
    'MIN_SIGNIFICANCE',
    'TIE',
    'LearnOutcome',
    'calibration_run',
    'candidate_links',
    'describe',
    'learn_payload',
    'robot_reach',
]

#: Hz: the grid the motion's samples are resampled on before a fit
LEARN_RATE_HZ = 50.0
#: a fitted mass below this many of its 1-sigma is no payload (noise)
MIN_SIGNIFICANCE = 3.0
#: a fitted payload heavier than this share of the robot's mass is refused as non-physical
MAX_MASS_FRACTION = 1.0
#: the fit must lower the momentum residual RMS to at most this share of the nominal's
MIN_RESIDUAL_GAIN = 0.7
#: rad: a candidate link whose joints from the root moved less is the root's body
MIN_JOINT_TRAVEL = 0.01
#: fits whose momentum residuals are within this share of the smallest are a tie
TIE = 0.05
#: the largest mass 1-sigma accepted, relative to the mass: looser than ``gauge-ros
#: calibrate``'s 10 %, since a correction planned with a mass 25 % off still removes about
#: three quarters of the residual where the nominal model's removes a third, and the next
#: motions refine the fit
MAX_MASS_REL_STD = 0.25


def calibration_run(
    joint_t: Sequence[float] | FloatArray,
    q: FloatArray,
    qdot: FloatArray | None,
    gyro_t: Sequence[float] | FloatArray,
    gyro: FloatArray,
    *,
    rate_hz: float = LEARN_RATE_HZ,
    imu_rotation: FloatArray | None = None,
) -> CalibrationData:
    """One motion as a calibration run on a uniform grid of at most ``rate_hz``.

    Args:
        joint_t: (N,) joint sample stamps, s (increasing).
        q: (N, n) joint positions in the model's order.
        qdot: (N, n) joint velocities, or None (then the positions' central differences).
        gyro_t: (M,) gyro stamps, s (increasing).
        gyro: (M, 3) body rates, IMU axes, rad/s.
        rate_hz: the grid's rate (the joints' own rate where that is lower).
        imu_rotation: IMU -> reference frame (default the identity: the IMU's axes are the
            reference frame's, as the sim's).

    Returns:
        The run over the stamps both series cover, joints interpolated, gyro averaged over each
        grid interval.

    Raises:
        NotExcitedError: fewer than 20 grid samples where both series overlap.
        BadInputError: shapes that do not match.
    """
    from gauge_ros.errors import BadInputError  # noqa: PLC0415 - small module, one-time
    from gauge_ros.estimation.calibration import NotExcitedError  # noqa: PLC0415 - as above

    tj = np.asarray(joint_t, dtype=float)
    tg = np.asarray(gyro_t, dtype=float)
    Q = np.asarray(q, dtype=float)
    G = np.asarray(gyro, dtype=float)
    if Q.ndim != 2 or Q.shape[0] != tj.size or G.shape != (tg.size, 3):
        raise BadInputError(
            f'joint samples {Q.shape} for {tj.size} stamps, gyro {G.shape} for {tg.size} stamps'
        )
    if tj.size < 2 or tg.size < 2:
        raise NotExcitedError(f'{tj.size} joint and {tg.size} gyro samples: too few to learn from')
    if qdot is None:
        Qd = np.gradient(Q, tj, axis=0)
    else:
        Qd = np.asarray(qdot, dtype=float)
        if Qd.shape != Q.shape:
            raise BadInputError(f'joint velocities {Qd.shape} for positions {Q.shape}')
    native = (tj.size - 1) / max(tj[-1] - tj[0], 1e-9)
    h = 1.0 / min(float(rate_hz), native)
    t0, t1 = max(tj[0], tg[0]) + 0.5 * h, min(tj[-1], tg[-1]) - 0.5 * h
    n = int(math.floor((t1 - t0) / h)) + 1 if t1 > t0 else 0
    if n < 20:
        raise NotExcitedError(
            f'the joint and gyro samples overlap for {max(t1 - t0, 0.0):.3g} s: too short to '
            'learn from'
        )
    t = t0 + h * np.arange(n)
    qg = np.stack([np.interp(t, tj, Q[:, a]) for a in range(Q.shape[1])], axis=1)
    qdg = np.stack([np.interp(t, tj, Qd[:, a]) for a in range(Q.shape[1])], axis=1)
    # the gyro's running integral (trapezoid), differenced over [t - h/2, t + h/2]
    cum = np.concatenate(
        [np.zeros((1, 3)), np.cumsum(0.5 * np.diff(tg)[:, None] * (G[1:] + G[:-1]), axis=0)]
    )
    lo = np.stack([np.interp(t - 0.5 * h, tg, cum[:, a]) for a in range(3)], axis=1)
    hi = np.stack([np.interp(t + 0.5 * h, tg, cum[:, a]) for a in range(3)], axis=1)
    wg = (hi - lo) / h
    R = np.eye(3) if imu_rotation is None else np.asarray(imu_rotation, dtype=float)
    return CalibrationData(t - t[0], qg, qdg, wg, R)


def candidate_links(model: FreeFloatingModel, links: Sequence[str] = ()) -> list[str]:
    """The links a payload is fitted on: ``links`` (default: the root link, then the URDF's leaf
    links, those no joint has as its parent: feet, hands, grippers), one per rigid body (links
    welded by fixed joints to the same moving body give the same fit; the first is kept).

    Args:
        model: the nominal robot.
        links: link names (empty: the default set).

    Returns:
        The candidate links, in order.

    Raises:
        ModelError: a link that is not the model's.
    """
    import pinocchio as pin  # noqa: PLC0415 - loaded with the model already

    pm = model.pin_model
    if links:
        names = list(links)
    else:
        root = urdf.parse(model.urdf_xml)
        parents = {
            p.get('link') for j in root.findall('joint') if (p := j.find('parent')) is not None
        }
        leaves = [
            str(el.get('name')) for el in root.findall('link') if el.get('name') not in parents
        ]
        names = [model.root_link] + [n for n in leaves if n != model.root_link]
    out, bodies = [], set()
    for n in names:
        if not pm.existFrame(n, pin.FrameType.BODY):
            from gauge_ros.errors import ModelError  # noqa: PLC0415 - error path only

            raise ModelError(f'learn_links: {n!r} is not a link of the model')
        body = int(pm.frames[pm.getFrameId(n, pin.FrameType.BODY)].parentJoint)
        if body not in bodies:
            bodies.add(body)
            out.append(n)
    return out


@dataclass
class LearnOutcome:
    """What :func:`learn_payload` found: the chosen ``fit`` (None: the model stays nominal),
    ``tried`` {link: the fit, or the one-line reason it was refused}, and ``summary`` (one
    line: the payload and its 1-sigma, or why none was learnt)."""

    fit: PayloadFit | None
    tried: dict[str, PayloadFit | str] = field(default_factory=dict)
    summary: str = ''


def robot_reach(model: FreeFloatingModel, link: str) -> float:
    """m: how far the robot extends from ``link``'s origin at the neutral shape: the largest
    distance to a joint origin or to a body's CoM plus sqrt(3) times its radius of gyration
    r = sqrt(tr I_c / 2m) (the RMS distance of its mass from its CoM; a uniform rod's ends lie
    sqrt(3) r from its middle).  A payload on ``link`` whose
    CoM lies farther than this is off the robot (:func:`learn_payload` refuses it)."""
    import pinocchio as pin  # noqa: PLC0415 - the model layer's dependency, imported lazily

    pm = model.pin_model
    data = pm.createData()
    pin.framesForwardKinematics(pm, data, pin.neutral(pm))
    origin = data.oMf[pm.getFrameId(link, pin.FrameType.BODY)].translation
    reach = 0.0
    for i in range(1, pm.njoints):
        M, inertia = data.oMi[i], pm.inertias[i]
        reach = max(reach, float(np.linalg.norm(M.translation - origin)))
        if inertia.mass > 0:
            r = math.sqrt(max(float(np.trace(inertia.inertia)), 0.0) / (2.0 * inertia.mass))
            com = M.act(inertia.lever)
            reach = max(reach, float(np.linalg.norm(com - origin)) + math.sqrt(3.0) * r)
    return reach


def _refusal(fit: PayloadFit, robot_mass: float, reach: float) -> str | None:
    if fit.mass < MIN_SIGNIFICANCE * fit.mass_std:
        return (
            f'mass {fit.mass:.3g} +- {fit.mass_std:.2g} kg is below {MIN_SIGNIFICANCE:g} sigma '
            '(no payload seen)'
        )
    if fit.mass > MAX_MASS_FRACTION * robot_mass:
        return f'mass {fit.mass:.3g} kg exceeds the robot\'s {robot_mass:.3g} kg (non-physical)'
    off = float(np.linalg.norm(fit.com))
    if not off <= reach:
        return (
            f'CoM {off:.3g} m from {fit.link}, beyond the robot\'s own {reach:.3g} m '
            '(non-physical: off the robot)'
        )
    if not fit.residual_after <= MIN_RESIDUAL_GAIN * fit.residual_before:
        return (
            f'momentum residual {fit.residual_before:.3g} -> {fit.residual_after:.3g} N m s '
            '(no better than the nominal model)'
        )
    return None


def describe(fit: PayloadFit) -> str:
    """One line: the payload's link, mass and CoM with their 1-sigma."""
    com = ', '.join(f'{c:.3f}' for c in fit.com)
    return (
        f'payload on {fit.link}: {fit.mass:.3g} +- {fit.mass_std:.2g} kg at ({com}) m '
        f'+- {float(np.max(fit.com_std)):.2g} m'
    )


def learn_payload(
    model: FreeFloatingModel, runs: list[CalibrationData], links: Sequence[str] = ()
) -> LearnOutcome:
    """The payload ``model`` lacks, fitted on each of :func:`candidate_links` from ``runs``.

    Args:
        model: the nominal robot.
        runs: the motions (each from rest to rest; one gyro bias and L fitted per run).
        links: the candidate links (empty: :func:`candidate_links`'s default).

    Returns:
        The outcome: the accepted fit with the smallest momentum residual, or none (every
        candidate refused: not excited, not significant, non-physical, no better than nominal),
        each candidate's fit or refusal, and a one-line summary.  Never raises for a fit that
        calibration refuses.
    """
    tried: dict[str, PayloadFit | str] = {}
    accepted: list[PayloadFit] = []
    root = model.root_link
    for link in candidate_links(model, links):
        if link != root and not _moved(model, runs, link):
            tried[link] = f'its joints from {root} did not move: the same as a payload on {root}'
            continue
        try:
            fit = identify_payload(model, runs, link, max_mass_rel_std=MAX_MASS_REL_STD)
        except GaugeRosError as exc:
            tried[link] = one_line(exc)
            continue
        except (np.linalg.LinAlgError, FloatingPointError, ValueError) as exc:
            tried[link] = f'the fit failed: {one_line(exc)}'
            continue
        why = _refusal(fit, float(model.total_mass), robot_reach(model, link))
        tried[link] = fit if why is None else why
        if why is None:
            accepted.append(fit)
    if accepted:
        # the smallest residual; within TIE of it, the first candidate (the root before the
        # leaves: the simpler hypothesis where the motions hardly tell them apart)
        least = min(f.residual_after for f in accepted)
        best = next(f for f in accepted if f.residual_after <= (1.0 + TIE) * least)
        return LearnOutcome(best, tried, describe(best))
    reasons = '; '.join(f'{k}: {v}' for k, v in tried.items() if isinstance(v, str))
    return LearnOutcome(None, tried, f'no payload learnt ({reasons or "no candidate link"})')


def _moved(model: FreeFloatingModel, runs: list[CalibrationData], link: str) -> bool:
    """Whether a joint between the root and ``link`` moved by more than
    :data:`MIN_JOINT_TRAVEL` over the runs (else the link moved with the root, and a payload
    on it is one on the root)."""
    import pinocchio as pin  # noqa: PLC0415 - loaded with the model already

    pm = model.pin_model
    body = int(pm.frames[pm.getFrameId(link, pin.FrameType.BODY)].parentJoint)
    index = {n: i for i, n in enumerate(model.joint_names)}
    cols = [index[pm.names[j]] for j in pm.supports[body] if pm.names[j] in index]
    if not cols:
        return False
    travel = max(float(np.ptp(np.asarray(d.q)[:, cols], axis=0).max()) for d in runs)
    return travel > MIN_JOINT_TRAVEL

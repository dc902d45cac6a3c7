"""Pictures of a reorientation, drawn headless with matplotlib (Agg).

* :func:`attitude_figure` - roll/pitch/yaw of the predicted attitude against the simulator's;
* :func:`omega_figure` - the gauge potential Omega = A(q) qdot over time (rad/s);
* :func:`loop_figure` - the executed shape loop in the plane of its two main joints, over the
  curvature F_ab (component about the target axis).  By the small-loop law of the curvature
  (test case C4, body convention F_ab = d_a A_b - d_b A_a - A_a x A_b) the base turns by about
  -area * F_ab, so the colour under the loop is what the loop "collects";
* :func:`silhouette_figure` - the robot's bodies before, during and after, seen along the target
  axis in the inertial frame.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.spatial import ConvexHull

from gauge_ros.gauge import so3


def _plt():
    import matplotlib  # noqa: PLC0415 - matplotlib: ~2 s import, the Agg backend set first

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt  # noqa: PLC0415 - matplotlib: after the backend

    return plt


def rpy_deg(R: np.ndarray) -> np.ndarray:
    """ROS fixed-axis roll, pitch, yaw (deg) of rotation matrices (N,3,3): R = Rz Ry Rx."""
    R = np.asarray(R)
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    pitch = -np.arcsin(np.clip(R[:, 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    return np.degrees(np.unwrap(np.stack([roll, pitch, yaw], axis=1), axis=0))


def _matrices(quats) -> np.ndarray:
    return np.array([so3.matrix_from_quat(q) for q in quats])


def attitude_figure(path, t, pred_quat, true_quat=None, target_rpy=None, window=None):
    """Write ``path``: roll, pitch, yaw (deg) of the predicted attitude over ``t``, with the truth,
    the target and the motion's ``window`` where given."""
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
    P = rpy_deg(_matrices(pred_quat))
    T = rpy_deg(_matrices(true_quat)) if true_quat is not None else None
    for i, name in enumerate(('roll', 'pitch', 'yaw')):
        ax = axes[i]
        if T is not None:
            ax.plot(t, T[:, i], color='0.6', lw=4, label='simulator (truth)')
        ax.plot(t, P[:, i], color='C0', lw=1.4, label='gauge node prediction')
        if target_rpy is not None:
            ax.axhline(target_rpy[i], color='C3', ls='--', lw=1, label='target')
        if window is not None:
            ax.axvspan(window[0], window[1], color='C2', alpha=0.08)
        ax.set_ylabel(f'{name} (deg)')
        ax.grid(alpha=0.3)
    axes[0].legend(loc='best', fontsize=8)
    axes[0].set_title('Base attitude: predicted from joint states vs simulator truth')
    axes[-1].set_xlabel('time (s)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def omega_figure(path, t, Omega, window=None):
    """Write ``path``: the gauge potential Omega (N, 3) over ``t``, with the motion's ``window``."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3.4))
    for i, c in enumerate('xyz'):
        ax.plot(t, Omega[:, i], lw=1.3, label=f'Omega_{c}')
    if window is not None:
        ax.axvspan(window[0], window[1], color='C2', alpha=0.08, label='reorient')
    ax.set_xlabel('time (s)')
    ax.set_ylabel('rad/s')
    ax.set_title(
        'Gauge potential Omega = (I^S)^-1 L^S = A(q) qdot  (body turns at -Omega when L = 0)'
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=4)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main_pair(q: np.ndarray):
    """Indices of the two joints that move most along the path q (K, n)."""
    spread = np.ptp(q, axis=0)
    order = np.argsort(-spread, kind='stable')
    return int(order[0]), int(order[1])


def loop_figure(path, model, q_path, axis, planned=None, grid=31):
    """Curvature map F_ab . axis over the box the loop spans (+ margin), loop on top."""
    plt = _plt()
    a, b = main_pair(q_path if planned is None else np.vstack([q_path, planned]))
    names = model.joint_names
    both = q_path if planned is None else np.vstack([q_path, planned])

    def span(i):
        lo, hi = both[:, i].min(), both[:, i].max()
        m = 0.2 * ((hi - lo) or 0.5)
        return np.linspace(max(lo - m, model.lower[i]), min(hi + m, model.upper[i]), grid)

    qa, qb = span(a), span(b)
    base = q_path[0].copy()
    axis = np.asarray(axis, float) / (np.linalg.norm(axis) or 1.0)
    F = np.empty((grid, grid))
    for i, x in enumerate(qa):
        for j, y in enumerate(qb):
            q = base.copy()
            q[a], q[b] = x, y
            F[j, i] = float(model.curvature(q, a, b) @ axis)
    fig, ax = plt.subplots(figsize=(6.4, 5.4))
    lim = np.abs(F).max() or 1.0
    im = ax.pcolormesh(qa, qb, F, cmap='RdBu_r', vmin=-lim, vmax=lim, shading='auto')
    fig.colorbar(im, ax=ax, label='F_ab . target axis  (rad of turn per rad^2 of loop)')
    if planned is not None:
        ax.plot(planned[:, a], planned[:, b], color='k', ls='--', lw=1, label='planned')
    ax.plot(q_path[:, a], q_path[:, b], color='C2', lw=2, label='measured')
    ax.plot(q_path[0, a], q_path[0, b], 'ko', ms=5, label='start = end')
    ax.set_xlabel(f'{names[a]} (rad)')
    ax.set_ylabel(f'{names[b]} (rad)')
    ax.set_title('Shape loop over the curvature of the connection\nnet turn ~ -(signed area) x F')
    ax.legend(fontsize=8, loc='best')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return names[a], names[b]


def _geometry(model):
    """(pinocchio GeometryModel or None): primitive collision/visual shapes of the URDF."""
    for kind in (pin.GeometryType.VISUAL, pin.GeometryType.COLLISION):
        try:
            geom = pin.buildGeomFromUrdfString(model.pin_model, model.urdf_xml, kind)
        except Exception:
            continue
        if geom.ngeoms and all(_shape_points(g.geometry) is not None for g in geom.geometryObjects):
            return geom
    return None


def _shape_points(shape) -> np.ndarray | None:
    """Surface sample points of a primitive in its own frame (None for meshes)."""
    name = type(shape).__name__
    u = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    if name == 'Cylinder' or name == 'Capsule':
        r, h = shape.radius, 2 * shape.halfLength
        ring = np.stack([r * np.cos(u), r * np.sin(u)], axis=1)
        pts = [np.column_stack([ring, np.full(len(u), z)]) for z in (-h / 2, h / 2)]
        if name == 'Capsule':
            pts += [np.array([[0, 0, h / 2 + r]]), np.array([[0, 0, -h / 2 - r]])]
        return np.vstack(pts)
    if name == 'Box':
        hx, hy, hz = shape.halfSide
        return np.array(
            [[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
        )
    if name == 'Sphere':
        r = shape.radius
        v = np.linspace(0, np.pi, 9)
        return np.array(
            [
                [r * np.sin(b) * np.cos(a), r * np.sin(b) * np.sin(a), r * np.cos(b)]
                for a in u
                for b in v
            ]
        )
    return None


def silhouette_figure(path, model, frames, axis, labels):
    """frames: list of (q (n,), R_base (3,3)) snapshots; seen along ``axis`` (inertial)."""
    plt = _plt()
    axis = np.asarray(axis, float) / (np.linalg.norm(axis) or 1.0)
    helper = np.array([1.0, 0, 0]) if abs(axis[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    geom = _geometry(model)
    data = model.pin_model.createData()
    gdata = geom.createData() if geom is not None else None
    fig, axes = plt.subplots(1, len(frames), figsize=(2.6 * len(frames), 2.9))
    axes = np.atleast_1d(axes)
    extent = 0.0
    drawn = []
    arrow_axis = None
    for (q, Rb), label in zip(frames, labels):
        qp = model.pin_configuration(q, base_pose=(np.zeros(3), so3.quat_from_matrix(Rb)))
        pin.forwardKinematics(model.pin_model, data, qp)
        pin.updateFramePlacements(model.pin_model, data)
        com = pin.centerOfMass(model.pin_model, data, qp)
        polys = []
        if geom is not None:
            pin.updateGeometryPlacements(model.pin_model, data, geom, gdata)
            for k, g in enumerate(geom.geometryObjects):
                M = gdata.oMg[k]
                P = (M.rotation @ _shape_points(g.geometry).T).T + M.translation - com
                xy = np.column_stack([P @ e1, P @ e2])
                try:
                    hull = ConvexHull(xy)
                    polys.append(xy[hull.vertices])
                except Exception:
                    polys.append(xy)
        else:  # skeleton: joints of the kinematic tree
            for j in range(1, model.pin_model.njoints):
                p = data.oMi[j].translation - com
                par = model.pin_model.parents[j]
                pp = data.oMi[par].translation - com if par > 0 else p
                polys.append(np.array([[pp @ e1, pp @ e2], [p @ e1, p @ e2]]))
        for poly in polys:
            extent = max(extent, float(np.abs(poly).max()))
        # the base axis most perpendicular to the view at the start, to see it turn
        if arrow_axis is None:
            arrow_axis = int(np.argmin(np.abs(Rb.T @ axis)))
        bx = Rb[:, arrow_axis]
        drawn.append((polys, np.array([bx @ e1, bx @ e2]), label))
    for ax, (polys, bx, label) in zip(axes, drawn):
        for k, poly in enumerate(polys):
            if len(poly) > 2:
                ax.fill(poly[:, 0], poly[:, 1], color=f'C{k % 10}', alpha=0.55, lw=0.8, ec='k')
            else:
                ax.plot(poly[:, 0], poly[:, 1], '-o', color='k', ms=3)
        ax.annotate(
            '',
            xy=bx * 0.8 * extent,
            xytext=(0, 0),
            arrowprops=dict(arrowstyle='->', color='C3', lw=1.5),
        )
        ax.set_xlim(-1.1 * extent, 1.1 * extent)
        ax.set_ylim(-1.1 * extent, 1.1 * extent)
        ax.set_aspect('equal')
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(label, fontsize=9)
    fig.suptitle(
        f'Seen along the target axis (inertial frame); red arrow: base {"xyz"[arrow_axis]} axis',
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

"""``gauge-ros inspect``: what the gauge structure of a robot looks like at one shape.

Prints the total mass, the CoM and the locked inertia I^S (with its condition number) in the
reference frame, the connection A(q) (Omega = A qdot, one column per joint), and for each
body axis the joint pairs with the largest curvature component F_ab (body convention
F_ab = d_a A_b - d_b A_a - A_a x A_b): a small counter-clockwise loop of area a in
(q_a, q_b) turns the reference frame by -a F_ab, so these are the pairs a planner loops to
turn about that axis.  ``--plot out.png`` draws F over the best pair's joint ranges, the way
sysplotter draws constraint curvature functions.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from gauge_ros._typing import FloatArray
from gauge_ros.commands._common import (
    add_reference_frame_argument,
    add_robot_argument,
    load_model,
    parse_name_values,
)
from gauge_ros.errors import BadInputError

if TYPE_CHECKING:
    from gauge_ros.model import FreeFloatingModel


NAME = 'inspect'
HELP = 'print mass, CoM, I^S, the connection A(q) and the best joint pairs to loop, per axis'

AXES = ('x', 'y', 'z')


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add ``gauge-ros inspect``'s arguments to ``p``."""
    add_robot_argument(
        p,
        'URDF file, bundled robot name (falling_cat, ...) or example-robot-data name '
        '(solo12, g1, ...)',
    )
    add_reference_frame_argument(
        p, 'link whose frame is the reference frame (default: the URDF root link)'
    )
    p.add_argument(
        '--positions',
        nargs='*',
        default=[],
        metavar='NAME=VALUE',
        help='joint positions (rad or m); joints not given are at their neutral value',
    )
    p.add_argument('--top', type=int, default=3, help='joint pairs listed per axis (default 3)')
    p.add_argument(
        '--plot',
        metavar='OUT.png',
        default=None,
        help='write a curvature map over the best joint pair',
    )
    p.add_argument('--grid', type=int, default=41, help='plot grid points per joint (default 41)')


def parse_positions(model: FreeFloatingModel, items: list[str]) -> FloatArray:
    """The shape q (n,) of ``NAME=VALUE`` items (joints not given at their neutral value)."""
    pairs = parse_name_values(items, 'positions')
    q, _ = model.joint_state_to_q([nm for nm, _ in pairs], [v for _, v in pairs])
    return q


def best_pairs(F: FloatArray, axis: int, top: int) -> list[tuple[int, int, float]]:
    """Joint pairs (a < b) sorted by |F_ab[axis]|, largest first: [(a, b, F_ab[axis]), ...]."""
    n = F.shape[0]
    pairs = [(a, b, float(F[a, b, axis])) for a in range(n) for b in range(a + 1, n)]
    pairs.sort(key=lambda p: -abs(p[2]))
    return pairs[:top]


def _clean(x: ArrayLike, rel: float = 1e-13) -> FloatArray:
    """Round-off (|x| < rel * max|x|) printed as 0."""
    a = np.array(x, dtype=float)
    a[np.abs(a) < rel * max(float(np.abs(a).max()), 1e-300)] = 0.0
    return a


def _fmt_row(label: str, values: Iterable[float], width: int = 10) -> str:
    return f'  {label:>4} ' + ' '.join(f'{v + 0.0:>{width}.4g}' for v in values)  # no '-0'


def _joint_range(model: FreeFloatingModel, k: int, q: FloatArray) -> tuple[float, float]:
    lo, hi = model.lower[k], model.upper[k]
    if not (math.isfinite(lo) and math.isfinite(hi)):
        lo, hi = q[k] - math.pi, q[k] + math.pi
    return float(lo), float(hi)


def curvature_map(
    model: FreeFloatingModel, q: FloatArray, a: int, b: int, axis: int, grid: int = 41
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """F_ab[axis] on a grid over joint a's and b's ranges, the other joints at q."""
    ga = np.linspace(*_joint_range(model, a, q), grid)
    gb = np.linspace(*_joint_range(model, b, q), grid)
    Z = np.empty((grid, grid))
    qq = q.copy()
    for i, vb in enumerate(gb):
        for j, va in enumerate(ga):
            qq[a], qq[b] = va, vb
            Z[i, j] = model.curvature(qq, a, b, method='analytic')[axis]
    return ga, gb, Z


def plot_curvature_map(
    model: FreeFloatingModel,
    q: FloatArray,
    a: int,
    b: int,
    axis: int,
    out: str,
    grid: int = 41,
) -> FloatArray:
    """Draw :func:`curvature_map` of (a, b) about ``axis`` into the PNG ``out``; returns the map."""
    import matplotlib  # noqa: PLC0415 - matplotlib: ~2 s import, only for --plot

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt  # noqa: PLC0415 - matplotlib: ~2 s import, only for --plot

    ga, gb, Z = curvature_map(model, q, a, b, axis, grid)
    lim = float(np.abs(Z).max()) or 1.0
    fig, ax = plt.subplots(figsize=(6.4, 5.2), dpi=110)
    im = ax.pcolormesh(ga, gb, Z, cmap='RdBu_r', vmin=-lim, vmax=lim, shading='auto')
    cs = ax.contour(ga, gb, Z, levels=9, colors='k', linewidths=0.5, alpha=0.6)
    ax.clabel(cs, fontsize=7, fmt='%.2g')
    ax.plot([q[a]], [q[b]], marker='o', color='k', markersize=6, label='inspected shape')
    na, nb = model.joint_names[a], model.joint_names[b]
    ax.set_xlabel(f'{na} [{"m" if model.joint_kinds[a] == "prismatic" else "rad"}]')
    ax.set_ylabel(f'{nb} [{"m" if model.joint_kinds[b] == "prismatic" else "rad"}]')
    ax.set_title(
        f'constraint curvature F_{{{na},{nb}}} about {AXES[axis]}\n'
        f'reference frame {model.reference_frame}; CCW loop of area a turns by -a F',
        fontsize=9,
    )
    fig.colorbar(im, ax=ax, label=f'F_{AXES[axis]}  [rad / unit area]')
    ax.legend(loc='upper right', fontsize=7)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return Z


def run(args: argparse.Namespace) -> int:
    """Print the gauge structure of ``args``' robot at its shape (and plot it with ``--plot``);
    returns 0."""
    if args.top < 1:
        raise BadInputError('--top must be at least 1')
    if args.grid < 3 or args.grid > 400:
        raise BadInputError('--grid must be between 3 and 400')
    if args.plot:
        parent = Path(args.plot).expanduser().resolve().parent
        if not parent.is_dir():
            raise BadInputError(f'cannot write {args.plot}: directory {parent} does not exist')
    model, _ = load_model(args.urdf, args.reference_frame)
    q = parse_positions(model, args.positions)
    _print_gauge_terms(model, q)
    best = _print_best_pairs(model, q, args.top)
    if args.plot:
        if best is None:
            raise BadInputError('--plot needs at least two joints')
        a, b, ax_i = best
        try:
            plot_curvature_map(model, q, a, b, ax_i, args.plot, args.grid)
        except OSError as exc:
            raise BadInputError(f'cannot write {args.plot}: {exc.strerror or exc}') from None
        print(
            f'curvature map of ({model.joint_names[a]}, {model.joint_names[b]}) about '
            f'{AXES[ax_i]} written to {args.plot}'
        )
    return 0


def _print_gauge_terms(model: FreeFloatingModel, q: FloatArray) -> None:
    """The robot, the shape, mass, CoM, I^S (principal moments, condition) and A(q)."""
    gt = model.gauge_terms(q, np.zeros(model.n))
    I = _clean(gt.locked_inertia)
    ev = np.linalg.eigvalsh(gt.locked_inertia)
    A = _clean(gt.connection)
    print(f'robot: {model.source}')
    print(
        f'joints: {model.n}   reference frame: {model.reference_frame}   '
        f'root link: {model.root_link}'
    )
    print('shape q: ' + ', '.join(f'{nm}={v:.4g}' for nm, v in zip(model.joint_names, q)))
    print(f'total mass: {model.total_mass:.6g} kg')
    print('CoM in the reference frame [m]: ' + ' '.join(f'{c + 0.0:.6g}' for c in gt.com))
    print('locked inertia I^S about the CoM, reference axes [kg m^2]:')
    for r in range(3):
        print('  ' + ' '.join(f'{x + 0.0:12.6g}' for x in I[r]))
    print(
        f'principal moments: {" ".join(f"{e:.6g}" for e in ev)}   '
        f'condition number: {ev[-1] / ev[0]:.4g}'
    )
    print('connection A(q) (Omega = A qdot) [rad per rad or per m]:')
    width = max(10, max(len(nm) for nm in model.joint_names) + 1) if model.n else 10
    for k0 in range(0, model.n, 8):
        cols = range(k0, min(model.n, k0 + 8))
        print('       ' + ' '.join(f'{model.joint_names[k]:>{width}}' for k in cols))
        for r in range(3):
            print(_fmt_row(AXES[r], [A[r, k] for k in cols], width))


def _print_best_pairs(
    model: FreeFloatingModel, q: FloatArray, top: int
) -> tuple[int, int, int] | None:
    """The ``top`` joint pairs per body axis by |F_ab|; returns (a, b, axis) of the largest
    component over all axes (None with fewer than two joints)."""
    if model.n < 2:
        print('curvature: one joint only, the shape space is 1-D (no net rotation from loops)')
        return None
    best: tuple[int, int, int, float] | None = None
    F = _clean(model.curvature_matrix(q))
    print('curvature F_ab = d_a A_b - d_b A_a - A_a x A_b: best joint pairs per body axis')
    print('  (a small counter-clockwise loop of area a in (q_a, q_b) turns the body by -a F_ab)')
    for ax_i, ax in enumerate(AXES):
        pairs = best_pairs(F, ax_i, top)
        txt = ', '.join(
            f'({model.joint_names[a]}, {model.joint_names[b]}) F={f + 0.0:+.4g}'
            for a, b, f in pairs
        )
        print(f'  about {ax}: {txt}')
        if pairs and (best is None or abs(pairs[0][2]) > abs(best[3])):
            best = (pairs[0][0], pairs[0][1], ax_i, pairs[0][2])
    return None if best is None else best[:3]

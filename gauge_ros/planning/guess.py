"""The curvature guesses: loops of the moved joints that turn the base by about the target.

Module docstring of :mod:`gauge_ros.planning.planner`, step 1.  Small-loop holonomy (paper eq.
(cat_equation), test-cases C4): a loop of area ``area`` in the (q_a, q_b) plane turns the base
by ``-area * F_ab``, F the curvature of the gauge potential (DESIGN.md body convention).

* :func:`pair_guess`: ellipses on pairs of joints, each on its own frequency k;
* :func:`bilinear_guess`: one loop of every joint at once, the smallest in units of the joint
  scales (:func:`min_norm_bilinear`);
* :func:`bent_guess`: that loop riding on an excursion of one joint, where the curvature at
  the start shape is weak about the target axis.

Each returns a :class:`Guess`: the loop basis, the path coefficients, the loops as
:class:`~gauge_ros.planning.result.LoopSpec` and, for the all-joint guesses, what each joint
carries and how well the loop fits the joint scales.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, NoReturn

import numpy as np

from gauge_ros._typing import FloatArray
from gauge_ros.errors import PlanningError
from gauge_ros.gauge import so3
from gauge_ros.planning.holonomy import connections
from gauge_ros.planning.path import LoopBasis
from gauge_ros.planning.problem import MAX_LOOPS, UNBOUNDED_SCALE, Problem
from gauge_ros.planning.result import LoopSpec

#: the all-joint guess stops raising the number of loops k after this many k in a row that
#: rank worse than the k before (past the joints' peak scale sqrt(k) * min(room, speed or
#: acceleration amplitude at k), larger k only needs larger loops)
K_STOP = 2
#: the all-joint guess solves to this relative residual of the small-loop rotation
BILINEAR_RESIDUAL = 0.05
#: the all-joint guess stops raising k once its largest amplitude is at most this share of the
#: joint scales, and re-solves at the loops' centre above it
BILINEAR_FIT = 0.8
#: the all-joint guess is refused above this share of the joint scales (a bent one above 1)
BILINEAR_REFUSE = 1.5
#: the all-joint guess keeps its loops within this share of each joint's position room
BILINEAR_ROOM = 0.6
#: the pair guess adds pairs until k loops of them carry this times the target angle
PAIR_HEADROOM = 1.3
#: the pair guess adds the pairs best aligned with what is missing (3-axis targets) where its
#: least-squares fit misses by more than this share of the target angle
PAIR_MISSING = 0.3


class Guess(NamedTuple):
    """A curvature guess: the loop ``basis``, the path coefficients ``C`` (basis.size, nj),
    the loops that carry most of the rotation; for the all-joint guesses ``weight`` (nj,),
    what each joint carries of the rotation, and ``fit``, the largest loop amplitude in units
    of the joint scales (inf: none)."""

    basis: LoopBasis
    C: FloatArray
    loops: list[LoopSpec]
    weight: FloatArray | None = None
    fit: float = math.inf


@dataclass
class _PairTable:
    """The curvature guess's view of the request: the moved-joint pairs (a < b), their
    curvature F_ab at the start shape (P, 3), the target rotation vector ``theta`` with angle
    ``ang`` and axis ``u``, and ``cap1``: what one loop of each pair turns about ``u`` at most."""

    pairs: list[tuple[int, int]]
    F: FloatArray
    theta: FloatArray
    ang: float
    u: FloatArray
    cap1: FloatArray


def _norm(x: FloatArray) -> float:
    """|x| of a 1-D array, as ``np.linalg.norm`` computes it (sqrt of x.x), without its
    overhead (the bilinear guess takes it tens of thousands of times per plan)."""
    return math.sqrt(float(x.dot(x)))


def top_plane_pair(Gu: FloatArray) -> tuple[FloatArray, FloatArray, float]:
    """Unit ``(x, y)`` with ``x^T Gu y = sigma``, the largest singular value of the
    antisymmetric ``Gu``, chosen independently of rounding.

    An antisymmetric matrix has its singular values in equal pairs: the top pair spans a plane
    P that ``Gu`` turns by 90 degrees, and every unit ``x`` in P with ``y = Gu^T x / sigma``
    is a top singular pair (the loop ``x sin + y (1 - cos)`` turned about q0 within P).  The
    SVD returns one of them, picked by rounding, and so from one BLAS (or one model
    evaluation) to the next the guess, and what plans, changed.  Here ``x`` is the unit
    projection onto P of the joint axis that lies most in P (ties, within 1e-9, go to the
    lowest joint index)."""
    U, sig, _ = np.linalg.svd(Gu)
    if sig[0] <= 0.0:
        return U[:, 0], U[:, 0], 0.0
    P = U[:, :2]  # P's basis (sig[1] == sig[0] up to rounding)
    w = np.einsum('ja,ja->j', P, P)  # |projection of e_j onto P|^2
    j = int(np.flatnonzero(w >= w.max() * (1.0 - 1e-9))[0])
    x = P @ P[j]
    x = x / _norm(x)
    y = Gu.T @ x / sig[0]
    return x, y, float(sig[0])


def min_norm_bilinear(G: FloatArray, t: FloatArray) -> tuple[FloatArray, FloatArray, float]:
    """The smallest ``(a, b)`` (|a|^2 + |b|^2) with ``a^T G_i b = t_i`` (i = 0..2; G (3, m, m),
    each G_i antisymmetric): the loop ``a sin + b (1 - cos)`` of all joints at once whose
    small-loop holonomy is t.  Starts from the top singular pair of ``G . t/|t|`` (the best
    single plane for the axis; :func:`top_plane_pair`) and iterates the minimum-norm
    Gauss-Newton step ``x <- J^+ (J x - g(x))``.  Returns (a, b, |g| / |t|)."""
    tn = _norm(t)
    m = G.shape[1]
    Gu = np.einsum('i,iab->ab', t / tn, G)
    a, b, sig = top_plane_pair(Gu)
    if sig <= 0.0:
        return np.zeros(m), np.zeros(m), 1.0
    c = math.sqrt(tn / sig)
    a, b = c * a, c * b

    def resid(a: FloatArray, b: FloatArray) -> FloatArray:
        out: FloatArray = np.einsum('a,iab,b->i', a, G, b) - t
        return out

    g = resid(a, b)
    polish = 0  # after the minimum-norm steps stall: plain corrections x - J^+ g (quadratic)
    for it in range(50):
        gn = _norm(g)
        if gn < 1e-10 * tn or polish > 10:
            break
        J = np.concatenate([np.einsum('iab,b->ia', G, b), np.einsum('iab,a->ib', G, a)], axis=1)
        x = np.concatenate([a, b])
        JJ = J @ J.T
        JJ = JJ + 1e-12 * max(float(np.trace(JJ)), 1e-300) * np.eye(3)
        if polish or it >= 39:
            polish += 1
            x_new = x - J.T @ np.linalg.solve(JJ, g)
        else:
            x_new = J.T @ np.linalg.solve(JJ, J @ x - g)
        lam, ok = 1.0, False
        for _ in range(8):
            xt = x + lam * (x_new - x)
            gt = resid(xt[:m], xt[m:])
            if _norm(gt) < gn or _norm(gt) < 1e-10 * tn:
                a, b, g, ok = xt[:m], xt[m:], gt, True
                break
            lam *= 0.5
        if not ok:
            if polish:
                break
            polish = 1
    return a, b, _norm(g) / tn


def curvature_at(prob: Problem, q: FloatArray) -> FloatArray:
    """F_ab(q) for all allowed pairs (DESIGN.md body convention), (nj, nj, 3): central
    differences of A(q)."""
    model, idx = prob.model, prob.idx
    h = 1e-5
    Q = np.tile(q, (2 * len(idx), 1))
    for j, i in enumerate(idx):
        Q[2 * j, i] += h
        Q[2 * j + 1, i] -= h
    A_all = connections(model, np.vstack([q[None], Q]))
    A0 = A_all[0][:, idx]  # (3, nj)
    # (nj[a], 3, nj[b]) = d_a A_b
    dA = (A_all[1::2][:, :, idx] - A_all[2::2][:, :, idx]) / (2 * h)
    F = np.einsum('akb->abk', dA)  # d_a A_b as [a, b, :]
    F = F - np.einsum('abk->bak', F)
    F = F - np.cross(A0.T[:, None, :], A0.T[None, :, :])
    return F


def _loop_geometry(
    prob: Problem, a: int, b: int, k: int, tscale: float = 1.0
) -> tuple[int, int, float, float]:
    """Best elliptic loop of frequency k for the pair (a, b) inside the limits.

    Returns (x, y, ax, ay): joint x carries ``sin`` (needs symmetric room), joint y carries
    ``1 - cos`` (room on one side), amplitudes limited by the room, by the speed limit at
    frequency k (amplitude ~ T / k) and by the acceleration capability (amplitude ~ T^2 /
    k^2), for the duration ``tscale * T``.  One loop encloses ``pi ax ay``."""
    amp = prob.loop_amplitude(k, tscale)
    best: tuple[int, int, float, float] | None = None
    for x, y in ((a, b), (b, a)):
        ax = min(min(prob.room_up[x], prob.room_dn[x]), amp[x])
        ay = min(0.5 * max(prob.room_up[y], prob.room_dn[y]), amp[y])
        if best is None or ax * ay > best[2] * best[3]:
            best = (x, y, ax, ay)
    assert best is not None
    return best


def _capacity(
    prob: Problem,
    pair: tuple[int, int],
    F_ab: FloatArray,
    u: FloatArray,
    k: int,
    tscale: float = 1.0,
) -> float:
    """|rotation about u| of k loops of ``pair`` at the largest allowed ellipse:
    ``k pi ax ay |F_ab . u|`` (small-loop holonomy -area F_ab)."""
    _, _, ax, ay = _loop_geometry(prob, pair[0], pair[1], k, tscale)
    return k * math.pi * ax * ay * abs(float(F_ab @ u))


def _time_needed(prob: Problem, tab: _PairTable, chosen: list[int], target: float) -> float:
    """Shortest duration for which the chosen pairs' loops carry ``target`` rad (same guess
    model as :func:`pair_guess`: speed amplitudes scale with the duration)."""

    def carries(scale: float) -> bool:
        for k in range(1, MAX_LOOPS + 1):
            tot = 0.0
            for p in chosen:
                tot += _capacity(prob, tab.pairs[p], tab.F[p], tab.u, k, scale)
            if tot >= target:
                return True
        return False

    hi = 1.0
    while not carries(hi):
        hi *= 2.0
        if hi > 1e6:
            return float('inf')
    lo = hi / 2.0 if hi > 1.0 else 1.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if carries(mid):
            hi = mid
        else:
            lo = mid
    return prob.T * hi


def _rotation_vector(prob: Problem, R_target: FloatArray) -> tuple[FloatArray, float, Guess | None]:
    """(theta = log R_target, |theta|, the guess that stands still when theta ~ 0)."""
    theta = np.asarray(so3.log(R_target), dtype=float)
    ang = float(np.linalg.norm(theta))
    if ang >= 1e-12:
        return theta, ang, None
    basis = LoopBasis(1, prob.free_end)
    return theta, ang, Guess(basis, np.zeros((basis.size, prob.nj)), [], np.zeros(prob.nj))


#: one solution of the all-joint guess at k loops: (largest amplitude in units of the joint
#: scales, relative residual of the small-loop rotation, alpha, beta)
_Loop = tuple[float, float, FloatArray, FloatArray]


def _rank(c: _Loop) -> tuple[bool, float]:
    """Order of the all-joint loops: those that solve first, then by amplitude (else residual)."""
    return (c[1] > BILINEAR_RESIDUAL, c[0] if c[1] <= BILINEAR_RESIDUAL else c[1])


class _BilinearScan:
    """The all-joint guess's search over the number of loops k (:func:`bilinear_guess`):
    ``pos`` (nj,) the position room of the loops, ``theta`` the target rotation vector."""

    def __init__(self, prob: Problem, pos: FloatArray, theta: FloatArray) -> None:
        self.prob, self.pos, self.theta = prob, pos, theta

    def solve_at(self, Fi: FloatArray, k: int) -> _Loop:
        """(largest scaled amplitude, relative residual, alpha, beta) of k loops."""
        prob, nj = self.prob, self.prob.nj
        amp = prob.loop_amplitude(k)
        sc = np.maximum(np.minimum(self.pos, amp) * prob.tighten, 0.0)
        if not np.any(sc > 1e-9):
            return math.inf, math.inf, np.zeros(nj), np.zeros(nj)
        G = Fi * sc[None, :, None] * sc[None, None, :]
        a, b, res = min_norm_bilinear(G, -self.theta / (math.pi * k))
        return float(np.max(np.hypot(a, b))), res, a * sc, b * sc

    def scan(self, Fi: FloatArray, min_loops: int) -> tuple[int, _Loop] | None:
        """The smallest k (>= ``min_loops``) whose loops solve within the scales, else the
        best k seen; the scan stops after :data:`K_STOP` k in a row that rank worse."""
        cand: tuple[int, _Loop] | None = None
        worse, prev = 0, None
        for k in range(min_loops, MAX_LOOPS + 1):
            c = self.solve_at(Fi, k)
            if cand is None or _rank(c) < _rank(cand[1]):
                cand = (k, c)
            if c[1] <= BILINEAR_RESIDUAL and c[0] <= BILINEAR_FIT:
                break
            worse = worse + 1 if prev is not None and _rank(c) > _rank(prev) else 0
            prev = c
            if worse >= K_STOP:
                break
        return cand

    def recentre(
        self, cand: tuple[int, _Loop], F: FloatArray, qc0: FloatArray
    ) -> tuple[tuple[int, _Loop], FloatArray]:
        """Where the loops do not fit (or cannot turn about every axis) with F at their start:
        F at the centre of the loops found (``qc0`` + beta, the mean of beta (1 - cos)), where
        the curvature may be stronger, and solved again (up to 3 times).  Returns the loops
        and the curvature they were solved with."""
        k = cand[0]
        for _ in range(3):
            qc = qc0.copy()
            qc[self.prob.idx] += cand[1][3]
            F_c = curvature_at(self.prob, qc)
            c = self.solve_at(np.moveaxis(F_c, 2, 0), k)
            if not _rank(c) < _rank(cand[1]):
                break
            cand, F = (k, c), F_c
        return cand, F


def bilinear_guess(
    prob: Problem, R_target: FloatArray, min_loops: int = 1, bend: FloatArray | None = None
) -> Guess:
    """All-joint curvature guess: one loop ``q = q0 + alpha sin(2 pi k s) + beta (1 - cos(2
    pi k s))`` of every moved joint at once.  It encloses ``k pi (alpha_a beta_b - alpha_b
    beta_a)`` in each plane (a, b), so the small-loop holonomy is ``theta_i ~= -k pi
    alpha^T F^(i) beta`` (F_ab(q0), DESIGN.md body convention, test-cases C4).  In units of
    each joint's scale (position room, speed and effort headroom at frequency k: strong
    joints get large scales, weak ones small) the smallest such loop is
    :func:`min_norm_bilinear`; k is the smallest number of loops (>= ``min_loops``) that
    keeps every joint inside its scale, else the best k seen (the scan stops after
    :data:`K_STOP` k in a row that rank worse than the one before).

    Args:
        prob: the request.
        R_target: the rotation the loops supply.
        min_loops: the smallest k.
        bend: (nj,) the loops ride on the excursion ``bend (1 - cos(2 pi s)) / 2`` (out to
            ``q0 + bend`` and back, no area of its own), k >= 2, and F is taken at
            ``q0 + bend/2``: for start shapes where the curvature is weak (a straight arm).

    Returns:
        The guess, with ``weight`` and ``fit``.

    Raises:
        PlanningError: no k fits.
    """
    theta, ang, still = _rotation_vector(prob, R_target)
    if still is not None:
        return still
    nj = prob.nj
    if bend is None:
        D = np.zeros(nj)
        F = curvature_at(prob, prob.q0)  # (nj, nj, 3)
    else:
        D = np.asarray(bend, dtype=float)
        qc = prob.q0.copy()
        qc[prob.idx] += 0.5 * D
        F = curvature_at(prob, qc)
        min_loops = max(min_loops, 2)
    room = np.minimum(prob.room_up - np.maximum(D, 0), prob.room_dn - np.maximum(-D, 0))
    qc0 = prob.q0.copy()
    qc0[prob.idx] += 0.5 * D
    search = _BilinearScan(prob, BILINEAR_ROOM * room, theta)
    cand = search.scan(np.moveaxis(F, 2, 0), min_loops)
    if cand is not None and (cand[1][1] > BILINEAR_RESIDUAL or cand[1][0] > BILINEAR_FIT):
        cand, F = search.recentre(cand, F, qc0)
    best: tuple[float, int, FloatArray, FloatArray] | None = None
    if cand is not None and cand[1][1] <= BILINEAR_RESIDUAL and math.isfinite(cand[1][0]):
        k, (r_max, _, alpha, beta) = cand
        best = (r_max, k, alpha, beta)
    if best is None or best[0] > BILINEAR_REFUSE:
        raise PlanningError(
            f'{math.degrees(ang):.1f} deg: no loop of all joints fits the limits in '
            f'{prob.T:.3g} s (curvature guess)'
        )
    r_max, k, alpha, beta = best
    basis = LoopBasis(min(k + 1, MAX_LOOPS + 1), prob.free_end)
    C = np.zeros((basis.size, nj))
    C[2 * (k - 1)] = alpha
    C[2 * (k - 1) + 1] = beta
    C[1] += 0.5 * D
    loops, share = _bilinear_loops(prob, F, theta / ang, alpha, beta, k)
    return Guess(basis, C, loops, share.sum(axis=1), r_max)


def _bilinear_loops(
    prob: Problem, F: FloatArray, u: FloatArray, alpha: FloatArray, beta: FloatArray, k: int
) -> tuple[list[LoopSpec], FloatArray]:
    """The planes (up to 3) that carry most of the all-joint loop's rotation about ``u``, as
    :class:`LoopSpec`, and the share (nj, nj) of that rotation each plane carries."""
    nj = prob.nj
    area = math.pi * (np.outer(alpha, beta) - np.outer(beta, alpha))  # per loop
    share = np.abs(np.einsum('abi,i->ab', F, u) * area)
    loops = []
    for flat in np.argsort(-np.triu(share, 1), axis=None, kind='stable')[:3]:
        ia, ib = divmod(int(flat), nj)
        if ib <= ia or share[ia, ib] < 0.05 * share.max():
            continue
        loops.append(
            LoopSpec(
                joints=(prob.joint_name(ia), prob.joint_name(ib)),
                loops=k,
                area=float(area[ia, ib]),
                curvature=tuple(float(v) for v in F[ia, ib]),
            )
        )
    return loops, share


def bent_guess(prob: Problem, R_target: FloatArray, min_loops: int = 1) -> Guess:
    """:func:`bilinear_guess` riding on the best excursion of one joint (each joint, either
    way, to 50 % or 90 % of its room): where the curvature at the start shape is too weak
    about the target axis, the loops go where it is strong.  The excursion whose loops fit
    with the most headroom wins (deterministic order); a bent shape is the last resort, so
    it is refused unless its loops fit the joint scales (``fit`` <= 1)."""
    best: tuple[float, FloatArray] | None = None
    for j in range(prob.nj):
        for frac in (0.5, 0.9):
            for room, sgn in ((prob.room_up[j], 1.0), (prob.room_dn[j], -1.0)):
                D = np.zeros(prob.nj)
                D[j] = sgn * frac * min(float(room), UNBOUNDED_SCALE)
                if abs(D[j]) < 1e-6:
                    continue
                try:
                    fit = bilinear_guess(prob, R_target, min_loops, bend=D).fit
                except PlanningError:
                    continue
                if best is None or fit < best[0]:
                    best = (fit, D)
    if best is None or best[0] > 1.0:
        raise PlanningError('no bent loop of all joints fits the limits (curvature guess)')
    return bilinear_guess(prob, R_target, min_loops, bend=best[1])


def pair_guess(prob: Problem, R_target: FloatArray, min_loops: int = 1) -> Guess:
    """Curvature guess on pairs of joints (:mod:`gauge_ros.planning.planner`, step 1)."""
    theta, ang, still = _rotation_vector(prob, R_target)
    if still is not None:
        return still
    nj = prob.nj
    u = theta / ang
    F = curvature_at(prob, prob.q0)
    pairs = [(a, b) for a in range(nj) for b in range(a + 1, nj)]
    Fp = np.array([F[a, b] for a, b in pairs])  # (P, 3)
    cap1 = np.array([_capacity(prob, pairs[p], Fp[p], u, 1) for p in range(len(pairs))])
    tab = _PairTable(pairs, Fp, theta, ang, u, cap1)
    if not np.any(cap1 > 1e-12 * max(ang, 1.0)):
        raise PlanningError(
            'the curvature of the allowed joints has no component about the target axis at '
            'the start shape: closed loops there cannot turn the base about it; '
            'choose another start shape, more joints or another axis'
        )
    chosen, k = _choose_pairs(prob, tab, min_loops)
    chosen, geo, w = _loop_weights(prob, tab, chosen, k)
    return _guess_coefficients(prob, tab, chosen, geo, w, k)


def _choose_pairs(prob: Problem, tab: _PairTable, min_loops: int) -> tuple[list[int], int]:
    """Greedy: pairs on disjoint joints, best first, until k loops of them can carry
    :data:`PAIR_HEADROOM` times the rotation; returns (chosen pair indices, k) or refuses
    (:func:`_refuse`)."""
    pairs, Fp, u, cap1 = tab.pairs, tab.F, tab.u, tab.cap1
    chosen: list[int] = []
    used: set[int] = set()
    tot_best = 0.0
    for p in (int(p) for p in np.argsort(-cap1, kind='stable')):
        a, b = pairs[p]
        if a in used or b in used or cap1[p] <= 1e-9 * cap1.max():
            continue
        chosen.append(p)
        used.update((a, b))
        for k in range(min_loops, MAX_LOOPS + 1):
            tot = sum(_capacity(prob, pairs[q], Fp[q], u, k) for q in chosen)
            tot_best = max(tot_best, tot)
            if tot >= PAIR_HEADROOM * tab.ang:
                return chosen, k
    _refuse(prob, tab, chosen, tot_best)


def _refuse(prob: Problem, tab: _PairTable, chosen: list[int], tot_best: float) -> NoReturn:
    """The target needs more loops than fit in the duration: say how many, and how long."""
    pairs, Fp, u, cap1, ang = tab.pairs, tab.F, tab.u, tab.cap1, tab.ang
    p0 = chosen[0]
    a, b = pairs[p0]
    x, y, _, _ = _loop_geometry(prob, a, b, 1)
    pos_x = min(prob.room_up[x], prob.room_dn[x])
    pos_y = 0.5 * max(prob.room_up[y], prob.room_dn[y])
    per_loop = math.pi * pos_x * pos_y * abs(float(Fp[p0] @ u))
    share = ang * cap1[p0] / max(sum(cap1[q] for q in chosen), 1e-300)
    n_loops = int(math.ceil(PAIR_HEADROOM * share / max(per_loop, 1e-300)))
    t_need = _time_needed(prob, tab, chosen, PAIR_HEADROOM * ang)
    na, nb = prob.joint_name(a), prob.joint_name(b)
    if n_loops > 10**6:
        raise PlanningError(
            f'{math.degrees(ang):.1f} deg: the curvature about the target axis is too small '
            f'at the start shape (one loop of ({na}, {nb}) at the position limits turns the '
            f'base by only {math.degrees(per_loop):.2g} deg); choose another start shape '
            f'(e.g. away from a straight arm) or axis'
        )
    raise PlanningError(
        f'{math.degrees(ang):.1f} deg needs {n_loops} loop(s) of ({na}, {nb}) at the '
        f'position limits (with {len(chosen)} joint pair(s) looping together), does not '
        f'fit in {prob.T:.3g} s at the velocity limit and the effort limits (effort margin '
        f'{prob.effort_margin:g}; needs about '
        f'{t_need:.3g} s; at most {math.degrees(tot_best):.1f} deg fit)'
    )


def _loop_weights(
    prob: Problem, tab: _PairTable, chosen: list[int], k: int
) -> tuple[list[int], list[tuple[int, int, float, float]], FloatArray]:
    """Signed area multipliers w_p of the chosen loops (least squares on
    theta ~= sum_p w_p (-F_p k pi ax ay), |w_p| = amplitude ratio^2); for a 3-axis target
    the pairs best aligned with what is still missing join.  Returns (chosen, geo, w)."""
    pairs, Fp, u, cap1, theta = tab.pairs, tab.F, tab.u, tab.cap1, tab.theta

    def response(
        chosen: list[int], geo: list[tuple[int, int, float, float]]
    ) -> FloatArray:  # (m, 3)
        return np.array([-Fp[p] * k * math.pi * g[2] * g[3] for p, g in zip(chosen, geo)])

    geo = [_loop_geometry(prob, *pairs[p], k) for p in chosen]
    V = response(chosen, geo)
    w, *_ = np.linalg.lstsq(V.T, theta, rcond=None)
    res = float(np.linalg.norm(V.T @ w - theta))
    if res > PAIR_MISSING * tab.ang:
        # add the pairs best aligned with what is missing (3-axis targets)
        r = theta - V.T @ w
        rn = r / np.linalg.norm(r)
        order = np.argsort(
            -np.abs(Fp @ rn) * cap1 / np.maximum(np.abs(Fp @ u), 1e-300), kind='stable'
        )
        extra = [int(p) for p in order if int(p) not in chosen][:3]
        chosen = chosen + extra
        geo += [_loop_geometry(prob, *pairs[p], k) for p in extra]
        w, *_ = np.linalg.lstsq(response(chosen, geo).T, theta, rcond=None)
    return chosen, geo, np.asarray(w, dtype=float)


def _guess_coefficients(
    prob: Problem,
    tab: _PairTable,
    chosen: list[int],
    geo: list[tuple[int, int, float, float]],
    w: FloatArray,
    k: int,
) -> Guess:
    """Path coefficients of the guess: each pair's ellipse on frequency k, scaled to
    |w_p|, its sign giving the sense of the loop; and the loops as :class:`LoopSpec`."""
    basis = LoopBasis(min(k + 1, MAX_LOOPS + 1), prob.free_end)
    C = np.zeros((basis.size, prob.nj))
    loops = []
    for p, (x, y, ax, ay), wp in zip(chosen, geo, w):
        a, b = tab.pairs[p]
        ratio = min(math.sqrt(abs(wp)), 1.0)
        if ratio < 1e-9:
            continue
        beta_sign = 1.0 if prob.room_up[y] >= prob.room_dn[y] else -1.0
        want_xy = float(np.sign(wp)) * (1.0 if x == a else -1.0)  # area sign in (x, y)
        C[2 * (k - 1), x] += want_xy * beta_sign * ax * ratio
        C[2 * (k - 1) + 1, y] += beta_sign * ay * ratio
        area = float(np.sign(wp)) * math.pi * ax * ay * ratio * ratio
        loops.append(
            LoopSpec(
                joints=(prob.joint_name(a), prob.joint_name(b)),
                loops=k,
                area=area,
                curvature=tuple(float(v) for v in tab.F[p]),
            )
        )
    return Guess(basis, C, loops)

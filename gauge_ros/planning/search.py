"""The duration search: which guesses to refine at which design durations and on which clock.

Module docstring of :mod:`gauge_ros.planning.planner`, steps 4 and 5: at each design duration
the guesses are tried in a fixed order (:meth:`DurationSearch.attempts`); a path the exact
effort check (:mod:`gauge_ros.planning.feasibility`) finds over a limit is re-planned up to
:data:`EFFORT_RETRIES` times with smaller loops on the joints that bind; paths found on the
minimum-jerk clock are re-timed on :data:`RETIME_CLOCKS`, and where none fits the guesses are
refined again on :data:`REPLAN_CLOCK`.  The first path that fits at the requested duration is
returned; a refusal states the shortest duration over all clocks.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple, NoReturn

import numpy as np

from gauge_ros._typing import FloatArray, IndexArray
from gauge_ros.errors import PlanningError
from gauge_ros.gauge import so3
from gauge_ros.planning.deadline import PlanningTimeout, check_deadline
from gauge_ros.planning.feasibility import DynamicLimits, DynamicProfile
from gauge_ros.planning.guess import bilinear_guess
from gauge_ros.planning.holonomy import base_rotations, predict
from gauge_ros.planning.path import Clock, PlateauClock, warp
from gauge_ros.planning.problem import Problem
from gauge_ros.planning.refine import Solution, report, solve_retrying

_LOG = logging.getLogger(__name__)

#: the all-joint guess refines on at most this many joints (those that carry most of the
#: rotation); the pair guess on every joint follows if that fails
SUBSET = 8
#: retries of the all-joint guess with smaller loops on the joints that bind an effort limit
EFFORT_RETRIES = 2
#: clocks a path found over a limit is re-timed on (:meth:`DurationSearch.retime`), in order
RETIME_CLOCKS = (PlateauClock(0.25), PlateauClock(0.15), PlateauClock(0.1))
#: the clock of the second search (paths refined for it), where nothing else fits (None: no
#: second search)
REPLAN_CLOCK: Clock | None = PlateauClock(0.15)
#: paths re-timed: those whose minimum-jerk duration is at most this times the request
_RETIME_REACH = 2.5

#: design durations the search falls back to (s): 1, 1.2, 1.5, 2, 2.5, 3, 4, 5, 6, 8 x 10^k.
#: Fixed values (not relative to the request), so a path refined at one of them for a request
#: T is refined identically for every longer request: the planner is monotone in T.
_LADDER = tuple(
    round(m * 10.0**e, 10) for e in range(-1, 3) for m in (1, 1.2, 1.5, 2, 2.5, 3, 4, 5, 6, 8)
)


@dataclass
class _Tried:
    """What the duration search has found on one clock so far (:meth:`DurationSearch.
    _at_design`): the shortest-duration refusal candidates (on the ladder, any), every path
    found with its profile at its design duration, and the first refusal of each guess."""

    best: tuple[float, DynamicProfile, float, Any] | None = None
    best_any: tuple[float, DynamicProfile, float, Any] | None = None
    paths: list[tuple[Solution, FloatArray, str, float, Problem, DynamicProfile]] = field(
        default_factory=list
    )
    errors: dict[str, PlanningError] = field(default_factory=dict)


class _Found(NamedTuple):
    """A plan the search found: the refined path, its profile at the requested duration,
    the problem it was refined in, the prediction, its integrator and error, the iterations."""

    solution: Solution
    profile: DynamicProfile
    problem: Problem
    R_pred: FloatArray
    integrator: str
    error: float
    iterations: int


class DurationSearch:
    """:mod:`gauge_ros.planning.planner`, step 4: refine at the requested duration T; if that
    fails (no convergence, or a dynamic limit at T), refine at the design durations of
    ``_LADDER`` below T (down to T/2) and then above it (up to 2T), and time-scale the first path
    that meets every limit at T (:mod:`gauge_ros.planning.feasibility`; exact at L = 0 only, so with
    angular momentum only T itself is tried).  Refusals name the limit and the shortest
    duration at which a path found fits."""

    def __init__(
        self,
        problem: Callable[..., Problem],
        limits: DynamicLimits,
        T: float,
        L: FloatArray | None,
        R_target: FloatArray,
        tol: float,
        max_iter: int,
    ) -> None:
        self.problem, self.limits, self.T, self.L = problem, limits, T, L
        self.R_target, self.tol, self.max_iter = R_target, tol, max_iter

    def designs(self) -> list[float]:
        """The design durations in the order tried: T, those of the ladder below it down to
        T/2, then those above it up to 2T (with angular momentum T alone)."""
        T = self.T
        if self.L is not None:
            return [T]
        below = [d for d in reversed(_LADDER) if 0.5 * T <= d < T * (1 - 1e-9)]
        above = [d for d in _LADDER if T * (1 + 1e-9) < d <= 2.0 * T]
        return [T] + below + above

    def _rotations(self) -> Any:
        if self.L is None:
            return None
        L = self.L
        model = self.problem(self.T).model

        def rotations(t: FloatArray, Q: FloatArray, V: FloatArray) -> FloatArray:
            return base_rotations(model, t, Q, V, L)

        return rotations

    def attempts(self, prob: Problem) -> list[tuple[IndexArray | None, str]]:
        """What to try at one design duration, in order: the all-joint guess
        (:func:`~gauge_ros.planning.guess.bilinear_guess`; with more than ``SUBSET`` moved
        joints on the ``SUBSET`` joints that carry most of its rotation: the holonomy Jacobian
        then costs ``SUBSET`` columns), the pair guess on all joints
        (:func:`~gauge_ros.planning.guess.pair_guess`) and, with at most ``SUBSET`` joints,
        the all-joint guess on a bent shape (:func:`~gauge_ros.planning.guess.bent_guess`).
        The all-joint guesses are for return-to-start loops at zero momentum with at least 3
        joints."""
        plain = self.L is None and prob.d_fixed is None and not prob.free_end and prob.nj >= 3
        if not plain:
            return [(None, 'pairs')]
        if prob.nj <= SUBSET:
            return [(None, 'all'), (None, 'pairs'), (None, 'bent')]
        try:
            weight = bilinear_guess(prob, self.R_target).weight
        except PlanningError:
            return [(None, 'pairs')]
        assert weight is not None  # the all-joint guess says what each joint carries
        order = np.argsort(-weight, kind='stable')
        return [(np.sort(order[:SUBSET]), 'all'), (None, 'pairs')]

    def _attempt(
        self, prob: Problem, guess: str, rotations: Any
    ) -> tuple[Solution, FloatArray, str, float, DynamicProfile]:
        sol = solve_retrying(prob, self.R_target, self.tol, self.max_iter, guess=guess)
        sol, R_pred, integrator, err = report(prob, sol, self.R_target, self.tol, self.max_iter)
        prob.verify(sol.path)
        # the profile at the design duration: what follows from it (retries, the refusal's
        # duration) is then the same for every request T, to the last bit
        prof = self.limits.profile(sol.path, prob.T, self.L, rotations)
        return sol, R_pred, integrator, err, prof

    def run(self) -> _Found:
        """Steps 4 and 5 of :mod:`gauge_ros.planning.planner`, in two groups of design durations:
        first T and the designs below it (their paths run slower at T, so with less effort), then
        the designs above it.  In each group: the attempts on the minimum-jerk clock, the
        re-timing of the paths they found, then (zero momentum) the attempts refined on
        :data:`REPLAN_CLOCK`.  The first plan that fits at T is returned, else the refusal
        with the shortest duration any of them found.  Every design and clock is tried
        before a refusal, so what plans does not depend on the order; the order decides
        which plan comes first (and how soon)."""
        clocks: list[Clock | None] = [None]
        if self.L is None and REPLAN_CLOCK is not None:
            clocks.append(REPLAN_CLOCK)
        tried = {id(c): _Tried() for c in clocks}
        best_retimed: tuple[float, DynamicProfile, float, Any] | None = None
        rotations = self._rotations()
        designs = self.designs()
        above = [d for d in designs if d > self.T * (1 + 1e-9)]
        for group in ([d for d in designs if d not in above], above):
            for clock in clocks:
                acc = tried[id(clock)]
                n_before = len(acc.paths)
                for Td in group:
                    found = self._at_design(Td, clock, acc, rotations)
                    if found is not None:
                        return found
                if clock is None:
                    found, retimed = self.retime(acc.paths[n_before:])
                    if found is not None:
                        return found
                    if retimed is not None and (
                        best_retimed is None or retimed[0] < best_retimed[0]
                    ):
                        best_retimed = retimed
        first = tried[id(None)]
        picks = [first.best if first.best is not None else first.best_any, best_retimed]
        picks += [tried[id(c)].best for c in clocks[1:]]
        pick = min((p for p in picks if p is not None), key=lambda p: p[0], default=None)
        errors = first.errors
        self._refuse(errors.get('pairs', errors.get('all')), pick)

    def _at_design(
        self, Td: float, clock: Clock | None, acc: _Tried, rotations: Any
    ) -> _Found | None:
        """Step 4 at the design duration ``Td`` on ``clock`` (None: minimum jerk): the guesses
        in order and the effort retries; the first path that fits at T, else None (what was
        found is added to ``acc``; ``rotations``: :meth:`_rotations`).  Where the first is the
        all-joint guess's on every moved joint, the pair guess's plan is refined too, and of
        the two that fit the one with more headroom at T is returned (:func:`_more_headroom`):
        the all-joint loops are found faster, the pair loops are often slower and less loaded
        (the hextilt's open-loop miss in the honest sim 0.36 -> 0.13 deg)."""
        full = self.problem(Td, None, None, clock)
        attempts = self.attempts(full)
        fit: _Found | None = None  # the all-joint plan, while the pair guess is compared
        for n_try, (sel, guess) in enumerate(attempts):
            if fit is not None and guess != 'pairs':
                break
            tighten = None
            for _ in range(1 + EFFORT_RETRIES * (guess != 'pairs')):
                check_deadline()
                plain = sel is None and tighten is None
                prob = full if plain else self.problem(Td, sel, tighten, clock)
                try:
                    sol, R_pred, integrator, err, prof = self._attempt(prob, guess, rotations)
                except PlanningTimeout:
                    raise  # the cap ends the search, not just this attempt
                except PlanningError as exc:
                    _LOG.debug('design %g s, %s guess: %s', Td, guess, exc)
                    acc.errors.setdefault(guess, exc)
                    break
                _LOG.debug('design %g s, %s: scale %.3g (%s)', Td, guess, prof.scale, prof.limiting)
                if prof.scale * (self.T / Td) >= 1.0 - 1e-9:  # fits at T: check there
                    same = Td == self.T  # the profile at Td is the one at T
                    prof_T = (
                        prof if same else self.limits.profile(sol.path, self.T, self.L, rotations)
                    )
                    if prof_T.feasible:
                        found = _Found(sol, prof_T, prob, R_pred, integrator, err, sol.iterations)
                        if fit is None and sel is None and (None, 'pairs') in attempts[n_try:]:
                            fit = found  # compare with the pair guess's plan
                            break
                        return _more_headroom(fit, found)
                acc.paths.append((sol, R_pred, integrator, err, prob, prof))
                entry = (prof.shortest_duration, prof, Td, sol.path)
                if acc.best_any is None or entry[0] < acc.best_any[0]:
                    acc.best_any = entry
                if _retried_at(Td, entry[0]) and (acc.best is None or entry[0] < acc.best[0]):
                    acc.best = entry
                # effort retry: shrink the loops of the joints that bind, the others take
                # over.  r: each joint's scale at the design duration Td (the profile's), so
                # the retries at Td are the same for every request T, and a refusal's
                # duration then plans
                js = prof.joint_scale
                if js is None:
                    break
                r = np.asarray(js, dtype=float)[prob.idx]
                if not np.any(r < 1.0):
                    break
                tighten = prob.tighten * np.where(r < 1.0, np.maximum(r, 0.2), 1.0)
        return fit

    def retime(
        self, paths: list[tuple[Solution, FloatArray, str, float, Problem, DynamicProfile]]
    ) -> tuple[_Found | None, tuple[float, DynamicProfile, float, Any] | None]:
        """:mod:`gauge_ros.planning.planner`, step 5: the first of ``paths`` (in the order found)
        that fits at T on one of :data:`RETIME_CLOCKS`, as a :class:`_Found` with its prediction
        re-taken along the re-timed trajectory; else the re-timed path with the shortest duration
        (for the refusal).  Only at zero momentum, and only paths that the best clock could bring
        within reach (minimum-jerk duration <= ``_RETIME_REACH`` T).  The refusal's path is
        one whose design duration the search at its stated duration tries again
        (:func:`_retried_at`), so that duration plans."""
        if self.L is not None:
            return None, None
        best: tuple[float, DynamicProfile, float, Any] | None = None
        for sol, _, _, _, prob, prof in paths:
            if not prof.shortest_duration <= _RETIME_REACH * self.T * (1 + 1e-9):
                continue
            for clock in RETIME_CLOCKS:
                check_deadline()
                path = sol.path.with_clock(clock)
                prof_c = self.limits.profile(path, prob.T)
                t_fit = prof_c.shortest_duration
                reach = prof.shortest_duration <= _RETIME_REACH * _round_up(t_fit)
                if reach and _retried_at(prob.T, t_fit) and (best is None or t_fit < best[0]):
                    best = (t_fit, prof_c, prob.T, path)
                if prof_c.scale * (self.T / prob.T) < 1.0 - 1e-9:
                    continue
                prof_T = self.limits.profile(path, self.T)
                if not prof_T.feasible:
                    continue
                R_pred, integrator = predict(prob.model, path, self.T)
                err = float(so3.angle_between(R_pred, self.R_target))
                retimed = sol._replace(path=path)
                return _Found(retimed, prof_T, prob, R_pred, integrator, err, sol.iterations), best
        return None, best

    def _refuse(
        self,
        first_error: PlanningError | None,
        best: tuple[float, DynamicProfile, float, Any] | None,
    ) -> NoReturn:
        if best is None:
            raise first_error if first_error is not None else PlanningError('no plan found')
        t_fit, prof, _, path = best
        prof_T = self.limits.profile(path, self.T, self.L, self._rotations())  # the peaks at T
        ang = math.degrees(so3.angle_between(np.eye(3), self.R_target))
        fit = _round_up(t_fit)
        how = 'exact: the same path time-scaled' if prof.exact else 'approximate with L != 0'
        if path.clock is not warp:
            how += f', on the {path.clock_name} clock'
        raise PlanningError(
            f'{ang:.1f} deg does not fit in {self.T:.3g} s within the limits: '
            f'{prof.limiting} (peak effort {100 * prof_T.peak_effort_ratio:.0f} % of the limit '
            f'at {prof_T.peak_effort_joint or "-"}, peak speed '
            f'{100 * prof_T.peak_velocity_ratio:.0f} % of the limit); shortest duration that '
            f'fits: {fit:.2f} s ({how})'
        )


def _more_headroom(first: _Found | None, second: _Found) -> _Found:
    """Of two plans that fit at T, the one further inside its limits at T (the larger scale
    of its profile: the slower, less loaded plan); a tie goes to ``first``."""
    if first is None or second.profile.scale > first.profile.scale:
        return second
    return first


def _retried_at(T_design: float, t_fit: float) -> bool:
    """Whether a refusal may report a path refined at ``T_design`` that fits from ``t_fit``
    on: the search at the duration it states (``t_fit`` rounded up) must refine at that
    design again, so it must be on the ladder and at least half the stated duration (the
    designs go down to half the request)."""
    on_ladder = any(abs(T_design - d) < 1e-9 * d for d in _LADDER)
    return on_ladder and T_design >= 0.5 * _round_up(t_fit) * (1 - 1e-9)


def _round_up(t: float) -> float:
    """A shortest duration as a refusal states it: rounded up to 0.01 s."""
    return math.ceil(t * 100.0 - 1e-6) / 100.0
